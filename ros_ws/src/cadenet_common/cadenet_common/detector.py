"""
The detector wrapper every stream uses: Ultralytics YOLO in, :class:`Detections` out.

Its weights are found and loaded by :mod:`cadenet_common.model_files` (a local path first, then the standard
download; a missing model is a clear error; no code runs from a model file).

Shaped like its input. An OpenVINO IR runs in this module's own path: the frame is letterboxed to the
model's own static input (``input_shape``, height x width, read from the IR: 640 x 640 for the shipped
export, 384 x 640 for the 16:9 one), inferred, decoded and NMS'd with numpy/OpenCV, and the boxes are mapped
back by the exact inverse of the letterbox (the resize's own per-axis scale and the pad). Other formats
(``.pt``, ONNX, TensorRT) go through Ultralytics' predict at ``image_size``.

Compiled once per machine. With ``compiled_cache`` (the nodes' ``compiled_model_cache`` parameter), OpenVINO keeps
each compiled IR there and a later start imports it instead of compiling again (1.0 s against 0.3 s per IR on a
quiet core of this kind; a restart under load waits for the CPU once, not for every compile). OpenVINO keys the
blob by the model, its configuration and the device, and compiles afresh over a stale or damaged one.
"""
from __future__ import annotations

from functools import partial
import os
import pathlib
import time
from typing import Sequence

import numpy as np

from cadenet_common.detections import COCO_NAMES, Detections
from cadenet_common.model_files import (DEFAULT_MODEL, load_yolo, model_names, model_search_dirs, ModelNotFoundError,
                                        openvino_xml, resolve_local_model)
from cadenet_common.parameters import ParameterSpec

COMPILED_MODEL_CACHE = ParameterSpec(
    "compiled_model_cache", "~/.cache/cadenet/openvino",
    "folder where OpenVINO keeps the compiled detector, so that a start or restart imports it instead of compiling "
    "(a third of the time per model); created if missing, not used (said in the log) where it cannot be; "
    "empty = compile at every start")


PAD_VALUE = 114  # Ultralytics' letterbox grey: what the models were trained and exported with


class Letterbox:
    """
    A frame of any size scaled into a fixed (height, width) input with its aspect kept, the rest grey.

    The same geometry as Ultralytics' ``LetterBox(auto=False)``: scale ``min(H / h, W / w)``, the resized size
    rounded, the padding split around it. :meth:`to_frame` is the exact inverse: input pixels back to frame
    pixels with the resize's own scale per axis (rounding makes it differ from the nominal scale by up to half
    a pixel over the frame), clipped to the frame.
    """

    def __init__(self, frame_height: int, frame_width: int, input_height: int, input_width: int):
        scale = min(input_height / frame_height, input_width / frame_width)
        self.resized = (max(1, round(frame_width * scale)), max(1, round(frame_height * scale)))  # (w, h)
        self.left = round((input_width - self.resized[0]) / 2 - 0.1)
        self.top = round((input_height - self.resized[1]) / 2 - 0.1)
        self.frame = (frame_height, frame_width)
        self.input = (input_height, input_width)
        self.scale_xy = (self.resized[0] / frame_width, self.resized[1] / frame_height)

    def apply(self, bgr: np.ndarray, canvas: np.ndarray) -> np.ndarray:
        """Write the letterboxed ``bgr`` into ``canvas`` (input_height x input_width x 3, padding already grey)."""
        import cv2

        x, y, (w, h) = self.left, self.top, self.resized
        target = canvas[y:y + h, x:x + w]
        if (w, h) == (bgr.shape[1], bgr.shape[0]):
            target[...] = bgr
        else:
            cv2.resize(bgr, (w, h), dst=target, interpolation=cv2.INTER_LINEAR)
        return canvas

    def to_frame(self, boxes: np.ndarray) -> np.ndarray:
        """Map (N, 4) x1, y1, x2, y2 boxes from input pixels to frame pixels."""
        sx, sy = self.scale_xy
        out = (boxes - np.array([self.left, self.top, self.left, self.top], np.float32)) / \
            np.array([sx, sy, sx, sy], np.float32)
        height, width = self.frame
        np.clip(out[:, 0::2], 0, width, out=out[:, 0::2])
        np.clip(out[:, 1::2], 0, height, out=out[:, 1::2])
        return out


