"""Servovalve calibration figures: rated flow at rated current, spool step response.

Both use the exact model of :mod:`camless.physics.model` with the actuator ports held at fixed pressures
(the rated-flow test bench: 70 bar valve drop, no load, i.e. 35 bar across each metering edge).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from camless.errors import SolverError
from camless.physics import model
from camless.physics.model import IX, NX
from camless.problem.parameters import Problem

RATED_DROP = 70e5  # Pa, valve pressure drop of the datasheet's rated flow (35 bar per edge)


def rated_bench(prob: Problem) -> tuple[float, np.ndarray]:
    """Supply pressure [Pa abs] and a state with both ports at mid pressure (no load)."""
    p0 = prob.drive["p_z"] + RATED_DROP
    s = np.zeros(NX)
    s[IX["p_A"]] = s[IX["p_B"]] = prob.drive["p_z"] + RATED_DROP / 2
    return p0, s


def rated_flow(prob: Problem, i: float | None = None) -> dict:
    """Steady spool position [m] and flow [m^3/s] at current i (default i_max) on the bench."""
    d = prob.drive
    i = d["i_max"] if i is None else i
    p0, s = rated_bench(prob)
    s[IX["x"]] = d["x_max"] * i / d["i_max"]
    st = model.steady_state(prob, i, ("phi", "x"), s, p_0=p0)
    par = model.param_vector(prob)
    par[model.PARAM_NAMES.index("p_0")] = p0
    _, aux = model.build("exact", prob.flow_force).f(st, i, 0.0, par, [0, 0])
    q = float(aux[model.AUX_NAMES.index("Q_A")])
    return dict(
        i_A=i,
        x_m=float(st[IX["x"]]),
        x_over_x_max=float(st[IX["x"]] / d["x_max"]),
        Q_m3s=q,
        Q_lpm=q * 6e4,
        phi_rad=float(st[IX["phi"]]),
        dp_s_Pa=float(d["k_phi"] * st[IX["phi"]]),
    )


def step_response(prob: Problem, t_end: float = 15e-3) -> dict:
    """Spool response to a rated-current step from zero on the bench (ports at mid pressure).

    Returns the 10 %, 63 %, 90 % times [s] of the final stroke, the overshoot and the peak
    pilot differential [Pa]. The current is an ideal step (the amplifier slew is separate).
    """
    d = prob.drive
    p0, s0 = rated_bench(prob)
    par = model.param_vector(prob)
    par[model.PARAM_NAMES.index("p_0")] = p0
    f = model.build("exact", prob.flow_force).f
    i = d["i_max"]
    rows = [IX["phi"], IX["omega"], IX["x"], IX["x_dot"]]

    # the spool slides in +x throughout a step from rest (checked below): friction direction +1
    def rhs(t, z):
        s = s0.copy()
        s[rows] = z
        return np.array(f(s, i, 0.0, par, [1.0, 0.0])[0]).ravel()[rows]

    sol = solve_ivp(
        rhs,
        (0, t_end),
        np.zeros(4),
        method="Radau",
        rtol=1e-8,
        atol=[1e-9, 1e-6, 1e-10, 1e-7],
        max_step=2e-5,
        dense_output=True,
    )
    if sol.status < 0:
        raise SolverError(
            f"the spool's step response on the rated-flow bench could not be "
            f"integrated ({sol.message})",
            prob.path,
            "check the servovalve's parameters ([drive] J_z, c_phi, m_s, c_s)",
        )
    t = np.linspace(0, t_end, 30001)
    x = sol.sol(t)[2]
    reverses = bool(np.any(sol.sol(t)[3][1:] < -1e-9))
    x_final = rated_flow(prob)["x_m"]

    def first(frac):
        k = np.flatnonzero(x >= frac * x_final)
        return float(t[k[0]]) if k.size else math.nan

    phi = sol.sol(t)[0]
    J, K = (
        d["J_z"],
        d["k_s"] * d["l_s"] ** 2 + d["chi"] * math.pi * d["d_d"] ** 2 / 4 * d["l_h"] * d["k_phi"],
    )
    return dict(
        t10_s=first(0.1),
        t63_s=first(0.632),
        t90_s=first(0.9),
        overshoot=float(max(x.max() / x_final - 1, 0.0)),
        peak_dp_s_Pa=float(d["k_phi"] * np.max(np.abs(phi))),
        armature_hz=math.sqrt(K / J) / (2 * math.pi),
        spool_reverses=reverses,
    )


def report(prob: Problem, datasheet_flow: float | None = None) -> dict:
    """All calibration figures of a problem's servovalve; with ``datasheet_flow`` [m^3/s] (the
    data sheet's rated flow) also that figure and the model's relative error against it."""
    rep = dict(rated=rated_flow(prob), step=step_response(prob))
    if datasheet_flow is not None:
        rep["datasheet_rated_flow_m3s"] = datasheet_flow
        rep["rated_flow_error"] = rep["rated"]["Q_m3s"] / datasheet_flow - 1
    return rep
