"""
Other programs on the car's computer, as a benchmark or a test needs them: one busy process per core.

Each busy process runs in a session of its own, as another program would: with the kernel's autogroup
scheduling (on by default) its niceness then orders it only within that session, so even a nice-19 program
competes with each of the graph's nodes as an equal. That is the case the graph must hold in.
"""
from __future__ import annotations

from contextlib import contextmanager
import os
import subprocess
import sys

BUSY_LOOP = "while True:\n    pass\n"


def start_busy_processes(count: int | None = None, nice: int = 0) -> list[subprocess.Popen]:
    """Start ``count`` (default: one per usable core) busy processes at niceness ``nice``, each its own session."""
    count = len(os.sched_getaffinity(0)) if count is None else count
    if not 0 <= nice <= 19:
        raise ValueError(f"nice {nice}: a busy process takes 0 (normal) to 19 (lowest)")

    def lower_priority():
        os.nice(nice)

    return [subprocess.Popen([sys.executable, "-c", BUSY_LOOP], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                             preexec_fn=lower_priority) for _ in range(count)]


def stop_busy_processes(processes: list[subprocess.Popen]) -> None:
    for process in processes:
        if process.poll() is None:
            process.kill()
    for process in processes:
        process.wait(timeout=10)


def restarted_output(sequences: list[int], before: int, arrivals: list[float] | None = None,
                     earliest_restart: float | None = None) -> int | None:
    """
    Return the index of a restarted node's first output in its outputs' ``frame_sequence`` values, None before it.

    ``before``: how many outputs had arrived when the node was killed. A node counts its frames from 0, so an
    output after the kill that counts below the last one before it is the restarted process's. That alone misses
    a restarted node whose first output counts as high (it dropped frames while it loaded, or the killed one had
    answered few): so with ``arrivals`` (each output's time.monotonic() at arrival) an output arriving at or after
    ``earliest_restart`` (the kill plus the respawn delay: no earlier can a new process exist) is its too. An
    output the killed process had already sent, arriving just after the kill, is not mistaken for it.
    """
    if (arrivals is None) != (earliest_restart is None):
        raise ValueError("arrivals and earliest_restart go together")
    last = sequences[before - 1] if before > 0 else None
    for index in range(before, len(sequences)):
        if last is None or sequences[index] < last:
            return index
        if arrivals is not None and arrivals[index] >= earliest_restart:
            return index
    return None


def respawn_delay(name: str) -> float:
    """Return graph.yaml's ``respawn_delay`` of node ``name``: the first restart comes no sooner after a death."""
    from cadenet_bringup.graph_spec import load_graph

    for entry in load_graph():
        if entry["name"] == name:
            return float(entry.get("respawn_delay", 1.0))
    raise KeyError(f"graph.yaml has no node {name!r}")


@contextmanager
def busy_load(count: int | None = None, nice: int = 0):
    """Run the ``with`` block beside one busy process per core (or ``count``) at niceness ``nice``."""
    processes = start_busy_processes(count, nice)
    try:
        yield processes
    finally:
        stop_busy_processes(processes)


def launched_processes(launcher_pid: int, executable: str) -> list:
    """Return the live processes running ``executable`` (a node's name) below the launcher ``launcher_pid``."""
    import psutil

    found = []
    for process in psutil.Process(launcher_pid).children(recursive=True):
        try:
            if any(part.endswith(f"/{executable}") for part in process.cmdline()):
                found.append(process)
        except psutil.Error:  # exited (or a zombie) meanwhile
            pass
    return found
