"""
The experience node as a process.

A quality node started afterwards gets the latched weather state at once; a corrupt classifier file is counted and the
k-NN serves; and the running node publishes, frame for frame, what the offline evaluator (evaluate_weather, the node's
own code path and parameter file) computes with the same SED and classifier.
"""
import subprocess
import sys
import time

from cadenet_msgs.msg import WeatherState
import cv2
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from sensor_msgs.msg import Image

from cadenet_bringup.graph_spec import graph_nodes
from cadenet_common.ros.qos import CAMERA_QOS, LATCHED_QOS, RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_testing import node_logs, offline_model_dir, running_graph

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()


def status(listener, name):
    for array in reversed(listener.received("/diagnostics")):
        for entry in array.status:
            if entry.name == name:
                return {kv.key: kv.value for kv in entry.values}
    return {}


def experience_idle(values: dict) -> bool:
    """Return whether the experience node's diagnostics say every frame it received was worked off or refused."""
    if not values:
        return False
    settled = sum(int(values[k]) for k in ("frames_processed", "frames_dropped", "frames_failed", "frames_bad",
                                           "frames_skipped"))
    return settled >= int(values["frames_received"])


@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_quality_node_started_later_gets_the_weather_at_once(ros_env, listener, tmp_path):
    sed = tmp_path / "sed.sqlite3"
    seeded = subprocess.run([sys.executable, "-m", "cadenet_training.seed", "--sed", str(sed), "--dawn", str(DAWN),
                             "--limit", "4", "--no-quality", "--no-classifier",
                             "--cache-dir", str(tmp_path / "cache")],
                            env=ros_env, capture_output=True, text=True, timeout=300)
    assert seeded.returncode == 0, seeded.stdout + seeded.stderr
    # a corrupt weather classifier where the node looks for one: a counted error, and the k-NN serves
    (tmp_path / "sed.weather.safetensors").write_bytes(b"not a safetensors file" * 64)
    listener.subscribe(WeatherState, "/cadenet/weather", LATCHED_QOS)
    listener.subscribe(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
    camera = listener.publisher(Image, "/camera/image_raw", CAMERA_QOS)
    frame = cv2.imread(str(DAWN / "Sand" / sorted(p.name for p in (DAWN / "Sand").glob("*.jpg"))[-1]))
    msg = Image(height=frame.shape[0], width=frame.shape[1], encoding="bgr8", step=frame.shape[1] * 3,
                data=frame.tobytes())
    msg.header.frame_id = "camera"
    experience = graph_nodes(only=["experience_node"], overrides=[
        f"experience_node:sed_path:={sed}", "experience_node:clip_enabled:=false",
        "experience_node:diagnostics_period:=0.5"])
    quality = graph_nodes(only=["quality_node"], overrides=[
        "quality_node:quality_model:=yolo11n", "quality_node:allow_download:=false",
        "quality_node:diagnostics_period:=0.5"])
    with running_graph(experience, ros_env, tmp_path / "logs") as graph:
        listener.wait_for(lambda: listener.node.count_subscribers("/camera/image_raw") >= 1, 60,
                          "the experience node's camera subscription")
        deadline = time.monotonic() + 90
        while not listener.received("/cadenet/weather") and time.monotonic() < deadline:
            msg.header.stamp.sec += 1
            camera.publish(msg)
            time.sleep(1.0)
        weather = listener.received("/cadenet/weather")
        assert weather, "no weather state\n" + node_logs(tmp_path / "logs")
        assert weather[-1].source == WeatherState.SOURCE_KNN
        listener.wait_for(lambda: "errors.classifier_weights" in status(listener, "cadenet: experience_node"), 30,
                          "the experience node's diagnostics")
        assert status(listener, "cadenet: experience_node")["errors.classifier_weights"] == "1"
        assert weather[-1].condition in ("fog", "rain", "sand", "snow")
        assert abs(sum(weather[-1].probabilities) - 1.0) < 1e-3
        # No more camera frames: once the node has worked off every frame it received (a loaded machine takes
        # longer) and each weather it says it published has arrived, it publishes nothing new from here on.
        listener.wait_for(lambda: experience_idle(status(listener, "cadenet: experience_node")), 90,
                          "the experience node to work off its frames")
        published = int(status(listener, "cadenet: experience_node")["weather_published"])
        listener.wait_for(lambda: len(listener.received("/cadenet/weather")) == published, 30,
                          f"the {published} weather states the experience node published")
        graph.nodes.extend(quality)
        graph.start_node(quality[0])
        listener.wait_for(lambda: int(status(listener, "cadenet: quality_node").get("weather_received", 0)) >= 1,
                          90, "the quality node to receive the latched weather")
        seen = status(listener, "cadenet: quality_node")
        assert seen["latched_weather"] == weather[-1].condition
        assert len(listener.received("/cadenet/weather")) == published, "the weather must come from the latch"
        assert int(status(listener, "cadenet: experience_node")["weather_published"]) == published
        assert all(n.process.poll() is None for n in graph.nodes), node_logs(tmp_path / "logs")
    assert "latched weather received" in (tmp_path / "logs" / "quality_node.log").read_text()


def publish_until_answered(listener, camera, msg, stamp_sec, timeout=60.0):
    """Publish one frame (best effort) until the weather stamped with it arrives; return that message."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_sec, 0
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        camera.publish(msg)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            answered = [w for w in listener.received("/cadenet/weather") if w.header.stamp.sec == stamp_sec]
            if answered:
                return answered[-1]
            time.sleep(0.02)
    raise TimeoutError(f"no weather for the frame stamped {stamp_sec}")


@pytest.mark.skipif(not DAWN.is_dir(), reason=f"needs DAWN ({DAWN})")
def test_the_running_node_publishes_what_the_offline_evaluator_computes(ros_env, listener, tmp_path):
    from cadenet_datasets.dawn import load_image, split_samples
    from cadenet_evaluation.evaluate_weather import NodePath, node_values
    from cadenet_training.dawn_embeddings import select_samples

    sed = tmp_path / "sed.sqlite3"
    # seed_sed as part (a) calls it: the tuning half, the classifier beside the SED (a tiny, few-step one here:
    # the agreement is what is tested, not the accuracy)
    seeded = subprocess.run([sys.executable, "-m", "cadenet_training.seed", "--sed", str(sed), "--dawn", str(DAWN),
                             "--split", "even", "--limit", "4", "--no-quality", "--classifier-epochs", "1",
                             "--classifier-input-size", "64", "--cache-dir", str(tmp_path / "cache")],
                            env=ros_env, capture_output=True, text=True, timeout=600)
    assert seeded.returncode == 0, seeded.stdout + seeded.stderr
    assert (tmp_path / "sed.weather.safetensors").is_file() and (tmp_path / "sed.weather.json").is_file()
    held_out = split_samples(select_samples(DAWN, 4), "odd")[::2]   # one frame of each condition
    frames = [load_image(s.image_path) for s in held_out]
    listener.subscribe(WeatherState, "/cadenet/weather", LATCHED_QOS)
    camera = listener.publisher(Image, "/camera/image_raw", CAMERA_QOS)
    # cpu_share 1: the frames come one at a time, each once the last is answered; the share (after the first frame,
    # whose cost includes the models' first runs, 9 times that cost) would only space them out on a loaded machine
    experience = graph_nodes(only=["experience_node"], overrides=[f"experience_node:sed_path:={sed}",
                                                                  "experience_node:clip_enabled:=false",
                                                                  "experience_node:cpu_share:=1.0"])
    published = []
    with running_graph(experience, ros_env, tmp_path / "logs"):
        listener.wait_for(lambda: listener.node.count_subscribers("/camera/image_raw") >= 1, 60,
                          "the experience node's camera subscription")
        for index, frame in enumerate(frames, start=1):
            msg = Image(height=frame.shape[0], width=frame.shape[1], encoding="bgr8", step=frame.shape[1] * 3,
                        data=frame.tobytes())
            msg.header.frame_id = "camera"
            published.append(publish_until_answered(listener, camera, msg, index))
    values, _ = node_values(None, sed, ["clip_enabled:=false"])   # the node's own parameter file
    offline = NodePath(values)
    try:
        for index, (frame, msg) in enumerate(zip(frames, published), start=1):
            result = offline.process(index * 1_000_000_000, frame)
            assert msg.source == WeatherState.SOURCE_CLASSIFIER == result.estimate.source
            assert msg.condition == result.estimate.condition
            assert list(msg.conditions) == list(result.estimate.conditions)
            np.testing.assert_allclose(msg.probabilities, result.estimate.probabilities, atol=1e-5)
            assert msg.neighbours == result.estimate.neighbours
            assert msg.recommended_filter == (result.recommendation.filter_name if result.recommendation else "")
    finally:
        offline.close()
