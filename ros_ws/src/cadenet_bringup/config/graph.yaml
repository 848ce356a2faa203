# The CADENet node graph, read by both the project's launcher (`cadenet_launch`, for machines
# without `ros2 launch`) and launch/cadenet.launch.py (for full ROS 2 installs), so the two
# never drift apart. Each node: package, executable, node name, its parameter file (in the
# package's share/config), and
#   priority       "high" nodes (the safety stream) get the first half of the machine's cores to
#                  themselves, all other nodes the rest (cadenet_launch --no-core-split turns that off);
#   respawn        start the node again when it dies (as ROS 2 launch's respawn), after
#   respawn_delay  s (doubling after each start that did not last 30 s, at most 30 s);
#   realtime_priority  start under a real-time policy (realtime_policy: rr, the default, or fifo) at this
#                  priority (1-99) where the launcher may grant it (root, CAP_SYS_NICE or RLIMIT_RTPRIO),
#                  so that no program outside the graph takes its CPU; every thread the node creates inherits
#                  it. Where it may not, the launcher says so once and the node runs normally
#                  (cadenet_launch --no-realtime asks for that);
#   borrows_realtime_cores  where the "high" nodes run real-time, this node may also run on their cores: they
#                  preempt it there the moment they have work, so it gets their idle time only (the quality
#                  stream: at 10 fps the safety stream leaves most of its core idle; its second detector runs there);
#   nice           the niceness the process starts with (before its imports and model load; the
#                  node's own `nice` parameter can only raise it);
#   required       giving up on it (5 failed starts in a row, or a configuration error) stops the
#                  graph; a background stream that is not required is left down instead, and the
#                  safety stream and tracker run on;
#   managed        a lifecycle node: cadenet_launch starts it with autostart:=false and configures and
#                  activates it through its lifecycle services, printing each state it reaches
#                  (cadenet_launch --no-lifecycle: the node brings itself up);
#   optional       left out unless asked for (cadenet_launch --with NODE, launch argument with:=NODE):
#                  the live views, which only read what the graph publishes.
nodes:
  - name: safety_node
    package: cadenet_safety
    executable: safety_node
    params: safety.yaml
    managed: true
    priority: high
    realtime_priority: 50
    respawn: true
    respawn_delay: 0.5
    required: true
  - name: tracker_node
    package: cadenet_tracker
    executable: tracker_node
    params: tracker.yaml
    realtime_priority: 45  # on the path to /cadenet/tracks, and cheap (about 1 ms an update)
    respawn: true
    respawn_delay: 0.5
    required: true
  - name: quality_node
    package: cadenet_quality
    executable: quality_node
    params: quality.yaml
    managed: true
    nice: 5
    borrows_realtime_cores: true
    respawn: true
    respawn_delay: 1.0
    required: false
  - name: experience_node
    package: cadenet_experience
    executable: experience_node
    params: experience.yaml
    managed: true
    nice: 5  # loads at the quality node's niceness, then lowers itself to its `nice` parameter (19)
    respawn: true
    respawn_delay: 3.0
    required: false
  - name: overlay_node
    package: cadenet_visualization
    executable: overlay_node
    params: overlay.yaml
    optional: true
    nice: 10
    respawn: true
    respawn_delay: 1.0
    required: false
  - name: foxglove_bridge
    package: cadenet_visualization
    executable: foxglove_bridge
    params: foxglove_bridge.yaml
    optional: true
    nice: 10
    respawn: true
    respawn_delay: 1.0
    required: false
