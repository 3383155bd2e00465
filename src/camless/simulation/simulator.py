"""Exact hybrid forward simulation: stiff integration, stick-slip friction, seat and buffer contact.

The equations come from :mod:`camless.physics.model` (exact variant). This module adds only the hybrid
logic: which degrees of freedom are held (spool stuck; valve on the seat, on the buffer or stuck
mid-stroke), the Coulomb-friction direction in each sliding mode, and the events that switch
between them (found by root finding on the integrator's dense output, not by sampling):

* valve on the seat  -> flight  when the opening force exceeds the stiction F_t (lift-off);
* flight             -> seat    when y reaches 0 (impact velocity recorded, plastic impact);
* flight             -> buffer  when y reaches y_max (impact velocity recorded);
* buffer             -> flight  when the closing force exceeds F_t;
* sliding            -> stuck   when the velocity passes zero and |force| <= stiction, else the
                                friction direction flips (same for the spool with F_ts);
* a flight of no length -> held when the velocity passes zero at the instant the valve left
                                rest (a force just past the stiction that falls back within
                                the first step): seated, on the buffer or stuck where it is.

Within a mode the right-hand side is smooth (the friction direction is a mode input, never
``sign(v)``), so a stiff integrator can take large steps; the pressure modes are stiff (a seated
valve gives eigenvalues near -2e6 1/s). Integrator: scipy ``LSODA`` (Adams/BDF with automatic
stiffness switching) with the analytic Jacobian from CasADi; ``Radau`` and ``BDF`` are options
(``Simulator(prob, method=...)``), compared in docs/simulator.md. The integrator runs one step
at a time (camless.simulation.stepping); after each step the events of the mode are evaluated
from one force evaluation. The CasADi functions are evaluated through FunctionBuffers on numpy
arrays, without DM conversion.

``run(table, sampled=Sampled(dt, policy))`` runs a sampled controller in the loop: at every
sample instant t_k = t0 + k dt the policy gets the state and returns the correction of the
current at t_k+1; the drive gets the table plus the correction, linear between the sample
instants (a current amplifier ramping to each new set point within one sample), so that the
input stays continuous and the integrator pauses at the instants instead of restarting
there (docs/simulator.md, "Sampled input"). The simulator knows nothing of the controller.

``Simulator.checkpoint(table, t_c)`` keeps a run up to a knot t_c (state, mode, events,
segments); ``run(other, resume=checkpoint)`` continues it with a table that agrees up to t_c
(the landing re-timing's trials: docs/simulator.md, "Checkpoints").
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

import casadi as ca
import numpy as np
from scipy.integrate import BDF, Radau
from scipy.optimize import brentq

from camless.errors import InputError, SolverError
from camless.physics import model
from camless.physics.model import IX, NX, PARAM_NAMES
from camless.physics.timing import cam_time_area, crank_angle, curtain_area, deg_per_s, window_time
from camless.problem.parameters import Problem, time_scales
from camless.simulation.current import CurrentTable
from camless.simulation.energy import event_energy
from camless.simulation.stepping import MIN_STOP_GAP, LsodaStepper, SolverStepper, bends, stop_times

STUCK = 0
MIN_SPAN = 1e-6  # s, shortest run
# most mode switches (contacts, stick-slip) of one run; the bundled drives need 7-27, a friction
# force too small to hold the spool or the valve chatters between stuck and sliding without end
MAX_SEGMENTS = 2000
SOLVERS = {"LSODA": None, "Radau": Radau, "BDF": BDF}  # None: stepping.LsodaStepper
ROOT_TOL = 4 * np.finfo(float).eps  # relative and absolute time tolerance of an event's root
# events whose value is a state alone (velocity zero, contact): no force evaluation
_STATE_EVENTS = ("spool_zero", "valve_zero", "seat_impact", "buffer_impact")
# the valve's events after which it moves from rest (a following valve_zero at the same instant
# is a flight of no length: the valve never left, and the event is taken back but for a stop)
_FROM_REST = ("liftoff", "valve_slip", "valve_stop", "leave_buffer")
_ONES = np.ones(NX + 1)  # the finiteness test of a step's state: a dot product with it


# packed input of the numeric functions: z = [s (NX + 1), i, p_cyl, par, w]
_NP = len(PARAM_NAMES)
_NW = 4  # s_spool, s_valve, spool free (0/1), valve free (0/1)
_NS = NX + 1  # drive states and the time-area
_I, _PC = _NS, _NS + 1
_PAR = slice(_NS + 2, _NS + 2 + _NP)
_W = slice(_NS + 2 + _NP, _NS + 2 + _NP + _NW)
_NZ = _NS + 2 + _NP + _NW
_IF, _ISP = model.AUX_NAMES.index("F_net"), model.AUX_NAMES.index("F_spool")
_CHUNK = 256  # output-grid points per evaluation of the mapped aux function


@cache
def _functions(flow_force: str):
    """rhs, dense Jacobian, event forces and aux of the exact model with mode masks.

    State = drive states + TA. Every function takes the one packed vector ``z`` (layout above), so
    that it can be evaluated through a CasADi FunctionBuffer on a numpy array (no DM conversion).
    """
    mf = model.build("exact", flow_force)
    z = ca.SX.sym("z", _NZ)
    s, i, pc, par, w = z[:_NS], z[_I], z[_PC], z[_PAR], z[_W]
    rhs, aux = mf.f(s[:NX], i, pc, par, w[:2])
    mask = ca.vertcat(1, 1, w[2], w[2], 1, 1, w[3], w[3])
    P = {n: par[k] for k, n in enumerate(PARAM_NAMES)}
    ta_rate = curtain_area(s[IX["y"]], P["d_v"], P["A_port"])
    full = ca.vertcat(rhs * mask, ta_rate)
    F = ca.Function("F", [z], [full])
    J = ca.Function("J", [z], [ca.densify(ca.jacobian(full, s))])
    E = ca.Function("E", [z], [ca.vertcat(aux[_IF], aux[_ISP])])  # forces the events test
    A = ca.Function("A", [z], [aux]).map(_CHUNK)  # aux on the output grid, _CHUNK points a call
    return F, J, E, A


class _Numeric:
    """The functions of :func:`_functions` bound to one input array ``z`` and output arrays.

    ``set_mode(w)`` fills the mode inputs; ``rhs(t, s)`` (``rhs_buffer`` for ODEPACK, without
    the copy), ``jac(t, s)`` and ``forces(t, s)`` fill state, current and gas pressure and
    evaluate (about a microsecond each inside CasADi, against ~50 us for a call with DM
    conversion). One instance per run: not shared between threads.
    """

    def __init__(self, funcs, par, cur: _Linear, gas: _Linear, crank_rate):
        self.z = np.zeros(_NZ)
        self.z[_PAR] = par
        self._zs = self.z[:_NS]  # the state's part of z
        self._bufs = []
        outs = []
        for f in funcs[:3]:
            buf, trig = f.buffer()
            res = np.zeros(f.nnz_out(0))
            buf.set_arg(0, memoryview(self.z))
            buf.set_res(0, memoryview(res))
            self._bufs.append((buf, trig))
            outs.append((trig, res))
        (self._tf, self._rf), (self._tj, self._rj), (self._te, self._re) = outs
        self._cur, self._gas, self._cr = cur, gas, crank_rate
        self._t = math.nan  # the time of the inputs in z

    def use_current(self, cur: _Linear) -> None:
        """Take the current from ``cur`` (changed in place by a sampled run) from now on."""
        self._cur = cur
        self._t = math.nan

    def set_mode(self, w):
        self.z[_W] = w

    def set(self, t, s):
        """State and inputs at (t, s); the inputs only for a new t (the corrector iterations
        of a step evaluate one t with several states: about half the calls)."""
        self._zs[...] = s
        if t != self._t:
            self._inputs(t)

    def _inputs(self, t):
        z = self.z
        z[_I] = self._cur(t)
        z[_PC] = self._gas(self._cr * t)
        self._t = t

    def rhs(self, t, s):
        """The right-hand side at (t, s), a new array."""
        return self.rhs_buffer(t, s).copy()

    def rhs_buffer(self, t, s):
        """The right-hand side at (t, s) in the output buffer, valid until the next call (for
        ODEPACK, which copies it at once)."""
        self._zs[...] = s
        if t != self._t:
            self._inputs(t)
        self._tf()
        return self._rf

    def jac(self, t, s):
        self.set(t, s)
        self._tj()
        return self._rj.reshape(_NS, _NS, order="F").copy()  # CasADi stores column-major

    def forces(self, t, s):
        """(F_net, F_spool) [N] at (t, s): the opening force and the spool force sans friction."""
        self.set(t, s)
        self._te()
        return self._re


class _Linear:
    """Piecewise-linear interpolation of one scalar on Python floats, held constant outside the
    knots (np.interp's rule and arithmetic). The integrator asks for nearby times, so the piece
    of the last call is tried first and a bisection finds another: well under a microsecond,
    against several for np.interp on a scalar (its argument conversions)."""

    def __init__(self, x, y):
        inf = math.inf
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        yl = y.tolist()
        self._x = [-inf, *x.tolist(), inf]  # piece k: [_x[k], _x[k + 1])
        self._y = [yl[0], *yl, yl[-1]]  # value at the piece's start (the outer pieces: ends)
        self._s = [0.0, *(np.diff(y) / np.diff(x)).tolist(), 0.0]
        self._set(0)

    def _set(self, k: int) -> None:
        self.lo, self.hi, self.y0, self.slope = self._x[k], self._x[k + 1], self._y[k], self._s[k]
        self.x0 = self.lo if k else 0.0  # the first outer piece is constant

    def __call__(self, x: float) -> float:
        if not self.lo <= x < self.hi:
            self._set(bisect.bisect_right(self._x, x) - 1)
        return self.y0 + self.slope * (x - self.x0)

    def update(self, j0: int, values) -> None:
        """Replace the values of knots j0, j0 + 1, ... (the pieces they bound follow)."""
        n = len(self._x) - 2
        j1 = j0 + len(values) - 1
        for m, v in enumerate(values):
            self._y[j0 + m + 1] = float(v)  # knot j is entry j + 1 (entry 0: the outer piece)
        self._y[0], self._y[n + 1] = self._y[1], self._y[n]
        for p in range(max(1, j0), min(n - 1, j1 + 1) + 1):  # piece p: knots p - 1 .. p
            self._s[p] = (self._y[p + 1] - self._y[p]) / (self._x[p + 1] - self._x[p])
        self.lo = self.hi = math.nan  # find the piece again at the next call


@dataclass(frozen=True)
class Sampled:
    """A sampled correction of the current table: ``policy(t_k, state) -> c_k+1`` [A] is called
    at every sample instant t_k = t0 + k dt [s] of a run with the drive's state there (the
    8 states of camless.physics.model, SI) and returns the correction at the next instant;
    the correction starts at 0 and is linear between the instants."""

    dt: float
    policy: Callable[[float, np.ndarray], float]


class _PolicyRaised(Exception):
    """A sampled policy's own exception on its way out of a run (not a ValueError, so the
    integrator's handling of an event it cannot locate does not take it for one)."""

    def __init__(self, original: Exception):
        super().__init__(original)
        self.original = original