def decode_yolo(output: np.ndarray, confidence: float, iou: float, classes: Sequence[int] | None = None,
                max_det: int = 300) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return boxes (x1, y1, x2, y2, input px), scores and class ids of one YOLO head output (4 + C, N).

    As Ultralytics' ``non_max_suppression`` (one label per box, the best class above ``confidence``, the
    ``classes`` filter before NMS, class-aware NMS at ``iou``, at most ``max_det`` boxes), vectorised with
    numpy and OpenCV's batched NMS.
    """
    import cv2

    scores_all = output[4:]
    best = scores_all.argmax(0)
    scores = scores_all[best, np.arange(scores_all.shape[1])]
    keep = scores > confidence
    if classes:
        keep &= np.isin(best, np.asarray(classes))
    xywh, scores, class_ids = output[:4, keep].T, scores[keep], best[keep].astype(np.int32)
    boxes = np.empty((len(scores), 4), np.float32)
    boxes[:, :2] = xywh[:, :2] - xywh[:, 2:] / 2
    boxes[:, 2:] = xywh[:, :2] + xywh[:, 2:] / 2
    if len(scores) == 0:
        return boxes, scores.astype(np.float32), class_ids
    rects = np.concatenate([boxes[:, :2], boxes[:, 2:] - boxes[:, :2]], axis=1).astype(np.float64)
    chosen = np.asarray(cv2.dnn.NMSBoxesBatched(rects, scores.astype(np.float32), class_ids, confidence, iou),
                        np.int64).reshape(-1)
    chosen = chosen[np.argsort(-scores[chosen], kind="stable")][:max_det]
    return boxes[chosen], scores[chosen].astype(np.float32), class_ids[chosen]


class OpenVinoYolo:
    """
    A static-shape YOLO OpenVINO IR, compiled for the CPU: ``infer(input_uint8_bgr) -> (4 + C, N)``.

    The input's conversion (uint8 BGR HxWx3 to float RGB 1x3xHxW in [0, 1]) is part of the compiled model
    (OpenVINO's pre-processing), so the letterboxed frame goes in as it is, without a float copy in Python.
    The IR is read (its shape checked) at once and compiled on its first inference: of a family of shapes, a
    camera of one aspect needs one, and a start or restart compiles only that one (under load, about 1 s each).
    """

    def __init__(self, xml: pathlib.Path, threads: int = 0, cache_dir: pathlib.Path | None = None):
        import openvino

        self.xml = xml
        self.core = openvino.Core()
        if cache_dir is not None:
            self.core.set_property({"CACHE_DIR": str(cache_dir)})
        self.model = self.core.read_model(str(xml))
        shape = self.model.input(0).get_partial_shape()
        if shape.is_dynamic or len(shape) != 4:
            raise ValueError(f"{xml}: input shape {shape} is not a static 1x3xHxW")
        self.input_shape = (int(shape[2].get_length()), int(shape[3].get_length()))  # (height, width)
        self.names = model_names(xml)
        from openvino.preprocess import ColorFormat, PrePostProcessor

        steps = PrePostProcessor(self.model)
        steps.input().tensor().set_element_type(openvino.Type.u8).set_layout(openvino.Layout("NHWC")) \
            .set_color_format(ColorFormat.BGR)
        steps.input().model().set_layout(openvino.Layout("NCHW"))
        steps.input().preprocess().convert_element_type(openvino.Type.f32).convert_color(ColorFormat.RGB) \
            .scale(255.0)
        self.model = steps.build()
        self.threads = int(threads)
        self.compiled_model = self.request = None  # compiled on the first inference

    @property
    def compiled(self) -> bool:
        return self.request is not None

    def compile_for(self, threads: int = 0) -> None:
        """Run inference on ``threads`` CPU threads (0: OpenVINO's choice), compiling again if already compiled."""
        self.threads = int(threads)
        if self.request is not None:
            self.compile_now()

    def compile_now(self) -> None:
        # OpenVINO pins its inference threads to cores by default; the launcher sets the process's cores and the
        # kernel must stay free to move a thread off a core the real-time safety stream has taken (pinned, two
        # detectors of one process on two free cores ran one at a time)
        config = {"PERFORMANCE_HINT": "LATENCY", "ENABLE_CPU_PINNING": False}
        if self.threads > 0:
            config["INFERENCE_NUM_THREADS"] = self.threads
        self.compiled_model = self.core.compile_model(self.model, "CPU", config)
        self.request = self.compiled_model.create_infer_request()

    def infer(self, canvas: np.ndarray) -> np.ndarray:
        if self.request is None:
            self.compile_now()
        self.request.infer({0: canvas[None]})
        return self.request.get_output_tensor(0).data[0]


def prepare_compiled_cache(folder: str | os.PathLike | None) -> tuple[pathlib.Path | None, str]:
    """Return the compiled-model cache folder (``~`` expanded, created) and a note for the log; None when off."""
    if not folder or not str(folder).strip():
        return None, "no compiled-model cache"
    path = pathlib.Path(os.path.expandvars(str(folder).strip())).expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(f"{path} is not writable")
    except OSError as error:  # a read-only home (a container): compile at every start, and say so
        return None, f"compiled-model cache {str(folder)!r} not used ({type(error).__name__}: {error})"
    return path, f"compiled-model cache {path}"


class Detector:
    """
    YOLO detector: ``detect(bgr) -> Detections`` at a fixed confidence and NMS IoU.

    ``model`` may name several OpenVINO IRs of the same weights at different input shapes, comma-separated
    (``yolo11n_640x384,yolo11n_640x448,yolo11n``): each frame then goes to the one that sees it at the largest
    scale, and of those to the smallest input (a 16:9 frame to 640 x 384, a 5:4 one to 640 x 512, a square one to
    640 x 640): the detector shaped like its input, whatever the camera's aspect.
    """

    def __init__(self, model: str = DEFAULT_MODEL, confidence: float = 0.25, iou: float = 0.45,
                 image_size: int = 640, device: str = "cpu",
                 classes: Sequence[int] | None = None, stream: int = 0,
                 allow_download: bool = True, threads: int = 0,
                 compiled_cache: str | os.PathLike | None = None):
        if not 0.0 <= confidence <= 1.0 or not 0.0 <= iou <= 1.0:
            raise ValueError(f"confidence {confidence} and iou {iou} must lie in [0, 1]")
        names = [m.strip() for m in str(model).split(",") if m.strip()] or [DEFAULT_MODEL]
        locals_ = [resolve_local_model(m) for m in names]
        xmls = [openvino_xml(p) if p is not None and device == "cpu" else None for p in locals_]
        self.runtimes: list[OpenVinoYolo] = []
        if len(names) > 1 and None in xmls:
            missing = [n for n, x in zip(names, xmls) if x is None]
            raise ModelNotFoundError(f"model {model!r}: a family of input shapes must be local OpenVINO IRs; "
                                     f"{missing} are not (searched {[str(d) for d in model_search_dirs()]})")
        self.cache_dir, self.cache_note = None, "no compiled-model cache"
        if xmls[0] is not None:
            self.cache_dir, self.cache_note = prepare_compiled_cache(compiled_cache)
            # compiled once, at the thread count asked for (a later limit_threads would compile every IR again)
            self.runtimes = [OpenVinoYolo(xml, threads, self.cache_dir) for xml in xmls]
            self.model, self.source = None, ",".join(str(p) for p in locals_)
            self.names = self.runtimes[0].names
        else:
            self.model, self.source = load_yolo(names[0], allow_download)
            names_ = getattr(self.model, "names", None) or {}
            self.names = tuple(names_[i] for i in range(len(names_))) if names_ else COCO_NAMES
        self.runtime = self.runtimes[0] if self.runtimes else None
        self.input_shapes = [r.input_shape for r in self.runtimes] or [(int(image_size), int(image_size))]
        self.input_shape = self.input_shapes[0]
        self.confidence = confidence
        self.iou = iou
        self.image_size = max(max(shape) for shape in self.input_shapes)
        self.device = device
        self.classes = list(classes) if classes else None
        self.stream = stream
        self.last_inference_time = 0.0
        self._choices: dict = {}  # frame (height, width) -> (runtime index, Letterbox)
        self._canvases = [np.full((*shape, 3), PAD_VALUE, np.uint8) for shape in self.input_shapes]
        self._canvas_for: list = [None] * len(self._canvases)
        self._last = None

    def scale_for(self, width: int, height: int) -> float:
        """Return the scale at which the model sees a ``width`` x ``height`` image (letterboxed into its input)."""
        return max(min(h / max(height, 1), w / max(width, 1)) for h, w in self.input_shapes)

    def _choose(self, height: int, width: int) -> tuple[int, Letterbox]:
        """Return the input (index, letterbox) for a frame size: the largest scale, then the smallest input."""
        choice = self._choices.get((height, width))
        if choice is None:
            if len(self._choices) > 64:
                self._choices.clear()
            scales = [min(h / height, w / width) for h, w in self.input_shapes]
            best = max(scales)
            index = min((i for i, s in enumerate(scales) if s >= best * (1 - 1e-9)),
                        key=lambda i: self.input_shapes[i][0] * self.input_shapes[i][1])
            choice = self._choices[(height, width)] = (index, Letterbox(height, width, *self.input_shapes[index]))
        return choice

    def shape_for(self, width: int, height: int) -> tuple[int, int]:
        """Return the (height, width) input a ``width`` x ``height`` frame is detected at."""
        if not self.runtimes:
            return self.input_shape
        return self.input_shapes[self._choose(height, width)[0]]

    def detect(self, bgr: np.ndarray) -> Detections:
        """Detect objects in one uint8 BGR frame (H, W, 3)."""
        if not isinstance(bgr, np.ndarray) or bgr.dtype != np.uint8 or bgr.ndim != 3 or bgr.shape[2] != 3:
            raise ValueError(f"detector needs a uint8 HxWx3 BGR frame, got "
                             f"{getattr(bgr, 'dtype', type(bgr))} {getattr(bgr, 'shape', '')}")
        start = time.perf_counter()
        if self.runtimes:
            boxes, scores, class_ids = self._detect_openvino(bgr)
        else:
            result = self.model.predict(bgr, conf=self.confidence, iou=self.iou, imgsz=self.image_size,
                                        device=self.device, classes=self.classes, verbose=False)[0]
            boxes = result.boxes.xyxy.cpu().numpy()
            scores = result.boxes.conf.cpu().numpy()
            class_ids = result.boxes.cls.cpu().numpy().astype(np.int32)
        self.last_inference_time = time.perf_counter() - start
        return Detections(boxes=boxes, scores=scores, class_ids=class_ids, streams=self.stream, names=self.names)

    def _detect_openvino(self, bgr: np.ndarray):
        index, letterbox = self._choose(*bgr.shape[:2])
        canvas = self._canvases[index]
        if self._canvas_for[index] != letterbox.resized:  # the grey border of another frame size
            canvas.fill(PAD_VALUE)
            self._canvas_for[index] = letterbox.resized
        output = self.runtimes[index].infer(letterbox.apply(bgr, canvas))
        self._last = (index, letterbox)
        boxes, scores, class_ids = decode_yolo(output, self.confidence, self.iou, self.classes)
        return letterbox.to_frame(boxes), scores, class_ids

    def last_view(self) -> tuple[np.ndarray, tuple[float, float]] | None:
        """
        Return a copy of the last frame as the model saw it (resized, without the padding) and its (sx, sy) scale.

        None unless the last frame was shrunk to fit (an OpenVINO IR, a frame larger than the input): a cheaper
        source than the full frame for work that downscales it anyway (the camera-motion estimate).
        """
        if not self.runtimes or self._last is None or max(self._last[1].scale_xy) >= 1.0:
            return None
        index, letterbox = self._last
        (w, h), x, y = letterbox.resized, letterbox.left, letterbox.top
        return self._canvases[index][y:y + h, x:x + w].copy(), letterbox.scale_xy

    def warm_up(self, height: int = 720, width: int = 1280) -> None:
        self.detect(np.zeros((height, width, 3), np.uint8))

    def limit_threads(self, threads: int) -> str:
        """
        Run inference on ``threads`` CPU threads (torch, and OpenVINO by recompiling its model).

        Lets a background stream leave cores to the safety stream. An OpenVINO IR in this module's own path is
        recompiled with ``INFERENCE_NUM_THREADS``. Ultralytics' OpenVINO backend compiles with its own Core and
        no thread limit, so there the compiled model is rebuilt with it (needs the predictor to exist: after one
        inference, e.g. ``warm_up``; relies on ultralytics' backend attributes). Returns what was done.
        """
        if self.runtimes:
            for runtime in self.runtimes:
                if runtime.threads != threads:
                    runtime.compile_for(threads)
            return f"OpenVINO INFERENCE_NUM_THREADS {threads}"
        import torch

        torch.set_num_threads(threads)
        predictor = getattr(self.model, "predictor", None)
        backend = getattr(getattr(predictor, "model", None), "backend", None)
        if getattr(backend, "ov_compiled_model", None) is None:
            return f"torch threads {threads}"
        import openvino

        xml = openvino_xml(self.source)
        if xml is None:
            return f"torch threads {threads}; OpenVINO model file not found under {self.source}, its threads unchanged"
        core = openvino.Core()
        config = {"PERFORMANCE_HINT": "LATENCY", "INFERENCE_NUM_THREADS": int(threads), "ENABLE_CPU_PINNING": False}
        backend.compile_model = partial(core.compile_model, device_name="CPU", config=config)
        backend.ov_compiled_model = backend.compile_model(core.read_model(model=str(xml),
                                                                          weights=xml.with_suffix(".bin")))
        return f"torch threads {threads}, OpenVINO INFERENCE_NUM_THREADS {threads}"
