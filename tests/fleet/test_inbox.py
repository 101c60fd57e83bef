"""What a vehicle takes from its inbox: the message of its tick, not a newer one; ordered queues in order."""

from fleet.inbox import HISTORY, Inbox
from fleet.messages import RejectCounter


def test_a_tick_uses_its_own_plan_even_when_a_newer_one_has_come():
    inbox = Inbox(RejectCounter())
    for k in (3, 4):
        inbox.put("plan", {"k": k})
    assert inbox.at_tick("plan", 3)["k"] == 3
    assert inbox.at_tick("plan", 9)["k"] == 4
    assert inbox.at_tick("plan", 2) is None
    assert inbox.wait_until(lambda: inbox.have_tick(["plan"], 4), 0.0)
    assert not inbox.wait_until(lambda: inbox.have_tick(["plan"], 5), 0.0)


def test_only_the_last_few_messages_are_kept():
    inbox = Inbox(RejectCounter())
    for k in range(HISTORY + 3):
        inbox.put("plan", {"k": k})
    assert inbox.at_tick("plan", 0) is None and inbox.latest("plan")["k"] == HISTORY + 2


def test_queued_keys_keep_every_message_in_order_and_real_time_skips_to_the_newest():
    inbox = Inbox(RejectCounter())
    for k in range(3):
        inbox.put("clock", {"k": k}, ordered=True)
    assert inbox.next_queued_of("clock")["k"] == 0
    newest, skipped = inbox.newest_queued_of("clock")
    assert newest["k"] == 2 and skipped == 1
    assert inbox.next_queued_of("clock", timeout=0.01) is None
