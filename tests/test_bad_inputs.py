"""Bad inputs end to end through the command line: every one answers with exit 2 and one message
that names what is wrong and where (file, key or option, value), without a traceback, before any
solve, and leaves no result file or folder behind.

The corpus is tests/bad_inputs/: problem files, each the valid base ``valid.toml`` (the intake
problem without meanings and sources) with one fault, and current tables, each ``valid.csv`` (a
coarse step command at 3000 rpm) with one fault; the first line of each file names its fault.
Command-line cases are listed here. The solver entry points are replaced by a tripwire, so a case
that got past the input checks fails at once instead of solving.
"""

from __future__ import annotations

import difflib
import hashlib
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

import camless.physics.calibration
import camless.simulation.current
import camless.simulation.simulator as simulator
from camless.cli import app
from camless.errors import InfeasibleError, InputError, SolverError
from camless.physics.timing import window_time
from camless.problem.parameters import MIN_TIME_SCALE, load_problem, problem_from_dict, time_scales
from camless.simulation.baseline import step_baseline
from camless.simulation.current import CurrentTable, check_span, read_command, read_current_csv

ROOT = Path(__file__).resolve().parents[1]
BAD = ROOT / "tests" / "bad_inputs"
PROBLEM = ROOT / "problems" / "intake_4ws2em10.toml"
runner = CliRunner()
_REPORT = camless.physics.calibration.report  # the real one (the tripwire replaces it)

