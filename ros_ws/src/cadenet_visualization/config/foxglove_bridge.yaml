# foxglove_bridge: the graph, live in Foxglove (optional, off by default).
# Every parameter the node declares, with its default. Generated from the node's declarations by
# tools/render_parameters.py: edit those, then rerun it. [run time]: may be changed on the running
# node (ros2 param set); every other parameter is read-only once the node runs.
/**/foxglove_bridge:  # any namespace (cadenet_launch --namespace)
  ros__parameters:
    host: "127.0.0.1"  # address the WebSocket server binds to (127.0.0.1: this machine only)
    port: 8765  # WebSocket server port (Foxglove's default 8765; 0 = any free port, logged) [0, 65535]
    camera_topic: "camera/image_raw"  # input camera topic (sensor_msgs/Image; see camera_transport)
    camera_transport: "raw"  # camera input: raw (sensor_msgs/Image on camera_topic) or compressed (sensor_msgs/CompressedImage, JPEG or PNG, on camera_topic/compressed, image_transport's naming) (one of: raw, compressed)
    jpeg_quality: 80  # JPEG quality of a raw camera's frames (compressed ones pass through) [1, 100] [run time]
    max_image_rate: 10.0  # most camera frames streamed per second (annotations are all streamed) [0.1, 100.0] [run time]
    tracks_topic: "cadenet/tracks"  # input cadenet_msgs/TrackArray
    safety_topic: "cadenet/safety/detections"  # input safety cadenet_msgs/DetectionArray
    quality_topic: "cadenet/quality/detections"  # input quality cadenet_msgs/DetectionArray
    weather_topic: "cadenet/weather"  # input latched cadenet_msgs/WeatherState
    diagnostics_period: 1.0  # s between /diagnostics messages [0.05, 60.0]
