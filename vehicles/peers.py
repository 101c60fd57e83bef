"""The other vehicles as one vehicle knows them through the water: from their acoustic packets alone.

Over an acoustic link (vehicles/link.py) a follower never receives the leader's plan: it hears a compact packet of
the leader's state and current inputs every few seconds, late by the sound's travel and the modem's latency, or not
at all (vehicles/packets.py). The leader flies piecewise-constant inputs, so a packet determines its plan: the
follower rolls the leader's own model forward from the packet's state under those inputs (and the part of the
leader's program the leader announces), in the water as the leader's packets show it. Each packet that follows one
of the same inputs says where the earlier one's prediction went wrong, and a fraction ``CURRENT_GAIN`` of the
correction that miss asks for goes into the current the predictions are made in and into a body-fixed yaw moment,
for what the leader's hull and fins do that its model does not (a leader that turns wider than its model). The
follower's own estimate of the water would not do: it absorbs the follower's own errors, and centimetres a second
of it are decimetres at the slot. Between packets that prediction stands, its ``spread`` growing with its age
(``prediction_growth_mps``), so that the follower's controller keeps ever more room from a leader it knows ever
less well. A leader that is not flying a program (a mission, a pilot) is predicted by its motion held
(``Plan.from_state``).

A neighbour's packet is its compact state. A follower flies to its slot, which every follower knows (the schedule,
and the leader as predicted), so a neighbour is predicted closing on its slot from where its packet put it: its
offset from the leader follows the schedule's with the time constant ``CLOSING_S``, and the motion its packet shows
beyond that goes on, fading over ``MANOEUVRE_S``. During an exchange of sides that says where it goes, which its
motion held would not. The prediction carries a clearance that grows with the packet's age, for the separation
constraints, up to ``MAX_CLEARANCE_M``, in proportion to how far off its slot the neighbour is predicted to be (up
to ``SETTLED_GAP_M``): a neighbour settled in its slot flies where its slot is, however old its packet, and the
room kept from it must not push its neighbours off theirs (in line astern, slots are 8 m apart). And two followers
that keep clear of each other alike do the same thing at once (both dive under the leader they cross behind): the
right of way is the follower's whose id sorts first, which keeps no room beyond the separation from the others,
while they keep it from it.

Before any packet, every vehicle is where the scenario starts it (loaded before the dive, like the formation
schedule): that is the first thing a vehicle knows of the others, at tick 0.

The leader's packets also carry the formation in force: its index in the preloaded set and the leader's sequence
number of it (modulo 16). A follower that hears a newer one takes that formation; one that has not heard it keeps
the one it knows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from vehicles.arrays import all_finite
from vehicles.control.leader import PLAN_STEP_S, LeaderProgram, programmed_input
from vehicles.control.reference import Plan, horizon_steps
from vehicles.formation import FormationSchedule
from vehicles.frames import ned_to_level, offsets_to_ned, rzyx, wrap_angle
from vehicles.link import AcousticLink, LinkConfig
from vehicles.models import VehicleModel, make_env
from vehicles.models.dynamics import rollout
from vehicles.packets import LEADER, STATE, CompactState, PacketError, PacketLayout

MAX_CLEARANCE_M = 5.0  # m: the most room kept from a neighbour beyond the separation (more would push followers off
# slots that are farther apart than that, as an old packet of a neighbour in a turn did)
SETTLED_GAP_M = 2.0  # m off its slot over the horizon: a neighbour this far or farther gets the whole clearance
CLOSING_S = 12.0  # s: how fast a neighbour is predicted to close on its slot (measured: about this in an exchange)
MANOEUVRE_S = 5.0  # s: how long a neighbour is predicted to keep the motion its packet shows beyond the lag's
CURRENT_GAIN = 0.5  # of the correction a prediction's miss asks for, taken into the current the leader is predicted in
SENSITIVITY_STEP_MPS = 0.01  # m/s: the nudge of the current by which a miss's sensitivity to it is measured
MOMENT_STEP_NM = 0.5  # N m: the same of the yaw moment
LEARN_WITHIN_S = 30.0  # s: two packets further apart than this teach nothing of the current
SEQ_MODULUS = 16  # the formation's sequence number travels modulo this
MAX_FORMATIONS = 16  # a packet names a formation of the preloaded set by 4 bits
MAX_PACKET_PHASES = 64  # and the phase in force by 6
SEQ_AHEAD = SEQ_MODULUS // 2  # a sequence number up to this many ahead of the one held is newer; beyond, older


@dataclass(frozen=True)
class Heard:
    """The newest packet of one sender: its decoded state and the time its state is of."""

    state: CompactState
    t: float


def leader_layout(model: VehicleModel) -> PacketLayout:
    """The leader's packet: its state and its model's inputs."""
    return PacketLayout(model.input_lower, model.input_upper)


STATE_LAYOUT = PacketLayout((), ())  # a follower's packet: its state alone (its neighbours hold its motion)


def start_packet(kind: int, k: int, x0: np.ndarray, inputs: np.ndarray) -> CompactState:
    """What every vehicle knows of another before hearing it: the scenario's start state, as a packet of tick k."""
    x0 = np.asarray(x0, dtype=float)
    nu = x0[6:12].copy()
    nu[3:5] = 0.0  # p and q are not carried
    return CompactState(kind, k, x0[0:6].copy(), nu, np.asarray(inputs, dtype=float))