# problem file -> substrings of the message (besides the file name, checked for every case)
PROBLEM_CASES: dict[str, list[str]] = {
    "malformed_unterminated_string": ["malformed TOML at line 9, column", "k_s", "closing quote"],
    "malformed_missing_value": ["malformed TOML at line 20, column 6", "c_q ="],
    "duplicate_key": ["duplicate key 'm' in [drive]", "line 31"],
    "duplicate_table": ["table [drive] is declared twice", "line 56"],
    "pressure_in_metres": ["[scenario] p_0", "'6 m'", "[length]", "expected a pressure in Pa"],
    "p_max_in_metres": ["[drive] p_max", "'31.5 m'", "[length]", "pressure"],
    "stiffness_in_newton": ["[drive] k_s", "'1.0e4 N'", "N/m"],
    "dimensionless_with_unit": ["[drive] c_q", "'0.61 m'", "plain number"],
    "unknown_key": ["[drive]", "unknown key 'k_ii'", "did you mean 'k_i'"],
    "unknown_table": ["unknown key 'opc'", "did you mean 'ocp'"],
    "unknown_entry_field": ["[drive] m", "unknown key 'vlaue'", "did you mean 'value'"],
    "entry_without_value": ["[drive] m", "no 'value'"],
    "missing_key": ["[drive]", "missing key(s): k_s"],
    "missing_table": ["missing table [drive]"],
    "drive_not_a_table": ["[drive] must be a table", "5"],
    "negative_mass": ["[drive] m", "must be positive", "'-90 g'"],
    "zero_volume": ["[drive] V_A0", "must be positive", "'0 cm^3'"],
    "negative_area": ["[drive] A", "must be positive", "'-7.99e-5 m^2'"],
    "zero_spool_stroke": ["[drive] x_max", "must be positive", "'0 mm'"],
    "supply_below_return": ["p_0 = 0.05 MPa", "p_z = 0.1 MPa", "absolute"],
    "supply_above_p_max": ["p_0 = 40 MPa", "p_max = 31.5 MPa"],
    "p_min_above_return": ["[drive] p_min = 0.2 MPa", "p_z = 0.1 MPa"],
    "window_longer_than_cycle": ["[scenario] window_deg = 800 deg", "720 deg"],
    "window_zero": ["[scenario] window_deg", "must be positive", "'0 deg'"],
    "event_longer_than_cycle": [
        "t_pre + window + t_post",
        "30 + 13.8 + 2 ms",
        "one engine cycle",
        "40 ms",
    ],
    "bare_number_mass": ["[drive] m", "0.09", "no unit", "mass"],
    "boolean_value": ["[drive] chi", "boolean true"],
    "list_value": ["[drive] k_i", "['0.9596 N*m/A']"],
    "unit_typo": ["[scenario] p_0", "'6 MPaa'", "MPaa"],
    "value_not_a_number": ["[scenario] p_0", "'six MPa'", "does not start with a number"],
    "value_expression": ["[scenario] p_0", "'10**10**10 Pa'", "not a unit"],
    "value_not_finite": ["[scenario] p_0", "'inf MPa'", "not finite"],
    "nan_plain_number": ["[drive] c_q", "nan", "not finite"],
    "rpm_in_hz": ["[scenario] rpm", "'50 Hz'", "frequency without an angle", "50 rev/s"],
    "rpm_per_second": ["[scenario] rpm", "'50 1/s'", "frequency without an angle"],
    "rpm_negative": ["[scenario] rpm", "must be positive", "'-3000 rpm'"],
    "rpm_absurd": ["engine speed 1e+06 rpm", "100 .. 30000 rpm"],
    "rpm_list_with_hz": ["[scenario] rpm", "'100 Hz'", "frequency without an angle"],
    "hold_current_positive": ["[scenario] i_hold = 3 mA", "must be negative"],
    "hold_current_above_rating": ["[scenario] |i_hold| = 40 mA", "i_max = 30 mA"],
    "min_lift_above_y_max": ["[scenario] min_lift = 9 mm", "y_max = 8 mm"],
    "gas_not_increasing": ["[scenario.gas]", "crank_deg", "[0, 40, 40]"],
    "gas_unit_length": ["[scenario.gas] unit", "[length]", "pressure"],
    "gas_lengths_differ": ["[scenario.gas]", "same length", "[0.02, 0.0]"],
    "flow_force_choice": ["[drive] flow_force", "'jet'", "metering"],
    "ocp_fractional_intervals": ["[ocp] intervals", "whole number", "60.5"],
    "ocp_stroke_share_above_limit": ["[ocp] stroke_share", "0..0.9", "got 1"],
    "ocp_unknown_key": ["[ocp]", "unknown key 'intervls'", "did you mean 'intervals'"],
    "ocp_homotopy_factor": ["[ocp] homotopy_factor = 2", "< 1"],
    "ocp_seat_slack_above_one": ["[ocp] scenario_seat_slack = 1.5", "<= 1"],
    "ocp_regularise_from_zero": ["[ocp] regularise_from", "must be positive", "got 0"],
    "ocp_free_barrier_from_negative": ["[ocp] free_barrier_from", "must not be negative", "-1"],
    "ocp_scenario_corrections_above_range": ["[ocp] scenario_corrections", "11"],
    "name_with_path": ["'name' = '../../intake'", "path separator"],
    "gas_boolean": ["[scenario.gas]", "'p_cyl' must hold plain numbers", "True at position 0"],
    "gas_below_vacuum": ["[scenario.gas]", "p_cyl[0] = -100 MPa (gauge)", "-0.1013 .. 50 MPa"],
    "gas_nested": ["[scenario.gas]", "plain numbers", "[0.02, 1.0] at position 0"],
    "gas_absurd": ["[scenario.gas]", "p_cyl[0] = 1e+308 MPa", "-0.1013 .. 50 MPa"],
    "gas_unit_not_a_string": ["[scenario.gas]", "'unit' must be a pressure unit", "got 1"],
    "ocp_intervals_huge": ["[ocp] intervals", "1e+09 is outside 5 .. 2000"],
    "ocp_max_iter_huge": ["[ocp] max_iter", "1e+300 is outside 1 .. 100000"],
    "slew_rate_tiny": [
        "cannot reach i_max within the window",
        "di_dt_max = 1e-06 A/s",
        "3.3e+04 s",
        "t_pre + window = 15.8 ms",
        "at least 2.09 A/s",
    ],
    "spool_mass_micrograms": [
        "[drive] m_s = 3e-08 kg",
        "m_s / c_s",
        "4.62e-11 s",
        "below the 1e-07 s",
    ],
    "piston_damping_absurd": ["[drive] m = 0.09 kg, C = 1e+12 N*s/m", "m / C", "9e-14 s"],
    "armature_inertia_tiny": ["[drive] J_z = 1e-30 kg*m^2", "J_z / c_phi", "below the 1e-07 s"],
    "flow_coefficient_above_one": ["[drive] c_q = 610", "0 < c_q <= 1"],
    "name_too_long": ["(282 characters)", "280 bytes long", "at most 255"],
    "not_utf8": ["not UTF-8", "line 43"],
    "empty": ["the file is empty"],
}

