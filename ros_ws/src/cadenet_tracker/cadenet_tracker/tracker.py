"""
The Kalman temporal tracker (KTT, the paper's module 5), ROS-free, in time rather than frames.

The paper's KTT is SORT for two asynchronous streams. State ``x = [cx, cy, a, h, vcx, vcy, va]``:
box centre (px), ``a`` the aspect ratio width / height (the paper's ``a``; SORT used area ``s`` and
ratio ``r`` instead), height ``h`` (px), and the rates of ``cx, cy, a`` (px/s, 1/s); constant
velocity, ``h`` without a rate, as the paper's 7-vector has it. Hungarian assignment on
``1 - IoU`` with threshold 0.3, birth after 1 hit, death after 3 missed frames, confidence smoothed
as ``0.7 * new + 0.3 * old``; late quality detections "projected k Kalman steps forward, then
matched against the current tracks". ``PRESETS["paper"]`` is exactly that.

Beyond the paper (each a :class:`TrackerConfig` field, documented there; ``PRESETS``):

* **Time, not frames.** Prediction uses the stamps' ``dt`` (s); process noise variances grow as
  ``dt``, so dropped or irregular frames are longer predictions, not broken ones. ``max_age`` and
  ``report_max_coast`` stay in frames, as the paper counts, and become time through the nominal
  frame period (``frame_period``, or the median of the last 30 stamp differences when 0): a track
  dies once it has gone ``(max_age + 0.5) * period`` without a detection (the half period absorbs
  stamp jitter), so 3 missed frames survive and a 4th kills.
* **Late detections** (``late_fusion``): ``ignore``; ``projection`` (the paper: each late detection
  moved ``now - source stamp`` forward with the rates of each candidate track, matched against the
  tracks now and applied now); ``history`` (an out-of-sequence measurement update: ``history_duration``
  s of every track's posterior and of the measurements it absorbed are kept; the late detections are
  associated with the tracks *as they were at the source stamp*, the measurement is inserted there and
  the filter is re-run through every stored measurement to the present, which gives exactly the state
  on-time delivery would have given; tracks born after the source stamp cannot take it). Quality
  detections stamped with the current frame are on time: fused after the safety update in every mode
  but ``ignore``. ``late_grace``: while the quality stream is live a track may go its lag longer
  without a detection before it dies or stops being reported.
* **Reporting vs. birth** (SORT's confirmation): tracks are born from ``min_hits`` detections (scoring
  at least ``birth_min_score``) but reported only with ``report_min_hits`` hits, at most
  ``report_max_coast`` missed frames, and, while coasting, a predicted-centre std below
  ``report_max_uncertainty`` box heights.
* A second association stage on centre distance, OC-SORT's re-update after a gap
  (``reupdate_after_gap``), velocity damping while coasting, class-aware matching, per-stream noise.

Noise is scale-invariant (in box heights, as DeepSORT's): measurement std ``measurement_noise * h`` on
``cx, cy, h``; process noise variance ``(q * h)^2 * dt``. Everything runs on all tracks at once
(batched Kalman filter over (N, 7) / (N, 7, 7) arrays; the vectorised equations are tested against
filterpy's ``KalmanFilter``, whose per-object overhead would cost the 1,000 updates/s goal).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace
import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from cadenet_common.detections import Detections, iou_matrix
from cadenet_common.parameters import check_fields, parameter

STATE_SIZE = 7  # [cx, cy, a, h, vcx, vcy, va]
MEASUREMENT_SIZE = 4  # [cx, cy, a, h]
UPDATED_BY_SAFETY = 1  # bit masks, as in cadenet_msgs/Track.updated_by
UPDATED_BY_QUALITY = 2
LATE_FUSION_MODES = ("ignore", "projection", "history")
CLASS_POLICIES = ("majority", "last")
CONFIRMATIONS = ("total", "streak")
_STAMP_EPS = 1e-6  # s; two stamps closer than this are the same frame
_MIN_HEIGHT = 1.0  # px; a predicted box never shrinks below this
_MIN_ASPECT = 0.02
_MAX_PENDING = 64  # buffered late arrays; beyond this the oldest are dropped (a stalled safety stream)


def _field(default, doc, range=None, choices=None):  # noqa: A002
    # every tracker field may change on a running node: the tracker reads its config at each update
    return parameter(default, doc, range, choices, dynamic=True)


@dataclass(frozen=True)
class TrackerConfig:
    """Every tracker parameter; the defaults are the tuned ones (``PRESETS`` has the others)."""

    iou_threshold: float = _field(0.3, "minimum IoU of a track-detection match (paper: 0.3)", (0.0, 1.0))
    min_hits: int = _field(1, "detections a track needs to be born; tentative tracks die at their first "
                              "miss (paper: 1)", (1, 100))
    max_age: int = _field(9, "missed frames after which a track dies, turned into time with the frame "
                             "period (paper: 3)", (0, 1000))
    frame_period: float = _field(0.0, "nominal s between frames for max_age and report_max_coast; 0 = the "
                                      "median of the recent stamp differences", (0.0, 10.0))
    confidence_alpha: float = _field(0.7, "weight of the new score in the smoothed confidence (paper: 0.7)",
                                     (0.0, 1.0))
    late_fusion: str = _field("history", "late quality detections: ignore, projection (the paper's k-step "
                                         "forward projection) or history (out-of-sequence update at the source "
                                         "stamp)", choices=LATE_FUSION_MODES)
    late_births: bool = _field(False, "may an unmatched late quality detection start a track")
    history_duration: float = _field(1.0, "s of track history kept for late detections; older ones are "
                                          "dropped", (0.0, 60.0))
    late_grace: bool = _field(True, "while the quality stream is live, a track may go its quality lag longer "
                                    "without a detection before it dies or stops being reported (evidence "
                                    "for it may still be in flight)")
    quality_noise_scale: float = _field(1.0, "quality-stream measurement std as a multiple of the safety "
                                             "stream's", (0.01, 100.0))
    measurement_noise: float = _field(0.1, "measurement std of cx, cy and h, in box heights", (1e-4, 10.0))
    measurement_noise_aspect: float = _field(0.12, "measurement std of the aspect ratio", (1e-5, 10.0))
    process_noise_position: float = _field(0.1, "process noise of cx, cy, h, in box heights per sqrt(s)",
                                           (0.0, 100.0))
    process_noise_velocity: float = _field(0.2, "process noise of vcx, vcy, in box heights/s per sqrt(s)",
                                           (0.0, 100.0))
    process_noise_aspect: float = _field(0.2, "process noise of a (per sqrt(s)) and of va (per s^1.5)",
                                         (0.0, 100.0))
    initial_velocity_std: float = _field(1.5, "prior std of a new track's velocity, in box heights/s",
                                         (0.0, 1000.0))
    velocity_damping: float = _field(0.0, "1/s; a coasting track's velocity decays as exp(-damping * dt)",
                                     (0.0, 100.0))
    min_score: float = _field(0.0, "detections scoring below this are ignored", (0.0, 1.0))
    birth_min_score: float = _field(0.5, "an unmatched detection starts a track only from this score",
                                    (0.0, 1.0))
    second_stage_distance: float = _field(0.5, "second association stage on the leftovers: centre distance "
                                               "in track heights below which a pair matches; 0 = off",
                                          (0.0, 10.0))
    reupdate_after_gap: bool = _field(True, "on re-finding a track after missed frames, re-filter it along "
                                      "a straight virtual path from its last observation (OC-SORT)")
    class_aware: bool = _field(False, "match only detections of the track's class")
    class_policy: str = _field("majority", "track class: majority of the matched detections, or the last",
                               choices=CLASS_POLICIES)
    report_min_hits: int = _field(3, "hits before a track is reported (SORT's min_hits)", (1, 100))
    confirmation: str = _field("total", "report_min_hits counts all hits (total) or, as SORT, the current "
                                        "run of consecutive frames (streak, with SORT's first-frames "
                                        "exception)", choices=CONFIRMATIONS)
    report_max_uncertainty: float = _field(0.1, "a coasting track is reported only while the std of its "
                                                "predicted centre is below this many box heights; 0 = off",
                                           (0.0, 10.0))
    report_max_coast: int = _field(3, "missed frames after which a live track is no longer reported "
                                      "(0 = only tracks updated at this stamp, as SORT)", (0, 1000))

    def __post_init__(self):
        check_fields(self)


PRESETS = {
    # Tuned on MOT15 TUD-Campus + TUD-Stadtmitte (see benchmark_tracker); the node's defaults.
    "tuned": TrackerConfig(),
    # The tuned tracker with births gated by score instead of a confirmation delay: for a detector
    # whose scores separate true from false boxes as sharply as SORT's Faster R-CNN detections of
    # MOT15 (which all score >= 0.5, most true ones >= 0.97). Score thresholds are detector calibration.
    "mot15": TrackerConfig(birth_min_score=0.97, report_min_hits=1),
    # Exactly the paper's KTT: SORT's rules with the paper's constants (IoU 0.3, born after 1 hit,
    # dead after 3 missed frames, alpha 0.7, k-step projection), every live track reported, every
    # extra off. The paper gives no noise values; those are the tuned ones.
    "paper": TrackerConfig(max_age=3, late_fusion="projection", late_grace=False, report_min_hits=1,
                           confirmation="total", report_max_coast=3, report_max_uncertainty=0.0,
                           second_stage_distance=0.0,
                           velocity_damping=0.0, birth_min_score=0.0, min_score=0.0, class_aware=False,
                           reupdate_after_gap=False),
    # SORT's own lifecycle (max_age 1, min_hits 3 as a hit streak, only tracks updated this frame
    # reported, IoU 0.3), for comparison with SORT's published numbers.
    "sort": TrackerConfig(max_age=1, report_min_hits=3, confirmation="streak", report_max_coast=0,
                          report_max_uncertainty=0.0,
                          late_fusion="projection", late_grace=False, second_stage_distance=0.0,
                          velocity_damping=0.0, birth_min_score=0.0, min_score=0.0, reupdate_after_gap=False),
}


def make_config(preset: str = "tuned", **overrides) -> TrackerConfig:
    if preset not in PRESETS:
        raise ValueError(f"unknown tracker preset {preset!r}; one of {sorted(PRESETS)}")
    return replace(PRESETS[preset], **overrides)


# --------------------------------------------------------------------------- box <-> state

def boxes_to_measurements(boxes: np.ndarray) -> np.ndarray:
    """Convert xyxy (N, 4) to [cx, cy, a = w / h, h] (N, 4)."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    return np.stack([(boxes[:, 0] + boxes[:, 2]) * 0.5, (boxes[:, 1] + boxes[:, 3]) * 0.5, w / h, h], axis=1)


