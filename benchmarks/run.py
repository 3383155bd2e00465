"""Benchmark of the optimiser: cold solves, warm-started sweep, exact simulation, memory, mesh
convergence, and the single-shooting baseline side by side.

    .venv/bin/python benchmarks/run.py [--quick] [--out results/benchmark/results.json]
                                      [--only cold,sim,sweep,mesh,shooting,exact,montecarlo,sweepwall,robust,robustsweep]

Prints a table and writes the figures as JSON (default results/benchmark/results.json, the
table beside it as results.txt). The issue's
targets are reported, never asserted. Run it on an otherwise idle machine: every figure is wall
time of one process (CPU time is recorded as well).

Definitions
-----------
cold solve      the NLP solves of one cold ``camless.optimisation.pipeline.optimise(prob)`` (level 0 from the
                step command, then the smoothing homotopy, and any extra level the validation
                asks for): the sum of ``Optimum.solves[*]["wall_s"]``, what ``camless optimise``
                prints as "solve time". No Ipopt warm start is reused; the transcription and its
                Ipopt instances are built once per process and cached, and that one-time build is
                reported separately ("build").
cold optimise   the whole ``optimise(prob)`` call: step command (exact simulations and root
                finding), cold solve, validation by exact simulation.
sweep           13 speeds 1000..7000 rpm (step 500) at 10 MPa, each ``optimise(prob,
                warm=previous.result)`` (the first cold), against 13 cold optimisations.
simulation      one ``Simulator.run`` of the 3000 rpm optimum's exported table (10 us grid).
mesh            25, 40, 50, 60 (the default), 100, 200, 400 flight intervals at 3000 rpm / 6 MPa,
                1500 rpm / 10 MPa and 4000 rpm / 10 MPa: each cold (as ``camless optimise
                --intervals N``) and continued from the next coarser mesh's optimum (one local
                optimum followed through the meshes: the discretisation error). Reference: the
                best validated TA on 400 intervals (on 200 where both 400-interval solves
                fail, as at 4000 rpm / 10 MPa). The default-mesh target is judged on the
                cold column, at every point (one point alone does not set a default: 40
                intervals are within 0.5 % at 3000 rpm / 6 MPa, not at 4000 rpm / 10 MPa).
                Each Ipopt call of the study is capped at MESH_SOLVE_CAP_S of wall time.
single shooting benchmarks/single_shooting.py at 3000 rpm / 6 MPa (SLSQP around the exact
                simulator, 16-knot spline, capped at 10 min).
exact, montecarlo, sweepwall
                the exact simulator's rows (benchmarks/speed_rows.py): one exact simulation of
                the committed 3000 rpm optimum's table, a 1000-sample Monte Carlo on 2 workers,
                the sweep's wall time over its solve time. Alone (``--only`` of these) they skip
                the NLP build and the memory row.
robust          the robust design's rows (benchmarks/robust_rows.py): K = 2 .. 16 design
                scenarios at 1 % of the declared spread (K = 8 and 16 also with the full seat
                slack of the scenarios) and K = 2, 4, 8 at the declared spread, each from one
                cold nominal optimum at 3000 rpm / 6 MPa, and K = 16 at 1 % at 6000 rpm /
                10 MPa: the cold robust solve (nominal solve + multi-scenario solves) against
                its 20 s target.
robustsweep     ``camless sweep --robust`` at 10 MPa, 13 speeds, K = 2 and 16 at 1 % of the spread
                (benchmarks/robust_rows.py), against its 5-minute target.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

import robust_rows  # noqa: E402
import speed_rows  # noqa: E402
from camless.io.results import json_safe  # noqa: E402
from camless.optimisation import ocp  # noqa: E402
from camless.optimisation.pipeline import DEFAULT_SAMPLE, optimise, validated_table  # noqa: E402
from camless.problem.parameters import load_problem  # noqa: E402
from camless.simulation.simulator import Simulator  # noqa: E402

PROBLEM = HERE.parent / "problems" / "intake_4ws2em10.toml"
NLP_SECTIONS = ("cold", "sim", "sweep", "mesh", "shooting")
SECTIONS = (*NLP_SECTIONS, "exact", "montecarlo", "sweepwall", "robust", "robustsweep")
MESH_TA_TOL = 0.005  # the default mesh: coarsest whose validated TA is within 0.5 % of 400's


def log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


ONE_SOLVE = """
import sys
from camless.optimisation.pipeline import optimise
from camless.problem.parameters import load_problem
o = optimise(load_problem(sys.argv[1]).with_operating_point(rpm=3000, p_0=6e6))
# VmHWM: peak resident set of this process image (ru_maxrss survives exec from the parent)
hwm = [line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM")]
print(float(hwm[0]) / 1024.0, o.valid)
"""


def bench_memory() -> dict:
    """Peak resident memory [MB] of a fresh process that does one cold optimise at 3000 rpm /
    6 MPa (imports, build, step command, solve, validation) - what one `camless optimise` needs."""
    import subprocess

    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", ONE_SOLVE, str(PROBLEM)], capture_output=True, text=True, check=True
    ).stdout.split()
    return dict(peak_MB=float(out[0]), valid=out[1] == "True", wall_s=time.perf_counter() - t0)


def run_optimise(prob, **kw) -> dict:
    """optimise() with its wall and CPU time and the figures the benchmark reports."""
    w0, c0 = time.perf_counter(), time.process_time()
    try:
        o = optimise(prob, **kw)
    except Exception as exc:  # noqa: BLE001 - a benchmark reports, it does not stop
        return dict(
            error=f"{type(exc).__name__}: {str(exc).splitlines()[0]}",
            wall_s=time.perf_counter() - w0,
            cpu_s=time.process_time() - c0,
        )
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    f, fs = o.result.figures, o.validation.sim.figures
    return dict(
        wall_s=wall,
        cpu_s=cpu,
        solve_s=sum(s["wall_s"] for s in o.solves),
        iterations=sum(s["iterations"] for s in o.solves),
        solves=[
            dict(
                level=s["level"], iterations=s["iterations"], status=s["status"], wall_s=s["wall_s"]
            )
            for s in o.solves
        ],
        cold_fallback=kw.get("warm") is not None and any(not s["warm"] for s in o.solves),
        valid=o.valid,
        failed=[c["name"] for c in o.validation.failed()],
        ta_nlp=f["ta_ratio"],
        ta_sim=fs["ta_ratio"],
        ta_agreement=fs["ta_m2s"] / f["ta_m2s"] - 1,
        seat_velocity_mps=fs["seat_velocity_mps"],
        buffer_velocity_mps=fs["buffer_velocity_mps"],
        retimed_us=None if o.phasing is None else o.phasing.delta_s * 1e6,
        _opt=o,
    )


def stats(values) -> dict:
    v = list(values)
    return dict(median=statistics.median(v), min=min(v), max=max(v), n=len(v))


def public(r: dict) -> dict:
    return {k: v for k, v in r.items() if not k.startswith("_")}


# ---------------------------------------------------------------------------------------------
def bench_build(base) -> dict:
    """One-time build of the default transcription and its Ipopt instances, and the NLP size."""
    prob = base.with_operating_point(rpm=3000, p_0=6e6)
    mesh = ocp.Mesh.of(prob)
    ocp.transcription.cache_clear()
    t0 = time.perf_counter()
    tr = ocp.transcription(mesh, prob.flow_force, prob.drive["A_port"] > 0)
    t_mx = time.perf_counter() - t0
    max_iter = int(prob.ocp["max_iter"])
    opt_sets = {
        "cold": None,
        "near": ocp.NEAR_OPTS,
        "warm": ocp.WARM_OPTS,
        "homotopy": ocp.HOMOTOPY_OPTS,
    }
    builds = {}
    for name, extra in opt_sets.items():
        t0 = time.perf_counter()
        solver = tr.solver(max_iter, extra)
        builds[name] = time.perf_counter() - t0
    jac = solver.get_function("nlp_jac_g").sparsity_out(1).nnz()
    hess = solver.get_function("nlp_hess_l").sparsity_out(0).nnz()
    lbx, ubx = ocp.bounds(tr, prob)
    free = int(np.sum(lbx < ubx))
    return dict(
        mesh=dict(pre=mesh.n_pre, flight=mesh.n_flight, post=mesh.n_post, degree=mesh.degree),
        variables=tr.n_w,
        free_variables=free,
        constraints=tr.n_g,
        jac_g_nonzeros=jac,
        hess_lag_nonzeros=hess,
        transcription_s=t_mx,
        ipopt_instances_s=builds,
        build_s=t_mx + sum(builds.values()),
    )


def bench_cold(base, reps: int) -> dict:
    out = {}
    for rpm, p0 in ((3000, 6e6), (6000, 10e6)):
        prob = base.with_operating_point(rpm=rpm, p_0=p0)
        sim = Simulator(prob)
        runs = []
        for k in range(reps):
            r = run_optimise(prob, sim=sim)
            log(
                f"  cold {rpm} rpm run {k + 1}/{reps}: "
                + (
                    r.get("error")
                    or f"solve {r['solve_s']:.2f} s, optimise {r['wall_s']:.2f} s, "
                    f"{r['iterations']} iterations, valid {r['valid']}"
                )
            )
            runs.append(r)
        ok = [r for r in runs if "error" not in r]
        out[f"{rpm}rpm_{p0 / 1e6:g}MPa"] = dict(
            rpm=rpm,
            p_0_Pa=p0,
            runs=[public(r) for r in runs],
            solve_s=stats(r["solve_s"] for r in ok) if ok else None,
            optimise_s=stats(r["wall_s"] for r in ok) if ok else None,
            cpu_s=stats(r["cpu_s"] for r in ok) if ok else None,
            iterations=stats(r["iterations"] for r in ok) if ok else None,
            valid=all(r.get("valid") for r in runs),
            ta_sim=ok[0]["ta_sim"] if ok else None,
            _last=ok[-1] if ok else None,
        )
    return out


def bench_sim(base, optimum) -> dict:
    prob = base.with_operating_point(rpm=3000, p_0=6e6)
    sim = Simulator(prob)
    table = optimum.table
    sim.run(table)  # first call: hold-state Newton solve, memoised
    t = []
    for _ in range(7):
        t0 = time.perf_counter()
        sim.run(table)
        t.append(time.perf_counter() - t0)
    return dict(
        table_rows=len(table.t), **{f"{k}_s": v for k, v in stats(t).items() if k != "n"}, n=len(t)
    )


def bench_sweep(base, speeds) -> dict:
    warm_runs, prev = [], None
    t0, b0 = time.perf_counter(), ocp.instance_build_seconds()
    for rpm in speeds:
        prob = base.with_operating_point(rpm=rpm, p_0=10e6)
        r = run_optimise(prob, warm=None if prev is None else prev.seed)
        if "error" not in r and r["valid"]:
            prev = r["_opt"]  # as camless sweep: the chain goes on from the last valid speed
        log(
            f"  warm chain {rpm} rpm: "
            + (
                r.get("error")
                or f"{r['wall_s']:.2f} s, "
                f"{r['iterations']} iterations, valid {r['valid']}, cold fallback {r['cold_fallback']}"
            )
        )
        warm_runs.append(dict(rpm=rpm, **public(r)))
    warm_s, warm_build = time.perf_counter() - t0, ocp.instance_build_seconds() - b0
    cold_runs = []
    t0, b0 = time.perf_counter(), ocp.instance_build_seconds()
    for rpm in speeds:
        r = run_optimise(base.with_operating_point(rpm=rpm, p_0=10e6))
        log(
            f"  cold {rpm} rpm: "
            + (
                r.get("error")
                or f"{r['wall_s']:.2f} s, {r['iterations']} iterations, valid {r['valid']}"
            )
        )
        cold_runs.append(dict(rpm=rpm, **public(r)))
    cold_s, cold_build = time.perf_counter() - t0, ocp.instance_build_seconds() - b0
    return dict(
        p_0_Pa=10e6,
        speeds=list(speeds),
        warm_s=warm_s,
        cold_s=cold_s,
        warm_valid=sum(bool(r.get("valid")) for r in warm_runs),
        cold_valid=sum(bool(r.get("valid")) for r in cold_runs),
        warm_solve_s=sum(r.get("solve_s", 0.0) for r in warm_runs),
        cold_solve_s=sum(r.get("solve_s", 0.0) for r in cold_runs),
        # one-time Ipopt instance builds inside those solve times (the warm chain runs
        # first, so it builds the buffer-phase and other option sets' instances)
        warm_build_s=warm_build,
        cold_build_s=cold_build,
        warm_iterations=sum(r.get("iterations", 0) for r in warm_runs),
        cold_iterations=sum(r.get("iterations", 0) for r in cold_runs),
        warm=warm_runs,
        cold=cold_runs,
    )


def continued(prob, sim, n: int, guess) -> dict:
    """The optimise() pipeline on `n` intervals, started from another mesh's optimum (`guess`,
    interpolated in time) instead of the step command: level 0, one finer level if the
    validation fails, each validation with the landing re-timing as in optimise(). Follows one
    local optimum through the meshes."""
    t0 = time.perf_counter()
    solves, res = [], None
    try:
        res = ocp.solve(prob, intervals=n, level=0, guess=guess)
        solves.append(res.stats)
        val = validated_table(res, sim, DEFAULT_SAMPLE)[0]
        if not val.valid:
            res = ocp.solve(prob, warm=res, intervals=n, level=1)
            solves.append(res.stats)
            val = validated_table(res, sim, DEFAULT_SAMPLE)[0]
    except Exception as exc:  # noqa: BLE001 - a benchmark reports, it does not stop
        return dict(error=f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
    fs = val.sim.figures
    return dict(
        solve_s=sum(x["wall_s"] for x in solves),
        wall_s=time.perf_counter() - t0,
        iterations=sum(x["iterations"] for x in solves),
        valid=val.valid,
        failed=[c["name"] for c in val.failed()],
        ta_nlp=res.figures["ta_ratio"],
        ta_sim=fs["ta_ratio"],
        ta_agreement=fs["ta_m2s"] / res.figures["ta_m2s"] - 1,
        _res=res,
    )


MESH_POINTS = ((3000, 6), (1500, 10), (4000, 10))  # (rpm, MPa) of the mesh study
MESH_SOLVE_CAP_S = 100.0  # Ipopt wall-time cap per call in the mesh study


def bench_mesh_point(base, rpm: float, p0_MPa: float, meshes) -> dict:
    """One operating point of the mesh study: each mesh solved cold (as ``camless optimise
    --intervals N``), and continued: started from the next coarser mesh's continued optimum,
    so that the column follows one local optimum across meshes (the discretisation error), not
    whichever optimum a cold start finds. Reference: the best validated exact TA of the finest
    mesh that has one (cold or continued)."""
    prob = base.with_operating_point(rpm=rpm, p_0=p0_MPa * 1e6)
    sim = Simulator(prob)
    rows, prev = [], None
    for n in sorted(meshes):
        mesh = ocp.Mesh.of(prob, n)
        t0 = time.perf_counter()
        tr = ocp.transcription(mesh, prob.flow_force, prob.drive["A_port"] > 0)
        t_mx = time.perf_counter() - t0
        b0 = tr.build_s
        r = run_optimise(prob, sim=sim, intervals=n)
        build = t_mx + tr.build_s - b0
        log(
            f"  {rpm:g}/{p0_MPa:g} mesh {n} cold: "
            + (
                r.get("error")
                or f"solve {r['solve_s']:.1f}"
                f" s, TA NLP {r['ta_nlp']:.4f} exact {r['ta_sim']:.4f}, valid {r['valid']}"
            )
        )
        if prev is None:
            c = (
                {
                    k: r[k]
                    for k in (
                        "solve_s",
                        "iterations",
                        "valid",
                        "failed",
                        "ta_nlp",
                        "ta_sim",
                        "ta_agreement",
                    )
                    if k in r
                }
                if "error" not in r
                else dict(r)
            )
            c["_res"] = r["_opt"].result if "error" not in r else None
        else:
            c = continued(prob, sim, n, prev)
        log(
            f"  {rpm:g}/{p0_MPa:g} mesh {n} continued: "
            + (
                c.get("error")
                or f"solve "
                f"{c['solve_s']:.1f} s, TA NLP {c['ta_nlp']:.4f} exact {c['ta_sim']:.4f}, valid "
                f"{c['valid']}"
            )
        )
        if c.get("_res") is not None:
            prev = c["_res"]
        rows.append(
            dict(
                intervals=n,
                variables=tr.n_w,
                constraints=tr.n_g,
                build_s=build,
                **public(r),
                continued=public(c),
            )
        )
    # the reference: the best validated TA on the finest mesh that has one (400 intervals; if
    # both its solves fail, the next finer, and the table says which)
    finest, ref = max(meshes), None
    for n in sorted(meshes, reverse=True):
        fine = [
            x
            for r in rows
            if r["intervals"] == n
            for x in (r, r["continued"])
            if "error" not in x and x["valid"]
        ]
        if fine:
            finest, ref = n, max(fine, key=lambda x: x["ta_sim"])
            break
    for r in rows:
        for x in (r, r["continued"]):
            x["ta_sim_vs_finest"] = (
                x["ta_sim"] / ref["ta_sim"] - 1 if ref is not None and "error" not in x else None
            )
    return dict(
        rpm=rpm,
        p_0_Pa=p0_MPa * 1e6,
        rows=rows,
        finest=finest,
        reference_ta_sim=None if ref is None else ref["ta_sim"],
    )


def within_tol(x: dict) -> bool:
    """A mesh study entry that is valid and within MESH_TA_TOL of its point's reference."""
    return (
        "error" not in x
        and bool(x.get("valid"))
        and x.get("ta_sim_vs_finest") is not None
        and abs(x["ta_sim_vs_finest"]) <= MESH_TA_TOL
    )


