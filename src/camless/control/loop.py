"""The designed controller in the loop: the sensor, the observer, the regulator, the limits.

:class:`Feedback` is the policy of a sampled exact run
(camless.simulation.simulator.Sampled): at every instant t_k it reads the lift (seeded white
noise, quantisation, the reading d samples old), updates the Kalman estimate of the deviation
from the reference, decides the correction c_k+1 and the rate u_k of the reference's clock
((c_k+1, u_k) = -K_k (dx_k, c_k), re-solved on the cost to go where the commanded current
would leave +-current_limit or change faster than slew), and predicts the estimate with the
values actually applied (anti-windup: the observer and the regulator's state carry the limited
values, so nothing winds up). With a ``deadband`` the regulator sees the estimate's gradient
only beyond that many standard deviations of what the sensor noise alone gives it.

Contacts: while the reference valve is on the seat or the buffer the design holds lift and
velocity (control.design); once the valve has flown (a reading above half the stroke) and a
reading is back within the sensor's noise of the seat, the valve has landed and the feedback is
off for the rest of the run: the correction returns to zero at the slew limit and the
feedforward's holding current keeps the valve shut.

:func:`simulate` runs a design on a drive (its own nominal one, or any other: a drawn or
perturbed problem, its table shifted and scaled as the amplifier plays it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from camless.control.design import IY, Design, reading_row
from camless.physics.model import NX
from camless.problem.parameters import Problem
from camless.simulation.checks import check_run
from camless.simulation.current import I_MAX_TOL, SLEW_TOL, CurrentTable
from camless.simulation.run import CommandRun, run_figures
from camless.simulation.simulator import Sampled, SimResult, Simulator

CONTACT_SIGMAS = 4.0  # a reading within this many noise rms (plus one step) of 0 is the seat
FF_DU = 0.1  # clock-rate step of the feedforward's slope over one sample
GATE_FLOOR = 1e-9  # the deadband's spread is regularised by this share of its trace


@dataclass
class Log:
    """Per instant: time [s], reading [m], correction decided [A], whether feedback was on."""

    t: list = field(default_factory=list)
    reading: list = field(default_factory=list)
    c: list = field(default_factory=list)
    on: list = field(default_factory=list)


class Feedback:
    """The sampled controller of a design; ``rng`` draws the sensor noise (None: no noise), the
    correction reaches the drive times ``gain`` (the amplifier's gain error).

    The reference runs on its own clock tau = t + delta, delta moved by the regulator's clock
    input (within +-clock_shift): the estimate's deviation, the gains and the feedforward are
    taken at tau, so the clock shifts the optimum's whole schedule (its braking included)
    within the current's limits.
    """

    def __init__(self, des: Design, rng: np.random.Generator | None = None, gain: float = 1.0):
        self.des, self.rng, self.gain = des, rng, gain
        self.track = _Track(des)
        self.xi = np.zeros(NX + des.delay)  # observer estimate (deviation at tau), scaled
        self.i_now = float(des.ref.current[0])  # commanded current at t_k [A]
        self.delta = 0.0  # s, the reference's clock minus the run's
        self.taus: list[float] = []  # tau of every instant
        self.readings: list[float] = []
        self.k = 0
        self.flown = False
        self.on = True
        sen = des.sensor
        self.contact = CONTACT_SIGMAS * sen.noise + sen.resolution
        self.log = Log()

    def read(self, y: float) -> float:
        """The sensor's reading of lift y [m]: noise, then quantisation."""
        return float(self.des.sensor.read(y, self.rng))

    def __call__(self, t: float, s: np.ndarray) -> float:
        des, k, d = self.des, self.k, self.des.delay
        if k >= len(des.K):  # past the reference's last interval: hold the correction
            return (self.i_now - des.ref.current[-1]) * self.gain
        tau = des.ref.t[k] + self.delta
        self.taus.append(tau)
        self.readings.append(self.read(float(s[IY])))
        j = max(k - d, 0)
        m = self.readings[j]  # the reading taken at t_k-d
        self._update(self.track.index(tau), (m - self.track.lift(self.taus[j])) / des.scale[IY])
        self.flown |= m > 0.5 * des.y_max
        if self.flown and m <= self.contact:
            self.on = False
        i_next = self._command(self.track.index(tau), tau)
        c_next = i_next - des.ref.current[k + 1]  # the correction of the table at t_k+1
        log = self.log
        log.t.append(t)
        log.reading.append(m)
        log.c.append(c_next)
        log.on.append(self.on)
        self.k = k + 1
        return c_next * self.gain

    def _update(self, j: int, measured: float) -> None:
        h = self.xi[reading_row(self.des.delay)]
        self.xi += self.des.L[j] * (measured - h)

    def _command(self, j: int, tau: float) -> float:
        """The current at t_k+1 [A] and the clock's step: feedforward at the next clock time
        plus the regulator's correction, within the slew and current limits; the observer
        predicts with the values applied."""
        des, ctl, i_s = self.des, self.des.controller, self.des.i_scale
        c_now = (self.i_now - des.table(tau)) / i_s  # the correction at tau, scaled
        # the limits as a table's checks take them (an optimum's current sits on them)
        step = ctl.slew * ctl.dt * (1 + SLEW_TOL)
        lim, k = ctl.current_limit * (1 + I_MAX_TOL), self.k
        # the drive's current over this interval and the next within the limit (the correction
        # is linear between the instants, the table may peak inside)
        ff = des.ff[k : k + 2]
        base = float(des.ref.current[k + 1])
        lo = max(self.i_now - step, base - lim - ff[:, 0].min())
        hi = min(self.i_now + step, base + lim - ff[:, 1].max())
        if self.on:
            g = des.M[j] @ np.append(self.xi[:NX], c_now)
            if ctl.deadband > 0:  # the estimate's part shrunk by the deadband
                g_x = des.M[j][:, :NX] @ self.xi[:NX]
                g -= (1.0 - self._kept(j, g_x)) * g_x
            # the clock's rate within its bound and within the bound of its offset
            u_lo = max(-ctl.clock_rate, min(0.0, (-ctl.clock_shift - self.delta) / des.dt))
            u_hi = min(ctl.clock_rate, max(0.0, (ctl.clock_shift - self.delta) / des.dt))
            t_next = float(des.ref.t[k + 1]) + self.delta  # the clock at t_k+1 for u = 0
            u, i_cmd = _limited(des.H[j], g, t_next, des, lo, hi, u_lo, u_hi)
        else:
            u = 0.0
            i_cmd = min(max(float(des.ref.current[self.k + 1]), lo), hi)
        tau_next = float(des.ref.t[k + 1]) + self.delta + des.dt * u
        self._predict(j, c_now, (i_cmd - des.table(tau_next)) / i_s, u)
        self.delta += des.dt * u
        self.i_now = i_cmd
        return i_cmd

    def _kept(self, j: int, g: np.ndarray) -> float:
        """The share of the estimate's gradient g the regulator acts on: 1 - n / z beyond the
        deadband, 0 within it, z = g's size in standard deviations of its noise-only spread
        (des.noise), n = deadband."""
        S = self.des.noise[j]
        S = S + (GATE_FLOOR * np.trace(S) + np.finfo(float).tiny) * np.eye(2)
        z = float(np.sqrt(max(g @ np.linalg.solve(S, g), 0.0)))
        return max(0.0, 1.0 - self.des.controller.deadband / z) if z > 0 else 0.0

    def _predict(self, j: int, c_now: float, c_next: float, u: float) -> None:
        des, d, xi = self.des, self.des.delay, self.xi
        y_now = xi[IY]
        x = des.Phi[j] @ xi[:NX] + (des.G1[j] - des.G2[j]) * c_now + des.G2[j] * c_next
        x += des.Gd[j] * u
        if d:
            xi[NX + 1 : NX + d] = xi[NX : NX + d - 1].copy()
            xi[NX] = y_now
        xi[:NX] = x


def _limited(H, g, t_next: float, des: Design, lo: float, hi: float, u_lo: float, u_hi: float):
    """(u, current [A]) minimising the cost to go 0.5 w'Hw + g'w over w = (c, u) (scaled)
    within u_lo <= u <= u_hi and lo <= ff(t_next + dt u) + c i_max <= hi: the unconstrained
    minimiser, else the best of the current on either bound (ff linear in u over the step)."""
    i_s, dt = des.i_scale, des.dt
    ff0 = float(des.table(t_next))
    slope = (des.table(t_next + dt * FF_DU) - ff0) / FF_DU  # d ff / d u [A]

    def current(c, u):
        return ff0 + slope * u + c * i_s

    c, u = -np.linalg.solve(H, g)
    u = min(max(u, u_lo), u_hi)
    c = -(g[0] + H[0, 1] * u) / H[0, 0]
    i = current(c, u)
    if lo <= i <= hi:
        return u, i
    bound = hi if i > hi else lo
    # c = (bound - ff0 - slope u) / i_s: a quadratic in u alone
    a0, a1 = (bound - ff0) / i_s, -slope / i_s
    quad = H[0, 0] * a1**2 + 2 * H[0, 1] * a1 + H[1, 1]
    lin = g[0] * a1 + g[1] + H[0, 0] * a0 * a1 + H[0, 1] * a0
    u = -lin / quad if quad > 0 else 0.0
    u = min(max(u, u_lo), u_hi)
    return u, min(max(current(a0 + a1 * u, u), lo), hi)


class _Track:
    """The reference at any time tau [s]: states (linear between the instants) and the index
    of the instant nearest tau."""

    def __init__(self, des: Design):
        self.t, self.x = des.ref.t, des.ref.states
        self.t0, self.dt, self.m = float(des.ref.t[0]), des.dt, len(des.K)

    def index(self, tau: float) -> int:
        return min(max(int(round((tau - self.t0) / self.dt)), 0), self.m - 1)

    def _at(self, tau: float, cols):
        t = self.t
        k = min(max(int(np.searchsorted(t, tau, side="right")) - 1, 0), len(t) - 2)
        w = min(max((tau - t[k]) / (t[k + 1] - t[k]), 0.0), 1.0)
        return (1.0 - w) * self.x[k, cols] + w * self.x[k + 1, cols]

    def lift(self, tau: float) -> float:
        return float(self._at(tau, IY))


@dataclass
class ClosedLoop:
    """A closed-loop exact run: the simulation (current = feedforward plus correction) and the
    controller's log."""

    run: SimResult
    log: Log

    @property
    def figures(self) -> dict:
        return self.run.figures

    def feedback_peak(self) -> float:
        """Largest |correction| the controller decided [A]."""
        return float(np.max(np.abs(self.log.c))) if self.log.c else 0.0


def simulate(
    des: Design,
    prob: Problem | None = None,
    table: CurrentTable | None = None,
    seed: int | list[int] | None = 0,
    gain: float = 1.0,
    sim: Simulator | None = None,
) -> ClosedLoop:
    """The design in the loop of the exact simulator on ``prob`` (default: the design's drive)
    with the feedforward ``table`` as the amplifier plays it (default: the design's); ``seed``
    seeds the sensor noise (None: a noise-free sensor), ``gain`` scales the correction."""
    prob = des.prob if prob is None else prob
    table = des.table if table is None else table
    rng = None if seed is None else np.random.default_rng(seed)
    fb = Feedback(des, rng, gain)
    run = (sim or Simulator(prob)).run(table, sampled=Sampled(des.dt, fb))
    return ClosedLoop(run, fb.log)


class Runner:
    """The closed loop as the run of one Monte Carlo sample (the ``runner`` of
    camless.robustness.montecarlo): ``runner(prob, table, inputs) -> SimResult`` runs the
    design on the drawn drive with the drawn table; the amplifier's drawn gain error scales the
    correction as it scales the table, and the sensor noise is seeded from the inputs (the same
    sample draws the same noise in any process and chunk). ``noise_per_drive`` False: every
    drive gets the one noise sequence of ``seed`` (a search along one input then sees the
    input's effect, not another noise sequence at each step)."""

    def __init__(self, des: Design, seed: int = 0, noise_per_drive: bool = True):
        self.des, self.seed, self.noise_per_drive = des, seed, noise_per_drive

    def __call__(self, prob: Problem, table: CurrentTable, inputs: dict) -> SimResult:
        values = np.array([inputs[k] for k in sorted(inputs)], dtype=float)
        seed = [self.seed, *values.view(np.uint32).tolist()] if self.noise_per_drive else self.seed
        gain = 1.0 + inputs.get("amp_gain", 0.0)
        return simulate(self.des, prob, table, seed=seed, gain=gain).run


def command_run(prob: Problem, des: Design, seed: int | None = 0, label: str = "closed loop"):
    """A closed-loop run on ``prob`` as a CommandRun (figures, limit checks; what ``camless
    simulate --command FOLDER`` writes and prints), the current being what the drive got."""
    wall = time.perf_counter()
    cl = simulate(des, prob, seed=seed)
    checks = check_run(prob, cl.run)
    table = CurrentTable(cl.run.t, cl.run.current)
    info = dict(
        command=label,
        wall_s=time.perf_counter() - wall,
        sim_wall_s=cl.run.wall_s,
        feedback_peak_A=cl.feedback_peak(),
        sensor_seed=seed,
    )
    return CommandRun(
        prob, label, table, cl.run, run_figures(prob, cl.run, checks), checks, info=info
    )
