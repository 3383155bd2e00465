"""The collocation NLP of one mesh: its variables and parameters as named blocks, the Radau
collocation of the smooth drive model, the path and boundary constraints, the objective, the
variable bounds and parameter values of a problem, and the cached Ipopt instances.

Variables (``Transcription.x``): ``Z`` the scaled states and current at every collocation point
(NZ rows, K * (degree + 1) columns, interval starts included), ``U`` the scaled current rate of
each interval, and on dwell meshes ``phases``, the shares of the window that the opening and the
closing stroke take (the buffer phase lasts the rest).

Parameters (``Transcription.p``): the drive (PARAM_NAMES), the window and the held phases'
durations, the smoothing widths, the objective's regularisation weight, the force scale, the
landing limits, the gas pressure at every collocation point and, on graded or dwell meshes, the
interval lengths that are not fixed by the mesh; with an energy limit or weight (``[ocp]
max_energy``, ``energy_weight``) the limit [J] and the weight.

The supply energy per event is the Radau quadrature of the model's supply power p_0 Q_S (aux
``P_S``) over the whole horizon, the span the exact simulation integrates too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from camless.optimisation.layout import Layout
from camless.optimisation.mesh import (
    TAU_STROKE,
    Mesh,
    dwell_grading,
    hydraulic_period,
    stroke_zone,
)
from camless.physics import model
from camless.physics.model import AUX_NAMES, IX, NX, PARAM_NAMES, STATE_NAMES
from camless.physics.timing import crank_angle, curtain_area, window_time
from camless.problem.parameters import Problem

NZ = NX + 1  # drive states + current
IZ_I = NX
HELD_ROWS = [k for k in range(NZ) if k not in (IX["y"], IX["v"])]
N_EPS = 4  # smoothing widths eps_v, eps_xd, eps_p, eps_x
# scale of each state (SI value = scale * NLP variable); x and y scale by x_max and y_max, the
# current by i_max
STATE_SCALE = {"phi": 1e-3, "omega": 10.0, "x_dot": 0.1, "p_A": 1e6, "p_B": 1e6, "v": 1.0}
FREE_BOUND = 1e3  # bound of the scaled variables that have no physical one (all are O(1))
PORT_CAP_SMOOTHING = 1e-2  # width of the smooth port cap of the flow area [A_port]
BUFFER_PUSH = 1.0  # force pressing the valve on the buffer [F_t] (but its last two intervals)
BUFFER_LEAVE_CAP = 2.0  # largest closing force at the leaving point [F_t]
BUFFER_SPOOL = 0.05  # spool opening towards A [x_max] on the buffer (but its last two intervals)
BUFFER_SPOOL_MAX = 0.95  # largest spool opening [x_max] on the buffer
BUFFER_APPROACH = 0.5  # arrival on the buffer no faster than this share of the envelope's speed
# objective bonus per share of the window spent on the buffer: a tie-breaker between resting on
# the buffer and hovering micrometres below it (equal time-area), which the exact run cannot do
DWELL_REWARD = 0.1
# [ocp] feedback_margin: the braking phases are the flight intervals within BRAKE_PERIODS
# hydraulic periods before the buffer arrival and before the seating; the 3000 rpm optimum's
# braking (from the current's reversal to the landing) lasts about 1.2 ms, 2 periods
BRAKE_PERIODS = 2.0
SEAT_APPROACH = 0.3  # the NLP seats with v(T) in [-margin, -SEAT_APPROACH * margin] * v_seat_max
# objective gradient per variable ~ 1 / intervals: on meshes finer than this, Ipopt's objective
# is scaled by intervals / OBJ_REF_INTERVALS so that its tolerances mean the same as on the
# default mesh (unscaled, fine meshes stop at 'acceptable' points far from the optimum)
OBJ_REF_INTERVALS = 60
IPOPT_OPTS = {
    "linear_solver": "mumps",
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-7,
    "acceptable_tol": 1e-4,
    "acceptable_iter": 10,
    "mu_strategy": "adaptive",
    "nlp_scaling_method": "none",
    "mumps_pivtol": 1e-4,
    # Ipopt may raise the pivot tolerance when a solve looks inaccurate, by default up to 0.1:
    # MUMPS then delays pivots into ever larger fronts (docs/optimisation.md, "Solving")
    "mumps_pivtolmax": 1e-4,
}


def radau_basis(degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(tau, C, D, B) of Radau collocation: the points tau = 0, tau_1..tau_d (tau_d = 1), the
    derivative matrix C ((d+1) x d: dz/dtau at tau_1..tau_d = Z C for the d + 1 point values Z),
    the end-point weights D (z(1) = Z D) and the quadrature weights B (d)."""
    roots = ca.collocation_points(degree, "radau")
    C, D, B = ca.collocation_coeff(roots)
    return (np.array([0.0, *roots]), np.array(C), np.array(D).ravel(), np.array(B).ravel())


