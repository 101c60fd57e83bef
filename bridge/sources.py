"""Whose message is it: the vehicle's, a copy of its stream on a second route, or a second vehicle's.

On a listening link (UDP, or a TCP server) the bridge hears every sender. Messages that carry the vehicle's system
and component ids normally come from one address, the vehicle's (pinned at its first heartbeat). From another
address they are one of:

- a copy: the same stream reaching the bridge by a second route (BlueOS's "GCS Client Link" and a UDP client
  endpoint both pointing at this computer), byte for byte, so with the same MAVLink sequence number, message id
  and checksum (which covers the payload) as a message from the vehicle's address within MATCH_S (in either
  order). A twin streaming the same messages in the same order can match the sequence number and id by chance,
  never the payload's checksum as well;
- the vehicle itself at a new port of the same host (its MAVLink router restarted, its TCP connection was made
  again): followed only at a heartbeat, when the old address has been silent for the heartbeat timeout, and
  never once a twin has been heard. A new host is never taken for the vehicle: each vehicle has its own computer
  and address, and a new one is another vehicle as far as the bridge can tell;
- a twin: another vehicle with the same ids (every BlueROV2 ships as system 1). Its messages never count as the
  vehicle's, nothing is sent to it, and while it is heard the bridge holds neutral (the user must give each vehicle
  its own SYSID_THISMAV). Once a twin has been heard the bridge never follows the vehicle to a new address: it
  could not tell the two apart.

A twin is told by its stream, not by one message: an address is a twin's once, within TWIN_WINDOW_S, at least
TWIN_MIN of its messages went unmatched while the vehicle's own stream went on (the vehicle sent something after
them), and they outnumber that address's copies. So a packet lost on the vehicle's own route, whose copy on the
second route then has nothing to match, makes no twin; nor does the vehicle itself at its new port, whose messages
come after its old address fell silent and which is followed at its next heartbeat.

Pure bookkeeping, no I/O: the bridge's MAVLink thread calls it under the bridge's lock.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Hashable

MATCH_S = 1.0  # s within which a copy on a second route arrives after (or before) the original
TWIN_MIN = 3  # unmatched messages of one address, heard while the vehicle's own stream went on, that make a twin
TWIN_WINDOW_S = 5.0  # s over which they, and that address's copies, are counted

Address = tuple[str, int]
OWN, COPY, OTHER = "own", "copy", "other"


class VehicleSources:
    def __init__(self) -> None:
        self.address: Address | None = None  # the vehicle's
        self.copies = 0  # messages dropped as copies of the vehicle's own
        self.twin_messages = 0  # messages of the vehicle's ids from another address that were not copies
        self.twin: tuple[Address, float] | None = None  # a twin's address and when its last message came
        self.twin_heard = False
        self._own: deque[tuple[float, Hashable]] = deque()  # (time, key) of the vehicle's recent messages
        self._own_keys: dict[Hashable, int] = {}
        self._pending: dict[Hashable, tuple[float, Address, int]] = {}  # another address's messages not yet
        # matched: when the first came, from where, how many
        self._own_last = -math.inf  # when the vehicle's own address was last heard
        self._unmatched: dict[Address, deque[float]] = {}  # by address: times of its unmatched messages heard while
        # the vehicle's stream went on, within TWIN_WINDOW_S
        self._copied: dict[Address, deque[float]] = {}  # by address: times of its copies, within TWIN_WINDOW_S

    def classify(self, address: Address | None, key: Hashable, now: float, heartbeat: bool,
                 silent_for: float, timeout: float) -> str:
        """OWN (the vehicle's; a first heartbeat or a move pins ``address``), COPY or OTHER (see the module).
        ``key``: the message's (sequence number, message id, checksum); ``silent_for``: seconds since the
        vehicle's last heartbeat; ``timeout``: the heartbeat timeout."""
        self._prune(now)
        if address is None:  # a point-to-point link (serial, udpout, TCP client): only the vehicle is there
            return OWN
        if self.address is None:
            if not heartbeat:
                return OTHER  # nothing is taken for the vehicle's before its heartbeat says where it is
            self.address = address
        if address == self.address:
            self._remember(now, key)
            self._own_last = now
            if (pending := self._pending.pop(key, None)) is not None:  # its copy came first
                self.copies += 1
                self.twin_messages -= 1
                self._copied.setdefault(pending[1], deque()).append(now)
            return OWN
        if key in self._own_keys:
            self.copies += 1
            self._copied.setdefault(address, deque()).append(now)
            return COPY
        if heartbeat and silent_for > timeout and not self.twin_heard and address[0] == self.address[0]:
            self.address = address  # the vehicle moved
            self._pending.clear()
            self._remember(now, key)
            self._own_last = now
            return OWN
        when, _, repeats = self._pending.get(key, (now, address, 0))  # the first time counts: a repeated key must
        self._pending[key] = (when, address, repeats + 1)  # not stay young, and each repeat is one more message
        self.twin_messages += 1
        return OTHER

    def twin_now(self, now: float, timeout: float) -> tuple[Address, float] | None:
        """The twin heard within ``timeout`` (a message of another address unmatched for MATCH_S is a twin's)."""
        self._prune(now)
        return self.twin if self.twin is not None and now - self.twin[1] <= timeout + MATCH_S else None

    def _remember(self, now: float, key: Hashable) -> None:
        self._own.append((now, key))
        self._own_keys[key] = self._own_keys.get(key, 0) + 1

    def _prune(self, now: float) -> None:
        while self._own and now - self._own[0][0] > MATCH_S:
            _, key = self._own.popleft()
            left = self._own_keys[key] - 1
            if left:
                self._own_keys[key] = left
            else:
                del self._own_keys[key]
        for key, (when, address, repeats) in list(self._pending.items()):
            if now - when > MATCH_S:  # never matched: not a copy
                del self._pending[key]
                if self._own_last > when:  # and the vehicle's own stream went on meanwhile
                    self._unmatched.setdefault(address, deque()).extend([when] * repeats)
        for counts in (self._unmatched, self._copied):
            for address, times in list(counts.items()):
                while times and now - times[0] > TWIN_WINDOW_S:
                    times.popleft()
                if not times:
                    del counts[address]
        for address, times in self._unmatched.items():
            if len(times) >= TWIN_MIN and len(times) > len(self._copied.get(address, ())):
                self.twin_heard = True
                if self.twin is None or times[-1] >= self.twin[1]:
                    self.twin = (address, times[-1])
