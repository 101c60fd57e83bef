"""Whose message it is (bridge/sources.py): the vehicle's, a copy of its stream on a second route, or a twin's."""

from __future__ import annotations

from bridge.sources import COPY, MATCH_S, OTHER, OWN, TWIN_MIN, VehicleSources

VEHICLE, ROUTE, MOVED, TWIN = ("10.0.0.2", 14550), ("10.0.0.2", 14777), ("10.0.0.2", 15000), ("10.0.0.9", 14550)
TIMEOUT = 3.0


def heard(sources, address, seq, now, heartbeat=False, silent_for=0.0, msg_id=30, crc=0):
    return sources.classify(address, (seq, msg_id, crc), now, heartbeat, silent_for, TIMEOUT)


def test_the_first_heartbeat_says_where_the_vehicle_is():
    s = VehicleSources()
    assert heard(s, VEHICLE, 0, 0.0) == OTHER  # nothing before its heartbeat
    assert heard(s, VEHICLE, 1, 0.1, heartbeat=True) == OWN and s.address == VEHICLE
    assert heard(s, VEHICLE, 2, 0.2) == OWN
    assert heard(VehicleSources(), None, 5, 0.0) == OWN  # a point-to-point link: only the vehicle is there


def test_a_second_route_of_the_same_stream_is_a_copy_in_either_order_and_no_twin():
    s = VehicleSources()
    heard(s, VEHICLE, 1, 0.0, heartbeat=True)
    assert heard(s, VEHICLE, 2, 1.0) == OWN
    assert heard(s, ROUTE, 2, 1.01) == COPY  # after the original
    assert heard(s, ROUTE, 3, 1.1) == OTHER  # before it: not known yet
    assert heard(s, VEHICLE, 3, 1.12) == OWN
    assert s.copies == 2
    assert s.twin_now(1.1 + 2 * MATCH_S, TIMEOUT) is None and not s.twin_heard


def streaming(sources, start, end, seq0=0, route=None, lost=(), heartbeat_every=10):
    """The vehicle's own stream at 10 Hz from ``start`` to ``end`` (its heartbeat every ``heartbeat_every``-th), each
    message also on ``route`` if given; ``lost``: sequence numbers that reach the bridge only by the route."""
    n = round((end - start) / 0.1)
    for i in range(n):
        t, seq = start + 0.1 * i, seq0 + i
        if seq not in lost:
            assert heard(sources, VEHICLE, seq, t, heartbeat=i % heartbeat_every == 0) == OWN
        if route is not None:
            heard(sources, route, seq, t + 0.01)


def test_a_twin_is_heard_after_match_s_and_forgotten_once_silent():
    s = VehicleSources()
    heard(s, VEHICLE, 1, 0.0, heartbeat=True)
    for i in range(10):  # the twin's stream beside the vehicle's own
        heard(s, VEHICLE, 2 + i, 0.1 * i + 0.05)
        assert heard(s, TWIN, 100 + i, 0.1 * i, heartbeat=i % 5 == 0) == OTHER
    assert s.twin_now(0.5, TIMEOUT) is None  # not yet: its messages could still be copies
    heard(s, VEHICLE, 20, 1.2)
    assert s.twin_now(0.9 + MATCH_S + 0.01, TIMEOUT)[0] == TWIN
    assert s.twin_now(0.9 + TIMEOUT + MATCH_S + 0.01, TIMEOUT) is None and s.twin_heard
    assert s.twin_messages == 10 and s.address == VEHICLE


def test_packets_lost_on_the_vehicles_route_make_no_twin_of_the_second_route():
    s = VehicleSources()
    lost = set(range(5, 60, 3))  # one in three reaches the bridge only by the second route
    streaming(s, 0.0, 6.0, route=ROUTE, lost=lost)
    assert len(lost) > TWIN_MIN and s.twin_now(6.0, TIMEOUT) is None and not s.twin_heard
    assert s.copies == 60 - len(lost)


def test_a_twin_in_step_with_the_vehicle_is_a_twin_for_its_payloads_differ():
    s = VehicleSources()
    for i in range(30):  # the same ids, sequence numbers and message order: only the checksums differ
        heard(s, VEHICLE, i, 0.1 * i, heartbeat=i % 10 == 0, crc=1000 + i)
        heard(s, TWIN, i, 0.1 * i + 0.02, heartbeat=i % 10 == 0, crc=5000 + i)
    assert s.twin_now(3.0, TIMEOUT)[0] == TWIN and s.copies == 0


def test_fewer_than_twin_min_unmatched_messages_make_no_twin():
    s = VehicleSources()
    heard(s, VEHICLE, 1, 0.0, heartbeat=True)
    for i in range(TWIN_MIN - 1):
        heard(s, TWIN, 100 + i, 0.1 * i)
    streaming(s, 0.1, 3.0)
    assert not s.twin_heard


def test_the_vehicle_is_followed_to_a_new_port_of_its_host_when_its_old_address_falls_silent():
    s = VehicleSources()
    streaming(s, 0.0, 10.0)  # until 9.9
    for i in range(40):  # back on a new port 0.6 s later: telemetry at 10 Hz, a heartbeat each second
        t = 10.5 + 0.1 * i
        origin = heard(s, MOVED, 5000 + i, t, heartbeat=i % 10 == 5, silent_for=t - 9.0)
        assert origin == (OWN if t > 9.0 + TIMEOUT and i % 10 == 5 else (OWN if s.address == MOVED else OTHER))
        assert s.twin_now(t, TIMEOUT) is None
    assert s.address == MOVED and not s.twin_heard
    assert heard(s, VEHICLE, 9999, 14.6) == OTHER  # the old address is now someone else's


def test_the_vehicle_is_never_followed_to_another_host_nor_after_a_twin():
    s = VehicleSources()
    heard(s, VEHICLE, 1, 0.0, heartbeat=True)
    assert heard(s, MOVED, 2, 1.0, heartbeat=True, silent_for=1.0) == OTHER  # not silent long enough
    assert heard(s, TWIN, 3, 5.0, heartbeat=True, silent_for=5.0) == OTHER  # another host: never
    fresh = VehicleSources()
    heard(fresh, VEHICLE, 1, 0.0, heartbeat=True)
    assert heard(fresh, MOVED, 9, 5.0, heartbeat=False, silent_for=5.0) == OTHER  # only at a heartbeat
    twinned = VehicleSources()
    for i in range(20):  # a twin on the vehicle's own host, beside its stream
        heard(twinned, VEHICLE, 1 + i, 0.1 * i, heartbeat=i == 0)
        heard(twinned, MOVED, 500 + i, 0.1 * i + 0.05)
    heard(twinned, VEHICLE, 30, 3.0)
    assert twinned.twin_heard
    assert heard(twinned, MOVED, 600, 8.0, heartbeat=True, silent_for=5.0) == OTHER  # they cannot be told apart


def test_a_twin_repeating_one_sequence_number_is_still_a_twin():
    s = VehicleSources()
    heard(s, VEHICLE, 1, 0.0, heartbeat=True)
    for i in range(30):
        heard(s, TWIN, 0, 0.1 * i, heartbeat=True)
        heard(s, VEHICLE, 2 + i, 0.1 * i + 0.05)
    assert s.twin_now(2.9, TIMEOUT) is not None