# current table (simulated with the intake problem) -> substrings of the message
TABLE_CASES: dict[str, list[str]] = {
    "nan_current": ["line 6", "nan", "not a finite number"],
    "infinite_time": ["line 8", "inf", "not a finite number"],
    "time_not_increasing": ["time does not increase at line 5", "-0.0015 s after -0.0013 s"],
    "time_repeated": ["time does not increase at line 6"],
    "missing_time_column": ["no time column", "t_s, t_ms, t_us", "['crank_deg', 'current_A']"],
    "missing_current_column": ["no current column", "current_A, current_mA"],
    "current_kA": ["column 'current_kA'", "current_A, current_mA"],
    "time_t_min": ["column 't_min'", "t_s, t_ms, t_us"],
    "two_time_columns": ["2 time columns (t_s, t_ms)"],
    "semicolons": ["'t_s;current_A'", "';'"],
    "current_above_i_max": ["current 40 mA at line 6", "i_max = 30 mA"],
    "negative_current_above_i_max": ["current -31 mA at line 7", "i_max = 30 mA"],
    "one_row": ["at least 2 rows, got 1"],
    "header_only": ["at least 2 rows, got 0"],
    "empty": ["the file is empty"],
    "not_a_number": ["line 6", "'high'", "current_A", "not a number"],
    "short_row": ["line 6 has 1 fields, expected 2"],
    "not_utf8": ["not UTF-8", "line 4"],
    "starts_after_liftoff": ["starts at t = 1 ms", "lift-off"],
    "ends_before_window_end": ["ends at t = 5 ms", "window end T = 13.78 ms"],
    "longer_than_a_cycle": ["spans 10002 ms", "engine cycle (40 ms)"],
}
P = str(PROBLEM)
# command line: (id, argv, substrings of the message)
OPTION_CASES: list[tuple[str, list[str], list[str]]] = [
    ("rpm_negative", ["simulate", P, "--rpm", "-3000"], ["engine speed -3000 rpm", "100 .. 30000"]),
    ("rpm_zero", ["simulate", P, "--rpm", "0"], ["engine speed 0 rpm", "100 .. 30000"]),
    ("rpm_absurd", ["simulate", P, "--rpm", "1e6"], ["engine speed 1e+06 rpm"]),
    ("rpm_tiny", ["simulate", P, "--rpm", "1e-300"], ["engine speed 1e-300 rpm"]),
    ("rpm_hz", ["simulate", P, "--rpm", "50 Hz"], ["--rpm", "'50 Hz'", "without an angle"]),
    ("rpm_per_s", ["simulate", P, "--rpm", "50 1/s"], ["--rpm", "'50 1/s'", "without an angle"]),
    ("rpm_per_min", ["simulate", P, "--rpm", "3000/min"], ["--rpm", "without an angle"]),
    ("rpm_metres", ["simulate", P, "--rpm", "3000 m"], ["--rpm", "[length]", "engine speed"]),
    ("rpm_word", ["simulate", P, "--rpm", "fast"], ["--rpm", "'fast'"]),
    ("rpm_nan", ["simulate", P, "--rpm", "nan"], ["--rpm", "not finite"]),
    ("rpm_empty", ["simulate", P, "--rpm", ""], ["--rpm", "''"]),
    (
        "p0_no_unit",
        ["simulate", P, "--supply-pressure", "6"],
        ["--supply-pressure", "no unit", "6 MPa"],
    ),
    (
        "p0_metres",
        ["simulate", P, "--supply-pressure", "6m"],
        ["--supply-pressure", "[length]", "pressure"],
    ),
    ("p0_negative", ["simulate", P, "--supply-pressure", "-6 MPa"], ["p_0 = -6 MPa", "p_z"]),
    ("p0_zero", ["simulate", P, "--supply-pressure", "0 MPa"], ["p_0 = 0 MPa", "p_z"]),
    (
        "p0_below_return",
        ["simulate", P, "--supply-pressure", "0.5 bar"],
        ["p_0 = 0.05 MPa", "return pressure"],
    ),
    (
        "p0_above_p_max",
        ["simulate", P, "--supply-pressure", "40MPa"],
        ["p_0 = 40 MPa", "p_max = 31.5 MPa"],
    ),
    (
        "p0_infinite",
        ["simulate", P, "--supply-pressure", "inf MPa"],
        ["--supply-pressure", "not finite"],
    ),
    (
        "p0_expression",
        ["simulate", P, "--supply-pressure", "10**10**10 Pa"],
        ["--supply-pressure", "not a unit"],
    ),
    (
        "p0_code",
        ["simulate", P, "--supply-pressure", "__import__('os')"],
        ["--supply-pressure", "does not start with a number"],
    ),
    (
        "p0_parenthesis",
        ["simulate", P, "--supply-pressure", "6 (MPa"],
        ["--supply-pressure", "unbalanced"],
    ),
    (
        "p0_gauge",
        ["simulate", P, "--supply-pressure", "6 MPa gauge"],
        [
            "--supply-pressure",
            "pressures are absolute",
            "p_abs = p_gauge + 0.1013 MPa",
            "6 MPa gauge is 6.1013 MPa absolute",
        ],
    ),
    (
        "p0_barg",
        ["simulate", P, "--supply-pressure", "60 barg"],
        ["--supply-pressure", "pressures are absolute", "60 barg is 6.1013 MPa absolute"],
    ),
    (
        "p0_abs",
        ["simulate", P, "--supply-pressure", "6 MPa abs"],
        ["--supply-pressure", "absolute already", '"6 MPa"'],
    ),
    (
        "p0_100kB",
        ["simulate", P, "--supply-pressure", "6 " + "M" * 100_000 + "Pa"],
        [
            "--supply-pressure",
            "'6 MMMMM",
            "(100006 characters)",
            "too long for a quantity",
            "at most 200 characters",
        ],
    ),
    (
        "problem_missing",
        ["simulate", str(BAD / "none.toml")],
        ["problem file not found", "none.toml"],
    ),
    ("problem_is_a_folder", ["simulate", str(BAD)], ["is a folder"]),
    (
        "table_missing",
        ["simulate", P, "--command", str(BAD / "none.csv")],
        ["none.csv", "not found"],
    ),
    ("table_is_a_folder", ["simulate", P, "--command", str(BAD)], ["is a folder"]),
    ("opt_rpm_hz", ["optimise", P, "--rpm", "50 Hz"], ["--rpm", "without an angle"]),
    (
        "opt_p0_above_p_max",
        ["optimise", P, "--supply-pressure", "400 bar"],
        ["p_0 = 40 MPa", "p_max"],
    ),
    (
        "opt_seat_negative",
        ["optimise", P, "--seat-velocity", "-0.05"],
        ["--seat-velocity", "must be positive"],
    ),
    (
        "opt_seat_zero",
        ["optimise", P, "--seat-velocity", "0"],
        ["--seat-velocity", "must be positive"],
    ),
    (
        "opt_seat_metres",
        ["optimise", P, "--seat-velocity", "0.05 m"],
        ["--seat-velocity", "[length]"],
    ),
    (
        "opt_buffer_word",
        ["optimise", P, "--buffer-velocity", "gentle"],
        ["--buffer-velocity", "'gentle'"],
    ),
    (
        "opt_buffer_absurd",
        ["optimise", P, "--buffer-velocity", "1e6 m/s"],
        ["--buffer-velocity", "not a landing velocity"],
    ),
    ("opt_sample_ns", ["optimise", P, "--sample", "1 ns"], ["--sample", "1 us .. 1 ms"]),
    ("opt_sample_s", ["optimise", P, "--sample", "1 s"], ["--sample", "1 us .. 1 ms"]),
    ("opt_sample_metres", ["optimise", P, "--sample", "10 m"], ["--sample", "[length]"]),
    ("opt_intervals", ["optimise", P, "--intervals", "2"], ["--intervals", "5"]),
    (
        "opt_bad_problem",
        ["optimise", str(BAD / "rpm_in_hz.toml")],
        ["rpm_in_hz.toml", "[scenario] rpm"],
    ),
    ("cal_flow_in_bar", ["calibrate", P, "--rated-flow", "10 bar"], ["--rated-flow", "flow"]),
    (
        "cal_bad_problem",
        ["calibrate", str(BAD / "negative_mass.toml")],
        ["negative_mass.toml", "[drive] m"],
    ),
]
# options that calibrate checks itself, after loading the problem: run with its real report
CALIBRATE_CASES = {
    "cal_flow_negative": (
        ["calibrate", P, "--rated-flow", "-10 l/min"],
        ["--rated-flow", "must be positive", "'-10 l/min'"],
    ),
    "cal_flow_zero": (
        ["calibrate", P, "--rated-flow", "0 l/min"],
        ["--rated-flow", "must be positive"],
    ),  # was a ZeroDivisionError
}


