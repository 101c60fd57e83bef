"""Whose message it is (bridge/sources.py): the vehicle's, a copy of its stream on a second route, or a twin's."""

from __future__ import annotations

from bridge.sources import COPY, MATCH_S, OTHER, OWN, VehicleSources

VEHICLE, ROUTE, MOVED, TWIN = ("10.0.0.2", 14550), ("10.0.0.2", 14777), ("10.0.0.2", 15000), ("10.0.0.9", 14550)
TIMEOUT = 3.0


def heard(sources, address, seq, now, heartbeat=False, silent_for=0.0, msg_id=30):
    return sources.classify(address, (seq, msg_id), now, heartbeat, silent_for, TIMEOUT)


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


def test_a_twin_is_heard_after_match_s_and_forgotten_once_silent():
    s = VehicleSources()
    heard(s, VEHICLE, 1, 0.0, heartbeat=True)
    for i in range(10):
        assert heard(s, TWIN, 100 + i, 0.1 * i, heartbeat=i % 5 == 0) == OTHER
    assert s.twin_now(0.5, TIMEOUT) is None  # not yet: its messages could still be copies
    assert s.twin_now(0.9 + MATCH_S + 0.01, TIMEOUT)[0] == TWIN
    assert s.twin_now(0.9 + TIMEOUT + MATCH_S + 0.01, TIMEOUT) is None and s.twin_heard
    assert s.twin_messages == 10 and s.address == VEHICLE


def test_the_vehicle_is_followed_to_a_new_port_of_its_host_only_when_silent_and_never_after_a_twin():
    s = VehicleSources()
    heard(s, VEHICLE, 1, 0.0, heartbeat=True)
    assert heard(s, MOVED, 2, 1.0, heartbeat=True, silent_for=1.0) == OTHER  # not silent long enough
    assert heard(s, TWIN, 3, 5.0, heartbeat=True, silent_for=5.0) == OTHER  # another host: never
    assert heard(s, MOVED, 4, 5.1, heartbeat=True, silent_for=5.1) == OTHER  # a twin was heard by now
    fresh = VehicleSources()
    heard(fresh, VEHICLE, 1, 0.0, heartbeat=True)
    assert heard(fresh, MOVED, 9, 5.0, heartbeat=False, silent_for=5.0) == OTHER  # only at a heartbeat
    assert heard(fresh, MOVED, 10, 5.1, heartbeat=True, silent_for=5.1) == OWN and fresh.address == MOVED
    assert heard(fresh, VEHICLE, 11, 5.2) == OTHER  # the old address is now someone else


def test_a_twin_repeating_one_sequence_number_is_still_a_twin():
    s = VehicleSources()
    heard(s, VEHICLE, 1, 0.0, heartbeat=True)
    for i in range(30):
        heard(s, TWIN, 0, 0.1 * i, heartbeat=True)
    assert s.twin_now(2.9, TIMEOUT) is not None
