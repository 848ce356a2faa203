"""
The graph to run, as NodeProcesses: graph.yaml's nodes and the bag player that stands in for the camera.

Each has its command line, parameter layers, namespace and scheduling; core_split divides the cores between the
safety stream and the others.

Nothing here starts a process (cadenet_bringup.supervisor does); the launcher, the demo,
the evaluation and the tests build their graphs from it, and launch/cadenet.launch.py reads the same graph.yaml.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
import pathlib
import subprocess

import yaml

PLAYER = "bag_player"
# the executables that subscribe to the camera
CAMERA_NODES = ("safety_node", "quality_node", "experience_node", "overlay_node", "foxglove_bridge")
# (publisher, subscriber, topic): the camera waits until these are connected (bag_player wait_for_topics)
GRAPH_EDGES = (("safety_node", "tracker_node", "cadenet/safety/detections"),)
PLAYER_REALTIME_PRIORITY = 55  # above the safety node's 50, as a camera driver (where real time is granted)
READY_WAIT_S = 300.0  # an ``after_ready`` node starts at the latest this long after the graph
LOADING_WAIT_S = 30.0  # a restart waits at most this long for another restarted node to finish loading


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
    entries = load_graph(graph_file)
    unknown = sorted((set(params_files) | set(presets)) - {entry["name"] for entry in entries})
    if unknown:
        raise ValueError(f"parameter files for nodes the graph does not have: {', '.join(unknown)}")
    nodes = []
    for entry in entries:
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