class _SampledInput:
    """The table plus a sampled correction on the knots of both, filled in as the run goes."""

    def __init__(self, table: CurrentTable, sampled: Sampled, t0: float, t1: float):
        n = max(1, int(math.floor((t1 - t0) / sampled.dt * (1 + 1e-12))))
        ts = t0 + sampled.dt * np.arange(n + 1)
        if t1 - ts[-1] > 1e-12:
            ts = np.append(ts, t1)
        self.ts, self.policy = ts, sampled.policy
        self.knots = np.union1d(table.t, ts)
        self.base = table(self.knots)
        self.values = self.base.copy()
        self.pos = np.searchsorted(self.knots, ts)  # knot index of each instant
        self.c = np.zeros(len(ts))
        self.cur = _Linear(self.knots, self.base)
        self.k = 0  # the next instant to decide at

    def stop(self, t: float, s: np.ndarray, t1: float) -> tuple[float, bool]:
        """(the end of the stretch to integrate from t, whether the input changed): decides at
        every instant reached by t (the policy sees the state s at t)."""
        changed = False
        while self.k < len(self.ts) and self.ts[self.k] <= t + 1e-12:
            if self.k + 1 < len(self.ts):
                self._decide(self.k, self._ask(float(self.ts[self.k]), s[:NX].copy()))
                changed = True
            self.k += 1
        return (min(t1, float(self.ts[self.k])) if self.k < len(self.ts) else t1), changed

    def _ask(self, t: float, state: np.ndarray) -> float:
        """The policy's correction at t; an exception of the policy's own is carried past
        the integrator's handling of its numeric failures (_PolicyRaised)."""
        try:
            return float(self.policy(t, state))
        except Exception as exc:
            raise _PolicyRaised(exc) from exc

    def _decide(self, k: int, c_next: float) -> None:
        ta, tb = self.ts[k], self.ts[k + 1]
        j0, j1 = self.pos[k], self.pos[k + 1]
        x = self.knots[j0 : j1 + 1]
        c = self.c[k] + (c_next - self.c[k]) * (x - ta) / (tb - ta)
        self.c[k + 1] = c_next
        self.values[j0 : j1 + 1] = self.base[j0 : j1 + 1] + c
        self.cur.update(int(j0), self.values[j0 : j1 + 1])

    def table(self) -> CurrentTable:
        """The current the drive got (table plus correction)."""
        return CurrentTable(self.knots, self.values.copy())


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
class Checkpoint:
    """A run in progress: time [s], state, mode, events and integrated segments so far, the
    times no step may cross (``Simulator.stops``); ``knots`` the table's (t, i) up to ``t`` for
    a checkpoint."""

    t: float
    s: np.ndarray
    mode: _Mode
    events: list[dict]
    segs: list
    stops: np.ndarray
    knots: tuple | None = None
    # states on the output grid up to t, per n_out: the same for every continuation
    head: dict = field(default_factory=dict, repr=False)
    since: float | None = None  # a continuation: the checkpoint's time [s]
    switches: int = 0  # mode switches so far (events)

    def continued(self, table: CurrentTable, stops: np.ndarray) -> Checkpoint:
        """A copy to continue with ``table``, which must agree with the checkpoint's up to t,
        and its stops."""
        kt, ki = self.knots
        n = len(kt)
        if not (
            len(table.t) > n and np.array_equal(table.t[:n], kt) and np.array_equal(table.i[:n], ki)
        ):
            raise ValueError("the table differs from the checkpoint's before the checkpoint time")
        return Checkpoint(
            self.t,
            self.s.copy(),
            _Mode(self.mode.spool, self.mode.valve),
            list(self.events),
            list(self.segs),
            stops,
            head=self.head,
            since=self.t,
            switches=self.switches,
        )


