"""Benchmark of camless: solve speed, scale, memory, mesh convergence, single-shooting baseline.

    .venv/bin/python benchmarks/run.py [--quick] [--out benchmarks/results.json]

Prints a table and writes JSON. Targets (issue 5) are reported, never asserted.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from camless import ocp  # noqa: E402
from camless.baseline import step_baseline  # noqa: E402
from camless.export import json_safe  # noqa: E402
from camless.optimise import optimise  # noqa: E402
from camless.parameters import load_problem  # noqa: E402
from camless.simulate import Simulator  # noqa: E402

PROBLEM = HERE.parent / "problems" / "intake_4ws2em10.toml"


def timed(fn, *a, **k):
    t = time.perf_counter()
    out = fn(*a, **k)
    return out, time.perf_counter() - t


def cold(prob, intervals=None):
    """A cold optimisation: step command, relaxation path, homotopy, validation."""
    return timed(optimise, prob, intervals=intervals)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repeats, speeds and meshes")
    ap.add_argument("--out", default=str(HERE / "results.json"))
    args = ap.parse_args()
    q = args.quick
    base = load_problem(PROBLEM)
    out: dict = {"quick": q}
    rows = []

    # one-time build of the transcription (cached afterwards)
    p3 = base.with_operating_point(rpm=3000, p_0=6e6)
    mesh = ocp.Mesh.of(p3)
    ocp.transcription.cache_clear()
    _, t_build = timed(ocp.transcription, mesh, p3.flow_force, False)
    tr = ocp.transcription(mesh, p3.flow_force, False)
    solver = tr.solver(int(p3.ocp["max_iter"]))
    nnz = solver.get_function("nlp_jac_g").sparsity_out(1).nnz()
    out["nlp"] = dict(variables=tr.n_w, constraints=tr.n_g, jac_g_nonzeros=nnz,
                      build_s=t_build, mesh=vars(mesh) if hasattr(mesh, "__dict__") else str(mesh))
    rows.append(("NLP size", f"{tr.n_w} var, {tr.n_g} con, {nnz} nnz(J)",
                 f"build {t_build:.2f} s (once per process)"))

    # cold solves
    reps = 2 if q else 5
    for rpm, p0 in ((3000, 6e6), (6000, 10e6)):
        prob = base.with_operating_point(rpm=rpm, p_0=p0)
        times, its, valid = [], [], []
        for _ in range(reps):
            o, t = cold(prob)
            times.append(t)
            its.append(sum(s["iterations"] for s in o.solves))
            valid.append(o.valid)
        out[f"cold_{rpm}"] = dict(median_s=statistics.median(times), min_s=min(times),
                                  max_s=max(times), iterations=its, valid=valid)
        rows.append((f"cold optimise {rpm} rpm / {p0/1e6:g} MPa",
                     f"median {statistics.median(times):.2f} s (min {min(times):.2f}, max "
                     f"{max(times):.2f})", f"{its} iterations, valid {valid}"))

    # one exact simulation
    sim = Simulator(p3)
    step = step_baseline(p3, sim)
    sims = [timed(sim.run, step.table)[1] for _ in range(5)]
    out["simulation_s"] = statistics.median(sims)
    rows.append(("one exact simulation", f"{statistics.median(sims)*1e3:.0f} ms", "median of 5"))

    # warm sweep against cold solves
    speeds = list(range(1000, 7001, 1500 if q else 500))
    chain_t, n_valid, prev = time.perf_counter(), 0, None
    for rpm in speeds:
        prob = base.with_operating_point(rpm=rpm, p_0=10e6)
        try:
            o = optimise(prob, warm=prev)
            prev, n_valid = o.result, n_valid + o.valid
        except Exception as exc:  # noqa: BLE001 - a benchmark reports, it does not stop
            print(f"  sweep {rpm} rpm: {exc}".splitlines()[0])
    chain_t = time.perf_counter() - chain_t
    cold_t, n_cold = time.perf_counter(), 0
    for rpm in speeds:
        try:
            n_cold += optimise(base.with_operating_point(rpm=rpm, p_0=10e6)).valid
        except Exception as exc:  # noqa: BLE001
            print(f"  cold {rpm} rpm: {exc}".splitlines()[0])
    cold_t = time.perf_counter() - cold_t
    out["sweep"] = dict(speeds=speeds, warm_s=chain_t, cold_s=cold_t, warm_valid=n_valid,
                        cold_valid=n_cold)
    rows.append((f"{len(speeds)}-speed sweep at 10 MPa", f"warm {chain_t:.1f} s / cold {cold_t:.1f} s",
                 f"valid {n_valid} / {n_cold} of {len(speeds)}"))

    # mesh convergence
    meshes = (25, 50, 100) if q else (25, 50, 100, 200, 400)
    conv = []
    for n in meshes:
        try:
            o, t = cold(p3, intervals=n)
            conv.append(dict(intervals=n, wall_s=t, ta_nlp=o.result.figures["ta_ratio"],
                             ta_sim=o.validation.sim.figures["ta_ratio"], valid=o.valid))
        except Exception as exc:  # noqa: BLE001
            conv.append(dict(intervals=n, error=str(exc).splitlines()[0]))
    out["mesh"] = conv
    for c in conv:
        rows.append((f"mesh {c['intervals']} intervals",
                     c.get("error") or f"{c['wall_s']:.1f} s, TA/TA_cam NLP {c['ta_nlp']:.4f} "
                     f"exact {c['ta_sim']:.4f}", "" if "error" in c else f"valid {c['valid']}"))

    # single-shooting baseline, side by side
    from single_shooting import single_shooting

    ss = single_shooting(p3, max_wall=120.0 if q else 600.0)
    tool = out["cold_3000"]
    out["single_shooting"] = ss
    rows.append(("single shooting (SLSQP, 16-knot spline)",
                 f"{ss['wall_s']:.1f} s, TA/TA_cam {ss['ta_ratio']:.3f}, valid {ss['valid']}",
                 f"{ss['simulations']} simulations; {ss['status']}"))
    rows.append(("tool / baseline", f"wall {tool['median_s'] / ss['wall_s']:.3f}x",
                 "validated TA ratio: see above"))

    out["peak_memory_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows.append(("peak memory of the process", f"{out['peak_memory_MB']:.0f} MB", ""))
    w = max(len(r[0]) for r in rows)
    for r in rows:
        print(f"{r[0]:<{w}}  {r[1]}  {r[2]}")
    Path(args.out).write_text(json.dumps(json_safe(out), indent=2) + "\n")
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
