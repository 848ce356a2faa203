# All detections of one source frame by one stream.

std_msgs/Header header       # stamp and frame_id of the SOURCE camera frame (not publish time)
uint64 frame_sequence        # index of the source frame as counted by the publishing node (0-based)
string stream                # "safety", "quality", "fused" or "ground_truth"
uint32 image_width           # px of the source frame
uint32 image_height          # px of the source frame
float64 processing_time      # s, from the frame's arrival at the node to this message's publish
Detection[] detections
