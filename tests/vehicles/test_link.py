import math

import pytest

from vehicles.link import AcousticLink, LinkConfig
from vehicles.schema import decode

FOLLOWERS = ["f1", "f2"]


def _link(ts: float = 1.0, **table) -> AcousticLink:
    return AcousticLink(LinkConfig(kind="acoustic", **table), ts, "leader", FOLLOWERS)


def test_the_default_order_sends_the_leader_every_4_s_and_each_follower_every_8_s():
    link = _link(slot_s=2.0)
    assert link.order == ["leader", "f1", "leader", "f2"]
    assert link.cycle_s == 8.0
    assert link.transmit_ticks("leader", 0, 40) == list(range(0, 40, 4))
    assert link.transmit_ticks("f1", 0, 40) == list(range(2, 40, 8))
    assert link.transmit_ticks("f2", 0, 40) == list(range(6, 40, 8))
    assert link.transmit_ticks("f1", 10, 27) == [10, 18, 26]
    for k in range(40):
        assert [v for v in ("leader", *FOLLOWERS) if link.sends(v, k)] == (
            ["leader"] if k % 4 == 0 else ["f1"] if k % 8 == 2 else ["f2"] if k % 8 == 6 else [])


def test_slots_that_are_not_whole_ticks_give_one_transmission_each():
    order = ["leader", "f1", "leader", "f2", "leader", "f1"]
    link = _link(slot_s=4.0 / 3.0, order=order)
    n_slots = 600  # 100 cycles, 800 s
    k_end = round(n_slots * 4.0 / 3.0)
    ticks = {v: link.transmit_ticks(v, 0, k_end) for v in ("leader", *FOLLOWERS)}
    assert [len(ticks[v]) for v in ("leader", "f1", "f2")] == [300, 200, 100]
    every = sorted(k for t in ticks.values() for k in t)
    assert len(every) == len(set(every)) == n_slots  # one tick per slot, never two vehicles at one tick
    for m, k in enumerate(every):  # the first tick at or after the start of slot m, whoever holds it
        assert k == math.ceil(m * 4 / 3 - 1e-9)
        assert [v for v in ("leader", *FOLLOWERS) if link.sends(v, k)] == [order[m % 6]]
    assert sum(link.sends("f1", k) for k in range(k_end)) == 200
    assert link.transmit_ticks("f2", 5000, 5010) == [k for k in range(5000, 5010) if link.sends("f2", k)]


def test_a_slot_shorter_than_the_control_period_is_refused():
    with pytest.raises(ValueError, match=r"slot_s: expected at least the control period ts \(1 s\)"):
        _link(ts=1.0, slot_s=0.5)
    _link(ts=0.5, slot_s=0.5)  # a slot of one tick is fine


def test_an_order_naming_no_vehicle_or_leaving_one_out_is_refused():
    with pytest.raises(ValueError, match=r"order: 'f3' not a vehicle"):
        _link(order=["leader", "f1", "f2", "f3"])
    with pytest.raises(ValueError, match=r"order: 'f2' without a slot"):
        _link(order=["leader", "f1", "leader"])


def test_table_errors_name_their_field():
    with pytest.raises(ValueError, match=r"loss_at_0: expected <= 1.0"):
        LinkConfig(loss_at_0=1.2)
    with pytest.raises(ValueError, match=r"loss_at_range: expected >= 0.0"):
        LinkConfig(loss_at_range=-0.1)
    with pytest.raises(ValueError, match=r"leader_lost_s: expected more than leader_timeout_s \(20 s\), got 20"):
        LinkConfig(leader_lost_s=20.0)
    with pytest.raises(ValueError, match=r"link.leader_lost_s: expected more than leader_timeout_s \(60 s\)"):
        decode({"leader_timeout_s": 60.0}, LinkConfig, "link")
    with pytest.raises(ValueError, match=r"payload_bytes: expected <= 1024"):
        LinkConfig(payload_bytes=2000)


def test_loss_probability_is_linear_in_range_and_clipped():
    link = _link(loss_at_0=0.1, loss_at_range=0.3, range_m=500.0)
    assert link.loss_probability(0.0) == pytest.approx(0.1)
    assert link.loss_probability(500.0) == pytest.approx(0.3)
    assert link.loss_probability(1000.0) == pytest.approx(0.5)
    assert _link(loss_at_0=0.5, loss_at_range=0.9, range_m=100.0).loss_probability(300.0) == 1.0
    assert _link(loss_at_0=0.2, loss_at_range=0.0, range_m=100.0).loss_probability(300.0) == 0.0
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="range_m: expected a finite range"):
            link.loss_probability(bad)


def test_a_packets_fate_depends_on_its_identity_only():
    link = _link(seed=7)
    ranges = {"f1": 300.0, "f2": 450.0}
    first = link.propagate("leader", 12.0, 3, ranges)
    for n in range(50):  # other packets in between, in any order
        link.propagate("f2", 2.0 * n, n, {"leader": 200.0})
    assert link.propagate("leader", 12.0, 3, dict(reversed(ranges.items()))) == list(reversed(first))
    assert _link(seed=7).propagate("leader", 12.0, 3, {"f2": 450.0}) == [first[1]]
    fates = [[d.lost for d in link.propagate("leader", 0.0, n, ranges)] for n in range(200)]
    assert fates == [[d.lost for d in reversed(link.propagate("leader", 0.0, n, dict(reversed(ranges.items()))))]
                     for n in range(200)]
    alone = _link(seed=7)  # each recipient on its own, a fresh link, packets in reverse
    assert fates == [[alone.propagate("leader", 0.0, n, {r: m})[0].lost for r, m in ranges.items()]
                     for n in reversed(range(200))][::-1]
    other = _link(seed=8)
    assert fates != [[d.lost for d in other.propagate("leader", 0.0, n, ranges)] for n in range(200)]


@pytest.mark.parametrize("range_m", [20.0, 900.0])
def test_the_measured_loss_matches_the_probability(range_m):
    link = _link(seed=3)
    n = 5000
    lost = sum(link.propagate("leader", 4.0 * k, k, {"f1": range_m})[0].lost for k in range(n))
    assert abs(lost / n - link.loss_probability(range_m)) < 0.02


def test_delay_and_the_tick_a_packet_is_there():
    link = _link(ts=0.5, latency_s=0.5, sound_speed=1500.0)
    near, far = link.propagate("f1", 10.0, 0, {"leader": 750.0, "f2": 0.0})
    assert near.sender == "f1" and near.recipient == "leader" and near.range_m == 750.0
    assert near.delay_s == pytest.approx(1.0)
    assert near.arrival_t == pytest.approx(11.0)
    assert far.delay_s == pytest.approx(0.5)
    assert link.delivery_tick(near.arrival_t) == 22  # exactly on a tick: that tick
    assert link.delivery_tick(11.0 - 1e-12) == 22
    assert link.delivery_tick(11.01) == 23
    assert link.delivery_tick(sum([0.1] * 10)) == 2  # 0.9999999999999999 and 1.0000000000000002: tick 2 (1 s)
    assert link.delivery_tick(1.0 + 2.2e-16) == 2
    with pytest.raises(ValueError, match=r"ranges\['leader'\]: expected a finite range"):
        link.propagate("f1", 10.0, 1, {"leader": math.nan})
    with pytest.raises(ValueError, match="not a vehicle"):
        link.propagate("f1", 10.0, 1, {"f9": 10.0})
