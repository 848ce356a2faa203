"""
The quality node's own pipeline, offline: the one code path the graph runs, driven frame by frame without ROS.

:class:`OfflineQualityNode` builds :class:`cadenet_quality.pipeline.QualityPipeline` from quality_node's parameter
file (``cadenet_quality.node_parameters.node_values``: the node's declarations, its installed
``config/quality.yaml``, then overrides) and its detector as the node loads it (``make_quality_detector`` with the
node's model, confidence, IoU, input size and threads), and runs one frame as the node's worker does: the frame's
safety detections and the latched weather the node holds at that frame go in, the published detections come out.
The safety detections come from the safety node's own parameter file the same way (:func:`safety_detector`).

:class:`CachedDetector` wraps a detector with the evaluation's SQLite cache, keyed by the content of the image it is
given and by the detector (weights, confidence, IoU, input size): the node's pipeline over cached detections, so a
configuration of the pipeline runs over DAWN's 514 images of a half in well under a minute once every image
(enhanced frame, tile) it looks at has been seen.

Weather. The node routes by the latched WeatherState it holds when it takes the frame. In a paced graph run
(``bag_player`` with ``pace_topic``) that is the experience stream's estimate of the *previous* frame;
:func:`latched_sequence` turns per-frame labels (ground truth, k-NN, or the messages a graph run recorded) into the
LatchedWeather of each frame, always fresh (offline there is no clock to age it).
"""
from __future__ import annotations

import pathlib
import time
from typing import Mapping, Sequence

from cadenet_common.conditions import SOURCE_KNN
from cadenet_common.detections import Detections
from cadenet_evaluation.dawn.cache import content_hash, EvaluationCache
from cadenet_quality.node_parameters import effective_values, node_values, pipeline_config
from cadenet_quality.pipeline import make_quality_detector, QualityPipeline, QualityResult
from cadenet_quality.wem import LatchedWeather


class CachedDetector:
    """``detect(bgr)`` of ``detector`` through ``cache``, keyed by the image's content and ``detector_id``."""

    def __init__(self, detector, detector_id: str, cache: EvaluationCache):
        self.detector = detector
        self.detector_id = detector_id
        self.cache = cache
        self.image_size = getattr(detector, "image_size", 640)
        self.input_shape = getattr(detector, "input_shape", (self.image_size, self.image_size))
        self.names = getattr(detector, "names", None)
        self.computed = 0
        self.seconds = 0.0

    def scale_for(self, width: int, height: int) -> float:
        """Return the wrapped detector's view scale (see ``Detector.scale_for``)."""
        scale_for = getattr(self.detector, "scale_for", None)
        if scale_for is not None:
            return scale_for(width, height)
        return min(self.input_shape[0] / max(height, 1), self.input_shape[1] / max(width, 1))

    def detect(self, bgr) -> Detections:
        key = f"{content_hash(bgr)}|{self.detector_id}"
        cached = self.cache.get_detections(key)
        if cached is not None:
            return cached[0]
        start = time.perf_counter()
        detections = self.detector.detect(bgr)
        seconds = time.perf_counter() - start
        self.computed += 1
        self.seconds += seconds
        self.cache.put_detections(key, detections, seconds)
        return Detections(detections.boxes, detections.scores, detections.class_ids)  # as a cache hit returns it


def detector_id(detector, confidence: float, iou: float, image_size: int) -> str:
    """Return the cache identity of a detector: its weights and thresholds."""
    return f"{detector.source}|conf={confidence}|iou={iou}|imgsz={image_size}"


def limit_threads(detector, threads: int) -> None:
    """Limit OpenCV, torch and OpenVINO threads as the nodes do (``threads`` 0: library defaults)."""
    if threads > 0:
        import cv2

        cv2.setNumThreads(threads)
        detector.warm_up()
        detector.limit_threads(threads)


def quality_detector(values: Mapping):
    """Return quality_node's detector for its parameter ``values`` (as the node loads it) and its cache id."""
    model = effective_values(values)["quality_model"]
    detector, _ = make_quality_detector(model, values["quality_model_fallback"],
                                        values["allow_download"], values["confidence"], values["detector_iou"],
                                        values["image_size"], values["device"])
    limit_threads(detector, values["threads"])
    return detector, detector_id(detector, values["confidence"], values["detector_iou"], values["image_size"])


def safety_values(path=None, overrides: Mapping | None = None) -> dict:
    """Return safety_node's parameter values from its parameter file (default: the installed one)."""
    from cadenet_common.parameters import values_from_parameter_file
    from cadenet_safety.node_parameters import PARAMETERS

    if path is None:
        from ament_index_python.packages import get_package_share_directory

        path = pathlib.Path(get_package_share_directory("cadenet_safety")) / "config" / "safety.yaml"
    return values_from_parameter_file(path, "safety_node", PARAMETERS, overrides)


def safety_detector(values: Mapping, threads: int = 1):
    """Return the safety node's detector for its parameter ``values`` and its cache id."""
    from cadenet_common.detections import STREAM_SAFETY
    from cadenet_common.detector import Detector
    from cadenet_common.model_files import choose_model

    classes = [c for c in values["classes"] if c >= 0]
    model, _ = choose_model(values["model"], values["model_fallback"])
    detector = Detector(model, confidence=values["confidence"], iou=values["iou"],
                        image_size=values["image_size"], device=values["device"], classes=classes or None,
                        stream=STREAM_SAFETY, allow_download=False)
    limit_threads(detector, threads)
    return detector, detector_id(detector, values["confidence"], values["iou"], values["image_size"]) + \
        (f"|classes={classes}" if classes else "")


class OfflineQualityNode:
    """quality_node's pipeline with its parameters, run frame by frame (see the module doc)."""

    def __init__(self, detector, parameter_file=None, overrides: Mapping | None = None):
        self.values = node_values(parameter_file, overrides)
        self.config = pipeline_config(self.values)
        self.pipeline = QualityPipeline(detector, self.config, clock=lambda: 0.0,
                                        detector_size=self.values["image_size"])

    def process(self, bgr, safety: Detections | None, latched: LatchedWeather | None) -> QualityResult:
        """Return the node's result for one frame: ``safety`` of the same frame, the weather the node holds."""
        return self.pipeline.process(bgr, safety, latched, now=0.0)


def latched_from_label(label: str | None, source: int = SOURCE_KNN, recommended_filter: str = "",
                       filter_parameters: Mapping | None = None) -> LatchedWeather | None:
    """Return the latched weather a label stands for (always fresh offline), None for no label."""
    if not label:
        return None
    return LatchedWeather(condition=label, received_at=0.0, source=source, recommended_filter=recommended_filter,
                          filter_parameters=dict(filter_parameters or {}))


def latched_sequence(labels: Sequence, previous_frame: bool = True) -> list[LatchedWeather | None]:
    """
    Return the latched weather the node holds at each frame, from per-frame estimates.

    ``labels[i]`` is the estimate made from frame ``i`` (a label, a LatchedWeather or None); with ``previous_frame``
    (a paced graph: the experience stream describes frame ``i`` while the quality stream works on it) frame ``i``
    gets frame ``i - 1``'s, the first frame none; the latest estimate stays latched over frames without one.
    """
    out, held = [], None
    for label in labels:
        current = label if isinstance(label, LatchedWeather) or label is None else latched_from_label(label)
        if previous_frame:
            out.append(held)
            held = current if current is not None else held
        else:
            held = current if current is not None else held
            out.append(held)
    return out
