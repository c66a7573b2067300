"""A newest-only handoff between threads: one slot that a producer overwrites and a consumer waits on.

Where a backlog would only add age (a control point computed on after a newer one has arrived is a command
from the past), a queue is the wrong tool: the slot holds the latest item only, counts the ones it replaced
unread, and never grows. The consumer blocks on a condition (no polling) until an item is there, a timeout
passes, or the slot is closed.
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class LatestSlot(Generic[T]):
    """Holds at most one item; :meth:`put` replaces an unread one, :meth:`take` waits for one. Thread-safe."""

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._item: T | None = None
        self._full = False
        self._closed = False
        self.superseded = 0
        """Items replaced before they were taken."""

    def put(self, item: T) -> None:
        """Store ``item`` (replacing an unread one, which is counted) and wake the consumer; ignored once closed."""
        with self._cond:
            if self._closed:
                return
            self.superseded += self._full
            self._item, self._full = item, True
            self._cond.notify()

    def take(self, timeout_s: float | None = None) -> T | None:
        """The latest item, waiting up to ``timeout_s`` (s; ``None``: until one comes or the slot is closed);
        ``None`` on timeout or once closed."""
        with self._cond:
            if not self._full and not self._closed:
                self._cond.wait_for(lambda: self._full or self._closed, timeout_s)
            if not self._full:
                return None
            item, self._item, self._full = self._item, None, False
            return item

    def close(self) -> None:
        """Wake the consumer for good: :meth:`take` returns what is left, then ``None``; later puts are dropped."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        with self._cond:
            return self._closed
