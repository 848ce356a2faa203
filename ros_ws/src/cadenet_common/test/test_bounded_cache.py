"""Caches bounded by bytes: eviction by least recent use, oversized values never kept."""
import numpy as np

from cadenet_common.bounded_cache import byte_bounded_cache, ByteBoundedCache


def test_least_recently_used_values_go_first_and_the_total_stays_in_budget():
    cache = ByteBoundedCache(1000)
    for key in "abc":
        cache.put(key, np.zeros(300, np.uint8))
    assert cache.bytes == 900 and len(cache) == 3
    assert cache.get("a") is not None          # a is now the most recent
    cache.put("d", np.zeros(300, np.uint8))     # evicts b, the least recently used
    assert cache.get("b") is None and cache.get("a") is not None and cache.bytes == 900
    cache.put("a", np.zeros(100, np.uint8))     # replacing a value re-counts its bytes
    assert cache.bytes == 700 and cache.evictions == 1


def test_a_value_larger_than_the_budget_is_returned_but_not_kept():
    calls = []

    @byte_bounded_cache(1 << 20)
    def index(n):
        calls.append(n)
        return np.zeros(n, np.uint8)

    assert index(2 << 20).size == 2 << 20 and index(2 << 20).size == 2 << 20
    assert calls == [2 << 20, 2 << 20] and index.cache.bytes == 0
    index(1000)
    index(1000)
    assert calls[-1] == 1000 and len(calls) == 3 and index.cache.bytes == 1000
