"""
EG-NMS, the paper's Entropy-Guided NMS (section 3, Module 4): safety + quality detections, fused.

Each detection d is re-scored by the PEE reliability R(j_d) of the patch j_d containing its box
centre (the map of the original frame)::

    safety : score = R(j_d) * conf          (trust the fast detector on reliable patches)
    quality: score = (1 - R(j_d)) * conf    (trust the enhanced re-detection on degraded ones)

The two sets are pooled and one class-aware greedy NMS at IoU 0.45 keeps, among boxes of the same
class overlapping by more than that, the one with the higher weighted score; boxes of different
classes never suppress each other. Class-awareness uses the coordinate-offset trick (every class
is shifted to its own region of the plane) so one call of OpenCV's ``cv2.dnn.NMSBoxes`` does it.

``score_floor`` (default 0, the paper has none) drops candidates whose weighted score is below it
before NMS; with 0 every candidate competes, even one whose weight R or 1 - R is 0.

The output is a :class:`Detections` whose ``scores`` are the weighted scores, ``reliability`` the
R(j_d) used, and ``streams`` each surviving box's *origin* (STREAM_SAFETY or STREAM_QUALITY);
publish it as a whole with stream STREAM_FUSED. Sorted by weighted score, highest first.
"""
from __future__ import annotations

import cv2
import numpy as np

from cadenet_common.detections import Detections, STREAM_QUALITY, STREAM_SAFETY
from cadenet_quality.pee import reliability_at

NMS_IOU = 0.45  # the paper's IoU


def class_aware_nms(boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray,
                    iou_threshold: float = NMS_IOU) -> np.ndarray:
    """
    Return the indices kept by greedy per-class NMS (suppress IoU > threshold), highest score first.

    Scores must be >= 0. Offsets each class by more than the largest coordinate span, so boxes of
    different classes can never overlap, then runs one OpenCV NMS over all of them.
    """
    if len(boxes) == 0:
        return np.zeros(0, np.intp)
    boxes = np.asarray(boxes, np.float64)
    low = boxes.min()
    span = boxes.max() - low + 1.0
    offsets = (np.asarray(class_ids, np.float64) * span - low)[:, None]
    xywh = boxes + offsets
    xywh[:, 2:] -= xywh[:, :2]
    # Python lists convert to OpenCV's Rect2d vector several times faster than a numpy array.
    # OpenCV drops scores <= its threshold (which must be >= 0): shift by 1 so a 0 score competes too.
    shifted = (np.asarray(scores, np.float64) + 1.0).tolist()
    kept = cv2.dnn.NMSBoxes(xywh.tolist(), shifted, 0.0, float(iou_threshold))
    return np.asarray(kept, np.intp).reshape(-1)


def entropy_guided_nms(safety: Detections, quality: Detections, reliability, iou_threshold: float = NMS_IOU,
                       score_floor: float = 0.0, patch_size: int | None = None,
                       keep_safety_scores: bool = False) -> Detections:
    """
    Fuse safety and quality detections of one frame (see the module doc).

    ``reliability`` is what :func:`cadenet_quality.pee.reliability_at` takes: a ReliabilityMap, a
    patch grid with ``patch_size``, or a full-resolution map. With ``keep_safety_scores`` a surviving
    safety box carries its own confidence (the weighted score decided only whether it survived), as the
    published stream's contract wants of a safety box republished unchanged.
    """
    boxes = np.concatenate([safety.boxes, quality.boxes])
    r = reliability_at(reliability, boxes, patch_size)
    n_safety = len(safety)
    weights = r.copy()
    weights[n_safety:] = 1.0 - weights[n_safety:]
    scores = weights * np.concatenate([safety.scores, quality.scores])
    class_ids = np.concatenate([safety.class_ids, quality.class_ids])
    streams = np.full(len(boxes), STREAM_QUALITY, np.uint8)
    streams[:n_safety] = STREAM_SAFETY
    candidates = np.flatnonzero(scores >= score_floor) if score_floor > 0 else np.arange(len(boxes))
    kept = candidates[class_aware_nms(boxes[candidates], scores[candidates], class_ids[candidates],
                                      iou_threshold)]
    if keep_safety_scores:
        scores = np.where(streams == STREAM_SAFETY, np.concatenate([safety.scores, quality.scores]), scores)
    return Detections(boxes=boxes[kept], scores=scores[kept], class_ids=class_ids[kept], reliability=r[kept],
                      streams=streams[kept], names=safety.names if n_safety else quality.names)
