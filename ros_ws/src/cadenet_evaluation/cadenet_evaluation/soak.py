"""
cadenet_soak: the whole graph on the DAWN bag in a loop for a long time, with faults injected at random.

    cadenet_soak                                   # 30 minutes, a fault every 120 s on average
    cadenet_soak --minutes 2 --fault-interval 6    # the short version the test suite runs
    make soak SOAK_MINUTES=10

The four nodes run under the launcher's supervision (``cadenet_bringup.supervisor.run_graph``: killed
background streams are respawned), the bag player beside them, looping the bag at the camera's rate
(``--rate`` 1.0). After the graph is up, faults come at exponentially distributed intervals (mean
``--fault-interval`` s, ``--seed``), their kinds in shuffled cycles so that each kind comes once per
cycle:

- ``kill_quality``, ``kill_experience``: SIGKILL to the node; the launcher restarts it. It is back
  when its new process publishes its first /diagnostics (goal: within ``--back-within`` s).
- ``player_stop``: the player is stopped (SIGINT) for ``--player-pause`` s and started again; the
  safety node must answer again after it.
- ``bad_frames``: a burst of malformed sensor_msgs/Image on the camera topic from the soak's own
  publisher (a step shorter than a row, truncated data, an unknown encoding); the nodes count them
  (``errors.bad_image``) and stay up.
- ``disk_full``: the scene database (SED) lives on a small tmpfs of its own, which is filled with a
  file for ``--disk-full-seconds`` s (up to three times as long, until an append has failed) and then
  freed; the experience node's appends fail meanwhile
  (``errors.sed_write``) and no committed row may be lost. Mounting a tmpfs needs root or
  CAP_SYS_ADMIN; without them the SED lives in an ordinary folder and the disk is "full" for the
  experience node alone: its file-size limit (RLIMIT_FSIZE, set with prlimit) is 0 meanwhile, so every
  SQLite write fails (EFBIG; Python ignores SIGXFSZ).

What the report measures (printed as a table, and results/soak/soak.json + soak.png):

- safety frames answered: safety DetectionArrays received whose stamp is one of the bag's frame
  stamps, over the camera frames the player published (each player run's own count, from its
  "played" log line, else its last diagnostics). The seconds the player is deliberately stopped
  publish no frames, so they count neither way. Goal >= 99 %. Beside it, the longest gap between
  two safety answers, but for the gaps that span a player stop (until the first answer after it).
- memory growth per node: RSS (psutil, the node's process and its children) sampled every
  ``--sample-period`` s, per incarnation (a restarted node is a new one); the samples before an
  incarnation's first /diagnostics (it is up) and the ``--warmup`` s after it are left out;
  growth = median of the last third of the remaining samples minus median of the first third (a
  robust late-minus-early difference; the Theil-Sen slope is reported beside it). An incarnation
  with fewer than 6 samples after its warm-up is not measured. A node's growth is its largest over
  its measured incarnations. Goal < 50 MB.
- restarts: the launcher's starts per node minus one, split into those the soak caused and the
  others (unplanned: a node that died by itself, e.g. on bad frames). Goal: no unplanned restart,
  and every killed node back.
- scene-database rows lost: every row id the soak ever saw committed (read-only sqlite3 reads every
  ``--sample-period`` s, the seeded rows included) must still be in the file at the end; and the
  rows the experience node reported appended (``feedback_appended``, summed over its incarnations)
  must not exceed the feedback rows the file gained. lost = the larger of the two shortfalls, less
  the rows the node evicted by its cap (``sed_evicted``). Goal 0.
- errors by kind: each node's ``errors.<kind>`` diagnostics, the last value of each incarnation,
  summed over the incarnations (the last second before a SIGKILL is not reported by the node).

The exit status is 1 when a goal is missed, 0 otherwise (also when DAWN or the model is absent:
then nothing runs and the reason is printed).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import errno
import io
import math
import pathlib
import random
import re
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

CAMERA_TOPIC = "/camera/image_raw"
FAULT_KINDS = ("kill_quality", "kill_experience", "player_stop", "bad_frames", "disk_full")
KILLED_NODE = {"kill_quality": "quality_node", "kill_experience": "experience_node"}
BAD_FRAME_KINDS = ("short_step", "truncated", "unknown_encoding")
ANSWERED_GOAL = 0.99
ROWS_LOST_GOAL = 0
MEMORY_GROWTH_GOAL_MB = 50.0
MIN_MEMORY_SAMPLES = 6
TMPFS_SIZE = "64m"
GRAPH_OVERRIDES = ("quality_node:quality_model:=yolo11n", "quality_node:allow_download:=false",
                   "experience_node:clip_enabled:=false")
PLAYED_LINE = re.compile(r"played \{[^}]*'" + re.escape(CAMERA_TOPIC) + r"': (\d+)")


class SoakOver(Exception):
    """Raised from run_graph's tick when the soak has run its time: run_graph then stops the graph."""


@dataclass
class Fault:
    kind: str
    at: float                  # s since the soak's start
    ended: float | None = None
    details: dict = field(default_factory=dict)


