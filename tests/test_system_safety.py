"""Player -> safety node -> a plain-rclpy subscriber, as three processes over real DDS."""
import time

from cadenet_msgs.msg import DetectionArray
from diagnostic_msgs.msg import DiagnosticArray
import pytest
from sensor_msgs.msg import Image

from cadenet_bag.bagio import BagWriter
from cadenet_bag.make_bag import main as make_bag
from cadenet_bringup.graph_spec import graph_nodes, player_node
from cadenet_common.ros.qos import CAMERA_QOS, RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_testing import (camera_stamps, header_stamp_ns, node_logs, offline_model_dir, running_graph,
                             synthetic_street_frames)

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()
FRAMES = 8


@pytest.fixture
def small_bag(tmp_path):
    """Return a few DAWN frames (synthetic ones where DAWN is absent), 2 fps of bag time."""
    bag = tmp_path / "bag"
    if DAWN.is_dir():
        assert make_bag([str(DAWN / "Fog"), str(bag), "--limit", str(FRAMES), "--rate", "2"]) == 0
    else:
        with BagWriter(bag) as writer:
            for index, frame in enumerate(synthetic_street_frames(FRAMES)):
                writer.write_frame(frame, 1_700_000_000_000_000_000 + index * 500_000_000, "camera", index)
    stamps = camera_stamps(bag)
    return bag, stamps


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_one_detection_array_per_replayed_frame_with_its_stamp(small_bag, ros_env, listener, tmp_path):
    bag, stamps = small_bag
    listener.subscribe(DetectionArray, "/cadenet/safety/detections", RELIABLE_QOS)
    listener.subscribe(DetectionArray, "/cadenet/safety/candidates", RELIABLE_QOS)
    with running_graph(graph_nodes(only=["safety_node"]), ros_env, tmp_path / "logs") as graph:
        # the camera starts once this test hears the node's outputs: a reliable, volatile topic gives a subscriber
        # only what is published after it matched, and the node answers the first frame at once
        listener.wait_for(lambda: all(listener.matched_publishers(topic) >= 1 for topic in
                                      ("/cadenet/safety/detections", "/cadenet/safety/candidates")),
                          60, "the safety node's publishers")
        with running_graph([player_node(str(bag), rate=1.0, wait_for_subscribers=1)], ros_env, tmp_path / "logs"):
            # every frame is answered, however long a busy machine takes to deliver them: a lost one times out
            try:
                listener.wait_for(lambda: len(listener.received("/cadenet/safety/detections")) >= FRAMES,
                                  timeout=180, what=f"{FRAMES} detection arrays")
            except TimeoutError as error:
                got = [header_stamp_ns(a) for a in listener.received("/cadenet/safety/detections")]
                pytest.fail(f"{error}: got {len(got)}, of the frames at {[stamps.index(s) for s in got if s in stamps]}"
                            f"\n{node_logs(tmp_path / 'logs')}")
            time.sleep(1.0)
        arrays = listener.received("/cadenet/safety/detections")
        candidates = listener.received("/cadenet/safety/candidates")
        assert graph.nodes[0].process.poll() is None, "safety node died:\n" + node_logs(tmp_path / "logs")
    got = [header_stamp_ns(a) for a in arrays]
    assert got == stamps, f"stamps differ\n{node_logs(tmp_path / 'logs')}"
    # the tracker's second stage: the same frames' boxes from candidate_confidence (0.1) to confidence (0.25)
    assert [header_stamp_ns(a) for a in candidates] == stamps
    assert all(0.1 <= d.score < 0.25 for a in candidates for d in a.detections)
    assert all(d.score >= 0.25 for a in arrays for d in a.detections), "the detections topic means what it did"
    assert [a.frame_sequence for a in arrays] == list(range(FRAMES))
    assert all(a.stream == "safety" and a.header.frame_id == "camera" for a in arrays)
    assert all(a.processing_time > 0 for a in arrays)
    if DAWN.is_dir():  # real frames with cars in fog: the real detector must see some
        assert sum(len(a.detections) for a in arrays) > 0
        assert all(d.class_name and 0 <= d.score <= 1 and d.x_min < d.x_max for a in arrays for d in a.detections)


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_bad_frames_are_counted_and_the_node_stays_up(ros_env, listener, tmp_path):
    listener.subscribe(DetectionArray, "/cadenet/safety/detections", RELIABLE_QOS)
    listener.subscribe(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
    camera = listener.publisher(Image, "/camera/image_raw", CAMERA_QOS)
    nodes = graph_nodes(only=["safety_node"], overrides=["safety_node:diagnostics_period:=0.3"])
    good = next(synthetic_street_frames(1))
    bad = [Image(height=4, width=4, encoding="yuv422", step=8, data=bytes(32)),
           Image(height=4, width=4, encoding="bgr8", step=12, data=bytes(47)),
           Image(height=0, width=0, encoding="bgr8", step=0, data=b""),
           Image(height=4, width=4, encoding="bgr8", step=5, data=bytes(20))]
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        listener.wait_for(lambda: listener.node.count_subscribers("/camera/image_raw") >= 1, 60,
                          "the safety node's camera subscription")
        time.sleep(8.0)  # model load and warm-up happen after the subscription exists
        for index, msg in enumerate(bad):
            msg.header.stamp.sec = index + 1
            camera.publish(msg)
            time.sleep(0.4)
        ok = Image(height=good.shape[0], width=good.shape[1], encoding="bgr8", step=good.shape[1] * 3,
                   data=good.tobytes())
        ok.header.stamp.sec = 99
        for _ in range(20):  # best effort: repeat until one is answered
            camera.publish(ok)
            time.sleep(0.3)
            if any(a.header.stamp.sec == 99 for a in listener.received("/cadenet/safety/detections")):
                break

        def errors():
            for array in reversed(listener.received("/diagnostics")):
                for status in array.status:
                    if status.name == "cadenet: safety_node":
                        return {kv.key: kv.value for kv in status.values}
            return {}

        listener.wait_for(lambda: errors().get("errors.bad_image") == str(len(bad)), 30, "bad_image count")
        assert graph.nodes[0].process.poll() is None, node_logs(tmp_path / "logs")
    answered = [a.header.stamp.sec for a in listener.received("/cadenet/safety/detections")]
    assert 99 in answered and not set(answered) & {1, 2, 3, 4}
    log = (tmp_path / "logs" / "safety_node.log").read_text()
    assert "unsupported encoding 'yuv422'" in log and "data length 47" in log and "zero-size" in log
