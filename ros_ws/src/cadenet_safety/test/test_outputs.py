"""The safety node's outputs of one inference (cadenet_safety.outputs) and its parameter declarations, ROS-free."""
import pathlib

import numpy as np
import pytest

from cadenet_common.detections import Detections
from cadenet_common.parameters import values_from_parameter_file
from cadenet_safety.node_parameters import PARAMETERS
from cadenet_safety.outputs import draw_detections, inference_confidence, kept_classes, split_by_confidence

CONFIG = pathlib.Path(__file__).resolve().parents[1] / "config" / "safety.yaml"


def _found(scores) -> Detections:
    n = len(scores)
    boxes = np.array([[10 + 20 * i, 10, 25 + 20 * i, 40] for i in range(n)], np.float32).reshape(n, 4)
    return Detections(boxes, np.asarray(scores, np.float32), np.arange(n, dtype=np.int32) % 3)


def test_detections_start_at_the_threshold_and_the_candidates_are_the_rest_of_the_same_inference():
    found = _found([0.9, 0.25, 0.2499, 0.1, 0.6])
    detections, candidates = split_by_confidence(found, 0.25)
    assert detections.scores.tolist() == pytest.approx([0.9, 0.25, 0.6])  # 0.25 itself is a detection
    assert candidates.scores.tolist() == pytest.approx([0.2499, 0.1])
    assert np.array_equal(np.vstack([detections.boxes, candidates.boxes])[np.argsort([0, 1, 4, 2, 3])], found.boxes)
    assert detections.class_ids.tolist() == [0, 1, 1] and candidates.class_ids.tolist() == [2, 0]
    everything, none = split_by_confidence(found, 0.05)
    assert everything is found and len(none) == 0  # nothing below: the inference's own array, nothing copied
    empty, also_empty = split_by_confidence(Detections.empty(), 0.25)
    assert len(empty) == len(also_empty) == 0


def test_the_detector_runs_at_the_lower_threshold_and_classes_minus_one_keeps_all():
    assert inference_confidence(0.25, 0.1) == 0.1
    assert inference_confidence(0.25, 0.4) == 0.25  # candidates off: the detections' threshold
    assert kept_classes([-1]) is None and kept_classes([]) is None
    assert kept_classes([2, -1, 0]) == [2, 0] and kept_classes([7.0]) == [7]


def test_the_debug_image_draws_every_box_on_a_copy():
    frame = np.zeros((60, 120, 3), np.uint8)
    drawn = draw_detections(frame, _found([0.9, 0.3]))
    assert not frame.any(), "the frame itself is left as it was"
    assert drawn.shape == frame.shape and drawn[10, 10:26, 1].all() and drawn[10, 30:46, 1].all()
    assert not drawn[50:, 80:].any()  # nothing drawn away from the boxes


def test_the_paper_constants_are_the_defaults_and_the_shipped_file_is_valid():
    defaults = {spec.name: spec.default for spec in PARAMETERS}
    assert defaults["confidence"] == 0.25  # the paper's YOLOv11n threshold
    assert defaults["candidate_confidence"] == 0.1 < defaults["confidence"]  # ByteTrack's low-score boxes
    assert len(defaults) == len(PARAMETERS), "a parameter declared twice"
    for spec in PARAMETERS:
        spec.check(spec.default)
    shipped = values_from_parameter_file(CONFIG, "safety_node", PARAMETERS)
    assert shipped["confidence"] == 0.25 and set(shipped) == set(defaults)
    with pytest.raises(ValueError, match="confidence=1.5 outside"):
        values_from_parameter_file(CONFIG, "safety_node", PARAMETERS, {"confidence": 1.5})
