# The camera's image motion from the previous frame to this one, and scene changes (cadenet_common.camera_motion).
# Published by safety_node on cadenet/camera_motion for every frame it processes, right after that frame's
# DetectionArray (same header), so the estimate never delays the safety detections. The tracker moves its tracks
# by it before associating the frame's detections (camera-motion compensation) and when it brings late quality
# corrections forward; a scene change ends every track.

std_msgs/Header header                   # stamp and frame_id of the frame (those of its safety DetectionArray)
builtin_interfaces/Time previous_stamp   # stamp of the frame the motion is from: the one safety_node processed
                                         # before (frames it dropped are skipped); zero for the first frame
float64[6] affine                        # 2x3 affine A, row-major, px of the previous frame -> px of this one:
                                         # x' = A[0] x + A[1] y + A[2], y' = A[3] x + A[4] y + A[5];
                                         # the identity when not valid
bool valid                               # enough corners tracked and RANSAC inliers: affine is an estimate
bool scene_change                        # this frame starts a new scene (a cut, an unrelated still, a new size,
                                         # the first frame): nothing before it belongs with it
uint32 features                          # corners of the previous frame tracked into this one (optical flow)
uint32 inliers                           # RANSAC inliers among them
float32 similarity                       # correlation of 32 px grey thumbnails with the previous frame moved by
                                         # the motion, in [-1, 1]
float64 processing_time                  # s the estimate took (after the detections were published)
