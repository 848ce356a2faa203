# tracker_node: the Kalman temporal tracker (KTT) over both detection streams.
# Every parameter the node declares, with its default. Generated from the node's declarations by
# tools/render_parameters.py: edit those, then rerun it. [run time]: may be changed on the running
# node (ros2 param set); every other parameter is read-only once the node runs.
/**/tracker_node:  # any namespace (cadenet_launch --namespace)
  ros__parameters:
    safety_topic: "cadenet/safety/detections"  # input safety DetectionArray (reliable)
    quality_topic: "cadenet/quality/detections"  # input quality DetectionArray (best effort), stamped with its source frame
    tracks_topic: "cadenet/tracks"  # output TrackArray, one per safety frame
    timings_topic: "cadenet/tracker/timings"  # output StageTimings, one per safety frame
    candidates_topic: "cadenet/safety/candidates"  # input safety DetectionArray of the boxes below the detections' threshold, same stamp (reliable): may keep live tracks alive (low_score_min); none is fine
    camera_motion_topic: "cadenet/camera_motion"  # input cadenet_msgs/CameraMotion (reliable): the camera's motion and scene changes, per safety frame
    camera_motion_wait: 0.05  # s a safety array waits for its frame's camera motion before the tracker updates without it (no wait when nobody publishes it) [0.0, 5.0] [run time]
    diagnostics_period: 1.0  # s between /diagnostics messages [0.05, 60.0]
    iou_threshold: 0.4  # minimum IoU of a track-detection match (paper: 0.3) [0.0, 1.0] [run time]
    min_hits: 1  # detections a track needs to be born; tentative tracks die at their first miss (paper: 1) [1, 100] [run time]
    max_age: 30  # missed frames after which a track dies, turned into time with the frame period (paper: 3) [0, 1000] [run time]
    frame_period: 0.0  # nominal s between frames for max_age and report_max_coast; 0 = the median of the recent stamp differences [0.0, 10.0] [run time]
    confidence_alpha: 0.7  # weight of the new score in the smoothed confidence (paper: 0.7) [0.0, 1.0] [run time]
    late_fusion: "history"  # late quality detections: ignore, projection (the paper's k-step forward projection) or history (out-of-sequence update at the source stamp) (one of: ignore, projection, history) [run time]
    late_births: true  # may an unmatched late quality detection start a track (what only the quality stream found reaches the tracks: chosen on the even half's moving clips) [run time]
    late_birth_min_score: 0.22  # with late_births: a quality-only detection (one no track took, none overlapping it now) from this score starts a track at its source stamp, brought forward through the camera motion since, and reported at once [0.0, 1.0] [run time]
    low_score_min: 0.1  # ByteTrack's second stage: the safety stream's candidate boxes (below its detections' threshold, given to update as low_detections) from this score may keep a live track the detections left unmatched; they never start one; 1 = off [0.0, 1.0] [run time]
    low_score_iou: 0.5  # minimum IoU of a track-candidate match (ByteTrack: 0.5) [0.0, 1.0] [run time]
    history_duration: 1.0  # s of track history kept for late detections; older ones are dropped [0.0, 60.0] [run time]
    late_grace: true  # while the quality stream is live, a track may go its quality lag longer without a detection before it dies or stops being reported (evidence for it may still be in flight) [run time]
    quality_noise_scale: 1.0  # quality-stream measurement std as a multiple of the safety stream's [0.01, 100.0] [run time]
    measurement_noise: 0.1  # measurement std of cx, cy and h, in box heights [0.0001, 10.0] [run time]
    measurement_noise_aspect: 0.12  # measurement std of the aspect ratio [1e-05, 10.0] [run time]
    process_noise_position: 0.1  # process noise of cx, cy, h, in box heights per sqrt(s) [0.0, 100.0] [run time]
    process_noise_velocity: 0.2  # process noise of vcx, vcy, in box heights/s per sqrt(s) [0.0, 100.0] [run time]
    process_noise_aspect: 0.2  # process noise of a (per sqrt(s)) and of va (per s^1.5) [0.0, 100.0] [run time]
    initial_velocity_std: 1.5  # prior std of a new track's velocity, in box heights/s [0.0, 1000.0] [run time]
    velocity_damping: 0.0  # 1/s; a coasting track's velocity decays as exp(-damping * dt) [0.0, 100.0] [run time]
    min_score: 0.0  # detections scoring below this are ignored [0.0, 1.0] [run time]
    birth_min_score: 0.5  # an unmatched detection starts a track only from this score [0.0, 1.0] [run time]
    second_stage_distance: 0.5  # second association stage on the leftovers: centre distance in track heights below which a pair matches; 0 = off [0.0, 10.0] [run time]
    reupdate_after_gap: true  # on re-finding a track after missed frames, re-filter it along a straight virtual path from its last observation (OC-SORT) [run time]
    class_aware: false  # match only detections of the track's class [run time]
    class_policy: "majority"  # track class: majority of the matched detections, or the last (one of: majority, last) [run time]
    report_min_hits: 2  # hits before a track is reported (SORT's min_hits: 3) [1, 100] [run time]
    confirmation: "total"  # report_min_hits counts all hits (total) or, as SORT, the current run of consecutive frames (streak, with SORT's first-frames exception) (one of: total, streak) [run time]
    report_max_uncertainty: 0.1  # a coasting track is reported only while the std of its predicted centre is below this many box heights; 0 = off [0.0, 10.0] [run time]
    report_max_coast: 0  # missed frames after which a live track is no longer reported (0 = only tracks updated at this stamp, as SORT; the quality lag is added while the quality stream is live) [0, 1000] [run time]
    report_quality_confirmed: true  # while the quality stream is live, a coasting track it saw in the newest frame it delivered is reported up to report_max_coast, whatever its uncertainty (the late stream confirms the object is there) [run time]
    coast_max_quality_misses: 1  # while the quality stream is live, a coasting track is reported only if the quality stream missed it in at most this many of its newest frames in a row [0, 1000] [run time]
    report_max_quality_misses: 2  # while the quality stream is live, a track it missed in this many of its newest frames in a row, the newest of them a frame where the safety stream detected it, is not reported, even when the safety stream updates it (most likely a false track; where both streams missed it, it was hidden, and a safety detection since says it is back); 0 = off [0, 1000] [run time]
    report_min_visible: 0.8  # with the frame's size known (the safety array's width and height): a track no detection updated at this stamp (coasting, or carried from the late stream) is reported only while at least this share of its predicted box is inside the frame, cut to the frame (a prediction that has left the view is no detection in it; the track lives on); 0 = off, boxes as predicted [0.0, 1.0] [run time]
    camera_motion_compensation: true  # move every track by the camera motion of each frame (when the input gives it) before association, and when late corrections are brought forward (BoT-SORT's CMC) [run time]
    camera_motion_scale: false  # also scale box heights by the camera motion's scale: right where the objects stand in the scene the camera moves through (pedestrians walked past), wrong for vehicles moving with the car, whose size the road's expansion under forward motion says nothing about [run time]
    scene_start_min_score: 0.25  # in a scene's first frame (start, or after a scene change) detections from this score are born and reported at once; 1 = never [0.0, 1.0] [run time]
