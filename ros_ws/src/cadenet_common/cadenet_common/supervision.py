"""
What a node tells its supervisor (``cadenet_launch``), ROS-free so that the launcher needs no rclpy.

A node logs ``READY_MARK`` once it spins (its models loaded) and ``FIRST_OUTPUT_MARK`` once it has published its
first result; it exits with ``EXIT_CONFIGURATION`` when it cannot do its job as configured (bad parameters,
missing or unsafe weights), which a supervisor does not restart (the next start would fail the same way).
``AUTOSTART`` is the parameter of the managed (lifecycle) nodes that says whether they bring themselves up.
"""
from cadenet_common.parameters import ParameterSpec

EXIT_CONFIGURATION = 2
READY_MARK = "ready:"  # "ready: 6.2 s after start"
# "first output: 9.1 s after start": a restarted background stream is back only then (its first frame holds its
# lazy set-up); the launcher starts the next background restart after it, so the two do not share the CPU
FIRST_OUTPUT_MARK = "first output:"

AUTOSTART = ParameterSpec("autostart", True, "a managed (lifecycle) node: configure (load the models) and activate "
                          "(subscribe, publish) by itself at start, as a plain node; false: start unconfigured and "
                          "wait for a lifecycle manager's transitions (lifecycle_msgs/srv/ChangeState on "
                          "<node>/change_state)")
