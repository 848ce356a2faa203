"""The launcher: starts nodes as processes, forwards Ctrl-C, exits non-zero when a node dies."""
import signal
import subprocess
import sys
import time

import pytest
import yaml

from cadenet_bringup.graph_spec import find_executable, load_graph, package_share

pytestmark = pytest.mark.system


def test_graph_yaml_names_installed_nodes_and_existing_parameter_files():
    for node in load_graph():
        assert find_executable(node["package"], node["executable"]).is_file()
        params = package_share(node["package"]) / "config" / node["params"]
        assert f"/**/{node['name']}" in yaml.safe_load(params.read_text()), f"{params} lacks a {node['name']} section"


def test_a_required_node_that_cannot_start_stops_the_graph_with_its_status(ros_env):
    process = subprocess.run(
        [sys.executable, "-m", "cadenet_bringup.launcher", "--only", "safety_node",
         "-p", "safety_node:model:=/nonexistent/weights.pt"],
        env=ros_env, capture_output=True, text=True, timeout=120)
    assert process.returncode == 2, process.stdout  # the node's configuration-error status
    assert "safety_node could not start as configured" in process.stdout and "restarting" not in process.stdout
    assert "no weights for model '/nonexistent/weights.pt'" in process.stdout


def test_a_killed_node_is_reported_with_its_signal_and_restarted(ros_env):
    import psutil

    process = subprocess.Popen(
        [sys.executable, "-m", "cadenet_bringup.launcher", "--only", "tracker_node"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def tracker_processes():
        found = []
        for child in psutil.Process(process.pid).children(recursive=True):
            try:
                if any("tracker_node" in part for part in child.cmdline()):
                    found.append(child)
            except psutil.Error:  # exited (or a zombie) meanwhile
                pass
        return found

    deadline = time.monotonic() + 60
    while not tracker_processes() and time.monotonic() < deadline:
        time.sleep(0.2)
    first = tracker_processes()[0]
    time.sleep(3.0)
    first.kill()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not [p for p in tracker_processes() if p.pid != first.pid]:
        time.sleep(0.2)
    restarted = [p for p in tracker_processes() if p.pid != first.pid]
    process.send_signal(signal.SIGINT)
    out, _ = process.communicate(timeout=30)
    assert restarted, out
    assert "tracker_node died (killed by SIGKILL)" in out and "restarting in 0.5 s" in out, out
    assert process.returncode == 0, out


def test_ctrl_c_is_forwarded_and_the_exit_is_clean(ros_env):
    process = subprocess.Popen(
        [sys.executable, "-m", "cadenet_bringup.launcher", "--only", "safety_node",
         "-p", "safety_node:warm_up:=false"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(6.0)
    assert process.poll() is None, process.stdout.read()
    process.send_signal(signal.SIGINT)
    out, _ = process.communicate(timeout=30)
    assert process.returncode == 0, out
    assert "SIGINT: stopping the graph" in out
    leftover = subprocess.run(["pgrep", "-f", f"ROS_DOMAIN_ID={ros_env['ROS_DOMAIN_ID']}"], capture_output=True)
    assert leftover.returncode != 0 or not leftover.stdout.strip()


def test_unknown_node_file_is_a_clear_error(ros_env, tmp_path):
    graph = tmp_path / "graph.yaml"
    graph.write_text("nodes:\n  - {name: x, package: cadenet_bringup, executable: no_such_exe}\n")
    process = subprocess.run([sys.executable, "-m", "cadenet_bringup.launcher", "--graph", str(graph)],
                             env=ros_env, capture_output=True, text=True, timeout=60)
    assert process.returncode == 2 and "no_such_exe" in process.stderr


def test_fast_dds_reads_both_profiles_without_an_error(ros_env, tmp_path):
    from cadenet_bringup.fastdds_profile import make_profile

    # an element Fast DDS does not know makes it drop the whole profile (the frames' shared memory too), with a log line
    host = tmp_path / "host.xml"
    host.write_text(make_profile(["127.0.0.1"]))
    shipped = package_share("cadenet_bringup") / "config" / "fastdds_profile.xml"
    start = ("import rclpy; rclpy.init(); rclpy.create_node('profile_check').destroy_node(); rclpy.shutdown(); "
             "print('up')")
    for profile in (shipped, host, tmp_path / "missing.xml"):
        env = {**ros_env, "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)}
        out = subprocess.run([sys.executable, "-c", start], env=env, capture_output=True, text=True, timeout=60)
        text = out.stdout + out.stderr
        assert "up" in out.stdout, text
        assert ("XMLPARSER" in text) == (profile.name == "missing.xml"), text


def test_the_safety_path_runs_real_time_where_permitted_and_every_other_node_normally(ros_env):
    from cadenet_common.scheduling import realtime_refusal, thread_policies
    from cadenet_evaluation.load import launched_processes

    refusal = realtime_refusal("rr", 50)
    for realtime in (True, False):
        command = [sys.executable, "-m", "cadenet_bringup.launcher", "--only", "safety_node,tracker_node,quality_node",
                   "-p", "safety_node:warm_up:=false", "-p", "quality_node:warm_up:=false",
                   "-p", "quality_node:quality_model:=yolo11n", "-p", "quality_node:allow_download:=false"]
        process = subprocess.Popen(command + ([] if realtime else ["--no-realtime"]), env=ros_env,
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines, ready = [], set()
        for line in process.stdout:
            lines.append(line)
            ready |= {name for name in ("safety_node", "tracker_node", "quality_node") if f"[{name}]: ready:" in line}
            if len(ready) == 3:
                break
        policies = {name: set(thread_policies(child.pid).values())
                    for name in ready for child in launched_processes(process.pid, name)}
        process.send_signal(signal.SIGINT)
        out, _ = process.communicate(timeout=60)
        out = "".join(lines) + out
        assert process.returncode == 0 and len(policies) == 3, out
        assert policies["quality_node"] == {("SCHED_OTHER", 0)}, policies
        if realtime and refusal is None:
            assert "real-time scheduling: safety_node RR 50, tracker_node RR 45" in out
            # every thread: the detection worker, the inference runtime's, the DDS threads; round-robin, so that one
            # of them busy-waiting for another cannot keep it off the core (cadenet_common.scheduling)
            assert policies["safety_node"] == {("SCHED_RR", 50)} and policies["tracker_node"] == {("SCHED_RR", 45)}
        else:
            if realtime:  # refused: said once, with the reason, and the graph runs normally
                assert out.count("real-time scheduling unavailable") == 1 and refusal in out
            assert policies["safety_node"] == policies["tracker_node"] == {("SCHED_OTHER", 0)}, policies
    if refusal is not None:
        pytest.skip(f"real-time scheduling not permitted here, only its refusal was checked: {refusal}")


def test_an_unknown_preset_stops_the_launcher_before_any_node_starts(ros_env):
    result = subprocess.run([sys.executable, "-m", "cadenet_bringup.launcher", "--preset", "tracker_node=fast"],
                            env=ros_env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "cadenet_tracker has no preset 'fast'" in result.stderr, result.stderr
    assert "starting" not in result.stdout
