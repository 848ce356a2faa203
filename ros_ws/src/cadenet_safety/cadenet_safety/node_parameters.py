"""safety_node's parameter declarations, ROS-free: the one source of its parameters, its YAML and README table."""
from __future__ import annotations

from cadenet_common.camera_motion import MOTION_PARAMETERS
from cadenet_common.detector import COMPILED_MODEL_CACHE
from cadenet_common.model_files import SHAPED_YOLO11N
from cadenet_common.parameters import ParameterSpec
from cadenet_common.ros import topics
from cadenet_common.supervision import AUTOSTART

SAFETY_MODELS = SHAPED_YOLO11N
PARAMETERS = [
    ParameterSpec("model", SAFETY_MODELS, "safety detector: a path, or a name resolved in $CADENET_MODEL_DIR, "
                  "data/models, ../shared/models, then the Ultralytics download (YOLOv11n in the paper); several "
                  "OpenVINO IRs of the same weights, comma-separated, are a family of input shapes, each frame "
                  "detected by the one that sees it at the largest scale with the smallest input (default: the "
                  "shipped YOLO11n at 16:9, 10:7 and 5:4 inputs, made by `make models`, and the shipped 640x640)"),
    ParameterSpec("model_fallback", "yolo11n", "used, with a log line saying why, for the members of model that "
                  "have no local weights (a clone without `make models`: the shipped 640x640 export); empty = no "
                  "fallback"),
    ParameterSpec("confidence", 0.25, "detection confidence threshold (paper: 0.25)", range=(0.0, 1.0),
                  dynamic=True),
    ParameterSpec("candidate_confidence", 0.1, "boxes scoring from this up to confidence are published on "
                  "candidates_topic (the tracker's low-score second stage, ByteTrack: 0.1); >= confidence = none",
                  range=(0.0, 1.0), dynamic=True),
    ParameterSpec("candidates_topic", topics.SAFETY_CANDIDATES, "output cadenet_msgs/DetectionArray of the candidate "
                  "boxes, published just before each frame's detections (nothing when candidate_confidence >= "
                  "confidence)"),
    ParameterSpec("iou", 0.45, "the detector's own NMS IoU threshold", range=(0.0, 1.0), dynamic=True),
    ParameterSpec("image_size", 640, "detector input size in px of models of any input size (.pt); an OpenVINO "
                  "IR runs at its own static shape",
                  range=(32, 4096)),
    ParameterSpec("device", "cpu", "inference device for .pt models: cpu, cuda:0, ..."),
    COMPILED_MODEL_CACHE,
    ParameterSpec("classes", [-1], "COCO class ids to keep; [-1] = all", dynamic=True),
    ParameterSpec("camera_topic", topics.CAMERA, "input sensor_msgs/Image topic (relative: in the node's namespace)"),
    topics.CAMERA_TRANSPORT,
    ParameterSpec("detections_topic", topics.SAFETY_DETECTIONS, "output cadenet_msgs/DetectionArray topic"),
    ParameterSpec("publish_debug_image", False, "also publish the frame with boxes drawn", dynamic=True),
    ParameterSpec("debug_image_topic", topics.DEBUG_IMAGE, "topic of the debug image"),
    ParameterSpec("diagnostics_period", 1.0, "s between /diagnostics messages", range=(0.05, 60.0)),
    ParameterSpec("warm_up", True, "run one inference at start so the first frame is not slow"),
    AUTOSTART,
] + MOTION_PARAMETERS  # the camera motion, estimated after each frame's detections are out
