"""
Detection scoring for the DAWN evaluation (the paper's protocol, section 4.1), ROS-free.

Matching (one image): detections below ``confidence`` (0.25) are dropped, then, highest score
first, each detection is matched to the not-yet-matched ground-truth box *of the same class* with
which it has the highest IoU, if that IoU is >= ``iou_threshold`` (0.5): a true positive (TP).
Unmatched detections are false positives (FP), unmatched ground truth false negatives (FN).
Class-aware, as the paper's protocol: a car detection never matches a truck box.

Class mapping: DAWN's Pascal VOC names are COCO names (person, bicycle, car, motorcycle, bus,
train, truck) and become COCO ids through ``cadenet_common.detections.COCO_ID`` when DAWN is read;
detector outputs are COCO ids already. Only detections of ``EVALUATED_CLASSES`` (the classes DAWN
annotates) are scored: DAWN has no traffic-light or stop-sign boxes, so such detections are
neither right nor wrong here. ``VEHICLE_MERGE`` is the optional class-agnostic "vehicle" view
(car, truck, bus and train become one class); the headline is class-aware.

Per-image numbers: ``precision = TP / (TP + FP)`` (1 when there is no detection: nothing claimed
wrongly), ``recall = TP / (TP + FN)`` (1 when there is no ground truth), and
``F1 = 2 TP / (2 TP + FP + FN)``, which is their harmonic mean and is 1 when there is nothing to
find and nothing was found.

Aggregation over a set of images: *micro* pools TP, FP, FN and computes P, R, F1 once; *macro*
is the mean of the per-image values. The paper's Table II per-condition F1 and its "Macro" row are
macro F1 (its overall 0.716 is the image-weighted mean of the condition rows), its "micro recall
+0.0103" is pooled.

Flags (paper): per image, delta-F1 = F1(C2) - F1(C1); F0 (unchanged) if |delta| < 0.01,
F1 (improved) if delta >= +0.01, F2 (degraded) if delta <= -0.01.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from cadenet_common.detections import COCO_ID, Detections, iou_matrix

IOU_THRESHOLD = 0.5
CONFIDENCE = 0.25
DEADBAND = 0.01
FLAG_UNCHANGED, FLAG_IMPROVED, FLAG_DEGRADED = 0, 1, 2
FLAG_NAMES = ("F0", "F1", "F2")

# The COCO classes that occur in DAWN's annotations.
EVALUATED_CLASSES = tuple(COCO_ID[name] for name in
                          ("person", "bicycle", "car", "motorcycle", "bus", "train", "truck"))
# Class-agnostic vehicle view: every four-or-more-wheeled vehicle class becomes "car".
VEHICLE_MERGE = {COCO_ID["truck"]: COCO_ID["car"], COCO_ID["bus"]: COCO_ID["car"],
                 COCO_ID["train"]: COCO_ID["car"]}


@dataclass
class ImageMatch:
    """The matching of one image's detections against its ground truth."""

    tp: int
    fp: int
    fn: int
    scored: np.ndarray        # indices into the detections of those that were scored (conf, class filter)
    is_tp: np.ndarray         # bool per scored detection
    gt_matched: np.ndarray    # bool per ground-truth box

    @property
    def precision(self) -> float:
        return float(precision_values(self.tp, self.fp))

    @property
    def recall(self) -> float:
        return float(recall_values(self.tp, self.fn))

    @property
    def f1(self) -> float:
        return float(f1_values(self.tp, self.fp, self.fn))


def _mapped(class_ids: np.ndarray, class_map: Mapping[int, int] | None) -> np.ndarray:
    if not class_map:
        return class_ids
    lookup = np.arange(max(int(class_ids.max(initial=0)), max(class_map)) + 1)
    lookup[list(class_map)] = list(class_map.values())
    return lookup[class_ids]


def match_image(ground_truth: Detections, detections: Detections, iou_threshold: float = IOU_THRESHOLD,
                confidence: float = CONFIDENCE, classes: Sequence[int] | None = EVALUATED_CLASSES,
                class_map: Mapping[int, int] | None = None) -> ImageMatch:
    """
    Greedy class-aware matching of one image (see the module doc).

    ``classes`` (default: DAWN's) restricts the scored detections; None scores every class.
    ``class_map`` renames classes (of both sides) before matching, e.g. ``VEHICLE_MERGE``.
    """
    keep = detections.scores >= confidence
    if classes is not None:
        keep &= np.isin(detections.class_ids, np.asarray(classes))
    scored = np.flatnonzero(keep)
    order = scored[np.argsort(-detections.scores[scored], kind="stable")]
    n_gt = len(ground_truth)
    gt_matched = np.zeros(n_gt, bool)
    is_tp = np.zeros(len(order), bool)
    if len(order) and n_gt:
        gt_classes = _mapped(ground_truth.class_ids, class_map)
        det_classes = _mapped(detections.class_ids[order], class_map)
        overlap = iou_matrix(detections.boxes[order], ground_truth.boxes)
        overlap[det_classes[:, None] != gt_classes[None, :]] = -1.0
        for rank in range(len(order)):  # greedy by score: one small loop over detections, not pixels
            row = np.where(gt_matched, -1.0, overlap[rank])
            best = int(np.argmax(row))
            if row[best] >= iou_threshold:
                gt_matched[best] = True
                is_tp[rank] = True
    tp = int(is_tp.sum())
    return ImageMatch(tp=tp, fp=len(order) - tp, fn=n_gt - tp, scored=order, is_tp=is_tp, gt_matched=gt_matched)


