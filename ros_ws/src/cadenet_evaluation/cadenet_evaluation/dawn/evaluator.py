"""One DAWN image through WEM, PEE, CAPE and the detector, per routing mode (cached), and a whole run."""
from __future__ import annotations

import collections
from dataclasses import dataclass
import json
import math
import pathlib
import time
from typing import Callable, Mapping, Sequence

import numpy as np

from cadenet_common.conditions import CONDITIONS, SOURCE_KNN
from cadenet_common.detections import Detections
from cadenet_datasets.dawn import iter_samples, load_image, Sample, split_index
from cadenet_evaluation.dawn.cache import content_hash, EvaluationCache, source_fingerprint, StageClock
from cadenet_evaluation.dawn.modes import EXPERIENCE_VARIANT, LABEL_SOURCES, RoutingMode, VARIANTS
from cadenet_quality.cape import enhance
from cadenet_quality.pee import reliability_map, ReliabilityMap
from cadenet_quality.pipeline import choose_by_confidence_delta
from cadenet_quality.wem import (estimate_from_features, LatchedWeather, resolve_condition, weather_features,
                                 WeatherEstimate, WemConfig)

# --------------------------------------------------------------------------- per image


@dataclass
class Route:
    """What CAPE ran on one image for one mode."""

    condition: str
    severity: float
    filter_name: str
    params: dict
    source: str     # where the condition came from: gt, wem, knn, wem+knn

    def key(self) -> str:
        return json.dumps([self.filter_name, sorted(self.params.items()), round(float(self.severity), 6)])


def experience_latched(label: str | None) -> LatchedWeather | None:
    """Return the k-NN label as the latched weather the quality node would hold (always fresh here)."""
    return None if not label else LatchedWeather(condition=label, received_at=0.0, source=SOURCE_KNN)


def route_for(mode: RoutingMode, sample: Sample, wem: WeatherEstimate,
              experience: Mapping[str, str | None] | None = None, variant: str | None = None) -> Route | None:
    """
    Return the route of ``mode`` (of its ``variant``, default the mode's) for one image.

    None if the mode's label source has no label for it. ``experience``: this image's experience label per variant
    (``load_experience_labels``).
    """
    cape_variant = VARIANTS[variant or mode.variant]
    experience_label = (experience or {}).get(EXPERIENCE_VARIANT.get(mode.label_source, ""))
    if mode.label_source == "gt":
        condition, source = sample.condition, "gt"
    elif mode.label_source == "wem":
        condition, source = wem.condition, "wem"
    elif mode.label_source in ("experience", "experience_no_duplicates"):
        if not experience_label:
            return None
        condition, source = experience_label, "knn"
    elif mode.label_source == "wem_experience":
        if not experience_label:
            return None
        resolved = resolve_condition(wem, experience_latched(experience_label), now=0.0, max_age_s=math.inf)
        condition, source = resolved.condition, ("wem+knn" if resolved.rule == "latched" else "wem")
    else:
        raise ValueError(f"unknown label source {mode.label_source!r}; known: {LABEL_SOURCES}")
    severity = wem.severities.get(condition, wem.severity)
    filter_name, params = cape_variant.route(condition)
    return Route(condition, float(severity), filter_name, params, source)


@dataclass
class ImageResult:
    sample: Sample
    index: int
    wem: WeatherEstimate
    experience: dict                 # experience label variant -> label (or None)
    routes: dict                     # mode -> Route
    route_info: dict                 # mode -> CAPE info (gate_taken, ...) + content key
    detections: dict                 # "c1" and mode -> Detections (C2)
    reliability: ReliabilityMap


