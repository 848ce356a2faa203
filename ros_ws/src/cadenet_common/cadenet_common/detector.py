"""
The detector wrapper every stream uses: Ultralytics YOLO in, :class:`Detections` out.

Weights resolve in this order (first hit wins):
  1. the ``model`` argument as a path (an OpenVINO IR folder, a ``.pt``, ``.onnx``, ...);
  2. a file or folder of that name (also ``<name>.pt``, ``<name>_openvino_model``,
     ``<name>_int8_openvino_model``) in ``$CADENET_MODEL_DIR``, then ``$CADENET_SHARED/models``,
     then ``../shared/models`` beside the repository;
  3. the standard Ultralytics download of ``<name>.pt`` (needs the internet).
If none works, :class:`ModelNotFoundError` says where the weights were looked for and where
to put them.

No code runs from a model file. OpenVINO IR, ONNX and TensorRT files hold no Python objects; a
``.pt`` checkpoint is a pickle, which could run anything when unpickled, so it is loaded only
through Ultralytics' restricted loader (``torch.load(weights_only=True)`` against an allow-list
of its own model classes); a checkpoint that references anything else is refused with
:class:`UnsafeModelError`, which names the safe formats.
"""
from __future__ import annotations

from functools import partial
import os
import pathlib
import time
from typing import Sequence

import numpy as np

from cadenet_common.detections import COCO_NAMES, Detections
from cadenet_common.shared_data import repository_shared_dir

DEFAULT_MODEL = "yolo11n"
_SUFFIXES = ("", ".pt", "_openvino_model", "_int8_openvino_model", ".onnx")


class ModelNotFoundError(FileNotFoundError):
    """No weights for the requested model; the message says where to put them."""


class UnsafeModelError(ValueError):
    """A model file that could run code when loaded (a pickle referencing unknown objects); refused."""


SAFE_FORMATS = ("an OpenVINO export folder (yolo export format=openvino)", "ONNX (.onnx)",
                "a TensorRT engine (.engine)", "an official Ultralytics .pt checkpoint (loaded weights-only)")


def _restricted_yolo(path: str, task: str = "detect"):
    """Return ``ultralytics.YOLO(path)`` with pickled checkpoints loaded weights-only (no code runs)."""
    import ultralytics.nn.tasks as tasks  # heavy import, kept out of module import time
    from ultralytics import YOLO

    tasks.SAFE_LOAD = True  # the process-wide switch of Ultralytics' restricted loader (ULTRALYTICS_SAFE_LOAD)
    try:
        return YOLO(path, task=task)
    except TypeError as error:
        if "outside the supported" in str(error) or "weights_only" in str(error):
            raise UnsafeModelError(
                f"refused to load {path}: it is a pickle that references objects outside the allow-list of "
                f"Ultralytics model classes, and unpickling it could run code. Use one of: "
                f"{'; '.join(SAFE_FORMATS)}.") from None
        raise


def model_search_dirs() -> list[pathlib.Path]:
    dirs = []
    if os.environ.get("CADENET_MODEL_DIR"):
        dirs.append(pathlib.Path(os.environ["CADENET_MODEL_DIR"]))
    if os.environ.get("CADENET_SHARED"):
        dirs.append(pathlib.Path(os.environ["CADENET_SHARED"]) / "models")
    shared = repository_shared_dir()
    if shared is not None:
        dirs.append(shared / "models")
    unique = []
    for d in dirs:
        if d not in unique:
            unique.append(d)
    return unique