def state_scales(x_max, y_max, i_max) -> list:
    """Scale of each of the NZ variables (SI value = scale * NLP variable), numeric or symbolic."""
    scale = dict(STATE_SCALE, x=x_max, y=y_max)
    return [scale[n] for n in STATE_NAMES] + [i_max]


def variable_scale(prob: Problem) -> np.ndarray:
    """Scale of each of the NZ variables: SI value = scale * NLP variable."""
    d = prob.drive
    return np.array(state_scales(d["x_max"], d["y_max"], d["i_max"]), dtype=float)


def rate_scale(prob: Problem) -> float:
    """Scale of the current rate u [A/s]: SI value = rate_scale * NLP variable, so that the
    slew limit |u| <= di_dt_max is |u| <= 1 in the NLP."""
    return prob.drive["di_dt_max"]


def variable_layout(mesh: Mesh) -> Layout:
    """The NLP's variables: Z (NZ x points), U (one rate per interval), dwell meshes: phases."""
    blocks = [("Z", (NZ, mesh.n_points)), ("U", mesh.K)]
    return Layout(blocks + [("phases", 2)] if mesh.n_dwell else blocks)


def energy_terms(prob: Problem) -> tuple[bool, bool]:
    """(limit, weight): whether the problem's NLP bounds the supply energy per event and whether
    its objective weighs it (``[ocp] max_energy`` > 0, ``energy_weight`` > 0)."""
    return prob.ocp["max_energy"] > 0, prob.ocp["energy_weight"] > 0


def energy_scale(prob: Problem) -> float:
    """The stroke energy p_0 A y_max [J]: the supply energy of one stroke's oil volume, the scale
    of the energy constraint and of the objective's energy term."""
    return prob.scenario.p_0 * prob.drive["A"] * prob.drive["y_max"]


def parameter_layout(mesh: Mesh, energy: tuple[bool, bool] = (False, False)) -> Layout:
    """The NLP's parameters: drive, window and held phases [s], smoothing widths, regularisation
    weight, force scale [N], landing limits (seat and buffer speed [m/s], envelope deceleration
    [m/s^2], seat force margin), the gas pressure at every collocation point [Pa] and the
    interval lengths that are parameters (graded: the flight's, fractions of the window; dwell:
    the buffer phase's, fractions of it)."""
    blocks = [
        ("drive", len(PARAM_NAMES)),
        ("T", 1),
        ("t_pre", 1),
        ("t_post", 1),
        ("eps", N_EPS),
        ("reg", 1),
        ("F_scale", 1),
        ("v_seat", 1),
        ("v_buffer", 1),
        ("a_env", 1),
        ("f_margin", 1),
        ("p_gas", (1, mesh.K * mesh.degree)),
    ]
    if mesh.n_dwell:
        blocks.append(("dwell_fractions", mesh.n_dwell))
    elif mesh.n_stroke > 0:
        blocks.append(("flight_fractions", mesh.n_flight))
    if energy[0]:
        blocks.append(("E_max", 1))
    if energy[1]:
        blocks.append(("w_E", 1))
    if any(energy):
        blocks.append(("E_scale", 1))
    return Layout(blocks)


def named(par) -> dict:
    """The drive parameter vector ``par`` by name (PARAM_NAMES)."""
    return {n: par[k] for k, n in enumerate(PARAM_NAMES)}


def _interval_function(mf, C: np.ndarray, B: np.ndarray, has_cap: bool) -> ca.Function:
    """One interval: (Zk scaled, rate over i_max [1/s], length [s], gas pressures, drive,
    smoothing widths, scales) -> (collocation residuals, time-area, opening force F_net, supply
    energy [J])."""
    d = C.shape[1]
    Zk, uk, hk = ca.MX.sym("Zk", NZ, d + 1), ca.MX.sym("uk"), ca.MX.sym("hk")
    pc, par = ca.MX.sym("pc", 1, d), ca.MX.sym("par", len(PARAM_NAMES))
    eps, S = ca.MX.sym("eps", N_EPS), ca.MX.sym("S", NZ)
    Xsi = Zk[:, 1:] * ca.repmat(S, 1, d)
    rhs, aux = mf.f.map(d)(
        Xsi[:NX, :], Xsi[IZ_I, :], pc, ca.repmat(par, 1, d), ca.repmat(eps, 1, d)
    )
    dz = ca.mtimes(Zk, ca.DM(C))  # derivative w.r.t. tau at the collocation points
    res = ca.vertcat(dz[:NX, :] - hk * rhs / ca.repmat(S[:NX], 1, d), dz[IZ_I, :] - hk * uk)
    P = named(par)
    y_pts = Xsi[IX["y"], :]
    if has_cap:
        area = curtain_area(
            y_pts, P["d_v"], P["A_port"], smooth_eps=PORT_CAP_SMOOTHING * P["A_port"]
        )
    else:
        area = curtain_area(y_pts, P["d_v"])
    ta_k = hk * ca.mtimes(area, ca.DM(B))
    F_net = aux[AUX_NAMES.index("F_net"), :]
    e_k = hk * ca.mtimes(aux[AUX_NAMES.index("P_S"), :], ca.DM(B))
    return ca.Function("interval", [Zk, uk, hk, pc, par, eps, S], [res, ta_k, F_net, e_k])


