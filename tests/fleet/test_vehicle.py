"""The vehicle process's own handling of what the supervisor sends, on a real session through a loopback router."""

import numpy as np

from fleet.messages import decode, encode, encode_clock
from fleet.session import client_config, free_loopback_endpoint, open_session, router_config
from fleet.vehicle import VehicleProcess
from tests.fleet.runs import CASE1
from vehicles.scenario import load_scenario_file


def test_a_vehicle_takes_its_own_row_of_the_clock_and_still_water_when_the_clock_names_it_not():
    scenario, _ = load_scenario_file(CASE1)
    endpoint = free_loopback_endpoint()
    with open_session(router_config(endpoint), "router"), open_session(client_config(endpoint), "auv1") as session:
        process = VehicleProcess(scenario, "auv1", session)
        try:
            rows = {"auv0": np.full(12, 0.5), "auv1": np.arange(12.0), "auv2": np.zeros(12)}
            assert np.array_equal(process._env(decode(encode_clock(3, 3.0, rows), "clock")), np.arange(12.0))
            assert process.rejects.total == 0
            others = decode(encode_clock(4, 4.0, {"auv0": np.ones(12), "auv2": np.ones(12)}), "clock")
            assert np.array_equal(process._env(others), np.zeros(12))  # still water, never another's row
            bare = decode(encode("clock", k=5, t=5.0), "clock")
            assert np.array_equal(process._env(bare), np.zeros(12))
            assert process.rejects.as_dict() == {"clock": {"value": 2}}  # both counted
        finally:
            process.close()
