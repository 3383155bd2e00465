"""Servovalve calibration on the rated-flow bench (70 bar valve drop, no load)."""

from __future__ import annotations

import pytest

from camless.physics.calibration import RATED_DROP, rated_bench, rated_flow, step_response


@pytest.fixture(scope="module")
def step(problem):
    return step_response(problem)


def test_bench_is_70_bar_across_the_valve(problem):
    p0, s = rated_bench(problem)
    assert p0 - problem.drive["p_z"] == pytest.approx(70e5)
    assert RATED_DROP == pytest.approx(7e6)


def test_rated_current_gives_full_stroke_and_rated_flow(problem):
    r = rated_flow(problem)
    assert r["i_A"] == pytest.approx(0.030)
    assert r["x_over_x_max"] == pytest.approx(1.0, rel=5e-3)
    assert r["x_m"] == pytest.approx(problem.drive["x_max"], rel=5e-3)
    assert r["Q_lpm"] == pytest.approx(10.0, rel=5e-3)
    assert r["Q_m3s"] * 6e4 == pytest.approx(r["Q_lpm"])


def test_no_current_gives_no_flow(problem):
    r = rated_flow(problem, i=0.0)
    rated = rated_flow(problem)["Q_m3s"]
    assert abs(r["x_m"]) < 1e-6 * problem.drive["x_max"]
    assert abs(r["Q_m3s"]) < 1e-6 * rated


def test_flow_reverses_with_the_current(problem):
    plus, minus = rated_flow(problem), rated_flow(problem, i=-problem.drive["i_max"])
    assert minus["x_m"] == pytest.approx(-plus["x_m"], rel=1e-6)
    assert minus["Q_m3s"] == pytest.approx(-plus["Q_m3s"], rel=1e-6)  # out of A, same size


def test_flow_grows_with_the_current(problem):
    q = [rated_flow(problem, i=f * problem.drive["i_max"])["Q_m3s"] for f in (0.25, 0.5, 0.75, 1.0)]
    assert all(a < b for a, b in zip(q, q[1:]))
    assert q[1] == pytest.approx(q[3] / 2, rel=0.05)  # nearly linear flow gain


def test_step_response_takes_a_few_milliseconds(step):
    assert 1e-3 < step["t90_s"] < 5e-3
    assert 0 < step["t10_s"] < step["t63_s"] < step["t90_s"]


def test_step_response_is_well_damped(step):
    assert step["overshoot"] < 0.05
    assert 300 < step["armature_hz"] < 2000  # torque-motor class of frequency
    assert step["peak_dp_s_Pa"] > 0