class LeaderReplica:
    """The leader's plan rebuilt from one of its packets (module docstring)."""

    def __init__(self, model: VehicleModel, ts: float, n_p: int, program: LeaderProgram | None = None,
                 announce: float = 0.0) -> None:
        self.model, self.ts, self.n_p = model, ts, n_p
        self.program, self.announce = program, announce

    def state_of(self, s: CompactState) -> np.ndarray:
        """The model's full state from a packet: its eta and nu, the actuators where its inputs hold them."""
        x = np.zeros(self.model.n_state)
        x[0:6], x[6:12] = s.eta, s.nu
        if self.model.command_of_actuators is None:  # the actuator states are the commands they follow
            x[self.model.actuator_slice] = s.inputs
        return x

    def plan(self, heard: Heard, until: float, current: np.ndarray, growth_mps: float,
             yaw_moment: float = 0.0) -> Plan:
        """The predicted trajectory from the packet's time to at least ``until``, in a uniform ``current`` (NED,
        m/s) and under a body-fixed ``yaw_moment`` (N m: what the leader's hull and fins do that its model does
        not), its spread growing by ``growth_mps`` per second of age."""
        t0, x = heard.t, self.state_of(heard.state)
        n = max(self.n_p, int(math.ceil((until - t0) / self.ts - 1e-9)))
        times = t0 + horizon_steps(self.ts, n)
        if self.program is None or self.model.command_of_actuators is not None:
            plan = Plan.from_state(t0, x[0:6], x[6:12], n * self.ts, self.ts)
        else:
            inputs = np.array([self._input_at(heard, s) for s in times[:-1]])
            envs = np.tile(make_env(current, tau_ext=(0.0, 0.0, 0.0, 0.0, 0.0, yaw_moment)), (n, 1))
            states = rollout(self.model.model_id, x, inputs, envs, self.model.params, self.ts, PLAN_STEP_S)
            if not all_finite(states):
                plan = Plan.from_state(t0, x[0:6], x[6:12], n * self.ts, self.ts)
            else:
                plan = Plan(times, states[:, 0:6].copy(), states[:, 6:12].copy())
        return replace(plan, spread=growth_mps * (plan.times - t0))

    def _input_at(self, heard: Heard, s: float) -> np.ndarray:
        """The input the leader flies at time s: the packet's, held, but for what it announces of its program."""
        if self.announce > 0 and s > heard.t and self.program is not None:
            return programmed_input(self.model, self.program, min(s, heard.t + self.announce))
        return np.asarray(heard.state.inputs, dtype=float)