@pytest.fixture
def tripwire(monkeypatch, tmp_path):
    """Solvers replaced by a tripwire; the working folder is an empty temporary one."""
    import camless.optimisation.pipeline
    import camless.simulation.baseline
    import camless.simulation.simulator

    def solve(*args, **kwargs):
        raise AssertionError("reached a solve: the input was not rejected")

    for mod, name in (
        (camless.simulation.baseline, "step_baseline"),
        (camless.optimisation.pipeline, "optimise"),
        (camless.physics.calibration, "report"),
        (camless.simulation.simulator.Simulator, "run"),
    ):
        monkeypatch.setattr(mod, name, solve)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return work


def _check_rejected(argv: list[str], work: Path, expect: list[str], with_out: bool = True):
    """Run ``camless argv`` (with --out inside ``work``); exit 2, one clear message, no files."""
    before = _snapshot(BAD)
    args = list(argv)
    if with_out and args[0] in ("simulate", "optimise"):
        args += ["--out", str(work / "out")]
    if with_out and args[0] == "calibrate":
        args += ["--json", str(work / "cal.json")]
    res = runner.invoke(app, args)
    msg = res.stderr
    assert res.exception is None or isinstance(res.exception, SystemExit), (
        f"{type(res.exception).__name__}: {res.exception}"
    )
    assert res.exit_code == 2, (res.exit_code, res.output)
    assert "Traceback" not in res.output
    assert res.stdout == "", res.stdout  # nothing printed as a result
    assert msg.startswith(("camless: error: ", "Usage: ")), msg
    for text in expect:
        assert text in msg, (text, msg)
    assert list(work.iterdir()) == [], "a result appeared"
    assert _snapshot(BAD) == before  # nothing written beside the inputs either
    return msg


