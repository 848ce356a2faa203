"""Helpers every CADENet node uses: a newest-frame worker, counters, diagnostics, and a clean ``main()``."""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
import os
import re
import signal
import sys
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
from cadenet_common.cdr import CdrError, compressed_image_fields, CompressedImageFields, image_fields, ImageFields
from cadenet_common.compressed_image import check_compressed, CompressedInfo
from cadenet_common.image_conversion import check_image, image_to_bgr8, ImageConversionError, is_compressed
from cadenet_common.ros.managed import ManagedStreamNode, TransitionCallbackReturn
from cadenet_common.scheduling import describe_current_thread, regain_priority
from cadenet_common.supervision import EXIT_CONFIGURATION, FIRST_OUTPUT_MARK, READY_MARK


STOP_GRACE_S = 2.0  # how long a stopping node waits for the frame its worker has in hand


class _ThreadWorker:
    """
    One worker thread that takes items as its subclass keeps them (``_has_item``, ``_take``) and processes each.

    A failure is reported (``on_error``) and counted, and the worker goes on; ``stop`` does not wait for an item in
    hand longer than its grace: on a loaded machine a niced stream's inference can take many seconds, and a node
    asked to stop must stop. Its results are dropped (``stopping`` is set); the caller leaves what the thread still
    uses (a database) to the process exit, which spin_node makes immediate.
    """

    def __init__(self, process: Callable[[Any], None], name: str, on_error: Callable[[str], None]):
        self._process = process
        self._on_error = on_error
        self._condition = threading.Condition()
        self._stopping = False
        self.busy = False
        self.offered = 0
        self.dropped = 0
        self.processed = 0
        self.failed = 0
        self.scheduling = ""  # the worker thread's policy, as the node's diagnostics report it
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def _has_item(self) -> bool:
        raise NotImplementedError

    def _take(self):
        raise NotImplementedError

    @property
    def idle(self) -> bool:
        with self._condition:
            return not self.busy and not self._has_item()

    @property
    def stopping(self) -> bool:
        return self._stopping

    def _run(self) -> None:
        self.scheduling = describe_current_thread()
        while True:
            with self._condition:
                while not self._has_item() and not self._stopping:
                    self._condition.wait()
                if self._stopping:
                    return
                item = self._take()
                self.busy = True
            try:
                self._process(item)
                self.processed += 1
            except Exception as error:  # keep the node up; report and count
                if self._stopping:
                    return  # work abandoned at shutdown (its publisher or database may be gone): not a fault
                self.failed += 1
                self._on_error(f"{type(error).__name__}: {error}\n{traceback.format_exc(limit=3)}")
            finally:
                with self._condition:
                    self.busy = False

    def stop(self, timeout: float = STOP_GRACE_S) -> bool:
        """Stop taking items and wait up to ``timeout`` s for the one in hand; return whether the thread ended."""
        with self._condition:
            self._stopping = True
            self._condition.notify_all()
        self._thread.join(timeout)
        return not self._thread.is_alive()


class LatestFrameWorker(_ThreadWorker):
    """
    Processes only the newest item, on its own thread, never queueing.

    ``offer`` (called from a subscription callback) replaces any item still waiting and
    counts it as dropped; the worker takes the newest item whenever it is free. This is how
    the safety, quality and experience nodes "always work on the newest frame".
    """

    def __init__(self, process: Callable[[Any], None], name: str, on_error: Callable[[str], None]):
        super().__init__(process, name, on_error)
        self._pending = None
        self._thread.start()

    def _has_item(self) -> bool:
        return self._pending is not None

    def _take(self):
        item, self._pending = self._pending, None
        return item

    def offer(self, item) -> None:
        with self._condition:
            self.offered += 1
            if self._pending is not None:
                self.dropped += 1
            self._pending = item
            self._condition.notify()


