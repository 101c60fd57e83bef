"""The water between vehicles as an acoustic modem network sees it.

Submerged vehicles do not share a radio network: they talk through acoustic modems, which carry tens of bytes a
packet and, sharing one channel, one packet every few seconds per vehicle. A formation whose followers track the
leader's state at every control tick over an ideal link meets, in the water, a state that is seconds old, arrives
seldom and is sometimes lost. This module models that channel, as pure numerics the runtime consults:

* time-division half-duplex access (TDMA, the usual scheme of small AUV networks: one modem transmits at a time,
  so the vehicles take turns by a fixed schedule): a cycle of ``order`` slots of ``slot_s`` seconds each, a vehicle
  transmitting once at the first control tick of each of its slots (a vehicle may hold several slots a cycle; by
  default the leader holds every other slot, so its state, which every follower tracks, goes out most often);
* propagation delay: the modem's own latency (framing, coding, detection) plus the range over the speed of sound
  (about 1500 m/s in sea water, so 1/3 s per 500 m), one figure for the whole water column (no ray bending);
* range-dependent loss: each packet to each recipient is lost with a probability linear in range, from
  ``loss_at_0`` to ``loss_at_range`` at ``range_m`` and on beyond it (a first-order stand-in for the fall of the
  signal-to-noise ratio with spreading and absorption), independently per packet and recipient, drawn from a
  generator seeded by the run's seed and the packet's identity alone, so a packet's fate does not depend on what
  else happened in the run or on the order in which the runtime asks.

What the runtime does with a silent leader (``leader_timeout_s``, ``leader_lost_s``) and how it grows the
uncertainty of a state predicted from an old packet (``prediction_growth_mps``) are its own; the table carries
them so that one ``[link]`` table says everything about the link.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from msgspec import Meta

from vehicles.schema import Config, Count, Id, NonNegative, Positive

Probability = Annotated[float, Meta(ge=0.0, le=1.0)]
PayloadBytes = Annotated[int, Meta(ge=8, le=1024)]
_TOLERANCE = 1e-9  # of a tick: a time this close before a tick is at it (floats of slot_s, ts, times)


class Silence(Config):
    """A vehicle whose modem sends nothing from ``from_s`` until ``to_s`` (a fault of the modem, or a quiet period
    by design): its packets of those times go nowhere."""

    id: Id
    from_s: NonNegative
    to_s: Positive

    def check(self) -> None:
        if self.to_s <= self.from_s:
            raise ValueError(f"to_s: expected after from_s ({self.from_s:g} s), got {self.to_s:g}")


class LinkConfig(Config):
    """A scenario's ``[link]`` table: ``ideal`` (every message at every tick, as the runtime's own transport) or an
    ``acoustic`` channel (module docstring)."""

    kind: Literal["ideal", "acoustic"] = "ideal"
    sound_speed: Positive = 1500.0  # m/s
    latency_s: NonNegative = 0.5  # s: the modem's own, added to the propagation time
    slot_s: Positive = 2.0  # s per slot of the time-division cycle
    order: list[Id] = []  # the slots of one cycle by vehicle id (repeats allowed); empty: leader before each follower
    payload_bytes: PayloadBytes = 32  # bytes a packet carries
    loss_at_0: Probability = 0.1  # probability of losing a packet at 0 m ...
    loss_at_range: Probability = 0.3  # ... and at range_m, linear in range (on beyond it), clipped to [0, 1]
    range_m: Positive = 500.0  # m
    seed: Count = 0  # of the losses
    leader_timeout_s: Positive = 20.0  # s without a leader's packet: the leader counts as silent ...
    leader_lost_s: Positive = 60.0  # ... and as lost
    prediction_growth_mps: NonNegative = 0.05  # m per s of age: growth of the uncertainty of the leader predicted
    # from its packet (it flies the inputs the packet says)
    neighbour_growth_mps: NonNegative = 0.8  # m per s of age: the same of a neighbour (it manoeuvres to its slot,
    # which no packet says how)
    silences: list[Silence] = []  # vehicles whose modems are quiet for a while

    def check(self) -> None:
        if self.leader_lost_s <= self.leader_timeout_s:
            raise ValueError(f"leader_lost_s: expected more than leader_timeout_s ({self.leader_timeout_s:g} s), "
                             f"got {self.leader_lost_s:g}")


@dataclass(frozen=True)
class Delivery:
    """One packet to one recipient: when it left and from how far, how long it took, when it arrives, and whether
    it is lost (then it never arrives; ``arrival_t`` is when it would have)."""

    sender: str
    recipient: str
    sent_t: float  # s
    range_m: float  # m, sender to recipient when it left
    delay_s: float  # s: latency plus range over the speed of sound
    arrival_t: float  # s
    lost: bool


def _range(value: float, what: str) -> float:
    """A range as a float, or a ValueError naming ``what`` if it is not a finite non-negative number."""
    r = float(value)
    if not (math.isfinite(r) and r >= 0.0):
        raise ValueError(f"{what}: expected a finite range >= 0 m, got {value!r}")
    return r


class AcousticLink:
    """The acoustic channel of one formation, sampled at the control period ``ts`` (module docstring)."""

    def __init__(self, config: LinkConfig, ts: float, leader: str, followers: Sequence[str]) -> None:
        if not (math.isfinite(ts) and ts > 0.0):
            raise ValueError(f"ts: expected a finite control period > 0 s, got {ts!r}")
        vehicles = [leader, *followers]
        if len(set(vehicles)) != len(vehicles):
            raise ValueError(f"vehicles: ids must be unique, got {vehicles}")
        if config.slot_s < ts:
            raise ValueError(f"slot_s: expected at least the control period ts ({ts:g} s), so that every slot "
                             f"holds a control tick, got {config.slot_s:g}")
        order = list(config.order) or [v for f in followers for v in (leader, f)] or [leader]
        unknown = [v for v in order if v not in vehicles]
        if unknown:
            raise ValueError(f"order: {', '.join(repr(v) for v in dict.fromkeys(unknown))} not a vehicle of the "
                             f"formation ({', '.join(vehicles)})")
        strangers = [q.id for q in config.silences if q.id not in vehicles]
        if strangers:
            raise ValueError(f"silences: {', '.join(repr(v) for v in strangers)} not a vehicle of the formation")
        silent = [v for v in vehicles if v not in order]
        if silent:
            raise ValueError(f"order: {', '.join(repr(v) for v in silent)} without a slot: every vehicle needs one "
                             f"to transmit")
        self.config = config
        self.ts = float(ts)
        self.leader = leader
        self.followers = list(followers)
        self.order = order
        self._index = {v: i for i, v in enumerate(vehicles)}

    def silenced(self, vid: str, t: float) -> bool:
        """Whether ``vid``'s modem is quiet at time t (a ``silences`` entry holds it)."""
        return any(q.id == vid and q.from_s <= t < q.to_s for q in self.config.silences)

    @property
    def cycle_s(self) -> float:
        """Seconds of one cycle of the time-division schedule."""
        return len(self.order) * self.config.slot_s

    def _slot_tick(self, m: int) -> int:
        """The first tick at or after the start of slot ``m`` (counted from 0 over all cycles), computed from ``m``
        itself so that it never depends on accumulated floats."""
        return math.ceil(m * self.config.slot_s / self.ts - _TOLERANCE)

    def _known(self, vid: str) -> None:
        if vid not in self._index:
            raise ValueError(f"{vid!r} is not a vehicle of the formation ({', '.join(self._index)})")

    def sends(self, vid: str, k: int) -> bool:
        """Whether ``vid`` transmits at tick ``k`` (time ``k * ts``): the first tick of one of its slots."""
        self._known(vid)
        if k < 0:
            return False
        m0 = math.floor(k * self.ts / self.config.slot_s)
        # slots are at least a tick long, so at most one slot starts its transmission at tick k: m0 or a neighbour
        for m in (m0 - 1, m0, m0 + 1):
            if m >= 0 and self._slot_tick(m) == k:
                return self.order[m % len(self.order)] == vid
        return False

    def transmit_ticks(self, vid: str, k0: int, k1: int) -> list[int]:
        """The ticks in ``[k0, k1)`` at which ``vid`` transmits."""
        self._known(vid)
        ticks: list[int] = []
        m = max(0, math.floor(max(k0, 0) * self.ts / self.config.slot_s) - 1)
        while (k := self._slot_tick(m)) < k1:
            if k >= k0 and self.order[m % len(self.order)] == vid:
                ticks.append(k)
            m += 1
        return ticks

    def loss_probability(self, range_m: float) -> float:
        """The probability of losing a packet over ``range_m`` metres: linear from ``loss_at_0`` at 0 m to
        ``loss_at_range`` at the table's ``range_m``, on beyond it, clipped to [0, 1]."""
        r = _range(range_m, "range_m")
        c = self.config
        p = c.loss_at_0 + (c.loss_at_range - c.loss_at_0) * r / c.range_m
        return min(1.0, max(0.0, p))

    def propagate(self, sender: str, sent_t: float, packet_no: int, ranges: Mapping[str, float]) -> list[Delivery]:
        """The fate of packet ``packet_no`` of ``sender``, sent at ``sent_t``, at each recipient of ``ranges``
        (recipient -> range in metres when it left), in the mapping's order. Whether it is lost is drawn from a
        generator seeded only by the seed, the sender's and recipient's indices in [leader, *followers] and
        ``packet_no``: the same packet meets the same fate whatever else the run does."""
        self._known(sender)
        if not math.isfinite(sent_t):
            raise ValueError(f"sent_t: expected a finite time, got {sent_t!r}")
        if isinstance(packet_no, bool) or int(packet_no) != packet_no or packet_no < 0:
            raise ValueError(f"packet_no: expected an integer >= 0, got {packet_no!r}")
        c = self.config
        i = self._index[sender]
        deliveries = []
        for recipient, value in ranges.items():
            self._known(recipient)
            if recipient == sender:
                raise ValueError(f"ranges: {sender!r} is the sender: a vehicle does not send to itself")
            r = _range(value, f"ranges[{recipient!r}]")
            delay = c.latency_s + r / c.sound_speed
            draw = np.random.default_rng([c.seed, i, self._index[recipient], int(packet_no)]).random()
            deliveries.append(Delivery(sender=sender, recipient=recipient, sent_t=float(sent_t), range_m=r,
                                       delay_s=delay, arrival_t=float(sent_t) + delay,
                                       lost=bool(draw < self.loss_probability(r))))
        return deliveries

    def delivery_tick(self, arrival_t: float) -> int:
        """The first tick ``k`` with ``k * ts >= arrival_t``: when a packet arriving then is there to use."""
        if not math.isfinite(arrival_t):
            raise ValueError(f"arrival_t: expected a finite time, got {arrival_t!r}")
        return math.ceil(arrival_t / self.ts - _TOLERANCE)
