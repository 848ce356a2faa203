"""
Overlapping tiles of a frame, for re-detecting small, distant objects at a larger scale (ROS-free).

A detector with a fixed input (the offline YOLO11n export is 640x640) sees a 1280x720 frame at half
scale, so a car 20 px tall reaches it as 10 px: below what it finds reliably, and most of what it misses
on DAWN. A tile of ``fraction`` of the frame per side is seen at ``1 / fraction`` times that scale.

``tile_grid(width, height, rows, cols, fraction)`` places ``rows x cols`` tiles of ``fraction`` of the
frame's width and height, evenly spaced from edge to edge (neighbours overlap by ``2 - 1/fraction`` of
a tile when there are two per side, so an object narrower than the overlap lies whole in at least one
tile); with one row (or column) the tile is centred, which covers the horizon band where distant
vehicles are. Boxes found in a tile are mapped back to frame pixels by :func:`to_frame`; a box that
touches an edge of the tile *inside* the frame is a cut-off part of an object (:func:`cut_by_tile_edge`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cadenet_common.detections import Detections


@dataclass(frozen=True)
class Tile:
    """One tile: pixel bounds in the frame (x1, y1 exclusive) and which of its edges lie inside the frame."""

    x0: int
    y0: int
    x1: int
    y1: int
    inner: tuple  # (left, top, right, bottom): True where that edge is not the frame's own

    @property
    def box(self) -> np.ndarray:
        return np.array([self.x0, self.y0, self.x1, self.y1], np.float32)

    def crop(self, image: np.ndarray) -> np.ndarray:
        """Return the tile's pixels (a contiguous copy, as a detector wants them)."""
        return np.ascontiguousarray(image[self.y0:self.y1, self.x0:self.x1])


def _starts(length: int, size: int, count: int) -> list[int]:
    if count == 1:
        return [(length - size) // 2]
    return [round(i * (length - size) / (count - 1)) for i in range(count)]


def tile_grid(width: int, height: int, rows: int, cols: int, fraction: float) -> list[Tile]:
    """Return the ``rows x cols`` tiles of the module doc (none when rows or cols is 0)."""
    if rows <= 0 or cols <= 0:
        return []
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"tile fraction must lie in (0, 1], got {fraction}")
    tile_w, tile_h = max(1, round(width * fraction)), max(1, round(height * fraction))
    tiles = []
    for y0 in _starts(height, tile_h, rows):
        for x0 in _starts(width, tile_w, cols):
            x1, y1 = x0 + tile_w, y0 + tile_h
            tiles.append(Tile(x0, y0, x1, y1, (x0 > 0, y0 > 0, x1 < width, y1 < height)))
    return tiles


def to_frame(detections: Detections, tile: Tile) -> Detections:
    """Return tile detections in frame pixels."""
    out = detections.select(slice(None))
    out.boxes = out.boxes + np.array([tile.x0, tile.y0, tile.x0, tile.y0], np.float32)
    return out


def cut_by_tile_edge(boxes: np.ndarray, tile: Tile, margin: float) -> np.ndarray:
    """Return, per frame-pixel box, whether it lies within ``margin`` px of an edge of ``tile`` inside the frame."""
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    left, top, right, bottom = tile.inner
    cut = np.zeros(len(boxes), bool)
    if left:
        cut |= boxes[:, 0] <= tile.x0 + margin
    if top:
        cut |= boxes[:, 1] <= tile.y0 + margin
    if right:
        cut |= boxes[:, 2] >= tile.x1 - margin
    if bottom:
        cut |= boxes[:, 3] >= tile.y1 - margin
    return cut


def inside(boxes: np.ndarray, region: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Return, per box, whether it lies whole inside ``region`` (x0, y0, x1, y1) shrunk by ``margin`` px."""
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    x0, y0, x1, y1 = np.asarray(region, np.float32)
    return ((boxes[:, 0] > x0 + margin) & (boxes[:, 1] > y0 + margin)
            & (boxes[:, 2] < x1 - margin) & (boxes[:, 3] < y1 - margin))


@dataclass(frozen=True)
class Placement:
    """Where a tile sits in a packed canvas: its offset there, and which of its canvas edges are seams."""

    tile: Tile
    x: int
    y: int
    seams: tuple  # (left, top, right, bottom): True where another tile adjoins in the canvas


def pack_tiles(image: np.ndarray, tiles) -> tuple[np.ndarray, list[Placement]]:
    """
    Return one canvas holding ``tiles`` side by side and where each one sits: several tiles, one inference.

    Tiles wider than tall are stacked vertically, others horizontally, so the canvas stays near square and a
    fixed square detector input loses little to letterboxing. Unfilled canvas is black.
    """
    tiles = list(tiles)
    widths, heights = [t.x1 - t.x0 for t in tiles], [t.y1 - t.y0 for t in tiles]
    vertical = max(widths) >= max(heights)
    shape = (sum(heights), max(widths)) if vertical else (max(heights), sum(widths))
    canvas = np.zeros(shape + image.shape[2:], image.dtype)
    placements, offset = [], 0
    for index, (tile, width, height) in enumerate(zip(tiles, widths, heights)):
        x, y = (0, offset) if vertical else (offset, 0)
        canvas[y:y + height, x:x + width] = image[tile.y0:tile.y1, tile.x0:tile.x1]
        first, last = index == 0, index == len(tiles) - 1
        seams = (False, not first, False, not last) if vertical else (not first, False, not last, False)
        placements.append(Placement(tile, x, y, seams))
        offset += height if vertical else width
    return canvas, placements


def unpack(detections: Detections, placement: Placement, margin: float) -> tuple[Detections, np.ndarray]:
    """
    Return the canvas detections that lie in one placed tile, in frame pixels, and which are cut off.

    A box belongs to the tile holding its centre; it is cut off when it reaches within ``margin`` px of a seam
    (it may hold pixels of the neighbouring tile) or of the tile's own inner edges.
    """
    tile = placement.tile
    width, height = tile.x1 - tile.x0, tile.y1 - tile.y0
    boxes = detections.boxes - np.array([placement.x, placement.y, placement.x, placement.y], np.float32)
    centre_x, centre_y = (boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2
    mine = (centre_x >= 0) & (centre_x < width) & (centre_y >= 0) & (centre_y < height)
    local = detections.select(mine)
    local.boxes = boxes[mine]
    left, top, right, bottom = placement.seams
    seam_cut = np.zeros(len(local), bool)
    if left:
        seam_cut |= local.boxes[:, 0] <= margin
    if top:
        seam_cut |= local.boxes[:, 1] <= margin
    if right:
        seam_cut |= local.boxes[:, 2] >= width - margin
    if bottom:
        seam_cut |= local.boxes[:, 3] >= height - margin
    framed = to_frame(local, tile)
    return framed, seam_cut | cut_by_tile_edge(framed.boxes, tile, margin)
