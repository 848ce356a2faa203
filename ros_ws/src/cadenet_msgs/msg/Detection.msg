# One detected object in an image.
# Box convention: pixels of the source image, origin at the top-left corner,
# x to the right, y down; x_min < x_max, y_min < y_max.

# Where the box came from. In a safety array every box is STREAM_SAFETY. In the quality stream's fused array
# (/cadenet/quality/detections, DetectionArray.stream "fused") each box says exactly:
#   STREAM_SAFETY  a safety box republished unchanged (box, class and score as the safety stream published it)
#   STREAM_QUALITY found by the quality stream only (no safety box of that object in the frame)
#   STREAM_FUSED   a safety box combined with quality evidence (box and score are the fusion's, e.g. WBF)
uint8 STREAM_UNKNOWN=0
uint8 STREAM_SAFETY=1        # fast detector on the raw frame (paper's Thread S)
uint8 STREAM_QUALITY=2       # the quality stream (Thread Q) alone: enhanced frame, tiles
uint8 STREAM_FUSED=3         # a safety box combined with the quality stream's evidence
uint8 STREAM_GROUND_TRUTH=4  # dataset annotation (score 1)

uint16 class_id              # COCO class index, Ultralytics order (0 = person, 2 = car)
string class_name            # COCO class name, e.g. "car"
float32 score                # confidence in [0, 1]; for STREAM_QUALITY / STREAM_FUSED the fusion's score (WBF: mean
                             # confidence over the views that could see it; EG-NMS: the weighted score)
float32 x_min                # px
float32 y_min                # px
float32 x_max                # px
float32 y_max                # px
float32 reliability          # PEE reliability R(j) in [0, 1] at the box centre; NaN if not computed
uint8 stream                 # which stream produced it (STREAM_* above)
