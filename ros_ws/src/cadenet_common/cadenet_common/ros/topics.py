"""
Default topic names of the CADENet graph (each node also takes them as parameters).

Relative, as ROS conventions have it: each resolves in the node's namespace, so the defaults give
``/camera/image_raw``, ``/cadenet/tracks``, ... at the root, and ``/front/camera/image_raw``,
``/front/cadenet/tracks``, ... for a graph started under ``/front`` (``cadenet_launch --namespace``),
which then runs beside another camera's graph without collisions. ``/diagnostics`` stays absolute:
it is the one aggregated channel, and each status names its node's fully qualified name.
"""
CAMERA = "camera/image_raw"
SAFETY_DETECTIONS = "cadenet/safety/detections"
QUALITY_DETECTIONS = "cadenet/quality/detections"
QUALITY_FEEDBACK = "cadenet/quality/feedback"
QUALITY_TIMINGS = "cadenet/quality/timings"
WEATHER = "cadenet/weather"
TRACKS = "cadenet/tracks"
TRACKER_TIMINGS = "cadenet/tracker/timings"
CAMERA_MOTION = "cadenet/camera_motion"
DEBUG_IMAGE = "cadenet/debug/image"
DIAGNOSTICS = "/diagnostics"
GROUND_TRUTH = "dawn/ground_truth"
WEATHER_LABEL = "dawn/weather"
