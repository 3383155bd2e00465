"""Design of the position feedback around an optimum: reference, linearisation, TV-LQR, TV-Kalman.

Steps (docs/control.md):

1. **Reference.** The optimum's table run by the exact simulator on the controller's sample grid
   with a zero correction (:func:`reference`): the states at every sample instant and the
   contact mode there. The nominal, noise-free closed loop runs the same computation, so its
   error is zero by construction and it reproduces the open-loop optimum.
2. **Linearisation.** ``A = df/ds`` and ``B = df/di`` of the smooth model
   (camless.physics.model, the optimum's final smoothing widths) at every sample instant, by
   CasADi's ``jacobian`` of the one model function. Where the reference valve is in contact
   (on the seat before lift-off or after seating, on the buffer) the lift and velocity rows
   are zero: the contact holds the valve, the current cannot move it.
3. **Discretisation.** The correction is linear between the instants (the amplifier ramps to
   each set point, camless.simulation.simulator.Sampled), so each interval's map comes from one
   matrix exponential of the first-order hold: x+ = Phi x + G1 c_k + G2 (c_k+1 - c_k), with
   A, B averaged over the interval's two ends.
4. **TV-LQR.** The decision at t_k is c_k+1 (it acts from t_k on, one sample of computation
   delay); the state of the regulator is (dx_k, c_k). Cost: the weighted deviations of
   [controller] per their scales, the feedback current and its change per sample; Riccati
   recursion backwards from the end of the run.
5. **TV-Kalman filter** of the position reading (noise, resolution, delay of [sensor]): the
   observer's state holds the drive's deviations and the delayed lifts the reading reports;
   process noise on every state (``process_noise``), the gains computed forwards offline.
6. **Deadband** (``deadband`` > 0): the covariance of the regulator's gradient that the
   sensor's noise alone gives the estimate of a drive on its reference (:func:`noise_spread`);
   the loop ignores the part of the estimate within that many standard deviations of it.
   With ``pressure_rms`` > 0 the spread holds the supply pressure's offset too: the reference
   is run again at p_0 (1 +- PRESSURE_STEP) for the lift's sensitivity to p_0 on either side
   (``Reference.lift_dp``; the landing can change its contacts within a step, so the two
   differ), and the estimate's responses to those lift deviations at one ``pressure_rms`` are
   added as the mean of their outer products (:func:`pressure_spread`).

All matrices work in scaled coordinates (each state per its scale, the current per i_max).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cache

import casadi as ca
import numpy as np

from camless.errors import InputError
from camless.optimisation.ocp import smoothing_widths
from camless.optimisation.pipeline import Optimum
from camless.physics import model
from camless.physics.model import IX, NX
from camless.problem.feedback import Controller, Sensor, read_feedback
from camless.problem.parameters import Problem, parse_quantity
from camless.simulation.current import CurrentTable
from camless.simulation.simulator import Sampled, SimResult, Simulator

IY, IV = IX["y"], IX["v"]
CONTACT_MODES = ("seat", "buffer")
FLIGHT, SEAT, BUFFER = 0, 1, 2  # contact code of the reference at an instant
PROCESS_TIME = 1e-3  # s: the time base of [controller] process_noise (per sqrt(ms))
PRESSURE_STEP = 1e-3  # share of p_0: the step of the reference's lift sensitivity to p_0


def ff_range(table: CurrentTable, t: np.ndarray) -> np.ndarray:
    """(m, 2): the least and the largest feedforward current [A] over each interval of the
    instants t (its knots inside and its ends): the correction, linear over an interval, keeps
    the drive's current within the limits only if it keeps them there."""
    lo, hi = np.empty(len(t) - 1), np.empty(len(t) - 1)
    for k, (a, b) in enumerate(zip(t[:-1], t[1:])):
        inner = table.i[(table.t > a) & (table.t < b)]
        ends = table(np.array([a, b]))
        lo[k], hi[k] = (
            min(ends.min(), inner.min(initial=np.inf)),
            max(ends.max(), inner.max(initial=-np.inf)),
        )
    return np.column_stack([lo, hi])


