"""The supervisor's decisions (cadenet_bringup.supervisor) without DDS: start order, lent cores, restart waits."""
import subprocess
import time


def test_a_borrower_gets_the_real_time_nodes_cores_only_where_they_run_real_time():
    from cadenet_bringup.graph_spec import core_split, graph_nodes, NodeProcess
    from cadenet_bringup.supervisor import Graph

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


def test_a_background_restart_waits_for_the_restarted_nodes_before_it_until_their_first_output():
    from cadenet_bringup.graph_spec import NodeProcess
    from cadenet_bringup.supervisor import Graph, _waits_for_another_restart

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
    from cadenet_bringup.graph_spec import camera_subscribers, NodeProcess, player_node, READY_WAIT_S
    from cadenet_bringup.supervisor import Graph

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


def test_the_launcher_brings_up_the_managed_nodes_it_drives_and_leaves_the_others_to_themselves():
    from cadenet_bringup.graph_spec import graph_nodes
    from cadenet_bringup.supervisor import Graph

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


class _Exited:
    """A finished process's stand-in: what _on_death reads of it."""

    def __init__(self, returncode: int):
        self.returncode = returncode

    def poll(self) -> int:
        return self.returncode


def test_a_dead_node_is_restarted_with_a_doubling_delay_until_it_gives_up():
    from cadenet_bringup.graph_spec import NodeProcess
    from cadenet_bringup.supervisor import _on_death, MAX_FAILED_STARTS, MAX_RESPAWN_DELAY_S, STABLE_AFTER_S

    quality = NodeProcess("quality_node", "p", "e", respawn=True, respawn_delay=1.0, required=False)
    delays, now = [], 1000.0
    for _ in range(MAX_FAILED_STARTS - 1):
        quality.process, quality.started_at = _Exited(-9), now - 1.0  # killed a second after each start
        assert _on_death(quality, now, respawn=True) is None
        delays.append(quality.restart_at - now)
    assert delays == [min(MAX_RESPAWN_DELAY_S, 2.0 ** i) for i in range(MAX_FAILED_STARTS - 1)]
    quality.process = _Exited(1)
    assert _on_death(quality, now, respawn=True) is None  # the fifth short start: given up, the graph runs on
    assert quality.gave_up
    # a start that lasted resets the back-off
    tracker = NodeProcess("tracker_node", "p", "e", respawn=True, respawn_delay=0.5, failed_starts=3)
    tracker.process, tracker.started_at = _Exited(-9), now - STABLE_AFTER_S - 1.0
    assert _on_death(tracker, now, respawn=True) is None and tracker.restart_at - now == 0.5


def test_a_required_node_lost_or_misconfigured_stops_the_graph_without_a_restart():
    from cadenet_bringup.graph_spec import NodeProcess
    from cadenet_bringup.supervisor import _on_death
    from cadenet_common.supervision import EXIT_CONFIGURATION

    safety = NodeProcess("safety_node", "p", "e", respawn=True, required=True)
    safety.process, safety.started_at = _Exited(EXIT_CONFIGURATION), 0.0
    assert _on_death(safety, 100.0, respawn=True) == f"safety_node exit {EXIT_CONFIGURATION}"
    assert safety.restart_at is None and safety.gave_up  # bad parameters fail the same way again
    refused = NodeProcess("safety_node", "p", "e", respawn=True, namespace="/front")
    refused.process, refused.refused = _Exited(0), "configure failed"
    assert _on_death(refused, 100.0, respawn=True) == "front/safety_node exit 0"
    unsupervised = NodeProcess("tracker_node", "p", "e", respawn=True)
    unsupervised.process = _Exited(-15)
    assert _on_death(unsupervised, 100.0, respawn=False) == "tracker_node killed by SIGTERM"  # --no-respawn


def test_exit_statuses_are_described_and_passed_on_as_a_shell_would():
    from cadenet_bringup.supervisor import conventional_status, exit_description

    assert exit_description(2) == "exit 2" and exit_description(-9) == "killed by SIGKILL"
    assert exit_description(-200) == "killed by signal 200"
    assert conventional_status(-9) == 137 and conventional_status(3) == 3
    assert conventional_status(0) == 1  # a required node that stopped cleanly is still a failure of the graph
