"""Where a vehicle's subscriptions leave what they received, for the main loop to hand to its node.

Three ways in, by what a key carries (``subscribe(..., how)``):
- QUEUE (the clock, control, formation requests): a Python callback decodes, checks and queues every message in
  order; the clock is what wakes the loop;
- LATEST (the formation: rare): a callback keeps the last few, in arrival order, so that a flood of garbage on
  the key is refused and counted there and cannot push a good message out;
- CHANNEL (the plans of the leader and the neighbours: most of the traffic, five a tick): a bounded Zenoh FIFO
  fills without waking any Python thread, and the main loop drains and decodes it, handing each message to the
  key's handler (the vehicle node's ``hear_plan``). A callback per plan would wake a Python thread and hand the
  interpreter lock over for every sample; on two cores shared by dozens of vehicles that cost more than the
  decoding. The loop drains whenever it waits (for a tick's plans, for the clock: at least every DRAIN_EVERY_S).
  A FIFO loses nothing: a flood that fills one between two drains holds up this session's deliveries until the
  loop drains (the router then drops what was sent to be dropped, the default, and holds what was sent to be
  kept, as every fleet message is), so a genuine plan is never pushed out by copies and a tick never flies on an
  older plan than the one it names.
Nothing here solves anything: the callbacks decode and queue, and only a flood that fills a FIFO while the loop
serves a tick holds this session's deliveries up, until that tick is served.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any, Callable

import zenoh

from fleet.messages import RejectCounter


HISTORY = 4  # messages kept per LATEST key between two looks
QUEUE, LATEST, CHANNEL = "queue", "latest", "channel"
CHANNEL_DEPTH = 1024  # samples a plan key holds between drains (4 MB of plans at most; a tick brings one or two)
POLL_S = 0.0002  # s before the first second look at the data channels while a tick's inputs are on their way
MAX_POLL_S = 0.005  # s between looks, at most, however long the wait
DRAIN_EVERY_S = 0.05  # s between drains, at most, while the loop waits for a queued key (the clock wakes it)


class Inbox:
    """The last few messages per key, and an ordered queue per key for those whose every message matters (the
    clock, control, formation requests)."""

    def __init__(self, rejects: RejectCounter) -> None:
        self.rejects = rejects
        self._recent: dict[str, collections.deque[dict[str, Any]]] = collections.defaultdict(
            lambda: collections.deque(maxlen=HISTORY))
        self._queues: dict[str, collections.deque[dict[str, Any]]] = collections.defaultdict(collections.deque)
        self._cond = threading.Condition()
        self._channels: dict[str, Any] = {}

    def subscribe(self, session: zenoh.Session, key: str, how: str,
                  handler: Callable[[dict[str, Any]], None] | None = None) -> zenoh.Subscriber:
        """Subscribe to ``key`` one of the three ways (QUEUE, LATEST, CHANNEL) of the module's docstring; a
        CHANNEL key's decoded messages go to ``handler`` when drained."""
        if how not in (QUEUE, LATEST, CHANNEL):
            raise ValueError(f"how must be {QUEUE!r}, {LATEST!r} or {CHANNEL!r}, not {how!r}")
        if (how == CHANNEL) != (handler is not None):
            raise ValueError("a handler is given for a CHANNEL key, and only for one")
        if how != CHANNEL:
            return session.declare_subscriber(key, self.callback(ordered=how == QUEUE))
        subscriber = session.declare_subscriber(key, zenoh.handlers.FifoChannel(CHANNEL_DEPTH))
        self._channels[key] = (subscriber.handler, handler)
        return subscriber

    def drain(self) -> None:
        """Decode what the channels hold and hand it to their handlers (the caller's thread does the work)."""
        for key, (channel, handler) in self._channels.items():
            while (sample := channel.try_recv()) is not None:
                msg = self.rejects.decode(key, sample.payload.to_bytes())
                if msg is not None:
                    handler(msg)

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

    def take_recent(self, key: str) -> list[dict[str, Any]]:
        """The messages a LATEST key holds, oldest first, taken out (the next look sees only newer ones)."""
        with self._cond:
            recent = self._recent.pop(key, ())
            return list(recent)

    def next_queued_of(self, key: str, timeout: float = 0.0) -> dict[str, Any] | None:
        """The oldest queued message of a key, waiting up to ``timeout`` seconds (draining the channels)."""
        if not self._wait_queued(key, timeout):
            return None
        with self._cond:
            return self._queues[key].popleft()

    def newest_queued_of(self, key: str, timeout: float = 0.0) -> tuple[dict[str, Any], int] | None:
        """The newest queued message of a key, dropping older ones (real time: a late vehicle skips to now),
        with how many were skipped."""
        if not self._wait_queued(key, timeout):
            return None
        with self._cond:
            queue = self._queues[key]
            skipped = len(queue) - 1
            msg = queue.pop()
            queue.clear()
            return msg, skipped

    def _wait_queued(self, key: str, timeout: float) -> bool:
        """Whether ``key`` has a queued message within ``timeout`` s, draining the channels at least every
        DRAIN_EVERY_S meanwhile: a full one must never hold up the message waited for (whose callback wakes the
        wait). Only the loop's thread takes queued messages: one seen here is still there for the caller."""
        return self.wait_until(lambda: bool(self._queues[key]), timeout, DRAIN_EVERY_S, DRAIN_EVERY_S)

    def wait_until(self, ready: Callable[[], bool], timeout: float, poll: float = POLL_S,
                   max_poll: float = MAX_POLL_S) -> bool:
        """Drain the channels until ``ready()``, or ``timeout`` seconds have passed; looking again after ``poll``
        s, doubling up to ``max_poll``, or when a callback queues a message. ``ready`` is asked under the lock
        that callbacks queue under, so that none of them is missed between the look and the wait."""
        end = time.monotonic() + timeout
        while True:
            self.drain()
            with self._cond:
                if ready():
                    return True
                remaining = end - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(min(poll, remaining))
            poll = min(2 * poll, max_poll)  # a long wait (the slowest vehicle) costs few looks, a short one none
