"""
Reader of the DAWN dataset (Kenk and Hassaballah, 2020, arXiv:2008.05402).

Layout (Mendeley v3): ``<root>/<Cond>/<name>.jpg`` with ``<root>/<Cond>/<Cond>_PASCAL_VOC/<name>.xml``,
``<Cond>`` one of Fog, Rain, Sand, Snow. The XML class names are COCO names and map onto the
COCO ids of :mod:`cadenet_common.detections`; that mapping is the evaluation's class mapping.
Also reads any plain folder of images (no annotations, condition "unknown").
"""
from __future__ import annotations

from dataclasses import dataclass
import os
import pathlib
from typing import Iterator
import xml.etree.ElementTree as ElementTree

import cv2
import numpy as np

from cadenet_common.conditions import CONDITIONS
from cadenet_common.detections import COCO_ID, Detections, STREAM_GROUND_TRUTH
from cadenet_common.shared_data import shared_dir

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass
class Sample:
    """One image with its annotation (boxes empty where it has none)."""

    image_path: pathlib.Path
    condition: str
    ground_truth: Detections
    width: int = 0
    height: int = 0

    @property
    def name(self) -> str:
        return self.image_path.stem


def default_dawn_root() -> pathlib.Path:
    """``$DAWN``, else ``$CADENET_SHARED/dawn``, else ``../shared/dawn`` beside the repository."""
    if os.environ.get("DAWN"):
        return pathlib.Path(os.environ["DAWN"])
    return shared_dir() / "dawn"


def read_voc(xml_path: pathlib.Path) -> tuple[Detections, int, int, list[str]]:
    """Boxes of a Pascal VOC file as ground-truth Detections, the image size, unknown names."""
    root = ElementTree.parse(xml_path).getroot()
    size = root.find("size")
    width = int(float(size.findtext("width", "0"))) if size is not None else 0
    height = int(float(size.findtext("height", "0"))) if size is not None else 0
    boxes, ids, unknown = [], [], []
    for obj in root.iter("object"):
        name = (obj.findtext("name") or "").strip().lower()
        box = obj.find("bndbox")
        if box is None:
            continue
        if name not in COCO_ID:
            unknown.append(name)
            continue
        boxes.append([float(box.findtext(k, "0")) for k in ("xmin", "ymin", "xmax", "ymax")])
        ids.append(COCO_ID[name])
    detections = Detections(boxes=np.array(boxes, np.float32).reshape(-1, 4),
                            scores=np.ones(len(ids), np.float32), class_ids=np.array(ids, np.int32),
                            streams=STREAM_GROUND_TRUTH)
    return detections, width, height, unknown


def iter_samples(root: str | os.PathLike, conditions=CONDITIONS) -> Iterator[Sample]:
    """DAWN samples in a stable order (condition, then file name); or any image folder."""
    root = pathlib.Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"image folder {root} does not exist")
    condition_dirs = {c: root / c.capitalize() for c in conditions if (root / c.capitalize()).is_dir()}
    if not condition_dirs:
        # A plain folder (or a single DAWN condition folder): every image in it, unannotated
        # unless a VOC file of the same name sits beside it or in a *_PASCAL_VOC subfolder.
        condition_dirs = {root.name.lower() if root.name.lower() in CONDITIONS else "unknown": root}
    for condition, directory in condition_dirs.items():
        voc_dirs = [directory] + sorted(p for p in directory.glob("*_PASCAL_VOC") if p.is_dir())
        for image_path in sorted(p for p in directory.iterdir()
                                 if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()):
            ground_truth, width, height = Detections.empty(), 0, 0
            for voc_dir in voc_dirs:
                xml_path = voc_dir / f"{image_path.stem}.xml"
                if xml_path.is_file():
                    ground_truth, width, height, _ = read_voc(xml_path)
                    ground_truth = ground_truth.with_stream(STREAM_GROUND_TRUTH)
                    break
            yield Sample(image_path, condition, ground_truth, width, height)


SPLITS = ("all", "even", "odd")


def split_index(samples) -> list[int]:
    """Return each sample's index within its condition, the condition's images sorted by file name."""
    order = sorted(range(len(samples)), key=lambda i: (samples[i].condition, samples[i].image_path.name))
    index, seen = [0] * len(samples), {}
    for i in order:
        index[i] = seen.get(samples[i].condition, 0)
        seen[samples[i].condition] = index[i] + 1
    return index


def split_samples(samples, split: str = "all") -> list[Sample]:
    """
    Return one half of DAWN, in the given order: the project's tuning / held-out protocol.

    ``even``: the even-index images of each condition (sorted by file name), the half every choice is made on;
    ``odd``: the odd-index images, the held-out half that is only scored; ``all``: every sample.
    """
    if split not in SPLITS:
        raise ValueError(f"split {split!r} is not one of {SPLITS}")
    samples = list(samples)
    if split == "all":
        return samples
    parity = int(split == "odd")
    return [s for s, i in zip(samples, split_index(samples)) if i % 2 == parity]


def load_image(path: str | os.PathLike) -> np.ndarray:
    """
    Return an 8-bit BGR image; raises ValueError for a file that cannot be decoded at all.

    A truncated JPEG (DAWN's ``snow_storm-376.jpg``) is refused by OpenCV 5's decoder; Pillow
    decodes what is there and fills the missing rows, which is what libjpeg-based viewers
    show. Callers report such files with :func:`is_truncated_jpeg`.
    """
    data = np.fromfile(str(path), np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None and data.size and is_truncated_jpeg(path):
        image = _decode_truncated_jpeg(path)
    if image is None:
        raise ValueError(f"cannot decode image {path} ({data.size} bytes)")
    return image


def _decode_truncated_jpeg(path) -> np.ndarray | None:
    try:
        from PIL import Image, ImageFile
    except ImportError:
        return None
    previous = ImageFile.LOAD_TRUNCATED_IMAGES
    ImageFile.LOAD_TRUNCATED_IMAGES = True
    try:
        with Image.open(path) as picture:
            rgb = np.asarray(picture.convert("RGB"))
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    except Exception:  # not decodable at all (Pillow raises several kinds): the caller reports it
        return None
    finally:
        ImageFile.LOAD_TRUNCATED_IMAGES = previous


def is_truncated_jpeg(path: str | os.PathLike) -> bool:
    """Return True for a JPEG (start-of-image marker) without its end-of-image marker."""
    path = pathlib.Path(path)
    if path.suffix.lower() not in (".jpg", ".jpeg"):
        return False
    with open(path, "rb") as handle:
        if handle.read(2) != b"\xff\xd8":
            return False
        handle.seek(max(0, path.stat().st_size - 2))
        return handle.read(2) != b"\xff\xd9"
