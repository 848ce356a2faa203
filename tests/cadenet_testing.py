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
        self.subscriptions: dict[str, object] = {}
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

        self.subscriptions[topic] = self.node.create_subscription(msg_type, topic, record, qos)

    def matched_publishers(self, topic: str) -> int:
        """Return how many publishers this test's subscription of ``topic`` has matched (it hears them)."""
        return self.subscriptions[topic].get_publisher_count()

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

    def call(self, srv_type, service: str, request, timeout: float = 60.0):
        """Call ``service`` from the test and return its response (a TimeoutError names what did not answer)."""
        client = self.node.create_client(srv_type, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"no service {service} after {timeout:.0f} s")
            future = client.call_async(request)
            self.wait_for(future.done, timeout, f"the answer of {service}")
            return future.result()
        finally:
            self.node.destroy_client(client)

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
    """Start NodeProcesses (cadenet_bringup.launcher), the bag player once the others are ready; always stop them."""
    from cadenet_bringup.supervisor import Graph

    graph = Graph(nodes, env=env, prefix_output=False, log_dir=log_dir).start()
    try:
        while any(n.process is None for n in graph.nodes):  # as run_graph does, without its supervision
            graph.start_when_ready(time.monotonic())
            time.sleep(0.05)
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
    """Bag times (ns) of a bag's camera frames (raw or compressed); make_bag writes them as their header stamps too."""
    from cadenet_bag.bagio import BagReader

    with BagReader(bag) as reader:
        return [m.timestamp for m in reader.messages(reader.camera_topics)]


def header_stamp_ns(msg) -> int:
    from cadenet_common.ros.conversions import stamp_to_nanoseconds

    return stamp_to_nanoseconds(msg.header.stamp)


def protobuf_fields(data: bytes) -> dict[int, list]:
    """
    Decode one protobuf message's wire format: field number -> values (ints, 8-byte or 4-byte raw, or bytes).

    Enough to read a Foxglove message back in a test without the protobuf package: nested messages are the bytes
    values, decoded again with this function; doubles are ``struct.unpack("<d", value)``.
    """
    fields: dict[int, list] = {}
    offset = 0

    def varint() -> int:
        nonlocal offset
        result = shift = 0
        while True:
            byte = data[offset]
            offset += 1
            result |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                return result

    while offset < len(data):
        key = varint()
        number, wire = key >> 3, key & 7
        if wire == 0:
            value = varint()
        elif wire == 1:
            value, offset = bytes(data[offset:offset + 8]), offset + 8
        elif wire == 2:
            length = varint()
            value, offset = bytes(data[offset:offset + length]), offset + length
        elif wire == 5:
            value, offset = bytes(data[offset:offset + 4]), offset + 4
        else:
            raise ValueError(f"unsupported protobuf wire type {wire} of field {number}")
        fields.setdefault(number, []).append(value)
    return fields


def decode_image_annotations(data: bytes) -> dict:
    """
    Return the outlines and texts of a serialised foxglove.ImageAnnotations.

    Field numbers from foxglove's ImageAnnotations, PointsAnnotation, TextAnnotation, Point2 and Color .proto.
    """
    import struct

    def double(value: bytes) -> float:
        return struct.unpack("<d", value)[0]

    def point(raw: bytes) -> tuple:
        fields = protobuf_fields(raw)
        return double(fields.get(1, [bytes(8)])[0]), double(fields.get(2, [bytes(8)])[0])

    def colour(raw: bytes) -> tuple:
        fields = protobuf_fields(raw)
        return tuple(double(fields.get(i, [bytes(8)])[0]) for i in (1, 2, 3, 4))

    outlines = []
    for raw in protobuf_fields(data).get(2, []):
        fields = protobuf_fields(raw)
        outlines.append({"type": fields.get(2, [0])[0], "points": [point(p) for p in fields.get(3, [])],
                         "colour": colour(fields[4][0]) if 4 in fields else None,
                         "thickness": double(fields[7][0]) if 7 in fields else 0.0})
    texts = [protobuf_fields(raw).get(3, [b""])[0].decode() for raw in protobuf_fields(data).get(3, [])]
    return {"outlines": outlines, "texts": texts}


def free_loopback_port() -> int:
    """Return a TCP port on 127.0.0.1 that nothing listens on right now."""
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class WebSocketClient:
    """
    A minimal RFC 6455 client over a plain socket (loopback only): text frames out, whole messages in.

    What a test needs to talk to a WebSocket server (the Foxglove bridge's) without a client library.
    """

    def __init__(self, port: int, subprotocol: str, timeout: float = 10.0):
        import base64
        import hashlib
        import socket

        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {subprotocol}\r\n\r\n").encode())
        self._buffer = b""
        while b"\r\n\r\n" not in self._buffer:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("the server closed the connection during the handshake")
            self._buffer += chunk
        response, self._buffer = self._buffer.split(b"\r\n\r\n", 1)
        accept = base64.b64encode(hashlib.sha1((key + "258EAFA5-E914-47DA-95CA-C5AB0DC85B11").encode())
                                  .digest()).decode()
        if not response.startswith(b"HTTP/1.1 101") or accept.encode() not in response:
            raise ConnectionError(f"WebSocket handshake refused: {response[:200]!r}")
        self.subprotocol = next((line.split(b":", 1)[1].strip().decode() for line in response.split(b"\r\n")
                                 if line.lower().startswith(b"sec-websocket-protocol:")), None)

    def _read(self, size: int) -> bytes:
        while len(self._buffer) < size:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("the server closed the connection")
            self._buffer += chunk
        data, self._buffer = self._buffer[:size], self._buffer[size:]
        return data

    @staticmethod
    def _unmask(payload: bytes, mask: bytes) -> bytes:
        return (np.frombuffer(payload, np.uint8) ^ np.resize(np.frombuffer(mask, np.uint8), len(payload))).tobytes()

    def _send(self, opcode: int, payload: bytes) -> None:
        import struct

        mask = os.urandom(4)
        length = len(payload)
        header = bytes([0x80 | opcode])
        if length < 126:
            header += bytes([0x80 | length])
        elif length < 65536:
            header += bytes([0x80 | 126]) + struct.pack(">H", length)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", length)
        self.sock.sendall(header + mask + self._unmask(payload, mask))  # masking and unmasking are one XOR

    def send_text(self, text: str) -> None:
        self._send(0x1, text.encode())

    def receive(self) -> tuple[int, bytes]:
        """Return the next whole message as (opcode: 1 text, 2 binary, payload); answers pings on the way."""
        import struct

        message, opcode = b"", None
        while True:
            first, second = self._read(2)
            length = second & 0x7F
            if length == 126:
                length = struct.unpack(">H", self._read(2))[0]
            elif length == 127:
                length = struct.unpack(">Q", self._read(8))[0]
            mask = self._read(4) if second & 0x80 else None
            payload = self._read(length)
            if mask:
                payload = self._unmask(payload, mask)
            kind = first & 0x0F
            if kind == 0x9:
                self._send(0xA, payload)
                continue
            if kind == 0x8:
                raise ConnectionError(f"the server closed the WebSocket: {payload[2:]!r}")
            if kind in (0x1, 0x2):
                opcode = kind
            message += payload
            if first & 0x80:
                return opcode, message

    def close(self) -> None:
        try:
            self._send(0x8, b"\x03\xe8")
        except OSError:
            pass
        self.sock.close()
