# quality_node: the paper's Thread Q (WEM -> PEE -> CAPE -> re-detection -> EG-NMS), newest frame only.
# Every parameter the node declares, at its default; the paper's constants keep the paper's values.
quality_node:
  ros__parameters:
    # --- topics
    camera_topic: /camera/image_raw         # input sensor_msgs/Image topic
    safety_topic: /cadenet/safety/detections  # safety detections (DetectionArray) of the same frames
    weather_topic: /cadenet/weather         # latched WeatherState of the experience stream
    detections_topic: /cadenet/quality/detections  # output: fused DetectionArray (best effort)
    feedback_topic: /cadenet/quality/feedback  # output: QualityFeedback for the experience stream
    timings_topic: /cadenet/quality/timings  # output: StageTimings per frame
    # --- quality detector (paper: YOLOv11m, confidence 0.25)
    quality_model: yolo11m                  # quality detector: a path or a name resolved in $CADENET_MODEL_DIR, ../shared/models, then the Ultralytics download (paper: YOLOv11m)
    quality_model_fallback: yolo11n         # used when quality_model's weights cannot be had (offline: the YOLO11n in ../shared/models); empty = no fallback
    allow_download: true                    # try the Ultralytics download of quality_model (fails in ~5 s offline)
    confidence: 0.25                        # quality detector confidence threshold (paper: 0.25)
    detector_iou: 0.45                      # the quality detector's own NMS IoU
    image_size: 640                         # detector input px (the offline OpenVINO model is fixed at 640)
    device: cpu                             # inference device for .pt models: cpu, cuda:0, ...
    warm_up: true                           # one inference at start (also needed to set the OpenVINO thread count early)
    threads: 1                              # CPU threads for OpenCV, torch and OpenVINO (0 = library defaults)
    nice: 5                                 # process niceness at start: the safety stream gets the CPU first
    # --- WEM (paper section 3, Module 1); thresholds on LAB L / HSV S scaled 0-255
    top2_threshold: 0.15                    # paper: below this top-2 spread take the experience stream's latched label
    weather_max_age_s: 2.0                  # a latched weather received longer ago than this (s, node clock) is ignored
    fog_sigma_l: 35.0                       # paper fog rule: sigma_L < 35 (LAB L, 0-255) ...
    fog_rho_e: 0.1                          # ... and Canny edge density rho_e < 0.1
    rain_r_v: 3.0                           # paper rain rule: vertical-edge ratio r_v > 3.0 ...
    rain_mu_s: 60.0                         # ... and HSV S mean mu_S < 60
    haze_mu_s: 40.0                         # paper haze rule (-> fog): mu_S < 40 ...
    haze_sigma_l: 45.0                      # ... and sigma_L < 45
    sand_b_star: 10.0                       # fallback (no rule fired): sand if mean LAB b* offset > this, else snow (ours; the paper names no sand/snow rule)
    include_clear: false                    # let WEM answer 'clear' (off: the paper's four classes)
    wem_temperature: 0.1                    # softmax temperature on the relative rule margins
    analysis_width: 320                     # px the WEM features are computed at (0 = full frame)
    canny_low: 100.0                        # Canny low threshold of the WEM edge features
    canny_high: 200.0                       # Canny high threshold
    # --- PEE (Module 2)
    patch: 16                               # paper: PEE patch size, px
    bins: 16                                # paper: PEE histogram bins
    reliability_mode: normalised_entropy    # normalised_entropy: R = H/log2(bins), high on texture (the paper's text); paper_formula: the literal R = 1 - H/log2(bins)
    # --- CAPE (Module 3) switches
    guided_filter: true                     # refine the DCP transmission with a guided filter
    brightness_gate: true                   # night fog (low mean L) gets CLAHE instead of DCP
    honour_recommendation: true             # run the experience stream's recommended filter and parameters when it is fresh and for the same condition
    # --- EG-NMS (Module 4)
    nms_iou: 0.45                           # paper: EG-NMS IoU
    score_floor: 0.17                       # drop weighted scores below this before EG-NMS (paper: none, 0; 0.17 chosen by evaluate_dawn on DAWN's even half)
    cape_routing: tuned                     # condition -> filter: default = the paper's, tuned = cape.TUNED_ROUTING (evaluate_dawn --tune)
    enhancement_selection: choice           # none | gate (publish the enhanced frame's detections only if they gain confidence) | choice (better of two filters, one more inference)
    # --- proxy quality signal (QualityFeedback.confidence_delta)
    proxy_match_iou: 0.5                    # IoU making an original and an enhanced detection one object for the confidence delta
    redetect_original: false                # proxy from the quality detector on the original frame too (one more inference) instead of the safety detections
    # --- frame handling
    safety_wait_s: 0.5                      # wait for the frame's safety detections until this long after the frame arrived (s), then fuse without them
    safety_cache_size: 64                   # safety detection messages kept by stamp
    diagnostics_period: 1.0                 # s between /diagnostics messages
