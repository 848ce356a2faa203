"""The launcher: starts nodes as processes, forwards Ctrl-C, exits non-zero when a node dies."""
import signal
import subprocess
import sys
import time

import pytest
import yaml

from cadenet_bringup.launcher import find_executable, load_graph, package_share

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


def test_core_split_reserves_cores_for_the_safety_stream():
    from cadenet_bringup.launcher import core_split, NodeProcess

    def graph():
        return [NodeProcess("safety_node", "p", "e", priority="high"), NodeProcess("quality_node", "p", "e"),
                NodeProcess("bag_player", "p", "e")]

    nodes = graph()
    core_split(nodes, [0, 1])
    assert [n.cpus for n in nodes] == [[0], [1], [1]]
    nodes = graph()
    core_split(nodes, [0, 1, 2, 3, 4])
    assert nodes[0].cpus == [0, 1, 2] and nodes[1].cpus == [3, 4]
    nodes = graph()
    core_split(nodes, [3])
    assert all(n.cpus is None for n in nodes)


def test_a_borrower_gets_the_real_time_nodes_cores_only_where_they_run_real_time():
    from cadenet_bringup.launcher import core_split, Graph, graph_nodes, NodeProcess

    def graph(realtime_priority):
        nodes = [NodeProcess("safety_node", "p", "e", priority="high", realtime_priority=realtime_priority),
                 NodeProcess("quality_node", "p", "e", borrows_realtime_cores=True),
                 NodeProcess("experience_node", "p", "e")]
        core_split(nodes, [0, 1])
        return nodes

    nodes = graph(50)
    Graph(nodes).lend_realtime_cores()
    assert [n.cpus for n in nodes] == [[0], [0, 1], [1]]  # the others keep the split
    nodes = graph(0)  # under the normal scheduler the borrower would compete with the safety stream
    Graph(nodes).lend_realtime_cores()
    assert [n.cpus for n in nodes] == [[0], [1], [1]]
    shipped = {n.name: n.borrows_realtime_cores for n in graph_nodes()}
    assert shipped["quality_node"] and not shipped["safety_node"] and not shipped["tracker_node"]


def test_the_two_host_profile_names_every_peer_and_its_transports(tmp_path):
    from cadenet_bringup.fastdds_profile import make_profile
    from cadenet_common.ros.transport import shared_memory_segment_bytes

    profile = tmp_path / "host.xml"
    profile.write_text(make_profile(["10.0.0.1", " 10.0.0.2"]))
    text = profile.read_text()
    assert text.count("<udpv4><address>") == 2 and "10.0.0.2" in text
    assert shared_memory_segment_bytes(profile) == 32 << 20
    udp_only = make_profile(["10.0.0.1"], shared_memory=False)
    assert "<userTransports><transport_id>cadenet_udp</transport_id></userTransports>" in udp_only
    with pytest.raises(ValueError):
        make_profile(["car.local"])
    # discovery reaches as many participants per host as a graph has, and announces itself through a node's
    # start-up, here and in the one-host profile
    shipped = (package_share("cadenet_bringup") / "config" / "fastdds_profile.xml").read_text()
    for xml in (text, shipped):
        assert "<maxInitialPeersRange>32</maxInitialPeersRange>" in xml
        assert "<count>20</count>" in xml and "<nanosec>250000000</nanosec>" in xml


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


def test_a_background_restart_waits_for_the_restarted_nodes_before_it_until_their_first_output():
    from cadenet_bringup.launcher import _waits_for_another_restart, Graph, NodeProcess

    def started(node: NodeProcess, starts: int) -> NodeProcess:
        node.process = subprocess.Popen(["sleep", "30"], stdout=subprocess.PIPE)
        node.starts, node.started_at = starts, time.monotonic()
        return node

    safety = NodeProcess("safety_node", "p", "e", required=True)
    quality = started(NodeProcess("quality_node", "p", "e", required=False), starts=2)
    experience = NodeProcess("experience_node", "p", "e", required=False)
    graph = Graph([safety, quality, experience])
    try:
        now = time.monotonic()
        assert _waits_for_another_restart(graph, experience, now)  # quality is loading after its restart
        quality.ready_at = now
        assert _waits_for_another_restart(graph, experience, now)  # ready, but its first frame is still in hand
        assert not _waits_for_another_restart(graph, safety, now)  # the safety stream never waits
        assert not _waits_for_another_restart(graph, experience, now + 31.0)  # at most LOADING_WAIT_S
        quality.first_output_at = now
        assert not _waits_for_another_restart(graph, experience, now)  # back: the experience stream's turn
        quality.first_output_at, quality.starts = None, 1  # a first start is not a restart: nothing waits for it
        assert not _waits_for_another_restart(graph, experience, now)
        # the order is graph.yaml's: the quality stream never waits for the experience stream's slow load
        quality.starts, experience.starts = 2, 2
        experience.process, experience.started_at = quality.process, now
        assert not _waits_for_another_restart(graph, quality, now)
    finally:
        quality.process.kill()
        quality.process.wait()


