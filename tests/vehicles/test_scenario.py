import pytest

from fleet.cases import case1
from vehicles.scenario import ScenarioError, load_scenario


def test_case1_loads():
    sc = load_scenario(case1(), "case1")
    assert sc.leader.id == "auv0" and [f.id for f in sc.followers] == ["auv1", "auv2"]
    assert sc.plans.tolerance_m == 0.0  # by default every plan is sent, as the paper's cases ran


def test_the_clock_is_the_scenarios_and_lockstep_by_default():
    assert load_scenario(case1()).clock == "lockstep"
    assert load_scenario({**case1(), "clock": "realtime"}).clock == "realtime"


def test_a_scenario_says_when_followers_send_their_plans():
    sc = load_scenario({**case1(), "plans": {"tolerance_m": 0.05, "max_age_s": 5}}, "case1")
    assert (sc.plans.tolerance_m, sc.plans.max_age_s) == (0.05, 5.0)


BAD_FIELDS = [
    (lambda d: d.update(duration="long"), r"bad.toml: duration: expected 'float', got 'str'"),
    (lambda d: d.update(colour="red"), r"bad.toml: unknown field 'colour'; known: name, description, fleet, clock"),
    (lambda d: d["vehicles"][1].update(role="boss"), r"vehicles\[1\]\.role: expected one of 'follower', 'leader'"),
    (lambda d: d["vehicles"][1]["mpc"].update(n_p="forty"), r"vehicles\[1\]\.mpc\.n_p: expected 'int', got 'str'"),
    (lambda d: d["vehicles"][0]["program"][0].update(rpm=float("nan")),
     r"vehicles\[0\]\.program\[0\]\.rpm: expected a finite number, got nan"),
    (lambda d: d["formation"].update(phases=[]), r"formation\.phases: expected length >= 1"),
    (lambda d: d["vehicles"].pop(), r"schedule names followers"),
    (lambda d: d["vehicles"][1].update(eta=[0, 0]), r"vehicles\[1\]\.eta: expected length 6"),
    (lambda d: d["vehicles"][1].update(model_params={"rho": float("nan")}),
     r"vehicles\[1\]\.model: parameter 'rho' must be a finite number, not nan"),
    (lambda d: d["vehicles"][1].update(model_params={"rho": True}), r"parameter 'rho' must be a finite number"),
    (lambda d: d["vehicles"][1].update(model="bluerov2", model_params={"yaw_rate_kd": -1.0}, actuators=[0.0] * 8),
     r"yaw_rate_kd must be >= 0"),
    # every key is used or refused
    (lambda d: d.update(supervisor={"timeout": 5}), r"bad.toml: unknown field 'supervisor'"),
    (lambda d: d.update(paper="section 5.1"), r"bad.toml: unknown field 'paper'"),
    (lambda d: d.update(clock="wallclock"), r"bad.toml: clock: expected one of 'lockstep', 'realtime'"),
    (lambda d: d["vehicles"][1].update(pid={"lookahead": 5.0}), r"vehicles\[1\]\.pid: only on a pid follower"),
    (lambda d: d["vehicles"][1].update(program=[{"t": 0.0}]), r"vehicles\[1\]\.program: only on a leader"),
    (lambda d: d["vehicles"][0].update(mpc={}), r"vehicles\[0\]\.mpc: only on an mpc follower"),
    (lambda d: d["vehicles"][1].update(announce_s=5.0), r"vehicles\[1\]\.announce_s: only on a leader"),
    (lambda d: d["vehicles"][1].update(estimator={}), r"vehicles\[1\]\.estimator: only with a camera table"),
    (lambda d: d["vehicles"][0].update(camera={}), r"vehicles\[0\]\.camera: only on an mpc follower"),
    (lambda d: d["vehicles"][0].update(controller="mpc"),
     r"vehicles\[0\]\.controller: expected program, mission, piloted or excitation for a"),
    (lambda d: d["vehicles"][0].pop("program"), r"vehicles\[0\]\.program: missing: a leader flies its program"),
    (lambda d: d["vehicles"][0]["program"][0].update(thrust=1.0),
     r"vehicles\[0\]\.program\[0\]: unknown field 'thrust'; known: .*rudder_deg"),
]


