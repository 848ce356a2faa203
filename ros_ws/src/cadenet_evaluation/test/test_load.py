"""The load helpers' ROS-free parts: other programs' busy processes, and a restarted node's first output."""
import os

import pytest

from cadenet_evaluation.load import busy_load, restarted_output


def test_the_restarted_process_is_the_one_counting_from_zero_again():
    # killed after output 41; its last output (42) arrives after the kill; the restarted node counts 0, 3, ...
    assert restarted_output([40, 41, 42, 0, 3], before=2) == 3
    assert restarted_output([40, 41, 42], before=2) is None  # only the killed process's late output so far
    assert restarted_output([40, 41], before=2) is None
    assert restarted_output([], before=0) is None
    assert restarted_output([0, 1], before=0) == 0  # nothing before the kill: any output is the new process's


def test_a_restarted_process_counting_as_high_is_known_by_when_it_arrives():
    # killed at t = 10 after output 3; the restart cannot exist before 11; it dropped 7 frames while it loaded
    sequences, arrivals = [2, 3, 4, 7, 8], [9.0, 9.5, 10.1, 14.0, 14.5]
    assert restarted_output(sequences, before=2) is None  # by the count alone: never found
    assert restarted_output(sequences, 2, arrivals, earliest_restart=11.0) == 3
    assert restarted_output(sequences[:3], 2, arrivals[:3], earliest_restart=11.0) is None  # the late one only
    assert restarted_output([2, 3, 4, 0], 2, [9.0, 9.5, 10.1, 10.9], earliest_restart=11.0) == 3  # the count first
    with pytest.raises(ValueError):
        restarted_output(sequences, 2, arrivals)


def test_busy_processes_run_niced_in_sessions_of_their_own_and_stop():
    with busy_load(count=2, nice=19) as processes:
        assert len(processes) == 2
        for process in processes:
            assert process.poll() is None
            assert os.getpriority(os.PRIO_PROCESS, process.pid) == 19
            assert os.getsid(process.pid) == process.pid
    assert all(process.poll() is not None for process in processes)