def _snapshot(folder: Path) -> dict[str, tuple[int, str]]:
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(folder))] = (
                p.stat().st_mtime_ns,
                hashlib.sha256(p.read_bytes()).hexdigest(),
            )
        else:
            out[str(p.relative_to(folder))] = (0, "folder")
    return out


# --- the corpus ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(PROBLEM_CASES))
def test_bad_problem_file(name, tripwire):
    f = BAD / f"{name}.toml"
    msg = _check_rejected(["simulate", str(f)], tripwire, PROBLEM_CASES[name])
    assert f"{f.name}:" in msg or f"{f.name} " in msg  # the file is named


@pytest.mark.parametrize("name", sorted(TABLE_CASES))
def test_bad_current_table(name, tripwire):
    f = BAD / f"{name}.csv"
    msg = _check_rejected(["simulate", P, "--command", str(f)], tripwire, TABLE_CASES[name])
    assert f"{f.name}:" in msg


@pytest.mark.parametrize(
    "argv, expect", [c[1:] for c in OPTION_CASES], ids=[c[0] for c in OPTION_CASES]
)
def test_bad_command_line(argv, expect, tripwire):
    _check_rejected(argv, tripwire, expect)


@pytest.mark.parametrize("case", sorted(CALIBRATE_CASES))
def test_bad_command_line_checked_by_the_command(case, tripwire, monkeypatch):
    argv, expect = CALIBRATE_CASES[case]
    # the real report (0.3 s): the value must be refused whether or not it comes first
    monkeypatch.setattr(camless.physics.calibration, "report", _REPORT)
    _check_rejected(argv, tripwire, expect, with_out=False)


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", str(BAD / "rpm_in_hz.toml")],
        ["simulate", P, "--supply-pressure", "40MPa"],
        ["simulate", P, "--command", str(BAD / "nan_current.csv")],
        ["optimise", P, "--sample", "1 ns"],
    ],
    ids=["problem", "pressure", "table", "optimise"],
)
def test_no_default_result_folder_appears(argv, tripwire):
    """Without --out the default folder (results/... under the working folder) stays absent."""
    _check_rejected(argv, tripwire, [], with_out=False)
    assert not (tripwire / "results").exists()


def test_the_corpus_is_covered_and_one_fault_per_file():
    """Every file of the corpus is a case; each bad problem file is the valid base with at most
    three lines added or changed (one fault), and the valid bases pass every check."""
    files = {p.name for p in BAD.iterdir()}
    cases = (
        {f"{n}.toml" for n in PROBLEM_CASES}
        | {f"{n}.csv" for n in TABLE_CASES}
        | {"valid.toml", "valid.csv"}
    )
    assert files == cases
    assert len(PROBLEM_CASES) + len(TABLE_CASES) + len(OPTION_CASES) >= 30
    base = (BAD / "valid.toml").read_text(encoding="utf-8").splitlines()
    for name in PROBLEM_CASES:
        if name in ("not_utf8", "empty"):
            continue
        lines = (BAD / f"{name}.toml").read_text(encoding="utf-8").splitlines()
        assert lines[0].startswith("# fault: "), name
        added = [ln for ln in difflib.ndiff(base[2:], lines[1:]) if ln.startswith("+ ")]
        assert 1 <= len(added) <= 3 or name in ("missing_key", "missing_table"), (name, added)
    valid = load_problem(BAD / "valid.toml")
    shipped = load_problem(PROBLEM)
    assert valid.drive == shipped.drive and valid.flow_force == shipped.flow_force
    assert valid.scenario == shipped.scenario and valid.ocp == shipped.ocp
    table = read_command(BAD / "valid.csv", valid)
    assert table.t_start < 0 < window_time(248.0, 3000.0) < table.t_end


