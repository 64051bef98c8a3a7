"""The route caches' LRU: one build per key under concurrency, and a failed build is not remembered."""

from __future__ import annotations

import threading
import time

import pytest

from app.services.cache import BuildOnceLRU


def test_concurrent_gets_build_once() -> None:
    cache: BuildOnceLRU[int] = BuildOnceLRU(4)
    calls = []

    def build() -> int:
        calls.append(1)
        time.sleep(0.05)
        return 7

    results: list[int] = []
    threads = [threading.Thread(target=lambda: results.append(cache.get("k", build))) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == [7] * 8 and len(calls) == 1


def test_a_failed_build_is_retried_and_leaves_no_trace() -> None:
    cache: BuildOnceLRU[int] = BuildOnceLRU(4)

    def fail() -> int:
        raise LookupError("unknown job")

    for _ in range(3):
        with pytest.raises(LookupError):
            cache.get("missing", fail)
    assert cache.peek("missing") is None and not cache._building  # unknown ids must not pile up
    assert cache.get("missing", lambda: 3) == 3


def test_least_recently_used_goes_first() -> None:
    cache: BuildOnceLRU[int] = BuildOnceLRU(2)
    cache.put("a", 1)
    cache.put("b", 2)
    assert cache.peek("a") == 1  # "a" is now the most recent
    cache.put("c", 3)
    assert cache.peek("b") is None and cache.peek("a") == 1 and cache.peek("c") == 3
