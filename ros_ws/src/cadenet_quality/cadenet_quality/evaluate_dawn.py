"""evaluate_dawn: C1 vs C2 on DAWN, the paper's Tables I-II and Fig. 3, every routing mode, the fusion.

    evaluate_dawn [--dawn PATH] [--limit N] [--split all|even|odd] [--run NAME] [--output DIR]
                  [--cache FILE | --no-cache] [--modes M ...] [--headline MODE]
                  [--experience-predictions JSON] [--no-panels] [--tune]

For every DAWN image (1,027; ``--limit N``: the first N of each condition) it runs, ROS-free, the
modules the quality node runs: WEM (condition, severity), PEE (reliability map of the original
frame), CAPE (``cadenet_quality.cape.enhance``), the detector (``cadenet_safety.detector``, offline
YOLO11n at conf 0.25, NMS IoU 0.45, 640 px; the paper used YOLOv11m) and EG-NMS
(``cadenet_quality.egnms.entropy_guided_nms``), and scores with ``cadenet_quality.scoring``
(class-aware greedy matching at IoU 0.5, conf 0.25, DAWN's VOC names mapped to COCO ids).

- C1: the detector on the original frame (also the safety stream of the fused output);
- C2: the detector on the CAPE-enhanced frame, for each routing mode (``MODES``): the condition
  from the ground truth (the paper's upper bound), from WEM, from the experience stream's k-NN
  leave-one-out estimate (its own functions, over its cached embeddings), or from WEM with the
  k-NN label taken when WEM is ambiguous (the quality node's rule); with the paper's CAPE, the
  project's (guided filter and brightness gate), each switch off, or the tuned CAPE
  (``cape.TUNED_ROUTING``, chosen by ``--tune`` on the even-index half); and two test-time
  choices without ground truth (``choose_by_confidence_delta``): the confidence gate (the
  enhanced frame's detections only if the node's proxy quality signal is > 0, else the original
  frame's) and the choice between the tuned filter and an alternative one;
- fused: EG-NMS of C1 (safety) and C2 (quality) with the PEE map, every box it keeps scored
  (what the tracker receives; every input box had detector confidence >= 0.25): with the paper's
  score floor 0, and with the floor chosen on the even half (``choose_floor``).

Tuning is done on the even-index half only (``--tune`` for CAPE, ``choose_floor`` for the
fusion); the report gives every number on all images and on the odd-index (held-out) half.

Work is done once: each image is decoded once; WEM/PEE, each distinct enhanced image (hashed by
content: two routes that give the same pixels share one inference, and an unchanged frame is C1)
and each detector output are cached in an SQLite file (``--cache``, default
results/.cache/evaluate_dawn.sqlite3), keyed by the image, the route, the source code of the
modules involved and the detector, so a rerun only scores. Writes ``results/<run>/``:
metrics.json (every number, per-image records), report.md (tables beside the paper's) and
figures and panels (see :mod:`cadenet_quality.report`).

DAWN: M. A. Kenk and M. Hassaballah, arXiv:2008.05402, 2020.
"""
from __future__ import annotations

import argparse
import collections
import hashlib
import json
import math
import os
import pathlib
import sqlite3
import sys
import time
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from cadenet_safety.dawn import CONDITIONS, Sample, default_dawn_root, iter_samples, load_image
from cadenet_safety.detections import STREAM_QUALITY, STREAM_SAFETY, Detections

from cadenet_quality import scoring
from cadenet_quality.cape import DEFAULT_ROUTING, FILTERS, TUNED_ALTERNATIVES, TUNED_ROUTING, enhance
from cadenet_quality.egnms import NMS_IOU, entropy_guided_nms
from cadenet_quality.pee import ReliabilityMap, reliability_map
from cadenet_quality.pipeline import choose_by_confidence_delta, confidence_delta
from cadenet_quality.wem import (SOURCE_KNN, LatchedWeather, WeatherEstimate, WemConfig, estimate_from_features,
                                 resolve_condition, weather_features)

TABLE_ORDER = ("snow", "rain", "sand", "fog")  # the paper's Table II row order

# The paper's Table II (YOLOv11m, 1,327 images, fog N = 600): per-condition macro F1 and flags.
PAPER_TABLE_II = {
    "snow": {"n": 204, "c1": 0.750, "c2": 0.773, "delta": 0.023, "flags": (103, 59, 42)},
    "rain": {"n": 200, "c1": 0.732, "c2": 0.736, "delta": 0.004, "flags": (102, 47, 51)},
    "sand": {"n": 323, "c1": 0.716, "c2": 0.716, "delta": 0.000, "flags": (170, 72, 81)},
    "fog": {"n": 600, "c1": 0.699, "c2": 0.692, "delta": -0.008, "flags": (270, 156, 174)},
    "all": {"n": 1327, "c1": 0.716, "c2": 0.717, "delta": 0.001, "flags": (645, 334, 348)},
}
PAPER_MICRO = {"delta_recall": 0.0103, "delta_tp": 101, "c1_f1": 0.7020, "c2_f1": 0.7015,
               "c1_macro_f1": 0.7160, "c2_macro_f1": 0.7166}
# The goals for our system (end-to-end routing, offline YOLO11n).
GOALS = {"micro_delta_recall": 0.05, "macro_delta_f1": 0.03, "min_condition_delta_f1": 0.0,
         "fog_delta_f1": 0.05, "fused_precision_drop": 0.01}


# --------------------------------------------------------------------------- CAPE variants, modes

