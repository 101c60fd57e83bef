import math

import numpy as np
import pytest

from vehicles.models import get_model
from vehicles.packets import LEADER, RESOLUTION, STATE, CompactState, PacketError, PacketLayout, fits

REMUS = get_model("remus100")


def _layout() -> PacketLayout:
    return PacketLayout(REMUS.input_lower, REMUS.input_upper)


def _state(**change) -> CompactState:
    fields = dict(kind=LEADER, k=1234, eta=np.array([120.0, -45.5, 20.0, 0.01, -0.02, 1.0]),
                  nu=np.array([1.5, 0.02, -0.01, 0.001, 0.002, 0.05]), inputs=np.array([1000.0, 0.1, -0.1]),
                  formation_index=3, formation_seq=9, phase=17)
    fields.update(change)
    return CompactState(**fields)


def _with(vector: str, i: int, value: float) -> CompactState:
    v = _state().__dict__[vector].copy()
    v[i] = value
    return _state(**{vector: v})


def test_a_remus_100_packet_is_32_bytes_and_fits_a_32_byte_payload():
    layout = _layout()
    assert layout.size == 32
    assert len(layout.encode(_state())) == 32
    assert fits(layout, 32) and not fits(layout, 31)
    bluerov2 = get_model("bluerov2")
    assert PacketLayout(bluerov2.input_lower, bluerov2.input_upper).size == 34  # 4 inputs: 2 bytes more


