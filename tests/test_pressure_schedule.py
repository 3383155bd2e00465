"""The pressure axis of benchmarks/closed_loop_known_drive.py: which table serves a reading."""

import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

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


def test_best_cell_reports_the_cells_smallest_margin(bench):
    r = np.arange(-40, 41) * 0.0005
    centre, worst = bench.best_cell(r, 0.1 - 50 * np.abs(r), 0.005)
    assert centre == 0.0 and worst == pytest.approx(0.1 - 50 * 0.0025)


class _Scenario:
    def __init__(self, p_0):
        self.p_0 = p_0


class _Drive:
    """A drive as the design knows it: its supply pressure and nothing else."""

    def __init__(self, p_0):
        self.scenario = _Scenario(p_0)

    def with_operating_point(self, p_0):
        return _Drive(p_0)


class _Optimum:
    def __init__(self, prob):
        self.prob, self.table, self.valid = prob, f"table at {prob.scenario.p_0:.0f}", True


@pytest.fixture
def fake_design(bench, monkeypatch):
    """The benchmark's design with a stand-in optimiser (it records the pressures it is given)
    and a drive window soft from -0.1 to +0.5 % of a table's pressure (margin 0.3 at +0.2 %);
    the nominal cell -0.2 +- 0.25 % on a 0.5 % axis from 10 MPa."""
    made = []

    def optimise(prob, warm=None):
        made.append(prob.scenario.p_0)
        return _Optimum(prob)

    window = {"top": 0.3}

    def margins(prob, table, reach=0.02, step=0.0005, jitters=(0.0,)):
        r = np.arange(-round(reach / step), round(reach / step) + 1) * step
        return r, window["top"] - 100 * np.abs(r - 0.002)

    monkeypatch.setattr(bench, "optimise", optimise)
    monkeypatch.setattr(bench, "landing_margins", margins)
    sch = bench.Schedule(p_set=10e6, step=0.005, centre=-0.002)
    monkeypatch.setitem(bench._STATE, "schedule", sch)
    monkeypatch.setitem(bench._STATE, "warm", None)
    monkeypatch.setitem(bench._STATE, "own_cell", True)
    monkeypatch.setitem(bench._STATE, "jitters", (0.0,))
    return made, window


def test_a_drives_own_cell_takes_the_neighbouring_table_for_a_reading_outside_it(
    bench, fake_design
):
    """The nominal cell -0.2 +- 0.25 % puts a reading 0.4 % above the axis pressure p_1 on
    the next table's (it is -0.1 % of p_2); the drive's own window (soft from -0.1 to +0.5 %
    of a table's pressure) places its cell at +0.2 +- 0.25 %, which holds +0.4 % of p_1, not
    -0.1 % of p_2: p_1's table."""
    made, _ = fake_design
    p_1, p_2 = 10e6 * 1.005, 10e6 * 1.01
    opt, extra = bench._axis_optimum(_Drive(p_1 * 1.004))
    assert made == pytest.approx([p_2, p_1])
    assert opt.prob.scenario.p_0 == pytest.approx(p_1)
    assert extra["centre"] == pytest.approx(0.002)
    # a reading within both cells (p_2 itself) keeps the first table
    made.clear()
    opt, _ = bench._axis_optimum(_Drive(p_2))
    assert made == pytest.approx([p_2]) and opt.prob.scenario.p_0 == pytest.approx(p_2)


def test_a_drive_without_a_soft_cell_of_its_own_keeps_the_nominal_cell(bench, fake_design):
    made, window = fake_design
    window["top"] = 0.1  # soft over 0.2 % only: no 0.5 % cell
    opt, extra = bench._axis_optimum(_Drive(10e6 * 1.005 * 1.004))
    assert made == pytest.approx([10e6 * 1.01]) and extra["centre"] == -0.002
    assert extra["own_margin"] < 0