@dataclass(frozen=True)
class CapeVariant:
    """The CAPE filter and parameter overrides of each condition: ``{condition: (filter, {name: value})}``;
    a condition not listed gets ``identity``."""

    name: str
    description: str
    routes: Mapping[str, tuple[str, Mapping[str, float]]]

    @classmethod
    def from_routing(cls, name: str, description: str, routing: Mapping[str, str] = DEFAULT_ROUTING,
                     params: Mapping[str, Mapping[str, float]] | None = None) -> "CapeVariant":
        """From a cape routing (condition -> filter) and overrides per filter."""
        return cls(name, description, {c: (f, dict((params or {}).get(f, {}))) for c, f in routing.items()})

    def route(self, condition: str) -> tuple[str, dict]:
        name, params = self.routes.get(condition, ("identity", {}))
        return name, dict(params)


_PAPER_DCP = {"guided_filter": 0, "brightness_gate": 0}
VARIANTS: dict[str, CapeVariant] = {v.name: v for v in (
    CapeVariant.from_routing("paper", "the paper's CAPE: DCP without guided filter or brightness gate",
                             params={"dark_channel_dehaze": _PAPER_DCP}),
    CapeVariant.from_routing("project", "the project's defaults: DCP with guided-filter T and night brightness gate"),
    CapeVariant.from_routing("no_guided", "project CAPE, guided filter off",
                             params={"dark_channel_dehaze": {"guided_filter": 0}}),
    CapeVariant.from_routing("no_gate", "project CAPE, brightness gate off",
                             params={"dark_channel_dehaze": {"brightness_gate": 0}}),
    CapeVariant.from_routing("tuned", "cape.TUNED_ROUTING (chosen by --tune on the even half)", TUNED_ROUTING),
    # --tune's alternatives: per condition the best candidate of another filter than the tuned one
    CapeVariant("tuned_alternative", "the best --tune candidate of another filter, per condition",
                dict(TUNED_ALTERNATIVES)),
)}

# --tune: the candidates every condition is tried with (GT routing, even-index half only); the
# rule: per condition the candidate with the largest macro dF1, identity unless it gains more than
# half the flag deadband. The result is cape.TUNED_ROUTING.
TUNING_CANDIDATES: dict[str, tuple[str, dict]] = {
    "derain": ("morphological_derain", {}),
    "dcp_paper": ("dark_channel_dehaze", dict(_PAPER_DCP)),
    "dcp_project": ("dark_channel_dehaze", {}),
    "dcp_strong": ("dark_channel_dehaze", {"alpha_base": 0.7}),
    "clahe_1.5": ("clahe_lab", {"clahe_clip": 1.5}),
    "clahe_2": ("clahe_lab", {}),
    "clahe_3": ("clahe_lab", {"clahe_clip": 3.0}),
}
TUNING_MIN_GAIN = scoring.DEADBAND / 2


LABEL_SOURCES = ("gt", "wem", "experience", "experience_no_duplicates", "wem_experience")
# the experience label variant each label source needs (see load_experience_labels)
EXPERIENCE_VARIANT = {"experience": "knn", "experience_no_duplicates": "knn_no_duplicates", "wem_experience": "knn"}


CHOICES = ("none", "confidence_delta")


@dataclass(frozen=True)
class RoutingMode:
    """Where CAPE's condition comes from (``label_source``), which CAPE variant runs, and, with
    ``choice="confidence_delta"``, the test-time choice among ``variant`` and ``alternatives``
    (see :func:`choose_by_confidence_delta`)."""

    name: str
    label_source: str
    variant: str
    description: str
    alternatives: tuple[str, ...] = ()
    choice: str = "none"

    @property
    def end_to_end(self) -> bool:
        return self.label_source != "gt"

    @property
    def variants(self) -> tuple[str, ...]:
        return (self.variant, *self.alternatives)


MODES: dict[str, RoutingMode] = {m.name: m for m in (
    RoutingMode("gt_paper", "gt", "paper", "GT routing, paper CAPE (the paper's Table II protocol)"),
    RoutingMode("gt", "gt", "project", "GT routing, project CAPE (guided filter + gate on)"),
    RoutingMode("gt_no_guided", "gt", "no_guided", "GT routing, guided filter off, gate on"),
    RoutingMode("gt_no_gate", "gt", "no_gate", "GT routing, guided filter on, gate off"),
    RoutingMode("wem_paper", "wem", "paper", "WEM routing, paper CAPE (the paper's end-to-end path)"),
    RoutingMode("wem", "wem", "project", "WEM routing, project CAPE"),
    RoutingMode("experience", "experience", "project", "experience k-NN (leave-one-out) routing, project CAPE"),
    RoutingMode("experience_no_duplicates", "experience_no_duplicates", "project",
                "experience k-NN, near-duplicate scenes left out too, project CAPE"),
    RoutingMode("wem_experience", "wem_experience", "project",
                "WEM, k-NN label when WEM's top-2 spread < 0.15 (the quality node's rule), project CAPE"),
    RoutingMode("gt_tuned", "gt", "tuned", "GT routing, tuned CAPE"),
    RoutingMode("wem_tuned", "wem", "tuned", "WEM routing, tuned CAPE"),
    RoutingMode("experience_tuned", "experience", "tuned", "experience k-NN routing, tuned CAPE"),
    RoutingMode("wem_experience_tuned", "wem_experience", "tuned", "WEM + k-NN when ambiguous, tuned CAPE"),
    RoutingMode("experience_tuned_gate", "experience", "tuned",
                "experience k-NN routing, tuned CAPE, confidence gate (original frame unless the detector's "
                "confidence delta on the enhanced one is > 0)", choice="confidence_delta"),
    RoutingMode("experience_tuned_choice", "experience", "tuned",
                "experience k-NN routing, the tuned filter or the alternative, whichever has the larger "
                "confidence delta (> 0, else the original)", alternatives=("tuned_alternative",),
                choice="confidence_delta"),
)}
# the report leads with the first of these that ran
DEFAULT_HEADLINE = ("experience_tuned_choice", "experience_tuned", "experience", "wem_experience", "wem")
# end-to-end modes whose goals the report tabulates side by side (each gets its own EG-NMS floor)
GOAL_MODES = ("experience_tuned_choice", "experience_tuned_gate", "experience_tuned", "wem_experience_tuned")


