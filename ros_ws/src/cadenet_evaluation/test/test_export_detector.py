"""export_detector: the shipped YOLO11n's weights read back into PyTorch, other input shapes, the self-check."""

import argparse

import numpy as np
import pytest

from cadenet_common.detections import Detections
from cadenet_common.detector import Detector
from cadenet_common.shared_data import shared_dir
from cadenet_evaluation import export_detector
from cadenet_evaluation.export_detector import (agreement, check, ExportCheckError, model_name, parse_shape,
                                                torch_model_from_ir)

MODEL = shared_dir() / "models" / "yolo11n_int8_openvino_model"
DAWN = shared_dir() / "dawn"
needs_model = pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")


def test_shapes_are_width_by_height_multiples_of_32():
    assert parse_shape("640x384") == (384, 640) and model_name("yolo11n", (384, 640)) == "yolo11n_640x384"
    for bad in ("640x360", "640", "x384", "-32x64"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_shape(bad)


class _Fixed:
    """A detector that returns given detections per frame index."""

    def __init__(self, outputs, source):
        self.outputs, self.source, self.calls = outputs, source, 0

    def detect(self, frame):
        self.calls += 1
        return self.outputs[int(frame)]


def _dets(boxes, scores, classes):
    return Detections(np.array(boxes, np.float32).reshape(-1, 4), np.array(scores, np.float32),
                      np.array(classes, np.int32))


def test_agreement_counts_both_sides_and_a_disagreeing_model_fails_by_name():
    reference = [_dets([[0, 0, 100, 100], [200, 200, 260, 300]], [0.9, 0.5], [2, 7])]
    same = [_dets([[1, 0, 100, 101], [200, 201, 260, 300]], [0.85, 0.45], [2, 7])]
    result = agreement(reference, same)
    assert result["reference_found"] == result["candidate_found"] == 1.0
    assert result["mean_score_difference"] == pytest.approx(0.05)
    shifted = [_dets([[40, 40, 140, 140], [200, 200, 260, 300]], [0.9, 0.5], [2, 2])]  # moved; wrong class
    assert agreement(reference, shifted)["reference_found"] == 0.0
    frames = [0]
    assert check("good", _Fixed(reference, "ref"), _Fixed(same, "cand"), frames, 0.85, 0.08)["passed"]
    with pytest.raises(ExportCheckError, match="yolo11n_640x384"):
        check("yolo11n_640x384", _Fixed(reference, "ref"), _Fixed(shifted, "cand"), frames, 0.85, 0.08)
    with pytest.raises(ExportCheckError, match="score difference"):
        check("scores", _Fixed(reference, "ref"), _Fixed([_dets([[0, 0, 100, 100], [200, 200, 260, 300]],
                                                                [0.5, 0.3], [2, 7])], "c"), frames, 0.85, 0.08)


def test_missing_source_or_dawn_is_a_clear_error(tmp_path, capsys):
    assert export_detector.main(["--source", str(tmp_path / "nothing"), "--out", str(tmp_path / "out")]) == 2
    assert "no OpenVINO IR" in capsys.readouterr().err
    if MODEL.is_dir():
        assert export_detector.main(["--source", str(MODEL), "--dawn", str(tmp_path), "--out", str(tmp_path)]) == 2
        assert "no DAWN images" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@needs_model
def test_read_back_fills_every_weight_of_the_fused_model():
    from cadenet_evaluation.export_detector import read_ir_weights
    from cadenet_common.model_files import openvino_xml

    weights = read_ir_weights(openvino_xml(MODEL))
    model = torch_model_from_ir(MODEL)
    state = model.state_dict()
    assert set(weights) == set(state) and len(state) == 175
    assert np.allclose(state["model.0.conv.weight"].numpy().ravel(), weights["model.0.conv.weight"].ravel())
    assert model.names[2] == "car" and len(model.names) == 80


def _frames():
    from cadenet_datasets.dawn import load_image
    import cv2

    paths = [DAWN / "Sand" / "sand_storm-307.jpg", DAWN / "Fog" / "foggy-058.jpg", DAWN / "Rain" / "rain_storm-001.jpg"]
    if not all(p.is_file() for p in paths):
        pytest.skip(f"DAWN images not found under {DAWN}")
    images = [load_image(p) for p in paths]
    return images + [np.ascontiguousarray(cv2.resize(i, (480, 640))) for i in images]  # and portrait 3:4


@needs_model
def test_any_shape_the_model_reports_works(tmp_path):
    """A float IR traced at 320 x 224 from the read-back weights: its shape is read from the IR, its boxes agree."""
    import openvino
    import torch
    from ultralytics.nn.modules import Detect

    model = torch_model_from_ir(MODEL)
    for module in model.modules():
        if isinstance(module, Detect):
            module.export, module.format, module.shape = True, "openvino", None
    folder = tmp_path / "yolo11n_320x224_openvino_model"
    folder.mkdir()
    example = torch.zeros(1, 3, 224, 320)
    ir = openvino.convert_model(torch.jit.trace(model, example, check_trace=False), input=[1, 3, 224, 320],
                                example_input=example)
    openvino.save_model(ir, str(folder / "model.xml"))
    small = Detector(str(folder), confidence=0.1)
    assert small.input_shape == (224, 320) and small.scale_for(1280, 720) == pytest.approx(0.25)
    torch_same = export_detector.TorchDetector(model, (224, 320))
    frames = _frames()
    result = agreement([torch_same.detect(f) for f in frames], [small.detect(f) for f in frames])
    assert result["reference_boxes"] >= 3 and min(result["reference_found"], result["candidate_found"]) >= 0.95
    assert result["mean_score_difference"] < 0.01  # the same float weights: the same boxes and scores
    for frame in frames:
        out = small.detect(frame)
        assert (out.boxes[:, [0, 2]] <= frame.shape[1]).all() and (out.boxes[:, [1, 3]] <= frame.shape[0]).all()
    shipped = Detector(str(MODEL), confidence=0.1)
    coarse = agreement([shipped.detect(f) for f in frames], [small.detect(f) for f in frames])
    assert coarse["candidate_found"] >= 0.6, coarse  # at half the scale fewer boxes, but the ones it has are there
