"""Helpers every CADENet node uses: a newest-frame worker, counters, diagnostics, and a clean ``main()``."""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
import os
import re
import signal
import threading
import time
import traceback
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Header

from cadenet_common.bounded_cache import return_large_blocks_to_the_system
from cadenet_common.cdr import CdrError, image_fields, ImageFields
from cadenet_common.image_conversion import check_image, ImageConversionError


class LatestFrameWorker:
    """
    Processes only the newest item, on its own thread, never queueing.

    ``offer`` (called from a subscription callback) replaces any item still waiting and
    counts it as dropped; the worker takes the newest item whenever it is free. This is how
    the safety, quality and experience nodes "always work on the newest frame".
    """

    def __init__(self, process: Callable[[Any], None], name: str, on_error: Callable[[str], None]):
        self._process = process
        self._on_error = on_error
        self._condition = threading.Condition()
        self._pending = None
        self._stopping = False
        self.busy = False
        self.offered = 0
        self.dropped = 0
        self.processed = 0
        self.failed = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def offer(self, item) -> None:
        with self._condition:
            self.offered += 1
            if self._pending is not None:
                self.dropped += 1
            self._pending = item
            self._condition.notify()

    @property
    def idle(self) -> bool:
        with self._condition:
            return not self.busy and self._pending is None

    def _run(self) -> None:
        while True:
            with self._condition:
                while self._pending is None and not self._stopping:
                    self._condition.wait()
                if self._stopping:
                    return
                item, self._pending = self._pending, None
                self.busy = True
            try:
                self._process(item)
                self.processed += 1
            except Exception as error:  # keep the node up; report and count
                self.failed += 1
                self._on_error(f"{type(error).__name__}: {error}\n{traceback.format_exc(limit=3)}")
            finally:
                with self._condition:
                    self.busy = False

    def stop(self, timeout: float = 5.0) -> None:
        with self._condition:
            self._stopping = True
            self._condition.notify_all()
        self._thread.join(timeout)


class LatencyWindow:
    """Rolling per-frame latencies (s) for p50/p95 in diagnostics."""

    def __init__(self, size: int = 500):
        self._values = np.zeros(size)
        self._count = 0

    def add(self, seconds: float) -> None:
        self._values[self._count % len(self._values)] = seconds
        self._count += 1

    def percentiles(self, *qs: float) -> list[float]:
        if self._count == 0:
            return [float("nan")] * len(qs)
        values = self._values[: min(self._count, len(self._values))]
        return [float(np.percentile(values, q)) for q in qs]


class ErrorCounter(Counter):
    """
    Count errors by kind, and log each new reason once.

    A reason is the message with its numbers blanked (``frame 12 (yuv422, 4x4): unsupported encoding``
    and ``frame 13 ...`` are one reason). The first occurrence of every reason is logged, then every
    100th of it, so a misconfigured camera at 30 fps cannot flood the log, and a new kind of failure
    is never hidden behind an old one. ``errors.<kind>`` counts every occurrence.
    """

    _NUMBER = re.compile(r"\d+(\.\d+)?")

    def __init__(self, logger, repeat_every: int = 100):
        super().__init__()
        self._logger = logger
        self._repeat_every = repeat_every
        self.reasons: Counter = Counter()
        self._lock = threading.Lock()

    def report(self, kind: str, message: str) -> None:
        reason = f"{kind}: " + self._NUMBER.sub("#", message.split("\n", 1)[0])[:200]
        with self._lock:
            self[kind] += 1
            self.reasons[reason] += 1
            seen = self.reasons[reason]
        if seen == 1 or seen % self._repeat_every == 0:
            repeat = f" ({seen} times)" if seen > 1 else ""
            self._logger.error(f"[{kind} #{self[kind]}{repeat}] {message}")

    def diagnostic_values(self) -> dict:
        """Return ``errors`` (the total), ``errors.<kind>`` and ``error_reasons`` for a node's diagnostics."""
        with self._lock:
            values = {"errors": sum(self.values()), **{f"errors.{kind}": n for kind, n in self.items()}}
            values["error_reasons"] = len(self.reasons)
        return values

    def status(self) -> tuple:
        """Return the (level, message) of a node that is fine unless errors were seen."""
        return (DiagnosticStatus.WARN, "errors seen") if self else (DiagnosticStatus.OK, "ok")


@dataclass
class CameraFrame(ImageFields):
    """A camera frame read from its serialised bytes: the Image fields, the pixels in place, and its header."""

    header: Header = None


