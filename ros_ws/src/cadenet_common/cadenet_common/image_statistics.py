"""
Image statistics both background streams read, ROS-free.

The dark channel and atmospheric light (He et al., 2009) and the five WEM weather features (the paper's section 3,
Module 1).

The quality stream's dehazing and WEM (``cadenet_quality``) and the experience stream's scene descriptor
(``cadenet_experience.descriptor``) compute them alike, so they live here, below both.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

TAN_67_5 = 1.0 + math.sqrt(2.0)  # Canny's direction-bin edge: within 22.5 deg of an axis


def dark_channel(image: np.ndarray, patch: int) -> np.ndarray:
    """Take the minimum over colour channels, then over a ``patch`` x ``patch`` window (grey erosion)."""
    if image.ndim == 3:
        blue, green, red = cv2.split(image)
        minimum = cv2.min(cv2.min(blue, green), red)
    else:
        minimum = image
    return cv2.erode(minimum, cv2.getStructuringElement(cv2.MORPH_RECT, (patch, patch)),
                     borderType=cv2.BORDER_REFLECT)


def atmospheric_light(bgr: np.ndarray, dark: np.ndarray, top_fraction: float) -> np.ndarray:
    """Mean BGR colour (float32, >= 1) of the ``top_fraction`` pixels with the highest dark channel."""
    flat = dark.ravel()
    count = min(flat.size, max(1, int(round(top_fraction * flat.size))))
    top = np.argpartition(flat, flat.size - count)[flat.size - count:]  # O(n), no full sort
    colour = bgr.reshape(-1, 3)[top].astype(np.float32).mean(axis=0)
    return np.maximum(colour, 1.0)


def downscale_to_width(bgr: np.ndarray, width: int) -> np.ndarray:
    """Return the frame resized to ``width`` px wide (area interpolation), or as it is when not wider (or width 0)."""
    height_px, width_px = bgr.shape[:2]
    if width <= 0 or width_px <= width:
        return bgr
    height = max(1, round(height_px * width / width_px))
    return cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA)


def wem_features(bgr: np.ndarray, analysis_width: int = 320, canny_low: float = 100.0,
                 canny_high: float = 200.0) -> dict:
    """Return the five WEM features (and b*) of a uint8 BGR frame (``cadenet_quality.wem`` defines them)."""
    if not isinstance(bgr, np.ndarray) or bgr.dtype != np.uint8 or bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ValueError(f"WEM needs a uint8 HxWx3 BGR frame, got {getattr(bgr, 'dtype', type(bgr))} "
                         f"{getattr(bgr, 'shape', '')}")
    small = downscale_to_width(bgr, analysis_width)
    lab = cv2.cvtColor(small, cv2.COLOR_BGR2LAB)
    l_mean, l_std = cv2.meanStdDev(lab[..., 0])
    saturation = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)[..., 1]
    grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    edges = cv2.Canny(grey, canny_low, canny_high) > 0
    gx = np.abs(cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3))
    gy = np.abs(cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3))
    vertical_edges = np.count_nonzero(edges & (gx > TAN_67_5 * gy))
    horizontal_edges = np.count_nonzero(edges & (gy > TAN_67_5 * gx))
    return {
        "mu_L": float(l_mean[0, 0]),
        "sigma_L": float(l_std[0, 0]),
        "mu_S": float(cv2.mean(saturation)[0]),
        "rho_e": float(np.count_nonzero(edges)) / edges.size,
        "r_v": (vertical_edges + 1.0) / (horizontal_edges + 1.0),
        "b_star": float(cv2.mean(lab[..., 2])[0]) - 128.0,
    }
