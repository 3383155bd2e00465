"""Held tolerances (camless.robustness.tolerance, `camless tolerances`): the search along one
side, the held fraction against the exact simulator, and the command's files and exit codes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from camless.cli import app
from camless.io.results import current_csv
from camless.physics.timing import window_time
from camless.problem.parameters import load_problem
from camless.robustness.montecarlo import SOFT_CHECKS, Sample, run_one
from camless.robustness.tolerance import held_fraction, held_tolerances
from camless.simulation.current import read_command, step_command

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "intake_4ws2em10.toml"
OPTIMUM = ROOT / "results" / "intake_4ws2em10" / "fig7_3000rpm_6MPa" / "current.csv"
runner = CliRunner()


def fake(soft_below: float, seen: list):
    """A run that lands softly below fraction ``soft_below`` and records what it was asked."""

    def run(f: float) -> Sample:
        seen.append(f)
        return Sample({}, {c: f < soft_below for c in SOFT_CHECKS})

    return run


def test_the_search_brackets_the_edge():
    seen: list = []
    held, first_hard, hard, runs = held_fraction(fake(0.3, seen), levels=8, steps=5)
    # the scan 1/256 .. 1/4 is soft, 1/2 is hard; five bisections of [1/4, 1/2]
    assert seen[:8] == [2.0**-k for k in range(8, 0, -1)]
    assert runs == len(seen) == 8 + 5
    assert 0.25 <= held < 0.3 <= first_hard <= held + 0.25 / 2**5
    assert hard is not None and not hard.soft


def test_soft_everywhere_holds_the_bound_and_hard_at_once_holds_nothing():
    seen: list = []
    assert held_fraction(fake(2.0, seen), levels=4, steps=3) == (1.0, None, None, 5)
    assert seen == [1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0]
    held, first_hard, _, runs = held_fraction(fake(1e-9, []), levels=4, steps=3)
    assert held == 0.0 and first_hard == pytest.approx(1 / 16 / 8) and runs == 4


def test_held_fraction_is_soft_and_first_hard_is_hard_on_the_exact_simulator(problem):
    """c_s alone, both sides, against the optimum's table: the drive at the held fraction lands
    softly and the one at the first hard fraction does not (rerun here, one run each)."""
    spreads = {"c_s": problem.uncertainty.case("scheduled")["c_s"]}
    table = read_command(OPTIMUM, problem)
    tol = held_tolerances(problem, table, spreads, levels=7, steps=2)
    assert tol.nominal.soft
    assert {(s.input, s.side) for s in tol.sides} == {("c_s", "low"), ("c_s", "high")}
    names = ["c_s"]
    for s in tol.sides:
        assert 0.0 <= s.held < s.first_hard <= 1.0  # the declared +-10 % is not held
        hard = np.array([s.nominal + s.first_hard * (s.bound - s.nominal)])
        assert run_one(problem, table, names, np.array([s.value])).soft
        assert not run_one(problem, table, names, hard).soft
        assert s.bound == pytest.approx(s.nominal * (0.9 if s.side == "low" else 1.1))
    assert tol.runs == 1 + sum(s.runs for s in tol.sides)
    assert tol.limiting()[0].held <= tol.limiting()[1].held


def test_inputs_without_spread_are_skipped_and_a_hard_nominal_holds_nothing(problem):
    sc, d = problem.scenario, problem.drive
    declared = problem.uncertainty.case("scheduled")
    spreads = {
        "m": declared["m"],
        "rho": sampling_zero(declared["rho"]),
    }
    tol = held_tolerances(problem, read_command(OPTIMUM, problem), spreads, levels=0, steps=0)
    assert [s.input for s in tol.sides] == ["m", "m"]
    T = window_time(sc.window_deg, sc.rpm)
    hard = step_command(d["i_max"], sc.i_hold, d["di_dt_max"], -0.8e-3, 0.5 * T, -sc.t_pre, T)
    tol = held_tolerances(problem, hard, spreads, levels=2, steps=1)
    assert not tol.nominal.soft and tol.sides == [] and tol.runs == 1


def sampling_zero(sp):
    from dataclasses import replace

    return replace(sp, lo=0.0, hi=0.0, sigma=0.0)


def tolerances(problem: Path, command, out: Path, *extra: str):
    return runner.invoke(
        app, ["tolerances", str(problem), "--command", str(command), "--out", str(out), *extra]
    )


def one_input(tmp_path: Path, entry: str) -> Path:
    text = PROBLEM.read_text(encoding="utf-8")
    path = tmp_path / "p.toml"
    path.write_text(text[: text.index("\n[uncertainty]")] + f"\n[uncertainty]\n{entry}\n")
    return path


def test_command_writes_the_rows_tightest_first(tmp_path):
    prob = one_input(
        tmp_path,
        'c_s = { rel = 0.10, source = "s" }\nrho = { rel = 0.01, source = "s" }\n'
        'timing_offset = { abs = "3 us", source = "s" }',
    )
    out = tmp_path / "tol"
    res = tolerances(prob, OPTIMUM, out, "--levels", "5", "--bisections", "1", "--workers", "2")
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "tolerances.csv",
        "tolerances.json",
        "tolerances.png",
    ]
    rep = json.loads((out / "tolerances.json").read_text())
    held = [r["held_fraction"] for r in rep["held"]]
    assert held == sorted(held) and len(held) == 6
    assert rep["nominal"]["soft_landing"] and rep["search"]["scan_levels"] == 5
    timing = [r for r in rep["held"] if r["input"] == "timing_offset"]
    assert all(r["held_fraction"] == 1.0 and r["first_hard_fraction"] is None for r in timing)
    assert sorted(r["held_offset"] for r in timing) == pytest.approx([-3e-6, 3e-6])
    cs_low = next(r for r in rep["held"] if (r["input"], r["side"]) == ("c_s", "low"))
    assert cs_low["offset_unit"] == "fraction"
    assert cs_low["held_offset"] == pytest.approx(-0.10 * cs_low["held_fraction"])
    with (out / "tolerances.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["input"], r["side"]) for r in rows] == [(r["input"], r["side"]) for r in rep["held"]]
    assert "c_s low" in res.output and "whole bound" in res.output


def test_command_refuses_a_problem_without_uncertainty_and_keeps_a_foreign_folder(tmp_path):
    text = PROBLEM.read_text(encoding="utf-8")
    bare = tmp_path / "bare.toml"
    bare.write_text(text[: text.index("\n[uncertainty]")] + "\n")
    res = tolerances(bare, OPTIMUM, tmp_path / "o")
    assert res.exit_code == 2 and "no [uncertainty]" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "o").exists()
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    res = tolerances(PROBLEM, OPTIMUM, foreign, "--levels", "0", "--bisections", "0")
    assert res.exit_code == 2, res.output
    assert (foreign / "notes.txt").read_text() == "keep"


def test_a_hard_command_reports_the_nominal_drive(tmp_path, problem):
    sc, d = problem.scenario, problem.drive
    T = window_time(sc.window_deg, sc.rpm)
    hard = step_command(d["i_max"], sc.i_hold, d["di_dt_max"], -0.8e-3, 0.5 * T, -sc.t_pre, T)
    table = tmp_path / "hard.csv"
    table.write_text(current_csv(hard, sc.rpm))
    res = tolerances(PROBLEM, table, tmp_path / "o")
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "o" / "tolerances.json").read_text())
    assert not rep["nominal"]["soft_landing"] and rep["held"] == []
    assert "no input holds anything" in res.output
    assert load_problem(PROBLEM).scenario.v_seat_max == rep["v_seat_max_mps"]