def bench_mesh(base, meshes, points=MESH_POINTS) -> dict:
    """The mesh study at every point of ``points``. The default-mesh target is judged on the
    cold column (what ``camless optimise`` gives a user): the coarsest mesh that is valid and
    within 0.5 % of the finest mesh's validated TA at every point; the continued column is
    reported beside it (the same rule applied to it: ``coarsest_continued``)."""
    # one Ipopt call may take at most MESH_SOLVE_CAP_S (400 intervals cost ~150 ms per
    # iteration; a solve that runs into the iteration limit and its retries took over 20 min)
    saved = dict(ocp.IPOPT_OPTS)
    ocp.IPOPT_OPTS["max_wall_time"] = MESH_SOLVE_CAP_S
    try:
        studies = [bench_mesh_point(base, rpm, p0, meshes) for rpm, p0 in points]
    finally:
        ocp.IPOPT_OPTS.clear()
        ocp.IPOPT_OPTS.update(saved)

    def coarsest(col):
        ok = [
            n
            for n in sorted(meshes)
            if all(within_tol(col(r)) for st in studies for r in st["rows"] if r["intervals"] == n)
        ]
        return min(ok) if ok and all(st["reference_ta_sim"] is not None for st in studies) else None

    return dict(
        points=studies,
        finest=max(st["finest"] for st in studies),
        tol=MESH_TA_TOL,
        solve_cap_s=MESH_SOLVE_CAP_S,
        coarsest_within_tol=coarsest(lambda r: r),
        coarsest_continued=coarsest(lambda r: r["continued"]),
        default_intervals=int(base.ocp["intervals"]),
    )