class Peers:
    """What vehicle ``vid`` knows of its leader and neighbours from their packets; builds its own packets too."""

    def __init__(self, vid: str, link: AcousticLink, config: LinkConfig, ts: float, leader: str,
                 layout: PacketLayout, replica: LeaderReplica, neighbour_ids: Sequence[str],
                 formations: Sequence[FormationSchedule]) -> None:
        """``layout``: the leader's packets'; ``formations``: the preloaded set, the scenario's schedule first."""
        self.id, self.link, self.config, self.ts = vid, link, config, ts
        self.leader = leader
        self.layouts = {leader: layout}
        self.replica = replica
        self.neighbour_ids = tuple(neighbour_ids)
        self.formations = tuple(formations)
        self.heard: dict[str, Heard] = {}
        self.formation_index = 0
        self.formation_seq = 0  # the leader's: counted on by the follower from what the leader's packets say
        self._plan_cache: tuple[int, float, Plan] | None = None  # (packet tick, until, plan)
        self.leader_current = np.zeros(3)  # NED, m/s: the water the leader is predicted in, learnt from its packets
        self.leader_moment = 0.0  # N m, body-fixed yaw: what the leader turns by beyond its model, learnt likewise

    def layout(self, src: str) -> PacketLayout:
        return self.layouts.get(src, STATE_LAYOUT)

    def know(self, src: str, s: CompactState) -> None:
        """What is known of ``src`` before any packet (start_packet), or a packet heard."""
        self.heard[src] = Heard(s, s.k * self.ts)

    def hear(self, src: str, k_sent: int, data: bytes) -> CompactState | None:
        """A packet from ``src`` sent with its state of tick ``k_sent``; kept if newer than the one held. A packet
        that cannot be read (PacketError), or that says another tick than the water says it was sent at, raises
        PacketError for the caller to count; an older one is None."""
        s = self.layout(src).decode(data, near_k=k_sent)
        if s.k != k_sent:
            raise PacketError(f"packet of {src} says tick {s.k}, sent at tick {k_sent}")
        expected = LEADER if src == self.leader else STATE
        if s.kind != expected:
            raise PacketError(f"packet of {src} of kind {s.kind}, expected {expected}")
        held = self.heard.get(src)
        if held is not None and s.k <= held.state.k:
            return None
        heard = Heard(s, k_sent * self.ts)
        if src == self.leader and held is not None:
            self._learn_water(held, heard)
        self.heard[src] = heard
        return s

    def _learn_water(self, before: Heard, now: Heard) -> None:
        """Correct the water the leader is predicted in (the current, and a body-fixed yaw moment for what its
        hull and fins do that its model does not) by where the prediction from the packet ``before`` missed the
        packet ``now`` (module docstring), in north, east and heading, when both are close enough in time. The
        miss is not the error times the time between them (the packet's velocity already holds the current, which
        the model only slowly forgets), so the step is the miss over its sensitivity, found by three more
        predictions. A change of inputs starts the moment afresh (another rudder, another moment), and teaches
        nothing."""
        span = now.t - before.t
        if not np.array_equal(before.state.inputs, now.state.inputs):
            self.leader_moment = 0.0
            return
        if not 0 < span <= LEARN_WITHIN_S:
            return
        at = np.array([now.t])

        def pose(water: np.ndarray) -> np.ndarray:
            eta = self.replica.plan(before, now.t, np.array([water[0], water[1], 0.0]), 0.0, float(water[2]))
            return eta.sample(at)[0, [0, 1, 5]]

        water = np.array([self.leader_current[0], self.leader_current[1], self.leader_moment])
        guess = pose(water)
        miss = now.state.eta[[0, 1, 5]] - guess
        miss[2] = wrap_angle(float(miss[2]))
        sensitivity = np.empty((3, 3))
        for axis, nudge in enumerate((SENSITIVITY_STEP_MPS, SENSITIVITY_STEP_MPS, MOMENT_STEP_NM)):
            nudged = water.copy()
            nudged[axis] += nudge
            change = pose(nudged) - guess
            change[2] = wrap_angle(float(change[2]))
            sensitivity[:, axis] = change / nudge
        try:
            step = np.linalg.solve(sensitivity, miss)
        except np.linalg.LinAlgError:
            return
        if all_finite(step):
            self.leader_current[0:2] += CURRENT_GAIN * step[0:2]
            self.leader_moment += CURRENT_GAIN * float(step[2])

    def age(self, src: str, t: float) -> float:
        """Seconds since the state of the newest packet of ``src`` (infinite: nothing known)."""
        held = self.heard.get(src)
        return math.inf if held is None else max(0.0, t - held.t)

    def leader_plan(self, t: float) -> Plan | None:
        """The leader's plan from its newest packet, covering the controller's horizon from t."""
        held = self.heard.get(self.leader)
        if held is None:
            return None
        cache = self._plan_cache
        until = t + self.replica.n_p * self.ts
        if cache is not None and cache[0] == held.state.k and cache[1] >= until:
            return cache[2]
        until = max(until, t + 2 * self.replica.n_p * self.ts)  # rolled further than needed: not every tick
        plan = self.replica.plan(held, until, self.leader_current, self.config.prediction_growth_mps,
                                 self.leader_moment)
        self._plan_cache = (held.state.k, until, plan)
        return plan

    def neighbour_plans(self, t: float, n_p: int, leader_plan: Plan | None,
                        schedule: FormationSchedule) -> list[Plan]:
        """Each neighbour predicted from its newest packet over the horizon from t (module docstring), its
        clearance grown with the packet's age; its motion held when the leader is not known."""
        plans = []
        for src in self.neighbour_ids:
            held = self.heard.get(src)
            if held is None:
                continue
            s = held.state
            share = 1.0
            if leader_plan is None or src not in schedule.phases[0].offsets:
                plan = Plan.from_state(held.t, s.eta, s.nu, (t - held.t) + n_p * self.ts, self.ts)
            else:
                plan, gap = self._closing(held, t, n_p, leader_plan, schedule, src)
                share = min(1.0, gap / SETTLED_GAP_M)
            if src > self.id:  # right of way: the one whose id sorts first keeps its course, the other keeps clear
                share = 0.0
            clearance = min(self.config.neighbour_growth_mps * (t - held.t) * share, MAX_CLEARANCE_M)
            plans.append(replace(plan, clearance=clearance))
        return plans

    def _closing(self, held: Heard, t: float, n_p: int, leader_plan: Plan, schedule: FormationSchedule,
                 src: str) -> tuple[Plan, float]:
        """A neighbour closing on its slot from where its packet put it (module docstring): its offset from the
        leader, in the leader's level frame, follows the schedule's offset as a first-order lag from the packet's
        time on, so that a change of phase moves it over tens of seconds, as a follower flies it. With the plan,
        how far off its slot it is predicted to be at most, from its packet's time to the horizon's end."""
        steps = int(round((t - held.t) / self.ts)) + n_p
        times = held.t + horizon_steps(self.ts, steps)
        leader = leader_plan.sample(times)
        target = schedule.offsets(src, times)
        offset = np.empty_like(target)
        offset[0] = ned_to_level(float(leader[0, 5]), held.state.eta[0:3] - leader[0, 0:3])
        keep = math.exp(-self.ts / CLOSING_S)
        # the motion the packet shows beyond what the lag says at its time (a neighbour diving under the leader, or
        # turning away from another) goes on, fading over MANOEUVRE_S, and the lag brings it back to its slot: one
        # follower's manoeuvre shows in the others' predictions
        eta0 = held.state.eta
        own = rzyx(float(eta0[3]), float(eta0[4]), float(eta0[5])) @ held.state.nu[0:3]
        leader_velocity = (leader[1, 0:3] - leader[0, 0:3]) / self.ts
        seen = ned_to_level(float(leader[0, 5]), own - leader_velocity)
        extra = seen - (target[1] - offset[0]) * (1.0 - keep) / self.ts  # beyond the lag's first step
        fade = math.exp(-self.ts / MANOEUVRE_S)
        for i in range(1, len(times)):
            offset[i] = target[i] + (offset[i - 1] + extra * self.ts - target[i]) * keep
            extra = extra * fade
        eta = np.tile(held.state.eta, (len(times), 1))
        eta[:, 0:3] = offsets_to_ned(np.ascontiguousarray(leader), np.cos(leader[:, 5]), np.sin(leader[:, 5]), offset)
        first = len(times) - (n_p + 1)
        gap = float(np.max(np.linalg.norm(offset - target, axis=1)))
        return Plan(times[first:], eta[first:], np.tile(held.state.nu, (n_p + 1, 1))), gap

    def formation_news(self) -> tuple[int, int] | None:
        """(index, steps ahead) when the newest leader packet names a newer formation than the one held; None
        when it names the one held. PacketError for one the follower cannot take (an index beyond the preloaded
        set, a sequence number behind)."""
        held = self.heard.get(self.leader)
        if held is None or held.state.kind != LEADER:
            return None
        s = held.state
        ahead = (s.formation_seq - self.formation_seq) % SEQ_MODULUS
        if ahead == 0:
            return None
        if ahead > SEQ_AHEAD:
            raise PacketError(f"leader packet of tick {s.k} names formation seq {s.formation_seq} (mod "
                              f"{SEQ_MODULUS}), behind the {self.formation_seq % SEQ_MODULUS} held")
        if s.formation_index >= len(self.formations):
            raise PacketError(f"leader packet of tick {s.k} names formation {s.formation_index}, the preloaded set "
                              f"has {len(self.formations)}")
        return s.formation_index, ahead

    def take_formation(self, index: int, ahead: int) -> FormationSchedule:
        self.formation_index = index
        self.formation_seq += ahead
        return self.formations[index]

    def own_packet(self, kind: int, k: int, x: np.ndarray, inputs: np.ndarray, phase: int) -> bytes:
        """This vehicle's packet of its state of tick k (its layout: the leader's with its inputs, a follower's
        without). PacketError if a field is beyond what the packet can carry."""
        x = np.asarray(x, dtype=float)
        nu = x[6:12].copy()
        layout = self.layouts[self.leader] if kind == LEADER else STATE_LAYOUT
        return layout.encode(CompactState(kind, k, x[0:6].copy(), nu,
                                          np.asarray(inputs if kind == LEADER else (), dtype=float),
                                          self.formation_index if kind == LEADER else 0,
                                          self.formation_seq % SEQ_MODULUS if kind == LEADER else 0, phase))
