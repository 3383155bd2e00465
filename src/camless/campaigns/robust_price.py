"""The price of robustness at one operating point: what a table that lands softly on a spread of
drives costs in time-area, and how wide a spread an open-loop table holds.

1. The nominal optimum (camless.optimisation.pipeline.optimise), validated as any optimum.
2. At every spread fraction f (the declared spread times f around the nominal drive,
   camless.robustness.design.scaled_spreads), ascending: the robust optimum
   (camless.robustness.design.robust_optimise from the nominal optimum; where that fails or
   does not pass, also its multi-scenario solve started from the last converged fraction's
   design of as many scenarios, a continuation over the spread, and the better of the two
   kept: passing, then the fresh rate, then the time-area) with its fresh Monte Carlo, and
   the nominal table's Monte Carlo on the same drives (same seed, same spread). A design that
   does not converge either way is recorded with its solver's message.
3. The open-loop limit: the largest fraction at which the nominal table still reaches the target
   rate, bisected between the largest grid fraction that reaches it and the smallest that does
   not, to ``LIMIT_TOL`` of the declared spread (or LIMIT_STEPS Monte Carlo runs); the robust
   tables' passing fractions are reported beside it.
4. Which inputs prevent it: the nominal table's soft-landing rate with each input's declared
   spread alone (every other input nominal).

Every Monte Carlo of a fraction draws its ``samples`` drives with the one ``seed`` (scrambled
Halton, camless.robustness.sampling.draw), so the nominal and the robust table of a fraction run
the same drives.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from camless.campaigns.outcome import exit_code_of, status_of, worst_exit_code
from camless.errors import CamlessError, InputError
from camless.optimisation import pipeline
from camless.optimisation.pipeline import DEFAULT_SAMPLE, Optimum
from camless.problem.parameters import Problem
from camless.problem.uncertainty import Spread
from camless.robustness import montecarlo
from camless.robustness.design import (
    DEFAULT_SCENARIOS,
    DEFAULT_TARGET_RATE,
    robust_optimise,
    scaled_spreads,
)

DEFAULT_FRACTIONS = (0.0, 0.25, 0.5, 1.0)
DEFAULT_PRICE_SAMPLES = 200
LIMIT_TOL = 0.0025  # the open-loop limit's bracket: this share of the declared spread
LIMIT_STEPS = 10  # at most this many Monte Carlo runs of the bisection
MAX_FRACTION = 10.0

# the price table: one row per spread fraction (SI; exact simulation)
PRICE_COLUMNS = (
    "spread_fraction",
    "status",
    "exit_code",
    "passes",
    "ta_ratio",
    "ta_loss",
    "robust_rate",
    "robust_rate_low",
    "robust_rate_high",
    "nominal_rate",
    "nominal_rate_low",
    "nominal_rate_high",
    "scenarios_land",
    "seat_velocity_p95_mps",
    "nominal_seat_velocity_p95_mps",
    "iterations",
    "continued",
    "corrections",
    "solve_s",
    "message",
)


@dataclass
class Price:
    """The price of robustness at one operating point: the rows of PRICE_COLUMNS (ascending
    fraction), the nominal optimum, the open-loop limit and the rate of each input alone."""

    prob: Problem
    nominal: Optimum
    rows: list[dict]
    limit: dict
    inputs: list[dict]
    samples: int
    seed: int
    scenarios: int
    target_rate: float
    case: str
    wall_s: float = 0.0
    robust: list = field(default_factory=list, repr=False)  # RobustOptimum or None per row

    @property
    def exit_code(self) -> int:
        """0 when every fraction was designed (passing the target or not), else the worst
        failure's code (3 infeasible, 4 no convergence)."""
        return worst_exit_code([r["exit_code"] for r in self.rows])


