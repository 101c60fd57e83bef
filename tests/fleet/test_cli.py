"""The command line refuses bad values with a clear message and exit code 2, before anything starts."""

from __future__ import annotations

import pytest

from fleet.cli import main
from tests.fleet.runs import CASE1


@pytest.mark.parametrize("value", ["nan", "inf", "-5", "0", "long"])
def test_a_duration_must_be_a_finite_number_of_seconds(value, capsys):
    with pytest.raises(SystemExit) as done:
        main(["run", str(CASE1), "--duration", value])
    assert done.value.code == 2 and "--duration" in capsys.readouterr().err


def test_a_fleet_name_must_fit_in_a_key(tmp_path, capsys):
    with pytest.raises(SystemExit) as done:
        main(["formation", str(CASE1), "--fleet", "bad/fleet", "--connect", "tcp/127.0.0.1:1"])
    assert done.value.code == 2 and "'/'" in capsys.readouterr().err


def test_an_endpoint_zenoh_cannot_read_is_named(tmp_path, capsys):
    assert main(["run", str(CASE1), "--listen", "garbage", "--duration", "5", "--out", str(tmp_path)]) == 2
    assert "listen endpoint 'garbage': not a Zenoh endpoint" in capsys.readouterr().err
