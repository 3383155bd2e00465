"""Exact hybrid forward simulation: stiff integration, stick-slip friction, seat and buffer contact.

The equations come from :mod:`camless.model` (exact variant). This module adds only the hybrid
logic: which degrees of freedom are held (spool stuck; valve on the seat, on the buffer or stuck
mid-stroke), the Coulomb-friction direction in each sliding mode, and the events that switch
between them (found by root finding on the integrator's dense output, not by sampling):

* valve on the seat  -> flight  when the opening force exceeds the stiction F_t (lift-off);
* flight             -> seat    when y reaches 0 (impact velocity recorded, plastic impact);
* flight             -> buffer  when y reaches y_max (impact velocity recorded);
* buffer             -> flight  when the closing force exceeds F_t;
* sliding            -> stuck   when the velocity passes zero and |force| <= stiction, else the
                                friction direction flips (same for the spool with F_ts).

Integrator: scipy ``Radau`` (implicit, order 5) with the analytic Jacobian from CasADi; measured
against BDF in docs/model.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from . import model
from .current import CurrentTable
from .errors import SolverError
from .model import IX, NX, PARAM_NAMES
from .parameters import Problem
from .timing import cam_time_area, curtain_area, window_time

STUCK = 0


@lru_cache(maxsize=None)
def _functions(flow_force: str):
    """rhs, Jacobian and aux of the exact model with mode masks; state = drive states + TA."""
    mf = model.build("exact", flow_force)
    s = ca.SX.sym("s", NX + 1)
    i = ca.SX.sym("i")
    pc = ca.SX.sym("p_cyl")
    par = ca.SX.sym("par", len(PARAM_NAMES))
    w = ca.SX.sym("w", 4)  # s_spool, s_valve, spool free (0/1), valve free (0/1)
    rhs, aux = mf.f(s[:NX], i, pc, par, w[:2])
    mask = ca.vertcat(1, 1, w[2], w[2], 1, 1, w[3], w[3])
    P = {n: par[k] for k, n in enumerate(PARAM_NAMES)}
    ta_rate = curtain_area(s[IX["y"]], P["d_v"], P["A_port"])
    full = ca.vertcat(rhs * mask, ta_rate)
    F = ca.Function("F", [s, i, pc, par, w], [full])
    J = ca.Function("J", [s, i, pc, par, w], [ca.jacobian(full, s)])
    A = ca.Function("A", [s, i, pc, par, w], [aux])
    return F, J, A


@dataclass
class SimResult:
    """Trajectory and figures of one exact simulation (SI; time origin at the window start)."""

    t: np.ndarray
    states: np.ndarray  # (n, 8)
    current: np.ndarray
    aux: np.ndarray  # (n, len(AUX_NAMES))
    p_cyl: np.ndarray
    events: list[dict]
    figures: dict
    wall_s: float

    def column(self, name: str) -> np.ndarray:
        if name in IX:
            return self.states[:, IX[name]]
        return self.aux[:, model.AUX_NAMES.index(name)]


@dataclass
class _Mode:
    spool: int = STUCK  # +1 / -1 sliding direction, 0 stuck
    valve: str = "seat"  # "seat", "buffer", "stuck", "up", "down"

    def w(self) -> list[float]:
        sv = {"up": 1.0, "down": -1.0}.get(self.valve, 0.0)
        free_v = 1.0 if self.valve in ("up", "down") else 0.0
        return [float(self.spool), sv, 1.0 if self.spool else 0.0, free_v]


@dataclass
class Simulator:
    """Exact simulator of one problem: ``run(table)`` integrates the drive for a current input."""

    prob: Problem
    rtol: float = 1e-7
    atol_scale: float = 1e-6
    max_step: float = 2e-5
    method: str = "Radau"
    _par: np.ndarray = field(init=False)

    def __post_init__(self):
        self._par = model.param_vector(self.prob)
        self._F, self._J, self._A = _functions(self.prob.flow_force)
        d = self.prob.drive
        p0 = self.prob.scenario.p_0
        self._atol = self.atol_scale * np.array(
            [1e-3, 10.0, d["x_max"], 1.0, p0, p0, d["y_max"], 1.0, np.pi * d["d_v"] * d["y_max"] * 1e-2])
        self._rpm = self.prob.scenario.rpm

    def p_cyl(self, t):
        """Gas pressure [Pa gauge] at time t [s] (the scenario's trace over crank angle)."""
        return self.prob.scenario.gas(6.0 * self._rpm * np.asarray(t))

    def run(self, table: CurrentTable, t0: float | None = None, t1: float | None = None,
            s0: np.ndarray | None = None, stop_after_liftoff: bool = False,
            n_out: int = 4000) -> SimResult:
        """Integrate from t0 (default: table start) to t1 (default: table end) [s].

        ``s0`` defaults to the holding steady state at the table's first current.
        ``stop_after_liftoff`` ends the run at lift-off (used to tune switching times).
        """
        wall = time.perf_counter()
        d = self.prob.drive
        t0 = table.t_start if t0 is None else t0
        t1 = table.t_end if t1 is None else t1
        s = np.zeros(NX + 1)
        s[:NX] = model.hold_state(self.prob, float(table(t0))) if s0 is None else s0
        mode = _Mode()
        par = self._par
        F, J, A = self._F, self._J, self._A
        events: list[dict] = []
        ts, ys = [], []
        t = t0
        y_max = d["y_max"]

        def aux_at(tt, ss, w):
            return np.array(A(ss, float(table(tt)), float(self.p_cyl(tt)), par, w)).ravel()

        while t < t1 - 1e-12:
            w = mode.w()
            fun = lambda tt, ss: np.array(F(ss, float(table(tt)), float(self.p_cyl(tt)), par, w)).ravel()
            jac = lambda tt, ss: np.array(J(ss, float(table(tt)), float(self.p_cyl(tt)), par, w))
            evs, kinds = self._events(mode, aux_at, w)
            try:
                sol = solve_ivp(fun, (t, t1), s, method=self.method, jac=jac, events=evs,
                                rtol=self.rtol, atol=self._atol, max_step=self.max_step,
                                dense_output=True)
            except (ValueError, ArithmeticError) as exc:
                raise SolverError(f"exact simulation failed at t = {t*1e3:.3f} ms ({exc})",
                                  self.prob.path, "check the current table and the parameters") from None
            if sol.status < 0 or not np.all(np.isfinite(sol.y)):
                raise SolverError(f"exact simulation failed at t = {sol.t[-1]*1e3:.3f} ms "
                                  f"({sol.message})", self.prob.path,
                                  "check the current table and the parameters")
            ts.append(sol.t)
            ys.append(sol.y.T)
            t = float(sol.t[-1])
            s = sol.y[:, -1].copy()
            if sol.status == 0:
                break
            # which event ended the segment
            hit = [k for k, te in enumerate(sol.t_events) if len(te)]
            kind = kinds[hit[0]]
            stop = self._switch(mode, kind, t, s, aux_at, events, y_max)
            if stop and stop_after_liftoff:
                break
        t_all = np.concatenate(ts)
        s_all = np.concatenate(ys)
        t_all, idx = np.unique(t_all, return_index=True)
        s_all = s_all[idx]
        # uniform output grid plus the integrator's own points
        grid = np.union1d(np.linspace(t_all[0], t_all[-1], n_out), t_all)
        states = np.column_stack([np.interp(grid, t_all, s_all[:, k]) for k in range(NX + 1)])
        cur = table(grid)
        pc = self.p_cyl(grid)
        aux = np.array([np.array(A(states[k], cur[k], pc[k], par, [0, 0, 1, 1])).ravel()
                        for k in range(len(grid))])
        figs = self._figures(grid, states, cur, events, float(s[NX]))
        return SimResult(grid, states[:, :NX], cur, aux, pc, events, figs,
                         time.perf_counter() - wall)

    # -- hybrid logic ---------------------------------------------------------------------------
    def _events(self, mode: _Mode, aux_at, w):
        d = self.prob.drive
        iF, iS = model.AUX_NAMES.index("F_net"), model.AUX_NAMES.index("F_spool")
        evs, kinds = [], []

        def ev(fn, direction, kind):
            fn.terminal = True
            fn.direction = direction
            evs.append(fn)
            kinds.append(kind)

        if mode.spool == STUCK:
            ev(lambda tt, ss: abs(aux_at(tt, ss, w)[iS]) - d["F_ts"], 1, "spool_slip")
        else:
            ev(lambda tt, ss: ss[IX["x_dot"]], -mode.spool, "spool_zero")
        if mode.valve == "seat":
            ev(lambda tt, ss: aux_at(tt, ss, w)[iF] - d["F_t"], 1, "liftoff")
        elif mode.valve == "buffer":
            ev(lambda tt, ss: aux_at(tt, ss, w)[iF] + d["F_t"], -1, "leave_buffer")
        elif mode.valve == "stuck":
            ev(lambda tt, ss: abs(aux_at(tt, ss, w)[iF]) - d["F_t"], 1, "valve_slip")
        else:
            sgn = 1 if mode.valve == "up" else -1
            ev(lambda tt, ss: ss[IX["v"]], -sgn, "valve_zero")
            if sgn < 0:
                ev(lambda tt, ss: ss[IX["y"]], -1, "seat_impact")
            else:
                ev(lambda tt, ss: ss[IX["y"]] - d["y_max"], 1, "buffer_impact")
        return evs, kinds

    def _switch(self, mode: _Mode, kind: str, t: float, s: np.ndarray, aux_at, events, y_max):
        """Apply an event to mode and state; True if it was the lift-off."""
        d = self.prob.drive
        a = aux_at(t, s, [0, 0, 1, 1])
        F_net = a[model.AUX_NAMES.index("F_net")]
        F_sp = a[model.AUX_NAMES.index("F_spool")]
        if kind == "spool_slip":
            mode.spool = 1 if F_sp > 0 else -1
        elif kind == "spool_zero":
            s[IX["x_dot"]] = 0.0
            mode.spool = STUCK if abs(F_sp) <= d["F_ts"] else (1 if F_sp > 0 else -1)
        elif kind == "liftoff":
            mode.valve = "up"
            events.append(dict(kind="liftoff", t=t, y=float(s[IX["y"]]), v=0.0))
            return True
        elif kind == "leave_buffer":
            mode.valve = "down"
            events.append(dict(kind="leave_buffer", t=t, y=y_max, v=0.0))
        elif kind == "valve_slip":
            mode.valve = "up" if F_net > 0 else "down"
            events.append(dict(kind="valve_slip", t=t, y=float(s[IX["y"]]), v=0.0))
        elif kind == "valve_zero":
            s[IX["v"]] = 0.0
            if abs(F_net) <= d["F_t"]:
                mode.valve = "stuck"
            else:
                mode.valve = "up" if F_net > 0 else "down"
            events.append(dict(kind="valve_stop", t=t, y=float(s[IX["y"]]), v=0.0))
        elif kind == "seat_impact":
            events.append(dict(kind="seat_impact", t=t, y=0.0, v=float(s[IX["v"]])))
            s[IX["y"]], s[IX["v"]] = 0.0, 0.0
            mode.valve = "seat"
        elif kind == "buffer_impact":
            events.append(dict(kind="buffer_impact", t=t, y=y_max, v=float(s[IX["v"]])))
            s[IX["y"]], s[IX["v"]] = y_max, 0.0
            mode.valve = "buffer"
        return False

    # -- figures ----------------------------------------------------------------------------------
    def _figures(self, t, states, cur, events, ta) -> dict:
        d, sc = self.prob.drive, self.prob.scenario
        T = window_time(sc.window_deg, sc.rpm)
        ta_cam = cam_time_area(T, d["y_max"], d["d_v"], d["A_port"])
        lo = next((e for e in events if e["kind"] == "liftoff"), None)
        seat = next((e for e in events if e["kind"] == "seat_impact"
                     and lo is not None and e["t"] > lo["t"]), None)
        buf = [e for e in events if e["kind"] == "buffer_impact"]
        pA, pB = states[:, IX["p_A"]], states[:, IX["p_B"]]
        p_low = float(min(pA.min(), pB.min()))
        return dict(
            window_s=T,
            rpm=sc.rpm,
            p_0_Pa=sc.p_0,
            liftoff_s=None if lo is None else lo["t"],
            seating_s=None if seat is None else seat["t"],
            seat_velocity_mps=None if seat is None else abs(seat["v"]),
            buffer_velocity_mps=max((abs(e["v"]) for e in buf), default=0.0),
            buffer_hits=len(buf),
            seat_hits=sum(1 for e in events if e["kind"] == "seat_impact"),
            ta_m2s=ta,
            ta_cam_m2s=ta_cam,
            ta_ratio=ta / ta_cam,
            max_lift_m=float(states[:, IX["y"]].max()),
            min_pressure_Pa=p_low,
            max_pressure_Pa=float(max(pA.max(), pB.max())),
            cavitation=bool(p_low < d["p_min"]),
            peak_current_A=float(np.max(np.abs(cur))),
            max_spool_m=float(np.max(np.abs(states[:, IX["x"]]))),
        )


def window_offsets(fig: dict) -> tuple[float, float]:
    """Lift-off and seating offsets from the window ends [s] (nan where missing)."""
    lo = fig["liftoff_s"]
    st = fig["seating_s"]
    return (math.nan if lo is None else lo, math.nan if st is None else st - fig["window_s"])
