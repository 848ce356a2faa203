# The tracker's live tracks after one safety frame.

std_msgs/Header header       # stamp and frame_id of the safety frame that triggered the update
uint64 frame_sequence        # the safety DetectionArray's frame_sequence
float64 processing_time      # s spent in the tracker for this update
uint32 late_detections_fused # quality detections absorbed since the previous TrackArray
float64 mean_quality_lag     # s, mean age of those quality detections' source frames when fused; 0 if none
Track[] tracks
