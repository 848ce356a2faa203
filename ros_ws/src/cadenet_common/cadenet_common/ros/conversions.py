"""Conversions between the ROS messages of the graph and the ROS-free types (Detections, numpy)."""
from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from cadenet_msgs.msg import Detection, DetectionArray
import numpy as np
from sensor_msgs.msg import Image

from cadenet_common.detections import Detections, STREAM_NAMES
from cadenet_common.image_conversion import bgr8_to_image_fields, image_to_bgr8

__all__ = ["image_to_bgr8", "bgr8_to_image", "detections_to_msg", "msg_to_detections",
           "stamp_to_seconds", "seconds_to_stamp", "stamp_to_nanoseconds"]


def stamp_to_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_to_nanoseconds(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def seconds_to_stamp(seconds: float) -> Time:
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def bgr8_to_image(image: np.ndarray, header) -> Image:
    return Image(header=header, **bgr8_to_image_fields(image))


def detections_to_msg(detections: Detections, header, frame_sequence: int, stream: int,
                      width: int, height: int, processing_time: float) -> DetectionArray:
    """Return a DetectionArray of one frame; ``stream`` is a STREAM_* id of the whole array."""
    msg = DetectionArray(header=header, frame_sequence=int(frame_sequence),
                         stream=STREAM_NAMES.get(stream, "unknown"), image_width=int(width),
                         image_height=int(height), processing_time=float(processing_time))
    boxes = detections.boxes.tolist()
    scores = detections.scores.tolist()
    ids = detections.class_ids.tolist()
    reliability = detections.reliability.tolist()
    streams = detections.streams.tolist()
    msg.detections = [
        Detection(class_id=int(ids[i]), class_name=detections.class_name(ids[i]), score=scores[i],
                  x_min=boxes[i][0], y_min=boxes[i][1], x_max=boxes[i][2], y_max=boxes[i][3],
                  reliability=reliability[i], stream=int(streams[i] or stream))
        for i in range(len(detections))]
    return msg


def msg_to_detections(msg: DetectionArray) -> Detections:
    items = msg.detections
    return Detections(
        boxes=np.array([[d.x_min, d.y_min, d.x_max, d.y_max] for d in items], np.float32).reshape(-1, 4),
        scores=np.array([d.score for d in items], np.float32),
        class_ids=np.array([d.class_id for d in items], np.int32),
        reliability=np.array([d.reliability if not math.isnan(d.reliability) else np.nan
                              for d in items], np.float32),
        streams=np.array([d.stream for d in items], np.uint8))
