# One detected object in an image.
# Box convention: pixels of the source image, origin at the top-left corner,
# x to the right, y down; x_min < x_max, y_min < y_max.

uint8 STREAM_UNKNOWN=0
uint8 STREAM_SAFETY=1        # fast detector on the raw frame (paper's Thread S)
uint8 STREAM_QUALITY=2       # detector on the weather-enhanced frame (Thread Q)
uint8 STREAM_FUSED=3         # EG-NMS output of safety + quality
uint8 STREAM_GROUND_TRUTH=4  # dataset annotation (score 1)

uint16 class_id              # COCO class index, Ultralytics order (0 = person, 2 = car)
string class_name            # COCO class name, e.g. "car"
float32 score                # confidence in [0, 1]; for STREAM_FUSED the EG-NMS weighted score
float32 x_min                # px
float32 y_min                # px
float32 x_max                # px
float32 y_max                # px
float32 reliability          # PEE reliability R(j) in [0, 1] at the box centre; NaN if not computed
uint8 stream                 # which stream produced it (STREAM_* above)