@dataclass
class _Symbols:
    """The NLP's symbolic blocks and what every constraint group reads from them."""

    mesh: Mesh
    x: dict  # variable blocks (Layout.views)
    p: dict  # parameter blocks
    P: dict  # drive parameters by name
    S: ca.MX  # variable scales
    h: ca.MX  # interval lengths [s] (1 x K)
    res: ca.MX  # collocation residuals (NZ x K d)
    ta: ca.MX  # time-area of each interval (1 x K)
    F_net: ca.MX  # opening force at every collocation point (1 x K d)
    energy: ca.MX  # supply energy of each interval [J] (1 x K)

    def forces(self, k: int) -> ca.MX:
        """The opening force at the collocation points of interval k."""
        d = self.mesh.degree
        return self.F_net[:, k * d : (k + 1) * d]

    def point(self, k: int, j: int) -> ca.MX:
        """Z at point j (0: the interval start) of interval k."""
        return self.x["Z"][:, k * (self.mesh.degree + 1) + j]


def _flight_fractions(mesh: Mesh, x: dict, p: dict):
    """Flight interval lengths as fractions of the window: parameters on graded meshes, from the
    stroke shares and the buffer phase's grading on dwell meshes, constants on uniform ones."""
    if mesh.n_dwell:
        tau_o, tau_c = x["phases"][0], x["phases"][1]
        return ca.horzcat(
            ca.repmat(tau_o / mesh.n_open, 1, mesh.n_open),
            (1 - tau_o - tau_c) * p["dwell_fractions"].T,
            ca.repmat(tau_c / mesh.n_close, 1, mesh.n_close),
        )
    if mesh.n_stroke > 0:
        return p["flight_fractions"].T
    return ca.DM(np.full(mesh.n_flight, 1.0 / mesh.n_flight)).T


def _symbols(mesh: Mesh, interval: ca.Function, x: dict, p: dict) -> _Symbols:
    """Every interval's residuals, time-area and forces from the variable and parameter blocks."""
    K = mesh.K
    P = named(p["drive"])
    S = ca.vertcat(*state_scales(P["x_max"], P["y_max"], P["i_max"]))
    u_sc = P["di_dt_max"] / P["i_max"]  # NLP rate U -> rate over i_max [1/s]
    fr_pre, fr_post = mesh.held_fractions()
    h = ca.horzcat(
        p["t_pre"] * ca.DM(fr_pre).T,
        p["T"] * _flight_fractions(mesh, x, p),
        p["t_post"] * ca.DM(fr_post).T,
    )
    res, ta, F_net, energy = interval.map(K)(
        x["Z"],
        x["U"].T * u_sc,
        h,
        p["p_gas"],
        ca.repmat(p["drive"], 1, K),
        ca.repmat(p["eps"], 1, K),
        ca.repmat(S, 1, K),
    )
    return _Symbols(mesh, x, p, P, S, h, res, ta, F_net, energy)


class _Constraints:
    """The constraint vector g in groups (kind, size) with its bounds."""

    def __init__(self):
        self.g, self.lbg, self.ubg, self.kinds = [], [], [], []

    def add(self, expr, lo: float, hi: float, kind: str) -> None:
        self.g.append(ca.vec(expr))
        n = expr.numel()
        self.lbg.append(np.full(n, lo))
        self.ubg.append(np.full(n, hi))
        self.kinds.append((kind, n))


def _dynamics(g: _Constraints, s: _Symbols) -> None:
    """Collocation residuals and continuity of every interval. Where the valve is held (on the
    seat, on the buffer) its position and speed are fixed by bounds, not by the dynamics, and
    jump only at contacts (arriving on the buffer is a plastic impact, as on the seat)."""
    m, d = s.mesh, s.mesh.degree
    on_buffer = m.dwell_intervals()
    moving = [k for k in m.flight_intervals() if k not in on_buffer]
    for k in range(m.K):
        blk = s.res[:, k * d : (k + 1) * d]
        g.add(blk if k in moving else blk[HELD_ROWS, :], 0.0, 0.0, "collocation")
        if k + 1 < m.K:
            # the interval's end is its last Radau point (tau_d = 1)
            end, nxt = s.point(k, d), s.point(k + 1, 0)
            rows = list(range(NZ)) if (k in moving and k + 1 in moving) else HELD_ROWS
            g.add(end[rows] - nxt[rows], 0.0, 0.0, "continuity")


