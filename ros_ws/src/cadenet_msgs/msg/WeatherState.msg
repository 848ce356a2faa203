# Weather estimate of one frame, with the filter recommendation from past scenes.
# Published latched (transient-local, reliable, depth 1) on /cadenet/weather.

uint8 SOURCE_HEURISTIC=0     # the quality stream's WEM threshold rules
uint8 SOURCE_CLIP=1          # CLIP zero-shot prompts
uint8 SOURCE_KNN=2           # k nearest scenes of the scene embedding database
uint8 SOURCE_GROUND_TRUTH=3  # dataset label (bags made from DAWN)
uint8 SOURCE_CLASSIFIER=4    # the experience stream's weather classifier, trained on labelled scenes by seed_sed

std_msgs/Header header       # stamp and frame_id of the frame it was estimated from
string condition             # winning condition, e.g. "fog", "rain", "sand", "snow", "clear"
float32 severity             # in [0, 1]; 0 = mild, 1 = worst
string[] conditions          # the candidate conditions ...
float32[] probabilities      # ... and their probabilities (same order, sum to 1)
float32 top2_spread          # p(first) - p(second), in [0, 1]; low = ambiguous
uint8 source                 # SOURCE_* above

string recommended_filter    # CAPE filter name (e.g. "dark_channel_dehaze"); empty if none
string[] filter_parameter_names   # its parameters' names ...
float64[] filter_parameter_values # ... and values (same order)
float32 recommendation_score # sim * exp(2 * delta_f1) of the winning neighbour; 0 if none
uint32 neighbours            # SED neighbours that supported the estimate
