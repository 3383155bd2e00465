"""Speed sweeps: one validated optimum per engine speed, warm-started along the speed axis.

The speeds are split into ``workers`` contiguous chunks (:func:`chunks`). Each chunk is one
*chain* (:func:`run_chain`): its speeds are solved in ascending order, each warm-started from
the last speed of the chain whose optimum was valid (the first one cold, from the step
command). If the warm-started optimum fails validation (or Ipopt fails from it), optimise()
solves the speed once more from a cold start, and it starts cold where the last speed rested on
the buffer and this one cannot (optimise.py); ``warm_started`` and ``cold_retry`` in its record
say which start gave the result. Chains run in this process (one chunk), in spawned processes
(``concurrent.futures.ProcessPoolExecutor``) or on a dask.distributed cluster; the chain
function and its argument are plain picklable objects, so the three paths are the same code.

Every speed ends in one atomically written folder, written by the process that solved it:

* ``<rpm>rpm/`` for a valid optimum: the files of ``camless optimise`` (cli.optimum_files),
  ``record.json`` (the sweep's row of figures, the status, a fingerprint of the problem and the
  options) and ``warm.pkl`` (the NLP solution, so that a resumed chain warm-starts its next
  speed exactly as the uninterrupted one did);
* ``<rpm>rpm.failed/`` otherwise: ``record.json`` with the error, plus the result files if the
  optimum converged but failed validation.

The sweep folder also holds ``manifest.json`` (every speed's status, rewritten as speeds
finish). ``resume=True`` re-uses every speed whose ``<rpm>rpm/record.json`` says valid with the
same fingerprint. Workers write into the sweep folder themselves, so with a remote dask
scheduler the folder must be on a file system the workers share.
"""

from __future__ import annotations

import hashlib
import json
import math
import pickle
import time
import traceback
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from camless.errors import CamlessError, InfeasibleError, InputError, SolverError
from camless.problem.parameters import Problem
from camless.robustness.parallel import dask_client, process_pool, stop_pool

RECORD = "record.json"
WARM = "warm.pkl"
MANIFEST = "manifest.json"

# status -> exit code (camless/errors.py); "error" is an unexpected exception (a bug)
EXIT_CODES = {"valid": 0, "infeasible": 3, "solver failure": 4, "invalid": 5, "bad input": 2,
              "error": 1}


def worst_exit_code(codes: Sequence[int]) -> int:
    """0 if every code is 0; else 1 if any speed hit a bug, else the largest code (3 < 4 < 5)."""
    bad = [c for c in codes if c != 0]
    if not bad:
        return 0
    return 1 if 1 in bad else max(bad)


# ---------------------------------------------------------------------------------------------
# speeds and chunks
def parse_rpm_list(text: str, parse_one: Callable[[str], float]) -> list[float]:
    """Speeds [rpm] from "3000", "1000:7000:500" (start:stop:step, stop included) or
    "1000,2000,4000" (each item read by ``parse_one``); sorted, duplicates removed."""
    text = text.strip()
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise InputError(f"{text!r} is not START:STOP:STEP", "--rpm", "e.g. 1000:7000:500")
        a, b, s = (parse_one(p) for p in parts)
        if not s > 0 or b < a:
            raise InputError(f"{text!r}: need STEP > 0 and STOP >= START", "--rpm",
                             "e.g. 1000:7000:500")
        n = int(math.floor((b - a) / s + 1e-9))
        rpms = [a + k * s for k in range(n + 1)]
    else:
        rpms = [parse_one(p) for p in text.split(",") if p.strip()]
    if not rpms:
        raise InputError("no engine speed given", "--rpm", "e.g. 3000 or 1000:7000:500")
    return sorted({round(r, 9) for r in rpms})


def chunks(items: Sequence, n: int) -> list[list]:
    """``items`` in ``n`` contiguous chunks of near-equal size (no empty chunk)."""
    n = max(1, min(int(n), len(items)))
    q, r = divmod(len(items), n)
    out, k = [], 0
    for j in range(n):
        m = q + (1 if j < r else 0)
        out.append(list(items[k:k + m]))
        k += m
    return out


def speed_dir(out: Path, rpm: float, failed: bool = False) -> Path:
    return Path(out) / (f"{rpm:g}rpm" + (".failed" if failed else ""))


