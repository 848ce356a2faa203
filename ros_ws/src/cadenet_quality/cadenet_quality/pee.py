"""
PEE, the paper's Patch-level Entropy Estimation (section 3, Module 2): a reliability map R(j).

Each 16x16 patch j of the grey frame gets the Shannon entropy of its 16-bin grey histogram,
``H(j) = -sum_k h_j(k) log2 h_j(k)`` (0 log 0 = 0), in [0, log2 16 = 4] bits.

Which way R points. The paper's text says a high R(j) marks "a sharp, information-rich patch" and
its EG-NMS trusts the safety detector where R is high, but its formula ``R = 1 - H/log2 16`` is 1
on a flat patch (H = 0) and 0 on pure noise, the opposite. The project follows the text (and the
EG-NMS semantics): the default ``reliability_mode="normalised_entropy"`` is ``R = H / log2(bins)``,
high on texture and low on flat, washed-out patches; ``reliability_mode="paper_formula"`` is the
literal ``R = 1 - H / log2(bins)``, kept so the two can be measured against each other.

Vectorised: the grey levels are quantised to ``bins`` levels, every pixel's (patch, level) pair is
one integer index, and one ``np.bincount`` gives all patch histograms at once; entropies come from
a lookup table over the counts. A frame whose size is not a multiple of the patch size is padded
by reflection, so edge patches are full patches of real content. The grid is bilinearly upsampled
to full resolution (``cv2.resize``) on demand.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from cadenet_common.bounded_cache import byte_bounded_cache

RELIABILITY_MODES = ("normalised_entropy", "paper_formula")


@dataclass
class ReliabilityMap:
    """R(j) per patch (``grid``, shape (ceil(H/p), ceil(W/p))) of an image of ``shape`` (H, W)."""

    grid: np.ndarray
    patch_size: int
    shape: tuple
    entropy: np.ndarray | None = None  # H(j) in bits, same shape as grid
    _full: np.ndarray | None = field(default=None, repr=False)

    def full_resolution(self) -> np.ndarray:
        """R bilinearly upsampled to the image size (H, W), float32; computed once."""
        if self._full is None:
            height, width = self.shape
            padded_h, padded_w = (n * self.patch_size for n in self.grid.shape)
            full = cv2.resize(self.grid, (padded_w, padded_h), interpolation=cv2.INTER_LINEAR)
            self._full = np.ascontiguousarray(full[:height, :width])
        return self._full


# 8 B per pixel: 7 MB for a 1280x720 frame, 128 MB for 16 Mpx; the cache holds at most 64 MB.
@byte_bounded_cache(64 << 20)
def _patch_index_base(padded_h: int, padded_w: int, patch_size: int, bins: int) -> np.ndarray:
    """Return bins * (patch index) of every pixel, as intp (what np.bincount wants), cached per frame size."""
    rows = np.arange(padded_h) // patch_size
    cols = np.arange(padded_w) // patch_size
    patches_per_row = padded_w // patch_size
    base = (rows[:, None] * patches_per_row + cols[None, :]) * bins
    base = base.astype(np.intp)
    base.setflags(write=False)
    return base


@byte_bounded_cache(1 << 20)
def _entropy_table(pixels_per_patch: int) -> np.ndarray:
    """-p log2 p for every possible count c (p = c / pixels_per_patch)."""
    p = np.arange(pixels_per_patch + 1, dtype=np.float64) / pixels_per_patch
    table = np.zeros_like(p)
    table[1:] = -p[1:] * np.log2(p[1:])
    table.setflags(write=False)
    return table


@byte_bounded_cache(1 << 16)
def _quantisation_table(bins: int) -> np.ndarray:
    return (np.arange(256) * bins // 256).astype(np.uint8)


def to_grey(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(f"PEE needs a uint8 grey or BGR image, got {getattr(image, 'dtype', type(image))} "
                         f"{getattr(image, 'shape', '')}")
    if image.ndim == 3:
        if image.shape[2] != 3:
            raise ValueError(f"PEE needs 1 or 3 channels, got {image.shape[2]}")
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def patch_entropy(grey: np.ndarray, patch_size: int = 16, bins: int = 16) -> np.ndarray:
    """Shannon entropy (bits) of the ``bins``-level histogram of every patch; shape = patch grid."""
    if patch_size < 1 or not 2 <= bins <= 256:
        raise ValueError(f"patch_size must be >= 1 and bins in [2, 256], got {patch_size}, {bins}")
    height, width = grey.shape
    grid_h, grid_w = -(-height // patch_size), -(-width // patch_size)
    pad_h, pad_w = grid_h * patch_size - height, grid_w * patch_size - width
    if pad_h or pad_w:
        border = cv2.BORDER_REFLECT if pad_h < height and pad_w < width else cv2.BORDER_REPLICATE
        grey = cv2.copyMakeBorder(grey, 0, pad_h, 0, pad_w, border)
    levels = cv2.LUT(grey, _quantisation_table(bins)) if bins != 16 else np.right_shift(grey, 4)
    index = np.add(_patch_index_base(grey.shape[0], grey.shape[1], patch_size, bins), levels)
    counts = np.bincount(index.ravel(), minlength=grid_h * grid_w * bins).reshape(grid_h, grid_w, bins)
    return _entropy_table(patch_size * patch_size)[counts].sum(axis=2)


def reliability_map(image: np.ndarray, patch_size: int = 16, bins: int = 16,
                    mode: str = "normalised_entropy") -> ReliabilityMap:
    """PEE of a uint8 grey or BGR frame; ``mode`` as in the module doc."""
    if mode not in RELIABILITY_MODES:
        raise ValueError(f"reliability_mode {mode!r} is not one of {RELIABILITY_MODES}")
    grey = to_grey(image)
    entropy = patch_entropy(grey, patch_size, bins)
    normalised = (entropy / np.log2(bins)).astype(np.float32)
    grid = normalised if mode == "normalised_entropy" else (1.0 - normalised)
    return ReliabilityMap(grid=np.clip(grid, 0.0, 1.0, out=grid), patch_size=patch_size,
                          shape=grey.shape, entropy=entropy)


def reliability_at(source, boxes: np.ndarray, patch_size: int | None = None) -> np.ndarray:
    """
    R at each box centre, shape (N,), float32.

    ``source`` is a :class:`ReliabilityMap` (the R of the patch j_d containing each centre, as the
    paper's EG-NMS indexes it), a patch grid with ``patch_size`` given (the same), or a full-
    resolution map (``patch_size=None``: the pixel at each centre). Centres outside the image take
    the nearest patch/pixel.
    """
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    if isinstance(source, ReliabilityMap):
        grid, patch_size = source.grid, source.patch_size
    else:
        grid = np.asarray(source, np.float32)
        patch_size = patch_size or 1
    if grid.ndim != 2:
        raise ValueError(f"reliability grid must be 2-D, got shape {grid.shape}")
    scale = 0.5 / patch_size
    columns = ((boxes[:, 0] + boxes[:, 2]) * scale).astype(np.intp)
    rows = ((boxes[:, 1] + boxes[:, 3]) * scale).astype(np.intp)
    np.clip(columns, 0, grid.shape[1] - 1, out=columns)
    np.clip(rows, 0, grid.shape[0] - 1, out=rows)
    return grid[rows, columns]
