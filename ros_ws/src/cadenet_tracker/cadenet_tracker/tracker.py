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
* **Camera motion** (``camera_motion_compensation``, BoT-SORT's CMC): :meth:`TemporalTracker.update` takes the
  2x3 affine that maps the previous frame's pixels to this frame's (``cadenet_common.camera_motion`` estimates
  it); every track's state and covariance are moved by it after the prediction and before association
  (centre by the affine, rates by its linear part; the height by its scale only with ``camera_motion_scale``:
  under forward motion the background's expansion says nothing about the size of a car driving ahead), the
  history keeps it per frame so late corrections are brought forward through it, and the paper's projection
  moves late boxes by it.
* **Scene changes** (``new_scene``): no track is carried over and no older late array is fused; in a scene's
  first frame detections from ``scene_start_min_score`` are born and reported at once (DAWN: unrelated stills).
* **Late detections** (``late_fusion``): ``ignore``; ``projection`` (the paper: each late detection moved
  ``now - source stamp`` forward with the camera's motion and the rates of each candidate track, matched against
  the tracks now and applied now); ``history`` (an out-of-sequence measurement update: ``history_duration`` s of
  frames are kept, with every track's prior and posterior and the one measurement it absorbed there; the late
  detections are associated with the tracks *as they were at the source stamp* and become that object's
  measurement there, and the correction is brought forward to now). Quality detections stamped with the current
  frame are on time: fused after the safety update in every mode but ``ignore``.
* **What only the quality stream found** (``late_births``): a quality-only box (no track took it) from
  ``late_birth_min_score`` starts a track at its source stamp (in history mode it is given a place in every kept frame
  since, so the camera motion and the later measurements of those frames bring it forward), reported at once.
  Between quality frames it lives on the safety stream's weaker evidence:
* **ByteTrack's second stage** (``low_score_min``): ``update`` may take the safety detector's candidate boxes below the
  detections' threshold; after the detections are associated, a live track left unmatched takes a candidate it
  overlaps by ``low_score_iou``. Candidates never start a track, and an unmatched one is dropped, so what the safety
  topic means does not change. A quality-born track the quality stream stops seeing stops being reported
  (``report_max_quality_misses``) and dies without detections (``max_age``).
* **Fusing only what is new.** The quality node publishes a fused array in which each box says where it came from
  (``Detection.stream``): a republished safety box (STREAM_SAFETY, or any box equal to a safety detection of its
  stamp) is never applied again; a quality box (STREAM_QUALITY) or a fused one (STREAM_FUSED) is the object's one
  measurement of that frame: it *replaces* the track's safety measurement there (the change is carried forward
  through the gains of the frames in between; first order in the box height the noise scales with) or, where the
  safety stream missed the object, is added (the filter is re-run). One measurement per object and frame: nothing
  is absorbed twice. The projection mode skips boxes of tracks the safety stream updated at that stamp.
* **What the late stream says.** The quality detector looks at the frames again; per track the tracker counts
  the quality frames in a row that did not corroborate it (``quality_misses``). While quality arrays arrive, a
  coasting track it saw in its newest frame is reported up to ``report_max_coast`` (``report_quality_confirmed``),
  a coasting track it missed in more than ``coast_max_quality_misses`` frames is not, and one it missed in
  ``report_max_quality_misses`` frames in a row is not reported at all. ``late_grace``: a track may go its quality
  lag longer without a detection before it dies, but in that grace only a late detection may wake it (the safety
  stream does not match it, so a stale prediction cannot steal a detection).
Noise is scale-invariant (in box heights, as DeepSORT's): measurement std ``measurement_noise * h`` on
``cx, cy, h``; process noise variance ``(q * h)^2 * dt``. Everything runs on all tracks at once
(batched Kalman filter over (N, 7) / (N, 7, 7) arrays; the vectorised equations are tested against
filterpy's ``KalmanFilter``, whose per-object overhead would cost the 1,000 updates/s goal).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from cadenet_common.camera_motion import compose, fraction, invert
from cadenet_common.detections import Detections, iou_matrix, STREAM_SAFETY
from cadenet_common.parameters import check_fields, parameter

STATE_SIZE = 7  # [cx, cy, a, h, vcx, vcy, va]
MEASUREMENT_SIZE = 4  # [cx, cy, a, h]
UPDATED_BY_SAFETY = 1  # bit masks, as in cadenet_msgs/Track.updated_by
UPDATED_BY_QUALITY = 2
LATE_FUSION_MODES = ("ignore", "projection", "history")
CLASS_POLICIES = ("majority", "last")
CONFIRMATIONS = ("total", "streak")
_IDENTITY = np.eye(2, 3)
_EYE4 = np.eye(4)
_NO_MEASUREMENT = 1e30  # variance standing for "no measurement": a gain of zero to double precision
_STAMP_EPS = 1e-6  # s; two stamps closer than this are the same frame
_MIN_HEIGHT = 1.0  # px; a predicted box never shrinks below this
_MIN_ASPECT = 0.02
_MAX_PENDING = 64  # buffered late arrays; beyond this the oldest are dropped (a stalled safety stream)
_SAME_BOX_PX = 1e-3  # px; a late box this close to a safety box of its stamp is that box republished
# The measurement a track absorbed in a frame of the history (one at most: one measurement per object and frame):
# none, a detection of either stream, or a virtual observation of the re-update after a gap (OC-SORT). A late
# detection replaces a track's safety or virtual measurement of its frame.
_NONE, _SAFETY, _QUALITY, _VIRTUAL = 0, 1, 2, 3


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
    late_births: bool = _field(True, "may an unmatched late quality detection start a track (what only the quality "
                                     "stream found reaches the tracks: chosen on the even half's moving clips)")
    late_birth_min_score: float = _field(0.2, "with late_births: a quality-only detection (one no track took, none "
                                              "overlapping it now) from this score starts a track at its source "
                                              "stamp, brought forward through the camera motion since, and "
                                              "reported at once", (0.0, 1.0))
    low_score_min: float = _field(0.1, "ByteTrack's second stage: the safety stream's candidate boxes (below its "
                                       "detections' threshold, given to update as low_detections) from this "
                                       "score may keep a live track the detections left unmatched; they never "
                                       "start one; 1 = off", (0.0, 1.0))
    low_score_iou: float = _field(0.5, "minimum IoU of a track-candidate match (ByteTrack: 0.5)", (0.0, 1.0))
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
    report_min_hits: int = _field(2, "hits before a track is reported (SORT's min_hits: 3)", (1, 100))
    confirmation: str = _field("total", "report_min_hits counts all hits (total) or, as SORT, the current "
                                        "run of consecutive frames (streak, with SORT's first-frames "
                                        "exception)", choices=CONFIRMATIONS)
    report_max_uncertainty: float = _field(0.1, "a coasting track is reported only while the std of its "
                                                "predicted centre is below this many box heights; 0 = off",
                                           (0.0, 10.0))
    report_max_coast: int = _field(0, "missed frames after which a live track is no longer reported "
                                      "(0 = only tracks updated at this stamp, as SORT; the quality lag is added "
                                      "while the quality stream is live)", (0, 1000))
    report_quality_confirmed: bool = _field(True, "while the quality stream is live, a coasting track it saw in "
                                                  "the newest frame it delivered is reported up to "
                                                  "report_max_coast, whatever its uncertainty (the late stream "
                                                  "confirms the object is there)")
    coast_max_quality_misses: int = _field(1, "while the quality stream is live, a coasting track is reported only "
                                              "if the quality stream missed it in at most this many of its newest "
                                              "frames in a row", (0, 1000))
    report_max_quality_misses: int = _field(3, "while the quality stream is live, a track it missed in this many of "
                                               "its newest frames in a row is not reported, even when the safety "
                                               "stream updates it (most likely a false track); 0 = off", (0, 1000))
    camera_motion_compensation: bool = _field(True, "move every track by the camera motion of each frame (when "
                                                    "the input gives it) before association, and when late "
                                                    "corrections are brought forward (BoT-SORT's CMC)")
    camera_motion_scale: bool = _field(False, "also scale box heights by the camera motion's scale: right where the "
                                              "objects stand in the scene the camera moves through (pedestrians "
                                              "walked past), wrong for vehicles moving with the car, whose size the "
                                              "road's expansion under forward motion says nothing about")
    scene_start_min_score: float = _field(0.25, "in a scene's first frame (start, or after a scene change) "
                                                "detections from this score are born and reported at once; "
                                                "1 = never", (0.0, 1.0))

    def __post_init__(self):
        check_fields(self)


# The additions of issues 11 and 17, off in the presets that reproduce the paper and SORT: no camera motion, no scene
# start reports, no reporting by what the quality stream said.
_NO_EXTRAS = {"camera_motion_compensation": False, "scene_start_min_score": 1.0, "report_quality_confirmed": False,
              "coast_max_quality_misses": 1000, "report_max_quality_misses": 0,
              # and those of issue 17: no births from the late stream, no low-score second stage
              "late_births": False, "low_score_min": 1.0}

PRESETS = {
    # The node's defaults. Tuned on MOT15 TUD-Campus + TUD-Stadtmitte (see benchmark_tracker), then, for the camera
    # of a car at its real rate (issue 17), the late births and what is reported chosen on moving-camera clips of
    # DAWN's even half by replaying one recorded graph run through the tracker (cadenet_evaluation.tracker_replay:
    # the highest tracks recall whose precision stays within 0.005 of the safety stream's): births from quality
    # boxes from 0.2, reported from 2 hits, only tracks updated at the stamp (plus the quality lag).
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
                           reupdate_after_gap=False, **_NO_EXTRAS),
    # SORT's own lifecycle (max_age 1, min_hits 3 as a hit streak, only tracks updated this frame
    # reported, IoU 0.3), for comparison with SORT's published numbers.
    "sort": TrackerConfig(max_age=1, report_min_hits=3, confirmation="streak", report_max_coast=0,
                          report_max_uncertainty=0.0,
                          late_fusion="projection", late_grace=False, second_stage_distance=0.0,
                          velocity_damping=0.0, birth_min_score=0.0, min_score=0.0, reupdate_after_gap=False,
                          **_NO_EXTRAS),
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
    h2 = np.maximum(np.asarray(heights, np.float64), _MIN_HEIGHT) ** 2
    qp, qv = config.process_noise_position ** 2, config.process_noise_velocity ** 2
    qa = config.process_noise_aspect ** 2
    dt = abs(dt)
    # The h-scaled variances and the aspect's constant ones, as one product and one sum (no per-column stack).
    return h2[:, None] * (np.array([qp, qp, 0.0, qp, qv, qv, 0.0]) * dt) + np.array([0, 0, qa, 0, 0, 0, qa]) * dt


def measurement_noise(config: TrackerConfig, heights: np.ndarray, scale) -> np.ndarray:
    """Diagonal R (N, 4); ``scale`` multiplies the stds (per-stream trust)."""
    h = np.maximum(np.asarray(heights, np.float64), _MIN_HEIGHT)
    scale2 = np.broadcast_to(np.asarray(scale, np.float64), h.shape) ** 2
    m, ma = config.measurement_noise ** 2, config.measurement_noise_aspect ** 2
    return (h * h * scale2)[:, None] * np.array([m, m, 0.0, m]) + scale2[:, None] * np.array([0.0, 0.0, ma, 0.0])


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
    # F = I + dt E (E moves the rates onto cx, cy, a): F P F^T as two slice additions instead of two 7x7 products.
    x_new = x.copy()
    x_new[:, 0:3] += dt * x[:, 4:7]
    P_new = P.copy()
    P_new[:, 0:3, :] += dt * P[:, 4:7, :]
    P_new[:, :, 0:3] += dt * P_new[:, :, 4:7]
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


def kalman_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R_diag: np.ndarray, gain: bool = False):
    """
    Apply the standard update with H = [I4 0]: K = P H^T S^-1, x += K (z - Hx), P = (I - K H) P (symmetrised).

    Returns (x, P), and K (N, 7, 4) too with ``gain``.
    """
    if len(x) == 0:
        return (x.copy(), P.copy(), np.zeros((0, STATE_SIZE, MEASUREMENT_SIZE))) if gain else (x.copy(), P.copy())
    HP = P[:, :4, :]
    S = HP[:, :, :4] + R_diag[:, :, None] * _EYE4
    # K^T = S^-1 (P H^T)^T = S^-1 H P (P symmetric), S symmetric positive definite.
    Kt = np.linalg.solve(S, HP)
    x_new = x + np.einsum("nji,nj->ni", Kt, z - x[:, :4])
    P_new = P - np.swapaxes(Kt, 1, 2) @ HP
    P_new += np.swapaxes(P_new, 1, 2)
    P_new *= 0.5
    return (x_new, P_new, np.swapaxes(Kt, 1, 2)) if gain else (x_new, P_new)


def is_identity(affine: np.ndarray) -> bool:
    """Return whether a 2x3 affine moves nothing (to 1e-9)."""
    return bool(np.abs(np.asarray(affine, np.float64) - _IDENTITY).max() < 1e-9)


def warp_states(x: np.ndarray, P: np.ndarray, affine: np.ndarray, heights: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
    """
    Move states x (N, 7), P (N, 7, 7) by the camera motion ``affine`` (2x3, previous frame px -> this frame px).

    The centre moves by the affine, the centre's rates by its linear part L, the height scales by s = sqrt|det L|
    (the aspect and its rate are unchanged; with ``heights`` False the height too); P becomes J P J^T with J the
    same linear map (BoT-SORT's GMC).
    """
    if len(x) == 0:
        return x.copy(), P.copy()
    A = np.asarray(affine, np.float64)
    L, t = A[:, :2], A[:, 2]
    s = math.sqrt(abs(L[0, 0] * L[1, 1] - L[0, 1] * L[1, 0]))
    x = x.copy()
    x[:, 0:2] = x[:, 0:2] @ L.T + t
    x[:, 4:6] = x[:, 4:6] @ L.T
    s = s if heights else 1.0
    x[:, 3] *= s
    J = np.eye(STATE_SIZE)
    J[0:2, 0:2] = J[4:6, 4:6] = L
    J[3, 3] = s
    return x, J @ P @ J.T


def frame_step(dt: float, motion: np.ndarray | None, config: TrackerConfig) -> tuple:
    """
    Return the linear map of predicting ``dt`` s and moving by the camera motion (``propagate`` applies it).

    x' = T x + o and P' = T P T^T + h^2 Qh + Qc with T = J F (J: the camera motion's Jacobian, the identity without
    one) and J Q J^T split into its box-height-scaled and constant parts, which are the same for every track:
    (T, T^T, o, Qh, Qc, dt, config). The history caches it per frame.
    """
    J = np.eye(STATE_SIZE)
    offset = np.zeros(STATE_SIZE)
    if motion is not None:
        A = np.asarray(motion, np.float64)
        L = A[:, :2]
        J[0:2, 0:2] = J[4:6, 4:6] = L
        J[3, 3] = math.sqrt(abs(L[0, 0] * L[1, 1] - L[0, 1] * L[1, 0])) if config.camera_motion_scale else 1.0
        offset[0:2] = A[:, 2]
    T = J @ transition_matrix(dt)
    qp, qv = config.process_noise_position ** 2, config.process_noise_velocity ** 2
    qa = config.process_noise_aspect ** 2
    dt_abs = abs(dt)
    Qh = (J * (np.array([qp, qp, 0.0, qp, qv, qv, 0.0]) * dt_abs)) @ J.T
    Qc = (J * (np.array([0.0, 0.0, qa, 0.0, 0.0, 0.0, qa]) * dt_abs)) @ J.T
    return T, np.ascontiguousarray(T.T), offset, Qh, Qc, dt, config


def propagate(x: np.ndarray, P: np.ndarray, dt: float, config: TrackerConfig,
              motion: np.ndarray | None = None, step: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Predict ``dt`` s and move by the camera motion in one linear map (what kalman_predict then warp_states give).

    ``step`` is :func:`frame_step`'s map of (dt, motion, config), when cached.
    """
    if len(x) == 0:
        return x.copy(), P.copy()
    T, Tt, offset, Qh, Qc, _, _ = step if step is not None else frame_step(dt, motion, config)
    h2 = np.maximum(x[:, 3], _MIN_HEIGHT) ** 2
    x_new = x @ Tt + offset
    P_new = T @ P @ Tt + h2[:, None, None] * Qh + Qc
    x_new[:, 3] = np.maximum(x_new[:, 3], _MIN_HEIGHT)
    x_new[:, 2] = np.maximum(x_new[:, 2], _MIN_ASPECT)
    return x_new, P_new


def warp_measurements(z: np.ndarray, affine: np.ndarray, heights: bool = True) -> np.ndarray:
    """Move measurements [cx, cy, a, h] (N, 4) by the camera motion (centre by the affine, h by its scale)."""
    A = np.asarray(affine, np.float64)
    z = np.array(z, np.float64, copy=True)
    z[:, 0:2] = z[:, 0:2] @ A[:, :2].T + A[:, 2]
    if heights:
        z[:, 3] *= math.sqrt(abs(np.linalg.det(A[:, :2])))
    return z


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
              iou: np.ndarray | None = None, second_stage: bool = True,
              iou_threshold: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Match tracks and detections; return the matched (track rows, detection rows).

    Hungarian on 1 - IoU gated at ``iou_threshold`` (the config's unless given), then (if ``second_stage`` and
    ``second_stage_distance``) Hungarian on centre distance among the leftovers.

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
    gate = config.iou_threshold if iou_threshold is None else iou_threshold
    rows, cols = assign(1.0 - iou, (iou >= gate) & allowed & (iou > 0))
    if second_stage and config.second_stage_distance > 0 and len(rows) < min(n_t, n_d):
        free_t = _unmatched(n_t, rows)
        free_d = _unmatched(n_d, cols)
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


def _among(needles: np.ndarray, haystack: np.ndarray) -> np.ndarray:
    """Return which of ``needles`` are in ``haystack`` (ascending, unique): np.isin by binary search."""
    if len(haystack) == 0:
        return np.zeros(len(needles), bool)
    where = np.minimum(np.searchsorted(haystack, needles), len(haystack) - 1)
    return haystack[where] == needles


def _unmatched(count: int, matched: np.ndarray) -> np.ndarray:
    """Return the indices 0..count-1 not in ``matched``."""
    free = np.ones(count, bool)
    free[matched] = False
    return np.flatnonzero(free)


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
    late_dropped: int = 0  # late detections too old for the history, of an earlier scene, or ignored
    late_known: int = 0  # late detections the safety stream had already given (republished safety boxes)
    invalid_detections: int = 0  # non-finite or empty boxes, negative class ids (either stream), ignored
    reset: bool = False  # the stamps went backwards and the tracker was reset
    new_scene: bool = False  # this update started a new scene: no track was carried over

    def __len__(self) -> int:
        return len(self.ids)


@dataclass
class _Frame:
    """
    What the tracker keeps of one update (for the late detections of that frame).

    ``motion`` brought the previous frame's coordinates to this frame's. In history mode also every live
    track's prior (after prediction and camera motion) and posterior, and the measurements absorbed, in order.
    """

    stamp: float
    motion: np.ndarray | None  # (2, 3), None = identity
    safety_boxes: np.ndarray  # (M, 4) the usable safety detections of this stamp
    safety_ids: np.ndarray  # tracks updated by a safety detection here
    born_ids: np.ndarray  # tracks born here
    ids: np.ndarray | None = None  # history mode: every live track, ascending; per track:
    x_prior: np.ndarray | None = None  # state after prediction and camera motion
    P_prior: np.ndarray | None = None
    x: np.ndarray | None = None  # state after this frame's measurement
    P: np.ndarray | None = None
    kind: np.ndarray | None = None  # (N,) the measurement absorbed here: _NONE, _SAFETY, _QUALITY, _VIRTUAL
    z: np.ndarray | None = None  # (N, 4) it
    scale: np.ndarray | None = None  # (N,) its noise scale
    gain: np.ndarray | None = None  # (N, 7, 4) the Kalman gain it was absorbed with (zero: none)
    step: tuple | None = None  # cached linear map from the previous frame (see :func:`frame_step`)


# Per-track arrays of the tracker, one row per live track, rows in ascending id order.
_PER_TRACK = ("ids", "x", "P", "born", "last_measurement", "last_quality", "quality_misses", "last_frame_hit", "hits",
              "streak", "confidence", "last_class", "votes", "updated_by", "cycle_bits", "announced", "obs_x", "obs_P",
              "obs_z")


class TemporalTracker:
    """
    Time-based SORT with camera-motion compensation and late-detection fusion.

    ROS-free; feed it with :meth:`update` per safety frame (stamps in s, optionally the camera motion from the
    previous frame and a scene-change flag) and :meth:`add_late` whenever quality detections arrive.

    Per-track arrays (row i = track ``ids[i]``): ``x``/``P`` the Kalman state at ``stamp``; ``obs_x``/
    ``obs_P``/``obs_z`` the posterior and measurement at the last observation (for the re-update
    after a gap); ``last_measurement`` the newest stamp of any associated detection; ``cycle_bits`` the
    streams fused in the running update; ``announced`` tracks reported from birth (a scene's first frame).
    """

    def __init__(self, config: TrackerConfig | None = None, **overrides):
        self.config = replace(config or PRESETS["tuned"], **overrides)
        self._next_id = 1
        self.resets = 0
        self.scene_changes = 0
        self.late_dropped_total = 0
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget every track and all history; ids keep counting (never reused within a run)."""
        shapes = {"x": (STATE_SIZE,), "P": (STATE_SIZE, STATE_SIZE), "votes": (1,), "obs_x": (STATE_SIZE,),
                  "obs_P": (STATE_SIZE, STATE_SIZE), "obs_z": (MEASUREMENT_SIZE,)}
        types = {"ids": np.int64, "hits": np.int64, "streak": np.int64, "last_class": np.int64,
                 "quality_misses": np.int64,
                 "votes": np.int64, "updated_by": np.uint8, "cycle_bits": np.uint8, "announced": bool}
        for name in _PER_TRACK:
            setattr(self, name, np.zeros((0,) + shapes.get(name, ()), types.get(name, np.float64)))
        self.stamp: float | None = None  # the stamp of the state arrays
        self.frame_count = 0  # updates since the scene started
        self._scene_start: float | None = None
        self._dts: deque = deque(maxlen=30)
        self._median_period = 1.0 / 30.0  # until stamps have been seen
        self._frames: list[_Frame] = []
        self._motion: np.ndarray | None = None
        self._step: tuple | None = None
        self._pending: list[tuple[float, Detections]] = []
        self._late_lags: list[float] = []
        self._late_dropped = 0
        self._late_known = 0
        self._invalid = 0
        self._quality_lag = 0.0
        self._quality_seen: float | None = None
        self._quality_newest = -math.inf  # source stamp of the newest quality array taken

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

        Fused at the next :meth:`update` whose stamp is not older. ``detections.streams`` says where each box came
        from (STREAM_SAFETY: a safety box republished, never applied again; STREAM_QUALITY / STREAM_FUSED: new
        evidence, at most one measurement per object and stamp).
        """
        self._pending.append((float(stamp), detections))
        if len(self._pending) > _MAX_PENDING:
            self._late_dropped += len(self._pending.pop(0)[1])

    def predict_boxes(self, stamp: float) -> tuple[np.ndarray, np.ndarray]:
        """(ids, xyxy boxes) of every live track predicted to ``stamp`` (no camera motion), without changing state."""
        if self.stamp is None or len(self.ids) == 0:
            return self.ids.copy(), np.zeros((0, 4))
        x, _ = kalman_predict(self.x, self.P, stamp - self.stamp, self.config)
        return self.ids.copy(), states_to_boxes(x)

    def update(self, stamp: float, detections: Detections | None = None, motion: np.ndarray | None = None,
               new_scene: bool = False, low_detections: Detections | None = None) -> TrackSet:
        """
        One safety frame.

        ``motion``: the 2x3 affine that maps the previous frame's pixels to this frame's (the camera's motion;
        None = unknown, taken as none). ``new_scene``: this frame starts a new scene (a cut, an unrelated still):
        no track is carried over and nothing older is fused. ``low_detections``: the safety detector's boxes of this
        frame below the detections' threshold (ByteTrack's second stage: they may keep a live track the detections
        left unmatched, never start one). Fuses pending late detections, predicts to ``stamp``, associates, updates,
        births, deaths; returns the reported tracks at ``stamp``.
        """
        now = float(stamp)
        was_reset = False
        if self.stamp is not None and now < self.stamp - _STAMP_EPS:
            self._reset_keeping_pending(now)
            self.resets += 1
            was_reset = True
        started = new_scene and self._scene_start is not None
        if started:
            self._start_scene(now)
        if self._scene_start is None:
            self._scene_start = now
        self._invalid = 0
        detections = self._usable(detections)
        low_detections = self._usable(low_detections)
        self.cycle_bits[:] = 0
        self._late_lags = []
        if motion is not None and (not self.config.camera_motion_compensation or is_identity(motion)):
            motion = None

        older, on_time = self._take_pending(now)
        history = self.config.late_fusion == "history"
        if history:
            for late_stamp, _ in older:
                if self.stamp is None or late_stamp > self.stamp + _STAMP_EPS:
                    # Newer than the state (a frame the safety stream skipped): advance the state to the
                    # source stamp, with the share of the camera motion that falls before it, and give the
                    # history a frame there.
                    share = None
                    if motion is not None and self.stamp is not None:
                        share = fraction(motion, (late_stamp - self.stamp) / (now - self.stamp))
                        motion = compose(motion, invert(share))
                    self._advance(late_stamp, share, measure_period=False)
                    self._record(late_stamp, share, Detections.empty(), self.ids[:0], self.ids[:0])
            for late_stamp, late in older:
                self._fuse_at_history(late_stamp, late, now)
            older = []

        self._advance(now, motion)
        self.frame_count += 1
        safety_ids, born_ids = self._fuse_safety(detections, now, low_detections)
        self._record(now, motion, detections, safety_ids, born_ids)
        if self.config.late_fusion == "projection":
            for late_stamp, late in older + on_time:
                self._fuse_projected(late_stamp, late, now)
        elif history:
            for late_stamp, late in on_time:
                self._fuse_at_history(late_stamp, late, now)
        else:
            self._late_dropped += sum(len(d) for _, d in older + on_time)
        self._deaths(now)
        return self._report(now, was_reset, started)

    # ------------------------------------------------------------------ steps
    def _restart(self, pending: list, dropped: int, keep_timing: bool) -> None:
        """Reset, keeping the run's counters, the given pending arrays and (optionally) the stream timing."""
        kept = {name: getattr(self, name) for name in ("_next_id", "resets", "scene_changes", "late_dropped_total")}
        timing = {name: getattr(self, name)
                  for name in ("stamp", "_dts", "_median_period", "_quality_lag", "_quality_seen", "_quality_newest")}
        self.reset()
        for name, value in {**kept, **(timing if keep_timing else {})}.items():
            setattr(self, name, value)
        self._pending, self._late_dropped = pending, dropped

    def _reset_keeping_pending(self, now: float) -> None:
        # Late arrays stamped after the new time belong to the previous loop: drop them.
        pending = [(s, d) for s, d in self._pending if s <= now + _STAMP_EPS]
        dropped = self._late_dropped + sum(len(d) for s, d in self._pending if s > now + _STAMP_EPS)
        self._restart(pending, dropped, keep_timing=False)

    def _start_scene(self, now: float) -> None:
        """End every track (nothing is associated across a scene change) and drop the old scene's late arrays."""
        pending = [(s, d) for s, d in self._pending if s >= now - _STAMP_EPS]
        dropped = self._late_dropped + sum(len(d) for s, d in self._pending if s < now - _STAMP_EPS)
        self._restart(pending, dropped, keep_timing=True)  # the frame period and quality lag are the streams'
        self.scene_changes += 1
        self._scene_start = now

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
        scene_start = self._scene_start if self._scene_start is not None else -math.inf
        for late_stamp, late in sorted(self._pending, key=lambda item: item[0]):
            if late_stamp > now + _STAMP_EPS:
                future.append((late_stamp, late))
            elif now - late_stamp > self.config.history_duration + _STAMP_EPS or late_stamp < scene_start - _STAMP_EPS:
                self._late_dropped += len(late)  # too old to be worth fusing, or of an earlier scene
            elif late_stamp >= now - _STAMP_EPS:
                on_time.append((now, self._usable(late)))
            else:
                older.append((late_stamp, self._usable(late)))
        self._pending = future
        for late_stamp, _ in older + on_time:
            self._quality_newest = max(self._quality_newest, late_stamp)
            # The quality stream's lag, for the death grace: a running mean of the newest lags.
            lag = now - late_stamp
            self._quality_lag = lag if self._quality_seen is None else 0.8 * self._quality_lag + 0.2 * lag
            self._quality_seen = now
        return older, on_time

    def _advance(self, now: float, motion: np.ndarray | None, measure_period: bool = True) -> None:
        """Predict every track to ``now`` and move it by the camera motion; keep the prior for the history."""
        self._step = None
        if self.stamp is not None:
            dt = now - self.stamp
            if dt > _STAMP_EPS and measure_period:
                self._dts.append(dt)
                if abs(dt - self._median_period) > _STAMP_EPS or len(self._dts) < 3:  # a regular stream: no change
                    self._median_period = float(np.median(self._dts))
            damping = None
            if self.config.velocity_damping > 0 and len(self.ids):
                # Damp only tracks already coasting (missed the previous frame): their velocity is stale.
                coasting = (self.stamp - self.last_measurement) > 0.5 * self.period
                damping = np.where(coasting, math.exp(-self.config.velocity_damping * dt), 1.0)
            if damping is None:
                self._step = frame_step(dt, motion, self.config)  # the history's frame keeps it for re-runs
                self.x, self.P = propagate(self.x, self.P, dt, self.config, step=self._step)
            else:
                self.x, self.P = kalman_predict(self.x, self.P, dt, self.config, damping)
                if motion is not None:
                    self.x, self.P = warp_states(self.x, self.P, motion, self.config.camera_motion_scale)
            if motion is not None and len(self.ids):
                self.obs_x, self.obs_P = warp_states(self.obs_x, self.obs_P, motion, self.config.camera_motion_scale)
                self.obs_z = warp_measurements(self.obs_z, motion, self.config.camera_motion_scale)
        self.stamp = now
        self._motion = motion  # until this stamp's frame is recorded: the last step of a re-run needs it
        self._prior_x, self._prior_P = self.x.copy(), self.P.copy()
        self._frame_kind = np.zeros(len(self.ids), np.uint8)
        self._frame_z = np.zeros((len(self.ids), MEASUREMENT_SIZE))
        self._frame_scale = np.ones(len(self.ids))
        self._frame_gain = np.zeros((len(self.ids), STATE_SIZE, MEASUREMENT_SIZE))

    def _apply(self, rows: np.ndarray, z: np.ndarray, scores: np.ndarray, classes: np.ndarray,
               noise_scale: float, bits: int, now: float) -> None:
        """Kalman update of the live rows with measurements z at the state stamp, and bookkeeping."""
        R = measurement_noise(self.config, self.x[rows, 3], noise_scale)
        self.x[rows], self.P[rows], gain = kalman_update(self.x[rows], self.P[rows], z, R, gain=True)
        if bits == UPDATED_BY_SAFETY and len(rows) and rows.max() < len(self._frame_kind):
            self._frame_kind[rows], self._frame_z[rows], self._frame_scale[rows] = _SAFETY, z, noise_scale
            self._frame_gain[rows] = gain
        self.obs_x[rows], self.obs_P[rows], self.obs_z[rows] = self.x[rows], self.P[rows], z
        self._bookkeep(rows, scores, classes, bits, self.stamp, now)

    def _bookkeep(self, rows, scores, classes, bits, measurement_stamp, now, counted=None) -> None:
        """Hits, streak, confidence, class votes and stream bits of the updated rows (``counted``: new hits)."""
        counted = np.ones(len(rows), bool) if counted is None else counted
        alpha = self.config.confidence_alpha
        self.confidence[rows] = np.where(counted, alpha * scores + (1.0 - alpha) * self.confidence[rows],
                                         self.confidence[rows])
        self.hits[rows] += counted
        if bits == UPDATED_BY_SAFETY:
            # SORT's hit streak: consecutive frames with a detection; a missed frame restarts it.
            fresh = (now - self.last_frame_hit[rows]) > 1.5 * self.period
            self.streak[rows] = np.where(fresh, 1, self.streak[rows] + 1)
            self.last_frame_hit[rows] = now
        self.last_measurement[rows] = np.maximum(self.last_measurement[rows], measurement_stamp)
        self.last_class[rows] = classes
        self._ensure_class_columns(classes)
        np.add.at(self.votes, (rows[counted], classes[counted]), 1)
        self.cycle_bits[rows] |= np.uint8(bits)

    def _match(self, detections: Detections, det_boxes: np.ndarray | None = None,
               iou: np.ndarray | None = None, candidates: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Associate detections with the live tracks (``candidates``: a mask of them) at the state stamp."""
        if len(self.ids) == 0 or len(detections) == 0:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        det_boxes = detections.boxes.astype(np.float64) if det_boxes is None else det_boxes
        if candidates is not None and not candidates.all():
            pool = np.flatnonzero(candidates)
            rows, cols = associate(states_to_boxes(self.x[pool]), det_boxes[pool] if det_boxes.ndim == 3 else det_boxes,
                                   self.config, self._classes()[pool], detections.class_ids,
                                   None if iou is None else iou[pool])
            return pool[rows], cols
        return associate(states_to_boxes(self.x), det_boxes, self.config, self._classes(), detections.class_ids, iou)

    def _awake(self, now: float) -> np.ndarray:
        """
        Tracks within ``max_age`` of their last detection.

        The others live on only for the quality-lag grace: evidence for them may be in flight, and only that evidence
        (a late detection at its source stamp) may wake them; the safety stream may not match them.
        """
        # A track that survived the previous frame's deaths may still be matched now (as without a grace).
        return (now - self.last_measurement) <= (self.config.max_age + 1.5) * self.period

    def _reupdate_after_gap(self, rows: np.ndarray, z: np.ndarray) -> None:
        """
        OC-SORT's observation-centric re-update.

        A track found again after missed frames is re-filtered from its last observation along a straight virtual path
        to the new one (one virtual observation per missed frame), so its velocity is the one the observations imply,
        not what coasting left. The anchor moves with the camera (it is warped with the state), so the path is the
        object's own motion. In history mode the virtual observations are stored in the missed frames, so a late
        detection of one of them replaces its virtual observation and a re-run keeps the rest.
        """
        gap = self.stamp - self.last_measurement[rows]
        steps = np.rint(gap / self.period).astype(int)
        for count in np.unique(steps[steps >= 2]):
            sel = np.nonzero(steps == count)[0]
            if self.config.late_fusion == "history" and self._virtual_path_in_history(rows[sel], z[sel]):
                continue
            r = rows[sel]
            x, P = self.obs_x[r], self.obs_P[r]
            start, end = self.obs_z[r], z[sel]
            dt = float(np.mean(gap[sel])) / count
            for step in range(1, count):
                x, P = kalman_predict(x, P, dt, self.config)
                virtual = start + (end - start) * (step / count)
                x, P = kalman_update(x, P, virtual, measurement_noise(self.config, x[:, 3], 1.0))
            self.x[r], self.P[r] = kalman_predict(x, P, dt, self.config)
            # The virtual path is part of this frame's prediction: a re-filter from the prior starts after it.
            self._prior_x[r], self._prior_P[r] = self.x[r], self.P[r]

    def _virtual_path_in_history(self, rows: np.ndarray, z: np.ndarray) -> bool:
        """
        Put the virtual path of tracks ``rows`` (re-found with measurements z) into the frames they missed; re-run.

        Returns False (nothing done) when the frames of the gap are not all in the history.
        """
        last = self.last_measurement[rows]
        if not self._frames or self._frames[0].stamp > float(last.min()) + _STAMP_EPS:
            return False
        ids = self.ids[rows]
        start_z, end_z = self.obs_z[rows], z
        span = self.stamp - last
        # Frames of the gap, newest first, so each virtual point is moved back into its frame's coordinates.
        back = None  # camera motion from the frame at hand to the current one
        current = self._motion
        touched = []
        for index in range(len(self._frames) - 1, -1, -1):
            frame = self._frames[index]
            if frame.stamp <= float(last.min()) + _STAMP_EPS:
                break
            if current is not None:
                back = current if back is None else compose(back, current)
            current = frame.motion
            inside = (frame.stamp > last + _STAMP_EPS) & _among(ids, frame.ids)
            if inside.any():
                alpha = (frame.stamp - last[inside]) / span[inside]
                virtual = start_z[inside] + (end_z[inside] - start_z[inside]) * alpha[:, None]
                if back is not None:
                    virtual = warp_measurements(virtual, invert(back), self.config.camera_motion_scale)
                where = np.searchsorted(frame.ids, ids[inside])
                frame.kind[where], frame.z[where], frame.scale[where] = _VIRTUAL, virtual, 1.0
                touched.append(index)
        if not touched:
            return False
        self._rerun(min(touched), ids)
        rows = self._rows_of(ids)
        self._prior_x[rows], self._prior_P[rows] = self.x[rows], self.P[rows]
        return True

    def _fuse_safety(self, detections: Detections, now: float,
                     low: Detections | None = None) -> tuple[np.ndarray, np.ndarray]:
        """
        Associate this frame's safety detections, update the matched tracks, birth the rest; (updated, born) ids.

        Then ByteTrack's second stage: the awake tracks still unmatched against the low-score candidates (IoU
        ``low_score_iou``); a matched candidate updates its track like a detection, an unmatched one is dropped.
        """
        z = boxes_to_measurements(detections.boxes)
        awake = self._awake(now)
        rows, cols = self._match(detections, candidates=awake)
        if len(rows):
            self._update_rows(rows, z[cols], detections.scores[cols], detections.class_ids[cols])
        updated = [self.ids[rows]]
        if low is not None and len(low) and self.config.low_score_min < 1.0 and len(self.ids):
            low = low.select(low.scores >= self.config.low_score_min)
            free = awake.copy()
            free[rows] = False
            if len(low) and free.any():
                pool = np.flatnonzero(free)
                r, c = associate(states_to_boxes(self.x[pool]), low.boxes.astype(np.float64), self.config,
                                 self._classes()[pool], low.class_ids, second_stage=False,
                                 iou_threshold=self.config.low_score_iou)
                if len(r):
                    self._update_rows(pool[r], boxes_to_measurements(low.boxes[c]), low.scores[c], low.class_ids[c])
                    updated.append(self.ids[pool[r]])
        born = self._birth_unmatched(detections, z, cols, UPDATED_BY_SAFETY, now, now,
                                     scene_start=self.frame_count == 1)
        return np.sort(np.concatenate(updated)), born

    def _update_rows(self, rows: np.ndarray, z: np.ndarray, scores: np.ndarray, classes: np.ndarray) -> None:
        """Apply a safety measurement to each of the live rows at the state stamp (after a gap: OC-SORT re-update)."""
        if self.config.reupdate_after_gap:
            self._reupdate_after_gap(rows, z)
        self._apply(rows, z, scores, classes.astype(np.int64), 1.0, UPDATED_BY_SAFETY, self.stamp)

    def _birth_unmatched(self, detections, z, matched_cols, bits, born, now, scene_start=False) -> np.ndarray:
        """Start tracks from the unmatched detections that score enough; return their ids."""
        unmatched = _unmatched(len(detections), matched_cols)
        threshold, announce = self.config.birth_min_score, math.inf
        if bits == UPDATED_BY_QUALITY:
            # The quality stream looked at that frame again and found an object no track holds: reported at once (its
            # arrays come a few frames apart; waiting for report_min_hits of them would report it seconds late).
            threshold = announce = self.config.late_birth_min_score
        elif scene_start:
            # A scene's first frame has no past to confirm anything: confident detections are reported at once.
            announce = self.config.scene_start_min_score
            threshold = min(threshold, announce)
        unmatched = unmatched[detections.scores[unmatched] >= threshold]
        n = len(unmatched)
        if n == 0:
            return np.zeros(0, np.int64)
        z, scores = z[unmatched], detections.scores[unmatched].astype(np.float64)
        classes = detections.class_ids[unmatched].astype(np.int64)
        x, P = initial_state(self.config, z)
        late = born < self.stamp - _STAMP_EPS
        motion = self._motion_since(born) if late else None  # camera motion from the birth frame to now
        if bits == UPDATED_BY_QUALITY and len(self.ids):
            # A track the safety stream started since the source frame may already hold the object: brought forward,
            # a late birth overlapping a live track would be its duplicate.
            ahead, _ = kalman_predict(x, P, max(0.0, self.stamp - born), self.config)
            if motion is not None:
                ahead = warp_measurements(ahead[:, :4], motion, self.config.camera_motion_scale)
            overlap = iou_matrix(states_to_boxes(ahead), states_to_boxes(self.x))
            fresh = ~(overlap >= self.config.iou_threshold).any(axis=1)
            if not fresh.all():
                z, scores, classes, x, P = z[fresh], scores[fresh], classes[fresh], x[fresh], P[fresh]
                n = len(z)
                if n == 0:
                    return np.zeros(0, np.int64)
        ids = np.arange(self._next_id, self._next_id + n)
        if late:
            if self.config.late_fusion == "history":
                x, P = self._born_into_history(ids, x, P, born)
            else:
                x, P = kalman_predict(x, P, self.stamp - born, self.config)
            if motion is not None:
                if self.config.late_fusion != "history":
                    x, P = warp_states(x, P, motion, self.config.camera_motion_scale)
                z = warp_measurements(z, motion, self.config.camera_motion_scale)
        self._ensure_class_columns(classes)
        votes = np.zeros((n, self.votes.shape[1]), np.int64)
        votes[np.arange(n), classes] = 1
        safety = bits == UPDATED_BY_SAFETY
        self._append(ids=ids, x=x, P=P, born=np.full(n, born),
                     last_measurement=np.full(n, born), last_quality=np.full(n, -np.inf if safety else born),
                     quality_misses=np.zeros(n),
                     last_frame_hit=np.full(n, now if safety else -np.inf),
                     hits=np.ones(n), streak=np.full(n, 1 if safety else 0), confidence=scores,
                     last_class=classes, votes=votes, updated_by=np.zeros(n), cycle_bits=np.full(n, bits),
                     announced=scores >= announce, obs_x=x, obs_P=P, obs_z=z)
        self._next_id += n
        return ids

    def _born_into_history(self, ids: np.ndarray, x: np.ndarray, P: np.ndarray, born: float):
        """
        Give tracks born from late detections at ``born`` a place in every kept frame from there on.

        So that later late detections and re-runs find them; returns their state at the state stamp.
        """
        index, _ = self._frame_index(born)
        stamp = born
        for i, frame in enumerate(self._frames[index:]):
            if i or frame.stamp > born + _STAMP_EPS:
                x, P = propagate(x, P, frame.stamp - stamp, self.config, frame.motion)
            else:
                frame.born_ids = np.concatenate([frame.born_ids, ids])
            stamp = frame.stamp
            # The newest ids: appending keeps each frame's ids ascending.
            frame.ids = np.concatenate([frame.ids, ids])
            frame.x_prior, frame.P_prior = np.concatenate([frame.x_prior, x]), np.concatenate([frame.P_prior, P])
            frame.x, frame.P = np.concatenate([frame.x, x]), np.concatenate([frame.P, P])
            frame.kind = np.concatenate([frame.kind, np.zeros(len(ids), np.uint8)])
            frame.gain = np.concatenate([frame.gain, np.zeros((len(ids), STATE_SIZE, MEASUREMENT_SIZE))])
            frame.z = np.concatenate([frame.z, np.zeros((len(ids), MEASUREMENT_SIZE))])
            frame.scale = np.concatenate([frame.scale, np.ones(len(ids))])
        if stamp < self.stamp - _STAMP_EPS:
            x, P = propagate(x, P, self.stamp - stamp, self.config, self._motion)
        return x, P

    def _record(self, stamp: float, motion, detections: Detections, safety_ids, born_ids) -> None:
        """Keep this update's frame (and in history mode every track's prior, posterior and measurements)."""
        frame = _Frame(stamp, motion, detections.boxes.astype(np.float64), safety_ids, born_ids, step=self._step)
        if self.config.late_fusion == "history":
            n_old = len(self._prior_x)  # tracks born this frame are appended after: their prior is their birth
            frame.ids = self.ids.copy()
            frame.x_prior = np.concatenate([self._prior_x, self.x[n_old:]])
            frame.P_prior = np.concatenate([self._prior_P, self.P[n_old:]])
            frame.x, frame.P = self.x.copy(), self.P.copy()
            born = len(self.ids) - len(self._frame_kind)
            frame.kind = np.concatenate([self._frame_kind, np.zeros(born, np.uint8)])
            frame.z = np.concatenate([self._frame_z, np.zeros((born, MEASUREMENT_SIZE))])
            frame.scale = np.concatenate([self._frame_scale, np.ones(born)])
            frame.gain = np.concatenate([self._frame_gain, np.zeros((born, STATE_SIZE, MEASUREMENT_SIZE))])
        self._frames.append(frame)
        self._motion = None
        cutoff = stamp - self.config.history_duration
        while self._frames and self._frames[0].stamp < cutoff - _STAMP_EPS:
            self._frames.pop(0)

    def _frame_index(self, stamp: float) -> tuple[int, bool]:
        """Index of the first kept frame not older than ``stamp``, and whether it is that stamp's."""
        stamps = [f.stamp for f in self._frames]
        i = int(np.searchsorted(stamps, stamp - _STAMP_EPS))
        return i, i < len(stamps) and abs(stamps[i] - stamp) <= _STAMP_EPS

    def _motion_since(self, stamp: float) -> np.ndarray | None:
        """Camera motion from the frame at ``stamp`` to the state stamp (None: none known)."""
        i, exact = self._frame_index(stamp)
        if exact:
            i += 1
        total = None
        for frame in self._frames[i:]:
            if frame.motion is not None:
                total = frame.motion if total is None else compose(frame.motion, total)
        return total

    def _new_evidence(self, late: Detections, safety_boxes: np.ndarray) -> np.ndarray:
        """
        Return which late detections carry something the safety stream did not already give.

        A box labelled STREAM_SAFETY, or equal to a safety detection of its stamp (whatever its label), is one the
        tracker applied on time: it still takes part in the association (it is that object's box) but never
        updates a track again.
        """
        new = late.streams != STREAM_SAFETY
        if new.any() and len(safety_boxes):
            difference = np.abs(late.boxes[:, None, :].astype(np.float64) - safety_boxes[None, :, :]).max(axis=2)
            new &= ~(difference <= _SAME_BOX_PX).any(axis=1)
        self._late_known += int(np.count_nonzero(~new))
        return new

    def _note_late(self, late_stamp: float, count: int, now: float) -> None:
        self._late_lags.extend([now - late_stamp] * count)

    def _fuse_projected(self, late_stamp: float, late: Detections, now: float) -> None:
        """
        Apply the paper's injection.

        Each late detection moved ``stamp - late_stamp`` forward with the camera's motion since and each candidate
        track's rates, matched against the tracks at the state stamp, and used as a measurement there (``now`` is
        only for the lag statistics). A track the safety stream updated at ``late_stamp`` does not take it (the
        projection cannot replace that measurement, and adding it would count the object twice).
        """
        i, exact = self._frame_index(late_stamp)
        frame = self._frames[i] if exact else None
        new = self._new_evidence(late, frame.safety_boxes if frame else np.zeros((0, 4)))
        existed = self.born <= late_stamp + _STAMP_EPS
        if len(late) == 0 or len(self.ids) == 0:
            self._corroborate(np.flatnonzero(existed), np.zeros(0, np.intp), late_stamp)
            if len(late) == 0 or not self.config.late_births:  # with no track, a late box can only start one
                return
        if not new.any():
            return
        dt = self.stamp - late_stamp
        z = boxes_to_measurements(late.boxes)
        motion = self._motion_since(late_stamp) if dt > _STAMP_EPS else None
        if motion is not None:
            z = warp_measurements(z, motion, self.config.camera_motion_scale)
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
            take = new[cols]
            if new.any():
                self._corroborate(np.flatnonzero(existed), rows[take], late_stamp)
            if frame is not None:
                take &= ~_among(self.ids[rows], frame.safety_ids) & ~_among(self.ids[rows], frame.born_ids)
            if take.any():
                r, c = rows[take], cols[take]
                self._apply(r, projected[r, c], late.scores[c], late.class_ids[c].astype(np.int64),
                            self.config.quality_noise_scale, UPDATED_BY_QUALITY, now)
                self._note_late(late_stamp, len(r), now)
        if self.config.late_births:
            known = np.union1d(cols, np.flatnonzero(~new))
            self._birth_unmatched(late, z, known, UPDATED_BY_QUALITY, self.stamp, now)

    def _fuse_at_history(self, late_stamp: float, late: Detections, now: float) -> None:
        """
        Out-of-sequence update.

        Associate with the tracks as they were at ``late_stamp``, and use each new box there as that object's
        measurement: it replaces the track's safety measurement of that stamp (the fused array's box is the
        quality stream's better view of the same object in the same frame; adding it would absorb that frame
        twice) or is added where the safety stream missed it. Then re-run the filter forward through every stored
        measurement and camera motion to the state stamp.
        """
        index = self._history_index(late_stamp)
        if index is None:
            self._late_dropped += len(late)
            return
        frame = self._frames[index]
        new = self._new_evidence(late, frame.safety_boxes)
        record_rows = np.flatnonzero(_among(frame.ids, self.ids))  # tracks that died since cannot take it
        live_rows = self._rows_of(frame.ids[record_rows])
        if len(late) == 0 or len(record_rows) == 0:
            self._corroborate(live_rows, np.zeros(0, np.intp), late_stamp)
            if len(late) == 0 or not self.config.late_births:  # with no track, a late box can only start one
                return
        if not new.any():
            return  # every box one the safety stream gave: nothing new, no evidence either way
        rows = cols = np.zeros(0, np.intp)
        if len(record_rows):
            # IoU only: at its own stamp a track sits on its object's safety box, which that object's late box
            # overlaps; the centre-distance stage (for a prediction that fell short) would only pair it with another
            # object's box.
            rows, cols = associate(states_to_boxes(frame.x[record_rows]), late.boxes.astype(np.float64),
                                   self.config, self._classes()[live_rows], late.class_ids, second_stage=False)
        ids = frame.ids[record_rows[rows]]
        self._corroborate(live_rows, live_rows[rows[new[cols]]], late_stamp)
        take = new[cols] & ~_among(ids, frame.born_ids)  # a track born from that frame's safety box has no prior
        z = boxes_to_measurements(late.boxes)
        if take.any():
            ids, taken = ids[take], cols[take]
            replaced = self._refilter(index, ids, z[taken], np.full(len(ids), self.config.quality_noise_scale))
            self._bookkeep(self._rows_of(ids), late.scores[taken], late.class_ids[taken].astype(np.int64),
                           UPDATED_BY_QUALITY, late_stamp, now, counted=~replaced)
            self._note_late(late_stamp, len(ids), now)
        if self.config.late_births:
            self._birth_unmatched(late, z, np.union1d(cols, np.flatnonzero(~new)), UPDATED_BY_QUALITY, late_stamp,
                                  now)

    def _corroborate(self, existing: np.ndarray, seen: np.ndarray, late_stamp: float) -> None:
        """
        Count, per live track (rows), the quality frames in a row that did not corroborate it.

        ``existing``: the rows that existed at ``late_stamp``; ``seen``: those matched there by a box with quality
        evidence (a republished safety box is not: the quality stream found nothing to add to it). An array that is
        all republished safety boxes says nothing (the quality node may have kept the original frame): callers skip
        it.
        """
        missed = np.zeros(len(self.ids), bool)
        missed[existing] = True
        missed[seen] = False
        missed &= self.last_quality < late_stamp - _STAMP_EPS
        self.quality_misses[missed] += 1
        fresh = seen[self.last_quality[seen] < late_stamp + _STAMP_EPS]
        self.quality_misses[fresh] = 0
        self.last_quality[fresh] = late_stamp

    def _history_index(self, late_stamp: float) -> int | None:
        """
        Index of the frame at ``late_stamp``.

        Inserts one (predicted from the frame before, with its share of the next frame's camera motion) when the source
        frame was not a safety frame; None when it is older than the history.
        """
        if not self._frames or late_stamp < self._frames[0].stamp - _STAMP_EPS:
            return None
        i, exact = self._frame_index(late_stamp)
        if exact:
            return i
        before = self._frames[i - 1]
        x, P = kalman_predict(before.x, before.P, late_stamp - before.stamp, self.config)
        share = None
        if i < len(self._frames) and self._frames[i].motion is not None:
            after = self._frames[i]
            share = fraction(after.motion, (late_stamp - before.stamp) / (after.stamp - before.stamp))
            after.motion = compose(after.motion, invert(share))
            after.step = None
            x, P = warp_states(x, P, share, self.config.camera_motion_scale)
        empty = before.ids[:0]
        n = len(before.ids)
        self._frames.insert(i, _Frame(late_stamp, share, np.zeros((0, 4)), empty, empty, ids=before.ids.copy(),
                                      x_prior=x, P_prior=P, x=x.copy(), P=P.copy(), kind=np.zeros(n, np.uint8),
                                      gain=np.zeros((n, STATE_SIZE, MEASUREMENT_SIZE)),
                                      z=np.zeros((n, MEASUREMENT_SIZE)), scale=np.ones(n)))
        return i

    def _absorb(self, frame: _Frame, rows: np.ndarray, x: np.ndarray, P: np.ndarray):
        """Apply the measurements tracks ``rows`` of a frame absorbed there to their states x, P."""
        kind = frame.kind[rows]
        if not kind.any():
            return x, P
        # Every row at once (no selection): a row without a measurement gets an infinite variance, a zero gain.
        none = kind == _NONE
        R = measurement_noise(self.config, x[:, 3], frame.scale[rows])
        R[none] = _NO_MEASUREMENT
        x, P, frame.gain[rows] = kalman_update(x, P, np.where(none[:, None], x[:, :4], frame.z[rows]), R, gain=True)
        return x, P

    def _refilter(self, index: int, ids: np.ndarray, z: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """
        Put late measurements (ids, z) into frame ``index`` and bring those tracks' filter from there to now.

        Each replaces the track's safety or virtual measurement of that frame, if it has one (the fused array's box is
        the same object in the same frame, seen better; keeping both would absorb that frame twice). Returns which
        replaced a *safety* measurement. A replaced measurement of the same noise only moves the mean: the change
        is carried forward through the gains every later frame absorbed its measurement with (the covariances
        stay); a new one (the safety stream missed the object there) re-runs the filter (:meth:`_rerun`).
        """
        frame = self._frames[index]
        rows = np.searchsorted(frame.ids, ids)
        replaced_safety = frame.kind[rows] == _SAFETY
        shifted = (frame.kind[rows] != _NONE) & (frame.scale[rows] == scale)
        change = z - frame.z[rows]
        frame.kind[rows], frame.z[rows], frame.scale[rows] = _QUALITY, z, scale
        if shifted.any():
            self._shift(index, ids[shifted], change[shifted])
        if not shifted.all():
            added = ~shifted
            live = self._rows_of(ids[added])
            newer = self.last_measurement[live] < frame.stamp - _STAMP_EPS
            self._rerun(index, ids[added], anchor=(newer, z[added]))
        return replaced_safety

    def _shift(self, index: int, ids: np.ndarray, change: np.ndarray) -> None:
        """
        Carry the change of a measurement's value at frame ``index`` forward to now, through the stored gains.

        x_s moves by K_s dz; every later prior by T dx (T: the frame's linear step) and posterior by (I - K H) T dx.
        Exact for the linear filter with those gains (the covariances do not depend on a measurement's value; they
        do, slightly, on the box height the noise scales with, which is kept).
        """
        frame = self._frames[index]
        rows = np.searchsorted(frame.ids, ids)
        delta = np.einsum("nij,nj->ni", frame.gain[rows], change)
        frame.x[rows] += delta
        stamp = frame.stamp
        for later in self._frames[index + 1:]:
            delta = delta @ self._cached_step(later, later.stamp - stamp)[1]
            stamp = later.stamp
            rows = np.searchsorted(later.ids, ids)
            later.x_prior[rows] += delta
            delta -= np.einsum("nij,nj->ni", later.gain[rows], delta[:, :4])
            later.x[rows] += delta
        if self.stamp is not None and stamp < self.stamp - _STAMP_EPS:
            delta = delta @ frame_step(self.stamp - stamp, self._motion, self.config)[1]
        self.x[self._rows_of(ids)] += delta

    def _cached_step(self, frame: _Frame, dt: float) -> tuple:
        """Return the frame's linear step from the frame before (``dt`` s earlier), computed once."""
        if frame.step is None or frame.step[-1] is not self.config or abs(frame.step[-2] - dt) > _STAMP_EPS:
            frame.step = frame_step(dt, frame.motion, self.config)
        return frame.step

    def _rerun(self, index: int, ids: np.ndarray, anchor=None) -> None:
        """
        Re-run the filter of tracks ``ids`` from their prior at frame ``index`` to the state stamp.

        Forward through every frame's stored measurement, prediction and camera motion: the state on-time delivery
        would have given. ``anchor`` (mask, z): those tracks' re-update anchor becomes z at that frame, moved along.
        """
        frame = self._frames[index]
        rows = np.searchsorted(frame.ids, ids)
        x, P = self._absorb(frame, rows, frame.x_prior[rows], frame.P_prior[rows])
        frame.x[rows], frame.P[rows] = x, P
        if anchor is not None:
            mask, anchor_z = anchor
            anchor_x, anchor_P, anchor_z = x[mask], P[mask], anchor_z[mask]
        moved = None  # camera motion from that frame to now, for the anchor
        stamp = frame.stamp
        for later in self._frames[index + 1:]:
            x, P = propagate(x, P, later.stamp - stamp, self.config, step=self._cached_step(later, later.stamp - stamp))
            if later.motion is not None:
                moved = later.motion if moved is None else compose(later.motion, moved)
            stamp = later.stamp
            rows = np.searchsorted(later.ids, ids)
            later.x_prior[rows], later.P_prior[rows] = x, P
            x, P = self._absorb(later, rows, x, P)
            later.x[rows], later.P[rows] = x, P
        if self.stamp is not None and stamp < self.stamp - _STAMP_EPS:
            # The current frame is not recorded yet (a re-update during its association): its step and motion.
            x, P = propagate(x, P, self.stamp - stamp, self.config, self._motion)
            if self._motion is not None:
                moved = self._motion if moved is None else compose(self._motion, moved)
        live = self._rows_of(ids)
        self.x[live], self.P[live] = x, P
        if anchor is not None and mask.any():
            if moved is not None:
                anchor_x, anchor_P = warp_states(anchor_x, anchor_P, moved, self.config.camera_motion_scale)
                anchor_z = warp_measurements(anchor_z, moved, self.config.camera_motion_scale)
            self.obs_x[live[mask]], self.obs_P[live[mask]], self.obs_z[live[mask]] = anchor_x, anchor_P, anchor_z

    def _quality_live(self, now: float) -> bool:
        """Whether quality arrays are being fused (one was taken within the history duration)."""
        return (self.config.late_fusion != "ignore" and self._quality_seen is not None
                and now - self._quality_seen <= max(self.config.history_duration, 2 * self.period))

    def _lag_allowance(self, now: float) -> float:
        """Extra time without detections a track is granted while the quality stream is live: its lag."""
        return self._quality_lag if self.config.late_grace and self._quality_live(now) else 0.0

    def _deaths(self, now: float) -> None:
        if len(self.ids) == 0:
            return
        limit = (self.config.max_age + 0.5) * self.period + self._lag_allowance(now)
        tentative_missed = (self.hits < self.config.min_hits) & (self.cycle_bits == 0)
        alive = ((now - self.last_measurement) <= limit) & ~tentative_missed
        self.updated_by = np.where(self.cycle_bits != 0, self.cycle_bits, self.updated_by)
        if not alive.all():
            self._keep(alive)

    def _report(self, now: float, was_reset: bool, new_scene: bool) -> TrackSet:
        config = self.config
        if config.confirmation == "streak":
            confirmed = (self.streak >= config.report_min_hits) | (self.frame_count <= config.report_min_hits)
        else:
            confirmed = self.hits >= config.report_min_hits
        confirmed |= self.announced
        since = now - self.last_measurement
        coast = (config.report_max_coast + 0.5) * self.period
        lagged = since <= coast + self._lag_allowance(now)  # the newest evidence may be a quality box, lag s old
        within = since <= coast
        show = confirmed & (self.hits >= config.min_hits) & lagged
        updated = since <= 0.5 * self.period
        visible = np.ones(len(self.ids), bool)
        if config.report_max_uncertainty > 0:
            # A coasting prediction is worth reporting only while it is likely to still overlap the object ...
            spread = np.sqrt(self.P[:, 0, 0] + self.P[:, 1, 1]) / np.maximum(self.x[:, 3], _MIN_HEIGHT)
            visible = updated | (spread <= config.report_max_uncertainty)
        if self._quality_live(now):
            # ... and the late stream says whether the object is there: the quality detector looks again at every
            # frame it takes. A track it saw in its newest frame is reported while coasting (up to
            # report_max_coast); one it missed in more than coast_max_quality_misses of its newest frames only
            # while the safety stream updates it; one it missed in report_max_quality_misses in a row not at all.
            seen = (self.quality_misses == 0) & np.isfinite(self.last_quality)
            if config.report_quality_confirmed:
                # seen in its newest frame: the object is there, whether that was a coasting frame or its lag ago
                visible |= seen & (within | (lagged & (self.last_quality >= self.last_measurement - _STAMP_EPS)))
            visible &= updated | (self.quality_misses <= config.coast_max_quality_misses)
            if config.report_max_quality_misses > 0:
                visible &= self.quality_misses < config.report_max_quality_misses
        show &= visible
        rows = np.nonzero(show)[0]
        lags, dropped, known = self._late_lags, self._late_dropped, self._late_known
        self.late_dropped_total += dropped
        self._late_dropped = self._late_known = 0  # counted from one report to the next (add_late may drop in between)
        return TrackSet(
            ids=self.ids[rows].copy(), boxes=states_to_boxes(self.x[rows]) if len(rows) else np.zeros((0, 4)),
            velocities=self.x[rows, 4:6].copy(), confidences=np.clip(self.confidence[rows], 0.0, 1.0),
            class_ids=self._classes()[rows].copy(), ages=now - self.born[rows], hits=self.hits[rows].copy(),
            time_since_update=since[rows], updated_by=self.updated_by[rows].copy(), stamp=now,
            late_fused=len(lags), mean_late_lag=float(np.mean(lags)) if lags else 0.0,
            late_dropped=dropped, late_known=known, invalid_detections=self._invalid, reset=was_reset,
            new_scene=new_scene)
