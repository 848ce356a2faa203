"""
peer_trackers: the trackers people use, run on the same detections as the KTT for benchmark comparisons.

Roboflow's ``trackers`` package (2.6.1, Apache-2.0; pinned in requirements.txt, evaluation only) provides
SORT, ByteTrack, OC-SORT and BoT-SORT. Each runs with the library's defaults, fed one frame at a time in its
fixed-rate mode (no timestamps), and reports what its ``update`` returns: the boxes of the detections it
assigned to a confirmed track this frame, with that track's id (``tracker_id`` -1, not yet confirmed, is
dropped). So the peers report detector boxes and nothing while a track coasts, where the KTT reports its
filtered, predicted boxes.

Classes: none of the four is class-aware. Their association compares boxes only (IoU, and for OC-SORT the
direction of motion); the class id rides along on each returned detection but never decides a match, so a
car's track can continue on a truck's box. The class ids are passed through all the same, as a user of the
library would.

BoT-SORT runs without re-identification (the library has none) and without camera-motion compensation in
effect: its CMC needs the video frame, and with no frame given it is skipped, as the library documents.

``trackers`` is imported inside the functions, so the rest of cadenet_evaluation imports without it.
"""
from __future__ import annotations

import time

import numpy as np

from cadenet_common.detections import Detections

PEERS = ("SORT", "ByteTrack", "OC-SORT", "BoT-SORT")
PEER_CLASSES = {"SORT": "SORTTracker", "ByteTrack": "ByteTrackTracker", "OC-SORT": "OCSORTTracker",
                "BoT-SORT": "BoTSORTTracker"}  # PEERS -> class name in the trackers package
TRACKERS_PIN = "trackers==2.6.1"


def import_trackers():
    """Import the ``trackers`` package, or raise an ImportError that names the pip package to install."""
    try:
        import trackers
    except ImportError as error:
        if not numpy_allows_trackers():
            raise ImportError(f"the peer trackers ({TRACKERS_PIN}) need numpy >= 2; this environment has numpy "
                              f"{np.__version__} (a system ROS 2 install's), so make setup leaves them out") from error
        raise ImportError(
            "cadenet_evaluation.peer_trackers needs Roboflow's 'trackers' package, a pinned dependency of "
            f"CADENet's evaluation: pip install {TRACKERS_PIN} -c constraints.txt (or make setup)") from error
    return trackers


def numpy_allows_trackers() -> bool:
    """Whether this numpy can have ``trackers`` (2.6.1 requires numpy >= 2; a system ROS 2 Jazzy keeps 1.26)."""
    return int(np.__version__.split(".")[0]) >= 2


def make_peer(name: str, fps: float):
    """
    Return a new peer tracker ``name`` (one of PEERS) with the library's defaults.

    Only ``frame_rate`` is given: it is the sequence's property, not a tuning choice (each peer scales its
    lost-track buffer, 30 frames at 30 fps, by it).
    """
    if name not in PEER_CLASSES:
        raise ValueError(f"unknown peer tracker {name!r}: one of {', '.join(PEERS)}")
    return getattr(import_trackers(), PEER_CLASSES[name])(frame_rate=float(fps))


def to_supervision(detections: Detections):
    """Return ``detections`` as the ``supervision.Detections`` the peers take (xyxy, confidence, class id)."""
    import_trackers()  # supervision comes with trackers: the same clear error when either is missing
    import supervision

    return supervision.Detections(xyxy=detections.boxes.astype(np.float64),
                                  confidence=detections.scores.astype(np.float32),
                                  class_id=detections.class_ids.astype(np.int64))


def confirmed_tracks(reported) -> tuple:
    """Return (ids int64 (N,), xyxy float64 (N, 4)) of a peer's update result, less the unconfirmed (-1)."""
    return confirmed_detections(reported)[:2]


def confirmed_detections(reported) -> tuple:
    """Return (ids, xyxy boxes, class ids (0 where the result has none)) of a peer's update result, less the -1s."""
    if reported.tracker_id is None:
        return np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0, np.int64)
    ids = np.asarray(reported.tracker_id, np.int64)
    confirmed = ids != -1
    classes = np.zeros(len(ids), np.int64) if reported.class_id is None else np.asarray(reported.class_id, np.int64)
    return ids[confirmed], np.asarray(reported.xyxy, np.float64).reshape(-1, 4)[confirmed], classes[confirmed]


def run_peer(name: str, frames: dict, fps: float, frame_count: int | None = None) -> dict:
    """
    Return the tracks peer ``name`` reports per frame: frame -> (ids int64 (N,), xyxy boxes float64 (N, 4)).

    ``frames`` maps frame index (from 1) -> Detections; a frame absent from it has no detections and the peer
    is updated with an empty set, so its tracks age. Frames run 1..max(frames), or to ``frame_count`` when
    that is larger. The same format as ``benchmark_tracker.run_tracker`` returns.
    """
    tracker = make_peer(name, fps)
    empty = to_supervision(Detections.empty())
    last = max(max(frames, default=0), frame_count or 0)
    return {frame: confirmed_tracks(tracker.update(to_supervision(frames[frame]) if frame in frames else empty))
            for frame in range(1, last + 1)}


def time_peer(name: str, frames_list: list, fps: float, repeats: int = 1) -> float:
    """
    Return the updates per second of peer ``name`` over ``frames_list`` (Detections, one per frame).

    Median of ``repeats`` runs, each on a new tracker. Only ``update`` is timed: the conversion to
    supervision's type is done first, since a user of the library has its detections in that type already
    (as the KTT is timed on Detections). Pin the process to one core first to compare with
    ``benchmark_tracker speed``, which times the KTT so on its ``scene`` list of 20 objects.
    """
    converted = [to_supervision(detections) for detections in frames_list]
    rates = []
    for _ in range(repeats):
        tracker = make_peer(name, fps)
        start = time.perf_counter()
        for detections in converted:
            tracker.update(detections)
        rates.append(len(converted) / (time.perf_counter() - start))
    return float(np.median(rates))


def time_peers(frames_list: list, fps: float, repeats: int = 1) -> dict:
    """Return {peer name: updates per second} of every peer in PEERS on the same ``frames_list``."""
    return {name: time_peer(name, frames_list, fps, repeats) for name in PEERS}
