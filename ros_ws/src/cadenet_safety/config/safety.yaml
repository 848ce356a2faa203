# safety_node: the paper's Thread S. YOLO11n on the newest camera frame, never waiting.
# Every parameter the node declares, with its default. Generated from the node's declarations by
# tools/render_parameters.py: edit those, then rerun it. [run time]: may be changed on the running
# node (ros2 param set); every other parameter is read-only once the node runs.
/**/safety_node:  # any namespace (cadenet_launch --namespace)
  ros__parameters:
    model: "yolo11n"  # safety detector: a path, or a name resolved in $CADENET_MODEL_DIR, ../shared/models, then the Ultralytics download (YOLOv11n in the paper)
    confidence: 0.25  # detection confidence threshold (paper: 0.25) [0.0, 1.0] [run time]
    iou: 0.45  # the detector's own NMS IoU threshold [0.0, 1.0] [run time]
    image_size: 640  # detector input size in px (the offline OpenVINO model is fixed at 640) [32, 4096]
    device: "cpu"  # inference device for .pt models: cpu, cuda:0, ...
    classes: [-1]  # COCO class ids to keep; [-1] = all [run time]
    camera_topic: "camera/image_raw"  # input sensor_msgs/Image topic (relative: in the node's namespace)
    detections_topic: "cadenet/safety/detections"  # output cadenet_msgs/DetectionArray topic
    publish_debug_image: false  # also publish the frame with boxes drawn [run time]
    debug_image_topic: "cadenet/debug/image"  # topic of the debug image
    diagnostics_period: 1.0  # s between /diagnostics messages [0.05, 60.0]
    warm_up: true  # run one inference at start so the first frame is not slow