def growth_of(times: np.ndarray, rss_mb: np.ndarray, warm_from: float) -> dict | None:
    """Return the late-minus-early median growth (MB) and Theil-Sen slope (MB/min) of samples after ``warm_from``."""
    keep = times >= warm_from
    t, rss = times[keep], rss_mb[keep]
    if len(t) < MIN_MEMORY_SAMPLES:
        return None
    third = len(t) // 3
    growth = float(np.median(rss[-third:]) - np.median(rss[:third]))
    i, j = np.triu_indices(len(t), 1)
    slopes = (rss[j] - rss[i]) / np.maximum(t[j] - t[i], 1e-9)
    return {"growth_mb": round(growth, 2), "slope_mb_per_min": round(float(np.median(slopes)) * 60.0, 3),
            "samples": int(len(t)), "span_s": round(float(t[-1] - t[0]), 1),
            "rss_first_mb": round(float(rss[0]), 1), "rss_last_mb": round(float(rss[-1]), 1)}


def rows_lost(initial_ids: set, observed_ids: set, final_ids: set, feedback_gained: int,
              appended_reported: int, evicted: int) -> dict:
    """Count the rows committed to the SED that are not in it at the end (see the module doc)."""
    missing = sorted((initial_ids | observed_ids) - final_ids)
    lost_observed = max(0, len(missing) - evicted)
    lost_reported = max(0, appended_reported - feedback_gained - evicted)
    return {"rows_lost": max(lost_observed, lost_reported), "missing_ids": missing[:20],
            "missing_observed": len(missing), "appended_reported": appended_reported,
            "feedback_rows_gained": feedback_gained, "evicted": evicted}


def longest_gap(arrivals, pauses) -> float | None:
    """Return the longest time between two arrivals, leaving out the gaps that overlap a (start, end) pause."""
    arrivals = sorted(arrivals)
    gaps = [later - earlier for earlier, later in zip(arrivals, arrivals[1:])
            if not any(start < later and end > earlier for start, end in pauses)]
    return round(max(gaps), 2) if gaps else None


def bad_image(kind: str, index: int):
    """Return a malformed sensor_msgs/Image of ``kind``, stamped far outside the bag's time (1 s + index ns)."""
    from sensor_msgs.msg import Image

    width, height = 64, 48
    msg = Image(height=height, width=width, encoding="bgr8", step=width * 3)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1, index
    msg.header.frame_id = "camera"
    if kind == "short_step":
        msg.step = width * 3 - 7
        msg.data = bytes(msg.step * height)
    elif kind == "truncated":
        msg.data = bytes(width * 3 * height // 2)
    else:
        msg.encoding = "soak_unknown_encoding"
        msg.data = bytes(width * 3 * height)
    return msg


def sed_rows(path: pathlib.Path) -> dict[int, str] | None:
    """Row id -> origin of the SED's committed rows (read-only; None when the read failed)."""
    try:
        connection = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=2.0)
        try:
            return dict(connection.execute("SELECT id, origin FROM scenes").fetchall())
        finally:
            connection.close()
    except sqlite3.Error:
        return None


def sed_integrity(path: pathlib.Path) -> str:
    connection = sqlite3.connect(str(path), timeout=5.0)
    try:
        return str(connection.execute("PRAGMA integrity_check").fetchone()[0])
    finally:
        connection.close()


class FullDisk:
    """Where the SED lives and how it is made full: its own tmpfs, or RLIMIT_FSIZE where mounting is refused."""

    def __init__(self, method: str, root: pathlib.Path):
        self.mount_point = None
        self.filler = None
        self.limited_pid = None
        self.note = ""
        if method in ("auto", "tmpfs"):
            mount_point = pathlib.Path(tempfile.mkdtemp(prefix="cadenet_soak_sed_"))
            mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={TMPFS_SIZE}", "tmpfs", str(mount_point)],
                                     capture_output=True, text=True)
            if mounted.returncode == 0:
                self.method, self.mount_point, self.folder = "tmpfs", mount_point, mount_point
                self.note = f"SED on a {TMPFS_SIZE} tmpfs at {mount_point}, filled by a file during disk_full"
                return
            mount_point.rmdir()
            reason = (mounted.stderr or mounted.stdout).strip() or f"mount exit {mounted.returncode}"
            self.note = f"no tmpfs (mount refused: {reason}; needs root or CAP_SYS_ADMIN)"
            if method == "tmpfs":
                raise PermissionError(self.note)
        self.folder = root / "sed"
        self.folder.mkdir(parents=True, exist_ok=True)
        if method == "off":
            self.method, self.note = "off", "disk_full skipped (--disk-full off)"
        else:
            self.method = "rlimit"
            self.note = (f"{self.note + ': ' if self.note else ''}SED in {self.folder}; disk_full sets the experience "
                         f"node's RLIMIT_FSIZE to 0 instead, so its SQLite writes fail")

    def fill(self, experience_pid: int | None) -> int:
        """Make the SED's writes fail; returns the bytes written to fill the tmpfs (0 for the rlimit method)."""
        if self.method == "tmpfs":
            self.filler = self.mount_point / "filler"
            written = 0
            with open(self.filler, "wb", buffering=0) as out:
                for chunk in (1 << 20, 1 << 12):  # MiB chunks, then the last pages
                    try:
                        while True:
                            written += out.write(bytes(chunk))
                    except OSError as error:
                        if error.errno != errno.ENOSPC:
                            raise
            return written
        if self.method == "rlimit" and experience_pid is not None:
            import psutil

            process = psutil.Process(experience_pid)
            process.rlimit(psutil.RLIMIT_FSIZE, (0, process.rlimit(psutil.RLIMIT_FSIZE)[1]))
            self.limited_pid = experience_pid
        return 0

    def free(self) -> None:
        if self.filler is not None:
            self.filler.unlink(missing_ok=True)
            self.filler = None
        if self.limited_pid is not None:
            import psutil

            try:
                process = psutil.Process(self.limited_pid)
                hard = process.rlimit(psutil.RLIMIT_FSIZE)[1]
                process.rlimit(psutil.RLIMIT_FSIZE, (hard if hard != 0 else resource.RLIM_INFINITY, hard))
            except psutil.Error:  # killed meanwhile: its successor never had the limit
                pass
            self.limited_pid = None

    def close(self) -> None:
        self.free()
        if self.mount_point is not None:
            if subprocess.run(["umount", str(self.mount_point)], capture_output=True).returncode != 0:
                subprocess.run(["umount", "-l", str(self.mount_point)], capture_output=True)
            try:
                self.mount_point.rmdir()
            except OSError:
                pass
            self.mount_point = None


