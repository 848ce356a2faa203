"""
Ctrl-C mid-work is a clean exit for every node: status 0, no traceback.

Each node stops its spin first, then stops and joins its worker threads, and only then shuts the
ROS context down, so no worker publishes on a dead context ("publisher's context is invalid").
"""
import time

import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_bringup.graph_spec import graph_nodes, player_node
from cadenet_common.shared_data import shared_dir
from cadenet_testing import node_logs, offline_model_dir, running_graph

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()


@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_sigint_while_every_node_is_busy_exits_cleanly(ros_env, listener, tmp_path):
    bag = tmp_path / "bag"
    assert make_bag([str(DAWN / "Rain"), str(bag), "--limit", "6", "--rate", "5"]) == 0
    nodes = graph_nodes(overrides=["quality_node:quality_model:=yolo11n", "quality_node:allow_download:=false",
                                   "experience_node:clip_enabled:=false",
                                   f"experience_node:sed_path:={tmp_path / 'sed.sqlite3'}"])
    nodes.append(player_node(str(bag), rate=1.0, wait_for_subscribers=3, overrides=["loop:=true"]))
    logs = tmp_path / "logs"
    with running_graph(nodes, ros_env, logs) as graph:
        listener.wait_for(lambda: listener.node.count_publishers("/cadenet/quality/detections") >= 1, 90,
                          "the quality node")
        time.sleep(12.0)  # every worker is mid-frame now: the bag loops at 5 fps
        assert all(n.process.poll() is None for n in graph.nodes), node_logs(logs)
        codes = graph.stop()
    text = node_logs(logs)
    assert codes == {n.name: 0 for n in nodes}, f"{codes}\n{text}"
    for name in codes:
        log = (logs / f"{name}.log").read_text()
        assert "Traceback" not in log and "context is invalid" not in log, f"{name}:\n{log[-3000:]}"
