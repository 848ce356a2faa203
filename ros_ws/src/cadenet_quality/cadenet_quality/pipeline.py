"""
The quality stream (the paper's Thread Q) on one frame, ROS-free.

    WEM -> resolve condition -> PEE -> CAPE -> re-detect -> EG-NMS -> proxy quality

:class:`QualityPipeline` takes a uint8 BGR frame, the safety detections of *the same* frame (None
when they never came) and optionally the latched weather of the experience stream, and returns a
:class:`QualityResult`: the fused detections, the quality detections, the condition (with its
severity and source), the CAPE filter and its parameters, the proxy quality signal and the time
of every stage.

Routing. WEM estimates the condition; when its top-2 spread is under ``top2_threshold`` a fresh
latched label replaces it (:func:`cadenet_quality.wem.resolve_condition`). CAPE then runs the
filter of ``DEFAULT_ROUTING`` for that condition, unless the latched weather is fresh, names the
*same* condition and recommends a registered filter (the paper's k-NN rec*): then that filter runs
with the recommended parameters (a recommendation the filter rejects falls back to the routing,
noted in ``QualityResult.notes``). The pipeline's CAPE switches (``guided_filter``,
``brightness_gate``) are passed to every filter that has them and win over a recommendation, so
their effect can be measured.

Proxy quality signal (``confidence_delta``, the paper's "confidence delta" fed to the SED): the
mean per-object change of confidence from the original to the enhanced frame. Objects are the
original frame's detections plus the enhanced frame's detections that match none of them (same
class, IoU >= ``proxy_match_iou`` = 0.5). An original detection scores (best matching enhanced
confidence, 0 if none) - (its confidence); an unmatched enhanced one scores + its confidence. So a
found object counts up, a lost one down, a re-found one by its confidence change; 0 with no
objects at all; NaN when the original frame's detections are unknown (safety detections missing
and ``redetect_original`` off). The original frame's detections are the safety stream's (the
paper's), or with ``redetect_original`` the quality detector run on the original frame as well
(one more inference, but a delta of the enhancement alone rather than of enhancement + detector).

The detector is injected: any callable ``bgr -> Detections`` or an object with ``.detect``;
:func:`make_quality_detector` builds the real one (YOLO11m where its weights can be had, else the
offline YOLO11n).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
import time

import numpy as np

from cadenet_common.detections import Detections, iou_matrix, STREAM_QUALITY
from cadenet_common.parameters import check_fields, parameter
from cadenet_quality.cape import enhance, Enhancement, filter_for, FILTERS, ROUTINGS, TUNED_ALTERNATIVES
from cadenet_quality.egnms import NMS_IOU
from cadenet_quality.fusion import fuse, FusionConfig, View
from cadenet_quality.pee import reliability_map, RELIABILITY_MODES, ReliabilityMap
from cadenet_quality.tiles import cut_by_tile_edge, pack_tiles, tile_grid, to_frame, unpack
from cadenet_quality.view_detection import ViewDetection
from cadenet_quality.wem import estimate_weather, LatchedWeather, resolve_condition, WeatherEstimate, WemConfig

# in order; ``detect``: the wall time of the frame's views (the enhanced frame, the original with
# redetect_original, the tiles: one batch, see view_detection); ``detect_tiles``: tiles detected after a selection
STAGES = ("wem", "pee", "cape", "detect", "wait_safety", "select", "detect_tiles", "fuse", "proxy")
CAPE_SWITCHES = ("guided_filter", "brightness_gate")
SELECTIONS = ("none", "gate", "choice")
WEATHER_PRIORITIES = ("latched", "wem")
TILE_SOURCES = ("enhanced", "original")


@dataclass(frozen=True)
class QualityConfig:
    """
    Everything the quality stream is tuned by.

    The paper's constants are the defaults of its modules (WEM, PEE, CAPE, EG-NMS); the pipeline's own choices
    (routing by the latched weather, the tuned routing, tiles, weighted box fusion and its thresholds) were made on
    DAWN's even half (``evaluate_pipeline --split even``); ``PRESETS["paper"]`` is the paper's Thread Q.
    """

    wem: WemConfig = WemConfig()
    weather_priority: str = parameter("latched", "latched: route by the experience stream's latched label "
                                                 "whenever it is fresh, by WEM otherwise (ours; the latched label "
                                                 "is about twice as accurate on DAWN); wem: the paper's rule, WEM "
                                                 "unless its top-2 spread is under top2_threshold",
                                      choices=WEATHER_PRIORITIES, dynamic=True)
    top2_threshold: float = parameter(0.15, "paper: below this top-2 spread take the experience stream's latched "
                                            "label", (0.0, 1.01), dynamic=True)
    weather_max_age_s: float = parameter(30.0, "a latched weather received longer ago than this (s, node clock) is "
                                               "ignored: the experience stream has stopped (the weather itself "
                                               "changes over minutes)", (0.0, 1e6), dynamic=True)
    patch: int = parameter(16, "paper: PEE patch size, px", (1, 1024), dynamic=True)
    bins: int = parameter(16, "paper: PEE histogram bins", (2, 256), dynamic=True)
    reliability_mode: str = parameter("normalised_entropy", "normalised_entropy: R = H/log2(bins), high on texture "
                                      "(the paper's text); paper_formula: the literal R = 1 - H/log2(bins)",
                                      choices=RELIABILITY_MODES, dynamic=True)
    guided_filter: bool = parameter(True, "refine the DCP transmission with a guided filter", dynamic=True)
    brightness_gate: bool = parameter(True, "night fog (low mean L) gets CLAHE instead of DCP", dynamic=True)
    honour_recommendation: bool = parameter(False, "run the experience stream's recommended filter and parameters "
                                                   "(the paper's rec*) when it is fresh and for the same condition; "
                                                   "off: it overrides the routing chosen on the tuning half, and its "
                                                   "gain cannot be measured there (the database is that half)",
                                            dynamic=True)
    nms_iou: float = parameter(NMS_IOU, "paper: EG-NMS IoU", (0.0, 1.0), dynamic=True)
    score_floor: float = parameter(0.17, "drop weighted scores below this before EG-NMS (the paper has none: 0; "
                                         "0.17 chosen by evaluate_dawn on DAWN's even half)", (0.0, 1.0), dynamic=True)
    cape_routing: str = parameter("tuned", "condition -> filter table: default = the paper's (fog DCP, rain "
                                           "derain, sand/snow CLAHE), tuned = cape.TUNED_ROUTING",
                                  choices=tuple(ROUTINGS), dynamic=True)
    enhancement_selection: str = parameter("none", "none: always publish the enhanced frame's detections; gate: "
                                                   "only if their confidence delta over the original frame is > "
                                                   "0; choice: the better of the routed and the alternative "
                                                   "filter by that delta (one more inference)",
                                           choices=SELECTIONS, dynamic=True)
    proxy_match_iou: float = parameter(0.5, "IoU making an original and an enhanced detection one object for the "
                                            "confidence delta", (0.0, 1.0), dynamic=True)
    redetect_original: bool = parameter(False, "proxy from the quality detector on the original frame too (one "
                                               "more inference) instead of the safety detections; with fusion "
                                               "wbf it is one more view", dynamic=True)
    proxy_min_score: float = parameter(0.25, "the proxy quality signal and the selection compare the detections "
                                             "at or above this confidence (the safety stream's threshold)",
                                       (0.0, 1.0), dynamic=True)
    tile_rows: int = parameter(2, "rows of overlapping tiles re-detected at a larger scale (0 = no tiles; one "
                                  "row is centred on the frame: the horizon band)", (0, 8), dynamic=True)
    tile_cols: int = parameter(2, "columns of tiles (0 = no tiles)", (0, 8), dynamic=True)
    tile_fraction: float = parameter(0.6, "tile side as a fraction of the frame side", (0.05, 1.0), dynamic=True)
    tile_source: str = parameter("enhanced", "the frame the tiles are cut from", choices=TILE_SOURCES,
                                 dynamic=True)
    tiles_per_inference: int = parameter(1, "tiles packed side by side into one detector input (2: half the "
                                            "inferences, each tile seen at a smaller scale)", (1, 4),
                                         dynamic=True)
    fusion: FusionConfig = FusionConfig()

    def __post_init__(self):
        check_fields(self)


@dataclass
class QualityResult:
    """What the quality stream made of one frame."""

    fused: Detections               # the published detections: fusion scores, R, origin stream per box
    quality: Detections             # the quality detector on the enhanced frame (STREAM_QUALITY)
    original: Detections | None     # the detections of the original frame the proxy compares with
    weather: WeatherEstimate        # the resolved condition (what CAPE was routed by)
    wem: WeatherEstimate            # WEM's own estimate
    enhancement: Enhancement
    reliability: ReliabilityMap
    confidence_delta: float         # proxy quality signal (module doc); NaN if original is None
    stage_times: dict = field(default_factory=dict)  # s per stage, in STAGES order
    total_time: float = 0.0
    recommendation_used: bool = False
    notes: list = field(default_factory=list)
    views: list = field(default_factory=list)        # the quality views fused (cadenet_quality.fusion.View)
    inferences: int = 0                               # quality detector calls this frame

    @property
    def filter_name(self) -> str:
        return self.enhancement.filter_name

    @property
    def filter_parameters(self) -> dict:
        return self.enhancement.parameters


# Named configurations, as quality_node parameter values over its defaults (``-p quality_node:<name>:=<value>``):
# the baselines evaluate_graph runs beside the defaults, through the same node.
PRESETS: dict[str, dict] = {
    # the paper's Thread Q: WEM routing (latched label when ambiguous) to its CAPE, every enhanced frame's
    # detections at conf 0.25, EG-NMS without a floor
    "paper": {"weather_priority": "wem", "cape_routing": "default", "enhancement_selection": "none",
              "honour_recommendation": True, "score_floor": 0.0, "fusion": "egnms", "view_min_score": 0.25,
              "tile_rows": 0, "tile_cols": 0, "redetect_original": False},
    # CLAHE (2.0, 8x8, on L) on every frame, its detections alone
    "clahe": {"cape_routing": "clahe", "enhancement_selection": "none", "honour_recommendation": False,
              "fusion": "none", "view_min_score": 0.25, "tile_rows": 0, "tile_cols": 0, "redetect_original": False},
    # the original frame's (safety) and the CLAHE frame's detections, class-aware NMS at IoU 0.5
    "union": {"cape_routing": "clahe", "enhancement_selection": "none", "honour_recommendation": False,
              "fusion": "nms", "nms_iou": 0.5, "view_min_score": 0.25, "tile_rows": 0, "tile_cols": 0,
              "redetect_original": False},
}


def preset_values(name: str) -> dict:
    """Return a preset's parameter values (``PRESETS``); raises ValueError naming the known ones."""
    if name not in PRESETS:
        raise ValueError(f"unknown quality preset {name!r}; known: {sorted(PRESETS)}")
    return dict(PRESETS[name])


