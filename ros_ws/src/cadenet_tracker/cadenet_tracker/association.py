"""Association of detections with tracks: Hungarian assignment on 1 - IoU under a gate, index helpers; ROS-free."""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from cadenet_common.detections import Detections, iou_matrix
from cadenet_tracker.config import TrackerConfig
from cadenet_tracker.kalman import boxes_to_measurements, paired_iou, states_to_boxes


def assign(cost: np.ndarray, feasible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian assignment on ``cost`` restricted to ``feasible`` pairs; returns (rows, cols)."""
    if cost.size == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    rows, cols = np.nonzero(feasible)
    if len(rows) == 0:
        return rows, cols
    # Shortcut as SORT: when every row and column has at most one feasible pair, that is the answer (as many pairs
    # as rows with one, and as columns with one).
    if len(rows) == np.count_nonzero(feasible.any(axis=1)) == np.count_nonzero(feasible.any(axis=0)):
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
    if iou is None:
        iou = iou_matrix(track_boxes, det_boxes) if det_boxes.ndim == 2 else paired_iou(track_boxes[:, None], det_boxes)
    gate = config.iou_threshold if iou_threshold is None else iou_threshold
    feasible = (iou >= gate) & (iou > 0)
    allowed = None  # every pair may match, unless class-aware
    if config.class_aware and track_classes is not None and det_classes is not None:
        allowed = track_classes[:, None] == det_classes[None, :]
        feasible &= allowed
    rows, cols = assign(1.0 - iou, feasible)
    if second_stage and config.second_stage_distance > 0 and len(rows) < min(n_t, n_d):
        free_t = unmatched_indices(n_t, rows)
        free_d = unmatched_indices(n_d, cols)
        tz = boxes_to_measurements(track_boxes[free_t])
        if det_boxes.ndim == 3:
            pairs = det_boxes[free_t][:, free_d]
        else:
            pairs = np.broadcast_to(det_boxes[free_d], (len(free_t), len(free_d), 4))
        dz = boxes_to_measurements(pairs.reshape(-1, 4)).reshape(len(free_t), len(free_d), 4)
        distance = np.hypot(tz[:, None, 0] - dz[..., 0], tz[:, None, 1] - dz[..., 1]) / tz[:, None, 3]
        height_ratio = dz[..., 3] / tz[:, None, 3]
        # Leftovers close in centre and similar in height: a fast or jittery box whose IoU fell short.
        feasible = (distance < config.second_stage_distance) & (height_ratio > 0.67) & (height_ratio < 1.5)
        if allowed is not None:
            feasible &= allowed[np.ix_(free_t, free_d)]
        r2, c2 = assign(distance, feasible)
        rows = np.concatenate([rows, free_t[r2]])
        cols = np.concatenate([cols, free_d[c2]])
    return rows, cols


def match_tracks(tracks, detections: Detections, config: TrackerConfig, det_boxes: np.ndarray | None = None,
                 iou: np.ndarray | None = None, candidates: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Associate detections with the live tracks of a :class:`cadenet_tracker.tracks.TrackTable` at its stamp.

    ``candidates``: a mask of the tracks that may take one; ``det_boxes`` / ``iou``: per-track boxes and their IoU
    (the projection mode), as :func:`associate` takes them.
    """
    if len(tracks) == 0 or len(detections) == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    det_boxes = detections.boxes.astype(np.float64) if det_boxes is None else det_boxes
    if candidates is not None and not candidates.all():
        pool = np.flatnonzero(candidates)
        rows, cols = associate(states_to_boxes(tracks.x[pool]), det_boxes[pool] if det_boxes.ndim == 3 else det_boxes,
                               config, match_classes(tracks, config, pool), detections.class_ids,
                               None if iou is None else iou[pool])
        return pool[rows], cols
    return associate(states_to_boxes(tracks.x), det_boxes, config, match_classes(tracks, config), detections.class_ids,
                     iou)


def match_classes(tracks, config: TrackerConfig, rows: np.ndarray | None = None) -> np.ndarray | None:
    """Return the classes of the table's tracks (``rows`` of them) a class-aware match compares; None if not."""
    if not config.class_aware:
        return None
    classes = tracks.classes(config.class_policy)
    return classes if rows is None else classes[rows]


def among(needles: np.ndarray, haystack: np.ndarray) -> np.ndarray:
    """Return which of ``needles`` are in ``haystack`` (ascending, unique): np.isin by binary search."""
    if len(haystack) == 0:
        return np.zeros(len(needles), bool)
    where = np.minimum(np.searchsorted(haystack, needles), len(haystack) - 1)
    return haystack[where] == needles


def unmatched_indices(count: int, matched: np.ndarray) -> np.ndarray:
    """Return the indices 0..count-1 not in ``matched``."""
    free = np.ones(count, bool)
    free[matched] = False
    return np.flatnonzero(free)
