"""Process-wide memos and trace counters, written once for every module that keeps one.

* :class:`Memo`: values remembered under a hashable key (bounded; cleared whole when full);
* :class:`ObjectMemo`: values remembered per object (by identity) and key; the object is kept
  with its value, so an ``id()`` is never reused for another object while its entry lives;
* :func:`count_trace` / :func:`trace_counts`: how often each jitted core was traced (a trace is
  a compile); tests assert that a second call with new values of the same shapes adds none.

All are thread-safe (``solve_batch``'s worker threads share them).
"""

from __future__ import annotations

import collections
import threading

__all__ = ["Memo", "ObjectMemo", "count_trace", "trace_counts", "TRACES"]


class Memo:
    """A bounded, thread-safe ``key -> value`` store (``max_entries``; a full store is
    cleared whole: these hold a few dozen small items, and recomputing is always correct)."""

    def __init__(self, max_entries: int = 64):
        self.max_entries = int(max_entries)
        self._data: dict = {}
        self._lock = threading.Lock()

    def get(self, key, default=None):
        with self._lock:
            return self._data.get(key, default)

    def put(self, key, value):
        with self._lock:
            if len(self._data) >= self.max_entries and key not in self._data:
                self._data.clear()
            self._data[key] = value
        return value

    def __contains__(self, key) -> bool:
        with self._lock:
            return key in self._data

    def __len__(self) -> int:
        with self._lock:
            return len(self._data)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()


class ObjectMemo(Memo):
    """A :class:`Memo` keyed by an object's identity plus a hashable key; ``get`` answers
    only for that very object (the object is stored beside its value)."""

    def get(self, obj, key=(), default=None):
        hit = super().get((id(obj), key))
        return hit[1] if hit is not None and hit[0] is obj else default

    def put(self, obj, key, value):
        super().put((id(obj), key), (obj, value))
        return value

    def __contains__(self, obj) -> bool:   # pragma: no cover - use get
        raise TypeError("ObjectMemo: use get(obj, key)")


#: how often each named core was traced, by name (``"multistart.pool"``, ...)
TRACES: collections.Counter = collections.Counter()
_TRACE_LOCK = threading.Lock()


def count_trace(name: str) -> None:
    """Count one trace of the core ``name`` (call it inside the traced function)."""
    with _TRACE_LOCK:
        TRACES[name] += 1


def trace_counts(prefix: str = "") -> dict:
    """A snapshot ``{name: traces}`` of the counters whose name starts with ``prefix``."""
    with _TRACE_LOCK:
        return {k: v for k, v in TRACES.items() if k.startswith(prefix)}