# --------------------------------------------------------------------------- cache

def source_fingerprint(*modules) -> str:
    """A short hash of the source files of ``modules`` (packages: every .py under them)."""
    digest = hashlib.blake2b(digest_size=8)
    for module in modules:
        path = pathlib.Path(module.__file__)
        files = sorted(path.parent.rglob("*.py")) if path.name == "__init__.py" else [path]
        for file in files:
            digest.update(file.name.encode())
            digest.update(file.read_bytes())
    return digest.hexdigest()


def content_hash(image: np.ndarray) -> str:
    digest = hashlib.blake2b(digest_size=16)
    digest.update(repr(image.shape).encode())
    digest.update(np.ascontiguousarray(image).data)
    return digest.hexdigest()


class EvaluationCache:
    """WEM features + PEE grid per image, route -> enhanced content, content -> detections (SQLite).

    ``path`` None keeps everything in memory (``--no-cache``). Writes are committed every
    ``commit_every`` images and at :meth:`close`; a cache of a killed run keeps what was committed.
    """

    def __init__(self, path: pathlib.Path | None):
        self.path = path
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(str(path) if path is not None else ":memory:")
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.executescript("""
            CREATE TABLE IF NOT EXISTS analysis (key TEXT PRIMARY KEY, features TEXT, grid BLOB, rows INT, cols INT,
                                                 seconds TEXT);
            CREATE TABLE IF NOT EXISTS routes (key TEXT PRIMARY KEY, content TEXT, seconds REAL, info TEXT);
            CREATE TABLE IF NOT EXISTS detections (key TEXT PRIMARY KEY, boxes BLOB, scores BLOB, class_ids BLOB,
                                                   seconds REAL);
        """)
        self.hits = collections.Counter()
        self.misses = collections.Counter()

    def get_analysis(self, key: str):
        row = self.db.execute("SELECT features, grid, rows, cols, seconds FROM analysis WHERE key=?", (key,)).fetchone()
        self._count("analysis", row)
        if row is None:
            return None
        grid = np.frombuffer(row[1], np.float32).reshape(row[2], row[3])
        return json.loads(row[0]), grid, json.loads(row[4])

    def put_analysis(self, key: str, features: dict, grid: np.ndarray, seconds: dict) -> None:
        grid = np.ascontiguousarray(grid, np.float32)
        self.db.execute("INSERT OR REPLACE INTO analysis VALUES (?, ?, ?, ?, ?, ?)",
                        (key, json.dumps(features), grid.tobytes(), grid.shape[0], grid.shape[1], json.dumps(seconds)))

    def get_route(self, key: str):
        row = self.db.execute("SELECT content, seconds, info FROM routes WHERE key=?", (key,)).fetchone()
        self._count("route", row)
        return None if row is None else (row[0], row[1], json.loads(row[2]))

    def put_route(self, key: str, content: str, seconds: float, info: dict) -> None:
        self.db.execute("INSERT OR REPLACE INTO routes VALUES (?, ?, ?, ?)", (key, content, seconds, json.dumps(info)))

    def get_detections(self, key: str):
        row = self.db.execute("SELECT boxes, scores, class_ids, seconds FROM detections WHERE key=?", (key,)).fetchone()
        self._count("detections", row)
        if row is None:
            return None
        detections = Detections(np.frombuffer(row[0], np.float32).reshape(-1, 4), np.frombuffer(row[1], np.float32),
                                np.frombuffer(row[2], np.int32))
        return detections, row[3]

    def put_detections(self, key: str, detections: Detections, seconds: float) -> None:
        self.db.execute("INSERT OR REPLACE INTO detections VALUES (?, ?, ?, ?, ?)",
                        (key, detections.boxes.astype(np.float32).tobytes(),
                         detections.scores.astype(np.float32).tobytes(),
                         detections.class_ids.astype(np.int32).tobytes(), seconds))

    def commit(self) -> None:
        self.db.commit()

    def close(self) -> None:
        self.db.commit()
        self.db.close()

    def _count(self, kind: str, row) -> None:
        (self.misses if row is None else self.hits)[kind] += 1


# --------------------------------------------------------------------------- timing

class StageClock:
    """Seconds per named stage: this run's (``spent``) and, for cached work, what it cost when it was
    computed (``cold``), so a warm rerun can still report the per-stage cost of a cold one."""

    def __init__(self):
        self.spent = collections.defaultdict(list)
        self.cold = collections.defaultdict(list)

    def record(self, stage: str, seconds: float, cached: bool = False) -> None:
        if not cached:
            self.spent[stage].append(seconds)
        self.cold[stage].append(seconds)

    def summary(self) -> dict:
        out = {}
        for stage in sorted(set(self.cold) | set(self.spent)):
            cold, spent = self.cold.get(stage, []), self.spent.get(stage, [])
            out[stage] = {"calls": len(cold), "computed_this_run": len(spent),
                          "median_ms": 1e3 * float(np.median(cold)) if cold else float("nan"),
                          "total_s_this_run": float(np.sum(spent)) if spent else 0.0,
                          "total_s_cold": float(np.sum(cold)) if cold else 0.0}
        return out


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
    """The k-NN label as the latched weather the quality node would hold (always fresh here)."""
    return None if not label else LatchedWeather(condition=label, received_at=0.0, source=SOURCE_KNN)