class LauncherLines(io.TextIOBase):
    """Stands in for sys.stdout while the graph runs: keeps the launcher's lines and shows them above tqdm's bar."""

    def __init__(self, show):
        self.lines: list[str] = []
        self._partial = ""
        self._lock = threading.Lock()
        self._show = show

    def write(self, text: str) -> int:
        with self._lock:
            self._partial += text
            *complete, self._partial = self._partial.split("\n")
            for line in complete:
                self.lines.append(line)
                self._show(line)
        return len(text)

    def flush(self) -> None:
        pass


class Soak:
    """The state of one soak: the graph, the probe, the fault schedule and everything sampled."""

    def __init__(self, args, bag: pathlib.Path, sed: pathlib.Path, disk: FullDisk, bag_stamps: set):
        from cadenet_bringup.graph_spec import camera_subscribers, core_split, graph_nodes, player_node
        from cadenet_bringup.supervisor import Graph

        self.args, self.sed, self.disk, self.bag_stamps = args, sed, disk, bag_stamps
        self.rng = random.Random(args.seed)
        self.nodes = graph_nodes(overrides=[*GRAPH_OVERRIDES, f"experience_node:sed_path:={sed}"])
        cameras = camera_subscribers(n.executable for n in self.nodes)
        self.player = player_node(str(bag), args.rate, cameras, ["loop:=true"])
        core_split([*self.nodes, self.player])
        self.by_name = {n.name: n for n in [*self.nodes, self.player]}
        log_dir = args.results / "logs"
        self.graph = Graph(self.nodes, prefix_output=False, log_dir=log_dir)
        self.player_graph = Graph([self.player], prefix_output=False, log_dir=log_dir)
        self.log_dir = log_dir
        self.started = time.monotonic()
        self.ready_at = None        # monotonic time the graph was up: the soak's clock starts there
        self.faults: list[Fault] = []
        self.episode: Fault | None = None
        self.next_fault_at = None
        self.cycle: list[str] = []
        self.pending_back: dict[str, Fault] = {}  # node -> the kill it has not come back from yet
        self.kills = dict.fromkeys(KILLED_NODE.values(), 0)
        self.player_stops = 0
        self.player_stopped: list[list[float]] = []  # [stopped, safety answering again] (monotonic) per stop
        self.rss: dict[tuple[str, int], list[tuple[float, float]]] = {}
        self.diagnostics: dict[tuple[str, int], dict] = {}   # (node, start) -> its last values
        self.ready: dict[tuple[str, int], float] = {}        # (node, start) -> graph time of its first status
        self.observed_ids: set[int] = set()
        self.next_sample = 0.0
        self.bad_frames_sent = 0
        self.ending_since = None
        self.publisher = None
        self.probe = None
        self.say = print

    # -- the clock -----------------------------------------------------------------------------
    def soak_time(self, now: float | None = None) -> float:
        return ((now or time.monotonic()) - self.ready_at) if self.ready_at is not None else 0.0

    def graph_time(self, now: float | None = None) -> float:
        return (now or time.monotonic()) - self.started

    # -- sampling ------------------------------------------------------------------------------
    def take_diagnostics(self) -> None:
        """File each status the probe received since the last tick under its node's current incarnation."""
        with self.probe.lock:
            queued, self.probe.queue = self.probe.queue, []
        for name, values in queued:
            node = self.by_name.get(name.removeprefix("cadenet: "))
            if node is None:
                continue
            key = (node.name, node.starts)
            self.diagnostics[key] = values
            self.ready.setdefault(key, self.graph_time())
            pending = self.pending_back.get(node.name)
            if pending is not None and node.starts > pending.details["starts_before"]:
                pending.details["back_after_s"] = round(time.monotonic() - pending.details["killed_monotonic"], 1)
                del self.pending_back[node.name]

    def sample(self, now: float) -> None:
        import psutil

        for node in self.by_name.values():
            if node.process is None or node.process.poll() is not None:
                continue
            try:
                process = psutil.Process(node.process.pid)
                if process.status() == psutil.STATUS_ZOMBIE:  # killed, not reaped yet: no memory to speak of
                    continue
                rss = process.memory_info().rss + sum(c.memory_info().rss for c in process.children(recursive=True))
            except psutil.Error:
                continue
            if rss == 0:  # exiting: its memory is gone already
                continue
            self.rss.setdefault((node.name, node.starts), []).append((self.graph_time(now), rss / 2**20))
        rows = sed_rows(self.sed)
        if rows is not None:
            self.observed_ids.update(rows)

    def safety_answers(self) -> list:
        from cadenet_common.ros import topics

        with self.probe.lock:
            return [a for a in self.probe.arrivals[topics.SAFETY_DETECTIONS] if a.stamp_ns in self.bag_stamps]

    # -- faults --------------------------------------------------------------------------------
    def next_kind(self) -> str | None:
        """Return the next kind of the shuffled cycle that can happen now (None: none can)."""
        if not self.cycle:
            self.cycle = list(FAULT_KINDS)
            self.rng.shuffle(self.cycle)
        for kind in self.cycle:
            # a kill waits for its node to be back; a full disk for both background streams: the experience node
            # writes the SED, from the quality node's feedback (in a 10-minute run a full disk while the quality
            # node was coming back saw no append to fail)
            if kind == "disk_full":
                blocked = bool({"quality_node", "experience_node"} & set(self.pending_back))
            else:
                blocked = KILLED_NODE.get(kind) in self.pending_back
            if not blocked:
                self.cycle.remove(kind)
                return kind
        return None

    def schedule_next(self, now: float) -> None:
        mean = self.args.fault_interval
        self.next_fault_at = now + min(3 * mean, max(1.0, self.rng.expovariate(1.0 / mean)))

    def start_fault(self, kind: str, now: float) -> None:
        fault = Fault(kind, round(self.soak_time(now), 1))
        self.faults.append(fault)
        self.episode = fault
        if kind in KILLED_NODE:
            node = self.by_name[KILLED_NODE[kind]]
            fault.details.update(starts_before=node.starts, killed_monotonic=now)
            if node.process is not None and node.process.poll() is None:
                node.process.send_signal(signal.SIGKILL)
                self.kills[node.name] += 1
                self.pending_back[node.name] = fault
            else:
                fault.details["note"] = "not running at the time: no kill"
            self.end_episode(now)
        elif kind == "player_stop":
            published = self.player_published()
            self.player_stopped.append([now, math.inf])
            self.player_graph.stop(timeout=5.0)
            self.player_stops += 1
            fault.details.update(stopped_monotonic=time.monotonic(), published_before=published)
        elif kind == "bad_frames":
            fault.details.update(sent=0, by_kind=dict.fromkeys(BAD_FRAME_KINDS, 0))
        elif kind == "disk_full":
            if self.disk.method == "off":
                fault.details["note"] = self.disk.note
                self.end_episode(now)
                return
            self.take_diagnostics()
            experience = self.by_name["experience_node"]
            fault.details["sed_write_errors_before"] = self.experience_errors("sed_write")
            pid = experience.process.pid if experience.process is not None else None
            fault.details["filled_bytes"] = self.disk.fill(pid)
            fault.details["full_monotonic"] = time.monotonic()

    def continue_fault(self, now: float) -> None:
        fault, details = self.episode, self.episode.details
        if fault.kind == "player_stop":
            if "restarted_monotonic" not in details:
                if now - details["stopped_monotonic"] >= self.args.player_pause:
                    # the restarted player plays once the safety node listens (a killed quality node need not be back)
                    overrides = [o for o in self.player.overrides if not o.startswith("wait_for_subscribers:=")]
                    self.player.overrides = [*overrides, "wait_for_subscribers:=1"]
                    self.player_graph.start_node(self.player)
                    details["restarted_monotonic"] = now
                return
            answers = [a for a in self.safety_answers() if a.received > details["restarted_monotonic"]]
            if answers:
                details["safety_back_after_s"] = round(answers[0].received - details["restarted_monotonic"], 1)
                self.player_stopped[-1][1] = answers[0].received
                self.end_episode(now)
            elif now - details["restarted_monotonic"] > self.args.back_within:
                details["safety_back_after_s"] = None
                self.player_stopped[-1][1] = now
                self.end_episode(now)
        elif fault.kind == "bad_frames":
            if details["sent"] < self.args.bad_frames:
                # one a tick (10 a second): the nodes' camera queue is one frame deep, a faster burst would mostly
                # replace itself there (and could push out a real frame)
                kind = BAD_FRAME_KINDS[details["sent"] % len(BAD_FRAME_KINDS)]
                self.publisher.publish(bad_image(kind, self.bad_frames_sent))
                details["sent"] += 1
                details["by_kind"][kind] += 1
                self.bad_frames_sent += 1
            elif "sent_monotonic" not in details:
                details["sent_monotonic"] = now
            elif now - details["sent_monotonic"] >= 2.0:  # the nodes' next diagnostics count them
                self.end_episode(now)
        elif fault.kind == "disk_full":
            # full for --disk-full-seconds, longer (up to three times) until an append has failed: the experience
            # node appends a row only when a quality result matches one of its frames, seconds apart under load
            full_for = now - details["full_monotonic"]
            failed = self.experience_errors("sed_write") > details["sed_write_errors_before"]
            if full_for >= self.args.disk_full_seconds and (failed or full_for >= 3 * self.args.disk_full_seconds):
                self.take_diagnostics()
                self.disk.free()
                details["sed_write_errors_during"] = self.experience_errors("sed_write") - \
                    details["sed_write_errors_before"]
                self.end_episode(now)

    def end_episode(self, now: float) -> None:
        self.episode.ended = round(self.soak_time(now), 1)
        for key in [k for k in self.episode.details if k.endswith("_monotonic")]:
            if key != "killed_monotonic":
                del self.episode.details[key]
        self.episode = None
        self.schedule_next(now)

    def experience_errors(self, kind: str) -> int:
        starts = self.by_name["experience_node"].starts
        return int(self.diagnostics.get(("experience_node", starts), {}).get(f"errors.{kind}", 0))

    def player_published(self) -> int:
        return sum(self.published_by_run().values())

    def published_by_run(self) -> dict[int, int]:
        """Camera frames each player run published: its "played" log line where it has one, else its diagnostics."""
        counts = {start: int(values.get(f"published{CAMERA_TOPIC}", 0))
                  for (name, start), values in self.diagnostics.items() if name == self.player.name}
        log = self.log_dir / f"{self.player.label}.log"
        if log.is_file():
            for run, text in enumerate(re.split(r"----- restart #\d+", log.read_text()), start=1):
                played = PLAYED_LINE.findall(text)
                if played:
                    counts[run] = max(counts.get(run, 0), int(played[-1]))
        return counts

    # -- the tick ------------------------------------------------------------------------------
    def tick(self, progress) -> None:
        now = time.monotonic()
        self.take_diagnostics()
        if now >= self.next_sample:
            self.sample(now)
            self.next_sample = now + self.args.sample_period
        if self.ready_at is None:
            up = all(f"cadenet: {n.name}" in self.probe.diagnostics for n in self.nodes)
            if up and self.safety_answers():
                self.ready_at = now
                self.next_fault_at = now + self.args.first_fault_after
                progress.reset(total=progress.total)  # the bar counts soak seconds, not the graph's start
                self.say(f"[cadenet_soak] graph up after {self.graph_time(now):.0f} s; "
                         f"soaking {self.args.minutes:g} min")
            elif self.graph_time(now) > self.args.start_timeout:
                raise SoakOver(f"the graph was not up after {self.args.start_timeout:.0f} s")
            return
        elapsed = self.soak_time(now)
        if int(elapsed) != progress.n and int(elapsed) % 2 == 0:
            progress.n = min(int(elapsed), progress.total)
            progress.set_postfix(faults=len(self.faults), answered=f"{self.answered_fraction():.3f}", refresh=False)
            progress.refresh()
        if self.episode is not None:
            self.continue_fault(now)
            return
        duration = self.args.minutes * 60.0
        if elapsed < duration - self.args.quiet_tail:
            if now >= self.next_fault_at:
                kind = self.next_kind()
                if kind is not None:
                    self.start_fault(kind, now)
                else:
                    self.schedule_next(now)
            return
        if elapsed < duration:
            return
        waiting = [f for f in self.pending_back.values() if now - f.details["killed_monotonic"] < self.args.back_within]
        if waiting:
            return  # a node still coming back gets its full --back-within before the graph stops
        if self.ending_since is None:
            self.player_stopped.append([now, math.inf])
            self.player_graph.stop(timeout=5.0)  # the last frames get their answers before the graph stops
            self.ending_since = now
        elif now - self.ending_since >= self.args.drain:
            raise SoakOver("")

    def longest_safety_gap(self) -> float | None:
        """Return the longest s between two safety answers in the soak, but for the gaps the player's stops explain."""
        arrivals = [a.received for a in self.safety_answers() if self.ready_at and a.received >= self.ready_at]
        return longest_gap(arrivals, self.player_stopped)

    def answered_fraction(self) -> float:
        published = self.player_published()
        return len(self.safety_answers()) / published if published else 0.0