def feedback_of(prob: Problem) -> tuple[Sensor, Controller]:
    """The problem's [sensor] and [controller] (their defaults if the problem has none)."""
    if prob.sensor is not None and prob.controller is not None:
        return prob.sensor, prob.controller
    return read_feedback(None, None, prob.drive, prob.path, parse_quantity)


@dataclass
class Reference:
    """The reference on the controller grid: instants t [s] (n,), states (n, 8), feedforward
    current [A] at the instants, contact code (FLIGHT / SEAT / BUFFER), the run (None for a
    design read from a folder) and the lift's sensitivity to the supply pressure [m/Pa] at the
    instants, (n, 2): from a step up and a step down (None: not computed; the deadband's
    ``pressure_rms`` needs it)."""

    t: np.ndarray
    states: np.ndarray
    current: np.ndarray
    contact: np.ndarray
    run: SimResult | None = None
    lift_dp: np.ndarray | None = None


@dataclass
class Design:
    """A designed controller: the reference, scales, discrete model, LQR and Kalman gains.

    Shapes (n instants, m = n - 1 intervals, d = delay in samples): ``Phi`` (m, 8, 8), ``G1``,
    ``G2``, ``Gd`` (m, 8); ``K`` (m, 2, 9): (c_k+1 / i_max, u_k) = -K_k (dx_k / scale,
    c_k / i_max), u_k the rate of the reference's clock; ``L`` (n, 8 + d): the Kalman gain of
    the observer state (dx_k / scale, lifts of the d instants before).
    """

    prob: Problem
    sensor: Sensor
    controller: Controller
    table: CurrentTable  # the feedforward current
    ref: Reference
    scale: np.ndarray  # (8,) per state
    Phi: np.ndarray
    G1: np.ndarray
    G2: np.ndarray
    Gd: np.ndarray
    K: np.ndarray
    H: np.ndarray
    M: np.ndarray
    L: np.ndarray
    delay: int
    i_scale: float  # A: the current scale (the design drive's i_max)
    y_max: float  # m: the design drive's stroke
    wall_s: dict
    # derived from the fields above, so that a copy with another table, sensor or controller
    # (dataclasses.replace) derives its own
    ff: np.ndarray = field(init=False, repr=False)  # (m, 2) ff_range of the table per interval
    noise: np.ndarray | None = field(init=False, repr=False)  # (m, 2, 2) noise_spread (deadband)

    def __post_init__(self):
        self.ff = ff_range(self.table, self.ref.t)
        self.noise = None
        ctl = self.controller
        if ctl.deadband > 0:
            self.noise = noise_spread(self.Phi, self.L, self.M, self.sensor, self.scale, self.delay)
        if ctl.deadband > 0 and ctl.pressure_rms > 0:
            if self.ref.lift_dp is None:
                raise InputError(
                    "the deadband's pressure_rms needs the reference's lift sensitivity to p_0",
                    f"{self.prob.path}: [controller] pressure_rms",
                    "design it with camless.control.design (it computes the sensitivity)",
                )
            dy = self.ref.lift_dp * ctl.pressure_rms / self.scale[IY]
            self.noise = self.noise + pressure_spread(self.Phi, self.L, self.M, dy, self.delay)

    @property
    def dt(self) -> float:
        return self.controller.dt


@cache
def _jacobians(flow_force: str) -> ca.Function:
    """(A, B) = d rhs / d s, d rhs / d i of the smooth model, as one CasADi function."""
    mf = model.build("smooth", flow_force)
    s, i = ca.SX.sym("s", NX), ca.SX.sym("i")
    pc, par, w = ca.SX.sym("pc"), ca.SX.sym("par", len(model.PARAM_NAMES)), ca.SX.sym("w", 4)
    rhs, _ = mf.f(s, i, pc, par, w)
    return ca.Function("AB", [s, i, pc, par, w], [ca.jacobian(rhs, s), ca.jacobian(rhs, i)])


