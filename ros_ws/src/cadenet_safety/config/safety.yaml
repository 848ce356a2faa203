# safety_node: the paper's Thread S (YOLOv11n on the newest frame; never waits).
safety_node:
  ros__parameters:
    model: yolo11n                  # path, or name resolved in $CADENET_MODEL_DIR, ../shared/models, then the Ultralytics download
    confidence: 0.25                # detection confidence threshold (paper: 0.25)
    iou: 0.45                       # the detector's own NMS IoU threshold
    image_size: 640                 # detector input, px (the offline OpenVINO export is fixed at 640)
    device: cpu                     # for .pt models: cpu, cuda:0, ...
    classes: [-1]                   # COCO class ids to keep; [-1] = all
    camera_topic: /camera/image_raw # input sensor_msgs/Image (best effort, depth 1)
    detections_topic: /cadenet/safety/detections  # output cadenet_msgs/DetectionArray (reliable)
    publish_debug_image: false      # also publish the frame with boxes drawn
    debug_image_topic: /cadenet/debug/image
    diagnostics_period: 1.0         # s between /diagnostics messages
    warm_up: true                   # one inference at start so the first frame is not slow
