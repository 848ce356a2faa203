"""
The graph on a bag of JPEG frames (make_bag --compressed), every camera node with camera_transport:=compressed.

The safety stream answers the frames with their stamps (every one it was not too busy for: its counters add up), the
quality stream fuses, the experience stream publishes the weather; then corrupt compressed frames are counted bad
frames in each node's /diagnostics, and the nodes stay up.
"""
import subprocess
import sys
import time

from cadenet_msgs.msg import DetectionArray, WeatherState
from diagnostic_msgs.msg import DiagnosticArray
import pytest
from sensor_msgs.msg import CompressedImage

from cadenet_bag.make_bag import main as make_bag
from cadenet_bringup.graph_spec import core_split, graph_nodes, player_node
from cadenet_common.ros.qos import BEST_EFFORT_QOS, CAMERA_QOS, LATCHED_QOS, RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_testing import camera_stamps, header_stamp_ns, latest_status, node_logs, offline_model_dir, running_graph

pytestmark = pytest.mark.system
VIDEO = shared_dir() / "video" / "test_video.mp4"
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()
FRAMES = 20


@pytest.mark.skipif(not (VIDEO.is_file() and MODEL.is_dir() and DAWN.is_dir()),
                    reason=f"needs {VIDEO}, YOLO11n ({MODEL}) and DAWN ({DAWN}, to seed the scene database)")
def test_camera_nodes_run_on_jpeg_frames_and_count_corrupt_ones(ros_env, listener, tmp_path):
    bag = tmp_path / "bag"
    assert make_bag([str(VIDEO), str(bag), "--limit", str(FRAMES), "--rate", "5", "--compressed",
                     "--jpeg-quality", "85"]) == 0
    stamps = camera_stamps(bag)
    assert len(stamps) == FRAMES
    sed = tmp_path / "sed.sqlite3"
    seeded = subprocess.run([sys.executable, "-m", "cadenet_training.seed", "--sed", str(sed), "--dawn", str(DAWN),
                             "--limit", "4", "--no-quality", "--no-classifier", "--cache-dir", str(tmp_path / "cache")],
                            env=ros_env, capture_output=True, text=True, timeout=300)
    assert seeded.returncode == 0, seeded.stdout + seeded.stderr
    listener.subscribe(DetectionArray, "/cadenet/safety/detections", RELIABLE_QOS)
    listener.subscribe(DetectionArray, "/cadenet/quality/detections", BEST_EFFORT_QOS)
    listener.subscribe(WeatherState, "/cadenet/weather", LATCHED_QOS)
    listener.subscribe(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
    camera = listener.publisher(CompressedImage, "/camera/image_raw/compressed", CAMERA_QOS)
    cameras = ["safety_node", "quality_node", "experience_node"]
    nodes = graph_nodes(only=cameras, overrides=[f"{n}:camera_transport:=compressed" for n in cameras] + [
        f"{n}:diagnostics_period:=0.5" for n in cameras] + [
        "quality_node:quality_model:=yolo11n", "quality_node:allow_download:=false",
        f"experience_node:sed_path:={sed}", "experience_node:clip_enabled:=false"])
    nodes.append(player_node(str(bag), rate=1.0, wait_for_subscribers=3))
    core_split(nodes)  # as cadenet_launch does: the safety stream on cores of its own
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        listener.wait_for(lambda: graph.nodes[-1].process.poll() is not None, 300, "the bag to be played")
        listener.wait_for(lambda: listener.received("/cadenet/weather"), 60, "a weather estimate")
        for index in range(3):  # corrupt frames: a PNG signature with nothing after it, slowly enough to arrive
            bad = CompressedImage(format="png", data=b"\x89PNG\r\n\x1a\n" + bytes(4))
            bad.header.stamp.sec = 2_000_000_000 + index
            camera.publish(bad)
            time.sleep(0.5)
        statuses = {}

        def all_counted():
            statuses.update({n: latest_status(listener, f"cadenet: {n}") for n in cameras})
            return all(int(s.get("frames_bad", 0)) >= 1 for s in statuses.values())

        listener.wait_for(all_counted, 30, "the corrupt frames in every node's diagnostics")
        alive = {n.name: n.process.poll() is None for n in graph.nodes[:-1]}
        logs = node_logs(tmp_path / "logs")
        assert all(alive.values()), f"{alive}\n{logs}"
    safety = [header_stamp_ns(a) for a in listener.received("/cadenet/safety/detections")]
    assert safety == [s for s in stamps if s in safety] and len(safety) >= FRAMES // 2, \
        f"JPEG frames answered in order, with their stamps ({len(safety)} of {FRAMES})\n" + logs
    counts = {k: int(v) for k, v in statuses["safety_node"].items() if k.startswith("frames_")}
    assert counts["frames_received"] + counts["frames_lost_before_node"] >= FRAMES + 1, counts
    assert counts["frames_processed"] + counts["frames_dropped"] + counts["frames_bad"] == \
        counts["frames_received"], f"the safety node's counters add up: {counts}"
    assert sum(len(a.detections) for a in listener.received("/cadenet/safety/detections")) > 0, \
        "cars detected in the decoded frames"
    assert listener.received("/cadenet/quality/detections"), logs
    for node, status in statuses.items():
        assert int(status["errors.bad_image"]) >= 1 and int(status["frames_received"]) >= int(status["frames_bad"]), \
            (node, status)
    assert "without an IHDR" in logs
