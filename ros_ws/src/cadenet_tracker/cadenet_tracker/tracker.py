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
  the quality frames in a row that did not corroborate it (``quality_misses``: no quality or fused box matched it,
  a fused box equal to its safety box included, which only has nothing new to measure). While quality arrays arrive, a
  coasting track it saw in its newest frame is reported up to ``report_max_coast`` (``report_quality_confirmed``),
  a coasting track it missed in more than ``coast_max_quality_misses`` frames is not, and one it missed in
  ``report_max_quality_misses`` frames in a row is not reported at all, where the newest of those frames contradicted
  the safety stream (it detected the object there; where both streams missed it, the object was hidden, and a
  safety detection since says it is back: the quality stream's frames lag behind). ``late_grace``: a track may go
  its quality lag longer without a detection before it dies, but in that grace only a late detection may wake it
  (the safety stream does not match it, so a stale prediction cannot steal a detection).
Noise is scale-invariant (in box heights, as DeepSORT's): measurement std ``measurement_noise * h`` on
``cx, cy, h``; process noise variance ``(q * h)^2 * dt``. Everything runs on all tracks at once
(batched Kalman filter over (N, 7) / (N, 7, 7) arrays; the vectorised equations are tested against
filterpy's ``KalmanFilter``, whose per-object overhead would cost the 1,000 updates/s goal).
"""
from __future__ import annotations

from dataclasses import replace
import math

import numpy as np

from cadenet_common.camera_motion import compose, fraction, invert
from cadenet_common.detections import Detections
from cadenet_tracker.association import associate, match_classes, match_tracks
from cadenet_tracker.births import birth_unmatched
from cadenet_tracker.config import PRESETS, STAMP_EPS, TrackerConfig, UPDATED_BY_QUALITY, UPDATED_BY_SAFETY
from cadenet_tracker.history import FrameHistory
from cadenet_tracker.kalman import boxes_to_measurements, kalman_predict, states_to_boxes
from cadenet_tracker.late_fusion import LateBirths, LateFusion
from cadenet_tracker.projection import frame_step, is_identity, propagate, warp_measurements, warp_states
from cadenet_tracker.reporting import deaths, report, TrackSet
from cadenet_tracker.tracks import FramePeriod, TrackTable, usable_detections


class TemporalTracker:
    """
    Time-based SORT with camera-motion compensation and late-detection fusion: a processor over its parts.

    ROS-free; feed it with :meth:`update` per safety frame (stamps in s, optionally the camera motion from the
    previous frame and a scene-change flag) and :meth:`add_late` whenever quality detections arrive. Per scene it
    holds the live tracks (``tracks``, a :class:`TrackTable`), the kept frames (``history``, a :class:`FrameHistory`)
    and the late arrays (``fusion``, a :class:`LateFusion`); the frame period (``timing``) and the run's counters
    outlive a scene.
    """

    def __init__(self, config: TrackerConfig | None = None, **overrides):
        self._config = replace(config or PRESETS["tuned"], **overrides)
        self._next_id = 1
        self.resets = 0
        self.scene_changes = 0
        self.late_dropped_total = 0
        self.reset()

    def reset(self) -> None:
        """Forget every track and all history; ids keep counting (never reused within a run)."""
        self.timing = FramePeriod(self.config.frame_period)
        self._open_scene()

    def _open_scene(self) -> None:
        self.tracks = TrackTable()
        self.history = FrameHistory(self.config, self.tracks, self.timing)
        self.fusion = LateFusion(self.config, self.tracks, self.history, self.timing)
        self.frame_count = 0  # updates since the scene started
        self._scene_start: float | None = None
        self._invalid = 0

    def __len__(self) -> int:
        return len(self.tracks)

    @property
    def config(self) -> TrackerConfig:
        return self._config

    @config.setter
    def config(self, config: TrackerConfig) -> None:
        """Take a new configuration (a run-time parameter change): every part uses it from the next update on."""
        self._config = config
        self.timing.configured = config.frame_period
        self.history.config = self.fusion.config = config

    @property
    def stamp(self) -> float | None:
        """Return the stamp of the tracks' state (s); None before the first update."""
        return self.tracks.stamp

    @property
    def period(self) -> float:
        """Nominal frame period in s: configured, or the median recent stamp difference."""
        return self.timing.value

    def add_late(self, stamp: float, detections: Detections) -> None:
        """
        Buffer quality detections of the frame stamped ``stamp``.

        Fused at the next :meth:`update` whose stamp is not older. ``detections.streams`` says where each box came
        from (STREAM_SAFETY: a safety box republished, never applied again; STREAM_QUALITY / STREAM_FUSED: new
        evidence, at most one measurement per object and stamp).
        """
        self.fusion.add(stamp, detections)

    def predict_boxes(self, stamp: float) -> tuple[np.ndarray, np.ndarray]:
        """(ids, xyxy boxes) of every live track predicted to ``stamp`` (no camera motion), without changing state."""
        tracks = self.tracks
        if tracks.stamp is None or len(tracks) == 0:
            return tracks.ids.copy(), np.zeros((0, 4))
        x, _ = kalman_predict(tracks.x, tracks.P, stamp - tracks.stamp, self.config)
        return tracks.ids.copy(), states_to_boxes(x)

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
        if self.tracks.stamp is not None and now < self.tracks.stamp - STAMP_EPS:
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
        low_detections = None if low_detections is None else self._usable(low_detections)
        self.tracks.cycle_bits[:] = 0  # (the late lags start anew at each report: LateFusion.take_counts)
        if motion is not None and (not self.config.camera_motion_compensation or is_identity(motion)):
            motion = None

        older, on_time, invalid = self.fusion.take_pending(now, self._scene_start)
        self._invalid += invalid
        history = self.config.late_fusion == "history"
        if history:
            for late_stamp, _ in older:
                if self.tracks.stamp is None or late_stamp > self.tracks.stamp + STAMP_EPS:
                    # Newer than the state (a frame the safety stream skipped): advance the state to the
                    # source stamp, with the share of the camera motion that falls before it, and give the
                    # history a frame there.
                    share = None
                    if motion is not None and self.tracks.stamp is not None:
                        share = fraction(motion, (late_stamp - self.tracks.stamp) / (now - self.tracks.stamp))
                        motion = compose(motion, invert(share))
                    self._advance(late_stamp, share, measure_period=False)
                    none = self.tracks.ids[:0]
                    self.history.record(late_stamp, share, Detections.empty(), none, none)
            for late_stamp, late in older:
                self._birth_late(self.fusion.fuse_at_history(late_stamp, late, now), now)
            older = []

        self._advance(now, motion)
        self.frame_count += 1
        safety_ids, born_ids = self._fuse_safety(detections, now, low_detections)
        self.history.record(now, motion, detections, safety_ids, born_ids)
        if self.config.late_fusion == "projection":
            for late_stamp, late in older + on_time:
                self._birth_late(self.fusion.fuse_projected(late_stamp, late, now), now)
        elif history:
            for late_stamp, late in on_time:
                self._birth_late(self.fusion.fuse_at_history(late_stamp, late, now), now)
        else:
            self.fusion.late_dropped += sum(len(d) for _, d in older + on_time)
        deaths(self.tracks, now, self.config, self.period, self.fusion)
        out = report(self.tracks, now, self.config, self.period, self.fusion, self.frame_count, self._invalid,
                     was_reset, started, image_size)
        self.late_dropped_total += out.late_dropped
        return out

    def _restart(self, pending: list, dropped: int, keep_timing: bool) -> None:
        """Open a new scene's state, keeping the run's counters, the given pending arrays and (maybe) the timing."""
        stamp, fusion = self.tracks.stamp, self.fusion
        if keep_timing:  # the frame period and the quality lag are the streams'
            self._open_scene()
            self.tracks.stamp = stamp
            self.fusion.quality_lag, self.fusion.quality_seen = fusion.quality_lag, fusion.quality_seen
            self.fusion.quality_newest = fusion.quality_newest
        else:
            self.reset()
        self.fusion.pending, self.fusion.late_dropped = pending, dropped

    def _reset_keeping_pending(self, now: float) -> None:
        # Late arrays stamped after the new time belong to the previous loop: drop them.
        waiting = self.fusion.pending
        pending = [(s, d) for s, d in waiting if s <= now + STAMP_EPS]
        dropped = self.fusion.late_dropped + sum(len(d) for s, d in waiting if s > now + STAMP_EPS)
        self._restart(pending, dropped, keep_timing=False)

    def _start_scene(self, now: float) -> None:
        """End every track (nothing is associated across a scene change) and drop the old scene's late arrays."""
        waiting = self.fusion.pending
        pending = [(s, d) for s, d in waiting if s >= now - STAMP_EPS]
        dropped = self.fusion.late_dropped + sum(len(d) for s, d in waiting if s < now - STAMP_EPS)
        self._restart(pending, dropped, keep_timing=True)
        self.scene_changes += 1
        self._scene_start = now

    def _usable(self, detections: Detections | None) -> Detections:
        usable, invalid = usable_detections(detections, self.config.min_score)
        self._invalid += invalid
        return usable

    def _advance(self, now: float, motion: np.ndarray | None, measure_period: bool = True) -> None:
        """Predict every track to ``now`` and move it by the camera motion; open the history's frame there."""
        tracks, config = self.tracks, self.config
        step = None
        if tracks.stamp is not None:
            dt = now - tracks.stamp
            if dt > STAMP_EPS and measure_period:
                self.timing.observe(dt, STAMP_EPS)
            damping = None
            if config.velocity_damping > 0 and len(tracks):
                # Damp only tracks already coasting (missed the previous frame): their velocity is stale.
                coasting = (tracks.stamp - tracks.last_measurement) > 0.5 * self.period
                damping = np.where(coasting, math.exp(-config.velocity_damping * dt), 1.0)
            if damping is None:
                step = frame_step(dt, motion, config)  # the history's frame keeps it for re-runs
                tracks.x, tracks.P = propagate(tracks.x, tracks.P, dt, config, step=step)
            else:
                tracks.x, tracks.P = kalman_predict(tracks.x, tracks.P, dt, config, damping)
                if motion is not None:
                    tracks.x, tracks.P = warp_states(tracks.x, tracks.P, motion, config.camera_motion_scale)
            if motion is not None and len(tracks):
                tracks.obs_x, tracks.obs_P = warp_states(tracks.obs_x, tracks.obs_P, motion, config.camera_motion_scale)
                tracks.obs_z = warp_measurements(tracks.obs_z, motion, config.camera_motion_scale)
        tracks.stamp = now
        self.history.begin_frame(motion, step)

    def _awake(self, now: float) -> np.ndarray:
        """
        Tracks within ``max_age`` of their last detection.

        The others live on only for the quality-lag grace: evidence for them may be in flight, and only that evidence
        (a late detection at its source stamp) may wake them; the safety stream may not match them.
        """
        # A track that survived the previous frame's deaths may still be matched now (as without a grace).
        return (now - self.tracks.last_measurement) <= (self.config.max_age + 1.5) * self.period

    def _fuse_safety(self, detections: Detections, now: float,
                     low: Detections | None = None) -> tuple[np.ndarray, np.ndarray]:
        """
        Associate this frame's safety detections, update the matched tracks, birth the rest; (updated, born) ids.

        Then ByteTrack's second stage: the awake tracks still unmatched against the low-score candidates (IoU
        ``low_score_iou``); a matched candidate updates its track like a detection, an unmatched one is dropped.
        """
        tracks, config = self.tracks, self.config
        z = boxes_to_measurements(detections.boxes)
        awake = self._awake(now)
        rows, cols = match_tracks(tracks, detections, config, candidates=awake)
        if len(rows):
            self._update_rows(rows, z[cols], detections.scores[cols], detections.class_ids[cols])
        updated = [tracks.ids[rows]]
        if low is not None and len(low) and config.low_score_min < 1.0 and len(tracks):
            low = low.select(low.scores >= config.low_score_min)
            free = awake.copy()
            free[rows] = False
            if len(low) and free.any():
                pool = np.flatnonzero(free)
                r, c = associate(states_to_boxes(tracks.x[pool]), low.boxes.astype(np.float64), config,
                                 match_classes(tracks, config, pool), low.class_ids, second_stage=False,
                                 iou_threshold=config.low_score_iou)
                if len(r):
                    self._update_rows(pool[r], boxes_to_measurements(low.boxes[c]), low.scores[c], low.class_ids[c])
                    updated.append(tracks.ids[pool[r]])
        born = self._birth(detections, z, cols, UPDATED_BY_SAFETY, now, now, scene_start=self.frame_count == 1)
        return np.sort(np.concatenate(updated)), born

    def _update_rows(self, rows: np.ndarray, z: np.ndarray, scores: np.ndarray, classes: np.ndarray) -> None:
        """Apply a safety measurement to each of the live rows at the state stamp (after a gap: OC-SORT re-update)."""
        if self.config.reupdate_after_gap:
            self.history.reupdate_after_gap(rows, z)
        gain = self.tracks.measure(rows, z, 1.0, self.config)
        self.history.note_safety(rows, z, 1.0, gain)
        self.tracks.bookkeep(rows, scores, classes.astype(np.int64), UPDATED_BY_SAFETY, self.tracks.stamp,
                             self.tracks.stamp, self.config, self.period)

    def _birth(self, detections, z, matched_cols, bits, born, now, scene_start=False) -> np.ndarray:
        ids = birth_unmatched(self.tracks, self.history, self.config, self._next_id, detections, z, matched_cols,
                              bits, born, now, scene_start)
        self._next_id += len(ids)
        return ids

    def _birth_late(self, births: LateBirths | None, now: float) -> None:
        """Start tracks from what only the quality stream found (``late_births``), as a late fuse step gives it."""
        if births is not None:
            self._birth(births.detections, births.z, births.known, UPDATED_BY_QUALITY, births.born, now)
