"""
Pairing the tracker's input streams: each safety array with its frame's camera motion, ROS-free.

The safety node publishes a frame's detections first and its camera motion right after (same header), on two
topics; the tracker must update with both, in the safety arrays' order, and must not wait long for a motion that
never comes (the safety node's motion estimate failed or was turned off).
"""
from __future__ import annotations

from collections import OrderedDict


class MotionSync:
    """
    Pair each safety array with its frame's camera motion (same stamp), keeping the safety arrays' order.

    ROS-free: :meth:`safety` and :meth:`motion` return the (safety message, motion message or None) pairs that are
    ready, in order; :meth:`expired` those that waited past their deadline. A safety array that arrives when its
    motion is already there, or when none is expected, is ready at once.
    """

    def __init__(self, keep: int = 64):
        self.keep = keep
        self._motions: OrderedDict = OrderedDict()  # stamp (ns) -> motion message
        self._waiting: list = []  # [stamp (ns), safety message, deadline], oldest first

    def safety(self, stamp: int, msg, now: float, wait: float, expect_motion: bool) -> list:
        motion = self._motions.pop(stamp, None)
        if motion is not None or not expect_motion or wait <= 0:
            return self._release(len(self._waiting)) + [(msg, motion)]
        self._waiting.append([stamp, msg, now + wait])
        return []

    def motion(self, stamp: int, msg) -> list:
        for i, (waiting, _, _) in enumerate(self._waiting):
            if waiting == stamp:
                ready = self._release(i)  # older arrays first, without their motion (it never came)
                _, safety, _ = self._waiting.pop(0)
                return ready + [(safety, msg)]
        self._motions[stamp] = msg
        while len(self._motions) > self.keep:
            self._motions.popitem(last=False)
        return []

    def expired(self, now: float) -> list:
        last = max((i + 1 for i, (_, _, deadline) in enumerate(self._waiting) if deadline <= now), default=0)
        return self._release(last)

    def _release(self, count: int) -> list:
        ready = [(msg, None) for _, msg, _ in self._waiting[:count]]
        del self._waiting[:count]
        return ready

    def __len__(self) -> int:
        return len(self._waiting)
