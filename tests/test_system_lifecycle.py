"""
The managed (lifecycle) nodes walk their transitions on running processes, as a lifecycle manager drives them.

Started with ``autostart:=false`` it waits unconfigured, subscribing to nothing; configure loads the detector
(inactive: still no camera subscription, nothing published); activate subscribes and publishes; deactivate stops
the outputs; activate again resumes them; cleanup releases the detector (unconfigured); configure again loads it;
shutdown finalizes the node. It says ``ready:`` (what cadenet_launch waits for) only once active. A configure that
cannot load its model fails with the reason, is counted, and leaves the node up and unconfigured. The quality and
experience nodes take no input until activated, answer once active, and release everything on cleanup.
cadenet_launch drives the transitions itself (and prints each state), and stops the graph, without a restart, when a
required node's configure is refused.
"""
import signal
import subprocess
import sys
import time

from cadenet_msgs.msg import DetectionArray
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import pytest
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from cadenet_bringup.graph_spec import graph_nodes
from cadenet_common.ros.conversions import bgr8_to_image
from cadenet_common.ros.qos import BEST_EFFORT_QOS, CAMERA_QOS, RELIABLE_QOS
from cadenet_testing import latest_status, node_logs, offline_model_dir, running_graph, synthetic_street_frames

pytestmark = pytest.mark.system
MODEL = offline_model_dir()
DETECTIONS = "/cadenet/safety/detections"


def state(listener, node: str = "safety_node") -> str:
    return listener.call(GetState, f"/{node}/get_state", GetState.Request()).current_state.label


def transition(listener, transition_id: int, node: str = "safety_node") -> bool:
    request = ChangeState.Request(transition=Transition(id=transition_id))
    return listener.call(ChangeState, f"/{node}/change_state", request, timeout=180).success


