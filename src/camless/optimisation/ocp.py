"""Optimal coil current by direct collocation of the smooth drive model (CasADi + Ipopt/MUMPS).

Horizon, with lift-off at t = 0 and seating at t = T (the window):

    pre-lift  [-t_pre, 0]   valve held on the seat, opening force <= stiction F_t
    flight    [0, T]        0 <= y <= y_max, lift-off force >= F_t at t = 0, y(T) = 0,
                            -v_seat_max <= v(T) <= 0, soft approach to the buffer
    post-seat [T, T+t_post] valve held on the seat again, opening force <= F_t

Decision: the coil current i (a state, linear in time on each interval) and its rate
u = di/dt (piecewise constant, |u| <= di_dt_max), |i| <= i_max. States on a Radau collocation grid,
every variable scaled to order one (mrad, x_max, MPa, y_max, m/s, i_max; time in s with O(1)
residuals). Objective: maximise TA / TA_rect minus a small current-rate regularisation.

One transcription (the NLP function and Ipopt instance) is built per mesh and model variant and
cached: operating point, parameters and smoothing widths are NLP parameters, so speed sweeps,
pressure searches and the smoothing homotopy reuse it and warm-start from each other.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from camless.physics import model
from camless.simulation.current import CurrentTable
from camless.errors import InfeasibleError, SolverError
from camless.physics.model import IX, NX, PARAM_NAMES
from camless.problem.parameters import Problem
from camless.physics.timing import (cam_time_area, ceiling_time_area, curtain_area, max_piston_speed,
                     window_time)

NZ = NX + 1  # drive states + current
IZ_I = NX
HELD_ROWS = [k for k in range(NZ) if k not in (IX["y"], IX["v"])]
PRE_GRADING = 0.7
# dwell meshes: share of the flight intervals resting on the buffer, grading of the buffer
# phase, bounds of each stroke's share of the window
DWELL_SHARE = 0.2
DWELL_END_PERIODS = 0.5
BUFFER_PUSH = 1.0
BUFFER_SPOOL = 0.05  # spool opening towards A [x_max] on the buffer (but its last two intervals)
BUFFER_SPOOL_MAX = 0.95  # largest spool opening [x_max] on the buffer
BUFFER_APPROACH = 0.5  # arrival on the buffer no faster than this share of the envelope's speed
# objective bonus per share of the window spent on the buffer: a tie-breaker between resting on
# the buffer and hovering micrometres below it (equal time-area), which the exact run cannot do
DWELL_REWARD = 0.1
TAU_STROKE = (0.02, 0.49)
REFINE_PER_PERIOD = 6  # flight intervals per hydraulic period on the refined mesh
IPOPT_OPTS = {"linear_solver": "mumps", "print_level": 0, "sb": "yes", "tol": 1e-7,
              "acceptable_tol": 1e-4, "acceptable_iter": 10, "mu_strategy": "adaptive",
              "nlp_scaling_method": "none", "mumps_pivtol": 1e-4}
WARM_OPTS = {"warm_start_init_point": "yes", "mu_init": 1e-4, "warm_start_bound_push": 1e-6,
             "warm_start_mult_bound_push": 1e-6}
# a solve from a nearby solution without its multipliers (the uniform mesh's coarse-to-fine
# step of a cold start, a neighbour's optimum on either mesh): Ipopt's adaptive barrier keeps
# its free mode. With the default globalization (kkt-error) it fell back to the monotone mode
# ~12 iterations in, next to the optimum, reset mu from 1e-9 to 3e-4 and wandered for ~35
# iterations (3000 rpm / 6 MPa: 59 -> 27 iterations; docs/optimisation.md, section 6). Not
# for every solve: as Ipopt's default it made the 150-interval polish at 1000 rpm / 10 MPa
# fail (5053 iterations) and several cold and buffer-phase solves longer.
NEAR_OPTS = {"adaptive_mu_globalization": "never-monotone-mode"}
# warm start from the same operating point at a coarser smoothing level (the homotopy): the
# solution moves little, so start closer to the boundary (half the iterations of WARM_OPTS)
HOMOTOPY_OPTS = {"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-8,
                 "warm_start_mult_bound_push": 1e-8}
# objective gradient per variable ~ 1 / intervals: on meshes finer than this, Ipopt's objective
# is scaled by intervals / OBJ_REF_INTERVALS so that its tolerances mean the same as on the
# default mesh (unscaled, 400 intervals stopped at 'acceptable' points far from the optimum)
OBJ_REF_INTERVALS = 60
SEAT_APPROACH = 0.3  # the NLP seats with v(T) in [-margin, -SEAT_APPROACH * margin] * v_seat_max
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
RETRYABLE = ("Maximum_Iterations_Exceeded", "Restoration_Failed", "Error_In_Step_Computation",
             "Invalid_Number_Detected", "Maximum_CpuTime_Exceeded", "Search_Direction_Becomes_Too_Small",
             "Not_Enough_Degrees_Of_Freedom")


@dataclass(frozen=True)
class Mesh:
    """Interval counts of the three phases, the collocation degree, and the share of the flight
    intervals that the stroke zones get (0: a uniform flight mesh)."""

    n_pre: int
    n_flight: int
    n_post: int
    degree: int
    stroke_share: float = 0.0
    n_dwell: int = 0  # flight intervals resting on the buffer (0: no buffer phase)

    @property
    def n_open(self) -> int:
        """Flight intervals of the opening stroke (before the buffer phase; dwell meshes)."""
        return (self.n_flight - self.n_dwell) // 2

    @property
    def n_close(self) -> int:
        """Flight intervals of the closing stroke (after the buffer phase; dwell meshes)."""
        return self.n_flight - self.n_dwell - self.n_open

    def dwell_intervals(self) -> range:
        """Indices (over all K intervals) of the intervals resting on the buffer."""
        k0 = self.n_pre + self.n_open
        return range(k0, k0 + self.n_dwell)

    def dwell_fractions(self, ratio: float) -> np.ndarray:
        """Interval lengths of the buffer phase as fractions of it: growing geometrically by
        ``ratio`` (>= 1) from both ends, where the valve arrives and where the pressures reverse
        to pull it off the buffer, towards the middle."""
        k = np.arange(self.n_dwell)
        g = float(ratio) ** np.minimum(k, self.n_dwell - 1 - k).astype(float)
        return g / g.sum()

    def dwell_ratio(self, t_dwell: float, h_end: float) -> float:
        """The grading ratio of dwell_fractions that makes the end intervals of a buffer phase
        of ``t_dwell`` [s] about ``h_end`` [s] long (1: uniform, where they would be longer)."""
        if t_dwell <= self.n_dwell * h_end:
            return 1.0
        lo, hi = 1.0, 10.0
        for _ in range(60):
            r = 0.5 * (lo + hi)
            if t_dwell * self.dwell_fractions(r)[0] > h_end:
                lo = r
            else:
                hi = r
        return 0.5 * (lo + hi)

    @property
    def K(self) -> int:
        return self.n_pre + self.n_flight + self.n_post

    @property
    def n_stroke(self) -> int:
        """Flight intervals of each stroke zone (opening and closing)."""
        if self.n_dwell:
            return 0
        return min(int(round(self.n_flight * self.stroke_share / 2)), (self.n_flight - 1) // 2)

    def held_fractions(self) -> tuple[np.ndarray, np.ndarray]:
        """Interval lengths as fractions of the pre-lift and the post-seat phase. Pre-lift is
        graded geometrically (ratio PRE_GRADING) so that the intervals before lift-off are
        short: the lift-off time is only as sharp as the last pre-lift interval. Post-seat is
        graded the other way."""
        g = PRE_GRADING ** np.arange(self.n_pre)
        q = PRE_GRADING ** np.arange(self.n_post)[::-1]
        return g / g.sum(), q / q.sum()

    def fractions(self, T: float, t_zone: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Interval lengths as fractions of each phase (pre-lift, flight, post-seat); flight:
        see flight_fractions (window T [s], stroke zone t_zone [s])."""
        pre, post = self.held_fractions()
        return pre, flight_fractions(self.n_flight, self.n_stroke, T, t_zone), post

    def phase_fractions(self, tau_open: float, tau_close: float, ratio: float) -> np.ndarray:
        """Flight interval lengths as fractions of the window on a dwell mesh: the opening
        stroke lasts ``tau_open`` and the closing stroke ``tau_close`` of the window (equal
        intervals each), the buffer phase the rest (graded by ``ratio``, dwell_fractions)."""
        f_d = max(1.0 - tau_open - tau_close, 0.0)
        return np.concatenate([np.full(self.n_open, tau_open / self.n_open),
                               f_d * self.dwell_fractions(ratio),
                               np.full(self.n_close, tau_close / self.n_close)])

    @staticmethod
    def of(prob: Problem, intervals: int | None = None, dwell: bool = False) -> "Mesh":
        """The mesh of ``[ocp]`` (``intervals`` overrides the flight intervals); ``dwell``: with
        a buffer phase of DWELL_SHARE of the flight intervals (no stroke zones then)."""
        o = prob.ocp
        n = int(intervals or o["intervals"])
        n_pre = int(o["pre_intervals"])
        if dwell:
            n_dw = max(4, int(round(DWELL_SHARE * n)))
            return Mesh(n_pre, n, max(4, n_pre // 2), int(o["degree"]), 0.0, n_dw)
        return Mesh(n_pre, n, max(4, n_pre // 2), int(o["degree"]), float(o["stroke_share"]))


def flight_fractions(n: int, n_stroke: int, T: float, t_zone: float) -> np.ndarray:
    """Flight interval lengths as fractions of the window T [s]: ``n_stroke`` equal intervals
    over the first and over the last ``t_zone`` [s] (the opening and the closing stroke, which
    last about the same absolute time at every speed), the others equal over the dwell between.
    The zones never get longer intervals than the dwell: where T is short the mesh is uniform.
    The zones keep their absolute length, so interval k covers the same part of a stroke at
    neighbouring speeds (measured: warm starts along a sweep do not get cheaper by it)."""
    if n_stroke <= 0:
        return np.full(n, 1.0 / n)
    n_dwell = n - 2 * n_stroke
    zone = min(t_zone, T * n_stroke / n)
    h_s, h_d = zone / n_stroke, (T - 2 * zone) / n_dwell
    h = np.concatenate([np.full(n_stroke, h_s), np.full(n_dwell, h_d), np.full(n_stroke, h_s)])
    return h / h.sum()


def stroke_zone(prob: Problem) -> float:
    """Length [s] of each stroke zone of the flight mesh: ``[ocp] stroke_zone`` times the
    flow-limited full-stroke time y_max / v_max at the supply pressure."""
    d = prob.drive
    return prob.ocp["stroke_zone"] * d["y_max"] / max_piston_speed(d, prob.scenario.p_0)


def _scales(x_max, y_max, i_max):
    """Scale of each of the NZ variables (SI value = scale * NLP variable), numeric or symbolic."""
    return [1e-3, 10.0, x_max, 0.1, 1e6, 1e6, y_max, 1.0, i_max]


def hydraulic_period(prob: Problem) -> float:
    """Natural period [s] of the valve mass on the oil columns of both chambers (at their
    dead volumes): 2 pi sqrt(m / (E_c A^2 (1/V_A0 + 1/V_B0))); 0.63 ms for the bundled drive."""
    d = prob.drive
    k_h = d["E_c"] * d["A"] ** 2 * (1.0 / d["V_A0"] + 1.0 / d["V_B0"])
    return 2.0 * math.pi * math.sqrt(d["m"] / k_h)


def refined_intervals(prob: Problem, n: int) -> int:
    """Flight intervals of the refined mesh: at least twice ``n``, and enough that the intervals
    where the valve moves fast (the whole window on a uniform mesh, the stroke zones on a graded
    one) are no longer than 1/REFINE_PER_PERIOD of the hydraulic period (the default mesh leaves
    the ~1.6 kHz oil-column mode under-resolved, and Radau damps it numerically where the exact
    run rings); a multiple of 50, so that neighbouring speeds share one transcription."""
    T = window_time(prob.scenario.window_deg, prob.scenario.rpm)
    h_max = hydraulic_period(prob) / REFINE_PER_PERIOD
    mesh = Mesh.of(prob, n)
    m = int(50 * math.ceil(2 * n / 50))
    while True:
        trial = Mesh(mesh.n_pre, m, mesh.n_post, mesh.degree, mesh.stroke_share)
        fr = flight_fractions(m, trial.n_stroke, T, stroke_zone(prob))
        if T * fr[0] <= h_max * (1 + 1e-9):
            return m
        m += 50


def variable_scale(prob: Problem) -> np.ndarray:
    """Scale of each of the NZ variables: SI value = scale * NLP variable."""
    d = prob.drive
    return np.array(_scales(d["x_max"], d["y_max"], d["i_max"]), dtype=float)


def rate_scale(prob: Problem) -> float:
    """Scale of the current rate u [A/s]: SI value = rate_scale * NLP variable, so that the
    slew limit |u| <= di_dt_max is |u| <= 1 in the NLP (it was ~6700 in units of i_max/s)."""
    return prob.drive["di_dt_max"]


class Transcription:
    """The collocation NLP of one mesh: variables, constraints, Ipopt solver, (un)packing."""

    def __init__(self, mesh: Mesh, flow_force: str, has_cap: bool):
        self.mesh = mesh
        d, K = mesh.degree, mesh.K
        tau = [0.0] + list(ca.collocation_points(d, "radau"))
        self.tau = np.array(tau)
        C = np.zeros((d + 1, d + 1))
        B = np.zeros(d + 1)
        for j in range(d + 1):
            poly = np.poly1d([1.0])
            for r in range(d + 1):
                if r != j:
                    poly *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
            dp = np.polyder(poly)
            for r in range(d + 1):
                C[j, r] = dp(tau[r])
            B[j] = np.polyint(poly)(1.0)
        self.C, self.B = C, B

        npar = len(PARAM_NAMES)
        mf = model.build("smooth", flow_force)
        # --- one interval: residuals and path quantities --------------------------------------
        Zk = ca.MX.sym("Zk", NZ, d + 1)  # scaled
        uk = ca.MX.sym("uk")  # current rate over i_max [1/s] (the NLP's U times di_dt_max / i_max)
        hk = ca.MX.sym("hk")  # [s]
        pc = ca.MX.sym("pc", 1, d)  # gas pressure at the collocation points [Pa]
        par = ca.MX.sym("par", npar)
        eps = ca.MX.sym("eps", 4)
        S = ca.MX.sym("S", NZ)
        Xsi = Zk[:, 1:] * ca.repmat(S, 1, d)
        f_map = mf.f.map(d)
        rhs, aux = f_map(Xsi[:NX, :], Xsi[IZ_I, :], pc, ca.repmat(par, 1, d), ca.repmat(eps, 1, d))
        dz = ca.mtimes(Zk, ca.DM(C[:, 1:]))  # derivative w.r.t. tau at points 1..d
        res_x = dz[:NX, :] - hk * rhs / ca.repmat(S[:NX], 1, d)
        res_i = dz[IZ_I, :] - hk * uk
        res = ca.vertcat(res_x, res_i)
        P = {n: par[k] for k, n in enumerate(PARAM_NAMES)}
        y_pts = Xsi[IX["y"], :]
        if has_cap:
            area = curtain_area(y_pts, P["d_v"], P["A_port"], smooth_eps=1e-2 * P["A_port"])
        else:
            area = curtain_area(y_pts, P["d_v"])
        ta_k = hk * ca.mtimes(area, ca.DM(B[1:]))
        F_net = aux[model.AUX_NAMES.index("F_net"), :]
        interval = ca.Function("interval", [Zk, uk, hk, pc, par, eps, S],
                               [res, ta_k, F_net])
        imap = interval.map(K)

        # --- whole NLP ------------------------------------------------------------------------
        nw_z = NZ * (d + 1) * K
        dwell = mesh.n_dwell > 0
        # dwell meshes: two more variables, the shares of the window that the opening and the
        # closing stroke take (the buffer phase lasts the rest)
        w = ca.MX.sym("w", nw_z + K + (2 if dwell else 0))
        Zall = ca.reshape(w[:nw_z], NZ, (d + 1) * K)
        U = w[nw_z:nw_z + K].T
        # gas pressure at every collocation point (on dwell meshes at the times of the start
        # point's stroke shares: a parameter, not a function of the variables)
        n_pc = K * d
        # parameters: drive, T, t_pre, t_post, eps, reg, F_t scale, landing limits, the gas
        # pressure at every collocation point and the flight interval lengths (fractions of T)
        p_ocp = ca.MX.sym("p", npar + 3 + 4 + 2 + 4 + n_pc + mesh.n_flight)
        parv = p_ocp[:npar]
        T, t_pre, t_post = p_ocp[npar], p_ocp[npar + 1], p_ocp[npar + 2]
        epsv = p_ocp[npar + 3:npar + 7]
        reg, F_t_scale = p_ocp[npar + 7], p_ocp[npar + 8]
        v_seat, v_buf, a_env, f_margin = (p_ocp[npar + 9 + k] for k in range(4))
        pcv = ca.reshape(p_ocp[npar + 13:npar + 13 + n_pc], 1, n_pc)
        # graded: the flight interval lengths are parameters; uniform: constants (as before the
        # stroke zones existed, so the default mesh's arithmetic - and Ipopt's path - is unchanged)
        if dwell:
            tau_o, tau_c = w[nw_z + K], w[nw_z + K + 1]
            # the buffer phase's grading (its intervals as fractions of it) is a parameter,
            # set from the start point's buffer phase (dwell_grading)
            fr_dw = p_ocp[npar + 13 + n_pc:npar + 13 + n_pc + mesh.n_dwell].T
            fr_fl = ca.horzcat(ca.repmat(tau_o / mesh.n_open, 1, mesh.n_open),
                               (1 - tau_o - tau_c) * fr_dw,
                               ca.repmat(tau_c / mesh.n_close, 1, mesh.n_close))
        elif mesh.n_stroke > 0:
            fr_fl = p_ocp[npar + 13 + n_pc:].T
        else:
            fr_fl = ca.DM(np.full(mesh.n_flight, 1.0 / mesh.n_flight)).T
        pn = {n: parv[k] for k, n in enumerate(PARAM_NAMES)}
        Sv = ca.vertcat(*_scales(pn["x_max"], pn["y_max"], pn["i_max"]))
        u_sc = pn["di_dt_max"] / pn["i_max"]  # NLP rate U -> rate over i_max [1/s]
        fr_pre, fr_post = mesh.held_fractions()
        h = ca.horzcat(t_pre * ca.DM(fr_pre).T, T * fr_fl, t_post * ca.DM(fr_post).T)
        Zk_all = ca.horzsplit(Zall, (d + 1))
        Zcat = ca.horzcat(*Zk_all)  # same as Zall; per-interval blocks for map
        res_all, ta_all, Fn_all = imap(Zcat, U * u_sc, h, pcv, ca.repmat(parv, 1, K),
                                       ca.repmat(epsv, 1, K), ca.repmat(Sv, 1, K))
        flight = range(mesh.n_pre, mesh.n_pre + mesh.n_flight)
        on_buffer = mesh.dwell_intervals()
        moving = [k for k in flight if k not in on_buffer]
        # held on the seat: every pre-lift interval but the last (where the force rises through
        # F_t to lift off) and every post-seat interval
        held = [k for k in range(K) if k not in flight and k != mesh.n_pre - 1]
        g, lbg, ubg, kinds = [], [], [], []

        def add(expr, lo, hi, kind):
            g.append(ca.vec(expr))
            n = expr.numel()
            lbg.append(np.full(n, lo))
            ubg.append(np.full(n, hi))
            kinds.append((kind, n))

        for k in range(K):
            blk = res_all[:, k * d:(k + 1) * d]
            add(blk if k in moving else blk[HELD_ROWS, :], 0.0, 0.0, "collocation")
            if k + 1 < K:
                end = Zall[:, k * (d + 1) + d]
                nxt = Zall[:, (k + 1) * (d + 1)]
                # the valve's position and speed jump only at contacts (their bounds fix them);
                # arriving on the buffer is a plastic impact, as on the seat
                rows = list(range(NZ)) if (k in moving and k + 1 in moving) else HELD_ROWS
                add(end[rows] - nxt[rows], 0.0, 0.0, "continuity")
        # opening force while held on the seat (pre-lift, post-seat): <= F_t
        F_t = parv[PARAM_NAMES.index("F_t")]
        Fn_pre = ca.horzcat(*[Fn_all[:, k * d:(k + 1) * d] for k in held if k < mesh.n_pre])
        Fn_post = ca.horzcat(*[Fn_all[:, k * d:(k + 1) * d] for k in held if k >= mesh.n_pre])
        add((Fn_pre - F_t) / F_t_scale, -np.inf, 0.0, "seat_hold_pre")
        # after seating, the opening force stays below (1 - margin) F_t: the exact run seats a
        # little later than the NLP and must not lift off again
        add((Fn_post - F_t * (1 - f_margin)) / F_t_scale, -np.inf, 0.0, "seat_hold_post")
        # lift-off at t = 0: opening force at the first flight point >= F_t
        k0 = mesh.n_pre
        z0 = Zall[:, k0 * (d + 1)]
        _, aux0 = mf.f(z0[:NX] * Sv[:NX], z0[IZ_I] * Sv[IZ_I], pcv[0, k0 * d], parv, epsv)
        add((aux0[model.AUX_NAMES.index("F_net")] - F_t) / F_t_scale, 0.0, np.inf, "liftoff")
        if dwell:
            # on the buffer: pressed against it with at least BUFFER_PUSH F_t before the last two
            # buffer intervals (a hold on balanced pressures, the spool near its centre where
            # the chamber pressures follow micrometres of spool travel, is not one the exact run
            # keeps: it left the buffer mid-dwell), then the closing force below (1 - margin)
            # F_t at every point but the leaving one; there it has reached F_t (the exact run's
            # leave condition) and no more than 2 F_t, so that the exact force passes F_t inside
            # the last, short, buffer interval (without the cap it fell through F_t one interval
            # early: the exact valve left 0.6 ms before the NLP's at 1000 rpm / 10 MPa)
            k_last = on_buffer[-1]
            Fn_buf = ca.horzcat(*[Fn_all[:, k * d:(k + 1) * d] for k in on_buffer[:-2]])
            Fn_end = ca.horzcat(Fn_all[:, (k_last - 1) * d:k_last * d],
                                Fn_all[:, k_last * d:(k_last + 1) * d - 1])
            add((Fn_buf - BUFFER_PUSH * F_t) / F_t_scale, 0.0, np.inf, "buffer_hold")
            add((Fn_end + F_t * (1 - f_margin)) / F_t_scale, 0.0, np.inf, "buffer_hold_end")
            Fn_leave = Fn_all[:, (k_last + 1) * d - 1]
            add((Fn_leave + F_t) / F_t_scale, -np.inf, 0.0, "buffer_leave")
            add((Fn_leave + 2 * F_t) / F_t_scale, 0.0, np.inf, "buffer_leave_cap")
        # landing envelopes at every flight point: |v| <= sqrt(v_lim^2 + 2 a_env * distance)
        # towards the seat and the buffer, so that the exact run lands softly even when its
        # timing differs slightly from the NLP's
        Zf = ca.horzcat(*[Zall[:, k * (d + 1) + 1:(k + 1) * (d + 1)] for k in flight])
        yf = Zf[IX["y"], :] * Sv[IX["y"]]
        vf = Zf[IX["v"], :] * Sv[IX["v"]]
        y_max = parv[PARAM_NAMES.index("y_max")]
        add(vf + ca.sqrt(v_seat**2 + 2 * a_env * yf), 0.0, np.inf, "seat_envelope")
        add(ca.sqrt(v_buf**2 + 2 * a_env * (y_max - yf)) - vf, 0.0, np.inf, "buffer_envelope")

        P_ = {n: parv[k] for k, n in enumerate(PARAM_NAMES)}
        ta = ca.sum2(ta_all[:, list(flight)])
        ta_rect = np.pi * P_["d_v"] * P_["y_max"] * T
        Tsum = t_pre + T + t_post
        reg_term = reg * ca.sum2(U**2 * h) / Tsum  # U = di/dt / di_dt_max
        obj = -ta / ta_rect + reg_term
        if dwell:
            obj = obj - DWELL_REWARD * (1 - tau_o - tau_c)
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)
        self.kinds = kinds
        self.n_w, self.nw_z, self.n_p = w.numel(), nw_z, p_ocp.numel()
        gg = ca.vertcat(*g)
        self.n_g = gg.numel()
        self._ta_fun = ca.Function("ta", [w, p_ocp], [ta])
        self.nlp = {"x": w, "p": p_ocp, "f": obj, "g": gg}
        self._solvers: dict = {}  # Ipopt instance per option set
        self._nlp_sx = None  # the NLP expanded to SX (built with the first instance)
        self._nlp_calls = None  # the same as calls of SX functions (the other instances)
        self._derivatives: dict = {}  # derivative functions shared by the instances
        self.build_s = 0.0  # time spent building Ipopt instances [s]

    # -------------------------------------------------------------------------------------------
    def solver(self, max_iter: int, extra: dict | None = None, polish: bool = False):
        """The Ipopt instance for these options, built once per option set and cached. The NLP
        is expanded to SX once; its derivative functions (gradient, constraint Jacobian, Hessian
        of the Lagrangian) are generated by the first instance and shared by the others.
        The objective is scaled by intervals / OBJ_REF_INTERVALS on finer meshes, except for a
        ``polish`` (see solve)."""
        scale = 1.0 if polish else max(1.0, self.mesh.n_flight / OBJ_REF_INTERVALS)
        opts = dict(IPOPT_OPTS, max_iter=max_iter, obj_scaling_factor=scale)
        opts.update(extra or {})
        key = tuple(sorted(opts.items()))
        if key not in self._solvers:
            t0 = time.perf_counter()
            if self._nlp_sx is None:
                F = ca.Function("nlp", [self.nlp["x"], self.nlp["p"]],
                                [self.nlp["f"], self.nlp["g"]]).expand()
                xs, ps = ca.SX.sym("x", self.n_w), ca.SX.sym("p", self.n_p)
                f, g = F(xs, ps)
                self._nlp_sx = {"x": xs, "p": ps, "f": f, "g": g}
            nopts = {"print_time": False, "calc_lam_p": False, "ipopt": opts}
            nopts.update(self._derivatives)
            s = ca.nlpsol("camless", "ipopt", self._oracle(), nopts)
            if not self._derivatives:
                self._derivatives = {"grad_f": s.get_function("nlp_grad_f"),
                                     "jac_g": s.get_function("nlp_jac_g"),
                                     "hess_lag": s.get_function("nlp_hess_l")}
            self._solvers[key] = s
            self.build_s += time.perf_counter() - t0
            _INSTANCE_BUILD_S[0] += time.perf_counter() - t0
        return self._solvers[key]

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
            fl = m.phase_fractions(*phases, dwell_grading(prob, m, phases) if ratio is None
                                   else ratio)
        for fr, dur, t0 in zip((pre, fl, post), (t_pre, T, t_post), (-t_pre, 0.0, T)):
            edges = t0 + dur * np.concatenate([[0.0], np.cumsum(fr)])
            starts.extend(edges[:-1])
            hs.extend(np.diff(edges))
        return np.concatenate([s + h * self.tau for s, h in zip(starts, hs)])

    def unpack(self, w: np.ndarray, S: np.ndarray, u_scale: float) -> tuple[np.ndarray, np.ndarray]:
        """(Z in SI as (K*(d+1), NZ), U in A/s as (K,)); ``u_scale``: rate_scale(prob)."""
        Z = np.asarray(w[:self.nw_z]).reshape(((self.mesh.degree + 1) * self.mesh.K, NZ))
        return Z * S, np.asarray(w[self.nw_z:self.nw_z + self.mesh.K]) * u_scale

    def phases(self, w: np.ndarray):
        """(tau_open, tau_close) of a dwell mesh's variable vector ``w``; None otherwise."""
        if not self.mesh.n_dwell:
            return None
        return float(w[self.nw_z + self.mesh.K]), float(w[self.nw_z + self.mesh.K + 1])


_INSTANCE_BUILD_S = [0.0]  # all Ipopt instance builds of this process [s]


def instance_build_seconds() -> float:
    """Wall time this process has spent building Ipopt instances [s] (one-time costs, part of
    the first solve with each option set: a benchmark reports them apart)."""
    return _INSTANCE_BUILD_S[0]


@lru_cache(maxsize=8)
def transcription(mesh: Mesh, flow_force: str, has_cap: bool) -> Transcription:
    """The cached transcription of a mesh (built once per process)."""
    return Transcription(mesh, flow_force, has_cap)


@dataclass
class OcpResult:
    """An NLP solution: trajectory (SI), current table, NLP figures, solver statistics."""

    prob: Problem
    mesh: Mesh
    t: np.ndarray
    states: np.ndarray  # (n, 8) SI
    current: np.ndarray  # (n,) A
    table: CurrentTable
    figures: dict
    stats: dict
    smoothing: dict
    warm: dict = field(repr=False, default_factory=dict)


def smoothing_widths(prob: Problem, level: int) -> np.ndarray:
    """Widths [eps_v, eps_xd, eps_p, eps_x] after `level` homotopy reductions."""
    o = prob.ocp
    return np.array([o["eps_v"], o["eps_xd"], o["eps_p"], o["eps_x"]]) * o["homotopy_factor"] ** level


def _param(tr: Transcription, prob: Problem, eps: np.ndarray, phases=None) -> np.ndarray:
    """NLP parameter vector at smoothing widths ``eps``; dwell meshes: the gas pressure at the
    collocation times of the stroke shares ``phases`` (see Transcription.times)."""
    sc, d = prob.scenario, prob.drive
    T = window_time(sc.window_deg, sc.rpm)
    tc = tr.times(prob, phases).reshape(tr.mesh.K, tr.mesh.degree + 1)[:, 1:].ravel()
    pc = sc.gas(6.0 * sc.rpm * np.clip(tc, 0.0, None))
    par = model.param_vector(prob)
    F_scale = d["A"] * sc.p_0
    o = prob.ocp
    m = o["landing_margin"]
    if tr.mesh.n_dwell:  # the slot's first n_dwell entries: the buffer phase's grading
        fr = np.zeros(tr.mesh.n_flight)
        fr[:tr.mesh.n_dwell] = tr.mesh.dwell_fractions(dwell_grading(prob, tr.mesh, phases))
    else:
        fr = tr.mesh.fractions(T, stroke_zone(prob))[1]
    return np.concatenate([par, [T, sc.t_pre, sc.t_post], eps,
                           [o["reg_weight"], F_scale, m * sc.v_seat_max, m * sc.v_buffer_max,
                            o["landing_decel"], o["seat_force_margin"]], pc, fr])


def dwell_grading(prob: Problem, mesh: Mesh, phases) -> float:
    """Grading ratio of the buffer phase for the stroke shares ``phases``: end intervals of
    DWELL_END_PERIODS hydraulic periods (the leave, where the force falls through -F_t inside
    the last buffer interval, is as sharp as that interval)."""
    T = window_time(prob.scenario.window_deg, prob.scenario.rpm)
    t_dwell = T * max(1.0 - phases[0] - phases[1], 0.0)
    return mesh.dwell_ratio(t_dwell, DWELL_END_PERIODS * hydraulic_period(prob))


def _bounds(tr: Transcription, prob: Problem, s_hold: np.ndarray):
    d, sc = prob.drive, prob.scenario
    m, dg = tr.mesh, tr.mesh.degree
    S = variable_scale(prob)
    big = 1e3
    lo = np.full((m.K * (dg + 1), NZ), -big)
    hi = np.full((m.K * (dg + 1), NZ), big)
    lo[:, IX["x"]], hi[:, IX["x"]] = -1.0, 1.0
    for k in (IX["p_A"], IX["p_B"]):
        lo[:, k], hi[:, k] = d["p_min"] / 1e6, d["p_max"] / 1e6
    lo[:, IZ_I], hi[:, IZ_I] = -1.0, 1.0
    rows_flight = slice(m.n_pre * (dg + 1), (m.n_pre + m.n_flight) * (dg + 1))
    lo[:, IX["y"]] = hi[:, IX["y"]] = 0.0
    lo[:, IX["v"]] = hi[:, IX["v"]] = 0.0
    lo[rows_flight, IX["y"]], hi[rows_flight, IX["y"]] = 0.0, 1.0
    lo[rows_flight, IX["v"]], hi[rows_flight, IX["v"]] = -big, big
    # flight start: on the seat at rest; flight end: on the seat, soft landing
    f0 = m.n_pre * (dg + 1)
    lo[f0, IX["y"]] = hi[f0, IX["y"]] = lo[f0, IX["v"]] = hi[f0, IX["v"]] = 0.0
    f1 = (m.n_pre + m.n_flight) * (dg + 1) - 1
    lo[f1, IX["y"]] = hi[f1, IX["y"]] = 0.0
    v_land = prob.ocp["landing_margin"] * sc.v_seat_max
    lo[f1, IX["v"]], hi[f1, IX["v"]] = -v_land, -SEAT_APPROACH * v_land
    # initial state: the holding steady state
    lo[0, :NX] = hi[0, :NX] = s_hold / S[:NX]
    lo[0, IZ_I] = hi[0, IZ_I] = sc.i_hold / d["i_max"]
    # after seating the current pulls shut (i <= 0) and the table ends in the holding state
    # (current i_hold, spool on the B-to-supply side), so a controller that keeps the last value
    # holds the valve shut
    post = slice((m.n_pre + m.n_flight) * (dg + 1), None)
    hi[post, IZ_I] = 0.0
    lo[-1, IZ_I] = hi[-1, IZ_I] = sc.i_hold / d["i_max"]
    hi[-1, IX["x"]] = 0.0
    ub_u = d["di_dt_max"] / rate_scale(prob)  # = 1
    lbx = [lo.ravel(), np.full(m.K, -ub_u)]
    ubx = [hi.ravel(), np.full(m.K, ub_u)]
    if m.n_dwell:
        # on the buffer: y = y_max, v = 0; the opening stroke ends on the buffer (arriving no
        # faster than the buffer envelope allows), the closing stroke starts there at rest
        k0, k1 = m.dwell_intervals()[0], m.dwell_intervals()[-1]
        rows = slice(k0 * (dg + 1), (k1 + 1) * (dg + 1))
        lo[rows, IX["y"]] = hi[rows, IX["y"]] = 1.0
        lo[rows, IX["v"]] = hi[rows, IX["v"]] = 0.0
        # before the last two buffer intervals the spool stays open towards A, so that the
        # chambers sit at supply and return pressure: with the push alone (BUFFER_PUSH) the NLP
        # held the valve with the spool within a micrometre of its centre, where the smoothed
        # flow switch (eps_x 2 um) differs from the exact one, and the exact valve left the
        # buffer mid-dwell at 1500 and 2000 rpm / 10 MPa (valid with 0.05; 0.2 did not converge)
        lo[k0 * (dg + 1):(k1 - 1) * (dg + 1), IX["x"]] = BUFFER_SPOOL
        hi[rows, IX["x"]] = BUFFER_SPOOL_MAX
        arrive, leave = k0 * (dg + 1) - 1, (k1 + 1) * (dg + 1)
        lo[arrive, IX["y"]] = hi[arrive, IX["y"]] = 1.0
        lo[arrive, IX["v"]] = 0.0
        # arrival: plastic, at no more than BUFFER_APPROACH of the envelope's buffer speed
        v_arrive = BUFFER_APPROACH * prob.ocp["landing_margin"] * sc.v_buffer_max
        hi[arrive, IX["v"]] = v_arrive / S[IX["v"]]
        lo[leave, IX["y"]] = hi[leave, IX["y"]] = 1.0
        lo[leave, IX["v"]] = hi[leave, IX["v"]] = 0.0
        lbx = [lo.ravel(), lbx[1], np.full(2, TAU_STROKE[0])]
        ubx = [hi.ravel(), ubx[1], np.full(2, TAU_STROKE[1])]
    return np.concatenate(lbx), np.concatenate(ubx)


def guess_phases(prob: Problem, run) -> tuple[float, float]:
    """(tau_open, tau_close) of a run (.t, .states): the shares of the window before the lift
    first comes within 0.1 % of y_max and after it last leaves there (TAU_STROKE-bounded;
    0.3 each if it never gets there)."""
    T = window_time(prob.scenario.window_deg, prob.scenario.rpm)
    y = run.states[:, IX["y"]]
    near = np.where((y >= prob.drive["y_max"] * (1 - 1e-3)) & (run.t >= 0) & (run.t <= T))[0]
    if near.size == 0:
        return 0.3, 0.3
    lo, hi = TAU_STROKE
    return (float(np.clip(run.t[near[0]] / T, lo, hi)),
            float(np.clip(1.0 - run.t[near[-1]] / T, lo, hi)))


def _initial_guess(tr: Transcription, prob: Problem, s_hold: np.ndarray, guess=None) -> np.ndarray:
    """Cold start. With ``guess`` (a run with .t, .states, .current, e.g. the exact simulation of
    the step command) its trajectory is sampled on the NLP grid; without, a cam-shaped lift with
    the spool following the velocity and pressures from the hold state."""
    d, sc = prob.drive, prob.scenario
    T = window_time(sc.window_deg, sc.rpm)
    m = tr.mesh
    phases = guess_phases(prob, guess) if (m.n_dwell and guess is not None) else (0.3, 0.3)
    t = tr.times(prob, phases)
    S = variable_scale(prob)
    inside = (t >= 0) & (t <= T)
    if guess is not None:
        Z = np.column_stack([np.interp(t, guess.t, guess.states[:, k]) for k in range(NX)]
                            + [np.interp(t, guess.t, guess.current)])
        Z[:, IX["y"]] = np.where(inside, np.clip(Z[:, IX["y"]], 0.0, d["y_max"]), 0.0)
        Z[~inside, IX["v"]] = 0.0
    else:
        Z = np.column_stack([np.tile(s_hold, (t.size, 1)), np.full(t.size, sc.i_hold)])
        y = np.where(inside, 0.5 * d["y_max"] * (1 - np.cos(2 * np.pi * t / T)), 0.0)
        v = np.where(inside, 0.5 * d["y_max"] * 2 * np.pi / T * np.sin(2 * np.pi * t / T), 0.0)
        vmax = np.max(np.abs(v)) + 1e-12
        Z[:, IX["y"]], Z[:, IX["v"]] = y, v
        Z[inside, IX["x"]] = 0.8 * d["x_max"] * v[inside] / vmax
        Z[inside, IZ_I] = 0.8 * d["i_max"] * v[inside] / vmax
        mid = 0.5 * (sc.p_0 + d["p_z"])
        Z[inside, IX["p_A"]] = mid + 0.3 * (sc.p_0 - d["p_z"]) * v[inside] / vmax
        Z[inside, IX["p_B"]] = mid - 0.3 * (sc.p_0 - d["p_z"]) * v[inside] / vmax
    Z[:, IX["x"]] = np.clip(Z[:, IX["x"]], -d["x_max"], d["x_max"])
    # the current rate of each interval from the guessed current at its ends (within the slew
    # limit), so that the current rows do not start infeasible with a zero rate
    n1 = tr.mesh.degree + 1
    tk = t.reshape(tr.mesh.K, n1)
    ik = Z[:, IZ_I].reshape(tr.mesh.K, n1)
    i_end = np.append(ik[1:, 0], ik[-1, -1])
    U = np.clip((i_end - ik[:, 0]) / (tk[:, -1] - tk[:, 0]), -d["di_dt_max"], d["di_dt_max"])
    if not m.n_dwell:
        return np.concatenate([(Z / S).ravel(), U / rate_scale(prob)])
    k0, k1 = m.dwell_intervals()[0], m.dwell_intervals()[-1]
    rows = slice(k0 * n1 - 1, (k1 + 1) * n1 + 1)  # from the arrival to the leaving point
    Z[rows, IX["y"]], Z[rows, IX["v"]] = d["y_max"], 0.0
    return np.concatenate([(Z / S).ravel(), U / rate_scale(prob), phases])


def feasibility_precheck(prob: Problem) -> None:
    """Raise InfeasibleError when no lift to min_lift can fit the window (flow-limited bound)."""
    d, sc = prob.drive, prob.scenario
    T = window_time(sc.window_deg, sc.rpm)
    v_max = max_piston_speed(d, sc.p_0)
    t_min = 2 * sc.min_lift / v_max
    if t_min > T:
        raise InfeasibleError(
            f"at {sc.rpm:g} rpm the {sc.window_deg:g} deg window lasts {T*1e3:.2f} ms, but opening "
            f"to min_lift = {sc.min_lift*1e3:g} mm and closing again needs at least {t_min*1e3:.2f} ms at "
            f"{sc.p_0/1e6:g} MPa (servovalve flow limit: piston speed <= {v_max:.2f} m/s)",
            prob.path,
            f"raise the supply pressure above about {_pressure_for_window(prob, T)/1e6:.1f} MPa "
            f"or lower the speed")
    F_open = d["A"] * (sc.p_0 - d["p_min"]) - d["A_z"] * float(sc.gas(0.0))
    if F_open <= d["F_t"]:
        raise InfeasibleError(
            f"the largest opening force A*(p_0 - p_min) - A_z*p_cyl(0) = {F_open:.1f} N does not "
            f"exceed the stiction F_t = {d['F_t']:.1f} N: the valve cannot lift off",
            prob.path, "raise the supply pressure")


def _pressure_for_window(prob: Problem, T: float) -> float:
    d = prob.drive
    K_Q = d["c_q"] * math.sqrt(2 / d["rho"]) * math.pi * d["d_s"]
    v_need = 2 * prob.scenario.min_lift / T
    return d["p_min"] + (v_need * d["A"] / (K_Q * d["x_max"])) ** 2


def solve(prob: Problem, warm: OcpResult | None = None, intervals: int | None = None,
          level: int = 0, guess=None, polish: bool = False, dwell: bool = False,
          retry: bool = True, max_iter: int | None = None,
          max_wall: float | None = None) -> OcpResult:
    """Solve the NLP at smoothing level `level`; warm-start from `warm` if given, else start
    cold from ``guess`` (a simulated run or a solution on another mesh, see _initial_guess).

    Retry strategy on an Ipopt failure: (1) continue from the last iterate with more iterations,
    (2) restart from the cold guess with the smoothing one level coarser, then this level again.
    Raises InfeasibleError (with the figure behind it) or SolverError.

    ``polish``: a refined-mesh solve started from ``warm`` that keeps the default mesh's
    tolerances (objective unscaled): it corrects the warm solution where the finer mesh resolves
    it differently and stops there. Fully converged instead (the scaled objective), the 400
    intervals at 1000 rpm / 6 MPa took 211 iterations to an optimum that failed validation
    (seat 0.08, buffer 0.10 m/s), against 40 iterations to a valid one (docs, section 6).

    ``dwell``: on the mesh with a buffer phase (Mesh.of(..., dwell=True)). ``retry`` False:
    no retries after a failure; ``max_iter`` / ``max_wall`` [s]: Ipopt's iteration and wall-time
    limits for this call (default: ``[ocp] max_iter``, no wall limit).
    """
    feasibility_precheck(prob)
    mesh = Mesh.of(prob, intervals, dwell)
    tr = transcription(mesh, prob.flow_force, prob.drive["A_port"] > 0)
    s_hold = model.hold_state(prob)
    lbx, ubx = _bounds(tr, prob, s_hold)
    S = variable_scale(prob)
    eps = smoothing_widths(prob, level)
    same = warm is not None and warm.mesh == mesh and warm.warm
    if warm is not None and not same and guess is None:
        guess = warm  # a solution on another mesh: its trajectory, sampled on this grid
    phases = None
    w_warm = None if not same else np.array(warm.warm["x"], dtype=float)
    if mesh.n_dwell and same and warm.prob.scenario != prob.scenario:
        # another speed: the strokes keep their duration in seconds (their intervals keep their
        # lengths, so the neighbour's stroke trajectories carry over) and the buffer phase takes
        # the rest of the window (measured, 10 MPa: 3000 rpm from 2500 rpm in 46 iterations;
        # with the neighbour's shares of the window kept, no convergence within 120)
        scale = warm.figures["window_s"] / window_time(prob.scenario.window_deg, prob.scenario.rpm)
        k_tau = slice(tr.nw_z + mesh.K, tr.nw_z + mesh.K + 2)  # tau_open, tau_close (phases)
        w_warm[k_tau] = np.clip(w_warm[k_tau] * scale, *TAU_STROKE)
    if mesh.n_dwell:
        phases = tr.phases(w_warm) if same else (
            guess_phases(prob, guess) if guess is not None else (0.3, 0.3))
    p = _param(tr, prob, eps, phases)
    max_iter = int(max_iter or prob.ocp["max_iter"])
    attempts = []
    wall0 = time.perf_counter()

    def run(x0, lam_x=None, lam_g=None, it=max_iter, pvec=p, extra=None):
        if max_wall is not None:
            extra = dict(extra or {}, max_wall_time=float(max_wall))
        solver = tr.solver(it, extra, polish)
        args = dict(x0=x0, p=pvec, lbx=lbx, ubx=ubx, lbg=tr.lbg, ubg=tr.ubg)
        if lam_x is not None:
            args.update(lam_x0=lam_x, lam_g0=lam_g)
        t0 = time.perf_counter()
        sol = solver(**args)
        st = solver.stats()
        attempts.append(dict(status=st["return_status"], iterations=st["iter_count"],
                             wall_s=time.perf_counter() - t0))
        return sol, st

    if same and warm.prob.scenario == prob.scenario:
        # the homotopy (same operating point, finer smoothing) or a repeat
        x0 = np.clip(warm.warm["x"], lbx, ubx)
        sol, st = run(x0, warm.warm["lam_x"], warm.warm["lam_g"],
                      extra=HOMOTOPY_OPTS if warm.smoothing["level"] != level else WARM_OPTS)
    elif same:
        # a neighbouring operating point: its multipliers belong to another active set (Ipopt
        # then wanders for 100-300 iterations), so start from its primal point alone at the
        # coarsest smoothing, then follow the homotopy to `level` as a cold start does
        x0 = np.clip(w_warm, lbx, ubx)
        sol, st = run(x0, pvec=_param(tr, prob, smoothing_widths(prob, 0), phases),
                      extra=NEAR_OPTS)
        for lv in range(1, level + 1):
            if st["return_status"] not in SUCCESS:
                break
            sol, st = run(np.clip(np.array(sol["x"]).ravel(), lbx, ubx),
                          np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel(),
                          pvec=_param(tr, prob, smoothing_widths(prob, lv), phases),
                          extra=HOMOTOPY_OPTS)
    else:
        # cold start from the guess, on the problem as posed (a relaxation path of widened
        # landing limits reached the same optima in more iterations; docs/optimisation.md)
        near = isinstance(guess, OcpResult) and not mesh.n_dwell and not polish  # coarse-to-fine
        sol, st = run(_initial_guess(tr, prob, s_hold, guess), extra=NEAR_OPTS if near else None)
    status = st["return_status"]
    if status not in SUCCESS and status in RETRYABLE and retry:
        sol, st = run(np.clip(np.array(sol["x"]).ravel(), lbx, ubx), it=3 * max_iter)
        status = st["return_status"]
    if status not in SUCCESS and status != "Infeasible_Problem_Detected" and retry:
        # coarser smoothing from the cold guess, then back to this level
        p_coarse = _param(tr, prob, smoothing_widths(prob, level - 1), phases)
        sol, st = run(_initial_guess(tr, prob, s_hold, guess), pvec=p_coarse)
        if st["return_status"] in SUCCESS:
            sol, st = run(np.array(sol["x"]).ravel(), np.array(sol["lam_x"]).ravel(),
                          np.array(sol["lam_g"]).ravel(),
                          extra={"warm_start_init_point": "yes", "mu_init": 1e-4})
        status = st["return_status"]
    if status in SUCCESS and mesh.n_dwell:
        # the gas pressure and the buffer phase's grading are parameters taken at the start
        # point's stroke shares: solve once more with the solution's own (measured: 5-12
        # iterations; the exhaust at 1000 rpm / 6 MPa hit the buffer at 0.34 m/s without it)
        w1 = np.array(sol["x"]).ravel()
        phases1 = tr.phases(w1)
        p1 = _param(tr, prob, eps, phases1)
        sol1, st1 = run(np.clip(w1, lbx, ubx), np.array(sol["lam_x"]).ravel(),
                        np.array(sol["lam_g"]).ravel(), pvec=p1, extra=WARM_OPTS)
        if st1["return_status"] in SUCCESS:
            sol, st, status, phases, p = sol1, st1, st1["return_status"], phases1, p1
    err = None
    if status == "Infeasible_Problem_Detected":
        err = InfeasibleError(_diagnose(prob), prob.path,
                              "raise the supply pressure, lower the speed or relax the landing "
                              "limits; Ipopt's verdict is local, so another [ocp] intervals "
                              "(--intervals) may still find a profile")
    elif status not in SUCCESS:
        err = SolverError(f"Ipopt did not converge ({status}) after {len(attempts)} attempts "
                          f"({sum(a['iterations'] for a in attempts)} iterations)", prob.path,
                          "raise [ocp] max_iter, change [ocp] intervals, or coarsen the smoothing")
    if err is not None:
        err.attempts = tuple(attempts)  # what the failure cost (the pipeline records it)
        raise err
    w = np.array(sol["x"]).ravel()
    Z, U = tr.unpack(w, S, rate_scale(prob))
    # the buffer phase's grading is the start point's (a parameter of this solve)
    ratio = dwell_grading(prob, mesh, phases) if mesh.n_dwell else None
    ph = tr.phases(w)
    t = tr.times(prob, ph, ratio)
    # interval starts and ends coincide (continuity); keep unique times for the table
    f1 = (mesh.n_pre + mesh.n_flight) * (mesh.degree + 1) - 1
    v_land = float(Z[f1, IX["v"]])
    tt, idx = np.unique(t, return_index=True)
    Z = Z[idx]
    # Ipopt may relax bounds by ~1e-8: the exported table must respect |i| <= i_max exactly
    i_max = prob.drive["i_max"]
    Z[:, IZ_I] = np.clip(Z[:, IZ_I], -i_max, i_max)
    table = CurrentTable(tt, Z[:, IZ_I])
    figs = _figures(prob, tr, w, p, tt, Z, v_land)
    if ph is not None:
        T = figs["window_s"]
        figs.update(buffer_arrival_s=ph[0] * T, buffer_leave_s=(1.0 - ph[1]) * T)
    stats = dict(status=status, iterations=sum(a["iterations"] for a in attempts),
                 attempts=attempts, wall_s=time.perf_counter() - wall0,
                 n_variables=tr.n_w, n_constraints=tr.n_g, warm_started=warm is not None,
                 mesh=dict(pre=mesh.n_pre, flight=mesh.n_flight, post=mesh.n_post,
                           degree=mesh.degree, scheme="radau", buffer_phase=mesh.n_dwell))
    smoothing = dict(level=level, eps_v_mps=eps[0], eps_xd_mps=eps[1], eps_p_Pa=eps[2],
                     eps_x_m=eps[3], reg_weight=prob.ocp["reg_weight"])
    warm_data = dict(x=w, lam_x=np.array(sol["lam_x"]).ravel(), lam_g=np.array(sol["lam_g"]).ravel())
    return OcpResult(prob, mesh, tt, Z[:, :NX], Z[:, IZ_I], table, figs, stats, smoothing, warm_data)


def _figures(prob: Problem, tr: Transcription, w, p, t, Z, v_land: float) -> dict:
    d, sc = prob.drive, prob.scenario
    T = window_time(sc.window_deg, sc.rpm)
    ta = float(tr._ta_fun(w, p))
    ta_cam = cam_time_area(T, d["y_max"], d["d_v"], d["A_port"])
    v_max = max_piston_speed(d, sc.p_0)
    ta_ceiling = ceiling_time_area(T, d["y_max"], d["d_v"], v_max, d["A_port"])
    y, v = Z[:, IX["y"]], Z[:, IX["v"]]
    near = y >= d["y_max"] * (1 - 1e-6)
    inside = (t >= 0) & (t <= T)
    pA, pB = Z[inside | (t < 0), IX["p_A"]], Z[inside | (t < 0), IX["p_B"]]
    return dict(
        window_s=T, rpm=sc.rpm, p_0_Pa=sc.p_0,
        ta_m2s=ta, ta_cam_m2s=ta_cam, ta_ratio=ta / ta_cam,
        ta_ceiling_m2s=ta_ceiling, ta_ceiling_ratio=ta / ta_ceiling, v_ceiling_mps=v_max,
        seat_velocity_mps=abs(v_land),
        buffer_velocity_mps=float(np.max(np.abs(v[near]))) if near.any() else 0.0,
        max_lift_m=float(y.max()),
        min_pressure_Pa=float(min(pA.min(), pB.min())),
        max_pressure_Pa=float(max(pA.max(), pB.max())),
        peak_current_A=float(np.max(np.abs(Z[:, IZ_I]))),
        max_spool_m=float(np.max(np.abs(Z[:, IX["x"]]))),
    )


def _diagnose(prob: Problem) -> str:
    d, sc = prob.drive, prob.scenario
    T = window_time(sc.window_deg, sc.rpm)
    v_max = max_piston_speed(d, sc.p_0)
    return (f"Ipopt found no current profile that meets the limits (a locally infeasible point) "
            f"at {sc.rpm:g} rpm and {sc.p_0/1e6:g} MPa: window "
            f"{T*1e3:.2f} ms, flow-limited piston speed {v_max:.2f} m/s (full stroke and back needs "
            f"{2*d['y_max']/v_max*1e3:.2f} ms at that speed), landing limits seat "
            f"{sc.v_seat_max:g} m/s, buffer {sc.v_buffer_max:g} m/s")