class DawnEvaluator:
    """Runs (or fetches from the cache) everything one image needs; see the module doc."""

    def __init__(self, detector, detector_id: str, cache: EvaluationCache, modes: Sequence[RoutingMode],
                 wem_config: WemConfig = WemConfig(), patch: int = 16, bins: int = 16,
                 reliability_mode: str = "normalised_entropy"):
        from cadenet_quality import cape, filters, pee, wem

        self.detect = getattr(detector, "detect", detector)
        self.detector_id = detector_id
        self.cache = cache
        self.modes = list(modes)
        self.wem_config = wem_config
        self.patch, self.bins, self.reliability_mode = patch, bins, reliability_mode
        self.analysis_signature = f"{source_fingerprint(wem, pee)}:{wem_config}:{patch}:{bins}:{reliability_mode}"
        self.cape_signature = source_fingerprint(cape, filters)
        self.clock = StageClock()

    @staticmethod
    def image_key(sample: Sample) -> str:
        path = pathlib.Path(sample.image_path)
        return f"{path.parent.name}/{path.name}:{path.stat().st_size}"

    def _analysis(self, sample: Sample, image_fn) -> tuple[WeatherEstimate, ReliabilityMap]:
        key = f"{self.image_key(sample)}|{self.analysis_signature}"
        cached = self.cache.get_analysis(key)
        if cached is None:
            image = image_fn()
            start = time.perf_counter()
            features = weather_features(image, self.wem_config)
            middle = time.perf_counter()
            grid = reliability_map(image, self.patch, self.bins, self.reliability_mode).grid
            seconds = {"wem": middle - start, "pee": time.perf_counter() - middle}
            self.cache.put_analysis(key, features, grid, seconds)
            shape = image.shape[:2]
        else:
            features, grid, seconds = cached
            shape = (sample.height, sample.width) if sample.height else (grid.shape[0] * self.patch,
                                                                         grid.shape[1] * self.patch)
        for stage, value in seconds.items():
            self.clock.record(stage, value, cached is not None)
        return (estimate_from_features(features, self.wem_config),
                ReliabilityMap(grid=grid, patch_size=self.patch, shape=tuple(shape)))

    def _detections(self, content: str, image_fn: Callable[[], np.ndarray], stage: str) -> Detections:
        """Return the detector's output on the image of hash ``content``; ``image_fn`` makes the image if needed."""
        key = f"{content}|{self.detector_id}"
        cached = self.cache.get_detections(key)
        if cached is not None:
            detections, seconds = cached
            self.clock.record(stage, seconds, cached=True)
            return detections
        image = image_fn()
        start = time.perf_counter()
        detections = self.detect(image)
        seconds = time.perf_counter() - start
        self.clock.record(stage, seconds)
        self.cache.put_detections(key, detections, seconds)
        return detections

    def _enhanced_content(self, route: Route, route_key: str, image_fn) -> tuple[str, dict, Callable]:
        """(content hash, CAPE info, a function giving the enhanced image) of one route, cached."""
        def run_cape():
            start = time.perf_counter()
            result = enhance(image_fn(), route.condition, route.severity, filter_name=route.filter_name,
                             params=route.params)
            return result, time.perf_counter() - start

        cached = self.cache.get_route(route_key)
        if cached is not None:
            content, seconds, info = cached
            self.clock.record(f"cape_{route.filter_name}", seconds, cached=True)
            return content, info, lambda: run_cape()[0].image  # only if its detections are missing
        result, seconds = run_cape()
        self.clock.record(f"cape_{route.filter_name}", seconds)
        start = time.perf_counter()
        content = content_hash(result.image)
        self.clock.record("hash", time.perf_counter() - start)
        info = {k: float(v) for k, v in result.info.items() if isinstance(v, (int, float))}
        self.cache.put_route(route_key, content, seconds, info)
        return content, info, lambda: result.image

    def process(self, sample: Sample, index: int, experience: Mapping[str, str | None] | None = None) -> ImageResult:
        decoded = {}

        def image_fn():
            if "image" not in decoded:  # decoded once, and only if something is not cached
                start = time.perf_counter()
                decoded["image"] = load_image(sample.image_path)
                self.clock.record("decode", time.perf_counter() - start)
            return decoded["image"]

        wem, rmap = self._analysis(sample, image_fn)
        image_key = self.image_key(sample)
        cached_original = self.cache.get_route(f"{image_key}|original")
        if cached_original is None:
            original = content_hash(image_fn())
            self.cache.put_route(f"{image_key}|original", original, 0.0, {})
        else:
            original = cached_original[0]
        by_content = {original: self._detections(original, image_fn, "detect_c1")}
        detections, routes, infos, by_route = {"c1": by_content[original]}, {}, {}, {}
        for mode in self.modes:
            chosen = []
            for variant in mode.variants:
                route = route_for(mode, sample, wem, experience, variant)
                if route is None:
                    break
                route_key = f"{image_key}|{route.key()}|{self.cape_signature}"
                if route_key not in by_route:
                    content, info, enhanced_fn = self._enhanced_content(route, route_key, image_fn)
                    if content not in by_content:
                        by_content[content] = self._detections(content, enhanced_fn, "detect_c2")
                    by_route[route_key] = (content, info)
                chosen.append((route, *by_route[route_key]))
            if len(chosen) < len(mode.variants):
                continue  # no label for this image
            pick = 0
            if mode.choice == "confidence_delta":
                pick = choose_by_confidence_delta(detections["c1"], [by_content[c] for _, c, _ in chosen])
            if pick < 0:  # the original frame: C2 = C1
                route = chosen[0][0]
                routes[mode.name] = Route(route.condition, route.severity, "identity", {}, route.source)
                infos[mode.name] = {"content": original, "unchanged": True, "choice": -1}
            else:
                route, content, info = chosen[pick]
                routes[mode.name] = route
                infos[mode.name] = {**info, "content": content, "unchanged": content == original, "choice": pick}
            detections[mode.name] = by_content[infos[mode.name]["content"]]
        return ImageResult(sample, index, wem, dict(experience or {}), routes, infos, detections, rmap)