def route_for(mode: RoutingMode, sample: Sample, wem: WeatherEstimate,
              experience: Mapping[str, str | None] | None = None, variant: str | None = None) -> Route | None:
    """The route of ``mode`` (of its ``variant``, default the mode's) for one image; None if the
    mode's label source has no label for it. ``experience``: this image's experience label per
    variant (``load_experience_labels``)."""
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
        """The detector's output on the image of hash ``content``; ``image_fn`` makes the image if needed."""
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


# --------------------------------------------------------------------------- fusion

FLOOR_GRID = tuple(round(0.01 * i, 2) for i in range(26))  # EG-NMS score floors tried, 0 .. 0.25
FLOOR_PRECISION_MARGIN = GOALS["fused_precision_drop"] / 2  # the floor is chosen with half the allowed drop


def fuse(result: "ImageResult", mode: str, score_floor: float = 0.0) -> Detections:
    """The quality node's EG-NMS (IoU 0.45) of C1 (safety) and the mode's C2 (quality), PEE of the original."""
    return entropy_guided_nms(result.detections["c1"].with_stream(STREAM_SAFETY),
                              result.detections[mode].with_stream(STREAM_QUALITY), result.reliability, NMS_IOU,
                              score_floor)


FUSIONS = ("egnms", "egnms_floor")  # the paper's EG-NMS (floor 0), and with the score floor chosen per mode


def add_fusions(results: Sequence["ImageResult"], modes: Sequence[str], floors: Mapping[str, float]) -> None:
    """``detections[f"{mode}/egnms"]`` (floor 0) and ``[f"{mode}/egnms_floor"]`` (``floors[mode]``)."""
    for result in results:
        for mode in modes:
            result.detections[f"{mode}/egnms"] = fuse(result, mode, 0.0)
            result.detections[f"{mode}/egnms_floor"] = fuse(result, mode, floors[mode])


def floor_curve(results: Sequence["ImageResult"], mode: str, floors: Sequence[float] = FLOOR_GRID) -> dict:
    """Micro precision / recall of the fused output per score floor, on the even half, the odd half and all."""
    gt = [r.sample.ground_truth for r in results]
    odd = np.array([r.index % 2 == 1 for r in results])
    halves = {"even": ~odd, "odd": odd, "all": np.ones(len(results), bool)}
    c1 = scoring.StreamCounts.from_matches([scoring.match_image(g, r.detections["c1"]) for g, r in zip(gt, results)])
    c2 = scoring.StreamCounts.from_matches([scoring.match_image(g, r.detections[mode]) for g, r in zip(gt, results)])
    curve = {half: {"c1": c1.select(mask).summary(), "c2": c2.select(mask).summary(), "fused": []}
             for half, mask in halves.items()}
    for floor in floors:
        fused = scoring.StreamCounts.from_matches(
            [scoring.match_image(g, fuse(r, mode, floor), confidence=0.0) for g, r in zip(gt, results)])
        for half, mask in halves.items():
            curve[half]["fused"].append({"floor": floor, **fused.select(mask).summary()})
    return curve


def choose_floor(curve: dict, margin: float = FLOOR_PRECISION_MARGIN) -> float:
    """On the even half: the floor with the highest fused recall whose precision is at least C1's
    minus ``margin``; the highest floor if none is."""
    even = curve["even"]
    allowed = [p for p in even["fused"] if p["precision"] >= even["c1"]["precision"] - margin]
    if not allowed:
        return float(even["fused"][-1]["floor"])
    return float(max(allowed, key=lambda p: (p["recall"], -p["floor"]))["floor"])


# --------------------------------------------------------------------------- scoring of a run

def score_results(results: Sequence[ImageResult], modes: Sequence[str], fusions: Sequence[str] = (),
                  class_map=None) -> dict:
    """Per-image matches of C1, each mode's C2 and each mode's fused outputs, as StreamCounts."""
    gt = [r.sample.ground_truth for r in results]

    def counts(streams, confidence=scoring.CONFIDENCE):
        return scoring.StreamCounts.from_matches(
            [scoring.match_image(g, d, confidence=confidence, class_map=class_map) for g, d in zip(gt, streams)])

    out = {"c1": counts([r.detections["c1"] for r in results])}
    for mode in modes:
        out[mode] = counts([r.detections[mode] for r in results])
        for fusion in fusions:
            # fused scores are re-weighted (R conf); every box came in at conf >= 0.25, so all are scored
            out[f"{mode}/{fusion}"] = counts([r.detections[f"{mode}/{fusion}"] for r in results], confidence=0.0)
    return out


def mode_tables(conditions, counts: dict, modes: Sequence[str], fusions: Sequence[str] = ()) -> dict:
    tables = {}
    for mode in modes:
        entry = {"c2": scoring.condition_table(conditions, counts["c1"], counts[mode], TABLE_ORDER)}
        for fusion in fusions:
            entry[fusion] = scoring.condition_table(conditions, counts["c1"], counts[f"{mode}/{fusion}"], TABLE_ORDER)
        tables[mode] = entry
    return tables


