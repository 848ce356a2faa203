"""The graph to run (graph_spec): core split, parameter layers, the camera's wait, the two-host Fast DDS profile."""
import pytest

from cadenet_bringup.graph_spec import package_share


def test_core_split_reserves_cores_for_the_safety_stream():
    from cadenet_bringup.graph_spec import core_split, NodeProcess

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


def test_the_two_host_profile_names_every_peer_and_its_transports(tmp_path):
    import xml.etree.ElementTree as ElementTree

    from cadenet_bringup.fastdds_profile import make_profile, PROFILES_NAMESPACE
    from cadenet_common.ros.transport import shared_memory_segment_bytes

    def read(xml: str):
        return ElementTree.fromstring(xml.split("\n", 1)[1])  # past the declaration

    def texts(root, path: str) -> list[str]:
        return [e.text for e in root.iterfind("/".join(f"{{{PROFILES_NAMESPACE}}}{p}" for p in path.split("/")))]

    profile = tmp_path / "host.xml"
    profile.write_text(make_profile(["10.0.0.1", " 10.0.0.2"], segment_bytes=16 << 20))
    host = read(profile.read_text())
    assert texts(host, "participant/rtps/builtin/initialPeersList/locator/udpv4/address") == ["10.0.0.1", "10.0.0.2"]
    assert texts(host, "participant/rtps/userTransports/transport_id") == ["cadenet_shm", "cadenet_udp"]
    assert shared_memory_segment_bytes(profile) == 16 << 20
    udp_only = read(make_profile(["10.0.0.1"], shared_memory=False))
    assert texts(udp_only, "participant/rtps/userTransports/transport_id") == ["cadenet_udp"]
    with pytest.raises(ValueError):
        make_profile(["car.local"])
    with pytest.raises(ValueError, match="at least one peer"):
        make_profile([" "])
    # every other setting is the one-host profile's: discovery reaches as many participants per host as a graph has
    # and announces itself through a node's start-up, with the same buffers and shared-memory queue
    shipped = ElementTree.parse(package_share("cadenet_bringup") / "config" / "fastdds_profile.xml").getroot()
    for path in ("transport_descriptors/transport_descriptor/maxInitialPeersRange",
                 "transport_descriptors/transport_descriptor/receiveBufferSize",
                 "transport_descriptors/transport_descriptor/port_queue_capacity",
                 "participant/rtps/builtin/discovery_config/initialAnnouncements/count",
                 "participant/rtps/builtin/discovery_config/initialAnnouncements/period/nanosec"):
        assert texts(host, path) == texts(shipped, path) != [], path
    assert texts(shipped, "transport_descriptors/transport_descriptor/maxInitialPeersRange") == ["32"]
    assert texts(shipped, "participant/rtps/builtin/discovery_config/initialAnnouncements/count") == ["20"]


def test_parameter_files_are_layered_graph_yaml_then_presets_then_the_users(tmp_path):
    from cadenet_bringup.graph_spec import graph_nodes, node_items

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


def test_the_camera_waits_for_the_path_to_the_tracks_where_the_tracker_runs():
    from cadenet_bringup.graph_spec import internal_edges, player_node

    assert internal_edges(["safety_node", "tracker_node", "quality_node"]) == ["cadenet/safety/detections"]
    assert internal_edges(["safety_node", "quality_node"]) == []
    player = player_node("bag", wait_for_topics=internal_edges(["safety_node", "tracker_node"]))
    assert "wait_for_topics:=[cadenet/safety/detections]" in player.command()
    assert not any(o.startswith("wait_for_topics") for o in player_node("bag").overrides)


def test_namespaces_are_normalised_and_invalid_ones_named():
    from cadenet_bringup.graph_spec import NodeProcess, normalise_namespace

    assert normalise_namespace("front/") == "/front" and normalise_namespace("") == "/"
    assert normalise_namespace(" /car_1/front ") == "/car_1/front"
    for bad in ("1front", "front-left", "a//b c"):
        with pytest.raises(ValueError, match="not a valid ROS name token"):
            normalise_namespace(bad)
    assert NodeProcess("safety_node", "p", "e", namespace="/front/").label == "front/safety_node"
    assert NodeProcess("safety_node", "p", "e", namespace="/").label == "safety_node"


def test_a_missing_parameter_file_or_executable_is_named_before_anything_starts(tmp_path):
    from cadenet_bringup.graph_spec import find_executable, graph_nodes

    tracker, = graph_nodes(only=["tracker_node"], params_files={"tracker_node": [tmp_path / "none.yaml"]})
    with pytest.raises(FileNotFoundError, match="none.yaml of tracker_node does not exist"):
        tracker.command()
    with pytest.raises(FileNotFoundError, match="executable 'no_such_exe' of package 'cadenet_bringup'"):
        find_executable("cadenet_bringup", "no_such_exe")
