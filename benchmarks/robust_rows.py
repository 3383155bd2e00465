"""Benchmark rows of the robust design (run by benchmarks/run.py, ``--only robust``).

robust      ``camless.robustness.design.robust_optimise`` from one cold nominal optimum per
            operating point (POINT_PLANS). At 3000 rpm / 6 MPa: K = 2, 4, 8, 16 design
            scenarios at SMALL_FRACTION of the declared scheduled spread (SMALL_PLAN: each to
            the problem's Ipopt cap, K = 16 with Ipopt's constraint regularisation from [ocp]
            regularise_from; and K = 8, 16 with the full [ocp] scenario_seat_slack), and K = 2,
            4, 8 at the declared spread; at 6000 rpm / 10 MPa K = 8 and 16 at SMALL_FRACTION
            (FULL_CAP iterations at most). Per design: the multi-scenario solves' wall time and
            iterations (the landing corrections' included) and the status, the whole design's
            wall time (scenario choice, solves, validation, a SAMPLES-sample fresh Monte Carlo
            on WORKERS workers), the fresh soft-landing rate, the time-area loss and whether it
            passes. The cold robust solve is the nominal optimum's solve time plus the
            multi-scenario solves' (target <= 20 s).
robustsweep ``camless sweep --robust`` at 10 MPa, 1000..7000 rpm step 500, at SMALL_FRACTION
            of the spread, once per SWEEP_PLAN row (K scenarios, an Ipopt cap per design),
            SAMPLES fresh drives per speed, one chain, into a temporary folder: wall time
            (target <= 5 min) and the speeds whose robust optimum passes.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path

from camless.campaigns.sweep import run_sweep
from camless.errors import CamlessError
from camless.io.sweep_store import FolderStore
from camless.optimisation.pipeline import optimise
from camless.robustness.design import DEFAULT_SCENARIOS, robust_optimise

SMALL_FRACTION, FULL_FRACTION = 0.01, 1.0
# (K, Ipopt iterations at most (None: [ocp] max_iter), [ocp] scenario_seat_slack)
SMALL_PLAN = [(2, None, 0.0), (4, None, 0.0), (8, None, 0.0), (16, None, 0.0)]
SMALL_PLAN += [(8, None, 1.0), (16, None, 1.0)]
FULL_KS = (2, 4, 8)
FULL_CAP = 300  # Ipopt iterations of a design at the declared spread
# per operating point (rpm, p_0): (K, fraction, Ipopt cap, seat slack) of each design row
POINT_PLANS = {
    (3000.0, 6e6): [(k, SMALL_FRACTION, cap, slack) for k, cap, slack in SMALL_PLAN]
    + [(k, FULL_FRACTION, FULL_CAP, 0.0) for k in FULL_KS],
    # K = 8 here (no constraint regularisation below [ocp] regularise_from) spent 14 min in
    # MUMPS's unblocked kernels without finishing 300 iterations (docs/robustness.md)
    (6000.0, 10e6): [(16, SMALL_FRACTION, FULL_CAP, 0.0)],
}
SAMPLES, WORKERS = 200, 2
TARGET_COLD_S = 20.0
TARGET_SWEEP_S = 300.0
# the sweep's designs: (scenarios per speed, Ipopt iterations per design at most); K = 2 is
# the cheapest design, K = 16 the default (DEFAULT_SCENARIOS). Uncapped, the K = 2 design at
# 1000 rpm runs > 24 min; at K = 16 the 1000-3000 rpm designs do not converge in 150
SWEEP_PLAN = [(2, 150), (DEFAULT_SCENARIOS, 60)]
SWEEP_SPEEDS = [1000.0 + 500.0 * k for k in range(13)]


def _design(prob, spreads, nominal, k, fraction, cap, slack) -> dict:
    t0 = time.perf_counter()
    row = dict(scenarios=k, spread_fraction=fraction, max_iter=cap, seat_slack=slack)
    try:
        rob = robust_optimise(
            replace(prob, ocp={**prob.ocp, "scenario_seat_slack": slack}),
            spreads,
            scenarios=k,
            samples=SAMPLES,
            nominal=nominal,
            workers=WORKERS,
            spread_fraction=fraction,
            max_iter=cap,
        )
    except CamlessError as err:
        att = (getattr(err, "attempts", None) or [{}])[0]
        row.update(
            status=att.get("status", type(err).__name__),
            iterations=att.get("iterations"),
            solve_s=att.get("wall_s"),
            message=str(err).splitlines()[0],
        )
    else:
        st = rob.solve.stats
        row.update(
            status=st["status"],
            iterations=st["total_iterations"],
            solve_s=st["total_wall_s"],
            corrections=sum(bool(c.get("kept")) for c in rob.corrections),
            n_variables=st["n_variables"],
            rate=rob.rate,
            ta_loss=rob.ta_loss,
            passes=rob.passes,
        )
    row["design_s"] = time.perf_counter() - t0
    return row


def bench_robust(base, log=lambda text: None) -> dict:
    designs, nominal_s = [], {}
    for (rpm, p_0), plan in POINT_PLANS.items():
        prob = base.with_operating_point(rpm=rpm, p_0=p_0)
        spreads = prob.uncertainty.case("scheduled")
        nominal = optimise(prob)
        nominal_s[f"{rpm:g}"] = t_nom = float(sum(s["wall_s"] for s in nominal.solves))
        for k, fraction, cap, slack in plan:
            d = _design(prob, spreads, nominal, k, fraction, cap, slack)
            d.update(rpm=rpm, p_0=p_0)
            d["cold_solve_s"] = None if d["solve_s"] is None else t_nom + d["solve_s"]
            log(
                f"  {rpm:g} rpm K = {k} x{fraction:g} slack {slack:g}: {d['status']}, "
                f"{d['iterations']} it, {d['solve_s']} s"
            )
            designs.append(d)
    return dict(nominal_solve_s=nominal_s, designs=designs, target_cold_s=TARGET_COLD_S)


def bench_robust_sweep(base) -> dict:
    """One sweep per SWEEP_PLAN row."""
    return dict(sweeps=[_sweep(base, k, cap) for k, cap in SWEEP_PLAN])


def _sweep(base, k: int, cap: int) -> dict:
    prob = base.with_operating_point(p_0=10e6)
    design = dict(
        spreads=prob.uncertainty.case("scheduled"),
        scenarios=k,
        samples=SAMPLES,
        spread_fraction=SMALL_FRACTION,
        max_iter=cap,
    )
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_sweep(prob, SWEEP_SPEEDS, FolderStore(Path(tmp) / "sweep"), robust=design)
        wall = time.perf_counter() - t0
    recs = res.records.values()
    return dict(
        scenarios=k,
        max_iter=cap,
        speeds=SWEEP_SPEEDS,
        wall_s=wall,
        valid=sum(bool(r.get("valid")) for r in recs),
        robust_passes=sum(bool(r.get("robust_passes")) for r in recs),
        robust_status={f"{r['rpm']:g}": r.get("robust_status") for r in recs},
        passing_speeds=[r["rpm"] for r in recs if r.get("robust_passes")],
        target_s=TARGET_SWEEP_S,
    )


def _share(v) -> str:
    return "-" if v is None else f"{100 * v:.2f} %"


def rows(res: dict) -> list[tuple[str, str, str]]:
    out = []
    r = res.get("robust") or {"designs": []}
    for d in r["designs"]:
        ok = d["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        cold = d["cold_solve_s"]
        verdict = "met" if ok and cold is not None and cold <= r["target_cold_s"] else "not met"
        rate = "-" if d.get("rate") is None else f"{d['rate']:.1%}"
        its, solve = d.get("iterations"), d.get("solve_s")
        per_it = f"{solve / its:.2f} s/it" if its and solve else "-"
        out.append(
            (
                f"robust {d.get('rpm', 3000):g} K={d['scenarios']} x{d['spread_fraction']:g}"
                + (f" slack {d['seat_slack']:g}" if d.get("seat_slack") else ""),
                "-" if cold is None else f"{cold:.1f} s cold solve",
                f"{d['status']}, {d['iterations']} it ({per_it}), scenario solve "
                f"{d['solve_s'] or 0:.1f} s, {d.get('corrections') or 0} landing corrections, "
                f"design {d['design_s']:.0f} s; fresh rate {rate}, loss {_share(d.get('ta_loss'))}, "
                f"{'passes' if d.get('passes') else 'fails'}; "
                f"target <= {r['target_cold_s']:.0f} s converged: {verdict}",
            )
        )
    sweeps = (res.get("robust_sweep") or {}).get("sweeps", [])
    for sw in sweeps:
        ok = sw["wall_s"] <= sw["target_s"]
        speeds = ", ".join(f"{v:g}" for v in sorted(sw["passing_speeds"])) or "none"
        out.append(
            (
                f"robust sweep {len(sw['speeds'])} speeds K={sw['scenarios']}",
                f"{sw['wall_s']:.0f} s wall",
                f"10 MPa, K = {sw['scenarios']} at x{SMALL_FRACTION:g} of the spread, "
                f"{sw['max_iter']} Ipopt iterations per design: {sw['valid']} valid, "
                f"{sw['robust_passes']} robust passes ({speeds} rpm); "
                f"target <= {sw['target_s']:.0f} s: {'met' if ok else 'not met'}",
            )
        )
    return out
