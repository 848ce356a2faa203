"""
cadenet_launch: start the CADENet graph as separate processes (no ``ros2 launch`` needed).

    cadenet_launch                                  # safety, tracker, quality, experience
    cadenet_launch --bag data/dawn_bag --rate 1.0   # ... and replay a bag; stop when it is done
    cadenet_launch --without experience_node -p safety_node:publish_debug_image:=true
    cadenet_launch --namespace /front --bag front_bag       # a second camera's graph, beside the first
    cadenet_launch --bag data/dawn_bag --with overlay_node,foxglove_bridge   # ... and the live views
    cadenet_launch --preset tracker_node=paper --params-file tracker_node=mine.yaml   # layered parameter files

The nodes, their packages and parameter files come from cadenet_bringup/config/graph.yaml, the
same file launch/cadenet.launch.py reads. Parameter files are layered, later ones winning: the node's own
(graph.yaml's), then each ``--preset NODE=NAME`` (the node package's ``config/presets/NAME.yaml``), then each
``--params-file NODE=FILE``, then each ``-p``. Each node's output is prefixed with its name. Ctrl-C
(SIGINT) or SIGTERM is forwarded to every node, and the launcher exits 0 once they have stopped.

Scheduling: a node with ``realtime_priority`` in graph.yaml (the safety node and the tracker: the path to
/cadenet/tracks) starts under SCHED_RR at that priority where the launcher may grant it (root, CAP_SYS_NICE or
RLIMIT_RTPRIO; see cadenet_common.scheduling), so programs outside the graph cannot take its CPU; where it may
not, the launcher says so once and the node runs under the normal scheduler (``--no-realtime`` asks for that).
Round-robin and not FIFO: a DDS thread that busy-waits for another thread of its node must not keep that thread off
the core (cadenet_common.scheduling).

Managed nodes (graph.yaml ``managed: true``: the safety, quality and experience nodes, lifecycle nodes) start with
``autostart:=false``; the launcher configures and activates each (cadenet_bringup.lifecycle_driver), prints each
state it reaches, and treats a refused configure as a configuration error (``--no-lifecycle``: they bring
themselves up).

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

import argparse
import ctypes
from dataclasses import dataclass, field
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import yaml

from cadenet_common.scheduling import enter_realtime, realtime_refusal
from cadenet_common.supervision import EXIT_CONFIGURATION, FIRST_OUTPUT_MARK, READY_MARK

PLAYER = "bag_player"
# the executables that subscribe to the camera
CAMERA_NODES = ("safety_node", "quality_node", "experience_node", "overlay_node", "foxglove_bridge")
# (publisher, subscriber, topic): the camera waits until these are connected (bag_player wait_for_topics)
GRAPH_EDGES = (("safety_node", "tracker_node", "cadenet/safety/detections"),)
PLAYER_REALTIME_PRIORITY = 55  # above the safety node's 50, as a camera driver (where real time is granted)
_PR_SET_PDEATHSIG = 1


def package_share(package: str) -> pathlib.Path:
    from ament_index_python.packages import get_package_share_directory

    return pathlib.Path(get_package_share_directory(package))


def find_executable(package: str, executable: str) -> pathlib.Path:
    """``<prefix>/lib/<package>/<executable>`` on AMENT_PREFIX_PATH, as ``ros2 run`` finds it."""
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = pathlib.Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise FileNotFoundError(f"executable {executable!r} of package {package!r} not found on "
                            f"AMENT_PREFIX_PATH; did you `source ./setup.sh` (after `make setup`)?")


def load_graph(path: pathlib.Path | None = None) -> list[dict]:
    path = path or package_share("cadenet_bringup") / "config" / "graph.yaml"
    nodes = yaml.safe_load(pathlib.Path(path).read_text())["nodes"]
    for node in nodes:
        missing = {"name", "package", "executable"} - set(node)
        if missing:
            raise ValueError(f"{path}: node entry {node} lacks {sorted(missing)}")
    return nodes


@dataclass
class NodeProcess:
    """One node to run: command line pieces and, once started, its process."""

    name: str
    package: str
    executable: str
    params_files: list[pathlib.Path] = field(default_factory=list)  # layered: a later file's values win
    overrides: list[str] = field(default_factory=list)  # "key:=value"
    may_finish: bool = False
    priority: str = "normal"  # "high": the safety stream, which gets cores of its own (see core_split)
    cpus: list[int] | None = None  # CPU affinity set at start; None = inherit
    namespace: str = ""  # e.g. "/front": the node and its relative topics live there
    respawn: bool = False  # start it again when it dies (graph.yaml)
    respawn_delay: float = 1.0  # s before the first restart; doubles after each start that did not last
    required: bool = True  # giving up on it stops the graph
    nice: int = 0  # niceness from the first instruction on (the node's own `nice` parameter comes later)
    realtime_priority: int = 0  # > 0: start under ``realtime_policy`` at this priority (where permitted)
    realtime_policy: str = "rr"
    # may also run on the high-priority nodes' cores where those run real-time (they preempt it there at once)
    borrows_realtime_cores: bool = False
    # starts only once every other node of its graph is ready (the bag player: the first frames find the whole graph
    # listening, however long the models take to load), at most ``READY_WAIT_S`` after them
    after_ready: bool = False
    # a managed (lifecycle) node: with lifecycle driving on (cadenet_launch) it starts with autostart:=false and the
    # launcher configures and activates it (cadenet_bringup.lifecycle_driver)
    managed: bool = False
    driven: bool = False  # its graph's launcher brings it up (set by Graph): it starts with autostart:=false
    refused: str | None = None  # why its lifecycle manager refused it (a transition failed) in this start
    process: subprocess.Popen | None = None
    started_at: float = 0.0
    starts: int = 0
    failed_starts: int = 0  # consecutive starts that ended before ``STABLE_AFTER_S``
    restart_at: float | None = None  # monotonic time of a scheduled restart
    ready_at: float | None = None  # monotonic time its READY_MARK line was read (None: not yet, or not read)
    first_output_at: float | None = None  # monotonic time its FIRST_OUTPUT_MARK line was read
    gave_up: bool = False

    def running_and_read(self) -> bool:
        """Return whether the node runs and its output is read (for its ready and first-output lines)."""
        return self.process is not None and self.process.stdout is not None and self.process.poll() is None

    def awaiting_ready(self) -> bool:
        """Return whether the node runs, its output is read for the ready line, and it has not said it yet."""
        return self.running_and_read() and self.ready_at is None

    def coming_back(self, now: float) -> bool:
        """Return whether the node was (re)started less than ``LOADING_WAIT_S`` ago and has no first output yet."""
        return self.running_and_read() and self.first_output_at is None and now - self.started_at < LOADING_WAIT_S

    @property
    def label(self) -> str:
        """Return the node's name with its namespace, for logs (``front/safety_node``)."""
        return f"{self.namespace.strip('/')}/{self.name}" if self.namespace.strip("/") else self.name

    def command(self) -> list[str]:
        command = [str(find_executable(self.package, self.executable)), "--ros-args",
                   "-r", f"__node:={self.name}"]
        if self.namespace.strip("/"):
            command += ["-r", f"__ns:={normalise_namespace(self.namespace)}"]
        for path in self.params_files:
            if not pathlib.Path(path).is_file():
                raise FileNotFoundError(f"parameter file {path} of {self.name} does not exist "
                                        f"(a new config file needs `make setup` to install it)")
            command += ["--params-file", str(path)]
        for override in self.overrides:
            command += ["-p", override]
        if self.driven:
            command += ["-p", "autostart:=false"]
        return command


