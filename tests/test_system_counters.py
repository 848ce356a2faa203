"""
Counters that add up: every frame published to the safety node is accounted for in /diagnostics.

frames_received + frames_lost_before_node (sequence gaps: overwritten in the depth-1 queue or lost on
the way) equals what was published; frames_processed + frames_dropped (replaced by a newer frame) +
frames_bad + frames_failed equals what was received; and each new reason of a bad frame is logged,
however many frames of another reason came before.
"""
import time

from cadenet_msgs.msg import DetectionArray
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from sensor_msgs.msg import Image

from cadenet_bringup.graph_spec import graph_nodes
from cadenet_common.ros.qos import CAMERA_QOS, RELIABLE_QOS
from cadenet_testing import latest_status, node_logs, offline_model_dir, running_graph

pytestmark = pytest.mark.system
MODEL = offline_model_dir()


def good_frame(sec: int) -> Image:
    pixels = np.random.default_rng(sec).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    msg = Image(height=240, width=320, encoding="bgr8", step=960, data=pixels.tobytes())
    msg.header.stamp.sec = sec
    return msg


def bad_frame(sec: int, reason: str) -> Image:
    if reason == "encoding":
        msg = Image(height=4, width=4, encoding="yuv422", step=8, data=bytes(32))
    else:
        msg = Image(height=4, width=4, encoding="bgr8", step=12, data=bytes(47))
    msg.header.stamp.sec = sec
    return msg


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_every_published_frame_is_in_a_counter_and_every_reason_is_logged(ros_env, listener, tmp_path):
    listener.subscribe(DetectionArray, "/cadenet/safety/detections", RELIABLE_QOS)
    listener.subscribe(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
    camera = listener.publisher(Image, "/camera/image_raw", CAMERA_QOS)
    nodes = graph_nodes(only=["safety_node"], overrides=["safety_node:diagnostics_period:=0.2"])
    published = 0
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        listener.wait_for(lambda: listener.node.count_subscribers("/camera/image_raw") >= 1, 60,
                          "the safety node's camera subscription")
        # one good frame answered first: the node is ready and the sequence baseline is set
        sec = 1
        while not listener.received("/cadenet/safety/detections"):
            camera.publish(good_frame(sec))
            published += 1
            sec += 1
            time.sleep(0.5)
        # Frames sent before the node's reader matched the publisher reach no counter (the sequence baseline is the
        # first frame it sees): count from the node's own tally once it answers.
        listener.wait_for(lambda: int(latest_status(listener, "cadenet: safety_node").get("frames_received", 0)) >= 1,
                          30, "the safety node's first counters")
        time.sleep(1.0)
        baseline = latest_status(listener, "cadenet: safety_node")
        published = int(baseline["frames_received"]) + int(baseline["frames_lost_before_node"])
        for _ in range(12):  # one reason, many times, slowly enough that every frame arrives
            camera.publish(bad_frame(sec, "encoding"))
            published, sec = published + 1, sec + 1
            time.sleep(0.05)
        camera.publish(bad_frame(sec, "length"))  # a new reason after them
        published, sec = published + 1, sec + 1
        time.sleep(0.5)
        for index in range(200):  # a burst: most frames are replaced or overwritten before they are used
            camera.publish(good_frame(sec) if index % 10 else bad_frame(sec, "encoding"))
            published, sec = published + 1, sec + 1
        time.sleep(3.0)
        counts = latest_status(listener, "cadenet: safety_node")
        assert graph.nodes[0].process.poll() is None, node_logs(tmp_path / "logs")
    got = {key: int(counts.get(key, 0)) for key in ("frames_received", "frames_lost_before_node", "frames_processed",
                                                    "frames_dropped", "frames_bad", "frames_failed")}
    assert got["frames_received"] + got["frames_lost_before_node"] == published, (published, got)
    assert got["frames_processed"] + got["frames_dropped"] + got["frames_bad"] + got["frames_failed"] == \
        got["frames_received"], got
    assert got["frames_bad"] >= 13 and int(counts["errors.bad_image"]) == got["frames_bad"], got
    log = (tmp_path / "logs" / "safety_node.log").read_text()
    assert "unsupported encoding 'yuv422'" in log and "data length 47 B" in log  # the 13th frame's new reason
    assert log.count("unsupported encoding 'yuv422'") < 5, "one reason is logged once, then throttled"