def _seat(g: _Constraints, s: _Symbols, mf) -> None:
    """Held on the seat (every pre-lift interval but the last, where the force rises through
    F_t to lift off, and every post-seat interval): opening force <= F_t, after seating <=
    (1 - margin) F_t (the exact run seats a little later than the NLP and must not lift off
    again); lift-off at t = 0: opening force at the first flight point >= F_t."""
    m, p, F_t = s.mesh, s.p, s.P["F_t"]
    held = [k for k in range(m.K) if k not in m.flight_intervals() and k != m.n_pre - 1]
    Fn_pre = ca.horzcat(*[s.forces(k) for k in held if k < m.n_pre])
    Fn_post = ca.horzcat(*[s.forces(k) for k in held if k >= m.n_pre])
    g.add((Fn_pre - F_t) / p["F_scale"], -np.inf, 0.0, "seat_hold_pre")
    g.add((Fn_post - F_t * (1 - p["f_margin"])) / p["F_scale"], -np.inf, 0.0, "seat_hold_post")
    z0 = s.point(m.n_pre, 0)
    _, aux0 = mf.f(
        z0[:NX] * s.S[:NX],
        z0[IZ_I] * s.S[IZ_I],
        p["p_gas"][0, m.n_pre * m.degree],
        p["drive"],
        p["eps"],
    )
    g.add((aux0[AUX_NAMES.index("F_net")] - F_t) / p["F_scale"], 0.0, np.inf, "liftoff")


def _buffer(g: _Constraints, s: _Symbols) -> None:
    """On the buffer: pressed against it with at least BUFFER_PUSH F_t before the last two
    buffer intervals (a hold on balanced pressures, the spool near its centre where the chamber
    pressures follow micrometres of spool travel, is not one the exact run keeps), then the
    closing force below (1 - margin) F_t at every point but the leaving one; there it has
    reached F_t (the exact run's leave condition) and no more than BUFFER_LEAVE_CAP F_t, so that
    the exact force passes F_t inside the last, short, buffer interval and not one earlier."""
    on_buffer, d = s.mesh.dwell_intervals(), s.mesh.degree
    F_t, F_scale = s.P["F_t"], s.p["F_scale"]
    k_last = on_buffer[-1]
    Fn_buf = ca.horzcat(*[s.forces(k) for k in on_buffer[:-2]])
    Fn_end = ca.horzcat(s.forces(k_last - 1), s.forces(k_last)[:, : d - 1])
    Fn_leave = s.forces(k_last)[:, d - 1]
    g.add((Fn_buf - BUFFER_PUSH * F_t) / F_scale, 0.0, np.inf, "buffer_hold")
    g.add((Fn_end + F_t * (1 - s.p["f_margin"])) / F_scale, 0.0, np.inf, "buffer_hold_end")
    g.add((Fn_leave + F_t) / F_scale, -np.inf, 0.0, "buffer_leave")
    g.add((Fn_leave + BUFFER_LEAVE_CAP * F_t) / F_scale, 0.0, np.inf, "buffer_leave_cap")


def _envelopes(g: _Constraints, s: _Symbols) -> None:
    """Landing envelopes at every flight point: |v| <= sqrt(v_lim^2 + 2 a_env * distance)
    towards the seat and the buffer, so that the exact run lands softly even when its timing
    differs slightly from the NLP's."""
    d, p = s.mesh.degree, s.p
    Zf = ca.horzcat(
        *[s.x["Z"][:, k * (d + 1) + 1 : (k + 1) * (d + 1)] for k in s.mesh.flight_intervals()]
    )
    yf = Zf[IX["y"], :] * s.S[IX["y"]]
    vf = Zf[IX["v"], :] * s.S[IX["v"]]
    g.add(vf + ca.sqrt(p["v_seat"] ** 2 + 2 * p["a_env"] * yf), 0.0, np.inf, "seat_envelope")
    g.add(
        ca.sqrt(p["v_buffer"] ** 2 + 2 * p["a_env"] * (s.P["y_max"] - yf)) - vf,
        0.0,
        np.inf,
        "buffer_envelope",
    )


def _energy(g: _Constraints, s: _Symbols) -> None:
    """The supply energy per event at most E_max (scaled by the stroke energy)."""
    E = ca.sum2(s.energy)
    g.add((s.p["E_max"] - E) / s.p["E_scale"], 0.0, np.inf, "energy_limit")


def _objective(s: _Symbols) -> tuple[ca.MX, ca.MX]:
    """(time-area [m^2 s], objective): minus TA over the rectangle pi d_v y_max T, plus the
    current-rate regularisation, minus DWELL_REWARD per share of the window on the buffer;
    with an energy weight w_E, plus w_E times the supply energy over the stroke energy."""
    p, U = s.p, s.x["U"].T  # U = di/dt / di_dt_max
    ta = ca.sum2(s.ta[:, list(s.mesh.flight_intervals())])
    ta_rect = np.pi * s.P["d_v"] * s.P["y_max"] * p["T"]
    reg_term = p["reg"] * ca.sum2(U**2 * s.h) / (p["t_pre"] + p["T"] + p["t_post"])
    obj = -ta / ta_rect + reg_term
    if s.mesh.n_dwell:
        obj = obj - DWELL_REWARD * (1 - s.x["phases"][0] - s.x["phases"][1])
    if "w_E" in s.p:
        obj = obj + s.p["w_E"] * ca.sum2(s.energy) / s.p["E_scale"]
    return ta, obj