def goal_check(tables: dict, fusion: str) -> dict:
    """The issue's goals on one end-to-end mode's tables (fused: ``fusion``): value, target, margin."""
    c2, fused = tables["c2"], tables[fusion]
    rows = {
        "micro_delta_recall": (c2["all"]["delta_recall"], GOALS["micro_delta_recall"], ">="),
        "macro_delta_f1": (c2["all"]["delta_macro_f1"], GOALS["macro_delta_f1"], ">="),
        "min_condition_delta_f1": (min(c2[c]["delta_macro_f1"] for c in TABLE_ORDER if c in c2),
                                   GOALS["min_condition_delta_f1"], ">="),
    }
    if "fog" in c2:
        rows["fog_delta_f1"] = (c2["fog"]["delta_macro_f1"], GOALS["fog_delta_f1"], ">=")
    fused_all, c1_all, c2_all = fused["all"]["other"], fused["all"]["base"], c2["all"]["other"]
    rows["fused_recall_over_c1"] = (fused_all["recall"] - c1_all["recall"], 0.0, ">")
    rows["fused_recall_over_c2"] = (fused_all["recall"] - c2_all["recall"], 0.0, ">")
    rows["fused_precision_vs_c1"] = (fused_all["precision"] - c1_all["precision"], -GOALS["fused_precision_drop"],
                                     ">=")
    return {name: {"value": float(value), "target": target, "comparison": comparison, "margin": float(value - target),
                   "met": bool(value > target if comparison == ">" else value >= target)}
            for name, (value, target, comparison) in rows.items()}


# --------------------------------------------------------------------------- CAPE tuning (--tune)

def tuning_modes() -> list[RoutingMode]:
    """One GT-routed mode per tuning candidate, the candidate applied to every condition."""
    modes = []
    for name, (filter_name, params) in TUNING_CANDIDATES.items():
        variant = CapeVariant(f"tune:{name}", f"every condition -> {filter_name} {params}",
                              {c: (filter_name, params) for c in CONDITIONS})
        VARIANTS[variant.name] = variant
        modes.append(RoutingMode(variant.name, "gt", variant.name, variant.description))
    return modes


def tune_cape(results: Sequence[ImageResult], modes: Sequence[RoutingMode]) -> dict:
    """Per condition: every candidate's dF1 / dRecall / dPrecision / flags, the choice (the rule of
    ``TUNING_CANDIDATES``) and the alternative (the best candidate of another filter)."""
    conditions = np.array([r.sample.condition for r in results])
    counts = score_results(results, [m.name for m in modes])
    table = {}
    for condition in TABLE_ORDER:
        mask = conditions == condition
        if not mask.any():
            continue
        rows = {}
        for mode in modes:
            row = scoring.compare(counts["c1"].select(mask), counts[mode.name].select(mask))
            rows[mode.name.split(":", 1)[1]] = {k: row[k] for k in ("delta_macro_f1", "delta_recall",
                                                                     "delta_precision", "delta_tp", "flags")}
        ranked = sorted(rows, key=lambda n: rows[n]["delta_macro_f1"], reverse=True)
        choice = ranked[0] if rows[ranked[0]]["delta_macro_f1"] > TUNING_MIN_GAIN else "identity"
        chosen_filter = TUNING_CANDIDATES[choice][0] if choice != "identity" else "identity"
        alternative = next((n for n in ranked if TUNING_CANDIDATES[n][0] != chosen_filter), None)
        table[condition] = {"images": int(mask.sum()), "candidates": rows, "choice": choice,
                            "choice_route": TUNING_CANDIDATES.get(choice, ("identity", {})),
                            "alternative": alternative, "alternative_route": TUNING_CANDIDATES.get(alternative)}
    return table


# --------------------------------------------------------------------------- experience labels

def load_experience_labels(root: pathlib.Path, limit: int, path: pathlib.Path | None,
                           progress: bool = True) -> tuple[dict, str]:
    """The experience stream's k-NN leave-one-out label per image, {variant: {file name: label}},
    and where the labels came from ({} and the reason where there are none).

    Variants: ``knn`` (plain leave-one-out: no image is its own neighbour) and ``knn_no_duplicates``
    (every DAWN image at cosine >= 0.95 to the query is left out as well: near-identical frames of
    one scene make plain leave-one-out optimistic). ``path``: a JSON the experience evaluation
    wrote (``{file name: label}``, ``{"predictions": ...}`` or a list of records), used as ``knn``.
    Otherwise the experience package computes them (its embeddings, cached under results/cache,
    and its ``knn_predictions``), over the same images as this run (all of DAWN, or the first
    ``limit`` of each condition).
    """
    if path is not None:
        if not path.is_file():
            return {}, f"experience predictions {path} not found"
        return {"knn": _labels_from_json(json.loads(path.read_text()))}, f"k-NN leave-one-out labels from {path}"
    try:
        from cadenet_experience.dawn_embeddings import embed_dawn
        from cadenet_experience.embedding import SceneEmbedder
        from cadenet_experience.evaluate_weather import knn_predictions
        from cadenet_experience.knn import DEFAULT_TEMPERATURE, DEFAULT_WEATHER_K
    except ImportError as error:
        return {}, f"the experience package is not importable ({error})"
    try:
        embedder = SceneEmbedder()
        data = embed_dawn(root, embedder, limit, progress=progress)
        truth = [str(c) for c in data.conditions]
        names = [pathlib.Path(str(n)).name for n in data.names]
        labels = {}
        for variant, threshold in (("knn", None), ("knn_no_duplicates", 0.95)):
            predictions, _ = knn_predictions(data.embeddings, truth, DEFAULT_WEATHER_K, DEFAULT_TEMPERATURE, threshold)
            labels[variant] = dict(zip(names, map(str, predictions)))
    except Exception as error:  # weights missing, API changed, ...: the experience modes are skipped
        return {}, f"the experience k-NN evaluation failed: {type(error).__name__}: {error}"
    note = (f"cadenet_experience k-NN weather vote (weather_k={DEFAULT_WEATHER_K}, T={DEFAULT_TEMPERATURE}) over "
            f"{embedder.backbone} embeddings of {len(names)} DAWN images, leave-one-out"
            f"{' (embeddings from its cache)' if data.cached else ''}")
    return labels, note