class QueueWorker(_ThreadWorker):
    """
    Processes every item, in order, on its own thread (up to ``capacity`` waiting; beyond that one is dropped).

    For work that must not be lost but must not run in the executor's thread either: the experience node's SED
    appends, which wait for the embedding model while the frame worker holds it. Run in a callback they would hold
    the executor, and with it the node's stop, for as long as a niced frame takes on a loaded machine. A stop leaves
    the items still waiting.
    """

    def __init__(self, process: Callable[[Any], None], name: str, on_error: Callable[[str], None],
                 capacity: int = 256):
        super().__init__(process, name, on_error)
        self._items: deque = deque()
        self._capacity = capacity
        self._thread.start()

    def _has_item(self) -> bool:
        return bool(self._items)

    def _take(self):
        return self._items.popleft()

    def offer(self, item) -> bool:
        """Queue ``item``; return False (counted as dropped) when ``capacity`` items already wait."""
        with self._condition:
            self.offered += 1
            if len(self._items) >= self._capacity:
                self.dropped += 1
                return False
            self._items.append(item)
            self._condition.notify()
            return True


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


@dataclass
class CompressedCameraFrame(CompressedImageFields):
    """
    A compressed camera frame read from its serialised bytes, with what its container's header says.

    ``width``, ``height`` and ``encoding`` (the container, for log lines) stand where a raw frame has them, so a
    node treats both alike; ``image_to_bgr8`` decodes it.
    """

    header: Header = None
    info: CompressedInfo = None

    @property
    def width(self) -> int:
        return self.info.width

    @property
    def height(self) -> int:
        return self.info.height

    @property
    def encoding(self) -> str:
        return self.info.kind


def _header_of(fields) -> Header:
    """Return the std_msgs/Header of a frame read from its serialised bytes."""
    header = Header(frame_id=fields.frame_id)
    header.stamp.sec, header.stamp.nanosec = fields.stamp_sec, fields.stamp_nanosec
    return header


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
    the Image fields and ``header``, so ``image_to_bgr8`` and output stamping take either. With ``compressed``
    the messages are sensor_msgs/CompressedImage (JPEG or PNG): the frame is a :class:`CompressedCameraFrame`,
    checked by its container's header (signature, size) where it arrives and decoded only by the worker.
    """

    def __init__(self, errors: ErrorCounter, compressed: bool = False):
        self.errors = errors
        self.compressed = compressed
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
        if self.compressed or is_compressed(msg):
            return self._accept_compressed(msg)
        if isinstance(msg, (bytes, bytearray, memoryview)):
            try:
                fields = image_fields(msg)
            except CdrError as error:
                return self._refuse(f"unreadable frame of {len(msg)} B: {error}")
            msg = CameraFrame(**vars(fields), header=_header_of(fields))
        try:
            check_image(msg)
        except ImageConversionError as error:
            return self._refuse(f"frame stamped {msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d} "
                                f"({msg.encoding}, {msg.width}x{msg.height}): {error}")
        return msg

    def _accept_compressed(self, msg):
        if isinstance(msg, (bytes, bytearray, memoryview)):
            try:
                msg = compressed_image_fields(msg)
            except CdrError as error:
                return self._refuse(f"unreadable compressed frame of {len(msg)} B: {error}")
        header = getattr(msg, "header", None) or _header_of(msg)
        try:
            info = check_compressed(msg.data)
        except ImageConversionError as error:
            return self._refuse(f"compressed frame stamped {header.stamp.sec}.{header.stamp.nanosec:09d} "
                                f"(format {msg.format!r}, {len(msg.data)} B): {error}")
        return CompressedCameraFrame(header.stamp.sec, header.stamp.nanosec, header.frame_id, msg.format,
                                     memoryview(msg.data).cast("B"), header=header, info=info)

    def _refuse(self, reason: str) -> None:
        """Count a bad frame and log its reason (returns None: no frame to work on)."""
        self.bad += 1
        self.errors.report("bad_image", reason)

    def diagnostic_values(self) -> dict:
        return {"frames_received": self.received, "frames_lost_before_node": self.lost_before_node,
                "frames_bad": self.bad}


def frame_to_bgr8(frame, errors: ErrorCounter) -> np.ndarray | None:
    """Return a frame FrameIntake accepted as 8-bit BGR (a compressed one decoded), or None with a counted bad_image."""
    try:
        return image_to_bgr8(frame)
    except ImageConversionError as error:
        stamp = frame.header.stamp
        errors.report("bad_image", f"frame stamped {stamp.sec}.{stamp.nanosec:09d} ({frame.encoding}, "
                                   f"{frame.width}x{frame.height}): {error}")
        return None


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


class FirstOutputMark:
    """Log ``FIRST_OUTPUT_MARK`` once, at the node's first published result (its supervisor reads it)."""

    def __init__(self, logger):
        self.logger = logger
        self.done = False

    def published(self) -> None:
        if not self.done:
            self.done = True
            self.logger.info(f"{FIRST_OUTPUT_MARK} {seconds_since_process_start(time.monotonic()):.1f} s after start")


