"""Landing phasing: re-time the closing stroke of an optimum by a few microseconds so that the
exact run lands where the NLP does.

The NLP's smooth model and the exact hybrid run differ by micrometres of valve position at the
end of the stroke (smoothed friction creeps where the exact valve sticks or slips, the smoothed
flows near a closed spool leak). On the braking parabola the seat impact speed is
hypersensitive to that: about 0.01 m/s per microsecond of phase, or 0.15 m/s per micrometre
(docs/optimisation.md, section 7). When the exact run of an optimum fails only a landing check,
:func:`phase` delays (or advances) everything after a quiet stretch of the current by ``delta``
and gives the shift back while the valve is held on the seat, and :func:`trim` searches
``delta`` in +-PHASE_MAX by exact simulations. Both stretches are where the current is nearly
flat, so that the re-timed current keeps the slew limit and ends in the holding state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from camless.errors import SolverError
from camless.physics.timing import window_time
from camless.simulation.checks import check_run
from camless.simulation.current import CurrentTable
from camless.simulation.simulator import SimResult, Simulator

PHASE_MAX = 20e-6  # s, largest re-timing tried
PHASE_STEPS = (
    1e-6,
    2.5e-6,
    5e-6,
    10e-6,
    20e-6,
)  # s, the scan (both signs), then a bounded refinement
QUIET_SLEW = 0.02  # the stretch: current slopes below this fraction of di_dt_max (nearly flat)
MIN_STRETCH = 0.2e-3  # s, shortest stretch the re-timing is spread over
QUIET_FROM = 0.1  # the quiet stretch lies after this share of the window ...
QUIET_BEFORE_END = 1e-3  # s, ... and ends this long before the window's end
RETURN_AFTER = 0.5e-3  # s, the shift is given back no earlier than this after the window
DELTA_PER_S = 1e9  # re-timings are rounded to 1 / DELTA_PER_S seconds (1 ns): one trial each
REFINE_XATOL = 0.25e-6  # s, the bounded refinement's resolution ...
REFINE_MAXITER = 8  # ... and its most trials
MERIT_MISSING = 10.0  # merit of a landing figure the run does not reach (no seating)
MERIT_OTHER_FAILED = 100.0  # merit of a run that fails a check other than the landing
FULL_RUN_CANDIDATES = 3  # passing re-timings re-simulated from the table start, at most
LANDING_CHECKS = (
    "seat impact velocity",
    "seating at the window end",
    "buffer impact velocity",
    "stays seated after seating",
)


@dataclass
class Phasing:
    """A re-timed table and its exact run; ``delta_s`` > 0 delays the closing stroke;
    ``valid_range_s`` the scanned deltas around it that passed every check (timing margin)."""

    table: CurrentTable
    run: SimResult
    delta_s: float
    stretch_s: tuple[float, float]
    back_s: tuple[float, float]
    valid_range_s: tuple[float, float]
    simulations: int

    def summary(self) -> dict:
        """The re-timing as plain figures for summary.json [s]."""
        return dict(
            delta_s=self.delta_s,
            stretch_s=list(self.stretch_s),
            back_s=list(self.back_s),
            valid_range_s=list(self.valid_range_s),
            simulations=self.simulations,
        )


def last_quiet(
    table: CurrentTable, lo: float, hi: float, di_dt_max: float, min_len: float = MIN_STRETCH
):
    """The last stretch [s] inside [lo, hi] at least ``min_len`` long where
    |di/dt| <= QUIET_SLEW di_dt_max, or None."""
    t, i = table.t, table.i
    slope = np.abs(np.diff(i) / np.diff(t))
    ok = (slope <= QUIET_SLEW * di_dt_max) & (t[:-1] >= lo) & (t[1:] <= hi)
    found, start = None, None
    for k, flag in enumerate(np.append(ok, False)):
        if flag and start is None:
            start = t[k]
        elif not flag and start is not None:
            if t[k] - start >= min_len:
                found = (float(start), float(t[k]))
            start = None
    return found


def quiet_stretch(table: CurrentTable, T: float, di_dt_max: float) -> tuple[float, float]:
    """Where the shift is taken up [s]: the last nearly flat stretch inside [QUIET_FROM T,
    T - QUIET_BEFORE_END]
    (else that whole range): usually the saturated current of the closing stroke's fast
    descent, so that the re-timing moves the braking against the descent (a position offset at
    the start of the descent is a phase error at the seat)."""
    lo, hi = QUIET_FROM * T, max(QUIET_FROM * T + MIN_STRETCH, T - QUIET_BEFORE_END)
    return last_quiet(table, lo, hi, di_dt_max) or (lo, hi)


def return_stretch(table: CurrentTable, T: float, di_dt_max: float) -> tuple[float, float]:
    """Where the shift is given back [s], with the valve held on the seat: the last nearly flat
    stretch after T + RETURN_AFTER (else the second half of the post-seat phase), so that the
    table still ends in the holding state at its last sample."""
    lo, hi = T + RETURN_AFTER, table.t_end
    if hi - lo < MIN_STRETCH:
        lo = 0.5 * (T + hi)
    return last_quiet(table, lo, hi, di_dt_max) or (lo, hi)


def phase(
    table: CurrentTable,
    stretch: tuple[float, float],
    delta: float,
    back: tuple[float, float] | None = None,
) -> CurrentTable:
    """The table with what follows ``stretch`` moved by ``delta`` [s] (> 0: later), the shift
    spread linearly over the stretch and, with ``back``, given back linearly over that later
    stretch (so that the table's end is unchanged)."""
    a, b = stretch
    w = np.clip((table.t - a) / (b - a), 0.0, 1.0)
    if back is not None:
        c, e = back
        w = w - np.clip((table.t - c) / (e - c), 0.0, 1.0)
    return CurrentTable(table.t, table(table.t - delta * w))


def _merit(prob, T: float, checks: list[dict], extra: bool) -> float:
    """Largest landing figure over its limit (<= 1: the landing checks pass);
    MERIT_OTHER_FAILED if any other check fails (``extra``: the caller's checks)."""
    if not extra or any(not c["ok"] for c in checks if c["name"] not in LANDING_CHECKS):
        return MERIT_OTHER_FAILED
    sc, f = prob.scenario, {c["name"]: c["value"] for c in checks}
    seat, dt = f["seat impact velocity"], f["seating at the window end"]
    return max(
        MERIT_MISSING if seat is None else seat / sc.v_seat_max,
        f["buffer impact velocity"] / sc.v_buffer_max,
        MERIT_MISSING if dt is None else abs(dt) / (prob.ocp["window_tol"] * T),
        MERIT_MISSING * f["stays seated after seating"],
    )


def trim(prob, sim: Simulator, table: CurrentTable, extra_ok=lambda run: True) -> Phasing | None:
    """Search the re-timing of the closing stroke that passes every check of the exact run
    (``extra_ok(run)`` for checks outside :func:`camless.simulation.checks.check_run`, e.g. the TA agreement).
    Every trial continues one :meth:`Simulator.checkpoint` of the table at the stretch (the
    tables agree before it); the kept re-timing's run is a whole one. Returns the best passing
    re-timing, or None if none within +-PHASE_MAX passes."""
    T = window_time(prob.scenario.window_deg, prob.scenario.rpm)
    stretch = quiet_stretch(table, T, prob.drive["di_dt_max"])
    back = return_stretch(table, T, prob.drive["di_dt_max"])
    seen: dict[float, tuple[float, SimResult, list[dict]]] = {}
    # every trial agrees with the table up to the stretch: simulate that prefix once
    k = int(np.searchsorted(table.t, stretch[0], side="right")) - 1
    prefix = sim.checkpoint(table, float(table.t[k])) if k >= 1 else None

    def evaluate(delta: float) -> float:
        key = round(delta * DELTA_PER_S) / DELTA_PER_S
        if key not in seen:
            try:
                run = sim.run(phase(table, stretch, key, back), resume=prefix)
            except SolverError:  # a re-timing the exact run cannot follow (e.g. chatter) fails
                seen[key] = (MERIT_OTHER_FAILED, None, [])
                return MERIT_OTHER_FAILED
            checks = check_run(prob, run)
            seen[key] = (_merit(prob, T, checks, extra_ok(run)), run, checks)
        return seen[key][0]

    _scan(evaluate)
    grid = sorted(seen)
    k = int(np.argmin([seen[d][0] for d in grid]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    if hi > lo:
        minimize_scalar(
            evaluate,
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": REFINE_XATOL, "maxiter": REFINE_MAXITER},
        )
    passing = [
        d for d, (m, r, c) in seen.items() if r is not None and m <= 1.0 and all(x["ok"] for x in c)
    ]
    # the kept table's run is a whole run from the table's start, as anyone re-simulating the
    # exported table gets it (a continued run differs from it at the integrator's tolerance:
    # 6e-5 relative in the buffer impact speed at 3000 rpm / 6 MPa); by margin, the first
    # candidate whose whole run passes too
    ranked = sorted(passing, key=lambda d: seen[d][0])
    for best in ranked[:FULL_RUN_CANDIDATES]:
        final = phase(table, stretch, best, back)
        try:
            run = sim.run(final)
        except SolverError:
            continue
        checks = check_run(prob, run)
        if _merit(prob, T, checks, extra_ok(run)) <= 1.0 and all(x["ok"] for x in checks):
            break
    else:
        return None
    return Phasing(
        final,
        run,
        best,
        stretch,
        back,
        _margin(sorted(seen), passing, best),
        len(seen) + 1 + ranked.index(best),
    )


def _scan(evaluate) -> None:
    """Evaluate 0, then PHASE_STEPS outwards on each side until a re-timing fails the landing
    and is worse than the one inside it: beyond it the merit only grows (the impact velocity
    rises about linearly with the phase error), so the full scan's best, its neighbours and the
    contiguous passing run around it are the same (docs/optimisation.md)."""
    centre = evaluate(0.0)
    for sign in (1.0, -1.0):
        inner = centre
        for s in PHASE_STEPS:
            merit = evaluate(sign * s)
            if merit > 1.0 and merit > inner:
                break
            inner = merit


def _margin(grid: list[float], passing: list[float], best: float) -> tuple[float, float]:
    """The contiguous run of passing re-timings in the sorted ``grid`` around ``best``: the
    timing margin [s]."""
    a = b = grid.index(best)
    while a > 0 and grid[a - 1] in passing:
        a -= 1
    while b + 1 < len(grid) and grid[b + 1] in passing:
        b += 1
    return grid[a], grid[b]
