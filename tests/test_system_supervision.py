"""
A fault in a background stream never takes detections away.

The whole graph runs under cadenet_launch on a DAWN bag; quality_node and experience_node are killed
(SIGKILL) mid-replay. The launcher reports each death and restarts both; meanwhile the safety node
answers at least 99 % of all frames and the tracks never stop; the quality stream is back within
15 s, and the restarted quality node receives the latched weather.
"""
import subprocess
import sys
import time

from cadenet_msgs.msg import DetectionArray, TrackArray
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import psutil
import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_common.ros.qos import BEST_EFFORT_QOS, RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_testing import camera_stamps, header_stamp_ns, latest_status, offline_model_dir

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()
FRAMES, RATE = 200, 4.0  # 50 s of bag time
BACK_WITHIN_S = 15.0


def node_processes(launcher: subprocess.Popen, name: str) -> list:
    """Return the live processes of the node ``name`` that the launcher started."""
    found = []
    for process in psutil.Process(launcher.pid).children(recursive=True):
        try:
            if any(part.endswith(f"/{name}") for part in process.cmdline()):
                found.append(process)
        except psutil.Error:  # exited (or a zombie) meanwhile
            pass
    return found


@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_background_streams_killed_mid_replay_come_back_and_safety_never_stops(ros_env, listener, tmp_path):
    bag, sed = tmp_path / "bag", tmp_path / "sed.sqlite3"
    assert make_bag([str(DAWN), str(bag), "--limit", str(FRAMES), "--rate", str(RATE)]) == 0
    seeded = subprocess.run([sys.executable, "-m", "cadenet_experience.seed", "--sed", str(sed), "--dawn", str(DAWN),
                             "--limit", "4", "--no-quality", "--no-classifier",
                             "--cache-dir", str(tmp_path / "cache")],
                            env=ros_env, capture_output=True, text=True, timeout=300)
    assert seeded.returncode == 0, seeded.stdout + seeded.stderr
    stamps = camera_stamps(bag)
    for topic, kind, qos in (("/cadenet/safety/detections", DetectionArray, RELIABLE_QOS),
                             ("/cadenet/quality/detections", DetectionArray, BEST_EFFORT_QOS),
                             ("/cadenet/tracks", TrackArray, RELIABLE_QOS),
                             ("/diagnostics", DiagnosticArray, RELIABLE_QOS)):
        listener.subscribe(kind, topic, qos)
    launcher = subprocess.Popen(
        [sys.executable, "-m", "cadenet_bringup.launcher", "--bag", str(bag), "--log-dir", str(tmp_path / "logs"),
         "-p", "quality_node:quality_model:=yolo11n", "-p", "quality_node:allow_download:=false",
         "-p", f"experience_node:sed_path:={sed}", "-p", "experience_node:clip_enabled:=false"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        listener.wait_for(lambda: len(listener.received("/cadenet/quality/detections")) >= 3, 120,
                          "the quality stream's first outputs")
        listener.wait_for(lambda: latest_status(listener, "cadenet: experience_node").get("weather_published", "0")
                          != "0", 60, "the experience stream's first weather")
        killed_at = time.monotonic()
        for name in ("quality_node", "experience_node"):
            for process in node_processes(launcher, name):
                process.kill()
        quality_count = len(listener.received("/cadenet/quality/detections"))
        listener.wait_for(lambda: len(listener.received("/cadenet/quality/detections")) > quality_count + 1,
                          60, "quality output after the restart")
        back_after = time.monotonic() - killed_at
        out, _ = launcher.communicate(timeout=180)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    safety = {header_stamp_ns(a) for a in listener.received("/cadenet/safety/detections")}
    answered = len(safety & set(stamps)) / len(stamps)
    arrivals = np.array(listener.arrival["/cadenet/tracks"])
    assert launcher.returncode == 0, out
    assert "quality_node died (killed by SIGKILL)" in out and "experience_node died (killed by SIGKILL)" in out, out
    assert out.count("restarting quality_node") == 1 and out.count("restarting experience_node") == 1, out
    missing = sorted(stamps.index(s) for s in set(stamps) - safety)
    status = latest_status(listener, "cadenet: safety_node")
    assert answered >= 0.99, \
        f"safety answered {answered:.3f} of the frames (missing {missing}; {status})\n{out[-3000:]}"
    assert len(listener.received("/cadenet/tracks")) == len(listener.received("/cadenet/safety/detections"))
    assert np.diff(arrivals).max() < 2.0 / RATE + 1.0, "the tracks stopped"
    assert back_after <= BACK_WITHIN_S, f"quality back after {back_after:.1f} s\n{out[-3000:]}"
    quality_log = (tmp_path / "logs" / "quality_node.log").read_text().split("----- restart #1")[-1]
    assert "latched weather received" in quality_log, "the restarted quality node never got the latched weather"
    print(f"safety answered {answered:.3f} of {len(stamps)} frames; quality back {back_after:.1f} s after SIGKILL")
