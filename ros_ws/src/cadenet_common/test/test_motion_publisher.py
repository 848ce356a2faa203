"""MotionPublisher: one CameraMotion per frame, in order, from its own thread; resets mid-stream are no scene change."""
import threading
import time
from types import SimpleNamespace

from builtin_interfaces.msg import Time
import cv2
import numpy as np
from std_msgs.msg import Header

from cadenet_common.camera_motion import MOTION_PARAMETERS
from cadenet_common.ros import camera_motion as ros_motion
from cadenet_common.ros.camera_motion import MotionPublisher


class Params(SimpleNamespace):
    def as_dict(self) -> dict:
        return dict(vars(self))


class FakeNode:
    """What MotionPublisher needs of a node: a publisher (collecting) and the node's current parameters."""

    def __init__(self, **overrides):
        self.params = Params(**{spec.name: spec.default for spec in MOTION_PARAMETERS}, **overrides)
        self.sent = []

    def create_publisher(self, kind, topic, qos):
        return SimpleNamespace(publish=self.sent.append)


def scene(frames: int, step: float = 2.0) -> list:
    """Return a textured scene panned ``step`` px per frame (a camera turning)."""
    rng = np.random.default_rng(0)
    coarse = rng.integers(0, 255, (90, 200, 3), np.uint8)  # texture that survives the downscaled analysis
    world = cv2.resize(coarse, (1600, 720), interpolation=cv2.INTER_CUBIC)
    return [np.ascontiguousarray(world[:, int(i * step):int(i * step) + 1280]) for i in range(frames)]


def header(i: int) -> Header:
    return Header(stamp=Time(sec=1000 + i // 10, nanosec=(i % 10) * 100_000_000), frame_id="camera")


def wait_until_sent(node: FakeNode, count: int) -> None:
    deadline = time.monotonic() + 10
    while len(node.sent) < count and time.monotonic() < deadline:
        time.sleep(0.002)


def run(node: FakeNode, frames: list, between=None) -> list:
    """Publish each frame once the previous one's motion is out (a camera slower than the estimate)."""
    errors = []
    publisher = MotionPublisher(node, node.params, lambda kind, text: errors.append((kind, text)))
    for i, frame in enumerate(frames):
        wait_until_sent(node, i)
        if between is not None:
            between(i, publisher)
        publisher.publish(frame, np.zeros((0, 4)), header(i))
    publisher.close()
    assert not errors, errors
    return node.sent


def test_one_message_per_frame_in_order_and_only_the_first_is_a_scene_change():
    sent = run(FakeNode(), scene(6))
    assert [m.header.stamp.nanosec for m in sent] == [header(i).stamp.nanosec for i in range(6)]
    assert [m.scene_change for m in sent] == [True] + [False] * 5
    assert all(m.valid for m in sent[1:])
    assert abs(sent[3].affine[2] + 2.0) < 0.5  # the scene moves left by 2 px a frame


def test_run_time_changes_never_fake_a_scene_change():
    def change(i, publisher):
        node = publisher.node  # run() waited for frame i - 1: a change applies from frame i on
        if i == 2:  # another analysis size: the previous frame was prepared at the old one
            node.params.motion_analysis_width = 200
            publisher.apply({"motion_analysis_width": 200})
        if i == 4:
            node.params.motion_enabled = False
            publisher.apply({"motion_enabled": False})
        if i == 6:
            node.params.motion_enabled = True
            publisher.apply({"motion_enabled": True})

    sent = run(FakeNode(), scene(9), change)
    assert len(sent) == 9
    assert [m.scene_change for m in sent] == [True] + [False] * 8
    assert [m.valid for m in sent] == [False, True, False, True, False, False, False, True, True]


def test_frames_beyond_what_the_estimate_can_follow_are_published_as_unknown(monkeypatch):
    monkeypatch.setattr(ros_motion, "MAX_WAITING_FRAMES", 2)
    node = FakeNode()
    publisher = MotionPublisher(node, node.params, lambda kind, text: None)
    gate = threading.Event()
    original = publisher.estimator.update
    publisher.estimator.update = lambda image, boxes: (gate.wait(5), original(image, boxes))[1]
    for i, frame in enumerate(scene(6)):
        publisher.publish(frame, np.zeros((0, 4)), header(i))
    gate.set()
    publisher.close()
    assert len(node.sent) == 6 and not any(m.scene_change for m in node.sent[1:])
    assert publisher.skipped >= 3  # the thread held one frame, two waited, the rest were answered unknown
