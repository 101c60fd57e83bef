"""The pulses that carry a small demand through the ESCs' dead band (bridge/deadband.py), on ArduSub's chain."""

import numpy as np
import pytest

from bridge import ardusub
from bridge.convert import StickMap, sticks_from_force
from bridge.deadband import DeadBandPulser
from vehicles.models import get_model

PARAMS = get_model("bluerov2").description
TCM, F_MAX, F_MIN = PARAMS.thruster_matrix(), PARAMS.thrust_forward, -PARAMS.thrust_reverse
GAIN = 0.5
STICK_MAP = StickMap.for_vehicle(TCM, F_MAX, F_MIN, GAIN, 1.0)
BAND = ardusub.dead_band_command(ardusub.ESC_DEAD_BAND_US)


def _through_the_escs(sticks):
    return ardusub.force_demand_from_sticks(sticks, GAIN, 1.0, TCM, F_MAX, F_MIN, BAND)


def _average(demand, seconds=30.0, rate=10.0):
    """The force the vehicle's ESCs give, averaged over the sends at ``rate`` of a constant demand."""
    sticks, _ = sticks_from_force(np.asarray(demand, dtype=float), STICK_MAP)
    pulser = DeadBandPulser(ardusub.ESC_DEAD_BAND_US, rate, TCM, F_MAX, F_MIN)
    sent = [pulser.sticks(sticks, GAIN, 1.0, i / rate) for i in range(int(seconds * rate))]
    return np.mean([_through_the_escs(s) for s in sent], axis=0), sent, sticks


def test_the_dead_band_swallows_a_small_demand_sent_as_it_is():
    sticks, _ = sticks_from_force(np.array([3.0, 0.0, 0.0, 0.0]), STICK_MAP)
    assert np.allclose(_through_the_escs(sticks), 0.0)
    assert ardusub.force_demand_from_sticks(sticks, GAIN, 1.0, TCM, F_MAX, F_MIN)[0] == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize("demand", [[0.8, 0, 0, 0], [3.0, 0, 0, 0], [0, -1.2, 0, 0], [0, 0, 0, 0.4],
                                    [2.0, 0.5, 0, 0.1], [0, 0, 2.0, 0], [0, 0, -2.5, 0],
                                    [-1.36, 2.31, 0, -0.02], [-1.79, -2.72, 1.0, 0.047], [2.2, 0.9, -1.5, 0.04]])
def test_pulses_give_a_demand_inside_the_band_on_average(demand):
    """Within 0.005 N m and 0.02 N plus 3 % of the demand as the sticks give it without a band (the T200's weaker
    reverse makes one axis at a time differ a little from all at once): a combined demand too, whose pulses would
    turn the vehicle if a motor of a pulse sat inside the band while the others pushed."""
    average, sent, sticks = _average(demand, rate=50.0)
    ideal = ardusub.force_demand_from_sticks(sticks, GAIN, 1.0, TCM, F_MAX, F_MIN)
    assert np.allclose(average[:3], ideal[:3], atol=0.02 + 0.03 * np.max(np.abs(ideal[:3])))
    assert abs(average[3] - ideal[3]) <= 0.005
    assert any(s != sticks for s in sent), "the demand went out as it is"
    for s in sent:  # each send is neutral on a group, or beyond the band on every motor of it, one axis at a time
        motors = ardusub.motor_commands(ardusub.axes_from_sticks(s, GAIN))
        for group in (motors[ardusub.HORIZONTAL_MOTORS], motors[ardusub.VERTICAL_MOTORS]):
            assert np.max(np.abs(group)) == 0.0 or np.min(np.abs(group)) > BAND


def test_a_demand_beyond_the_band_goes_out_as_it_is():
    average, sent, sticks = _average([15.0, 0.0, 0.0, 0.0])
    assert all(s == sticks for s in sent)
    assert average[0] == pytest.approx(15.0, abs=0.05)


def test_pulses_follow_a_demand_that_turns_round_without_carrying_the_old_direction():
    pulser = DeadBandPulser(ardusub.ESC_DEAD_BAND_US, 10.0, TCM, F_MAX, F_MIN)
    forward, _ = sticks_from_force(np.array([2.0, 0, 0, 0]), STICK_MAP)
    back, _ = sticks_from_force(np.array([-2.0, 0, 0, 0]), STICK_MAP)
    for i in range(15):
        pulser.sticks(forward, GAIN, 1.0, i * 0.1)
    forces = [_through_the_escs(pulser.sticks(back, GAIN, 1.0, 1.5 + i * 0.1))[0] for i in range(100)]
    assert max(forces) <= 0.0
    assert np.mean(forces) == pytest.approx(-2.0, abs=0.1)


def test_without_a_dead_band_nothing_is_pulsed():
    pulser = DeadBandPulser(0.0, 10.0, TCM, F_MAX, F_MIN)
    sticks, _ = sticks_from_force(np.array([0.5, 0.2, -0.3, 0.1]), STICK_MAP)
    assert all(pulser.sticks(sticks, GAIN, 1.0, i * 0.1) == sticks for i in range(20))


@pytest.mark.parametrize("band, rate", [(-1.0, 10.0), (float("nan"), 10.0), (25.0, 0.0)])
def test_a_bad_pulser_is_refused(band, rate):
    with pytest.raises(ValueError, match="dead band pulser"):
        DeadBandPulser(band, rate, TCM, F_MAX, F_MIN)
