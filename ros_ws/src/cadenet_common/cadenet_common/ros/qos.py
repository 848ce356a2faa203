"""The QoS profiles of the CADENet graph, one place for all nodes."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy

# Camera frames: best effort, newest only (depth 1), as the paper's Thread S never queues.
CAMERA_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
SENSOR_DATA_QOS = qos_profile_sensor_data
# Safety detections and tracks: reliable, a short queue.
RELIABLE_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# Quality detections: best effort; a late quality result is worth less than a fresh one.
BEST_EFFORT_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)
# The weather estimate: latched (transient local, reliable, depth 1), standing in for the
# paper's lock-free slot: a late subscriber gets the last value at once.
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Views for people (overlay images, markers): reliable, as RViz's and rqt's subscriptions are by default (a
# best-effort publisher would match none of them), and a short queue: a viewer wants the newest, not a backlog.
VIEWER_QOS = QoSProfile(depth=2, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
