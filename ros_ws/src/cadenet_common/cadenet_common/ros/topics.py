"""
Default topic names of the CADENet graph (each node also takes them as parameters).

Relative, as ROS conventions have it: each resolves in the node's namespace, so the defaults give
``/camera/image_raw``, ``/cadenet/tracks``, ... at the root, and ``/front/camera/image_raw``,
``/front/cadenet/tracks``, ... for a graph started under ``/front`` (``cadenet_launch --namespace``),
which then runs beside another camera's graph without collisions. ``/diagnostics`` stays absolute:
it is the one aggregated channel, and each status names its node's fully qualified name.

A camera input also takes ``camera_transport`` (ROS-free here, so that parameter files and offline tools see it):
``compressed`` reads ``<camera_topic>/compressed``, image_transport's name for the JPEG / PNG stream.
"""
from cadenet_common.parameters import ParameterSpec

CAMERA = "camera/image_raw"
SAFETY_DETECTIONS = "cadenet/safety/detections"
# safety_node: the same frame's boxes scoring below the detections' threshold, for the tracker's second stage
SAFETY_CANDIDATES = "cadenet/safety/candidates"
QUALITY_DETECTIONS = "cadenet/quality/detections"
QUALITY_FEEDBACK = "cadenet/quality/feedback"
QUALITY_TIMINGS = "cadenet/quality/timings"
WEATHER = "cadenet/weather"
TRACKS = "cadenet/tracks"
TRACKER_TIMINGS = "cadenet/tracker/timings"
CAMERA_MOTION = "cadenet/camera_motion"
DEBUG_IMAGE = "cadenet/debug/image"
DEBUG_TRACKS = "cadenet/debug/tracks"  # overlay_node: the camera frame with the reported tracks drawn
DEBUG_TRACK_MARKERS = "cadenet/debug/track_markers"  # overlay_node: the same boxes as visualization_msgs/ImageMarker
DIAGNOSTICS = "/diagnostics"
GROUND_TRUTH = "dawn/ground_truth"
WEATHER_LABEL = "dawn/weather"

TRANSPORTS = ("raw", "compressed")
CAMERA_TRANSPORT = ParameterSpec(
    "camera_transport", "raw", "camera input: raw (sensor_msgs/Image on camera_topic) or compressed "
    "(sensor_msgs/CompressedImage, JPEG or PNG, on camera_topic/compressed, image_transport's naming)",
    choices=TRANSPORTS)


def camera_input_topic(camera_topic: str, transport: str) -> str:
    """Return the topic a camera input subscribes: image_transport's ``<topic>/compressed`` for compressed."""
    if transport not in TRANSPORTS:
        raise ValueError(f"camera_transport {transport!r} is not one of {TRANSPORTS}")
    return camera_topic if transport == "raw" else camera_topic.rstrip("/") + "/compressed"
