"""python -m fleet.identify_check: the plant's factors are read as bridge.testvehicle reads them, a bad one refused
with its name and nothing flown."""

import pytest

from fleet.identify_check import main


@pytest.mark.parametrize("pair, message", [("drag", "--plant drag: expected NAME=NUMBER"),
                                           ("drag=3", "--plant drag: expected a factor from 0.5 to 2"),
                                           ("fin_lift=0.9", "--plant fin_lift: the bluerov2 has no fins"),
                                           ("speed=1", "--plant unknown field 'speed'")])
def test_a_bad_plant_factor_is_refused_naming_it(pair, message, capsys):
    with pytest.raises(SystemExit) as exited:
        main(["--plant", pair])
    assert exited.value.code == 2 and message in capsys.readouterr().err
