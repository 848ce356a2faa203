"""The load helpers' ROS-free parts: other programs' busy processes, and a restarted node's first output."""
import os

from cadenet_evaluation.load import busy_load, restarted_output


def test_the_restarted_process_is_the_one_counting_from_zero_again():
    # killed after output 41; its last output (42) arrives after the kill; the restarted node counts 0, 3, ...
    assert restarted_output([40, 41, 42, 0, 3], before=2) == 3
    assert restarted_output([40, 41, 42], before=2) is None  # only the killed process's late output so far
    assert restarted_output([40, 41], before=2) is None
    assert restarted_output([], before=0) is None
    assert restarted_output([0, 1], before=0) == 0  # nothing before the kill: any output is the new process's


def test_busy_processes_run_niced_in_sessions_of_their_own_and_stop():
    with busy_load(count=2, nice=19) as processes:
        assert len(processes) == 2
        for process in processes:
            assert process.poll() is None
            assert os.getpriority(os.PRIO_PROCESS, process.pid) == 19
            assert os.getsid(process.pid) == process.pid
    assert all(process.poll() is not None for process in processes)