def answered(listener, camera, frame: Image, stamp: int, tries: int, topic: str = DETECTIONS,
             period: float = 0.3) -> bool:
    """Publish ``frame`` stamped ``stamp`` (s) up to ``tries`` times; return whether ``topic`` answered it."""
    frame.header.stamp.sec = stamp
    for _ in range(tries):
        camera.publish(frame)
        time.sleep(period)
        if any(a.header.stamp.sec == stamp for a in listener.received(topic)):
            return True
    return False


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_every_transition_on_a_running_safety_node(ros_env, listener, tmp_path):
    listener.subscribe(DetectionArray, DETECTIONS, RELIABLE_QOS)
    listener.subscribe(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
    camera = listener.publisher(Image, "/camera/image_raw", CAMERA_QOS)
    frame = bgr8_to_image(next(synthetic_street_frames(1)), Header())
    nodes = graph_nodes(only=["safety_node"], overrides=["safety_node:autostart:=false",
                                                         "safety_node:diagnostics_period:=0.3"])
    log = tmp_path / "logs" / "safety_node.log"
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        assert state(listener) == "unconfigured"
        assert listener.node.count_subscribers("/camera/image_raw") == 0, "unconfigured, it takes no frames"
        assert transition(listener, Transition.TRANSITION_CONFIGURE) and state(listener) == "inactive"
        assert "safety detector" in log.read_text() and "ready:" not in log.read_text(), log.read_text()
        assert not answered(listener, camera, frame, 1, tries=5), "inactive, it answers nothing"
        assert listener.node.count_subscribers("/camera/image_raw") == 0

        assert transition(listener, Transition.TRANSITION_ACTIVATE) and state(listener) == "active"
        assert answered(listener, camera, frame, 2, tries=200), node_logs(tmp_path / "logs")
        listener.wait_for(lambda: "ready:" in log.read_text(), 30, "the ready line once active")

        assert transition(listener, Transition.TRANSITION_DEACTIVATE) and state(listener) == "inactive"
        time.sleep(0.5)  # a frame already in the worker's hands is not published either
        before = len(listener.received(DETECTIONS))
        assert not answered(listener, camera, frame, 3, tries=5), "deactivated, it answers nothing"
        assert len(listener.received(DETECTIONS)) == before
        listener.wait_for(lambda: latest_status(listener, "cadenet: safety_node").get("lifecycle_state") == "inactive",
                          30, "the state in the diagnostics")

        assert transition(listener, Transition.TRANSITION_ACTIVATE) and state(listener) == "active"
        assert answered(listener, camera, frame, 4, tries=200), "activated again, it answers again"
        assert transition(listener, Transition.TRANSITION_DEACTIVATE)
        assert transition(listener, Transition.TRANSITION_CLEANUP) and state(listener) == "unconfigured"
        assert transition(listener, Transition.TRANSITION_CONFIGURE) and state(listener) == "inactive"
        assert log.read_text().count("ready (inputs") == 2, "configured again, the detector is loaded again"
        assert transition(listener, Transition.TRANSITION_INACTIVE_SHUTDOWN) and state(listener) == "finalized"
        assert not transition(listener, Transition.TRANSITION_CONFIGURE), "finalized is final"
        assert graph.nodes[0].process.poll() is None, "the process runs on until it is stopped"
    assert graph.nodes[0].process.returncode == 0, node_logs(tmp_path / "logs")
    assert "refused in state finalized" in log.read_text()
    done = [line.split("lifecycle: ", 1)[1].split(" ")[0] for line in log.read_text().splitlines()
            if "lifecycle: " in line and line.endswith(" done")]
    assert done == ["configure", "activate", "deactivate", "activate", "deactivate", "cleanup", "configure"]


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_a_configure_that_cannot_load_its_model_fails_and_the_node_stays_up(ros_env, listener, tmp_path):
    listener.subscribe(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
    nodes = graph_nodes(only=["safety_node"], overrides=["safety_node:autostart:=false",
                                                         "safety_node:model:=no_such_model.xml",
                                                         "safety_node:model_fallback:=''",
                                                         "safety_node:diagnostics_period:=0.3"])
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        assert not transition(listener, Transition.TRANSITION_CONFIGURE)
        assert state(listener) == "unconfigured"
        listener.wait_for(lambda: latest_status(listener, "cadenet: safety_node").get("errors.configure") == "1", 30,
                          "the failed configure counted")
        assert graph.nodes[0].process.poll() is None
    assert "configure failed" in (tmp_path / "logs" / "safety_node.log").read_text()


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_the_quality_and_experience_nodes_are_managed_too(ros_env, listener, tmp_path):
    quality_out = "/cadenet/quality/detections"
    listener.subscribe(DetectionArray, quality_out, BEST_EFFORT_QOS)
    camera = listener.publisher(Image, "/camera/image_raw", CAMERA_QOS)
    frame = bgr8_to_image(next(synthetic_street_frames(1)), Header())
    nodes = graph_nodes(only=["quality_node", "experience_node"], overrides=[
        "quality_node:autostart:=false", "quality_node:quality_model:=yolo11n", "quality_node:allow_download:=false",
        "quality_node:safety_wait_s:=0.05", "quality_node:nice:=0", "experience_node:autostart:=false",
        "experience_node:clip_enabled:=false", f"experience_node:sed_path:={tmp_path / 'sed.sqlite3'}",
        "experience_node:nice:=0"])

    def quality_answers(stamp: int, tries: int) -> bool:
        return answered(listener, camera, frame, stamp, tries, topic=quality_out, period=0.5)

    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        for name in ("quality_node", "experience_node"):
            assert state(listener, name) == "unconfigured"
            assert transition(listener, Transition.TRANSITION_CONFIGURE, name) and state(listener, name) == "inactive"
        assert listener.node.count_subscribers("/camera/image_raw") == 0, "configured, inactive: no inputs yet"
        assert not quality_answers(1, tries=3)
        for name in ("quality_node", "experience_node"):
            assert transition(listener, Transition.TRANSITION_ACTIVATE, name) and state(listener, name) == "active"
        listener.wait_for(lambda: listener.node.count_subscribers("/cadenet/quality/feedback") == 1, 30,
                          "the experience node's feedback subscription")
        assert quality_answers(2, tries=120), node_logs(tmp_path / "logs")
        for name in ("quality_node", "experience_node"):
            assert transition(listener, Transition.TRANSITION_DEACTIVATE, name)
            assert transition(listener, Transition.TRANSITION_CLEANUP, name) and state(listener, name) == "unconfigured"
        listener.wait_for(lambda: listener.node.count_subscribers("/camera/image_raw") == 0, 30,
                          "every input unsubscribed")
        assert not quality_answers(3, tries=3), "cleaned up, it answers nothing"
        assert all(node.process.poll() is None for node in graph.nodes), node_logs(tmp_path / "logs")
    for name in ("quality_node", "experience_node"):
        log = (tmp_path / "logs" / f"{name}.log").read_text()
        assert all(f"lifecycle: {step} done" in log for step in ("configure", "activate", "deactivate", "cleanup")), log


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_cadenet_launch_drives_the_transitions_and_stops_on_a_refused_configure(ros_env, listener, tmp_path):
    listener.subscribe(DetectionArray, DETECTIONS, RELIABLE_QOS)
    launcher = subprocess.Popen([sys.executable, "-m", "cadenet_bringup.launcher", "--only", "safety_node",
                                 "--log-dir", str(tmp_path / "logs")], env=ros_env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
    try:
        listener.wait_for(lambda: "ready:" in read(tmp_path / "logs" / "safety_node.log"), 120, "the safety node")
        assert state(listener) == "active"
        launcher.send_signal(signal.SIGINT)
        out, _ = launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 0, out
    assert out.index("safety_node: configuring -> inactive") < out.index("safety_node: activating -> active"), out
    log = read(tmp_path / "logs" / "safety_node.log")
    assert log.index("lifecycle: configure done") < log.index("lifecycle: activate done") < log.index("ready:")

    refused = subprocess.run([sys.executable, "-m", "cadenet_bringup.launcher", "--only", "safety_node",
                              "-p", "safety_node:model:=no_such_model.xml", "-p", "safety_node:model_fallback:=''"],
                             env=ros_env, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert "safety_node: configure failed" in refused.stdout, refused.stdout
    assert "could not start as configured" in refused.stdout and "restarting" not in refused.stdout, refused.stdout


def read(path) -> str:
    return path.read_text() if path.is_file() else ""
