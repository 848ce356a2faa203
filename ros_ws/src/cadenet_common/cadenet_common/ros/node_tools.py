"""Helpers every CADENet node uses: a newest-frame worker, counters, diagnostics, and a clean ``main()``."""
from __future__ import annotations

from collections import Counter
import threading
import time
import traceback
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException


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
    Counts errors by kind.

    Logs the first 10 of each kind, then every 100th (no log flood from a misconfigured camera at 30 fps, yet every kind
    is seen with its reason).
    """

    def __init__(self, logger):
        super().__init__()
        self._logger = logger

    def report(self, kind: str, message: str) -> None:
        self[kind] += 1
        if self[kind] <= 10 or self[kind] % 100 == 0:
            self._logger.error(f"[{kind} #{self[kind]}] {message}")

    def diagnostic_values(self) -> dict:
        """``errors`` (the total) and ``errors.<kind>`` for a node's diagnostics."""
        return {"errors": sum(self.values()), **{f"errors.{kind}": n for kind, n in self.items()}}

    def status(self) -> tuple:
        """(level, message) of a node that is fine unless errors were seen."""
        return (DiagnosticStatus.WARN, "errors seen") if self else (DiagnosticStatus.OK, "ok")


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


def spin_node(node_factory: Callable[[], Any], args=None) -> int:
    """Create the node, spin it, and shut down cleanly on Ctrl-C or external shutdown."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = node_factory()
        done = getattr(node, "done_future", None)  # a node that finishes by itself sets it
        if done is not None:
            rclpy.spin_until_future_complete(node, done)
            code = int(done.result() or 0)
        else:
            rclpy.spin(node)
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
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def set_niceness(target: int) -> int:
    """
    Raise this process's niceness to ``target`` (never lowers it); returns the niceness now.

    The background streams run niced so that, on a machine with few cores, the scheduler gives
    the safety stream the CPU first.
    """
    import os

    current = os.nice(0)
    if target > current:
        current = os.nice(target - current)
    return current


def monotonic() -> float:
    return time.perf_counter()