def test_the_bag_player_starts_once_every_other_node_is_ready():
    from cadenet_bringup.launcher import camera_subscribers, Graph, NodeProcess, player_node, READY_WAIT_S

    safety, tracker = NodeProcess("safety_node", "p", "e"), NodeProcess("tracker_node", "p", "e")
    # it waits for the camera's subscribers too: the tracker has none of its own
    assert camera_subscribers(["safety_node", "tracker_node"]) == 1
    assert camera_subscribers(["safety_node", "tracker_node", "quality_node", "overlay_node"]) == 3
    assert camera_subscribers([]) == 1
    player = player_node("bag")
    assert player.after_ready
    graph = Graph([safety, tracker, player])
    late = Graph([NodeProcess("safety_node", "p", "e"), player_node("bag")])
    started = []
    graph.start_node = lambda node: started.append(node.name) or setattr(  # no process of its own: the order only
        node, "process", subprocess.Popen(["sleep", "30"], stdout=subprocess.PIPE))
    try:
        graph.check_realtime = lambda: None
        graph.start()
        now = time.monotonic()
        for node in (safety, tracker):
            node.started_at = now
        assert started == ["safety_node", "tracker_node"]
        safety.ready_at = now
        graph.start_when_ready(now)
        assert started == ["safety_node", "tracker_node"]  # the tracker still loads: its first arrays would be lost
        tracker.ready_at = now
        graph.start_when_ready(now)
        assert started == ["safety_node", "tracker_node", "bag_player"]
        graph.start_when_ready(now)
        assert started.count("bag_player") == 1
        # a node that never says it is ready holds the player back at most READY_WAIT_S
        late.start_node = graph.start_node
        late.check_realtime = lambda: None
        late.start()
        late.nodes[0].started_at = now
        late.start_when_ready(now + READY_WAIT_S - 1.0)
        assert late.nodes[1].process is None
        late.start_when_ready(now + READY_WAIT_S + 1.0)
        assert late.nodes[1].process is not None
    finally:
        for node in [*graph.nodes, *late.nodes]:
            if node.process is not None:
                node.process.kill()
                node.process.wait()


def test_parameter_files_are_layered_graph_yaml_then_presets_then_the_users(tmp_path):
    from cadenet_bringup.launcher import graph_nodes, node_items

    mine = tmp_path / "mine.yaml"
    mine.write_text("/**/tracker_node:\n  ros__parameters:\n    max_age: 9\n")
    tracker, = graph_nodes(only=["tracker_node"], presets=node_items(["tracker_node=paper"], "--preset"),
                           params_files=node_items([f"tracker_node={mine}"], "--params-file"))
    share = package_share("cadenet_tracker") / "config"
    assert tracker.params_files == [share / "tracker.yaml", share / "presets" / "paper.yaml", mine]
    command = tracker.command()
    assert [command[i + 1] for i, word in enumerate(command) if word == "--params-file"] == \
        [str(p) for p in tracker.params_files], "rcl reads them in this order: the later file wins"
    with pytest.raises(ValueError, match="no preset 'fast'.*mot15, paper, sort"):
        graph_nodes(only=["tracker_node"], presets={"tracker_node": ["fast"]})
    with pytest.raises(ValueError, match="the graph does not have: trackr_node"):
        graph_nodes(presets={"trackr_node": ["paper"]})
    with pytest.raises(ValueError, match="expected NODE=VALUE"):
        node_items(["paper"], "--preset")


def test_an_unknown_preset_stops_the_launcher_before_any_node_starts(ros_env):
    result = subprocess.run([sys.executable, "-m", "cadenet_bringup.launcher", "--preset", "tracker_node=fast"],
                            env=ros_env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "cadenet_tracker has no preset 'fast'" in result.stderr, result.stderr
    assert "starting" not in result.stdout


def test_the_launcher_brings_up_the_managed_nodes_it_drives_and_leaves_the_others_to_themselves():
    from cadenet_bringup.launcher import Graph, graph_nodes

    nodes = graph_nodes(only=["safety_node", "tracker_node", "quality_node"],
                        overrides=["quality_node:autostart:=true"])
    assert [n.managed for n in nodes] == [True, False, True], "graph.yaml: safety and quality are lifecycle nodes"
    for _ in range(2):  # a second graph over the same nodes asks the same
        Graph(nodes, drive_lifecycle=True)
        safety, tracker, quality = (n.command() for n in nodes)
        assert safety.count("autostart:=false") == 1, safety
        assert "autostart:=false" not in tracker and "autostart:=false" not in quality, "the user's autostart wins"
    Graph(nodes)  # as a library, by default: every node brings itself up
    assert all("autostart:=false" not in n.command() for n in nodes)


def test_the_camera_waits_for_the_path_to_the_tracks_where_the_tracker_runs():
    from cadenet_bringup.launcher import internal_edges, player_node

    assert internal_edges(["safety_node", "tracker_node", "quality_node"]) == ["cadenet/safety/detections"]
    assert internal_edges(["safety_node", "quality_node"]) == []
    player = player_node("bag", wait_for_topics=internal_edges(["safety_node", "tracker_node"]))
    assert "wait_for_topics:=[cadenet/safety/detections]" in player.command()
    assert not any(o.startswith("wait_for_topics") for o in player_node("bag").overrides)
