"""Physics checks of the drive model written once in camless.physics.model (exact and smooth variants)."""

from __future__ import annotations

import numpy as np
import pytest

from camless.physics import model
from camless.physics.model import AUX_NAMES, IX, NX


def _eval(variant, problem, s, i, p_cyl, w):
    f = model.build(variant, problem.flow_force).f
    rhs, aux = f(s, i, p_cyl, model.param_vector(problem), w)
    return np.array(rhs).ravel(), dict(zip(AUX_NAMES, np.array(aux).ravel()))


def _centred(problem, p=3e6, y=0.0):
    """Armature and spool centred and at rest, both chambers at pressure p [Pa], valve at rest."""
    s = np.zeros(NX)
    s[IX["p_A"]] = s[IX["p_B"]] = p
    s[IX["y"]] = y
    return s


@pytest.mark.parametrize("variant, w", [("exact", [0.0, 0.0]), ("smooth", [0.02, 2e-3, 2e4, 2e-6])])
@pytest.mark.parametrize("y_frac", [0.0, 0.5])
def test_zero_current_centred_spool_equal_pressures_is_at_rest(problem, variant, w, y_frac):
    """(a) Zero current, centred spool, p_A = p_B: no flow through either edge, no leakage, no
    motion of armature, spool, pressures or valve (both model variants, seated and mid-stroke)."""
    s = _centred(problem, p=3e6, y=y_frac * problem.drive["y_max"])
    rhs, aux = _eval(variant, problem, s, 0.0, 0.0, w)
    for name in ("Q_A", "Q_B", "Q_p", "F_net", "F_spool", "dp_s", "F_hd"):
        assert aux[name] == pytest.approx(0.0, abs=1e-15), name
    assert np.all(np.abs(rhs) <= 1e-12), dict(zip(model.STATE_NAMES, rhs))


def test_exact_and_smooth_agree_away_from_nonsmooth_points(problem):
    """(e) One model serves both: with tiny smoothing widths the smooth variant reproduces the
    exact one where nothing is non-smooth (spool half open and moving, valve moving at 1 m/s,
    pressures well inside (p_z, p_0), friction directions matching the velocities)."""
    d = problem.drive
    s = np.zeros(NX)
    s[IX["phi"]] = 2e-3
    s[IX["omega"]] = 0.5
    s[IX["x"]] = d["x_max"] / 2
    s[IX["x_dot"]] = 0.05
    s[IX["p_A"]] = 3.5e6
    s[IX["p_B"]] = 1.5e6
    s[IX["y"]] = d["y_max"] / 2
    s[IX["v"]] = 1.0
    i, p_cyl = 0.6 * d["i_max"], 5e3
    rhs_x, aux_x = _eval("exact", problem, s, i, p_cyl, [1.0, 1.0])
    # widths: eps_v [m/s], eps_xd [m/s], eps_p [Pa], eps_x [m] - all far below the state values
    rhs_s, aux_s = _eval("smooth", problem, s, i, p_cyl, [1e-6, 1e-8, 1.0, 1e-12])
    assert np.all(np.abs(rhs_x) > 0)  # every row is exercised
    np.testing.assert_allclose(rhs_s, rhs_x, rtol=1e-6, atol=0)
    for name in AUX_NAMES:
        assert aux_s[name] == pytest.approx(aux_x[name], rel=1e-6), name
    # and the widths matter: the default (coarse) widths do move the result
    rhs_c, _ = _eval("smooth", problem, s, i, p_cyl, [0.5, 0.1, 1e6, 5e-5])
    assert not np.allclose(rhs_c, rhs_x, rtol=1e-6, atol=0)