def test_a_margin_over_the_jitter_is_the_smallest_of_the_played_timings(bench, optimum_3000):
    """The nominal optimum at its own supply pressure and 0.05 % on either side: its margin
    with the table played 5 us early and late is at most the on-time one, and lower where
    the timing moves the landing."""
    opt = optimum_3000
    r, on_time = bench.landing_margins(opt.prob, opt.table, 0.0005)
    r_j, jittered = bench.landing_margins(opt.prob, opt.table, 0.0005, jitters=(-5e-6, 0, 5e-6))
    assert np.array_equal(r, r_j) and len(r) == 3
    assert np.all(jittered <= on_time) and np.any(jittered < on_time - 1e-3)
    late = bench.landing_margins(opt.prob, opt.table, 0.0005, jitters=(5e-6,))[1]
    assert np.all(jittered <= late)


def test_a_drives_cell_is_the_nearest_that_keeps_the_floor_not_the_farthest_best(bench):
    """A margin that grows towards lower pressures and falls off a cliff 0.1 % above the
    table's: the maximin cell runs to the window's far end, the drive's cell stays next to
    the cliff, where its smallest margin still reaches the floor."""
    r = np.arange(-40, 41) * 0.0005
    margin = np.where(r <= 0.001, 0.3 - 20 * r, -1.0)
    assert bench.best_cell(r, margin, 0.005)[0] == pytest.approx(-0.0175)
    centre, worst = bench.near_cell(r, margin, 0.005, floor=0.25)
    assert centre == pytest.approx(-0.0015) and worst == pytest.approx(0.3 - 20 * 0.001)
    # a floor no cell reaches: the maximin cell
    assert bench.near_cell(r, margin, 0.005, floor=2.0)[0] == pytest.approx(-0.0175)


def test_the_controllers_reference_is_the_tables_the_readings_or_the_nearest_held(bench):
    p_table, p_read = 10e6, 10e6 * 0.99632
    assert bench.reference_pressure(p_table, p_read, None) == p_table
    assert bench.reference_pressure(p_table, p_read, 0.0) == p_read
    assert bench.reference_pressure(p_table, p_read, 0.001) == pytest.approx(10e6 * 0.996)
    assert bench.reference_pressure(p_table, 10e6 * 1.00049, 0.001) == pytest.approx(p_table)


@dataclass(frozen=True)
class _Opt:
    """An optimum as the controller's design takes it: its problem and table."""

    prob: object
    table: object


def test_the_controller_is_designed_on_its_basis_at_the_reference_pressure(bench, monkeypatch):
    """No basis and no reference step: design(opt) itself; a basis (``--refit``): its drive at
    the table's pressure with its played table, or at the reading's held reference."""
    calls = []

    def design(opt, prob=None):
        calls.append((opt.table, None if prob is None else prob.scenario.p_0))

    monkeypatch.setattr(bench, "design", design)
    monkeypatch.setitem(bench._STATE, "reference_step", None)
    opt, basis = _Opt(_Drive(10e6), "table"), (_Drive(9.99e6), "played")
    bench.controller(bench.Designed(opt, "command", {}, 10.02e6))
    assert calls[-1] == ("table", None)
    bench.controller(bench.Designed(opt, "command", {}, 10.02e6, basis))
    assert calls[-1] == ("played", pytest.approx(10e6))
    monkeypatch.setitem(bench._STATE, "reference_step", 0.001)
    bench.controller(bench.Designed(opt, "command", {}, 10.02e6, basis))
    assert calls[-1] == ("played", pytest.approx(10.02e6))


def test_played_is_what_command_of_undoes(bench, monkeypatch):
    """The identified amplifier plays the command of a table as that table."""
    from camless.problem.parameters import load_problem
    from camless.simulation.current import CurrentTable

    prob = load_problem(BENCH.parents[1] / "problems" / "intake_4ws2em10.toml")
    monkeypatch.setitem(bench._STATE, "prob", prob)
    values = dict(amp_gain=0.03, amp_offset=-2e-4, timing_offset=4e-6, c_s=700.0)
    table = CurrentTable(np.linspace(0.0, 0.01, 11), np.linspace(-0.03, 0.03, 11))
    out = bench.played(bench.command_of(table, values), SimpleNamespace(values=values))
    assert np.allclose(out.t, table.t, rtol=0, atol=1e-15)
    assert np.allclose(out.i, table.i, rtol=0, atol=1e-15)
    assert not np.allclose(bench.command_of(table, values).i, table.i)


