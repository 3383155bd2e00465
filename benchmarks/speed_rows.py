"""Benchmark rows of the exact simulator's speed and what uses it (run by benchmarks/run.py).

exact       one ``Simulator.run`` of the committed 3000 rpm / 6 MPa optimum's current.csv
            (results/intake_4ws2em10/fig7_3000rpm_6MPa, 10 us grid): median of REPS runs after
            one warm-up run (the hold state is remembered); wall and CPU time.
montecarlo  ``camless.robustness.montecarlo.monte_carlo`` of that table, 1000 samples of the
            scheduled spread (with the one-at-a-time rows, as ``camless robustness``), 2 worker
            processes: wall time.
sweepwall   ``camless sweep`` at 10 MPa, 1000..7000 rpm step 500 (--quick: step 1500), one chain,
            into a temporary folder (plots and files included): wall time over the sum of the
            speeds' NLP solve times.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from camless.campaigns.sweep import run_sweep
from camless.io.sweep_store import FolderStore
from camless.robustness.montecarlo import monte_carlo
from camless.simulation.current import read_command
from camless.simulation.simulator import Simulator

ROOT = Path(__file__).resolve().parent.parent
OPTIMUM = ROOT / "results" / "intake_4ws2em10" / "fig7_3000rpm_6MPa" / "current.csv"
REPS = 15
MC_SAMPLES, MC_WORKERS = 1000, 2
TARGETS = dict(exact_ms=40.0, montecarlo_s=30.0, sweep_wall_over_solve=1.5)


def _optimum(base):
    prob = base.with_operating_point(rpm=3000, p_0=6e6)
    return prob, read_command(OPTIMUM, prob)


def bench_exact(base, reps: int = REPS) -> dict:
    prob, table = _optimum(base)
    sim = Simulator(prob)
    sim.run(table)
    wall, cpu = [], []
    for _ in range(reps):
        w0, c0 = time.perf_counter(), time.process_time()
        sim.run(table)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return dict(
        table_rows=len(table.t),
        median_s=statistics.median(wall),
        min_s=min(wall),
        cpu_median_s=statistics.median(cpu),
        n=reps,
        target_s=TARGETS["exact_ms"] * 1e-3,
    )


def bench_montecarlo(base, n: int = MC_SAMPLES, workers: int = MC_WORKERS) -> dict:
    prob, table = _optimum(base)
    t0 = time.perf_counter()
    mc = monte_carlo(prob, table, base.uncertainty.case("scheduled"), n, seed=0, workers=workers)
    wall = time.perf_counter() - t0
    runs = len(mc.samples) + 1 + len(mc.oat)
    return dict(
        samples=n, workers=workers, wall_s=wall, runs=runs, target_s=TARGETS["montecarlo_s"]
    )


def bench_sweep_wall(base, step: float = 500.0) -> dict:
    rpms = [1000.0 + step * k for k in range(int(6000 / step) + 1)]
    prob = base.with_operating_point(p_0=10e6)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_sweep(prob, rpms, FolderStore(Path(tmp) / "sweep"), workers=1)
        wall = time.perf_counter() - t0
    solve = sum(float(r.get("solve_s") or 0.0) for r in res.records.values())
    return dict(
        p_0_Pa=10e6,
        speeds=rpms,
        wall_s=wall,
        solve_s=solve,
        ratio=wall / solve if solve > 0 else None,
        valid=sum(bool(r.get("valid")) for r in res.records.values()),
        target=TARGETS["sweep_wall_over_solve"],
    )


def rows(res: dict) -> list[tuple[str, str, str]]:
    """The table rows of whichever of the three ran."""
    out = []
    e = res.get("exact_simulation")
    if e:
        out.append(
            (
                "one exact simulation",
                f"median {e['median_s'] * 1e3:.0f} ms (min {e['min_s'] * 1e3:.0f}, n={e['n']})",
                f"{e['table_rows']}-row optimum table; CPU median {e['cpu_median_s'] * 1e3:.0f} "
                f"ms; target <= {e['target_s'] * 1e3:.0f} ms: "
                f"{'met' if e['median_s'] <= e['target_s'] else 'not met'}",
            )
        )
    m = res.get("montecarlo")
    if m:
        out.append(
            (
                f"{m['samples']}-sample Monte Carlo",
                f"{m['wall_s']:.1f} s wall on {m['workers']} workers",
                f"{m['runs']} exact runs; target <= {m['target_s']:.0f} s: "
                f"{'met' if m['wall_s'] <= m['target_s'] else 'not met'}",
            )
        )
    s = res.get("sweep_wall")
    if s:
        ratio = s["ratio"]
        out.append(
            (
                "sweep wall / solve",
                "-" if ratio is None else f"{ratio:.2f}",
                f"{len(s['speeds'])} speeds at 10 MPa: wall {s['wall_s']:.1f} s, solves "
                f"{s['solve_s']:.1f} s, {s['valid']} valid; target <= {s['target']:.1f}: "
                f"{'met' if ratio is not None and ratio <= s['target'] else 'not met'}",
            )
        )
    return out
