"""Weight resolution and the real detector (the offline YOLO11n from ../shared/models)."""

import numpy as np
import pytest

from cadenet_common import detector as detector_module
from cadenet_common.detector import Detector, ModelNotFoundError, resolve_local_model
from cadenet_common.shared_data import shared_dir
from cadenet_testing import offline_model_dir

MODEL = offline_model_dir()
DAWN = shared_dir() / "dawn"


def test_local_dir_resolves_before_download(tmp_path, monkeypatch):
    (tmp_path / "mydet_openvino_model").mkdir()
    (tmp_path / "other.pt").write_bytes(b"x")
    monkeypatch.setenv("CADENET_MODEL_DIR", str(tmp_path))
    assert resolve_local_model("mydet") == tmp_path / "mydet_openvino_model"
    assert resolve_local_model("other.pt") == tmp_path / "other.pt"
    assert resolve_local_model(str(tmp_path / "other.pt")) == tmp_path / "other.pt"
    assert resolve_local_model("nothing_like_it") is None


def test_missing_model_error_says_where_to_put_it(monkeypatch, tmp_path):
    monkeypatch.setenv("CADENET_MODEL_DIR", str(tmp_path))
    with pytest.raises(ModelNotFoundError, match="Put the weights"):
        detector_module.load_yolo(str(tmp_path / "missing" / "yolo.pt"), allow_download=False)


def test_bad_thresholds_are_rejected():
    with pytest.raises(ValueError):
        Detector(model="never_loaded", confidence=1.5)  # checked before any weights are read


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_real_yolo11n_finds_cars_on_a_dawn_image():
    from cadenet_common.dawn import load_image

    image_path = DAWN / "Fog" / "foggy-058.jpg"
    if not image_path.is_file():
        pytest.skip(f"DAWN image {image_path} not found")
    det = Detector(str(MODEL))
    out = det.detect(load_image(image_path))
    assert len(out) >= 3 and (out.class_ids == 2).sum() >= 3, "expected several cars"
    assert (out.scores >= 0.25).all()
    with pytest.raises(ValueError, match="uint8 HxWx3"):
        det.detect(np.zeros((10, 10), np.uint8))


class _Payload:
    """Unpickling this runs a shell command: what a crafted model:=evil.pt would do."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        import os

        return os.system, (f"touch {self.marker}",)


def test_a_malicious_checkpoint_runs_nothing_and_is_refused(tmp_path):
    import torch

    from cadenet_common.detector import UnsafeModelError

    marker = tmp_path / "payload_ran"
    evil = tmp_path / "evil.pt"
    torch.save({"model": _Payload(marker)}, evil)
    with pytest.raises(UnsafeModelError, match="OpenVINO"):
        Detector(str(evil), allow_download=False)
    assert not marker.exists(), "the checkpoint's payload ran"


def test_a_genuine_ultralytics_checkpoint_loads_weights_only(tmp_path):
    # Random weights (no COCO .pt offline): plumbing only, that the allow-list admits a real checkpoint.
    import torch
    from ultralytics.nn.tasks import DetectionModel

    model = DetectionModel("yolo11n.yaml", nc=80, verbose=False)
    path = tmp_path / "random_yolo11n.pt"
    torch.save({"model": model.half(), "train_args": {}, "date": "", "version": "8"}, path)
    detector = Detector(str(path), image_size=320, allow_download=False)
    out = detector.detect(np.zeros((240, 320, 3), np.uint8))
    assert out.boxes.shape[1] == 4 and detector.source == str(path)