def linearise(prob: Problem, widths, states: np.ndarray, current, p_cyl):
    """A (n, 8, 8) and B (n, 8) of the smooth model at n points (SI)."""
    n = len(states)
    f = _jacobians(prob.flow_force).map(n)
    par = model.param_vector(prob)
    A, B = f(states.T, np.asarray(current)[None, :], np.asarray(p_cyl)[None, :], par, widths)
    A = np.array(A).reshape(NX, n, NX).transpose(1, 0, 2)  # CasADi: horizontal concatenation
    return A, np.array(B).T


def reference(prob: Problem, table: CurrentTable, dt: float, sim: Simulator | None = None):
    """The table's exact run with a zero correction, sampled at its controller instants."""
    ts, xs = [], []

    def record(t, s):
        ts.append(t)
        xs.append(s)
        return 0.0

    run = (sim or Simulator(prob)).run(table, sampled=Sampled(dt, record))
    t, states = np.array(ts), np.array(xs)
    last = run.states[-1]
    t, states = np.append(t, run.t[-1]), np.vstack([states, last])
    return Reference(t, states, table(t), _contact(run, t), run)


def _contact(run: SimResult, t: np.ndarray) -> np.ndarray:
    """The reference valve's contact at every instant, from the run's events."""
    code = np.full(len(t), SEAT)  # seated from the start to the lift-off
    for e in run.events:
        k = np.searchsorted(t, e["t"], side="right")
        if e["kind"] in ("liftoff", "leave_buffer", "valve_slip"):
            code[k:] = FLIGHT
        elif e["kind"] == "seat_impact":
            code[k:] = SEAT
        elif e["kind"] == "buffer_impact":
            code[k:] = BUFFER
    return code


def scales(prob: Problem, ref: Reference) -> np.ndarray:
    """Scale of each state: the reference's peak |value| for the armature and the velocities,
    the strokes for spool and lift, the supply pressure for the chambers."""
    d, p0 = prob.drive, prob.scenario.p_0
    peak = np.max(np.abs(ref.states), axis=0)
    sc = peak.copy()
    sc[IX["x"]], sc[IX["y"]] = d["x_max"], d["y_max"]
    sc[IX["p_A"]] = sc[IX["p_B"]] = p0
    return np.where(sc > 0, sc, 1.0)


def discretise(A: np.ndarray, B: np.ndarray, dt: float):
    """Phi, G1, G2 of every interval (first-order hold of the input): A, B (n, ...) at the
    instants, averaged over each interval's ends; one batched matrix exponential."""
    Am, Bm = 0.5 * (A[1:] + A[:-1]), 0.5 * (B[1:] + B[:-1])
    m = len(Am)
    M = np.zeros((m, NX + 2, NX + 2))
    M[:, :NX, :NX] = Am * dt
    M[:, :NX, NX] = Bm * dt
    M[:, NX, NX + 1] = 1.0
    E = expm_batch(M)
    return E[:, :NX, :NX], E[:, :NX, NX], E[:, :NX, NX + 1]


TAYLOR_ORDER = 14  # terms of the scaled exponential's series: below 1e-17 at norm 1/2


def expm_batch(M: np.ndarray) -> np.ndarray:
    """exp of every matrix of a stack (m, n, n): scaling, Taylor series, squaring, batched.

    Each matrix is scaled by 2^-s to a 1-norm of at most 1/2 (its own s), where the truncated
    series is exact to rounding; the squarings run for all matrices at once, a matrix whose s
    is smaller is held until its turn. scipy.linalg.expm takes one Pade approximant per matrix
    (about 5 ms each for these stiff 10x10 ones against ~0.02 ms here)."""
    norm = np.abs(M).sum(axis=1).max(axis=1)
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.5))).astype(int)
    X = M / (2.0**s)[:, None, None]
    n = M.shape[-1]
    E = np.broadcast_to(np.eye(n), M.shape).copy()
    term = E.copy()
    for k in range(1, TAYLOR_ORDER + 1):
        term = term @ X / k
        E += term
    for step in range(int(s.max(initial=0))):
        due = s > step
        E[due] = E[due] @ E[due]
    return E


