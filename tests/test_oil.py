"""The oil model: Walther viscosity through the declared points, the drive parameters it scales,
the [oil] table's checks and --oil-temperature."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from camless.cli import app
from camless.errors import InputError
from camless.physics import oil as oilmod
from camless.problem.oil import KELVIN_AT_0C, parse_temperature
from camless.problem.parameters import parse_quantity, problem_from_dict

C = KELVIN_AT_0C
ROOT = Path(__file__).resolve().parents[1]
OPTIMUM = ROOT / "results" / "intake_4ws2em10" / "fig7_3000rpm_6MPa" / "current.csv"


def test_walther_returns_the_declared_viscosities(problem):
    oil = problem.oil
    assert oil.nu_40 == pytest.approx(46e-6) and oil.nu_100 == pytest.approx(6.8e-6)
    assert oilmod.kinematic_viscosity(oil, C + 40) == pytest.approx(46e-6, rel=1e-9)
    assert oilmod.kinematic_viscosity(oil, C + 100) == pytest.approx(6.8e-6, rel=1e-9)
    # between the points the viscosity falls monotonically (ASTM D341 is log-log linear)
    nus = [oilmod.kinematic_viscosity(oil, C + t) for t in range(20, 121, 10)]
    assert all(a > b for a, b in zip(nus, nus[1:]))
    assert 6.8e-6 < oilmod.kinematic_viscosity(oil, C + 70) < 46e-6


@pytest.mark.parametrize(
    "grade, nu40, nu100", [("ISO VG 32", 32e-6, 5.4e-6), ("VG 68", 68e-6, 8.7e-6)]
)
def test_a_grade_stands_for_its_viscosities(problem_data, grade, nu40, nu100):
    oil = dict(problem_data["oil"])
    del oil["nu_40"], oil["nu_100"]
    oil["grade"] = grade
    problem_data["oil"] = oil
    prob = problem_from_dict(problem_data, "p.toml")
    assert oilmod.kinematic_viscosity(prob.oil, C + 40) == pytest.approx(nu40, rel=1e-9)
    assert oilmod.kinematic_viscosity(prob.oil, C + 100) == pytest.approx(nu100, rel=1e-9)


def test_temperature_scales_the_oil_parameters(problem):
    hot = oilmod.at_temperature(problem, C + 100)
    d0, d1 = problem.drive, hot.drive
    mu_ratio = (d1["rho"] / d0["rho"]) * 6.8 / 46
    assert d1["C"] / d0["C"] == pytest.approx(mu_ratio)
    assert d1["k_v"] / d0["k_v"] == pytest.approx(1 / mu_ratio)
    assert d1["rho"] / d0["rho"] == pytest.approx(1 / (1 + 7e-4 * 60))
    assert d1["c_s"] / d0["c_s"] == pytest.approx(math.sqrt(d1["rho"] / d0["rho"]))
    assert d1["E_c"] / d0["E_c"] == pytest.approx(math.exp(-4e-3 * 60))
    assert {k for k in d0 if d0[k] != d1[k]} == set(oilmod.OIL_PARAMETERS)
    assert hot.oil.temperature == pytest.approx(C + 100)
    back = oilmod.at_temperature(hot, C + 40)
    for k in d0:
        assert back.drive[k] == pytest.approx(d0[k], rel=1e-12)


def test_no_oil_table_refuses_a_temperature(problem_data):
    del problem_data["oil"]
    prob = problem_from_dict(problem_data, "p.toml")
    with pytest.raises(InputError, match=r"no \[oil\]"):
        oilmod.at_temperature(prob, C + 70)


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("nu_100", "60 mm^2/s", "must exceed nu_100"),
        ("grade", "ISO VG 47", "unknown grade"),
        ("T_ref", "400 degC", "outside"),
        ("thermal_expansion", "0.5 1/K", "not an oil"),
        ("E_c_temperature_coefficient", "0.01 1/K", "falls"),
        ("nu_4O", "46 mm^2/s", "unknown key 'nu_4O'"),
    ],
)
def test_bad_oil_entries(problem_data, key, value, match):
    problem_data["oil"][key] = value
    with pytest.raises(InputError, match=match) as err:
        problem_from_dict(problem_data, "p.toml")
    assert "[oil]" in str(err.value)


@pytest.mark.parametrize("text", ["70 degC", "70C", "70 C", 70, "343.15 K"])
def test_parse_temperature(text):
    assert parse_temperature(text, "x", parse_quantity) == pytest.approx(C + 70)


def test_simulate_records_the_oil_temperature(problem_file, tmp_path):
    out = tmp_path / "hot"
    res = CliRunner().invoke(
        app,
        [
            "simulate",
            str(problem_file),
            "--command",
            str(OPTIMUM),
            "--oil-temperature",
            "70",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["oil"]["temperature_C"] == pytest.approx(70)
    assert summary["parameters"]["C"] < 20.0  # thinner oil, less viscous friction
    bad = CliRunner().invoke(
        app,
        [
            "simulate",
            str(problem_file),
            "--command",
            str(OPTIMUM),
            "--oil-temperature",
            "900",
            "--out",
            str(tmp_path / "x"),
        ],
    )
    assert bad.exit_code == 2 and "--oil-temperature" in bad.output
    assert not (tmp_path / "x").exists()
