"""The sizes that the fleet's messages carry (fleet/messages.py), which a scenario must fit to be flown.

They live here, not in the wire format's module, so that loading a scenario can refuse one that the runtime could
not send (with the field named) instead of a vehicle failing at its first message.
"""

MAX_VEHICLES = 1025  # ids (and environment rows) one clock may carry: a formation's 1024 followers and the leader
MAX_PHASES = 64  # phases of one formation schedule
MAX_OFFSETS = 1024  # followers' offsets in one phase
MAX_PLAN_POINTS = 200  # points of one plan: an MPC follower's plan has one per period of its horizon, and its start