def spin_node(node_factory: Callable[[], Any], args=None) -> int:
    """
    Create the node, spin it, and shut down cleanly on Ctrl-C, SIGTERM or external shutdown.

    rclpy's own signal handler would shut the context down at once, while the node's worker
    threads may still be publishing ("publisher's context is invalid"); here a signal only ends the
    spin, then the node's ``close()`` stops and joins its workers, then the node is destroyed, then
    the context shut down. A stop is never held up for long: a signal during the model load abandons the load, a
    frame still in a worker's hands after ``STOP_GRACE_S`` is dropped (``close()`` returns False and the process
    exits at once, see below), and a niced node regains its priority for the stop where it may. Returns the exit
    code: 0 after a requested stop, ``EXIT_CONFIGURATION``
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
    loading = threading.Event()

    def request_stop(*_):
        stop.set()
        regain_priority()  # the stop itself must not wait for a niced process to get the CPU
        if loading.is_set():
            raise _StopWhileLoading  # abandon the model load: a node asked to stop stops now

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = None
    code = 0
    abandoned = False  # a worker still had work in hand when the node closed
    try:
        try:
            loading.set()
            node = node_factory()
            if isinstance(node, ManagedStreamNode) and node.params.autostart:
                refused = bring_up(node)  # its models load here: a stop meanwhile abandons the load
                if refused:
                    print(f"[fatal] node failed to start: {refused}", flush=True)
                    code = EXIT_CONFIGURATION
                    return code
        except _StopWhileLoading:
            print("stopped while loading its models", flush=True)
            abandoned = True  # what the load started (threads, runtimes) is left to the process exit
            return code
        except Exception as error:
            print(f"[fatal] node failed to start: {type(error).__name__}: {error}", flush=True)
            code = EXIT_CONFIGURATION
            return code
        finally:
            loading.clear()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        managed = isinstance(node, ManagedStreamNode)
        announced = False
        done = getattr(node, "done_future", None)  # a node that finishes by itself sets it
        while not stop.is_set() and rclpy.ok() and not (done is not None and done.done()):
            if not announced and (not managed or node.lifecycle_state == "active"):
                # the supervisor (cadenet_launch) reads this line to report when a (re)started node is up; a managed
                # node is up once active (at once with autostart, else when its lifecycle manager activates it)
                node.get_logger().info(f"{READY_MARK} {seconds_since_process_start(started):.1f} s after start")
                announced = True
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
                abandoned = close() is False
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if abandoned:
            # A worker thread is still inside an inference: the interpreter's shutdown would wait for it or tear
            # its libraries down under it. Everything written is written (SQLite commits are durable), so exit now.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    return code


def bring_up(node: ManagedStreamNode) -> str | None:
    """Configure, then activate, a managed node; return why it could not, or None once it is active."""
    for transition, trigger in (("configure", node.trigger_configure), ("activate", node.trigger_activate)):
        if trigger() != TransitionCallbackReturn.SUCCESS:
            return f"{transition} failed ({node.refusal or 'see the log above'})"
    return None


class _StopWhileLoading(BaseException):
    """Raised by the signal handler in the main thread while the node is still being built."""


def monotonic() -> float:
    return time.perf_counter()
