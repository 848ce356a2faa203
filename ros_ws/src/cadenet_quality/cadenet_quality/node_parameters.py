"""
quality_node's parameter declarations, ROS-free: the one source of the node's parameters, its YAML and README table.

``PARAMETERS`` are the node's own (topics, the detector, threads) plus the pipeline's configuration
(:class:`cadenet_quality.pipeline.QualityConfig`, WEM, PEE, CAPE, tiles, the fusion) plus the frame
handling. :func:`node_values` reads a parameter file (default: the node's installed
``config/quality.yaml``) as the node would, so an offline evaluation runs exactly the configuration
the node runs: :func:`pipeline_config` of those values is the node's :class:`QualityConfig`.
"""
from __future__ import annotations

import pathlib
from typing import Mapping

from cadenet_common.detector import COMPILED_MODEL_CACHE
from cadenet_common.model_files import SHAPED_YOLO11N
from cadenet_common.parameters import config_from_values, config_parameters, ParameterSpec, \
    values_from_parameter_file
from cadenet_common.ros import topics
from cadenet_common.supervision import AUTOSTART
from cadenet_quality.pipeline import QualityConfig

NODE_NAME = "quality_node"

NODE_PARAMETERS = [
    # topics (relative: in the node's namespace)
    ParameterSpec("camera_topic", topics.CAMERA, "input sensor_msgs/Image topic"),
    topics.CAMERA_TRANSPORT,
    ParameterSpec("safety_topic", topics.SAFETY_DETECTIONS, "safety detections (DetectionArray) of the same frames"),
    ParameterSpec("weather_topic", topics.WEATHER, "latched WeatherState of the experience stream"),
    ParameterSpec("detections_topic", topics.QUALITY_DETECTIONS, "output: fused DetectionArray (best effort)"),
    ParameterSpec("feedback_topic", topics.QUALITY_FEEDBACK, "output: QualityFeedback for the experience stream"),
    ParameterSpec("timings_topic", topics.QUALITY_TIMINGS, "output: StageTimings per frame"),
    # the quality detector (paper: YOLOv11m, conf 0.25)
    ParameterSpec("quality_model", "yolo11m", "quality detector: a path or a name resolved in $CADENET_MODEL_DIR, "
                  "../shared/models, then the Ultralytics download (paper: YOLOv11m)"),
    ParameterSpec("quality_model_fallback", SHAPED_YOLO11N, "used when quality_model's weights cannot be had "
                  "(offline: the YOLO11n in ../shared/models, at the frames' and tiles' own aspects where "
                  "`make models` made them: 16:9 tiles with no padding cut the tiles' time by a third; the even "
                  "half's choice on moving clips); empty = no fallback"),
    ParameterSpec("single_view_model", "", "a model (e.g. yolo11n_960x544 from `make models`): where quality_model (a "
                  "name) has no local weights and this one has, the quality stream detects the enhanced frame once "
                  "with it instead of quality_model_fallback on the frame and its tiles (tile_rows and tile_cols are "
                  "then 0); empty (the default: the even half's pick, 960x544, missed the held-out recall goal) = "
                  "quality_model, else its fallback, with the tiles"),
    ParameterSpec("allow_download", True, "try the Ultralytics download of quality_model (fails in ~5 s offline)"),
    ParameterSpec("confidence", 0.1, "quality detector confidence threshold (paper: 0.25); low, so that agreement "
                  "between views can decide (the fusion's view_min_score and quality_min_score choose what is "
                  "published)", range=(0.0, 1.0), dynamic=True),
    ParameterSpec("detector_iou", 0.45, "the quality detector's own NMS IoU", range=(0.0, 1.0), dynamic=True),
    ParameterSpec("image_size", 640, "detector input px of models of any input size (.pt); an OpenVINO IR runs at "
                  "its own static shape",
                  range=(32, 4096)),
    ParameterSpec("device", "cpu", "inference device for .pt models: cpu, cuda:0, ..."),
    COMPILED_MODEL_CACHE,
    ParameterSpec("warm_up", True, "one inference at start (also needed to set the OpenVINO thread count early)"),
    AUTOSTART,
    ParameterSpec("threads", 1, "CPU threads for OpenCV, torch and OpenVINO, per detector (0 = library defaults)",
                  range=(0, 256)),
    ParameterSpec("detector_workers", 2, "detectors that can take a frame's views (enhanced frame, tiles) at once, "
                  "one thread each, at most one per CPU the process may use: the launcher lets the quality stream "
                  "onto the real-time safety stream's core, in that stream's idle time; the extra ones load once "
                  "the first frame is out (1 = one detector)", range=(1, 16)),
    ParameterSpec("view_detection", "auto", "how a frame's views are detected with several detectors: auto (the "
                  "faster way, measured as wall time per view, the other tried every 20th frame: at 10 fps the "
                  "second core pays, at 30 fps the safety stream keeps it busy), parallel or sequential",
                  choices=("auto", "parallel", "sequential")),
    ParameterSpec("nice", 5, "process niceness (its threads' and, leading its own session, its autogroup's) to reach "
                  "once its first frame is out: the safety stream gets the CPU first, and a restarted stream is back "
                  "before it steps aside (0 = as started)", range=(0, 19)),
]
FRAME_PARAMETERS = [
    ParameterSpec("safety_wait_s", 0.5, "wait for the frame's safety detections until this long after the "
                  "frame arrived (s), then fuse without them", range=(0.0, 60.0), dynamic=True),
    ParameterSpec("safety_cache_size", 64, "safety detection messages kept by stamp", range=(1, 100000)),
    ParameterSpec("diagnostics_period", 1.0, "s between /diagnostics messages", range=(0.05, 60.0)),
]
# WEM, PEE, CAPE, EG-NMS and the selection: the pipeline's own configuration is the one source.
PARAMETERS = NODE_PARAMETERS + config_parameters(QualityConfig) + FRAME_PARAMETERS


def effective_values(values: Mapping) -> dict:
    """
    Return the parameter values the quality stream runs with: the single view in place of the tiles where it applies.

    ``single_view_model`` applies when it is set and has local weights and ``quality_model`` is a model name (not a
    path: a file asked for is never replaced) without local weights: then it is the quality model and there are no
    tiles (``tile_rows`` 0). Everything else as given.
    """
    from cadenet_common.model_files import is_path, resolve_local_model

    values = dict(values)
    single, model = str(values.get("single_view_model") or ""), str(values["quality_model"])
    if single and not is_path(model) and resolve_local_model(model) is None and resolve_local_model(single) is not None:
        values.update(quality_model=single, tile_rows=0)
    return values


def pipeline_config(values) -> QualityConfig:
    """Return the QualityConfig of the node's parameter values (raises ValueError on inconsistent values)."""
    return config_from_values(QualityConfig, effective_values(values))


def default_parameter_file() -> pathlib.Path:
    """Return the node's installed parameter file (``share/cadenet_quality/config/quality.yaml``), else the source's."""
    try:
        from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

        try:
            installed = pathlib.Path(get_package_share_directory("cadenet_quality")) / "config" / "quality.yaml"
            if installed.is_file():
                return installed
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    return pathlib.Path(__file__).resolve().parents[1] / "config" / "quality.yaml"


def node_values(path=None, overrides: Mapping | None = None) -> dict:
    """Return every parameter value quality_node runs with from ``path`` (default: its own file) and ``overrides``."""
    values = values_from_parameter_file(path or default_parameter_file(), NODE_NAME, PARAMETERS, overrides)
    pipeline_config(values)  # the node's own validation: an inconsistent combination is refused here too
    return values
