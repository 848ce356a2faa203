# quality_node: the paper's Thread Q as a ROS 2 node, a thin adapter around QualityPipeline.
# Every parameter the node declares, with its default. Generated from the node's declarations by
# tools/render_parameters.py: edit those, then rerun it. [run time]: may be changed on the running
# node (ros2 param set); every other parameter is read-only once the node runs.
/**/quality_node:  # any namespace (cadenet_launch --namespace)
  ros__parameters:
    camera_topic: "camera/image_raw"  # input sensor_msgs/Image topic
    camera_transport: "raw"  # camera input: raw (sensor_msgs/Image on camera_topic) or compressed (sensor_msgs/CompressedImage, JPEG or PNG, on camera_topic/compressed, image_transport's naming) (one of: raw, compressed)
    safety_topic: "cadenet/safety/detections"  # safety detections (DetectionArray) of the same frames
    weather_topic: "cadenet/weather"  # latched WeatherState of the experience stream
    detections_topic: "cadenet/quality/detections"  # output: fused DetectionArray (best effort)
    feedback_topic: "cadenet/quality/feedback"  # output: QualityFeedback for the experience stream
    timings_topic: "cadenet/quality/timings"  # output: StageTimings per frame
    quality_model: "yolo11m"  # quality detector: a path or a name resolved in $CADENET_MODEL_DIR, ../shared/models, then the Ultralytics download (paper: YOLOv11m)
    quality_model_fallback: "yolo11n_640x384,yolo11n_640x448,yolo11n_640x512,yolo11n"  # used when quality_model's weights cannot be had (offline: the YOLO11n in ../shared/models, at the frames' and tiles' own aspects where `make models` made them: 16:9 tiles with no padding cut the tiles' time by a third; the even half's choice on moving clips); empty = no fallback
    single_view_model: ""  # a model (e.g. yolo11n_960x544 from `make models`): where quality_model (a name) has no local weights and this one has, the quality stream detects the enhanced frame once with it instead of quality_model_fallback on the frame and its tiles (tile_rows and tile_cols are then 0); empty (the default: the even half's pick, 960x544, missed the held-out recall goal) = quality_model, else its fallback, with the tiles
    allow_download: true  # try the Ultralytics download of quality_model (fails in ~5 s offline)
    confidence: 0.1  # quality detector confidence threshold (paper: 0.25); low, so that agreement between views can decide (the fusion's view_min_score and quality_min_score choose what is published) [0.0, 1.0] [run time]
    detector_iou: 0.45  # the quality detector's own NMS IoU [0.0, 1.0] [run time]
    image_size: 640  # detector input px of models of any input size (.pt); an OpenVINO IR runs at its own static shape [32, 4096]
    device: "cpu"  # inference device for .pt models: cpu, cuda:0, ...
    compiled_model_cache: "~/.cache/cadenet/openvino"  # folder where OpenVINO keeps the compiled detector, so that a start or restart imports it instead of compiling (a third of the time per model); created if missing, not used (said in the log) where it cannot be; empty = compile at every start
    warm_up: true  # one inference at start (also needed to set the OpenVINO thread count early)
    autostart: true  # a managed (lifecycle) node: configure (load the models) and activate (subscribe, publish) by itself at start, as a plain node; false: start unconfigured and wait for a lifecycle manager's transitions (lifecycle_msgs/srv/ChangeState on <node>/change_state)
    threads: 1  # CPU threads for OpenCV, torch and OpenVINO, per detector (0 = library defaults) [0, 256]
    detector_workers: 2  # detectors that can take a frame's views (enhanced frame, tiles) at once, one thread each, at most one per CPU the process may use: the launcher lets the quality stream onto the real-time safety stream's core, in that stream's idle time; the extra ones load once the first frame is out (1 = one detector) [1, 16]
    view_detection: "auto"  # how a frame's views are detected with several detectors: auto (the faster way, measured as wall time per view, the other tried every 20th frame: at 10 fps the second core pays, at 30 fps the safety stream keeps it busy), parallel or sequential (one of: auto, parallel, sequential)
    nice: 5  # process niceness (its threads' and, leading its own session, its autogroup's) to reach once its first frame is out: the safety stream gets the CPU first, and a restarted stream is back before it steps aside (0 = as started) [0, 19]
    fog_sigma_l: 35.0  # paper fog rule: sigma_L < 35 (LAB L, 0-255) ... [1e-06, 255.0] [run time]
    fog_rho_e: 0.1  # ... and Canny edge density rho_e < 0.1 [1e-06, 1.0] [run time]
    rain_r_v: 3.0  # paper rain rule: vertical-edge ratio r_v > 3.0 ... [1e-06, 1000000.0] [run time]
    rain_mu_s: 60.0  # ... and HSV S mean mu_S < 60 [1e-06, 255.0] [run time]
    haze_mu_s: 40.0  # paper haze rule (-> fog): mu_S < 40 ... [1e-06, 255.0] [run time]
    haze_sigma_l: 45.0  # ... and sigma_L < 45 [1e-06, 255.0] [run time]
    sand_b_star: 10.0  # fallback (no rule fired): sand if mean LAB b* offset > this, else snow (ours; the paper names no sand/snow rule) [1e-06, 127.0] [run time]
    include_clear: false  # let WEM answer 'clear' (off: the paper's four classes) [run time]
    wem_temperature: 0.1  # softmax temperature on the relative rule margins [1e-06, 100.0] [run time]
    analysis_width: 320  # px the WEM features are computed at (0 = full frame; DAWN accuracy 39.3 % at 320, 39.6 % full) [0, 100000] [run time]
    canny_low: 100.0  # Canny low threshold of the WEM edge features [0.0, 10000.0] [run time]
    canny_high: 200.0  # Canny high threshold (above canny_low) [0.0, 10000.0] [run time]
    weather_priority: "latched"  # latched: route by the experience stream's latched label whenever it is fresh, by WEM otherwise (ours; the latched label is about twice as accurate on DAWN); wem: the paper's rule, WEM unless its top-2 spread is under top2_threshold (one of: latched, wem) [run time]
    top2_threshold: 0.15  # paper: below this top-2 spread take the experience stream's latched label [0.0, 1.01] [run time]
    weather_max_age_s: 30.0  # a latched weather received longer ago than this (s, node clock) is ignored: the experience stream has stopped (the weather itself changes over minutes) [0.0, 1000000.0] [run time]
    patch: 16  # paper: PEE patch size, px [1, 1024] [run time]
    bins: 16  # paper: PEE histogram bins [2, 256] [run time]
    reliability_mode: "normalised_entropy"  # normalised_entropy: R = H/log2(bins), high on texture (the paper's text); paper_formula: the literal R = 1 - H/log2(bins) (one of: normalised_entropy, paper_formula) [run time]
    guided_filter: true  # refine the DCP transmission with a guided filter [run time]
    brightness_gate: true  # night fog (low mean L) gets CLAHE instead of DCP [run time]
    honour_recommendation: false  # run the experience stream's recommended filter and parameters (the paper's rec*) when it is fresh and for the same condition; off: it overrides the routing chosen on the tuning half, and its gain cannot be measured there (the database is that half) [run time]
    nms_iou: 0.45  # paper: EG-NMS IoU [0.0, 1.0] [run time]
    score_floor: 0.17  # drop weighted scores below this before EG-NMS (the paper has none: 0; 0.17 chosen by evaluate_dawn on DAWN's even half) [0.0, 1.0] [run time]
    cape_routing: "tuned"  # condition -> filter table: default = the paper's (fog DCP, rain derain, sand/snow CLAHE), tuned = cape.TUNED_ROUTING (one of: default, tuned, clahe) [run time]
    enhancement_selection: "none"  # none: always publish the enhanced frame's detections; gate: only if their confidence delta over the original frame is > 0; choice: the better of the routed and the alternative filter by that delta (one more inference) (one of: none, gate, choice) [run time]
    proxy_match_iou: 0.5  # IoU making an original and an enhanced detection one object for the confidence delta [0.0, 1.0] [run time]
    redetect_original: false  # proxy from the quality detector on the original frame too (one more inference) instead of the safety detections; with fusion wbf it is one more view [run time]
    proxy_min_score: 0.25  # the proxy quality signal and the selection compare the detections at or above this confidence (the safety stream's threshold) [0.0, 1.0] [run time]
    tile_rows: 2  # rows of overlapping tiles re-detected at a larger scale (0 = no tiles; one row is centred on the frame: the horizon band) [0, 8] [run time]
    tile_cols: 2  # columns of tiles (0 = no tiles) [0, 8] [run time]
    tile_fraction: 0.6  # tile side as a fraction of the frame side [0.05, 1.0] [run time]
    tile_source: "enhanced"  # the frame the tiles are cut from (one of: enhanced, original) [run time]
    tiles_per_inference: 1  # tiles packed side by side into one detector input (2: half the inferences, each tile seen at a smaller scale) [1, 4] [run time]
    fusion: "wbf"  # wbf: weighted box fusion of the safety detections and every quality view (ours); egnms: the paper's EG-NMS; nms: class-aware NMS union at nms_iou; none: the quality detections alone (one of: wbf, egnms, nms, none) [run time]
    wbf_iou: 0.5  # wbf: IoU joining a box to a cluster of the same class [0.0, 1.0] [run time]
    view_min_score: 0.1  # quality-view boxes below this confidence are ignored (every fusion) [0.0, 1.0] [run time]
    weight_safety: 0.5  # wbf: weight of the safety detections (below the quality views': the safety stream reports only boxes of conf >= 0.25, so its silence is weaker evidence) [0.0, 100.0] [run time]
    weight_enhanced: 1.0  # wbf: weight of the enhanced full frame's detections [0.0, 100.0] [run time]
    weight_tiles: 1.0  # wbf: weight of each tile's detections [0.0, 100.0] [run time]
    weight_original: 1.0  # wbf: weight of the original frame re-detected (redetect_original) [0.0, 100.0] [run time]
    small_object_px: 48.0  # wbf: a view counts against a box only in proportion to the box's height at that view's scale up to this many detector px (0 = always fully) [0.0, 10000.0] [run time]
    tile_edge_margin: 2.0  # wbf: tile boxes within this many px of an inner tile edge are cut off and dropped [0.0, 1000.0] [run time]
    containment: 0.7  # wbf: a tile-only box this much inside a larger full-frame box is a part of it and dropped (intersection over its own area; 1 = off) [0.0, 1.0] [run time]
    quality_min_score: 0.21  # wbf: fused score a box without a safety detection needs [0.0, 1.0] [run time]
    safety_min_score: 0.2  # wbf: fused score a safety detection needs to be kept (0 = every safety detection is kept; an unconfirmed one scores its confidence times weight_safety over every view's weight) [0.0, 1.0] [run time]
    safety_wait_s: 0.5  # wait for the frame's safety detections until this long after the frame arrived (s), then fuse without them [0.0, 60.0] [run time]
    safety_cache_size: 64  # safety detection messages kept by stamp [1, 100000]
    diagnostics_period: 1.0  # s between /diagnostics messages [0.05, 60.0]
