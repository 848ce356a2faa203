"""
Run a graph of NodeProcesses (cadenet_bringup.graph_spec) and supervise it.

Graph starts the nodes, drives the managed nodes' lifecycle, forwards signals and stops them; run_graph notices
deaths and restarts them.

Supervision, as ROS 2 launch's ``respawn``: a node that dies is reported (its exit status, or the signal that killed
it) and, where graph.yaml says ``respawn: true``, started again after ``respawn_delay`` s (a background node whose
restart falls due while a restarted background node listed before it in graph.yaml is not yet back, from its start
to its first output, waits for it, at most ``LOADING_WAIT_S``: the quality stream comes back first, without the
experience stream's model load on its CPU), the delay doubling after each start that did not last ``stable_after`` s
(at most 30 s). The safety stream and the tracker never wait for it: they are separate processes and keep running
while a background stream restarts. After ``max_failed_starts`` starts in a row that did not last, the launcher
gives up on the node: a ``required`` node (the safety node, the tracker) then stops the graph with a non-zero status
(the node's own, or 128 + the signal number); any other node is left down and the graph runs on without it. The bag
player is the one node that may finish: then the graph drains for ``--drain`` seconds and stops (exit 0, or the
status of a required node that failed meanwhile).
"""
from __future__ import annotations

import ctypes
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

from cadenet_bringup.graph_spec import NodeProcess, normalise_namespace, READY_WAIT_S
from cadenet_common.scheduling import enter_realtime, realtime_refusal
from cadenet_common.supervision import EXIT_CONFIGURATION, FIRST_OUTPUT_MARK, READY_MARK

STABLE_AFTER_S = 30.0  # a run this long resets the back-off
MAX_FAILED_STARTS = 5
MAX_RESPAWN_DELAY_S = 30.0
_PR_SET_PDEATHSIG = 1


def exit_description(returncode: int) -> str:
    """Describe a child's exit: ``exit 1``, or ``killed by SIGKILL`` for a negative (signal) status."""
    if returncode is not None and returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit {returncode}"


def conventional_status(returncode: int) -> int:
    """Return the shell's status for a child's exit: the code itself, or 128 + N for a death by signal N."""
    if returncode is None or returncode == 0:
        return 1
    return 128 - returncode if returncode < 0 else returncode


