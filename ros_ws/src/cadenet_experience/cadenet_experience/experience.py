"""
The experience stream on one frame, ROS-free: embed, query the SED, (CLIP), learn from feedback.

:class:`ExperienceStream` is what the node runs; it holds the embedder, the SED and optionally
the CLIP classifier, plus two small stamp-keyed caches of the most recent frames:
- their embeddings (each frame the stream processed), and
- the frames themselves at the embedder's input size (every frame offered, 150 kB each at 224 px).

Feedback from the quality stream names its frame by header stamp. The stream takes the
embedding it computed for that frame; if it skipped that frame (it only takes the newest frame
when idle), it embeds the cached small copy then ("lazy", the same vector: embedding resizes to
that size anyway); if the frame has left both caches the feedback is counted as unmatched and
dropped (it cannot be embedded any more).

Weather: ``weather_source`` "auto" publishes the weather classifier's estimate when one is loaded
(cadenet_experience.weather_classifier, trained by seed_sed on labelled scenes), else CLIP's when
CLIP is loaded, else the k-NN vote; "classifier" / "clip" / "knn" force one. Where the classifier's
metadata carries a ``knn_weight`` w (chosen by seed_sed's cross-validation on its training images),
its estimate is mixed with the k-NN vote, (1 - w) * classifier + w * k-NN, and published as the
classifier's (``result.classifier`` keeps the classifier alone). rec* always comes from the k-NN
(the paper's M6c). Without any estimate (empty SED, no classifier, no CLIP) :meth:`process`
returns ``estimate=None``: the node then publishes nothing rather than a guess.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
import math
import threading
import time
from typing import Sequence

import numpy as np

from cadenet_common.conditions import SOURCE_CLIP, SOURCE_GROUND_TRUTH
from cadenet_experience.knn import (DEFAULT_GAIN, DEFAULT_K, DEFAULT_TEMPERATURE, DEFAULT_WEATHER_K, knn_query,
                                    KnnResult, Recommendation)
from cadenet_experience.sed import SceneEntry
from cadenet_experience.weather_classifier import mix
from cadenet_experience.weather_estimate import WeatherEstimate

WEATHER_SOURCES = ("auto", "classifier", "clip", "knn")
FEEDBACK_CACHED, FEEDBACK_LAZY, FEEDBACK_UNMATCHED = "cached", "lazy", "unmatched"


def mixed_with_knn(classifier: WeatherEstimate | None, knn: WeatherEstimate | None,
                   weight: float) -> WeatherEstimate | None:
    """
    Return the classifier's estimate mixed with the k-NN vote: (1 - weight) * classifier + weight * k-NN.

    Over the classifier's conditions (a k-NN condition it does not know is dropped, one the k-NN lacks counts
    0); the classifier's estimate itself where there is no vote or the weight is 0. Source: the classifier's.
    """
    if classifier is None or knn is None or weight <= 0.0:
        return classifier
    votes = knn.as_dict()
    knn_probabilities = np.array([votes.get(c, 0.0) for c in classifier.conditions])
    if knn_probabilities.sum() <= 0:
        return classifier
    knn_probabilities /= knn_probabilities.sum()
    mixed = mix(classifier.probabilities, knn_probabilities, weight)  # as seed_sed chose the weight
    return WeatherEstimate.from_scores(classifier.conditions, mixed, classifier.source, neighbours=knn.neighbours,
                                       severity=classifier.severity, extras={"knn_weight": float(weight)})


class StampCache(OrderedDict):
    """The ``size`` most recently stored values by stamp (ns); older ones fall out."""

    def __init__(self, size: int):
        super().__init__()
        self.size = max(1, int(size))

    def put(self, stamp: int, value) -> None:
        self[stamp] = value
        self.move_to_end(stamp)
        while len(self) > self.size:
            self.popitem(last=False)


@dataclass
class ExperienceResult:
    estimate: WeatherEstimate | None
    recommendation: Recommendation | None
    knn: KnnResult | None
    clip: WeatherEstimate | None
    embedding: np.ndarray | None
    times: dict = field(default_factory=dict)   # s per stage: embed, knn, classifier, clip
    classifier: WeatherEstimate | None = None


class ExperienceStream:
    def __init__(self, embedder, database, clip=None, k: int = DEFAULT_K, weather_k: int = DEFAULT_WEATHER_K,
                 temperature: float = DEFAULT_TEMPERATURE, gain: float = DEFAULT_GAIN,
                 weather_sources: Sequence[int] | None = (SOURCE_CLIP, SOURCE_GROUND_TRUTH),
                 conditions: Sequence[str] = (), weather_source: str = "auto", cache_size: int = 64,
                 classifier=None):
        if weather_source not in WEATHER_SOURCES:
            raise ValueError(f"weather_source must be one of {WEATHER_SOURCES}, got {weather_source!r}")
        self.embedder = embedder
        self.database = database
        self.clip = clip
        self.classifier = classifier
        self.k, self.weather_k, self.temperature, self.gain = int(k), int(weather_k), float(temperature), float(gain)
        self.weather_sources = None if weather_sources is None else tuple(int(s) for s in weather_sources)
        self.conditions = tuple(conditions)
        self.weather_source = weather_source
        self.embeddings = StampCache(cache_size)
        self.frames = StampCache(cache_size)
        self._cache_lock = threading.Lock()
        self._model_lock = threading.Lock()   # the worker and the feedback callback both embed

    def remember_frame(self, stamp: int, bgr: np.ndarray) -> np.ndarray:
        """Keep the frame (at the embedder's input size) for lazy embedding; returns that copy."""
        small = self.embedder.resize(bgr)
        with self._cache_lock:
            self.frames.put(stamp, small)
        return small

    def embed(self, stamp: int, bgr: np.ndarray) -> np.ndarray:
        with self._model_lock:
            embedding = self.embedder.embed(bgr)
        with self._cache_lock:
            self.embeddings.put(stamp, embedding)
        return embedding

    def process(self, stamp: int, bgr: np.ndarray, small: np.ndarray | None = None) -> ExperienceResult:
        """Embed the frame, query the SED, the classifier and CLIP (those loaded and needed); see the module doc."""
        times = {}
        start = time.perf_counter()
        embedding = self.embed(stamp, small if small is not None else bgr)
        times["embed"] = time.perf_counter() - start
        knn = None
        if len(self.database):
            start = time.perf_counter()
            knn = knn_query(self.database, embedding, self.k, self.weather_k, self.temperature, self.gain,
                            self.conditions or self.database.known_conditions(), self.weather_sources)
            times["knn"] = time.perf_counter() - start
        classifier_estimate = None
        if self.classifier is not None and self.weather_source in ("auto", "classifier"):
            start = time.perf_counter()
            # the small copy when it is at the classifier's size (the same pixels the resize would give)
            view = small if small is not None and small.shape[:2] == (self.classifier.input_size,) * 2 else bgr
            with self._model_lock:
                classifier_estimate = self.classifier.classify(view)
            times["classifier"] = time.perf_counter() - start
        clip_estimate = None
        if self.clip is not None and (self.weather_source == "clip"
                                      or (self.weather_source == "auto" and classifier_estimate is None)):
            start = time.perf_counter()
            with self._model_lock:
                clip_estimate = self.clip.classify(bgr)
            times["clip"] = time.perf_counter() - start
        knn_estimate = knn.estimate if knn is not None else None
        published_classifier = mixed_with_knn(classifier_estimate, knn_estimate,
                                              getattr(self.classifier, "knn_weight", 0.0))
        if self.weather_source == "knn":
            estimate = knn_estimate
        elif self.weather_source == "clip":
            estimate = clip_estimate
        elif self.weather_source == "classifier":
            estimate = published_classifier
        else:
            estimate = next((e for e in (published_classifier, clip_estimate, knn_estimate) if e is not None), None)
        if estimate is not None and estimate is not knn_estimate and knn_estimate is not None:
            estimate.neighbours = knn_estimate.neighbours
        return ExperienceResult(estimate, knn.recommendation if knn is not None else None, knn, clip_estimate,
                                embedding, times, classifier_estimate)

    def embedding_for(self, stamp: int) -> tuple[np.ndarray | None, str]:
        """Return the frame's embedding: cached, computed now from the cached frame, or None."""
        with self._cache_lock:
            embedding = self.embeddings.get(stamp)
            frame = self.frames.get(stamp) if embedding is None else None
        if embedding is not None:
            return embedding, FEEDBACK_CACHED
        if frame is None:
            return None, FEEDBACK_UNMATCHED
        return self.embed(stamp, frame), FEEDBACK_LAZY

    def add_feedback(self, stamp: int, condition: str, condition_source: int, filter_name: str,
                     filter_parameters: dict, confidence_delta: float, severity: float = math.nan,
                     stamp_seconds: float = math.nan) -> tuple[int | None, str]:
        """
        Append the quality stream's report of one frame to the SED: (new id or None, how matched).

        Raises ValueError for a report that cannot be stored (no condition, non-finite
        parameters); an unmatched frame is not an error (returns (None, "unmatched")).
        """
        condition = (condition or "").strip().lower()
        if not condition:
            raise ValueError("feedback without a condition")
        parameters = {str(k): float(v) for k, v in filter_parameters.items()}
        if not all(math.isfinite(v) for v in parameters.values()):
            raise ValueError(f"feedback filter parameters not finite: {parameters}")
        embedding, how = self.embedding_for(stamp)
        if embedding is None:
            return None, how
        entry = SceneEntry(embedding=embedding, condition=condition, condition_source=int(condition_source),
                           filter_name=filter_name, filter_parameters=parameters,
                           confidence_delta=float(confidence_delta), severity=float(severity),
                           stamp=stamp_seconds, origin="feedback")
        return self.database.append(entry), how