def landing_weights(ref: Reference, ctl: Controller) -> np.ndarray:
    """The extra velocity weight at every instant: weight_landing within landing_time before
    each impact of the reference (seat or buffer), else 0."""
    w = np.zeros(len(ref.t))
    for e in ref.run.events:
        if e["kind"] in ("seat_impact", "buffer_impact"):
            w[(ref.t <= e["t"]) & (ref.t >= e["t"] - ctl.landing_time)] = ctl.weight_landing
    return w


def lqr_gains(Phi, G1, G2, Gd, ctl: Controller, landing: np.ndarray | None = None) -> np.ndarray:
    """K (m, 2, 9) of the regulator state (dx_k, c_k) and the decisions (c_k+1, u_k) (scaled),
    backwards, with the cost to go's Hessian H (m, 2, 2) and gradient M (m, 2, 9) of the
    decisions (the limits re-solve with them); ``Gd`` (m, 8): the deviation's response to the clock rate u_k; ``landing``: the
    extra velocity weight per instant (landing_weights)."""
    m = len(Phi)
    q = np.zeros(NX)
    q[IX["y"]], q[IX["v"]] = ctl.weight_lift, ctl.weight_velocity
    q[IX["x"]] = ctl.weight_spool
    q[IX["p_A"]] = q[IX["p_B"]] = ctl.weight_pressure
    r, s = ctl.weight_current, ctl.weight_rate
    Qz = np.diag(np.append(q, s))
    R = np.diag([r + s, ctl.weight_clock])
    N = np.zeros((NX + 1, 2))
    N[NX, 0] = -s  # the change of the correction: s (c_k+1 - c_k)^2
    P = Qz.copy()
    K = np.empty((m, 2, NX + 1))
    H = np.empty((m, 2, 2))  # the decisions' Hessian of the cost to go
    F = np.zeros((NX + 1, NX + 1))
    G = np.zeros((NX + 1, 2))
    G[NX, 0] = 1.0
    extra = np.zeros(m + 1) if landing is None else landing
    for k in range(m - 1, -1, -1):
        P[IV, IV] += extra[k + 1]
        F[:NX, :NX] = Phi[k]
        F[:NX, NX] = G1[k] - G2[k]
        G[:NX, 0], G[:NX, 1] = G2[k], Gd[k]
        PG = P @ G
        Hk = R + G.T @ PG
        H[k] = 0.5 * (Hk + Hk.T)  # symmetric to the bit: its tables hold one off-diagonal
        K[k] = np.linalg.solve(H[k], G.T @ P @ F + N.T)
        P = Qz + F.T @ P @ F - (F.T @ PG + N) @ K[k]
        P = 0.5 * (P + P.T)
    return K, H, gradient(H, K)


def gradient(H: np.ndarray, K: np.ndarray) -> np.ndarray:
    """M = H K per instant: the cost to go's gradient per regulator state, from the stored
    gains (one formula for a design and for one read back from its tables)."""
    return np.einsum("kij,kjl->kil", H, K)


def clock_response(ref: Reference, scale: np.ndarray) -> np.ndarray:
    """Gd (m, 8): the change of the deviation from the reference over an interval per unit of
    the clock rate u (the reference runs at 1 + u): minus the reference's own step (scaled)."""
    return -np.diff(ref.states, axis=0) / scale


