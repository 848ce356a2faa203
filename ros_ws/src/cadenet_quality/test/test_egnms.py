"""EG-NMS: reliability weighting, overlap suppression, class-awareness, origin kept, score floor."""
import numpy as np
import pytest

from cadenet_common.detections import Detections, iou_matrix, STREAM_QUALITY, STREAM_SAFETY
from cadenet_quality.egnms import class_aware_nms, entropy_guided_nms
from cadenet_quality.pee import reliability_map


def dets(boxes, scores, classes):
    return Detections(np.array(boxes, np.float32), np.array(scores, np.float32), np.array(classes, np.int32))


def grid(value, shape=(10, 10)):
    return np.full(shape, value, np.float32)


def test_weights_by_reliability():
    safety = dets([[0, 0, 20, 20]], [0.8], [2])
    quality = dets([[100, 100, 120, 120]], [0.6], [2])
    fused = entropy_guided_nms(safety, quality, grid(0.75), patch_size=16)
    assert len(fused) == 2  # distant: both kept
    by_stream = dict(zip(fused.streams.tolist(), fused.scores.tolist()))
    assert by_stream[STREAM_SAFETY] == pytest.approx(0.75 * 0.8)
    assert by_stream[STREAM_QUALITY] == pytest.approx(0.25 * 0.6)
    assert np.allclose(fused.reliability, 0.75)
    assert np.all(np.diff(fused.scores) <= 0)  # sorted, highest first


@pytest.mark.parametrize("r, winner", [(0.9, STREAM_SAFETY), (0.1, STREAM_QUALITY)])
def test_keeps_higher_weighted_of_two_overlapping(r, winner):
    safety = dets([[10, 10, 60, 60]], [0.7], [2])
    quality = dets([[12, 12, 62, 62]], [0.7], [2])
    fused = entropy_guided_nms(safety, quality, grid(r), patch_size=16)
    assert len(fused) == 1
    assert fused.streams[0] == winner


def test_reliability_of_each_box_patch_decides():
    # Left half flat (R = 0: trust quality), right half noise (R ~ 1: trust safety).
    rng = np.random.default_rng(0)
    grey = np.full((64, 128), 100, np.uint8)
    grey[:, 64:] = rng.integers(0, 256, (64, 64), dtype=np.uint8)
    rmap = reliability_map(grey)
    safety = dets([[4, 4, 28, 28], [70, 4, 94, 28]], [0.9, 0.5], [0, 0])
    quality = dets([[5, 5, 29, 29], [71, 5, 95, 29]], [0.5, 0.9], [0, 0])
    fused = entropy_guided_nms(safety, quality, rmap)
    assert len(fused) == 2
    left = fused.select(fused.boxes[:, 0] < 50)
    right = fused.select(fused.boxes[:, 0] >= 50)
    assert left.streams[0] == STREAM_QUALITY and right.streams[0] == STREAM_SAFETY


def test_class_aware():
    safety = dets([[10, 10, 60, 60]], [0.9], [2])
    quality = dets([[10, 10, 60, 60]], [0.9], [7])  # same box, another class
    assert len(entropy_guided_nms(safety, quality, grid(0.5), patch_size=16)) == 2


def test_iou_threshold_is_strict_and_configurable():
    a = [0, 0, 100, 100]
    b = [0, 0, 100, 50]  # IoU exactly 0.5
    boxes = np.array([a, b], np.float32)
    assert iou_matrix(boxes[:1], boxes[1:])[0, 0] == pytest.approx(0.5)
    assert len(class_aware_nms(boxes, np.array([0.9, 0.8]), np.array([1, 1]), 0.45)) == 1
    assert len(class_aware_nms(boxes, np.array([0.9, 0.8]), np.array([1, 1]), 0.55)) == 2


def test_matches_reference_greedy_nms():
    rng = np.random.default_rng(7)
    xy = rng.uniform(0, 300, (80, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(20, 120, (80, 2))], 1).astype(np.float32)
    scores = rng.uniform(0, 1, 80)
    classes = rng.integers(0, 3, 80)
    order = np.argsort(-scores)
    keep = []
    for i in order:
        if all(classes[j] != classes[i] or iou_matrix(boxes[i], boxes[j])[0, 0] <= 0.45 for j in keep):
            keep.append(i)
    assert class_aware_nms(boxes, scores, classes).tolist() == keep


def test_score_floor_and_empty_inputs():
    safety = dets([[0, 0, 20, 20]], [0.8], [2])
    quality = dets([[100, 100, 120, 120]], [0.6], [2])
    assert len(entropy_guided_nms(safety, quality, grid(1.0), patch_size=16)) == 2  # paper: no floor
    floored = entropy_guided_nms(safety, quality, grid(1.0), patch_size=16, score_floor=0.05)
    assert floored.streams.tolist() == [STREAM_SAFETY]  # quality weight 1 - R = 0
    empty = entropy_guided_nms(Detections.empty(), Detections.empty(), grid(0.5), patch_size=16)
    assert len(empty) == 0
    only_quality = entropy_guided_nms(Detections.empty(), quality, grid(0.5), patch_size=16)
    assert only_quality.streams.tolist() == [STREAM_QUALITY]
