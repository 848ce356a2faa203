"""
detector_noise: a detector-noise model measured on real detections, and detector streams simulated from it.

    python -m cadenet_evaluation.detector_noise                 # MOT15 TUD (Faster R-CNN) + DAWN clips (YOLO11n)
    python -m cadenet_evaluation.detector_noise --events results/clip_even_fast/events_10fps.pkl

The tracker benchmarks simulate detectors from ground truth; with hand-set constants they measure robustness to
our own noise model. This module measures the noise of real detectors and simulates streams with those statistics.

:func:`measure` matches detections to ground truth per frame (Hungarian on IoU >= 0.5, class-agnostic unless
``class_aware``) and measures, with the sample sizes:

- box error of the matched detections: centre x / y offset in GT box heights and log width / log height ratio
  (bias, std, robust std 1.4826 MAD, the quantile function, how it scales with the box height) and its lag-1
  correlation for the same identity on consecutive matched frames (real detector errors persist over frames,
  which a Kalman tracker feels);
- misses: binned by GT box height (fixed pixel bins) and by occlusion, and fitted: the summary
  P(miss) = logistic(a + b log(height px) + c occlusion), and the model simulate uses, its logit piecewise linear
  in log(height) (:func:`fit_miss_model`); occlusion is 1 - visibility where the ground truth has
  visibility, else (all ones, as MOT15 and DAWN) the share of the box covered by other GT boxes whose bottom edge
  is lower (nearer the camera); the two-state Markov chain of each identity (P(miss | miss), P(miss | hit)) and
  the persistence beyond what size and occlusion explain (a latent AR(1) coefficient, :func:`miss_persistence`);
- false positives per frame (mean, variance / mean), their scores and sizes relative to the frame's GT heights,
  how many lie near a GT box (IoU >= 0.1: duplicates, parts) and where; the score distribution of the true ones
  and its frame-to-frame correlation.

:class:`CalibratedStreamModel` (from :class:`NoiseStatistics`, JSON-serialisable) and :func:`simulate` generate a
stream from ground truth with those statistics (see :func:`simulate` for how it differs from benchmark_tracker's
``perturb``); measuring a simulated stream gives back the model's statistics within sampling error.

Sources: :func:`mot15_statistics` (SORT's Faster R-CNN detections of MOT15 TUD-Campus and TUD-Stadtmitte, all
scores) and :func:`dawn_clip_statistics` (YOLO11n's safety and quality streams on the moving DAWN clips of the
tuning half, recorded by ``evaluate_clips --save-events``; identities derived exactly, :func:`clip_identities`).
The CLI prints the tables and writes ``results/detector_noise/statistics.json`` and ``statistics.png``.
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field, replace
import math
import pathlib
import sys

import numpy as np
from scipy.special import expit, logit, ndtr, ndtri

from cadenet_common.detections import Detections, iou_matrix, STREAM_FUSED, STREAM_QUALITY, STREAM_SAFETY
from cadenet_tracker.association import assign
from cadenet_tracker.kalman import paired_iou

COMPONENTS = ("x", "y", "log_w", "log_h")  # box error: centre offsets / GT height, log size ratios
# Quantile functions are stored at these normal scores: a simulated error is the quantile at a Gaussian AR(1)
# latent value, so the simulated marginal is the measured one (skew and heavy tails included), not a Gaussian.
Z_GRID = tuple(np.round(np.linspace(-3.5, 3.5, 71), 2))
SUMMARY_LEVELS = (0.05, 0.25, 0.5, 0.75, 0.95)
HEIGHT_EDGES = (0.0, 16.0, 32.0, 64.0, 128.0, 256.0, 512.0, math.inf)  # GT box height bins (px)
OCCLUSION_EDGES = (0.0, 0.1, 0.25, 0.5, 0.75, 1.0001)
ERROR_HISTOGRAM_EDGES = tuple(np.round(np.linspace(-0.2, 0.2, 81), 3))  # for the figure (box heights)
NEAR_IOU = 0.1  # a false positive this close to a GT box is a duplicate / part box, placed near one when simulated
MAX_FALSE_POSITIVE_ROWS = 500  # false positives kept (a fixed random subset) for the model to resample
# near: IoU >= NEAR_IOU with a GT box; same_class: of that box's class; x .. log_h: relative to that box
FALSE_POSITIVE_COLUMNS = ("score", "class_id", "near", "same_class", "log_height_ratio", "log_aspect") + COMPONENTS
OCCLUSION_GRID = 10  # points per side sampled in a box to estimate how much of it nearer boxes cover
DEFAULT_EVENTS = pathlib.Path("results/clip_even_fast/events_10fps.pkl")
DEFAULT_OUTPUT = pathlib.Path("results/detector_noise")


# --------------------------------------------------------------------------- matching and per-box quantities

def unpack_ground_truth(entry) -> tuple:
    """Return (ids, xyxy boxes, visibility, class ids or None) of one frame's ground-truth tuple (3 or 4 items)."""
    if entry is None:
        return np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0), None
    ids, boxes, visibility = entry[:3]
    classes = np.asarray(entry[3], np.int64) if len(entry) > 3 and entry[3] is not None else None
    return (np.asarray(ids, np.int64), np.asarray(boxes, np.float64).reshape(-1, 4),
            np.asarray(visibility, np.float64), classes)