def observer(Phi, sen: Sensor, ctl: Controller, scale: np.ndarray, delay: int, x0_var):
    """Kalman gains L (n, 8 + delay) of the observer state (dx_k, y_k-1, .., y_k-delay), scaled.

    The reading at t_k is y_k-delay; the offline recursion: gain, update, prediction.
    """
    m, no = len(Phi), NX + delay
    r_meas, H = _reading(sen, scale, delay)
    w = np.zeros(no)
    w[:NX] = ctl.process_noise**2 * ctl.dt / PROCESS_TIME
    P = np.diag(np.append(x0_var, np.zeros(delay)))
    L = np.empty((m + 1, no))
    F = np.zeros((no, no))
    for k in range(m + 1):
        PH = P @ H
        L[k] = PH / (H @ PH + r_meas)
        P = P - np.outer(L[k], PH)
        if k == m:
            break
        _observer_matrix(F, Phi[k], delay)
        P = F @ P @ F.T + np.diag(w)
        P = 0.5 * (P + P.T)
    return L


def reading_row(delay: int) -> int:
    """The row of the observer state (dx, y_k-1, .., y_k-delay) a reading reports: the lift
    ``delay`` instants old (the deviation's own lift without delay)."""
    return NX + delay - 1 if delay else IY


def _reading(sen: Sensor, scale: np.ndarray, delay: int) -> tuple[float, np.ndarray]:
    """The reading's variance (noise and quantisation, per y_max^2) and the observer state's
    row it reads, as a vector."""
    h = np.zeros(NX + delay)
    h[reading_row(delay)] = 1.0
    return (sen.noise**2 + sen.resolution**2 / 12.0) / scale[IY] ** 2, h


def noise_spread(Phi, L, M, sen: Sensor, scale: np.ndarray, delay: int) -> np.ndarray:
    """(m, 2, 2): the covariance of the regulator's gradient M_k (dx_k, 0) over the estimate
    dx_k of a drive that follows its reference, whose readings are the sensor's noise alone.

    That estimate moves by the observer's update only: xi+ = (I - L_k h') xi + L_k v_k after
    the reading, then xi = F_k xi (the prediction, no correction applied); v is the reading's
    noise (variance noise^2 + resolution^2 / 12 per y_max^2), h picks the reading's lift.
    """
    m, no = len(Phi), NX + delay
    r_meas, h = _reading(sen, scale, delay)
    S = np.zeros((no, no))
    F = np.zeros((no, no))
    out = np.empty((m, 2, 2))
    for k in range(m):
        A = np.eye(no) - np.outer(L[k], h)
        S = A @ S @ A.T + r_meas * np.outer(L[k], L[k])
        Mx = M[k][:, :NX]
        out[k] = Mx @ S[:NX, :NX] @ Mx.T
        _observer_matrix(F, Phi[k], delay)
        S = F @ S @ F.T
    return out


def pressure_spread(Phi, L, M, dy: np.ndarray, delay: int) -> np.ndarray:
    """(m, 2, 2): the covariance of the regulator's gradient M_k (dx_k, 0) over the estimate
    dx_k of a drive whose lift deviates from the reference's by one of the columns of dy
    (n, j) (scaled), each as likely: the lift's deviations under supply-pressure offsets of
    one rms.

    The estimate follows the observer's recursion on those readings (each ``delay`` instants
    old), no correction applied: xi+ = xi + L_k (dy_k-d - h' xi), then xi = F_k xi; its
    gradients g_k give the covariance mean(g_k g_k').
    """
    m, no = len(Phi), NX + delay
    h = np.zeros(no)
    h[reading_row(delay)] = 1.0
    xi = np.zeros((no, dy.shape[1]))
    F = np.zeros((no, no))
    out = np.empty((m, 2, 2))
    for k in range(m):
        xi = xi + np.outer(L[k], dy[max(k - delay, 0)] - h @ xi)
        g = M[k][:, :NX] @ xi[:NX]
        out[k] = g @ g.T / dy.shape[1]
        _observer_matrix(F, Phi[k], delay)
        xi = F @ xi
    return out