class Transcription:
    """The collocation NLP of one mesh: variables, constraints, Ipopt solver, (un)packing."""

    def __init__(
        self, mesh: Mesh, flow_force: str, has_cap: bool, energy: tuple[bool, bool] = (False, False)
    ):
        self.mesh, self.energy = mesh, energy
        self.tau, self.C, self.D, self.B = radau_basis(mesh.degree)
        self.x, self.p = variable_layout(mesh), parameter_layout(mesh, energy)
        mf = model.build("smooth", flow_force)
        w, p = self.x.sym("w"), self.p.sym("p")
        s = _symbols(
            mesh, _interval_function(mf, self.C, self.B, has_cap), self.x.views(w), self.p.views(p)
        )
        g = _Constraints()
        _dynamics(g, s)
        _seat(g, s, mf)
        if mesh.n_dwell:
            _buffer(g, s)
        _envelopes(g, s)
        if energy[0]:
            _energy(g, s)
        ta, obj = _objective(s)
        self.lbg, self.ubg, self.kinds = np.concatenate(g.lbg), np.concatenate(g.ubg), g.kinds
        gg = ca.vertcat(*g.g)
        self.n_w, self.n_p, self.n_g = self.x.size, self.p.size, gg.numel()
        self._ta_fun = ca.Function("ta", [w, p], [ta])
        self._energy_fun = ca.Function("energy", [w, p], [ca.sum2(s.energy)])
        self.nlp = {"x": w, "p": p, "f": obj, "g": gg}
        self._solvers: dict = {}  # Ipopt instance per option set
        self._nlp_fun = None  # the NLP as one SX function (nlp_function)
        self._nlp_sx = None  # the NLP expanded to SX (built with the first instance)
        self._nlp_calls = None  # the same as calls of SX functions (the other instances)
        self._derivatives: dict = {}  # derivative functions shared by the instances
        self._scenario_derivatives: dict = {}  # for the multi-scenario NLP (built on demand)
        self.build_s = 0.0  # time spent building Ipopt instances [s]

    # -------------------------------------------------------------------------------------------
    def solver(self, max_iter: int, extra: dict | None = None, polish: bool = False):
        """The Ipopt instance for these options, built once per option set and cached. The NLP
        is expanded to SX once; its derivative functions (gradient, constraint Jacobian, Hessian
        of the Lagrangian) are generated by the first instance and shared by the others.
        The objective is scaled by intervals / OBJ_REF_INTERVALS on finer meshes, except for a
        ``polish`` (see ocp.solve)."""
        scale = 1.0 if polish else max(1.0, self.mesh.n_flight / OBJ_REF_INTERVALS)
        opts = dict(IPOPT_OPTS, max_iter=max_iter, obj_scaling_factor=scale)
        opts.update(extra or {})
        key = tuple(sorted(opts.items()))
        if key not in self._solvers:
            t0 = time.perf_counter()
            if self._nlp_sx is None:
                xs, ps = ca.SX.sym("x", self.n_w), ca.SX.sym("p", self.n_p)
                f, g = self.nlp_function()(xs, ps)
                self._nlp_sx = {"x": xs, "p": ps, "f": f, "g": g}
            nopts = {"print_time": False, "calc_lam_p": False, "ipopt": opts}
            nopts.update(self._derivatives)
            s = ca.nlpsol("camless", "ipopt", self._oracle(), nopts)
            if not self._derivatives:
                self._derivatives = {
                    "grad_f": s.get_function("nlp_grad_f"),
                    "jac_g": s.get_function("nlp_jac_g"),
                    "hess_lag": s.get_function("nlp_hess_l"),
                }
            self._solvers[key] = s
            self.build_s += time.perf_counter() - t0
            _INSTANCE_BUILD_S[0] += time.perf_counter() - t0
        return self._solvers[key]

    def scenario_derivatives(self) -> dict:
        """The NLP's derivative functions for the multi-scenario NLP
        (camless.optimisation.scenarios), SX functions generated once from the expanded NLP:
        ``grad_f`` (x, p) -> (f, grad f), ``jac_g`` (x, p) -> (g, dg/dx), ``hess_lag``
        (x, p, lam_f, lam_g) -> triu of the Hessian of lam_f f + lam_g' g and ``hess_g``
        (x, p, lam_g) -> triu of the Hessian of lam_g' g alone, for a scenario without a share
        of the objective: its objective's second derivatives are then not evaluated at all
        (hess_lag at lam_f = 0 would still evaluate them, and 0 times a non-finite value is
        NaN)."""
        if not self._scenario_derivatives:
            x, p = ca.SX.sym("x", self.n_w), ca.SX.sym("p", self.n_p)
            f, g = self.nlp_function()(x, p)
            lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", self.n_g)
            hess = lambda L: ca.triu(ca.hessian(L, x)[0])  # noqa: E731
            self._scenario_derivatives = {
                "grad_f": ca.Function("grad_f", [x, p], [f, ca.gradient(f, x)]),
                "jac_g": ca.Function("jac_g", [x, p], [g, ca.jacobian(g, x)]),
                "hess_lag": ca.Function(
                    "hess_lag", [x, p, lam_f, lam_g], [hess(lam_f * f + ca.dot(lam_g, g))]
                ),
                "hess_g": ca.Function("hess_g", [x, p, lam_g], [hess(ca.dot(lam_g, g))]),
            }
        return self._scenario_derivatives

    def nlp_function(self) -> ca.Function:
        """(objective, constraints) of (variables, parameters), expanded to SX; built once. The
        multi-scenario NLP (camless.optimisation.scenarios) calls it once per scenario."""
        if self._nlp_fun is None:
            self._nlp_fun = ca.Function(
                "nlp", [self.nlp["x"], self.nlp["p"]], [self.nlp["f"], self.nlp["g"]]
            ).expand()
        return self._nlp_fun

    def _oracle(self) -> dict:
        """The NLP for an Ipopt instance: the SX expressions for the first instance (its
        derivative functions are generated from them), then calls of SX functions of the
        objective and the constraints, one each, in an MX graph: an instance built on that
        skips CasADi's re-initialisation of the whole SX graph (0.2 s a build; docs, section 6)."""
        if not self._derivatives:
            return self._nlp_sx
        if self._nlp_calls is None:
            nx = self._nlp_sx
            Ff = ca.Function("nlp_f", [nx["x"], nx["p"]], [nx["f"]])
            Fg = ca.Function("nlp_g", [nx["x"], nx["p"]], [nx["g"]])
            xm, pm = ca.MX.sym("x", self.n_w), ca.MX.sym("p", self.n_p)
            self._nlp_calls = {"x": xm, "p": pm, "f": Ff(xm, pm), "g": Fg(xm, pm)}
        return self._nlp_calls

    def times(self, prob: Problem, phases=None, ratio: float | None = None) -> np.ndarray:
        """Time [s] of every variable column (K*(d+1)), interval starts included. Dwell
        meshes: ``phases`` = (tau_open, tau_close), the strokes' shares of the window, and the
        buffer phase's grading ``ratio`` (default: dwell_grading of ``phases``)."""
        m, sc = self.mesh, prob.scenario
        T, t_pre, t_post = window_time(sc.window_deg, sc.rpm), sc.t_pre, sc.t_post
        starts, hs = [], []
        pre, fl, post = m.fractions(T, stroke_zone(prob))
        if m.n_dwell:
            fl = m.phase_fractions(
                *phases, dwell_grading(prob, m, phases) if ratio is None else ratio
            )
        for fr, dur, t0 in zip((pre, fl, post), (t_pre, T, t_post), (-t_pre, 0.0, T)):
            edges = t0 + dur * np.concatenate([[0.0], np.cumsum(fr)])
            starts.extend(edges[:-1])
            hs.extend(np.diff(edges))
        return np.concatenate([s + h * self.tau for s, h in zip(starts, hs)])

    def unpack(self, w: np.ndarray, S: np.ndarray, u_scale: float) -> tuple[np.ndarray, np.ndarray]:
        """(Z in SI as (K*(d+1), NZ), U in A/s as (K,)); ``u_scale``: rate_scale(prob)."""
        return self.x.get(w, "Z").T * S, self.x.get(w, "U") * u_scale

    def time_area(self, w: np.ndarray, p: np.ndarray) -> float:
        """The NLP's time-area [m^2 s] at variables ``w`` and parameters ``p``."""
        return float(self._ta_fun(w, p))

    def supply_energy(self, w: np.ndarray, p: np.ndarray) -> float:
        """The NLP's supply energy per event [J] at variables ``w`` and parameters ``p``."""
        return float(self._energy_fun(w, p))

    def phases(self, w: np.ndarray):
        """(tau_open, tau_close) of a dwell mesh's variable vector ``w``; None otherwise."""
        if "phases" not in self.x:
            return None
        tau_open, tau_close = self.x.get(w, "phases")
        return float(tau_open), float(tau_close)

    def pack(self, Z: np.ndarray, U: np.ndarray, phases=None) -> np.ndarray:
        """The variable vector of the scaled Z ((K*(d+1), NZ)), U (K) and, on dwell meshes,
        the stroke shares ``phases``."""
        blocks = dict(Z=Z.T, U=U)
        if "phases" in self.x:
            blocks["phases"] = phases
        return self.x.pack(**blocks)


