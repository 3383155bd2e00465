"""Identification of a drive's declared inputs from recorded cycles (camless.robustness.identify)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from camless.cli import app
from camless.errors import InfeasibleError, InputError
from camless.io.identification import read_record
from camless.io.tables import array_table
from camless.robustness import sampling
from camless.robustness.identify import (
    Identification,
    Record,
    identify,
    lift_at,
    simulated_record,
)
from camless.simulation.current import current_rows, read_current_csv

C_S_FACTOR = 1.05  # within the declared +-10 %
runner = CliRunner()


def _row(problem, **values):
    """The drawn row of the scheduled case with the given inputs changed (others nominal)."""
    names = list(problem.uncertainty.case("scheduled"))
    row = sampling.nominal_row(problem, names)
    for k, v in values.items():
        row[names.index(k)] = v
    return names, row


@pytest.mark.parametrize("name", ["c_s", "m", "p_0_ripple", "timing_jitter", "oil_temperature"])
def test_spread_moments_are_the_draws_moments(problem, name):
    spreads = dict(problem.uncertainty.case("scheduled"))
    spreads.update(problem.uncertainty.case("unscheduled"))
    sp = spreads[name]
    nominal, p_0 = sampling.nominal_value(problem, name), problem.scenario.p_0
    u = (np.arange(200_000) + 0.5) / 200_000
    drawn = sampling.spread_value(sp, u, nominal, p_0)
    mean, std, lo, hi = sampling.spread_moments(sp, nominal, p_0)
    assert mean == pytest.approx(drawn.mean(), abs=1e-4 * std)
    assert std == pytest.approx(drawn.std(), rel=1e-3)
    assert lo <= drawn.min() and drawn.max() <= hi


def test_one_input_is_recovered_from_noisy_records(problem, optimum_3000):
    """c_s 5 % high, two cycles read with the bundled sensor's noise: the fit of c_s alone
    (with each record's ripple and jitter) recovers it within 0.5 % and the lift to its
    noise."""
    true = problem.drive["c_s"] * C_S_FACTOR
    names, row = _row(problem, c_s=true)
    rng = np.random.default_rng(3)
    records = [simulated_record(problem, optimum_3000.table, names, row, rng) for _ in range(2)]
    fit = identify(problem, records, inputs=["c_s"])
    assert fit.names == ["c_s"]
    assert fit.values["c_s"] == pytest.approx(true, rel=5e-3)
    assert fit.chi2 < 1.5
    assert set(fit.cycles[0]) == {"p_0_ripple", "timing_jitter"}


def test_records_of_one_command_read_at_other_times(problem, optimum_3000):
    """Two records of one command, one of them shorter: each gets its own Jacobian rows."""
    names, row = _row(problem, c_s=problem.drive["c_s"] * C_S_FACTOR)
    full = simulated_record(problem, optimum_3000.table, names, row, None)
    short = Record(full.table, full.t[: len(full.t) // 2], full.lift[: len(full.t) // 2])
    fit = identify(problem, [full, short], inputs=["c_s"], max_iter=8)
    assert fit.values["c_s"] == pytest.approx(problem.drive["c_s"] * C_S_FACTOR, rel=5e-3)
    assert len(fit.cycles) == 2


def test_the_fit_reproduces_the_records_of_a_drawn_drive(problem, optimum_3000):
    """Every declared input of a drawn drive fitted from one noisy record: the identified drive
    reads like the record (chi2 near 1), the nominal drive does not."""
    spreads = problem.uncertainty.case("scheduled")
    names = list(spreads)
    row = sampling.draw(problem, spreads, 1, 0)[0]
    rng = np.random.default_rng(4)
    rec = simulated_record(problem, optimum_3000.table, names, row, rng)
    nominal = sampling.nominal_row(problem, names)
    sigma = np.hypot(problem.sensor.noise, problem.sensor.resolution / np.sqrt(12))
    off = (rec.lift - lift_at(problem, rec.table, names, nominal, rec.t)) / sigma
    fit = identify(problem, [rec], max_iter=25)
    assert np.mean(off**2) > 100
    assert fit.chi2 < 2.0
    assert set(fit.names) == set(names) - {"p_0_ripple", "timing_jitter"}
    for n in fit.names:  # within the declared bounds
        _, _, lo, hi = sampling.spread_moments(spreads[n], nominal[names.index(n)], 6e6)
        assert lo - 1e-12 * abs(lo) <= fit.values[n] <= hi + 1e-12 * abs(hi)


def test_the_command_undoes_the_identified_amplifier_and_timing(problem, optimum_3000):
    """The identified drive's amplifier plays the command as the table it was made from."""
    values = dict(amp_gain=0.01, amp_offset=5e-5, timing_offset=2e-6)
    names, row = _row(problem, **values)
    fit = Identification(list(values), values, {}, [], 1.0, 0, 0.0)
    tab = optimum_3000.table
    cmd = fit.command(tab)
    _, played = sampling.drawn_drive(problem, cmd, names, row)
    assert np.allclose(played.t, tab.t) and np.allclose(played.i, tab.i, atol=1e-15)
    assert fit.drive(problem).drive == problem.drive  # no physical input fitted


def test_bad_requests_are_refused(problem, optimum_3000):
    with pytest.raises(InputError, match="no recorded cycle"):
        identify(problem, [])
    rec = simulated_record(problem, optimum_3000.table, *_row(problem), None)
    with pytest.raises(InputError, match="not declared"):
        identify(problem, [rec], inputs=["k_phi"])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, problem_file, optimum_3000):
    """A drive whose c_s is 5 % high (a copy of the problem file), its optimum-table cycle
    recorded through `camless simulate --record`; the nominal optimum's table as current.csv."""
    work = tmp_path_factory.mktemp("identify")
    nominal = f'value = "{650:g} N*s/m"'
    text = problem_file.read_text(encoding="utf-8")
    assert text.count(nominal) == 1
    drive = work / "drive.toml"
    drive.write_text(text.replace(nominal, f'value = "{650 * C_S_FACTOR:g} N*s/m"'), "utf-8")
    command = work / "current.csv"
    command.write_text(array_table(*current_rows(optimum_3000.table, 3000.0)), "utf-8")
    rec = work / "cycle1.csv"
    res = _simulate_record(drive, command, rec, work / "sim", "--sensor-seed", "5")
    assert res.exit_code == 0, res.output
    return work, drive, command, rec