def confidence_delta(original: Detections, enhanced: Detections, match_iou: float = 0.5) -> float:
    """Return the proxy quality signal of the module doc: mean per-object confidence change."""
    if len(original) == 0 and len(enhanced) == 0:
        return 0.0
    match = (iou_matrix(original.boxes, enhanced.boxes) >= match_iou) & \
        (original.class_ids[:, None] == enhanced.class_ids[None, :])
    enhanced_scores = np.where(match, enhanced.scores[None, :], 0.0)
    refound = enhanced_scores.max(axis=1) if len(enhanced) else np.zeros(len(original))
    new = ~match.any(axis=0)
    total = float((refound - original.scores).sum() + enhanced.scores[new].sum())
    return total / (len(original) + int(new.sum()))


def choose_by_confidence_delta(original: Detections, candidates) -> int:
    """
    Return the test-time choice without ground truth.

    The candidate whose detections have the largest proxy quality signal (:func:`confidence_delta`) against the original
    frame's, or -1 (keep the original frame, delta 0 by definition) when none is above 0. The original frame's
    detections are the safety stream's, so a gate (one candidate) costs no extra inference; ``choice`` adds one (the
    routing's alternative filter, ``cape.TUNED_ALTERNATIVES``). Measured on DAWN by ``evaluate_dawn`` (modes ``*_gate``
    and ``*_choice``).
    """
    deltas = [confidence_delta(original, c) for c in candidates]
    best = int(np.argmax(deltas)) if deltas else -1
    return best if best >= 0 and deltas[best] > 0 else -1