class FrameIntake:
    """
    Account for every camera frame published to a node, before it reaches the newest-frame worker.

    The camera subscription (``raw=True``: the frame stays serialised, see :mod:`cadenet_common.cdr`;
    rclpy passes the message info to a two-argument callback ``on_image(data, info)``) calls
    :meth:`accept`, which returns the frame to work on, or None: it counts the frame, counts the frames the
    publisher sent that never arrived (gaps in the publication sequence numbers: overwritten in the
    depth-1 DDS queue while the node was busy, or lost on the network; a sequence that restarts is a
    new publisher), and refuses a malformed frame with its reason (cheap field checks, no pixel
    touched) so that a bad frame is counted as bad and never displaces a good one in the worker's slot.
    The frame returned is a :class:`CameraFrame` (for serialised input) or the message itself; both have
    the Image fields and ``header``, so ``image_to_bgr8`` and output stamping take either.
    """

    def __init__(self, errors: ErrorCounter):
        self.errors = errors
        self.received = 0
        self.lost_before_node = 0
        self.bad = 0
        self._last_sequence = None

    def accept(self, msg, info=None):
        self.received += 1
        sequence = (info or {}).get("publication_sequence_number") if isinstance(info, dict) else None
        if sequence:
            if self._last_sequence is not None and sequence > self._last_sequence:
                self.lost_before_node += sequence - self._last_sequence - 1
            self._last_sequence = sequence
        if isinstance(msg, (bytes, bytearray, memoryview)):
            try:
                fields = image_fields(msg)
            except CdrError as error:
                self.bad += 1
                self.errors.report("bad_image", f"unreadable frame of {len(msg)} B: {error}")
                return None
            header = Header(frame_id=fields.frame_id)
            header.stamp.sec, header.stamp.nanosec = fields.stamp_sec, fields.stamp_nanosec
            msg = CameraFrame(**vars(fields), header=header)
        try:
            check_image(msg)
        except ImageConversionError as error:
            self.bad += 1
            self.errors.report("bad_image", f"frame stamped {msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d} "
                                            f"({msg.encoding}, {msg.width}x{msg.height}): {error}")
            return None
        return msg

    def diagnostic_values(self) -> dict:
        return {"frames_received": self.received, "frames_lost_before_node": self.lost_before_node,
                "frames_bad": self.bad}


def diagnostic_name(node) -> str:
    """
    Return the name of a node's DiagnosticStatus.

    ``cadenet: safety_node`` at the root namespace, ``cadenet: front/safety_node`` under ``/front``, so two graphs'
    statuses never mix.
    """
    return "cadenet: " + node.get_fully_qualified_name().lstrip("/")


def diagnostic_array(node, name: str, values: dict, level=DiagnosticStatus.OK,
                     message: str = "ok") -> DiagnosticArray:
    level = level if isinstance(level, bytes) else bytes([level])
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=node.get_fully_qualified_name(),
                              values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
    array = DiagnosticArray(status=[status])
    array.header.stamp = node.get_clock().now().to_msg()
    return array


def seconds_since_process_start(fallback: float) -> float:
    """Return the seconds since this process started (imports included), from /proc; else since ``fallback``."""
    try:
        ticks = int(open("/proc/self/stat").read().rsplit(")", 1)[1].split()[19])
        uptime = float(open("/proc/uptime").read().split()[0])
        return uptime - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return time.monotonic() - fallback


EXIT_CONFIGURATION = 2  # the node cannot do its job as configured; see spin_node
READY_MARK = "ready:"  # "ready: 6.2 s after start", logged once the node spins


def spin_node(node_factory: Callable[[], Any], args=None) -> int:
    """
    Create the node, spin it, and shut down cleanly on Ctrl-C, SIGTERM or external shutdown.

    rclpy's own signal handler would shut the context down at once, while the node's worker
    threads may still be publishing ("publisher's context is invalid"); here a signal only ends the
    spin, then the node's ``close()`` stops and joins its workers, then the node is destroyed, then
    the context shut down. Returns the exit code: 0 after a requested stop, ``EXIT_CONFIGURATION``
    (2) if the node could not start (bad parameters, missing or unsafe weights: restarting it would
    fail the same way, so a supervisor does not), 1 if it failed while running.
    """
    started = time.monotonic()
    return_large_blocks_to_the_system()  # memory bounded by what the node uses (see bounded_cache)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as error:  # malformed --ros-args (e.g. an unparsable -p): say so, no traceback
        print(f"[fatal] bad ROS arguments: {error}", flush=True)
        return EXIT_CONFIGURATION
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = None
    code = 0
    try:
        try:
            node = node_factory()
        except Exception as error:
            print(f"[fatal] node failed to start: {type(error).__name__}: {error}", flush=True)
            code = EXIT_CONFIGURATION
            return code
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # the supervisor (cadenet_launch) reads this line to report when a (re)started node is up
        node.get_logger().info(f"{READY_MARK} {seconds_since_process_start(started):.1f} s after start")
        done = getattr(node, "done_future", None)  # a node that finishes by itself sets it
        while not stop.is_set() and rclpy.ok() and not (done is not None and done.done()):
            executor.spin_once(timeout_sec=0.1)  # returns at least every 0.1 s, so a signal is seen at once
        if done is not None and done.done():
            code = int(done.result() or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as error:
        code = 1
        message = f"{type(error).__name__}: {error}"
        if node is not None:
            node.get_logger().fatal(message)
        else:
            print(f"[fatal] node failed to start: {message}", flush=True)
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code


def set_niceness(target: int) -> int:
    """
    Raise this process's niceness to ``target`` (never lowers it); returns the niceness now.

    The background streams run niced so that, on a machine with few cores, the scheduler gives
    the safety stream the CPU first.
    """
    current = os.nice(0)
    if target > current:
        current = os.nice(target - current)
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


def monotonic() -> float:
    return time.perf_counter()