def check_fractions(fractions, where: str = "--fractions") -> list[float]:
    """The spread fractions, ascending and distinct, each in 0..MAX_FRACTION; else InputError."""
    out = sorted({float(f) for f in fractions})
    if not out or out[0] < 0.0 or out[-1] > MAX_FRACTION:
        raise InputError(
            f"spread fractions must lie in 0..{MAX_FRACTION:g}, got {list(fractions)}",
            where,
            "e.g. 0,0.25,0.5,1 (1: the declared spread)",
        )
    return out


def _rate(mc) -> dict:
    s = montecarlo.summary(mc)
    return dict(
        rate=s["soft_landing"],
        seat_p95=s["percentiles"]["seat_velocity_mps"]["p95"],
    )


def nominal_rate(
    prob: Problem, table, spreads: dict[str, Spread], f: float, samples, seed, workers
) -> dict:
    """The nominal table's soft-landing rate (with its interval) and seat p95 at fraction f."""
    mc = montecarlo.monte_carlo(
        prob, table, scaled_spreads(spreads, f, prob), samples, seed, workers, oat=False
    )
    return _rate(mc)


def _row(f: float, rob, nom: dict, err: CamlessError | None) -> dict:
    """One fraction's row: the robust design (or why there is none) and the nominal table."""
    nr = nom["rate"]
    row = {c: None for c in PRICE_COLUMNS}
    row.update(
        spread_fraction=f,
        nominal_rate=nr["rate"],
        nominal_rate_low=nr["low"],
        nominal_rate_high=nr["high"],
        nominal_seat_velocity_p95_mps=nom["seat_p95"],
    )
    if err is not None:
        attempts = getattr(err, "attempts", ())
        row.update(
            status=status_of(err),
            exit_code=exit_code_of(status_of(err)),
            passes=False,
            message=str(err).splitlines()[0],
            iterations=attempts[0]["iterations"] if attempts else None,
            solve_s=attempts[0]["wall_s"] if attempts else None,
        )
        return row
    rr = _rate(rob.mc)
    row.update(
        status="passes" if rob.passes else "below target",
        exit_code=0,
        passes=rob.passes,
        ta_ratio=rob.optimum.figures["ta_ratio"],
        ta_loss=rob.ta_loss,
        robust_rate=rr["rate"]["rate"],
        robust_rate_low=rr["rate"]["low"],
        robust_rate_high=rr["rate"]["high"],
        scenarios_land=rob.scenarios_land,
        seat_velocity_p95_mps=rr["seat_p95"],
        iterations=rob.solve.stats["total_iterations"],
        continued=rob.solve.stats["design_continued"],
        solve_s=rob.solve.stats["total_wall_s"],
        corrections=sum(bool(c.get("kept")) for c in rob.corrections),
    )
    return row


def _rank(rob) -> tuple:
    """A robust design's rank: passing first, then the fresh rate, then the time-area."""
    return (rob.passes, rob.rate, rob.optimum.figures["ta_ratio"])


def _best_design(design: Callable, start) -> tuple:
    """The better of the design from the nominal optimum and, where that one fails or does not
    pass, the design continued from ``start`` (the last converged fraction's solve): (robust
    optimum or None, the error of the first attempt if neither converged)."""
    try:
        first, err = design(start=None), None
    except CamlessError as e:
        first, err = None, e
    if start is None or (first is not None and first.passes):
        return first, err
    try:
        second = design(start=start)
    except CamlessError:
        return first, err
    if first is None or _rank(second) > _rank(first):
        return second, None
    return first, None


