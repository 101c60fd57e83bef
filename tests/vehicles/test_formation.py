import math

import numpy as np
import pytest

from vehicles.frames import level_to_ned
from vehicles.formation import FormationSchedule, Phase, ScheduleError, level_frame_error, neighbours


def schedule(**kw):
    return FormationSchedule((Phase(0.0, {"a": (0, 10, 0), "b": (0, -10, 0)}),
                              Phase(100.0, {"a": (0, -10, 0), "b": (0, 10, 0)})), **kw)


def test_instant_and_smooth_transitions():
    assert np.allclose(schedule().offset("a", 100.0), [0, -10, 0])
    smooth = schedule(transition="smooth", blend_time=50.0)
    assert np.allclose(smooth.offset("a", 100.0), [0, 10, 0])
    assert np.allclose(smooth.offset("a", 125.0), [0, 0, 0])
    assert np.allclose(smooth.offset("a", 150.0), [0, -10, 0])
    values = [smooth.offset("a", t)[1] for t in np.linspace(100, 150, 51)]
    assert all(b <= a + 1e-12 for a, b in zip(values, values[1:]))


def test_desired_position_uses_the_leader_heading():
    eta = np.array([100.0, 50.0, 20.0, 0, 0, math.pi / 2])  # heading east
    slot = schedule().desired_position("a", 0.0, eta)  # 10 m to starboard = south
    assert np.allclose(slot, [90.0, 50.0, 20.0])
    assert np.allclose(level_frame_error(slot + [0, 1, 0], slot, math.pi / 2), [1, 0, 0])


@pytest.mark.parametrize("phases,match", [
    ((), "at least one phase"),
    ((Phase(0.0, {"a": (0, 1, 0)}), Phase(0.0, {"a": (0, 2, 0)})), "must increase"),
    ((Phase(0.0, {"a": (0, 1, 0)}), Phase(5.0, {"b": (0, 2, 0)})), "same followers"),
    ((Phase(0.0, {"a": (0, float("nan"), 0)}),), "finite"),
    ((Phase(float("inf"), {"a": (0, 1, 0)}),), "non-finite start"),
])
def test_bad_schedules_are_rejected(phases, match):
    with pytest.raises(ScheduleError, match=match):
        FormationSchedule(phases)


def test_round_trip_and_malformed_dict():
    s = schedule(transition="smooth", blend_time=30.0)
    assert FormationSchedule.from_dict(s.to_dict()) == s
    with pytest.raises(ScheduleError, match="malformed"):
        FormationSchedule.from_dict({"phases": [{"offsets": {}}]})


def test_neighbours_are_bounded_and_nearest_first():
    phases = (Phase(0.0, {f"f{i}": (0, 5.0 * i, 0) for i in range(10)}),)
    assert neighbours(FormationSchedule(phases), "f0", count=3) == ["f1", "f2", "f3"]


def test_vectorised_slots_equal_the_rotated_offsets():
    times = np.linspace(-10, 200, 97)
    eta = np.column_stack([np.linspace(0, 100, 97), np.zeros(97), np.full(97, 5.0), np.zeros((97, 2)),
                           np.linspace(0, 3, 97)])
    for sched in (schedule(), schedule(transition="smooth", blend_time=40.0)):
        many = sched.desired_positions("a", times, eta)
        one = np.array([eta[i, 0:3] + level_to_ned(eta[i, 5], sched.offset("a", t)) for i, t in enumerate(times)])
        assert np.allclose(many, one)


def _smoothstep(s: np.ndarray) -> np.ndarray:
    """Quintic 0 -> 1 on [0, 1] with zero first and second derivatives at both ends (element-wise)."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def _offsets_by_numpy(schedule: FormationSchedule, follower: str, times: np.ndarray) -> np.ndarray:
    """The schedule's offsets written with numpy's whole-array operations: the specification of the compiled one."""
    starts = np.array([p.start for p in schedule.phases])
    table = np.array([p.offsets[follower] for p in schedule.phases], dtype=float)
    index = np.maximum(np.searchsorted(starts, times, side="right") - 1, 0)
    out = table[index]
    if schedule.transition == "smooth":
        weight = _smoothstep((times - starts[index]) / schedule.blend_time)
        before = table[np.maximum(index - 1, 0)]
        out = np.where((index > 0)[:, None], before + weight[:, None] * (out - before), out)
    return out


def test_the_compiled_offsets_are_numpys_to_the_last_bit():
    rng = np.random.default_rng(0)
    for _ in range(200):
        starts = np.unique(rng.uniform(-50.0, 300.0, rng.integers(1, 5)))
        phases = tuple(Phase(float(s), {"a": tuple(rng.normal(0.0, 20.0, 3)), "b": (1.0, 2.0, 3.0)}) for s in starts)
        schedule = FormationSchedule(phases, str(rng.choice(["instant", "smooth"])), float(rng.uniform(0.5, 80.0)))
        times = np.concatenate([rng.uniform(-100.0, 400.0, 50), starts, starts + 1e-9, [np.nan, np.inf, -np.inf]])
        assert np.array_equal(schedule.offsets("a", times), _offsets_by_numpy(schedule, "a", times), equal_nan=True)
    with pytest.raises(KeyError, match="'z' is not in the formation schedule"):
        schedule.offsets("z", times)
