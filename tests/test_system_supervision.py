"""
A fault in a background stream never takes detections away.

The whole graph runs under cadenet_launch on a DAWN bag played in a loop (so a slow or busy machine has all
the time it needs: the test stops the graph once it has seen what it checks and 200 frames have played);
quality_node and experience_node
are killed (SIGKILL) mid-replay. The launcher reports each death and restarts both; meanwhile the safety node
answers at least 99 % of all frames and the tracks never stop; the quality stream is back (the restarted node's
first output) within 15 s (on a slower or busy machine: within twice its own first load time, measured in the same
run, plus the respawn delay and a frame), the experience node's restart waits for that output, and the restarted
quality node receives the latched weather.
"""
import re
import signal
import subprocess
import sys
import time

from cadenet_msgs.msg import DetectionArray, TrackArray
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_common.ros.qos import BEST_EFFORT_QOS, RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_evaluation.load import launched_processes, respawn_delay, restarted_output
from cadenet_testing import latest_status, node_logs, offline_model_dir

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()
FRAMES, RATE = 80, 4.0  # 20 s of bag time, looped
MIN_PLAYED = 200  # frames the camera plays at least: one lost to a busy moment is then 0.5 %, inside the 1 % allowed
BACK_WITHIN_S = 15.0
RESPAWN_DELAY_S = respawn_delay("quality_node")
FIRST_FRAME_S = 3.0  # a restarted node's first frame: its lazy set-up, one pass of the pipeline
TRACKS_BEHIND_S = 2.0 / RATE  # two frames: the tracker updates as soon as a frame's safety array and motion are in


def first_load_seconds(log_text: str) -> float:
    """Return the quality node's own 'ready: X s after start' of its first start, from its log."""
    match = re.search(r"ready: ([0-9.]+) s after start", log_text.split("----- restart #1")[0])
    assert match, "the quality node never said it was ready"
    return float(match.group(1))


def restarted_log(path) -> str:
    """Return what a node logged since its first restart ('' before it)."""
    text = path.read_text() if path.is_file() else ""
    return text.split("----- restart #1", 1)[1] if "----- restart #1" in text else ""


def frames_played(player_log) -> int:
    """Return the camera frames the bag player says it played ('played {...}' when it stops)."""
    match = re.search(r"played \{[^}]*'/camera/image_raw': (\d+)", player_log.read_text())
    assert match, "the bag player did not say what it played"
    return int(match.group(1))


def tracks_behind_safety(listener) -> np.ndarray:
    """Seconds each track array arrived after the safety array of the same frame (matched by header stamp)."""
    def arrivals(topic):
        return {(m.header.stamp.sec, m.header.stamp.nanosec): t
                for m, t in zip(listener.received(topic), listener.arrival[topic])}

    safety, tracks = arrivals("/cadenet/safety/detections"), arrivals("/cadenet/tracks")
    return np.array([t - safety[stamp] for stamp, t in tracks.items() if stamp in safety])


