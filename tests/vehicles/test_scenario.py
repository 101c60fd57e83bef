import pytest

from vehicles.cases import case1
from vehicles.scenario import ScenarioError, load_scenario


def test_case1_loads():
    sc = load_scenario(case1(), "case1")
    assert sc.leader.id == "auv0" and [f.id for f in sc.followers] == ["auv1", "auv2"]
    assert sc.plans.tolerance_m == 0.0  # by default every plan is sent, as the paper's cases ran


def test_a_scenario_says_when_followers_send_their_plans():
    sc = load_scenario({**case1(), "plans": {"tolerance_m": 0.05, "max_age_s": 5}}, "case1")
    assert (sc.plans.tolerance_m, sc.plans.max_age_s) == (0.05, 5.0)


BAD_FIELDS = [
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
]


def _mpc(**values):
    return lambda d: d["vehicles"][1]["mpc"].update(values)


# what used to load and then fail only once a fleet ran (a frozen vehicle, a dead leader, a fallback every tick)
FAILING_ONCE_RUNNING = [
    # steps the integrator cannot take, or would take for ever
    (lambda d: d.update(dt=0.5), r"scenario\.dt: expected an integration step <= 0\.25 s, the most the remus100"),
    (lambda d: d.update(dt=1e-300), r"scenario\.dt: expected an integration step >= ts / 10000"),
    (lambda d: d.update(duration=0.4), r"scenario\.duration: expected at least one control period"),
    # controller tables: their values typed by field, checked against the model, no period of their own
    (_mpc(slack_linear=[1.0, 2.0]), r"mpc\.slack_linear: expected a finite number, got \[1\.0, 2\.0\]"),
    (_mpc(horizon_decay=[1, 2, 3]), r"mpc\.horizon_decay: expected a finite number"),
    (_mpc(increment_factors="abc"), r"mpc\.increment_factors: expected a list of finite numbers"),
    (_mpc(min_input=5), r"mpc\.min_input: expected a list of finite numbers"),
    (_mpc(position_weight=[1.0, 1.0]), r"position_weight needs 3 values"),
    (_mpc(min_input=[1e9, 0.0, 0.0]), r"vehicles\[1\] \(auv1\): mpc: min_input .* is above the inputs' upper"),
    (_mpc(slack_linear=-1e3), r"must be finite and >= 0"),
    (_mpc(increment_factors=[1.0, -1.0, 1.0]), r"must be finite and >= 0"),
    (_mpc(n_p=10**12), r"1 <= n_p <= 400"),
    (_mpc(n_sub=10**9), r"1 <= n_sub <= 100"),
    (_mpc(ts=2.0), r"vehicles\[1\]\.mpc\.ts: expected no ts here"),
    (lambda d: d["vehicles"][1].update(mpc=5), r"vehicles\[1\]\.mpc: expected a table, got 5"),
    (lambda d: d["vehicles"][1].update(mpc="abc"), r"vehicles\[1\]\.mpc: expected a table"),
    (lambda d: d["vehicles"][1].update(mpc=[]), r"vehicles\[1\]\.mpc: expected a table"),
    (lambda d: d["vehicles"][1].update(controller="pid", pid={"lookahead": [1, 2]}),
     r"pid\.lookahead: expected a finite number"),
    (lambda d: d["vehicles"][1].update(controller="pid", pid={"lookahead": 0.0}), r"pid: lookahead must be > 0"),
    (lambda d: d["vehicles"][1].update(controller="pid", pid={"k_speed_p": -1.0}), r"pid: k_speed_p must be"),
    (lambda d: d["vehicles"][1].update(controller="pid", pid={"ts": 0.0}), r"pid\.ts: expected no ts here"),
    (lambda d: d["vehicles"][1].update(model_params=5), r"vehicles\[1\]\.model_params: expected a table"),
    (lambda d: d["formation"]["phases"][0].update(offsets=5), r"phases\[0\]\.offsets: expected a table"),
    (lambda d: d["formation"]["phases"][0].update(offsets=True), r"phases\[0\]\.offsets: expected a table"),
    # ids go into Zenoh keys and file names
    (lambda d: d["vehicles"][0].update(id="auv/0"), r"vehicles\[0\]\.id: expected an id of 1-64"),
    (lambda d: d["vehicles"][0].update(id="../x"), r"vehicles\[0\]\.id: expected an id of 1-64"),
    # a string that Python would take for true
    (lambda d: d.setdefault("environment", {}).setdefault("proximity", {}).update(enabled="false"),
     r"environment\.proximity\.enabled: expected true or false"),
    # an environment the fleet's clock could not carry
    (lambda d: d.setdefault("environment", {}).update(current={"speed": 12.0}),
     r"environment\.current: expected a current of at most 10"),
    (lambda d: d.setdefault("environment", {}).update(current={"speed": 1.0,
                                                               "profile": [[0, 1], [25, 1], [30, 150]]}),
     r"environment\.current: expected a current of at most 10"),
    (lambda d: d.setdefault("environment", {}).update(current={"speed": 1.0, "profile": [[0, 0], [0.05, 1]]}),
     r"environment\.current\.profile: expected a change of current with depth of at most 10"),
    (lambda d: d.setdefault("environment", {}).update(proximity={"max_force": 2e4}),
     r"environment\.proximity\.max_force: expected a total proximity force of at most 10000"),
    # a start the plant cannot integrate
    (lambda d: d["vehicles"][1].update(actuators=[1e9, 0.0, 0.0]), r"vehicles\[1\]\.actuators: expected actuator"),
    (lambda d: d["vehicles"][1].update(nu=[1e6, 0, 0, 0, 0, 0]), r"vehicles\[1\]\.nu: expected velocities within"),
    # what the fleet's messages could not carry (vehicles/limits.py): a vehicle failed at its first message
    (_mpc(n_p=220), r"vehicles\[1\]\.mpc\.n_p: expected an integer <= 199 \(the follower's plan"),
    (lambda d: d["formation"].update(phases=[{"t": float(i), "offsets": d["formation"]["phases"][0]["offsets"]}
                                             for i in range(65)]),
     r"formation\.phases: expected at most 64 phases .*, got '65 phases'"),
    (lambda d: d["vehicles"].extend([d["vehicles"][1]] * 1024), r"vehicles: expected at most 1025 vehicles"),
    # values of the wrong type, named, not converted or failing deep inside
    (lambda d: d.update(environment={"current": {"speed": 0.1, "profile": [[0, 1.0], ["10", "05"]]}}),
     r"environment\.current\.profile\[1\]: expected a pair \[depth_m, factor\] of finite numbers"),
    (lambda d: d.update(environment={"current": {"speed": 0.1, "profile": [[True, False]]}}),
     r"environment\.current\.profile\[0\]: expected a pair"),
    (lambda d: d.update(environment={"current": {"speed": 0.1, "profile": [[0, 1, 2]]}}),
     r"environment\.current\.profile\[0\]: expected a pair"),
    (lambda d: d.update(environment={"current": {"speed": 0.1, "profile": 5}}),
     r"environment\.current\.profile: expected a list of \[depth_m, factor\] pairs"),
    (lambda d: d.update(fleet=0), r"scenario\.fleet: expected a fleet name"),
    # when followers send their plans
    (lambda d: d.update(plans={"tolerance_m": -0.1}), r"plans\.tolerance_m: expected a number >= 0"),
    (lambda d: d.update(plans={"max_age_s": 0.0}), r"plans\.max_age_s: expected a number > 0"),
    (lambda d: d.update(plans={"tolerance": 0.1}), r"plans: unknown field\(s\) \['tolerance'\]"),
    (lambda d: d.update(plans=0.1), r"plans: expected a table"),
]


@pytest.mark.parametrize("mutate,match", BAD_FIELDS + FAILING_ONCE_RUNNING)
def test_errors_name_the_file_and_the_field(mutate, match):
    data = case1()
    mutate(data)
    with pytest.raises(ScenarioError, match=match) as info:
        load_scenario(data, "bad.toml")
    assert str(info.value).startswith("bad.toml")


def test_a_long_name_makes_a_fleet_name_that_fits_a_key():
    data = case1()
    data.pop("fleet", None)
    data["name"] = "x" * 70
    assert load_scenario(data, "long.toml").fleet == "x" * 64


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
