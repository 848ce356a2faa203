"""
Births: new tracks from the detections no track took, on time or late; ROS-free.

A safety detection starts a track from ``birth_min_score`` (reported once confirmed, or at once in a scene's first
frame from ``scene_start_min_score``); a late quality-only box from ``late_birth_min_score``, at its source stamp,
reported at once, unless a track the safety stream started since already holds the object.
"""
from __future__ import annotations

import math

import numpy as np

from cadenet_common.detections import Detections, iou_matrix
from cadenet_tracker.association import unmatched_indices
from cadenet_tracker.config import STAMP_EPS, TrackerConfig, UPDATED_BY_QUALITY, UPDATED_BY_SAFETY
from cadenet_tracker.history import FrameHistory
from cadenet_tracker.kalman import initial_state, kalman_predict, states_to_boxes
from cadenet_tracker.projection import warp_measurements, warp_states
from cadenet_tracker.tracks import TrackTable


def birth_unmatched(tracks: TrackTable, history: FrameHistory, config: TrackerConfig, next_id: int,
                    detections: Detections, z: np.ndarray, matched_cols: np.ndarray, bits: int, born: float, now: float,
                    scene_start: bool = False) -> np.ndarray:
    """
    Start tracks, with ids from ``next_id`` on, from the unmatched detections that score enough; return their ids.

    ``bits`` says which stream found them; ``born`` is their stamp (a late array's: the track is brought forward to
    the state stamp through the prediction and the camera motion since, in history mode through every kept frame).
    """
    unmatched = unmatched_indices(len(detections), matched_cols)
    threshold, announce = config.birth_min_score, math.inf
    if bits == UPDATED_BY_QUALITY:
        # The quality stream looked at that frame again and found an object no track holds: reported at once (its
        # arrays come a few frames apart; waiting for report_min_hits of them would report it seconds late).
        threshold = announce = config.late_birth_min_score
    elif scene_start:
        # A scene's first frame has no past to confirm anything: confident detections are reported at once.
        announce = config.scene_start_min_score
        threshold = min(threshold, announce)
    unmatched = unmatched[detections.scores[unmatched] >= threshold]
    n = len(unmatched)
    if n == 0:
        return np.zeros(0, np.int64)
    z, scores = z[unmatched], detections.scores[unmatched].astype(np.float64)
    classes = detections.class_ids[unmatched].astype(np.int64)
    x, P = initial_state(config, z)
    late = born < tracks.stamp - STAMP_EPS
    motion = history.motion_since(born) if late else None  # camera motion from the birth frame to now
    if bits == UPDATED_BY_QUALITY and len(tracks.ids):
        # A track the safety stream started since the source frame may already hold the object: brought forward,
        # a late birth overlapping a live track would be its duplicate.
        ahead, _ = kalman_predict(x, P, max(0.0, tracks.stamp - born), config)
        if motion is not None:
            ahead = warp_measurements(ahead[:, :4], motion, config.camera_motion_scale)
        overlap = iou_matrix(states_to_boxes(ahead), states_to_boxes(tracks.x))
        fresh = ~(overlap >= config.iou_threshold).any(axis=1)
        if not fresh.all():
            z, scores, classes, x, P = z[fresh], scores[fresh], classes[fresh], x[fresh], P[fresh]
            n = len(z)
            if n == 0:
                return np.zeros(0, np.int64)
    ids = np.arange(next_id, next_id + n)
    if late:
        if config.late_fusion == "history":
            x, P = history.born_into_history(ids, x, P, born)
        else:
            x, P = kalman_predict(x, P, tracks.stamp - born, config)
        if motion is not None:
            if config.late_fusion != "history":
                x, P = warp_states(x, P, motion, config.camera_motion_scale)
            z = warp_measurements(z, motion, config.camera_motion_scale)
    tracks.ensure_class_columns(classes)
    votes = np.zeros((n, tracks.votes.shape[1]), np.int64)
    votes[np.arange(n), classes] = 1
    safety = bits == UPDATED_BY_SAFETY
    tracks.append(ids=ids, x=x, P=P, born=np.full(n, born),
                  last_measurement=np.full(n, born), last_quality=np.full(n, -np.inf if safety else born),
                  quality_misses=np.zeros(n), quality_contradicted=np.zeros(n),
                  last_frame_hit=np.full(n, now if safety else -np.inf),
                  hits=np.ones(n), streak=np.full(n, 1 if safety else 0), confidence=scores,
                  last_class=classes, votes=votes, updated_by=np.zeros(n), cycle_bits=np.full(n, bits),
                  announced=scores >= announce, obs_x=x, obs_P=P, obs_z=z)
    return ids
