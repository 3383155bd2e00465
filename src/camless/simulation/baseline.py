"""The step-command baseline: the paper's unoptimised drive.

Full current +i_max to open, reversed to -i_max to close (ramped at the amplifier's slew rate),
with the two switching times tuned by root finding so that the exact simulation lifts off at the
window start (t = 0) and seats at its end (t = T).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

from scipy.optimize import brentq

from camless.errors import InfeasibleError
from camless.physics.timing import window_time
from camless.problem.parameters import Problem
from camless.simulation.current import CurrentTable, step_command
from camless.simulation.simulator import SimResult, Simulator


@dataclass
class StepBaseline:
    """Switching times [s] of the tuned step command, its table and its exact simulation."""

    t_on: float
    t_off: float
    table: CurrentTable
    sim: SimResult


def step_baseline(prob: Problem, sim: Simulator | None = None, xtol: float = 1e-7) -> StepBaseline:
    """Tune t_on (lift-off at 0) and t_off (seating at T) of the step command; simulate it."""
    sim = sim or Simulator(prob)
    d, sc = prob.drive, prob.scenario
    T = window_time(sc.window_deg, sc.rpm)
    t0, t1 = -sc.t_pre, T + sc.t_post

    def table(t_on, t_off):
        return step_command(d["i_max"], sc.i_hold, d["di_dt_max"], t_on, t_off, t0, t1)

    # memoised: the bracket checks and brentq's first two calls evaluate the same ends
    @cache
    def liftoff(t_on):
        r = sim.run(table(t_on, T + sc.t_post), stop_after_liftoff=True, n_out=10)
        lo = r.figures["liftoff_s"]
        return t1 if lo is None else lo

    lo_lo, lo_hi = -sc.t_pre + 1e-6, 0.0
    if liftoff(lo_lo) > 0:
        raise InfeasibleError(
            f"even full current from the start of the pre-lift phase ({sc.t_pre * 1e3:g} ms before "
            f"the window) lifts the valve off only at {liftoff(lo_lo) * 1e3:.2f} ms",
            prob.path,
            "raise t_pre or the supply pressure",
        )
    if liftoff(lo_hi) < 0:
        raise InfeasibleError(
            f"the valve lifts off at {liftoff(lo_hi) * 1e3:.2f} ms, before the window, even with "
            f"the holding current i_hold = {sc.i_hold * 1e3:g} mA kept until the window start: it "
            "does not hold the valve shut",
            prob.path,
            "make i_hold more negative, or check the gas trace (a cylinder pressure below the "
            "port pressure pulls the valve open)",
        )
    t_on = _root(liftoff, lo_lo, lo_hi, xtol, "lift-off", prob)

    @cache
    def seating(t_off):
        r = sim.run(table(t_on, t_off), n_out=10)
        st = r.figures["seating_s"]
        return (t1 if st is None else st) - T

    hi = T
    if seating(hi) < 0:
        hi = T + sc.t_post / 2
    lo = max(t_on, 0.0)
    if seating(lo) > 0:
        raise InfeasibleError(
            f"the valve cannot open and close within the {T * 1e3:.2f} ms window at "
            f"{sc.p_0 / 1e6:g} MPa: reversing the current at lift-off still seats it "
            f"{seating(lo) * 1e3:.2f} ms late",
            prob.path,
            "raise the supply pressure or widen the window",
        )
    if seating(hi) < 0:
        raise InfeasibleError(
            f"the valve seats {-seating(hi) * 1e3:.2f} ms before the window end however late the "
            "current is reversed",
            prob.path,
            "check the gas trace and the drive's forces",
        )
    t_off = _root(seating, lo, hi, xtol, "seating", prob)
    tab = table(t_on, t_off)
    return StepBaseline(t_on, t_off, tab, sim.run(tab))


def _root(f, a: float, b: float, xtol: float, what: str, prob: Problem) -> float:
    """brentq on a bracket checked by the caller; its failure (a time that jumps across the
    target instead of crossing it) as a clear error."""
    try:
        return brentq(f, a, b, xtol=xtol)
    except (ValueError, RuntimeError):
        raise InfeasibleError(
            f"the step command's {what} time does not cross the window edge continuously "
            f"between switching times {a * 1e3:.3f} and {b * 1e3:.3f} ms",
            prob.path,
            "check the drive's parameters, the holding current and the gas trace",
        ) from None
