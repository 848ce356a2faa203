"""
What the safety node makes of one inference, ROS-free: its detections, its candidates, its debug image.

The detector runs once at the lower of the two thresholds. Boxes from ``confidence`` up are the detections
(/cadenet/safety/detections, the paper's 0.25); those from ``candidate_confidence`` up to ``confidence`` are the
candidates, ByteTrack's low-score boxes for the tracker's second stage. NMS keeps a box only for the higher-scoring
boxes it overlaps, so running at the lower threshold does not change which boxes reach ``confidence``: the
detections topic means what it always meant.
"""
from __future__ import annotations

import cv2
import numpy as np

from cadenet_common.detections import Detections


def kept_classes(classes) -> list[int] | None:
    """Return the class ids of the ``classes`` parameter; None (all) for [-1] or no id >= 0."""
    kept = [int(c) for c in classes if c >= 0]
    return kept or None


def inference_confidence(confidence: float, candidate_confidence: float) -> float:
    """Return the detector's threshold: the candidates' where they are published, else the detections'."""
    return min(confidence, candidate_confidence)


def split_by_confidence(found: Detections, confidence: float) -> tuple[Detections, Detections]:
    """Return (the detections, from ``confidence`` up; the candidates, below it) of one inference's boxes."""
    confident = found.scores >= confidence
    detections = found if confident.all() else found.select(confident)
    return detections, found.select(~confident)


def draw_detections(bgr: np.ndarray, detections: Detections) -> np.ndarray:
    """Return a copy of the frame with each box, its class name and score drawn (the debug image)."""
    canvas = bgr.copy()
    for box, score, class_id in zip(detections.boxes.astype(int), detections.scores, detections.class_ids):
        cv2.rectangle(canvas, (box[0], box[1]), (box[2], box[3]), (0, 255, 0), 2)
        cv2.putText(canvas, f"{detections.class_name(int(class_id))} {score:.2f}", (box[0], max(12, box[1] - 4)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 255, 0), 1, cv2.LINE_AA)
    return canvas
