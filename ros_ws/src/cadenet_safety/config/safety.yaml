# safety_node: the paper's Thread S. YOLO11n on the newest camera frame, never waiting.
# Every parameter the node declares, with its default. Generated from the node's declarations by
# tools/render_parameters.py: edit those, then rerun it. [run time]: may be changed on the running
# node (ros2 param set); every other parameter is read-only once the node runs.
/**/safety_node:  # any namespace (cadenet_launch --namespace)
  ros__parameters:
    model: "yolo11n_640x384,yolo11n_640x448,yolo11n_640x512,yolo11n"  # safety detector: a path, or a name resolved in $CADENET_MODEL_DIR, data/models, ../shared/models, then the Ultralytics download (YOLOv11n in the paper); several OpenVINO IRs of the same weights, comma-separated, are a family of input shapes, each frame detected by the one that sees it at the largest scale with the smallest input (default: the shipped YOLO11n at 16:9, 10:7 and 5:4 inputs, made by `make models`, and the shipped 640x640)
    model_fallback: "yolo11n"  # used, with a log line saying why, for the members of model that have no local weights (a clone without `make models`: the shipped 640x640 export); empty = no fallback
    confidence: 0.25  # detection confidence threshold (paper: 0.25) [0.0, 1.0] [run time]
    candidate_confidence: 0.1  # boxes scoring from this up to confidence are published on candidates_topic (the tracker's low-score second stage, ByteTrack: 0.1); >= confidence = none [0.0, 1.0] [run time]
    candidates_topic: "cadenet/safety/candidates"  # output cadenet_msgs/DetectionArray of the candidate boxes, published just before each frame's detections (nothing when candidate_confidence >= confidence)
    iou: 0.45  # the detector's own NMS IoU threshold [0.0, 1.0] [run time]
    image_size: 640  # detector input size in px of models of any input size (.pt); an OpenVINO IR runs at its own static shape [32, 4096]
    device: "cpu"  # inference device for .pt models: cpu, cuda:0, ...
    compiled_model_cache: "~/.cache/cadenet/openvino"  # folder where OpenVINO keeps the compiled detector, so that a start or restart imports it instead of compiling (a third of the time per model); created if missing, not used (said in the log) where it cannot be; empty = compile at every start
    classes: [-1]  # COCO class ids to keep; [-1] = all [run time]
    camera_topic: "camera/image_raw"  # input sensor_msgs/Image topic (relative: in the node's namespace)
    camera_transport: "raw"  # camera input: raw (sensor_msgs/Image on camera_topic) or compressed (sensor_msgs/CompressedImage, JPEG or PNG, on camera_topic/compressed, image_transport's naming) (one of: raw, compressed)
    detections_topic: "cadenet/safety/detections"  # output cadenet_msgs/DetectionArray topic
    publish_debug_image: false  # also publish the frame with boxes drawn [run time]
    debug_image_topic: "cadenet/debug/image"  # topic of the debug image
    diagnostics_period: 1.0  # s between /diagnostics messages [0.05, 60.0]
    warm_up: true  # run one inference at start so the first frame is not slow
    autostart: true  # a managed (lifecycle) node: configure (load the models) and activate (subscribe, publish) by itself at start, as a plain node; false: start unconfigured and wait for a lifecycle manager's transitions (lifecycle_msgs/srv/ChangeState on <node>/change_state)
    motion_enabled: true  # estimate the camera motion between consecutive frames and publish it [run time]
    motion_analysis_width: 320  # px the frame is downscaled to for the flow (BoT-SORT: half of 1080p) [32, 4096] [run time]
    motion_max_features: 200  # Shi-Tomasi corners tracked per frame [8, 10000] [run time]
    motion_quality_level: 0.01  # Shi-Tomasi quality level (relative to the best corner) [0.0001, 1.0] [run time]
    motion_min_distance: 4.0  # minimum px between corners (analysis scale) [1.0, 100.0] [run time]
    motion_ransac_threshold: 1.5  # RANSAC reprojection threshold, px at analysis scale [0.1, 50.0] [run time]
    motion_min_inliers: 20  # RANSAC inliers below which the estimate is not valid [3, 10000] [run time]
    motion_min_inlier_ratio: 0.3  # inliers / tracked corners below which the estimate is not valid [0.0, 1.0] [run time]
    motion_mask_detections: true  # leave out corners inside detected boxes (objects move on their own) [run time]
    motion_scene_change_similarity: 0.5  # an invalid estimate with thumbnail correlation below this is a scene change (chosen on DAWN's even half; 0 = never) [0.0, 1.0] [run time]
    camera_motion_topic: "cadenet/camera_motion"  # output cadenet_msgs/CameraMotion topic: the camera's motion from the previous processed frame, and scene changes
