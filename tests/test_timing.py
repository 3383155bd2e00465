"""Engine timing, cam law, time-area and the flow-limited ceiling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camless.physics.timing import (
    cam_lift,
    cam_time_area,
    ceiling_lift,
    ceiling_time_area,
    crank_angle,
    curtain_area,
    deg_per_s,
    max_piston_speed,
    time_area,
    window_time,
)

D_V, Y_MAX = 32e-3, 8e-3


def test_window_time_248_deg_at_3000_rpm():
    assert window_time(248.0, 3000.0) == pytest.approx(13.78e-3, abs=5e-6)
    assert window_time(248.0, 6000.0) == pytest.approx(6.89e-3, abs=5e-6)
    T = window_time(248.0, 3000.0)
    assert crank_angle(T, 3000.0) == pytest.approx(248.0)  # inverse of each other


def test_crank_speed_is_360_deg_per_revolution():
    assert deg_per_s(3000.0) == 18000.0  # 50 rev/s
    assert window_time(720.0, 3000.0) == pytest.approx(0.04)  # one engine cycle, two revolutions
    np.testing.assert_allclose(crank_angle(np.array([0.0, 1e-3]), 6000.0), [0.0, 36.0])


def test_cam_lift_shape():
    T = window_time(248.0, 3000.0)
    t = np.linspace(-T, 2 * T, 3001)
    y = cam_lift(t, T, Y_MAX)
    assert y.max() == pytest.approx(Y_MAX, rel=1e-6)
    assert cam_lift(T / 2, T, Y_MAX) == pytest.approx(Y_MAX)
    assert np.all(y >= 0) and np.all(y[(t < 0) | (t > T)] == 0)


@pytest.mark.parametrize("rpm", [1000.0, 3000.0, 6000.0])
def test_cam_time_area_equals_its_closed_form(rpm):
    T = window_time(248.0, rpm)
    t = np.linspace(0.0, T, 200001)
    numeric = time_area(t, cam_lift(t, T, Y_MAX), D_V)
    closed = math.pi * D_V * Y_MAX * T / 2
    assert numeric == pytest.approx(closed, rel=1e-8)
    assert cam_time_area(T, Y_MAX, D_V) == pytest.approx(closed, rel=1e-12)


def test_time_area_of_constant_lift():
    t = np.linspace(0.0, 0.01, 11)
    assert time_area(t, np.full_like(t, 2e-3), D_V) == pytest.approx(math.pi * D_V * 2e-3 * 0.01)


# --- ceiling -----------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=40),
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=40),
    st.floats(0.5, 6.0),
    st.sampled_from([1000.0, 3000.0, 6000.0, 9000.0]),
)
def test_ceiling_bounds_any_speed_limited_lift(up, down, v_max, rpm):
    """Any lift with |dy/dt| <= v_max, 0 <= y <= y_max, y(0) = y(T) = 0 lies under the ceiling."""
    T = window_time(248.0, rpm)
    t = np.linspace(0.0, T, 4001)

    def path(fr):  # a piecewise-linear path from 0 with slopes in [-v_max, v_max]
        knots = np.linspace(0.0, T, len(fr) + 1)
        y_k = np.concatenate([[0.0], np.cumsum(np.array(fr) * v_max * np.diff(knots))])
        return np.interp(t, knots, y_k)

    y = np.clip(np.minimum(path(up), path(down)[::-1]), 0.0, Y_MAX)
    assert np.max(np.abs(np.diff(y) / np.diff(t))) <= v_max * (1 + 1e-9)
    ceil = ceiling_lift(t, T, Y_MAX, v_max)
    assert np.all(y <= ceil + 1e-12)
    assert time_area(t, y, D_V) <= ceiling_time_area(T, Y_MAX, D_V, v_max) * (1 + 1e-9)


@pytest.mark.parametrize("v_max", [0.5, 1.0, 2.72, 10.0])
def test_ceiling_time_area_matches_its_lift(v_max):
    T = window_time(248.0, 3000.0)  # v_max = 0.5, 1.0 m/s: triangle, never reaches y_max
    t = np.linspace(0.0, T, 200001)
    y = ceiling_lift(t, T, Y_MAX, v_max)
    assert np.max(np.abs(np.diff(y) / np.diff(t))) <= v_max * (1 + 1e-6)
    assert ceiling_time_area(T, Y_MAX, D_V, v_max) == pytest.approx(time_area(t, y, D_V), rel=1e-6)


def test_ceiling_lies_above_the_cam_when_the_valve_can_outrun_it(problem):
    d, sc = problem.drive, problem.scenario
    T = window_time(sc.window_deg, sc.rpm)
    v_max = max_piston_speed(d, sc.p_0)
    assert v_max > math.pi * d["y_max"] / T  # the cam's peak speed
    t = np.linspace(0.0, T, 20001)
    assert np.all(ceiling_lift(t, T, d["y_max"], v_max) >= cam_lift(t, T, d["y_max"]) - 1e-15)
    ratio = ceiling_time_area(T, d["y_max"], d["d_v"], v_max) / cam_time_area(
        T, d["y_max"], d["d_v"]
    )
    assert 1.0 < ratio < 2.0  # the rectangle (instant lift) is exactly 2


def test_max_piston_speed_grows_with_the_root_of_the_drop(problem):
    d = problem.drive
    v1 = max_piston_speed(d, d["p_min"] + 4e6)
    v2 = max_piston_speed(d, d["p_min"] + 16e6)
    assert v2 == pytest.approx(2 * v1)
    assert max_piston_speed(d, d["p_min"]) == 0.0


# --- port cap ----------------------------------------------------------------------------------
def test_port_cap_limits_the_curtain_area():
    A_port = math.pi * D_V * Y_MAX / 2
    y = np.linspace(0.0, Y_MAX, 101)
    a = curtain_area(y, D_V, A_port)
    assert np.allclose(a, np.minimum(math.pi * D_V * y, A_port))
    assert np.array_equal(curtain_area(y, D_V, 0.0), math.pi * D_V * y)  # 0 = no cap
    smooth = curtain_area(y, D_V, A_port, smooth_eps=1e-7)
    assert np.all(smooth <= a + 1e-15) and np.max(a - smooth) < 1e-7


def test_capped_cam_time_area():
    T = window_time(248.0, 3000.0)
    free = cam_time_area(T, Y_MAX, D_V)
    A_port = math.pi * D_V * Y_MAX / 2  # caps the upper half of the lift
    capped = cam_time_area(T, Y_MAX, D_V, A_port)
    # closed form: the cam is above y_max/2 for the middle half of the window
    expected = 2 * (math.pi * D_V * Y_MAX / 2) * (T / 4 - T / (2 * math.pi)) + A_port * T / 2
    assert capped < free
    assert capped == pytest.approx(expected, rel=1e-6)
    assert cam_time_area(T, Y_MAX, D_V, 2 * math.pi * D_V * Y_MAX) == pytest.approx(free)


def test_capped_ceiling_time_area_closed_form():
    T = window_time(248.0, 3000.0)
    v_max = 2.0
    A_port = 0.3 * math.pi * D_V * Y_MAX
    t_c = A_port / (math.pi * D_V) / v_max  # time to reach the cap
    assert ceiling_time_area(T, Y_MAX, D_V, v_max, A_port) == pytest.approx(
        A_port * (T - t_c), rel=1e-6
    )
    assert ceiling_time_area(T, Y_MAX, D_V, v_max, A_port) < ceiling_time_area(T, Y_MAX, D_V, v_max)
