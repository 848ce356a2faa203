"""
Player, safety and quality nodes as processes.

Quality detections arrive late, stamped with their source frames, while the safety node still answers every frame.
"""
import time

from cadenet_msgs.msg import DetectionArray, QualityFeedback
import numpy as np
import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_bringup.launcher import graph_nodes, player_node
from cadenet_common.ros.qos import BEST_EFFORT_QOS, RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_testing import camera_stamps, header_stamp_ns, node_logs, offline_model_dir, running_graph

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()
FRAMES = 18


@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_quality_detections_are_late_and_safety_answers_every_frame(ros_env, listener, tmp_path):
    bag = tmp_path / "bag"
    # Fog frames at 4 fps of bag time: the safety node keeps up, the quality node is slower.
    assert make_bag([str(DAWN / "Fog"), str(bag), "--limit", str(FRAMES), "--rate", "4"]) == 0
    stamps = camera_stamps(bag)
    listener.subscribe(DetectionArray, "/cadenet/safety/detections", RELIABLE_QOS)
    listener.subscribe(DetectionArray, "/cadenet/quality/detections", BEST_EFFORT_QOS)
    listener.subscribe(QualityFeedback, "/cadenet/quality/feedback", RELIABLE_QOS)
    nodes = graph_nodes(only=["safety_node", "quality_node"],
                        overrides=["quality_node:quality_model:=yolo11n", "quality_node:allow_download:=false"])
    nodes.append(player_node(str(bag), rate=1.0, wait_for_subscribers=2))
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        player = graph.nodes[-1].process
        listener.wait_for(lambda: player.poll() is not None, 240, "the bag to be played")
        time.sleep(6.0)  # the quality node finishes the frame in hand
        alive = {n.name: n.process.poll() is None for n in graph.nodes[:-1]}
        assert all(alive.values()), f"{alive}\n{node_logs(tmp_path / 'logs')}"
    safety = listener.received("/cadenet/safety/detections")
    quality = listener.received("/cadenet/quality/detections")
    feedback = listener.received("/cadenet/quality/feedback")
    logs = node_logs(tmp_path / "logs")
    assert [header_stamp_ns(a) for a in safety] == stamps, f"safety missed frames\n{logs}"
    assert quality, f"no quality detections\n{logs}"
    assert {header_stamp_ns(q) for q in quality} <= set(stamps), "quality stamps must be source-frame stamps"
    assert all(q.stream == "fused" for q in quality)
    # Each quality array was published after the safety array of the same frame ...
    safety_arrival = dict(zip((header_stamp_ns(a) for a in safety), listener.arrival["/cadenet/safety/detections"]))
    quality_arrival = listener.arrival["/cadenet/quality/detections"]
    assert all(quality_arrival[i] >= safety_arrival[header_stamp_ns(q)] for i, q in enumerate(quality))
    # ... and late: it is the slower path (enhancement and re-detection on top of the safety work).
    assert np.median([q.processing_time for q in quality]) > np.median([a.processing_time for a in safety])
    assert feedback and all(f.filter_name for f in feedback)
    assert {f.condition for f in feedback} <= {"fog", "rain", "sand", "snow", "clear"}
