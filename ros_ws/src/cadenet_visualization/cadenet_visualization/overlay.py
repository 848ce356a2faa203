"""
Drawing the graph's output on a camera frame: what the live overlay (overlay_node) and render_tracks both draw.

ROS-free. Tracks and detections are anything with the fields of cadenet_msgs/Track and Detection (the messages,
or rosbags' copies of them). Each track: its box in a colour of its own id (twice as thick when a detection
updated it at this stamp, thin when coasting), a label with its id, class, confidence, the stream that last
updated it (S: safety, Q: quality, S+Q: both in one update) and ``coasting``; detections as thin boxes of one
colour; status lines on a dark band at the top.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import cv2
import numpy as np

STREAM_TAGS = {0: "", 1: "S", 2: "Q", 3: "S+Q"}  # Track.updated_by bit mask -> label
LEGEND = "S: safety  Q: quality  S+Q: both  thin: coasting"
SAFETY_GREY = (160, 160, 160)
COASTING_AFTER_S = 1e-3  # a track not updated at its array's stamp has time_since_update > 0


def id_colour(track_id: int) -> tuple:
    """Return a BGR colour of its own for every id (golden-ratio hues, full saturation)."""
    hue = int((track_id * 0.618033988749895 % 1.0) * 179)
    bgr = cv2.cvtColor(np.uint8([[[hue, 220, 255]]]), cv2.COLOR_HSV2BGR)[0, 0]
    return int(bgr[0]), int(bgr[1]), int(bgr[2])


def is_coasting(track) -> bool:
    """Return whether no detection updated the track at its array's stamp."""
    return track.time_since_update > COASTING_AFTER_S


def track_label(track) -> str:
    """Return ``#id class confidence stream [coasting]``, the text drawn beside a track's box."""
    label = f"#{track.id} {track.class_name} {track.confidence:.2f} {STREAM_TAGS.get(int(track.updated_by), '?')}"
    return label + (" coasting" if is_coasting(track) else "")


def box_corners(item) -> list[tuple[float, float]]:
    """Return the four corners of a track's or detection's box, clockwise from the top left (image px)."""
    return [(item.x_min, item.y_min), (item.x_max, item.y_min), (item.x_max, item.y_max), (item.x_min, item.y_max)]


def line_width(image_width: int) -> int:
    """Return the px of a coasting track's outline (an updated one gets twice that) for a frame this wide."""
    return max(1, int(round(image_width / 640)))


def text_scale(image_width: int) -> float:
    return max(0.45, image_width / 1600)


def draw_detections(canvas: np.ndarray, detections: Iterable, colour: tuple = SAFETY_GREY) -> None:
    """Draw detection boxes, 1 px, in place."""
    for d in detections:
        cv2.rectangle(canvas, (int(d.x_min), int(d.y_min)), (int(d.x_max), int(d.y_max)), colour, 1)


def draw_tracks(canvas: np.ndarray, tracks: Iterable) -> None:
    """Draw every track's box and label, in place."""
    scale, thick = text_scale(canvas.shape[1]), line_width(canvas.shape[1])
    for t in tracks:
        colour = id_colour(int(t.id))
        p0, p1 = (int(t.x_min), int(t.y_min)), (int(t.x_max), int(t.y_max))
        cv2.rectangle(canvas, p0, p1, colour, thick if is_coasting(t) else 2 * thick, cv2.LINE_AA)
        label = track_label(t)
        (w, h), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        top = max(h + 4, p0[1])
        cv2.rectangle(canvas, (p0[0], top - h - 4), (p0[0] + w + 4, top), colour, -1)
        cv2.putText(canvas, label, (p0[0] + 2, top - 3), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)


def draw_status(canvas: np.ndarray, lines: Sequence[str]) -> None:
    """Write status lines in white on a darkened band across the top of the frame, in place."""
    scale = text_scale(canvas.shape[1])
    line = int(22 * scale / 0.45)
    band = canvas[:len(lines) * line + 8]
    band[:] = (band * 0.45).astype(np.uint8)  # a dark band under the text (Hershey glyphs widen with thickness)
    for row, text in enumerate(lines):
        cv2.putText(canvas, text, (8, line * (row + 1)), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1,
                    cv2.LINE_AA)


def draw_overlay(bgr: np.ndarray, tracks: Iterable, detections: Iterable = (), status: Sequence[str] = ()
                 ) -> np.ndarray:
    """Return a copy of the frame with the detections (grey), the tracks and the status lines drawn."""
    canvas = bgr.copy()
    draw_detections(canvas, detections)
    draw_tracks(canvas, tracks)
    if status:
        draw_status(canvas, list(status))
    return canvas


def live_status(track_count: int, weather: str | None, weather_age: float | None, quality_lag: float | None,
                quality_age: float | None) -> list[str]:
    """Return the overlay's status lines: tracks, the latched weather and the last quality lag, with their ages."""
    weather_text = f"weather {weather} ({weather_age:.0f} s ago)" if weather else "weather -"
    lag_text = (f"quality lag {quality_lag * 1e3:.0f} ms ({quality_age:.0f} s ago)" if quality_lag is not None
                else "quality lag -")
    return [f"tracks {track_count}  {weather_text}  {lag_text}", LEGEND]


class RecentFrames:
    """The newest camera frames by stamp (ns), at most ``keep``: where a track array finds the frame it was made of."""

    def __init__(self, keep: int):
        self.keep = keep
        self._frames: dict[int, object] = {}  # insertion order = arrival order

    def add(self, stamp_ns: int, frame) -> None:
        self._frames.pop(stamp_ns, None)
        self._frames[stamp_ns] = frame
        while len(self._frames) > self.keep:
            del self._frames[next(iter(self._frames))]

    def get(self, stamp_ns: int):
        return self._frames.get(stamp_ns)

    def __len__(self) -> int:
        return len(self._frames)
