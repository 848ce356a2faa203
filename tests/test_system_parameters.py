"""
ros2 param set on running nodes is never silently ignored.

A run-time parameter takes effect, a read-only one is refused with the reason, an out-of-range value is refused and
changes nothing; parameter files are layered (a preset over the node's own file, a user's file over the preset).
"""
import time

from cadenet_msgs.msg import DetectionArray
import cv2
import pytest
from sensor_msgs.msg import Image

from cadenet_bringup.graph_spec import graph_nodes
from cadenet_common.ros.qos import CAMERA_QOS, RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_testing import node_logs, offline_model_dir, running_graph

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()


def test_tracker_parameters_of_each_kind(ros_env, listener, tmp_path):
    mine = tmp_path / "mine.yaml"  # a tuned value on top of the paper's preset
    mine.write_text("/**/tracker_node:\n  ros__parameters:\n    max_age: 9\n")
    nodes = graph_nodes(only=["tracker_node"], presets={"tracker_node": ["paper"]},
                        params_files={"tracker_node": [str(mine)]})
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        assert listener.get_parameters("/tracker_node", ["late_fusion", "report_max_coast", "max_age"]) == \
            ["projection", 3, 9], "the paper's preset, then the user's file over it"
        results = listener.set_parameters("/tracker_node", {"iou_threshold": 0.5})
        assert results[0].successful, results[0].reason
        assert listener.get_parameters("/tracker_node", ["iou_threshold"]) == [0.5]
        refused = listener.set_parameters("/tracker_node", {"safety_topic": "elsewhere"})[0]
        assert not refused.successful and "read-only" in refused.reason
        out_of_range = listener.set_parameters("/tracker_node", {"iou_threshold": 1.5})[0]
        assert not out_of_range.successful
        not_a_choice = listener.set_parameters("/tracker_node", {"late_fusion": "sometimes"})[0]
        assert not not_a_choice.successful and "not one of" in not_a_choice.reason
        assert listener.get_parameters("/tracker_node", ["iou_threshold", "safety_topic", "late_fusion"]) == \
            [0.5, "cadenet/safety/detections", "projection"]
        assert graph.nodes[0].process.poll() is None, node_logs(tmp_path / "logs")
    log = (tmp_path / "logs" / "tracker_node.log").read_text()
    assert "late_fusion='projection'" in log and "max_age 9 frames" in log, log
    assert "parameters set: iou_threshold=0.5" in log


@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_a_run_time_confidence_takes_effect_on_the_next_frame(ros_env, listener, tmp_path):
    listener.subscribe(DetectionArray, "/cadenet/safety/detections", RELIABLE_QOS)
    camera = listener.publisher(Image, "/camera/image_raw", CAMERA_QOS)
    frame = cv2.imread(str(sorted((DAWN / "Sand").glob("*.jpg"))[0]))
    msg = Image(height=frame.shape[0], width=frame.shape[1], encoding="bgr8", step=frame.shape[1] * 3,
                data=frame.tobytes())

    def answered(sec: int):
        """Publish the frame stamped ``sec`` until its detections come back."""
        msg.header.stamp.sec = sec
        for _ in range(100):
            camera.publish(msg)
            time.sleep(0.2)
            arrays = [a for a in listener.received("/cadenet/safety/detections") if a.header.stamp.sec == sec]
            if arrays:
                return arrays[0]
        raise TimeoutError(f"frame {sec} was never answered\n{node_logs(tmp_path / 'logs')}")

    with running_graph(graph_nodes(only=["safety_node"]), ros_env, tmp_path / "logs"):
        listener.wait_for(lambda: listener.node.count_subscribers("/camera/image_raw") >= 1, 60,
                          "the safety node's camera subscription")
        before = answered(1)
        assert before.detections and min(d.score for d in before.detections) < 0.8
        assert listener.set_parameters("/safety_node", {"confidence": 0.8})[0].successful
        after = answered(2)
        assert len(after.detections) < len(before.detections)
        assert all(d.score >= 0.8 for d in after.detections)
        refused = listener.set_parameters("/safety_node", {"model": "yolo11m"})[0]
        assert not refused.successful and "read-only" in refused.reason
        bad_classes = listener.set_parameters("/safety_node", {"classes": [999]})[0]
        assert not bad_classes.successful and "class ids 0 to 79" in bad_classes.reason
