import pytest

from vehicles.cases import case1
from vehicles.scenario import ScenarioError, load_scenario


def test_case1_loads():
    sc = load_scenario(case1(), "case1")
    assert sc.leader.id == "auv0" and [f.id for f in sc.followers] == ["auv1", "auv2"]


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d.update(duration="long"), r"scenario\.duration: expected a finite number"),
    (lambda d: d.update(colour="red"), r"unknown field\(s\) \['colour'\]"),
    (lambda d: d["vehicles"][1].update(role="boss"), r"vehicles\[1\]\.role: expected one of"),
    (lambda d: d["vehicles"][1]["mpc"].update(n_p="forty"), r"vehicles\[1\]\.mpc\.n_p: expected an integer"),
    (lambda d: d["vehicles"][0]["program"][0].update(rpm=float("nan")), r"program\[0\]\.rpm: expected a finite"),
    (lambda d: d["formation"].update(phases=[]), r"formation\.phases: expected a non-empty list"),
    (lambda d: d["vehicles"].pop(), r"schedule names followers"),
    (lambda d: d["vehicles"][1].update(eta=[0, 0]), r"vehicles\[1\]\.eta: expected a list of 6"),
    (lambda d: d["vehicles"][1].update(model_params={"rho": float("nan")}),
     r"vehicles\[1\]\.model: parameter 'rho' must be a finite number, not nan"),
    (lambda d: d["vehicles"][1].update(model_params={"rho": True}), r"parameter 'rho' must be a finite number"),
    (lambda d: d["vehicles"][1].update(model="bluerov2", model_params={"yaw_rate_kd": -1.0}, actuators=[0.0] * 8),
     r"yaw_rate_kd must be >= 0"),
])
def test_errors_name_the_file_and_the_field(mutate, match):
    data = case1()
    mutate(data)
    with pytest.raises(ScenarioError, match=match) as info:
        load_scenario(data, "bad.toml")
    assert str(info.value).startswith("bad.toml")


def test_a_vehicle_chooses_its_backend_and_a_bridge_needs_a_bluerov2():
    data = case1()
    data["vehicles"][0].update(model="bluerov2", backend="mavlink", connection="udpin:0.0.0.0:14550",
                               program=[{"t": 0.0, "surge": 20.0}], actuators=[0.0] * 8,
                               bridge={"position_timeout": 60.0})
    spec = load_scenario(data, "mixed.toml").vehicles[0]
    assert spec.backend == "mavlink" and spec.connection == "udpin:0.0.0.0:14550"
    assert dict(spec.bridge) == {"position_timeout": 60.0}
    assert load_scenario(case1()).vehicles[1].backend == "sim"

    remus = case1()
    remus["vehicles"][1].update(backend="mavlink", connection="udpin:0.0.0.0:14550")
    with pytest.raises(ScenarioError, match=r"vehicles\[1\]\.model.*bluerov2"):
        load_scenario(remus, "bad.toml")
    stray = case1()
    stray["vehicles"][1]["connection"] = "udpin:0.0.0.0:14550"
    with pytest.raises(ScenarioError, match=r"vehicles\[1\]\.backend"):
        load_scenario(stray, "bad.toml")
    unknown = case1()
    unknown["vehicles"][0].update(model="bluerov2", backend="mavlink", connection="x", bridge={"speed": 1},
                                  program=[{"t": 0.0}], actuators=[0.0] * 8)
    with pytest.raises(ScenarioError, match=r"bridge"):
        load_scenario(unknown, "bad.toml")
    arming = case1()
    arming["vehicles"][0].update(model="bluerov2", backend="mavlink", connection="x", bridge={"arm": "false"},
                                 program=[{"t": 0.0}], actuators=[0.0] * 8)
    with pytest.raises(ScenarioError, match=r"bad.toml: vehicles\[0\]\.bridge\.arm: expected true or false"):
        load_scenario(arming, "bad.toml")
    no_watchdog = case1()
    no_watchdog["vehicles"][0].update(model="bluerov2", backend="mavlink", connection="x",
                                      bridge={"command_timeout": float("inf")}, program=[{"t": 0.0}],
                                      actuators=[0.0] * 8)
    with pytest.raises(ScenarioError, match=r"vehicles\[0\]\.bridge\.command_timeout: expected a finite"):
        load_scenario(no_watchdog, "bad.toml")


def test_two_real_vehicles_cannot_share_a_connection():
    data = case1()
    for i in (1, 2):
        data["vehicles"][i].update(model="bluerov2", backend="mavlink", connection="udpin:0.0.0.0:14550",
                                   actuators=[0.0] * 8)
        data["vehicles"][i].pop("mpc", None)
    with pytest.raises(ScenarioError, match=r"its own connection; shared: \['udpin:0.0.0.0:14550'\]"):
        load_scenario(data, "bad.toml")
