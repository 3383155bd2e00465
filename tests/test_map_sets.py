"""Map sets over supply pressure: `sweep --supply-pressure A:B:S` writes one sweep folder per
pressure and one DCM file with a KENNFELD each, for a controller that plays the map of the
pressure nearest its rail-pressure reading (the coarse case: 3000 rpm at 5.94 and 6.06 MPa,
one cold optimisation each, no robustness samples)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from camless.campaigns.map_sets import MAX_MAPS, pressure_label, supply_pressure_axis
from camless.cli import app, supply_pressures
from camless.errors import InputError
from camless.simulation.current import read_current_csv

runner = CliRunner()


def test_a_pressure_range_or_list_is_a_set_and_one_pressure_is_none():
    assert supply_pressures(None) is None and supply_pressures("6MPa") is None
    assert supply_pressures("5.94MPa:6.06MPa:0.06MPa") == pytest.approx([5.94e6, 6e6, 6.06e6])
    assert supply_pressures("60 bar, 6.06MPa") == pytest.approx([6e6, 6.06e6])
    with pytest.raises(InputError, match="no unit"):
        supply_pressures("5.94:6.06:0.06")
    assert pressure_label(6.03e6) == "6030kPa"


def test_the_axis_refuses_too_many_maps_names_that_collide_and_a_pressure_out_of_range(problem):
    with pytest.raises(InputError, match=f"at most {MAX_MAPS}"):
        supply_pressure_axis(problem, 6e6 + 1e3 * np.arange(MAX_MAPS + 1))
    with pytest.raises(InputError, match="share the map name '6000kPa'"):
        supply_pressure_axis(problem, [5.9e6, 6.0e6, 6.0002e6])
    axis = supply_pressure_axis(problem, [6.06e6, 5.94e6])
    assert axis.values == (5.94e6, 6.06e6)
    assert axis.point(problem, 6.06e6).scenario.p_0 == 6.06e6
    with pytest.raises(InputError):
        axis.point(problem, 1e3)  # below the return pressure: no operating point


def test_a_set_over_two_variables_exits_2_and_writes_nothing(tmp_path, problem_file):
    out = tmp_path / "s"
    res = runner.invoke(
        app,
        [
            "sweep",
            str(problem_file),
            "--rpm",
            "3000",
            "--supply-pressure",
            "5.94MPa,6.06MPa",
            "--oil-temperature",
            "40,100",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 2 and "one variable" in res.output
    assert "Traceback" not in res.output and not out.exists()


def test_a_pressure_without_an_operating_point_exits_2_and_claims_no_folder(tmp_path, problem_file):
    out = tmp_path / "s"
    res = runner.invoke(
        app,
        ["sweep", str(problem_file), "--rpm", "3000", "--supply-pressure", "1kPa,6MPa"]
        + ["--out", str(out)],
    )
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and not out.exists()


@pytest.fixture(scope="module")
def pressure_set(tmp_path_factory, coarse_problem_file):
    out = tmp_path_factory.mktemp("rail") / "maps"
    res = runner.invoke(
        app,
        [
            "sweep",
            str(coarse_problem_file),
            "--rpm",
            "3000",
            "--supply-pressure",
            "5.94MPa:6.06MPa:0.12MPa",
            "--robustness",
            "0",
            "--out",
            str(out),
        ],
    )
    return res, out


def test_one_sweep_folder_per_pressure_and_one_dcm_set(pressure_set, problem, check_map_set):
    res, out = pressure_set
    assert res.exit_code == 0, res.output
    text = check_map_set(out, ["5940kPa", "6060kPa"])
    assert "nearest its reading" in text and "p_0 = 6.06 MPa abs" in text
    # each folder's optimum is made at its own pressure, and the two tables differ
    i_max = problem.drive["i_max"]
    a, b = (
        read_current_csv(out / k / "3000rpm" / "current.csv", i_max) for k in ("5940kPa", "6060kPa")
    )
    assert np.max(np.abs(a.i - b.i)) > 1e-4
    assert '"p_0_Pa": 6060000.0' in (out / "6060kPa" / "3000rpm" / "summary.json").read_text()