def normalise_namespace(namespace: str) -> str:
    """``front`` or ``/front/`` -> ``/front``; ``""`` or ``/`` -> ``/``. Raises ValueError on names ROS rejects."""
    parts = [p for p in namespace.strip().split("/") if p]
    for part in parts:
        if not (part[0].isalpha() or part[0] == "_") or not all(c.isalnum() or c == "_" for c in part):
            raise ValueError(f"namespace {namespace!r}: {part!r} is not a valid ROS name token "
                             f"(letters, digits and _, not starting with a digit)")
    return "/" + "/".join(parts)


STABLE_AFTER_S = 30.0  # a run this long resets the back-off
READY_WAIT_S = 300.0  # an ``after_ready`` node starts at the latest this long after the graph
LOADING_WAIT_S = 30.0  # a restart waits at most this long for another restarted node to finish loading
MAX_FAILED_STARTS = 5
MAX_RESPAWN_DELAY_S = 30.0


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


def core_split(nodes: list[NodeProcess], cores: list[int] | None = None) -> None:
    """
    Give the high-priority nodes (the safety stream) the first half of the cores, the others the rest.

    The high-priority nodes get at least one core, so the background streams can never take the safety
    stream's CPU; niceness alone does not stop multi-threaded inference runtimes from crowding it out.
    With one core, or no high-priority node, nothing is pinned.
    """
    cores = sorted(os.sched_getaffinity(0)) if cores is None else sorted(cores)
    high = [n for n in nodes if n.priority == "high"]
    low = [n for n in nodes if n.priority != "high"]
    if len(cores) < 2 or not high or not low:
        return
    reserved = cores[: (len(cores) + 1) // 2]
    rest = cores[len(reserved):]
    for node in high:
        node.cpus = reserved
    for node in low:
        node.cpus = rest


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


def preset_file(package: str, preset: str) -> pathlib.Path:
    """Return the parameter file of a node's preset (its package's ``config/presets/<preset>.yaml``)."""
    folder = package_share(package) / "config" / "presets"
    path = folder / f"{preset}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []
        has = f"it has: {', '.join(known)}" if known else "it has none"
        raise ValueError(f"{package} has no preset {preset!r} ({has})")
    return path


def graph_nodes(graph_file=None, only=(), without=(), overrides=(), params_files=None,
                namespace: str = "", realtime: bool = True, enable=(), presets=None) -> list[NodeProcess]:
    """
    Return the NodeProcesses of graph.yaml, filtered, with ``-p node:key:=value`` overrides, in ``namespace``.

    Each node's parameter files are layered: graph.yaml's, then its ``presets`` (node name -> preset names), then
    its ``params_files`` (node name -> paths), later ones winning. ``realtime=False`` leaves graph.yaml's
    ``realtime_priority`` out (every node under the normal scheduler). An ``optional`` node (the live views) is in
    only when ``enable`` or ``only`` names it.
    """
    params_files, presets = params_files or {}, presets or {}
    unknown = sorted((set(params_files) | set(presets)) - {entry["name"] for entry in load_graph(graph_file)})
    if unknown:
        raise ValueError(f"parameter files for nodes the graph does not have: {', '.join(unknown)}")
    nodes = []
    for entry in load_graph(graph_file):
        name = entry["name"]
        if (only and name not in only) or name in without:
            continue
        if entry.get("optional") and name not in enable and name not in only:
            continue
        layers = [package_share(entry["package"]) / "config" / entry["params"]] if entry.get("params") else []
        layers += [preset_file(entry["package"], preset) for preset in presets.get(name, [])]
        layers += [pathlib.Path(path) for path in params_files.get(name, [])]
        node_overrides = [o.split(":", 1)[1] for o in overrides if o.split(":", 1)[0] == name]
        nodes.append(NodeProcess(name, entry["package"], entry["executable"], layers, node_overrides,
                                 priority=entry.get("priority", "normal"), namespace=namespace,
                                 respawn=bool(entry.get("respawn", False)),
                                 respawn_delay=float(entry.get("respawn_delay", 1.0)),
                                 required=bool(entry.get("required", True)), nice=int(entry.get("nice", 0)),
                                 realtime_priority=0 if not realtime else int(entry.get("realtime_priority", 0)),
                                 realtime_policy=str(entry.get("realtime_policy", "rr")),
                                 borrows_realtime_cores=bool(entry.get("borrows_realtime_cores", False)),
                                 managed=bool(entry.get("managed", False))))
    return nodes


def node_items(items: list[str], flag: str) -> dict[str, list[str]]:
    """Return ``NODE=VALUE`` command-line items as node -> values, in their order; a ValueError names a bad one."""
    found: dict[str, list[str]] = {}
    for item in items:
        node, sep, value = item.partition("=")
        if not sep or not node or not value:
            raise ValueError(f"{flag} {item!r}: expected NODE=VALUE")
        found.setdefault(node, []).append(value)
    return found


def camera_subscribers(executables) -> int:
    """Return how many of these executables subscribe to the camera (what the bag player waits for), at least 1."""
    return max(1, sum(1 for executable in executables if executable in CAMERA_NODES))


def internal_edges(executables) -> list[str]:
    """Return the topics between the graph's own nodes that the first frame needs connected (the path to the tracks)."""
    running = set(executables)
    return [topic for source, sink, topic in GRAPH_EDGES if source in running and sink in running]


def player_node(bag: str, rate: float = 1.0, wait_for_subscribers: int = 1, overrides=(),
                namespace: str = "", wait_for_topics=()) -> NodeProcess:
    params = package_share("cadenet_bag") / "config" / "player.yaml"
    # the camera's stand-in runs where a camera driver runs, above the safety node (docs/integration.md):
    # delayed behind the background streams' model loads it published frames in bursts, and the camera
    # topic's depth of 1 then lost one before the safety node took it
    return NodeProcess(PLAYER, "cadenet_bag", "bag_player", [params],
                       [f"bag:={bag}", f"rate:={rate}", f"wait_for_subscribers:={wait_for_subscribers}",
                        *([f"wait_for_topics:=[{','.join(wait_for_topics)}]"] if wait_for_topics else []),
                        "wait_timeout:=300.0", *overrides], may_finish=True, namespace=namespace,
                       realtime_priority=PLAYER_REALTIME_PRIORITY, after_ready=True)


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cadenet_launch", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graph", type=pathlib.Path, help="graph YAML (default: cadenet_bringup's)")
    parser.add_argument("--only", default="", help="comma-separated node names to start")
    parser.add_argument("--without", default="", help="comma-separated node names to leave out")
    parser.add_argument("--with", dest="enable", default="",
                        help="comma-separated optional nodes to start too (overlay_node, foxglove_bridge)")
    parser.add_argument("--bag", help="also replay this rosbag2; stop when it is done")
    parser.add_argument("--rate", type=float, default=1.0, help="bag playback speed factor")
    parser.add_argument("--drain", type=float, default=3.0, help="s to let nodes finish after the bag")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="parameter override for one node, e.g. safety_node:confidence:=0.3")
    parser.add_argument("--preset", action="append", default=[], metavar="NODE=NAME",
                        help="layer the node's preset NAME over its parameter file, e.g. tracker_node=paper "
                             "(its package's config/presets/NAME.yaml)")
    parser.add_argument("--params-file", action="append", default=[], metavar="NODE=FILE",
                        help="layer FILE over the node's parameter file and presets (its values win)")
    parser.add_argument("--namespace", default="", help="run every node (and the bag player) in this namespace, "
                        "e.g. /front: topics resolve to /front/camera/image_raw, /front/cadenet/tracks, ...")
    parser.add_argument("--log-dir", type=pathlib.Path, help="also write each node's output to DIR/<node>.log")
    parser.add_argument("--no-respawn", action="store_true",
                        help="never restart a node that dies (graph.yaml 'respawn'); a required one stops the graph")
    parser.add_argument("--no-realtime", action="store_true",
                        help="run every node under the normal scheduler (graph.yaml 'realtime_priority' ignored)")
    parser.add_argument("--no-lifecycle", action="store_true",
                        help="let the managed nodes bring themselves up (autostart) instead of configuring and "
                             "activating them through their lifecycle services")
    parser.add_argument("--no-core-split", action="store_true",
                        help="do not give the safety stream cores of its own (see graph.yaml 'priority')")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    split = lambda text: [t for t in text.split(",") if t]  # noqa: E731
    try:
        namespace = normalise_namespace(args.namespace)
        nodes = graph_nodes(args.graph, split(args.only), split(args.without), args.param,
                            node_items(args.params_file, "--params-file"), namespace,
                            realtime=not args.no_realtime, enable=split(args.enable),
                            presets=node_items(args.preset, "--preset"))
        if args.bag:
            cameras = camera_subscribers(n.executable for n in nodes)
            player_overrides = [o.split(":", 1)[1] for o in args.param if o.split(":", 1)[0] == PLAYER]
            nodes.append(player_node(args.bag, args.rate, cameras, player_overrides, namespace,
                                     internal_edges(n.executable for n in nodes)))
            if args.no_realtime:
                nodes[-1].realtime_priority = 0
        for node in nodes:
            node.command()  # fail early, with the reason, if an executable is missing
    except (FileNotFoundError, ValueError, KeyError) as error:
        print(f"cadenet_launch: {error}", file=sys.stderr)
        return 2
    if not args.no_core_split:
        core_split(nodes)
    print("[cadenet_launch] starting " + ", ".join(n.label + (f" (cpus {n.cpus})" if n.cpus else "") for n in nodes),
          flush=True)
    graph = Graph(nodes, log_dir=args.log_dir, drive_lifecycle=not args.no_lifecycle).start()
    return run_graph(graph, drain=args.drain, respawn=not args.no_respawn)


if __name__ == "__main__":
    sys.exit(main())
