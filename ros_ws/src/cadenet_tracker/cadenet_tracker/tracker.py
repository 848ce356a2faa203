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
from dataclasses import replace
import math

import numpy as np

from cadenet_common.camera_motion import compose, fraction, invert
from cadenet_common.detections import Detections, iou_matrix
from cadenet_tracker.association import associate, unmatched_indices
from cadenet_tracker.config import PRESETS, STAMP_EPS, TrackerConfig, UPDATED_BY_QUALITY, UPDATED_BY_SAFETY
from cadenet_tracker.history import FrameHistory, HistoryFrame, MEASURED_SAFETY
from cadenet_tracker.kalman import (boxes_to_measurements, initial_state, kalman_predict, kalman_update,
                                    measurement_noise, MEASUREMENT_SIZE, STATE_SIZE, states_to_boxes)
from cadenet_tracker.late_fusion import LateFusion
from cadenet_tracker.projection import frame_step, is_identity, propagate, warp_measurements, warp_states
from cadenet_tracker.reporting import Reporting, TrackSet


# Per-track arrays of the tracker, one row per live track, rows in ascending id order.
_PER_TRACK = ("ids", "x", "P", "born", "last_measurement", "last_quality", "quality_misses", "last_frame_hit", "hits",
              "streak", "confidence", "last_class", "votes", "updated_by", "cycle_bits", "announced", "obs_x", "obs_P",
              "obs_z")


class TemporalTracker(LateFusion, FrameHistory, Reporting):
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
        self._frames: list[HistoryFrame] = []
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

    def predict_boxes(self, stamp: float) -> tuple[np.ndarray, np.ndarray]:
        """(ids, xyxy boxes) of every live track predicted to ``stamp`` (no camera motion), without changing state."""
        if self.stamp is None or len(self.ids) == 0:
            return self.ids.copy(), np.zeros((0, 4))
        x, _ = kalman_predict(self.x, self.P, stamp - self.stamp, self.config)
        return self.ids.copy(), states_to_boxes(x)

    def update(self, stamp: float, detections: Detections | None = None, motion: np.ndarray | None = None,
               new_scene: bool = False, low_detections: Detections | None = None,
               image_size: tuple[int, int] | None = None) -> TrackSet:
        """
        One safety frame.

        ``motion``: the 2x3 affine that maps the previous frame's pixels to this frame's (the camera's motion;
        None = unknown, taken as none). ``new_scene``: this frame starts a new scene (a cut, an unrelated still):
        no track is carried over and nothing older is fused. ``low_detections``: the safety detector's boxes of this
        frame below the detections' threshold (ByteTrack's second stage: they may keep a live track the detections
        left unmatched, never start one). ``image_size``: the frame's (width, height) px (None or a zero: unknown;
        see ``report_min_visible``). Fuses pending late detections, predicts to ``stamp``, associates, updates,
        births, deaths; returns the reported tracks at ``stamp``.
        """
        now = float(stamp)
        was_reset = False
        if self.stamp is not None and now < self.stamp - STAMP_EPS:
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
                if self.stamp is None or late_stamp > self.stamp + STAMP_EPS:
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
        return self._report(now, was_reset, started, image_size)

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
        pending = [(s, d) for s, d in self._pending if s <= now + STAMP_EPS]
        dropped = self._late_dropped + sum(len(d) for s, d in self._pending if s > now + STAMP_EPS)
        self._restart(pending, dropped, keep_timing=False)

    def _start_scene(self, now: float) -> None:
        """End every track (nothing is associated across a scene change) and drop the old scene's late arrays."""
        pending = [(s, d) for s, d in self._pending if s >= now - STAMP_EPS]
        dropped = self._late_dropped + sum(len(d) for s, d in self._pending if s < now - STAMP_EPS)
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

    def _advance(self, now: float, motion: np.ndarray | None, measure_period: bool = True) -> None:
        """Predict every track to ``now`` and move it by the camera motion; keep the prior for the history."""
        self._step = None
        if self.stamp is not None:
            dt = now - self.stamp
            if dt > STAMP_EPS and measure_period:
                self._dts.append(dt)
                if abs(dt - self._median_period) > STAMP_EPS or len(self._dts) < 3:  # a regular stream: no change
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
            self._frame_kind[rows], self._frame_z[rows], self._frame_scale[rows] = MEASURED_SAFETY, z, noise_scale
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
        unmatched = unmatched_indices(len(detections), matched_cols)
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
        late = born < self.stamp - STAMP_EPS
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