def test_refit_fits_the_last_commands_own_cycles_and_keeps_the_table(bench, monkeypatch):
    """``--refit`` after two rounds of two cycles: a third fit from all six records (the last
    two of the last command), the controller's basis that fit's drive with the last command as
    its amplifier plays it; the optimum and the command are the second round's."""
    fits = []

    def identify(prob, records, start=None):
        n = len(fits)
        fits.append(list(records))
        return SimpleNamespace(
            values=dict(amp_gain=0.01 * n),
            chi2=1.0,
            wall_s=0.0,
            drive=lambda prob: _Drive(10e6 + n),
            command=lambda table: f"command of {table}",
        )

    optimised = []

    def axis_optimum(drive):
        optimised.append(drive.scenario.p_0)
        return _Opt(_Drive(10e6), f"table {len(optimised)}"), {}

    monkeypatch.setattr(bench, "identify", identify)
    monkeypatch.setattr(bench, "simulated_record", lambda prob, command, *_: command)
    monkeypatch.setattr(bench, "_axis_optimum", axis_optimum)
    monkeypatch.setattr(bench, "played", lambda command, ident: (command, ident.values))
    names = ["p_0_ripple", "c_s"]
    state = dict(prob=_Drive(10e6), unknown=("timing_jitter",), names=names, cycles=2, rounds=2)
    state.update(table="nominal", refit=True, spreads={})
    for key, value in state.items():
        monkeypatch.setitem(bench._STATE, key, value)
    d = bench.designed(0, np.array([2e4, 700.0]))
    assert [len(f) for f in fits] == [2, 4, 6]
    assert fits[2][4:] == ["command of table 2"] * 2
    assert d.opt.table == "table 2" and d.command == "command of table 2"
    assert optimised == [10e6 + 2e4, 10e6 + 1 + 2e4]  # the drives at the read pressure
    drive, table = d.basis
    assert drive.scenario.p_0 == 10e6  # the refit drive at the table's pressure
    assert table == ("command of table 2", dict(amp_gain=0.02))
    assert d.p_read == 10e6 + 2 + 2e4


def test_refit_without_an_identification_is_refused(bench):
    with pytest.raises(SystemExit, match="--identify"):
        bench.main(["problems/intake_4ws2em10.toml", "--refit"])


def test_a_noisy_pressure_reading_moves_the_design_not_the_drive(bench, monkeypatch):
    """``--pressure-noise``: the known drive's design is made at the true pressure plus the
    reading's error (seeded per drive, of the given rms share of p_0); the drive run by the
    evaluation keeps its drawn ripple."""
    made = []
    monkeypatch.setattr(bench, "drive_of", lambda prob, values: _Drive(10e6 + values["p_0_ripple"]))
    monkeypatch.setattr(bench, "command_of", lambda table, values: f"command of {table}")

    def axis_optimum(drive):
        made.append(drive.scenario.p_0)
        return _Opt(drive, "table"), {}

    monkeypatch.setattr(bench, "_axis_optimum", axis_optimum)
    state = dict(prob=_Drive(10e6), unknown=("timing_jitter",), names=["p_0_ripple"], cycles=0)
    for key, value in state.items():
        monkeypatch.setitem(bench._STATE, key, value)
    row = np.array([2e4])
    monkeypatch.setitem(bench._STATE, "pressure_noise", 0.0)
    assert bench.designed(3, row).p_read == 10e6 + 2e4
    monkeypatch.setitem(bench._STATE, "pressure_noise", 0.001)
    d = bench.designed(3, row)
    assert d.p_read == made[-1] == 10e6 + 2e4 + bench.reading_error(3) != 10e6 + 2e4
    assert row[0] == 2e4  # the drive's own ripple is left as drawn
    errors = np.array([bench.reading_error(k) for k in range(2000)])
    assert errors.std() == pytest.approx(1e4, rel=0.05) and abs(errors.mean()) < 1e3


def test_a_pressure_noise_with_the_ripple_unknown_is_refused(bench):
    with pytest.raises(SystemExit, match="p_0_ripple"):
        bench.main(["problems/intake_4ws2em10.toml", "--pressure-noise", "0.001"])
