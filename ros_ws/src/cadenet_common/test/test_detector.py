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
