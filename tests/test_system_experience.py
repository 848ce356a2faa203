"""Experience node running; a quality node started afterwards gets the latched weather state at once."""
import subprocess
import sys
import time

from cadenet_msgs.msg import WeatherState
import cv2
from diagnostic_msgs.msg import DiagnosticArray
import pytest
from sensor_msgs.msg import Image

from cadenet_bringup.launcher import graph_nodes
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


@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_quality_node_started_later_gets_the_weather_at_once(ros_env, listener, tmp_path):
    sed = tmp_path / "sed.sqlite3"
    seeded = subprocess.run([sys.executable, "-m", "cadenet_experience.seed", "--sed", str(sed), "--dawn", str(DAWN),
                             "--limit", "4", "--no-quality", "--cache-dir", str(tmp_path / "cache")],
                            env=ros_env, capture_output=True, text=True, timeout=300)
    assert seeded.returncode == 0, seeded.stdout + seeded.stderr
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
        assert weather[-1].condition in ("fog", "rain", "sand", "snow")
        assert abs(sum(weather[-1].probabilities) - 1.0) < 1e-3
        time.sleep(2.0)  # no more camera frames: the experience node publishes nothing new from here on
        published = len(listener.received("/cadenet/weather"))
        graph.nodes.extend(quality)
        graph.start_node(quality[0])
        listener.wait_for(lambda: int(status(listener, "cadenet: quality_node").get("weather_received", 0)) >= 1,
                          90, "the quality node to receive the latched weather")
        seen = status(listener, "cadenet: quality_node")
        assert seen["latched_weather"] == weather[-1].condition
        assert len(listener.received("/cadenet/weather")) == published, "the weather must come from the latch"
        assert all(n.process.poll() is None for n in graph.nodes), node_logs(tmp_path / "logs")
    assert "latched weather received" in (tmp_path / "logs" / "quality_node.log").read_text()
