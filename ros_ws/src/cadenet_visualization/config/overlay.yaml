# overlay_node: the reported tracks drawn on their camera frame, live, for RViz and rqt (optional, off by default).
# Every parameter the node declares, with its default. Generated from the node's declarations by
# tools/render_parameters.py: edit those, then rerun it. [run time]: may be changed on the running
# node (ros2 param set); every other parameter is read-only once the node runs.
/**/overlay_node:  # any namespace (cadenet_launch --namespace)
  ros__parameters:
    camera_topic: "camera/image_raw"  # input camera topic (sensor_msgs/Image; see camera_transport)
    camera_transport: "raw"  # camera input: raw (sensor_msgs/Image on camera_topic) or compressed (sensor_msgs/CompressedImage, JPEG or PNG, on camera_topic/compressed, image_transport's naming) (one of: raw, compressed)
    tracks_topic: "cadenet/tracks"  # input cadenet_msgs/TrackArray, drawn on the frame of its stamp
    weather_topic: "cadenet/weather"  # input latched cadenet_msgs/WeatherState, shown on the status band
    quality_topic: "cadenet/quality/detections"  # input quality cadenet_msgs/DetectionArray (best effort): its lag behind the camera is shown on the status band
    overlay_topic: "cadenet/debug/tracks"  # output sensor_msgs/Image (bgr8, reliable): the frame with the tracks drawn, stamped with the source frame's header
    markers_topic: "cadenet/debug/track_markers"  # output visualization_msgs/ImageMarker (reliable): one polygon per track
    rate: 5.0  # most overlays published per second; track arrays in between are skipped (counted as throttled) [0.1, 100.0] [run time]
    frames_kept: 8  # newest camera frames kept for their track arrays to arrive (the safety stream's latency in frames, with a margin) [1, 100]
    diagnostics_period: 1.0  # s between /diagnostics messages [0.05, 60.0]