def test_random_states_come_back_within_half_a_step_of_every_carried_field():
    layout = _layout()
    rng = np.random.default_rng(11)
    n = 1000
    lo, hi = REMUS.input_lower, REMUS.input_upper
    eta = np.column_stack([rng.uniform(-80_000, 80_000, n), rng.uniform(-80_000, 80_000, n), rng.uniform(0, 600, n),
                           rng.uniform(-0.5, 0.5, n), rng.uniform(-0.8, 0.8, n), rng.uniform(-20.0, 20.0, n)])
    nu = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-1, 1, n), rng.uniform(-1, 1, n),
                          rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-1.5, 1.5, n)])
    inputs = lo + rng.uniform(0, 1, (n, lo.size)) * (hi - lo)
    inputs[0], inputs[1] = lo, hi  # the bounds themselves
    names = ["north", "east", "down", "roll", "pitch", "yaw"]
    errors = {name: 0.0 for name in [*names, "u", "v", "w", "r"]}
    worst_input = np.zeros(lo.size)
    for j in range(n):
        kind = (LEADER, STATE)[j % 2]
        s = CompactState(kind=kind, k=j * 7, eta=eta[j], nu=nu[j], inputs=inputs[j], formation_index=j % 16,
                         formation_seq=(j // 16) % 16, phase=j % 64)
        back = layout.decode(layout.encode(s), near_k=j * 7 + 3)
        assert (back.kind, back.k, back.formation_index, back.formation_seq, back.phase) == (
            kind, j * 7, j % 16, (j // 16) % 16, j % 64)
        for i, name in enumerate(names):
            d = back.eta[i] - eta[j, i]
            if name == "yaw":
                d = math.remainder(d, 2 * math.pi)
                assert -math.pi <= back.eta[i] < math.pi
            errors[name] = max(errors[name], abs(d))
        for name, i in (("u", 0), ("v", 1), ("w", 2), ("r", 5)):
            errors[name] = max(errors[name], abs(back.nu[i] - nu[j, i]))
        assert back.nu[3] == 0.0 and back.nu[4] == 0.0  # p and q are not carried
        assert np.all(back.inputs >= lo) and np.all(back.inputs <= hi)
        worst_input = np.maximum(worst_input, np.abs(back.inputs - inputs[j]))
    for name, worst in errors.items():
        assert worst <= RESOLUTION[name] / 2 * (1 + 1e-6), name
        assert worst > RESOLUTION[name] / 4, name  # the stated resolution is the one used, not a finer one
    assert np.all(worst_input <= layout.input_resolution / 2 * (1 + 1e-6))
    assert np.all(worst_input > layout.input_resolution / 4)


def test_the_tick_unwraps_to_the_one_nearest_the_receivers_across_the_wrap():
    layout = _layout()
    data = layout.encode(_state(k=65530))
    assert layout.decode(data, near_k=65540).k == 65530  # receiver already past the wrap
    assert layout.decode(data, near_k=65520).k == 65530
    data = layout.encode(_state(k=65536 * 3 + 4))
    assert layout.decode(data, near_k=65536 * 3 - 10).k == 65536 * 3 + 4  # receiver not yet past it
    assert layout.decode(data, near_k=65536 * 3 + 30).k == 65536 * 3 + 4
    assert layout.decode(layout.encode(_state(k=200_000)), near_k=200_000 - 32_000).k == 200_000


@pytest.mark.parametrize("state, field", [
    (_with("eta", 0, 83_886.08), r"north: expected a finite value within \+-83886.07 m"),
    (_with("eta", 1, -90_000.0), r"east: expected a finite value within \+-83886.07 m"),
    (_with("eta", 1, math.nan), r"east: expected a finite value"),
    (_with("eta", 2, 700.0), r"down: expected a finite value within \+-655.34 m"),
    (_with("eta", 3, 3.2), r"roll: expected a finite angle within \+-pi rad"),
    (_with("eta", 4, -3.2), r"pitch: expected a finite angle within \+-pi rad"),
    (_with("eta", 5, math.inf), r"yaw: expected a finite angle"),
    (_with("nu", 0, 33.0), r"u: expected a finite value within \+-32.767 m/s"),
    (_with("nu", 1, -40.0), r"v: expected a finite value within \+-32.767 m/s"),
    (_with("nu", 2, math.nan), r"w: expected a finite value within \+-32.767 m/s"),
    (_with("nu", 5, 3.3), r"r: expected a finite value within \+-3.2767 rad/s"),
    (_state(inputs=np.array([1600.0, 0.0, 0.0])), r"inputs\[0\]: expected a value within \[0, 1525\]"),
    (_state(inputs=np.array([100.0, -0.6, 0.0])), r"inputs\[1\]: expected a value within \[-0.523599, 0.523599\]"),
    (_state(inputs=np.array([100.0, 0.0, math.nan])), r"inputs\[2\]: expected a value within"),
    (_state(inputs=np.array([100.0, 0.0])), r"inputs: expected 3 values, got 2"),
    (_state(kind=3), r"kind: expected LEADER \(1\) or STATE \(2\), got 3"),
    (_state(kind=0), r"kind: expected LEADER \(1\) or STATE \(2\), got 0"),
    (_state(formation_index=16), r"formation_index: expected an integer in 0..15, got 16"),
    (_state(formation_seq=-1), r"formation_seq: expected an integer in 0..15, got -1"),
    (_state(phase=64), r"phase: expected an integer in 0..63, got 64"),
])
def test_every_value_a_packet_cannot_carry_is_refused_by_name(state, field):
    with pytest.raises(PacketError, match=field):
        _layout().encode(state)


def test_angles_at_pi_are_carried_and_yaw_wraps():
    layout = _layout()
    back = layout.decode(layout.encode(_state(eta=np.array([0.0, 0.0, 0.0, math.pi, -math.pi, 7.0]))), 1234)
    assert back.eta[3] == pytest.approx(-math.pi) and back.eta[4] == pytest.approx(-math.pi)
    assert back.eta[5] == pytest.approx(7.0 - 2 * math.pi, abs=RESOLUTION["yaw"] / 2)
    back = layout.decode(layout.encode(_state(eta=np.array([0.0, 0.0, 0.0, 0.0, 0.0, math.pi - 1e-7]))), 1234)
    assert back.eta[5] == pytest.approx(-math.pi)  # the nearest step is pi, which is -pi


def test_bytes_that_are_not_a_packet_are_refused():
    layout = _layout()
    data = layout.encode(_state())
    with pytest.raises(PacketError, match="packet: expected 32 bytes, got 31"):
        layout.decode(data[:-1], 1234)
    with pytest.raises(PacketError, match="packet: expected 32 bytes, got 33"):
        layout.decode(data + b"\0", 1234)
    for kind in (0, 3):
        with pytest.raises(PacketError, match=f"kind: expected LEADER \\(1\\) or STATE \\(2\\), got {kind}"):
            layout.decode(bytes([data[0] & 0xFC | kind]) + data[1:], 1234)
