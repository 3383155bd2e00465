"""Maps over oil temperature: `sweep --oil-temperature A,B` writes one sweep folder per
temperature and one DCM file with a KENNFELD each; the controller's table between two maps is
their cell-by-cell linear interpolation in temperature, run exactly at that temperature.

The coarse case: 3000 rpm / 6 MPa at 40 and 100 C (two cold optimisations on the coarse mesh,
no robustness samples); docs/robustness.md gives the full validation against the optimum at 70 C."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from camless.campaigns.oil_maps import interpolate_maps, interpolate_tables, temperature_label
from camless.cli import app
from camless.errors import InputError
from camless.physics.oil import at_temperature
from camless.problem.oil import KELVIN_AT_0C
from camless.simulation.current import CurrentTable, read_current_csv
from camless.simulation.simulator import Simulator

runner = CliRunner()
T40, T70, T100 = (KELVIN_AT_0C + c for c in (40.0, 70.0, 100.0))


def test_interpolation_is_linear_in_temperature_cell_by_cell():
    a, b = np.array([[0.0, 1.0], [2.0, 3.0]]), np.array([[1.0, 1.0], [0.0, 7.0]])
    np.testing.assert_array_equal(interpolate_maps([T40, T100], [a, b], T40), a)
    np.testing.assert_array_equal(interpolate_maps([T40, T100], [a, b], T100), b)
    np.testing.assert_allclose(interpolate_maps([T40, T100], [a, b], T70), (a + b) / 2)
    c = 2 * b  # three maps: the two neighbours only
    mid = interpolate_maps([T40, T70, T100], [a, b, c], KELVIN_AT_0C + 85.0)
    np.testing.assert_allclose(mid, 1.5 * b)
    for T in (T40 - 1.0, T100 + 1.0):  # never extrapolated
        with pytest.raises(InputError, match="outside"):
            interpolate_maps([T40, T100], [a, b], T)
    t = np.arange(4) * 1e-5
    tab = interpolate_tables({T40: CurrentTable(t, t * 0), T100: CurrentTable(t, t * 0 + 1)}, T70)
    np.testing.assert_allclose(tab.i, 0.5) and np.testing.assert_array_equal(tab.t, t)
    with pytest.raises(InputError, match="time grid"):
        interpolate_tables({T40: CurrentTable(t, t), T100: CurrentTable(t * 2, t)}, T70)
    assert temperature_label(T40) == "40C"


def test_a_temperature_range_outside_the_oil_model_exits_2_and_writes_nothing(
    tmp_path, problem_file
):
    out = tmp_path / "s"
    res = runner.invoke(
        app,
        [
            "sweep",
            str(problem_file),
            "--rpm",
            "3000",
            "--oil-temperature",
            "40:200:80",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 2 and "--oil-temperature" in res.output
    assert "Traceback" not in res.output and not out.exists()


@pytest.fixture(scope="module")
def oil_sweep(tmp_path_factory, coarse_problem_file):
    """The sweep at 40 and 100 C on the coarse flight mesh (one solve per temperature)."""
    out = tmp_path_factory.mktemp("oil") / "maps"
    res = runner.invoke(
        app,
        [
            "sweep",
            str(coarse_problem_file),
            "--rpm",
            "3000",
            "--supply-pressure",
            "6MPa",
            "--oil-temperature",
            "40,100",
            "--robustness",
            "0",
            "--out",
            str(out),
        ],
    )
    return res, out


def test_one_sweep_folder_per_temperature_and_one_dcm_set(oil_sweep, check_map_set):
    res, out = oil_sweep
    assert res.exit_code == 0, res.output
    check_map_set(out, ["40C", "100C"])
    # the two temperatures' tables differ: the viscosity matters
    a, b = (read_current_csv(out / k / "3000rpm" / "current.csv", 0.03) for k in ("40C", "100C"))
    assert np.max(np.abs(a.i - b.i)) > 1e-3


def test_the_interpolated_table_run_at_the_middle_temperature(oil_sweep, problem):
    """Validation on the coarse case: the 40/100 C interpolation, run exactly at 70 C, lifts,
    seats, keeps the end tables' time-area and lands no harder than the worse end table there."""
    res, out = oil_sweep
    assert res.exit_code == 0, res.output
    tables = {
        T: read_current_csv(out / label / "3000rpm" / "current.csv", problem.drive["i_max"])
        for T, label in ((T40, "40C"), (T100, "100C"))
    }
    prob = at_temperature(problem.with_operating_point(rpm=3000, p_0=6e6), T70)
    sim = Simulator(prob)
    figs = {T: sim.run(tab).figures for T, tab in tables.items()}
    mid = sim.run(interpolate_tables(tables, T70)).figures
    assert mid["seating_s"] is not None and mid["max_lift_m"] > 0.9 * prob.drive["y_max"]
    ta = [f["ta_ratio"] for f in figs.values()]
    assert min(ta) - 0.02 <= mid["ta_ratio"] <= max(ta) + 0.02
    assert mid["seat_velocity_mps"] <= max(f["seat_velocity_mps"] for f in figs.values())
