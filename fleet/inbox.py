"""Where Zenoh callbacks leave what they received, for the main loop to use.

Callbacks run on Zenoh's threads: they only decode, check and store (never solve), so the network is never held
up by a controller. The main loop waits here for what a tick needs.
"""

from __future__ import annotations

import collections
import threading
from typing import Any, Callable, Iterable

import zenoh

from fleet.messages import RejectCounter


HISTORY = 4  # messages kept per key: a fast neighbour may already have published tick k+1 when we read tick k


class Inbox:
    """The last few messages per key, and an ordered queue per key for those whose every message matters (the
    clock, control, formation requests)."""

    def __init__(self, rejects: RejectCounter) -> None:
        self.rejects = rejects
        self._recent: dict[str, collections.deque[dict[str, Any]]] = collections.defaultdict(
            lambda: collections.deque(maxlen=HISTORY))
        self._queues: dict[str, collections.deque[dict[str, Any]]] = collections.defaultdict(collections.deque)
        self._cond = threading.Condition()

    def callback(self, ordered: bool = False) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            msg = self.rejects.decode(key, sample.payload.to_bytes())
            if msg is not None:
                self.put(key, msg, ordered)
        return on_sample

    def put(self, key: str, msg: dict[str, Any], ordered: bool = False) -> None:
        with self._cond:
            if ordered:
                self._queues[key].append(msg)
            else:
                self._recent[key].append(msg)
            self._cond.notify_all()

    def latest(self, key: str) -> dict[str, Any] | None:
        with self._cond:
            recent = self._recent.get(key)
            return recent[-1] if recent else None

    def at_tick(self, key: str, k: int) -> dict[str, Any] | None:
        """The newest message of a key whose tick is at most k (the one of tick k when it has come)."""
        with self._cond:
            for msg in reversed(self._recent.get(key, ())):
                if msg.get("k", -1) <= k:
                    return msg
            return None

    def next_queued_of(self, key: str, timeout: float = 0.0) -> dict[str, Any] | None:
        """The oldest queued message of a key, waiting up to ``timeout`` seconds."""
        with self._cond:
            if not self._cond.wait_for(lambda: bool(self._queues[key]), timeout):
                return None
            return self._queues[key].popleft()

    def newest_queued_of(self, key: str, timeout: float = 0.0) -> tuple[dict[str, Any], int] | None:
        """The newest queued message of a key, dropping older ones (real time: a late vehicle skips to now),
        with how many were skipped."""
        with self._cond:
            if not self._cond.wait_for(lambda: bool(self._queues[key]), timeout):
                return None
            queue = self._queues[key]
            skipped = len(queue) - 1
            msg = queue.pop()
            queue.clear()
            return msg, skipped

    def wait_until(self, ready: Callable[[], bool], timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(ready, timeout)

    def have_tick(self, keys: Iterable[str], k: int) -> bool:
        """Every key has its message of tick k (call inside wait_until, which holds the lock)."""
        return all(any(m.get("k") == k for m in self._recent.get(key, ())) for key in keys)