def match_frame(gt_boxes: np.ndarray, det_boxes: np.ndarray, gt_classes: np.ndarray | None = None,
                det_classes: np.ndarray | None = None, iou_threshold: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the matched (GT rows, detection rows) of one frame: Hungarian on 1 - IoU among pairs with IoU >= threshold.

    Class-aware when both class arrays are given (a box of another class is no match), as the DAWN scorer.
    """
    iou = iou_matrix(gt_boxes, det_boxes)
    feasible = iou >= iou_threshold
    if gt_classes is not None and det_classes is not None:
        feasible &= np.asarray(gt_classes)[:, None] == np.asarray(det_classes)[None, :]
    return assign(1.0 - iou, feasible)


def box_errors(gt_boxes: np.ndarray, det_boxes: np.ndarray) -> np.ndarray:
    """Return (n, 4) errors of paired boxes: centre dx / GT height, dy / GT height, log(w / w_gt), log(h / h_gt)."""
    gt_boxes, det_boxes = np.asarray(gt_boxes, np.float64), np.asarray(det_boxes, np.float64)
    gt_size = gt_boxes[:, 2:] - gt_boxes[:, :2]
    det_size = det_boxes[:, 2:] - det_boxes[:, :2]
    offset = (det_boxes[:, :2] + det_boxes[:, 2:] - gt_boxes[:, :2] - gt_boxes[:, 2:]) * 0.5
    return np.c_[offset / gt_size[:, 1:2], np.log(det_size / gt_size)]


def apply_box_errors(gt_boxes: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """Return the boxes that have ``errors`` (:func:`box_errors`) relative to ``gt_boxes``; the inverse."""
    gt_boxes = np.asarray(gt_boxes, np.float64)
    size = gt_boxes[:, 2:] - gt_boxes[:, :2]
    centre = (gt_boxes[:, :2] + gt_boxes[:, 2:]) * 0.5 + errors[:, :2] * size[:, 1:2]
    half = size * np.exp(errors[:, 2:]) * 0.5
    return np.c_[centre - half, centre + half]


def nearer_box_occlusion(boxes: np.ndarray, grid: int = OCCLUSION_GRID) -> np.ndarray:
    """
    Return the share of each box covered by the other boxes whose bottom edge is lower (nearer the camera).

    The union of the occluders is measured on ``grid`` x ``grid`` points of each box (cell centres), so
    overlapping occluders are not counted twice. Where visibility is not annotated, this is what a ground-plane
    camera sees: the nearer object, lower in the image, hides the farther one.
    """
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    if len(boxes) < 2:
        return np.zeros(len(boxes))
    cells = (np.arange(grid) + 0.5) / grid
    u, v = np.meshgrid(cells, cells)
    points_x = boxes[:, None, 0] + u.ravel()[None] * (boxes[:, 2] - boxes[:, 0])[:, None]  # (n, grid^2)
    points_y = boxes[:, None, 1] + v.ravel()[None] * (boxes[:, 3] - boxes[:, 1])[:, None]
    inside = ((points_x[:, :, None] >= boxes[None, None, :, 0]) & (points_x[:, :, None] <= boxes[None, None, :, 2])
              & (points_y[:, :, None] >= boxes[None, None, :, 1]) & (points_y[:, :, None] <= boxes[None, None, :, 3]))
    nearer = boxes[None, :, 3] > boxes[:, None, 3]  # (box, occluder)
    return (inside & nearer[:, None, :]).any(axis=2).mean(axis=1)


def occlusion_source(ground_truth: dict, mode: str = "auto") -> str:
    """Return where occlusion comes from: "visibility", or "boxes" (``auto``: boxes where visibility is all ones)."""
    if mode not in ("auto", "visibility", "boxes"):
        raise ValueError(f"occlusion must be auto, visibility or boxes, got {mode!r}")
    if mode != "auto":
        return mode
    annotated = any(np.any(np.asarray(entry[2]) < 1.0) for entry in ground_truth.values())
    return "visibility" if annotated else "boxes"


def frame_occlusion(boxes: np.ndarray, visibility: np.ndarray, source: str) -> np.ndarray:
    """Return the occlusion (0 free, 1 hidden) of one frame's GT boxes from ``source`` (:func:`occlusion_source`)."""
    if source == "visibility":
        return np.clip(1.0 - np.asarray(visibility, np.float64), 0.0, 1.0)
    return nearer_box_occlusion(boxes)


def normal_scores(values: np.ndarray) -> np.ndarray:
    """Return the normal scores Phi^-1((rank - 0.5) / n) of ``values`` (average ranks for ties)."""
    from scipy.stats import rankdata

    values = np.asarray(values, np.float64)
    if len(values) == 0:
        return values
    return ndtri((rankdata(values) - 0.5) / len(values))


def lag_one_pairs(identities: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the row pairs (earlier, later) of the same identity on consecutive frames (frame + 1)."""
    order = np.lexsort((frames, identities))
    consecutive = (np.diff(identities[order]) == 0) & (np.diff(frames[order]) == 1)
    return order[:-1][consecutive], order[1:][consecutive]


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two samples (NaN with fewer than 3 pairs or no spread)."""
    if len(a) < 3 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def quantile_function(values: np.ndarray) -> tuple:
    """Return the quantiles of ``values`` at the normal scores Z_GRID (empty: NaNs)."""
    if len(values) == 0:
        return tuple([float("nan")] * len(Z_GRID))
    return tuple(float(q) for q in np.quantile(values, ndtr(np.asarray(Z_GRID))))


def summary_quantiles(values: np.ndarray) -> dict:
    """Return {"q5": ..., "q25": ..., ...} of ``values`` (NaN when empty)."""
    out = np.quantile(values, SUMMARY_LEVELS) if len(values) else np.full(len(SUMMARY_LEVELS), np.nan)
    return {f"q{round(100 * level)}": float(v) for level, v in zip(SUMMARY_LEVELS, out)}


def robust_std(values: np.ndarray) -> float:
    """Return 1.4826 x the median absolute deviation: the std of a Gaussian, unmoved by a few outliers."""
    return float(1.4826 * np.median(np.abs(values - np.median(values)))) if len(values) else float("nan")


def fit_logistic(features: np.ndarray, outcome: np.ndarray, penalty=None, clusters: np.ndarray | None = None,
                 iterations: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the coefficients (intercept first) of logistic regression and their standard errors (Newton / IRLS).

    ``penalty``: a ridge per feature (default 1e-6 per box, too small to shrink a slope the data determine: it keeps
    a constant feature, no occlusion anywhere, at a zero slope). ``clusters`` (e.g. identities): standard errors
    robust to correlation within a cluster (sandwich); a missed object is missed again, so boxes of one identity
    are not independent samples and the plain errors would be too small.
    """
    design = np.c_[np.ones(len(outcome)), features]
    outcome = np.asarray(outcome, np.float64)
    rate = outcome.mean() if len(outcome) else 0.5
    beta = np.zeros(design.shape[1])
    beta[0] = logit(np.clip(rate, 1e-4, 1 - 1e-4))
    if penalty is None:
        penalty = np.full(design.shape[1] - 1, 1e-6 * max(len(outcome), 1))
    penalty = np.r_[1e-9, penalty]
    hessian = np.diag(penalty)
    if 0.0 < rate < 1.0:
        for _ in range(iterations):
            p = expit(design @ beta)
            hessian = design.T @ (design * (p * (1 - p))[:, None]) + np.diag(penalty)
            step = np.linalg.solve(hessian, design.T @ (outcome - p) - penalty * beta)
            beta += step
            if np.abs(step).max() < 1e-9:
                break
    bread = np.linalg.inv(hessian)
    if clusters is None or not 0.0 < rate < 1.0:
        return beta, np.sqrt(np.diag(bread))
    _, cluster = np.unique(clusters, return_inverse=True)
    scores = np.zeros((cluster.max() + 1, design.shape[1]))
    np.add.at(scores, cluster, design * (outcome - expit(design @ beta))[:, None])
    return beta, np.sqrt(np.diag(bread @ (scores.T @ scores) @ bread))


def hinge_features(log_height: np.ndarray, knots) -> np.ndarray:
    """Return the slope changes max(0, log(h) - knot) of a logit piecewise linear in log(h), (n, len(knots))."""
    return np.maximum(0.0, np.asarray(log_height)[:, None] - np.asarray(knots, np.float64)[None, :])


def miss_probability(heights: np.ndarray, occlusion: np.ndarray, intercept: float, log_height: float, knots,
                     hinges, occlusion_slope: float) -> np.ndarray:
    """Return logistic(intercept + log_height log(h) + sum_i hinges_i max(0, log(h) - knots_i) + slope occlusion)."""
    log_h = np.log(np.maximum(np.asarray(heights, np.float64), 1.0))
    logit_value = intercept + log_height * log_h + occlusion_slope * np.asarray(occlusion, np.float64)
    if len(knots):
        logit_value = logit_value + hinge_features(log_h, knots) @ np.asarray(hinges, np.float64)
    return expit(logit_value)


def fit_miss_model(heights: np.ndarray, occlusion: np.ndarray, missed: np.ndarray, min_side: int = 30) -> dict:
    """
    Return the miss model of :func:`miss_probability`: a logit piecewise linear in log(height), linear in occlusion.

    Knots at the height-bin edges (HEIGHT_EDGES) with at least ``min_side`` boxes on each side, so the fit bends
    only where there are data and extrapolates with the outermost slope; a ridge on the slope changes keeps a
    sparse segment from bending it much.
    """
    log_h = np.log(np.maximum(heights, 1.0))
    centre = float(np.median(log_h)) if len(log_h) else 0.0
    knots = [math.log(edge) for edge in HEIGHT_EDGES[1:-1]
             if min((log_h < math.log(edge)).sum(), (log_h >= math.log(edge)).sum()) >= min_side]
    features = np.c_[log_h - centre, hinge_features(log_h, knots), occlusion]
    tiny = 1e-6 * max(len(missed), 1)
    beta, _ = fit_logistic(features, missed, np.r_[tiny, np.full(len(knots), 1.0), tiny])
    return {"intercept": float(beta[0] - beta[1] * centre), "log_height": float(beta[1]), "knots": knots,
            "knot_heights": [math.exp(k) for k in knots], "hinges": [float(b) for b in beta[2:-1]],
            "occlusion": float(beta[-1])}


def bivariate_normal_cdf(h: np.ndarray, k: np.ndarray, rho: float, nodes: int = 24) -> np.ndarray:
    """
    Return P(X < h, Y < k) of standard bivariate normals of correlation ``rho`` >= 0, vectorised over h and k.

    Plackett's identity with r = sin(theta) (no singularity at r -> 1): Phi(h) Phi(k) + 1 / (2 pi) times the
    integral over theta in [0, arcsin rho] of exp(-(h^2 - 2 h k sin(theta) + k^2) / (2 cos^2(theta))), by
    Gauss-Legendre quadrature.
    """
    h, k = np.asarray(h, np.float64), np.asarray(k, np.float64)
    top = math.asin(min(max(rho, 0.0), 1.0 - 1e-12))
    x, w = np.polynomial.legendre.leggauss(nodes)
    theta = 0.5 * top * (x + 1.0)
    sine, cosine2 = np.sin(theta), np.cos(theta) ** 2
    exponent = -(h[..., None] ** 2 - 2.0 * (h * k)[..., None] * sine + k[..., None] ** 2) / (2.0 * cosine2)
    return ndtr(h) * ndtr(k) + 0.5 * top * (np.exp(exponent) @ w) / (2.0 * math.pi)


def miss_persistence(previous_missed: np.ndarray, missed: np.ndarray, previous_rate: np.ndarray,
                     rate: np.ndarray) -> float:
    """
    Return the persistence of misses beyond what the per-box miss probabilities explain: a latent AR(1) coefficient.

    The model (what :func:`simulate` draws): each identity carries a unit Gaussian AR(1) latent variable u, and a
    box is missed when u < Phi^-1(pi), pi its size / occlusion miss probability. Its rate is pi in every frame however
    pi changes (a two-state chain with fixed transition probabilities would lag behind an occlusion), and a faint
    object is missed in a row partly because pi is high for it and partly by the latent persistence. The
    coefficient is the one whose expected number of miss -> miss transitions, the sum of
    Phi2(Phi^-1(pi_{t-1}), Phi^-1(pi_t); rho), is the observed one; in [0, 0.999].
    """
    if len(missed) == 0:
        return 0.0
    q_previous = ndtri(np.clip(previous_rate, 1e-6, 1 - 1e-6))
    q = ndtri(np.clip(rate, 1e-6, 1 - 1e-6))
    observed = float(np.sum(previous_missed & missed))

    def excess(rho: float) -> float:
        return float(bivariate_normal_cdf(q_previous, q, rho).sum()) - observed

    if excess(0.0) >= 0.0:
        return 0.0
    if excess(0.999) <= 0.0:
        return 0.999
    from scipy.optimize import brentq

    return float(brentq(excess, 0.0, 0.999, xtol=1e-5))


def binned_rates(values: np.ndarray, outcome: np.ndarray, edges: tuple) -> dict:
    """Return {"edges", "count", "rate"} of ``outcome`` (bool) per bin of ``values``."""
    index = np.clip(np.digitize(values, edges[1:-1]), 0, len(edges) - 2)
    count = np.bincount(index, minlength=len(edges) - 1)
    hits = np.bincount(index, weights=outcome.astype(np.float64), minlength=len(edges) - 1)
    rate = np.where(count > 0, hits / np.maximum(count, 1), np.nan)
    return {"edges": [float(e) for e in edges], "count": count.tolist(), "rate": [float(r) for r in rate]}


# --------------------------------------------------------------------------- measurement

@dataclass(frozen=True)
class NoiseStatistics:
    """What :func:`measure` found: box errors, misses, false positives and scores, each with its sample size."""

    name: str
    counts: dict  # frames, ground_truth_boxes, detections, matched, missed, false_positives, identities, ...
    box_error: dict  # component -> bias / mean / std / robust_std / ar1 / ar1_pearson / quantiles; by height; histogram
    miss: dict  # rate, logistic (summary), model (simulate's), by_height / occlusion / class, markov, persistence
    true_scores: dict  # summary quantiles, mean, quantiles (Z_GRID), ar1
    false_positives: dict  # per_frame_mean, variance, dispersion, scores, sizes, near_fraction, rows
    notes: dict = field(default_factory=dict)  # about the source (threshold, identities, ...)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "NoiseStatistics":
        return cls(**data)


def measure(ground_truth: dict, detections: dict, class_aware: bool = False, iou_threshold: float = 0.5,
            occlusion: str = "auto", frames=None, name: str = "", notes: dict | None = None) -> NoiseStatistics:
    """
    Return the noise statistics of a detector stream against ground truth.

    ground_truth: frame -> (ids (N,), xyxy boxes (N, 4), visibility (N,)[, class ids (N,)]) (benchmark_tracker's
    ``Sequence.ground_truth``; identities unique over the whole input, frames consecutive integers);
    detections: frame -> Detections. ``frames``: the frames to count (default: every frame either has), so that
    frames without any box count for the false-positive rate. ``class_aware`` matches only boxes of one class
    (needs the class ids in the ground truth). ``occlusion``: see :func:`occlusion_source`.
    """
    frames = sorted(set(ground_truth) | set(detections)) if frames is None else sorted(frames)
    if not frames:
        raise ValueError("measure: no frames")
    source = occlusion_source(ground_truth, occlusion) if ground_truth else "boxes"
    empty = Detections.empty()
    gt_parts, det_parts = [], []
    gt_count = det_count = 0
    for position, frame in enumerate(frames):
        ids, boxes, visibility, classes = unpack_ground_truth(ground_truth.get(frame))
        dets = detections.get(frame, empty)
        det_boxes = dets.boxes.astype(np.float64)
        gt_rows, det_rows = match_frame(boxes, det_boxes, classes if class_aware else None,
                                        dets.class_ids if class_aware else None, iou_threshold)
        partner = np.full(len(boxes), -1)
        partner[gt_rows] = det_rows + det_count
        matched = np.zeros(len(dets), bool)
        matched[det_rows] = True
        # each false positive's nearest GT box (class-agnostic): a duplicate or part box, or background
        overlap = iou_matrix(det_boxes, boxes)
        nearest = overlap.argmax(axis=1) if len(boxes) else np.full(len(dets), -1)
        nearest_iou = overlap.max(axis=1) if len(boxes) else np.zeros(len(dets))
        gt_parts.append((np.full(len(boxes), frame), ids, boxes,
                         frame_occlusion(boxes, visibility, source),
                         classes if classes is not None else np.full(len(boxes), -1, np.int64), partner))
        reference = np.median(boxes[:, 3] - boxes[:, 1]) if len(boxes) else np.nan
        det_parts.append((np.full(len(dets), position), det_boxes, dets.scores.astype(np.float64),
                          dets.class_ids.astype(np.int64), matched, np.where(nearest >= 0, nearest + gt_count, -1),
                          nearest_iou, np.full(len(dets), reference)))
        gt_count += len(boxes)
        det_count += len(dets)
    (gt_frame, gt_id, gt_box, gt_occlusion, gt_class, gt_partner) = (
        np.concatenate(column) for column in zip(*gt_parts))
    (det_position, det_box, det_score, det_class, det_matched, det_nearest, det_nearest_iou, det_reference) = (
        np.concatenate(column) for column in zip(*det_parts))
    gt_box, det_box = gt_box.reshape(-1, 4), det_box.reshape(-1, 4)
    gt_height = gt_box[:, 3] - gt_box[:, 1]
    hit = gt_partner >= 0
    counts = {"frames": len(frames), "ground_truth_boxes": int(len(gt_id)), "identities": int(len(np.unique(gt_id))),
              "detections": int(len(det_score)), "matched": int(hit.sum()), "missed": int((~hit).sum()),
              "false_positives": int((~det_matched).sum())}
    box_error, ar_pairs = _box_error_statistics(gt_box[hit], det_box[gt_partner[hit]], gt_id[hit], gt_frame[hit],
                                                gt_height[hit])
    counts["error_pairs"] = ar_pairs
    miss = _miss_statistics(~hit, gt_height, gt_occlusion, gt_id, gt_frame, gt_class, source)
    counts["transitions"] = miss["markov"]["transitions"]
    true_scores = det_score[gt_partner[hit]]
    earlier, later = lag_one_pairs(gt_id[hit], gt_frame[hit])
    z = normal_scores(true_scores)
    scores = {"count": int(len(true_scores)), "mean": float(np.mean(true_scores)) if len(true_scores) else None,
              **summary_quantiles(true_scores), "quantiles": quantile_function(true_scores),
              "ar1": correlation(z[earlier], z[later])}
    # a false positive's size is relative to the median GT height of its frame (of all frames where it has none)
    det_reference = np.where(np.isnan(det_reference), np.median(gt_height) if len(gt_height) else 100.0,
                             det_reference)
    false_positives = _false_positive_statistics(~det_matched, det_position, det_box, det_score, det_class,
                                                 det_nearest, det_nearest_iou, det_reference, gt_box, gt_class,
                                                 len(frames))
    return NoiseStatistics(name, counts, box_error, miss, scores, false_positives,
                           {**(notes or {}), "class_aware": class_aware, "iou_threshold": iou_threshold})


def height_exponent(deviation: np.ndarray, log_relative_height: np.ndarray) -> tuple[float, float]:
    """
    Return the slope of log|deviation| on log(height), and its standard error: errors scale as height^slope.

    In units of the box height a slope of 0 means errors in proportion to the box (a scale-free detector); small
    boxes jitter more than that (pixel quantisation, the stride of the feature map): a negative slope.
    """
    spread = log_relative_height - log_relative_height.mean() if len(deviation) else log_relative_height
    sum_of_squares = float(np.sum(spread ** 2))
    if len(deviation) < 10 or sum_of_squares < 1e-9:
        return 0.0, float("nan")
    floor = 0.05 * robust_std(deviation) or 1e-6  # exact zeros (integer boxes) would weigh as -inf
    magnitude = np.log(np.abs(deviation) + floor)
    slope = float(np.sum(spread * (magnitude - magnitude.mean())) / sum_of_squares)
    residual = magnitude - magnitude.mean() - slope * spread
    return slope, float(np.sqrt(np.var(residual) / sum_of_squares))


def _box_error_statistics(gt_boxes, det_boxes, identities, frames, heights) -> tuple[dict, int]:
    errors = box_errors(gt_boxes, det_boxes) if len(gt_boxes) else np.zeros((0, 4))
    earlier, later = lag_one_pairs(identities, frames)
    reference = float(np.median(heights)) if len(heights) else 100.0
    log_relative = np.log(np.maximum(heights, 1e-6) / reference)
    out = {"reference_height": reference}
    for k, component in enumerate(COMPONENTS):
        e = errors[:, k]
        median = float(np.median(e)) if len(e) else float("nan")
        exponent, exponent_error = height_exponent(e - median, log_relative)
        # the errors as a box of the reference height would have them: what the model's quantile function holds
        normalised = median + (e - median) * np.exp(-exponent * log_relative)
        z = normal_scores(normalised)
        deviation = e - median
        out[component] = {"bias": median, "mean": float(np.mean(e)) if len(e) else float("nan"),
                          "std": float(np.std(e)) if len(e) else float("nan"), "robust_std": robust_std(e),
                          # the correlation of the normal scores is the AR(1) coefficient simulate uses
                          "ar1": correlation(z[earlier], z[later]),
                          "ar1_pearson": correlation(deviation[earlier], deviation[later]),
                          "height_exponent": exponent, "se_height_exponent": exponent_error,
                          "quantiles": quantile_function(e), "normalised_quantiles": quantile_function(normalised)}
    index = np.clip(np.digitize(heights, HEIGHT_EDGES[1:-1]), 0, len(HEIGHT_EDGES) - 2)
    out["by_height"] = {"edges": list(HEIGHT_EDGES), "count": np.bincount(index, minlength=len(HEIGHT_EDGES) - 1)
                        .tolist(), **{f"robust_std_{c}": [robust_std(errors[index == b, k])
                                                          for b in range(len(HEIGHT_EDGES) - 1)]
                                      for k, c in enumerate(COMPONENTS)}}
    out["histogram"] = {"edges": list(ERROR_HISTOGRAM_EDGES),
                        **{c: np.histogram(errors[:, k], ERROR_HISTOGRAM_EDGES)[0].tolist()
                           for k, c in enumerate(COMPONENTS[:2])}}
    return out, int(len(earlier))


def _miss_statistics(missed, heights, occlusion, identities, frames, classes, source) -> dict:
    log_height = np.log(np.maximum(heights, 1.0))
    centre = float(np.median(log_height)) if len(log_height) else 0.0
    beta, error = fit_logistic(np.c_[log_height - centre, occlusion], missed, clusters=identities)
    intercept = beta[0] - beta[1] * centre  # back to logistic(a + b log(h) + c occlusion)
    model = fit_miss_model(heights, occlusion, missed)  # what simulate uses
    rate = miss_probability(heights, occlusion, model["intercept"], model["log_height"], model["knots"],
                            model["hinges"], model["occlusion"])
    earlier, later = lag_one_pairs(identities, frames)
    after_miss, after_hit = missed[earlier], ~missed[earlier]
    p_miss_miss = float(missed[later][after_miss].mean()) if after_miss.any() else float("nan")
    p_miss_hit = float(missed[later][after_hit].mean()) if after_hit.any() else float("nan")
    leave = 1.0 - p_miss_miss + p_miss_hit  # 0 when no state is ever left
    markov = {"p_miss_given_miss": p_miss_miss, "p_miss_given_hit": p_miss_hit, "transitions": int(len(earlier)),
              "after_miss": int(after_miss.sum()), "after_hit": int(after_hit.sum()),
              "stationary": p_miss_hit / leave if np.isfinite(leave) and leave > 0 else float("nan")}
    by_class = {int(c): {"count": int((classes == c).sum()), "rate": float(missed[classes == c].mean())}
                for c in np.unique(classes)}
    return {"rate": float(missed.mean()) if len(missed) else float("nan"), "count": int(len(missed)),
            "occlusion_source": source, "mean_occlusion": float(occlusion.mean()) if len(occlusion) else 0.0,
            "logistic": {"intercept": float(intercept), "log_height": float(beta[1]), "occlusion": float(beta[2]),
                         "se_log_height": float(error[1]), "se_occlusion": float(error[2]),
                         "log_height_centre": centre},
            "model": model,
            "by_height": binned_rates(heights, missed, HEIGHT_EDGES),
            "by_occlusion": binned_rates(occlusion, missed, OCCLUSION_EDGES),
            "by_class": by_class, "markov": markov,
            "persistence": miss_persistence(missed[earlier], missed[later], rate[earlier], rate[later])}


def _false_positive_statistics(false, det_position, det_box, det_score, det_class, det_nearest, det_nearest_iou,
                               det_reference, gt_box, gt_class, n_frames) -> dict:
    per_frame = np.bincount(det_position[false], minlength=n_frames)
    mean = float(per_frame.mean()) if n_frames else float("nan")
    variance = float(per_frame.var()) if n_frames else float("nan")
    boxes = det_box[false]
    size = boxes[:, 2:] - boxes[:, :2]
    log_height_ratio = np.log(np.maximum(size[:, 1], 1e-6) / det_reference[false])
    log_aspect = np.log(np.maximum(size[:, 0], 1e-6) / np.maximum(size[:, 1], 1e-6))
    near = (det_nearest_iou[false] >= NEAR_IOU) & (det_nearest[false] >= 0)
    offsets = np.full((len(boxes), 4), np.nan)
    if near.any():
        offsets[near] = box_errors(gt_box[det_nearest[false][near]], boxes[near])
    nearest_class = gt_class[np.maximum(det_nearest[false], 0)] if len(gt_class) else np.zeros(0, np.int64)
    same_class = near & ((det_class[false] == nearest_class) | (nearest_class < 0))  # -1: GT without classes
    rows = np.c_[det_score[false], det_class[false], near, same_class, log_height_ratio, log_aspect, offsets]
    if len(rows) > MAX_FALSE_POSITIVE_ROWS:  # a fixed subset, so the statistics of one input are reproducible
        rows = rows[np.sort(np.random.default_rng(0).choice(len(rows), MAX_FALSE_POSITIVE_ROWS, replace=False))]
    return {"count": int(false.sum()), "per_frame_mean": mean, "variance": variance,
            "dispersion": variance / mean if mean > 0 else float("nan"),
            "scores": summary_quantiles(det_score[false]), "log_height_ratio": summary_quantiles(log_height_ratio),
            "log_aspect": summary_quantiles(log_aspect),
            "near_fraction": float(near.mean()) if len(near) else float("nan"),
            "near_other_class_fraction": float((near & ~same_class).mean()) if len(near) else float("nan"),
            "near_iou": summary_quantiles(det_nearest_iou[false][near]),
            "rows": [[None if np.isnan(v) else float(v) for v in row] for row in rows],
            "columns": list(FALSE_POSITIVE_COLUMNS)}


def relative_statistics(other: NoiseStatistics, base: NoiseStatistics) -> dict:
    """Return ``other``'s statistics relative to ``base``'s (the quality stream's against the safety stream's)."""
    def ratio(a, b):
        return float(a / b) if b and np.isfinite(a) and np.isfinite(b) else float("nan")

    out = {"miss_rate_ratio": ratio(other.miss["rate"], base.miss["rate"]),
           "false_positive_ratio": ratio(other.false_positives["per_frame_mean"],
                                         base.false_positives["per_frame_mean"])}
    for component in COMPONENTS:
        out[f"jitter_ratio_{component}"] = ratio(other.box_error[component]["robust_std"],
                                                 base.box_error[component]["robust_std"])
    out["jitter_ratio"] = float(np.mean([out[f"jitter_ratio_{c}"] for c in COMPONENTS]))
    return out


def error_correlation(ground_truth: dict, first: dict, second: dict, frames, class_aware: bool = True) -> list:
    """
    Return the correlation of two streams' box errors (per COMPONENTS) on the GT boxes both matched in a frame.

    ``second``'s rows that are a safety box republished (STREAM_SAFETY) are left out: what is compared is the quality
    detector's evidence, as the tracker receives it (quality_node's fused array), against the safety box.
    """
    first_errors, second_errors = [], []
    for frame in frames:
        _, boxes, _, classes = unpack_ground_truth(ground_truth.get(frame))
        if frame not in first or frame not in second or not len(boxes):
            continue
        other = second[frame].select(second[frame].streams != STREAM_SAFETY)
        classes = classes if class_aware else None
        rows_a, cols_a = match_frame(boxes, first[frame].boxes, classes,
                                     first[frame].class_ids if class_aware else None)
        rows_b, cols_b = match_frame(boxes, other.boxes, classes, other.class_ids if class_aware else None)
        common, in_a, in_b = np.intersect1d(rows_a, rows_b, return_indices=True)
        if len(common):
            first_errors.append(box_errors(boxes[common], first[frame].boxes[cols_a[in_a]]))
            second_errors.append(box_errors(boxes[common], other.boxes[cols_b[in_b]]))
    if not first_errors:
        return [float("nan")] * len(COMPONENTS)
    a, b = np.concatenate(first_errors), np.concatenate(second_errors)
    return [correlation(a[:, k], b[:, k]) for k in range(len(COMPONENTS))]


SHARED_ERROR_CANDIDATES = (0.0, 0.5, 0.7, 0.75, 0.8, 0.85, 0.9)
SHARED_ERROR_FRAMES = 2000  # frames of the recording the fit simulates (about 20 s)


def fit_shared_error(ground_truth: dict, safety: "CalibratedStreamModel", quality: "CalibratedStreamModel",
                     measured: list, frames, width: int = 1280, height: int = 720, seed: int = 0) -> dict:
    """
    Return the share of box-error innovations two simulated streams must share to err as alike as measured.

    The observable is :func:`error_correlation` of the safety stream against quality_node's fused array (its
    fusion code, benchmark_tracker.node_fusion), simulated on the same ground truth with each candidate share, the
    candidate whose mean correlation is nearest the measured mean chosen. The raw detectors' own correlation is not
    observable in a recording (the fused rows average both detectors' boxes).
    """
    from cadenet_evaluation.benchmark_tracker import node_fusion

    frames = list(frames)[:SHARED_ERROR_FRAMES]
    subset = {f: ground_truth[f] for f in frames}
    rows = {}
    for share in SHARED_ERROR_CANDIDATES:
        common = {"frames": frames, "miss_rng": np.random.default_rng([seed, 3]),
                  "shared_rng": np.random.default_rng([seed, 4]), "shared_error": share}
        first = simulate(subset, safety, np.random.default_rng([seed, 1]), width, height, stream=1, **common)
        common.update(miss_rng=np.random.default_rng([seed, 3]), shared_rng=np.random.default_rng([seed, 4]))
        second = simulate(subset, quality, np.random.default_rng([seed, 2]), width, height, stream=STREAM_QUALITY,
                          **common)
        fused = {f: node_fusion(first.get(f, Detections.empty()), second[f]) for f in frames}
        rows[share] = error_correlation(subset, first, fused, frames)
    target = float(np.nanmean(measured))
    best = min(rows, key=lambda share: abs(float(np.nanmean(rows[share])) - target))
    return {"shared_error": best, "measured": measured, "simulated": {str(k): v for k, v in rows.items()},
            "frames": len(frames)}


def joint_misses(ground_truth: dict, first: dict, second: dict, frames, class_aware: bool = False,
                 iou_threshold: float = 0.5) -> dict:
    """
    Return how two streams' misses of the same GT boxes go together: P(second misses | first missed / found it).

    Two detectors on one camera miss the same hard objects more often than independent ones would; a simulation
    that draws the streams independently overstates what the second adds.
    """
    empty = Detections.empty()
    missed = []
    for frame in frames:
        _, boxes, _, classes = unpack_ground_truth(ground_truth.get(frame))
        both = []
        for stream in (first, second):
            dets = stream.get(frame, empty)
            rows, _ = match_frame(boxes, dets.boxes, classes if class_aware else None,
                                  dets.class_ids if class_aware else None, iou_threshold)
            found = np.zeros(len(boxes), bool)
            found[rows] = True
            both.append(~found)
        missed.append(np.stack(both, axis=1) if len(boxes) else np.zeros((0, 2), bool))
    missed = np.concatenate(missed)
    first_missed, second_missed = missed[:, 0], missed[:, 1]
    return {"boxes": int(len(missed)), "first_missed": int(first_missed.sum()),
            "p_second_miss_given_first_miss": float(second_missed[first_missed].mean()) if first_missed.any()
            else float("nan"),
            "p_second_miss_given_first_hit": float(second_missed[~first_missed].mean()) if (~first_missed).any()
            else float("nan"),
            "p_both_missed": float((first_missed & second_missed).mean()) if len(missed) else float("nan")}


# --------------------------------------------------------------------------- the model and the simulation

def _tuple(values) -> tuple:
    return tuple(_tuple(v) if isinstance(v, (list, tuple)) else (float("nan") if v is None else float(v))
                 for v in values)


@dataclass(frozen=True)
class CalibratedStreamModel:
    """
    A detector stream as measured (:meth:`from_statistics`); :func:`simulate` generates one from ground truth.

    Box errors (x, y in GT box heights, log size ratios): the measured quantile function at Z_GRID of a Gaussian
    AR(1) latent variable per identity and component (``error_ar1``), scaled about the median by
    ``jitter_scale * (h / reference_height)^error_height_exponent``. Misses: per identity a latent Gaussian AR(1)
    (``miss_persistence``) under the threshold of a miss probability ``miss_scale`` times :func:`miss_probability`
    (a logit piecewise linear in log(h) and linear in occlusion; :func:`fit_miss_model`, :func:`miss_persistence`).
    True scores: the measured quantile function of an AR(1) latent variable. False positives: negative binomial
    counts (Poisson when the dispersion is <= 1) of rows resampled from the measured ones (FALSE_POSITIVE_COLUMNS).
    """

    error_quantiles: tuple  # 4 x len(Z_GRID), one per COMPONENTS, of a box of reference_height
    error_ar1: tuple  # 4
    error_height_exponent: tuple  # 4: the errors scale as (height / reference_height)^exponent
    reference_height: float
    miss_intercept: float
    miss_log_height: float
    miss_knots: tuple  # log heights where the logit's slope in log(h) changes by miss_hinges
    miss_hinges: tuple
    miss_occlusion: float
    miss_persistence: float
    true_score_quantiles: tuple  # len(Z_GRID)
    true_score_ar1: float
    false_positives_per_frame: float
    false_positive_dispersion: float
    false_positive_rows: tuple  # rows of FALSE_POSITIVE_COLUMNS (NaN offsets for background ones)
    z_grid: tuple = Z_GRID
    match_iou: float = 0.5  # the matching threshold of the measurement (simulated true boxes stay above it)
    occlusion: str = "auto"  # see occlusion_source
    miss_scale: float = 1.0  # multiplies the miss probability (a quality stream borrowed from a safety stream)
    jitter_scale: float = 1.0  # multiplies the box errors about their median
    name: str = ""

    @classmethod
    def from_statistics(cls, statistics: NoiseStatistics) -> "CalibratedStreamModel":
        box, miss, fp = statistics.box_error, statistics.miss, statistics.false_positives
        dispersion = fp["dispersion"]
        return cls(error_quantiles=tuple(tuple(box[c]["normalised_quantiles"]) for c in COMPONENTS),
                   error_ar1=tuple(_finite(box[c]["ar1"], 0.0) for c in COMPONENTS),
                   error_height_exponent=tuple(box[c]["height_exponent"] for c in COMPONENTS),
                   reference_height=box["reference_height"],
                   miss_intercept=miss["model"]["intercept"], miss_log_height=miss["model"]["log_height"],
                   miss_knots=_tuple(miss["model"]["knots"]), miss_hinges=_tuple(miss["model"]["hinges"]),
                   miss_occlusion=miss["model"]["occlusion"], miss_persistence=miss["persistence"],
                   match_iou=statistics.notes.get("iou_threshold", 0.5),
                   true_score_quantiles=tuple(statistics.true_scores["quantiles"]),
                   true_score_ar1=_finite(statistics.true_scores["ar1"], 0.0),
                   false_positives_per_frame=_finite(fp["per_frame_mean"], 0.0),
                   false_positive_dispersion=_finite(dispersion, 1.0), false_positive_rows=_tuple(fp["rows"]),
                   occlusion=miss["occlusion_source"], name=statistics.name)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "CalibratedStreamModel":
        data = dict(data)
        for key in ("error_quantiles", "error_ar1", "error_height_exponent", "miss_knots", "miss_hinges",
                    "true_score_quantiles", "false_positive_rows", "z_grid"):
            data[key] = _tuple(data[key])
        return cls(**data)

    def scaled(self, miss_ratio: float = 1.0, jitter_ratio: float = 1.0, false_positive_ratio: float = 1.0,
               name: str | None = None) -> "CalibratedStreamModel":
        """Return another detector: this stream with its miss rate, box errors and false-positive rate multiplied."""
        return replace(self, miss_scale=self.miss_scale * miss_ratio, jitter_scale=self.jitter_scale * jitter_ratio,
                       false_positives_per_frame=self.false_positives_per_frame * false_positive_ratio,
                       name=self.name if name is None else name)


def _finite(value, default: float) -> float:
    return float(value) if value is not None and np.isfinite(value) else default


def _latent_step(previous: np.ndarray, coefficient, gap: np.ndarray, rng: np.random.Generator,
                 shared_rng: np.random.Generator | None = None, shared: float = 0.0) -> np.ndarray:
    """
    Return the next values of stationary unit Gaussian AR(1) processes ``gap`` frames on (inf: a fresh draw).

    With ``shared_rng``, the share ``shared`` of the innovations' variance is drawn from it (the same draws for
    every stream given a generator of that seed: their processes correlate by ``shared``).
    """
    decay = np.where(np.isfinite(gap), np.power(coefficient, np.minimum(gap, 1e6)), 0.0)
    innovation = rng.standard_normal(previous.shape)
    if shared_rng is not None:
        innovation = np.sqrt(shared) * shared_rng.standard_normal(previous.shape) + np.sqrt(1.0 - shared) * innovation
    return decay * previous + np.sqrt(1.0 - decay ** 2) * innovation


def matchable(gt_boxes: np.ndarray, errors: np.ndarray, medians: np.ndarray, iou: float) -> np.ndarray:
    """
    Return the boxes of ``errors`` about ``gt_boxes``, each deviation from ``medians`` shrunk until IoU >= ``iou``.

    The measured errors are those of matched boxes: each error vector stays above the matching threshold, but
    components drawn one by one can combine beyond it, and such a box would be measured as a miss plus a false
    positive on top of the measured ones. A few per cent of the boxes are pulled in, by bisection on the factor.
    """
    boxes = apply_box_errors(gt_boxes, errors)
    far = paired_iou(boxes, gt_boxes) < iou
    if not far.any():
        return boxes
    low, high = np.zeros(far.sum()), np.ones(far.sum())
    for _ in range(20):
        middle = 0.5 * (low + high)
        trial = apply_box_errors(gt_boxes[far], medians + middle[:, None] * (errors[far] - medians))
        fine = paired_iou(trial, gt_boxes[far]) >= iou
        low, high = np.where(fine, middle, low), np.where(fine, high, middle)
    boxes[far] = apply_box_errors(gt_boxes[far], medians + low[:, None] * (errors[far] - medians))
    return boxes


def simulate(ground_truth: dict, model: CalibratedStreamModel, rng: np.random.Generator, width: int = 1920,
             height: int = 1080, stream: int = 0, frames=None, class_id: int = 0,
             miss_rng: np.random.Generator | None = None, shared_rng: np.random.Generator | None = None,
             shared_error: float = 0.0) -> dict:
    """
    Return a simulated detector stream, frame -> Detections labelled ``stream``.

    ``ground_truth`` as for :func:`measure` (without class ids every box gets ``class_id``); ``frames``: the frames
    to generate (default: first to last GT frame), ``width`` x ``height`` the image for background false positives.
    ``miss_rng`` (default ``rng``) draws the latent miss variables alone: two streams simulated on the same ground
    truth with generators of one seed there miss the same objects, the one of the lower miss rate a subset of the
    other's misses (YOLO11n's two streams on the DAWN clips: the quality stream missed 83 % of what the safety
    stream missed, 3 % of what it found; independent draws would overstate what the second stream adds).
    ``shared_rng`` with ``shared_error`` (0..1): that share of the box errors' innovations comes from ``shared_rng``,
    so two streams given generators of one seed there err alike on an object (correlation ``shared_error`` between
    their errors): one detector on the frame and on its enhanced copy, not two independent detectors.

    Unlike benchmark_tracker's ``perturb`` (each box missed independently at a rate linear in visibility, i.i.d.
    Gaussian jitter of a hand-set std, Poisson false positives anywhere with a score 0.3 below the true ones), each
    identity carries its state from frame to frame: a latent AR(1) miss variable under the measured size /
    occlusion miss probability (a missed faint object stays missed; the rate in each frame is that probability),
    AR(1)-correlated box errors with the measured distribution (heavy tails, bias, growing for small boxes), AR(1)
    scores from the measured distribution. False positives are over-dispersed counts of measured rows: duplicates
    and part boxes around a detected GT box, class confusions on a box of another class, the others at measured
    sizes relative to the frame's GT heights anywhere in the image; one that would be matched (taking a GT box from
    its detection) is drawn again, as a real false positive is one that lost the matching.
    """
    z_grid = np.asarray(model.z_grid)
    error_quantiles = np.asarray(model.error_quantiles, np.float64)
    medians = np.array([np.interp(0.0, z_grid, q) for q in error_quantiles])
    exponents = np.asarray(model.error_height_exponent, np.float64)
    score_quantiles = np.asarray(model.true_score_quantiles, np.float64)
    rows = np.asarray(model.false_positive_rows, np.float64).reshape(-1, len(FALSE_POSITIVE_COLUMNS))
    source = occlusion_source(ground_truth, model.occlusion) if ground_truth else "boxes"
    frames = range(min(ground_truth), max(ground_truth) + 1) if frames is None else frames
    entries = [unpack_ground_truth(entry) for entry in ground_truth.values()]
    all_ids = np.unique(np.concatenate([e[0] for e in entries])) if entries else np.zeros(0, np.int64)
    all_heights = np.concatenate([e[1][:, 3] - e[1][:, 1] for e in entries]) if entries else np.zeros(0)
    overall_height = float(np.median(all_heights)) if len(all_heights) else 100.0
    last_frame = np.full(len(all_ids), -np.inf)
    miss_state = np.zeros(len(all_ids))
    error_state = np.zeros((len(all_ids), 4))
    score_state = np.zeros(len(all_ids))
    persistence = float(np.clip(model.miss_persistence, 0.0, 0.999))
    ar1 = np.clip(np.asarray(model.error_ar1, np.float64), -0.99, 0.99)
    score_ar1 = float(np.clip(model.true_score_ar1, -0.99, 0.99))
    out = {}
    for frame in frames:
        ids, boxes, visibility, classes = unpack_ground_truth(ground_truth.get(frame))
        labelled = classes is not None
        classes = classes if labelled else np.full(len(ids), class_id, np.int64)
        index = np.searchsorted(all_ids, ids)
        gap = frame - last_frame[index]  # inf for an identity not seen before: a fresh draw from the stationary law
        heights = boxes[:, 3] - boxes[:, 1]
        rate = np.clip(model.miss_scale * miss_probability(
            heights, frame_occlusion(boxes, visibility, source), model.miss_intercept, model.miss_log_height,
            model.miss_knots, model.miss_hinges, model.miss_occlusion), 0.0, 1.0)
        miss_state[index] = _latent_step(miss_state[index], persistence, gap, rng if miss_rng is None else miss_rng)
        error_state[index] = _latent_step(error_state[index], ar1, gap[:, None], rng, shared_rng, shared_error)
        score_state[index] = _latent_step(score_state[index], score_ar1, gap, rng)
        last_frame[index] = frame
        kept = miss_state[index] >= ndtri(rate)
        errors = np.stack([np.interp(error_state[index[kept], k], z_grid, error_quantiles[k]) for k in range(4)],
                          axis=1) if kept.any() else np.zeros((0, 4))
        size_factor = np.power(np.maximum(heights[kept], 1e-6)[:, None] / model.reference_height, exponents)
        errors = medians + model.jitter_scale * size_factor * (errors - medians)
        true_boxes = matchable(boxes[kept], errors, medians, model.match_iou + 0.01)
        true_scores = np.interp(score_state[index[kept]], z_grid, score_quantiles)
        detection_iou = np.zeros(len(boxes))  # each GT box's IoU with its own detection (0: missed)
        detection_iou[kept] = paired_iou(true_boxes, boxes[kept])
        frame_height = float(np.median(heights)) if len(heights) else overall_height
        false_boxes, false_scores, false_classes = _false_positives(
            model, rows, rng, boxes, classes, detection_iou, frame_height, width, height)
        if not labelled:
            false_classes = np.full(len(false_boxes), class_id)
        out[frame] = Detections(boxes=np.concatenate([true_boxes, false_boxes]),
                                scores=np.clip(np.concatenate([true_scores, false_scores]), 0.0, 1.0),
                                class_ids=np.concatenate([classes[kept], false_classes]).astype(np.int32),
                                streams=stream)
    return out


FALSE_POSITIVE_REDRAWS = 5  # a false positive still matchable after this many draws is left out


def _false_positives(model: CalibratedStreamModel, rows: np.ndarray, rng: np.random.Generator, gt_boxes: np.ndarray,
                     gt_classes: np.ndarray, detection_iou: np.ndarray, frame_height: float, width: int,
                     height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (boxes, scores, class ids) of one frame's false positives (see :func:`simulate`)."""
    mean, dispersion = model.false_positives_per_frame, model.false_positive_dispersion
    if mean <= 0 or not len(rows):
        return np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64)
    if dispersion > 1.0 + 1e-6:  # negative binomial of that mean and variance / mean
        count = rng.negative_binomial(mean / (dispersion - 1.0), 1.0 / dispersion)
    else:
        count = rng.poisson(mean)
    boxes, scores, classes = np.zeros((count, 4)), np.zeros(count), np.zeros(count, np.int64)
    todo = np.arange(count)
    for _ in range(FALSE_POSITIVE_REDRAWS):
        if not len(todo):
            break
        chosen = rows[rng.integers(0, len(rows), len(todo))]
        boxes[todo], classes[todo] = _place_false_positives(chosen, rng, gt_boxes, gt_classes, detection_iou > 0,
                                                            frame_height, width, height)
        scores[todo] = chosen[:, 0]
        # matchable: IoU >= the threshold with a GT box of its class, above that box's own detection's
        overlap = iou_matrix(boxes[todo], gt_boxes)
        steals = ((overlap >= model.match_iou) & (overlap > detection_iou[None, :])
                  & (classes[todo][:, None] == gt_classes[None, :])).any(axis=1)
        todo = todo[steals]
    keep = np.ones(count, bool)
    keep[todo] = False
    return boxes[keep], scores[keep], classes[keep]


