"""Weight resolution and the real detector (the offline YOLO11n from ../shared/models)."""

import numpy as np
import pytest

from cadenet_common import model_files
from cadenet_common.detector import Detector
from cadenet_common.model_files import ModelNotFoundError, resolve_local_model
from cadenet_common.shared_data import shared_dir
from cadenet_testing import offline_model_dir

MODEL = offline_model_dir()
DAWN = shared_dir() / "dawn"


def _read_image(path) -> np.ndarray:
    """Read a DAWN image as BGR (the DAWN reader itself lives on the offline side, cadenet_datasets)."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, f"cannot decode {path}"
    return image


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
        model_files.load_yolo(str(tmp_path / "missing" / "yolo.pt"), allow_download=False)


def test_bad_thresholds_are_rejected():
    with pytest.raises(ValueError):
        Detector(model="never_loaded", confidence=1.5)  # checked before any weights are read


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_real_yolo11n_finds_cars_on_a_dawn_image():
    image_path = DAWN / "Fog" / "foggy-058.jpg"
    if not image_path.is_file():
        pytest.skip(f"DAWN image {image_path} not found")
    det = Detector(str(MODEL))
    out = det.detect(_read_image(image_path))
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

    from cadenet_common.model_files import UnsafeModelError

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


# --- shaped like its input (issue 18): the model's own input shape, letterboxed, boxes mapped back exactly ---

FRAME_SIZES = [(720, 1280), (1080, 1920), (480, 640), (1280, 720), (900, 500), (300, 300), (675, 1280)]
INPUT_SHAPES = [(640, 640), (384, 640), (736, 1280), (544, 960), (224, 320)]


@pytest.mark.parametrize("input_shape", INPUT_SHAPES)
@pytest.mark.parametrize("frame", FRAME_SIZES)
def test_letterbox_is_ultralytics_and_its_inverse_is_exact(frame, input_shape):
    from ultralytics.data.augment import LetterBox

    from cadenet_common.detector import Letterbox, PAD_VALUE

    rng = np.random.default_rng(frame[0] * 7 + input_shape[1])
    image = rng.integers(0, 255, (*frame, 3), dtype=np.uint8)
    box = Letterbox(*frame, *input_shape)
    ours = box.apply(image, np.full((*input_shape, 3), PAD_VALUE, np.uint8))
    theirs = LetterBox(input_shape, auto=False)(image=image)
    assert ours.shape == theirs.shape and np.array_equal(ours, theirs), "not Ultralytics' letterbox"
    # a box drawn in frame pixels, taken to input pixels by the resize's own geometry, comes back exactly
    frame_boxes = rng.uniform(0, 1, (50, 4)).astype(np.float32) * np.array([frame[1], frame[0]] * 2, np.float32)
    frame_boxes = np.sort(frame_boxes.reshape(50, 2, 2), axis=1).reshape(50, 4)
    sx, sy = box.scale_xy
    forward = frame_boxes * np.array([sx, sy, sx, sy], np.float32) + np.array([box.left, box.top] * 2, np.float32)
    np.testing.assert_allclose(box.to_frame(forward), frame_boxes, atol=1e-3)
    assert box.to_frame(np.array([[-50, -50, 1e5, 1e5]], np.float32)).tolist() == [[0, 0, frame[1], frame[0]]]


def test_decode_matches_ultralytics_nms():
    import torch
    from ultralytics.utils.nms import non_max_suppression

    from cadenet_common.detector import decode_yolo

    rng = np.random.default_rng(3)
    anchors = 2000
    xy = rng.uniform(0, 640, (2, anchors))
    wh = rng.uniform(5, 120, (2, anchors))
    scores = rng.uniform(0, 1, (80, anchors)) ** 8  # mostly low, some high: overlapping boxes of many classes
    output = np.concatenate([xy, wh, scores]).astype(np.float32)
    for classes in (None, [2, 7]):
        boxes, confidences, class_ids = decode_yolo(output, 0.25, 0.45, classes)
        reference = non_max_suppression(torch.from_numpy(output[None]), 0.25, 0.45, classes=classes)[0].numpy()
        assert len(boxes) == len(reference) > 5
        order = np.lexsort((reference[:, 0], -reference[:, 4]))
        mine = np.lexsort((boxes[:, 0], -confidences))
        np.testing.assert_allclose(boxes[mine], reference[order, :4], atol=1e-3)
        np.testing.assert_allclose(confidences[mine], reference[order, 4], atol=1e-6)
        assert np.array_equal(class_ids[mine], reference[order, 5].astype(int))


def _dawn_frames():
    """DAWN frames cropped and resized to several sizes and aspects (16:9, 4:3, portrait, square, 1080p)."""
    import cv2

    paths = [DAWN / "Sand" / "sand_storm-307.jpg", DAWN / "Fog" / "foggy-058.jpg", DAWN / "Rain" / "rain_storm-001.jpg"]
    if not all(p.is_file() for p in paths):
        pytest.skip(f"DAWN images not found under {DAWN}")
    images = [_read_image(p) for p in paths]
    frames = []
    for image, (height, width) in zip(images * 3, FRAME_SIZES):
        h, w = image.shape[:2]
        crop = image[:, : min(w, int(h * width / height))] if width / height < w / h else image
        frames.append(np.ascontiguousarray(cv2.resize(crop, (width, height))))
    return frames


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_own_openvino_path_gives_ultralytics_boxes_at_every_frame_size():
    from ultralytics import YOLO

    detector = Detector(str(MODEL))
    assert detector.runtime is not None and detector.input_shape == (640, 640)
    reference = YOLO(str(MODEL), task="detect")
    total = 0
    for frame in _dawn_frames():
        ours = detector.detect(frame)
        theirs = reference.predict(frame, imgsz=640, conf=0.25, iou=0.45, verbose=False)[0].boxes
        assert len(ours) == len(theirs), f"frame {frame.shape}"
        order = np.argsort(-theirs.conf.numpy(), kind="stable")
        np.testing.assert_allclose(ours.boxes, theirs.xyxy.numpy()[order], atol=0.5)  # theirs: nominal scale
        np.testing.assert_allclose(ours.scores, theirs.conf.numpy()[order], atol=1e-5)
        total += len(ours)
    assert total >= 10


def _agreement(reference, candidate, iou=0.6):
    """Share of the reference's boxes (conf >= 0.35) the candidate finds (same class, IoU >= iou)."""
    from cadenet_common.detections import iou_matrix

    strong = reference.select(reference.scores >= 0.35)
    if not len(strong):
        return 1.0, 0
    if not len(candidate):
        return 0.0, len(strong)
    overlap = iou_matrix(strong.boxes, candidate.boxes)
    overlap[strong.class_ids[:, None] != candidate.class_ids[None, :]] = 0
    return float((overlap.max(1) >= iou).mean()), len(strong)


