"""The DAWN scorer on hand-made cases with known answers."""
import numpy as np
import pytest

from cadenet_common.detections import COCO_ID, Detections
from cadenet_datasets.scoring import (aggregate, compare, condition_table, f1_values, FLAG_DEGRADED, FLAG_IMPROVED,
                                      FLAG_UNCHANGED, flags, match_image, StreamCounts, VEHICLE_MERGE)

CAR, TRUCK, PERSON, TRAFFIC_LIGHT = COCO_ID["car"], COCO_ID["truck"], COCO_ID["person"], COCO_ID["traffic light"]


def dets(boxes, classes, scores=None):
    boxes = np.array(boxes, np.float32).reshape(-1, 4)
    scores = np.ones(len(boxes)) if scores is None else scores
    return Detections(boxes, np.array(scores, np.float32), np.array(classes, np.int32))


GT = dets([[0, 0, 100, 100], [200, 0, 300, 100], [0, 200, 50, 300]], [CAR, CAR, PERSON])


def test_a_perfect_detector_gives_f1_one():
    match = match_image(GT, dets(GT.boxes, GT.class_ids, [0.9, 0.8, 0.7]))
    assert (match.tp, match.fp, match.fn) == (3, 0, 0)
    assert match.precision == match.recall == match.f1 == 1.0
    assert match.gt_matched.all() and match.is_tp.all()


def test_a_box_shifted_below_iou_half_is_one_fp_and_one_fn():
    gt = dets([[0, 0, 100, 100]], [CAR])
    # shifted by 40 px: IoU = 60*100 / (2*10000 - 6000) = 0.43
    match = match_image(gt, dets([[40, 0, 140, 100]], [CAR]))
    assert (match.tp, match.fp, match.fn) == (0, 1, 1)
    assert match.f1 == 0.0
    # shifted by 30 px: IoU = 70/130 = 0.54, a match
    assert match_image(gt, dets([[30, 0, 130, 100]], [CAR])).tp == 1


def test_a_class_mismatch_does_not_match_but_the_vehicle_view_merges_it():
    gt = dets([[0, 0, 100, 100]], [CAR])
    truck = dets([[0, 0, 100, 100]], [TRUCK])
    assert (match_image(gt, truck).tp, match_image(gt, truck).fp, match_image(gt, truck).fn) == (0, 1, 1)
    merged = match_image(gt, truck, class_map=VEHICLE_MERGE)
    assert (merged.tp, merged.fp, merged.fn) == (1, 0, 0)
    # a person is not a vehicle, even in the merged view
    assert match_image(gt, dets([[0, 0, 100, 100]], [PERSON]), class_map=VEHICLE_MERGE).tp == 0


def test_greedy_matching_takes_the_highest_score_first():
    gt = dets([[0, 0, 100, 100]], [CAR])
    # both overlap the one GT box; the higher-scored (though worse-placed) one takes it
    detections = dets([[0, 0, 100, 100], [10, 0, 110, 100]], [CAR, CAR], [0.5, 0.9])
    match = match_image(gt, detections)
    assert (match.tp, match.fp, match.fn) == (1, 1, 0)
    assert match.scored.tolist() == [1, 0] and match.is_tp.tolist() == [True, False]


def test_a_detection_takes_its_best_overlap_among_free_boxes():
    gt = dets([[0, 0, 100, 100], [50, 0, 150, 100]], [CAR, CAR])
    detections = dets([[45, 0, 145, 100], [0, 0, 100, 100]], [CAR, CAR], [0.9, 0.8])
    match = match_image(gt, detections)
    assert match.tp == 2 and match.fp == 0 and match.fn == 0


def test_confidence_and_class_filters():
    gt = dets([[0, 0, 100, 100]], [CAR])
    low = dets([[0, 0, 100, 100]], [CAR], [0.2])
    assert (match_image(gt, low).tp, match_image(gt, low).fp) == (0, 0)  # below conf 0.25: not scored
    assert match_image(gt, low, confidence=0.1).tp == 1
    light = dets([[500, 500, 510, 530]], [TRAFFIC_LIGHT])
    assert match_image(gt, light).fp == 0  # DAWN does not annotate traffic lights
    assert match_image(gt, light, classes=None).fp == 1


def test_empty_ground_truth_and_empty_detections():
    empty = Detections.empty()
    nothing = match_image(empty, empty)
    assert (nothing.tp, nothing.fp, nothing.fn) == (0, 0, 0) and nothing.f1 == 1.0
    only_fp = match_image(empty, dets([[0, 0, 10, 10]], [CAR]))
    assert (only_fp.fp, only_fp.f1, only_fp.precision, only_fp.recall) == (1, 0.0, 0.0, 1.0)
    only_fn = match_image(GT, empty)
    assert (only_fn.fn, only_fn.f1, only_fn.precision, only_fn.recall) == (3, 0.0, 1.0, 0.0)


def test_flags_follow_the_deadband():
    deltas = [0.009, 0.011, -0.011, -0.009, 0.0, 0.51 - 0.50, -0.01, 1.0, -1.0]
    assert flags(deltas).tolist() == [FLAG_UNCHANGED, FLAG_IMPROVED, FLAG_DEGRADED, FLAG_UNCHANGED,
                                      FLAG_UNCHANGED, FLAG_IMPROVED, FLAG_DEGRADED, FLAG_IMPROVED, FLAG_DEGRADED]


def test_micro_and_macro_aggregation_differ_as_defined():
    # image 1: 9 TP, 1 FP, 0 FN (F1 18/19); image 2: 0 TP, 0 FP, 1 FN (F1 0)
    summary = aggregate([9, 0], [1, 0], [0, 1])
    assert summary["tp"] == 9 and summary["fp"] == 1 and summary["fn"] == 1
    assert summary["precision"] == pytest.approx(0.9) and summary["recall"] == pytest.approx(0.9)
    assert summary["f1"] == pytest.approx(0.9)
    assert summary["macro_f1"] == pytest.approx((18 / 19 + 0.0) / 2)
    assert summary["macro_recall"] == pytest.approx(0.5)
    assert summary["macro_precision"] == pytest.approx((0.9 + 1.0) / 2)


def test_f1_is_the_harmonic_mean():
    tp, fp, fn = 3, 2, 5
    p, r = tp / (tp + fp), tp / (tp + fn)
    assert float(f1_values(tp, fp, fn)) == pytest.approx(2 * p * r / (p + r))


def test_compare_and_condition_table():
    c1 = StreamCounts(np.array([1, 2, 0]), np.array([0, 0, 1]), np.array([1, 0, 1]))
    c2 = StreamCounts(np.array([2, 2, 0]), np.array([0, 1, 1]), np.array([0, 0, 1]))
    result = compare(c1, c2)
    assert result["delta_tp"] == 1 and result["delta_fp"] == 1 and result["delta_fn"] == -1
    assert result["flags"] == {"F0": 1, "F1": 1, "F2": 1}
    assert result["delta_recall"] == pytest.approx(4 / 5 - 3 / 5)
    table = condition_table(["fog", "fog", "snow"], c1, c2, order=["snow", "fog"])
    assert list(table) == ["snow", "fog", "all", "condition_mean"]
    assert table["fog"]["base"]["images"] == 2 and table["snow"]["flags"] == {"F0": 1, "F1": 0, "F2": 0}
    assert table["condition_mean"]["delta_macro_f1"] == pytest.approx(
        (table["fog"]["delta_macro_f1"] + table["snow"]["delta_macro_f1"]) / 2)