_INSTANCE_BUILD_S = [0.0]  # all Ipopt instance builds of this process [s]


def instance_build_seconds() -> float:
    """Wall time this process has spent building Ipopt instances [s] (one-time costs, part of
    the first solve with each option set: a benchmark reports them apart)."""
    return _INSTANCE_BUILD_S[0]


@lru_cache(maxsize=8)
def transcription(
    mesh: Mesh, flow_force: str, has_cap: bool, energy: tuple[bool, bool] = (False, False)
) -> Transcription:
    """The cached transcription of a mesh (built once per process); ``energy``: (limit,
    weight) of the supply energy (energy_terms)."""
    return Transcription(mesh, flow_force, has_cap, energy)


def transcription_of(prob: Problem, mesh: Mesh) -> Transcription:
    """The cached transcription of ``mesh`` for the problem's model variant and energy terms."""
    return transcription(mesh, prob.flow_force, prob.drive["A_port"] > 0, energy_terms(prob))


def parameters(tr: Transcription, prob: Problem, eps: np.ndarray, phases=None) -> np.ndarray:
    """NLP parameter vector at smoothing widths ``eps``; dwell meshes: the gas pressure at the
    collocation times of the stroke shares ``phases`` (see Transcription.times)."""
    sc, m, o = prob.scenario, tr.mesh, prob.ocp
    T = window_time(sc.window_deg, sc.rpm)
    tc = tr.times(prob, phases).reshape(m.K, m.degree + 1)[:, 1:].ravel()
    margin = o["landing_margin"]
    blocks = dict(
        drive=model.param_vector(prob),
        T=T,
        t_pre=sc.t_pre,
        t_post=sc.t_post,
        eps=eps,
        reg=o["reg_weight"],
        F_scale=prob.drive["A"] * sc.p_0,
        v_seat=margin * sc.v_seat_max,
        v_buffer=margin * sc.v_buffer_max,
        a_env=o["landing_decel"],
        f_margin=o["seat_force_margin"],
        p_gas=sc.gas(crank_angle(np.clip(tc, 0.0, None), sc.rpm)),
    )
    if "dwell_fractions" in tr.p:
        blocks["dwell_fractions"] = m.dwell_fractions(dwell_grading(prob, m, phases))
    if "flight_fractions" in tr.p:
        blocks["flight_fractions"] = m.fractions(T, stroke_zone(prob))[1]
    if "E_max" in tr.p:
        blocks["E_max"] = o["max_energy"]
    if "w_E" in tr.p:
        blocks["w_E"] = o["energy_weight"]
    if "E_scale" in tr.p:
        blocks["E_scale"] = energy_scale(prob)
    return tr.p.pack(**blocks)