def _mpc(group=None, **values):
    def mutate(d):
        table = d["vehicles"][1]["mpc"]
        (table.setdefault(group, {}) if group else table).update(values)
    return mutate


def _pid(table):
    def mutate(d):
        d["vehicles"][1].pop("mpc")
        d["vehicles"][1].update(controller="pid", pid=table)
    return mutate


# what would otherwise load and then fail only once a fleet ran (a frozen vehicle, a dead leader, a fallback every
# tick)
FAILING_ONCE_RUNNING = [
    # steps the integrator cannot take, or would take for ever
    (lambda d: d.update(dt=0.5), r"bad.toml: dt: expected an integration step <= 0\.25 s, the most the remus100"),
    (lambda d: d.update(dt=1e-300), r"bad.toml: dt: expected an integration step >= ts / 10000"),
    (lambda d: d.update(duration=0.4), r"bad.toml: duration: expected at least one control period"),
    # controller tables: their values typed by field, checked against the model, no period of their own
    (_mpc("weights", slack_linear=[1.0, 2.0]), r"mpc\.weights\.slack_linear: expected 'float', got 'array'"),
    (_mpc("weights", horizon_decay=[1, 2, 3]), r"mpc\.weights\.horizon_decay: expected 'float'"),
    (_mpc("weights", increment_factors="abc"), r"mpc\.weights\.increment_factors: expected 'array \| null'"),
    (_mpc("limits", min_input=5), r"mpc\.limits\.min_input: expected 'array \| null', got 'int'"),
    (_mpc("weights", position=[1.0, 1.0]), r"mpc\.weights\.position: expected length 3"),
    (_mpc("limits", min_input=[1e9, 0.0, 0.0]), r"vehicles\[1\] \(auv1\): mpc: limits\.min_input .* is above"),
    (_mpc("weights", slack_linear=-1e3), r"mpc\.weights\.slack_linear: expected >= 0"),
    (_mpc("weights", increment_factors=[1.0, -1.0, 1.0]), r"mpc\.weights\.increment_factors\[1\]: expected >= 0"),
    (_mpc("weights", increment_factors=[1.0, 1.0]), r"vehicles\[1\] \(auv1\): mpc: weights.increment_factors needs 3"),
    (_mpc("limits", trust_region=[0.1, 0.1]), r"vehicles\[1\] \(auv1\): mpc: limits.trust_region needs one"),
    (_mpc("weights", increment_weight=3.0), r"mpc\.weights: unknown field 'increment_weight'; known: increment,"),
    (_mpc(increment_weight=3.0), r"vehicles\[1\]\.mpc: unknown field 'increment_weight'"),
    (_mpc("loop", radius=15.0, min_speed=2.0), r"vehicles\[1\]\.mpc\.loop: need 0 < min_speed <= max_speed"),
    (_mpc(n_p=4, n_c=5), r"vehicles\[1\]\.mpc: n_c 5 is longer than the prediction horizon n_p 4"),
    (_mpc(n_sub=10**9), r"vehicles\[1\]\.mpc\.n_sub: expected <= 100"),
    (_mpc(n_sub=3), r"vehicles\[1\]\.mpc\.n_sub: expected at least 4 \(a prediction step ts / n_sub <= 0\.25 s, "
                    r"the most the remus100 model integrates stably\), got 3"),
    (_mpc(ts=2.0), r"vehicles\[1\]\.mpc\.ts: expected no ts here"),
    (lambda d: d["vehicles"][1].update(mpc=5), r"vehicles\[1\]\.mpc: expected 'object \| null', got 'int'"),
    (lambda d: d["vehicles"][1].update(mpc="abc"), r"vehicles\[1\]\.mpc: expected 'object \| null'"),
    (lambda d: d["vehicles"][1].update(mpc=[]), r"vehicles\[1\]\.mpc: expected 'object \| null'"),
    (_pid({"lookahead": [1, 2]}),
     r"pid\.lookahead: expected 'float', got 'array'"),
    (_pid({"lookahead": 0.0}), r"pid\.lookahead: expected > 0"),
    (_pid({"k_speed_p": -1.0}), r"pid\.k_speed_p: expected >= 0"),
    (_pid({"ts": 2.0}), r"pid\.ts: expected no ts here"),
    (lambda d: d["vehicles"][1].update(model_params=5), r"vehicles\[1\]\.model_params: expected 'str \| object'"),
    (lambda d: d["formation"]["phases"][0].update(offsets=5), r"phases\[0\]\.offsets: expected 'object'"),
    # a table's keys are named, not shown as [...]
    (lambda d: d["formation"]["phases"][0]["offsets"].update(auv1=[1.0, 2.0]),
     r"bad.toml: formation\.phases\[0\]\.offsets\.auv1: expected length 3, got 2"),
    (lambda d: d["formation"]["phases"][0]["offsets"].update(auv1=[1.0, 2.0, float("nan")]),
     r"bad.toml: formation\.phases\[0\]\.offsets\.auv1\[2\]: expected a finite number"),
    (lambda d: d["formation"]["phases"][0]["offsets"].update({"auv 3": [1.0, 2.0, 3.0]}),
     r"bad.toml: formation\.phases\[0\]\.offsets\.auv 3: expected matching"),
    (lambda d: d["environment"]["current"].update(speed=float("inf")),
     r"bad.toml: environment\.current\.speed: expected a finite number"),
    (lambda d: d["formation"]["phases"][0].update(offsets=True), r"phases\[0\]\.offsets: expected 'object'"),
    # ids go into Zenoh keys and file names
    (lambda d: d["vehicles"][0].update(id="auv/0"), r"vehicles\[0\]\.id: expected matching"),
    (lambda d: d["vehicles"][0].update(id="../x"), r"vehicles\[0\]\.id: expected matching"),
    # a string that Python would take for true
    (lambda d: d.setdefault("environment", {}).setdefault("proximity", {}).update(enabled="false"),
     r"environment\.proximity\.enabled: expected 'bool', got 'str'"),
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
    (lambda d: d["vehicles"][1].update(actuators=[0.0, 0.0]), r"vehicles\[1\]\.actuators: expected 3 actuator"),
    (lambda d: d["vehicles"][1].update(nu=[1e6, 0, 0, 0, 0, 0]), r"vehicles\[1\]\.nu: expected velocities within"),
    # what the fleet's messages could not carry (vehicles/limits.py): a vehicle failed at its first message
    (_mpc(n_p=220), r"bad.toml: vehicles\[1\]\.mpc\.n_p: expected <= 199$"),
    (lambda d: d["formation"].update(phases=[{"t": float(i), "offsets": d["formation"]["phases"][0]["offsets"]}
                                             for i in range(65)]),
     r"formation\.phases: expected length <= 64"),
    (lambda d: d["vehicles"].extend([d["vehicles"][1]] * 1024), r"vehicles: expected length <= 1025"),
    # values of the wrong type, named, not converted or failing deep inside
    (lambda d: d.update(environment={"current": {"speed": 0.1, "profile": [[0, 1.0], ["10", "05"]]}}),
     r"environment\.current\.profile\[1\]\[0\]: expected 'float', got 'str'"),
    (lambda d: d.update(environment={"current": {"speed": 0.1, "profile": [[True, False]]}}),
     r"environment\.current\.profile\[0\]\[0\]: expected 'float', got 'bool'"),
    (lambda d: d.update(environment={"current": {"speed": 0.1, "profile": [[0, 1, 2]]}}),
     r"environment\.current\.profile\[0\]: expected length 2"),
    (lambda d: d.update(environment={"current": {"speed": 0.1, "profile": 5}}),
     r"environment\.current\.profile: expected 'array', got 'int'"),
    (lambda d: d.update(fleet=0), r"bad.toml: fleet: expected 'str \| null', got 'int'"),
    (lambda d: d.update(fleet="a/b"), r"bad.toml: fleet: expected matching"),
    # when followers send their plans
    (lambda d: d.update(plans={"tolerance_m": -0.1}), r"plans\.tolerance_m: expected >= 0"),
    (lambda d: d.update(plans={"max_age_s": 0.0}), r"plans\.max_age_s: expected > 0"),
    (lambda d: d.update(plans={"tolerance": 0.1}), r"plans: unknown field 'tolerance'; known: tolerance_m, max_age_s"),
    (lambda d: d.update(plans=0.1), r"plans: expected 'object', got 'float'"),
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
    with pytest.raises(ScenarioError, match=r"vehicles\[0\]\.bridge: unknown field 'speed'; known: source_system"):
        load_scenario(unknown, "bad.toml")
    arming = case1()
    arming["vehicles"][0].update(model="bluerov2", backend="mavlink", connection="x", bridge={"arm": "false"},
                                 program=[{"t": 0.0}], actuators=[0.0] * 8)
    with pytest.raises(ScenarioError, match=r"bad.toml: vehicles\[0\]\.bridge\.arm: expected 'bool', got 'str'"):
        load_scenario(arming, "bad.toml")
    no_watchdog = case1()
    no_watchdog["vehicles"][0].update(model="bluerov2", backend="mavlink", connection="x",
                                      bridge={"command_timeout": float("inf")}, program=[{"t": 0.0}],
                                      actuators=[0.0] * 8)
    with pytest.raises(ScenarioError, match=r"vehicles\[0\]\.bridge\.command_timeout: expected <= 10\.0"):
        load_scenario(no_watchdog, "bad.toml")


def test_a_simulated_bluerov2_cannot_lead_on_an_open_loop_program_of_surge_sway_or_yaw():
    """Its yaw-sway mode spins it under any held surge demand: refused, pointing to a mission; a program of heave
    alone (it keeps still) and a real vehicle's program (its own autopilot's stabilisation) are accepted."""
    data = case1()
    data["vehicles"][0].update(model="bluerov2", program=[{"t": 0.0, "surge": 40.0}, {"t": 10.0, "yaw": 1.0}],
                               actuators=[0.0] * 8)
    with pytest.raises(ScenarioError, match=r"vehicles\[0\]\.program: expected no surge, yaw held open loop.*"
                                            r"controller = \"mission\""):
        load_scenario(data, "bad.toml")
    data["vehicles"][0]["program"] = [{"t": 0.0, "heave": 5.0}]
    assert load_scenario(data).leader.program is not None
    data["vehicles"][0].update(backend="mavlink", connection="udpin:0.0.0.0:14550",
                               program=[{"t": 0.0, "surge": 20.0}])
    assert load_scenario(data).leader.backend == "mavlink"


def test_a_prediction_steps_at_most_the_models_stable_step():
    """ts / n_sub within the model's max_dt (a BlueROV2's 0.1 s): an n_sub not given is raised to the least that
    keeps it, one given below it is refused naming the field, one above it is kept."""
    def bluerov2_follower(**mpc):
        data = case1()
        data["vehicles"][1].update(model="bluerov2", actuators=[0.0] * 8, mpc=mpc)
        return data

    assert load_scenario(case1()).vehicles[1].mpc.n_sub == 4  # a REMUS 100's 0.25 s
    assert load_scenario(bluerov2_follower()).vehicles[1].mpc.n_sub == 10
    assert load_scenario(bluerov2_follower(n_sub=12)).vehicles[1].mpc.n_sub == 12
    with pytest.raises(ScenarioError, match=r"bad.toml: vehicles\[1\]\.mpc\.n_sub: expected at least 10 \(a "
                                            r"prediction step ts / n_sub <= 0\.1 s.*bluerov2.*got 5"):
        load_scenario(bluerov2_follower(n_sub=5), "bad.toml")


def _bridged(**bridge):
    data = case1()
    data["vehicles"][0].update(model="bluerov2", backend="mavlink", connection="udpin:0.0.0.0:14550",
                               program=[{"t": 0.0, "surge": 20.0}], actuators=[0.0] * 8, bridge=bridge)
    return data


def test_the_fleets_frame_is_one_geodetic_origin_and_a_vehicle_cannot_have_its_own():
    """[frame] origin places the fleet's frame on the earth (a real vehicle's positions are put in it); none by
    default, and needed by two real vehicles. A bad one is refused by its field; a vehicle's bridge.origin, a second
    frame, by a clear word."""
    assert load_scenario(case1()).frame_origin is None
    data = _bridged()
    data["frame"] = {"origin": [56.0, 10.25]}
    assert load_scenario(data).frame_origin == (56.0, 10.25)
    for origin, match in (([float("nan"), 10.0], r"frame\.origin\[0\]: expected >= -85\.0, got nan"),
                          ([56.0, 181.0], r"frame\.origin\[1\]: expected <= 180\.0"),
                          ([56.0], r"frame\.origin: expected .*length 2"), ("here", r"frame\.origin: expected")):
        data["frame"] = {"origin": origin}
        with pytest.raises(ScenarioError, match=f"bad.toml: {match}"):
            load_scenario(data, "bad.toml")
    data["frame"] = {}
    with pytest.raises(ScenarioError, match=r"frame: missing required field 'origin'"):
        load_scenario(data, "bad.toml")
    two = _bridged()
    two["vehicles"][1].update(model="bluerov2", backend="mavlink", connection="udpin:0.0.0.0:14551",
                              actuators=[0.0] * 8)
    two["vehicles"][1].pop("mpc", None)
    with pytest.raises(ScenarioError, match=r"bad.toml: frame: missing: real vehicles \['auv0', 'auv1'\] share"):
        load_scenario(two, "bad.toml")
    two["frame"] = {"origin": [56.0, 10.0]}
    assert [v.backend for v in load_scenario(two).vehicles[:2]] == ["mavlink", "mavlink"]
    own = _bridged(origin=[560_000_000, 100_000_000])
    with pytest.raises(ScenarioError, match=r"bad.toml: vehicles\[0\]\.bridge\.origin: the fleet's frame has one "
                                            r"origin, the scenario's \[frame\] origin"):
        load_scenario(own, "bad.toml")


def test_two_real_vehicles_cannot_share_a_connection():
    data = case1()
    for i in (1, 2):
        data["vehicles"][i].update(model="bluerov2", backend="mavlink", connection="udpin:0.0.0.0:14550",
                                   actuators=[0.0] * 8)
        data["vehicles"][i].pop("mpc", None)
    with pytest.raises(ScenarioError, match=r"its own connection; shared: \['udpin:0.0.0.0:14550'\]"):
        load_scenario(data, "bad.toml")


def test_the_core_imports_nothing_from_the_shell():
    """vehicles/ is pure numerics: the fleet runtime and the bridge import it, never the other way round."""
    from pathlib import Path
    import re

    root = Path(__file__).resolve().parents[2] / "vehicles"
    shell = re.compile(r"^\s*(from|import)\s+(fleet|bridge)\b", re.M)
    assert [str(p) for p in root.rglob("*.py") if shell.search(p.read_text())] == []


def test_one_id_rule_for_scenarios_and_keys():
    from fleet import keys
    from vehicles import schema

    assert keys.ID_PATTERN is schema.ID_PATTERN
    data = case1()
    data["vehicles"][2]["id"] = "x" * 65  # what a Zenoh key may not hold
    with pytest.raises(ScenarioError, match=r"vehicles\[2\]\.id: expected matching"):
        load_scenario(data, "bad.toml")
    assert not keys.valid_id("x" * 65)


def test_case1_is_read_from_its_file_and_its_parts_from_the_leaders_program():
    from fleet.cases import case1_parts

    assert case1()["name"] == "case1" and case1(0.25)["name"] == "case1-paper-speed"
    assert case1_parts() == (("straight", 0.0, 300.0), ("right", 300.0, 500.0), ("left", 500.0, 800.0))
