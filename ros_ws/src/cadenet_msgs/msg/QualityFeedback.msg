# Per-frame report of the quality stream to the experience stream (the SED's training signal).

std_msgs/Header header       # stamp and frame_id of the source frame
string condition             # condition the CAPE branch was routed by
float32 severity             # in [0, 1]
uint8 condition_source       # WeatherState.SOURCE_* that decided the condition
string filter_name           # CAPE filter applied, e.g. "dark_channel_dehaze"
string[] filter_parameter_names
float64[] filter_parameter_values
float32 confidence_delta     # proxy quality: mean confidence on enhanced minus on original frame
uint32 detections_original   # detections on the original frame (safety stream)
uint32 detections_enhanced   # detections on the enhanced frame (quality detector)