def _die_with_parent() -> None:
    # Children get SIGTERM if the launcher itself is killed, so no node is left orphaned.
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class Graph:
    """Runs NodeProcesses, forwards signals, notices deaths. Usable as a library (demo, tests)."""

    def __init__(self, nodes: list[NodeProcess], env: dict | None = None, prefix_output: bool = True,
                 log_dir: pathlib.Path | None = None, drive_lifecycle: bool = False):
        self.nodes = nodes
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault("PYTHONUNBUFFERED", "1")
        self.prefix_output = prefix_output
        self.log_dir = log_dir
        self._threads = []
        self.realtime_refused: str | None = None  # why real-time scheduling was not granted, if it was asked for
        # the managed nodes the launcher brings up itself (a node given autostart by the user brings itself up)
        for node in nodes:
            chosen = any(o.startswith("autostart:=") for o in node.overrides)  # the user's word wins
            node.driven = drive_lifecycle and node.managed and not chosen
        self.driver = None

    def start(self) -> "Graph":
        """Start every node, except the ``after_ready`` ones while others load (``start_when_ready`` does)."""
        self.check_realtime()
        if any(n.driven for n in self.nodes) and self.driver is None:
            from cadenet_bringup.lifecycle_driver import LifecycleDriver

            self.driver = LifecycleDriver(self.env)
        alone = all(n.after_ready for n in self.nodes)
        for node in self.nodes:
            if alone or not node.after_ready:
                self.start_node(node)
        return self

    def start_when_ready(self, now: float) -> None:
        """Start the waiting ``after_ready`` nodes once every other node said it is ready (or exited)."""
        waiting = [n for n in self.nodes if n.after_ready and n.process is None]
        if not waiting:
            return
        others = [n for n in self.nodes if not n.after_ready and n.process is not None]
        loading = [n for n in others if n.awaiting_ready()]
        first_start = min((n.started_at for n in others), default=now)
        if loading and now - first_start < READY_WAIT_S:
            return
        if loading:
            print(f"[cadenet_launch] {', '.join(n.label for n in loading)} not ready after {READY_WAIT_S:.0f} s; "
                  f"starting {', '.join(n.label for n in waiting)} anyway", flush=True)
        for node in waiting:
            self.start_node(node)

    def check_realtime(self) -> None:
        """Say once which nodes run under a real-time policy, or why none can; drop the request where refused."""
        wanted = [n for n in self.nodes if n.realtime_priority > 0]
        if not wanted:
            return
        refusal = realtime_refusal(wanted[0].realtime_policy, max(n.realtime_priority for n in wanted))
        if refusal is None:
            print("[cadenet_launch] real-time scheduling: " + ", ".join(
                f"{n.label} {n.realtime_policy.upper()} {n.realtime_priority}" for n in wanted), flush=True)
            self.lend_realtime_cores()
            return
        self.realtime_refused = refusal
        print(f"[cadenet_launch] real-time scheduling unavailable, {', '.join(n.label for n in wanted)} "
              f"run under the normal scheduler: {refusal}", flush=True)
        for node in wanted:
            node.realtime_priority = 0

    def lend_realtime_cores(self) -> None:
        """
        Let ``borrows_realtime_cores`` nodes onto the cores of the high-priority nodes that run real-time.

        There the real-time node preempts them the moment it has work, so they get only its idle time (at 10 fps the
        safety stream leaves most of its core idle). Only where every high-priority node with cores of its own runs
        real-time: under the normal scheduler a borrower would share that core with the safety stream.
        """
        high = [n for n in self.nodes if n.priority == "high" and n.cpus]
        if not high or any(n.realtime_priority <= 0 for n in high):
            return
        lent = sorted({cpu for n in high for cpu in n.cpus})
        for node in self.nodes:
            if node.borrows_realtime_cores and node.cpus:
                node.cpus = sorted(set(node.cpus) | set(lent))
                print(f"[cadenet_launch] {node.label} may also run on cpus {lent} in the real-time nodes' idle time",
                      flush=True)

    def start_node(self, node: NodeProcess) -> None:
        log = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log = open(self.log_dir / f"{node.label.replace('/', '.')}.log", "a" if node.starts else "w")
            if node.starts:
                log.write(f"----- restart #{node.starts} of {node.label}\n")
        node.starts += 1
        node.started_at = time.monotonic()
        node.restart_at = None
        node.ready_at = node.first_output_at = None
        node.refused = None
        node.process = subprocess.Popen(
            node.command(), env=self.env, stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE if (self.prefix_output or log) else None,
            stderr=subprocess.STDOUT if (self.prefix_output or log) else None,
            start_new_session=True, preexec_fn=self._preexec(node), text=True, bufsize=1)
        if node.process.stdout is not None:
            thread = threading.Thread(target=self._pump, args=(node, log), daemon=True)
            thread.start()
            self._threads.append(thread)
        if self.driver is not None and node.driven:
            self._bring_up(node)

    def _bring_up(self, node: NodeProcess) -> None:
        """Configure and activate a managed node through its lifecycle services (the driver's thread does)."""
        namespace = normalise_namespace(node.namespace)
        path = f"{'' if namespace == '/' else namespace}/{node.name}"
        process = node.process

        def active() -> None:
            if node.process is process and node.ready_at is None:
                node.ready_at = time.monotonic()

        def refused(reason: str) -> None:
            if node.process is not process:
                return
            node.refused = reason
            print(f"[cadenet_launch] {node.label}: {reason}; stopping it", flush=True)
            try:
                process.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass

        self.driver.watch(path, node.label)
        self.driver.bring_up(path, lambda: process.poll() is None, active, refused)

    @staticmethod
    def _preexec(node: NodeProcess):
        def prepare():
            _die_with_parent()
            if node.cpus:
                os.sched_setaffinity(0, node.cpus)
            if node.realtime_priority > 0:  # granted (Graph.check_realtime); the node reports what it got
                try:
                    enter_realtime(node.realtime_policy, node.realtime_priority)
                except OSError:
                    pass
            if node.nice > 0:
                os.nice(node.nice)  # a restarting background node's imports must not crowd the others
        return prepare

    def _pump(self, node: NodeProcess, log) -> None:
        for line in node.process.stdout:
            ready = f"]: {READY_MARK} " in line
            if ready and node.ready_at is None:
                node.ready_at = time.monotonic()
            if ready and node.starts > 1:  # a restarted node is up: say how long it took
                print(f"[cadenet_launch] {node.label} is up again (restart #{node.starts - 1}): "
                      f"{line.split(READY_MARK, 1)[1].strip()}", flush=True)
            if node.first_output_at is None and f"]: {FIRST_OUTPUT_MARK} " in line:
                node.first_output_at = time.monotonic()
                if node.starts > 1:
                    print(f"[cadenet_launch] {node.label} is back (restart #{node.starts - 1}): first output "
                          f"{line.split(FIRST_OUTPUT_MARK, 1)[1].strip()}", flush=True)
            if log is not None:
                log.write(line)
                log.flush()
            if self.prefix_output:
                sys.stdout.write(f"[{node.label}] {line}")
                sys.stdout.flush()
        if log is not None:
            log.close()

    def poll(self) -> NodeProcess | None:
        """Return the first node that has exited, or None."""
        for node in self.nodes:
            if node.process is not None and node.process.poll() is not None:
                return node
        return None

    def running(self) -> list[NodeProcess]:
        return [n for n in self.nodes if n.process is not None and n.process.poll() is None]

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """SIGINT to every node, then SIGTERM, then SIGKILL; returns the exit codes."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            alive = self.running()
            if not alive:
                break
            for node in alive:
                try:
                    node.process.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while self.running() and time.monotonic() < deadline:
                time.sleep(0.05)
        for thread in self._threads:
            thread.join(timeout=2.0)
        if self.driver is not None:
            self.driver.close()
            self.driver = None
        return {n.name: n.process.returncode for n in self.nodes if n.process is not None}


def _on_death(node: NodeProcess, now: float, respawn: bool) -> str | None:
    """Handle one unexpected death: schedule the restart, or give up; return a reason to stop the graph."""
    rc = node.process.returncode
    lasted = now - node.started_at
    node.failed_starts = 0 if lasted >= STABLE_AFTER_S else node.failed_starts + 1
    what = f"[cadenet_launch] {node.label} died ({exit_description(rc)}) after {lasted:.1f} s"
    if rc == EXIT_CONFIGURATION or node.refused:  # bad parameters or weights: a restart would fail the same way
        why = node.refused or f"exit {rc}"
        what = f"[cadenet_launch] {node.label} could not start as configured ({why}; see its log)"
        respawn = False
    if respawn and node.respawn and node.failed_starts < MAX_FAILED_STARTS:
        delay = min(MAX_RESPAWN_DELAY_S, node.respawn_delay * 2 ** max(0, node.failed_starts - 1))
        node.restart_at = now + delay
        print(f"{what}; restarting in {delay:.1f} s (restart #{node.starts})", flush=True)
        return None
    node.gave_up = True
    if node.respawn and respawn:
        what += f"; giving up after {node.failed_starts} failed starts in a row"
    if node.required:
        print(f"{what}; it is required: stopping the graph", flush=True)
        return f"{node.label} {exit_description(rc)}"
    print(f"{what}; the graph runs on without it", flush=True)
    return None


def _waits_for_another_restart(graph: Graph, node: NodeProcess, now: float) -> bool:
    """
    Return whether a background node's restart must wait: a restarted background node before it is not yet back.

    graph.yaml's order is the order of restarts (the quality stream before the experience stream): a node waits for
    the ones listed before it, from their start to their first output (at most ``LOADING_WAIT_S``), never for
    those after it, so the experience stream's slow load never holds the quality stream back.
    """
    if node.required or node not in graph.nodes:
        return False  # the safety stream and the tracker never wait
    before = graph.nodes[:graph.nodes.index(node)]
    return any(not other.required and other.starts > 1 and other.coming_back(now) for other in before)


def run_graph(graph: Graph, drain: float = 3.0, on_tick=None, respawn: bool = True) -> int:
    """
    Supervise the graph until Ctrl-C / SIGTERM (0), the player finishing (0), or a required node lost.

    Dead nodes are restarted per their respawn settings (see the module doc); the returned status of
    a lost required node is its own exit code, or 128 + the signal that killed it.
    """
    stop_requested = threading.Event()

    def request_stop(signum, _frame):
        print(f"[cadenet_launch] {signal.Signals(signum).name}: stopping the graph", flush=True)
        stop_requested.set()

    previous = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    failure = None  # (reason, status) of the required node that was lost
    finished_at = None
    try:
        while not stop_requested.is_set():
            if on_tick is not None:
                on_tick()
            now = time.monotonic()
            graph.start_when_ready(now)
            for node in graph.nodes:
                if node.process is None or node.gave_up:
                    continue
                if node.restart_at is not None:
                    if now >= node.restart_at and not _waits_for_another_restart(graph, node, now):
                        print(f"[cadenet_launch] restarting {node.label}", flush=True)
                        graph.start_node(node)
                    continue
                rc = node.process.poll()
                if rc is None:
                    continue
                if node.may_finish and rc == 0:
                    if finished_at is None:
                        print(f"[cadenet_launch] {node.label} finished; draining {drain:.1f} s", flush=True)
                        finished_at = now
                    continue
                reason = _on_death(node, now, respawn)
                if reason is not None and failure is None:
                    failure = (reason, EXIT_CONFIGURATION if node.refused else conventional_status(rc))
            if failure is not None or (finished_at is not None and now - finished_at >= drain):
                break
            time.sleep(0.1)
    finally:
        codes = graph.stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
    unclean = {name: rc for name, rc in codes.items() if rc not in (0, None)}
    if unclean:
        print(f"[cadenet_launch] exit codes: {codes}", flush=True)
    if failure is not None:
        print(f"[cadenet_launch] stopped: {failure[0]}", flush=True)
        return failure[1]
    return 0
