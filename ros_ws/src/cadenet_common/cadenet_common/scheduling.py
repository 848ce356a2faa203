"""
Operating-system scheduling for the graph's processes (ROS-free; the launcher applies it).

On a car's computer the graph is never alone: other programs run at the same priority as the safety
stream, and with the kernel's autogroup scheduling (on in most distributions) a program started in a
session of its own competes with each node as an equal however high its niceness. Niceness and the
launcher's core split order the graph's own processes; only a real-time policy puts the safety stream
ahead of everything else on its cores. So a node with ``realtime_priority`` in graph.yaml starts under
SCHED_RR (or SCHED_FIFO) at that priority, set in the child before it runs its first instruction:
every thread it creates (the detection worker, the inference runtime's threads, the DDS threads that
bring it frames) inherits it. A real-time thread blocks when it has no frame, so it takes only the CPU
its frames need; the kernel's real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by
default) still leaves each core a share for the rest.

The background streams' niceness (``set_niceness``, ``regain_priority`` for a stop) is set here too, per thread and with
the process's autogroup.

The policy needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority; where none of these
is given the launcher says so once and the nodes run under the normal scheduler.

Why round-robin and not FIFO (the default ``realtime_policy`` is ``rr``): every thread of the node shares its
priority, and a thread that busy-waits for another must not keep it off the core. Fast DDS's ``dds.asyn`` writer
thread does (rmw_fastrtps#666: it retries a mutex another thread of the process holds with ``try_lock`` in a loop).
Under SCHED_FIFO, on the one core the launcher's core split gives the node, the holder never runs again: seen here
twice in twenty graph starts, the safety node's ``dds.asyn`` at 100 % for minutes before the node had loaded, and
the tracker's starving the background streams' core (their model loads 20x slower), with synchronous publication
too. SCHED_RR gives the threads of one priority the core in turn (``/proc/sys/kernel/sched_rr_timeslice_ms``,
100 ms by default): the holder runs, lets go, and the wait ends within a time slice; against everything under the
normal scheduler RR is as absolute as FIFO.
"""
from __future__ import annotations

import os
import resource
import threading

POLICIES = {"fifo": os.SCHED_FIFO, "rr": os.SCHED_RR}
POLICY_NAMES = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR",
                os.SCHED_BATCH: "SCHED_BATCH", os.SCHED_IDLE: "SCHED_IDLE"}


def policy_number(policy: str) -> int:
    try:
        return POLICIES[policy]
    except KeyError:
        raise ValueError(f"real-time policy {policy!r}: use one of {sorted(POLICIES)}") from None


def check_priority(policy: str, priority: int) -> None:
    """Raise ValueError unless ``priority`` is a valid real-time priority of ``policy`` on this system."""
    number = policy_number(policy)
    low, high = os.sched_get_priority_min(number), os.sched_get_priority_max(number)
    if not low <= priority <= high:
        raise ValueError(f"real-time priority {priority}: {POLICY_NAMES[number]} takes {low} to {high}")


def realtime_refusal(policy: str = "rr", priority: int = 50) -> str | None:
    """
    Return None if this process may start threads under ``policy`` at ``priority``, else why it may not.

    The probe sets the policy on a short-lived thread of its own (on Linux the policy belongs to the calling
    thread), so nothing else of this process changes.
    """
    check_priority(policy, priority)
    outcome: list[BaseException | None] = []

    def probe():
        try:
            os.sched_setscheduler(0, policy_number(policy), os.sched_param(priority))
            outcome.append(None)
            # back to normal before it ends: a thread that has returned from join() can still be listed in /proc
            # for a moment, and nobody may see a real-time thread this process never asked for
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError as error:
            outcome.append(error)

    thread = threading.Thread(target=probe, name="realtime_probe")
    thread.start()
    thread.join()
    error = outcome[0] if outcome else RuntimeError("the probe thread did not run")
    if error is None:
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return (f"{POLICY_NAMES[policy_number(policy)]} priority {priority} not permitted ({error.strerror or error}): it "
            f"needs root, CAP_SYS_NICE, or an RLIMIT_RTPRIO of at least {priority} (this process has {soft}; "
            f"e.g. '@realtime - rtprio {priority}' in /etc/security/limits.conf, or a systemd unit's "
            f"LimitRTPRIO=), and in a cgroup with a real-time budget (cpu.rt_runtime_us) where the kernel has one")


def enter_realtime(policy: str, priority: int) -> None:
    """Put the calling thread (in a freshly forked child: the whole process to come) under ``policy``."""
    os.sched_setscheduler(0, policy_number(policy), os.sched_param(priority))


