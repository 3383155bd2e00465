"""Robust design: one current table for a set of drives drawn from the declared uncertainty.

1. The nominal optimum (camless.optimisation.pipeline.optimise), unless given.
2. Scenario choice by measurement: every input of the case at its low and high bound alone
   (the one-at-a-time rows of camless.robustness.sampling), each run exactly with the nominal
   table and ranked by its worst impact over its limit, max(seat / v_seat_max, buffer /
   v_buffer_max). The design scenarios are the nominal drive and the K - 1 worst rows that are
   not the same drive as one chosen before, so K is at most the number of distinct drives (at
   zero spread every row is the nominal drive; identical copies of the seating conditions on
   one current make the NLP degenerate: eight of them at 6000 rpm / 10 MPa do not converge in
   300 iterations, docs/robustness.md). The table-timing inputs (TIMING_INPUTS) are left out:
   the scenarios share the table's time grid, so a per-scenario shift of the table is not
   representable (at 3000 rpm / 6 MPa they move the nominal optimum's seat velocity by less
   than 0.1 mm/s).
3. The multi-scenario NLP (camless.optimisation.scenarios) from the nominal optimum, its table on
   the controller's grid, re-timed on the nominal drive where only its landing fails
   (pipeline.validated_table).
4. Validation: the nominal drive (every check of an optimum), every design scenario run exactly
   (each must land within the limits and pass every limit check), and a Monte Carlo on fresh
   samples (seed ``seed``; the design choice draws none) with camless.robustness.montecarlo.

The robust optimum passes if all of that holds and the fresh soft-landing rate reaches
``target_rate``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from camless.optimisation import pipeline
from camless.optimisation.pipeline import DEFAULT_SAMPLE, Optimum
from camless.optimisation.scenarios import Drive, ScenarioResult, solve_scenarios
from camless.problem.parameters import Problem
from camless.problem.uncertainty import Spread
from camless.robustness import montecarlo, sampling
from camless.robustness.montecarlo import MonteCarlo, Sample, run_batch
from camless.simulation.simulator import Simulator

# the nominal drive and the 7 worst one-at-a-time drives: at 1 % of the bundled spread at
# 3000 rpm / 6 MPa the smallest K whose table lands about 95 % of 200 fresh drives (94.0 % for
# 5.5 % of the time-area, 11.3 s cold idle; K = 2 and 4: 69 %; K = 16: 95.0 % for 0.17 %, 9.9 s;
# results/benchmark/robust_rows.txt; the default K is open, docs/robustness.md "Open")
DEFAULT_SCENARIOS = 8
DEFAULT_TARGET_RATE = 0.95
DEFAULT_SAMPLES = 200
TIMING_INPUTS = ("timing_offset", "timing_jitter")
CHOICE_METHOD = (
    "nominal drive, then the one-at-a-time bounds of the case's inputs ranked by "
    "max(seat / v_seat_max, buffer / v_buffer_max) in the exact run of the nominal optimum"
)


@dataclass
class Scenario:
    """One design scenario: its label, its inputs (every input of the case) and the severity
    that chose it (the nominal table's worst impact over its limit)."""

    label: str
    row: np.ndarray
    severity: float


@dataclass
class RobustOptimum:
    """The robust optimum (``optimum``: the nominal drive's OcpResult, validation and table),
    the nominal optimum it started from, the design scenarios with their exact runs, the
    multi-scenario solve and the fresh Monte Carlo."""

    optimum: Optimum
    nominal: Optimum
    names: list[str]
    scenarios: list[Scenario]
    runs: list[Sample]
    ranking: list[dict]
    solve: ScenarioResult
    mc: MonteCarlo
    target_rate: float
    spread_fraction: float
    case: str
    requested: int  # the scenario count asked for; len(scenarios) is at most that

    @property
    def rate(self) -> float:
        return self.summary_rate()["rate"]

    def summary_rate(self) -> dict:
        """The fresh soft-landing rate with its interval (camless.robustness.stats)."""
        return montecarlo.soft_rate(self.mc)

    @property
    def scenarios_land(self) -> bool:
        return all(r.soft and all(r.checks.values()) for r in self.runs)

    @property
    def passes(self) -> bool:
        """Nominal validation, every design scenario and the fresh rate at the target."""
        return self.optimum.valid and self.scenarios_land and self.rate >= self.target_rate

    @property
    def ta_loss(self) -> float:
        """The share of the nominal optimum's exact time-area the robust table gives up."""
        return 1.0 - self.optimum.figures["ta_m2s"] / self.nominal.figures["ta_m2s"]


def scaled_spreads(spreads: dict[str, Spread], fraction: float, prob: Problem) -> dict:
    """The spreads shrunk (or widened) by ``fraction`` around the nominal value (0: none)."""
    out = {}
    for name, sp in spreads.items():
        if sp.dist == "range":
            c = sampling.nominal_value(prob, name)
            out[name] = replace(sp, lo=c + fraction * (sp.lo - c), hi=c + fraction * (sp.hi - c))
        else:
            out[name] = replace(
                sp, lo=fraction * sp.lo, hi=fraction * sp.hi, sigma=fraction * sp.sigma
            )
    return out


def severity(prob: Problem, s: Sample) -> float:
    """The worst impact of a run over its limit (inf for a run that never seats or fails)."""
    sc, f = prob.scenario, s.figures
    seat, buf = f["seat_velocity_mps"], f["buffer_velocity_mps"]
    if not s.simulated or not np.isfinite(seat):
        return float("inf")
    return float(max(seat / sc.v_seat_max, (buf if np.isfinite(buf) else 0.0) / sc.v_buffer_max))


def choose(prob: Problem, table, spreads: dict[str, Spread], k: int, workers: int = 1):
    """The nominal drive and the k - 1 worst one-at-a-time rows, each a drive not chosen before
    (module doc, step 2). Returns (scenarios, ranking of every row)."""
    names = list(spreads)
    labels, rows = sampling.one_at_a_time(prob, spreads)
    runs = run_batch(prob, table, names, rows, workers)
    ranking = []
    for (name, side), row, s in zip(labels, rows, runs):
        ranking.append(
            dict(
                input=name,
                side=side,
                value=float(row[names.index(name)]),
                seat_velocity_mps=s.figures["seat_velocity_mps"],
                buffer_velocity_mps=s.figures["buffer_velocity_mps"],
                severity=severity(prob, s),
                eligible=name not in TIMING_INPUTS,
            )
        )
    order = sorted(
        (j for j, r in enumerate(ranking) if r["eligible"]), key=lambda j: -ranking[j]["severity"]
    )
    nominal = sampling.nominal_row(prob, names)
    chosen = [
        Scenario(
            "nominal", nominal, severity(prob, montecarlo.run_one(prob, table, names, nominal))
        )
    ]
    for j in order:
        if len(chosen) >= k:
            break
        if any(np.array_equal(rows[j], c.row) for c in chosen):
            continue
        r = ranking[j]
        chosen.append(Scenario(f"{r['input']} {r['side']}", rows[j], r["severity"]))
    return chosen, ranking


def drives_of(prob: Problem, table, names: list[str], scenarios: list[Scenario]) -> list[Drive]:
    """The NLP's drives of the scenarios (drawn drive, amplifier gain and offset)."""
    out = []
    for s in scenarios:
        p, _ = sampling.drawn_drive(prob, table, names, s.row)
        x = dict(zip(names, (float(v) for v in s.row)))
        out.append(Drive(p, x.get("amp_gain", 0.0), x.get("amp_offset", 0.0)))
    return out


def robust_optimise(
    prob: Problem,
    spreads: dict[str, Spread],
    scenarios: int = DEFAULT_SCENARIOS,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 1,
    target_rate: float = DEFAULT_TARGET_RATE,
    objective: str = "nominal",
    nominal: Optimum | None = None,
    sample: float = DEFAULT_SAMPLE,
    workers: int = 1,
    spread_fraction: float = 1.0,
    case: str = "scheduled",
    progress=None,
    max_iter: int | None = None,
    start: ScenarioResult | None = None,
) -> RobustOptimum:
    """The robust optimum of ``prob`` over ``spreads`` (times ``spread_fraction``) with
    ``scenarios`` design scenarios, validated on ``samples`` fresh samples (``seed``);
    ``max_iter``: Ipopt's iteration cap of the multi-scenario solve (None: the problem's
    [ocp] max_iter); ``start``: an earlier robust solve of as many scenarios from the same
    nominal optimum to start from (a continuation over the spread; else the nominal optimum).
    Raises what pipeline.optimise and scenarios.solve_scenarios raise."""
    spreads = scaled_spreads(spreads, spread_fraction, prob)
    say = progress or (lambda text: None)
    if nominal is None:
        say("nominal optimum")
        nominal = pipeline.optimise(prob, sample=sample, progress=progress)
    names = list(spreads)
    say("choosing the design scenarios (one at a time, exact runs)")
    chosen, ranking = choose(prob, nominal.table, spreads, scenarios, workers)
    say(f"multi-scenario NLP, {len(chosen)} scenarios")
    t0 = time.perf_counter()
    solved = solve_scenarios(
        drives_of(prob, nominal.table, names, chosen), nominal.result, objective, max_iter, start
    )
    rec = dict(
        level=solved.nominal.smoothing["level"],
        intervals=solved.nominal.mesh.n_flight,
        buffer_phase=solved.nominal.mesh.n_dwell > 0,
        warm=True,
        scenarios=len(chosen),
        status=solved.stats["status"],
        iterations=solved.stats["iterations"],
        wall_s=time.perf_counter() - t0,
    )
    say("validating by exact simulation")
    sim = Simulator(prob)
    val, table, phasing = pipeline.validated_table(solved.nominal, sim, sample, progress)
    optimum = Optimum(solved.nominal, val, [rec], nominal.step, table, phasing)
    runs = [montecarlo.run_one(prob, table, names, s.row) for s in chosen]
    say(f"Monte Carlo on {samples} fresh samples")
    mc = montecarlo.monte_carlo(prob, table, spreads, samples, seed, workers, oat=False)
    return RobustOptimum(
        optimum,
        nominal,
        names,
        chosen,
        runs,
        ranking,
        solved,
        mc,
        target_rate,
        spread_fraction,
        case,
        scenarios,
    )


def summary(rob: RobustOptimum) -> dict:
    """The ``robust`` block of summary.json: scenarios with their inputs and exact landings,
    the choice, the fresh Monte Carlo, the time-area against the nominal optimum."""
    mcs = montecarlo.summary(rob.mc)
    prob = rob.optimum.prob
    nominal_row = sampling.nominal_row(prob, rob.names)
    scen = []
    for s, r, res in zip(rob.scenarios, rob.runs, rob.solve.results):
        changed = {k: float(v) for k, v, v0 in zip(rob.names, s.row, nominal_row) if v != v0}
        scen.append(
            dict(
                label=s.label,
                inputs=changed,
                chosen_severity=s.severity,
                nlp_seat_velocity_mps=res.figures["seat_velocity_mps"],
                nlp_buffer_velocity_mps=res.figures["buffer_velocity_mps"],
                seat_velocity_mps=r.figures["seat_velocity_mps"],
                buffer_velocity_mps=r.figures["buffer_velocity_mps"],
                ta_ratio=r.figures["ta_ratio"],
                soft=r.soft,
                failed_checks=[k for k, ok in r.checks.items() if not ok],
                message=r.message,
            )
        )
    return dict(
        scenario_count=len(rob.scenarios),
        scenarios_requested=rob.requested,
        objective=rob.solve.objective,
        case=rob.case,
        spread_fraction=rob.spread_fraction,
        choice=dict(method=CHOICE_METHOD, excluded=list(TIMING_INPUTS), ranking=rob.ranking),
        scenarios=scen,
        scenarios_land=rob.scenarios_land,
        solve=rob.solve.stats,
        monte_carlo=dict(
            samples=mcs["samples"],
            seed=mcs["seed"],
            fresh=True,
            soft_landing=mcs["soft_landing"],
            all_checks=mcs["all_checks"],
            percentiles={
                k: mcs["percentiles"][k]
                for k in ("seat_velocity_mps", "buffer_velocity_mps", "ta_ratio")
            },
            wall_s=mcs["wall_s"],
        ),
        target_rate=rob.target_rate,
        passes=rob.passes,
        nominal_optimum=dict(ta_ratio=rob.nominal.figures["ta_ratio"], valid=rob.nominal.valid),
        ta_ratio=rob.optimum.figures["ta_ratio"],
        ta_loss=rob.ta_loss,
    )
