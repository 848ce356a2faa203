"""
The tracker's history of frames and the late update into it (an out-of-sequence measurement update), ROS-free.

In ``history`` mode the tracker keeps ``history_duration`` s of frames, each with every live track's prior and
posterior and the one measurement it absorbed there. A late detection becomes its object's measurement at its source
stamp (it replaces a safety or virtual measurement, or is added where the safety stream missed the object) and the
correction is carried forward through the frames since (the filter re-run, or first order through the stored
gains). :class:`FrameHistory` holds the frames and those steps; the tracker owns one per scene.
"""
from __future__ import annotations

from bisect import bisect_left
from dataclasses import dataclass

import numpy as np

from cadenet_common.camera_motion import compose, fraction, invert
from cadenet_common.detections import Detections
from cadenet_tracker.association import among
from cadenet_tracker.config import STAMP_EPS, TrackerConfig
from cadenet_tracker.kalman import (kalman_predict, kalman_update, measurement_noise, MEASUREMENT_SIZE, NO_MEASUREMENT,
                                    STATE_SIZE)
from cadenet_tracker.projection import frame_step, propagate, warp_measurements, warp_states
from cadenet_tracker.tracks import FramePeriod, TrackTable

# The measurement a track absorbed in a frame of the history (one at most: one measurement per object and frame):
# none, a detection of either stream, or a virtual observation of the re-update after a gap (OC-SORT). A late
# detection replaces a track's safety or virtual measurement of its frame.
MEASURED_NONE, MEASURED_SAFETY, MEASURED_QUALITY, MEASURED_VIRTUAL = 0, 1, 2, 3


@dataclass
class HistoryFrame:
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
    kind: np.ndarray | None = None  # (N,) the measurement absorbed here: one of the MEASURED_* kinds
    z: np.ndarray | None = None  # (N, 4) it
    scale: np.ndarray | None = None  # (N,) its noise scale
    gain: np.ndarray | None = None  # (N, 7, 4) the Kalman gain it was absorbed with (zero: none)
    step: tuple | None = None  # cached linear map from the previous frame (see :func:`frame_step`)