def thread_policies(pid: int) -> dict[int, tuple[str, int]]:
    """Return ``{thread id: (policy name, real-time priority)}`` for every thread of process ``pid``."""
    policies = {}
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return policies
    for tid in tids:
        try:
            number = os.sched_getscheduler(tid)
            policies[tid] = (POLICY_NAMES.get(number, str(number)), os.sched_getparam(tid).sched_priority)
        except OSError:  # the thread ended meanwhile
            pass
    return policies


def describe_current_thread() -> str:
    """Return the calling thread's policy and priority, e.g. ``SCHED_FIFO 50`` (for a node's diagnostics)."""
    number = os.sched_getscheduler(0)
    name = POLICY_NAMES.get(number, str(number))
    return f"{name} {os.sched_getparam(0).sched_priority}" if number in POLICIES.values() else \
        f"{name} nice {os.getpriority(os.PRIO_PROCESS, 0)}"


class CpuShare:
    """
    Keep a background worker to ``share`` of a core: after a job of c CPU s, the next waits c * (1 / share - 1) s.

    Niceness orders a worker only against others that want the CPU at the same moment; a worker that takes every
    idle moment (the experience stream embedding frame after frame) still takes the cycles the quality stream would
    have had a moment later. A share bounds it by its own measured cost, whatever the machine's speed. The cost is
    CPU time, not wall time: on a machine busy with other programs a job takes longer without costing more, and
    spacing jobs by their wall time would stall the stream for as long as the machine is busy.
    """

    def __init__(self, share: float = 1.0):
        self.share = share
        self._next_start = float("-inf")

    @property
    def share(self) -> float:
        return self._share

    @share.setter
    def share(self, value: float) -> None:
        if not 0.0 < value <= 1.0:
            raise ValueError(f"a CPU share must lie in (0, 1], got {value}")
        self._share = float(value)

    def due(self, now: float) -> bool:
        """Return whether a job may start at ``now`` (s, the clock of ``ran``)."""
        return now >= self._next_start

    def ran(self, ended: float, cpu_seconds: float) -> None:
        """Note a job that ended at ``ended`` (the clock of ``due``) and used ``cpu_seconds`` of CPU."""
        self._next_start = ended + max(0.0, cpu_seconds) * (1.0 / self._share - 1.0)


def regain_priority() -> None:
    """
    Bring every thread of this process back to niceness 0 where the process may (root or CAP_SYS_NICE).

    A background stream asked to stop finishes at once only if it gets the CPU; at nice 19 on a loaded machine
    that can take seconds. Where lowering the niceness is not permitted nothing changes.
    """
    for tid in _thread_ids():
        try:
            if os.getpriority(os.PRIO_PROCESS, tid) > 0:
                os.setpriority(os.PRIO_PROCESS, tid, 0)
        except OSError:
            return  # not permitted (or the thread ended): the plain stop path still applies
    _follow_with_autogroup(0)


def _thread_ids() -> list[int]:
    """Return the ids of this process's threads (Linux keeps a niceness per thread); [0] (this one) without /proc."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def set_niceness(target: int) -> int:
    """
    Raise the niceness of every thread of this process to ``target`` (never lowers it); returns the niceness now.

    The background streams run niced so that, on a machine with few cores, the scheduler gives
    the safety stream the CPU first. Linux keeps a niceness per thread, so the threads already running (DDS's, a
    worker's) are reniced one by one, and the threads they start later inherit it.
    """
    current = os.getpriority(os.PRIO_PROCESS, 0)
    if target > current:
        for tid in _thread_ids():
            try:
                if os.getpriority(os.PRIO_PROCESS, tid) < target:
                    os.setpriority(os.PRIO_PROCESS, tid, target)
            except OSError:  # the thread ended meanwhile
                pass
        current = os.getpriority(os.PRIO_PROCESS, 0)
    _follow_with_autogroup(current)
    return current


def _follow_with_autogroup(niceness: int) -> None:
    """
    Give this process's scheduler autogroup the same niceness, if the process leads its own session.

    With autogroup scheduling (``/proc/sys/kernel/sched_autogroup_enabled``, on by default in most distributions)
    the CPU is shared between sessions first and a process's nice orders it only within its session: a node that
    cadenet_launch starts in a session of its own would compete with the safety node as an equal however niced
    (measured: the experience node at nice 19 took as much of a core as the quality node). Only a session leader
    changes its group, so a node started from a shell never renices the shell.
    """
    try:
        if os.getsid(0) != os.getpid():
            return
        with open("/proc/self/autogroup", "w") as handle:
            handle.write(str(niceness))
    except OSError:  # no autogroup support, or not permitted: plain nice is all there is
        pass
