"""
bag_player: replays a rosbag2 in real time (this setting has no ``ros2 bag play``).

Publishes every topic of the bag with its recorded CDR bytes (so stamps and contents are
exactly the recorded ones), paced by the bag's timestamps divided by ``rate``; camera images
(sensor_msgs/Image, and CompressedImage as ``make_bag --compressed`` writes it) with the sensor-data QoS, everything
else reliable. Options: loop, start
offset, topic selection, /clock, and a wait for the camera's subscribers so a freshly started
graph sees the first frame. Exits 0 when the bag has been played (unless looping).

Paced playback (``pace_topics``, e.g. ``[cadenet/quality/detections, cadenet/weather]``): before each
camera frame the player waits until every pace topic has published a message stamped at or after
the previous frame (at most ``pace_timeout`` s), so a node slower than the camera still sees every
frame: what an evaluation of that node's output needs. Without it the bag plays at its own rate and
the newest-frame nodes skip what they cannot keep up with, as on a car.
"""
from __future__ import annotations

import importlib
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock

from cadenet_bag.bagio import BagReader, CAMERA_TYPES
from cadenet_bag.node_parameters import PARAMETERS
from cadenet_common.cdr import header_stamp_ns
from cadenet_common.ros.conversions import seconds_to_stamp, stamp_to_nanoseconds
from cadenet_common.ros.node_tools import diagnostic_array, diagnostic_name, spin_node
from cadenet_common.ros.parameters import declare_parameters
from cadenet_common.ros.qos import RELIABLE_QOS, SENSOR_DATA_QOS
from cadenet_common.ros.topics import DIAGNOSTICS
from cadenet_common.ros.transport import shared_memory_segment_bytes


