"""How far below the warm chain a warm-started sweep could go with Ipopt: the floor of a warm start.

    .venv/bin/python benchmarks/warm_start_floor.py [--out results/benchmark/warm_start_floor.json]

Prints a table and writes it as JSON (default results/benchmark/warm_start_floor.json, the table
beside it as .txt); about a minute.

The benchmark's sweep (benchmarks/run.py: 13 speeds 1000..7000 rpm at 10 MPa, each
``optimise(prob, warm=previous.result)``, the first cold) is run twice in this process; the
second pass has every Ipopt instance built, so its solve times hold no build. Then every speed
is solved once more, started from *its own* optimum, on its own mesh and smoothing level:

primal      from its primal point alone, with the options of a start from a neighbour
            (``ocp.NEAR_OPTS``): what a start without multipliers costs when it is the answer
            itself (a measured floor, not a theorem: a start can happen to take fewer);
primal-dual from its primal point and multipliers (``ocp.WARM_OPTS``).

The cold solve at 3000 rpm / 6 MPa (NLP solves of a cold ``optimise``, median of 3, instances
built) is the unit of the benchmark's sweep target (13-speed warm sweep under 5 cold solves).
The lower bound printed is what a chain costs that keeps the two cold starts this pipeline makes
(the first speed; 3500 rpm, where the neighbour rests on the buffer and this speed cannot) and
reaches every other speed at the primal floor; the second one, at the primal-dual floor (an
oracle: a start from a neighbour has no such multipliers). Times are wall time on this machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from camless.io.results import json_safe
from camless.optimisation import ocp
from camless.optimisation.pipeline import optimise
from camless.problem.parameters import load_problem

HERE = Path(__file__).resolve().parent
SPEEDS = range(1000, 7001, 500)
P_0 = 10e6


def chain(base) -> list:
    """The benchmark's warm chain: [(rpm, Optimum)]."""
    out, prev = [], None
    for rpm in SPEEDS:
        opt = optimise(
            base.with_operating_point(rpm=rpm, p_0=P_0), warm=None if prev is None else prev.seed
        )
        if opt.valid:
            prev = opt
        out.append((rpm, opt))
    return out


def from_own_optimum(res, multipliers: bool) -> tuple[int, float, str]:
    """(iterations, wall [s], status) of Ipopt started from the optimum ``res`` at its own
    operating point, mesh, smoothing level and (buffer phase) stroke shares."""
    prob, mesh = res.prob, res.mesh
    tr = ocp.transcription(mesh, prob.flow_force, prob.drive["A_port"] > 0)
    lbx, ubx = ocp.bounds(tr, prob)
    w = np.asarray(res.warm["x"], dtype=float)
    p = ocp.parameters(tr, prob, ocp.smoothing_widths(prob, res.smoothing["level"]), tr.phases(w))
    solver = tr.solver(int(prob.ocp["max_iter"]), ocp.WARM_OPTS if multipliers else ocp.NEAR_OPTS)
    args = dict(x0=np.clip(w, lbx, ubx), p=p, lbx=lbx, ubx=ubx, lbg=tr.lbg, ubg=tr.ubg)
    if multipliers:
        args.update(lam_x0=res.warm["lam_x"], lam_g0=res.warm["lam_g"])
    solver(**args)  # the instance's first call sets up its memory: time the second
    t0 = time.perf_counter()
    solver(**args)
    st = solver.stats()
    return int(st["iter_count"]), time.perf_counter() - t0, st["return_status"]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--out", default=str(HERE.parent / "results" / "benchmark" / "warm_start_floor.json")
    )
    args = ap.parse_args()
    base = load_problem(HERE.parent / "problems" / "intake_4ws2em10.toml")
    t_start = time.perf_counter()
    started = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    p36 = base.with_operating_point(rpm=3000, p_0=6e6)
    optimise(p36)  # builds the coarse and default meshes' instances
    cold = statistics.median(sum(s["wall_s"] for s in optimise(p36).solves) for _ in range(3))
    chain(base)  # first pass: builds every instance the chain needs
    rows = []
    for rpm, opt in chain(base):
        res = opt.result
        solve_s = sum(s["wall_s"] for s in opt.solves)
        its = sum(s["iterations"] for s in opt.solves)
        cold_start = any(not s.get("warm", False) for s in opt.solves)
        p_it, p_s, p_st = from_own_optimum(res, multipliers=False)
        d_it, d_s, d_st = from_own_optimum(res, multipliers=True)
        rows.append(
            dict(
                rpm=rpm,
                valid=opt.valid,
                buffer_phase=res.mesh.n_dwell > 0,
                chain_cold=cold_start,
                chain_iterations=its,
                chain_solve_s=solve_s,
                primal_iterations=p_it,
                primal_s=p_s,
                primal_status=p_st,
                primal_dual_iterations=d_it,
                primal_dual_s=d_s,
                primal_dual_status=d_st,
            )
        )
    chain_s = sum(r["chain_solve_s"] for r in rows)
    kept = sum(r["chain_solve_s"] for r in rows if r["chain_cold"])
    floor = sum(r["primal_s"] for r in rows if not r["chain_cold"])
    floor_pd = sum(r["primal_dual_s"] for r in rows if not r["chain_cold"])
    res = dict(
        started=started,
        cold_solve_3000rpm_6MPa_s=cold,
        rows=rows,
        chain_solve_s=chain_s,
        chain_ratio=chain_s / cold,
        cold_starts_s=kept,
        warm_floor_s=floor,
        lower_bound_ratio=(kept + floor) / cold,
        warm_floor_primal_dual_s=floor_pd,
        lower_bound_primal_dual_ratio=(kept + floor_pd) / cold,
        total_s=time.perf_counter() - t_start,
    )

    lines = []

    def say(text: str) -> None:
        print(text)
        lines.append(text)

    say(f"{'rpm':>5} {'mesh':>13} {'chain':>18} {'own optimum: primal':>22} {'primal-dual':>14}")
    for r in rows:
        mesh = "buffer phase" if r["buffer_phase"] else "uniform"
        chain_txt = f"{r['chain_iterations']} it {r['chain_solve_s']:.2f} s" + (
            " (cold)" if r["chain_cold"] else ""
        )
        say(
            f"{r['rpm']:>5} {mesh:>13} {chain_txt:>18} "
            f"{r['primal_iterations']:>9} it {r['primal_s']:.2f} s "
            f"{r['primal_dual_iterations']:>7} it {r['primal_dual_s']:.2f} s"
        )
    say(f"cold solve 3000 rpm / 6 MPa (median of 3): {cold:.2f} s")
    say(f"chain (no builds): {chain_s:.2f} s = {res['chain_ratio']:.1f} cold solves")
    say(
        f"lower bound: its cold starts {kept:.2f} s + the other speeds from their own optimum "
        f"(primal) {floor:.2f} s = {res['lower_bound_ratio']:.1f} cold solves (target: 5)"
    )
    say(
        f"the same with the own optimum's multipliers as well (no start from a neighbour has "
        f"them): {kept:.2f} + {floor_pd:.2f} s = {res['lower_bound_primal_dual_ratio']:.1f} "
        f"cold solves"
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(json_safe(res), indent=1) + "\n", encoding="utf-8")
    out.with_suffix(".txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"written: {out} and {out.with_suffix('.txt')}")


if __name__ == "__main__":
    main()
