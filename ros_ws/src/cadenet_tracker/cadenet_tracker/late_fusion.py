"""
Late quality detections into the tracks: the ``projection`` and ``history`` modes, corroboration and the quality lag.

:class:`LateFusion` holds those steps; :class:`cadenet_tracker.tracker.TemporalTracker` mixes it in. ROS-free.
"""
from __future__ import annotations

import math

import numpy as np

from cadenet_common.detections import Detections, STREAM_SAFETY
from cadenet_tracker.association import among, associate
from cadenet_tracker.config import MAX_PENDING, SAME_BOX_PX, STAMP_EPS, UPDATED_BY_QUALITY
from cadenet_tracker.kalman import boxes_to_measurements, MIN_ASPECT, paired_iou, states_to_boxes
from cadenet_tracker.projection import warp_measurements


class LateFusion:
    """The late-detection steps of :class:`cadenet_tracker.tracker.TemporalTracker` (a mixin)."""

    # ------------------------------------------------------------------ public API
    def add_late(self, stamp: float, detections: Detections) -> None:
        """
        Buffer quality detections of the frame stamped ``stamp``.

        Fused at the next :meth:`update` whose stamp is not older. ``detections.streams`` says where each box came
        from (STREAM_SAFETY: a safety box republished, never applied again; STREAM_QUALITY / STREAM_FUSED: new
        evidence, at most one measurement per object and stamp).
        """
        self._pending.append((float(stamp), detections))
        if len(self._pending) > MAX_PENDING:
            self._late_dropped += len(self._pending.pop(0)[1])

    def _take_pending(self, now: float):
        older, on_time, future = [], [], []
        scene_start = self._scene_start if self._scene_start is not None else -math.inf
        for late_stamp, late in sorted(self._pending, key=lambda item: item[0]):
            if late_stamp > now + STAMP_EPS:
                future.append((late_stamp, late))
            elif now - late_stamp > self.config.history_duration + STAMP_EPS or late_stamp < scene_start - STAMP_EPS:
                self._late_dropped += len(late)  # too old to be worth fusing, or of an earlier scene
            elif late_stamp >= now - STAMP_EPS:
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
            new &= ~(difference <= SAME_BOX_PX).any(axis=1)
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
        existed = self.born <= late_stamp + STAMP_EPS
        if len(late) == 0 or len(self.ids) == 0:
            self._corroborate(np.flatnonzero(existed), np.zeros(0, np.intp), late_stamp)
            if len(late) == 0 or not self.config.late_births:  # with no track, a late box can only start one
                return
        if not new.any():
            return
        dt = self.stamp - late_stamp
        z = boxes_to_measurements(late.boxes)
        motion = self._motion_since(late_stamp) if dt > STAMP_EPS else None
        if motion is not None:
            z = warp_measurements(z, motion, self.config.camera_motion_scale)
        cols = np.zeros(0, np.intp)
        if len(self.ids):
            # Projected measurement of detection j under track i's rates: (N_tracks, N_dets, 4).
            projected = np.broadcast_to(z[None, :, :], (len(self.ids), len(z), 4)).copy()
            if dt > STAMP_EPS:
                projected[:, :, :3] += self.x[:, None, 4:7] * dt
                projected[:, :, 2] = np.maximum(projected[:, :, 2], MIN_ASPECT)
            projected_boxes = states_to_boxes(projected.reshape(-1, 4)).reshape(len(self.ids), len(z), 4)
            iou = paired_iou(states_to_boxes(self.x)[:, None, :], projected_boxes)
            rows, cols = self._match(late, projected_boxes, iou)
            take = new[cols]
            if new.any():
                self._corroborate(np.flatnonzero(existed), rows[take], late_stamp)
            if frame is not None:
                take &= ~among(self.ids[rows], frame.safety_ids) & ~among(self.ids[rows], frame.born_ids)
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
        record_rows = np.flatnonzero(among(frame.ids, self.ids))  # tracks that died since cannot take it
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
        take = new[cols] & ~among(ids, frame.born_ids)  # a track born from that frame's safety box has no prior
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
        missed &= self.last_quality < late_stamp - STAMP_EPS
        self.quality_misses[missed] += 1
        fresh = seen[self.last_quality[seen] < late_stamp + STAMP_EPS]
        self.quality_misses[fresh] = 0
        self.last_quality[fresh] = late_stamp

    def _quality_live(self, now: float) -> bool:
        """Whether quality arrays are being fused (one was taken within the history duration)."""
        return (self.config.late_fusion != "ignore" and self._quality_seen is not None
                and now - self._quality_seen <= max(self.config.history_duration, 2 * self.period))

    def _lag_allowance(self, now: float) -> float:
        """Extra time without detections a track is granted while the quality stream is live: its lag."""
        return self._quality_lag if self.config.late_grace and self._quality_live(now) else 0.0
