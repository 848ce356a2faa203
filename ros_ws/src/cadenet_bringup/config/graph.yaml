# The CADENet node graph, read by both the project's launcher (`cadenet_launch`, for machines
# without `ros2 launch`) and launch/cadenet.launch.py (for full ROS 2 installs), so the two
# never drift apart. Each node: package, executable, node name, its parameter file (in the
# package's share/config), and its priority: "high" nodes (the safety stream) get the first half
# of the machine's cores to themselves, all other nodes the rest (cadenet_launch --no-core-split
# turns that off).
nodes:
  - name: safety_node
    package: cadenet_safety
    executable: safety_node
    params: safety.yaml
    priority: high
  - name: tracker_node
    package: cadenet_tracker
    executable: tracker_node
    params: tracker.yaml
  - name: quality_node
    package: cadenet_quality
    executable: quality_node
    params: quality.yaml
  - name: experience_node
    package: cadenet_experience
    executable: experience_node
    params: experience.yaml
