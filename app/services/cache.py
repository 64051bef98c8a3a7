"""A small thread-safe LRU whose values are built once per key even under concurrent requests
(a planner takes about a second to build; two requests must not both build it).

It holds at most ``maxsize`` entries and, when given a ``weigh`` function, at most
``max_weight`` in total (routes are weighed in bytes, so a few long routes cannot fill memory)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

V = TypeVar("V")


class BuildOnceLRU(Generic[V]):
    """``get(key, build)`` returns the cached value or builds it, holding only that key's lock."""

    def __init__(self, maxsize: int, weigh: Callable[[V], int] | None = None, max_weight: int | None = None) -> None:
        self.maxsize = maxsize
        self.weigh = weigh
        self.max_weight = max_weight
        self.weight = 0
        self._weights: dict[Hashable, int] = {}
        self._items: OrderedDict[Hashable, V] = OrderedDict()
        self._lock = threading.Lock()
        self._building: dict[Hashable, threading.Lock] = {}

    def get(self, key: Hashable, build: Callable[[], V]) -> V:
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
            key_lock = self._building.setdefault(key, threading.Lock())
        with key_lock:
            with self._lock:
                if key in self._items:
                    return self._items[key]
            try:
                value = build()
                self.put(key, value)
            finally:
                with self._lock:
                    self._building.pop(key, None)  # a failed build (unknown job) leaves nothing behind
            return value

    def peek(self, key: Hashable) -> V | None:
        """The cached value or None, without building."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
            return None

    def put(self, key: Hashable, value: V) -> None:
        with self._lock:
            self.weight -= self._weights.pop(key, 0)
            self._items[key] = value
            self._items.move_to_end(key)
            if self.weigh is not None:
                self._weights[key] = self.weigh(value)
                self.weight += self._weights[key]
            while len(self._items) > self.maxsize or (
                self.max_weight is not None and self.weight > self.max_weight and len(self._items) > 1
            ):
                old, _ = self._items.popitem(last=False)
                self.weight -= self._weights.pop(old, 0)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._weights.clear()
            self.weight = 0
