"""
Two hosts: the safety stream and the tracker on one, the quality and experience streams on the other.

The project's own test hosts are two network namespaces joined by a veth pair (198.51.100.1 and .2,
a documentation range), each with its own Fast DDS profile: discovery by explicit initial peers, and
host B with UDP only, so that everything between the hosts really crosses the link (shared memory
would otherwise join processes of one machine). The camera is a dash-cam clip (one scene, so tracks
live long enough for late detections to matter; DAWN's stills are a new scene each frame). The quality
detections made on B are fused into the tracks on A; then the link is cut, and the safety stream on A
answers every frame regardless.
Skips, saying why, where network namespaces cannot be made (no root or no CAP_NET_ADMIN).
"""
import json
import os
import pathlib
import subprocess
import sys
import time

import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_bringup.fastdds_profile import make_profile
from cadenet_common.shared_data import shared_dir
from cadenet_testing import camera_stamps, offline_model_dir

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
VIDEO = shared_dir() / "video" / "solidWhiteRight.mp4"  # one scene of 221 frames: tracks live long enough
MODEL = offline_model_dir()
TESTS = pathlib.Path(__file__).resolve().parent
ADDRESS = {"a": "198.51.100.1", "b": "198.51.100.2"}
FRAMES, RATE = 210, 3.0  # 70 s of bag time
FUSED_WITHIN_S = 45.0  # of playing: the link is cut once a fused detection is seen, at the latest then
# the link is tested, not the tracker's late window (1 s by default): beside busy programs, B's quality arrays came
# 1.0-2.4 s after A's safety arrays of the same frame, and the tracker dropped every one of them as too old
HISTORY_S = 10.0


def ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


@pytest.fixture
def hosts():
    """Two network namespaces joined by a veth pair; removed afterwards with whatever runs in them."""
    tag = f"{os.getpid() % 100000}"
    names = {"a": f"cadenet_a{tag}", "b": f"cadenet_b{tag}"}
    made = ip("netns", "add", names["a"])
    if made.returncode != 0:
        pytest.skip(f"network namespaces cannot be made here: {made.stderr.strip() or 'ip netns add failed'}")
    try:
        steps = [("netns", "add", names["b"]),
                 ("link", "add", f"cnv_a{tag}", "type", "veth", "peer", "name", f"cnv_b{tag}")]
        for host in "ab":
            steps += [("link", "set", f"cnv_{host}{tag}", "netns", names[host]),
                      ("-n", names[host], "addr", "add", f"{ADDRESS[host]}/24", "dev", f"cnv_{host}{tag}"),
                      ("-n", names[host], "link", "set", "lo", "up"),
                      ("-n", names[host], "link", "set", f"cnv_{host}{tag}", "up")]
        for step in steps:
            result = ip(*step)
            if result.returncode != 0:
                pytest.skip(f"the test hosts cannot be set up: ip {' '.join(step)}: {result.stderr.strip()}")
        yield {"names": names, "link": {host: f"cnv_{host}{tag}" for host in "ab"}}
    finally:
        for name in names.values():
            pids = ip("netns", "pids", name).stdout.split()
            for pid in pids:
                subprocess.run(["kill", "-9", pid], capture_output=True)
            ip("netns", "del", name)


def host_env(base: dict, profile: pathlib.Path) -> dict:
    env = dict(base, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)  # discovery comes from the profile's initial peers
    return env