def soak_probe_class():
    from cadenet_bringup.probe import GraphProbe

    class SoakProbe(GraphProbe):
        """GraphProbe that also queues every status, so the soak files each under its node's incarnation."""

        def __init__(self):
            super().__init__("cadenet_soak_probe")
            self.queue: list[tuple[str, dict]] = []

        def _on_diagnostics(self, msg) -> None:
            super()._on_diagnostics(msg)
            with self.lock:
                self.queue.extend((s.name, {kv.key: kv.value for kv in s.values}) for s in msg.status)

    return SoakProbe


def run(args, bag: pathlib.Path, seeded_sed: pathlib.Path) -> dict:
    """Run one soak and return its report (see the module doc for what each number is)."""
    import rclpy
    from sensor_msgs.msg import Image
    from tqdm import tqdm

    from cadenet_bag.bagio import BagReader
    from cadenet_bringup.supervisor import run_graph
    from cadenet_bringup.probe import ProbeSpinner
    from cadenet_common.ros import topics
    from cadenet_common.ros.qos import CAMERA_QOS

    with BagReader(bag) as reader:
        bag_stamps = {m.timestamp for m in reader.messages([CAMERA_TOPIC])}
    disk = FullDisk(args.disk_full, args.results)
    print(f"[cadenet_soak] {disk.note}", flush=True)
    sed = disk.folder / "sed.sqlite3"
    for suffix in ("", "-wal", "-shm"):
        pathlib.Path(f"{sed}{suffix}").unlink(missing_ok=True)
        if pathlib.Path(f"{seeded_sed}{suffix}").is_file():
            shutil.copyfile(f"{seeded_sed}{suffix}", f"{sed}{suffix}")
    initial = sed_rows(sed) or {}
    soak = Soak(args, bag, sed, disk, bag_stamps)
    rclpy.init()
    soak.probe = soak_probe_class()()
    soak.publisher = soak.probe.create_publisher(Image, topics.CAMERA, CAMERA_QOS)
    spinner = ProbeSpinner(soak.probe)
    progress = tqdm(total=int(args.minutes * 60), unit="s", desc="soak", file=sys.stderr, dynamic_ncols=True,
                    mininterval=2.0, disable=None)  # None: no bar where stderr is not a terminal (a test's log)
    stdout = sys.stdout
    soak.say = lambda line: tqdm.write(line, file=stdout)
    launcher_lines = LauncherLines(soak.say)
    sys.stdout = launcher_lines
    stopped_because, code = "", None
    try:
        soak.graph.start()
        soak.player_graph.start()
        code = run_graph(soak.graph, drain=0.0, on_tick=lambda: soak.tick(progress))
        stopped_because = f"the graph stopped early (status {code}: a required node lost, or Ctrl-C / SIGTERM)"
    except SoakOver as over:
        stopped_because = str(over)
    finally:
        soak.player_graph.stop(timeout=5.0)
        sys.stdout = stdout
        progress.close()
        soak.take_diagnostics()
        soak.sample(time.monotonic())
        spinner.close()
        rclpy.try_shutdown()
        final = sed_rows(sed) or {}
        integrity = sed_integrity(sed) if sed.is_file() else "no file"
        disk.close()
    return report(soak, launcher_lines.lines, stopped_because, initial, final, integrity)