def as_detect_function(detector):
    """``bgr -> Detections`` from a callable or an object with ``.detect``."""
    detect = getattr(detector, "detect", detector)
    if not callable(detect):
        raise TypeError(f"detector must be callable or have .detect, got {type(detector).__name__}")
    return detect


class QualityPipeline:
    """WEM -> resolve -> PEE -> CAPE -> re-detect (frame, tiles) -> fusion -> proxy, for one frame at a time."""

    def __init__(self, detector, config: QualityConfig = QualityConfig(), clock=time.monotonic,
                 detector_size: int | None = None, views: ViewDetection | None = None):
        self.config = config
        self._detect = as_detect_function(detector)
        # the frame's views go through ``views`` (several detectors at once where that pays), else this detector alone
        self.views = views if views is not None else ViewDetection(self._detect, mode="sequential")
        self._clock = clock
        # the scale at which the detector sees an image: its own (``Detector.scale_for``: letterboxed into the
        # model's input shape), else a square input of ``detector_size`` over the image's longer side
        self.detector_size = int(detector_size or getattr(detector, "image_size", 0) or 640)
        self._scale_for = getattr(detector, "scale_for", None)
        self._inferences = 0

    def _filter_and_params(self, weather: WeatherEstimate, latched: LatchedWeather | None, now: float):
        name, params, recommended = filter_for(weather.condition, ROUTINGS[self.config.cape_routing]), {}, False
        if (self.config.honour_recommendation and latched is not None and latched.recommended_filter
                and latched.recommended_filter in FILTERS
                and (latched.condition or "").strip().lower() == weather.condition
                and latched.is_fresh(now, self.config.weather_max_age_s)):
            name, params, recommended = latched.recommended_filter, dict(latched.filter_parameters), True
        return name, params, recommended

    def _switches_for(self, name: str) -> dict:
        known = FILTERS[name].default_params
        return {switch: float(getattr(self.config, switch)) for switch in CAPE_SWITCHES if switch in known}

    def _enhance(self, bgr, weather, latched, now, notes):
        name, params, recommended = self._filter_and_params(weather, latched, now)
        try:
            return enhance(bgr, weather.condition, weather.severity, filter_name=name,
                           params={**params, **self._switches_for(name)}), recommended
        except ValueError as error:
            if not recommended:
                raise
            notes.append(f"recommended {name} {params} rejected ({error}); used the default routing")
            name = filter_for(weather.condition, ROUTINGS[self.config.cape_routing])
            return enhance(bgr, weather.condition, weather.severity, filter_name=name,
                           params=self._switches_for(name)), False

    def _select(self, bgr, weather, enhancement, quality, original):
        """
        Keep the enhancement whose detections gain confidence over the original frame's.

        else the original frame (its detections relabelled as this stream's): enhancement that does not help is not
        published.
        """
        candidates = [(enhancement, quality)]
        alternative = TUNED_ALTERNATIVES.get(weather.condition) if self.config.enhancement_selection == "choice" \
            else None
        if alternative is not None:
            name, params = alternative
            other = enhance(bgr, weather.condition, weather.severity, filter_name=name,
                            params={**params, **self._switches_for(name)})
            candidates.append((other, self._detect_quality(other.image)))
        floor = self.config.proxy_min_score
        pick = choose_by_confidence_delta(_at_least(original, floor), [_at_least(q, floor) for _, q in candidates])
        if pick >= 0:
            return (*candidates[pick], False)
        kept = enhance(bgr, weather.condition, weather.severity, filter_name="identity")
        return kept, original.with_stream(STREAM_QUALITY), True

    def _detect_quality(self, bgr) -> Detections:
        return self._as_quality(self._detect(bgr))

    def _scale(self, width: int, height: int) -> float:
        if self._scale_for is not None:
            return float(self._scale_for(width, height))
        return self.detector_size / max(width, height, 1)

    def _tile_jobs(self, image: np.ndarray) -> list[tuple[np.ndarray, object]]:
        """Return the tiles' detector inputs, each with the function turning its detections into its Views."""
        config = self.config
        height, width = image.shape[:2]
        tiles = tile_grid(width, height, config.tile_rows, config.tile_cols, config.tile_fraction)
        margin, weight, jobs = config.fusion.tile_edge_margin, config.fusion.weight_tiles, []
        for start in range(0, len(tiles), config.tiles_per_inference):
            group = tiles[start:start + config.tiles_per_inference]
            if len(group) == 1:
                def views_of_tile(found, tile=group[0], name=f"tile{start}"):
                    detections = to_frame(found, tile)
                    return [View(name, detections, weight, region=tile.box,
                                 scale=self._scale(tile.x1 - tile.x0, tile.y1 - tile.y0),
                                 cut=cut_by_tile_edge(detections.boxes, tile, margin))]
                jobs.append((group[0].crop(image), views_of_tile))
                continue
            canvas, placements = pack_tiles(image, group)

            def views_of_pack(found, placements=placements, start=start,
                              scale=self._scale(canvas.shape[1], canvas.shape[0])):
                views = []
                for offset, placement in enumerate(placements):
                    detections, cut = unpack(found, placement, margin)
                    views.append(View(f"tile{start + offset}", detections, weight, region=placement.tile.box,
                                      scale=scale, cut=cut))
                return views
            jobs.append((canvas, views_of_pack))
        return jobs

    def _detect_views(self, images) -> list[Detections]:
        """Detect ``images`` as one batch; return their quality detections."""
        return [self._as_quality(d) for d in self.views.start(images).results()]

    def _as_quality(self, detections) -> Detections:
        self._inferences += 1
        if not isinstance(detections, Detections):
            raise TypeError(f"the quality detector returned {type(detections).__name__}, not Detections")
        return detections.with_stream(STREAM_QUALITY)

    def process(self, bgr: np.ndarray, safety, latched: LatchedWeather | None = None,
                now: float | None = None) -> QualityResult:
        """
        One frame. ``now`` is on the clock of ``latched.received_at`` (default: the pipeline's clock).

        ``safety`` is the frame's safety Detections, None, or a callable returning them (or None)
        that is called only when the fusion needs them, once the frame's views are being detected, so a node waits
        for late safety detections while they are (stage ``wait_safety``: the time spent waiting, beside ``detect``).
        """
        config = self.config
        now = self._clock() if now is None else now
        times, notes = {}, []
        self._inferences = 0
        start = stage = time.perf_counter()

        def lap(name):
            nonlocal stage
            current = time.perf_counter()
            times[name] = current - stage
            stage = current

        wem = estimate_weather(bgr, config.wem)
        weather = resolve_condition(wem, latched, now, config.weather_max_age_s, config.top2_threshold,
                                    prefer_latched=config.weather_priority == "latched")
        lap("wem")
        rmap = reliability_map(bgr, config.patch, config.bins, config.reliability_mode)
        lap("pee")
        enhancement, recommended = self._enhance(bgr, weather, latched, now, notes)
        lap("cape")
        # One batch of views, started before the wait for the safety detections (it runs meanwhile on other threads
        # where there are several detectors): the enhanced frame, the original frame (redetect_original) and the
        # tiles, unless the tiles are cut from a frame the selection below may still replace.
        tiles_on = bool(config.tile_rows and config.tile_cols)
        tiles_now = tiles_on and (config.enhancement_selection == "none" or config.tile_source == "original")
        images = [enhancement.image] + ([bgr] if config.redetect_original else [])
        tile_jobs = self._tile_jobs(bgr if config.tile_source == "original" else enhancement.image) if tiles_now else []
        batch = self.views.start(images + [image for image, _ in tile_jobs])
        waited = 0.0
        if callable(safety):
            waited = time.perf_counter()
            safety = safety()
            waited = time.perf_counter() - waited
        found = [self._as_quality(d) for d in batch.results()]
        times["detect"] = batch.wall_time
        if waited:
            times["wait_safety"] = waited
        stage = time.perf_counter()
        quality, redetected = found[0], (found[1] if config.redetect_original else None)
        tile_found = found[len(images):]
        original = redetected if config.redetect_original else safety
        kept_original = False
        if config.enhancement_selection != "none" and original is not None:
            enhancement, quality, kept_original = self._select(bgr, weather, enhancement, quality, original)
            lap("select")
        height, width = bgr.shape[:2]
        full_scale = self._scale(width, height)
        wbf = config.fusion.fusion == "wbf"
        # the enhanced frame's view; a kept original frame is the safety (or re-detected) view already under wbf
        views = [] if (wbf and kept_original) else [View("enhanced", quality, config.fusion.weight_enhanced,
                                                         scale=full_scale)]
        if wbf and redetected is not None:
            views.append(View("original", redetected, config.fusion.weight_original, scale=full_scale))
        if tiles_on and not tiles_now:  # cut from the frame the selection kept
            tile_jobs = self._tile_jobs(enhancement.image)
            tile_found = self._detect_views([image for image, _ in tile_jobs])
            lap("detect_tiles")
        for (_, views_of), detections in zip(tile_jobs, tile_found):
            views += views_of(detections)
        fused = fuse(safety, views, rmap, config.fusion, config.nms_iou, config.score_floor, full_scale)
        lap("fuse")
        delta = (confidence_delta(_at_least(original, config.proxy_min_score),
                                  _at_least(quality, config.proxy_min_score), config.proxy_match_iou)
                 if original is not None else float("nan"))
        lap("proxy")
        return QualityResult(fused=fused, quality=quality, original=original, weather=weather, wem=wem,
                             enhancement=enhancement, reliability=rmap, confidence_delta=delta,
                             stage_times=times, total_time=time.perf_counter() - start,
                             recommendation_used=recommended, notes=notes, views=views,
                             inferences=self._inferences)


