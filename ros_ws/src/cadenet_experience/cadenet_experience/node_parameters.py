"""experience_node's parameter declarations, ROS-free: the one source of its parameters, its YAML and README table."""
from __future__ import annotations

from cadenet_common.conditions import SOURCE_CLIP, SOURCE_GROUND_TRUTH
from cadenet_common.parameters import ParameterSpec
from cadenet_common.ros import topics
from cadenet_common.supervision import AUTOSTART
from cadenet_experience.clip_weather import DEFAULT_MODEL, DEFAULT_PRETRAINED, DEFAULT_PROMPTS, parse_prompts
from cadenet_experience.descriptor import DEFAULT_DESCRIPTOR, DESCRIPTORS
from cadenet_experience.embedding import BACKBONES, DEFAULT_BACKBONE, DEFAULT_INPUT_SIZE
from cadenet_experience.experience import WEATHER_SOURCES
from cadenet_experience.knn import DEFAULT_GAIN, DEFAULT_K, DEFAULT_TEMPERATURE, DEFAULT_WEATHER_K
from cadenet_experience.sed import DEFAULT_MAX_ENTRIES, SYNCHRONOUS_MODES
from cadenet_experience.weather_classifier import WEIGHTS_SUFFIX

PARAMETERS = [
    ParameterSpec("camera_topic", topics.CAMERA, "input sensor_msgs/Image topic (best effort, depth 1)"),
    topics.CAMERA_TRANSPORT,
    ParameterSpec("feedback_topic", topics.QUALITY_FEEDBACK, "input cadenet_msgs/QualityFeedback (reliable)"),
    ParameterSpec("weather_topic", topics.WEATHER, "output cadenet_msgs/WeatherState (latched)"),
    ParameterSpec("sed_path", "", "SED SQLite file; empty = $CADENET_SED, else ~/.cadenet/sed.sqlite3"),
    ParameterSpec("max_entries", DEFAULT_MAX_ENTRIES, "SED cap; beyond it the oldest entry of the most "
                  "populated condition is evicted (RAM ~4 B x descriptor dimension + ~0.5 kB per entry: "
                  "~3 kB at the default 661-d)", range=(1, 10_000_000)),
    ParameterSpec("sed_synchronous", "FULL", "SQLite synchronous mode in WAL: FULL survives power loss, NORMAL "
                  "only process crashes", choices=SYNCHRONOUS_MODES),
    ParameterSpec("backbone", DEFAULT_BACKBONE, "scene embedding network (paper: resnet50; offline default "
                  "efficientnet_lite0)", choices=BACKBONES),
    ParameterSpec("descriptor", DEFAULT_DESCRIPTOR, "scene descriptor stored in the SED and compared by the k-NN: "
                  "weather (intermediate-stage means + physical features, best on DAWN), multiblock (stage means), "
                  "embedding (the penultimate layer, paper M6b) or physics (37 physical features, no network); "
                  "SED rows of another descriptor are kept but ignored", choices=tuple(DESCRIPTORS)),
    ParameterSpec("embedding_weights", "", "backbone weights file; empty = the package's (efficientnet_lite0) "
                  "or $CADENET_MODEL_DIR / ../shared/models / the torchvision download (resnet50)"),
    ParameterSpec("input_size", DEFAULT_INPUT_SIZE, "px; the frame is resized to input_size x input_size",
                  range=(32, 1024)),
    ParameterSpec("k", DEFAULT_K, "nearest SED entries for the recommendation rec* (paper: 5)", range=(1, 1000),
                  dynamic=True),
    ParameterSpec("weather_k", DEFAULT_WEATHER_K, "nearest trusted SED entries voting on the weather",
                  range=(1, 1000), dynamic=True),
    ParameterSpec("weather_temperature", DEFAULT_TEMPERATURE, "softmax temperature of the similarity-weighted "
                  "weather vote", range=(1e-4, 100.0), dynamic=True),
    ParameterSpec("recommendation_gain", DEFAULT_GAIN, "score = sim * exp(gain * delta_F1) (paper: 2)",
                  range=(0.0, 100.0), dynamic=True),
    ParameterSpec("weather_vote_sources", [SOURCE_CLIP, SOURCE_GROUND_TRUTH], "WeatherState.SOURCE_* whose SED "
                  "labels may vote on the weather (default CLIP and ground truth: the stream never votes with "
                  "its own or the heuristic's past guesses); [-1] = all"),
    ParameterSpec("weather_conditions", [""], "conditions reported by the k-NN vote; [''] = those in the SED"),
    ParameterSpec("weather_source", "auto", "auto: the weather classifier when loaded, else CLIP when loaded, else "
                  "the k-NN vote; or force classifier / clip / knn", choices=WEATHER_SOURCES, dynamic=True),
    ParameterSpec("classifier_enabled", True, "load the weather classifier (seed_sed trains it on labelled scenes)"),
    ParameterSpec("weather_classifier", "", "weather classifier weights (.safetensors written by seed_sed); empty "
                  f"= beside the SED: <sed_path stem>{WEIGHTS_SUFFIX}"),
    ParameterSpec("clip_enabled", True, "try to load CLIP at start (on a background thread)"),
    ParameterSpec("clip_model", DEFAULT_MODEL, "open_clip model name (ViT-B-32-quickgelu for OpenAI files)"),
    ParameterSpec("clip_pretrained", DEFAULT_PRETRAINED, "open_clip pretrained tag (download or HF cache)"),
    ParameterSpec("clip_weights", "", "CLIP checkpoint file; wins over clip_pretrained"),
    ParameterSpec("clip_prompts", list(DEFAULT_PROMPTS), "'condition: prompt' strings; a new condition is a "
                  "new prompt"),
    ParameterSpec("nice", 19, "process niceness to reach once the models are loaded (19 = lowest priority)",
                  range=(0, 19)),
    ParameterSpec("torch_threads", 1, "CPU threads of the embedding network, the classifier and CLIP",
                  range=(1, 64)),
    ParameterSpec("min_interval", 0.0, "s; process at most one frame per interval (0 = whenever idle)",
                  range=(0.0, 3600.0), dynamic=True),
    ParameterSpec("cpu_share", 0.1, "at most this share of a core on frames: after a frame that used c CPU s the "
                  "next waits c * (1 / cpu_share - 1) s (1 = whenever idle; frames meanwhile are counted as "
                  "frames_skipped). The weather changes over minutes, and at nice 19 this stream still took 40 % of a "
                  "core, the quality stream's time, on a busy 2-core machine",
                  range=(0.01, 1.0), dynamic=True),
    ParameterSpec("cache_size", 64, "recent frames (small copies) and embeddings kept for feedback matching",
                  range=(1, 10_000)),
    ParameterSpec("append_feedback", True, "append quality feedback to the SED", dynamic=True),
    ParameterSpec("diagnostics_period", 1.0, "s between /diagnostics messages", range=(0.05, 60.0)),
    AUTOSTART,
]


def validate_values(values: dict) -> None:
    """Refuse a parameter set whose values are valid one by one but not together (raises ValueError)."""
    if values["clip_enabled"]:
        parse_prompts(values["clip_prompts"])  # a malformed prompt is a bad parameter: fail at start, say which