def fingerprint(prob: Problem, intervals: int | None, sample: float) -> str:
    """Hash of everything but the speed that a speed's optimum depends on (resume check)."""
    from camless.io import results as export

    par = dict(prob.resolved())
    par.pop("rpm", None)
    data = dict(problem=prob.name, parameters=par, ocp=prob.ocp, intervals=intervals,
                sample=sample, version=export._version())
    text = json.dumps(export.json_safe(data), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------------------------
# one chain
@dataclass
class ChainSpec:
    """Everything a chain needs, picklable: the problem (at the sweep's pressure), its speeds."""

    prob: Problem
    rpms: list[float]
    out: str
    intervals: int | None
    sample: float
    resume: bool
    run_id: str
    fingerprint: str
    progress: Any = field(default=None, repr=False)  # in-process only: progress(rpm, text)


def _row(prob: Problem, opt) -> dict:
    """The sweep's figures of one solved speed (SI; exact simulation unless named _nlp)."""
    from camless.cli import opt_figures

    f = opt_figures(opt)
    row = dict(rpm=prob.scenario.rpm, p_0_Pa=prob.scenario.p_0, window_s=f["window_s"],
               ta_ratio=f["ta_ratio"], ta_ratio_nlp=f["ta_ratio_nlp"],
               ta_ceiling_ratio=f["ta_ceiling_ratio"],
               seat_velocity_mps=f["seat_velocity_mps"], buffer_velocity_mps=f["buffer_velocity_mps"],
               min_pressure_Pa=f["min_pressure_Pa"], max_lift_m=f["max_lift_m"],
               iterations=int(sum(s["iterations"] for s in opt.solves)),
               solve_s=float(sum(s["wall_s"] for s in opt.solves)), solves=len(opt.solves),
               retime_s=None if opt.phasing is None else float(opt.phasing.delta_s))
    return row


def _step_row(prob: Problem, step) -> dict:
    if step is None:
        return dict(ta_ratio_step=None, step_seat_velocity_mps=None, step_buffer_velocity_mps=None)
    f = step.sim.figures
    return dict(ta_ratio_step=f["ta_ratio"], step_seat_velocity_mps=f["seat_velocity_mps"],
                step_buffer_velocity_mps=f["buffer_velocity_mps"])


def _write_record(path: Path, record: dict) -> None:
    from camless.io import results as export

    export.write_result_dir(path, {RECORD: json.dumps(export.json_safe(record), indent=2,
                                                      allow_nan=False) + "\n"})


def read_record(folder: Path) -> dict | None:
    try:
        return json.loads((Path(folder) / RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _load_warm(folder: Path):
    try:
        with open(Path(folder) / WARM, "rb") as fh:
            return pickle.load(fh)
    except Exception:  # noqa: BLE001 - a stale or unreadable cache only costs a cold start
        return None


def cold_solved(opt) -> bool:
    """Whether one of the optimum's solves started cold (from the step command): a cold start,
    or optimise()'s cold fallback after a warm start that did not validate."""
    return any(not s.get("warm", False) for s in opt.solves)


def solve_speed(spec: ChainSpec, rpm: float, warm):
    """Solve, validate and write one speed; return (record, warm for the next speed or None)."""
    from camless.io import results as export
    from camless.simulation.baseline import step_baseline
    from camless.cli import optimum_files
    from camless.optimisation.pipeline import optimise
    from camless.simulation.simulator import Simulator

    out = Path(spec.out)
    t0 = time.perf_counter()
    prob = spec.prob.with_operating_point(rpm=rpm)
    sc = prob.scenario
    base = dict(rpm=rpm, p_0_Pa=sc.p_0, run_id=spec.run_id, fingerprint=spec.fingerprint,
                problem=prob.name, warm_started=warm is not None, reused=False)
    say = (lambda text: spec.progress(rpm, text)) if spec.progress else None
    sim = Simulator(prob)
    step, step_msg = None, None
    try:
        if say:
            say("step command")
        step = step_baseline(prob, sim)
    except CamlessError as err:
        step_msg = str(err)
    try:
        # optimise() itself falls back to a cold start (from the step command) when the
        # warm-started optimum fails validation or the solver fails from it
        opt = optimise(prob, warm=warm, sim=sim, step=step, intervals=spec.intervals,
                       sample=spec.sample, progress=say)
        base["warm_started"] = warm is not None and not cold_solved(opt)
        base["cold_retry"] = warm is not None and cold_solved(opt)
    except (InfeasibleError, SolverError, InputError) as err:
        status = {InfeasibleError: "infeasible", SolverError: "solver failure",
                  InputError: "bad input"}[type(err)]
        rec = dict(base, status=status, exit_code=err.exit_code, valid=False, message=str(err),
                   step_message=step_msg, wall_s=time.perf_counter() - t0, **_step_row(prob, step))
        _write_record(speed_dir(out, rpm, failed=True), rec)
        return rec, None
    except Exception as err:  # noqa: BLE001 - a bug at one speed must not stop the others
        rec = dict(base, status="error", exit_code=1, valid=False,
                   message=f"{type(err).__name__}: {err}", traceback=traceback.format_exc(),
                   step_message=step_msg, wall_s=time.perf_counter() - t0, **_step_row(prob, step))
        _write_record(speed_dir(out, rpm, failed=True), rec)
        return rec, None
    val = opt.validation
    status = "valid" if val.valid else "invalid"
    rec = dict(base, status=status, exit_code=EXIT_CODES[status], valid=val.valid,
               message=None if val.valid else "failed validation: " + "; ".join(
                   f"{c['name']} ({c['value']} vs {c['limit']} {c['unit']})" for c in val.failed()),
               step_message=step_msg, **_row(prob, opt), **_step_row(prob, step))
    title = (f"{prob.name}: optimum at {sc.rpm:g} rpm, p_0 = {sc.p_0 / 1e6:g} MPa, "
             f"TA/TA_cam = {val.sim.figures['ta_ratio']:.3f} ({'valid' if val.valid else 'INVALID'})")
    if say:
        say("writing results")
    files = optimum_files(prob, opt, opt.table, title)
    rec["wall_s"] = time.perf_counter() - t0
    files[RECORD] = json.dumps(export.json_safe(rec), indent=2, allow_nan=False) + "\n"
    if val.valid:
        files[WARM] = pickle.dumps(opt.seed, protocol=pickle.HIGHEST_PROTOCOL)
    target = speed_dir(out, rpm, failed=not val.valid)
    export.write_result_dir(target, files)
    if val.valid:
        stale = speed_dir(out, rpm, failed=True)
        if stale.is_dir():
            import shutil

            shutil.rmtree(stale, ignore_errors=True)
    return rec, (opt.seed if val.valid else None)


def run_chain(spec: ChainSpec) -> list[dict]:
    """Solve the chain's speeds in ascending order, each warm-started from the last valid one.

    With ``spec.resume`` a speed whose folder holds a valid record with the same fingerprint is
    re-used (and its stored NLP solution warm-starts the next speed). Returns the records.
    """
    records, warm = [], None
    for rpm in sorted(spec.rpms):
        folder = speed_dir(Path(spec.out), rpm)
        if spec.resume:
            rec = read_record(folder)
            if rec and rec.get("valid") and rec.get("fingerprint") == spec.fingerprint:
                rec = dict(rec, reused=True)
                records.append(rec)
                warm = _load_warm(folder)
                if spec.progress:
                    spec.progress(rpm, "done (re-used)")
                continue
        rec, new_warm = solve_speed(spec, rpm, warm)
        if new_warm is not None:
            warm = new_warm
        records.append(rec)
        if spec.progress:
            spec.progress(rpm, "done")
    return records


# ---------------------------------------------------------------------------------------------
# the whole sweep
@dataclass
class SweepResult:
    prob: Problem
    out: Path
    rpms: list[float]
    records: dict[float, dict]
    crank_deg: np.ndarray | None = None
    map_rpms: list[float] = field(default_factory=list)
    map_values: np.ndarray | None = None

    @property
    def exit_code(self) -> int:
        return worst_exit_code([self.records[r]["exit_code"] if r in self.records else 130
                                for r in self.rpms])


def _finished_on_disk(out: Path, rpms: Sequence[float], run_id: str) -> dict[float, dict]:
    """Records of this run (run_id) or re-used ones already in the sweep folder."""
    got = {}
    for r in rpms:
        for failed in (False, True):
            rec = read_record(speed_dir(out, r, failed))
            if rec and rec.get("run_id") == run_id:
                got[r] = rec
    return got


def write_manifest(out: Path, prob: Problem, rpms: Sequence[float], records: dict, fp: str,
                   options: dict, complete: bool) -> None:
    from camless.io import results as export

    speeds = []
    for r in rpms:
        rec = records.get(r)
        if rec is None:
            speeds.append(dict(rpm=r, status="pending", folder=None))
        else:
            speeds.append(dict(rpm=r, status=rec["status"], exit_code=rec["exit_code"],
                               folder=speed_dir(out, r, not rec["valid"]).name,
                               reused=rec.get("reused", False), message=rec.get("message")))
    data = dict(problem=prob.name, problem_file=prob.path, p_0_Pa=prob.scenario.p_0,
                fingerprint=fp, complete=complete, options=options, speeds=speeds)
    export.write_file_atomic(out / MANIFEST, json.dumps(export.json_safe(data), indent=2,
                                                        allow_nan=False) + "\n")


def run_sweep(prob: Problem, rpms: Sequence[float], out: str | Path, workers: int = 1,
              scheduler: str | None = None, resume: bool = False, intervals: int | None = None,
              sample: float = 10e-6, on_progress: Callable | None = None,
              map_step_deg: float = 1.0) -> SweepResult:
    """Run the sweep and write its aggregate files (sweep.csv, sweep.png, ecu_map.csv/.dcm,
    manifest.json). ``on_progress(done, total, rpm, text)`` is called as speeds advance.

    Raises KeyboardInterrupt through (after writing the manifest of the finished speeds).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rpms = sorted(float(r) for r in rpms)
    for r in rpms:  # check every speed now (bad input: exit 2 before any solve)
        prob.with_operating_point(rpm=r)
    run_id = uuid.uuid4().hex
    fp = fingerprint(prob, intervals, sample)
    options = dict(workers=workers, scheduler=scheduler, resume=resume, intervals=intervals,
                   sample_s=sample, rpm=list(rpms))
    parts = chunks(rpms, 1 if scheduler is None and workers <= 1 else workers)
    specs = [ChainSpec(prob, part, str(out), intervals, sample, resume, run_id, fp)
             for part in parts]
    records: dict[float, dict] = {}
    total = len(rpms)

    def note(rpm, text):
        if on_progress:
            on_progress(len(records), total, rpm, text)

    def refresh():
        new = _finished_on_disk(out, rpms, run_id)
        if resume:  # re-used speeds carry an older run_id: they count as done at once
            for r in rpms:
                rec = read_record(speed_dir(out, r))
                if r not in new and rec and rec.get("valid") and rec.get("fingerprint") == fp:
                    new[r] = dict(rec, reused=True)
        if set(new) - set(records):
            records.update(new)
            write_manifest(out, prob, rpms, records, fp, options, complete=False)
            note(None, f"{len(records)}/{total} speeds done")

    write_manifest(out, prob, rpms, records, fp, options, complete=False)
    try:
        if len(specs) == 1 and scheduler is None:
            def step_progress(rpm, text):
                if text.startswith("done"):
                    rec = read_record(speed_dir(out, rpm)) or read_record(speed_dir(out, rpm, True))
                    if rec:
                        records[rpm] = dict(rec, reused=text.endswith("(re-used)"))
                        write_manifest(out, prob, rpms, records, fp, options, complete=False)
                note(rpm, f"{rpm:g} rpm: {text}")

            specs[0].progress = step_progress
            results = [run_chain(specs[0])]
        elif scheduler is None:
            results = _run_processes(specs, refresh)
        else:
            results = _run_dask(specs, scheduler, refresh)
    except KeyboardInterrupt:
        try:
            records.update(_finished_on_disk(out, rpms, run_id))
            write_manifest(out, prob, rpms, records, fp, options, complete=False)
        finally:
            raise
    for part in results:
        for rec in part:
            records[float(rec["rpm"])] = rec
    res = SweepResult(prob, out, rpms, records)
    write_outputs(res, map_step_deg)
    write_manifest(out, prob, rpms, records, fp, options, complete=True)
    return res


def _run_processes(specs: list[ChainSpec], refresh: Callable) -> list[list[dict]]:
    import concurrent.futures as cf

    ex = process_pool(len(specs))
    try:
        futs = [ex.submit(run_chain, s) for s in specs]
        pending = set(futs)
        while pending:
            _, pending = cf.wait(pending, timeout=0.5)
            refresh()
        results = [f.result() for f in futs]
    except BaseException:
        stop_pool(ex)
        raise
    ex.shutdown(wait=True)
    return results


def _run_dask(specs: list[ChainSpec], scheduler: str, refresh: Callable) -> list[list[dict]]:
    client = dask_client(scheduler)
    from distributed import wait

    try:
        futs = [client.submit(run_chain, s, pure=False, key=f"camless-chain-{k}-{s.run_id}")
                for k, s in enumerate(specs)]
        try:
            pending = list(futs)
            while pending:
                try:
                    done = wait(pending, timeout=0.5, return_when="FIRST_COMPLETED")
                    pending = list(done.not_done)
                except TimeoutError:  # distributed.wait raises when nothing finished in time
                    pass
                refresh()
            return client.gather(futs)
        except BaseException:
            client.cancel(futs)
            raise
    finally:
        client.close()


# ---------------------------------------------------------------------------------------------
# aggregate outputs
COLUMNS = ("rpm", "p_0_Pa", "window_s", "ta_ratio", "ta_ratio_nlp", "ta_ceiling_ratio",
           "ta_ratio_step", "seat_velocity_mps", "buffer_velocity_mps", "step_seat_velocity_mps",
           "step_buffer_velocity_mps", "min_pressure_Pa", "max_lift_m", "iterations", "solve_s",
           "retime_s", "wall_s", "warm_started", "cold_retry", "reused", "valid", "status", "message")


def sweep_csv(res: SweepResult) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in res.rpms:
        rec = res.records.get(r, dict(rpm=r, status="not run", valid=False))
        row = []
        for c in COLUMNS:
            v = rec.get(c)
            if c == "window_s" and v is None:
                from camless.physics.timing import window_time

                v = window_time(res.prob.scenario.window_deg, r)
            if isinstance(v, bool):
                row.append("true" if v else "false")
            elif isinstance(v, (int, float)) and not isinstance(v, bool):
                row.append(f"{v:.10g}" if math.isfinite(v) else "")
            elif v is None:
                row.append("")
            else:
                row.append(str(v).splitlines()[0])
        w.writerow(row)
    return buf.getvalue()


def read_table(path: str | Path):
    """The current table of a result folder's current.csv (t_s, current_A), as written."""
    from camless.simulation.current import CurrentTable

    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
        data = np.loadtxt(fh, delimiter=",", ndmin=2)
    return CurrentTable(data[:, header.index("t_s")], data[:, header.index("current_A")])


def build_map(res: SweepResult, step_deg: float = 1.0) -> None:
    """Fill res.crank_deg / map_rpms / map_values from the valid speeds' current.csv."""
    from camless.io import ecu

    sc = res.prob.scenario
    res.crank_deg = ecu.crank_grid(sc.window_deg, sc.t_pre, sc.t_post, res.rpms, step_deg)
    tables = {}
    for r in res.rpms:
        rec = res.records.get(r)
        if rec and rec.get("valid"):
            tables[r] = read_table(speed_dir(res.out, r) / "current.csv")
    res.map_rpms = sorted(tables)
    res.map_values = ecu.current_map(tables, res.crank_deg) if tables else None


def write_outputs(res: SweepResult, step_deg: float = 1.0) -> None:
    from camless.io import ecu
    from camless.io import results as export

    out = res.out
    export.write_file_atomic(out / "sweep.csv", sweep_csv(res))
    build_map(res, step_deg)
    sc = res.prob.scenario
    if res.map_values is not None:
        export.write_file_atomic(out / "ecu_map.csv",
                                 ecu.map_csv(res.crank_deg, res.map_rpms, res.map_values))
        missing = [r for r in res.rpms if r not in res.map_rpms]
        comment = [
            f"camless ECU map: {res.prob.name} ({res.prob.path}), p_0 = {sc.p_0 / 1e6:g} MPa abs",
            "X: engine speed [rpm]; Y: crank angle after lift-off [deg] (0 = lift-off, "
            f"{sc.window_deg:g} = seating); W: coil current [A]",
            "each column: the validated optimum's current table of that speed, sampled; "
            "linear interpolation",
        ]
        if missing:
            comment.append("speeds without a valid optimum (not in the map): "
                           + ", ".join(f"{r:g}" for r in missing))
        export.write_file_atomic(out / "ecu_map.dcm", ecu.map_dcm(
            res.prob.name, res.crank_deg, res.map_rpms, res.map_values, sc.p_0, comment))
    tmp = out / ".sweep.png.tmp.png"
    plot_sweep(tmp, res)
    tmp.replace(out / "sweep.png")


def _col(res: SweepResult, key: str, only_valid: bool = True) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for r in res.rpms:
        rec = res.records.get(r)
        if rec is None or (only_valid and not rec.get("valid")) or rec.get(key) is None:
            continue
        xs.append(r)
        ys.append(float(rec[key]))
    return np.array(xs), np.array(ys)


def plot_sweep(path: str | Path, res: SweepResult, dpi: int = 110) -> Path:
    """TA/TA_cam and impact velocities over speed, optimum against the step command."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from camless.physics.timing import ceiling_time_area, cam_time_area, max_piston_speed, window_time

    prob, sc, d = res.prob, res.prob.scenario, res.prob.drive
    fig = Figure(figsize=(9, 8), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    fig.suptitle(f"{prob.name}: speed sweep at p_0 = {sc.p_0 / 1e6:g} MPa "
                 f"({sc.window_deg:g} deg window)")
    n = np.linspace(min(res.rpms), max(res.rpms), 200)
    v_max = max_piston_speed(d, sc.p_0)
    ceil = [ceiling_time_area(window_time(sc.window_deg, x), d["y_max"], d["d_v"], v_max, d["A_port"])
            / cam_time_area(window_time(sc.window_deg, x), d["y_max"], d["d_v"], d["A_port"])
            for x in n]
    ax1.plot(n, ceil, color="0.6", ls=":", label="flow-limited ceiling")
    x, y = _col(res, "ta_ratio")
    ax1.plot(x, y, "o-", color="tab:blue", lw=2, label="optimum, soft landing (exact simulation)")
    x, y = _col(res, "ta_ratio_nlp")
    ax1.plot(x, y, "+", color="tab:blue", ms=9, label="optimum, NLP")
    x, y = _col(res, "ta_ratio_step", only_valid=False)
    ax1.plot(x, y, "s--", color="tab:orange", label="step command (hard landings)")
    bad = [r for r in res.rpms if not (res.records.get(r) or {}).get("valid")]
    if bad:
        ax1.plot(bad, np.zeros(len(bad)) + 0.02, "x", color="tab:red", ms=10, mew=2,
                 transform=ax1.get_xaxis_transform(), label="no valid optimum")
    ax1.axhline(1.0, color="k", lw=0.8)
    ax1.set_ylabel("TA / TA_cam")
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize=8)
    for key, lab, st in (("seat_velocity_mps", "optimum: seat", "o-"),
                         ("buffer_velocity_mps", "optimum: buffer", "^-")):
        x, y = _col(res, key)
        ax2.plot(x, np.maximum(y, 1e-3), st, color="tab:blue", label=lab)
    for key, lab, st in (("step_seat_velocity_mps", "step command: seat", "o--"),
                         ("step_buffer_velocity_mps", "step command: buffer", "^--")):
        x, y = _col(res, key, only_valid=False)
        ax2.plot(x, np.maximum(y, 1e-3), st, color="tab:orange", label=lab)
    ax2.axhline(sc.v_seat_max, color="tab:blue", ls=":", lw=0.9, label="seat limit")
    ax2.axhline(sc.v_buffer_max, color="tab:green", ls=":", lw=0.9, label="buffer limit")
    ax2.set_yscale("log")
    ax2.set_ylabel("impact velocity [m/s] (0 shown at 1e-3)")
    ax2.set_xlabel("engine speed [rpm]")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=8, ncol=2)
    fig.savefig(Path(path), format="png")
    return Path(path)