def _simulate_record(drive, command, rec, out, *options):
    """`camless simulate --record` of ``command`` on ``drive`` with ``options``."""
    argv = ["simulate", str(drive), "--command", str(command), "--record", str(rec)]
    return runner.invoke(app, [*argv, *options, "--out", str(out)])


def _identify(problem_file, command, rec, out, *options):
    """`camless identify` of one record with ``options``."""
    argv = ["identify", str(problem_file), "--command", str(command), "--record", str(rec)]
    return runner.invoke(app, [*argv, *options, "--out", str(out)])


def test_simulate_writes_a_record_that_reads_back(recorded, problem):
    work, _, command, rec = recorded
    header = rec.read_text(encoding="utf-8").splitlines()[0]
    assert header == "t_s,lift_m"
    table = read_current_csv(command, problem.drive["i_max"])
    r = read_record(rec, table)
    assert np.allclose(np.diff(r.t), 1 / problem.sensor.rate)
    assert r.lift.max() == pytest.approx(problem.drive["y_max"], rel=0.05)
    # the readings are quantised to the sensor's resolution
    steps = r.lift / problem.sensor.resolution
    assert np.allclose(steps, np.round(steps), atol=1e-6)


def test_identify_and_its_command_land_the_drive_softly(recorded, problem_file):
    """identify --inputs c_s --optimise: c_s found, the command lands the c_s drive softly
    where the nominal table hits the seat."""
    work, drive, command, rec = recorded
    out = work / "id"
    res = _identify(problem_file, command, rec, out, "--inputs", "c_s", "--optimise")
    assert res.exit_code == 0, res.output
    rep = json.loads((out / "identified.json").read_text(encoding="utf-8"))
    (row,) = rep["inputs"]
    assert row["input"] == "c_s" and row["fitted"] == pytest.approx(650 * C_S_FACTOR, rel=5e-3)
    assert rep["optimum"]["valid"] and rep["fit"]["chi2"] < 1.5
    assert "c_s" in res.stdout and "chi2" in res.stdout
    runs = {}
    for name, cmd in (("identified", out / "command.csv"), ("nominal", command)):
        r = runner.invoke(
            app, ["simulate", str(drive), "--command", str(cmd), "--out", str(work / name)]
        )
        assert r.exit_code == 0, r.output
        runs[name] = json.loads((work / name / "summary.json").read_text(encoding="utf-8"))
    v = {k: s["seat_velocity_mps"] for k, s in runs.items()}
    assert v["identified"] <= 0.05 < v["nominal"]