@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_background_streams_killed_mid_replay_come_back_and_safety_never_stops(ros_env, listener, tmp_path):
    bag, sed = tmp_path / "bag", tmp_path / "sed.sqlite3"
    assert make_bag([str(DAWN), str(bag), "--limit", str(FRAMES), "--rate", str(RATE)]) == 0
    seeded = subprocess.run([sys.executable, "-m", "cadenet_training.seed", "--sed", str(sed), "--dawn", str(DAWN),
                             "--limit", "4", "--no-quality", "--no-classifier",
                             "--cache-dir", str(tmp_path / "cache")],
                            env=ros_env, capture_output=True, text=True, timeout=300)
    assert seeded.returncode == 0, seeded.stdout + seeded.stderr
    for topic, kind, qos in (("/cadenet/safety/detections", DetectionArray, RELIABLE_QOS),
                             ("/cadenet/quality/detections", DetectionArray, BEST_EFFORT_QOS),
                             ("/cadenet/tracks", TrackArray, RELIABLE_QOS),
                             ("/diagnostics", DiagnosticArray, RELIABLE_QOS)):
        listener.subscribe(kind, topic, qos)
    logs = tmp_path / "logs"
    launcher = subprocess.Popen(
        [sys.executable, "-m", "cadenet_bringup.launcher", "--bag", str(bag), "--log-dir", str(logs),
         "-p", "bag_player:loop:=true",
         "-p", "quality_node:quality_model:=yolo11n", "-p", "quality_node:allow_download:=false",
         "-p", f"experience_node:sed_path:={sed}", "-p", "experience_node:clip_enabled:=false"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        listener.wait_for(lambda: len(listener.received("/cadenet/quality/detections")) >= 3, 180,
                          "the quality stream's first outputs")
        # the experience stream runs at nice 19: beside other programs its first weather can take minutes
        listener.wait_for(lambda: latest_status(listener, "cadenet: experience_node").get("weather_published", "0")
                          != "0", 300, "the experience stream's first weather")
        killed_at = time.monotonic()
        for name in ("quality_node", "experience_node"):
            for process in launched_processes(launcher.pid, name):
                process.kill()
        quality_count = len(listener.received("/cadenet/quality/detections"))

        def restarted() -> int | None:  # the index of the restarted quality node's first output
            return restarted_output([m.frame_sequence for m in listener.received("/cadenet/quality/detections")],
                                    quality_count, list(listener.arrival["/cadenet/quality/detections"]),
                                    killed_at + RESPAWN_DELAY_S)

        listener.wait_for(lambda: restarted() is not None, 120, "quality output after the restart")
        back_after = listener.arrival["/cadenet/quality/detections"][restarted()] - killed_at
        # the latch lives in its publisher: the restarted experience node (restarted once quality has loaded) must
        # load and publish again, at nice 19
        listener.wait_for(lambda: "latched weather received" in restarted_log(logs / "quality_node.log"), 300,
                          "the restarted quality node's latched weather")
        listener.wait_for(lambda: "ready:" in restarted_log(logs / "experience_node.log"), 120,
                          "the experience node's restart")
        listener.wait_for(lambda: len(listener.received("/cadenet/safety/detections")) >= MIN_PLAYED,
                          3 * MIN_PLAYED / RATE, f"{MIN_PLAYED} safety arrays")
        for player in launched_processes(launcher.pid, "bag_player"):  # the camera stops; the graph drains and stops
            player.send_signal(signal.SIGINT)
        out, _ = launcher.communicate(timeout=120)
    except TimeoutError as error:  # say where the graph stood: the launcher's account and every node's log
        launcher.kill()
        out, _ = launcher.communicate(timeout=60)
        pytest.fail(f"{error}\n----- launcher\n{out[-3000:]}\n{node_logs(logs)}")
    finally:
        if launcher.poll() is None:
            launcher.kill()
    played = frames_played(logs / "bag_player.log")
    safety = listener.received("/cadenet/safety/detections")
    answered = len(safety) / played
    assert launcher.returncode == 0, out
    assert "quality_node died (killed by SIGKILL)" in out and "experience_node died (killed by SIGKILL)" in out, out
    assert out.count("restarting quality_node") == 1 and out.count("restarting experience_node") == 1, out
    status = latest_status(listener, "cadenet: safety_node")
    assert answered >= 0.99, f"safety answered {len(safety)} of {played} frames ({status})\n{out[-3000:]}"
    assert len(listener.received("/cadenet/tracks")) == len(listener.received("/cadenet/safety/detections"))
    # The tracks never stop: each frame's track array follows that frame's safety array within TRACKS_BEHIND_S, both
    # timed where this test receives them (a gap between arrivals alone would time this test's own process too: on a
    # busy machine its listener, at normal priority, can be held up for seconds while the graph runs on)
    lags = tracks_behind_safety(listener)
    assert lags.size and lags.max() < TRACKS_BEHIND_S, \
        f"the tracks stopped: a track array came {lags.max():.2f} s after its frame's safety array " \
        f"(median {np.median(lags):.3f} s)"
    log_text = (tmp_path / "logs" / "quality_node.log").read_text()
    first_load = first_load_seconds(log_text)
    budget = max(BACK_WITHIN_S, 2.0 * first_load + RESPAWN_DELAY_S + FIRST_FRAME_S)
    assert back_after <= budget, (f"quality back after {back_after:.1f} s, budget {budget:.1f} s (its first load took "
                                  f"{first_load:.1f} s)\n{out[-3000:]}")
    assert out.index("quality_node is up again") < out.index("quality_node is back") \
        < out.index("restarting experience_node"), \
        f"the experience node's restart did not wait for the quality node's first output\n{out[-3000:]}"
    print(f"safety answered {len(safety)} of {played} frames; quality back {back_after:.1f} s after SIGKILL "
          f"(first load {first_load:.1f} s)")