def report(soak: Soak, launcher_lines: list[str], stopped_because: str, initial: dict, final: dict,
           integrity: str) -> dict:
    args = soak.args
    published = soak.player_published()
    answered = len(soak.safety_answers())
    memory = {}
    for (name, start), samples in sorted(soak.rss.items()):
        times, rss = (np.array(column, float) for column in zip(*samples))
        # the warm-up starts when the incarnation is up, but not before the first frames (the player waits for
        # every camera node): the first inferences allocate the detectors' buffers
        ready = soak.ready.get((name, start))  # an incarnation that never reported is not measured
        frames_from = soak.ready_at - soak.started if soak.ready_at else float("inf")
        memory.setdefault(name, {})[str(start)] = \
            growth_of(times, rss, max(ready, frames_from) + args.warmup) if ready else None
    growth = {name: max((g["growth_mb"] for g in runs.values() if g), default=None) for name, runs in memory.items()}
    restarts = {}
    for name, node in soak.by_name.items():
        planned = soak.kills.get(name, 0) + (soak.player_stops if node is soak.player else 0)
        restarts[name] = {"restarts": max(0, node.starts - 1), "planned": planned,
                          "unplanned": max(0, node.starts - 1 - planned), "gave_up": node.gave_up}
    errors: dict[str, dict[str, int]] = {}
    appended = evicted = 0
    for (name, _start), values in soak.diagnostics.items():
        for key, value in values.items():
            if key.startswith("errors."):
                kind = key[len("errors."):]
                errors.setdefault(name, {})[kind] = errors.get(name, {}).get(kind, 0) + int(value)
        if name == "experience_node":
            appended += int(values.get("feedback_appended", 0))
            evicted += int(values.get("sed_evicted", 0))
    feedback_gained = sum(1 for o in final.values() if o == "feedback") - sum(1 for o in initial.values()
                                                                              if o == "feedback")
    rows = rows_lost(set(initial), soak.observed_ids, set(final), feedback_gained, appended, evicted)
    rows.update(rows_initial=len(initial), rows_final=len(final), integrity=integrity)
    kills = [f for f in soak.faults if f.kind in KILLED_NODE and "note" not in f.details]
    not_back = [f"{f.kind} at {f.at:.0f} s" for f in kills if f.details.get("back_after_s") is None
                or f.details["back_after_s"] > args.back_within]
    not_back += [f"player_stop at {f.at:.0f} s" for f in soak.faults
                 if f.kind == "player_stop" and f.details.get("safety_back_after_s") is None]
    for fault in soak.faults:
        fault.details.pop("killed_monotonic", None)
    goals = {
        "safety_answered": {"value": round(answered / published, 4) if published else None,
                            "goal": f">= {ANSWERED_GOAL}",
                            "met": bool(published) and answered / published >= ANSWERED_GOAL},
        "sed_rows_lost": {"value": rows["rows_lost"], "goal": f"= {ROWS_LOST_GOAL}",
                          "met": rows["rows_lost"] == ROWS_LOST_GOAL and integrity == "ok"},
        "memory_growth_mb": {"value": growth, "goal": f"< {MEMORY_GROWTH_GOAL_MB:g} per node",
                             "met": all(g is None or g < MEMORY_GROWTH_GOAL_MB for g in growth.values())},
        "unplanned_restarts": {"value": sum(r["unplanned"] for r in restarts.values()), "goal": "= 0",
                               "met": sum(r["unplanned"] for r in restarts.values()) == 0
                               and not any(r["gave_up"] for r in restarts.values())},
        "back_after_faults": {"value": not_back, "goal": f"every killed node back within {args.back_within:g} s, "
                              "safety answering after every player restart", "met": not not_back},
        "ran_to_the_end": {"value": stopped_because or "yes", "goal": "the soak's full time",
                           "met": not stopped_because},
    }
    fault_counts = {kind: sum(1 for f in soak.faults if f.kind == kind) for kind in FAULT_KINDS}
    safety_counts = {key: sum(int(values.get(key, 0)) for (name, _), values in soak.diagnostics.items()
                              if name == "safety_node")
                     for key in ("frames_received", "frames_lost_before_node", "frames_processed", "frames_dropped")}
    return {
        "arguments": {k: str(v) if isinstance(v, pathlib.Path) else v for k, v in vars(args).items()},
        "disk_full_method": soak.disk.method, "disk_note": soak.disk.note,
        "soak_s": round(soak.soak_time(), 1), "graph_up_after_s": round(soak.ready_at - soak.started, 1)
        if soak.ready_at else None,
        "frames_published": published, "frames_by_player_run": soak.published_by_run(),
        "safety_answered": answered, "safety_longest_gap_s": soak.longest_safety_gap(),
        "safety_node_counts": safety_counts, "fault_counts": fault_counts,
        "faults": [vars(f) for f in soak.faults], "restarts": restarts, "memory": memory, "errors": errors,
        "sed": rows, "bad_frames_sent": soak.bad_frames_sent, "goals": goals,
        "all_goals_met": all(g["met"] for g in goals.values()),
        "launcher_lines": [line for line in launcher_lines if "died" in line or "restarting" in line
                           or "up again" in line or "giving up" in line],
        "diagnostics": {f"{name}#{start}": values for (name, start), values in soak.diagnostics.items()},
        "rss_samples": {f"{name}#{start}": samples for (name, start), samples in soak.rss.items()},
        "fault_times_graph_s": [(f.kind, round(f.at + (soak.ready_at - soak.started), 1)) for f in soak.faults]
        if soak.ready_at else [],
    }


