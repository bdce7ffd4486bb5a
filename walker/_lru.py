"""A small thread-safe least-recently-used cache for the walker's precomputed banks.

The model banks of posture recognition (:func:`walker.recognize.model_bank`)
and the local banks of the anchor search (:mod:`walker.hwta.anchors`) are
costly to build (hundreds of renders) and reused by every capture with the
same prior, direction and settings. A long-running process (the walker
service) meets many keys over a day, so the caches keep only the
``maxsize`` most recently used entries.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

__all__ = ["LRUCache"]

V = TypeVar("V")


class LRUCache(Generic[V]):
    """Mapping of hashable keys to values, holding at most ``maxsize`` entries.

    Parameters
    ----------
    maxsize : int
        Largest number of entries (at least 1); the least recently used
        entry is dropped when a new one would exceed it.

    Examples
    --------
    >>> cache = LRUCache[int](maxsize=2)
    >>> cache.get_or_build("a", lambda: 1), cache.get_or_build("b", lambda: 2)
    (1, 2)
    >>> _ = cache.get("a")  # "a" is now the most recently used
    >>> cache.put("c", 3)
    >>> sorted(cache.keys())
    ['a', 'c']
    """

    def __init__(self, maxsize: int) -> None:
        if int(maxsize) < 1:
            raise ValueError(f"maxsize must be at least 1, got {maxsize}")
        self.maxsize = int(maxsize)
        self._data: OrderedDict[Hashable, V] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._data

    def keys(self) -> list[Hashable]:
        """The keys, least recently used first."""
        with self._lock:
            return list(self._data)

    def values(self) -> list[V]:
        """The values, least recently used first."""
        with self._lock:
            return list(self._data.values())

    def get(self, key: Hashable) -> V | None:
        """The value for ``key`` (now the most recently used), or None."""
        with self._lock:
            value = self._data.get(key)
            if value is not None:
                self._data.move_to_end(key)
            return value

    def put(self, key: Hashable, value: V) -> None:
        """Store ``value``, dropping the least recently used entries beyond ``maxsize``."""
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)

    def get_or_build(self, key: Hashable, build: Callable[[], V]) -> V:
        """The cached value, or ``build()`` stored under ``key``.

        ``build`` runs outside the lock: two threads asking for the same new
        key may both build it (the results are equal; one is kept).
        """
        value = self.get(key)
        if value is None:
            value = build()
            self.put(key, value)
        return value

    def clear(self) -> None:
        """Drop every entry."""
        with self._lock:
            self._data.clear()