def _place_false_positives(chosen: np.ndarray, rng: np.random.Generator, gt_boxes: np.ndarray,
                           gt_classes: np.ndarray, detected: np.ndarray, frame_height: float, width: int,
                           height: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the boxes and class ids of false positives of the measured ``chosen`` rows in one frame."""
    column = {name: i for i, name in enumerate(FALSE_POSITIVE_COLUMNS)}
    offsets = chosen[:, column["x"]:column["log_h"] + 1]
    boxes = np.zeros((len(chosen), 4))
    classes = chosen[:, column["class_id"]].astype(np.int64)
    near = chosen[:, column["near"]] > 0.5
    same_class = chosen[:, column["same_class"]] > 0.5
    placed = np.zeros(len(chosen), bool)
    duplicate = near & same_class & detected.any()
    if duplicate.any():  # around a detected box: a duplicate or part box of it
        anchor = rng.choice(np.flatnonzero(detected), int(duplicate.sum()))
        boxes[duplicate] = apply_box_errors(gt_boxes[anchor], offsets[duplicate])
        classes[duplicate] = gt_classes[anchor]
        placed |= duplicate
    for row in np.flatnonzero(near & ~same_class):  # a class confusion: on a box of another class (few a frame)
        others = np.flatnonzero(gt_classes != classes[row])
        if len(others):
            boxes[row] = apply_box_errors(gt_boxes[rng.choice(others)][None], offsets[row][None])[0]
            placed[row] = True
    background = ~placed
    box_height = frame_height * np.exp(chosen[background, column["log_height_ratio"]])
    box_width = box_height * np.exp(chosen[background, column["log_aspect"]])
    corner = rng.random((int(background.sum()), 2)) * np.maximum(np.c_[width - box_width, height - box_height], 1.0)
    boxes[background] = np.c_[corner, corner + np.c_[box_width, box_height]]
    return boxes, classes


# --------------------------------------------------------------------------- sources

def pool_sequences(parts: list) -> tuple[dict, dict, list]:
    """
    Return one (ground truth, detections, frames) of several sequences' (ground truth, detections, frames).

    Frames and identities are renumbered so that no identity and no consecutive pair of frames spans two sequences.
    """
    ground_truth, detections, frames = {}, {}, []
    frame_offset, id_offset = 1, 0
    for truth, dets, sequence_frames in parts:
        sequence_frames = list(sequence_frames)
        shift = frame_offset - min(sequence_frames)
        for frame, entry in truth.items():
            ground_truth[frame + shift] = (np.asarray(entry[0]) + id_offset, *entry[1:])
        detections.update({frame + shift: d for frame, d in dets.items()})
        frames += [f + shift for f in sequence_frames]
        frame_offset = max(frames) + 2
        id_offset += int(max((np.max(e[0]) for e in truth.values() if len(e[0])), default=0)) + 1
    return ground_truth, detections, frames


def mot15_data(root: pathlib.Path | None = None, sequences=None) -> tuple | None:
    """Return the pooled (ground truth, detections, frames, sequence names) of the MOT15 TUD sequences, or None."""
    from cadenet_evaluation.benchmark_tracker import load_mot15, MOT15_SEQUENCES, shared_root

    root = shared_root() / "mot" if root is None else pathlib.Path(root)
    loaded = [load_mot15(root, name) for name in (sequences or MOT15_SEQUENCES)]
    loaded = [sequence for sequence in loaded if sequence is not None]
    if not loaded:
        return None
    pooled = pool_sequences([(s.ground_truth, s.detections, range(1, s.frames + 1)) for s in loaded])
    return (*pooled, [s.name for s in loaded])


def mot15_statistics(root: pathlib.Path | None = None, sequences=None) -> NoiseStatistics | None:
    """
    Return the statistics of SORT's Faster R-CNN detections of MOT15 TUD-Campus + TUD-Stadtmitte, or None if absent.

    ``root``: the folder holding MOT15/<sequence>/{det,gt} (default ``$CADENET_SHARED/mot``). Every detection of
    det.txt counts, whatever its score (SORT and the MOT15 benchmark use them all); the score distribution says
    what that includes.
    """
    data = mot15_data(root, sequences)
    if data is None:
        return None
    ground_truth, detections, frames, names = data
    return measure(ground_truth, detections, frames=frames, name="MOT15 TUD, Faster R-CNN",
                   notes={"sequences": names, "score_threshold": "none (all of det.txt)"})


def _subsequence_affine(still: np.ndarray, still_classes: np.ndarray, boxes: np.ndarray, classes: np.ndarray,
                        predicted: tuple | None) -> tuple | None:
    """
    Return (scale, translation) mapping the still's boxes onto a frame's, or None where no box pair gives one.

    A clip frame's GT is the still's mapped by one scale + translation (moving_clips.transform_ground_truth) and
    clipped to the frame: each pair (frame box, still box) of one class whose width and height ratios agree is a
    hypothesis; the one most pairs agree with (to 0.5 px) wins, ties going to the one nearest ``predicted``.
    """
    still_size, size = still[:, 2:] - still[:, :2], boxes[:, 2:] - boxes[:, :2]
    scale_w = size[:, None, 0] / np.maximum(still_size[None, :, 0], 1e-9)
    scale_h = size[:, None, 1] / np.maximum(still_size[None, :, 1], 1e-9)
    pairs = ((classes[:, None] == still_classes[None, :]) & (np.abs(scale_w - scale_h) <= 1e-3 * scale_w)
             & (scale_w > 0.2) & (scale_w < 5.0))
    j, k = np.nonzero(pairs)
    if not len(j):
        return None
    scale = 0.5 * (scale_w + scale_h)[j, k]
    translation = boxes[j, :2] - scale[:, None] * still[k, :2]
    agree = ((np.abs(scale[:, None] - scale[None]) <= 1e-3 * scale[:, None])
             & (np.abs(translation[:, None] - translation[None]).max(axis=2) <= 0.5))
    support = agree.sum(axis=1)
    distance = (np.zeros(len(j)) if predicted is None else
                np.abs(scale - predicted[0]) * 1e3 + np.abs(translation - predicted[1]).sum(axis=1))
    best = np.lexsort((distance, -support))[0]
    return float(scale[best]), translation[best]


def clip_identities(frames: list) -> tuple[dict, dict]:
    """
    Return identities of the DAWN clip frames' GT boxes (frame index -> ids) and how many boxes got one each way.

    Derived exactly, not tracked: each clip frame's GT is the still's GT (its first frame, the whole still) mapped by
    that frame's crop affine (a scale and a translation) and clipped, rows kept in order (moving_clips). So a box's
    identity is the still row it comes from: the affine is recovered from the box pairs it maps exactly
    (:func:`_subsequence_affine`; where every box is clipped, extrapolated from the previous frames), the still's
    boxes are mapped by it and assigned to the frame's by Hungarian on IoU >= 0.5 (class-aware). Counts: "exact"
    (IoU >= 0.99), "clipped" (cut by the frame border), "chained" (no affine: IoU >= 0.3 with the previous frame),
    "new"; "order_violations" counts frames whose rows do not come out in the still's order (0 when exact).
    """
    clips = {}
    for frame in sorted(frames, key=lambda f: f.index):
        clips.setdefault(frame.name.split("#")[0], []).append(frame)
    identities = {}
    counts = {"exact": 0, "clipped": 0, "chained": 0, "new": 0, "order_violations": 0, "clips": len(clips)}
    base = 10000
    for clip_number, clip in enumerate(clips.values()):
        first = clip[0].ground_truth
        still, still_classes = first.boxes.astype(np.float64), first.class_ids.astype(np.int64)
        history, previous, new_id = [], None, base * clip_number + base // 2
        for frame in clip:
            boxes = frame.ground_truth.boxes.astype(np.float64)
            classes = frame.ground_truth.class_ids.astype(np.int64)
            ids = np.full(len(boxes), -1, np.int64)
            predicted = None
            if len(history) >= 2:  # constant-velocity extrapolation of the zoom and drift
                predicted = (2 * history[-1][0] - history[-2][0], 2 * history[-1][1] - history[-2][1])
            elif history:
                predicted = history[-1]
            affine = _subsequence_affine(still, still_classes, boxes, classes, predicted) if len(still) else None
            affine = affine or predicted
            if affine is not None and len(boxes):
                history.append(affine)
                mapped = np.c_[still[:, :2] * affine[0] + affine[1], still[:, 2:] * affine[0] + affine[1]]
                iou = iou_matrix(boxes, mapped)
                rows, cols = assign(1.0 - iou, (iou >= 0.5) & (classes[:, None] == still_classes[None, :]))
                ids[rows] = base * clip_number + cols
                exact = iou[rows, cols] >= 0.99
                counts["exact"] += int(exact.sum())
                counts["clipped"] += int((~exact).sum())
                counts["order_violations"] += int(np.any(np.diff(ids[ids >= 0]) <= 0))
            if previous is not None and (ids < 0).any():
                free = np.flatnonzero(ids < 0)
                iou = iou_matrix(boxes[free], previous[1])
                rows, cols = assign(1.0 - iou, (iou >= 0.3) & (classes[free][:, None] == previous[2][None, :])
                                    & ~np.isin(previous[0], ids)[None, :])
                ids[free[rows]] = previous[0][cols]
                counts["chained"] += len(rows)
            for row in np.flatnonzero(ids < 0):
                ids[row], new_id = new_id, new_id + 1
                counts["new"] += 1
            identities[frame.index] = ids
            previous = (ids, boxes, classes)
    return identities, counts


@dataclass(frozen=True)
class ClipStream:
    """One detector stream of the DAWN clips: its detections, the frames it covers and how it was read."""

    detections: dict  # frame index -> Detections
    frames: list  # the frames it answered
    notes: dict


def dawn_clip_data(events_pkl: pathlib.Path = DEFAULT_EVENTS) -> tuple[dict, dict, dict] | None:
    """
    Return (ground truth with identities and classes, {stream: ClipStream}, identity counts), or None if absent.

    ``events_pkl``: ``evaluate_clips --save-events`` (keys frames, events). Streams: ``safety`` (the safety topic,
    conf >= 0.25), ``safety+candidates`` (with the low-score boxes the tracker's second stage takes, conf >= 0.1),
    ``quality detector`` (the rows of the quality node's fused array that its detector found, STREAM_QUALITY or
    STREAM_FUSED, the fused rows with fused coordinates; the array's other rows, STREAM_SAFETY, are safety boxes
    republished, a few dozen in a run) on the frames the quality stream answered. GT identities:
    :func:`clip_identities`.
    """
    events_pkl = pathlib.Path(events_pkl)
    if not events_pkl.is_file():
        return None
    from cadenet_evaluation.evaluate_clips import read_recording

    recorded = read_recording(events_pkl)
    frames = recorded["frames"]
    identities, identity_counts = clip_identities(frames)
    ground_truth = {f.index: (identities[f.index], f.ground_truth.boxes.astype(np.float64),
                              np.ones(len(f.ground_truth)), f.ground_truth.class_ids.astype(np.int64)) for f in frames}
    index_of = {f.stamp: f.index for f in frames}
    by_kind = {}
    for kind, stamp, value in recorded["events"]:
        if kind in ("safety", "candidates", "quality") and stamp in index_of:
            by_kind.setdefault(kind, {})[index_of[stamp]] = value
    safety, candidates = by_kind.get("safety", {}), by_kind.get("candidates", {})
    quality = by_kind.get("quality", {})
    with_candidates = {f: Detections.concatenate([d, candidates[f]]) if f in candidates else d
                       for f, d in safety.items()}
    detector = {f: d.select(np.isin(d.streams, (STREAM_QUALITY, STREAM_FUSED))) for f, d in quality.items()}
    every_frame = sorted(ground_truth)
    streams = {"safety": ClipStream(safety, every_frame, {"score_threshold": "0.25 (the safety topic)"}),
               "safety+candidates": ClipStream(with_candidates, every_frame,
                                               {"score_threshold": "0.1 (the topic and the candidates)"}),
               "quality detector": ClipStream(detector, sorted(quality), {
                   "rows": "STREAM_QUALITY and STREAM_FUSED of the fused array",
                   "frames": f"the {len(quality)} of {len(frames)} the quality stream answered"})}
    return ground_truth, streams, identity_counts


def dawn_clip_statistics(events_pkl: pathlib.Path = DEFAULT_EVENTS) -> dict | None:
    """
    Return {stream: NoiseStatistics} of YOLO11n on the moving DAWN clips of a graph run, or None if the file is absent.

    The recording of the tuning (even) half, the side a calibration may use; streams as :func:`dawn_clip_data`,
    matched class-aware (as the DAWN scorer), each on the frames it answered.
    """
    data = dawn_clip_data(events_pkl)
    return None if data is None else clip_statistics(data, str(events_pkl))


def clip_statistics(data: tuple, source: str) -> dict:
    """Return {stream: NoiseStatistics} of :func:`dawn_clip_data`'s ``data`` (read from ``source``)."""
    ground_truth, streams, identity_counts = data
    notes = {"source": source, "identities": "exact, from each clip frame's crop affine (clip_identities)",
             "identity_counts": identity_counts}
    return {name: measure({f: ground_truth[f] for f in stream.frames}, stream.detections, True, frames=stream.frames,
                          name=f"DAWN clips, YOLO11n {name}", notes={**notes, **stream.notes})
            for name, stream in streams.items()}


# --------------------------------------------------------------------------- report

def check_model(statistics: NoiseStatistics, ground_truth: dict, frames, class_aware: bool, seed: int = 0,
                width: int = 1920, height: int = 1080) -> NoiseStatistics:
    """Return the statistics of a stream simulated from ``statistics``' model on the same ground truth (a check)."""
    model = CalibratedStreamModel.from_statistics(statistics)
    simulated = simulate(ground_truth, model, np.random.default_rng(seed), width, height, frames=frames)
    return measure(ground_truth, simulated, class_aware, frames=frames, name=f"simulated from {statistics.name}")


def _format(value, digits: int = 3, sign: bool = False) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"


def statistics_tables(rows: dict) -> list[str]:
    """Return the printed tables of {label: NoiseStatistics}."""
    width = max([24] + [len(label) + 2 for label in rows])
    lines = ["", "box error of matched detections (x, y: centre offset / GT height; log_w, log_h: log size ratio); "
             "AR(1): lag-1 correlation of the normal scores, same identity, consecutive matched frames",
             f"{'stream':<{width}}{'pairs':>7}{'AR pairs':>9}" + "".join(
                 f"{c + ' bias':>12}{'rstd':>7}{'std':>7}{'AR1':>6}" for c in COMPONENTS)]
    for label, s in rows.items():
        cells = "".join(f"{_format(s.box_error[c]['bias'], 3, True):>12}{_format(s.box_error[c]['robust_std']):>7}"
                        f"{_format(s.box_error[c]['std']):>7}{_format(s.box_error[c]['ar1'], 2):>6}"
                        for c in COMPONENTS)
        lines.append(f"{label:<{width}}{s.counts['matched']:>7}{s.counts['error_pairs']:>9}{cells}")
    lines += ["", "misses: P(miss) = logistic(a + b log(h px) + c occlusion) (+- standard error, clustered by "
              "identity); Markov chain per identity; latent = the AR(1) of the latent miss variable (persistence "
              "beyond size and occlusion)",
              f"{'stream':<{width}}{'GT':>7}{'miss':>7}{'a':>7}{'b':>14}{'c':>14}{'occl. from':>11}"
              f"{'P(m|m)':>8}{'P(m|h)':>8}{'trans.':>8}{'latent':>8}"]
    for label, s in rows.items():
        m, lg = s.miss, s.miss["logistic"]
        lines.append(f"{label:<{width}}{m['count']:>7}{_format(m['rate']):>7}{_format(lg['intercept'], 2):>7}"
                     f"{_format(lg['log_height'], 2, True) + ' +-' + _format(lg['se_log_height'], 2):>14}"
                     f"{_format(lg['occlusion'], 2, True) + ' +-' + _format(lg['se_occlusion'], 2):>14}"
                     f"{m['occlusion_source']:>11}{_format(m['markov']['p_miss_given_miss']):>8}"
                     f"{_format(m['markov']['p_miss_given_hit']):>8}{m['markov']['transitions']:>8}"
                     f"{_format(m['persistence']):>8}")
    lines += binned_rate_lines(rows, "by_height", "miss rate by GT box height (px), (count)", HEIGHT_EDGES, width)
    lines += binned_rate_lines(rows, "by_occlusion", "miss rate by occlusion, (count)", OCCLUSION_EDGES, width)
    lines += ["", "false positives per frame (mean, variance / mean), near a GT box (IoU >= 0.1), their scores and "
              "heights / the frame's median GT height; true detections' scores",
              f"{'stream':<{width}}{'frames':>7}{'FP':>7}{'FP/frame':>9}{'disp.':>7}{'near':>6}"
              f"{'FP score q5/50/95':>20}"
              f"{'FP h ratio q5/50/95':>21}{'TP score q5/50/95':>20}{'TP AR1':>8}"]
    for label, s in rows.items():
        fp, tp = s.false_positives, s.true_scores
        ratio = [math.exp(fp["log_height_ratio"][q]) if np.isfinite(fp["log_height_ratio"][q]) else float("nan")
                 for q in ("q5", "q50", "q95")]
        lines.append(f"{label:<{width}}{s.counts['frames']:>7}{fp['count']:>7}{_format(fp['per_frame_mean'], 2):>9}"
                     f"{_format(fp['dispersion'], 2):>7}{_format(fp['near_fraction'], 2):>6}"
                     f"{'/'.join(_format(fp['scores'][q], 2) for q in ('q5', 'q50', 'q95')):>20}"
                     f"{'/'.join(_format(r, 2) for r in ratio):>21}"
                     f"{'/'.join(_format(tp[q], 2) for q in ('q5', 'q50', 'q95')):>20}{_format(tp['ar1'], 2):>8}")
    return lines


def binned_rate_lines(rows: dict, key: str, title: str, edges: tuple, width: int) -> list[str]:
    """Return the table of each stream's binned miss rates ``miss[key]`` (rate and count per bin)."""
    bins = [f"{edges[i]:.3g}-{edges[i + 1]:.3g}" for i in range(len(edges) - 1)]  # 3 digits: 1.0001 shows as 1
    lines = ["", title, f"{'stream':<{width}}" + "".join(f"{b:>13}" for b in bins)]
    for label, s in rows.items():
        by = s.miss[key]
        lines.append(f"{label:<{width}}" + "".join(f"{_format(r, 2) + ' (' + str(n) + ')':>13}" if n else f"{'-':>13}"
                                                   for r, n in zip(by["rate"], by["count"])))
    return lines


def jitter_by_height_lines(rows: dict) -> list[str]:
    """Return the table of the centre jitter (robust std of x, y) by GT box height."""
    width = max([24] + [len(label) + 2 for label in rows])
    edges = HEIGHT_EDGES
    bins = [f"{edges[i]:g}-{edges[i + 1]:g}" for i in range(len(edges) - 1)]
    lines = ["", "centre jitter by GT box height (px): robust std of x / y in box heights (bins of >= 10 pairs); the "
             "fitted exponents: errors scale as height^exponent (x / y / log_w / log_h)",
             f"{'stream':<{width}}" + "".join(f"{b:>13}" for b in bins) + f"{'exponents':>26}"]
    for label, s in rows.items():
        by = s.box_error["by_height"]
        exponents = "/".join(_format(s.box_error[c]["height_exponent"], 2, True) for c in COMPONENTS)
        lines.append(f"{label:<{width}}" + "".join(
            f"{_format(x, 3) + '/' + _format(y, 3):>13}" if n >= 10 else f"{'-':>13}"
            for x, y, n in zip(by["robust_std_x"], by["robust_std_y"], by["count"])) + f"{exponents:>26}")
    return lines


def plot_statistics(rows: dict):
    """Miss rate vs GT box height (binned, and the model at the mean occlusion); centre-error histograms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (miss_axis, jitter_axis) = plt.subplots(1, 2, figsize=(13, 4.8))
    for n, (label, s) in enumerate(rows.items()):
        colour = f"C{n}"
        by = s.miss["by_height"]
        edges = np.array(by["edges"], np.float64)
        edges[-1] = edges[-2] * 2
        centres = np.sqrt(np.maximum(edges[:-1], 8.0) * edges[1:])
        enough = np.array(by["count"]) >= 20
        miss_axis.plot(centres[enough], np.array(by["rate"])[enough], "o", color=colour, label=label)
        model, heights = s.miss["model"], np.geomspace(10, 1000, 100)
        miss_axis.plot(heights, miss_probability(heights, np.full(len(heights), s.miss["mean_occlusion"]),
                                                 model["intercept"], model["log_height"], model["knots"],
                                                 model["hinges"], model["occlusion"]), "-", color=colour, alpha=0.6)
        histogram = s.box_error["histogram"]
        hist_edges = np.array(histogram["edges"])
        counts = np.array(histogram["x"]) + np.array(histogram["y"])
        if counts.sum():
            jitter_axis.step(hist_edges[:-1], counts / counts.sum() / np.diff(hist_edges), where="post",
                             color=colour, label=f"{label} (rstd x {s.box_error['x']['robust_std']:.3f})")
    grid = np.linspace(-0.2, 0.2, 200)
    jitter_axis.plot(grid, np.exp(-0.5 * (grid / 0.06) ** 2) / (0.06 * np.sqrt(2 * np.pi)), "k--",
                     label="perturb's SAFETY_STREAM (0.06)")
    miss_axis.set_xscale("log")
    miss_axis.set_xlabel("GT box height (px)")
    miss_axis.set_ylabel("miss rate")
    miss_axis.set_ylim(0, 1)
    miss_axis.set_title("miss rate by GT height (points: bins of >= 20 boxes; lines: the model at the mean occlusion)",
                        fontsize=9)
    miss_axis.legend(fontsize=7)
    jitter_axis.set_xlabel("centre error x and y / GT box height")
    jitter_axis.set_ylabel("density")
    jitter_axis.set_title("per-frame centre error of matched detections", fontsize=9)
    jitter_axis.legend(fontsize=7)
    for axis in (miss_axis, jitter_axis):
        axis.grid(alpha=0.3)
    figure.tight_layout()
    return figure


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="detector_noise", description=__doc__.split("\n\n")[0])
    parser.add_argument("--events", type=pathlib.Path, default=DEFAULT_EVENTS,
                        help="events pickle of an evaluate_clips --save-events run on the even (tuning) half")
    parser.add_argument("--mot", type=pathlib.Path, default=None,
                        help="folder with MOT15/<sequence>/{det,gt} (default $CADENET_SHARED/mot)")
    parser.add_argument("--output", type=pathlib.Path, default=DEFAULT_OUTPUT)
    parser.add_argument("--seed", type=int, default=0, help="seed of the model check (simulate, then measure)")
    return parser.parse_args(argv)


def measure_mot15(args, measured: dict, checks: dict) -> None:
    """Add MOT15 TUD's statistics to ``measured`` and its model check and perturb's stream to ``checks``."""
    mot = mot15_data(args.mot)
    if mot is None:
        from cadenet_evaluation.benchmark_tracker import shared_root
        print(f"[detector_noise] skip MOT15: needs MOT15/TUD-*/{{det/det.txt,gt/gt.txt}} under "
              f"{args.mot or shared_root() / 'mot'}")
        return
    ground_truth, detections, frames, names = mot
    label = "MOT15 TUD FRCNN"
    measured[label] = measure(ground_truth, detections, frames=frames, name="MOT15 TUD, Faster R-CNN",
                              notes={"sequences": names, "score_threshold": "none (all of det.txt)"})
    checks[f"{label}: simulated"] = check_model(measured[label], ground_truth, frames, False, args.seed)
    checks[f"{label}: perturb SAFETY"] = _perturb_check(ground_truth, frames, args.seed)


def measure_dawn(args, measured: dict, checks: dict) -> dict | None:
    """Add the DAWN clip streams to ``measured`` and their model checks to ``checks``; return quality vs safety."""
    data = dawn_clip_data(args.events)
    if data is None:
        print(f"[detector_noise] skip DAWN clips: no events pickle at {args.events} (evaluate_clips --split even "
              "--rates 10 --save-events --run clip_even_fast writes it)")
        return None
    ground_truth, streams, identity_counts = data
    print(f"[detector_noise] DAWN clip identities (boxes by how they got one): {identity_counts}")
    dawn = clip_statistics(data, str(args.events))
    measured.update({f"DAWN {stream}": statistics for stream, statistics in dawn.items()})
    for stream in ("safety", "quality detector"):
        frames = streams[stream].frames
        checks[f"DAWN {stream}: simulated"] = check_model(
            dawn[stream], {f: ground_truth[f] for f in frames}, frames, True, args.seed, 1280, 720)
    relative = {other: relative_statistics(dawn[other], dawn["safety"])
                for other in ("quality detector", "safety+candidates")}
    relative["quality detector"]["joint_misses_with_safety"] = joint_misses(
        ground_truth, streams["safety"].detections, streams["quality detector"].detections,
        streams["quality detector"].frames, class_aware=True)
    relative["quality detector"]["shared_error"] = shared_error_of(data, dawn)
    return relative


def shared_error_of(data: tuple, dawn: dict) -> dict:
    """Return the fitted share of box errors the two DAWN streams have in common (:func:`fit_shared_error`)."""
    ground_truth, streams, _ = data
    quality = streams["quality detector"]
    measured = error_correlation(ground_truth, streams["safety"].detections, quality.detections, quality.frames)
    return fit_shared_error(ground_truth, CalibratedStreamModel.from_statistics(dawn["safety"]),
                            CalibratedStreamModel.from_statistics(dawn["quality detector"]), measured, quality.frames)


def relative_lines(relative: dict) -> list[str]:
    """Return the table of the DAWN streams relative to the safety stream."""
    keys = ["miss_rate_ratio", "jitter_ratio"] + [f"jitter_ratio_{c}" for c in COMPONENTS] + ["false_positive_ratio"]
    lines = ["", "DAWN clips, relative to the safety stream (ratios; what a MOT17 quality stream borrows)",
             f"{'stream':<24}" + "".join(f"{k.replace('_ratio', '').replace('jitter_', 'jitter '):>15}"
                                         for k in keys)]
    lines += [f"{other:<24}" + "".join(f"{_format(values[k]):>15}" for k in keys) for other, values in relative.items()]
    joint = relative["quality detector"]["joint_misses_with_safety"]
    lines.append(f"the same GT boxes ({joint['boxes']}, frames the quality stream answered): P(quality misses | "
                 f"safety missed) {joint['p_second_miss_given_first_miss']:.3f}, P(quality misses | safety found it) "
                 f"{joint['p_second_miss_given_first_hit']:.3f} (equal for independent streams)")
    shared = relative["quality detector"].get("shared_error")
    if shared:
        lines.append("box errors of the same GT boxes, safety against the quality rows of the fused array: correlation "
                     + ", ".join(f"{c} {v:.3f}" for c, v in zip(COMPONENTS, shared["measured"]))
                     + f"; simulated streams err alike so when they share {shared['shared_error']:.2f} of their "
                     f"error innovations (fitted on {shared['frames']} frames)")
    return lines


def main(argv=None) -> int:
    from cadenet_evaluation.results import write_json_and_figure

    args = parse_args(argv)
    measured, checks = {}, {}
    measure_mot15(args, measured, checks)
    relative = measure_dawn(args, measured, checks)
    if not measured:
        print("[detector_noise] nothing to measure")
        return 1
    lines = statistics_tables(measured) + jitter_by_height_lines(measured)
    if relative is not None:
        lines += relative_lines(relative)
    if checks:
        paired = {}  # each measured stream, then what its model's simulation (or perturb) gives
        for label, statistics in checks.items():
            source = label.split(": ")[0]
            paired.setdefault(source, measured[source])
            paired[label] = statistics
        lines += ["", "model check: each model's stream simulated on the same ground truth and measured again; and "
                  "what benchmark_tracker's perturb(SAFETY_STREAM) gives on MOT15 TUD"] + statistics_tables(paired)
    print("\n".join(lines))
    report = {"sources": {label: statistics.to_dict() for label, statistics in measured.items()},
              "models": {label: CalibratedStreamModel.from_statistics(statistics).to_dict()
                         for label, statistics in measured.items()},
              "quality_vs_safety": relative,
              "checks": {label: statistics.to_dict() for label, statistics in checks.items()}}
    json_path, png_path = write_json_and_figure(args.output, "statistics", report, plot_statistics(measured))
    print(f"\nwrote {json_path} and {png_path}")
    return 0


def _perturb_check(ground_truth: dict, frames, seed: int) -> NoiseStatistics:
    """Measure benchmark_tracker's hand-set SAFETY_STREAM (perturb) on the same ground truth, for comparison."""
    from cadenet_evaluation.benchmark_tracker import perturb, SAFETY_STREAM, Sequence

    sequence = Sequence("pooled", 25.0, max(frames), 0, 0, ground_truth)
    stream = perturb(sequence, SAFETY_STREAM, np.random.default_rng(seed))
    return measure(ground_truth, stream, frames=frames, name="perturb(SAFETY_STREAM)")


if __name__ == "__main__":
    sys.exit(main())