def _state_bounds(m: Mesh, prob: Problem, s_hold: np.ndarray):
    """(lo, hi) of the scaled Z as (K*(d+1), NZ): the physical limits, the valve on the seat
    outside the flight, lift-off from rest, a soft seating, the holding state at both ends."""
    d, sc = prob.drive, prob.scenario
    S = variable_scale(prob)
    lo, hi = np.full((m.n_points, NZ), -FREE_BOUND), np.full((m.n_points, NZ), FREE_BOUND)
    lo[:, IX["x"]], hi[:, IX["x"]] = -1.0, 1.0
    for k in (IX["p_A"], IX["p_B"]):
        lo[:, k], hi[:, k] = d["p_min"] / S[k], d["p_max"] / S[k]
    lo[:, IZ_I], hi[:, IZ_I] = -1.0, 1.0
    f0, f1 = m.flight_start, m.flight_end
    lo[:, IX["y"]] = hi[:, IX["y"]] = lo[:, IX["v"]] = hi[:, IX["v"]] = 0.0
    lo[f0 : f1 + 1, IX["y"]], hi[f0 : f1 + 1, IX["y"]] = 0.0, 1.0
    lo[f0 : f1 + 1, IX["v"]], hi[f0 : f1 + 1, IX["v"]] = -FREE_BOUND, FREE_BOUND
    # flight start: on the seat at rest; flight end: on the seat, soft landing
    lo[f0, IX["y"]] = hi[f0, IX["y"]] = lo[f0, IX["v"]] = hi[f0, IX["v"]] = 0.0
    lo[f1, IX["y"]] = hi[f1, IX["y"]] = 0.0
    v_land = prob.ocp["landing_margin"] * sc.v_seat_max
    lo[f1, IX["v"]], hi[f1, IX["v"]] = -v_land, -SEAT_APPROACH * v_land
    # initial state: the holding steady state
    lo[0, :NX] = hi[0, :NX] = s_hold / S[:NX]
    lo[0, IZ_I] = hi[0, IZ_I] = sc.i_hold / d["i_max"]
    # after seating the current pulls shut (i <= 0) and the table ends in the holding state
    # (current i_hold, spool on the B-to-supply side), so a controller that keeps the last value
    # holds the valve shut
    hi[f1 + 1 :, IZ_I] = 0.0
    lo[-1, IZ_I] = hi[-1, IZ_I] = sc.i_hold / d["i_max"]
    hi[-1, IX["x"]] = 0.0
    return lo, hi