# --- the span of a current table (checked by read_command) ----------------------------------------
def test_read_command_checks_the_span(problem):
    T = window_time(problem.scenario.window_deg, problem.scenario.rpm)
    for name, text in (
        ("starts_after_liftoff", "starts at t = 1 ms"),
        ("ends_before_window_end", "before the window end"),
        ("longer_than_a_cycle", "longer than one engine cycle"),
    ):
        read_current_csv(BAD / f"{name}.csv", problem.drive["i_max"])  # a fine table otherwise
        with pytest.raises(InputError, match=text) as exc:
            read_command(BAD / f"{name}.csv", problem)
        assert exc.value.exit_code == 2 and f"{name}.csv" in str(exc.value)
    # the exact window [0, T] is enough; the holding current is not extrapolated
    tab = CurrentTable(np.array([0.0, T]), np.array([-3e-3, -3e-3]))
    assert check_span(tab, T, 0.04, "x") is tab
    with pytest.raises(InputError, match="after the intended lift-off"):
        check_span(CurrentTable(np.array([1e-9, T]), np.zeros(2)), T, 0.04, "x")


def test_csv_reader_accepts_a_byte_order_mark_and_comments(tmp_path, problem):
    f = tmp_path / "bom.csv"
    text = (BAD / "valid.csv").read_text(encoding="utf-8")
    f.write_bytes(
        b"\xef\xbb\xbf" + text.replace("t_s,current_A", "t_s,current_A\n\n# note").encode()
    )
    a = read_command(f, problem)
    b = read_command(BAD / "valid.csv", problem)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.i, b.i)


def test_current_at_i_max_within_a_ppm_is_accepted(tmp_path, problem):
    """An optimum's current.csv sits on i_max up to Ipopt's bound relaxation (~1e-8 relative): it
    reads back; 10 ppm over is refused."""
    i_max = problem.drive["i_max"]
    for over, ok in ((1e-8, True), (5e-7, True), (1e-5, False)):
        f = tmp_path / "t.csv"
        f.write_text(f"t_s,current_A\n-0.002,-0.003\n0.0,{i_max * (1 + over)!r}\n0.016,-0.03\n")
        if ok:
            assert read_command(f, problem).i.max() == pytest.approx(i_max, rel=1e-6)
        else:
            with pytest.raises(InputError, match="exceeds i_max = 30 mA"):
                read_command(f, problem)


