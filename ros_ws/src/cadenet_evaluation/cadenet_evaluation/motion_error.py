"""
motion_error: the camera-motion estimate's real error, measured on real frames, as a model for the MOT17 benchmark.

    python -m cadenet_evaluation.motion_error                   # 32 DAWN stills per condition, dash-cam, synthetic
    python -m cadenet_evaluation.motion_error --limit 0         # the whole even half of DAWN (~15 min on one core)
    python -m cadenet_evaluation.motion_error --sources dawn --rates 10 --limit 4     # a quick look

The tracker benchmark gives the tracker, on moving-camera MOT17 sequences, the camera motion its ground truth
implies (``benchmark_tracker.ground_truth_motion``): an oracle. The node has only
:class:`cadenet_common.camera_motion.CameraMotionEstimator`. MOT17 here has no images, so this module measures the
estimator on real frames, run as the safety node runs it (``CameraMotionConfig()``, on the detector's downscaled
640-px view, boxes masked), and fits a :class:`MotionErrorModel` that :func:`apply` puts on the oracle motion.

Sources (each frame pair compared with a motion that is known, or with a reference):

``dawn_10fps``, ``dawn_30fps``  Moving-camera clips of the EVEN half of DAWN (:mod:`cadenet_bag.moving_clips`,
    the default ClipMotion: zoom, drift, shake, sensor noise; JPEG frames as ``evaluate_clips`` plays them), the
    true frame-to-frame affine known exactly from the crop windows. The boxes passed are the clip's ground truth
    moved with the crop: a stand-in for the detector's boxes. The scene is a still: only the camera moves.
``dashcam``  Real driving video (``<shared>/video/*.mp4``: moving cars, parallax) with the real safety detector's
    boxes; no true motion exists, so the estimate is compared with an offline reference (SIFT on the full frame,
    4,000 features, ratio test, RANSAC similarity at 1 px, boxes masked). This is agreement with a reference, not
    error: a forward-moving camera sees depth-dependent motion that no similarity is exactly. ``dashcam_orb`` is a
    second reference (ORB, 5,000 features) against the first: the references' own disagreement.
``synthetic``  Dash-cam frames warped by a known random similarity: real texture, known motion, no parallax.

Error measure of a pair (estimate A, truth T, a W x H frame): the mean distance between A(p) and T(p) over a 5 x 5
grid spanning the frame, divided by H (so that it transfers to MOT17's 1080p and 480p frames), against the
motion's magnitude, the mean |T(p) - p| / H over the same grid. The error affine E = A T^-1 is also split into its
similarity parameters about the frame centre: translation (dx, dy) / H, log scale and rotation. A pair fails when
the estimate is not valid (the tracker then gets no motion) or a scene change is flagged inside a clip.

The JSON's ``model`` (DAWN, both rates pooled: the one source with true motion) or another of ``models`` goes on the
oracle motion of a sequence as::

    model = MotionErrorModel.from_dict(json.loads(path.read_text())["model"])
    noisy = apply(ground_truth_motion(sequence), model, np.random.default_rng(seed), sequence.width, sequence.height)
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, fields, replace
import json
import pathlib
import sys
import time

import cv2
import numpy as np

from cadenet_common.camera_motion import (affine_to_frame, CameraMotionConfig, CameraMotionEstimator, compose,
                                          IDENTITY, invert, MotionEstimate, read_video_frames, scale_of,
                                          transform_points)

GRID_STEPS = 5  # the error grid: GRID_STEPS x GRID_STEPS points spanning the frame, corners included
VIEW_SIZE = 640  # the safety detector's input side: the node estimates on the detector's downscaled copy
SAFETY_CONFIDENCE = 0.25  # safety_node's default confidence: the boxes it publishes and masks
MOTION_BINS = (0.0, 0.0025, 0.005, 0.01, 0.02, 0.04, 0.08, np.inf)  # motion magnitude / frame height
PARAMETERS = ("dx", "dy", "log_scale", "rotation")  # the error affine's similarity parameters (see module doc)
MAD_TO_STD = 1.4826  # std of a normal distribution per median absolute deviation
EXTRA_KEY = "extra"  # --save-pairs: the counts beside the pairs (clip starts, videos), as JSON


# --------------------------------------------------------------------------- the error measure

def grid_points(width: float, height: float, steps: int = GRID_STEPS) -> np.ndarray:
    """Return (steps * steps, 2) points spanning the frame, corners included."""
    xs, ys = np.meshgrid(np.linspace(0.0, width, steps), np.linspace(0.0, height, steps))
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def displacement_error(estimated: np.ndarray, true: np.ndarray, width: float, height: float) -> float:
    """Return the mean distance between the grid mapped by ``estimated`` and by ``true``, over the frame height."""
    grid = grid_points(width, height)
    distances = np.linalg.norm(transform_points(estimated, grid) - transform_points(true, grid), axis=1)
    return float(distances.mean() / height)


def motion_magnitude(true: np.ndarray, width: float, height: float) -> float:
    """Return the mean displacement of the grid under ``true``, over the frame height (the error of no motion)."""
    return displacement_error(true, IDENTITY, width, height)


def similarity_parameters(affine: np.ndarray, width: float, height: float) -> np.ndarray:
    """
    Return (dx, dy, log scale, rotation) of a near-similarity about the frame centre; dx, dy over the height.

    About the centre, not the origin: an error in scale or rotation then does not show up as a translation too.
    """
    affine = np.asarray(affine, np.float64)
    centre = np.array([width / 2.0, height / 2.0])
    shift = (transform_points(affine, centre)[0] - centre) / height
    linear = affine[:, :2]
    rotation = np.arctan2(linear[1, 0] - linear[0, 1], linear[0, 0] + linear[1, 1])
    return np.array([shift[0], shift[1], np.log(scale_of(affine)), rotation])


def similarity_affines(parameters: np.ndarray, width: float, height: float) -> np.ndarray:
    """Return the (N, 2, 3) similarities of (N, 4) (dx, dy, log scale, rotation) rows: the inverse of the above."""
    parameters = np.asarray(parameters, np.float64).reshape(-1, 4)
    scale = np.exp(parameters[:, 2])
    cos, sin = scale * np.cos(parameters[:, 3]), scale * np.sin(parameters[:, 3])
    linear = np.stack([np.stack([cos, -sin], axis=1), np.stack([sin, cos], axis=1)], axis=1)
    centre = np.array([width / 2.0, height / 2.0])
    # E(p) = L (p - c) + c + shift: the centre goes to c + shift
    offset = centre + parameters[:, :2] * height - linear @ centre
    return np.concatenate([linear, offset[:, :, None]], axis=2)


def pair_row(estimated: np.ndarray | None, true: np.ndarray, width: float, height: float, valid: bool,
             scene_change: bool = False, **extra) -> dict:
    """
    Return the measurement of one frame pair: magnitude, error, the error affine's parameters, valid, scene change.

    ``estimated`` None or not ``valid``: the tracker gets no motion, so ``error`` is that of the identity and the
    parameters are NaN. ``extra`` (scene id, position in it, condition, ...) is kept as it is.
    """
    ok = bool(valid) and estimated is not None
    used = np.asarray(estimated, np.float64) if ok else IDENTITY
    parameters = (similarity_parameters(compose(used, invert(true)), width, height) if ok
                  else np.full(4, np.nan))
    return {"magnitude": motion_magnitude(true, width, height), "error": displacement_error(used, true, width, height),
            **dict(zip(PARAMETERS, parameters)), "valid": ok, "scene_change": bool(scene_change), **extra}


def columns(rows: list) -> dict:
    """Return the rows (:func:`pair_row` dicts) as a dict of numpy columns; an empty dict for no rows."""
    if not rows:
        return {}
    return {key: np.array([row[key] for row in rows]) for key in rows[0]}


def measure_motion(estimated: dict, true: dict, width: float, height: float, scene_changes=()) -> dict:
    """
    Return the columns of ``estimated`` (frame -> affine; a missing frame failed) against ``true`` (frame -> affine).

    Every frame of ``true`` is a row; ``scene`` counts runs of consecutive frames, ``position`` is the frame.
    """
    frames = sorted(true)
    runs = np.cumsum(np.diff(np.r_[frames[0] - 1 if frames else 0, frames]) != 1)
    flagged = set(scene_changes)
    return columns([pair_row(estimated.get(frame), true[frame], width, height, frame in estimated,
                             frame in flagged, scene=int(run), position=int(frame))
                    for frame, run in zip(frames, runs)])


# --------------------------------------------------------------------------- the error model

@dataclass(frozen=True)
class MotionErrorModel:
    """
    The camera-motion estimate's error, as fitted by :func:`fit_model`; :func:`apply` draws from it.

    Per frame, the estimate is E T with T the true motion and E a similarity about the frame centre whose
    parameters are independent normals of std ``base + per_motion * m`` (m: the true motion's magnitude, mean grid
    displacement / frame height): translation per axis in fractions of the height, log scale, rotation in rad.
    With ``outlier_probability`` all four stds are ``outlier_scale`` times larger (RANSAC locking onto the wrong
    points). The standardised draws follow an AR(1) process of lag-1 ``correlation`` over consecutive frames. A
    frame fails (no estimate) with ``failure_probability``, after a failed frame with ``failure_persistence`` (a
    two-state Markov chain: a featureless scene fails for many frames in a row, DAWN's sand storms whole clips);
    ``scene_change_probability`` of all frames (among the failures) are also flagged as a scene change.
    """

    translation_std: float = 0.0
    translation_std_per_motion: float = 0.0
    log_scale_std: float = 0.0
    log_scale_std_per_motion: float = 0.0
    rotation_std: float = 0.0
    rotation_std_per_motion: float = 0.0
    outlier_probability: float = 0.0
    outlier_scale: float = 1.0
    correlation: float = 0.0
    failure_probability: float = 0.0
    failure_persistence: float = 0.0
    scene_change_probability: float = 0.0

    def __post_init__(self):
        values = asdict(self)
        if not all(np.isfinite(v) and v >= 0 for k, v in values.items() if k != "correlation"):
            raise ValueError(f"MotionErrorModel: every std and probability must be finite and >= 0, got {values}")
        if not (-1 < self.correlation < 1 and self.outlier_scale >= 1 and self.outlier_probability <= 1
                and self.scene_change_probability <= self.failure_probability <= 1
                and self.failure_persistence <= 1 and self.failure_onset() <= 1):
            raise ValueError("MotionErrorModel: needs -1 < correlation < 1, outlier_scale >= 1, scene_change_"
                             "probability <= failure_probability <= 1 and a persistence the failure rate allows, "
                             f"got {values}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> MotionErrorModel:
        """Return the model of a :meth:`to_dict` dict; unknown keys are an error (a typo must not pass as 0)."""
        unknown = set(values) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"MotionErrorModel: unknown fields {sorted(unknown)}")
        return cls(**{k: float(v) for k, v in values.items()})

    def failure_onset(self) -> float:
        """Return P(fail | the previous frame did not): what keeps the failure rate at ``failure_probability``."""
        p = self.failure_probability
        return p * (1.0 - self.failure_persistence) / (1.0 - p) if p < 1 else 1.0

    def stds(self, magnitudes) -> np.ndarray:
        """Return the (N, 4) core std of (dx, dy, log scale, rotation) at motion magnitudes (N,)."""
        m = np.asarray(magnitudes, np.float64).reshape(-1, 1)
        base = np.array([self.translation_std, self.translation_std, self.log_scale_std, self.rotation_std])
        slope = np.array([self.translation_std_per_motion, self.translation_std_per_motion,
                          self.log_scale_std_per_motion, self.rotation_std_per_motion])
        return base + slope * m


def ar1_noise(rng: np.random.Generator, count: int, width: int, correlation: float, starts: np.ndarray
              ) -> np.ndarray:
    """Return (count, width) standard normals, AR(1) of lag-1 ``correlation`` along axis 0, restarted at ``starts``."""
    noise = rng.standard_normal((count, width))
    innovation = np.sqrt(1.0 - correlation ** 2)
    for i in range(1, count):  # a loop over frames (a sequence's few hundred), each step a 4-vector
        if not starts[i]:
            noise[i] = correlation * noise[i - 1] + innovation * noise[i]
    return noise


def markov_failures(rng: np.random.Generator, model: MotionErrorModel, starts: np.ndarray) -> np.ndarray:
    """Return (N,) failed flags, the model's two-state chain, each run started at its stationary rate."""
    draw = rng.random(len(starts))
    failed = np.zeros(len(starts), bool)
    onset = model.failure_onset()
    for i in range(len(starts)):  # a loop over frames, as the AR(1): each flag depends on the one before
        chance = model.failure_probability if starts[i] else (model.failure_persistence if failed[i - 1] else onset)
        failed[i] = draw[i] < chance
    return failed


def sample_errors(model: MotionErrorModel, magnitudes: np.ndarray, rng: np.random.Generator,
                  starts: np.ndarray | None = None) -> np.ndarray:
    """Return (N, 4) error parameters (dx, dy, log scale, rotation) at the true motions' magnitudes (N,)."""
    magnitudes = np.asarray(magnitudes, np.float64).reshape(-1)
    count = len(magnitudes)
    starts = np.arange(count) == 0 if starts is None else np.asarray(starts, bool)  # default: one run
    noise = ar1_noise(rng, count, len(PARAMETERS), model.correlation, starts)
    outlier = rng.random(count) < model.outlier_probability
    return noise * model.stds(magnitudes) * np.where(outlier, model.outlier_scale, 1.0)[:, None]


def simulate(motion: dict, model: MotionErrorModel, rng: np.random.Generator, width: float, height: float
             ) -> tuple[dict, set]:
    """
    Return (frame -> noisy 2x3 affine, the frames flagged as a scene change) for ``motion`` (frame -> true affine).

    A failed frame has no entry (the tracker then sees no motion); frames not consecutive start a new AR(1) run.
    """
    frames = sorted(motion)
    if not frames:
        return {}, set()
    true = np.stack([np.asarray(motion[f], np.float64) for f in frames])
    magnitudes = np.array([motion_magnitude(t, width, height) for t in true])
    starts = np.r_[True, np.diff(frames) != 1]
    errors = similarity_affines(sample_errors(model, magnitudes, rng, starts), width, height)
    failed = markov_failures(rng, model, starts)
    cut_share = model.scene_change_probability / model.failure_probability if model.failure_probability else 0.0
    scene_change = failed & (rng.random(len(frames)) < cut_share)  # a subset of the failures
    noisy = {f: compose(e, t) for f, e, t, bad in zip(frames, errors, true, failed) if not bad}
    return noisy, {f for f, flag in zip(frames, scene_change) if flag}


def apply(motion: dict, model: MotionErrorModel, rng: np.random.Generator, width: float, height: float) -> dict:
    """Return the estimator's view of ``motion`` (frame -> 2x3 affine): noisy, failed frames left out."""
    return simulate(motion, model, rng, width, height)[0]


# --------------------------------------------------------------------------- fitting

def _binned_std(values: np.ndarray, magnitudes: np.ndarray, weights: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return (bin median magnitude, std, weight) in quantile bins of the magnitude; ``values`` (N,) or (N, K).

    The std about 0 (the errors have no bias worth a parameter): ``weights`` None, robust (1.4826 MAD); else the
    weighted RMS (the core's share of each pair, in the mixture's EM).
    """
    values = np.asarray(values, np.float64).reshape(len(magnitudes), -1)
    weights = None if weights is None else np.asarray(weights, np.float64)
    bins = int(np.clip(len(magnitudes) // 40, 1, 10))  # ten bins, each of 40 pairs at least
    edges = np.unique(np.quantile(magnitudes, np.linspace(0, 1, bins + 1)))
    index = np.clip(np.searchsorted(edges, magnitudes, side="right") - 1, 0, max(len(edges) - 2, 0))
    centres, stds, totals = [], [], []
    for b in np.unique(index):
        chosen = index == b
        total = chosen.sum() if weights is None else weights[chosen].sum()
        if total < 8:  # a std of fewer pairs is noise
            continue
        if weights is None:
            std = MAD_TO_STD * np.median(np.abs(values[chosen]))
        else:
            std = np.sqrt(np.sum(weights[chosen, None] * values[chosen] ** 2) / (total * values.shape[1]))
        centres.append(np.median(magnitudes[chosen]))
        stds.append(std)
        totals.append(total)
    return np.array(centres), np.array(stds), np.array(totals, np.float64)


def fit_line_std(values: np.ndarray, magnitudes: np.ndarray, weights: np.ndarray | None = None
                 ) -> tuple[float, float]:
    """
    Return (base, per_motion) of a std that grows linearly with the magnitude, fitted to the stds of bins.

    A weighted least-squares line through the bins (:func:`_binned_std`), clipped to base >= 0, per_motion >= 0.
    """
    centres, stds, totals = _binned_std(values, magnitudes, weights)
    if len(centres) == 0:
        return 0.0, 0.0
    constant = float(np.average(stds, weights=totals))
    if len(centres) < 3 or np.ptp(centres) <= 0:
        return constant, 0.0
    slope, base = np.polyfit(centres, stds, 1, w=np.sqrt(totals))
    if slope <= 0:
        return constant, 0.0
    if base < 0:  # through the origin
        return 0.0, float(np.sum(totals * centres * stds) / np.sum(totals * centres ** 2))
    return float(base), float(slope)


def _line(fit: tuple, magnitudes: np.ndarray) -> np.ndarray:
    return np.maximum(fit[0] + fit[1] * np.asarray(magnitudes, np.float64), 1e-12)


def outlier_responsibility(squared: np.ndarray, probability: float, scale: float, dimensions: int = 4
                           ) -> np.ndarray:
    """Return each pair's probability of being an outlier from its squared standardised error (a chi^2)."""
    squared = np.asarray(squared, np.float64)
    core = (1.0 - probability) * np.exp(-squared / 2.0)
    outer = probability / scale ** dimensions * np.exp(-squared / (2.0 * scale ** 2))
    return outer / np.maximum(core + outer, 1e-300)


def fit_stds(values: np.ndarray, magnitudes: np.ndarray, weights: np.ndarray | None = None) -> list:
    """Return the (base, per_motion) std lines of (dx, dy) pooled, log scale and rotation of (N, 4) parameters."""
    return [fit_line_std(values[:, :2], magnitudes, weights), fit_line_std(values[:, 2], magnitudes, weights),
            fit_line_std(values[:, 3], magnitudes, weights)]


def _squared_standardised(values: np.ndarray, magnitudes: np.ndarray, lines: list) -> np.ndarray:
    stds = np.stack([_line(lines[i], magnitudes) for i in (0, 0, 1, 2)], axis=1)
    return np.sum((values / stds) ** 2, axis=1)


def fit_errors(values: np.ndarray, magnitudes: np.ndarray, iterations: int = 100
               ) -> tuple[list, float, float, np.ndarray]:
    """
    Return (std lines, outlier probability, outlier scale, per-pair outlier responsibility) of (N, 4) parameters.

    EM of a two-component mixture: independent normals of std ``line(m)`` per parameter (the core), and the same
    ``scale`` times wider (the outliers), judged on all four parameters at once. It starts from robust fits (MAD in
    bins) and the pairs beyond chi^2_4 = 30 (1e-5 of a normal core); without such pairs, or when the two components
    merge (scale < 1.5) or the "outliers" become most pairs, there are none and the lines are the plain RMS fits.
    """
    values = np.asarray(values, np.float64).reshape(-1, 4)
    dimensions = values.shape[1]
    lines = fit_stds(values, magnitudes)
    squared = _squared_standardised(values, magnitudes, lines)
    far = squared > 30.0
    none = (fit_stds(values, magnitudes, np.ones(len(values))), 0.0, 1.0, np.zeros(len(values)))
    if far.sum() < 2:
        return none
    probability, scale = float(far.mean()), max(float(np.sqrt(np.mean(squared[far]) / dimensions)), 2.0)
    for _ in range(iterations):
        responsibility = outlier_responsibility(squared, probability, scale, dimensions)
        lines = fit_stds(values, magnitudes, 1.0 - responsibility)
        squared = _squared_standardised(values, magnitudes, lines)
        probability = float(responsibility.mean())
        scale = float(np.sqrt(np.sum(responsibility * squared) / max(dimensions * responsibility.sum(), 1e-12)))
        if probability < 1e-4 or probability > 0.5 or scale < 1.5:
            return none
    return lines, probability, scale, outlier_responsibility(squared, probability, scale, dimensions)


def _consecutive(scene: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (order, follows): the rows sorted by scene and position, and which sorted row follows the one before."""
    order = np.lexsort((position, scene))
    scene, position = scene[order], position[order]
    return order, (scene[1:] == scene[:-1]) & (position[1:] == position[:-1] + 1)


def failure_persistence(failed: np.ndarray, scene: np.ndarray, position: np.ndarray, rate: float) -> float:
    """Return P(fail | the previous pair of the scene failed); the rate itself (independent) when none did."""
    order, follows = _consecutive(scene, position)
    failed = np.asarray(failed, bool)[order]
    after_failure = follows & failed[:-1]
    return float(failed[1:][after_failure].mean()) if after_failure.any() else float(rate)


def lag_one_correlation(standardised: np.ndarray, scene: np.ndarray, position: np.ndarray, usable: np.ndarray
                        ) -> float:
    """Return the correlation of standardised errors (N, K) of consecutive pairs of a scene, both ``usable``."""
    order, follows = _consecutive(scene, position)
    z, usable = standardised[order], usable[order]
    follows = follows & usable[1:] & usable[:-1]
    if follows.sum() < 8:
        return 0.0
    first, second = z[:-1][follows].ravel(), z[1:][follows].ravel()
    return float(np.clip(np.corrcoef(first, second)[0, 1], -0.95, 0.95))


def fit_model(measured: dict) -> MotionErrorModel:
    """
    Return the MotionErrorModel of measured columns (:func:`columns`, :func:`measure_motion`).

    Failures from every pair; from the valid ones the core stds and the outliers (:func:`fit_errors`) and the AR(1)
    correlation of the core pairs' standardised errors.
    """
    if not measured:
        return MotionErrorModel()
    valid = measured["valid"].astype(bool)
    failure = float(1.0 - valid.mean())
    scene_change = float(min(measured["scene_change"].astype(bool).mean(), failure))
    persistence = failure_persistence(~valid, measured["scene"], measured["position"], failure)
    if valid.sum() < 8:
        return MotionErrorModel(failure_probability=failure, failure_persistence=persistence,
                                scene_change_probability=scene_change)
    m = measured["magnitude"][valid]
    values = np.stack([measured[name][valid] for name in PARAMETERS], axis=1)
    (translation, log_scale, rotation), probability, scale, responsibility = fit_errors(values, m)
    model = MotionErrorModel(translation[0], translation[1], log_scale[0], log_scale[1], rotation[0], rotation[1],
                             probability, max(scale, 1.0), 0.0, failure, persistence, scene_change)
    standardised = values / np.maximum(model.stds(m), 1e-12)
    correlation = lag_one_correlation(standardised, measured["scene"][valid], measured["position"][valid],
                                      responsibility < 0.5)
    return replace(model, correlation=correlation)


# --------------------------------------------------------------------------- running the estimator as the node does

def node_view(image: np.ndarray, view_size: int = VIEW_SIZE) -> tuple[np.ndarray, tuple | None]:
    """
    Return the safety detector's downscaled copy of a frame and its (sx, sy) scale; (image, None) if not shrunk.

    What ``Detector.last_view`` hands the node: the frame letterboxed into the model's input, without the padding
    (the same resize, ``cv2.INTER_LINEAR``); here without running the detector.
    """
    from cadenet_common.detector import Letterbox

    height, width = image.shape[:2]
    letterbox = Letterbox(height, width, view_size, view_size)
    if max(letterbox.scale_xy) >= 1.0:
        return image, None
    return cv2.resize(image, letterbox.resized, interpolation=cv2.INTER_LINEAR), letterbox.scale_xy


def estimate_as_node(estimator: CameraMotionEstimator, image: np.ndarray, boxes: np.ndarray | None,
                     view: tuple | None = None) -> MotionEstimate:
    """
    Return the estimate of ``image`` as safety_node's MotionPublisher makes it, in full-frame pixels.

    ``view`` (the detector's downscaled copy, its scale) is used when it is at least ``analysis_width`` wide, the
    boxes scaled onto it and the motion scaled back (``affine_to_frame``); else the full frame.
    """
    boxes = np.zeros((0, 4)) if boxes is None else np.asarray(boxes, np.float64).reshape(-1, 4)
    if view is None or view[1] is None or estimator.config.analysis_width > view[0].shape[1]:
        return estimator.update(image, boxes)
    sx, sy = view[1]
    estimate = estimator.update(view[0], boxes * np.array([sx, sy, sx, sy]))
    return replace(estimate, affine=affine_to_frame(estimate.affine, sx, sy))


def jpeg_round_trip(image: np.ndarray, quality: int) -> np.ndarray:
    """Return ``image`` encoded as JPEG at ``quality`` and decoded (as a compressed camera stream delivers it)."""
    if quality <= 0:
        return image
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return cv2.imdecode(data, cv2.IMREAD_COLOR) if ok else image


# --------------------------------------------------------------------------- sources

def measure_dawn_clips(samples: list, rate: float, motion=None, config: CameraMotionConfig | None = None,
                       seed: int = 0, jpeg_quality: int = 90, progress=None) -> tuple[dict, dict]:
    """
    Return (columns, clip-start counts) of the estimator on one moving clip per DAWN sample at ``rate`` fps.

    The clips run one after the other through one estimator, as the node sees a bag of them; a clip's first frame
    is a real scene change (counted in the second result), every later one a pair measured against the affine the
    crop windows imply, the clip's moved ground truth passed as the detections.
    """
    from cadenet_bag.moving_clips import (ClipMotion, crop_windows, frames_per_clip, render_frame,
                                          transform_ground_truth, window_affine)
    from cadenet_datasets.dawn import load_image

    motion = motion or ClipMotion()
    estimator = CameraMotionEstimator(config or CameraMotionConfig())
    rows, starts, flagged = [], 0, 0
    for index, sample in enumerate(samples):
        image = load_image(sample.image_path)
        height, width = image.shape[:2]
        rng = np.random.default_rng([seed, int(round(rate)), index])  # per still: a subset draws the same clips
        previous = None
        for position, window in enumerate(crop_windows(motion, width, height, frames_per_clip(motion, rate), rng)):
            affine = window_affine(window, width, height)
            frame = jpeg_round_trip(render_frame(image, window, motion.noise, rng), jpeg_quality)
            boxes = transform_ground_truth(sample.ground_truth, affine, width, height, motion).boxes
            estimate = estimate_as_node(estimator, frame, boxes, node_view(frame))
            if previous is None:
                starts, flagged = starts + 1, flagged + int(estimate.scene_change)
            else:
                rows.append(pair_row(estimate.affine, compose(affine, invert(previous)), width, height,
                                     estimate.valid, estimate.scene_change, scene=index, position=position,
                                     condition=sample.condition))
            previous = affine
        if progress is not None:
            progress.update()
    return columns(rows), {"clips": starts, "scene_change_flagged": flagged}


@dataclass(frozen=True)
class ReferenceConfig:
    """The offline reference motion: many features on the full frame, RANSAC similarity, boxes masked."""

    feature: str = "sift"  # "sift" or "orb"
    features: int = 4000
    ratio: float = 0.75  # Lowe's ratio test
    threshold: float = 1.0  # RANSAC reprojection threshold, full-frame px
    min_inliers: int = 30


def box_mask(shape: tuple, boxes: np.ndarray | None) -> np.ndarray | None:
    """Return a uint8 mask of the frame, 0 inside the boxes (objects that move on their own); None for no boxes."""
    if boxes is None or not len(boxes):
        return None
    mask = np.full(shape[:2], 255, np.uint8)
    clipped = np.rint(np.asarray(boxes, np.float64)).astype(int)
    clipped[:, 0::2] = np.clip(clipped[:, 0::2], 0, shape[1])
    clipped[:, 1::2] = np.clip(clipped[:, 1::2], 0, shape[0])
    for x0, y0, x1, y1 in clipped:  # one slice per box
        mask[y0:y1, x0:x1] = 0
    return mask


class ReferenceMotion:
    """The reference of :class:`ReferenceConfig`, feature detection once per frame; ``motion(a, b)`` per pair."""

    def __init__(self, config: ReferenceConfig | None = None):
        self.config = config or ReferenceConfig()
        if self.config.feature == "sift":
            self.detector, norm = cv2.SIFT_create(nfeatures=self.config.features), cv2.NORM_L2
        elif self.config.feature == "orb":
            self.detector, norm = cv2.ORB_create(nfeatures=self.config.features), cv2.NORM_HAMMING
        else:
            raise ValueError(f"reference feature {self.config.feature!r} is not sift or orb")
        self.matcher = cv2.BFMatcher(norm)

    def features(self, image: np.ndarray, boxes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Return (points (N, 2), descriptors) of a frame, none inside ``boxes``."""
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        keypoints, descriptors = self.detector.detectAndCompute(grey, box_mask(grey.shape, boxes))
        return np.array([k.pt for k in keypoints], np.float32).reshape(-1, 2), descriptors

    def motion(self, previous: tuple, current: tuple) -> np.ndarray | None:
        """Return the 2x3 similarity from the previous frame's features to the current one's; None if unsure."""
        if previous[1] is None or current[1] is None or len(previous[0]) < 2 or len(current[0]) < 2:
            return None
        pairs = [m for m in self.matcher.knnMatch(previous[1], current[1], k=2) if len(m) == 2]
        good = np.array([(a.queryIdx, a.trainIdx) for a, b in pairs if a.distance < self.config.ratio * b.distance],
                        int).reshape(-1, 2)
        if len(good) < self.config.min_inliers:
            return None
        affine, inliers = cv2.estimateAffinePartial2D(previous[0][good[:, 0]], current[0][good[:, 1]],
                                                      method=cv2.RANSAC, maxIters=5000, confidence=0.999,
                                                      ransacReprojThreshold=self.config.threshold, refineIters=20)
        if affine is None or int(inliers.sum()) < self.config.min_inliers:
            return None
        return affine


def load_detector(model: str | None):
    """Return the safety detector (the shipped OpenVINO YOLO11n) or (None, why not)."""
    if not model:
        return None, "no detector asked for"
    if not pathlib.Path(model).exists():
        return None, f"detector {model} is absent"
    try:
        from cadenet_common.detector import Detector

        return Detector(model, confidence=SAFETY_CONFIDENCE, allow_download=False, threads=1), ""
    except Exception as error:  # noqa: BLE001 (openvino or ultralytics missing or failing: the boxes are optional)
        return None, f"detector {model} does not load ({type(error).__name__}: {error})"


def detect_boxes(detector, frame: np.ndarray) -> np.ndarray:
    """Return the (N, 4) boxes safety_node publishes (confidence >= SAFETY_CONFIDENCE); none without a detector."""
    if detector is None:
        return np.zeros((0, 4))
    found = detector.detect(frame)
    return found.boxes[found.scores >= SAFETY_CONFIDENCE].astype(np.float64)


def measure_dashcam(videos: list, detector=None, config: CameraMotionConfig | None = None,
                    synthetic_step: int = 3, seed: int = 0, noise: float = 3.0, progress=None) -> dict:
    """
    Return {"dashcam", "dashcam_orb", "synthetic"} columns on dash-cam videos (a list of frame lists).

    ``dashcam``: the estimator (as the node runs it, the detector's boxes) against the SIFT reference;
    ``dashcam_orb``: the ORB reference against the SIFT one; ``synthetic``: every ``synthetic_step``-th frame
    against itself warped by a random similarity (translation up to 8 % of the height, log scale up to 2 %,
    rotation up to 10 mrad) plus Gaussian noise of ``noise`` grey levels, the estimator reset before each pair.
    """
    config = config or CameraMotionConfig()
    sift, orb = ReferenceMotion(ReferenceConfig("sift")), ReferenceMotion(ReferenceConfig("orb", 5000))
    rows = {"dashcam": [], "dashcam_orb": [], "synthetic": []}
    rng = np.random.default_rng([seed, 7])
    for scene, frames in enumerate(videos):
        estimator, synthetic_estimator = CameraMotionEstimator(config), CameraMotionEstimator(config)
        height, width = frames[0].shape[:2]
        previous = None
        for position, frame in enumerate(frames):
            boxes = detect_boxes(detector, frame)
            estimate = estimate_as_node(estimator, frame, boxes, node_view(frame))
            current = (sift.features(frame, boxes), orb.features(frame, boxes))
            if previous is not None:
                reference = sift.motion(previous[0], current[0])
                if reference is not None:  # no reference, no judgement: counted as a missing row
                    extra = {"scene": scene, "position": position, "condition": f"video{scene}"}
                    rows["dashcam"].append(pair_row(estimate.affine, reference, width, height, estimate.valid,
                                                    estimate.scene_change, **extra))
                    second = orb.motion(previous[1], current[1])
                    rows["dashcam_orb"].append(pair_row(second, reference, width, height, second is not None,
                                                        **extra))
            previous = current
            if synthetic_step > 0 and position % synthetic_step == 0:
                true = random_similarity(rng, width, height)
                rows["synthetic"].append(measure_warp(synthetic_estimator, frame, boxes, true, noise, rng,
                                                      scene=scene, position=position, condition=f"video{scene}"))
            if progress is not None:
                progress.update()
    return {name: columns(source_rows) for name, source_rows in rows.items()}


def random_similarity(rng: np.random.Generator, width: float, height: float, translation: float = 0.08,
                      log_scale: float = 0.02, rotation: float = 0.01) -> np.ndarray:
    """Return a random similarity about the frame centre: |shift| uniform up to ``translation`` of the height, ..."""
    angle, radius = rng.uniform(0, 2 * np.pi), rng.uniform(0, translation)
    parameters = [radius * np.cos(angle), radius * np.sin(angle), rng.uniform(-log_scale, log_scale),
                  rng.uniform(-rotation, rotation)]
    return similarity_affines(np.array(parameters), width, height)[0]


def warp(image: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """Return ``image`` moved by ``affine`` (continuous px), in OpenCV's pixel-centre convention, border reflected."""
    half = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5]])  # pixel i's centre is i + 0.5 in continuous px
    centred = compose(invert(half), compose(affine, half))
    return cv2.warpAffine(image, centred, (image.shape[1], image.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def measure_warp(estimator: CameraMotionEstimator, image: np.ndarray, boxes: np.ndarray, true: np.ndarray,
                 noise: float, rng: np.random.Generator, **extra) -> dict:
    """Return the pair row of the estimator on (image, image warped by ``true`` plus sensor noise)."""
    height, width = image.shape[:2]
    warped = warp(image, true).astype(np.float32)
    warped += rng.standard_normal(warped.shape, dtype=np.float32) * np.float32(noise)
    warped = np.clip(np.rint(warped), 0, 255).astype(np.uint8)
    estimator.reset()
    estimate_as_node(estimator, image, boxes, node_view(image))
    estimate = estimate_as_node(estimator, warped, None, node_view(warped))  # its boxes would mask a next frame
    return pair_row(estimate.affine, true, width, height, estimate.valid, estimate.scene_change, **extra)


# --------------------------------------------------------------------------- statistics, tables, figure

def _quantiles(values: np.ndarray, qs=(50, 90, 99)) -> list:
    return [float(v) for v in np.percentile(values, qs)] if len(values) else [float("nan")] * len(qs)


def summarise(measured: dict) -> dict:
    """Return the statistics of one source's columns: failure rates, error and parameter quantiles."""
    if not measured:
        return {"pairs": 0}
    valid = measured["valid"].astype(bool)
    errors = measured["error"][valid]
    translation = np.hypot(measured["dx"][valid], measured["dy"][valid])
    error_q, translation_q = _quantiles(errors), _quantiles(translation)
    scale_q, rotation_q = _quantiles(np.abs(measured["log_scale"][valid])), _quantiles(np.abs(measured["rotation"]
                                                                                              [valid]))
    return {"pairs": int(len(valid)), "valid_pairs": int(valid.sum()),
            "failure_rate": float(1.0 - valid.mean()),
            "false_scene_change_rate": float(measured["scene_change"].mean()),
            "motion_median": float(np.median(measured["magnitude"])),
            "motion_p90": float(np.percentile(measured["magnitude"], 90)),
            "error_median": error_q[0], "error_p90": error_q[1], "error_p99": error_q[2],
            "error_max": float(errors.max()) if len(errors) else float("nan"),
            "error_mean": float(errors.mean()) if len(errors) else float("nan"),
            "translation_error_median": translation_q[0], "translation_error_p90": translation_q[1],
            "abs_log_scale_error_median": scale_q[0], "abs_log_scale_error_p90": scale_q[1],
            "abs_rotation_error_median": rotation_q[0], "abs_rotation_error_p90": rotation_q[1],
            "relative_error_median": float(np.median(errors / np.maximum(measured["magnitude"][valid], 1e-9)))
            if len(errors) else float("nan")}


def error_by_motion(measured: dict, edges=MOTION_BINS) -> list:
    """Return per motion-magnitude bin: its edges, pairs, failure rate, median and p90 error of the valid pairs."""
    out = []
    if not measured:
        return out
    for low, high in zip(edges[:-1], edges[1:]):
        chosen = (measured["magnitude"] >= low) & (measured["magnitude"] < high)
        valid = chosen & measured["valid"].astype(bool)
        median, p90 = _quantiles(measured["error"][valid], (50, 90))
        out.append({"low": float(low), "high": float(high), "pairs": int(chosen.sum()),
                    "failure_rate": float(1.0 - valid.sum() / chosen.sum()) if chosen.any() else float("nan"),
                    "error_median": median, "error_p90": p90})
    return out


def model_error_curve(model: MotionErrorModel, magnitudes: np.ndarray, width: float, height: float,
                      draws: int = 2000, seed: int = 0) -> np.ndarray:
    """
    Return (len(magnitudes), 2) median and p90 grid error the model gives at each magnitude (Monte Carlo).

    The same draws at every magnitude (one seed), so that the curve is smooth where a quantile sits in a tail.
    """
    out = []
    for magnitude in magnitudes:
        parameters = sample_errors(replace(model, correlation=0.0), np.full(draws, magnitude),
                                   np.random.default_rng(seed))
        values = [displacement_error(e, IDENTITY, width, height) for e in similarity_affines(parameters, width, height)]
        out.append(np.percentile(values, [50, 90]))
    return np.array(out)


def print_table(name: str, measured: dict, by: str = "condition") -> None:
    """Print one source's statistics per ``by`` value (and all), errors in % of the frame height."""
    print(f"\n{name}: error in % of the frame height (px at 1080p = % x 10.8); failures = not valid or false cut")
    header = (f"  {'':<9} {'pairs':>6} {'motion p50':>10} {'err p50':>8} {'p90':>7} {'p99':>7} {'max':>7} "
              f"{'|dt| p50':>8} {'|dlogs| p50':>11} {'|drot| p50':>10} {'fail %':>7} {'cut %':>6}")
    print(header)
    groups = sorted(set(measured[by])) if by in measured else []
    for group in groups + ["all"]:
        chosen = np.ones(len(measured["valid"]), bool) if group == "all" else measured[by] == group
        stats = summarise({k: v[chosen] for k, v in measured.items()})
        print(f"  {group:<9} {stats['pairs']:>6} {100 * stats['motion_median']:>10.3f} "
              f"{100 * stats['error_median']:>8.4f} {100 * stats['error_p90']:>7.4f} {100 * stats['error_p99']:>7.3f} "
              f"{100 * stats['error_max']:>7.3f} {100 * stats['translation_error_median']:>8.4f} "
              f"{stats['abs_log_scale_error_median']:>11.2e} {stats['abs_rotation_error_median']:>10.2e} "
              f"{100 * stats['failure_rate']:>7.2f} {100 * stats['false_scene_change_rate']:>6.2f}")
    print("  by motion (|T(p) - p| / H):  " + "   ".join(
        f"[{100 * b['low']:.2g}, {100 * b['high']:.2g}) %: n {b['pairs']}, p50 {100 * b['error_median']:.3f} %, "
        f"fail {100 * b['failure_rate']:.1f} %" for b in error_by_motion(measured) if b["pairs"]))


def print_models(models: dict) -> None:
    print("\nfitted MotionErrorModel per source (std = base + per_motion * |motion| / H; translation in % of H)")
    print(f"  {'source':<12} {'dt base %':>9} {'dt/motion':>9} {'logs base':>9} {'logs/mot':>9} {'rot base':>9} "
          f"{'rot/mot':>9} {'outlier p':>9} {'x scale':>7} {'AR(1)':>6} {'fail':>7} {'persist':>7} {'cut':>7}")
    for name, model in models.items():
        print(f"  {name:<12} {100 * model.translation_std:>9.4f} {model.translation_std_per_motion:>9.4f} "
              f"{model.log_scale_std:>9.2e} {model.log_scale_std_per_motion:>9.2e} {model.rotation_std:>9.2e} "
              f"{model.rotation_std_per_motion:>9.2e} {model.outlier_probability:>9.4f} {model.outlier_scale:>7.1f} "
              f"{model.correlation:>6.2f} {model.failure_probability:>7.4f} {model.failure_persistence:>7.3f} "
              f"{model.scene_change_probability:>7.4f}")


def _bin_centres(bins: list) -> list:
    """Return a plotting position per motion bin: the geometric centre, half the top of [0, x), 1.5 x of [x, inf)."""
    return [np.sqrt(b["low"] * b["high"]) if b["low"] > 0 and np.isfinite(b["high"])
            else (b["high"] / 2 if b["low"] == 0 else b["low"] * 1.5) for b in bins]


def error_figure(sources: dict, models: dict, shown_models=("dawn", "dashcam", "synthetic"), oracle=None,
                 width: float = 1920, height: float = 1080):
    """
    Return a figure of the error against the true motion: measured (left) and the fitted models (right).

    Left, per source: a sample of the pairs and the bin medians and p90s. Right: the models of ``shown_models``
    (median and p90 of their draws) over the magnitudes they were fitted on, the measured bin medians as dots;
    the moving MOT17 sequences' oracle motion (median to p90) shaded, the range the model is applied to.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(14, 5.5))
    colours = dict(zip(sources, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 2))
    rng = np.random.default_rng(0)
    for name, measured in sources.items():
        if not measured or name not in colours:
            continue
        bins = [b for b in error_by_motion(measured) if b["pairs"] >= 5 and np.isfinite(b["error_median"])]
        centres = 100 * np.array(_bin_centres(bins))
        medians, p90s = 100 * np.array([[b["error_median"], b["error_p90"]] for b in bins]).reshape(-1, 2).T
        if name != "dawn":  # the pooled DAWN is its two rates, drawn apart
            valid = np.flatnonzero(measured["valid"].astype(bool))
            shown = rng.permutation(valid)[:3000]  # a sample: tens of thousands of dots say no more
            axes[0].scatter(100 * measured["magnitude"][shown], 100 * np.maximum(measured["error"][shown], 1e-5),
                            s=3, alpha=0.2, color=colours[name])
            axes[0].plot(centres, medians, "o-", color=colours[name], label=f"{name} median")
            axes[0].plot(centres, p90s, "o:", color=colours[name], label=f"{name} p90")
        if name in shown_models and name in models:
            low, high = np.percentile(measured["magnitude"], [1, 99])
            curve_x = np.geomspace(max(low, 1e-4), max(high, 2e-4), 20)
            curve = model_error_curve(models[name], curve_x, width, height)
            axes[1].plot(100 * curve_x, 100 * curve[:, 0], "-", color=colours[name], label=f"{name} model median")
            axes[1].plot(100 * curve_x, 100 * curve[:, 1], ":", color=colours[name], label=f"{name} model p90")
            axes[1].plot(centres, medians, "o", color=colours[name], label=f"{name} measured median")
    for name, values in (oracle or {}).items():
        for axis in axes:
            axis.axvspan(100 * values["motion_median"], 100 * values["motion_p90"], color="grey", alpha=0.15,
                         label=f"{name} oracle motion p50-p90")
    titles = ("measured (sampled pairs, bin median and p90)", "fitted models (valid estimates) against the bins")
    for axis, title in zip(axes, titles):
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xlim(0.05, 20.0)  # % of the height: both panels alike, decades labelled
        axis.set_xlabel("true motion: mean grid displacement, % of frame height")
        axis.set_ylabel("estimate error: mean grid displacement error, % of frame height")
        axis.set_title(title)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=7)
    figure.suptitle("CameraMotionEstimator error against the true motion (dash-cam: against a SIFT reference, "
                    "not the truth)")
    figure.tight_layout()
    return figure


def mot17_oracle_range(sequences=("MOT17-05",)) -> dict:
    """Return the oracle motion's magnitude quantiles on the moving MOT17 sequences there are (the transfer range)."""
    from cadenet_evaluation.benchmark_tracker import ground_truth_motion, load_mot17, shared_root

    out = {}
    for name in sequences:
        sequence = load_mot17(shared_root() / "mot", name)
        if sequence is None:
            continue
        magnitudes = [motion_magnitude(a, sequence.width, sequence.height)
                      for a in ground_truth_motion(sequence).values()]
        if magnitudes:
            p50, p90, p99 = _quantiles(np.array(magnitudes))
            out[name] = {"frames": len(magnitudes), "fps": sequence.fps, "size": [sequence.width, sequence.height],
                         "motion_median": p50, "motion_p90": p90, "motion_p99": p99,
                         "motion_max": float(np.max(magnitudes))}
    return out


# --------------------------------------------------------------------------- main

def parse_args(argv=None):
    from cadenet_common.shared_data import shared_dir
    from cadenet_datasets.dawn import default_dawn_root

    parser = argparse.ArgumentParser(prog="motion_error", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sources", nargs="*", default=["dawn", "dashcam"], choices=("dawn", "dashcam"),
                        help="dawn: clips of DAWN's even half; dashcam: the videos (with the synthetic warps)")
    parser.add_argument("--dawn", type=pathlib.Path, default=default_dawn_root(), help="DAWN root")
    parser.add_argument("--videos", type=pathlib.Path, default=shared_dir() / "video", help="folder of *.mp4")
    parser.add_argument("--detector", default=str(shared_dir() / "models" / "yolo11n_int8_openvino_model"),
                        help="safety detector of the dash-cam boxes ('' = no boxes)")
    parser.add_argument("--limit", type=int, default=32,
                        help="DAWN stills per condition of the even half (0 = all 514: ~15 min on one core; the "
                             "default 32, 128 stills, ~4 min with the dash-cam)")
    parser.add_argument("--rates", type=float, nargs="*", default=[10.0, 30.0], help="clip frame rates (fps)")
    parser.add_argument("--jpeg-quality", type=int, default=90,
                        help="DAWN clip frames go through JPEG at this quality, as evaluate_clips' bags (0 = raw)")
    parser.add_argument("--synthetic-step", type=int, default=3, help="warp every n-th dash-cam frame (0 = none)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/motion_error"))
    parser.add_argument("--save-pairs", action="store_true",
                        help="also write every pair's measurement, motion_error_pairs.npz (<source>.<column>)")
    parser.add_argument("--pairs", type=pathlib.Path,
                        help="fit, print and plot the pairs a --save-pairs run wrote instead of measuring")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    return parser.parse_args(argv)


def dawn_samples(root: pathlib.Path, limit: int) -> list:
    """Return the even half of DAWN, the first ``limit`` of each condition (all for 0)."""
    from cadenet_datasets.dawn import iter_samples, split_samples

    samples = split_samples(iter_samples(root), "even")
    if limit <= 0:
        return samples
    seen: dict = {}
    chosen = []
    for sample in samples:
        seen[sample.condition] = seen.get(sample.condition, 0) + 1
        if seen[sample.condition] <= limit:
            chosen.append(sample)
    return chosen


def measure_sources(args, config: CameraMotionConfig, clip_motion) -> tuple[dict, dict, dict]:
    """Return (source -> columns, source -> what else was counted, source -> why it was skipped) of the CLI."""
    from tqdm import tqdm

    sources, extra, skipped = {}, {}, {}
    if "dawn" in args.sources:
        if not args.dawn.is_dir():
            skipped["dawn"] = f"DAWN ({args.dawn}) is absent"
        else:
            samples = dawn_samples(args.dawn, args.limit)
            for rate in args.rates:
                progress = tqdm(total=len(samples), desc=f"DAWN clips {rate:g} fps", disable=args.quiet)
                name = f"dawn_{rate:g}fps"
                sources[name], extra[name] = measure_dawn_clips(samples, rate, clip_motion, config, args.seed,
                                                                args.jpeg_quality, progress)
                progress.close()
    if "dashcam" in args.sources:
        paths = sorted(args.videos.glob("*.mp4")) if args.videos.is_dir() else []
        read = [(path, read_video_frames(path)) for path in paths]
        read = [(path, frames) for path, frames in read if len(frames) >= 2]
        if not read:
            skipped["dashcam"] = f"no readable *.mp4 under {args.videos}"
        else:
            detector, why = load_detector(args.detector)
            if detector is None:
                print(f"[dashcam] no detector boxes: {why}")
            progress = tqdm(total=sum(len(frames) for _, frames in read), desc="dash-cam frames",
                            disable=args.quiet)
            sources.update(measure_dashcam([frames for _, frames in read], detector, config, args.synthetic_step,
                                           args.seed, clip_motion.noise, progress))
            progress.close()
            extra["dashcam"] = {"videos": [f"video{i}: {path.name} {frames[0].shape[1]}x{frames[0].shape[0]}, "
                                           f"{len(frames)} frames" for i, (path, frames) in enumerate(read)],
                                "detector_boxes": detector is not None, "detector_note": why}
    return sources, extra, skipped


def load_pairs(path: pathlib.Path) -> tuple[dict, dict]:
    """Return (per-source columns, what else was counted) a ``--save-pairs`` run wrote (``dawn`` is pooled again)."""
    sources: dict = {}
    with np.load(path) as saved:
        extra = json.loads(str(saved[EXTRA_KEY])) if EXTRA_KEY in saved.files else {}
        for key in saved.files:
            name, _, column = key.partition(".")
            if column and name != "dawn":
                sources.setdefault(name, {})[column] = saved[key]
    return sources, extra


def main(argv=None) -> int:
    from cadenet_bag.moving_clips import ClipMotion
    from cadenet_evaluation.results import write_json_and_figure

    args = parse_args(argv)
    config, clip_motion = CameraMotionConfig(), ClipMotion()
    started = time.perf_counter()
    if args.pairs is not None:
        (sources, extra), skipped = load_pairs(args.pairs), {}
    else:
        sources, extra, skipped = measure_sources(args, config, clip_motion)
    for name, why in skipped.items():
        print(f"[{name}] skipped: {why}")
    if not sources:
        print("nothing measured")
        return 1
    dawn = [m for name, m in sources.items() if name.startswith("dawn") and m]
    if dawn:  # the model of the truth-known clips: both rates pooled (the magnitude carries the rate)
        sources["dawn"] = {key: np.concatenate([m[key] for m in dawn]) for key in dawn[0]}
    models = {name: fit_model(measured) for name, measured in sources.items() if measured}
    for name, measured in sources.items():
        if measured and name != "dawn":
            print_table(name, measured)
            if "clips" in extra.get(name, {}):  # a clip's first frame: a real cut, which the node should flag
                print(f"  clip starts flagged as a scene change: {extra[name]['scene_change_flagged']} of "
                      f"{extra[name]['clips']}")
    print_models(models)
    oracle = mot17_oracle_range()
    for name, values in oracle.items():
        print(f"\nMOT17 oracle motion of {name} ({values['size'][0]}x{values['size'][1]}, {values['fps']:g} fps): "
              f"median {100 * values['motion_median']:.2f} %, p90 {100 * values['motion_p90']:.2f} %, "
              f"max {100 * values['motion_max']:.2f} % of the height")
    primary = "dawn" if "dawn" in models else next(iter(models), None)
    report = {
        "camera_motion_config": asdict(config), "clip_motion": asdict(clip_motion),
        "arguments": {k: (str(v) if isinstance(v, pathlib.Path) else v) for k, v in vars(args).items()},
        "boxes": {"dawn": "the clip's ground truth moved with the crop (a stand-in for the detector's boxes)",
                  "dashcam": "the safety detector's boxes (conf >= 0.25)"},
        "error_unit": "mean grid displacement error / frame height (grid 5 x 5 over the frame)",
        "sources": {name: {"summary": summarise(m), "by_motion": error_by_motion(m), **extra.get(name, {})}
                    for name, m in sources.items()},
        "models": {name: model.to_dict() for name, model in models.items()},
        "model": models[primary].to_dict(), "model_source": primary,
        "mot17_oracle_motion": oracle, "skipped": skipped, "seconds": time.perf_counter() - started,
    }
    json_path, png_path = write_json_and_figure(args.output, "motion_error", report,
                                                error_figure(sources, models, oracle=oracle))
    if args.save_pairs:  # to refit another model form without measuring again (--pairs)
        np.savez_compressed(args.output / "motion_error_pairs.npz", **{EXTRA_KEY: json.dumps(extra)},
                            **{f"{name}.{key}": values for name, m in sources.items() for key, values in m.items()})
    print(f"\nresults: {json_path} {png_path} ({report['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