# ---------------------------------------------------------------------------------------------
def fmt(v, spec=".2f", unit=""):
    return "-" if v is None else f"{v:{spec}}{unit}"


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="2 cold repeats, 5 sweep speeds, meshes 25/50/60/100 at 3000 rpm / 6 MPa "
        "only, 2 min shooting cap",
    )
    ap.add_argument(
        "--out",
        default=str(HERE.parent / "results" / "benchmark" / "results.json"),
        help="JSON of every figure; the table goes beside it as .txt",
    )
    ap.add_argument(
        "--only", default=",".join(SECTIONS), help="comma list of " + ",".join(SECTIONS)
    )
    ap.add_argument(
        "--table-from",
        metavar="JSON",
        help="only print (and write beside it as .txt) the table of a saved run",
    )
    a = ap.parse_args()
    if a.table_from:
        src = Path(a.table_from)
        src.with_suffix(".txt").write_text(report(json.loads(src.read_text())) + "\n")
        return
    only = set(a.only.split(","))
    q = a.quick
    base = load_problem(PROBLEM)
    res: dict = dict(
        quick=q,
        machine=dict(
            python=platform.python_version(),
            casadi=ca.__version__,
            cpus=__import__("os").cpu_count(),
            platform=platform.platform(),
        ),
        started=time.strftime("%Y-%m-%d %H:%M:%S"),
    )
    t_all = time.perf_counter()
    nlp = bool(only & set(NLP_SECTIONS))
    if nlp:
        log("build ...")
        res["build"] = bench_build(base)
    optimum = None
    if "cold" in only or "sim" in only or "shooting" in only:
        log("cold solves ...")
        res["cold"] = bench_cold(base, 2 if q else 5)
        optimum = res["cold"]["3000rpm_6MPa"]["_last"]
        res["peak_memory_after_cold_MB"] = peak_mb()
    if "sim" in only and optimum is not None:
        log("exact simulation ...")
        res["simulation"] = bench_sim(base, optimum["_opt"])
    if "sweep" in only:
        log("sweep ...")
        res["sweep"] = bench_sweep(base, range(1000, 7001, 1500 if q else 500))
    if "mesh" in only:
        log("mesh convergence ...")
        res["mesh"] = bench_mesh(
            base,
            (25, 50, 60, 100) if q else (25, 40, 50, 60, 100, 200, 400),
            MESH_POINTS[:1] if q else MESH_POINTS,
        )
    if "shooting" in only and optimum is not None:
        from single_shooting import single_shooting

        log("single shooting (capped) ...")
        prob = base.with_operating_point(rpm=3000, p_0=6e6)
        ss = single_shooting(prob, max_wall=120.0 if q else 600.0)
        tool = res["cold"]["3000rpm_6MPa"]
        ss["tool_optimise_s"] = tool["optimise_s"]["median"]
        ss["tool_ta_sim"] = tool["ta_sim"]
        ss["wall_ratio_tool_over_baseline"] = tool["optimise_s"]["median"] / ss["wall_s"]
        ss["ta_ratio_tool_over_baseline"] = tool["ta_sim"] / ss["ta_ratio"]
        res["single_shooting"] = ss
    if "exact" in only:
        log("one exact simulation of the 3000 rpm optimum's table ...")
        res["exact_simulation"] = speed_rows.bench_exact(base)
    if "montecarlo" in only:
        log("1000-sample Monte Carlo on 2 workers ...")
        res["montecarlo"] = speed_rows.bench_montecarlo(base)
    if "sweepwall" in only:
        log("sweep wall time / solve time ...")
        res["sweep_wall"] = speed_rows.bench_sweep_wall(base, 1500.0 if q else 500.0)
    if "robust" in only:
        log("robust designs (K scenarios, two spreads) ...")
        res["robust"] = robust_rows.bench_robust(base, log)
    if "robustsweep" in only:
        log("robust sweep (13 speeds, K = 2) ...")
        res["robust_sweep"] = robust_rows.bench_robust_sweep(base)
    if nlp:
        log("peak memory of one solve (fresh process) ...")
        res["memory_one_solve"] = bench_memory()
    res["peak_memory_MB"] = peak_mb()
    res["total_s"] = time.perf_counter() - t_all
    res["targets"] = targets(res)
    for sec in res.get("cold", {}).values():
        sec.pop("_last", None)
    text = report(res)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(json_safe(res), indent=2) + "\n")
    out.with_suffix(".txt").write_text(text + "\n")
    print(f"written: {out} and {out.with_suffix('.txt')}")