def table(result: dict) -> str:
    """Return the printed summary: goals, then per node restarts, memory growth and errors."""
    lines = [f"soak {result['soak_s']:.0f} s (graph up after {result['graph_up_after_s']} s); faults "
             + ", ".join(f"{kind} {n}" for kind, n in result["fault_counts"].items())
             + f"; disk_full by {result['disk_full_method']}",
             f"{'goal':<22} {'value':<44} {'target':<30} met"]
    for name, goal in result["goals"].items():
        value = goal["value"]
        if isinstance(value, dict):
            value = ", ".join(f"{k} {v}" for k, v in value.items())
        elif isinstance(value, list):
            value = "; ".join(value) or "all"
        lines.append(f"{name:<22} {str(value)[:44]:<44} {goal['goal'][:30]:<30} {'yes' if goal['met'] else 'NO'}")
    lines.append(f"safety: {result['safety_answered']} of {result['frames_published']} frames answered; "
                 f"SED rows {result['sed']['rows_initial']} -> {result['sed']['rows_final']} "
                 f"(appended {result['sed']['appended_reported']}, lost {result['sed']['rows_lost']}, "
                 f"integrity {result['sed']['integrity']})")
    counts = result["safety_node_counts"]
    lines.append(f"safety node's own counts: {counts['frames_received']} frames received (the bad ones included), "
                 f"{counts['frames_processed']} processed, {counts['frames_dropped']} dropped while busy; longest "
                 f"gap between safety answers {result['safety_longest_gap_s']} s (but while the player was stopped)")
    lines.append(f"{'node':<16} {'restarts':>8} {'unplanned':>9} {'growth MB':>9} {'slope MB/min':>12}  errors by kind")
    for name, restart in result["restarts"].items():
        runs = [g for g in result["memory"].get(name, {}).values() if g]
        worst = max(runs, key=lambda g: g["growth_mb"]) if runs else None
        errors = ", ".join(f"{k} {v}" for k, v in sorted(result["errors"].get(name, {}).items())) or "-"
        lines.append(f"{name:<16} {restart['restarts']:>8} {restart['unplanned']:>9} "
                     f"{worst['growth_mb'] if worst else '-':>9} {worst['slope_mb_per_min'] if worst else '-':>12}  "
                     f"{errors}")
    for fault in result["faults"]:
        notes = ", ".join(f"{k} {v}" for k, v in fault["details"].items() if k != "starts_before")
        lines.append(f"  {fault['at']:>7.1f} s {fault['kind']:<16} {notes}")
    return "\n".join(lines)


