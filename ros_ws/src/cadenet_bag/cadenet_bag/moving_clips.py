"""
Moving-camera clips of still images: each DAWN still becomes a short video of a car driving forward.

DAWN is a set of unrelated stills, but the system runs on video: the tracker and the late quality stream
rely on an object found in frame t still being there, a little moved, at t + 4. A clip models the camera
of a car driving forward over one still: a crop window that starts as the whole still and zooms in (to
1/zoom of it per side), drifts sideways by a drift drawn per clip, and shakes by a small random offset per
frame (road vibration); each crop is resized back to the still's size and gets per-frame Gaussian sensor
noise. The ground truth moves with the crop: boxes are mapped by the same affine, clipped to the frame,
and dropped when too little of them remains in it. The next clip is the next still: a scene change.

The motion is defined in time (``ClipMotion.seconds``), not in frames: a clip at 30 fps shows the same
motion as at 10 fps, in three times the frames.

Coordinates: windows and boxes are continuous pixel coordinates, ``[0, width] x [0, height]`` from the
top-left corner of the top-left pixel (the convention of :mod:`cadenet_common.detections`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import cv2
import numpy as np

from cadenet_common.detections import Detections

# Correlation time of the shake (s): road vibration is smooth over a few tens of ms, and a time constant
# keeps its statistics the same at any frame rate (i.i.d. offsets would jitter more per second at 30 fps).
SHAKE_CORRELATION_S = 0.1


@dataclass(frozen=True)
class ClipMotion:
    """
    The camera motion of one clip; distances are in pixels of the still, times in seconds of camera time.

    seconds: clip length (s of camera time); the frame count is ``frames_per_clip(motion, rate)``.
    zoom: the last frame's crop is 1/zoom of the still per side (driving forward); the first frame is the
        whole still. 1 = no zoom.
    pan: largest lateral drift of the crop centre over the clip, as a fraction of the still's width; each
        clip draws its drift uniformly in [-pan, pan] of the width, and a vertical drift in [-pan/3, pan/3]
        of the height.
    shake: std (px, at the still's resolution) of a random offset of the crop per frame, road vibration;
        smooth in time (correlation time ``SHAKE_CORRELATION_S``).
    noise: std of additive Gaussian sensor noise per pixel and frame, in 8-bit grey levels; 0 = none.
    min_visible: a box is kept while at least this fraction of its (mapped) area is inside the frame, and
        is then clipped to the frame.
    min_size: boxes with a side under this many frame pixels, after the transform and clipping, are dropped.
    """

    seconds: float = 1.0
    zoom: float = 1.25
    pan: float = 0.06
    shake: float = 1.5
    noise: float = 3.0
    min_visible: float = 0.5
    min_size: float = 2.0

    def __post_init__(self) -> None:
        checks = (
            (self.seconds > 0, f"seconds must be > 0, got {self.seconds}"),
            (self.zoom >= 1, f"zoom must be >= 1 (the camera drives forward), got {self.zoom}"),
            (0 <= self.pan < 0.5, f"pan must be in [0, 0.5) of the width, got {self.pan}"),
            (self.shake >= 0, f"shake must be >= 0 px, got {self.shake}"),
            (self.noise >= 0, f"noise must be >= 0 grey levels, got {self.noise}"),
            (0 < self.min_visible <= 1, f"min_visible must be in (0, 1], got {self.min_visible}"),
            (self.min_size >= 0, f"min_size must be >= 0 px, got {self.min_size}"),
        )
        for ok, message in checks:
            if not ok:  # also False for NaN
                raise ValueError(f"ClipMotion: {message}")


def frames_per_clip(motion: ClipMotion, rate: float) -> int:
    """Return the number of frames of a clip at ``rate`` frames per second (at least one)."""
    return max(1, int(round(motion.seconds * rate)))


def _shake_offsets(motion: ClipMotion, frames: int, rng: np.random.Generator) -> np.ndarray:
    """Return (frames, 2) offsets, an AR(1) process of stationary std ``shake`` and correlation time fixed in s."""
    innovations = rng.standard_normal((frames, 2))
    if frames == 1:
        return innovations * motion.shake
    frame_interval = motion.seconds / (frames - 1)
    correlation = np.exp(-frame_interval / SHAKE_CORRELATION_S)
    offsets = np.empty((frames, 2))
    offsets[0] = innovations[0]
    innovation_scale = np.sqrt(1.0 - correlation ** 2)
    for i in range(1, frames):  # a loop over frames (a few dozen), not pixels
        offsets[i] = correlation * offsets[i - 1] + innovation_scale * innovations[i]
    return offsets * motion.shake


def crop_windows(motion: ClipMotion, width: int, height: int, frames: int, rng: np.random.Generator
                 ) -> np.ndarray:
    """
    Return the crop of each frame, (frames, 4) float64 ``[x0, y0, w, h]`` in pixels of the still.

    At time fraction u = i / (frames - 1) the crop is the still's size / (1 + (zoom - 1) u) (the still's
    aspect), centred on the still's centre + drift * u + shake; then shifted, not shrunk, to lie inside the
    still (so the first frame is the whole still whatever the shake).
    """
    u = np.arange(frames, dtype=np.float64) / max(1, frames - 1)
    scale = 1.0 + (motion.zoom - 1.0) * u
    size = np.stack([width / scale, height / scale], axis=1)
    drift = np.array([rng.uniform(-motion.pan, motion.pan) * width,
                      rng.uniform(-motion.pan / 3, motion.pan / 3) * height])
    centre = np.array([width / 2.0, height / 2.0]) + u[:, None] * drift + _shake_offsets(motion, frames, rng)
    corner = np.clip(centre - size / 2, 0.0, np.array([width, height]) - size)
    return np.concatenate([corner, size], axis=1)


def window_affine(window, width: int, height: int) -> np.ndarray:
    """Return the 2x3 affine, still px -> frame px, that maps the crop ``window`` onto a width x height frame."""
    x0, y0, crop_width, crop_height = (float(v) for v in window)
    scale_x, scale_y = width / crop_width, height / crop_height
    return np.array([[scale_x, 0.0, -x0 * scale_x],
                     [0.0, scale_y, -y0 * scale_y]])


def _pixel_centre_affine(affine: np.ndarray) -> np.ndarray:
    """Return ``affine`` (continuous coordinates) in OpenCV's convention: pixel i's centre at i, not i + 0.5."""
    out = np.array(affine, np.float64)
    out[:, 2] += out[:, :2].sum(axis=1) * 0.5 - 0.5
    return out


def render_frame(image: np.ndarray, window, noise: float, rng: np.random.Generator) -> np.ndarray:
    """
    Return the crop ``window`` of ``image`` resized back to the image's size, with Gaussian noise of std ``noise``.

    One ``cv2.warpAffine`` (bilinear, reflected border) of :func:`window_affine`; the noise is drawn per pixel
    and channel from ``rng`` (none drawn when ``noise`` is 0, so such a frame is deterministic).
    """
    height, width = image.shape[:2]
    affine = _pixel_centre_affine(window_affine(window, width, height))
    frame = cv2.warpAffine(image, affine, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    if noise <= 0:
        return frame
    noisy = frame.astype(np.float32)
    noisy += rng.standard_normal(frame.shape, dtype=np.float32) * np.float32(noise)
    np.clip(noisy, 0, 255, out=noisy)
    return np.rint(noisy, out=noisy).astype(np.uint8)


def transform_ground_truth(ground_truth: Detections, affine, width: int, height: int, motion: ClipMotion
                           ) -> Detections:
    """
    Return the boxes as the frame shows them: mapped by ``affine`` (still px -> frame px), clipped to the frame.

    A box is dropped when less than ``min_visible`` of its mapped area is inside the frame, or when a side of
    the clipped box is under ``min_size``; scores, class ids, reliability and streams of the kept rows are kept.
    """
    affine = np.asarray(affine, np.float64)
    boxes = ground_truth.boxes.astype(np.float64)
    # The four corners of each box, mapped; their bounding box is exact for a scale + translation.
    corners = boxes[:, [[0, 1], [2, 1], [0, 3], [2, 3]]] @ affine[:, :2].T + affine[:, 2]
    mapped = np.concatenate([corners.min(axis=1), corners.max(axis=1)], axis=1)
    clipped = np.clip(mapped, 0.0, [width, height, width, height])
    mapped_area = (mapped[:, 2] - mapped[:, 0]) * (mapped[:, 3] - mapped[:, 1])
    sides = clipped[:, 2:] - clipped[:, :2]
    keep = (sides[:, 0] * sides[:, 1] >= motion.min_visible * mapped_area) & (sides >= motion.min_size).all(axis=1)
    kept = ground_truth.select(keep)
    kept.boxes = clipped[keep].astype(np.float32)
    return kept


def moving_clip(image: np.ndarray, ground_truth: Detections | None, motion: ClipMotion, rate: float,
                rng: np.random.Generator) -> Iterator[tuple[np.ndarray, Detections | None]]:
    """
    Yield ``(frame_bgr, ground_truth_in_frame)`` for each frame of the clip of one still at ``rate`` fps.

    ``ground_truth`` None (an unannotated image) gives None for every frame.
    """
    height, width = image.shape[:2]
    windows = crop_windows(motion, width, height, frames_per_clip(motion, rate), rng)
    for window in windows:
        affine = window_affine(window, width, height)
        frame = render_frame(image, window, motion.noise, rng)
        yield frame, (None if ground_truth is None else
                      transform_ground_truth(ground_truth, affine, width, height, motion))