def _labels_from_json(data) -> dict:
    if isinstance(data, dict) and "predictions" in data:
        data = data["predictions"]
    if isinstance(data, dict):
        return {pathlib.Path(str(k)).name: str(v) for k, v in data.items()}
    labels = {}
    for record in data:
        name = record.get("image") or record.get("name") or record.get("path")
        label = record.get("predicted") or record.get("prediction") or record.get("label")
        if name and label:
            labels[pathlib.Path(str(name)).name] = str(label)
    return labels


# --------------------------------------------------------------------------- run

def select_samples(root: pathlib.Path, limit: int = 0, split: str = "all") -> list[tuple[int, Sample]]:
    """(index, sample) of DAWN in a stable order (index: the position among all DAWN images);
    ``limit`` > 0 keeps the first N of each condition; ``split`` even/odd keeps the even-index
    (tuning) or odd-index (held-out) half."""
    indexed = list(enumerate(s for s in iter_samples(root) if s.condition in CONDITIONS))
    if split in ("even", "odd"):
        indexed = [(i, s) for i, s in indexed if i % 2 == (split == "odd")]
    if limit > 0:
        per_condition = collections.defaultdict(list)
        for pair in indexed:
            per_condition[pair[1].condition].append(pair)
        indexed = sorted(pair for c in CONDITIONS for pair in per_condition[c][:limit])
    return indexed


def make_detector(model: str, confidence: float, iou: float, image_size: int):
    from cadenet_safety.detector import Detector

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


def image_records(results: Sequence[ImageResult], counts: dict, modes: Sequence[str],
                  fusions: Sequence[str]) -> list[dict]:
    records = []
    for i, r in enumerate(results):
        c1 = counts["c1"]
        record = {"image": r.sample.image_path.name, "condition": r.sample.condition, "index": r.index,
                  "gt_boxes": len(r.sample.ground_truth),
                  "wem": {"condition": r.wem.condition, "severity": r.wem.severity, "rule": r.wem.rule,
                          "top2_spread": r.wem.top2_spread},
                  "experience": r.experience,
                  "c1": {"tp": int(c1.tp[i]), "fp": int(c1.fp[i]), "fn": int(c1.fn[i]), "f1": float(c1.f1[i])},
                  "modes": {}}
        for mode in modes:
            route, c2 = r.routes[mode], counts[mode]
            entry = {"condition": route.condition, "source": route.source, "severity": route.severity,
                     "filter": route.filter_name, "unchanged": r.route_info[mode]["unchanged"],
                     "gate_taken": r.route_info[mode].get("gate_taken"),
                     "c2": {"tp": int(c2.tp[i]), "fp": int(c2.fp[i]), "fn": int(c2.fn[i]), "f1": float(c2.f1[i])},
                     "delta_f1": float(c2.f1[i] - c1.f1[i])}
            for fusion in fusions:
                f = counts[f"{mode}/{fusion}"]
                entry[fusion] = {"tp": int(f.tp[i]), "fp": int(f.fp[i]), "fn": int(f.fn[i]), "f1": float(f.f1[i])}
            record["modes"][mode] = entry
        records.append(record)
    return records


def wem_table(results: Sequence[ImageResult]) -> dict:
    """The paper's Table I from this run's WEM labels (formatted with the quality package's evaluate_wem)."""
    from cadenet_quality.evaluate_wem import PAPER_OVERALL, PAPER_TABLE_I, primary_error

    labels = list(results[0].wem.probabilities) if results else list(CONDITIONS)
    confusion = {truth: {label: 0 for label in labels} for truth in CONDITIONS}
    for r in results:
        confusion[r.sample.condition][r.wem.condition] += 1
    return _classifier_table(confusion, PAPER_TABLE_I, PAPER_OVERALL, primary_error)


def experience_tables(results: Sequence[ImageResult]) -> dict:
    """Accuracy and confusion of each experience label variant that labelled this run's images."""
    from cadenet_quality.evaluate_wem import primary_error

    out = {}
    variants = sorted({v for r in results for v, label in r.experience.items() if label})
    for variant in variants:
        labelled = [r for r in results if r.experience.get(variant)]
        labels = sorted({r.experience[variant] for r in labelled} | set(CONDITIONS))
        confusion = {truth: {label: 0 for label in labels} for truth in CONDITIONS}
        for r in labelled:
            confusion[r.sample.condition][r.experience[variant]] += 1
        out[variant] = _classifier_table(confusion, None, None, primary_error)
    return out


def _classifier_table(confusion, paper_rows, paper_overall, primary_error) -> dict:
    rows, total, correct_total = {}, 0, 0
    for truth in TABLE_ORDER:
        row = confusion[truth]
        n, correct = sum(row.values()), row.get(truth, 0)
        total, correct_total = total + n, correct_total + correct
        rows[truth] = {"n": n, "correct": correct, "accuracy": correct / n if n else float("nan"),
                       "primary_error": primary_error(row, truth, n) if n else "---", "predicted": row}
        if paper_rows:
            paper_n, paper_correct, paper_error = paper_rows[truth]
            rows[truth]["paper"] = {"n": paper_n, "correct": paper_correct, "accuracy": paper_correct / paper_n,
                                    "primary_error": paper_error}
    overall = {"n": total, "correct": correct_total, "accuracy": correct_total / total if total else float("nan")}
    if paper_overall:
        overall["paper"] = {"n": paper_overall[0], "correct": paper_overall[1],
                            "accuracy": paper_overall[1] / paper_overall[0]}
    return {"rows": rows, "overall": overall, "confusion": confusion}


