"""
Pairing the quality stream's inputs: each camera frame with the safety detections of the same frame, ROS-free.

The quality worker takes a frame, enhances and re-detects it, and only then needs that frame's safety detections
(for the EG-NMS fusion and the proxy signal); they arrive on their own topic, usually long before, sometimes not at
all (the safety node dropped the frame). :class:`SafetyByStamp` keeps the newest ``size`` arrays by stamp and lets
the worker wait for its frame's one until a deadline.
"""
from __future__ import annotations

from collections import OrderedDict
import threading
import time


class SafetyByStamp:
    """The newest ``size`` safety arrays by frame stamp (ns); :meth:`take` waits for one until a deadline."""

    def __init__(self, size: int = 64, clock=time.perf_counter):
        self.size = size
        self.missing = 0  # frames whose safety array never came in time
        self._clock = clock
        self._arrays: OrderedDict = OrderedDict()
        self._arrived = threading.Condition()

    def put(self, stamp_ns: int, detections) -> None:
        """Keep a frame's safety array (the oldest kept goes beyond ``size``) and wake a worker waiting for it."""
        with self._arrived:
            self._arrays[stamp_ns] = detections
            while len(self._arrays) > self.size:
                self._arrays.popitem(last=False)
            self._arrived.notify_all()

    def take(self, stamp_ns: int, deadline: float):
        """Return (and forget) the frame's safety array, waiting until ``deadline`` (the clock's s); None: none came."""
        with self._arrived:
            self._arrived.wait_for(lambda: stamp_ns in self._arrays, max(0.0, deadline - self._clock()))
            detections = self._arrays.pop(stamp_ns, None)
        if detections is None:
            self.missing += 1
        return detections

    def __len__(self) -> int:
        return len(self._arrays)
