"""
Camera motion between consecutive frames and scene changes, ROS-free (numpy and OpenCV only).

A car's camera always moves, so every object in the image moves with it; a tracker that predicts boxes with
their own velocities only is wrong by the camera's motion at every frame. :class:`CameraMotionEstimator`
estimates the image motion between two consecutive frames as BoT-SORT's camera-motion compensation (GMC,
"sparseOptFlow") does: Shi-Tomasi corners of the previous frame, tracked into the current one with pyramidal
Lucas-Kanade optical flow, and a 4-degree-of-freedom similarity (rotation, uniform scale, translation) fitted
with RANSAC (``cv2.estimateAffinePartial2D``), all on a grey copy downscaled to ``analysis_width`` px. Corners
inside detected boxes are left out (those objects move on their own; the background is the camera's motion).

The result is a 2x3 affine ``A`` in full-resolution pixels that maps a point of the previous frame to the
current one: ``p_t = A[:, :2] @ p_(t-1) + A[:, 2]``. When too few corners track, or RANSAC keeps too few
inliers, the estimate is not *valid* and ``A`` is the identity.

Scene change (a cut, or a set of unrelated stills such as DAWN): the frame size changed, or the estimate is
not valid *and* the current frame no longer resembles the previous one (normalised cross-correlation of
``THUMBNAIL_WIDTH``-px grey thumbnails, the previous one warped by the estimated motion where it is valid,
below ``scene_change_similarity``). Both signals are needed: a featureless foggy road fails the flow but still
resembles the last frame; two foggy stills can resemble each other but share no tracked corners.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cadenet_common.parameters import (check_fields, config_from_values, config_parameters, parameter,
                                       ParameterSpec)
from cadenet_common.ros import topics  # ROS-free: topic names only

THUMBNAIL_WIDTH = 32  # px of the similarity thumbnails
FLOW_WINDOW = (15, 15)  # px, Lucas-Kanade window at analysis scale (OpenCV's 21 costs twice as much, same error)
FLOW_LEVELS = 3  # pyramid levels above the analysis image: motions up to ~8 x 15 px
IDENTITY = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _field(default, doc, range=None, choices=None, name=None):  # noqa: A002
    return parameter(default, doc, range, choices, dynamic=True, name=name)


@dataclass(frozen=True)
class CameraMotionConfig:
    """Camera-motion and scene-change estimation (parameters of the node that runs it, ``motion_*``)."""

    enabled: bool = _field(True, "estimate the camera motion between consecutive frames and publish it",
                           name="motion_enabled")
    analysis_width: int = _field(320, "px the frame is downscaled to for the flow (BoT-SORT: half of 1080p)",
                                 (32, 4096), name="motion_analysis_width")
    max_features: int = _field(200, "Shi-Tomasi corners tracked per frame", (8, 10000), name="motion_max_features")
    quality_level: float = _field(0.01, "Shi-Tomasi quality level (relative to the best corner)", (1e-4, 1.0),
                                  name="motion_quality_level")
    min_distance: float = _field(4.0, "minimum px between corners (analysis scale)", (1.0, 100.0),
                                 name="motion_min_distance")
    ransac_threshold: float = _field(1.5, "RANSAC reprojection threshold, px at analysis scale", (0.1, 50.0),
                                     name="motion_ransac_threshold")
    min_inliers: int = _field(20, "RANSAC inliers below which the estimate is not valid", (3, 10000),
                              name="motion_min_inliers")
    min_inlier_ratio: float = _field(0.3, "inliers / tracked corners below which the estimate is not valid",
                                     (0.0, 1.0), name="motion_min_inlier_ratio")
    mask_detections: bool = _field(True, "leave out corners inside detected boxes (objects move on their own)",
                                   name="motion_mask_detections")
    scene_change_similarity: float = _field(0.5, "an invalid estimate with thumbnail correlation below this is a "
                                                 "scene change (chosen on DAWN's even half; 0 = never)", (0.0, 1.0),
                                            name="motion_scene_change_similarity")

    def __post_init__(self):
        check_fields(self)


@dataclass
class MotionEstimate:
    """Image motion from the previous frame to this one, in full-resolution px."""

    affine: np.ndarray  # (2, 3): p_t = affine[:, :2] @ p_(t-1) + affine[:, 2]; the identity when not valid
    valid: bool  # enough corners tracked and RANSAC inliers
    scene_change: bool  # this frame starts a new scene (or is the first one)
    features: int = 0  # corners of the previous frame that were tracked
    inliers: int = 0  # RANSAC inliers among them
    similarity: float = 1.0  # thumbnail correlation with the (motion-compensated) previous frame, in [-1, 1]
    previous_size: tuple = (0, 0)  # (width, height) of the previous frame; (0, 0) for the first frame


def affine_to_frame(affine: np.ndarray, scale_x: float, scale_y: float) -> np.ndarray:
    """
    Return a motion estimated on a copy of the frame scaled by (scale_x, scale_y) in the frame's own pixels.

    With S = diag(scale_x, scale_y) and p_view = S p_frame, the frame's motion is S^-1 A S and S^-1 t: exact, also
    for the slightly different per-axis scales of a rounded resize.
    """
    affine = np.asarray(affine, np.float64)
    scale = np.array([scale_x, scale_y], np.float64)
    out = np.empty((2, 3), np.float64)
    out[:, :2] = affine[:, :2] * scale[None, :] / scale[:, None]
    out[:, 2] = affine[:, 2] / scale
    return out


def scale_of(affine: np.ndarray) -> float:
    """Uniform scale of a 2x3 affine: sqrt(|det|) of its linear part."""
    return float(np.sqrt(abs(np.linalg.det(np.asarray(affine, np.float64)[:, :2]))))


def compose(second: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Return the affine of applying ``first`` then ``second`` (both 2x3)."""
    second, first = np.asarray(second, np.float64), np.asarray(first, np.float64)
    return np.c_[second[:, :2] @ first[:, :2], second[:, :2] @ first[:, 2] + second[:, 2]]


