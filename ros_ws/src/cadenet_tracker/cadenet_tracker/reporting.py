"""What the tracker reports: deaths, the reporting rules, and :class:`TrackSet`, one update's output; ROS-free."""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from cadenet_tracker.config import STAMP_EPS, TrackerConfig
from cadenet_tracker.kalman import MIN_HEIGHT, states_to_boxes
from cadenet_tracker.late_fusion import LateFusion
from cadenet_tracker.tracks import TrackTable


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


def inside_frame(boxes: np.ndarray, image_size, min_visible: float) -> tuple[np.ndarray, np.ndarray]:
    """Return ``boxes`` (xyxy px) cut to a (width, height) frame, and which keep ``min_visible`` of their area in it."""
    width, height = image_size
    cut = boxes.copy()
    cut[:, [0, 2]] = np.clip(boxes[:, [0, 2]], 0.0, float(width))
    cut[:, [1, 3]] = np.clip(boxes[:, [1, 3]], 0.0, float(height))
    area = np.maximum(boxes[:, 2] - boxes[:, 0], 0.0) * np.maximum(boxes[:, 3] - boxes[:, 1], 0.0)
    kept = np.maximum(cut[:, 2] - cut[:, 0], 0.0) * np.maximum(cut[:, 3] - cut[:, 1], 0.0)
    return cut, (area > 0) & (kept >= min_visible * area)


def deaths(tracks: TrackTable, now: float, config: TrackerConfig, period: float, fusion: LateFusion) -> None:
    """End the tracks without a detection for ``max_age`` frames (and the quality lag's grace), and tentative misses."""
    if len(tracks.ids) == 0:
        return
    limit = (config.max_age + 0.5) * period + fusion.lag_allowance(now)
    tentative_missed = (tracks.hits < config.min_hits) & (tracks.cycle_bits == 0)
    alive = ((now - tracks.last_measurement) <= limit) & ~tentative_missed
    tracks.updated_by = np.where(tracks.cycle_bits != 0, tracks.cycle_bits, tracks.updated_by)
    if not alive.all():
        tracks.keep(alive)


def report(tracks: TrackTable, now: float, config: TrackerConfig, period: float, fusion: LateFusion,
           frame_count: int, invalid: int, was_reset: bool, new_scene: bool, image_size=None) -> TrackSet:
    """Return the tracks the reporting rules show at ``now``, with the late stream's counts since the last report."""
    if config.confirmation == "streak":
        confirmed = (tracks.streak >= config.report_min_hits) | (frame_count <= config.report_min_hits)
    else:
        confirmed = tracks.hits >= config.report_min_hits
    confirmed |= tracks.announced
    since = now - tracks.last_measurement
    coast = (config.report_max_coast + 0.5) * period
    lagged = since <= coast + fusion.lag_allowance(now)  # the newest evidence may be a quality box, lag s old
    within = since <= coast
    show = confirmed & (tracks.hits >= config.min_hits) & lagged
    updated = since <= 0.5 * period
    visible = np.ones(len(tracks.ids), bool)
    if config.report_max_uncertainty > 0:
        # A coasting prediction is worth reporting only while it is likely to still overlap the object ...
        spread = np.sqrt(tracks.P[:, 0, 0] + tracks.P[:, 1, 1]) / np.maximum(tracks.x[:, 3], MIN_HEIGHT)
        visible = updated | (spread <= config.report_max_uncertainty)
    if fusion.quality_live(now):
        # ... and the late stream says whether the object is there: the quality detector looks again at every
        # frame it takes. A track it saw in its newest frame is reported while coasting (up to
        # report_max_coast); one it missed in more than coast_max_quality_misses of its newest frames only
        # while the safety stream updates it; one it missed in report_max_quality_misses in a row not at all.
        seen = (tracks.quality_misses == 0) & np.isfinite(tracks.last_quality)
        if config.report_quality_confirmed:
            # seen in its newest frame: the object is there, whether that was a coasting frame or its lag ago
            visible |= seen & (within | (lagged & (tracks.last_quality >= tracks.last_measurement - STAMP_EPS)))
        visible &= updated | (tracks.quality_misses <= config.coast_max_quality_misses)
        if config.report_max_quality_misses > 0:
            visible &= (tracks.quality_misses < config.report_max_quality_misses) | ~tracks.quality_contradicted
    show &= visible
    rows = np.nonzero(show)[0]
    boxes = states_to_boxes(tracks.x[rows]) if len(rows) else np.zeros((0, 4))
    if image_size is not None and min(image_size) > 0 and config.report_min_visible > 0 and len(rows):
        # a prediction (no detection at this stamp) that has left the view is no detection in it; a box updated
        # at this stamp is what a detector saw there, as it saw it
        cut, inside = inside_frame(boxes, image_size, config.report_min_visible)
        predicted = ~updated[rows]
        keep = ~predicted | inside
        rows, boxes = rows[keep], np.where(predicted[:, None], cut, boxes)[keep]
    lags, dropped, known = fusion.take_counts()  # counted from one report to the next (add may drop in between)
    return TrackSet(
        ids=tracks.ids[rows].copy(), boxes=boxes,
        velocities=tracks.x[rows, 4:6].copy(), confidences=np.minimum(np.maximum(tracks.confidence[rows], 0.0), 1.0),
        class_ids=tracks.classes(config.class_policy)[rows].copy(), ages=now - tracks.born[rows],
        hits=tracks.hits[rows].copy(),
        time_since_update=since[rows], updated_by=tracks.updated_by[rows].copy(), stamp=now,
        late_fused=len(lags), mean_late_lag=math.fsum(lags) / len(lags) if lags else 0.0,
        late_dropped=dropped, late_known=known, invalid_detections=invalid, reset=was_reset,
        new_scene=new_scene)
