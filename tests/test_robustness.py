"""camless robustness: reproducible samples, a zero spread reproduces `camless simulate`, a hard
landing gives 0 %, bad [uncertainty] entries exit 2 and write nothing; the statistics."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from camless.cli import app
from camless.errors import InputError
from camless.io.results import current_csv
from camless.physics.oil import at_temperature
from camless.physics.timing import window_time
from camless.problem.oil import KELVIN_AT_0C
from camless.problem.parameters import load_problem, problem_from_dict
from camless.robustness import montecarlo, sampling, stats
from camless.simulation.current import CurrentTable, step_command

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "intake_4ws2em10.toml"
OPTIMUM = ROOT / "results" / "intake_4ws2em10" / "fig7_3000rpm_6MPa" / "current.csv"
runner = CliRunner()


def with_uncertainty(tmp_path: Path, block: str, name: str = "p.toml") -> Path:
    """The intake problem with its [uncertainty] tables replaced by ``block``."""
    text = PROBLEM.read_text(encoding="utf-8")
    path = tmp_path / name
    path.write_text(text[: text.index("\n[uncertainty]")] + "\n" + block, encoding="utf-8")
    return path


def robustness(problem: Path, command: Path | str, out: Path, *extra: str):
    return runner.invoke(
        app,
        [
            "robustness",
            str(problem),
            "--command",
            str(command),
            "--out",
            str(out),
            "--no-one-at-a-time",
            *extra,
        ],
    )


def read_samples(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_same_seed_same_samples(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for out, seed in ((a, "7"), (b, "7"), (c, "8")):
        res = robustness(PROBLEM, OPTIMUM, out, "--samples", "1", "--seed", seed)
        assert res.exit_code == 0, res.output
    assert (a / "samples.csv").read_bytes() == (b / "samples.csv").read_bytes()
    assert (a / "samples.csv").read_bytes() != (c / "samples.csv").read_bytes()
    rep = json.loads((a / "robustness.json").read_text())
    assert rep["samples"] == 1 and rep["seed"] == 7
    assert set(rep["spread"]) >= {
        "p_0",
        "E_c",
        "F_t",
        "c_s",
        "m",
        "c_q",
        "timing_jitter",
        "amp_gain",
        "oil_temperature",
        "p_0_ripple",
    }
    assert all(v["source"] for v in rep["spread"].values())


ZERO = """
[uncertainty]
p_0 = { rel = 0.0, source = "test: no spread" }
E_c = { abs = "0 Pa", source = "test: no spread" }
oil_temperature = { abs = "0 K", source = "test: no spread" }
timing_jitter = { sigma = "0 s", source = "test: no spread" }
amp_gain = { abs = 0, source = "test: no spread" }
"""


def test_zero_spread_reproduces_simulate(tmp_path):
    prob = with_uncertainty(tmp_path, ZERO)
    res = robustness(prob, OPTIMUM, tmp_path / "mc", "--samples", "1")
    assert res.exit_code == 0, res.output
    sim = runner.invoke(
        app, ["simulate", str(prob), "--command", str(OPTIMUM), "--out", str(tmp_path / "sim")]
    )
    assert sim.exit_code == 0, sim.output
    ref = json.loads((tmp_path / "sim" / "summary.json").read_text())
    rows = read_samples(tmp_path / "mc" / "samples.csv")
    assert len(rows) == 1
    for row in rows:
        for key in (
            "seat_velocity_mps",
            "buffer_velocity_mps",
            "ta_ratio",
            "liftoff_s",
            "seating_s",
            "min_pressure_Pa",
            "max_spool_m",
        ):
            assert float(row[key]) == pytest.approx(ref[key], rel=1e-10, abs=1e-15), key
        assert row["soft_landing"] == ("1" if ref["valid"] else "0")


def test_spread_fraction_scales_the_declared_spread(tmp_path):
    """``--spread-fraction``: every input's bounds shrink around its nominal value by the
    factor (recorded in robustness.json); at 0 every sample is the nominal drive, which the
    committed optimum lands softly."""
    res = robustness(PROBLEM, OPTIMUM, tmp_path / "a", "--samples", "2", "--spread-fraction", "0.5")
    assert res.exit_code == 0, res.output
    half = json.loads((tmp_path / "a" / "robustness.json").read_text())
    full = load_problem(PROBLEM).uncertainty.case("scheduled")
    assert half["spread_fraction"] == 0.5
    for name, sp in half["spread"].items():
        if full[name].dist == "range":
            c = sp["nominal"]
            assert sp["high"] - c == pytest.approx(0.5 * (full[name].hi - c), rel=1e-12), name
        else:
            assert sp["high"] == pytest.approx(0.5 * full[name].hi, rel=1e-12), name
    res = robustness(PROBLEM, OPTIMUM, tmp_path / "z", "--samples", "3", "--spread-fraction", "0")
    assert res.exit_code == 0, res.output
    zero = json.loads((tmp_path / "z" / "robustness.json").read_text())
    assert zero["soft_landing"]["k"] == 3
    assert zero["percentiles"]["seat_velocity_mps"]["max"] == pytest.approx(
        zero["percentiles"]["seat_velocity_mps"]["min"], rel=1e-12
    )


def test_hard_landing_gives_zero_rate(tmp_path, problem):
    d, sc = problem.drive, problem.scenario
    T = window_time(sc.window_deg, sc.rpm)
    # full current from before lift-off to half the window: the valve hits the buffer at speed
    hard = step_command(
        d["i_max"], sc.i_hold, d["di_dt_max"], -0.8e-3, 0.5 * T, -sc.t_pre, T + sc.t_post
    )
    table = tmp_path / "hard.csv"
    table.write_text(current_csv(hard, sc.rpm))
    res = robustness(PROBLEM, table, tmp_path / "mc", "--samples", "3")
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "mc" / "robustness.json").read_text())
    sl = rep["soft_landing"]
    assert (sl["k"], sl["n"], sl["rate"], sl["low"]) == (0, 3, 0.0, 0.0)
    assert sl["high"] == pytest.approx(1 - 0.025 ** (1 / 3))  # Clopper-Pearson, k = 0
    assert rep["percentiles"]["buffer_velocity_mps"]["min"] > 5 * sc.v_buffer_max


@pytest.mark.parametrize(
    "entry, names",
    [
        ("E_c = { rel = 0.2 }", "E_c"),
        ('E_cc = { rel = 0.2, source = "s" }', "E_cc"),
        ('E_c = { rel = 0.2, abs = "1 GPa", source = "s" }', "E_c"),
        ('E_c = { rel = 1.5, source = "s" }', "E_c"),
        ('E_c = { rel = [0.1, -0.1], source = "s" }', "E_c"),
        ("E_c = 0.2", "E_c"),
        ('timing_jitter = { rel = 0.1, source = "s" }', "timing_jitter"),
        ('timing_jitter = { abs = "5 Pa", source = "s" }', "timing_jitter"),
        ('oil_temperature = { abs = "5 degC", source = "s" }', "oil_temperature"),
        ('m = { sigma_rel = 0.5, source = "s" }', "m"),
        ('p_0_ripple = { rel = [0.0, 0.02], source = "s" }', "p_0_ripple"),
        ('c_q = { rel = 0.03, source = "s", frequency = "10 Hz" }', "c_q"),
    ],
)
def test_bad_uncertainty_exits_2_and_writes_nothing(tmp_path, entry, names):
    prob = with_uncertainty(tmp_path, f"[uncertainty]\n{entry}\n")
    out = tmp_path / "out"
    res = robustness(prob, OPTIMUM, out, "--samples", "2")
    assert res.exit_code == 2, res.output
    assert "[uncertainty]" in res.output and names in res.output
    assert "Traceback" not in res.output
    assert not out.exists()


def test_unknown_case_and_missing_table(tmp_path):
    no_unsched = with_uncertainty(tmp_path, '[uncertainty]\nm = { rel = 0.03, source = "s" }\n')
    res = robustness(no_unsched, OPTIMUM, tmp_path / "o", "--case", "unscheduled")
    assert res.exit_code == 2 and "unscheduled" in res.output
    text = PROBLEM.read_text(encoding="utf-8")
    bare = tmp_path / "bare.toml"
    bare.write_text(text[: text.index("\n[uncertainty]")] + "\n")
    res = robustness(bare, OPTIMUM, tmp_path / "o")
    assert res.exit_code == 2 and "no [uncertainty]" in res.output
    assert not (tmp_path / "o").exists()


def test_interrupted_run_writes_nothing(tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(montecarlo, "run_rows", interrupted)
    out = tmp_path / "out"
    res = robustness(PROBLEM, OPTIMUM, out, "--samples", "2")
    assert res.exit_code == 130
    assert not out.exists() and not list(tmp_path.glob(".out*"))


# ---------------------------------------------------------------------------------------------
# the drawn drive and the statistics (no simulation)
def test_drawn_drive_applies_every_input(problem):
    names = [
        "oil_temperature",
        "C",
        "p_0",
        "p_0_ripple",
        "timing_offset",
        "timing_jitter",
        "amp_gain",
        "amp_offset",
    ]
    table = CurrentTable(np.array([-1e-3, 0.0, 1e-3]), np.array([-3e-3, 0.03, -0.03]))
    row = np.array(
        [KELVIN_AT_0C + 60, 1.1 * problem.drive["C"], 6.1e6, 0.05e6, 2e-6, 3e-6, 0.02, 1e-4]
    )
    p, tab = sampling.drawn_drive(problem, table, names, row)
    hot = at_temperature(problem, KELVIN_AT_0C + 60)
    assert p.drive["C"] == pytest.approx(1.1 * hot.drive["C"])  # temperature kept, then x 1.1
    assert p.drive["k_v"] == pytest.approx(hot.drive["k_v"])
    assert p.scenario.p_0 == pytest.approx(6.15e6)
    np.testing.assert_allclose(tab.t, table.t + 5e-6)
    np.testing.assert_allclose(tab.i, 1.02 * table.i + 1e-4)
    same, tab0 = sampling.drawn_drive(problem, table, names, sampling.nominal_row(problem, names))
    assert same.drive == problem.drive and same.scenario == problem.scenario
    assert tab0 is table


def test_draws_follow_the_declared_spreads(problem):
    spreads = problem.uncertainty.case("unscheduled")
    X = sampling.draw(problem, spreads, 256, seed=3)
    col = {k: X[:, j] for j, k in enumerate(spreads)}
    e = problem.drive["E_c"]
    assert col["E_c"].min() >= 0.8 * e and col["E_c"].max() <= 1.2 * e
    assert col["E_c"].max() > 1.18 * e and col["E_c"].min() < 0.82 * e  # fills the interval
    t = col["oil_temperature"] - KELVIN_AT_0C
    assert t.min() >= 40 and t.max() <= 100 and t.max() - t.min() > 55
    ripple = col["p_0_ripple"] / problem.scenario.p_0
    assert np.abs(ripple).max() <= 0.02 + 1e-12
    np.testing.assert_array_equal(X, sampling.draw(problem, spreads, 256, seed=3))
    with pytest.raises(InputError, match="declares no"):
        sampling.draw(problem, {}, 4, 0)


def test_one_at_a_time_rows_move_one_input(problem):
    spreads = problem.uncertainty.case("scheduled")
    labels, rows = sampling.one_at_a_time(problem, spreads)
    nominal = sampling.nominal_row(problem, list(spreads))
    assert len(labels) == 2 * len(spreads)
    for (name, _side), row in zip(labels, rows):
        moved = np.flatnonzero(row != nominal)
        assert list(np.array(list(spreads))[moved]) == [name]
    j = list(spreads).index("F_t")
    assert rows[2 * j][j] == pytest.approx(0.67 * problem.drive["F_t"])
    assert rows[2 * j + 1][j] == pytest.approx(1.33 * problem.drive["F_t"])


def test_rate_interval():
    r = stats.rate_interval(0, 100)
    assert r["rate"] == 0 and r["low"] == 0 and r["high"] == pytest.approx(1 - 0.025**0.01)
    r = stats.rate_interval(50, 100)
    assert r["low"] < 0.5 < r["high"] and r["high"] - r["low"] == pytest.approx(0.2, abs=0.01)
    assert stats.rate_interval(100, 100)["high"] == 1.0


def test_first_order_indices_of_a_known_function():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(4000, 3))
    y = X[:, 0] + 0.3 * X[:, 1] ** 2
    S = stats.first_order_indices(X, y)
    var1, var2 = 1 / 3, 0.09 * (1 / 5 - 1 / 9)  # Var(x1), Var(0.3 x2^2) for U(-1, 1)
    assert S[0] == pytest.approx(var1 / (var1 + var2), abs=0.03)
    assert S[1] == pytest.approx(var2 / (var1 + var2), abs=0.02)
    assert S[2] < 0.02
    assert all(math.isnan(v) for v in stats.first_order_indices(X, np.ones(4000)))


def test_percentiles_count_missing_figures():
    p = stats.percentiles(np.array([1.0, 2.0, np.nan, 3.0]))
    assert p["missing"] == 1 and p["n"] == 3 and p["p50"] == 2.0


def test_bad_uncertainty_from_dict(problem_data):
    problem_data["uncertainty"] = {"F_t": {"rel": 0.33}}
    with pytest.raises(InputError, match=r"\[uncertainty\] F_t.*source"):
        problem_from_dict(problem_data, "p.toml")
