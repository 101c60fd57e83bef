"""The paper's centralised baseline: one QP for every follower, commands within bounds, coupled when close."""

import numpy as np

from vehicles.control.centralised import CentralisedMpc
from vehicles.control.mpc import MpcConfig, MpcFollower
from vehicles.control.reference import Plan
from vehicles.formation import FormationSchedule, Phase
from vehicles.models import get_model


def make(offsets):
    model = get_model("remus100")
    schedule = FormationSchedule((Phase(0.0, offsets),))
    followers = {}
    for fid in offsets:
        followers[fid] = MpcFollower(model, fid, schedule, MpcConfig())
        followers[fid].reset(np.array([896.0, 0.0, 0.0]))
    leader = Plan.from_state(0.0, np.array([0.0, 0.0, 20.0, 0, 0, 0]), np.array([1.5, 0, 0, 0, 0, 0.0]), 40.0, 1.0)
    return model, CentralisedMpc(followers), leader


def test_one_qp_gives_every_follower_a_bounded_command():
    model, central, leader = make({"a": (-10.0, 10.0, 0.0), "b": (-10.0, -10.0, 0.0)})
    states = {"a": model.initial_state([-8.0, 12.0, 20.0, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896.0, 0, 0]),
              "b": model.initial_state([-12.0, -9.0, 20.0, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896.0, 0, 0])}
    outputs = central.step(0.0, states, leader)
    assert set(outputs) == {"a", "b"}
    for out in outputs.values():
        assert out.status == "solved"
        assert np.all(out.u >= model.input_lower) and np.all(out.u <= model.input_upper)
    assert central.last_qp_ms > 0


def test_followers_close_together_are_coupled_by_separation_rows():
    model, central, leader = make({"a": (-10.0, 2.0, 0.0), "b": (-10.0, -2.0, 0.0)})
    states = {f: model.initial_state([-10.0, y, 20.0, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896.0, 0, 0])
              for f, y in (("a", 1.0), ("b", -1.0))}  # 2 m apart, inside the 3 m minimum
    problems = {f: central.followers[f].build(0.0, states[f], leader, (), 0.0) for f in states}
    offsets = np.array([0, problems["a"].p.shape[0], problems["a"].p.shape[0] + problems["b"].p.shape[0]])
    z_lo = np.concatenate([problems["a"].z_lo, problems["b"].z_lo])
    z_hi = np.concatenate([problems["a"].z_hi, problems["b"].z_hi])
    rows, lows, highs = [], [], []
    central._coupling(["a", "b"], problems, offsets, z_lo, z_hi, rows, lows, highs)
    coupling = np.vstack(rows)
    n_dec = problems["a"].dscale.shape[0]
    assert coupling.shape[0] > 0
    assert np.any(coupling[:, :n_dec] != 0) and np.any(coupling[:, offsets[1]:offsets[1] + n_dec] != 0)