class FrameHistory:
    """
    The kept frames of one scene, and the late update into them, over the tracker's :class:`TrackTable`.

    Every update opens a frame (:meth:`begin_frame`, after the prediction: every track's prior), notes the safety
    measurements absorbed in it (:meth:`note_safety`) and keeps it (:meth:`record`). ``motion`` is the camera
    motion of the frame being updated until it is recorded (the last step of a re-run needs it).
    """

    def __init__(self, config: TrackerConfig, tracks: TrackTable, timing: FramePeriod):
        self.config, self.tracks, self.timing = config, tracks, timing
        self.frames: list[HistoryFrame] = []
        self.motion: np.ndarray | None = None
        self.step: tuple | None = None
        self.begin_frame(None, None)

    def begin_frame(self, motion: np.ndarray | None, step: tuple | None) -> None:
        """Open the frame at the state stamp: the tracks as predicted there are their prior, nothing measured yet."""
        n = len(self.tracks)
        self.motion, self.step = motion, step
        self.prior_x, self.prior_P = self.tracks.x.copy(), self.tracks.P.copy()
        self.frame_kind = np.zeros(n, np.uint8)
        self.frame_z = np.zeros((n, MEASUREMENT_SIZE))
        self.frame_scale = np.ones(n)
        self.frame_gain = np.zeros((n, STATE_SIZE, MEASUREMENT_SIZE))

    def note_safety(self, rows: np.ndarray, z: np.ndarray, noise_scale: float, gain: np.ndarray) -> None:
        """Keep the safety measurements rows absorbed in the open frame (a row born in it has none to keep)."""
        if len(rows) and rows.max() < len(self.frame_kind):
            self.frame_kind[rows], self.frame_z[rows], self.frame_scale[rows] = MEASURED_SAFETY, z, noise_scale
            self.frame_gain[rows] = gain

    def record(self, stamp: float, motion, detections: Detections, safety_ids, born_ids) -> None:
        """Keep this update's frame (and in history mode every track's prior, posterior and measurements)."""
        frame = HistoryFrame(stamp, motion, detections.boxes.astype(np.float64), safety_ids, born_ids, step=self.step)
        if self.config.late_fusion == "history":
            frame.ids = self.tracks.ids.copy()
            frame.x, frame.P = self.tracks.x.copy(), self.tracks.P.copy()
            # The open frame's arrays pass to the kept frame (begin_frame opens new ones); tracks born in this frame
            # are appended after the others: their prior is their birth, they absorbed nothing here.
            born = len(self.tracks.ids) - len(self.frame_kind)
            frame.x_prior, frame.P_prior = self.prior_x, self.prior_P
            frame.kind, frame.z = self.frame_kind, self.frame_z
            frame.scale, frame.gain = self.frame_scale, self.frame_gain
            if born:
                n_old = len(self.prior_x)
                frame.x_prior = np.concatenate([self.prior_x, self.tracks.x[n_old:]])
                frame.P_prior = np.concatenate([self.prior_P, self.tracks.P[n_old:]])
                frame.kind = np.concatenate([self.frame_kind, np.zeros(born, np.uint8)])
                frame.z = np.concatenate([self.frame_z, np.zeros((born, MEASUREMENT_SIZE))])
                frame.scale = np.concatenate([self.frame_scale, np.ones(born)])
                frame.gain = np.concatenate([self.frame_gain, np.zeros((born, STATE_SIZE, MEASUREMENT_SIZE))])
        self.frames.append(frame)
        self.motion = None
        cutoff = stamp - self.config.history_duration
        while self.frames and self.frames[0].stamp < cutoff - STAMP_EPS:
            self.frames.pop(0)

    def frame_index(self, stamp: float) -> tuple[int, bool]:
        """Index of the first kept frame not older than ``stamp``, and whether it is that stamp's."""
        stamps = [f.stamp for f in self.frames]
        i = bisect_left(stamps, stamp - STAMP_EPS)  # (np.searchsorted's answer, without the array)
        return i, i < len(stamps) and abs(stamps[i] - stamp) <= STAMP_EPS

    def motion_since(self, stamp: float) -> np.ndarray | None:
        """Camera motion from the frame at ``stamp`` to the state stamp (None: none known)."""
        i, exact = self.frame_index(stamp)
        if exact:
            i += 1
        total = None
        for frame in self.frames[i:]:
            if frame.motion is not None:
                total = frame.motion if total is None else compose(frame.motion, total)
        return total

    def history_index(self, late_stamp: float) -> int | None:
        """
        Index of the frame at ``late_stamp``.

        Inserts one (predicted from the frame before, with its share of the next frame's camera motion) when the source
        frame was not a safety frame; None when it is older than the history.
        """
        if not self.frames or late_stamp < self.frames[0].stamp - STAMP_EPS:
            return None
        i, exact = self.frame_index(late_stamp)
        if exact:
            return i
        before = self.frames[i - 1]
        x, P = kalman_predict(before.x, before.P, late_stamp - before.stamp, self.config)
        share = None
        if i < len(self.frames) and self.frames[i].motion is not None:
            after = self.frames[i]
            share = fraction(after.motion, (late_stamp - before.stamp) / (after.stamp - before.stamp))
            after.motion = compose(after.motion, invert(share))
            after.step = None
            x, P = warp_states(x, P, share, self.config.camera_motion_scale)
        empty = before.ids[:0]
        n = len(before.ids)
        self.frames.insert(i, HistoryFrame(late_stamp, share, np.zeros((0, 4)), empty, empty, ids=before.ids.copy(),
                                           x_prior=x, P_prior=P, x=x.copy(), P=P.copy(), kind=np.zeros(n, np.uint8),
                                           gain=np.zeros((n, STATE_SIZE, MEASUREMENT_SIZE)),
                                           z=np.zeros((n, MEASUREMENT_SIZE)), scale=np.ones(n)))
        return i

    def _absorb(self, frame: HistoryFrame, rows: np.ndarray, x: np.ndarray, P: np.ndarray):
        """Apply the measurements tracks ``rows`` of a frame absorbed there to their states x, P."""
        kind = frame.kind[rows]
        if not kind.any():
            return x, P
        # Every row at once (no selection): a row without a measurement gets an infinite variance, a zero gain.
        none = kind == MEASURED_NONE
        R = measurement_noise(self.config, x[:, 3], frame.scale[rows])
        R[none] = NO_MEASUREMENT
        x, P, frame.gain[rows] = kalman_update(x, P, np.where(none[:, None], x[:, :4], frame.z[rows]), R, gain=True)
        return x, P

    def refilter(self, index: int, ids: np.ndarray, z: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """
        Put late measurements (ids, z) into frame ``index`` and bring those tracks' filter from there to now.

        Each replaces the track's safety or virtual measurement of that frame, if it has one (the fused array's box is
        the same object in the same frame, seen better; keeping both would absorb that frame twice). Returns which
        replaced a *safety* measurement. A replaced measurement of the same noise only moves the mean: the change
        is carried forward through the gains every later frame absorbed its measurement with (the covariances
        stay); a new one (the safety stream missed the object there) re-runs the filter (:meth:`_rerun`).
        """
        frame = self.frames[index]
        rows = np.searchsorted(frame.ids, ids)
        replaced_safety = frame.kind[rows] == MEASURED_SAFETY
        shifted = (frame.kind[rows] != MEASURED_NONE) & (frame.scale[rows] == scale)
        change = z - frame.z[rows]
        frame.kind[rows], frame.z[rows], frame.scale[rows] = MEASURED_QUALITY, z, scale
        if shifted.any():
            self._shift(index, ids[shifted], change[shifted])
        if not shifted.all():
            added = ~shifted
            live = self.tracks.rows_of(ids[added])
            newer = self.tracks.last_measurement[live] < frame.stamp - STAMP_EPS
            self._rerun(index, ids[added], anchor=(newer, z[added]))
        return replaced_safety

    def _shift(self, index: int, ids: np.ndarray, change: np.ndarray) -> None:
        """
        Carry the change of a measurement's value at frame ``index`` forward to now, through the stored gains.

        x_s moves by K_s dz; every later prior by T dx (T: the frame's linear step) and posterior by (I - K H) T dx.
        Exact for the linear filter with those gains (the covariances do not depend on a measurement's value; they
        do, slightly, on the box height the noise scales with, which is kept).
        """
        frame = self.frames[index]
        rows = np.searchsorted(frame.ids, ids)
        delta = np.einsum("nij,nj->ni", frame.gain[rows], change)
        frame.x[rows] += delta
        stamp = frame.stamp
        for later in self.frames[index + 1:]:
            delta = delta @ self._cached_step(later, later.stamp - stamp)[1]
            stamp = later.stamp
            rows = np.searchsorted(later.ids, ids)
            later.x_prior[rows] += delta
            delta -= np.einsum("nij,nj->ni", later.gain[rows], delta[:, :4])
            later.x[rows] += delta
        if self.tracks.stamp is not None and stamp < self.tracks.stamp - STAMP_EPS:
            delta = delta @ frame_step(self.tracks.stamp - stamp, self.motion, self.config)[1]
        self.tracks.x[self.tracks.rows_of(ids)] += delta

    def _cached_step(self, frame: HistoryFrame, dt: float) -> tuple:
        """Return the frame's linear step from the frame before (``dt`` s earlier), computed once."""
        if frame.step is None or frame.step[-1] is not self.config or abs(frame.step[-2] - dt) > STAMP_EPS:
            frame.step = frame_step(dt, frame.motion, self.config)
        return frame.step

    def _rerun(self, index: int, ids: np.ndarray, anchor=None) -> None:
        """
        Re-run the filter of tracks ``ids`` from their prior at frame ``index`` to the state stamp.

        Forward through every frame's stored measurement, prediction and camera motion: the state on-time delivery
        would have given. ``anchor`` (mask, z): those tracks' re-update anchor becomes z at that frame, moved along.
        """
        frame = self.frames[index]
        rows = np.searchsorted(frame.ids, ids)
        x, P = self._absorb(frame, rows, frame.x_prior[rows], frame.P_prior[rows])
        frame.x[rows], frame.P[rows] = x, P
        if anchor is not None:
            mask, anchor_z = anchor
            anchor_x, anchor_P, anchor_z = x[mask], P[mask], anchor_z[mask]
        moved = None  # camera motion from that frame to now, for the anchor
        stamp = frame.stamp
        for later in self.frames[index + 1:]:
            x, P = propagate(x, P, later.stamp - stamp, self.config, step=self._cached_step(later, later.stamp - stamp))
            if later.motion is not None:
                moved = later.motion if moved is None else compose(later.motion, moved)
            stamp = later.stamp
            rows = np.searchsorted(later.ids, ids)
            later.x_prior[rows], later.P_prior[rows] = x, P
            x, P = self._absorb(later, rows, x, P)
            later.x[rows], later.P[rows] = x, P
        if self.tracks.stamp is not None and stamp < self.tracks.stamp - STAMP_EPS:
            # The current frame is not recorded yet (a re-update during its association): its step and motion.
            x, P = propagate(x, P, self.tracks.stamp - stamp, self.config, self.motion)
            if self.motion is not None:
                moved = self.motion if moved is None else compose(self.motion, moved)
        live = self.tracks.rows_of(ids)
        self.tracks.x[live], self.tracks.P[live] = x, P
        if anchor is not None and mask.any():
            if moved is not None:
                anchor_x, anchor_P = warp_states(anchor_x, anchor_P, moved, self.config.camera_motion_scale)
                anchor_z = warp_measurements(anchor_z, moved, self.config.camera_motion_scale)
            anchored = live[mask]
            self.tracks.obs_x[anchored], self.tracks.obs_P[anchored], self.tracks.obs_z[anchored] = (anchor_x, anchor_P,
                                                                                                     anchor_z)

    def born_into_history(self, ids: np.ndarray, x: np.ndarray, P: np.ndarray, born: float):
        """
        Give tracks born from late detections at ``born`` a place in every kept frame from there on.

        So that later late detections and re-runs find them; returns their state at the state stamp.
        """
        index, _ = self.frame_index(born)
        stamp = born
        for i, frame in enumerate(self.frames[index:]):
            if i or frame.stamp > born + STAMP_EPS:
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
        if stamp < self.tracks.stamp - STAMP_EPS:
            x, P = propagate(x, P, self.tracks.stamp - stamp, self.config, self.motion)
        return x, P

    def _virtual_path_in_history(self, rows: np.ndarray, z: np.ndarray) -> bool:
        """
        Put the virtual path of tracks ``rows`` (re-found with measurements z) into the frames they missed; re-run.

        Returns False (nothing done) when the frames of the gap are not all in the history.
        """
        last = self.tracks.last_measurement[rows]
        if not self.frames or self.frames[0].stamp > float(last.min()) + STAMP_EPS:
            return False
        ids = self.tracks.ids[rows]
        start_z, end_z = self.tracks.obs_z[rows], z
        span = self.tracks.stamp - last
        # Frames of the gap, newest first, so each virtual point is moved back into its frame's coordinates.
        back = None  # camera motion from the frame at hand to the current one
        current = self.motion
        touched = []
        for index in range(len(self.frames) - 1, -1, -1):
            frame = self.frames[index]
            if frame.stamp <= float(last.min()) + STAMP_EPS:
                break
            if current is not None:
                back = current if back is None else compose(back, current)
            current = frame.motion
            inside = (frame.stamp > last + STAMP_EPS) & among(ids, frame.ids)
            if inside.any():
                alpha = (frame.stamp - last[inside]) / span[inside]
                virtual = start_z[inside] + (end_z[inside] - start_z[inside]) * alpha[:, None]
                if back is not None:
                    virtual = warp_measurements(virtual, invert(back), self.config.camera_motion_scale)
                where = np.searchsorted(frame.ids, ids[inside])
                frame.kind[where], frame.z[where], frame.scale[where] = MEASURED_VIRTUAL, virtual, 1.0
                touched.append(index)
        if not touched:
            return False
        self._rerun(min(touched), ids)
        rows = self.tracks.rows_of(ids)
        self.prior_x[rows], self.prior_P[rows] = self.tracks.x[rows], self.tracks.P[rows]
        return True

    def reupdate_after_gap(self, rows: np.ndarray, z: np.ndarray) -> None:
        """
        OC-SORT's observation-centric re-update.

        A track found again after missed frames is re-filtered from its last observation along a straight virtual path
        to the new one (one virtual observation per missed frame), so its velocity is the one the observations imply,
        not what coasting left. The anchor moves with the camera (it is warped with the state), so the path is the
        object's own motion. In history mode the virtual observations are stored in the missed frames, so a late
        detection of one of them replaces its virtual observation and a re-run keeps the rest.
        """
        gap = self.tracks.stamp - self.tracks.last_measurement[rows]
        steps = np.rint(gap / self.timing.value).astype(int)
        gapped = steps >= 2
        if not gapped.any():  # the usual frame: every track found again was seen in the frame before
            return
        for count in np.unique(steps[gapped]):
            sel = np.nonzero(steps == count)[0]
            if self.config.late_fusion == "history" and self._virtual_path_in_history(rows[sel], z[sel]):
                continue
            r = rows[sel]
            x, P = self.tracks.obs_x[r], self.tracks.obs_P[r]
            start, end = self.tracks.obs_z[r], z[sel]
            dt = float(np.mean(gap[sel])) / count
            for step in range(1, count):
                x, P = kalman_predict(x, P, dt, self.config)
                virtual = start + (end - start) * (step / count)
                x, P = kalman_update(x, P, virtual, measurement_noise(self.config, x[:, 3], 1.0))
            self.tracks.x[r], self.tracks.P[r] = kalman_predict(x, P, dt, self.config)
            # The virtual path is part of this frame's prediction: a re-filter from the prior starts after it.
            self.prior_x[r], self.prior_P[r] = self.tracks.x[r], self.tracks.P[r]
