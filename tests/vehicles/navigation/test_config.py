"""The [vehicles.navigation] table: defaults, ranges, unknown keys and cross-field rules, each error naming its
field; and the chi-square gate's quantiles."""

import math

import pytest
from scipy.stats import chi2

from vehicles.navigation.config import (AhrsConfig, NavigationConfig, RelativeFixConfig, bias_walk_rad_per_sqrt_s,
                                        chi2_quantile)
from vehicles.schema import decode


def test_an_empty_table_is_every_default_with_no_fix():
    config = decode({}, NavigationConfig)
    assert config == NavigationConfig()
    assert config.absolute_fix is None and config.relative_fix is None
    assert config.dvl.velocity_sigma == 0.02 and config.dvl.scale_error == 0.003
    assert config.ahrs.heading_sigma_deg == 0.5 and config.depth.sigma_m == 0.05
    full = decode({"relative_fix": {}, "absolute_fix": {"period_s": 600}, "seed": 4}, NavigationConfig)
    assert full.relative_fix == RelativeFixConfig() and full.absolute_fix.period_s == 600.0 and full.seed == 4


@pytest.mark.parametrize("table, message", [
    ({"dvll": {}}, "unknown field 'dvll'"),
    ({"dvl": {"sigma": 0.1}}, "navigation.dvl: unknown field 'sigma'"),
    ({"relative_fix": {"range_std_m": 0.1}}, "navigation.relative_fix: unknown field 'range_std_m'"),
    ({"filter": {"gate": 10}}, "navigation.filter: unknown field 'gate'"),
])
def test_an_unknown_key_is_refused_by_its_path(table, message):
    with pytest.raises(ValueError, match=message):
        decode(table, NavigationConfig, "navigation")


@pytest.mark.parametrize("table, field", [
    ({"dvl": {"velocity_sigma": -0.1}}, "navigation.dvl.velocity_sigma: expected >= 0"),
    ({"dvl": {"scale_error": 0.5}}, "navigation.dvl.scale_error: expected <= 0.1"),
    ({"ahrs": {"heading_sigma_deg": float("nan")}}, "navigation.ahrs.heading_sigma_deg: expected"),
    ({"ahrs": {"heading_bias_walk_deg_per_sqrt_hour": float("inf")}}, "heading_bias_walk_deg_per_sqrt_hour"),
    ({"depth": {"sigma_m": 0.0}}, "navigation.depth.sigma_m: expected > 0"),
    ({"absolute_fix": {"period_s": 0}}, "navigation.absolute_fix.period_s: expected > 0"),
    ({"relative_fix": {"dropout": 1.0}}, "navigation.relative_fix.dropout: expected < 1"),
    ({"relative_fix": {"bearing_sigma_deg": 0.0}}, "navigation.relative_fix.bearing_sigma_deg: expected > 0"),
    ({"filter": {"gate_probability": 1.0}}, "navigation.filter.gate_probability: expected <= 0.999999"),
    ({"filter": {"reacquire_after": -1}}, "navigation.filter.reacquire_after: expected >= 0"),
    ({"seed": -3}, "navigation.seed: expected >= 0"),
    ({"seed": 1.5}, "navigation.seed: expected 'int'"),
    ({"relative_fix": {"min_range_m": 50.0, "max_range_m": 20.0}},
     "navigation.relative_fix.max_range_m: expected > min_range_m"),
    ({"filter": {"leader_drift_sigma_m_s": 0.03}}, "navigation.filter: the leader_drift settings need a relative_fix"),
])
def test_a_bad_value_is_refused_naming_its_field(table, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.").replace("(", r"\(")):
        decode(table, NavigationConfig, "navigation")


def test_a_table_built_in_code_is_checked_by_the_same_rules():
    with pytest.raises(ValueError, match="max_range_m"):
        RelativeFixConfig(min_range_m=5.0, max_range_m=2.0)
    with pytest.raises(ValueError, match="roll_pitch_sigma_deg"):
        AhrsConfig(roll_pitch_sigma_deg=-1.0)


def test_the_bias_walk_of_the_default_is_one_degree_in_ten_minutes():
    walk = bias_walk_rad_per_sqrt_s(AhrsConfig())
    assert math.degrees(walk * math.sqrt(600.0)) == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("dof", [1, 2, 3])
@pytest.mark.parametrize("p", [0.5, 0.9, 0.99, 0.999, 0.999999])
def test_the_gates_are_chi_square_quantiles(dof, p):
    assert chi2_quantile(p, dof) == pytest.approx(chi2.ppf(p, dof), rel=1e-9)
