"""
A frame's views (the enhanced frame, its tiles) through one detector, or several at once where that pays. ROS-free.

The quality stream's time is mostly its detector: five inferences a frame with the default 2 x 2 tiles. Where the
process may run on more than one core (the launcher lets it onto the real-time safety stream's core, which
preempts it there), a second detector on a second thread can take half the views, but only as far as that core is
idle: at 10 fps the safety stream leaves most of its core free (five views took 87 instead of 133 ms), at 30 fps it
keeps it busy, and a view that starts there holds the whole frame up (131 instead of 109 ms). Which way is faster
depends on the camera's rate, the safety stream's load and the machine, so :class:`ViewDetection` measures both,
as wall time per view, keeps the faster, and tries the other again every ``probe_every`` frames.

Each detector is used by one thread at a time (a detector keeps its input canvas and inference request); the
results come back in the order of the images, whichever way they were computed, so both ways give the same
detections.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
import queue
import threading
import time
from typing import Callable, Sequence

MODES = ("auto", "sequential", "parallel")


class ViewBatch:
    """The detections of one frame's views, being computed; ``results()`` waits for them (in the images' order)."""

    def __init__(self, results=None, futures=None, started: float = 0.0, on_done=None):
        self._results = results
        self._futures = futures
        self._started = started
        self._on_done = on_done
        self.wall_time = 0.0  # s from the start to the last view's result

    def results(self) -> list:
        if self._results is None:
            done = [future.result() for future in self._futures]  # (detections, finished at)
            self._results = [detections for detections, _ in done]
            self.wall_time = max(finished for _, finished in done) - self._started
            if self._on_done is not None:
                self._on_done(self.wall_time, len(done))
        return self._results


class ViewDetection:
    """
    Detect lists of images with the detectors it holds: in the calling thread, or one thread per detector.

    ``mode``: ``sequential`` (the first detector, in the calling thread), ``parallel`` (every detector, one thread
    each, whenever there are at least two), or ``auto`` (whichever has the smaller smoothed wall time per view,
    the other tried again every ``probe_every`` frames). Detectors can be added while it runs (a node loads its
    second detector after it is up); ``workers`` is how many it holds.
    """

    def __init__(self, detect: Callable, mode: str = "auto", probe_every: int = 20, smoothing: float = 0.2):
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} is not one of {MODES}")
        if probe_every < 2 or not 0.0 < smoothing <= 1.0:
            raise ValueError(f"probe_every {probe_every} must be >= 2 and smoothing {smoothing} in (0, 1]")
        self.mode = mode
        self.probe_every = int(probe_every)
        self.smoothing = float(smoothing)
        self._detects = [detect]
        self._free: queue.Queue = queue.Queue()
        self._free.put(detect)
        self._executor: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()
        self.per_view = {"sequential": None, "parallel": None}  # smoothed s per view of each way
        self.frames = {"sequential": 0, "parallel": 0}
        self._since_probe = 0

    @property
    def workers(self) -> int:
        return len(self._detects)

    def add(self, detect: Callable) -> None:
        """Add a detector (one more thread in the parallel way)."""
        with self._lock:
            self._detects.append(detect)
            self._free.put(detect)
            if self._executor is not None:
                self._executor.shutdown(wait=False)
            self._executor = ThreadPoolExecutor(len(self._detects), thread_name_prefix="quality_view")

    def choose(self) -> str:
        """Return the way the next frame's views are detected."""
        if self.workers < 2 or self.mode == "sequential":
            return "sequential"
        if self.mode == "parallel":
            return "parallel"
        for way in ("parallel", "sequential"):  # each way measured once before any is chosen
            if self.per_view[way] is None:
                return way
        best = min(self.per_view, key=lambda way: self.per_view[way])
        if self._since_probe >= self.probe_every - 1:  # the other way's time may have changed with the load
            return "sequential" if best == "parallel" else "parallel"
        return best

    def _record(self, way: str, seconds: float, views: int) -> None:
        per_view = seconds / max(views, 1)
        with self._lock:
            previous = self.per_view[way]
            self.per_view[way] = per_view if previous is None else previous + self.smoothing * (per_view - previous)
            self.frames[way] += 1
            best = min((w for w in self.per_view if self.per_view[w] is not None), key=lambda w: self.per_view[w])
            self._since_probe = 0 if way != best else self._since_probe + 1

    def start(self, images: Sequence) -> ViewBatch:
        """Start detecting ``images``; the sequential way has finished when this returns."""
        way, started = self.choose(), time.perf_counter()
        if way == "sequential" or not images:
            detect = self._detects[0]
            batch = ViewBatch(results=[detect(image) for image in images], started=started)
            batch.wall_time = time.perf_counter() - started
            if images and way == "sequential" and self.workers > 1:
                self._record(way, batch.wall_time, len(images))
            return batch
        futures = [self._executor.submit(self._detect_one, image) for image in images]
        return ViewBatch(futures=futures, started=started,
                         on_done=lambda seconds, views: self._record("parallel", seconds, views))

    def _detect_one(self, image):
        detect = self._free.get()
        try:
            return detect(image), time.perf_counter()
        finally:
            self._free.put(detect)

    def close(self) -> None:
        with self._lock:
            if self._executor is not None:
                self._executor.shutdown(wait=False, cancel_futures=True)