def lift_sensitivity(prob: Problem, table: CurrentTable, ref: Reference, dt: float) -> np.ndarray:
    """(n, 2): the reference lift's sensitivity to the supply pressure [m/Pa] at its instants,
    from the table run again at p_0 (1 + PRESSURE_STEP) and at p_0 (1 - PRESSURE_STEP) on the
    controller grid dt [s]: each lift's difference from the reference's per its step."""
    p_0 = prob.scenario.p_0
    out = np.empty((len(ref.t), 2))
    for j, dp in enumerate((p_0 * PRESSURE_STEP, -p_0 * PRESSURE_STEP)):
        other = reference(prob.with_operating_point(p_0=p_0 + dp), table, dt)
        out[:, j] = (np.interp(ref.t, other.t, other.states[:, IY]) - ref.states[:, IY]) / dp
    return out + 0.0  # no negative zeros in the tables


def _observer_matrix(F: np.ndarray, Phi: np.ndarray, delay: int) -> np.ndarray:
    """The observer's transition (in place): the drive's Phi and the shift of the lifts."""
    F[:] = 0.0
    F[:NX, :NX] = Phi
    if delay:
        F[NX, IY] = 1.0
        for j in range(1, delay):
            F[NX + j, NX + j - 1] = 1.0
    return F


def scaled(A: np.ndarray, B: np.ndarray, scale: np.ndarray, i_scale: float):
    """A, B in scaled coordinates (states per scale, current per i_scale): the SI matrices
    span 1e-12 .. 1e11, the scaled ones a few decades (the exponential's accuracy)."""
    S, Si = scale, 1.0 / scale
    return A * Si[None, :, None] * S[None, None, :], B * Si * i_scale


def design(opt: Optimum, prob: Problem | None = None, sim: Simulator | None = None) -> Design:
    """The controller of an optimum on its problem's [sensor] and [controller] (or ``prob``'s:
    the same drive and operating point, other sensor or controller settings)."""
    prob = opt.prob if prob is None else prob
    sen, ctl = feedback_of(prob)
    wall = {}
    t0 = time.perf_counter()
    ref = reference(prob, opt.table, ctl.dt, sim)
    if ctl.deadband > 0 and ctl.pressure_rms > 0:
        ref.lift_dp = lift_sensitivity(prob, opt.table, ref, ctl.dt)
    wall["reference_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    widths = smoothing_widths(prob, int(opt.result.smoothing["level"]))
    pc = Simulator(prob).p_cyl(ref.t)
    A, B = linearise(prob, widths, ref.states, ref.current, pc)
    held = ref.contact != FLIGHT
    A[held, IY, :] = A[held, IV, :] = 0.0
    B[held, IY] = B[held, IV] = 0.0
    sc = scales(prob, ref)
    Phi, G1, G2 = discretise(*scaled(A, B, sc, prob.drive["i_max"]), ctl.dt)
    delay = round(sen.delay / ctl.dt)
    Gd = clock_response(ref, sc)
    K, H, M = lqr_gains(Phi, G1, G2, Gd, ctl, landing_weights(ref, ctl))
    x0_var = np.full(NX, ctl.process_noise**2)
    L = observer(Phi, sen, ctl, sc, delay, x0_var)
    wall["gains_s"] = time.perf_counter() - t0
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(L))):
        raise InputError(
            "the controller design has no finite gains",
            f"{prob.path}: [controller]",
            "check the [controller] weights (positive, e.g. the defaults)",
        )
    d = prob.drive
    return Design(
        prob,
        sen,
        ctl,
        opt.table,
        ref,
        sc,
        Phi,
        G1,
        G2,
        Gd,
        K,
        H,
        M,
        L,
        delay,
        d["i_max"],
        d["y_max"],
        wall,
    )