def _generated(name: str):
    from cadenet_common.model_files import resolve_local_model

    path = resolve_local_model(name)
    if path is None:
        pytest.skip(f"{name} not generated: `make models` writes it (data/models)")
    return path


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
@pytest.mark.parametrize("name,shape", [("yolo11n_640x384", (384, 640))])
def test_generated_16_9_model_agrees_with_the_640_model_on_every_frame_shape(name, shape):
    path = _generated(name)
    detector = Detector(str(path))
    assert detector.input_shape == shape
    shipped = Detector(str(MODEL))
    results = [(_agreement(shipped.detect(f), detector.detect(f)), _agreement(detector.detect(f), shipped.detect(f)))
               for f in _dawn_frames()]
    found = np.array([[a[0], b[0]] for a, b in results])
    weights = np.array([[a[1], b[1]] for a, b in results])
    assert weights.sum() >= 10
    agreement = (found * weights).sum(0) / np.maximum(weights.sum(0), 1)
    assert (agreement >= 0.85).all(), f"boxes found both ways: {agreement}"


def test_choose_model_falls_back_with_a_reason(tmp_path, monkeypatch):
    from cadenet_common.model_files import choose_model

    monkeypatch.setenv("CADENET_MODEL_DIR", str(tmp_path))
    model, why = choose_model("yolo11n_does_not_exist_640x384", "yolo11n")
    assert model == "yolo11n" and "make models" in why and str(tmp_path) in why
    (tmp_path / "mine_openvino_model").mkdir()
    assert choose_model("mine", "yolo11n") == ("mine", "")
    assert choose_model("yolo11n_does_not_exist", "") == ("yolo11n_does_not_exist", "")
    assert choose_model("/nowhere/weights.pt", "yolo11n") == ("/nowhere/weights.pt", "")  # asked for: refused later


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_a_family_of_shapes_detects_each_frame_at_the_cheapest_full_scale_input():
    path = _generated("yolo11n_640x384")
    family = Detector(f"{path},{MODEL}")
    assert family.input_shapes == [(384, 640), (640, 640)] and family.scale_for(1280, 1024) == 0.5
    assert family.shape_for(1280, 720) == (384, 640) and family.shape_for(1280, 675) == (384, 640)
    assert family.shape_for(1280, 1024) == (640, 640) and family.shape_for(720, 1280) == (640, 640)
    singles = {(384, 640): Detector(str(path)), (640, 640): Detector(str(MODEL))}
    for frame in _dawn_frames():
        shape = family.shape_for(frame.shape[1], frame.shape[0])
        mine, single = family.detect(frame), singles[shape].detect(frame)
        np.testing.assert_array_equal(mine.boxes, single.boxes)
        if family.scale_for(frame.shape[1], frame.shape[0]) >= 1.0:  # enlarged, not shrunk: no cheaper view
            assert family.last_view() is None
            continue
        view, scale = family.last_view()
        assert view.shape[:2] == (round(frame.shape[0] * scale[1]), round(frame.shape[1] * scale[0]))
        assert abs(scale[0] - family.scale_for(frame.shape[1], frame.shape[0])) < 0.01
    with pytest.raises(ModelNotFoundError, match="family"):
        Detector(f"{MODEL},not_a_model_anywhere")