def resolve_local_model(model: str) -> pathlib.Path | None:
    """Return the local weights for ``model`` (path or name), or None."""
    path = pathlib.Path(os.path.expanduser(model))
    if path.exists():
        return path
    stem = path.name
    for suffix in (".pt", ".onnx"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
    for directory in model_search_dirs():
        for suffix in _SUFFIXES:
            candidate = directory / f"{stem}{suffix}"
            if candidate.exists():
                return candidate
    return None


def load_yolo(model: str = DEFAULT_MODEL, allow_download: bool = True):
    """Return an ``ultralytics.YOLO`` for a path or name, resolving local weights first."""
    local = resolve_local_model(model)
    if local is not None:
        return _restricted_yolo(str(local)), str(local)
    tried = [str(d) for d in model_search_dirs()]
    name = pathlib.Path(model).name
    if allow_download and os.sep not in model:
        standard = name if name.endswith(".pt") else f"{name}.pt"
        try:
            return _restricted_yolo(standard), standard
        except UnsafeModelError:
            raise
        except Exception as error:  # no internet, unknown name, ...
            download_error = f"; the standard download of {standard!r} failed: {error}"
    else:
        download_error = ""
    raise ModelNotFoundError(
        f"no weights for model {model!r}: not a path, not in {tried or ['(no model dirs)']}"
        f"{download_error}. Put the weights (a .pt file or an OpenVINO export folder) into "
        f"$CADENET_MODEL_DIR or ../shared/models, or pass the full path as the model parameter.")


class Detector:
    """YOLO detector: ``detect(bgr) -> Detections`` at a fixed confidence and NMS IoU."""

    def __init__(self, model: str = DEFAULT_MODEL, confidence: float = 0.25, iou: float = 0.45,
                 image_size: int = 640, device: str = "cpu",
                 classes: Sequence[int] | None = None, stream: int = 0,
                 allow_download: bool = True):
        if not 0.0 <= confidence <= 1.0 or not 0.0 <= iou <= 1.0:
            raise ValueError(f"confidence {confidence} and iou {iou} must lie in [0, 1]")
        self.model, self.source = load_yolo(model, allow_download)
        self.confidence = confidence
        self.iou = iou
        self.image_size = image_size
        self.device = device
        self.classes = list(classes) if classes else None
        self.stream = stream
        names = getattr(self.model, "names", None) or {}
        self.names = tuple(names[i] for i in range(len(names))) if names else COCO_NAMES
        self.last_inference_time = 0.0

    def detect(self, bgr: np.ndarray) -> Detections:
        """Detect objects in one uint8 BGR frame (H, W, 3)."""
        if not isinstance(bgr, np.ndarray) or bgr.dtype != np.uint8 or bgr.ndim != 3 or bgr.shape[2] != 3:
            raise ValueError(f"detector needs a uint8 HxWx3 BGR frame, got "
                             f"{getattr(bgr, 'dtype', type(bgr))} {getattr(bgr, 'shape', '')}")
        start = time.perf_counter()
        result = self.model.predict(bgr, conf=self.confidence, iou=self.iou, imgsz=self.image_size,
                                    device=self.device, classes=self.classes, verbose=False)[0]
        self.last_inference_time = time.perf_counter() - start
        boxes = result.boxes
        return Detections(
            boxes=boxes.xyxy.cpu().numpy(), scores=boxes.conf.cpu().numpy(),
            class_ids=boxes.cls.cpu().numpy().astype(np.int32), streams=self.stream,
            names=self.names)

    def warm_up(self, height: int = 720, width: int = 1280) -> None:
        self.detect(np.zeros((height, width, 3), np.uint8))

    def limit_threads(self, threads: int) -> str:
        """
        Run inference on ``threads`` CPU threads (torch, and OpenVINO by recompiling its model).

        Lets a background stream leave cores to the safety stream. Ultralytics' OpenVINO backend
        compiles with its own Core and no thread limit, so the compiled model is rebuilt with
        ``INFERENCE_NUM_THREADS``. Needs the predictor to exist (after one inference, e.g.
        ``warm_up``); relies on ultralytics' backend attributes. Returns what was done.
        """
        import torch

        torch.set_num_threads(threads)
        predictor = getattr(self.model, "predictor", None)
        backend = getattr(getattr(predictor, "model", None), "backend", None)
        if getattr(backend, "ov_compiled_model", None) is None:
            return f"torch threads {threads}"
        import openvino

        source = pathlib.Path(self.source)
        xml = source if source.is_file() else next(source.glob("*.xml"), None)
        if xml is None:
            return f"torch threads {threads}; OpenVINO model file not found under {source}, its threads unchanged"
        core = openvino.Core()
        config = {"PERFORMANCE_HINT": "LATENCY", "INFERENCE_NUM_THREADS": int(threads)}
        backend.compile_model = partial(core.compile_model, device_name="CPU", config=config)
        backend.ov_compiled_model = backend.compile_model(core.read_model(model=str(xml),
                                                                          weights=xml.with_suffix(".bin")))
        return f"torch threads {threads}, OpenVINO INFERENCE_NUM_THREADS {threads}"