def invert(affine: np.ndarray) -> np.ndarray:
    """Return the inverse of a 2x3 affine."""
    return cv2.invertAffineTransform(np.asarray(affine, np.float64))


def fraction(affine: np.ndarray, alpha: float) -> np.ndarray:
    """Return the affine ``alpha`` of the way from the identity (first order: I + alpha (A - I))."""
    return IDENTITY + float(alpha) * (np.asarray(affine, np.float64) - IDENTITY)


def transform_points(affine: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 2x3 affine to points (N, 2)."""
    points = np.asarray(points, np.float64).reshape(-1, 2)
    return points @ np.asarray(affine, np.float64)[:, :2].T + np.asarray(affine, np.float64)[:, 2]


def read_video_frames(path, count: int | None = None) -> list:
    """Return the first ``count`` frames (all when None) of a video file as BGR arrays; [] if it cannot be read."""
    capture = cv2.VideoCapture(str(path))
    frames = []
    try:
        while count is None or len(frames) < count:
            ok, frame = capture.read()
            if not ok:
                break
            frames.append(frame)
    finally:
        capture.release()
    return frames


def _thumbnail(grey: np.ndarray) -> np.ndarray:
    h, w = grey.shape[:2]
    size = (THUMBNAIL_WIDTH, max(1, int(round(THUMBNAIL_WIDTH * h / w))))
    return cv2.resize(grey, size, interpolation=cv2.INTER_AREA).astype(np.float32)


def _correlation(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Normalised cross-correlation of two equal-size images over ``mask`` (all pixels if None)."""
    if mask is not None:
        a, b = a[mask], b[mask]
    if a.size < 16:
        return 0.0
    a = a - a.mean()
    b = b - b.mean()
    denominator = float(np.sqrt((a * a).sum() * (b * b).sum()))
    # Two flat frames (a lens cap, a white-out) are alike: a correlation is undefined, 1 is the safe answer.
    return float((a * b).sum() / denominator) if denominator > 1e-6 else 1.0


class CameraMotionEstimator:
    """
    Frame-to-frame camera motion (see the module doc); feed it every frame in order with :meth:`update`.

    Keeps the previous frame's downscaled grey image, its corners and its thumbnail.
    """

    def __init__(self, config: CameraMotionConfig | None = None):
        self.config = config or CameraMotionConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame: the next one is a new scene."""
        self._grey: np.ndarray | None = None
        self._points: np.ndarray | None = None
        self._thumb: np.ndarray | None = None
        self._size = (0, 0)

    def _prepare(self, image: np.ndarray) -> tuple[np.ndarray, float]:
        h, w = image.shape[:2]
        width = self.config.analysis_width
        scale = min(1.0, width / w) if width else 1.0
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if scale < 1.0:  # grey first: a third of the pixels to average
            grey = cv2.resize(grey, (max(1, int(round(w * scale))), max(1, int(round(h * scale)))),
                              interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(grey), scale

    def _corners(self, grey: np.ndarray, boxes: np.ndarray | None, scale: float) -> np.ndarray | None:
        mask = None
        if self.config.mask_detections and boxes is not None and len(boxes):
            mask = np.full(grey.shape, 255, np.uint8)
            small = np.rint(np.asarray(boxes, np.float64) * scale).astype(int)
            small[:, 0::2] = np.clip(small[:, 0::2], 0, grey.shape[1])
            small[:, 1::2] = np.clip(small[:, 1::2], 0, grey.shape[0])
            for x0, y0, x1, y1 in small:  # one slice per box, not per pixel
                mask[y0:y1, x0:x1] = 0
        return cv2.goodFeaturesToTrack(grey, self.config.max_features, self.config.quality_level,
                                       self.config.min_distance, mask=mask, blockSize=3)

    def update(self, image: np.ndarray, boxes: np.ndarray | None = None) -> MotionEstimate:
        """
        Return the motion from the previous frame to ``image`` (BGR or grey, any size).

        ``boxes`` (N, 4) xyxy px of this frame's detections: their corners are not used for the next frame.
        """
        grey, scale = self._prepare(image)
        size = (int(image.shape[1]), int(image.shape[0]))
        thumb = _thumbnail(grey)
        previous_grey, previous_points, previous_thumb = self._grey, self._points, self._thumb
        previous_size = self._size
        self._grey, self._points, self._thumb, self._size = grey, self._corners(grey, boxes, scale), thumb, size
        if previous_grey is None or previous_size != size:
            return MotionEstimate(IDENTITY.copy(), False, True, previous_size=previous_size,
                                  similarity=0.0 if previous_grey is not None else 1.0)
        affine_small, tracked, inliers = IDENTITY.copy(), 0, 0
        if previous_points is not None and len(previous_points) >= 3:
            moved, status, _ = cv2.calcOpticalFlowPyrLK(previous_grey, grey, previous_points, None,
                                                        winSize=FLOW_WINDOW, maxLevel=FLOW_LEVELS)
            ok = status.reshape(-1).astype(bool)
            tracked = int(ok.sum())
            if tracked >= 3:
                estimate, inlier_mask = cv2.estimateAffinePartial2D(
                    previous_points[ok], moved[ok], method=cv2.RANSAC,
                    ransacReprojThreshold=self.config.ransac_threshold)
                if estimate is not None:
                    affine_small, inliers = estimate, int(inlier_mask.sum())
        valid = (inliers >= self.config.min_inliers and tracked > 0
                 and inliers >= self.config.min_inlier_ratio * tracked)
        affine = IDENTITY.copy()
        if valid:
            affine = np.array(affine_small, np.float64)
            affine[:, 2] /= scale  # the linear part is scale-free; the translation is in analysis px
        similarity = self._similarity(previous_thumb, thumb, affine, size)
        # Enough corners tracked but no one motion explains them: another scene. Too few to tell: ask the image.
        scene_change = not valid and (tracked >= self.config.min_inliers
                                      or similarity < self.config.scene_change_similarity)
        return MotionEstimate(affine, bool(valid), bool(scene_change), tracked, inliers, similarity, previous_size)

    @staticmethod
    def _similarity(previous: np.ndarray, current: np.ndarray, affine: np.ndarray, size: tuple) -> float:
        """Correlation of the thumbnails, the previous one moved by the motion (over the pixels it covers)."""
        if np.allclose(affine, IDENTITY):
            return _correlation(previous, current)
        factor = current.shape[1] / size[0]
        small = affine.copy()
        small[:, 2] *= factor
        shape = (current.shape[1], current.shape[0])
        warped = cv2.warpAffine(previous, small, shape, flags=cv2.INTER_LINEAR)
        covered = cv2.warpAffine(np.ones_like(previous), small, shape, flags=cv2.INTER_NEAREST) > 0.5
        return _correlation(warped, current, covered)


# The safety node's camera-motion parameters (its MotionPublisher reads them): the estimator's and the topic.
MOTION_PARAMETERS = config_parameters(CameraMotionConfig) + [
    ParameterSpec("camera_motion_topic", topics.CAMERA_MOTION, "output cadenet_msgs/CameraMotion topic: the "
                  "camera's motion from the previous processed frame, and scene changes"),
]


def motion_config(values) -> CameraMotionConfig:
    """Return the CameraMotionConfig of a node's parameter values (a dict or NodeParameters)."""
    return config_from_values(CameraMotionConfig, values if isinstance(values, dict) else values.as_dict())
