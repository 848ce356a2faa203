"""
Caches bounded by bytes, not entries.

A cache keyed by frame size holds as much memory as its largest frames: eight entries of a 16 Mpx
frame's per-pixel index are 1 GB. Every cache of the runtime packages is one of these, with a byte
budget: least recently used entries are evicted until the total fits, and a value larger than the
whole budget is computed and returned but never kept.
"""
from __future__ import annotations

from collections import OrderedDict
import functools
import threading
from typing import Callable, Hashable

import numpy as np


def nbytes_of(value) -> int:
    """Return the bytes a cached value holds (numpy arrays and tuples of them; 0 for anything else)."""
    if isinstance(value, np.ndarray):
        return int(value.nbytes)
    if isinstance(value, (tuple, list)):
        return sum(nbytes_of(v) for v in value)
    return 0


class ByteBoundedCache:
    """A thread-safe least-recently-used mapping whose values hold at most ``max_bytes`` together."""

    def __init__(self, max_bytes: int, size_of: Callable[[object], int] = nbytes_of):
        if max_bytes < 0:
            raise ValueError(f"max_bytes must be >= 0, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self._size_of = size_of
        self._items: OrderedDict = OrderedDict()  # key -> (value, bytes)
        self._lock = threading.Lock()
        self.bytes = 0
        self.hits = 0
        self.misses = 0
        self.evictions = 0

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: Hashable, default=None):
        with self._lock:
            item = self._items.get(key)
            if item is None:
                self.misses += 1
                return default
            self._items.move_to_end(key)
            self.hits += 1
            return item[0]

    def put(self, key: Hashable, value) -> None:
        """Keep ``value`` unless it alone exceeds the budget; evict the least recently used to fit."""
        size = self._size_of(value)
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self.bytes -= old[1]
            if size > self.max_bytes:
                return
            self._items[key] = (value, size)
            self.bytes += size
            while self.bytes > self.max_bytes:
                _, (_, evicted) = self._items.popitem(last=False)
                self.bytes -= evicted
                self.evictions += 1

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self.bytes = 0


def return_large_blocks_to_the_system(threshold: int = 4 << 20) -> bool:
    """
    Have glibc serve allocations from ``threshold`` bytes up with mmap, so their memory is returned when freed.

    glibc raises its mmap threshold as large blocks are freed (up to 32 MB), after which frame-sized
    arrays come from the heap and their memory stays with the process: a node fed frames of many
    sizes keeps growing. Pinning the threshold (``mallopt(M_MMAP_THRESHOLD)``, which also disables
    the dynamic adjustment) keeps what a node holds to what it uses. Returns False where there is no
    glibc (nothing changed).
    """
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_mmap_threshold = -3
    return bool(libc.mallopt(m_mmap_threshold, int(threshold)))


def byte_bounded_cache(max_bytes: int):
    """Decorate a pure function of hashable arguments with a :class:`ByteBoundedCache` of ``max_bytes``."""
    def decorate(function):
        cache = ByteBoundedCache(max_bytes)

        @functools.wraps(function)
        def cached(*args):
            value = cache.get(args)
            if value is None:
                value = function(*args)
                cache.put(args, value)
            return value

        cached.cache = cache
        return cached
    return decorate