def build_metrics(results, evaluator, failures, modes: Sequence[str], floors: Mapping[str, float], args_summary: dict,
                  wall_s: float, experience_note: str, headline: str | None, curves: Mapping[str, dict]) -> dict:
    fusions = FUSIONS
    conditions = [r.sample.condition for r in results]
    counts = score_results(results, modes, list(fusions))
    vehicle_counts = score_results(results, modes, list(fusions), class_map=scoring.VEHICLE_MERGE)
    tables = mode_tables(conditions, counts, modes, list(fusions))
    vehicle_tables = mode_tables(conditions, vehicle_counts, modes, list(fusions))
    held_out = np.array([r.index % 2 == 1 for r in results]) if results else np.zeros(0, bool)
    odd_tables = {}
    if held_out.any():
        odd_counts = {k: v.select(held_out) for k, v in counts.items()}
        odd_tables = mode_tables(np.asarray(conditions)[held_out], odd_counts, modes, list(fusions))
    goal_fusion = "egnms_floor"
    end_to_end = [m for m in modes if MODES[m].end_to_end]
    return {
        "config": args_summary,
        "protocol": {
            "matching": "class-aware greedy by score, IoU >= 0.5, detections with conf >= 0.25",
            "class_mapping": "DAWN VOC names are COCO names -> COCO ids (cadenet_safety.detections.COCO_ID); "
                             "only detections of DAWN's classes are scored: " +
                             ", ".join(Detections().class_name(c) for c in scoring.EVALUATED_CLASSES),
            "vehicle_view": "optional extra: car, truck, bus, train merged into one class",
            "macro": "mean of per-image values; the paper's Table II F1 columns are macro F1",
            "micro": "pooled TP/FP/FN",
            "flags": "F0 |dF1| < 0.01, F1 dF1 >= +0.01, F2 dF1 <= -0.01 (per image)",
            "fused": "EG-NMS(C1 as safety, C2 as quality, PEE map of the original, IoU 0.45); all kept boxes scored",
            "held_out": "odd-index images (index in DAWN order): the half not used for tuning",
        },
        "images": len(results), "failures": failures,
        "experience": experience_note,
        "modes": {m: {"label_source": MODES[m].label_source, "variant": MODES[m].variant,
                      "alternatives": list(MODES[m].alternatives), "choice": MODES[m].choice,
                      "description": MODES[m].description, "end_to_end": MODES[m].end_to_end,
                      "cape_variant": VARIANTS[MODES[m].variant].description,
                      "routes": {c: list(VARIANTS[MODES[m].variant].route(c)) for c in CONDITIONS}} for m in modes},
        "fusion": {"score_floors": dict(floors), "goal_fusion": goal_fusion, "curves": dict(curves),
                   "floor_rule": f"per goal mode, the highest fused recall on the even half with precision >= "
                                 f"C1's - {FLOOR_PRECISION_MARGIN}; other modes take the headline's floor"},
        "tables": tables, "vehicle_tables": vehicle_tables, "held_out_tables": odd_tables,
        "wem": wem_table(results), "experience_accuracy": experience_tables(results),
        "paper": {"table_ii": PAPER_TABLE_II, "micro": PAPER_MICRO},
        "headline": headline,
        "goals": {m: goal_check(tables[m], goal_fusion) for m in end_to_end},
        "goals_paper_fusion": {m: goal_check(tables[m], "egnms") for m in end_to_end},
        "goals_held_out": {m: goal_check(odd_tables[m], goal_fusion) for m in end_to_end if odd_tables},
        "speed": {"wall_s": wall_s, "images_per_s": len(results) / wall_s if wall_s > 0 else float("nan"),
                  "stages": evaluator.clock.summary(),
                  "cache_hits": dict(evaluator.cache.hits), "cache_misses": dict(evaluator.cache.misses)},
        "per_image": image_records(results, counts, modes, list(fusions)),
    }


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--limit", type=int, default=0, help="first N images of each condition (0 = all)")
    parser.add_argument("--split", choices=("all", "even", "odd"), default="all",
                        help="every image, or the even-index (tuning) / odd-index (held-out) half")
    parser.add_argument("--run", default="dawn_eval", help="run name: results go to <output>/<run>")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results"))
    parser.add_argument("--cache", type=pathlib.Path, default=pathlib.Path("results/.cache/evaluate_dawn.sqlite3"),
                        help="SQLite cache of WEM/PEE, enhanced-image hashes and detections")
    parser.add_argument("--no-cache", action="store_true", help="keep the cache in memory only")
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES), metavar="MODE",
                        help=f"routing modes (default: all): {', '.join(MODES)}")
    parser.add_argument("--headline", default=None, help="the end-to-end mode the report leads with")
    parser.add_argument("--experience-predictions", type=pathlib.Path, default=None,
                        help="JSON of the experience stream's k-NN leave-one-out label per image")
    parser.add_argument("--model", default="yolo11n", help="detector for C1 and C2 (offline: yolo11n)")
    parser.add_argument("--image-size", type=int, default=640)
    parser.add_argument("--no-panels", action="store_true", help="skip the qualitative [GT | C1 | C2] panels")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--tune", action="store_true",
                        help="instead: try every TUNING_CANDIDATES filter on the even-index half, print the choice")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    root = args.dawn or default_dawn_root()
    if not root.is_dir():
        print(f"evaluate_dawn: DAWN not found at {root}; pass --dawn PATH or set $CADENET_SHARED", file=sys.stderr)
        return 2
    samples = select_samples(root, args.limit, args.split)
    if not samples:
        print(f"evaluate_dawn: no DAWN images under {root}", file=sys.stderr)
        return 2
    from cadenet_safety.detector import ModelNotFoundError

    try:
        detector, detector_id = make_detector(args.model, scoring.CONFIDENCE, NMS_IOU, args.image_size)
    except ModelNotFoundError as error:
        print(f"evaluate_dawn: {error}", file=sys.stderr)
        return 2
    if args.tune:
        return run_tuning(args, root, detector, detector_id)
    modes = [MODES[name] for name in args.modes]
    experience, experience_note = {}, "not asked for (no experience mode selected)"
    labels_start = time.perf_counter()
    if any(m.label_source in EXPERIENCE_VARIANT for m in modes):
        experience, experience_note = load_experience_labels(root, args.limit, args.experience_predictions,
                                                             not args.no_progress)
    labels_s = time.perf_counter() - labels_start
    skipped = [m.name for m in modes if m.label_source in EXPERIENCE_VARIANT
               and EXPERIENCE_VARIANT[m.label_source] not in experience]
    if skipped:
        print(f"evaluate_dawn: skipping mode(s) {', '.join(skipped)}: {experience_note}", file=sys.stderr)
    modes = [m for m in modes if m.name not in skipped]
    print(f"evaluate_dawn: {len(samples)} images from {root}; detector {detector_id}; modes "
          f"{', '.join(m.name for m in modes)}")
    cache = EvaluationCache(None if args.no_cache else args.cache)
    try:
        results, evaluator, failures = run_evaluation(samples, detector, detector_id, cache, modes, experience,
                                                      not args.no_progress)
    finally:
        cache.close()
    if not results:
        print("evaluate_dawn: no image could be evaluated", file=sys.stderr)
        return 2
    mode_names = [m.name for m in modes if all(m.name in r.routes for r in results)]
    headline = args.headline or next((m for m in DEFAULT_HEADLINE if m in mode_names), None)
    if headline is not None and headline not in mode_names:
        print(f"evaluate_dawn: headline mode {headline!r} did not run; modes: {mode_names}", file=sys.stderr)
        return 2
    fusion_start = time.perf_counter()
    curves = {}
    if any(r.index % 2 == 0 for r in results):  # the floor is chosen on the even half
        curves = {m: floor_curve(results, m) for m in dict.fromkeys([*GOAL_MODES, headline]) if m in mode_names}
    chosen = {m: choose_floor(curve) for m, curve in curves.items()}
    default_floor = chosen.get(headline, 0.0)
    floors = {m: chosen.get(m, default_floor) for m in mode_names}
    add_fusions(results, mode_names, floors)
    evaluator.clock.record("fusion", time.perf_counter() - fusion_start)
    args_summary = {"dawn": str(root), "limit_per_condition": args.limit, "split": args.split,
                    "detector": detector_id, "model": args.model, "paper_detector": "YOLOv11m",
                    "confidence": scoring.CONFIDENCE, "match_iou": scoring.IOU_THRESHOLD, "nms_iou": NMS_IOU,
                    "deadband": scoring.DEADBAND, "cache": None if args.no_cache else str(args.cache),
                    "filters": sorted(FILTERS), "cpu_count": os.cpu_count()}
    wall = time.perf_counter() - start
    metrics = build_metrics(results, evaluator, failures, mode_names, floors, args_summary, wall, experience_note,
                            headline, curves)
    metrics["speed"]["experience_labels_s"] = labels_s
    from cadenet_quality import report

    output = args.output / args.run
    paths = report.write_report(output, metrics, results, panels=not args.no_panels)
    metrics["speed"]["wall_s_with_report"] = time.perf_counter() - start
    (output / "metrics.json").write_text(json.dumps(metrics, indent=1, default=_json_default))
    print(report.console_summary(metrics))
    print(f"wrote {output / 'metrics.json'}, {paths['report']} and {len(paths['figures'])} figures")
    return 0


