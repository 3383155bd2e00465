"""The drive model, written once as CasADi expressions (paper eqs. 1-7, signs of docs/model.md).

One function, :func:`drive_equations`, states the physics. It takes an *operator set* that decides
how the non-smooth pieces are written:

* :class:`ExactOps`   - true ``sign``, true signed square root, true flow switch at ``x = 0``,
  spool opening saturated at ``x_max``; friction directions come in as mode inputs so that the
  hybrid simulator can handle stick-slip and contacts by events (``simulate.py``).
* :class:`SmoothOps`  - ``tanh`` for ``sign``, ``d*(d^2+eps^2)^(-1/4)`` for the signed root, a
  ``tanh`` blend for the flow switch; the widths are symbolic inputs so one NLP serves a homotopy.

States (SI): ``phi`` [rad], ``omega`` [rad/s], ``x`` [m], ``x_dot`` [m/s], ``p_A``, ``p_B`` [Pa abs],
``y`` [m], ``v`` [m/s]. Inputs: coil current ``i`` [A], cylinder gas pressure ``p_cyl`` [Pa gauge].
Parameters: the vector ``PARAM_NAMES`` (drive parameters and the supply pressure ``p_0``), symbolic,
so that a built function serves every problem file and operating point.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import casadi as ca
import numpy as np

from camless.errors import InputError
from camless.problem.parameters import DRIVE, Problem

STATE_NAMES = ("phi", "omega", "x", "x_dot", "p_A", "p_B", "y", "v")
STATE_UNITS = ("rad", "rad/s", "m", "m/s", "Pa", "Pa", "m", "m/s")
NX = len(STATE_NAMES)
IX = {n: k for k, n in enumerate(STATE_NAMES)}
PARAM_NAMES = tuple(DRIVE) + ("p_0",)
# forces and flows, then the hydraulic power terms of the energy balance (docs/energy.md):
# supply and return port flows, power drawn from supply / given to return, throttling on the
# metering edges, piston work rate, leakage loss, stored compression energy (J, a level, not a
# rate) and the balance's volume-change term P_V (the continuity law with constant E_c)
POWER_NAMES = ("P_S", "P_T", "P_thr", "P_W", "P_leak", "E_st", "P_V")
AUX_NAMES = ("Q_A", "Q_B", "Q_p", "F_net", "F_spool", "dp_s", "F_hd", "Q_S", "Q_T") + POWER_NAMES


def param_vector(prob: Problem) -> np.ndarray:
    """Numeric parameter vector in the order of PARAM_NAMES (SI)."""
    vals = dict(prob.drive, p_0=prob.scenario.p_0)
    return np.array([vals[n] for n in PARAM_NAMES], dtype=float)


class ExactOps:
    """Non-smooth operators; friction directions and nothing else come in as inputs ``w``."""

    n_w = 2  # [s_spool, s_valve]: Coulomb-friction direction (+1, -1, or 0 when stuck)

    def __init__(self, w):
        self.w = w

    def sign_spool(self, xd):
        return self.w[0]

    def sign_valve(self, v):
        return self.w[1]

    @staticmethod
    def ssqrt(d):
        return ca.sign(d) * ca.sqrt(ca.fabs(d))

    @staticmethod
    def if_pos(x, a, b):
        return ca.if_else(x >= 0, a, b)

    @staticmethod
    def abs(x):
        return ca.fabs(x)

    @staticmethod
    def opening(x, x_max):
        return ca.fmin(ca.fmax(x, -x_max), x_max)


class SmoothOps:
    """Smooth stand-ins; inputs ``w`` = [eps_v, eps_xd, eps_p, eps_x] (m/s, m/s, Pa, m)."""

    n_w = 4

    def __init__(self, w):
        self.w = w

    def sign_spool(self, xd):
        return ca.tanh(xd / self.w[1])

    def sign_valve(self, v):
        return ca.tanh(v / self.w[0])

    def ssqrt(self, d):
        return d * (d**2 + self.w[2] ** 2) ** (-0.25)

    def if_pos(self, x, a, b):
        s = 0.5 * (1 + ca.tanh(x / self.w[3]))
        return s * a + (1 - s) * b

    def abs(self, x):
        return ca.sqrt(x**2 + self.w[3] ** 2)

    def opening(self, x, x_max):
        """x itself within +-x_max (where the command's NLP bounds the spool); beyond, the
        saturation approached within eps_x: x_max + eps_x tanh((|x| - x_max) / eps_x), equal
        to x in value, slope and curvature at +-x_max."""
        e = self.w[3]
        over = ca.sign(x) * (x_max + e * ca.tanh((ca.fabs(x) - x_max) / e))
        return ca.if_else(ca.fabs(x) > x_max, over, x)


def drive_equations(s, i, p_cyl, par, ops, flow_force: str = "metering") -> dict:
    """State derivatives and auxiliary quantities of the drive (paper eqs. 1-7).

    ``s``: state vector (SX/MX, SI), ``i``: current [A], ``p_cyl``: gas pressure [Pa gauge],
    ``par``: parameter vector in PARAM_NAMES order, ``ops``: ExactOps or SmoothOps.
    Returns a dict with ``rhs`` (8-vector) and the entries of AUX_NAMES.
    """
    P = {n: par[k] for k, n in enumerate(PARAM_NAMES)}
    phi, omega, x, xd, pA, pB, y, v = (s[k] for k in range(NX))
    pi = np.pi

    # eq. 1: torque motor and flapper; pilot differential linear in the armature angle
    dp_s = P["k_phi"] * phi
    F_s = P["k_s"] * (x + phi * P["l_s"])
    F_h = P["chi"] * pi * P["d_d"] ** 2 / 4 * dp_s
    domega = (P["k_i"] * i - F_s * P["l_s"] - F_h * P["l_h"] - P["c_phi"] * omega) / P["J_z"]

    # eq. 2: spool; steady flow force on the metering edges (or the paper's pilot form)
    A_s = pi * P["d_s"] ** 2 / 4
    xo = ops.opening(x, P["x_max"])
    k_f = 0.72 / ca.sqrt(P["xi"]) * pi * P["d_s"]
    if flow_force == "metering":
        F_hd = k_f * (xo * (P["p_0"] - P["p_z"]) - ops.abs(xo) * (pA - pB))
    elif flow_force == "pilot":
        F_hd = k_f * xo * dp_s
    else:
        raise ValueError(f"unknown flow_force {flow_force!r}")
    F_spool = dp_s * A_s - F_s - F_hd - P["c_s"] * xd  # all but Coulomb friction
    dxd = (F_spool - P["F_ts"] * ops.sign_spool(xd)) / P["m_s"]

    # eqs. 3-5: zero-lap four-edge distributor; x > 0 opens P->A and B->T, x < 0 P->B and A->T.
    # Edge flows in their edge's direction; chamber flows positive into the chamber, the supply
    # flow Q_S out of the supply port, the return flow Q_T into the return port
    # (each edge's orifice law r = ssqrt(dp) once; the chamber flows select it as they always
    # did, so that the NLP's graph does not depend on the energy terms it may not use)
    K_Q = P["c_q"] * ca.sqrt(2 / P["rho"]) * pi * P["d_s"]
    dp_edge = dict(PA=P["p_0"] - pA, AT=pA - P["p_z"], PB=P["p_0"] - pB, BT=pB - P["p_z"])
    r = {k: ops.ssqrt(dp) for k, dp in dp_edge.items()}
    Q_A = K_Q * xo * ops.if_pos(x, r["PA"], r["AT"])
    Q_B = -K_Q * xo * ops.if_pos(x, r["BT"], r["PB"])
    Q_e = dict(
        PA=K_Q * xo * ops.if_pos(x, r["PA"], 0.0),
        BT=K_Q * xo * ops.if_pos(x, r["BT"], 0.0),
        AT=-K_Q * xo * ops.if_pos(x, 0.0, r["AT"]),
        PB=-K_Q * xo * ops.if_pos(x, 0.0, r["PB"]),
    )
    Q_S = Q_e["PA"] + Q_e["PB"]
    Q_T = Q_e["AT"] + Q_e["BT"]

    # eq. 6: chamber continuity with compressibility, leakage and lift-dependent volumes
    Q_p = P["k_v"] * (pA - pB)
    V_A = P["V_A0"] + P["A"] * y
    V_B = P["V_B0"] + P["A"] * (P["y_max"] - y)
    dpA = P["E_c"] / V_A * (Q_A - P["A"] * v - Q_p)
    dpB = P["E_c"] / V_B * (Q_B + P["A"] * v + Q_p)

    # eq. 7: piston and valve; gas pressure on the head holds the valve shut
    F_net = P["A"] * (pA - pB) - P["A_z"] * p_cyl  # opening force, without friction
    dv = (F_net - P["F_t"] * ops.sign_valve(v) - P["C"] * v) / P["m"]

    rhs = ca.vertcat(omega, domega, xd, dxd, dpA, dpB, v, dv)
    gA, gB = pA - P["p_z"], pB - P["p_z"]  # chamber pressures over return
    power = dict(
        P_S=P["p_0"] * Q_S,
        P_T=P["p_z"] * Q_T,
        P_thr=sum(dp_edge[k] * Q_e[k] for k in Q_e),
        P_W=P["A"] * (pA - pB) * v,
        P_leak=Q_p * (pA - pB),
        E_st=(V_A * gA**2 + V_B * gB**2) / (2 * P["E_c"]),
        P_V=P["A"] * v * (gA**2 - gB**2) / (2 * P["E_c"]),
    )
    return dict(
        rhs=rhs,
        Q_A=Q_A,
        Q_B=Q_B,
        Q_p=Q_p,
        F_net=F_net,
        F_spool=F_spool,
        dp_s=dp_s,
        F_hd=F_hd,
        Q_S=Q_S,
        Q_T=Q_T,
        **power,
    )


@dataclass(frozen=True)
class ModelFunctions:
    """Built CasADi functions of one variant: ``f(s, i, p_cyl, par, w) -> (rhs, aux)``."""

    f: ca.Function
    n_w: int


@cache
def build(variant: str, flow_force: str = "metering") -> ModelFunctions:
    """CasADi Function of the 'exact' or 'smooth' model (cached: built once per process)."""
    ops_cls = {"exact": ExactOps, "smooth": SmoothOps}[variant]
    s = ca.SX.sym("s", NX)
    i = ca.SX.sym("i")
    p_cyl = ca.SX.sym("p_cyl")
    par = ca.SX.sym("par", len(PARAM_NAMES))
    w = ca.SX.sym("w", ops_cls.n_w)
    eq = drive_equations(s, i, p_cyl, par, ops_cls(w), flow_force)
    aux = ca.vertcat(*[eq[n] for n in AUX_NAMES])
    f = ca.Function(
        f"drive_{variant}",
        [s, i, p_cyl, par, w],
        [eq["rhs"], aux],
        ["s", "i", "p_cyl", "par", "w"],
        ["rhs", "aux"],
    )
    return ModelFunctions(f, ops_cls.n_w)


def steady_state(
    prob: Problem, i: float, free: tuple[str, ...], state0: np.ndarray, p_0: float | None = None
) -> np.ndarray:
    """Steady state of the exact model (no Coulomb friction) at current ``i`` [A].

    ``free`` names the states solved for (among phi, x, p_A, p_B); the others keep ``state0``.
    Velocities must be zero in ``state0``; ``p_0`` overrides the supply pressure [Pa abs].
    Residuals are the matching rows of rhs, scaled to order one.
    """
    d = prob.drive
    p0 = prob.scenario.p_0 if p_0 is None else p_0
    par = param_vector(prob)
    par[PARAM_NAMES.index("p_0")] = p0
    fx = build("exact", prob.flow_force).f
    unit = {"phi": 1e-3, "x": d["x_max"], "p_A": 1e6, "p_B": 1e6}
    res_row = {"phi": IX["omega"], "x": IX["x_dot"], "p_A": IX["p_A"], "p_B": IX["p_B"]}
    leak = d["k_v"] * p0 + 1e-12
    res_scale = {
        "phi": d["J_z"] / (d["k_i"] * d["i_max"]),
        "x": d["m_s"] / (d["k_s"] * d["x_max"]),
        "p_A": d["V_A0"] / d["E_c"] / leak,
        "p_B": d["V_B0"] / d["E_c"] / leak,
    }
    z = ca.SX.sym("z", len(free))
    st = [ca.SX(float(v)) for v in state0]
    for k, n in enumerate(free):
        st[IX[n]] = z[k] * unit[n]
    rhs, _ = fx(ca.vertcat(*st), i, 0.0, par, ca.DM([0, 0]))
    res = ca.vertcat(*[rhs[res_row[n]] * res_scale[n] for n in free])
    g = ca.Function("g", [z], [res])
    rf = ca.rootfinder(
        "steady", "newton", g, {"abstol": 1e-12, "max_iter": 200, "error_on_fail": False}
    )
    guess = np.array([state0[IX[n]] / unit[n] for n in free])
    zs = np.array(rf(guess)).ravel()
    if not np.all(np.isfinite(zs)) or np.max(np.abs(np.array(g(zs)))) > 1e-6:
        raise InputError(
            f"no steady state of the drive at i = {i * 1e3:g} mA",
            prob.path,
            "check the servovalve parameters and the holding current",
        )
    out = np.array(state0, dtype=float)
    for k, n in enumerate(free):
        out[IX[n]] = zs[k] * unit[n]
    return out


def hold_state(prob: Problem, i_hold: float | None = None) -> np.ndarray:
    """The drive at rest holding the valve on the seat at current ``i_hold`` [A] (negative).

    Chamber A drains to return and B is fed from supply through the slightly opened spool; the
    piston leakage sets the small pressure offsets from p_z and p_0.
    """
    i0 = prob.scenario.i_hold if i_hold is None else i_hold
    d, p0 = prob.drive, prob.scenario.p_0
    s0 = np.zeros(NX)
    s0[IX["x"]] = i0 / d["i_max"] * d["x_max"]
    s0[IX["p_A"]] = d["p_z"] + 0.01 * (p0 - d["p_z"])
    s0[IX["p_B"]] = p0 - 0.01 * (p0 - d["p_z"])
    st = steady_state(prob, i0, ("phi", "x", "p_A", "p_B"), s0)
    lo, hi = d["p_z"] - 1e-6 * p0, p0 * (1 + 1e-6)
    if not (lo <= st[IX["p_A"]] <= hi and lo <= st[IX["p_B"]] <= hi):
        raise InputError(
            f"no physical holding state at i = {i0 * 1e3:g} mA (chamber pressures "
            f"{st[IX['p_A']] / 1e6:.3g} / {st[IX['p_B']] / 1e6:.3g} MPa): with the spool "
            "centred both chambers are shut off",
            prob.path,
            "start the current table at a non-zero current, e.g. the holding current",
        )
    return st
