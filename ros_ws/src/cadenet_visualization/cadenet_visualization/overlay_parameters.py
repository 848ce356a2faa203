"""overlay_node's parameter declarations, ROS-free: the one source of its parameters, its YAML and README table."""
from __future__ import annotations

from cadenet_common.parameters import ParameterSpec
from cadenet_common.ros import topics

PARAMETERS = [
    ParameterSpec("camera_topic", topics.CAMERA, "input camera topic (sensor_msgs/Image; see camera_transport)"),
    topics.CAMERA_TRANSPORT,
    ParameterSpec("tracks_topic", topics.TRACKS, "input cadenet_msgs/TrackArray, drawn on the frame of its stamp"),
    ParameterSpec("weather_topic", topics.WEATHER, "input latched cadenet_msgs/WeatherState, shown on the status band"),
    ParameterSpec("quality_topic", topics.QUALITY_DETECTIONS, "input quality cadenet_msgs/DetectionArray (best "
                  "effort): its lag behind the camera is shown on the status band"),
    ParameterSpec("overlay_topic", topics.DEBUG_TRACKS, "output sensor_msgs/Image (bgr8, reliable): the frame with "
                  "the tracks drawn, stamped with the source frame's header"),
    ParameterSpec("markers_topic", topics.DEBUG_TRACK_MARKERS, "output visualization_msgs/ImageMarker (reliable): "
                  "one polygon per track"),
    ParameterSpec("rate", 5.0, "most overlays published per second; track arrays in between are skipped "
                  "(counted as throttled)", range=(0.1, 100.0), dynamic=True),
    ParameterSpec("frames_kept", 8, "newest camera frames kept for their track arrays to arrive (the safety "
                  "stream's latency in frames, with a margin)", range=(1, 100)),
    ParameterSpec("diagnostics_period", 1.0, "s between /diagnostics messages", range=(0.05, 60.0)),
]
