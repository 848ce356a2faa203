"""
The one box type of the project: a batch of detections as parallel numpy arrays.

Every stream (safety, quality, fused, ground truth) and every algorithm (EG-NMS, the
tracker, the DAWN scorer) passes detections around as a :class:`Detections`, so that
vectorised code never has to loop over Python objects.

Conventions: boxes are ``[x_min, y_min, x_max, y_max]`` in pixels of the source image,
origin at the top-left corner, x to the right, y down. ``class_ids`` are COCO indices in
Ultralytics order (0 = person, 2 = car, ...). ``reliability`` is the PEE score R(j) at
each box centre, NaN where it was not computed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

# Stream identifiers, the same values as the constants in cadenet_msgs/msg/Detection.msg.
STREAM_UNKNOWN = 0
STREAM_SAFETY = 1
STREAM_QUALITY = 2
STREAM_FUSED = 3
STREAM_GROUND_TRUTH = 4
STREAM_NAMES = {
    STREAM_UNKNOWN: "unknown",
    STREAM_SAFETY: "safety",
    STREAM_QUALITY: "quality",
    STREAM_FUSED: "fused",
    STREAM_GROUND_TRUTH: "ground_truth",
}

# COCO-80 names in Ultralytics' index order; the fallback when a model carries no names.
COCO_NAMES = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat",
    "dog", "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack",
    "umbrella", "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball",
    "kite", "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket",
    "bottle", "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple",
    "sandwich", "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair",
    "couch", "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse",
    "remote", "keyboard", "cell phone", "microwave", "oven", "toaster", "sink",
    "refrigerator", "book", "clock", "vase", "scissors", "teddy bear", "hair drier",
    "toothbrush",
)
COCO_ID = {name: i for i, name in enumerate(COCO_NAMES)}


def _as(array, dtype, shape_tail=()) -> np.ndarray:
    out = np.asarray(array, dtype=dtype)
    if out.size == 0:
        out = out.reshape((0,) + tuple(shape_tail))
    return out


@dataclass
class Detections:
    """N detections as parallel arrays (see the module doc for conventions)."""

    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    scores: np.ndarray = field(default_factory=lambda: np.zeros((0,), np.float32))
    class_ids: np.ndarray = field(default_factory=lambda: np.zeros((0,), np.int32))
    reliability: np.ndarray | None = None
    streams: np.ndarray | None = None
    names: Sequence[str] = COCO_NAMES

    def __post_init__(self) -> None:
        self.boxes = _as(self.boxes, np.float32, (4,))
        self.scores = _as(self.scores, np.float32)
        self.class_ids = _as(self.class_ids, np.int32)
        n = len(self.boxes)
        if self.boxes.shape != (n, 4) or self.scores.shape != (n,) or self.class_ids.shape != (n,):
            raise ValueError(
                f"inconsistent detection arrays: boxes {self.boxes.shape}, "
                f"scores {self.scores.shape}, class_ids {self.class_ids.shape}")
        if self.reliability is None:
            self.reliability = np.full(n, np.nan, np.float32)
        else:
            self.reliability = _as(self.reliability, np.float32).reshape(n)
        if self.streams is None:
            self.streams = np.zeros(n, np.uint8)
        else:
            self.streams = np.broadcast_to(_as(self.streams, np.uint8), (n,)).copy()

    def __len__(self) -> int:
        return len(self.boxes)

    @classmethod
    def empty(cls, names: Sequence[str] = COCO_NAMES) -> "Detections":
        return cls(names=names)

    @classmethod
    def concatenate(cls, parts: Iterable["Detections"]) -> "Detections":
        parts = list(parts)
        if not parts:
            return cls.empty()
        return cls(
            boxes=np.concatenate([p.boxes for p in parts]),
            scores=np.concatenate([p.scores for p in parts]),
            class_ids=np.concatenate([p.class_ids for p in parts]),
            reliability=np.concatenate([p.reliability for p in parts]),
            streams=np.concatenate([p.streams for p in parts]),
            names=parts[0].names,
        )

    def select(self, index) -> "Detections":
        """Return a subset by boolean mask or integer index array."""
        return Detections(
            boxes=self.boxes[index], scores=self.scores[index],
            class_ids=self.class_ids[index], reliability=self.reliability[index],
            streams=self.streams[index], names=self.names)

    def with_stream(self, stream: int) -> "Detections":
        out = self.select(slice(None))
        out.streams[:] = stream
        return out

    def class_name(self, class_id: int) -> str:
        return self.names[class_id] if 0 <= class_id < len(self.names) else str(class_id)

    @property
    def centres(self) -> np.ndarray:
        return np.stack([(self.boxes[:, 0] + self.boxes[:, 2]) * 0.5,
                         (self.boxes[:, 1] + self.boxes[:, 3]) * 0.5], axis=1)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of two xyxy box arrays, shape (len(a), len(b)); vectorised."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    # In place on the (len(a), len(b)) temporaries: the tracker calls this several times a frame on small arrays,
    # where the number of numpy calls, not the arithmetic, is the cost.
    inter = np.minimum(a[:, 2:3], b[:, 2]) - np.maximum(a[:, 0:1], b[:, 0])
    np.maximum(inter, 0.0, out=inter)
    height = np.minimum(a[:, 3:4], b[:, 3]) - np.maximum(a[:, 1:2], b[:, 1])
    np.maximum(height, 0.0, out=height)
    inter *= height
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b - inter
    empty = union <= 0
    np.maximum(union, 1e-12, out=union)
    inter /= union
    inter[empty] = 0.0
    return inter
