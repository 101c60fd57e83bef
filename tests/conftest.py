"""The test process is set up as every fleet process is, before any test module imports numpy or numba: one
thread per numerical library, and numba's cache of the compiled sources (vehicles.process).

Before the workers start, the controlling process compiles the numerical code into that cache once (a tick of
every vehicle of the scenarios below, as the launcher's warm-up does): after an install or an edit of compiled
code, compiling takes minutes on 2 cores, and the fleets of the tests would otherwise spend them inside their
timeouts and beside a test vehicle's real-time clock."""

from vehicles.process import prepare

prepare()

WARM_UP = ("case1", "case1-realistic", "mixed", "piloted-leader", "pool", "waypoints-bluerov2")


def pytest_configure(config) -> None:
    if hasattr(config, "workerinput"):  # an xdist worker: the controlling process has compiled
        return
    from fleet import resources
    from fleet.vehicle import warm_up_node
    from vehicles.scenario import load_scenario_file

    for name in WARM_UP:
        scenario, _ = load_scenario_file(resources.scenario(name))
        for vehicle in scenario.vehicles:
            warm_up_node(scenario, vehicle.id)
