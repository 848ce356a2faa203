"""Real-time scheduling (cadenet_common.scheduling) and a worker that stops whatever it has in hand."""
import os
import threading
import time

import pytest

from cadenet_common.ros.node_tools import LatestFrameWorker
from cadenet_common.scheduling import check_priority, realtime_refusal, thread_policies


def test_priorities_outside_the_policy_range_and_unknown_policies_are_refused():
    with pytest.raises(ValueError, match="takes 1 to 99"):
        check_priority("fifo", 0)
    with pytest.raises(ValueError, match="takes 1 to 99"):
        check_priority("rr", 100)
    with pytest.raises(ValueError, match="use one of"):
        check_priority("deadline", 10)
    check_priority("fifo", 50)


def test_the_probe_changes_no_thread_of_this_process_and_names_what_is_missing():
    before = set(thread_policies(os.getpid()).values())
    refusal = realtime_refusal("fifo", 50)
    assert set(thread_policies(os.getpid()).values()) == before == {("SCHED_OTHER", 0)}
    if refusal is not None:  # an unprivileged machine: the reason says what would grant it
        assert "CAP_SYS_NICE" in refusal and "RLIMIT_RTPRIO" in refusal


def test_a_stopping_worker_does_not_wait_for_the_frame_in_hand_and_reports_no_fault():
    started, errors = threading.Event(), []

    def slow(item):
        started.set()
        time.sleep(8.0)
        raise RuntimeError("publisher's context is invalid")  # what a publish after shutdown raises

    worker = LatestFrameWorker(slow, "slow_worker", errors.append)
    worker.offer(1)
    assert started.wait(10.0)
    begin = time.monotonic()
    assert worker.stop(timeout=0.5) is False  # the frame in hand is abandoned, not waited for
    assert time.monotonic() - begin < 5.0
    assert worker.stopping
    time.sleep(8.5)
    assert errors == [] and worker.failed == 0  # the abandoned frame's failure is no fault of the node


def test_an_idle_worker_stops_at_once_and_reports_its_scheduling():
    worker = LatestFrameWorker(lambda item: None, "idle_worker", print)
    worker.offer(1)
    deadline = time.monotonic() + 10.0
    while worker.processed < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert worker.scheduling.startswith("SCHED_OTHER nice")
    assert worker.stop() is True


def test_a_cpu_share_spaces_jobs_by_their_own_cpu_cost():
    from cadenet_common.scheduling import CpuShare

    share = CpuShare(0.1)
    assert share.due(0.0)
    share.ran(10.2, 0.2)  # a job of 0.2 CPU s: at 10 % of a core the next starts 1.8 s after it ended
    assert not share.due(11.9) and share.due(12.0)
    share.ran(30.0, 0.2)  # the same job on a busy machine, 5 s of wall time: its cost, not the machine's load
    assert not share.due(31.7) and share.due(31.8)
    share.share = 1.0  # whenever idle
    share.ran(40.5, 0.5)
    assert share.due(40.5)
    with pytest.raises(ValueError):
        CpuShare(0.0)
    with pytest.raises(ValueError):
        share.share = 1.5
