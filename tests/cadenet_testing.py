"""
Helpers for CADENet's system tests.

A private DDS domain per test, the nodes as real processes, a plain-rclpy listener, small bags.

Every system test gets its own ``ROS_DOMAIN_ID`` and localhost-only discovery, so tests (and a
developer's running graph) never see each other's traffic.
"""
from __future__ import annotations

from contextlib import contextmanager
import itertools
import os
import pathlib
import threading
import time
from typing import Callable

import numpy as np

from cadenet_common.shared_data import shared_dir

_domain_counter = itertools.count()


def private_domain_id() -> int:
    """Return a domain id in [120, 220) that differs per process and per call (ids 0-232 are valid)."""
    return 120 + (os.getpid() * 7 + next(_domain_counter) * 13) % 100


def ros_test_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env.update({"ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                "PYTHONUNBUFFERED": "1", "RCUTILS_COLORIZED_OUTPUT": "0"})
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the discovery range replaces it
    return env


class RosListener:
    """A plain rclpy node in its own Context, spun on a thread; records messages per topic."""

    def __init__(self, domain_id: int, name: str = "test_listener", localhost_only: bool = True):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        if localhost_only:  # else the discovery the environment (e.g. a Fast DDS profile) sets up
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.messages: dict[str, list] = {}
        self.arrival: dict[str, list[float]] = {}
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def subscribe(self, msg_type, topic: str, qos) -> None:
        with self.lock:
            self.messages.setdefault(topic, [])
            self.arrival.setdefault(topic, [])

        def record(msg, topic=topic):
            with self.lock:
                self.messages[topic].append(msg)
                self.arrival[topic].append(time.monotonic())

        self.node.create_subscription(msg_type, topic, record, qos)

    def publisher(self, msg_type, topic: str, qos):
        return self.node.create_publisher(msg_type, topic, qos)

    def set_parameters(self, node_name: str, parameters: dict, timeout: float = 30.0) -> list:
        """``ros2 param set`` from the test: SetParametersResult per parameter of ``node_name``."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node_name)
        if not client.wait_for_services(timeout_sec=timeout):
            raise TimeoutError(f"no parameter services of {node_name} after {timeout:.0f} s")
        future = client.set_parameters([Parameter(name, value=value) for name, value in parameters.items()])
        self.wait_for(future.done, timeout, f"set_parameters on {node_name}")
        return list(future.result().results)

    def get_parameters(self, node_name: str, names: list, timeout: float = 30.0) -> list:
        from rclpy.parameter import parameter_value_to_python
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node_name)
        if not client.wait_for_services(timeout_sec=timeout):
            raise TimeoutError(f"no parameter services of {node_name} after {timeout:.0f} s")
        future = client.get_parameters(names)
        self.wait_for(future.done, timeout, f"get_parameters on {node_name}")
        return [parameter_value_to_python(v) for v in future.result().values]

    def received(self, topic: str) -> list:
        with self.lock:
            return list(self.messages.get(topic, []))

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.05)
        raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@contextmanager
def running_graph(nodes, env: dict, log_dir: pathlib.Path):
    """Start NodeProcesses (cadenet_bringup.launcher) and always stop them afterwards."""
    from cadenet_bringup.launcher import Graph

    graph = Graph(nodes, env=env, prefix_output=False, log_dir=log_dir).start()
    try:
        yield graph
    finally:
        graph.stop()


def node_logs(log_dir: pathlib.Path) -> str:
    """All node logs of a test, for assertion messages."""
    parts = []
    for path in sorted(pathlib.Path(log_dir).glob("*.log")):
        parts.append(f"----- {path.name}\n{path.read_text()[-4000:]}")
    return "\n".join(parts)


def synthetic_street_frames(count: int, height: int = 360, width: int = 640, seed: int = 0):
    """Textured frames with a moving bright block, for bags where DAWN is absent."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    for index in range(count):
        frame = base.copy()
        x = 20 + index * 10
        frame[150:250, x:x + 120] = (40, 40, 200)
        yield frame


def offline_model_dir() -> pathlib.Path:
    """Return the offline COCO YOLO11n export the system tests run (``../shared/models``)."""
    return shared_dir() / "models" / "yolo11n_int8_openvino_model"


def latest_status(listener: RosListener, name: str) -> dict:
    """Return the newest /diagnostics status called ``name`` (``cadenet: safety_node``), as a dict."""
    for array in reversed(listener.received("/diagnostics")):
        for status in array.status:
            if status.name == name:
                return {kv.key: kv.value for kv in status.values}
    return {}


def camera_stamps(bag) -> list[int]:
    """Bag times (ns) of a bag's camera frames, which make_bag also writes as their header stamps."""
    from cadenet_bag.bagio import BagReader

    with BagReader(bag) as reader:
        return [m.timestamp for m in reader.messages(["/camera/image_raw"])]


def header_stamp_ns(msg) -> int:
    from cadenet_common.ros.conversions import stamp_to_nanoseconds

    return stamp_to_nanoseconds(msg.header.stamp)
