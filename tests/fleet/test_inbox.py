"""What a vehicle's subscriptions hold for its loop: queues in order, the last few of a rare key, plan channels
drained into their handler."""

import time

from fleet.inbox import CHANNEL, CHANNEL_DEPTH, HISTORY, LATEST, QUEUE, Inbox
from fleet.messages import RejectCounter


def test_a_latest_key_keeps_the_last_few_and_a_look_takes_them():
    inbox = Inbox(RejectCounter())
    for k in range(HISTORY + 3):
        inbox.put("formation", {"seq": k})
    assert inbox.latest("formation")["seq"] == HISTORY + 2
    assert [m["seq"] for m in inbox.take_recent("formation")] == list(range(3, HISTORY + 3))
    assert inbox.take_recent("formation") == [] and inbox.latest("formation") is None


def test_a_channel_needs_its_handler_and_only_a_channel_has_one():
    import pytest

    inbox = Inbox(RejectCounter())
    with pytest.raises(ValueError, match="handler"):
        inbox.subscribe(None, "k", CHANNEL)
    with pytest.raises(ValueError, match="handler"):
        inbox.subscribe(None, "k", QUEUE, handler=print)
    with pytest.raises(ValueError, match="how must be"):
        inbox.subscribe(None, "k", "sometimes")


def test_queued_keys_keep_every_message_in_order_and_real_time_skips_to_the_newest():
    inbox = Inbox(RejectCounter())
    for k in range(3):
        inbox.put("clock", {"k": k}, ordered=True)
    assert inbox.next_queued_of("clock")["k"] == 0
    newest, skipped = inbox.newest_queued_of("clock")
    assert newest["k"] == 2 and skipped == 1
    assert inbox.next_queued_of("clock", timeout=0.01) is None


def test_plans_wait_in_channels_until_drained_and_a_flood_pushes_no_plan_out_and_holds_no_clock_up():
    """Through a real router on loopback: a plan sits in its channel until the main thread drains it; a flood of
    malformed samples on a plan key, three times what its channel holds, is counted as drained and pushes out
    nothing: the good plan sent before it is still drained, and the clock sent after it comes while the loop waits. A
    flood on the formation, a callback key, is refused sample by sample and the good formation stays."""
    import threading

    import numpy as np
    import zenoh

    from fleet import keys
    from fleet.messages import encode, encode_formation
    from vehicles.formation import FormationSchedule, Phase
    from fleet.session import client_config, free_loopback_endpoint, open_session, router_config

    endpoint = free_loopback_endpoint()
    with open_session(router_config(endpoint), "router") as router, \
            open_session(client_config(endpoint), "vehicle") as vehicle:
        rejects = RejectCounter()
        inbox = Inbox(rejects)
        plan_key, clock_key, formation_key = keys.plan("t", "auv0"), keys.clock("t"), keys.formation("t")
        plans = []
        subscriptions = [inbox.subscribe(vehicle, plan_key, CHANNEL, plans.append),
                         inbox.subscribe(vehicle, clock_key, QUEUE),
                         inbox.subscribe(vehicle, formation_key, LATEST)]
        time.sleep(0.5)  # the subscriptions reach the router

        def plan(k: int) -> bytes:
            return encode("plan", id="auv0", k=k, t=float(k), times=[k, k + 1.0], eta=np.zeros((2, 6)),
                          nu=np.zeros((2, 6)))

        kept = {"congestion_control": zenoh.CongestionControl.BLOCK}  # as the fleet's publishers send
        router.put(plan_key, plan(1), **kept)
        assert inbox.wait_until(lambda: bool(plans), 2.0) and plans[0]["k"] == 1
        router.put(formation_key, encode_formation(FormationSchedule((Phase(0.0, {"auv1": (0, 5, 0)}),)), 1))

        def flood() -> None:  # another sender's: the loop's thread only waits
            router.put(plan_key, plan(2), **kept)
            for _ in range(3 * CHANNEL_DEPTH):
                router.put(plan_key, b"\x00garbage")
                router.put(formation_key, b"\x00garbage")
            router.put(clock_key, encode("clock", k=2, t=2.0), **kept)

        sender = threading.Thread(target=flood)
        sender.start()
        assert inbox.next_queued_of(clock_key, timeout=10.0)["k"] == 2
        assert inbox.wait_until(lambda: plans[-1]["k"] == 2, 10.0)
        sender.join()
        assert [m["k"] for m in plans] == [1, 2]  # the good plans, and nothing else
        assert rejects.total >= 3 * CHANNEL_DEPTH + 1  # every formation counted, and the plans drained
        assert inbox.latest(formation_key)["seq"] == 1  # and the good formation, pushed out by nothing
        for subscriber in subscriptions:
            subscriber.undeclare()