def run_tuning(args, root: pathlib.Path, detector, detector_id: str) -> int:
    """``--tune``: every candidate on the even-index half, GT routing; prints and writes tuning.json."""
    samples = select_samples(root, args.limit, "even")
    modes = tuning_modes()
    cache = EvaluationCache(None if args.no_cache else args.cache)
    try:
        results, _, _ = run_evaluation(samples, detector, detector_id, cache, modes, None, not args.no_progress,
                                       "tuning (even half)")
    finally:
        cache.close()
    table = tune_cape(results, modes)
    print(f"\nCAPE tuning on the even-index half ({len(results)} images), GT routing: macro dF1 / micro dRecall / "
          f"micro dPrecision per candidate")
    for condition, row in table.items():
        print(f"{condition} ({row['images']} images): choice {row['choice']}, alternative {row['alternative']}")
        for name, values in sorted(row["candidates"].items(), key=lambda kv: -kv[1]["delta_macro_f1"]):
            print(f"  {name:<12}{values['delta_macro_f1']:+.4f}  {values['delta_recall']:+.4f}  "
                  f"{values['delta_precision']:+.4f}  flags {'/'.join(map(str, values['flags'].values()))}")
    output = args.output / args.run
    output.mkdir(parents=True, exist_ok=True)
    (output / "tuning.json").write_text(json.dumps({"rule": f"per condition the candidate with the largest "
                                                            f"macro dF1 if > {TUNING_MIN_GAIN}, else identity",
                                                    "split": "even", "detector": detector_id,
                                                    "candidates": TUNING_CANDIDATES, "conditions": table},
                                                   indent=1, default=_json_default))
    print(f"wrote {output / 'tuning.json'}")
    return 0


def _json_default(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


if __name__ == "__main__":
    sys.exit(main())
