"""foxglove_bridge's parameter declarations, ROS-free: the one source of its parameters, its YAML and README table."""
from __future__ import annotations

from cadenet_common.parameters import ParameterSpec
from cadenet_common.ros import topics

PARAMETERS = [
    ParameterSpec("host", "127.0.0.1", "address the WebSocket server binds to (127.0.0.1: this machine only)"),
    ParameterSpec("port", 8765, "WebSocket server port (Foxglove's default 8765; 0 = any free port, logged)",
                  range=(0, 65535)),
    ParameterSpec("camera_topic", topics.CAMERA, "input camera topic (sensor_msgs/Image; see camera_transport)"),
    topics.CAMERA_TRANSPORT,
    ParameterSpec("jpeg_quality", 80, "JPEG quality of a raw camera's frames (compressed ones pass through)",
                  range=(1, 100), dynamic=True),
    ParameterSpec("max_image_rate", 10.0, "most camera frames streamed per second (annotations are all streamed)",
                  range=(0.1, 100.0), dynamic=True),
    ParameterSpec("tracks_topic", topics.TRACKS, "input cadenet_msgs/TrackArray"),
    ParameterSpec("safety_topic", topics.SAFETY_DETECTIONS, "input safety cadenet_msgs/DetectionArray"),
    ParameterSpec("quality_topic", topics.QUALITY_DETECTIONS, "input quality cadenet_msgs/DetectionArray"),
    ParameterSpec("weather_topic", topics.WEATHER, "input latched cadenet_msgs/WeatherState"),
    ParameterSpec("diagnostics_period", 1.0, "s between /diagnostics messages", range=(0.05, 60.0)),
]
