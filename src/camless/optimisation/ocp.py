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

The mesh lives in camless.optimisation.mesh, the NLP's blocks, constraints, bounds and
parameters in camless.optimisation.transcription; this module solves it (starts, retries,
results) and re-exports the names its callers use.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from camless.errors import InfeasibleError, SolverError
from camless.optimisation.mesh import (
    DEFAULT_PHASES,
    DWELL_END_PERIODS,
    REFINE_PER_PERIOD,
    TAU_STROKE,
    Mesh,
    dwell_grading,
    flight_fractions,
    hydraulic_period,
    refined_intervals,
    stroke_zone,
)
from camless.optimisation.transcription import (
    IPOPT_OPTS,
    IZ_I,
    OBJ_REF_INTERVALS,
    SEAT_APPROACH,
    Transcription,
    bounds,
    braking_intervals,
    instance_build_seconds,
    parameters,
    rate_scale,
    transcription,
    transcription_of,
    variable_scale,
)
from camless.physics import model
from camless.physics.model import IX, NX
from camless.physics.timing import cam_time_area, ceiling_time_area, max_piston_speed, window_time
from camless.problem.parameters import Problem
from camless.simulation.current import CurrentTable

__all__ = [
    "AT_BUFFER_TOL",
    "DEFAULT_PHASES",
    "DWELL_END_PERIODS",
    "HOMOTOPY_OPTS",
    "IPOPT_OPTS",
    "NEAR_OPTS",
    "OBJ_REF_INTERVALS",
    "REFINE_PER_PERIOD",
    "RETRYABLE",
    "SEAT_APPROACH",
    "SUCCESS",
    "TAU_STROKE",
    "WARM_OPTS",
    "Mesh",
    "OcpResult",
    "Transcription",
    "bounds",
    "dwell_grading",
    "feasibility_precheck",
    "flight_fractions",
    "guess_phases",
    "hydraulic_period",
    "instance_build_seconds",
    "least_opening_energy",
    "parameters",
    "rate_scale",
    "refined_intervals",
    "result_of",
    "smoothing_widths",
    "solve",
    "stroke_zone",
    "transcription",
    "transcription_of",
    "variable_scale",
]

WARM_OPTS = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-4,
    "warm_start_bound_push": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
}
# a solve from a nearby solution without its multipliers (the uniform mesh's coarse-to-fine
# step of a cold start, a neighbour's optimum on either mesh): Ipopt's adaptive barrier keeps
# its free mode. Its default globalization (kkt-error) falls back to the monotone mode next to
# the optimum, resets mu from 1e-9 to about 3e-4 and wanders for tens of iterations
# (docs/optimisation.md, section 6). Not for every solve: on the refined mesh's polish and on
# several cold and buffer-phase solves the free mode alone converges slower or not at all.
NEAR_OPTS = {"adaptive_mu_globalization": "never-monotone-mode"}
# warm start from the same operating point at a coarser smoothing level (the homotopy): the
# solution moves little, so start closer to the boundary than WARM_OPTS does
HOMOTOPY_OPTS = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-6,
    "warm_start_bound_push": 1e-8,
    "warm_start_mult_bound_push": 1e-8,
}
# the retry's second stage: back to the requested level from the coarser level's optimum
RETRY_WARM_OPTS = {"warm_start_init_point": "yes", "mu_init": 1e-4}
RETRY_ITER_FACTOR = 3  # the retry that continues from the last iterate: this times max_iter
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
RETRYABLE = (
    "Maximum_Iterations_Exceeded",
    "Restoration_Failed",
    "Error_In_Step_Computation",
    "Invalid_Number_Detected",
    "Maximum_CpuTime_Exceeded",
    "Search_Direction_Becomes_Too_Small",
    "Not_Enough_Degrees_Of_Freedom",
)
INFEASIBLE = "Infeasible_Problem_Detected"
# a lift within this share of y_max is at the buffer (the stroke shares of a run, hovering);
# an NLP lift within BUFFER_CONTACT_TOL of it touches the buffer (its buffer impact speed)
AT_BUFFER_TOL = 1e-3
# [ocp] feedback_margin: warm re-solves that move the braking phases to the solution's own
# buffer arrival (the first solve takes them from its start point's)
BRAKE_UPDATES = 3
BUFFER_CONTACT_TOL = 1e-6
# the cold guess without a run: at the cam's peak speed the spool and the current stand at
# this share of their limits and the chamber pressures GUESS_PRESSURE_SWING of the
# supply-to-return difference away from their mean
GUESS_DRIVE_SHARE = 0.8
GUESS_PRESSURE_SWING = 0.3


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
    widths = np.array([o["eps_v"], o["eps_xd"], o["eps_p"], o["eps_x"]])
    return widths * o["homotopy_factor"] ** level


