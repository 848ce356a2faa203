"""
The graph's output as Foxglove channels, for the live server (foxglove_bridge) and MCAP files (render_tracks --mcap).

ROS-free (the Foxglove SDK only). :class:`FoxgloveStreams` makes the channels in one ``foxglove.Context``, so the
same code feeds whichever sinks that context has (a WebSocket server, an MCAP writer), and logs each message at
its source frame's stamp, so that Foxglove's image panel pairs every annotation with its frame:

- ``/camera/image/compressed`` (``foxglove.CompressedImage``): the camera as JPEG; a JPEG or PNG frame passes
  through as it came, a raw one is encoded;
- ``/cadenet/tracks/annotations``, ``/cadenet/safety/annotations``, ``/cadenet/quality/annotations``
  (``foxglove.ImageAnnotations``): a closed outline per box, in the overlay's colours (tracks by id, safety grey,
  quality orange) and a label per track;
- ``/cadenet/weather`` (JSON): the latched weather estimate.

Inputs are anything with the fields of the cadenet_msgs messages (rclpy's, or rosbags' copies of them).
"""
from __future__ import annotations

from typing import Iterable

import foxglove
from foxglove.channels import CompressedImageChannel, ImageAnnotationsChannel
from foxglove.messages import (Color, CompressedImage, ImageAnnotations, Point2, PointsAnnotation,
                               PointsAnnotationType, TextAnnotation, Timestamp)
import numpy as np

from cadenet_common.compressed_image import encode_compressed
from cadenet_visualization.overlay import box_corners, id_colour, SAFETY_GREY, track_label

CAMERA_CHANNEL = "/camera/image/compressed"
TRACKS_CHANNEL = "/cadenet/tracks/annotations"
SAFETY_CHANNEL = "/cadenet/safety/annotations"
QUALITY_CHANNEL = "/cadenet/quality/annotations"
WEATHER_CHANNEL = "/cadenet/weather"
QUALITY_ORANGE = (0, 140, 255)  # BGR
WEATHER_SCHEMA = {
    "type": "object", "title": "cadenet.WeatherState",
    "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                                  "nsec": {"type": "integer"}}},
                   "condition": {"type": "string"}, "severity": {"type": "number"},
                   "probabilities": {"type": "object", "additionalProperties": {"type": "number"}},
                   "source": {"type": "integer"}, "recommended_filter": {"type": "string"}},
}


def timestamp(stamp_ns: int) -> Timestamp:
    return Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)


def colour(bgr: tuple, alpha: float = 1.0) -> Color:
    """Convert an OpenCV BGR colour to Foxglove's RGBA in [0, 1]."""
    return Color(r=bgr[2] / 255.0, g=bgr[1] / 255.0, b=bgr[0] / 255.0, a=alpha)


def _outline(item, stamp: Timestamp, outline: tuple, thickness: float) -> PointsAnnotation:
    return PointsAnnotation(timestamp=stamp, type=PointsAnnotationType.LineLoop,
                            points=[Point2(x=float(x), y=float(y)) for x, y in box_corners(item)],
                            outline_color=colour(outline), thickness=thickness)


def track_annotations(tracks: Iterable, stamp_ns: int) -> ImageAnnotations:
    """Return a track array's boxes (the id's colour; coasting ones thinner) and labels as ImageAnnotations."""
    stamp = timestamp(stamp_ns)
    outlines, labels = [], []
    for t in tracks:
        bgr = id_colour(int(t.id))
        outlines.append(_outline(t, stamp, bgr, 1.0 if t.time_since_update > 1e-3 else 3.0))
        labels.append(TextAnnotation(timestamp=stamp, position=Point2(x=float(t.x_min), y=float(t.y_min)),
                                     text=track_label(t), font_size=14.0, text_color=colour((0, 0, 0)),
                                     background_color=colour(bgr)))
    return ImageAnnotations(points=outlines, texts=labels)


def detection_annotations(detections: Iterable, stamp_ns: int, outline: tuple) -> ImageAnnotations:
    """Return detection boxes, 1 px of one colour, as ImageAnnotations."""
    stamp = timestamp(stamp_ns)
    return ImageAnnotations(points=[_outline(d, stamp, outline, 1.0) for d in detections])


def weather_document(weather, stamp_ns: int) -> dict:
    """Return the JSON message of a WeatherState."""
    return {"timestamp": {"sec": stamp_ns // 1_000_000_000, "nsec": stamp_ns % 1_000_000_000},
            "condition": weather.condition, "severity": float(weather.severity),
            "probabilities": {c: float(p) for c, p in zip(weather.conditions, weather.probabilities)},
            "source": int(weather.source), "recommended_filter": weather.recommended_filter}


class FoxgloveStreams:
    """The channels of one Foxglove context (its sinks: a live server, an MCAP file), and what is logged on them."""

    def __init__(self, context: foxglove.Context, jpeg_quality: int = 80):
        self.jpeg_quality = jpeg_quality
        self.camera = CompressedImageChannel(CAMERA_CHANNEL, context=context)
        self.tracks = ImageAnnotationsChannel(TRACKS_CHANNEL, context=context)
        self.safety = ImageAnnotationsChannel(SAFETY_CHANNEL, context=context)
        self.quality = ImageAnnotationsChannel(QUALITY_CHANNEL, context=context)
        self.weather = foxglove.Channel(WEATHER_CHANNEL, schema=WEATHER_SCHEMA, context=context)
        self.logged = dict.fromkeys(("camera", "tracks", "safety", "quality", "weather"), 0)

    def log_frame(self, stamp_ns: int, frame_id: str, bgr: np.ndarray | None = None, compressed: bytes | None = None,
                  kind: str = "jpeg") -> None:
        """Log a frame: ``compressed`` (JPEG or PNG bytes, ``kind``) as it is, else ``bgr`` encoded as JPEG."""
        if compressed is None:
            compressed, kind = encode_compressed(bgr, "jpeg", self.jpeg_quality), "jpeg"
        self.camera.log(CompressedImage(timestamp=timestamp(stamp_ns), frame_id=frame_id, data=bytes(compressed),
                                        format=kind), log_time=stamp_ns)
        self.logged["camera"] += 1

    def log_tracks(self, tracks: Iterable, stamp_ns: int) -> None:
        self.tracks.log(track_annotations(tracks, stamp_ns), log_time=stamp_ns)
        self.logged["tracks"] += 1

    def log_detections(self, stream: str, detections: Iterable, stamp_ns: int) -> None:
        """Log one detection array of ``stream`` (``safety`` or ``quality``)."""
        channel, outline = (self.safety, SAFETY_GREY) if stream == "safety" else (self.quality, QUALITY_ORANGE)
        channel.log(detection_annotations(detections, stamp_ns, outline), log_time=stamp_ns)
        self.logged[stream] += 1

    def log_weather(self, weather, stamp_ns: int) -> None:
        self.weather.log(weather_document(weather, stamp_ns), log_time=stamp_ns)
        self.logged["weather"] += 1
