# One live track of the Kalman temporal tracker (KTT).
# Box and velocity in pixels of the source image, same convention as Detection.

uint8 UPDATED_BY_NONE=0      # bit mask values of updated_by
uint8 UPDATED_BY_SAFETY=1
uint8 UPDATED_BY_QUALITY=2

uint64 id                    # unique, never reused within a run
uint16 class_id              # COCO class index (majority of the matched detections)
string class_name
float32 x_min                # px, Kalman estimate at the header stamp of the TrackArray
float32 y_min                # px
float32 x_max                # px
float32 y_max                # px
float32 velocity_x           # px/s, box centre
float32 velocity_y           # px/s, box centre
float32 confidence           # smoothed: 0.7 * new score + 0.3 * previous, in [0, 1]
float64 age                  # s since the track was born
uint32 hits                  # detections associated so far (both streams)
float64 time_since_update    # s since the last associated detection
uint8 updated_by             # bit mask of the streams that updated it at its last update