def _message_class(msgtype: str):
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class BagPlayer(Node):
    def __init__(self):
        super().__init__("bag_player")
        self.params = declare_parameters(self, PARAMETERS)
        if not self.params.bag:
            raise ValueError("parameter 'bag' (the rosbag2 folder to play) is required")
        self.reader = BagReader(self.params.bag)
        self.reader.__enter__()
        selected = [t for t in self.params.topics if t]
        self.publishers_by_topic = {}
        self.camera_topics = []
        for topic, (msgtype, _count) in self.reader.topics.items():
            if selected and topic not in selected:
                continue
            qos: QoSProfile = SENSOR_DATA_QOS if msgtype in CAMERA_TYPES else RELIABLE_QOS
            name = topic.lstrip("/") if self.params.relative_topics else topic
            self.publishers_by_topic[topic] = self.create_publisher(_message_class(msgtype), name, qos)
            if msgtype in CAMERA_TYPES:  # raw or compressed frames
                self.camera_topics.append(topic)
        self.clock_publisher = self.create_publisher(Clock, "/clock", 10) if self.params.publish_clock else None
        self.diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.published = dict.fromkeys(self.publishers_by_topic, 0)
        self.pace_topics = [t for t in self.params.pace_topics if t]
        self._paced = threading.Condition()
        self._pace_latest = dict.fromkeys(self.pace_topics, -1)  # newest stamp (ns) seen on each pace topic
        self.paced_frames = 0
        self.pace_timeouts = 0
        self.finished = threading.Event()
        self._stop = threading.Event()  # set by close(): the playing thread ends before the bag is closed
        self.segment_bytes = shared_memory_segment_bytes()
        self.oversize: dict[str, int] = {}
        self.done_future = Future()
        self.create_timer(1.0, self._publish_diagnostics)
        self._thread = threading.Thread(target=self._play, name="bag_player", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"playing {self.params.bag}: {self.reader.message_count} messages on "
            f"{sorted(self.publishers_by_topic)} at x{self.params.rate}")

    def _wait_for_subscribers(self) -> None:
        want = self.params.wait_for_subscribers
        if want <= 0 or not self.camera_topics:
            return
        deadline = time.monotonic() + self.params.wait_timeout
        topic = self.camera_topics[0]
        edges = [self.resolve_topic_name(t) for t in self.params.wait_for_topics if t]

        def connected(name: str) -> bool:
            return self.count_publishers(name) >= 1 and self.count_subscribers(name) >= 1

        while rclpy.ok() and not self._stop.is_set() and time.monotonic() < deadline:
            if self.count_subscribers(self.publishers_by_topic[topic].topic_name) >= want and \
                    all(connected(name) for name in edges):
                time.sleep(self.params.start_delay)
                return
            time.sleep(0.05)
        missing = [name for name in edges if not connected(name)]
        self.get_logger().warning(f"{topic}: fewer than {want} subscribers, or {missing} without a publisher and a "
                                  f"subscriber, after {self.params.wait_timeout} s; playing anyway")

    def _subscribe_pace_topics(self) -> None:
        """Subscribe to each pace topic with its type as the graph announces it (waits up to ``wait_timeout``)."""
        # best effort + volatile matches every publisher (reliable or not, latched or not)
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
        deadline = time.monotonic() + self.params.wait_timeout
        pending = {self.resolve_topic_name(t): t for t in self.pace_topics}
        while pending and rclpy.ok() and not self._stop.is_set():
            announced = dict(self.get_topic_names_and_types())
            for name in [n for n in pending if announced.get(n)]:
                topic = pending.pop(name)
                self.create_subscription(_message_class(announced[name][0]), name,
                                         lambda msg, t=topic: self._on_pace(t, msg), qos)
            if pending and time.monotonic() > deadline:
                self.get_logger().warning(f"pace topics {sorted(pending)} not announced after "
                                          f"{self.params.wait_timeout} s; frames wait for them up to pace_timeout")
                return
            time.sleep(0.05)

    def _on_pace(self, topic: str, msg) -> None:
        stamp = stamp_to_nanoseconds(msg.header.stamp)
        with self._paced:
            self._pace_latest[topic] = max(self._pace_latest[topic], stamp)
            self._paced.notify_all()

    def _wait_for_pace(self, stamp_ns: int) -> float:
        """Wait until every pace topic has a message stamped >= ``stamp_ns`` (or pace_timeout); return the wait."""
        start = time.monotonic()
        with self._paced:
            done = self._paced.wait_for(lambda: self._stop.is_set() or
                                        all(s >= stamp_ns for s in self._pace_latest.values()),
                                        self.params.pace_timeout)
        self.paced_frames += 1
        if not done:
            self.pace_timeouts += 1
            late = [t for t, s in self._pace_latest.items() if s < stamp_ns]
            self.get_logger().warning(f"no output on {late} for the frame stamped {stamp_ns} within "
                                      f"{self.params.pace_timeout} s; playing on")
        return time.monotonic() - start

    def _play(self) -> None:
        try:
            self._wait_for_subscribers()
            if self.pace_topics:
                self._subscribe_pace_topics()
            start_ns = self.reader.start_time + int(self.params.start_offset * 1e9)
            while rclpy.ok() and not self._stop.is_set():
                self._play_once(start_ns)
                if not self.params.loop:
                    break
        except Exception as error:  # a corrupt bag must not hang the graph
            self.get_logger().error(f"playback failed: {type(error).__name__}: {error}")
        finally:
            self.get_logger().info(f"played {self.published}")
            self.finished.set()

    def _play_once(self, start_ns: int) -> None:
        wall_start = time.monotonic()
        rate = self.params.rate
        stop_ns = start_ns + int(self.params.duration * 1e9) if self.params.duration > 0 else None
        pending_frame = None  # header stamp of the last camera frame played, while pacing
        for message in self.reader.messages(list(self.publishers_by_topic), start_ns=start_ns):
            if not rclpy.ok() or self._stop.is_set() or (stop_ns is not None and message.timestamp >= stop_ns):
                return
            is_frame = message.topic in self.camera_topics
            if self.pace_topics and is_frame:
                if pending_frame is not None:
                    wall_start += self._wait_for_pace(pending_frame)  # the schedule moves on by the wait
                pending_frame = header_stamp_ns(message.data)
                pending_frame = message.timestamp if pending_frame is None else pending_frame
            due = wall_start + (message.timestamp - start_ns) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return
            if self.clock_publisher is not None:
                self.clock_publisher.publish(Clock(clock=seconds_to_stamp(message.timestamp * 1e-9)))
            if self.segment_bytes is not None and len(message.data) > self.segment_bytes:
                self._report_oversize(message)
            # Raw CDR: the exact recorded message, no deserialisation cost for large images.
            self.publishers_by_topic[message.topic].publish(message.data)
            self.published[message.topic] += 1
        if pending_frame is not None and rclpy.ok() and not self._stop.is_set():
            self._wait_for_pace(pending_frame)  # the last frame's outputs too, before the player says it is done

    def _report_oversize(self, message) -> None:
        """Count (and say once per topic) a message too large for the shared-memory transport."""
        count = self.oversize.get(message.topic, 0) + 1
        self.oversize[message.topic] = count
        if count == 1:
            self.get_logger().warning(
                f"{message.topic}: a {len(message.data) / 2**20:.1f} MB message exceeds the "
                f"{self.segment_bytes / 2**20:.0f} MB shared-memory segment of the Fast DDS profile "
                f"(FASTRTPS_DEFAULT_PROFILES_FILE); it goes as UDP fragments and may be lost: raise the profile's "
                f"segment_size for such frames (counted in diagnostics as too_large_for_transport)")

    def _publish_diagnostics(self) -> None:
        values = {f"published{topic}": n for topic, n in self.published.items()}
        values.update({f"too_large_for_transport{topic}": n for topic, n in self.oversize.items()})
        values["finished"] = self.finished.is_set()
        if self.pace_topics:
            values.update(paced_frames=self.paced_frames, pace_timeouts=self.pace_timeouts)
        self.diagnostics.publish(diagnostic_array(self, diagnostic_name(self), values))
        if self.finished.is_set() and self.params.exit_when_done and not self.done_future.done():
            self.done_future.set_result(0)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.reader.__exit__(None, None, None)


def main(args=None) -> int:
    code = spin_node(BagPlayer, args)
    sys.exit(code)


if __name__ == "__main__":
    main()
