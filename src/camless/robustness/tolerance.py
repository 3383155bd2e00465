"""Held tolerances: how far each declared input may move alone before a table lands hard.

For every input of a spread and each side (low, high), the search walks from the nominal drive
towards the input's one-at-a-time bound (:func:`camless.robustness.sampling.one_at_a_time`: a
uniform spread's bound, +-2 sigma, the ripple's amplitude) with every other input nominal, and
finds the largest fraction f of that way at which the drive still lands softly (seat and buffer
impact within their limits, :attr:`camless.robustness.montecarlo.Sample.soft`):

* a geometric scan f = 2^-LEVELS, ..., 1/2, 1, upwards until the first hard landing;
* BISECT_STEPS bisections between the last soft fraction and that one.

The held fraction is soft at every scanned fraction below it and is known to within
(first hard - held) / 2^BISECT_STEPS; a soft island beyond the first hard landing is not looked
for. Each run is one exact simulation of the drive (or a controller in the loop, ``runner``), as
one sample of the Monte Carlo. What a designer reads from it: the part tolerance (servovalve
damping, rail pressure, amplifier) that the table holds, input by input, against the one the
drive is declared to keep.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from camless.errors import InputError
from camless.problem.parameters import Problem
from camless.problem.uncertainty import Spread
from camless.robustness import parallel, sampling
from camless.robustness.montecarlo import Runner, Sample, run_one
from camless.simulation.current import CurrentTable

LEVELS = 8  # the scan's smallest fraction: 2^-8 of the way to the bound
BISECT_STEPS = 5  # bisections after the first hard landing of the scan
SIDES = ("low", "high")


@dataclass(frozen=True)
class HeldSide:
    """One input on one side: the held fraction of the way from ``nominal`` to ``bound`` (SI)
    and the first hard landing found beyond it (``first_hard`` None: soft up to the bound)."""

    input: str
    side: str
    nominal: float
    bound: float
    held: float
    first_hard: float | None
    hard: Sample | None  # the run at first_hard
    runs: int

    @property
    def value(self) -> float:
        """The input's value at the held fraction (SI)."""
        return self.nominal + self.held * (self.bound - self.nominal)

    @property
    def holds_bound(self) -> bool:
        return self.first_hard is None


@dataclass(frozen=True)
class Tolerances:
    """Every input's held fraction on both sides, and the nominal run they start from."""

    names: list[str]
    spreads: dict[str, Spread]
    sides: list[HeldSide]
    nominal: Sample
    levels: int
    steps: int
    wall_s: float

    def limiting(self) -> list[HeldSide]:
        """The sides ordered by their held fraction, the tightest first."""
        return sorted(self.sides, key=lambda s: (s.held, s.input, s.side))

    @property
    def runs(self) -> int:
        return 1 + sum(s.runs for s in self.sides)


def held_fraction(
    run: Callable[[float], Sample], levels: int = LEVELS, steps: int = BISECT_STEPS
) -> tuple[float, float | None, Sample | None, int]:
    """(held, first hard fraction, its run, runs) of the search along one side, ``run(f)``
    running the drive at fraction f of the way to the bound."""
    held, runs = 0.0, 0
    hard = None
    for f in 2.0 ** -np.arange(levels, -1, -1):
        runs += 1
        s = run(float(f))
        if not s.soft:
            hard, first_hard = s, float(f)
            break
        held = float(f)
    else:
        return 1.0, None, None, runs
    for _ in range(steps):
        mid = 0.5 * (held + first_hard)
        runs += 1
        s = run(mid)
        if s.soft:
            held = mid
        else:
            hard, first_hard = s, mid
    return held, first_hard, hard, runs


def search_side(
    prob: Problem,
    table: CurrentTable,
    names: list[str],
    nominal: np.ndarray,
    bound: np.ndarray,
    runner: Runner | None,
    levels: int,
    steps: int,
) -> tuple[float, float | None, Sample | None, int]:
    """:func:`held_fraction` along the straight line from the nominal row to ``bound`` (one
    task of a worker)."""

    def run(f: float) -> Sample:
        return run_one(prob, table, names, nominal + f * (bound - nominal), runner=runner)

    return held_fraction(run, levels, steps)


def held_tolerances(
    prob: Problem,
    table: CurrentTable,
    spreads: dict[str, Spread],
    workers: int = 1,
    runner: Runner | None = None,
    levels: int = LEVELS,
    steps: int = BISECT_STEPS,
    on_progress: Callable[[int, int], None] | None = None,
) -> Tolerances:
    """Every input of ``spreads`` with a spread, alone on each side (module doc); ``workers``
    processes share the sides (``runner`` must pickle then; a closed loop's runner with
    ``noise_per_drive=False`` gives every run one noise sequence, as ``camless tolerances``
    does). A nominal drive that does not land softly holds nothing: no side is searched."""
    if levels < 0 or steps < 0:
        raise InputError("the scan levels and bisection steps must be >= 0", "tolerances")
    wall = time.perf_counter()
    names = list(spreads)
    nominal = sampling.nominal_row(prob, names)
    start = run_one(prob, table, names, nominal, runner=runner)
    labels, rows = sampling.one_at_a_time(prob, spreads) if names and start.soft else ([], [])
    todo = [(lab, row) for lab, row in zip(labels, rows) if not np.array_equal(row, nominal)]
    tasks = [(prob, table, names, nominal, row, runner, levels, steps) for _, row in todo]
    found: list = [None] * len(tasks)

    def finished(k, res):
        found[k] = res
        if on_progress:
            on_progress(sum(r is not None for r in found), len(tasks))

    if workers > 1 and len(tasks) > 1:
        parallel.run_in_pool(search_side, tasks, workers, finished)
    else:
        for k, t in enumerate(tasks):
            finished(k, search_side(*t))
    sides = [
        HeldSide(name, side, float(nominal[names.index(name)]), float(row[names.index(name)]), *r)
        for ((name, side), row), r in zip(todo, found)
    ]
    return Tolerances(names, spreads, sides, start, levels, steps, time.perf_counter() - wall)


def offset(sp: Spread, held: HeldSide, p_0: float) -> float:
    """The held value's offset from nominal as the spread states it: a fraction of the nominal
    value (of p_0 for the ripple) for a relative spread, else absolute SI."""
    d = held.value - held.nominal
    if not sp.relative:
        return d
    base = p_0 if sp.name == "p_0_ripple" else held.nominal
    return d / base
