"""
rosbag2 writing and reading with the pure-Python ``rosbags`` library (no ``ros2 bag`` needed).

ROS-free: messages are built with rosbags' Jazzy typestore, extended with the cadenet_msgs
definitions, and serialised to CDR exactly as a ROS 2 publisher would, so ``ros2 bag play``
on a full ROS install plays the bags, and our own player publishes the raw CDR bytes.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
import pathlib
from typing import Iterator, Sequence

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

from cadenet_common.compressed_image import encode_compressed, transport_format
from cadenet_common.detections import Detections, STREAM_GROUND_TRUTH, STREAM_NAMES

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
CAMERA_TYPES = (IMAGE_TYPE, COMPRESSED_IMAGE_TYPE)  # what the player plays with the sensor-data QoS
DETECTION_ARRAY_TYPE = "cadenet_msgs/msg/DetectionArray"
WEATHER_STATE_TYPE = "cadenet_msgs/msg/WeatherState"
# The topics make_bag records (absolute, as recorded; bag_player replays them into its namespace).
CAMERA_TOPIC = "/camera/image_raw"
GROUND_TRUTH_TOPIC = "/dawn/ground_truth"
WEATHER_TOPIC = "/dawn/weather"
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}

_TYPESTORE = None


def cadenet_msg_dir() -> pathlib.Path:
    """Folder of the cadenet_msgs .msg files: the installed share dir, else the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = pathlib.Path(get_package_share_directory("cadenet_msgs")) / "msg"
        if installed.is_dir():
            return installed
    except Exception:  # not built or not on AMENT_PREFIX_PATH: use the sources
        pass
    here = pathlib.Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent / "cadenet_msgs" / "msg"
        if candidate.is_dir():
            return candidate
        candidate = parent / "ros_ws" / "src" / "cadenet_msgs" / "msg"
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError("cannot find the cadenet_msgs .msg definitions")


def typestore():
    """Return the Jazzy typestore with cadenet_msgs registered (built once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        store = get_typestore(Stores.ROS2_JAZZY)
        types = {}
        for path in sorted(cadenet_msg_dir().glob("*.msg")):
            types.update(get_types_from_msg(path.read_text(), f"cadenet_msgs/msg/{path.stem}"))
        store.register(types)
        _TYPESTORE = store
    return _TYPESTORE


def _header(stamp_ns: int, frame_id: str):
    store = typestore()
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    return Header(stamp=Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
                  frame_id=frame_id)


def image_cdr(bgr: np.ndarray, stamp_ns: int, frame_id: str) -> bytes:
    store = typestore()
    Image = store.types[IMAGE_TYPE]
    height, width = bgr.shape[:2]
    msg = Image(header=_header(stamp_ns, frame_id), height=height, width=width, encoding="bgr8",
                is_bigendian=0, step=width * 3, data=np.ascontiguousarray(bgr).reshape(-1))
    return bytes(store.serialize_cdr(msg, IMAGE_TYPE))


def compressed_image_cdr(bgr: np.ndarray, stamp_ns: int, frame_id: str, kind: str = "jpeg",
                         quality: int = 90) -> bytes:
    """Return a serialised sensor_msgs/CompressedImage of the frame, as image_transport's compressed plugin would."""
    store = typestore()
    CompressedImage = store.types[COMPRESSED_IMAGE_TYPE]
    msg = CompressedImage(header=_header(stamp_ns, frame_id), format=transport_format(kind),
                          data=np.frombuffer(encode_compressed(bgr, kind, quality), np.uint8))
    return bytes(store.serialize_cdr(msg, COMPRESSED_IMAGE_TYPE))


def detections_cdr(detections: Detections, stamp_ns: int, frame_id: str, frame_sequence: int,
                   width: int, height: int, stream: int = STREAM_GROUND_TRUTH) -> bytes:
    store = typestore()
    Detection = store.types["cadenet_msgs/msg/Detection"]
    DetectionArray = store.types[DETECTION_ARRAY_TYPE]
    items = [Detection(class_id=int(c), class_name=detections.class_name(int(c)), score=float(s),
                       x_min=float(b[0]), y_min=float(b[1]), x_max=float(b[2]), y_max=float(b[3]),
                       reliability=float("nan"), stream=stream)
             for b, s, c in zip(detections.boxes, detections.scores, detections.class_ids)]
    msg = DetectionArray(header=_header(stamp_ns, frame_id), frame_sequence=frame_sequence,
                         stream=STREAM_NAMES[stream], image_width=width, image_height=height,
                         processing_time=0.0, detections=items)
    return bytes(store.serialize_cdr(msg, DETECTION_ARRAY_TYPE))


def weather_label_cdr(condition: str, stamp_ns: int, frame_id: str,
                      conditions: Sequence[str]) -> bytes:
    store = typestore()
    WeatherState = store.types[WEATHER_STATE_TYPE]
    probabilities = np.array([1.0 if c == condition else 0.0 for c in conditions], np.float32)
    msg = WeatherState(
        header=_header(stamp_ns, frame_id), condition=condition, severity=float("nan"),
        conditions=list(conditions), probabilities=probabilities, top2_spread=1.0,
        source=WeatherState.SOURCE_GROUND_TRUTH, recommended_filter="",
        filter_parameter_names=[], filter_parameter_values=np.zeros(0, np.float64),
        recommendation_score=0.0, neighbours=0)
    return bytes(store.serialize_cdr(msg, WEATHER_STATE_TYPE))