def targets(res: dict) -> dict:
    t = {}
    c3 = res.get("cold", {}).get("3000rpm_6MPa", {})
    cold = (c3.get("solve_s") or {}).get("median")
    if cold is not None:
        t["cold solve 3000 rpm median < 1 s"] = dict(value=cold, met=cold < 1.0)
    sw = res.get("sweep")
    if sw and cold is not None:
        # NLP solve time of the whole warm chain (cold fallbacks and one-time Ipopt instance
        # builds included) against one cold solve's; the table gives the builds apart, and the
        # wall time of the chain (step commands, validations)
        t[f"{len(sw['speeds'])}-speed warm sweep < 5 x cold solve"] = dict(
            value=sw["warm_solve_s"] / cold, met=sw["warm_solve_s"] < 5 * cold
        )
    sim = res.get("simulation")
    if sim and cold is not None:
        t["one exact simulation < cold solve / 3"] = dict(
            value=sim["median_s"] / cold, met=sim["median_s"] < cold / 3
        )
    ss = res.get("single_shooting")
    if ss:
        t[">= 20 x faster than single shooting at >= its validated TA"] = dict(
            value=1.0 / ss["wall_ratio_tool_over_baseline"],
            met=(
                ss["wall_ratio_tool_over_baseline"] <= 1 / 20
                and res["cold"]["3000rpm_6MPa"]["valid"]
                and (not ss["valid"] or ss["ta_ratio_tool_over_baseline"] >= 1.0)
            ),
        )
    if "memory_one_solve" in res:
        one = res["memory_one_solve"]["peak_MB"]
        t["peak memory of one solve < 500 MB"] = dict(value=one, met=one < 500)
    m = res.get("mesh")
    if m and m["coarsest_within_tol"] is not None:
        t[f"default intervals = coarsest within 0.5 % of {m['finest']} intervals"] = dict(
            value=m["coarsest_within_tol"], met=m["coarsest_within_tol"] == m["default_intervals"]
        )
    return t