def _buffer_bounds(lo: np.ndarray, hi: np.ndarray, m: Mesh, prob: Problem) -> None:
    """On the buffer: y = y_max, v = 0; the opening stroke ends on the buffer (a plastic
    arrival no faster than BUFFER_APPROACH of the envelope's buffer speed), the closing stroke
    starts there at rest. Before the last two buffer intervals the spool stays open towards A
    (BUFFER_SPOOL), so that the chambers sit at supply and return pressure: a hold by the push
    alone lets the spool sit within a micrometre of its centre, where the smoothed flow switch
    (eps_x 2 um) differs from the exact one and the exact valve can leave the buffer early."""
    dg, sc = m.degree, prob.scenario
    k0, k1 = m.dwell_intervals()[0], m.dwell_intervals()[-1]
    rows = slice(k0 * (dg + 1), (k1 + 1) * (dg + 1))
    lo[rows, IX["y"]] = hi[rows, IX["y"]] = 1.0
    lo[rows, IX["v"]] = hi[rows, IX["v"]] = 0.0
    lo[k0 * (dg + 1) : (k1 - 1) * (dg + 1), IX["x"]] = BUFFER_SPOOL
    hi[rows, IX["x"]] = BUFFER_SPOOL_MAX
    arrive, leave = k0 * (dg + 1) - 1, (k1 + 1) * (dg + 1)
    lo[arrive, IX["y"]] = hi[arrive, IX["y"]] = 1.0
    lo[arrive, IX["v"]] = 0.0
    v_arrive = BUFFER_APPROACH * prob.ocp["landing_margin"] * sc.v_buffer_max
    hi[arrive, IX["v"]] = v_arrive / variable_scale(prob)[IX["v"]]
    lo[leave, IX["y"]] = hi[leave, IX["y"]] = 1.0
    lo[leave, IX["v"]] = hi[leave, IX["v"]] = 0.0


def braking_intervals(tr: Transcription, prob: Problem, arrival, phases=None) -> np.ndarray:
    """Indices of the intervals of the braking phases: the flight intervals that reach into the
    BRAKE_PERIODS hydraulic periods before the buffer arrival ``arrival`` [s] (None: no
    arrival) and before the window's end, the seating. Dwell meshes (stroke shares
    ``phases``): the arrival is the buffer phase's start."""
    m = tr.mesh
    t = tr.times(prob, phases).reshape(m.K, m.degree + 1)
    if m.n_dwell:
        arrival = t[m.dwell_intervals()[0], 0]
    t_brake = BRAKE_PERIODS * hydraulic_period(prob)
    ends = [window_time(prob.scenario.window_deg, prob.scenario.rpm)]
    ends += [] if arrival is None else [arrival]
    near = np.zeros(m.K, dtype=bool)
    for end in ends:
        near |= (t[:, -1] > end - t_brake) & (t[:, 0] < end)
    flight = np.zeros(m.K, dtype=bool)
    flight[m.flight_intervals().start : m.flight_intervals().stop] = True
    return np.flatnonzero(near & flight)


def _margin_bounds(lo, hi, lo_u, hi_u, m: Mesh, brake: np.ndarray, margin: float) -> None:
    """|i| <= (1 - margin) i_max and |u| <= (1 - margin) di_dt_max on the intervals ``brake``
    (every collocation point of each, its start included), where the other bounds allow."""
    keep, n1 = 1.0 - margin, m.degree + 1
    for k in brake:
        rows = slice(k * n1, (k + 1) * n1)
        lo[rows, IZ_I] = np.clip(lo[rows, IZ_I], -keep, keep)
        hi[rows, IZ_I] = np.clip(hi[rows, IZ_I], -keep, keep)
    lo_u[brake], hi_u[brake] = -keep, keep


def bounds(tr: Transcription, prob: Problem, s_hold: np.ndarray | None = None, brake=()):
    """(lbx, ubx): the bounds of the NLP's variables for ``prob`` (``s_hold``: the holding
    state, model.hold_state(prob) if not given; ``brake``: the intervals of the braking phases
    that keep ``[ocp] feedback_margin`` of the current and its rate free, braking_intervals)."""
    m = tr.mesh
    lo, hi = _state_bounds(m, prob, model.hold_state(prob) if s_hold is None else s_hold)
    if m.n_dwell:
        _buffer_bounds(lo, hi, m, prob)
    ub_u = prob.drive["di_dt_max"] / rate_scale(prob)  # = 1
    lo_u, hi_u = np.full(m.K, -ub_u), np.full(m.K, ub_u)
    brake = np.asarray(brake, dtype=int)
    if brake.size and prob.ocp["feedback_margin"] > 0:
        _margin_bounds(lo, hi, lo_u, hi_u, m, brake, prob.ocp["feedback_margin"])
    return (
        tr.pack(lo, lo_u, np.full(2, TAU_STROKE[0])),
        tr.pack(hi, hi_u, np.full(2, TAU_STROKE[1])),
    )