def test_choose_model_keeps_the_family_members_that_exist(tmp_path, monkeypatch):
    from cadenet_common.model_files import choose_model

    monkeypatch.setenv("CADENET_MODEL_DIR", str(tmp_path))
    (tmp_path / "a_openvino_model").mkdir()
    model, why = choose_model("a,b_missing,c_missing", "a")
    assert model == "a" and "b_missing" in why
    model, why = choose_model("a,b_missing", "fallback")
    assert model == "a,fallback" and "b_missing" in why


def test_a_failed_download_is_not_tried_again_for_a_while(tmp_path, monkeypatch):
    import os
    import time

    monkeypatch.setenv("CADENET_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CADENET_MODEL_DIR", str(tmp_path / "models"))
    tries = []

    def offline(path, task="detect"):
        tries.append(path)
        raise ConnectionError("no network")

    monkeypatch.setattr(model_files, "_restricted_yolo", offline)
    with pytest.raises(ModelNotFoundError, match="download of 'not_here_anywhere.pt' failed: no network"):
        model_files.load_yolo("not_here_anywhere")
    with pytest.raises(ModelNotFoundError, match="failed [0-9]+ s ago, not tried again"):
        model_files.load_yolo("not_here_anywhere")  # a restart a moment later: no second wait on the network
    assert tries == ["not_here_anywhere.pt"]
    marker = tmp_path / "failed_downloads" / "not_here_anywhere.pt"
    old = time.time() - model_files.DOWNLOAD_RETRY_S - 1
    os.utime(marker, (old, old))
    with pytest.raises(ModelNotFoundError, match="failed: no network"):
        model_files.load_yolo("not_here_anywhere")
    assert len(tries) == 2


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_a_cached_compile_detects_exactly_as_a_fresh_one_and_a_damaged_blob_is_compiled_again(tmp_path):
    image_path = DAWN / "Fog" / "foggy-058.jpg"
    frame = _read_image(image_path) if image_path.is_file() else \
        np.random.default_rng(3).integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    fresh = Detector(str(MODEL), threads=1).detect(frame)
    cache = tmp_path / "nested" / "cache"
    first = Detector(str(MODEL), threads=1, compiled_cache=str(cache))
    assert first.cache_dir == cache and str(cache) in first.cache_note
    detections = [first.detect(frame)]  # compiled on its first frame, and written to the cache
    blobs = sorted(cache.glob("*.blob"))
    assert blobs, "OpenVINO wrote no compiled blob"
    for blob in blobs:  # a blob cut short (a process killed while writing it): compiled again, not a failure
        blob.chmod(0o600)
        blob.write_bytes(blob.read_bytes()[:1000])
    detections.append(Detector(str(MODEL), threads=1, compiled_cache=str(cache)).detect(frame))
    for cached in detections:
        np.testing.assert_array_equal(cached.boxes, fresh.boxes)
        np.testing.assert_array_equal(cached.scores, fresh.scores)
        np.testing.assert_array_equal(cached.class_ids, fresh.class_ids)
    assert all(blob.stat().st_size > 1000 for blob in cache.glob("*.blob")), "the damaged blob was not rewritten"


def test_an_unusable_compiled_cache_is_said_and_left_out(tmp_path):
    from cadenet_common.detector import prepare_compiled_cache

    assert prepare_compiled_cache("") == (None, "no compiled-model cache")
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    path, note = prepare_compiled_cache(str(blocker / "cache"))
    assert path is None and "not used" in note and str(blocker) in note
    path, note = prepare_compiled_cache(str(tmp_path / "made"))
    assert path == tmp_path / "made" and path.is_dir()


@pytest.mark.skipif(not (MODEL.is_dir() and resolve_local_model("yolo11n_640x384") is not None),
                    reason="needs the offline YOLO11n and its 16:9 export (make models)")
def test_a_family_compiles_only_the_shapes_its_frames_need():
    detector = Detector("yolo11n_640x384,yolo11n", threads=1)
    assert [runtime.compiled for runtime in detector.runtimes] == [False, False]  # read and checked, not compiled
    detector.warm_up(720, 1280)  # a 16:9 camera: the 640 x 384 member only
    assert [runtime.compiled for runtime in detector.runtimes] == [True, False]
    detector.detect(np.zeros((480, 480, 3), np.uint8))  # a square frame: the 640 x 640 member, on first sight
    assert [runtime.compiled for runtime in detector.runtimes] == [True, True]
    assert detector.limit_threads(2) == "OpenVINO INFERENCE_NUM_THREADS 2"
    assert all(runtime.threads == 2 and runtime.compiled for runtime in detector.runtimes)