@dataclass
class Simulator:
    """Exact simulator of one problem: ``run(table)`` integrates the drive for a current input."""

    prob: Problem
    rtol: float = 1e-7
    atol_scale: float = 1e-6
    max_step: float = 1e-4
    method: str = "LSODA"
    _par: np.ndarray = field(init=False)
    _hold: dict = field(init=False, default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        if self.method not in SOLVERS:
            raise ValueError(f"unknown integrator {self.method!r}, expected one of {list(SOLVERS)}")
        self._par = model.param_vector(self.prob)
        self._funcs = _functions(self.prob.flow_force)
        d = self.prob.drive
        p0 = self.prob.scenario.p_0
        self._atol = self.atol_scale * np.array(
            [
                1e-3,
                10.0,
                d["x_max"],
                1.0,
                p0,
                p0,
                d["y_max"],
                1.0,
                np.pi * d["d_v"] * d["y_max"] * 1e-2,
            ]
        )
        self._rpm = self.prob.scenario.rpm
        gas = self.prob.scenario.gas
        self._gas = (np.asarray(gas.crank_deg, dtype=float), np.asarray(gas.p_cyl, dtype=float))
        self._gas_linear = _Linear(*self._gas)

    def _hold_state(self, i: float) -> np.ndarray:
        """model.hold_state at current i [A], remembered (a Newton solve each time otherwise)."""
        if i not in self._hold:
            self._hold[i] = model.hold_state(self.prob, i)
        return self._hold[i].copy()

    def stops(self, table: CurrentTable) -> np.ndarray:
        """The times [s] no integrator step may cross in a run of ``table``: the knots where the
        current table or the gas trace bends.

        A step ends at such a knot and the next starts there, without a restart of the
        integrator. So no piece of the piecewise-linear inputs falls between the integrator's
        samples, and every bend of an input is at a step boundary. Knots on a straight stretch
        of an input are no features: a table sampled on the 10 us grid holds mostly those.
        ``max_step`` bounds every step for the events: they are found from sign changes between
        steps, so two zero crossings inside one step would be missed; velocity zeros of the
        fastest drive oscillation (~1.25 kHz hydraulic mode in flight, period 0.8 ms) lie half a
        period apart, at least four default steps.
        """
        gas_t = self._gas[0] / deg_per_s(self._rpm)
        return stop_times(
            np.concatenate(
                [
                    bends(table.t, table.i, self.prob.drive["i_max"]),
                    bends(gas_t, self._gas[1], self.prob.scenario.p_0),
                ]
            )
        )

    def p_cyl(self, t):
        """Gas pressure [Pa gauge] at time t [s] (the scenario's trace over crank angle)."""
        return self.prob.scenario.gas(crank_angle(t, self._rpm))

    def run(
        self,
        table: CurrentTable,
        t0: float | None = None,
        t1: float | None = None,
        s0: np.ndarray | None = None,
        stop_after_liftoff: bool = False,
        n_out: int = 4000,
        resume: Checkpoint | None = None,
        sampled: Sampled | None = None,
    ) -> SimResult:
        """Integrate from t0 (default: table start) to t1 (default: table end) [s].

        ``s0`` defaults to the holding steady state at the table's first current.
        ``stop_after_liftoff`` ends the run at lift-off (used to tune switching times).
        ``resume``: continue a :meth:`checkpoint` instead of starting at t0 (t0 and s0 are then
        not used); ``table`` must agree with the checkpoint's table up to its time, else
        ValueError. ``sampled``: a sampled correction of the table (:class:`Sampled`; not with
        ``resume``); the result's current is then the table plus the correction.
        """
        wall = time.perf_counter()
        t1 = table.t_end if t1 is None else t1
        if resume is None:
            run = self._start(table, t0, t1, s0)
            if stop_after_liftoff and run.events:  # lifted off at t0 already
                t1 = run.t + MIN_SPAN
        elif sampled is None:
            run = resume.continued(table, self.stops(table))
        else:
            raise ValueError("a sampled run cannot resume a checkpoint")
        inp = None if sampled is None else _SampledInput(table, sampled, run.t, t1)
        try:
            self._integrate(run, table, t1, stop_after_liftoff, inp)
        except _PolicyRaised as raised:  # the policy's own error, as it raised it
            raise raised.original from None
        if inp is not None:
            table = inp.table()
        grid, states = _output_grid(run.segs, n_out, run.head.get(n_out), run.since)
        if run.since is not None and n_out not in run.head:
            m = int(np.searchsorted(grid, run.since, side="right"))
            run.head[n_out] = (grid[:m].copy(), states[:m].copy())
        cur = table(grid)
        pc = self.p_cyl(grid)
        aux = _aux_on_grid(self._funcs[3], states, cur, pc, self._par)
        figs = self._figures(grid, states, cur, run.events, float(run.s[NX]))
        figs.update(event_energy(self.prob, grid, aux, cur))
        return SimResult(
            grid, states[:, :NX], cur, aux, pc, run.events, figs, time.perf_counter() - wall
        )

    def checkpoint(self, table: CurrentTable, t_c: float) -> Checkpoint:
        """The run of ``table`` from its start up to ``t_c`` [s] (a knot of the table), to be
        continued by ``run(other, resume=...)`` for tables that differ only after ``t_c``: the
        landing re-timing simulates one prefix instead of one per trial (docs/simulator.md)."""
        k = int(np.searchsorted(table.t, t_c, side="right"))
        if not (k >= 1 and table.t[k - 1] == t_c and table.t_start < t_c < table.t_end):
            raise ValueError(f"checkpoint time {t_c!r} s is no inner knot of the table")
        run = self._start(table, None, table.t_end, None)
        self._integrate(run, table, t_c, False)
        run.knots = (table.t[:k].copy(), table.i[:k].copy())
        return run

    def _start(self, table: CurrentTable, t0, t1: float, s0) -> Checkpoint:
        """A run's initial state at t0 (default: table start) for a run up to t1 [s]."""
        d = self.prob.drive
        t0 = table.t_start if t0 is None else t0
        if not t1 - t0 >= MIN_SPAN:
            raise InputError(
                f"the simulated span {t0:g} .. {t1:g} s is shorter than {MIN_SPAN:g} s",
                self.prob.path,
                "give a current table that covers the window",
            )
        s = np.zeros(_NS)
        s[:NX] = self._hold_state(float(table(t0))) if s0 is None else s0
        run = Checkpoint(t0, s, _Mode(), [], [], self.stops(table))
        # the start state may already break the stiction of a held spool or seated valve
        num = self._numeric(table)
        F_net, F_sp = num.forces(t0, s)[:2]
        if abs(F_sp) > d["F_ts"]:
            self._switch(run.mode, "spool_slip", t0, s, num, run.events, d["y_max"])
        if F_net > d["F_t"]:
            self._switch(run.mode, "liftoff", t0, s, num, run.events, d["y_max"])
        return run

    def _numeric(self, table: CurrentTable) -> _Numeric:
        """The numeric functions of a run of ``table`` (the gas trace's interpolant is shared)."""
        cur = _Linear(table.t, table.i)
        return _Numeric(self._funcs, self._par, cur, self._gas_linear, deg_per_s(self._rpm))

    def _integrate(
        self,
        run: Checkpoint,
        table: CurrentTable,
        t1: float,
        stop_after_liftoff: bool,
        inp: _SampledInput | None = None,
    ) -> None:
        """Integrate ``run`` in place from its time to t1 [s], mode by mode (events switch);
        with ``inp``, stretch by stretch between its sample instants."""
        num = self._numeric(table)
        if inp is not None:
            num.use_current(inp.cur)
        y_max = self.prob.drive["y_max"]
        mode, s, t = run.mode, run.s, run.t
        solver = None
        while t < t1 - 1e-12:
            num.set_mode(mode.w())
            events = self._events(mode)
            t_end = t1
            if inp is not None:
                t_end, changed = inp.stop(t, s, t1)
                if changed:
                    num.use_current(inp.cur)
            solver = self._solver(num, solver, t, s, t_end)
            try:
                ts, ys, dense, kind = self._segment(num, solver, events, run.stops, inp, t1)
            except (ValueError, ArithmeticError):  # an event function that cannot be bracketed
                raise _integration_failed(
                    t, "a contact or stick-slip event could not be located", self.prob
                ) from None
            run.segs.append((ts, ys, dense))
            t = float(ts[-1])
            s = ys[-1].copy()
            if kind is None:
                break
            run.switches += 1
            if run.switches > MAX_SEGMENTS:
                raise _chattering(t, self.prob)
            stop = self._switch(mode, kind, t, s, num, run.events, y_max)
            if stop and stop_after_liftoff:
                break
        run.t, run.s = t, s

    def _solver(self, num: _Numeric, last, t0: float, s0, t1: float):
        """The integrator of a segment from (t0, s0) to t1 [s]; LSODA's of the last segment
        (``last``, the same functions) is restarted there, as a new one would start."""
        cls, tols = SOLVERS[self.method], (self.rtol, self._atol, self.max_step)
        if cls is not None:
            return SolverStepper(cls, num.rhs, num.jac, t0, s0, t1, *tols)
        if last is None:  # ODEPACK copies the rhs at once: no copy of the buffer needed
            return LsodaStepper(num.rhs_buffer, num.jac, t0, s0, t1, *tols)
        last.restart(t0, s0, t1)
        return last

    def _segment(self, num: _Numeric, solver, events, stops: np.ndarray, inp=None, t_run=None):
        """Integrate one mode with ``solver`` from its time and state until its end t1 or the
        mode's first event, step by step.

        With a sampled input ``inp``, t1 is its next sample instant: there the input's policy
        decides, and the same integrator goes on to the next instant (at most to ``t_run``, the
        run's end). The event values come from one force evaluation per accepted step; an event whose
        value changes sign in its direction over a step is located by brentq on the step's
        dense output (to ROOT_TOL), the earliest one ends the segment. Returns the times, states
        and dense output of the segment and the kind of its event (None at t1).
        """
        t0, s0, t1 = solver.t, solver.y.copy(), solver.t_bound
        values = _event_values(num, events)
        g = values(t0, s0)
        ts, ys = [t0], [s0]
        stops = stops.tolist()
        j = bisect.bisect_right(stops, t0 + MIN_STOP_GAP)  # the next stop
        solver.stop_at(stops[j] if j < len(stops) else t1)
        next_stop = stops[j] - MIN_STOP_GAP if j < len(stops) else math.inf
        while True:
            if solver.t >= next_stop:
                j = bisect.bisect_right(stops, solver.t + MIN_STOP_GAP)
                solver.stop_at(stops[j] if j < len(stops) else solver.t_bound)
                next_stop = stops[j] - MIN_STOP_GAP if j < len(stops) else math.inf
            if not solver.step():
                why = "the integrator could not keep its error within the tolerance"
                raise _integration_failed(solver.t, why, self.prob)
            t, y = solver.t, solver.y
            if not math.isfinite(y.dot(_ONES)):  # the sum, as BLAS computes it
                raise _integration_failed(t, "the drive's state left the finite numbers", self.prob)
            g_new = values(t, y)
            kind = None
            hit = [k for k, v in enumerate(g_new) if v >= 0 and g[k] <= 0]
            if hit:
                sol = solver.dense()
                roots = [_root(num, events[k], sol, solver.t_old, t) for k in hit]
                first = int(np.argmin(roots))
                kind, t = events[hit[first]][0], roots[first]
                y = sol(t)
            if ts[-1] != t:
                ts.append(t)
                ys.append(y)
            else:
                solver.drop_last()
            if kind is None and solver.finished and inp is not None and t < t_run:
                bound, changed = inp.stop(t, y, t_run)
                if changed:
                    num.use_current(inp.cur)
                solver.extend(bound)
                solver.stop_at(stops[j] if j < len(stops) else bound)
            if kind is not None or solver.finished:
                break
            g = g_new
        dense = solver.solution(ts) if len(ts) > 1 else None
        return np.array(ts), np.array(ys), dense, kind

    # -- hybrid logic ---------------------------------------------------------------------------
    def _events(self, mode: _Mode):
        """The events of a mode: (kind, direction, value(F, s)) with F = (F_net, F_spool) [N]
        and s the state; an event happens where its value crosses zero in its direction."""
        d = self.prob.drive
        F_ts, F_t, y_max = d["F_ts"], d["F_t"], d["y_max"]
        ixd, iv, iy = IX["x_dot"], IX["v"], IX["y"]
        evs = []
        if mode.spool == STUCK:
            evs.append(("spool_slip", 1, lambda F, ss: abs(F[1]) - F_ts))
        else:
            evs.append(("spool_zero", -mode.spool, lambda F, ss: ss[ixd]))
        if mode.valve == "seat":
            evs.append(("liftoff", 1, lambda F, ss: F[0] - F_t))
        elif mode.valve == "buffer":
            evs.append(("leave_buffer", -1, lambda F, ss: F[0] + F_t))
        elif mode.valve == "stuck":
            evs.append(("valve_slip", 1, lambda F, ss: abs(F[0]) - F_t))
        else:
            sgn = 1 if mode.valve == "up" else -1
            evs.append(("valve_zero", -sgn, lambda F, ss: ss[iv]))
            if sgn < 0:
                evs.append(("seat_impact", -1, lambda F, ss: ss[iy]))
            else:
                evs.append(("buffer_impact", 1, lambda F, ss: ss[iy] - y_max))
        return evs

    def _switch(
        self, mode: _Mode, kind: str, t: float, s: np.ndarray, num: _Numeric, events, y_max
    ):
        """Apply an event to mode and state; True if it was the lift-off."""
        d = self.prob.drive
        F_net, F_sp = (float(f) for f in num.forces(t, s))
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
            if events and events[-1]["t"] == t and events[-1]["kind"] in _FROM_REST:
                # at rest again at the instant it left rest: the force past the stiction fell
                # back within the first step, so it never left; held where it is, and the
                # leaving is taken back from the events (a flight mode would stop at once
                # again, without end)
                if events[-1]["kind"] != "valve_stop":
                    events.pop()
                y = min(max(float(s[IX["y"]]), 0.0), y_max)
                s[IX["y"]] = y
                mode.valve = "seat" if y == 0.0 else "buffer" if y == y_max else "stuck"
                return False
            mode.valve = "stuck" if abs(F_net) <= d["F_t"] else "up" if F_net > 0 else "down"
            events.append(dict(kind="valve_stop", t=t, y=float(s[IX["y"]]), v=0.0))
        elif kind == "seat_impact":
            events.append(dict(kind="seat_impact", t=t, y=0.0, v=float(s[IX["v"]])))
            s[IX["y"]], s[IX["v"]] = 0.0, 0.0
            mode.valve = "seat"
            if F_net > d["F_t"]:  # the opening force already breaks the stiction: off again
                return self._switch(mode, "liftoff", t, s, num, events, y_max)
        elif kind == "buffer_impact":
            events.append(dict(kind="buffer_impact", t=t, y=y_max, v=float(s[IX["v"]])))
            s[IX["y"]], s[IX["v"]] = y_max, 0.0
            mode.valve = "buffer"
            if F_net < -d["F_t"]:  # the closing force already breaks the stiction
                self._switch(mode, "leave_buffer", t, s, num, events, y_max)
        return False

    # -- figures ----------------------------------------------------------------------------------
    def _figures(self, t, states, cur, events, ta) -> dict:
        d, sc = self.prob.drive, self.prob.scenario
        T = window_time(sc.window_deg, sc.rpm)
        ta_cam = cam_time_area(T, d["y_max"], d["d_v"], d["A_port"])
        lo = next((e for e in events if e["kind"] == "liftoff"), None)
        seat = next(
            (
                e
                for e in events
                if e["kind"] == "seat_impact" and lo is not None and e["t"] > lo["t"]
            ),
            None,
        )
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


def _output_grid(segs, n_out: int, head=None, since: float | None = None):
    """Uniform grid of n_out points plus the integrator's own points, and the states on it.

    States at the integrator's points are its values; between them the segment's dense output
    (the integrator's own interpolant) fills in. At an event time the pre-event state is kept.
    ``head`` = (grid, states) up to ``since`` [s], from an earlier continuation of the same
    checkpoint (the grid there is the same), is taken as it is.
    """
    t_all = np.concatenate([g[0] for g in segs])
    s_all = np.concatenate([g[1] for g in segs])
    t_all, idx = np.unique(t_all, return_index=True)
    s_all = s_all[idx]
    grid = np.union1d(np.linspace(t_all[0], t_all[-1], n_out), t_all)
    states = np.empty((len(grid), _NS))
    at_step = np.searchsorted(grid, t_all)  # the integrator's points on the grid
    between = np.ones(len(grid), dtype=bool)
    between[at_step] = False
    done = 0  # grid points [0, done) hold their states
    if head is not None:
        m = int(np.searchsorted(grid, since, side="right"))
        if m == len(head[0]) and np.array_equal(grid[:m], head[0]):
            states[:m] = head[1]
            done = m
    for ts, _, dense in segs:  # in time order, each starting where the last one ended
        if dense is None or len(ts) < 2:
            continue
        lo = max(done, int(np.searchsorted(grid, ts[0], side="left")))
        hi = int(np.searchsorted(grid, ts[-1], side="right"))
        k = lo + np.flatnonzero(between[lo:hi])
        if k.size:
            states[k] = dense(grid[k]).T
        done = max(done, hi)
    states[at_step] = s_all
    return grid, states


def _aux_on_grid(A_map, states, cur, pc, par) -> np.ndarray:
    """AUX_NAMES at every output point: the mapped aux function, _CHUNK points per buffer call."""
    n = len(states)
    z = np.zeros((_CHUNK, _NZ))  # row k = input of point k (CasADi's column-major NZ x _CHUNK)
    z[:, _PAR] = par
    z[:, _W] = [0.0, 0.0, 1.0, 1.0]
    res = np.zeros((_CHUNK, len(model.AUX_NAMES)))
    buf, trig = A_map.buffer()
    buf.set_arg(0, memoryview(z))
    buf.set_res(0, memoryview(res))
    out = np.empty((n, len(model.AUX_NAMES)))
    for k0 in range(0, n, _CHUNK):
        k1 = min(k0 + _CHUNK, n)
        m = k1 - k0
        z[:m, :_NS] = states[k0:k1]
        z[:m, _I] = cur[k0:k1]
        z[:m, _PC] = pc[k0:k1]
        trig()
        out[k0:k1] = res[:m]
    return out


def _event_values(num: _Numeric, events):
    """value(t, s): every event's value at (t, s) times its direction, so that an event happens
    where its value rises through zero; from one evaluation of the forces if an event of the
    mode needs them (flight with the spool sliding needs none)."""
    signed = [(d, fn) for _, d, fn in events]
    if all(kind in _STATE_EVENTS for kind, _, _ in events):
        return lambda t, s: [d * fn(None, s) for d, fn in signed]

    def values(t, s):
        F = num.forces(t, s).tolist()  # Python floats: the same arithmetic, less overhead
        return [d * fn(F, s) for d, fn in signed]

    return values


def _root(num: _Numeric, event, sol, t_a: float, t_b: float) -> float:
    """The time in [t_a, t_b] where the event's value on the dense output ``sol`` crosses zero in
    its direction; t_a (t_b) where the dense output has crossed (not crossed) there already, as
    a value within roundoff of zero can (the steps test the states, the root the dense output)."""
    kind, direction, fn = event
    forces = kind not in _STATE_EVENTS  # a state event's value reads the state alone

    def value(t):
        s = sol(t)
        return fn(num.forces(t, s) if forces else None, s)

    def crossed(v: float) -> bool:
        return v >= 0 if direction > 0 else v <= 0

    if crossed(value(t_a)):
        return t_a
    if not crossed(value(t_b)):
        return t_b
    return brentq(value, t_a, t_b, xtol=ROOT_TOL, rtol=ROOT_TOL)


def _integration_failed(t: float, why: str, prob: Problem) -> SolverError:
    """A numeric failure of the exact simulation as what the user can change: the fastest time
    scales of the drive (parameters.time_scales) and the pressures (p_0, gas trace)."""
    tau, formula, _ = min(time_scales(prob.drive, prob.scenario.p_0))
    return SolverError(
        f"exact simulation failed at t = {t * 1e3:.3f} ms: {why} (the drive's fastest time scale "
        f"is {formula} = {tau:.3g} s)",
        prob.path,
        "check the drive's masses, damping and stiffnesses ([drive] J_z, c_phi, m_s, c_s, m, C, "
        "E_c), the supply pressure and the gas trace against the drive's data; a current "
        "table with steps far steeper than di_dt_max can also cause it",
    )


def _chattering(t: float, prob: Problem) -> SolverError:
    """A run that switches friction or contact modes without end: what to change."""
    d = prob.drive
    return SolverError(
        f"exact simulation stopped at t = {t * 1e3:.3f} ms: more than {MAX_SEGMENTS} switches "
        f"between stuck and sliding or in and out of contact (the drive's friction chatters; "
        f"spool stiction F_ts = {d['F_ts']:.3g} N, valve friction F_t = {d['F_t']:.3g} N)",
        prob.path,
        "check [drive] F_ts and F_t against the drive's data: a stiction force far below the "
        "spool's and valve's other forces cannot hold them",
    )


def window_offsets(fig: dict) -> tuple[float, float]:
    """Lift-off and seating offsets from the window ends [s] (nan where missing)."""
    lo = fig["liftoff_s"]
    st = fig["seating_s"]
    return (math.nan if lo is None else lo, math.nan if st is None else st - fig["window_s"])