def guess_phases(prob: Problem, run) -> tuple[float, float]:
    """(tau_open, tau_close) of a run (.t, .states): the shares of the window before the lift
    first comes within AT_BUFFER_TOL of y_max and after it last leaves there (TAU_STROKE-bounded;
    DEFAULT_PHASES if it never gets there)."""
    T = window_time(prob.scenario.window_deg, prob.scenario.rpm)
    y = run.states[:, IX["y"]]
    near = np.where((y >= prob.drive["y_max"] * (1 - AT_BUFFER_TOL)) & (run.t >= 0) & (run.t <= T))[
        0
    ]
    if near.size == 0:
        return DEFAULT_PHASES
    lo, hi = TAU_STROKE
    return (
        float(np.clip(run.t[near[0]] / T, lo, hi)),
        float(np.clip(1.0 - run.t[near[-1]] / T, lo, hi)),
    )


def _sampled_guess(prob: Problem, guess, t: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """The run ``guess`` (.t, .states, .current) on the NLP's times ``t`` (SI, (n, NZ)), on
    the seat at rest outside the window."""
    Z = np.column_stack(
        [np.interp(t, guess.t, guess.states[:, k]) for k in range(NX)]
        + [np.interp(t, guess.t, guess.current)]
    )
    Z[:, IX["y"]] = np.where(inside, np.clip(Z[:, IX["y"]], 0.0, prob.drive["y_max"]), 0.0)
    Z[~inside, IX["v"]] = 0.0
    return Z


def _cam_guess(prob: Problem, s_hold: np.ndarray, t: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """A cam-shaped lift over the window with the spool, current and pressures following its
    velocity, the hold state elsewhere (SI, (n, NZ))."""
    d, sc = prob.drive, prob.scenario
    T = window_time(sc.window_deg, sc.rpm)
    Z = np.column_stack([np.tile(s_hold, (t.size, 1)), np.full(t.size, sc.i_hold)])
    y = np.where(inside, 0.5 * d["y_max"] * (1 - np.cos(2 * np.pi * t / T)), 0.0)
    v = np.where(inside, 0.5 * d["y_max"] * 2 * np.pi / T * np.sin(2 * np.pi * t / T), 0.0)
    v_in, vmax = v[inside], np.max(np.abs(v)) + 1e-12
    Z[:, IX["y"]], Z[:, IX["v"]] = y, v
    Z[inside, IX["x"]] = GUESS_DRIVE_SHARE * d["x_max"] * v_in / vmax
    Z[inside, IZ_I] = GUESS_DRIVE_SHARE * d["i_max"] * v_in / vmax
    mid, swing = 0.5 * (sc.p_0 + d["p_z"]), GUESS_PRESSURE_SWING * (sc.p_0 - d["p_z"])
    Z[inside, IX["p_A"]] = mid + swing * v_in / vmax
    Z[inside, IX["p_B"]] = mid - swing * v_in / vmax
    return Z


def _guess_rates(tr: Transcription, prob: Problem, t: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """The current rate [A/s] of each interval from the guessed current at its ends (within the
    slew limit), so that the current rows do not start infeasible with a zero rate."""
    n1, di_dt_max = tr.mesh.degree + 1, prob.drive["di_dt_max"]
    tk = t.reshape(tr.mesh.K, n1)
    ik = Z[:, IZ_I].reshape(tr.mesh.K, n1)
    i_end = np.append(ik[1:, 0], ik[-1, -1])
    return np.clip((i_end - ik[:, 0]) / (tk[:, -1] - tk[:, 0]), -di_dt_max, di_dt_max)


def _initial_guess(tr: Transcription, prob: Problem, s_hold: np.ndarray, guess=None) -> np.ndarray:
    """Cold start. With ``guess`` (a run with .t, .states, .current, e.g. the exact simulation of
    the step command) its trajectory is sampled on the NLP grid; without, a cam-shaped lift with
    the spool following the velocity and pressures from the hold state."""
    d, sc, m = prob.drive, prob.scenario, tr.mesh
    T = window_time(sc.window_deg, sc.rpm)
    phases = guess_phases(prob, guess) if (m.n_dwell and guess is not None) else DEFAULT_PHASES
    t = tr.times(prob, phases)
    inside = (t >= 0) & (t <= T)
    Z = (
        _sampled_guess(prob, guess, t, inside)
        if guess is not None
        else _cam_guess(prob, s_hold, t, inside)
    )
    Z[:, IX["x"]] = np.clip(Z[:, IX["x"]], -d["x_max"], d["x_max"])
    U = _guess_rates(tr, prob, t, Z)
    if m.n_dwell:
        k0, k1 = m.dwell_intervals()[0], m.dwell_intervals()[-1]
        n1 = m.degree + 1
        rows = slice(k0 * n1 - 1, (k1 + 1) * n1 + 1)  # from the arrival to the leaving point
        Z[rows, IX["y"]], Z[rows, IX["v"]] = d["y_max"], 0.0
    return tr.pack(Z / variable_scale(prob), U / rate_scale(prob), phases)


def least_opening_energy(prob: Problem) -> float:
    """A lower bound of the supply energy per event of any opening to min_lift [J]: chamber A
    takes the oil of the stroke from the supply and, to close, chamber B the same again, at
    p_0: 2 p_0 A min_lift (compression and leakage only add to it)."""
    return 2.0 * prob.scenario.p_0 * prob.drive["A"] * prob.scenario.min_lift


def _energy_precheck(prob: Problem) -> None:
    """Raise InfeasibleError when ``[ocp] max_energy`` is below least_opening_energy."""
    e_max, e_min = prob.ocp["max_energy"], least_opening_energy(prob)
    if 0 < e_max < e_min:
        raise InfeasibleError(
            f"a supply energy of at most {e_max:.4g} J per event cannot open the valve: an "
            f"opening to min_lift = {prob.scenario.min_lift * 1e3:g} mm and back draws at "
            f"least {e_min:.4g} J at {prob.scenario.p_0 / 1e6:g} MPa (2 p_0 A min_lift)",
            prob.path,
            f"allow at least {e_min:.4g} J (--max-energy), lower the supply pressure or "
            "lower [scenario] min_lift",
        )


def feasibility_precheck(prob: Problem) -> None:
    """Raise InfeasibleError when no lift to min_lift can fit the window (flow-limited bound)
    or within the energy limit (least_opening_energy)."""
    _energy_precheck(prob)
    d, sc = prob.drive, prob.scenario
    T = window_time(sc.window_deg, sc.rpm)
    v_max = max_piston_speed(d, sc.p_0)
    t_min = 2 * sc.min_lift / v_max
    if t_min > T:
        raise InfeasibleError(
            f"at {sc.rpm:g} rpm the {sc.window_deg:g} deg window lasts {T * 1e3:.2f} ms, but opening "
            f"to min_lift = {sc.min_lift * 1e3:g} mm and closing again needs at least {t_min * 1e3:.2f} ms at "
            f"{sc.p_0 / 1e6:g} MPa (servovalve flow limit: piston speed <= {v_max:.2f} m/s)",
            prob.path,
            f"raise the supply pressure above about {_pressure_for_window(prob, T) / 1e6:.1f} MPa "
            f"or lower the speed",
        )
    F_open = d["A"] * (sc.p_0 - d["p_min"]) - d["A_z"] * float(sc.gas(0.0))
    if F_open <= d["F_t"]:
        raise InfeasibleError(
            f"the largest opening force A*(p_0 - p_min) - A_z*p_cyl(0) = {F_open:.1f} N does not "
            f"exceed the stiction F_t = {d['F_t']:.1f} N: the valve cannot lift off",
            prob.path,
            "raise the supply pressure",
        )


def _pressure_for_window(prob: Problem, T: float) -> float:
    d = prob.drive
    K_Q = d["c_q"] * math.sqrt(2 / d["rho"]) * math.pi * d["d_s"]
    v_need = 2 * prob.scenario.min_lift / T
    return d["p_min"] + (v_need * d["A"] / (K_Q * d["x_max"])) ** 2


def _x(sol) -> np.ndarray:
    return np.array(sol["x"]).ravel()


def _lam(sol) -> tuple[np.ndarray, np.ndarray]:
    return np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel()


class _Runs:
    """The Ipopt runs of one solve on one transcription: bounds, parameters, cold start, and
    every run recorded as an attempt (status, iterations, wall time)."""

    def __init__(self, tr: Transcription, prob: Problem, polish: bool, max_iter, max_wall):
        self.tr, self.prob, self.polish, self.max_wall = tr, prob, polish, max_wall
        self.max_iter = int(max_iter or prob.ocp["max_iter"])
        self.s_hold = model.hold_state(prob)
        self.lbx, self.ubx = bounds(tr, prob, self.s_hold)
        self.attempts: list[dict] = []

    def brake(self, w: np.ndarray, phases) -> np.ndarray:
        """Bound the current and its rate by ``[ocp] feedback_margin`` on the braking phases
        of the variables ``w`` (braking_intervals at w's buffer arrival); returns them."""
        arrival = buffer_arrival(self.tr, self.prob, w, phases)
        brake = braking_intervals(self.tr, self.prob, arrival, phases)
        self.lbx, self.ubx = bounds(self.tr, self.prob, self.s_hold, brake)
        return brake

    def params(self, level: int, phases) -> np.ndarray:
        return parameters(self.tr, self.prob, smoothing_widths(self.prob, level), phases)

    def clip(self, x) -> np.ndarray:
        return np.clip(x, self.lbx, self.ubx)

    def cold(self, guess) -> np.ndarray:
        return _initial_guess(self.tr, self.prob, self.s_hold, guess)

    def run(self, x0, p, lam=None, extra=None, it=None):
        """One Ipopt run from ``x0`` (``lam``: (lam_x, lam_g) to start from) -> (sol, stats)."""
        if self.max_wall is not None:
            extra = dict(extra or {}, max_wall_time=float(self.max_wall))
        solver = self.tr.solver(it or self.max_iter, extra, self.polish)
        args = dict(x0=x0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.tr.lbg, ubg=self.tr.ubg)
        if lam is not None:
            args.update(lam_x0=lam[0], lam_g0=lam[1])
        t0 = time.perf_counter()
        sol = solver(**args)
        st = solver.stats()
        self.attempts.append(
            dict(
                status=st["return_status"],
                iterations=st["iter_count"],
                wall_s=time.perf_counter() - t0,
            )
        )
        return sol, st


def buffer_arrival(tr: Transcription, prob: Problem, w: np.ndarray, phases=None):
    """Time [s] at which the lift of the variables ``w`` first comes within AT_BUFFER_TOL of
    y_max inside the window; None if it never does."""
    t = tr.times(prob, phases)
    y = tr.x.get(w, "Z")[IX["y"], :]  # scaled by y_max
    T = window_time(prob.scenario.window_deg, prob.scenario.rpm)
    near = np.flatnonzero((y >= 1.0 - AT_BUFFER_TOL) & (t >= 0.0) & (t <= T))
    return float(t[near[0]]) if near.size else None


def _own_braking(runs: _Runs, sol, st, brake: np.ndarray, level: int, phases):
    """Solve again, warm, while the solution's braking phases are not the ones its bounds kept
    the margin on (at most BRAKE_UPDATES times; a failed re-solve keeps the last solution)."""
    for _ in range(BRAKE_UPDATES):
        w = _x(sol)
        arrival = buffer_arrival(runs.tr, runs.prob, w, phases)
        if np.array_equal(braking_intervals(runs.tr, runs.prob, arrival, phases), brake):
            break
        brake = runs.brake(w, phases)
        sol1, st1 = runs.run(runs.clip(w), runs.params(level, phases), _lam(sol), WARM_OPTS)
        if st1["return_status"] not in SUCCESS:
            break
        sol, st = sol1, st1
    return sol, st


def _warm_point(tr: Transcription, prob: Problem, warm: OcpResult) -> np.ndarray:
    """The variables of ``warm`` (this mesh) as a start. Dwell meshes at another speed: the
    strokes keep their duration in seconds (their intervals keep their lengths, so the
    neighbour's stroke trajectories carry over) and the buffer phase takes the rest of the
    window; kept as shares of the window, the strokes would change length with the speed."""
    w = np.array(warm.warm["x"], dtype=float)
    if tr.mesh.n_dwell and warm.prob.scenario != prob.scenario:
        scale = warm.figures["window_s"] / window_time(prob.scenario.window_deg, prob.scenario.rpm)
        k = tr.x.slice("phases")
        w[k] = np.clip(w[k] * scale, *TAU_STROKE)
    return w


def _start_phases(tr: Transcription, prob: Problem, w_warm, guess):
    """The stroke shares the parameters are taken at (dwell meshes; None otherwise): the warm
    point's, the guess's, or DEFAULT_PHASES."""
    if not tr.mesh.n_dwell:
        return None
    if w_warm is not None:
        return tr.phases(w_warm)
    return guess_phases(prob, guess) if guess is not None else DEFAULT_PHASES


def _first_solve(runs: _Runs, warm, w_warm, guess, level: int, phases):
    """The first Ipopt run(s): from ``warm`` (a solution on this mesh) or cold from ``guess``."""
    same_nlp = warm is not None and len(warm.warm["lam_g"]) == runs.tr.n_g
    if warm is not None and warm.prob.scenario == runs.prob.scenario and same_nlp:
        # the homotopy (same operating point, finer smoothing) or a repeat
        extra = HOMOTOPY_OPTS if warm.smoothing["level"] != level else WARM_OPTS
        return runs.run(
            runs.clip(warm.warm["x"]),
            runs.params(level, phases),
            (warm.warm["lam_x"], warm.warm["lam_g"]),
            extra,
        )
    if warm is not None:
        # a neighbouring operating point (or an NLP with other constraints, an energy limit
        # added): its multipliers belong to another active set (Ipopt
        # then wanders for 100-300 iterations), so start from its primal point alone at the
        # coarsest smoothing, then follow the homotopy to `level` as a cold start does
        sol, st = runs.run(runs.clip(w_warm), runs.params(0, phases), extra=NEAR_OPTS)
        for lv in range(1, level + 1):
            if st["return_status"] not in SUCCESS:
                break
            sol, st = runs.run(
                runs.clip(_x(sol)), runs.params(lv, phases), _lam(sol), HOMOTOPY_OPTS
            )
        return sol, st
    # cold start from the guess, on the problem as posed (a relaxation path of widened landing
    # limits reaches the same optima in more iterations; docs/optimisation.md); from a solution
    # on a coarser uniform mesh, as a solve from a nearby point
    near = isinstance(guess, OcpResult) and not runs.tr.mesh.n_dwell and not runs.polish
    return runs.run(runs.cold(guess), runs.params(level, phases), extra=NEAR_OPTS if near else None)


def _retried(runs: _Runs, sol, st, guess, level: int, phases):
    """After an Ipopt failure: (1) continue from the last iterate with RETRY_ITER_FACTOR times
    the iterations, (2) restart from the cold guess with the smoothing one level coarser, then
    this level again. A problem Ipopt declares infeasible is not retried."""
    p = runs.params(level, phases)
    if st["return_status"] not in SUCCESS and st["return_status"] in RETRYABLE:
        sol, st = runs.run(runs.clip(_x(sol)), p, it=RETRY_ITER_FACTOR * runs.max_iter)
    if st["return_status"] in SUCCESS or st["return_status"] == INFEASIBLE:
        return sol, st
    sol, st = runs.run(runs.cold(guess), runs.params(level - 1, phases))
    if st["return_status"] in SUCCESS:
        sol, st = runs.run(_x(sol), p, _lam(sol), RETRY_WARM_OPTS)
    return sol, st


def _with_own_phases(runs: _Runs, sol, st, level: int, phases):
    """Dwell meshes: the gas pressure and the buffer phase's grading are parameters taken at the
    start point's stroke shares; solve once more at the solution's own (a few iterations), so
    that the exact run meets the buffer where the NLP does. Returns (sol, stats, phases)."""
    w1 = _x(sol)
    phases1 = runs.tr.phases(w1)
    sol1, st1 = runs.run(runs.clip(w1), runs.params(level, phases1), _lam(sol), WARM_OPTS)
    if st1["return_status"] in SUCCESS:
        return sol1, st1, phases1
    return sol, st, phases


def _raise_failure(prob: Problem, status: str, attempts: list[dict]) -> None:
    """InfeasibleError or SolverError for a final Ipopt ``status`` outside SUCCESS, carrying the
    attempts (what the failure cost: the pipeline records it)."""
    if status == INFEASIBLE:
        e_max = prob.ocp["max_energy"]
        limit = (
            f"; with a supply energy of at most {e_max:.4g} J per event (at least "
            f"{least_opening_energy(prob):.4g} J opens the valve to min_lift)"
            if e_max > 0
            else ""
        )
        err = InfeasibleError(
            _diagnose(prob) + limit,
            prob.path,
            "raise the supply pressure, lower the speed or relax the landing "
            "limits; Ipopt's verdict is local, so another [ocp] intervals "
            "(--intervals) may still find a profile",
        )
    else:
        err = SolverError(
            f"Ipopt did not converge ({status}) after {len(attempts)} attempts "
            f"({sum(a['iterations'] for a in attempts)} iterations)",
            prob.path,
            "raise [ocp] max_iter, change [ocp] intervals, or coarsen the smoothing",
        )
    err.attempts = tuple(attempts)
    raise err


def solve(
    prob: Problem,
    warm: OcpResult | None = None,
    intervals: int | None = None,
    level: int = 0,
    guess=None,
    polish: bool = False,
    dwell: bool = False,
    retry: bool = True,
    max_iter: int | None = None,
    max_wall: float | None = None,
) -> OcpResult:
    """Solve the NLP at smoothing level `level`; warm-start from `warm` if given, else start
    cold from ``guess`` (a simulated run or a solution on another mesh, see _initial_guess).
    On an Ipopt failure it retries (``_retried``) unless ``retry`` is False. Raises
    InfeasibleError (with the figure behind it) or SolverError.

    ``polish``: a refined-mesh solve started from ``warm`` that keeps the default mesh's
    tolerances (objective unscaled): it corrects the warm solution where the finer mesh resolves
    it differently and stops there; converged to the scaled objective's tolerance, a fine mesh
    can end at an optimum that fails validation after several times the iterations (docs,
    section 6).

    ``dwell``: on the mesh with a buffer phase (Mesh.of(..., dwell=True)). ``max_iter`` /
    ``max_wall`` [s]: Ipopt's iteration and wall-time limits for this call (default:
    ``[ocp] max_iter``, no wall limit).
    """
    feasibility_precheck(prob)
    mesh = Mesh.of(prob, intervals, dwell)
    runs = _Runs(transcription_of(prob, mesh), prob, polish, max_iter, max_wall)
    same = warm is not None and warm.mesh == mesh and bool(warm.warm)
    if warm is not None and not same and guess is None:
        guess = warm  # a solution on another mesh: its trajectory, sampled on this grid
    w_warm = _warm_point(runs.tr, prob, warm) if same else None
    phases = _start_phases(runs.tr, prob, w_warm, guess)
    wall0 = time.perf_counter()
    margin = prob.ocp["feedback_margin"] > 0
    if margin:
        brake = runs.brake(w_warm if w_warm is not None else runs.cold(guess), phases)
    sol, st = _first_solve(runs, warm if same else None, w_warm, guess, level, phases)
    if retry:
        sol, st = _retried(runs, sol, st, guess, level, phases)
    if st["return_status"] in SUCCESS and mesh.n_dwell:
        sol, st, phases = _with_own_phases(runs, sol, st, level, phases)
    if st["return_status"] in SUCCESS and margin:
        sol, st = _own_braking(runs, sol, st, brake, level, phases)
    if st["return_status"] not in SUCCESS:
        _raise_failure(prob, st["return_status"], runs.attempts)
    return _result(runs, sol, st["return_status"], level, phases, warm is not None, wall0)


def result_of(
    prob: Problem, mesh: Mesh, sol: dict, status: str, level: int, phases, attempts, wall0: float
) -> OcpResult:
    """The OcpResult of a solution found outside :func:`solve` (the multi-scenario NLP of
    camless.optimisation.scenarios): ``sol`` holds x, lam_x, lam_g of ``prob``'s variables on
    ``mesh``, taken at stroke shares ``phases``; ``attempts`` the Ipopt runs it took."""
    runs = _Runs(transcription_of(prob, mesh), prob, False, None, None)
    runs.attempts = list(attempts)
    return _result(runs, sol, status, level, phases, True, wall0)


def _result(
    runs: _Runs, sol, status: str, level: int, phases, warm_started: bool, wall0: float
) -> OcpResult:
    """The OcpResult of the solution ``sol`` (taken at stroke shares ``phases``)."""
    tr, prob, mesh = runs.tr, runs.prob, runs.tr.mesh
    w = _x(sol)
    Z, _ = tr.unpack(w, variable_scale(prob), rate_scale(prob))
    # the buffer phase's grading is the start point's (a parameter of this solve)
    ratio = dwell_grading(prob, mesh, phases) if mesh.n_dwell else None
    ph = tr.phases(w)
    t = tr.times(prob, ph, ratio)
    v_land = float(Z[mesh.flight_end, IX["v"]])
    # interval starts and ends coincide (continuity); keep unique times for the table
    tt, idx = np.unique(t, return_index=True)
    Z = Z[idx]
    # Ipopt may relax bounds by ~1e-8: the exported table must respect |i| <= i_max exactly
    i_max = prob.drive["i_max"]
    Z[:, IZ_I] = np.clip(Z[:, IZ_I], -i_max, i_max)
    p = runs.params(level, phases)
    figs = _figures(prob, tr.time_area(w, p), tt, Z, v_land)
    figs["E_supply_J"] = tr.supply_energy(w, p)
    if ph is not None:
        figs.update(
            buffer_arrival_s=ph[0] * figs["window_s"],
            buffer_leave_s=(1.0 - ph[1]) * figs["window_s"],
        )
    eps = smoothing_widths(prob, level)
    smoothing = dict(
        level=level,
        eps_v_mps=eps[0],
        eps_xd_mps=eps[1],
        eps_p_Pa=eps[2],
        eps_x_m=eps[3],
        reg_weight=prob.ocp["reg_weight"],
    )
    lam_x, lam_g = _lam(sol)
    return OcpResult(
        prob,
        mesh,
        tt,
        Z[:, :NX],
        Z[:, IZ_I],
        CurrentTable(tt, Z[:, IZ_I]),
        figs,
        _stats(runs, status, warm_started, wall0),
        smoothing,
        dict(x=w, lam_x=lam_x, lam_g=lam_g),
    )


def _stats(runs: _Runs, status: str, warm_started: bool, wall0: float) -> dict:
    """Solver statistics of a solve: status, iterations, attempts, wall time, NLP size, mesh."""
    tr, mesh = runs.tr, runs.tr.mesh
    return dict(
        status=status,
        iterations=sum(a["iterations"] for a in runs.attempts),
        attempts=runs.attempts,
        wall_s=time.perf_counter() - wall0,
        n_variables=tr.n_w,
        n_constraints=tr.n_g,
        warm_started=warm_started,
        mesh=dict(
            pre=mesh.n_pre,
            flight=mesh.n_flight,
            post=mesh.n_post,
            degree=mesh.degree,
            scheme="radau",
            buffer_phase=mesh.n_dwell,
        ),
    )


def _figures(prob: Problem, ta: float, t, Z, v_land: float) -> dict:
    """The NLP's figures: time-area ``ta`` [m^2 s] against the cam and the ceiling, landing
    speeds, peak lift, pressures, current and spool travel of the trajectory (t, Z in SI)."""
    d, sc = prob.drive, prob.scenario
    T = window_time(sc.window_deg, sc.rpm)
    ta_cam = cam_time_area(T, d["y_max"], d["d_v"], d["A_port"])
    v_max = max_piston_speed(d, sc.p_0)
    ta_ceiling = ceiling_time_area(T, d["y_max"], d["d_v"], v_max, d["A_port"])
    y, v = Z[:, IX["y"]], Z[:, IX["v"]]
    near = y >= d["y_max"] * (1 - BUFFER_CONTACT_TOL)
    inside = (t >= 0) & (t <= T)
    pA, pB = Z[inside | (t < 0), IX["p_A"]], Z[inside | (t < 0), IX["p_B"]]
    return dict(
        window_s=T,
        rpm=sc.rpm,
        p_0_Pa=sc.p_0,
        ta_m2s=ta,
        ta_cam_m2s=ta_cam,
        ta_ratio=ta / ta_cam,
        ta_ceiling_m2s=ta_ceiling,
        ta_ceiling_ratio=ta / ta_ceiling,
        v_ceiling_mps=v_max,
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
    return (
        f"Ipopt found no current profile that meets the limits (a locally infeasible point) "
        f"at {sc.rpm:g} rpm and {sc.p_0 / 1e6:g} MPa: window "
        f"{T * 1e3:.2f} ms, flow-limited piston speed {v_max:.2f} m/s (full stroke and back needs "
        f"{2 * d['y_max'] / v_max * 1e3:.2f} ms at that speed), landing limits seat "
        f"{sc.v_seat_max:g} m/s, buffer {sc.v_buffer_max:g} m/s"
    )