def in_host(name: str, command: list, env: dict, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(["ip", "netns", "exec", name, *command], env=env, text=True, **kwargs)


def late_fused_so_far(recording: pathlib.Path) -> int:
    """Return the most late detections fused into one track array so far, from the recorder's progress file."""
    try:
        return int(json.loads(recording.with_name(recording.name + ".progress").read_text())["late_fused_max"])
    except (OSError, ValueError, KeyError):
        return 0


def wait_for_text(path: pathlib.Path, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.is_file() and text in path.read_text():
            return
        time.sleep(0.2)
    raise TimeoutError(f"{text!r} never appeared in {path}")


@pytest.mark.skipif(not (DAWN.is_dir() and VIDEO.is_file() and MODEL.is_dir()),
                    reason=f"needs DAWN ({DAWN}), {VIDEO} and YOLO11n ({MODEL})")
def test_quality_on_another_host_is_fused_and_cutting_the_link_leaves_safety_untouched(hosts, ros_env, tmp_path):
    bag, sed = tmp_path / "bag", tmp_path / "sed.sqlite3"
    assert make_bag([str(VIDEO), str(bag), "--limit", str(FRAMES), "--rate", str(RATE)]) == 0
    seeded = subprocess.run([sys.executable, "-m", "cadenet_training.seed", "--sed", str(sed), "--dawn", str(DAWN),
                             "--limit", "2", "--no-quality", "--cache-dir", str(tmp_path / "cache")],
                            env=ros_env, capture_output=True, text=True, timeout=300)
    assert seeded.returncode == 0, seeded.stdout + seeded.stderr
    env = {}
    for host, shared_memory in (("a", True), ("b", False)):  # B: UDP only, so all it exchanges crosses the link
        profile = tmp_path / f"host_{host}.xml"
        profile.write_text(make_profile(ADDRESS.values(), shared_memory))
        env[host] = host_env(ros_env, profile)
    names, launcher = hosts["names"], [sys.executable, "-m", "cadenet_bringup.launcher", "--no-core-split"]
    background = in_host(names["b"], launcher + [
        "--only", "quality_node,experience_node", "--log-dir", str(tmp_path / "logs_b"),
        "-p", "quality_node:quality_model:=yolo11n", "-p", "quality_node:allow_download:=false",
        "-p", f"experience_node:sed_path:={sed}", "-p", "experience_node:clip_enabled:=false"],
        env["b"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    recording = tmp_path / "recorded.json"
    recorder = in_host(names["a"], [sys.executable, str(TESTS / "record_topics.py"), str(recording),
                                    env["a"]["ROS_DOMAIN_ID"], "200"], env["a"])
    try:
        wait_for_text(tmp_path / "logs_b" / "quality_node.log", "quality detector", 120)
        safety = in_host(names["a"], launcher + [
            "--only", "safety_node,tracker_node", "--bag", str(bag), "--log-dir", str(tmp_path / "logs_a"),
            "-p", "bag_player:wait_for_subscribers:=3", "-p", f"tracker_node:history_duration:={HISTORY_S}"],
            env["a"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        wait_for_text(tmp_path / "logs_a" / "bag_player.log", "playing", 60)
        # Quality results from host B reach the tracker on A as fast as B's machine allows: cut the link once
        # one has been fused (a loaded machine takes longer), early enough that the safety stream has frames left.
        playing_at = time.monotonic()
        while late_fused_so_far(recording) == 0 and time.monotonic() - playing_at < FUSED_WITHIN_S:
            time.sleep(0.5)
        time.sleep(2.0)  # a few more quality results, which must not cross once the link is down
        cut_at = time.monotonic()
        assert ip("-n", names["a"], "link", "set", hosts["link"]["a"], "down").returncode == 0
        out, _ = safety.communicate(timeout=180)
        recorder.send_signal(2)
        recorder.wait(timeout=30)
    finally:
        for process in (background, recorder):
            if process.poll() is None:
                process.send_signal(2)
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()
    record = json.loads(recording.read_text())
    stamps = camera_stamps(bag)
    safety_stamps = {m["stamp_ns"] for m in record["/cadenet/safety/detections"]}
    quality = record["/cadenet/quality/detections"]
    tracks = record["/cadenet/tracks"]
    assert safety.returncode == 0, out
    assert quality and all(q["arrival"] < cut_at + 1.0 for q in quality), "quality results crossed the link"
    assert max(t["late_fused"] for t in tracks) > 0, "no quality detection of host B was fused into the tracks"
    assert len(safety_stamps & set(stamps)) == len(stamps), f"safety missed frames\n{out[-3000:]}"
    after_cut = [m for m in record["/cadenet/safety/detections"] if m["arrival"] > cut_at + 1.0]
    assert len(after_cut) >= 0.15 * FRAMES, "the safety stream stopped when the link was cut"
    assert len(tracks) == len(record["/cadenet/safety/detections"])
