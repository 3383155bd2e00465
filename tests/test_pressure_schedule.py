"""The pressure axis of benchmarks/closed_loop_known_drive.py: which table serves a reading."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "closed_loop_known_drive.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("closed_loop_known_drive", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclass looks its module up
    spec.loader.exec_module(mod)
    return mod


def cliff_margins(step=0.0005):
    """A landing margin that falls slowly below the table's pressure and drops off a cliff
    0.1 % above it (the 3000 rpm buffer arrival)."""
    r = np.arange(-40, 41) * step
    margin = np.where(r <= 0.001, 0.4 + 10 * np.minimum(r, 0), -1.0)
    return r, margin


def test_the_cell_keeps_off_the_cliff_and_as_much_margin_as_the_slope_leaves(bench):
    r, margin = cliff_margins()
    c = bench.window_centre(r, margin, 0.005)
    assert c + 0.0025 <= 0.001 + 1e-12  # the cell's top within the soft side of the cliff
    cell = (r >= c - 0.0025 - 1e-12) & (r <= c + 0.0025 + 1e-12)
    assert margin[cell].min() == pytest.approx(0.4 - 10 * 0.004)  # from -0.4 % to +0.1 %


def test_the_guard_keeps_the_cell_its_width_away_from_the_edge(bench):
    r, margin = cliff_margins()
    c = bench.window_centre(r, margin, 0.005, guard=0.0025)
    assert c + 0.0025 + 0.0025 <= 0.001 + 1e-12
    assert c > bench.window_centre(r, margin, 0.005) - 0.0025 - 0.0005 - 1e-12  # no further


def test_a_symmetric_window_centres_the_cell_on_the_table(bench):
    r = np.arange(-40, 41) * 0.0005
    assert bench.window_centre(r, 0.5 - 50 * np.abs(r), 0.005) == 0.0


def test_no_cell_that_lands_softly_is_refused(bench):
    r = np.arange(-40, 41) * 0.0005
    with pytest.raises(SystemExit, match="no cell"):
        bench.window_centre(r, 0.1 - 50 * np.abs(r), 0.005)


def test_the_schedule_picks_the_axis_table_whose_cell_holds_the_reading(bench):
    sch = bench.Schedule(p_set=10e6, step=0.005, centre=-0.002)
    for p_read in np.linspace(9.8e6, 10.2e6, 41):
        p = sch.pressure(p_read)
        k = (p / 10e6 - 1) / 0.005
        assert abs(k - round(k)) < 1e-9  # a pressure of the axis
        assert abs(p_read / p - 1 - sch.centre) <= 0.0025 * (1 + 1e-6)  # within its cell
    assert bench.Schedule(10e6, 0.0, -0.002).pressure(9.9e6) == pytest.approx(9.9e6 / 0.998)
