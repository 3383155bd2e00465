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
4. The exact run of every design scenario on that table.
5. Landing corrections ([ocp] scenario_corrections rounds at most): the NLP's smooth model and
   the exact run differ by micrometres at the end of a stroke, and a scenario the NLP lands at
   its limit can hit harder in the exact run. Every scenario but the nominal one whose exact run
   exceeds an impact limit gets a landing margin of [ocp] landing_margin over the ratio of its
   exact impact to its NLP's (corrected_margins), and the multi-scenario NLP is solved again
   from its last solution, validated and run again (steps 3-4). A round is kept if at least
   as many scenarios land and the worst lands no harder (_standing); the rounds end when every
   scenario lands, when a round is not kept, or when its solve fails.
6. Validation: the nominal drive (every check of an optimum), every design scenario run exactly
   (each must land within the limits and pass every limit check), and a Monte Carlo on fresh
   samples (seed ``seed``; the design choice and the corrections draw none) with
   camless.robustness.montecarlo.

The robust optimum passes if all of that holds and the fresh soft-landing rate reaches
``target_rate``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from camless.errors import CamlessError
from camless.optimisation import pipeline
from camless.optimisation.pipeline import DEFAULT_SAMPLE, Optimum
from camless.optimisation.scenarios import Drive, ScenarioResult, solve_scenarios
from camless.problem.parameters import Problem
from camless.problem.uncertainty import Spread
from camless.robustness import montecarlo, sampling
from camless.robustness.montecarlo import MonteCarlo, Sample, run_batch
from camless.simulation.simulator import Simulator

# the nominal drive and the 15 worst one-at-a-time drives: at 1 % of the bundled spread the
# smallest K whose tables pass at both 3000 rpm / 6 MPa and 6000 rpm / 10 MPa; K = 8 misses
# 95 % at 3000 rpm and at 6000 rpm spends minutes in MUMPS without the constraint
# regularisation (results/benchmark/robust_rows.txt, docs/robustness.md "Scenario choice")
DEFAULT_SCENARIOS = 16
DEFAULT_TARGET_RATE = 0.95
DEFAULT_SAMPLES = 200
TIMING_INPUTS = ("timing_offset", "timing_jitter")
# landing corrections (module doc, step 5): a corrected margin is at least this share of [ocp]
# landing_margin, and an NLP impact is taken as at least this share of its limit (an NLP that
# does not touch the buffer where the exact run hits it)
MIN_MARGIN_SHARE = 0.25
MIN_NLP_IMPACT = 0.05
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
    corrections: list[dict] = field(default_factory=list)  # the landing corrections' rounds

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
    def landing_margins(self) -> list[float]:
        """Every design scenario's landing margin: the last kept correction's, else [ocp]
        landing_margin."""
        kept = [c for c in self.corrections if c.get("kept")]
        if kept:
            return list(kept[-1]["landing_margins"])
        return [float(self.optimum.prob.ocp["landing_margin"])] * len(self.scenarios)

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
    drives = drives_of(prob, nominal.table, names, chosen)
    args = (objective, max_iter, start)
    design = _designed(prob, nominal, names, chosen, drives, args, sample, say)
    design, corrections = _corrected(
        design, prob, nominal, names, chosen, drives, max_iter, sample, say
    )
    optimum, runs, solved = design
    say(f"Monte Carlo on {samples} fresh samples")
    mc = montecarlo.monte_carlo(prob, optimum.table, spreads, samples, seed, workers, oat=False)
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
        corrections,
    )


def _designed(prob, nominal, names, chosen, drives, solve_args, sample, say=lambda t: None):
    """(optimum, exact runs of the design scenarios, multi-scenario solution) of one
    multi-scenario solve of ``drives`` (``solve_args``: objective, Ipopt cap, start), its table
    validated on the nominal drive (with the landing re-timing)."""
    t0 = time.perf_counter()
    solved = solve_scenarios(drives, nominal.result, *solve_args)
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
    val, table, phasing = pipeline.validated_table(solved.nominal, sim, sample)
    optimum = Optimum(solved.nominal, val, [rec], nominal.step, table, phasing)
    runs = [montecarlo.run_one(prob, table, names, s.row) for s in chosen]
    return optimum, runs, solved


def landing_ratio(prob: Problem, run: Sample, nlp: dict) -> float:
    """How much harder a design scenario's exact run lands than its NLP: the exact impact over
    the NLP's, at the impact (seat or buffer) that exceeds its limit most; 1 where the exact run
    lands within both limits."""
    sc, f = prob.scenario, run.figures
    worst = 1.0
    for key, limit in (("seat", sc.v_seat_max), ("buffer", sc.v_buffer_max)):
        exact = f[f"{key}_velocity_mps"]
        if not np.isfinite(exact) or exact <= limit:
            continue
        worst = max(worst, exact / max(abs(nlp[f"{key}_velocity_mps"]), MIN_NLP_IMPACT * limit))
    return worst