def _at_least(detections: Detections, score: float) -> Detections:
    return detections if score <= 0 else detections.select(detections.scores >= score)


def make_quality_detector(model: str = "yolo11m", fallback: str = "yolo11n", allow_download: bool = True,
                          confidence: float = 0.25, iou: float = 0.45, image_size: int = 640,
                          device: str = "cpu", threads: int = 0, compiled_cache: str | None = None):
    """
    Return the quality Detector and a line saying what was loaded and why.

    ``model`` (the paper's YOLOv11m) is used if its weights are local, or, with
    ``allow_download``, downloadable; otherwise ``fallback`` (offline: the YOLO11n in
    ../shared/models). Raises ModelNotFoundError if neither can be had. ``threads`` > 0: an OpenVINO IR is compiled
    for that many inference threads; ``compiled_cache``: where OpenVINO keeps it compiled (the node's
    ``compiled_model_cache``).
    """
    from cadenet_common.detector import Detector
    from cadenet_common.model_files import choose_model, DEFAULT_MODEL, ModelNotFoundError, resolve_local_model

    make = partial(Detector, confidence=confidence, iou=iou, image_size=image_size, device=device,
                   stream=STREAM_QUALITY, threads=threads, compiled_cache=compiled_cache)
    reason = f"no local weights for {model!r}, download not allowed"
    if resolve_local_model(model) is not None or allow_download:
        try:
            detector = make(model, allow_download=allow_download)
            return detector, f"quality detector {model!r} from {detector.source}"
        except ModelNotFoundError:
            if not fallback:
                raise
            reason = f"no local weights for {model!r} and its download failed"
    if not fallback:
        raise ModelNotFoundError(f"{reason}, and no fallback model given")
    fallback, why = choose_model(fallback, DEFAULT_MODEL)  # a model `make models` derives, else the shipped one
    detector = make(fallback, allow_download=allow_download)
    return detector, f"quality detector fallback {fallback!r} from {detector.source} ({reason}" + \
        (f"; {why})" if why else ")")
