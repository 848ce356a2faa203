"""
A node asked to stop stops at once (spin_node): while it loads its models, and while its worker is mid-frame.

Each case runs as a process of its own (spin_node ends a process whose work it abandons with os._exit), in a
private ROS domain.
"""
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

LOADING = """
import time
from cadenet_common.ros.node_tools import spin_node

def build():
    print("loading", flush=True)
    time.sleep(60.0)  # a model load far longer than any stop may wait

raise SystemExit(spin_node(build))
"""

BUSY = """
import threading, time
from rclpy.node import Node
from cadenet_common.ros.node_tools import LatestFrameWorker, spin_node

class BusyNode(Node):
    def __init__(self):
        super().__init__("busy_node")
        self.worker = LatestFrameWorker(self.work, "busy_worker", print)
        self.worker.offer(1)

    def work(self, item):
        print("working", flush=True)
        time.sleep(60.0)  # an inference at nice 19 on a loaded machine

    def close(self):
        return self.worker.stop()

raise SystemExit(spin_node(BusyNode))
"""


def run_until(script: str, mark: str, domain: int) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    process = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    for line in process.stdout:
        if line.strip() == mark:
            return process
    process.wait()
    pytest.fail(f"the node never said {mark!r} (exit {process.returncode})")


@pytest.mark.parametrize("script, mark", [(LOADING, "loading"), (BUSY, "working")], ids=["loading", "mid-frame"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_node_asked_to_stop_exits_cleanly_without_waiting_for_its_work(script, mark, sig):
    from cadenet_testing import private_domain_id

    process = run_until(script, mark, private_domain_id())
    asked = time.monotonic()
    process.send_signal(sig)
    try:
        rest, _ = process.communicate(timeout=30.0)  # the work would take 60 s
    finally:
        process.kill()
    took = time.monotonic() - asked
    assert process.returncode == 0, rest
    assert "Traceback" not in rest, rest
    assert took < 20.0, f"stopped after {took:.1f} s"
    if mark == "loading":
        assert "stopped while loading its models" in rest