@pytest.mark.parametrize(
    "fault, expect",
    [
        ("descending", "the times must rise"),
        ("millimetres", "is no valve lift"),
        ("no_lift", "lift_m"),
        ("undeclared", "not declared"),
    ],
)
def test_identify_refuses_bad_records_with_exit_2(recorded, problem_file, tmp_path, fault, expect):
    work, _, command, rec = recorded
    lines = rec.read_text(encoding="utf-8").splitlines()
    bad = tmp_path / "bad.csv"
    inputs = []
    if fault == "descending":
        lines[2], lines[3] = lines[3], lines[2]
    elif fault == "millimetres":
        lines[1:] = [f"{t},{float(y) * 1e3 + 9}" for t, y in (ln.split(",") for ln in lines[1:])]
    elif fault == "no_lift":
        lines[0] = "t_s,y"
    else:
        inputs = ["--inputs", "k_phi"]
    bad.write_text("\n".join(lines) + "\n", encoding="utf-8")
    out = tmp_path / "out"
    res = _identify(problem_file, command, bad, out, *inputs)
    assert res.exit_code == 2, res.output
    assert expect in res.stderr and "Traceback" not in res.output
    assert not out.exists()


def test_a_record_never_replaces_another_file(recorded, tmp_path):
    work, drive, command, _ = recorded
    precious = tmp_path / "notes.csv"
    precious.write_text("a,b\n1,2\n", encoding="utf-8")
    res = _simulate_record(drive, command, precious, tmp_path / "sim")
    assert res.exit_code == 2 and "not a record CSV" in res.stderr
    assert precious.read_text(encoding="utf-8") == "a,b\n1,2\n"
    assert not (tmp_path / "sim").exists()


def test_a_failed_optimisation_keeps_the_identification(recorded, problem_file, monkeypatch):
    """identify --optimise whose optimisation fails: the identification is written, no
    command.csv, the optimiser's exit code."""
    import camless.cli

    def infeasible(prob, ident, warm=None):
        raise InfeasibleError("no current profile meets the limits", "test")

    monkeypatch.setattr(camless.cli, "identified_optimum", infeasible)
    work, _, command, rec = recorded
    out = work / "id_failed"
    options = ("--inputs", "c_s", "--max-iter", "3", "--optimise")
    res = _identify(problem_file, command, rec, out, *options)
    assert res.exit_code == InfeasibleError.exit_code, res.output
    assert "no current profile" in res.stderr and "Traceback" not in res.output
    assert (out / "identified.json").is_file() and not (out / "command.csv").exists()
    assert "optimum" not in json.loads((out / "identified.json").read_text(encoding="utf-8"))