def _short(error: str | None, n: int = 80) -> str | None:
    """An error for the table: without the problem path, at most n characters (the JSON has
    it whole)."""
    if not error:
        return error
    kind, _, text = error.partition(": ")
    text = text.split(".toml: ", 1)[-1]
    text = f"{kind}: {text}"
    return text if len(text) <= n else text[: n - 3] + "..."


def report(res: dict) -> str:
    rows = []
    if "build" in res:
        rows.extend(nlp_rows(res))
    rows.extend(speed_rows.rows(res))
    rows.extend(robust_rows.rows(res))
    if "memory_one_solve" in res:
        rows.extend(memory_rows(res))
    for name, t in res["targets"].items():
        rows.append((f"target: {name}", "met" if t["met"] else "NOT met", f"{t['value']:.3g}"))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    text = "\n".join(f"{r[0]:<{w0}}  {r[1]:<{w1}}  {r[2]}" for r in rows)
    print(text)
    return text


def nlp_rows(res: dict) -> list:
    rows = []
    b = res["build"]
    rows.append(
        (
            "NLP (default mesh)",
            f"{b['variables']} variables ({b['free_variables']} free), "
            f"{b['constraints']} constraints",
            f"{b['jac_g_nonzeros']} Jacobian nonzeros, {b['hess_lag_nonzeros']} Hessian",
        )
    )
    rows.append(
        (
            "one-time build",
            f"{b['build_s']:.2f} s",
            "transcription "
            f"{b['transcription_s']:.2f} s + Ipopt instances "
            + ", ".join(f"{k} {v:.2f}" for k, v in b["ipopt_instances_s"].items()),
        )
    )
    for key, c in res.get("cold", {}).items():
        if c["solve_s"] is None:
            rows.append((f"cold {key}", "failed", c["runs"][0].get("error", "")))
            continue
        s, o, it = c["solve_s"], c["optimise_s"], c["iterations"]
        rows.append(
            (
                f"cold solve {key}",
                f"median {s['median']:.2f} s (min {s['min']:.2f}, max {s['max']:.2f}, n={s['n']})",
                f"Ipopt iterations median {it['median']:.0f} "
                f"({it['min']:.0f}..{it['max']:.0f}); valid {c['valid']}, TA/TA_cam "
                f"{fmt(c['ta_sim'], '.4f')}",
            )
        )
        rows.append(
            (
                f"cold optimise {key}",
                f"median {o['median']:.2f} s (min {o['min']:.2f}, max {o['max']:.2f})",
                "step command + solve + validation",
            )
        )
    if "simulation" in res:
        s = res["simulation"]
        rows.append(
            (
                "one exact simulation",
                f"median {s['median_s'] * 1e3:.0f} ms",
                f"min {s['min_s'] * 1e3:.0f}, max {s['max_s'] * 1e3:.0f} ms, {s['table_rows']}-row table",
            )
        )
    if "sweep" in res:
        s = res["sweep"]
        n = len(s["speeds"])
        rows.append(
            (
                f"{n}-speed sweep, 10 MPa",
                f"solve: warm chain {s['warm_solve_s']:.1f} s, cold {s['cold_solve_s']:.1f} s",
                f"of which one-time Ipopt builds "
                f"{s['warm_build_s']:.1f} s / {s['cold_build_s']:.1f} s; "
                f"wall (step commands, validation): "
                f"{s['warm_s']:.1f} s / {s['cold_s']:.1f} s; valid {s['warm_valid']}/{n} warm, "
                f"{s['cold_valid']}/{n} cold; iterations {s['warm_iterations']} / "
                f"{s['cold_iterations']}; cold fallbacks "
                f"{sum(bool(r.get('cold_fallback')) for r in s['warm'])}",
            )
        )
        c3 = (res.get("cold", {}).get("3000rpm_6MPa", {}).get("solve_s") or {}).get("median")
        if c3:
            # other readings of the sweep figure, for context (the target is the row below)
            rows.append(
                (
                    f"{n}-speed sweep, other ratios",
                    f"{(s['warm_solve_s'] - s['warm_build_s']) / c3:.1f} x cold solve",
                    f"without the one-time builds (as the cold median); warm chain / mean "
                    f"cold solve of the same speeds {s['warm_solve_s'] * n / s['cold_solve_s']:.1f}; "
                    f"iterations {s['warm_iterations'] / res['cold']['3000rpm_6MPa']['iterations']['median']:.1f} "
                    f"x the cold solve's",
                )
            )
    if "mesh" in res:
        m = res["mesh"]
        for st in m["points"]:
            pt = f"{st['rpm']:g}/{st['p_0_Pa'] / 1e6:g}"
            for r in st["rows"]:
                c = r["continued"]
                cold = _short(r.get("error")) or (
                    f"cold: solve {r['solve_s']:.1f} s, {r['iterations']} it, TA {r['ta_nlp']:.4f} / "
                    f"{r['ta_sim']:.4f} (NLP / exact, {r['ta_agreement'] * 100:+.2f} %), vs ref "
                    f"{fmt(r.get('ta_sim_vs_finest'), '+.2%')}, valid {r['valid']}"
                )
                cont = _short(c.get("error")) or (
                    f"continued: {c['solve_s']:.1f} s, TA {c['ta_nlp']:.4f} / {c['ta_sim']:.4f} "
                    f"({c['ta_agreement'] * 100:+.2f} %), vs ref "
                    f"{fmt(c.get('ta_sim_vs_finest'), '+.2%')}, valid {c['valid']}"
                )
                rows.append((f"mesh {pt} {r['intervals']} ({r['variables']} var)", cold, cont))
            rows.append(
                (
                    f"mesh {pt} reference",
                    fmt(st["reference_ta_sim"], ".4f"),
                    f"best validated TA/TA_cam on {st['finest']} intervals (cold or continued)",
                )
            )
        rows.append(
            (
                "mesh: coarsest within 0.5 %",
                fmt(m["coarsest_within_tol"], "d"),
                f"valid and within 0.5 % of the reference at every point, cold column "
                f"(continued column: {fmt(m['coarsest_continued'], 'd')}); default [ocp] "
                f"intervals = {m['default_intervals']}",
            )
        )
    if "single_shooting" in res:
        s = res["single_shooting"]
        rows.append(
            (
                "single shooting 3000/6 (SLSQP)",
                f"{s['wall_s']:.1f} s, TA/TA_cam {s['ta_ratio']:.4f}, valid {s['valid']}",
                f"{s['simulations']} simulations, "
                f"{s['iterations']} iterations; {s['status']}; {s['returned']}"
                + (f"; fails {s['failed']}" if s["failed"] else ""),
            )
        )
        ta_cmp = (
            f"validated TA {s['ta_ratio_tool_over_baseline']:.3f}x"
            if s["valid"]
            else "the baseline found no valid table (its TA is not a validated TA)"
        )
        rows.append(
            (
                "tool / single shooting",
                f"wall {s['wall_ratio_tool_over_baseline']:.4f}x "
                f"({1 / s['wall_ratio_tool_over_baseline']:.0f} times faster)",
                f"{ta_cmp}; tool: cold optimise median, validated TA/TA_cam "
                f"{fmt(s['tool_ta_sim'], '.4f')}",
            )
        )
    return rows


def memory_rows(res: dict) -> list:
    rows = []
    m1 = res["memory_one_solve"]
    rows.append(
        (
            "peak memory, one solve",
            f"{m1['peak_MB']:.0f} MB",
            "VmHWM of a fresh process "
            f"doing one cold optimise at 3000 rpm / 6 MPa (valid {m1['valid']})",
        )
    )
    rows.append(
        (
            "peak memory, this benchmark",
            f"{res['peak_memory_MB']:.0f} MB",
            f"after the cold solves {fmt(res.get('peak_memory_after_cold_MB'), '.0f')} MB; "
            "all meshes' transcriptions stay cached",
        )
    )
    return rows


if __name__ == "__main__":
    main()
