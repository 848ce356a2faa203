"""
bag_player: replays a rosbag2 in real time (this setting has no ``ros2 bag play``).

Publishes every topic of the bag with its recorded CDR bytes (so stamps and contents are
exactly the recorded ones), paced by the bag's timestamps divided by ``rate``; camera images
(sensor_msgs/Image) with the sensor-data QoS, everything else reliable. Options: loop, start
offset, topic selection, /clock, and a wait for the camera's subscribers so a freshly started
graph sees the first frame. Exits 0 when the bag has been played (unless looping).
"""
from __future__ import annotations

import importlib
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.task import Future
from rosgraph_msgs.msg import Clock

from cadenet_bag.bagio import BagReader, IMAGE_TYPE
from cadenet_common.parameters import ParameterSpec
from cadenet_common.ros.conversions import seconds_to_stamp
from cadenet_common.ros.node_tools import diagnostic_array, diagnostic_name, spin_node
from cadenet_common.ros.parameters import declare_parameters
from cadenet_common.ros.qos import RELIABLE_QOS, SENSOR_DATA_QOS
from cadenet_common.ros.topics import DIAGNOSTICS

PARAMETERS = [
    ParameterSpec("bag", "", "path of the rosbag2 folder to play (required)"),
    ParameterSpec("rate", 1.0, "playback speed factor (1.0 = real time)", range=(0.001, 1000.0)),
    ParameterSpec("loop", False, "restart from the beginning when the bag ends"),
    ParameterSpec("start_offset", 0.0, "seconds into the bag to start from", range=(0.0, 1e9)),
    ParameterSpec("duration", 0.0, "s of bag time to play from the start offset (0 = to the end)",
                  range=(0.0, 1e9)),
    ParameterSpec("topics", [""], "topics to play; [''] = all"),
    ParameterSpec("publish_clock", False, "publish /clock from the bag time (for use_sim_time)"),
    ParameterSpec("wait_for_subscribers", 1, "wait until the camera topic has this many subscribers (0 = no wait)",
                  range=(0, 100)),
    ParameterSpec("wait_timeout", 30.0, "s to wait for subscribers before playing anyway", range=(0.0, 3600.0)),
    ParameterSpec("start_delay", 0.5, "s to wait after subscribers appeared (discovery settling)",
                  range=(0.0, 60.0)),
    ParameterSpec("exit_when_done", True, "shut down once the bag has been played"),
    ParameterSpec("relative_topics", True, "publish a bag topic /a/b as a/b, in the player's namespace (a bag "
                  "recorded at the root replays into a namespaced graph; at the root nothing changes)"),
]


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
            qos: QoSProfile = SENSOR_DATA_QOS if msgtype == IMAGE_TYPE else RELIABLE_QOS
            name = topic.lstrip("/") if self.params.relative_topics else topic
            self.publishers_by_topic[topic] = self.create_publisher(_message_class(msgtype), name, qos)
            if msgtype == IMAGE_TYPE:
                self.camera_topics.append(topic)
        self.clock_publisher = self.create_publisher(Clock, "/clock", 10) if self.params.publish_clock else None
        self.diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.published = dict.fromkeys(self.publishers_by_topic, 0)
        self.finished = threading.Event()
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
        while rclpy.ok() and time.monotonic() < deadline:
            if self.count_subscribers(self.publishers_by_topic[topic].topic_name) >= want:
                time.sleep(self.params.start_delay)
                return
            time.sleep(0.05)
        self.get_logger().warning(f"{topic}: fewer than {want} subscribers after "
                                  f"{self.params.wait_timeout} s; playing anyway")

    def _play(self) -> None:
        try:
            self._wait_for_subscribers()
            start_ns = self.reader.start_time + int(self.params.start_offset * 1e9)
            while rclpy.ok():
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
        for message in self.reader.messages(list(self.publishers_by_topic), start_ns=start_ns):
            if not rclpy.ok() or (stop_ns is not None and message.timestamp >= stop_ns):
                return
            due = wall_start + (message.timestamp - start_ns) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if self.clock_publisher is not None:
                self.clock_publisher.publish(Clock(clock=seconds_to_stamp(message.timestamp * 1e-9)))
            # Raw CDR: the exact recorded message, no deserialisation cost for large images.
            self.publishers_by_topic[message.topic].publish(message.data)
            self.published[message.topic] += 1

    def _publish_diagnostics(self) -> None:
        values = {f"published{topic}": n for topic, n in self.published.items()}
        values["finished"] = self.finished.is_set()
        self.diagnostics.publish(diagnostic_array(self, diagnostic_name(self), values))
        if self.finished.is_set() and self.params.exit_when_done and not self.done_future.done():
            self.done_future.set_result(0)

    def close(self) -> None:
        self.reader.__exit__(None, None, None)


def main(args=None) -> int:
    code = spin_node(BagPlayer, args)
    sys.exit(code)


if __name__ == "__main__":
    main()