class BagWriter:
    """
    A rosbag2 of camera frames plus, optionally, ground truth and weather labels.

    With ``compression`` (``jpeg`` or ``png``) the frames are sensor_msgs/CompressedImage on
    ``<camera_topic>/compressed`` (image_transport's naming), JPEG at ``quality``; else raw bgr8 Images.
    """

    def __init__(self, path: str | os.PathLike, storage: str = "mcap", camera_topic=CAMERA_TOPIC,
                 ground_truth_topic=GROUND_TRUTH_TOPIC, weather_topic=WEATHER_TOPIC, compression: str | None = None,
                 quality: int = 90):
        if storage not in STORAGES:
            raise ValueError(f"storage {storage!r} is not one of {sorted(STORAGES)}")
        self.compression, self.quality = compression, quality
        if compression:
            camera_topic = camera_topic.rstrip("/") + "/compressed"
        self.path = pathlib.Path(path)
        self._writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage])
        self._topics = (camera_topic, ground_truth_topic, weather_topic)
        self._connections = {}
        self.counts = dict.fromkeys(self._topics, 0)

    def __enter__(self) -> "BagWriter":
        self._writer.open()
        store = typestore()
        camera_type = COMPRESSED_IMAGE_TYPE if self.compression else IMAGE_TYPE
        for topic, msgtype in zip(self._topics, (camera_type, DETECTION_ARRAY_TYPE, WEATHER_STATE_TYPE)):
            self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=store)
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()

    def _write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        self._writer.write(self._connections[topic], stamp_ns, data)
        self.counts[topic] += 1

    def write_frame(self, bgr, stamp_ns, frame_id="camera", frame_sequence=0, ground_truth=None,
                    condition=None, conditions=("fog", "rain", "sand", "snow")) -> None:
        camera, gt_topic, weather_topic = self._topics
        frame = compressed_image_cdr(bgr, stamp_ns, frame_id, self.compression, self.quality) if self.compression \
            else image_cdr(bgr, stamp_ns, frame_id)
        self._write(camera, stamp_ns, frame)
        if ground_truth is not None:
            height, width = bgr.shape[:2]
            self._write(gt_topic, stamp_ns, detections_cdr(ground_truth, stamp_ns, frame_id,
                                                           frame_sequence, width, height))
        if condition is not None:
            self._write(weather_topic, stamp_ns, weather_label_cdr(condition, stamp_ns, frame_id,
                                                                   conditions))


@dataclass
class BagMessage:
    topic: str
    msgtype: str
    timestamp: int   # ns, bag (receive) time
    data: bytes      # CDR


class BagReader:
    """Messages of a rosbag2 (either storage) in time order, raw or deserialised."""

    def __init__(self, path: str | os.PathLike):
        self.path = pathlib.Path(path)
        if not (self.path / "metadata.yaml").is_file():
            raise FileNotFoundError(f"{self.path} is not a rosbag2 folder (no metadata.yaml)")
        self._reader = Reader(self.path)

    def __enter__(self) -> "BagReader":
        self._reader.open()
        return self

    def __exit__(self, *exc) -> None:
        self._reader.close()

    @property
    def topics(self) -> dict[str, tuple[str, int]]:
        """Map each topic to (message type, message count)."""
        return {c.topic: (c.msgtype, c.msgcount) for c in self._reader.connections}

    @property
    def message_count(self) -> int:
        return self._reader.message_count

    @property
    def start_time(self) -> int:
        return self._reader.start_time

    @property
    def duration(self) -> int:
        return self._reader.duration

    def messages(self, topics: Sequence[str] | None = None, start_ns: int | None = None
                 ) -> Iterator[BagMessage]:
        connections = [c for c in self._reader.connections if not topics or c.topic in topics]
        for connection, timestamp, data in self._reader.messages(connections, start=start_ns):
            yield BagMessage(connection.topic, connection.msgtype, timestamp, bytes(data))

    @property
    def camera_topics(self) -> list[str]:
        """Return the topics of camera frames, raw or compressed."""
        return [topic for topic, (msgtype, _) in self.topics.items() if msgtype in CAMERA_TYPES]

    @property
    def camera_transport(self) -> str:
        """Return the ``camera_transport`` the nodes need for this bag: compressed if its frames are CompressedImage."""
        kinds = {msgtype for msgtype, _ in self.topics.values()}
        return "compressed" if COMPRESSED_IMAGE_TYPE in kinds and IMAGE_TYPE not in kinds else "raw"

    def decoded(self, topics: Sequence[str] | None = None):
        """(topic, timestamp, message) with rosbags' dataclass messages."""
        store = typestore()
        for message in self.messages(topics):
            yield message.topic, message.timestamp, store.deserialize_cdr(message.data, message.msgtype)