# --- a real process: exit code and stderr as a shell sees them ------------------------------------
@pytest.mark.parametrize(
    "argv, expect",
    [
        (["simulate", str(BAD / "duplicate_key.toml")], "duplicate key 'm' in [drive]"),
        (["simulate", P, "--command", str(BAD / "current_kA.csv")], "current_kA"),
        (["simulate", P, "--rpm", "50 Hz"], "--rpm"),
    ],
    ids=["problem", "table", "option"],
)
def test_a_real_process_exits_2_with_one_message(argv, expect, tmp_path):
    exe = Path(sys.executable).with_name("camless")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "camless.cli"]
    proc = subprocess.run(
        cmd + argv + ["--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=dict(os.environ, COLUMNS="200"),
    )
    assert proc.returncode == 2, proc.stderr
    assert expect in proc.stderr and "Traceback" not in proc.stderr + proc.stdout
    assert proc.stdout == "" and list(tmp_path.iterdir()) == []


# --- an earlier result survives every failed run -----------------------------------------------
@pytest.fixture(scope="module")
def earlier_result(tmp_path_factory):
    """A real, valid result folder: the valid table simulated at 3000 rpm and 6 MPa (~1 s)."""
    out = tmp_path_factory.mktemp("earlier") / "3000rpm_6MPa"
    res = runner.invoke(
        app, ["simulate", P, "--command", str(BAD / "valid.csv"), "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    return out


def _tree(folder: Path) -> dict[str, tuple[int, bytes]]:
    return {
        str(p.relative_to(folder.parent)): (p.stat().st_mtime_ns, p.read_bytes())
        for p in sorted(folder.parent.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", str(BAD / "pressure_in_metres.toml")],
        ["simulate", str(BAD / "duplicate_key.toml")],
        ["simulate", P, "--supply-pressure", "40MPa"],
        ["simulate", P, "--command", str(BAD / "nan_current.csv")],
        ["optimise", P, "--seat-velocity", "-1"],
        ["optimise", str(BAD / "rpm_in_hz.toml")],
    ],
    ids=["unit", "toml", "pressure", "table", "optimise-option", "optimise-problem"],
)
def test_a_bad_input_run_leaves_an_earlier_result_byte_identical(argv, earlier_result, tripwire):
    before = _tree(earlier_result)
    assert {Path(k).name for k in before} == {
        "trajectory.csv",
        "current.csv",
        "summary.json",
        "lift.png",
        ".camless-result.json",
    }
    res = runner.invoke(app, argv + ["--out", str(earlier_result)])
    assert res.exit_code == 2, res.output
    assert _tree(earlier_result) == before  # same files, bytes and times; no .failed, no temp


def test_a_run_failing_while_writing_leaves_an_earlier_result_byte_identical(
    earlier_result, monkeypatch
):
    """A run that fails after the simulation (here: Ctrl-C while plotting) replaces nothing."""
    import camless.io.plots

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(camless.io.plots, "plot_run", interrupt)
    before = _tree(earlier_result)
    res = runner.invoke(
        app, ["simulate", P, "--command", str(BAD / "valid.csv"), "--out", str(earlier_result)]
    )
    assert res.exit_code == 130, res.output
    assert _tree(earlier_result) == before


# --- inputs that are not regular files, or too large; a byte-order mark ---------------------------
def test_a_problem_file_with_a_byte_order_mark_is_read(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + (BAD / "valid.toml").read_bytes())
    assert load_problem(f).drive == load_problem(BAD / "valid.toml").drive


@pytest.mark.parametrize("kind", ["fifo", "dev_zero"])
@pytest.mark.parametrize("role", ["problem", "table"])
def test_a_fifo_or_a_device_is_refused_without_reading_it(kind, role, tmp_path, tripwire):
    f = tmp_path / f"input.{'toml' if role == 'problem' else 'csv'}"
    if kind == "fifo":
        os.mkfifo(f)  # opening it would block until a writer comes
    else:
        f.symlink_to("/dev/zero")  # reading it would never end
    argv = ["simulate", str(f)] if role == "problem" else ["simulate", P, "--command", str(f)]
    what = "FIFO (named pipe)" if kind == "fifo" else "a device"
    _check_rejected(argv, tripwire, [f.name, what, "not a regular file"])


def test_a_problem_file_over_a_megabyte_is_refused(tmp_path, tripwire):
    f = tmp_path / "big.toml"
    f.write_bytes((BAD / "valid.toml").read_bytes() + b"#" * (1 << 20) + b"\n")
    _check_rejected(["simulate", str(f)], tripwire, ["big.toml", "more than the 1 MiB"])


def test_a_current_table_over_the_row_limit_is_refused(tmp_path, tripwire, monkeypatch):
    monkeypatch.setattr(camless.simulation.current, "MAX_TABLE_ROWS", 50)
    f = tmp_path / "long.csv"
    f.write_text("t_s,current_A\n" + "".join(f"{k * 1e-4 - 2e-3!r},-0.003\n" for k in range(200)))
    _check_rejected(
        ["simulate", P, "--command", str(f)], tripwire, ["long.csv", "more than 50 rows"]
    )


def test_a_100_kB_unit_string_in_a_problem_file_is_cut_in_the_message(tmp_path, tripwire):
    f = tmp_path / "long_unit.toml"
    text = (BAD / "valid.toml").read_text(encoding="utf-8")
    f.write_text(text.replace('p_0 = "6 MPa"', 'p_0 = "6 ' + "M" * 100_000 + 'Pa"'))
    msg = _check_rejected(
        ["simulate", str(f)],
        tripwire,
        ["[scenario] p_0", "too long for a quantity", "(100006 characters)"],
    )
    assert len(msg) < 500


@pytest.mark.parametrize(
    "key, value, ok",
    [
        ("coarse_start", 0, True),
        ("coarse_start", 3, False),
        ("coarse_start", 2001, False),
        ("pre_intervals", 501, False),
        ("homotopy_steps", 11, False),
        ("degree", 10, False),
        ("max_iter", 100_001, False),
        ("max_iter", 100_000, True),
        ("intervals", 2000, True),
        ("intervals", 2001, False),
        ("intervals", 4, False),
    ],
)
def test_every_ocp_count_is_bounded(problem_data, key, value, ok):
    problem_data.setdefault("ocp", {})[key] = value
    if ok:
        assert problem_from_dict(problem_data, "p.toml").ocp[key] == value
    else:
        with pytest.raises(InputError, match=rf"\[ocp\] {key}: {key} = {value} is outside"):
            problem_from_dict(problem_data, "p.toml")


@pytest.mark.parametrize("value, ok", [(0.0, True), (0.3, True), (1.0, False), (-0.1, False)])
def test_the_feedback_margin_lies_in_0_to_1(problem_data, value, ok):
    """[ocp] feedback_margin is a share of i_max: 0 <= margin < 1 (1 would forbid any current
    in the braking phases)."""
    problem_data.setdefault("ocp", {})["feedback_margin"] = value
    if ok:
        assert problem_from_dict(problem_data, "p.toml").ocp["feedback_margin"] == value
    else:
        with pytest.raises(InputError, match=r"\[ocp\] feedback_margin"):
            problem_from_dict(problem_data, "p.toml")


def test_the_slew_rate_bound_follows_the_speed(problem):
    """di_dt_max = 3 A/s reaches i_max (11 ms from i_hold) within t_pre + window at 3000 rpm
    (15.8 ms), not at 6000 rpm (8.9 ms): refused for the faster operating point."""
    slow = replace(problem, drive=dict(problem.drive, di_dt_max=3.0))
    assert slow.with_operating_point(rpm=3000.0).scenario.rpm == 3000.0
    with pytest.raises(InputError, match="at 6000 rpm the current cannot reach i_max") as exc:
        slow.with_operating_point(rpm=6000.0)
    assert exc.value.exit_code == 2 and "t_pre + window = 8.89 ms" in str(exc.value)


@pytest.mark.parametrize(
    "key, factor", [("m_s", 1e-3), ("J_z", 1e-12), ("C", 1e5), ("E_c", 1e8), ("x_max", 1e3)]
)
def test_a_drive_time_scale_below_the_simulators_reach_is_refused(problem_data, key, factor):
    entry = problem_data["drive"][key]
    number, unit = entry["value"].split(" ", 1)
    entry["value"] = f"{float(number) * factor!r} {unit}"
    with pytest.raises(InputError, match=rf"\[drive\] .*{key} = .* below the 1e-07 s") as exc:
        problem_from_dict(problem_data, "p.toml")
    assert exc.value.exit_code == 2
    # the shipped drive is 460 times above the limit
    shipped = load_problem(PROBLEM)
    assert min(time_scales(shipped.drive, shipped.scenario.p_0))[0] > 400 * MIN_TIME_SCALE


def test_a_numeric_failure_of_the_simulator_names_what_to_change(problem, monkeypatch):
    """An integrator failure reaches the user as its cause and the drive's fastest time scale,
    exit 4, not as scipy's own text."""

    def fails(*args, **kwargs):
        raise ValueError("f(a) and f(b) must have different signs")

    monkeypatch.setattr(simulator, "brentq", fails)  # the root finding of the first event
    table = CurrentTable(np.array([-2e-3, 0.0, 16e-3]), np.array([-3e-3, 0.03, -0.03]))
    with pytest.raises(SolverError) as exc:
        simulator.Simulator(problem).run(table)
    msg = str(exc.value)
    assert exc.value.exit_code == 4 and "f(a)" not in msg
    assert "event could not be located" in msg and "m_s / c_s (spool) = 4.62e-05 s" in msg


def test_the_step_command_that_cannot_hold_the_valve_is_refused_with_the_figure(problem):
    """A drive that lifts off before the current switches (here a fake simulator) is refused as
    infeasible (exit 3) with the lift-off time, not by brentq's "f(a) and f(b)" text."""

    class EarlyLift:
        def run(self, table, **kwargs):
            return SimpleNamespace(figures=dict(liftoff_s=-1.5e-3, seating_s=None))

    with pytest.raises(InfeasibleError, match="lifts off at -1.50 ms, before the window") as exc:
        step_baseline(problem, EarlyLift())
    assert exc.value.exit_code == 3