def open_loop_limit(rate_at: Callable[[float], float], rows: list[dict], target: float) -> dict:
    """The largest fraction at which the nominal table reaches ``target``: bisection between
    the grid's largest passing and smallest failing fraction (``rate_at(f)`` measures)."""
    passing = [r["spread_fraction"] for r in rows if r["nominal_rate"] >= target]
    failing = [r["spread_fraction"] for r in rows if r["nominal_rate"] < target]
    lo = max(passing, default=None)
    hi = min((f for f in failing if lo is None or f > lo), default=None)
    trials = []
    if lo is not None and hi is not None:
        while hi - lo > LIMIT_TOL and len(trials) < LIMIT_STEPS:
            mid = 0.5 * (lo + hi)
            r = rate_at(mid)
            trials.append(dict(spread_fraction=mid, nominal_rate=r))
            lo, hi = (mid, hi) if r >= target else (lo, mid)
    robust_pass = [r["spread_fraction"] for r in rows if r["passes"]]
    return dict(
        nominal_fraction=lo,
        nominal_fails_at=hi,
        bisection=trials,
        robust_fraction=max(robust_pass, default=None),
        tol=LIMIT_TOL,
    )


def input_rates(prob, table, spreads: dict[str, Spread], samples, seed, workers) -> list[dict]:
    """The nominal table's rate with each input's spread alone (every other input nominal),
    lowest first: the inputs that keep an open-loop table from its target."""
    out = []
    for name in spreads:
        mc = montecarlo.monte_carlo(
            prob, table, {name: spreads[name]}, samples, seed, workers, oat=False
        )
        r = _rate(mc)
        out.append(dict(input=name, rate=r["rate"], seat_velocity_p95_mps=r["seat_p95"]))
    return sorted(out, key=lambda e: e["rate"]["rate"])


def price_of_robustness(
    prob: Problem,
    spreads: dict[str, Spread],
    fractions=DEFAULT_FRACTIONS,
    scenarios: int = DEFAULT_SCENARIOS,
    samples: int = DEFAULT_PRICE_SAMPLES,
    seed: int = 1,
    target_rate: float = DEFAULT_TARGET_RATE,
    input_samples: int | None = None,
    max_iter: int | None = None,
    workers: int = 1,
    case: str = "scheduled",
    sample: float = DEFAULT_SAMPLE,
    nominal: Optimum | None = None,
    progress: Callable[[str], None] | None = None,
) -> Price:
    """The price of robustness of ``prob`` over ``spreads`` (module doc). ``input_samples``:
    samples per input alone (None: ``samples``; 0 skips them). Raises what the nominal
    optimum raises; a robust design that fails is a row with its message."""
    t0 = time.perf_counter()
    say = progress or (lambda text: None)
    fractions = check_fractions(fractions, "fractions")
    if nominal is None:
        say("nominal optimum")
        nominal = pipeline.optimise(prob, sample=sample)
    table = nominal.table
    rows, robust, start = [], [], None
    for f in fractions:
        say(f"spread x {f:g}: the nominal table's Monte Carlo")
        nom = nominal_rate(prob, table, spreads, f, samples, seed, workers)

        say(f"spread x {f:g}: robust design, {scenarios} scenarios")
        design = functools.partial(
            robust_optimise,
            prob,
            spreads,
            scenarios,
            samples,
            seed,
            target_rate,
            nominal=nominal,
            sample=sample,
            workers=workers,
            spread_fraction=f,
            case=case,
            max_iter=max_iter,
        )
        rob, err = _best_design(design, start)
        if rob is not None and len(rob.scenarios) == scenarios:
            start = rob.solve  # a design of fewer distinct drives is no start of K scenarios
        rows.append(_row(f, rob, nom, err))
        robust.append(rob)

    def rate_at(f: float) -> float:
        say(f"open-loop limit: the nominal table at spread x {f:.4g}")
        return nominal_rate(prob, table, spreads, f, samples, seed, workers)["rate"]["rate"]

    limit = open_loop_limit(rate_at, rows, target_rate)
    n_in = samples if input_samples is None else input_samples
    say("each input's spread alone")
    inputs = input_rates(prob, table, spreads, n_in, seed, workers) if n_in else []
    return Price(
        prob,
        nominal,
        rows,
        limit,
        inputs,
        samples,
        seed,
        scenarios,
        target_rate,
        case,
        time.perf_counter() - t0,
        robust,
    )