@pytest.mark.parametrize("over", [1.0, 1.001, 1.3, -1.3])
def test_smooth_opening_saturates_as_the_exact_one(problem, over):
    """(g) Beyond x_max the exact metering opening saturates; the smooth one is x itself up to
    x_max and approaches the saturation within eps_x beyond, so that a spool past x_max (the
    design scenarios but the command's, which the NLP does not hold on x_max) meters as the
    exact model does: flows and flow force within the width of the exact ones, slope and
    curvature continuous at x_max."""
    d = problem.drive
    s = _centred(problem, p=3e6, y=d["y_max"] / 2)
    s[IX["p_A"]], s[IX["p_B"]] = 3.5e6, 1.5e6
    s[IX["x"]] = over * d["x_max"]
    eps_x = 1e-8 * d["x_max"]
    w = [1e-6, 1e-8, 1.0, eps_x]
    _, aux_x = _eval("exact", problem, s, 0.0, 0.0, [1.0, 1.0])
    _, aux_s = _eval("smooth", problem, s, 0.0, 0.0, w)
    for name in ("Q_A", "Q_B", "F_hd"):
        assert aux_s[name] == pytest.approx(aux_x[name], rel=1e-5), name
    # the opening's value and first two derivatives at x_max from both sides
    import casadi as ca

    x = ca.SX.sym("x")
    op = model.SmoothOps(ca.DM([0.0, 0.0, 0.0, 2e-6])).opening(x, 1e-4)
    f = ca.Function("op", [x], [op, ca.jacobian(op, x), ca.hessian(op, x)[0]])
    below, above = (np.array([float(v) for v in f(1e-4 * (1 + k * 1e-12))]) for k in (-1, 1))
    # value [m], slope [1], curvature [1/m] (the tail's scale is 1 / eps_x = 5e5 1/m)
    assert np.all(np.abs(above - below) <= [1e-15, 1e-9, 1e-3]), (above, below)
    assert float(f(1e-3)[0]) == pytest.approx(1e-4 + 2e-6, rel=1e-9)


def test_hold_state_is_a_steady_state(problem):
    """(f) The holding state: every derivative vanishes (scaled to its natural size) except the
    valve's acceleration, which the seat reaction balances (the model has no seat; the simulator
    holds the valve there while the opening force stays below F_t); the spool rests slightly
    open towards B (negative x) and stays stuck."""
    d, sc = problem.drive, problem.scenario
    s = model.hold_state(problem)
    rhs, aux = _eval("exact", problem, s, sc.i_hold, 0.0, [0.0, 0.0])
    scale = np.array(
        [
            1e-3,  # phi' [rad/s] vs omega ~ 1e-3 rad/s
            d["k_i"] * d["i_max"] / d["J_z"],  # omega' vs full torque / inertia
            d["x_max"],  # x' [m/s]
            d["k_s"] * d["x_max"] / d["m_s"],  # x_dot' vs full spring force / mass
            d["E_c"] / d["V_A0"] * d["k_v"] * sc.p_0,  # p_A' vs the leakage-flow pressure rate
            d["E_c"] / d["V_B0"] * d["k_v"] * sc.p_0,  # p_B'
            d["y_max"],  # y'
        ]
    )
    free = slice(0, IX["v"])  # all rows but v'
    assert np.all(np.abs(rhs[free]) / scale < 1e-8), dict(zip(model.STATE_NAMES, rhs[free] / scale))
    assert rhs[IX["v"]] == pytest.approx(aux["F_net"] / d["m"], rel=1e-12)  # no friction at rest
    # the flows balance: supply into B feeds the leak B -> A, which drains from A to return
    assert aux["Q_A"] == pytest.approx(aux["Q_p"], rel=1e-8)
    assert aux["Q_B"] == pytest.approx(-aux["Q_p"], rel=1e-8)
    assert aux["Q_p"] < 0  # leakage runs from B (near supply) to A (near return)
    assert -d["x_max"] < s[IX["x"]] < 0
    assert d["p_z"] < s[IX["p_A"]] < s[IX["p_B"]] < sc.p_0
    assert aux["F_net"] < -d["F_t"]  # pressed onto the seat
    assert abs(aux["F_spool"]) <= d["F_ts"]  # the spool stays stuck
