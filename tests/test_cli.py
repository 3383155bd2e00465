"""Command line and result files: `camless simulate`, `camless calibrate`, atomic writing."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from camless.cli import app, default_out_dir, parse_pressure, parse_rpm
from camless.errors import InfeasibleError, InputError
from camless.io import results as export
from camless.physics.model import STATE_NAMES
from camless.simulation.current import read_current_csv

runner = CliRunner()
FILES = {"trajectory.csv", "current.csv", "summary.json", "lift.png", export.MARKER}


def _strict_json(path: Path) -> dict:
    def no_nan(token):
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=no_nan)


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.fixture(scope="module")
def step_run(tmp_path_factory, problem_file):
    """One step-command simulation at 3000 rpm and 6 MPa through the CLI (the slow part)."""
    out = tmp_path_factory.mktemp("step") / "run"
    res = runner.invoke(
        app,
        [
            "simulate",
            str(problem_file),
            "--rpm",
            "3000",
            "--supply-pressure",
            "6MPa",
            "--command",
            "step",
            "--out",
            str(out),
        ],
    )
    return res, out


# --- simulate ----------------------------------------------------------------------------------
def test_simulate_step_writes_the_four_files(step_run):
    res, out = step_run
    assert res.exit_code == 0, res.output
    assert {p.name for p in out.iterdir()} == FILES
    assert (out / "lift.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temp left


def test_summary_has_the_headline_figures_and_si_parameters(step_run, problem):
    _, out = step_run
    s = _strict_json(out / "summary.json")
    for key in (
        "window_s",
        "ta_ratio",
        "ta_ceiling_ratio",
        "seat_velocity_mps",
        "buffer_velocity_mps",
        "min_pressure_Pa",
        "parameters",
        "events",
    ):
        assert key in s
    T = 248.0 / (6 * 3000.0)
    assert s["window_s"] == pytest.approx(T)
    assert s["ta_ratio"] > 1.0  # the step command beats the harmonic cam (paper: about +25 %)
    assert s["ta_ratio"] < 2.0  # and cannot beat the instant-lift rectangle
    assert 0 < s["ta_ceiling_ratio"] <= 1.0  # nor the flow-limited ceiling
    # tuned switching times: lift-off at the window start, seating at its end
    assert abs(s["liftoff_s"]) < 0.01 * T and abs(s["seating_s"] - T) < 0.01 * T
    assert s["seat_velocity_mps"] > 0 and s["buffer_velocity_mps"] > 0  # hard landings, untuned
    assert s["min_pressure_Pa"] >= problem.drive["p_min"] and s["cavitation"] is False
    par = s["parameters"]
    assert par["k_i"] == pytest.approx(0.9596)
    assert par["x_max"] == pytest.approx(0.1205e-3)
    assert par["p_0"] == pytest.approx(6e6) and par["rpm"] == pytest.approx(3000.0)
    assert s["parameter_units"]["p_0"] == "Pa"
    kinds = [e["kind"] for e in s["events"]]
    assert kinds[0] == "liftoff" and "buffer_impact" in kinds and kinds[-1] == "seat_impact"


def test_trajectory_csv_has_si_columns_and_physical_values(step_run, problem):
    _, out = step_run
    header, a = _read_csv(out / "trajectory.csv")
    assert header[:3] == ["t_s", "crank_deg", "current_A"]
    for col in (
        "phi_rad",
        "omega_radps",
        "x_m",
        "x_dot_mps",
        "p_A_Pa",
        "p_B_Pa",
        "y_m",
        "v_mps",
        "Q_A_m3s",
        "Q_B_m3s",
        "F_net_N",
        "p_cyl_gauge_Pa",
    ):
        assert col in header
    c = {h: a[:, k] for k, h in enumerate(header)}
    d = problem.drive
    assert np.all(np.diff(c["t_s"]) > 0)
    assert np.allclose(c["crank_deg"], 6 * 3000.0 * c["t_s"])
    assert c["y_m"].min() >= -1e-12 and c["y_m"].max() == pytest.approx(d["y_max"], rel=1e-6)
    assert np.max(np.abs(c["current_A"])) == pytest.approx(d["i_max"])
    assert c["p_A_Pa"].max() <= 6e6 * 1.001 and c["p_B_Pa"].min() >= d["p_min"]
    # the trajectory's lift integrates to the summary's time-area
    s = _strict_json(out / "summary.json")
    area = np.pi * d["d_v"] * c["y_m"]
    ta = float(np.sum(0.5 * (area[1:] + area[:-1]) * np.diff(c["t_s"])))
    assert ta == pytest.approx(s["ta_m2s"], rel=2e-3)


def test_current_csv_round_trips_and_reproduces_the_run(step_run, problem_file, tmp_path):
    _, out = step_run
    header, a = _read_csv(out / "current.csv")
    assert header == ["t_s", "crank_deg", "current_A"]
    table = read_current_csv(out / "current.csv", 0.030)
    assert table.i.max() == pytest.approx(0.030) and table.i.min() == pytest.approx(-0.030)
    res = runner.invoke(
        app,
        [
            "simulate",
            str(problem_file),
            "--rpm",
            "3000 rpm",
            "--supply-pressure",
            "60 bar",
            "--command",
            str(out / "current.csv"),
            "--out",
            str(tmp_path / "again"),
        ],
    )
    assert res.exit_code == 0, res.output
    a_ = _strict_json(out / "summary.json")
    b_ = _strict_json(tmp_path / "again" / "summary.json")
    assert b_["ta_ratio"] == pytest.approx(a_["ta_ratio"], rel=1e-3)
    assert b_["seating_s"] == pytest.approx(a_["seating_s"], rel=1e-3)


def test_simulate_prints_the_figures(step_run):
    res, _ = step_run
    for text in (
        "window T",
        "13.778",
        "TA / TA_cam",
        "seat impact velocity",
        "lowest chamber",
        "peak current",
        "30.00",
        "max spool position",
    ):
        assert text in res.stdout


def test_bad_problem_file_gives_exit_2_and_writes_nothing(tmp_path, problem_file):
    text = problem_file.read_text()
    assert 'value = "0.9596 N*m/A"' in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('value = "0.9596 N*m/A"', 'value = "0.9596 N*m"'))
    out = tmp_path / "out"
    res = runner.invoke(app, ["simulate", str(bad), "--out", str(out)])
    assert res.exit_code == 2
    assert "k_i" in res.stderr and "Traceback" not in res.output
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_pressure_in_metres_gives_exit_2_naming_the_dimension(tmp_path, problem_file):
    out = tmp_path / "out"
    res = runner.invoke(
        app, ["simulate", str(problem_file), "--supply-pressure", "6m", "--out", str(out)]
    )
    assert res.exit_code == 2
    assert "--supply-pressure" in res.stderr and "[length]" in res.stderr
    assert not out.exists()


def test_missing_problem_file_gives_exit_2(tmp_path):
    res = runner.invoke(app, ["simulate", str(tmp_path / "none.toml")])
    assert res.exit_code == 2 and "not found" in res.stderr


def test_infeasible_gives_exit_3_with_its_message(monkeypatch, tmp_path, problem_file):
    import camless.simulation.baseline

    def refuse(prob, *a, **k):
        raise InfeasibleError("cannot open and close within the window", prob.path)

    monkeypatch.setattr(camless.simulation.baseline, "step_baseline", refuse)
    res = runner.invoke(app, ["simulate", str(problem_file), "--out", str(tmp_path / "o")])
    assert res.exit_code == 3
    assert "cannot open and close" in res.stderr and "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_ctrl_c_gives_exit_130(monkeypatch, problem_file):
    import camless.cli

    def interrupt(path):
        raise KeyboardInterrupt

    monkeypatch.setattr(camless.cli, "load_problem", interrupt)
    res = runner.invoke(app, ["simulate", str(problem_file)])
    assert res.exit_code == 130
    assert res.stderr.strip().count("\n") == 0 and "interrupted" in res.stderr


# --- option parsing ----------------------------------------------------------------------------
def test_operating_point_options_parse_with_units(problem):
    assert parse_pressure("6MPa") == parse_pressure("6 MPa") == parse_pressure("60 bar") == 6e6
    assert parse_rpm("3000") == parse_rpm("3000 rpm") == 3000.0
    with pytest.raises(InputError, match="no unit"):
        parse_pressure("6")
    with pytest.raises(InputError, match="rpm"):
        parse_rpm("3000 m")
    assert default_out_dir(problem) == Path("results/intake_4ws2em10/3000rpm_6MPa")
    p2 = problem.with_operating_point(rpm=4500, p_0=5.5e6)
    assert default_out_dir(p2) == Path("results/intake_4ws2em10/4500rpm_5.5MPa")


def test_help_states_units():
    res = runner.invoke(app, ["simulate", "--help"])
    assert res.exit_code == 0
    assert "[rpm]" in res.stdout and "MPa" in res.stdout and "bar" in res.stdout


# --- calibrate ---------------------------------------------------------------------------------
def test_calibrate_prints_and_writes_json(problem_file, tmp_path):
    js = tmp_path / "cal" / "cal.json"
    res = runner.invoke(
        app, ["calibrate", str(problem_file), "--rated-flow", "10 l/min", "--json", str(js)]
    )
    assert res.exit_code == 0, res.output
    assert "rated flow" in res.stdout and "t90" in res.stdout
    data = _strict_json(js)
    assert data["rated"]["Q_lpm"] == pytest.approx(10.0, rel=5e-3)
    assert abs(data["rated_flow_error"]) < 5e-3
    assert 1e-3 < data["step"]["t90_s"] < 5e-3


def test_calibrate_rejects_a_flow_in_bar(problem_file):
    res = runner.invoke(app, ["calibrate", str(problem_file), "--rated-flow", "10 bar"])
    assert res.exit_code == 2 and "--rated-flow" in res.stderr


# --- atomic result folders ---------------------------------------------------------------------
def test_failed_write_keeps_the_earlier_result(tmp_path):
    out = tmp_path / "run"
    export.write_result_dir(out, {"a.txt": "first", "b.bin": b"\x00\x01"})
    assert (out / "a.txt").read_text() == "first"

    def broken(path):
        path.write_text("half")
        raise RuntimeError("plot failed")

    with pytest.raises(RuntimeError, match="plot failed"):
        export.write_result_dir(out, {"a.txt": "second", "c.png": broken})
    assert (out / "a.txt").read_text() == "first" and (out / "b.bin").exists()
    assert not (out / "c.png").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no temporary folder left

    export.write_result_dir(out, {"a.txt": "third", "c.png": lambda p: p.write_bytes(b"x")})
    assert sorted(p.name for p in out.iterdir()) == [export.MARKER, "a.txt", "c.png"]  # b.bin gone
    assert (out / "a.txt").read_text() == "third"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_interrupted_write_leaves_no_folder(tmp_path):
    def interrupt(path):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        export.write_result_dir(tmp_path / "new", {"a.txt": "x", "b.txt": interrupt})
    assert list(tmp_path.iterdir()) == []


def test_result_dir_refuses_a_file_in_the_way(tmp_path):
    (tmp_path / "f").write_text("keep")
    with pytest.raises(InputError):
        export.write_result_dir(tmp_path / "f", {"a.txt": "x"})
    assert (tmp_path / "f").read_text() == "keep"


def test_json_safe_handles_nan_none_and_numpy():
    data = export.json_safe(
        {
            "a": math.nan,
            "b": np.float64(1.5),
            "c": np.arange(3),
            "d": None,
            "e": np.bool_(True),
            "f": (math.inf, np.int64(2)),
            "g": Path("x/y"),
        }
    )
    assert json.loads(json.dumps(data, allow_nan=False)) == {
        "a": None,
        "b": 1.5,
        "c": [0, 1, 2],
        "d": None,
        "e": True,
        "f": [None, 2],
        "g": "x/y",
    }


def test_trajectory_csv_accepts_an_nlp_like_trajectory():
    class Traj:  # what an NLP solution offers: no aux, no events
        t = np.linspace(0, 1e-3, 5)
        states = np.zeros((5, len(STATE_NAMES)))
        current = np.full(5, 0.01)

    text = export.trajectory_csv(Traj(), 3000.0)
    header = text.splitlines()[0].split(",")
    assert header == ["t_s", "crank_deg", "current_A", *export.STATE_COLUMNS]
    assert len(text.splitlines()) == 6


def test_ci_runs_the_readme_commands():
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text(encoding="utf-8")
    blocks = [b.split("```", 1)[0].strip() for b in readme.split("```sh\n")[1:]]
    setup, test = blocks[0], blocks[1]
    assert "\n" not in setup and setup.startswith("python3 -m venv .venv")
    ci = (root / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert "set -euo pipefail" in ci
    commands = [
        ln for ln in ci if ln and not ln.startswith("#") and not ln.startswith(("set ", "cd "))
    ]
    # the README's two commands first, exactly; the checks of the package's shape after them
    assert commands[:2] == [setup, test]
    assert all(ln.startswith(".venv/bin/") for ln in commands[2:])