# --------------------------------------------------------------------------- run

def select_samples(root: pathlib.Path, limit: int = 0, split: str = "all") -> list[tuple[int, Sample]]:
    """
    Return (index, sample) of DAWN in a stable order, the index being the position among all DAWN images.

    ``limit`` > 0 keeps the first N of each condition; ``split`` even/odd keeps the even-index (tuning)
    or odd-index (held-out) half (:func:`cadenet_datasets.dawn.split_samples`'s halves).
    """
    indexed = list(enumerate(s for s in iter_samples(root) if s.condition in CONDITIONS))
    if split in ("even", "odd"):  # the project's halves: parity within each condition, sorted by name
        within = split_index([s for _, s in indexed])
        indexed = [pair for pair, i in zip(indexed, within) if i % 2 == (split == "odd")]
    if limit > 0:
        per_condition = collections.defaultdict(list)
        for pair in indexed:
            per_condition[pair[1].condition].append(pair)
        indexed = sorted(pair for c in CONDITIONS for pair in per_condition[c][:limit])
    return indexed


def make_detector(model: str, confidence: float, iou: float, image_size: int):
    from cadenet_common.detector import Detector

    detector = Detector(model, confidence=confidence, iou=iou, image_size=image_size)
    detector_id = f"{detector.source}|conf={confidence}|iou={iou}|imgsz={image_size}"
    return detector, detector_id


def run_evaluation(samples: Sequence[tuple[int, Sample]], detector, detector_id: str, cache: EvaluationCache,
                   modes: Sequence[RoutingMode], experience: Mapping[str, Mapping[str, str]] | None,
                   progress: bool = True, description: str = "DAWN C1/C2"):
    """Every (index, sample) through :class:`DawnEvaluator`; returns (results, evaluator, failures)."""
    from tqdm import tqdm

    evaluator = DawnEvaluator(detector, detector_id, cache, modes)
    results, failures = [], []
    bar = tqdm(samples, desc=description, unit="img", disable=not progress)
    for count, (index, sample) in enumerate(bar):
        labels = {variant: names.get(sample.image_path.name) for variant, names in (experience or {}).items()}
        try:
            results.append(evaluator.process(sample, index, labels))
        except ValueError as error:  # an undecodable image: counted and left out
            failures.append({"image": str(sample.image_path), "error": str(error)})
        if count % 20 == 19:
            cache.commit()
        bar.set_postfix(hits=sum(cache.hits.values()), misses=sum(cache.misses.values()), refresh=False)
    cache.commit()
    return results, evaluator, failures
