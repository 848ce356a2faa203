"""
Two cameras, two graphs.

`cadenet_launch --namespace` runs each graph in its own namespace, side by side in one DDS domain, and neither sees the
other's frames, detections or tracks.
"""
import subprocess
import sys

from cadenet_msgs.msg import TrackArray
from diagnostic_msgs.msg import DiagnosticArray
import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_common.ros.qos import RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_testing import camera_stamps, header_stamp_ns, latest_status, offline_model_dir

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()
FRAMES = 5


@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_two_namespaced_graphs_run_side_by_side(ros_env, listener, tmp_path):
    bags = {}
    for namespace, condition, start in (("front", "Fog", 0), ("rear", "Sand", 100)):
        bags[namespace] = tmp_path / f"{namespace}_bag"
        # different bag times, so a stamp tells which camera a message came from
        assert make_bag([str(DAWN / condition), str(bags[namespace]), "--limit", str(FRAMES), "--rate", "2",
                         "--start-time", str(1_700_000_000 + start)]) == 0
    stamps = {ns: camera_stamps(bag) for ns, bag in bags.items()}
    assert not set(stamps["front"]) & set(stamps["rear"])
    for namespace in ("front", "rear", ""):
        listener.subscribe(TrackArray, f"/{namespace}/cadenet/tracks".replace("//", "/"), RELIABLE_QOS)
    listener.subscribe(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
    launchers = {ns: subprocess.Popen(
        [sys.executable, "-m", "cadenet_bringup.launcher", "--namespace", f"/{ns}", "--only",
         "safety_node,tracker_node", "--bag", str(bag), "--no-core-split", "--log-dir", str(tmp_path / ns)],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for ns, bag in bags.items()}
    outputs = {ns: launcher.communicate(timeout=240)[0] for ns, launcher in launchers.items()}
    for ns, launcher in launchers.items():
        assert launcher.returncode == 0, outputs[ns]
        assert f"[{ns}/safety_node]" in outputs[ns]
    for ns in ("front", "rear"):
        # every frame has its tracks: with the graphs started side by side, each safety node matched its tracker
        # only at the next lease announcement when discovery announced itself for 0.5 s (Fast DDS's default)
        tracks = listener.received(f"/{ns}/cadenet/tracks")
        assert [header_stamp_ns(t) for t in tracks] == stamps[ns], outputs[ns]
    assert listener.received("/cadenet/tracks") == []
    for ns in ("front", "rear"):
        assert latest_status(listener, f"cadenet: {ns}/safety_node"), f"no diagnostics of /{ns}/safety_node"
