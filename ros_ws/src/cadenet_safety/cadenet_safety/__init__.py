"""CADENet safety stream (the paper's Thread S), the tracker, and the pieces every package shares.

ROS-free modules: ``detections`` (the box type), ``image_conversion``, ``detector`` (YOLO
wrapper), ``dawn`` (dataset reader), ``tracker`` (KTT), ``bagio`` (rosbag2 writing/reading).
ROS adapters: ``qos``, ``ros_conversions``, ``node_tools`` and the ``*_node`` modules.
"""
