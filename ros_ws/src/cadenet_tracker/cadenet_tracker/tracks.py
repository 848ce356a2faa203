"""
The live tracks as one table of parallel arrays, and the stream's frame period; ROS-free.

:class:`TrackTable` is the state every part of the tracker works on (the processor, the history, the late fusion,
the reporting): row i is track ``ids[i]``, rows in ascending id order (births append increasing ids), every array at
``stamp``. Its own operations are the ones on rows: keep, append, find, and a measurement's bookkeeping.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from cadenet_common.detections import Detections
from cadenet_tracker.config import TrackerConfig, UPDATED_BY_SAFETY
from cadenet_tracker.kalman import kalman_update, measurement_noise, MEASUREMENT_SIZE, STATE_SIZE

# Per-track arrays, one row per live track. ``x``/``P`` the Kalman state at ``stamp``; ``obs_x``/``obs_P``/``obs_z``
# the posterior and measurement at the last observation (for the re-update after a gap); ``last_measurement`` the
# newest stamp of any associated detection; ``cycle_bits`` the streams fused in the running update; ``announced``
# tracks reported from birth (a scene's first frame, a late birth); ``quality_contradicted`` whether the newest quality
# frame that missed the track missed it where the safety stream detected it.
PER_TRACK = ("ids", "x", "P", "born", "last_measurement", "last_quality", "quality_misses", "quality_contradicted",
             "last_frame_hit", "hits", "streak", "confidence", "last_class", "votes", "updated_by", "cycle_bits",
             "announced", "obs_x", "obs_P", "obs_z")
_SHAPES = {"x": (STATE_SIZE,), "P": (STATE_SIZE, STATE_SIZE), "votes": (1,), "obs_x": (STATE_SIZE,),
           "obs_P": (STATE_SIZE, STATE_SIZE), "obs_z": (MEASUREMENT_SIZE,)}
_TYPES = {"ids": np.int64, "hits": np.int64, "streak": np.int64, "last_class": np.int64, "quality_misses": np.int64,
          "quality_contradicted": bool, "votes": np.int64, "updated_by": np.uint8, "cycle_bits": np.uint8,
          "announced": bool}


def usable_detections(detections: Detections | None, min_score: float) -> tuple[Detections, int]:
    """Return the boxes the tracker may use (finite, non-empty, a class id, from ``min_score``); count the invalid."""
    if detections is None or len(detections) == 0:
        return Detections.empty(), 0
    b, scores = detections.boxes, detections.scores
    valid = (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1]) & (detections.class_ids >= 0)
    if not (np.isfinite(b).all() and np.isfinite(scores).all()):  # (the usual array: one test of all its numbers)
        valid &= np.isfinite(b).all(axis=1) & np.isfinite(scores)
    ok = valid & (scores >= min_score)
    return (detections if ok.all() else detections.select(ok)), int(np.count_nonzero(~valid))


class FramePeriod:
    """The stream's nominal frame period in s: configured, or the median of the last 30 stamp differences."""

    def __init__(self, configured: float = 0.0):
        self.configured = configured
        self._dts: deque = deque(maxlen=30)
        self._median = 1.0 / 30.0  # until stamps have been seen

    @property
    def value(self) -> float:
        return self.configured if self.configured > 0 else self._median

    def observe(self, dt: float, eps: float) -> None:
        """Take one stamp difference (s) into the median."""
        self._dts.append(dt)
        if abs(dt - self._median) > eps or len(self._dts) < 3:  # a regular stream: no change
            self._median = float(np.median(self._dts))


class TrackTable:
    """The live tracks' arrays (see ``PER_TRACK``) at ``stamp`` (None before the first update)."""

    def __init__(self):
        for name in PER_TRACK:
            setattr(self, name, np.zeros((0,) + _SHAPES.get(name, ()), _TYPES.get(name, np.float64)))
        self.stamp: float | None = None

    def __len__(self) -> int:
        return len(self.ids)

    def keep(self, mask: np.ndarray) -> None:
        for name in PER_TRACK:
            setattr(self, name, getattr(self, name)[mask])

    def append(self, **rows) -> None:
        """Append new tracks (every ``PER_TRACK`` array given, ids above every live one)."""
        for name in PER_TRACK:
            setattr(self, name, np.concatenate([getattr(self, name), rows[name].astype(getattr(self, name).dtype)]))

    def rows_of(self, ids: np.ndarray) -> np.ndarray:
        """Row of each id in the live arrays (ids ascending)."""
        return np.searchsorted(self.ids, ids)

    def ensure_class_columns(self, classes: np.ndarray) -> None:
        if classes.size and classes.max() >= self.votes.shape[1]:
            grown = np.zeros((len(self.ids), int(classes.max()) + 1), np.int64)
            grown[:, :self.votes.shape[1]] = self.votes
            self.votes = grown

    def classes(self, policy: str) -> np.ndarray:
        """Each track's class: its last detection's (``last``) or its most voted."""
        if policy == "last" or len(self.ids) == 0:
            return self.last_class
        return np.argmax(self.votes, axis=1)

    def measure(self, rows: np.ndarray, z: np.ndarray, noise_scale: float, config: TrackerConfig) -> np.ndarray:
        """Kalman update of ``rows`` with measurements z at ``stamp``; they become the rows' last observation."""
        x, P = self.x[rows], self.P[rows]
        x, P, gain = kalman_update(x, P, z, measurement_noise(config, x[:, 3], noise_scale), gain=True)
        self.x[rows], self.P[rows] = x, P
        self.obs_x[rows], self.obs_P[rows], self.obs_z[rows] = x, P, z
        return gain

    def bookkeep(self, rows, scores, classes, bits, measurement_stamp, now, config: TrackerConfig, period: float,
                 counted=None) -> None:
        """
        Hits, streak, confidence, class votes and stream bits of the updated rows (``counted``: new hits).

        ``rows`` are distinct (one measurement per track and update).
        """
        alpha = config.confidence_alpha
        smoothed = alpha * scores + (1.0 - alpha) * self.confidence[rows]
        if counted is None:  # every row a new hit
            self.confidence[rows] = smoothed
            self.hits[rows] += 1
            voted, voted_classes = rows, classes
        else:
            self.confidence[rows] = np.where(counted, smoothed, self.confidence[rows])
            self.hits[rows] += counted
            voted, voted_classes = rows[counted], classes[counted]
        if bits == UPDATED_BY_SAFETY:
            # SORT's hit streak: consecutive frames with a detection; a missed frame restarts it.
            fresh = (now - self.last_frame_hit[rows]) > 1.5 * period
            self.streak[rows] = np.where(fresh, 1, self.streak[rows] + 1)
            self.last_frame_hit[rows] = now
        self.last_measurement[rows] = np.maximum(self.last_measurement[rows], measurement_stamp)
        self.last_class[rows] = classes
        self.ensure_class_columns(classes)
        self.votes[voted, voted_classes] += 1  # distinct rows: one vote each (no np.add.at needed)
        self.cycle_bits[rows] |= np.uint8(bits)