def figure(result: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 5))
    colours = {}
    for key, samples in result["rss_samples"].items():
        name = key.split("#")[0]
        times, rss = zip(*samples) if samples else ((), ())
        line, = ax.plot(times, rss, color=colours.get(name), label=None if name in colours else name)
        colours.setdefault(name, line.get_color())
    styles = {"kill_quality": "r", "kill_experience": "m", "player_stop": "k", "bad_frames": "orange",
              "disk_full": "b"}
    if result["graph_up_after_s"] is not None:
        ax.axvline(result["graph_up_after_s"], color="grey", linestyle=":", label="soak starts (first frames)")
    seen = set()
    for kind, at in result["fault_times_graph_s"]:
        ax.axvline(at, color=styles[kind], linestyle="--", alpha=0.6, label=None if kind in seen else kind)
        seen.add(kind)
    ax.set_xlabel("s since the graph started")
    ax.set_ylabel("RSS (MB)")
    ax.set_title(f"cadenet_soak: RSS per node, faults dashed ({result['soak_s']:.0f} s soak)")
    ax.legend(loc="upper left", fontsize=8, ncol=2)
    fig.tight_layout()
    return fig


def prepare_inputs(args) -> tuple[pathlib.Path, pathlib.Path] | str:
    """Return the bag and the seeded SED to copy; or the reason the soak cannot run."""
    from cadenet_bag.make_bag import main as make_bag
    from cadenet_common.shared_data import shared_dir

    model = shared_dir() / "models" / "yolo11n_int8_openvino_model"
    if not model.is_dir():
        return f"the offline YOLO11n ({model}) is absent"
    dawn = args.dawn or shared_dir() / "dawn"
    bag = args.bag or args.data / "soak_bag"
    if not (bag / "metadata.yaml").is_file():
        if args.bag is not None:
            return f"{bag} is not a rosbag2"
        if not dawn.is_dir():
            return f"DAWN ({dawn}) is absent, so no bag can be made"
        if make_bag([str(dawn), str(bag), "--limit", str(args.bag_frames), "--rate", str(args.camera_fps),
                     "--skip-existing"]) != 0:
            return f"make_bag could not build {bag}"
    seeded = args.data / "soak_sed.sqlite3"
    if not dawn.is_dir():
        return f"DAWN ({dawn}) is absent, so the scene database cannot be seeded"
    seeding = subprocess.run([sys.executable, "-m", "cadenet_training.seed", "--sed", str(seeded),
                              "--dawn", str(dawn), "--limit", str(args.seed_rows), "--no-quality", "--no-classifier",
                              "--cache-dir", str(args.data / "soak_seed_cache")],
                             capture_output=True, text=True)
    if seeding.returncode != 0:
        return f"seeding {seeded} failed:\n{seeding.stdout[-2000:]}{seeding.stderr[-2000:]}"
    return bag, seeded


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cadenet_soak", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=30.0, help="soak time after the graph is up (30)")
    parser.add_argument("--fault-interval", type=float, default=120.0, help="mean s between faults (120)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the fault schedule (0)")
    parser.add_argument("--bag", type=pathlib.Path, help="rosbag2 to loop (default: DATA/soak_bag, built from DAWN)")
    parser.add_argument("--rate", type=float, default=1.0, help="playback factor (1.0: the camera's rate)")
    parser.add_argument("--dawn", type=pathlib.Path, help="DAWN root (default: ../shared/dawn)")
    parser.add_argument("--data", type=pathlib.Path, default=pathlib.Path("data"), help="where the bag and seed live")
    parser.add_argument("--bag-frames", type=int, default=300, help="frames of the default bag (300)")
    parser.add_argument("--camera-fps", type=float, default=10.0, help="frame rate of the default bag (10)")
    parser.add_argument("--seed-rows", type=int, default=8, help="DAWN images seeded into the SED (8)")
    parser.add_argument("--results", type=pathlib.Path, default=pathlib.Path("results/soak"))
    parser.add_argument("--warmup", type=float, default=None,
                        help="s of each incarnation left out of the memory growth (default: a quarter of the soak, "
                             "at most 120)")
    parser.add_argument("--sample-period", type=float, default=3.0, help="s between RSS and SED samples (3)")
    parser.add_argument("--first-fault-after", type=float, default=None,
                        help="s of quiet soak before the first fault (default: the fault interval, at most 60)")
    parser.add_argument("--quiet-tail", type=float, default=15.0, help="no fault starts in the last S s (15)")
    parser.add_argument("--back-within", type=float, default=60.0,
                        help="s a killed node (or the safety answers after a player restart) may take to come back")
    parser.add_argument("--player-pause", type=float, default=10.0, help="s the player stays stopped (10)")
    parser.add_argument("--bad-frames", type=int, default=30, help="malformed frames per burst (30)")
    parser.add_argument("--disk-full", choices=("auto", "tmpfs", "rlimit", "off"), default="auto",
                        help="how the SED's disk is made full: auto = tmpfs where mounting is allowed, else rlimit")
    parser.add_argument("--disk-full-seconds", type=float, default=20.0,
                        help="s the disk stays full at least (20; up to three times as long until an append failed)")
    parser.add_argument("--drain", type=float, default=5.0, help="s between stopping the player and the graph")
    parser.add_argument("--start-timeout", type=float, default=300.0, help="s the graph may take to come up")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.warmup is None:
        args.warmup = min(120.0, args.minutes * 60.0 / 4)
    if args.first_fault_after is None:
        args.first_fault_after = min(60.0, args.fault_interval)
    inputs = prepare_inputs(args)
    if isinstance(inputs, str):
        print(f"cadenet_soak: skipped: {inputs}", file=sys.stderr)
        return 0
    from cadenet_evaluation.results import write_json_and_figure

    args.results.mkdir(parents=True, exist_ok=True)
    result = run(args, *inputs)
    text = table(result)
    print(text)
    (args.results / "soak_table.txt").write_text(text + "\n")
    json_path, png_path = write_json_and_figure(args.results, "soak", result, figure(result))
    print(f"[cadenet_soak] wrote {json_path}, {png_path}, {args.results / 'soak_table.txt'}")
    if not result["all_goals_met"]:
        missed = [name for name, goal in result["goals"].items() if not goal["met"]]
        print(f"cadenet_soak: goals missed: {', '.join(missed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