def states_to_boxes(x: np.ndarray) -> np.ndarray:
    """[cx, cy, a, h, ...] (N, >=4) -> xyxy (N, 4)."""
    x = np.asarray(x, np.float64).reshape(-1, x.shape[-1])
    h = np.maximum(x[:, 3], _MIN_HEIGHT)
    w = np.maximum(x[:, 2], _MIN_ASPECT) * h
    return np.stack([x[:, 0] - w * 0.5, x[:, 1] - h * 0.5, x[:, 0] + w * 0.5, x[:, 1] + h * 0.5], axis=1)


def paired_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the IoU of boxes paired by broadcasting (..., 4) against (..., 4)."""
    ix = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    iy = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    inter = ix * iy
    union = ((a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
             + (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1]) - inter)
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


# --------------------------------------------------------------------------- batched Kalman filter

def transition_matrix(dt: float) -> np.ndarray:
    """Constant velocity: cx, cy and a move with their rates; h has none (the paper's 7-state)."""
    F = np.eye(STATE_SIZE)
    F[0, 4] = F[1, 5] = F[2, 6] = dt
    return F


def process_noise(config: TrackerConfig, heights: np.ndarray, dt: float) -> np.ndarray:
    """Diagonal Q (N, 7) for a step of ``dt`` s: variances grow linearly with dt."""
    h = np.maximum(np.asarray(heights, np.float64), _MIN_HEIGHT)
    qp = (config.process_noise_position * h) ** 2
    qv = (config.process_noise_velocity * h) ** 2
    qa = np.full_like(h, config.process_noise_aspect ** 2)
    return np.stack([qp, qp, qa, qp, qv, qv, qa], axis=1) * abs(dt)


def measurement_noise(config: TrackerConfig, heights: np.ndarray, scale) -> np.ndarray:
    """Diagonal R (N, 4); ``scale`` multiplies the stds (per-stream trust)."""
    h = np.maximum(np.asarray(heights, np.float64), _MIN_HEIGHT)
    scale = np.broadcast_to(np.asarray(scale, np.float64), h.shape)
    r = (config.measurement_noise * h * scale) ** 2
    ra = (config.measurement_noise_aspect * scale) ** 2
    return np.stack([r, r, ra, r], axis=1)


def initial_state(config: TrackerConfig, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """State and covariance of tracks started from measurements z (N, 4): zero velocity, wide prior."""
    n = len(z)
    x = np.zeros((n, STATE_SIZE))
    x[:, :4] = z
    h = np.maximum(z[:, 3], _MIN_HEIGHT)
    sp = (2.0 * config.measurement_noise * h) ** 2
    sv = (config.initial_velocity_std * h) ** 2
    sa = (2.0 * config.measurement_noise_aspect) ** 2
    diag = np.stack([sp, sp, np.full(n, sa), sp, sv, sv, np.full(n, sa)], axis=1)
    P = np.zeros((n, STATE_SIZE, STATE_SIZE))
    P[:, np.arange(STATE_SIZE), np.arange(STATE_SIZE)] = diag
    return x, P


def kalman_predict(x: np.ndarray, P: np.ndarray, dt: float, config: TrackerConfig,
                   damping: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Predict x (N, 7), P (N, 7, 7) ``dt`` s forward: x' = F x, P' = F P F^T + Q(dt)."""
    if len(x) == 0:
        return x.copy(), P.copy()
    F = transition_matrix(dt)
    x_new = x @ F.T
    P_new = F @ P @ F.T
    P_new[:, np.arange(STATE_SIZE), np.arange(STATE_SIZE)] += process_noise(config, x[:, 3], dt)
    if damping is not None:
        # Velocity decay as an extra linear map on the rates, applied to mean and covariance alike.
        d = np.ones((len(x), STATE_SIZE))
        d[:, 4:] = damping[:, None]
        x_new *= d
        P_new *= d[:, :, None] * d[:, None, :]
    # Keep the box physical: a shrinking height or aspect stops at a floor (SORT zeroes ds likewise).
    x_new[:, 3] = np.maximum(x_new[:, 3], _MIN_HEIGHT)
    x_new[:, 2] = np.maximum(x_new[:, 2], _MIN_ASPECT)
    return x_new, P_new


def kalman_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R_diag: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Apply the standard update with H = [I4 0]: K = P H^T S^-1, x += K (z - Hx), P = (I - K H) P (symmetrised)."""
    if len(x) == 0:
        return x.copy(), P.copy()
    S = P[:, :4, :4].copy()
    S[:, np.arange(4), np.arange(4)] += R_diag
    PHt = P[:, :, :4]
    # K^T = S^-1 (P H^T)^T, S symmetric positive definite.
    K = np.linalg.solve(S, np.transpose(PHt, (0, 2, 1))).transpose(0, 2, 1)
    innovation = z - x[:, :4]
    x_new = x + np.einsum("nij,nj->ni", K, innovation)
    P_new = P - K @ P[:, :4, :]
    P_new = 0.5 * (P_new + np.transpose(P_new, (0, 2, 1)))
    return x_new, P_new


# --------------------------------------------------------------------------- association

def assign(cost: np.ndarray, feasible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian assignment on ``cost`` restricted to ``feasible`` pairs; returns (rows, cols)."""
    if cost.size == 0 or not feasible.any():
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    # Shortcut as SORT: when every row and column has at most one feasible pair, that is the answer.
    if feasible.sum(axis=0).max() <= 1 and feasible.sum(axis=1).max() <= 1:
        rows, cols = np.nonzero(feasible)
        return rows, cols
    big = cost[feasible].max() + 1e3
    rows, cols = linear_sum_assignment(np.where(feasible, cost, big))
    keep = feasible[rows, cols]
    return rows[keep], cols[keep]


def associate(track_boxes: np.ndarray, det_boxes: np.ndarray, config: TrackerConfig,
              track_classes: np.ndarray | None = None, det_classes: np.ndarray | None = None,
              iou: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Match tracks and detections; return the matched (track rows, detection rows).

    Hungarian on 1 - IoU gated at ``iou_threshold``, then (if ``second_stage_distance``) Hungarian on
    centre distance among the leftovers.

    ``iou`` may be given precomputed (track x detection) when the detections differ per track
    (the projection mode).
    """
    n_t, n_d = len(track_boxes), det_boxes.shape[-2]
    if n_t == 0 or n_d == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    pairs = det_boxes if det_boxes.ndim == 3 else np.broadcast_to(det_boxes[None], (n_t, n_d, 4))
    if iou is None:
        iou = iou_matrix(track_boxes, det_boxes) if det_boxes.ndim == 2 else paired_iou(track_boxes[:, None], pairs)
    allowed = np.ones((n_t, n_d), bool)
    if config.class_aware and track_classes is not None and det_classes is not None:
        allowed = track_classes[:, None] == det_classes[None, :]
    rows, cols = assign(1.0 - iou, (iou >= config.iou_threshold) & allowed & (iou > 0))
    if config.second_stage_distance > 0 and len(rows) < min(n_t, n_d):
        free_t = np.setdiff1d(np.arange(n_t), rows)
        free_d = np.setdiff1d(np.arange(n_d), cols)
        tz = boxes_to_measurements(track_boxes[free_t])
        dz = boxes_to_measurements(pairs[np.ix_(free_t, free_d)].reshape(-1, 4)).reshape(len(free_t), len(free_d), 4)
        distance = np.hypot(tz[:, None, 0] - dz[..., 0], tz[:, None, 1] - dz[..., 1]) / tz[:, None, 3]
        height_ratio = dz[..., 3] / tz[:, None, 3]
        # Leftovers close in centre and similar in height: a fast or jittery box whose IoU fell short.
        feasible = ((distance < config.second_stage_distance) & (height_ratio > 0.67) & (height_ratio < 1.5)
                    & allowed[np.ix_(free_t, free_d)])
        r2, c2 = assign(distance, feasible)
        rows = np.concatenate([rows, free_t[r2]])
        cols = np.concatenate([cols, free_d[c2]])
    return rows, cols


def _positions(haystack: np.ndarray, needles: np.ndarray) -> np.ndarray:
    """Index in ``haystack`` (unique values, any order) of each of ``needles`` (all present)."""
    order = np.argsort(haystack, kind="stable")
    return order[np.searchsorted(haystack, needles, sorter=order)]


# --------------------------------------------------------------------------- output types

@dataclass
class TrackSet:
    """Reported tracks of one update, as parallel arrays (boxes xyxy px, velocities px/s of the centre)."""

    ids: np.ndarray
    boxes: np.ndarray
    velocities: np.ndarray
    confidences: np.ndarray
    class_ids: np.ndarray
    ages: np.ndarray  # s since birth
    hits: np.ndarray
    time_since_update: np.ndarray  # s since the newest associated detection's stamp
    updated_by: np.ndarray  # bit mask of the streams fused into it in its last update
    stamp: float = 0.0
    late_fused: int = 0  # late detections absorbed in this update
    mean_late_lag: float = 0.0  # s, mean (now - source stamp) of those
    late_dropped: int = 0  # late detections too old for the history, or ignored
    invalid_detections: int = 0  # non-finite or empty boxes, negative class ids (either stream), ignored
    reset: bool = False  # the stamps went backwards and the tracker was reset

    def __len__(self) -> int:
        return len(self.ids)


@dataclass
class _Record:
    """Posterior of every live track at one stamp, and the measurements absorbed there, in order."""

    stamp: float
    ids: np.ndarray
    x: np.ndarray
    P: np.ndarray
    measurements: list = field(default_factory=list)  # (ids, z (M, 4), noise scale (M,))


# Per-track arrays of the tracker, one row per live track, rows in ascending id order.
_PER_TRACK = ("ids", "x", "P", "born", "last_measurement", "last_frame_hit", "hits", "streak", "confidence",
              "last_class", "votes", "updated_by", "cycle_bits", "obs_x", "obs_P", "obs_z")


class TemporalTracker:
    """
    Time-based SORT with late-detection fusion.

    ROS-free; feed it with :meth:`update` per safety frame (stamps in s) and :meth:`add_late` whenever quality
    detections arrive.

    Per-track arrays (row i = track ``ids[i]``): ``x``/``P`` the Kalman state at ``stamp``; ``obs_x``/
    ``obs_P``/``obs_z`` the posterior and measurement at the last observation (for the re-update
    after a gap); ``last_measurement`` the newest stamp of any
    associated detection; ``cycle_bits`` the streams fused in the running update.
    """

    def __init__(self, config: TrackerConfig | None = None, **overrides):
        self.config = replace(config or PRESETS["tuned"], **overrides)
        self._next_id = 1
        self.resets = 0
        self.late_dropped_total = 0
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget every track and all history; ids keep counting (never reused within a run)."""
        shapes = {"x": (STATE_SIZE,), "P": (STATE_SIZE, STATE_SIZE), "votes": (1,), "obs_x": (STATE_SIZE,),
                  "obs_P": (STATE_SIZE, STATE_SIZE), "obs_z": (MEASUREMENT_SIZE,)}
        types = {"ids": np.int64, "hits": np.int64, "streak": np.int64, "last_class": np.int64,
                 "votes": np.int64, "updated_by": np.uint8, "cycle_bits": np.uint8}
        for name in _PER_TRACK:
            setattr(self, name, np.zeros((0,) + shapes.get(name, ()), types.get(name, np.float64)))
        self.stamp: float | None = None  # the stamp of the state arrays
        self.frame_count = 0
        self._dts: deque = deque(maxlen=30)
        self._median_period = 1.0 / 30.0  # until stamps have been seen
        self._history: list[_Record] = []
        self._pending: list[tuple[float, Detections]] = []
        self._frame_measurements: list = []
        self._late_lags: list[float] = []
        self._late_dropped = 0
        self._invalid = 0
        self._quality_lag = 0.0
        self._quality_seen: float | None = None

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def period(self) -> float:
        """Nominal frame period in s: configured, or the median recent stamp difference."""
        if self.config.frame_period > 0:
            return self.config.frame_period
        return self._median_period

    def _keep(self, mask: np.ndarray) -> None:
        for name in _PER_TRACK:
            setattr(self, name, getattr(self, name)[mask])

    def _append(self, **rows) -> None:
        for name in _PER_TRACK:
            setattr(self, name, np.concatenate([getattr(self, name), rows[name].astype(getattr(self, name).dtype)]))

    def _ensure_class_columns(self, classes: np.ndarray) -> None:
        if classes.size and classes.max() >= self.votes.shape[1]:
            grown = np.zeros((len(self.ids), int(classes.max()) + 1), np.int64)
            grown[:, :self.votes.shape[1]] = self.votes
            self.votes = grown

    def _rows_of(self, ids: np.ndarray) -> np.ndarray:
        """Row of each id in the live arrays (ids ascending: births append increasing ids)."""
        return np.searchsorted(self.ids, ids)

    def _classes(self) -> np.ndarray:
        if self.config.class_policy == "last" or len(self.ids) == 0:
            return self.last_class
        return np.argmax(self.votes, axis=1)

    # ------------------------------------------------------------------ public API
    def add_late(self, stamp: float, detections: Detections) -> None:
        """
        Buffer quality detections of the frame stamped ``stamp``.

        Fused at the next :meth:`update` whose stamp is not older.
        """
        self._pending.append((float(stamp), detections))
        if len(self._pending) > _MAX_PENDING:
            self._late_dropped += len(self._pending.pop(0)[1])

    def predict_boxes(self, stamp: float) -> tuple[np.ndarray, np.ndarray]:
        """(ids, xyxy boxes) of every live track predicted to ``stamp``, without changing state."""
        if self.stamp is None or len(self.ids) == 0:
            return self.ids.copy(), np.zeros((0, 4))
        x, _ = kalman_predict(self.x, self.P, stamp - self.stamp, self.config)
        return self.ids.copy(), states_to_boxes(x)

    def update(self, stamp: float, detections: Detections | None = None) -> TrackSet:
        """
        One safety frame.

        Fuse pending late detections, predict to ``stamp``, associate, update, birth, death; returns the reported tracks
        at ``stamp``.
        """
        now = float(stamp)
        was_reset = False
        if self.stamp is not None and now < self.stamp - _STAMP_EPS:
            self._reset_keeping_pending(now)
            self.resets += 1
            was_reset = True
        self._invalid = 0
        detections = self._usable(detections)
        self.cycle_bits[:] = 0
        self._late_lags = []

        older, on_time = self._take_pending(now)
        if self.config.late_fusion == "history":
            for late_stamp, late in older:
                if self.stamp is None or late_stamp > self.stamp + _STAMP_EPS:
                    # Newer than the state (a frame the safety stream skipped): advance the state to the
                    # source stamp and fuse there as on time, so the history gets a record of it.
                    self._predict_to(late_stamp, measure_period=False)
                    self._frame_measurements = []
                    self._fuse_projected(late_stamp, late, now)
                    self._record(late_stamp)
                else:
                    self._fuse_at_history(late_stamp, late, now)
            older = []

        self._frame_measurements = []
        self._predict_to(now)
        self.frame_count += 1
        self._fuse_safety(detections, now)
        if self.config.late_fusion != "ignore":
            # The paper's k-step projection; on-time detections are its k = 0 case in every mode.
            for late_stamp, late in older + on_time:
                self._fuse_projected(late_stamp, late, now)
        else:
            self._late_dropped += sum(len(d) for _, d in older + on_time)
        self._deaths(now)
        self._record(now)
        return self._report(now, was_reset)

    # ------------------------------------------------------------------ steps
    def _reset_keeping_pending(self, now: float) -> None:
        # Late arrays stamped after the new time belong to the previous loop: drop them.
        pending = [(s, d) for s, d in self._pending if s <= now + _STAMP_EPS]
        dropped = self._late_dropped + sum(len(d) for s, d in self._pending if s > now + _STAMP_EPS)
        next_id, resets, dropped_total = self._next_id, self.resets, self.late_dropped_total
        self.reset()
        self._next_id, self.resets, self.late_dropped_total = next_id, resets, dropped_total
        self._pending, self._late_dropped = pending, dropped

    def _usable(self, detections: Detections | None) -> Detections:
        if detections is None or len(detections) == 0:
            return Detections.empty()
        b = detections.boxes
        valid = (np.isfinite(b).all(axis=1) & (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])
                 & np.isfinite(detections.scores) & (detections.class_ids >= 0))
        self._invalid += int(np.count_nonzero(~valid))
        ok = valid & (detections.scores >= self.config.min_score)
        return detections if ok.all() else detections.select(ok)

    def _take_pending(self, now: float):
        older, on_time, future = [], [], []
        for late_stamp, late in sorted(self._pending, key=lambda item: item[0]):
            if late_stamp > now + _STAMP_EPS:
                future.append((late_stamp, late))
            elif now - late_stamp > self.config.history_duration + _STAMP_EPS:
                self._late_dropped += len(late)  # too old to be worth fusing, in any mode
            elif late_stamp >= now - _STAMP_EPS:
                on_time.append((now, self._usable(late)))
            else:
                older.append((late_stamp, self._usable(late)))
        self._pending = future
        for late_stamp, _ in older + on_time:
            # The quality stream's lag, for the death grace: a running mean of the newest lags.
            lag = now - late_stamp
            self._quality_lag = lag if self._quality_seen is None else 0.8 * self._quality_lag + 0.2 * lag
            self._quality_seen = now
        return older, on_time

    def _predict_to(self, now: float, measure_period: bool = True) -> None:
        if self.stamp is not None:
            dt = now - self.stamp
            if dt > _STAMP_EPS and measure_period:
                self._dts.append(dt)
                self._median_period = float(np.median(self._dts))
            damping = None
            if self.config.velocity_damping > 0 and len(self.ids):
                # Damp only tracks already coasting (missed the previous frame): their velocity is stale.
                coasting = (self.stamp - self.last_measurement) > 0.5 * self.period
                damping = np.where(coasting, math.exp(-self.config.velocity_damping * dt), 1.0)
            self.x, self.P = kalman_predict(self.x, self.P, dt, self.config, damping)
        self.stamp = now

    def _apply(self, rows: np.ndarray, z: np.ndarray, scores: np.ndarray, classes: np.ndarray,
               noise_scale: float, bits: int, now: float) -> None:
        """Kalman update of the live rows with measurements z at the state stamp, and bookkeeping."""
        R = measurement_noise(self.config, self.x[rows, 3], noise_scale)
        self.x[rows], self.P[rows] = kalman_update(self.x[rows], self.P[rows], z, R)
        self._frame_measurements.append((self.ids[rows].copy(), np.array(z, np.float64),
                                         np.full(len(rows), float(noise_scale))))
        self.obs_x[rows], self.obs_P[rows], self.obs_z[rows] = self.x[rows], self.P[rows], z
        self._bookkeep(rows, scores, classes, bits, self.stamp, now)

    def _bookkeep(self, rows, scores, classes, bits, measurement_stamp, now) -> None:
        alpha = self.config.confidence_alpha
        self.confidence[rows] = alpha * scores + (1.0 - alpha) * self.confidence[rows]
        self.hits[rows] += 1
        if bits == UPDATED_BY_SAFETY:
            # SORT's hit streak: consecutive frames with a detection; a missed frame restarts it.
            fresh = (now - self.last_frame_hit[rows]) > 1.5 * self.period
            self.streak[rows] = np.where(fresh, 1, self.streak[rows] + 1)
            self.last_frame_hit[rows] = now
        self.last_measurement[rows] = np.maximum(self.last_measurement[rows], measurement_stamp)
        self.last_class[rows] = classes
        self._ensure_class_columns(classes)
        np.add.at(self.votes, (rows, classes), 1)
        self.cycle_bits[rows] |= np.uint8(bits)

    def _match(self, detections: Detections, det_boxes: np.ndarray | None = None,
               iou: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Associate detections with the live tracks at the state stamp (see :func:`associate`)."""
        if len(self.ids) == 0 or len(detections) == 0:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        det_boxes = detections.boxes.astype(np.float64) if det_boxes is None else det_boxes
        return associate(states_to_boxes(self.x), det_boxes, self.config, self._classes(), detections.class_ids, iou)

    def _reupdate_after_gap(self, rows: np.ndarray, z: np.ndarray) -> None:
        """
        OC-SORT's observation-centric re-update.

        A track found again after missed frames is re-filtered from its last observation along a straight virtual path
        to the new one (one virtual observation per missed frame), so its velocity is the one the observations imply,
        not what coasting left. Batched over the tracks with the same number of missed frames.
        """
        gap = self.stamp - self.last_measurement[rows]
        steps = np.rint(gap / self.period).astype(int)
        # In history mode the last quality-lag of a gap is not one yet: those frames' quality detections
        # are still in flight, and the out-of-sequence update will bring them (and replace this path).
        in_flight = self._lag_allowance(self.stamp) if self.config.late_fusion == "history" else 0.0
        steps[np.rint((gap - in_flight) / self.period) < 2] = 0
        for count in np.unique(steps[steps >= 2]):
            sel = np.nonzero(steps == count)[0]
            r = rows[sel]
            x, P = self.obs_x[r], self.obs_P[r]
            start, end = self.obs_z[r], z[sel]
            dt = float(np.mean(gap[sel])) / count
            for step in range(1, count):
                x, P = kalman_predict(x, P, dt, self.config)
                virtual = start + (end - start) * (step / count)
                x, P = kalman_update(x, P, virtual, measurement_noise(self.config, x[:, 3], 1.0))
            self.x[r], self.P[r] = kalman_predict(x, P, dt, self.config)

    def _fuse_safety(self, detections: Detections, now: float) -> None:
        """Associate this frame's safety detections, update the matched tracks, birth the rest."""
        z = boxes_to_measurements(detections.boxes)
        rows, cols = self._match(detections)
        if len(rows):
            if self.config.reupdate_after_gap:
                self._reupdate_after_gap(rows, z[cols])
            self._apply(rows, z[cols], detections.scores[cols], detections.class_ids[cols].astype(np.int64),
                        1.0, UPDATED_BY_SAFETY, now)
        self._birth_unmatched(detections, z, cols, UPDATED_BY_SAFETY, now, now)

    def _birth_unmatched(self, detections, z, matched_cols, bits, born, now) -> None:
        unmatched = np.setdiff1d(np.arange(len(detections)), matched_cols)
        unmatched = unmatched[detections.scores[unmatched] >= self.config.birth_min_score]
        n = len(unmatched)
        if n == 0:
            return
        z, scores = z[unmatched], detections.scores[unmatched].astype(np.float64)
        classes = detections.class_ids[unmatched].astype(np.int64)
        x, P = initial_state(self.config, z)
        if born < self.stamp - _STAMP_EPS:
            x, P = kalman_predict(x, P, self.stamp - born, self.config)
        self._ensure_class_columns(classes)
        votes = np.zeros((n, self.votes.shape[1]), np.int64)
        votes[np.arange(n), classes] = 1
        safety = bits == UPDATED_BY_SAFETY
        self._append(ids=np.arange(self._next_id, self._next_id + n), x=x, P=P, born=np.full(n, born),
                     last_measurement=np.full(n, born), last_frame_hit=np.full(n, now if safety else -np.inf),
                     hits=np.ones(n), streak=np.full(n, 1 if safety else 0), confidence=scores,
                     last_class=classes, votes=votes, updated_by=np.zeros(n), cycle_bits=np.full(n, bits),
                     obs_x=x, obs_P=P, obs_z=z)
        self._next_id += n

    def _note_late(self, late_stamp: float, count: int, now: float) -> None:
        self._late_lags.extend([now - late_stamp] * count)

    def _fuse_projected(self, late_stamp: float, late: Detections, now: float) -> None:
        """
        Apply the paper's injection.

        Each late detection moved ``stamp - late_stamp`` forward with each candidate track's rates, matched against the
        tracks at the state stamp, and used as a measurement there (``now`` is only for the lag statistics).
        """
        if len(late) == 0:
            return
        dt = self.stamp - late_stamp
        z = boxes_to_measurements(late.boxes)
        cols = np.zeros(0, np.intp)
        if len(self.ids):
            # Projected measurement of detection j under track i's rates: (N_tracks, N_dets, 4).
            projected = np.broadcast_to(z[None, :, :], (len(self.ids), len(z), 4)).copy()
            if dt > _STAMP_EPS:
                projected[:, :, :3] += self.x[:, None, 4:7] * dt
                projected[:, :, 2] = np.maximum(projected[:, :, 2], _MIN_ASPECT)
            projected_boxes = states_to_boxes(projected.reshape(-1, 4)).reshape(len(self.ids), len(z), 4)
            iou = paired_iou(states_to_boxes(self.x)[:, None, :], projected_boxes)
            rows, cols = self._match(late, projected_boxes, iou)
            if len(rows):
                self._apply(rows, projected[rows, cols], late.scores[cols], late.class_ids[cols].astype(np.int64),
                            self.config.quality_noise_scale, UPDATED_BY_QUALITY, now)
                self._note_late(late_stamp, len(rows), now)
        if self.config.late_births:
            self._birth_unmatched(late, z, cols, UPDATED_BY_QUALITY, self.stamp, now)

    def _fuse_at_history(self, late_stamp: float, late: Detections, now: float) -> None:
        """
        Out-of-sequence update.

        Associate with the tracks as they were at ``late_stamp``, update there, and re-run the filter forward through
        every stored measurement to the state stamp.
        """
        if len(late) == 0:
            return
        index = self._history_index(late_stamp)
        if index is None:
            self._late_dropped += len(late)
            return
        record = self._history[index]
        record_rows = np.nonzero(np.isin(record.ids, self.ids))[0]  # tracks that died since cannot take it
        z = boxes_to_measurements(late.boxes)
        track_boxes = states_to_boxes(record.x[record_rows]) if len(record_rows) else np.zeros((0, 4))
        live_rows = self._rows_of(record.ids[record_rows])
        rows, cols = associate(track_boxes, late.boxes.astype(np.float64), self.config,
                               self._classes()[live_rows], late.class_ids)
        if len(rows):
            ids = record.ids[record_rows[rows]]
            self._refilter(index, ids, z[cols], np.full(len(rows), self.config.quality_noise_scale))
            self._bookkeep(self._rows_of(ids), late.scores[cols], late.class_ids[cols].astype(np.int64),
                           UPDATED_BY_QUALITY, late_stamp, now)
            self._note_late(late_stamp, len(rows), now)
        if self.config.late_births:
            self._birth_unmatched(late, z, cols, UPDATED_BY_QUALITY, late_stamp, now)

    def _history_index(self, late_stamp: float) -> int | None:
        """
        Index of the record at ``late_stamp``.

        inserting one (predicted from the record before) when the source frame was not a safety frame; None when it is
        older than the history.
        """
        stamps = [r.stamp for r in self._history]
        if not stamps or late_stamp < stamps[0] - _STAMP_EPS:
            return None
        i = int(np.searchsorted(stamps, late_stamp - _STAMP_EPS))
        if i < len(stamps) and abs(stamps[i] - late_stamp) <= _STAMP_EPS:
            return i
        before = self._history[i - 1]
        x, P = kalman_predict(before.x, before.P, late_stamp - before.stamp, self.config)
        self._history.insert(i, _Record(late_stamp, before.ids.copy(), x, P))
        return i

    def _refilter(self, index: int, ids: np.ndarray, z: np.ndarray, scale: np.ndarray) -> None:
        """
        Insert measurements (ids, z) into record ``index`` and re-run those tracks' filter to now.

        The filter runs forward through every later record's stored measurements, then to the state stamp.
        """
        record = self._history[index]
        rows = np.searchsorted(record.ids, ids)
        x, P = record.x[rows], record.P[rows]
        x, P = kalman_update(x, P, z, measurement_noise(self.config, x[:, 3], scale))
        record.x[rows], record.P[rows] = x, P
        record.measurements.append((ids.copy(), z.copy(), scale.copy()))
        live = self._rows_of(ids)
        newer = self.last_measurement[live] < record.stamp - _STAMP_EPS
        # The late detection is the newest observation of these tracks: it anchors the re-update after a gap.
        self.obs_x[live[newer]], self.obs_P[live[newer]], self.obs_z[live[newer]] = x[newer], P[newer], z[newer]
        stamp = record.stamp
        for later in self._history[index + 1:]:
            x, P = kalman_predict(x, P, later.stamp - stamp, self.config)
            stamp = later.stamp
            for m_ids, m_z, m_scale in later.measurements:
                sel = np.nonzero(np.isin(ids, m_ids))[0]
                if len(sel) == 0:
                    continue
                src = _positions(m_ids, ids[sel])
                R = measurement_noise(self.config, x[sel, 3], m_scale[src])
                x[sel], P[sel] = kalman_update(x[sel], P[sel], m_z[src], R)
            later_rows = np.searchsorted(later.ids, ids)
            later.x[later_rows], later.P[later_rows] = x, P
        if self.stamp is not None and stamp < self.stamp - _STAMP_EPS:
            x, P = kalman_predict(x, P, self.stamp - stamp, self.config)
        self.x[live], self.P[live] = x, P

    def _lag_allowance(self, now: float) -> float:
        """Extra time without detections a track is granted while the quality stream is live: its lag."""
        live = (self._quality_seen is not None
                and now - self._quality_seen <= max(self.config.history_duration, 2 * self.period))
        if self.config.late_grace and self.config.late_fusion != "ignore" and live:
            return self._quality_lag
        return 0.0

    def _deaths(self, now: float) -> None:
        if len(self.ids) == 0:
            return
        limit = (self.config.max_age + 0.5) * self.period + self._lag_allowance(now)
        tentative_missed = (self.hits < self.config.min_hits) & (self.cycle_bits == 0)
        alive = ((now - self.last_measurement) <= limit) & ~tentative_missed
        self.updated_by = np.where(self.cycle_bits != 0, self.cycle_bits, self.updated_by)
        if not alive.all():
            self._keep(alive)

    def _record(self, now: float) -> None:
        if self.config.late_fusion != "history":
            return
        # This frame's measurements, for re-filtering: one entry per stream in the order applied.
        self._history.append(_Record(now, self.ids.copy(), self.x.copy(), self.P.copy(),
                                     self._frame_measurements))
        cutoff = now - self.config.history_duration
        while self._history and self._history[0].stamp < cutoff - _STAMP_EPS:
            self._history.pop(0)

    def _report(self, now: float, was_reset: bool) -> TrackSet:
        config = self.config
        if config.confirmation == "streak":
            confirmed = (self.streak >= config.report_min_hits) | (self.frame_count <= config.report_min_hits)
        else:
            confirmed = self.hits >= config.report_min_hits
        since = now - self.last_measurement
        coast = (config.report_max_coast + 0.5) * self.period + self._lag_allowance(now)
        show = confirmed & (self.hits >= config.min_hits) & (since <= coast)
        if config.report_max_uncertainty > 0:
            # A coasting prediction is worth reporting only while it is likely to still overlap the object.
            spread = np.sqrt(self.P[:, 0, 0] + self.P[:, 1, 1]) / np.maximum(self.x[:, 3], _MIN_HEIGHT)
            show &= (since <= 0.5 * self.period) | (spread <= config.report_max_uncertainty)
        rows = np.nonzero(show)[0]
        lags, dropped = self._late_lags, self._late_dropped
        self.late_dropped_total += dropped
        self._late_dropped = 0  # counted from one report to the next (add_late may drop in between)
        return TrackSet(
            ids=self.ids[rows].copy(), boxes=states_to_boxes(self.x[rows]) if len(rows) else np.zeros((0, 4)),
            velocities=self.x[rows, 4:6].copy(), confidences=np.clip(self.confidence[rows], 0.0, 1.0),
            class_ids=self._classes()[rows].copy(), ages=now - self.born[rows], hits=self.hits[rows].copy(),
            time_since_update=since[rows], updated_by=self.updated_by[rows].copy(), stamp=now,
            late_fused=len(lags), mean_late_lag=float(np.mean(lags)) if lags else 0.0,
            late_dropped=dropped, invalid_detections=self._invalid, reset=was_reset)
