# experience_node: the paper's Thread E.
# Every parameter the node declares, with its default. Generated from the node's declarations by
# tools/render_parameters.py: edit those, then rerun it. [run time]: may be changed on the running
# node (ros2 param set); every other parameter is read-only once the node runs.
/**/experience_node:  # any namespace (cadenet_launch --namespace)
  ros__parameters:
    camera_topic: "camera/image_raw"  # input sensor_msgs/Image topic (best effort, depth 1)
    camera_transport: "raw"  # camera input: raw (sensor_msgs/Image on camera_topic) or compressed (sensor_msgs/CompressedImage, JPEG or PNG, on camera_topic/compressed, image_transport's naming) (one of: raw, compressed)
    feedback_topic: "cadenet/quality/feedback"  # input cadenet_msgs/QualityFeedback (reliable)
    weather_topic: "cadenet/weather"  # output cadenet_msgs/WeatherState (latched)
    sed_path: ""  # SED SQLite file; empty = $CADENET_SED, else ~/.cadenet/sed.sqlite3
    max_entries: 100000  # SED cap; beyond it the oldest entry of the most populated condition is evicted (RAM ~4 B x descriptor dimension + ~0.5 kB per entry: ~3 kB at the default 661-d) [1, 10000000]
    sed_synchronous: "FULL"  # SQLite synchronous mode in WAL: FULL survives power loss, NORMAL only process crashes (one of: NORMAL, FULL)
    backbone: "efficientnet_lite0"  # scene embedding network (paper: resnet50; offline default efficientnet_lite0) (one of: efficientnet_lite0, resnet50)
    descriptor: "weather"  # scene descriptor stored in the SED and compared by the k-NN: weather (intermediate-stage means + physical features, best on DAWN), multiblock (stage means), embedding (the penultimate layer, paper M6b) or physics (37 physical features, no network); SED rows of another descriptor are kept but ignored (one of: weather, multiblock, embedding, physics)
    embedding_weights: ""  # backbone weights file; empty = the package's (efficientnet_lite0) or $CADENET_MODEL_DIR / ../shared/models / the torchvision download (resnet50)
    input_size: 224  # px; the frame is resized to input_size x input_size [32, 1024]
    k: 5  # nearest SED entries for the recommendation rec* (paper: 5) [1, 1000] [run time]
    weather_k: 20  # nearest trusted SED entries voting on the weather [1, 1000] [run time]
    weather_temperature: 0.05  # softmax temperature of the similarity-weighted weather vote [0.0001, 100.0] [run time]
    recommendation_gain: 2.0  # score = sim * exp(gain * delta_F1) (paper: 2) [0.0, 100.0] [run time]
    weather_vote_sources: [1, 3]  # WeatherState.SOURCE_* whose SED labels may vote on the weather (default CLIP and ground truth: the stream never votes with its own or the heuristic's past guesses); [-1] = all
    weather_conditions: [""]  # conditions reported by the k-NN vote; [''] = those in the SED
    weather_source: "auto"  # auto: the weather classifier when loaded, else CLIP when loaded, else the k-NN vote; or force classifier / clip / knn (one of: auto, classifier, clip, knn) [run time]
    classifier_enabled: true  # load the weather classifier (seed_sed trains it on labelled scenes)
    weather_classifier: ""  # weather classifier weights (.safetensors written by seed_sed); empty = beside the SED: <sed_path stem>.weather.safetensors
    clip_enabled: true  # try to load CLIP at start (on a background thread)
    clip_model: "ViT-B-32"  # open_clip model name (ViT-B-32-quickgelu for OpenAI files)
    clip_pretrained: "openai"  # open_clip pretrained tag (download or HF cache)
    clip_weights: ""  # CLIP checkpoint file; wins over clip_pretrained
    clip_prompts: ["fog: a photo of a road in dense fog", "fog: a hazy, misty street with low visibility", "rain: a photo of a road in heavy rain", "rain: a wet street seen through a rainy windshield", "sand: a photo of a road in a sandstorm", "sand: a dusty road under an orange sky full of sand", "snow: a photo of a road in a snowstorm", "snow: a snowy street covered in snow", "clear: a photo of a road on a clear sunny day"]  # 'condition: prompt' strings; a new condition is a new prompt
    nice: 19  # process niceness to reach once the models are loaded (19 = lowest priority) [0, 19]
    torch_threads: 1  # CPU threads of the embedding network, the classifier and CLIP [1, 64]
    min_interval: 0.0  # s; process at most one frame per interval (0 = whenever idle) [0.0, 3600.0] [run time]
    cpu_share: 0.1  # at most this share of a core on frames: after a frame that used c CPU s the next waits c * (1 / cpu_share - 1) s (1 = whenever idle; frames meanwhile are counted as frames_skipped). The weather changes over minutes, and at nice 19 this stream still took 40 % of a core, the quality stream's time, on a busy 2-core machine [0.01, 1.0] [run time]
    cache_size: 64  # recent frames (small copies) and embeddings kept for feedback matching [1, 10000]
    append_feedback: true  # append quality feedback to the SED [run time]
    diagnostics_period: 1.0  # s between /diagnostics messages [0.05, 60.0]
    autostart: true  # a managed (lifecycle) node: configure (load the models) and activate (subscribe, publish) by itself at start, as a plain node; false: start unconfigured and wait for a lifecycle manager's transitions (lifecycle_msgs/srv/ChangeState on <node>/change_state)
