import numpy as np
import pytest

from cadenet_common.detections import COCO_ID, Detections, iou_matrix, STREAM_SAFETY


def test_iou_known_values():
    a = np.array([[0, 0, 10, 10], [0, 0, 10, 10]], np.float32)
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]], np.float32)
    iou = iou_matrix(a, b)
    assert iou.shape == (2, 3)
    np.testing.assert_allclose(iou[0], [1.0, 50 / 150, 0.0])


def test_iou_of_empty_sets():
    assert iou_matrix(np.zeros((0, 4)), np.zeros((3, 4))).shape == (0, 3)


def test_iou_of_degenerate_boxes_is_zero_not_nan():
    # zero-area boxes (a point, a line) have no union with each other: 0, as for disjoint boxes
    a = np.array([[5, 5, 5, 5], [0, 0, 0, 10]], np.float64)
    iou = iou_matrix(a, np.vstack([a, [[0, 0, 10, 10]]]))
    assert np.isfinite(iou).all()
    np.testing.assert_array_equal(iou[:, :2], 0.0)
    np.testing.assert_array_equal(iou[:, 2], 0.0)  # inside a box, but no area: no overlap


def test_detections_are_validated_and_selectable():
    d = Detections(boxes=[[0, 0, 1, 1], [2, 2, 3, 3]], scores=[0.9, 0.1], class_ids=[2, 0],
                   streams=STREAM_SAFETY)
    assert len(d) == 2 and np.isnan(d.reliability).all() and (d.streams == STREAM_SAFETY).all()
    high = d.select(d.scores > 0.5)
    assert len(high) == 1 and high.class_name(int(high.class_ids[0])) == "car"
    both = Detections.concatenate([d, high])
    assert len(both) == 3
    np.testing.assert_allclose(d.centres[1], [2.5, 2.5])
    with pytest.raises(ValueError, match="inconsistent"):
        Detections(boxes=[[0, 0, 1, 1]], scores=[0.5, 0.5], class_ids=[1])
    assert COCO_ID["truck"] == 7
