"""
Late quality detections into the tracks: the ``projection`` and ``history`` modes, corroboration and the quality lag.

:class:`LateFusion` holds the waiting arrays and those steps, over the tracker's :class:`TrackTable` and
:class:`FrameHistory`; the tracker owns one per scene. ROS-free.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from cadenet_common.detections import Detections, STREAM_SAFETY
from cadenet_tracker.association import among, associate, match_classes, match_tracks
from cadenet_tracker.config import MAX_PENDING, SAME_BOX_PX, STAMP_EPS, TrackerConfig, UPDATED_BY_QUALITY
from cadenet_tracker.history import FrameHistory
from cadenet_tracker.kalman import boxes_to_measurements, MIN_ASPECT, paired_iou, states_to_boxes
from cadenet_tracker.projection import warp_measurements
from cadenet_tracker.tracks import FramePeriod, TrackTable, usable_detections


@dataclass
class LateBirths:
    """The boxes of a late array that may start tracks: none of ``known`` (matched, or the safety stream's own)."""

    detections: Detections
    z: np.ndarray  # their measurements, at ``born`` (projection mode: moved to the state stamp)
    known: np.ndarray  # indices of the boxes that may not
    born: float  # the stamp the new tracks are born at


def quality_confirmed(late: Detections) -> np.ndarray:
    """
    Return which boxes of a fused array the quality stream supported: found (STREAM_QUALITY) or fused (STREAM_FUSED).

    By the fusion's contract (:mod:`cadenet_quality.fusion`) STREAM_SAFETY marks a safety box republished unchanged,
    no quality view behind it. A fused box may still equal its safety box: where the quality stream re-detects the
    frame as the safety stream did (the same detector on the frame unchanged, snow's routing), the fusion's mean of
    equal boxes is that box. Such a box has nothing new to measure (:meth:`LateFusion.new_evidence`), but it says the
    object is there: it corroborates its track, and counting it as a quality miss would end the reports of objects
    only the full frame sees (large ones, cut by every tile).
    """
    return late.streams != STREAM_SAFETY


def known_boxes(matched: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Return the indices (ascending) of a late array's boxes that may not start a track: matched, or nothing new."""
    known = ~new
    known[matched] = True
    return np.flatnonzero(known)


class LateFusion:
    """
    The late quality arrays of one scene: waiting (``pending``), fused into the :class:`TrackTable`, and counted.

    It keeps the quality stream's timing (its lag and when it was last seen, for the death grace and the reporting
    rules) and the counts one report gives (``take_counts``). Births from late boxes are the processor's: the fuse
    steps return the boxes that may start a track (:class:`LateBirths`).
    """

    def __init__(self, config: TrackerConfig, tracks: TrackTable, history: FrameHistory, timing: FramePeriod):
        self.config, self.tracks, self.history, self.timing = config, tracks, history, timing
        self.pending: list[tuple[float, Detections]] = []
        self.late_lags: list[float] = []
        self.late_dropped = 0
        self.late_known = 0
        self.quality_lag = 0.0
        self.quality_seen: float | None = None
        self.quality_newest = -math.inf  # source stamp of the newest quality array taken

    def add(self, stamp: float, detections: Detections) -> None:
        """Buffer quality detections of the frame stamped ``stamp`` (the oldest dropped beyond ``MAX_PENDING``)."""
        self.pending.append((float(stamp), detections))
        if len(self.pending) > MAX_PENDING:
            self.late_dropped += len(self.pending.pop(0)[1])

    def take_counts(self) -> tuple[list[float], int, int]:
        """Return (lags of the late detections fused, dropped, known) since the last report, and start counting anew."""
        counts = (self.late_lags, self.late_dropped, self.late_known)
        self.late_lags, self.late_dropped, self.late_known = [], 0, 0
        return counts

    def take_pending(self, now: float, scene_start: float | None):
        """
        Return the pending arrays to fuse at ``now``: (older ones, on-time ones, invalid boxes among them).

        Arrays stamped after ``now`` wait; those older than the history or of an earlier scene are dropped.
        """
        older, on_time, future = [], [], []
        invalid = 0
        scene_start = scene_start if scene_start is not None else -math.inf
        for late_stamp, late in sorted(self.pending, key=lambda item: item[0]):
            if late_stamp > now + STAMP_EPS:
                future.append((late_stamp, late))
            elif now - late_stamp > self.config.history_duration + STAMP_EPS or late_stamp < scene_start - STAMP_EPS:
                self.late_dropped += len(late)  # too old to be worth fusing, or of an earlier scene
            else:
                late, bad = usable_detections(late, self.config.min_score)
                invalid += bad
                if late_stamp >= now - STAMP_EPS:
                    on_time.append((now, late))
                else:
                    older.append((late_stamp, late))
        self.pending = future
        for late_stamp, _ in older + on_time:
            self.quality_newest = max(self.quality_newest, late_stamp)
            # The quality stream's lag, for the death grace: a running mean of the newest lags.
            lag = now - late_stamp
            self.quality_lag = lag if self.quality_seen is None else 0.8 * self.quality_lag + 0.2 * lag
            self.quality_seen = now
        return older, on_time, invalid

    def new_evidence(self, late: Detections, safety_boxes: np.ndarray) -> np.ndarray:
        """
        Return which late detections carry something the safety stream did not already give.

        A box labelled STREAM_SAFETY, or equal to a safety detection of its stamp (whatever its label), is one the
        tracker applied on time: it still takes part in the association (it is that object's box) but never
        updates a track again.
        """
        new = quality_confirmed(late)  # only a box the quality stream supported can be new
        if new.any() and len(safety_boxes):
            difference = np.subtract(late.boxes[:, None, :], safety_boxes[None, :, :], dtype=np.float64)
            np.abs(difference, out=difference)
            # the largest of the four coordinates' differences, slice by slice (half the time of a max over the
            # short last axis)
            largest = np.maximum(difference[..., 0], difference[..., 1])
            np.maximum(largest, difference[..., 2], out=largest)
            np.maximum(largest, difference[..., 3], out=largest)
            new &= ~(largest <= SAME_BOX_PX).any(axis=1)
        self.late_known += int(np.count_nonzero(~new))
        return new

    def note_late(self, late_stamp: float, count: int, now: float) -> None:
        self.late_lags.extend([now - late_stamp] * count)

    def fuse_projected(self, late_stamp: float, late: Detections, now: float) -> LateBirths | None:
        """
        Apply the paper's injection.

        Each late detection moved ``stamp - late_stamp`` forward with the camera's motion since and each candidate
        track's rates, matched against the tracks at the state stamp, and used as a measurement there (``now`` is
        only for the lag statistics). A track the safety stream updated at ``late_stamp`` does not take it (the
        projection cannot replace that measurement, and adding it would count the object twice).
        """
        i, exact = self.history.frame_index(late_stamp)
        frame = self.history.frames[i] if exact else None
        new = self.new_evidence(late, frame.safety_boxes if frame else np.zeros((0, 4)))
        existed = self.tracks.born <= late_stamp + STAMP_EPS
        measured = None if frame is None else self.measured_at(frame)
        if len(late) == 0 or len(self.tracks.ids) == 0:
            self.corroborate(np.flatnonzero(existed), np.zeros(0, np.intp), late_stamp, measured)
            if len(late) == 0 or not self.config.late_births:  # with no track, a late box can only start one
                return
        confirmed = quality_confirmed(late)
        if not confirmed.any():
            return  # every box a safety box republished unchanged: no evidence either way
        dt = self.tracks.stamp - late_stamp
        z = boxes_to_measurements(late.boxes)
        motion = self.history.motion_since(late_stamp) if dt > STAMP_EPS else None
        if motion is not None:
            z = warp_measurements(z, motion, self.config.camera_motion_scale)
        cols = np.zeros(0, np.intp)
        if len(self.tracks.ids):
            # Projected measurement of detection j under track i's rates: (N_tracks, N_dets, 4).
            projected = np.broadcast_to(z[None, :, :], (len(self.tracks.ids), len(z), 4)).copy()
            if dt > STAMP_EPS:
                projected[:, :, :3] += self.tracks.x[:, None, 4:7] * dt
                projected[:, :, 2] = np.maximum(projected[:, :, 2], MIN_ASPECT)
            projected_boxes = states_to_boxes(projected.reshape(-1, 4)).reshape(len(self.tracks.ids), len(z), 4)
            iou = paired_iou(states_to_boxes(self.tracks.x)[:, None, :], projected_boxes)
            rows, cols = match_tracks(self.tracks, late, self.config, projected_boxes, iou)
            take = new[cols]
            self.corroborate(np.flatnonzero(existed), rows[confirmed[cols]], late_stamp, measured)
            if measured is not None:
                take &= ~measured[rows]
            if take.any():
                r, c = rows[take], cols[take]
                self.tracks.measure(r, projected[r, c], self.config.quality_noise_scale, self.config)
                self.tracks.bookkeep(r, late.scores[c], late.class_ids[c].astype(np.int64), UPDATED_BY_QUALITY,
                                     self.tracks.stamp, now, self.config, self.timing.value)
                self.note_late(late_stamp, len(r), now)
        if self.config.late_births:
            return LateBirths(late, z, known_boxes(cols, new), self.tracks.stamp)
        return None

    def fuse_at_history(self, late_stamp: float, late: Detections, now: float) -> LateBirths | None:
        """
        Out-of-sequence update.

        Associate with the tracks as they were at ``late_stamp``, and use each new box there as that object's
        measurement: it replaces the track's safety measurement of that stamp (the fused array's box is the
        quality stream's better view of the same object in the same frame; adding it would absorb that frame
        twice) or is added where the safety stream missed it. Then re-run the filter forward through every stored
        measurement and camera motion to the state stamp.
        """
        index = self.history.history_index(late_stamp)
        if index is None:
            self.late_dropped += len(late)
            return
        frame = self.history.frames[index]
        new = self.new_evidence(late, frame.safety_boxes)
        record_rows = np.flatnonzero(among(frame.ids, self.tracks.ids))  # tracks that died since cannot take it
        live_rows = self.tracks.rows_of(frame.ids[record_rows])
        measured = self.measured_at(frame)
        if len(late) == 0 or len(record_rows) == 0:
            self.corroborate(live_rows, np.zeros(0, np.intp), late_stamp, measured)
            if len(late) == 0 or not self.config.late_births:  # with no track, a late box can only start one
                return
        confirmed = quality_confirmed(late)
        if not confirmed.any():
            return  # every box a safety box republished unchanged: no evidence either way
        rows = cols = np.zeros(0, np.intp)
        if len(record_rows):
            # IoU only: at its own stamp a track sits on its object's safety box, which that object's late box
            # overlaps; the centre-distance stage (for a prediction that fell short) would only pair it with another
            # object's box.
            rows, cols = associate(states_to_boxes(frame.x[record_rows]), late.boxes.astype(np.float64),
                                   self.config, match_classes(self.tracks, self.config, live_rows),
                                   late.class_ids, second_stage=False)
        ids = frame.ids[record_rows[rows]]
        self.corroborate(live_rows, live_rows[rows[confirmed[cols]]], late_stamp, measured)
        take = new[cols] & ~among(ids, frame.born_ids)  # a track born from that frame's safety box has no prior
        z = boxes_to_measurements(late.boxes)
        if take.any():
            ids, taken = ids[take], cols[take]
            replaced = self.history.refilter(index, ids, z[taken], np.full(len(ids), self.config.quality_noise_scale))
            self.tracks.bookkeep(self.tracks.rows_of(ids), late.scores[taken], late.class_ids[taken].astype(np.int64),
                                 UPDATED_BY_QUALITY, late_stamp, now, self.config, self.timing.value, counted=~replaced)
            self.note_late(late_stamp, len(ids), now)
        if self.config.late_births:
            return LateBirths(late, z, known_boxes(cols, new), late_stamp)
        return None

    def measured_at(self, frame) -> np.ndarray:
        """Return which live tracks (a mask over the rows) the safety stream detected in a kept frame (or were born)."""
        return among(self.tracks.ids, frame.safety_ids) | among(self.tracks.ids, frame.born_ids)

    def corroborate(self, existing: np.ndarray, seen: np.ndarray, late_stamp: float,
                    measured: np.ndarray | None = None) -> None:
        """
        Count, per live track (rows), the quality frames in a row that did not corroborate it.

        ``existing``: the rows that existed at ``late_stamp``; ``seen``: those matched there by a box the quality stream
        confirmed (:func:`quality_confirmed`: found or fused, even where the fused box equals the safety box; a safety
        box republished unchanged is not: no quality view supported it). An array that is all republished safety
        boxes says nothing (the quality node may have kept the original frame): callers skip it. ``measured``: which
        rows the safety stream detected at ``late_stamp`` (:meth:`measured_at`; None: unknown, taken as all), so a miss
        says whether it contradicted the safety stream (``quality_contradicted``).
        """
        missed = np.zeros(len(self.tracks.ids), bool)
        missed[existing] = True
        missed[seen] = False
        missed &= self.tracks.last_quality < late_stamp - STAMP_EPS
        self.tracks.quality_misses[missed] += 1
        # Where the safety stream missed the object too, the quality stream's miss contradicts nothing: the object
        # was hidden then, and a safety detection since says it is back (the suppression waits for a contradiction).
        self.tracks.quality_contradicted[missed] = True if measured is None else measured[missed]
        fresh = seen[self.tracks.last_quality[seen] < late_stamp + STAMP_EPS]
        self.tracks.quality_misses[fresh] = 0
        self.tracks.quality_contradicted[fresh] = False
        self.tracks.last_quality[fresh] = late_stamp

    def quality_live(self, now: float) -> bool:
        """Whether quality arrays are being fused (one was taken within the history duration)."""
        return (self.config.late_fusion != "ignore" and self.quality_seen is not None
                and now - self.quality_seen <= max(self.config.history_duration, 2 * self.timing.value))

    def lag_allowance(self, now: float) -> float:
        """Extra time without detections a track is granted while the quality stream is live: its lag."""
        return self.quality_lag if self.config.late_grace and self.quality_live(now) else 0.0