def precision_values(tp, fp):
    """TP / (TP + FP), 1 where nothing was detected; works on scalars and arrays."""
    tp, fp = np.asarray(tp, np.float64), np.asarray(fp, np.float64)
    claimed = tp + fp
    return np.where(claimed > 0, tp / np.maximum(claimed, 1), 1.0)


def recall_values(tp, fn):
    """TP / (TP + FN), 1 where there is no ground truth."""
    tp, fn = np.asarray(tp, np.float64), np.asarray(fn, np.float64)
    present = tp + fn
    return np.where(present > 0, tp / np.maximum(present, 1), 1.0)


def f1_values(tp, fp, fn):
    """2 TP / (2 TP + FP + FN), 1 where there was nothing to find and nothing found."""
    tp, fp, fn = (np.asarray(x, np.float64) for x in (tp, fp, fn))
    denominator = 2 * tp + fp + fn
    return np.where(denominator > 0, 2 * tp / np.maximum(denominator, 1), 1.0)


def aggregate(tp, fp, fn) -> dict:
    """Micro (pooled) and macro (mean per image) precision, recall and F1 of per-image counts."""
    tp, fp, fn = (np.asarray(x, np.int64).reshape(-1) for x in (tp, fp, fn))
    n = len(tp)
    total_tp, total_fp, total_fn = int(tp.sum()), int(fp.sum()), int(fn.sum())
    nan = float("nan")
    return {
        "images": n, "tp": total_tp, "fp": total_fp, "fn": total_fn,
        "precision": float(precision_values(total_tp, total_fp)) if n else nan,
        "recall": float(recall_values(total_tp, total_fn)) if n else nan,
        "f1": float(f1_values(total_tp, total_fp, total_fn)) if n else nan,
        "macro_precision": float(precision_values(tp, fp).mean()) if n else nan,
        "macro_recall": float(recall_values(tp, fn).mean()) if n else nan,
        "macro_f1": float(f1_values(tp, fp, fn).mean()) if n else nan,
    }


def flags(delta_f1, deadband: float = DEADBAND) -> np.ndarray:
    """Per-image flags of the paper: 0 (|delta| < deadband), 1 (delta >= deadband), 2 (delta <= -deadband)."""
    delta = np.asarray(delta_f1, np.float64)
    # a hair of tolerance so that 0.51 - 0.50 (= 0.010000000000000009) and 0.01 itself agree
    tolerance = 1e-9
    out = np.full(delta.shape, FLAG_UNCHANGED, np.int8)
    out[delta >= deadband - tolerance] = FLAG_IMPROVED
    out[delta <= -deadband + tolerance] = FLAG_DEGRADED
    return out


@dataclass
class StreamCounts:
    """Per-image TP, FP, FN of one stream (C1, C2, fused) over the same image list."""

    tp: np.ndarray
    fp: np.ndarray
    fn: np.ndarray

    @classmethod
    def from_matches(cls, matches: Sequence[ImageMatch]) -> "StreamCounts":
        return cls(np.array([m.tp for m in matches], np.int64), np.array([m.fp for m in matches], np.int64),
                   np.array([m.fn for m in matches], np.int64))

    @property
    def f1(self) -> np.ndarray:
        return f1_values(self.tp, self.fp, self.fn)

    def select(self, mask) -> "StreamCounts":
        return StreamCounts(self.tp[mask], self.fp[mask], self.fn[mask])

    def summary(self) -> dict:
        return aggregate(self.tp, self.fp, self.fn)


def compare(base: StreamCounts, other: StreamCounts, deadband: float = DEADBAND) -> dict:
    """``other`` (C2) against ``base`` (C1) on the same images: both summaries, the deltas, the flags."""
    b, o = base.summary(), other.summary()
    image_flags = flags(other.f1 - base.f1, deadband)
    return {
        "base": b, "other": o,
        "delta_macro_f1": o["macro_f1"] - b["macro_f1"],
        "delta_f1": o["f1"] - b["f1"],
        "delta_precision": o["precision"] - b["precision"],
        "delta_recall": o["recall"] - b["recall"],
        "delta_macro_recall": o["macro_recall"] - b["macro_recall"],
        "delta_tp": o["tp"] - b["tp"], "delta_fp": o["fp"] - b["fp"], "delta_fn": o["fn"] - b["fn"],
        "flags": {name: int((image_flags == i).sum()) for i, name in enumerate(FLAG_NAMES)},
    }


def condition_table(conditions: Sequence[str], base: StreamCounts, other: StreamCounts,
                    order: Sequence[str] | None = None, deadband: float = DEADBAND) -> dict:
    """
    Compare per condition (:func:`compare`), plus "all" and "condition_mean".

    "all" is every image (micro and macro over images); "condition_mean" the unweighted mean of the
    per-condition macro F1s and deltas.
    """
    conditions = np.asarray(conditions)
    names = list(order) if order is not None else sorted(set(conditions.tolist()))
    rows = {}
    for name in names:
        mask = conditions == name
        if mask.any():
            rows[name] = compare(base.select(mask), other.select(mask), deadband)
    rows["all"] = compare(base, other, deadband)
    present = [rows[name] for name in names if name in rows]
    if present:
        rows["condition_mean"] = {
            "base_macro_f1": float(np.mean([r["base"]["macro_f1"] for r in present])),
            "other_macro_f1": float(np.mean([r["other"]["macro_f1"] for r in present])),
            "delta_macro_f1": float(np.mean([r["delta_macro_f1"] for r in present])),
        }
    return rows
