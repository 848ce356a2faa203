"""
Player, safety and quality nodes as processes.

Quality detections arrive late, stamped with their source frames, while the safety node still answers every frame.
"""
import os
import time

from cadenet_msgs.msg import DetectionArray, QualityFeedback
import numpy as np
import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_bringup.graph_spec import graph_nodes, player_node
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
    if len(os.sched_getaffinity(0)) >= 2:  # no core split here: the node may use two CPUs and loads a second detector
        assert "2 quality detectors on" in (tmp_path / "logs" / "quality_node.log").read_text(), logs


@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_offline_evaluator_publishes_what_the_running_node_publishes(ros_env, listener, tmp_path):
    """One code path: the same frames through quality_node (a process) and the offline evaluator, identical output."""
    from cadenet_msgs.msg import WeatherState

    from cadenet_bag.bagio import BagReader, CAMERA_TOPIC
    from cadenet_common.ros.conversions import msg_to_detections
    from cadenet_common.ros.qos import LATCHED_QOS
    from cadenet_evaluation.dawn.node_pipeline import (latched_from_label, OfflineQualityNode, quality_detector,
                                                       safety_detector, safety_values)
    from cadenet_evaluation.evaluate_graph import detections_equal
    from cadenet_quality.node_parameters import node_values

    bag = tmp_path / "bag"
    frames = 4
    assert make_bag([str(DAWN / "Rain"), str(bag), "--limit", str(frames), "--rate", "4"]) == 0
    stamps = camera_stamps(bag)
    listener.subscribe(DetectionArray, "/cadenet/safety/detections", RELIABLE_QOS)
    listener.subscribe(DetectionArray, "/cadenet/quality/detections", BEST_EFFORT_QOS)
    # the latched weather the node holds at every frame: published once, before the node starts
    weather = listener.publisher(WeatherState, "/cadenet/weather", LATCHED_QOS)
    weather.publish(WeatherState(condition="rain", source=WeatherState.SOURCE_KNN))
    overrides = {"quality_model": "yolo11n", "allow_download": False}
    nodes = graph_nodes(only=["safety_node", "quality_node"],
                        overrides=[f"quality_node:{k}:={str(v).lower()}" for k, v in overrides.items()])
    # paced: each frame waits for the quality array of the previous one, so the node processes every frame
    player = player_node(str(bag), rate=1.0, wait_for_subscribers=2,
                         overrides=["pace_topics:=['cadenet/quality/detections']", "pace_timeout:=60.0"])
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        # the first frame must meet the latched weather too, as the offline evaluator's frames do: the player starts
        # once the quality node says it holds it (on a busy machine that can come after its camera subscription)
        quality_log = tmp_path / "logs" / "quality_node.log"
        listener.wait_for(lambda: quality_log.is_file() and "latched weather received" in quality_log.read_text(),
                          120, "the quality node's latched weather")
        graph.nodes.append(player)
        graph.start_node(player)
        listener.wait_for(lambda: graph.nodes[-1].process.poll() is not None, 300, "the paced bag to be played")
        listener.wait_for(lambda: len(listener.received("/cadenet/quality/detections")) >= frames, 30,
                          "a quality array for every frame")
    logs = node_logs(tmp_path / "logs")
    safety = {header_stamp_ns(m): msg_to_detections(m) for m in listener.received("/cadenet/safety/detections")}
    published = {header_stamp_ns(m): msg_to_detections(m) for m in listener.received("/cadenet/quality/detections")}
    assert sorted(published) == stamps, f"the paced node must answer every frame\n{logs}"

    values = node_values(overrides=overrides)
    offline = OfflineQualityNode(quality_detector(values)[0], overrides=overrides)
    offline_safety = safety_detector(safety_values())[0]
    latched = latched_from_label("rain", WeatherState.SOURCE_KNN)
    with BagReader(bag) as reader:
        images = [np.asarray(m.data, np.uint8).reshape(m.height, m.width, 3)
                  for _, _, m in reader.decoded([CAMERA_TOPIC])]
    assert len(images) == frames
    for stamp, image in zip(stamps, images):
        # the evaluator's safety path is the safety node's
        assert detections_equal(offline_safety.detect(image), safety[stamp], box_tolerance=0.5, score_tolerance=1e-3)
        result = offline.process(image, safety[stamp], latched)
        assert result.weather.condition == "rain" and result.inferences >= 1
        assert detections_equal(result.fused, published[stamp]), (stamp, result.fused, published[stamp])
    assert sum(len(d) for d in published.values()) > 0, "nothing was detected: the comparison would prove little"