def corrected_margins(prob: Problem, margins: np.ndarray, ratios: np.ndarray) -> np.ndarray:
    """The landing margins of the next correction round: each scenario whose exact run lands
    ``ratio`` times harder than its NLP gets [ocp] landing_margin / ratio (never more than its
    margin, never less than MIN_MARGIN_SHARE of landing_margin); the nominal scenario (0) keeps
    its margin: its table is re-timed on the nominal drive."""
    aim = prob.ocp["landing_margin"]
    out = np.array(margins, dtype=float)
    hard = np.asarray(ratios) > 1.0
    hard[0] = False
    out[hard] = np.clip(aim / np.asarray(ratios)[hard], MIN_MARGIN_SHARE * aim, out[hard])
    return out


def _with_margins(drives: list[Drive], margins: np.ndarray) -> list[Drive]:
    """The drives with their own [ocp] landing_margin."""
    return [
        replace(d, prob=replace(d.prob, ocp={**d.prob.ocp, "landing_margin": float(m)}))
        for d, m in zip(drives, margins)
    ]


def _standing(prob: Problem, runs: list[Sample]) -> tuple[int, float]:
    """A design's scenarios in their exact runs: how many land within every limit and pass
    every check, and the worst severity (a correction is kept if neither is worse)."""
    ok = sum(r.soft and all(r.checks.values()) for r in runs)
    return ok, max(severity(prob, r) for r in runs)


def improves(before: tuple[int, float], after: tuple[int, float]) -> bool:
    """Whether a correction round is kept: its (scenarios landing, worst severity) against
    the last kept design's, at least as many landing and the worst no harder."""
    return after[0] >= before[0] and after[1] <= before[1]


def _corrected(design, prob, nominal, names, chosen, drives, max_iter, sample, say):
    """Landing corrections (module doc, step 5): up to [ocp] scenario_corrections re-solves,
    each with the margins of the scenarios that land too hard lowered by how much harder their
    exact runs land than their NLP (corrected_margins), continued from the last solution; a
    round is kept if at least as many scenarios land and the worst lands no harder
    (_standing, improves), else (or when its solve fails) the last kept design stands. The
    final solve's stats gain total_iterations and total_wall_s over every solve and
    design_continued, whether the first solve started from an earlier design (``start``).
    Returns (design, the rounds' records)."""
    margins = np.full(len(drives), prob.ocp["landing_margin"])
    first = design[2].stats
    rounds: list[dict] = []
    for k in range(int(prob.ocp["scenario_corrections"])):
        _, runs, solved = design
        ratios = [landing_ratio(prob, r, res.figures) for r, res in zip(runs, solved.results)]
        new = corrected_margins(prob, margins, np.array(ratios))
        if np.array_equal(new, margins):
            break
        say(f"landing correction {k + 1}: {int(np.sum(new < margins))} scenarios")
        rec = dict(round=k + 1, landing_margins=[float(m) for m in new])
        args = (solved.objective, max_iter, solved)
        try:
            trial = _designed(
                prob, nominal, names, chosen, _with_margins(drives, new), args, sample
            )
        except CamlessError as err:
            att = (getattr(err, "attempts", None) or [{}])[0]
            rounds.append(
                dict(rec, kept=False, **_solve_figures(att), message=str(err).splitlines()[0])
            )
            break
        ok, worst = _standing(prob, trial[1])
        kept = improves(_standing(prob, runs), (ok, worst))
        rounds.append(
            dict(
                rec,
                kept=kept,
                **_solve_figures(trial[2].stats),
                scenarios_landing=ok,
                worst_severity=worst,
            )
        )
        if not kept:
            break
        design, margins = trial, new
    design[2].stats.update(
        total_iterations=first["iterations"] + sum(r.get("iterations") or 0 for r in rounds),
        total_wall_s=first["wall_s"] + sum(r.get("wall_s") or 0.0 for r in rounds),
        design_continued=first["continued"],
    )
    return design, rounds


def _solve_figures(stats: dict) -> dict:
    """A solve's status, iterations and wall time (of its stats or its error's attempt)."""
    return {k: stats.get(k) for k in ("status", "iterations", "wall_s")}


def summary(rob: RobustOptimum) -> dict:
    """The ``robust`` block of summary.json: scenarios with their inputs and exact landings,
    the choice, the fresh Monte Carlo, the time-area against the nominal optimum."""
    mcs = montecarlo.summary(rob.mc)
    prob = rob.optimum.prob
    nominal_row = sampling.nominal_row(prob, rob.names)
    scen = []
    for s, r, res, margin in zip(rob.scenarios, rob.runs, rob.solve.results, rob.landing_margins):
        changed = {k: float(v) for k, v, v0 in zip(rob.names, s.row, nominal_row) if v != v0}
        scen.append(
            dict(
                label=s.label,
                inputs=changed,
                chosen_severity=s.severity,
                landing_margin=margin,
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
        corrections=rob.corrections,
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
