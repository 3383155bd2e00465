"""What a result folder holds, where it goes and what it is called.

* Folder names: :func:`default_out_dir` (one operating point), :func:`sweep_out_dir`,
  :func:`min_pressure_out_dir`, and :func:`failed_dir` / :func:`result_target`: a result that
  fails its checks goes into ``<out>.failed/``, never over ``<out>``.
* Titles: :func:`result_title`, the one format of every figure and printed table's title.
* Contents: :func:`optimum_files` (an :class:`~camless.optimisation.pipeline.Optimum`) and
  :func:`run_files` (a :class:`~camless.simulation.run.CommandRun`), each a mapping of file
  name to content for :func:`camless.io.results.write_result_dir`.
* :func:`write_result` and :func:`plot`: the public API's folder and figure of either result.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from camless.campaigns.closed_loop import ClosedLoopResult
from camless.campaigns.least_energy import ROW_COLUMNS as LEAST_ENERGY_COLUMNS
from camless.campaigns.least_energy import LeastEnergy
from camless.campaigns.pareto import FRONT_COLUMNS, Front
from camless.campaigns.pressure import columns as curve_columns
from camless.errors import InputError
from camless.io import plots
from camless.io.controller import BLOCK as CLOSED_LOOP
from camless.io.controller import closed_loop_block, controller_files
from camless.io.folders import check_target, make_result_dir
from camless.io.results import (
    current_csv,
    json_safe,
    summary_json,
    trajectory_csv,
    write_file_atomic,
    write_result_dir,
)
from camless.io.tables import csv_table
from camless.optimisation.pipeline import Optimum
from camless.problem.parameters import Problem
from camless.robustness.design import RobustOptimum
from camless.robustness.design import summary as robust_summary
from camless.simulation.run import CommandRun

RESULTS_ROOT = "results"  # the default root of result folders, relative to the working directory
FAILED_SUFFIX = ".failed"  # appended to the folder name of a result that fails its checks
LIFT_COMPARE_PNG = "lift_vs_crank.png"  # the lift-figure command's one-panel figure
MIN_PRESSURE_FILES = ("min_pressure.csv", "min_pressure.json", "min_pressure.png")
ROBUST_CURRENT = "robust_current_{rpm:g}rpm.csv"  # min-pressure --robust: the table at p_required
FRONT_FILES = ("front.csv", "front.json", "front.png")
LEAST_ENERGY_FILES = ("least_energy.csv", "least_energy.json", "least_energy.png")


# ---------------------------------------------------------------------------------------------
# folder names
def default_out_dir(
    prob: Problem, root: str | Path = RESULTS_ROOT, suffix: str | None = None
) -> Path:
    """``<root>/<problem name>/<rpm>rpm_<p0>MPa[/<suffix>]``: the folder of one operating point."""
    sc = prob.scenario
    d = Path(root) / prob.name / f"{sc.rpm:g}rpm_{sc.p_0 / 1e6:g}MPa"
    return d / suffix if suffix else d


def sweep_out_dir(prob: Problem, root: str | Path = RESULTS_ROOT) -> Path:
    """``<root>/<problem name>/sweep_<p0>MPa``: the folder of a speed sweep."""
    return Path(root) / prob.name / f"sweep_{prob.scenario.p_0 / 1e6:g}MPa"


def oil_sweep_out_dir(prob: Problem, root: str | Path = RESULTS_ROOT) -> Path:
    """``<root>/<problem name>/sweep_<p0>MPa_oil``: the folder of sweeps over oil temperature."""
    return Path(root) / prob.name / f"sweep_{prob.scenario.p_0 / 1e6:g}MPa_oil"


def pressure_sweep_out_dir(prob: Problem, root: str | Path = RESULTS_ROOT) -> Path:
    """``<root>/<problem name>/sweep_rail``: the folder of sweeps over supply pressure."""
    return Path(root) / prob.name / "sweep_rail"


def min_pressure_out_dir(
    prob: Problem, target_ratio: float, root: str | Path = RESULTS_ROOT
) -> Path:
    """``<root>/<problem name>/min_pressure_R<R>``: the folder of a required-pressure search."""
    return Path(root) / prob.name / f"min_pressure_R{target_ratio:g}"


def pareto_out_dir(prob: Problem, root: str | Path = RESULTS_ROOT) -> Path:
    """``<root>/<problem name>/pareto_<rpm>rpm_<p0>MPa``: the folder of a time-area / energy
    front."""
    sc = prob.scenario
    return Path(root) / prob.name / f"pareto_{sc.rpm:g}rpm_{sc.p_0 / 1e6:g}MPa"


def robust_price_out_dir(prob: Problem, root: str | Path = RESULTS_ROOT) -> Path:
    """``<root>/<problem name>/robust_price_<rpm>rpm_<p0>MPa``: the folder of a price of
    robustness."""
    sc = prob.scenario
    return Path(root) / prob.name / f"robust_price_{sc.rpm:g}rpm_{sc.p_0 / 1e6:g}MPa"


def robustness_out_dir(
    prob: Problem,
    command: Path,
    case: str,
    root: str | Path = RESULTS_ROOT,
    spread_fraction: float = 1.0,
    kind: str = "robustness",
) -> Path:
    """``<root>/<problem name>/<kind>/<rpm>rpm_<p0>MPa_<command>_<case>[_x<fraction>]``: the
    folder of a Monte Carlo run (kind "robustness") or a tolerance search ("tolerances") of a
    command ("step", a result folder or a CSV file, named by its stem) over the case's spread,
    times ``spread_fraction`` where that is not 1."""
    sc = prob.scenario
    label = command.name if command.is_dir() else command.stem
    scaled = "" if spread_fraction == 1.0 else f"_x{spread_fraction:g}"
    name = f"{sc.rpm:g}rpm_{sc.p_0 / 1e6:g}MPa_{label}_{case}{scaled}"
    return Path(root) / prob.name / kind / name


def failed_dir(out_dir: str | Path) -> Path:
    """``<out_dir>.failed``: where a result that fails its checks is written."""
    out_dir = Path(out_dir)
    return out_dir.with_name(out_dir.name + FAILED_SUFFIX)


def result_target(out_dir: str | Path, valid: bool) -> Path:
    """The folder a result goes to: ``out_dir`` if it is valid, else :func:`failed_dir`."""
    return Path(out_dir) if valid else failed_dir(out_dir)


# ---------------------------------------------------------------------------------------------
# titles
def result_title(prob: Problem, what: str, ta_ratio: float, valid: bool | None = None) -> str:
    """``<problem>: <what> at <rpm> rpm, p_0 = <p0> MPa, TA/TA_cam = <ratio>[ (nominal: valid|INVALID)]``
    (the verdict of the nominal drive; a result's robustness block says how far it holds)."""
    sc = prob.scenario
    title = (
        f"{prob.name}: {what} at {sc.rpm:g} rpm, p_0 = {sc.p_0 / 1e6:g} MPa, "
        f"TA/TA_cam = {ta_ratio:.3f}"
    )
    return title if valid is None else f"{title} (nominal: {'valid' if valid else 'INVALID'})"


def optimum_title(opt: Optimum) -> str:
    """The title of an optimum's figure and table (its exact TA/TA_cam and its verdict)."""
    return result_title(opt.prob, "optimum", opt.validation.sim.figures["ta_ratio"], opt.valid)


def run_title(run: CommandRun) -> str:
    """The title of a simulated command's figure and table."""
    return result_title(run.prob, run.label, run.figures["ta_ratio"])


# ---------------------------------------------------------------------------------------------
# folder contents
def optimum_files(
    prob: Problem, opt: Optimum, title: str, extra: dict | None = None
) -> dict[str, Any]:
    """The result files of a solved operating point: current.csv (the validated table),
    trajectory.csv (exact simulation), nlp_trajectory.csv, summary.json (with the ``extra``
    entries) and lift.png."""
    sc = prob.scenario
    res, val, step, table = opt.result, opt.validation, opt.step, opt.table
    sim = val.sim
    return {
        "current.csv": current_csv(table, sc.rpm),
        "trajectory.csv": trajectory_csv(sim, sc.rpm),
        "nlp_trajectory.csv": trajectory_csv(res, sc.rpm),
        "summary.json": summary_json(
            prob,
            opt.figures,
            sim.events,
            valid=val.valid,
            validation=val.checks,
            nlp=res.figures,
            simulation=sim.figures,
            step_command=None
            if step is None
            else dict(step.sim.figures, t_on_s=step.t_on, t_off_s=step.t_off),
            solver=dict(res.stats, solves=opt.solves),
            smoothing=res.smoothing,
            landing_phasing=None if opt.phasing is None else opt.phasing.summary(),
            sample_s=float(table.t[1] - table.t[0]),
            **({} if opt.robustness is None else {"robustness": opt.robustness}),
            **(extra or {}),
        ),
        "lift.png": lambda p: plots.plot_optimum(p, prob, opt, title),
    }


def closed_loop_files(opt: Optimum, res: ClosedLoopResult, title: str) -> dict[str, Any]:
    """The files of a closed-loop optimum's folder: the optimum's, with summary.json's
    closed_loop block, and the controller's tables (reference, gains, model, DCM)."""
    block = closed_loop_block(res.design, res.figures, res.robustness)
    files = optimum_files(opt.prob, opt, title, extra={CLOSED_LOOP: block})
    files.update(controller_files(res.design, opt.prob.name))
    return files


def lift_figure_files(prob: Problem, opt: Optimum, title: str) -> dict[str, Any]:
    """:func:`optimum_files` and the one-panel lift comparison (``lift_vs_crank.png``)."""
    files = optimum_files(prob, opt, title)
    files[LIFT_COMPARE_PNG] = lambda p: plots.plot_lift_compare(p, prob, opt)
    return files


def run_files(run: CommandRun, title: str) -> dict[str, Any]:
    """The result files of a simulated command: trajectory.csv, current.csv, summary.json
    (figures, events, limit checks, command info) and lift.png."""
    prob, rpm = run.prob, run.prob.scenario.rpm
    return {
        "trajectory.csv": trajectory_csv(run.run, rpm),
        "current.csv": current_csv(run.table, rpm),
        "summary.json": summary_json(
            prob, run.figures, run.run.events, limits=run.checks, **run.info
        ),
        "lift.png": lambda p: plots.plot_run(p, prob, [(run.label, run.run)], title),
    }


# ---------------------------------------------------------------------------------------------
# public API: a result's folder and figure
def check_out(out_dir: str | Path, *, force: bool = False, failed_too: bool = False) -> None:
    """Refuse (InputError, exit 2) before any work a result folder that must not be replaced or
    cannot be written (:func:`camless.io.folders.check_target`); ``failed_too``: its
    :func:`failed_dir` as well, where a result that fails its checks would go."""
    check_target(out_dir, force=force)
    if failed_too:
        check_target(failed_dir(out_dir), force=force)


def write_result(
    out_dir: str | Path,
    result: Optimum | CommandRun,
    *,
    force: bool = False,
    files: dict[str, Any] | None = None,
) -> Path:
    """Write the result folder of an optimum or a simulated command; return the folder written.

    The folder is replaced atomically. An optimum that failed validation goes into
    ``<out_dir>.failed/`` (:func:`result_target`), never over ``out_dir``. ``files`` replaces
    the default contents (e.g. :func:`lift_figure_files`); ``force`` replaces a folder that is
    not a camless result.
    """
    if isinstance(result, Optimum):
        target = result_target(out_dir, result.valid)
        files = files or optimum_files(result.prob, result, optimum_title(result))
        return write_result_dir(
            target, files, problem=result.prob.name, kind="optimum", force=force
        )
    if isinstance(result, CommandRun):
        files = files or run_files(result, run_title(result))
        return write_result_dir(
            out_dir, files, problem=result.prob.name, kind="simulation", force=force
        )
    raise InputError(
        f"cannot write a {type(result).__name__}",
        "write_result",
        "give an Optimum (optimise) or a CommandRun (simulate)",
    )


def write_robust(
    out_dir: str | Path,
    rob: RobustOptimum,
    *,
    force: bool = False,
    closed: ClosedLoopResult | None = None,
) -> Path:
    """Write a robust optimum's folder (:func:`optimum_files` of its table, summary.json with
    the ``robust`` block of camless.robustness.design.summary; with ``closed``, the controller
    designed around the robust table as in :func:`closed_loop_files`); one that does not pass
    goes into ``<out_dir>.failed/``. Returns the folder written."""
    opt = rob.optimum
    title = result_title(
        opt.prob, "robust optimum", opt.validation.sim.figures["ta_ratio"], rob.passes
    )
    extra = dict(robust=robust_summary(rob))
    if closed is not None:
        extra[CLOSED_LOOP] = closed_loop_block(closed.design, closed.figures, closed.robustness)
    files = optimum_files(opt.prob, opt, title, extra=extra)
    if closed is not None:
        files.update(controller_files(closed.design, opt.prob.name))
    return write_result_dir(
        result_target(out_dir, rob.passes),
        files,
        problem=opt.prob.name,
        kind="optimum",
        force=force,
    )


def plot(result: Optimum | CommandRun, path: str | Path) -> Path:
    """Write the stacked-panel PNG of an optimum or a simulated command (lift, current, spool,
    pressures, velocity over crank angle) to ``path``."""
    if isinstance(result, Optimum):
        return plots.plot_optimum(path, result.prob, result, optimum_title(result))
    if isinstance(result, CommandRun):
        return plots.plot_run(path, result.prob, [(result.label, result.run)], run_title(result))
    raise InputError(
        f"cannot plot a {type(result).__name__}",
        "plot",
        "give an Optimum (optimise) or a CommandRun (simulate)",
    )


def least_energy_out_dir(
    prob: Problem, target_ratio: float, root: str | Path = RESULTS_ROOT
) -> Path:
    """``<root>/<problem name>/least_energy_R<R>/<rpm>rpm``: the folder of a least-energy
    pressure search."""
    return Path(root) / prob.name / f"least_energy_R{target_ratio:g}" / f"{prob.scenario.rpm:g}rpm"


# ---------------------------------------------------------------------------------------------
# single files
def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented strict JSON (SI values, no NaN), atomically."""
    return write_file_atomic(path, json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n")


def write_min_pressure(
    out_dir: str | Path,
    prob: Problem,
    target_ratio: float,
    tol: float,
    results: Sequence[dict],
    *,
    force: bool = False,
) -> Path:
    """Write min_pressure.csv (one row per speed), min_pressure.json (the rows and every solve
    of the searches) and min_pressure.png into ``out_dir``, each file atomically."""
    out_dir = make_result_dir(out_dir, problem=prob.name, kind="min-pressure", force=force)
    rows = [r["row"] for r in results]
    log = [dict(rpm=r["row"]["rpm"], optimum=r["log"], step=r.get("step_log")) for r in results]
    csv_name, json_name, png_name = MIN_PRESSURE_FILES
    cols = curve_columns(rows)
    write_file_atomic(out_dir / csv_name, csv_table(cols, [[r.get(c) for c in cols] for r in rows]))
    for r in results:  # a robust search: the table of its robust optimum at the answer
        rob = (
            r["evaluator"].designs.get(r["row"]["p_required_Pa"])
            if r["row"].get("robust")
            else None
        )
        if rob is not None:
            rpm = r["row"]["rpm"]
            write_file_atomic(
                out_dir / ROBUST_CURRENT.format(rpm=rpm), current_csv(rob.optimum.table, rpm)
            )
    write_json(
        out_dir / json_name,
        dict(
            problem=prob.name,
            problem_file=prob.path,
            target_ratio=target_ratio,
            tol_Pa=tol,
            rows=rows,
            searches=log,
        ),
    )
    tmp = out_dir / f".{Path(png_name).stem}.tmp.png"
    plots.plot_pressure_curve(tmp, prob, rows)
    tmp.replace(out_dir / png_name)
    return out_dir


def write_front(out_dir: str | Path, front: Front, *, force: bool = False) -> Path:
    """Write a front's folder whole: front.csv (one row per point, FRONT_COLUMNS), front.json
    (the rows, the least opening energy, the free optimum's and the step command's figures)
    and front.png."""
    prob = front.prob
    csv_name, json_name, png_name = FRONT_FILES
    data = dict(
        problem=prob.name,
        problem_file=prob.path,
        rpm=prob.scenario.rpm,
        p_0_Pa=prob.scenario.p_0,
        least_opening_energy_J=front.least_energy_J,
        monotone=front.monotone(),
        points=front.rows,
        free_optimum=front.free.figures,
        step=front.step,
    )
    files = {
        csv_name: csv_table(FRONT_COLUMNS, [[r.get(c) for c in FRONT_COLUMNS] for r in front.rows]),
        json_name: json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n",
        png_name: lambda p: plots.plot_front(p, front),
    }
    return write_result_dir(out_dir, files, problem=prob.name, kind="pareto", force=force)


def write_least_energy(out_dir: str | Path, res: LeastEnergy, *, force: bool = False) -> Path:
    """Write a least-energy search's folder whole: least_energy.csv (one row per pressure,
    LEAST_ENERGY_COLUMNS), least_energy.json (the rows, the least, every solve of the energy
    searches, the pressure search's row) and least_energy.png."""
    prob = res.prob
    csv_name, json_name, png_name = LEAST_ENERGY_FILES
    least = res.least
    data = dict(
        problem=prob.name,
        problem_file=prob.path,
        rpm=prob.scenario.rpm,
        target_ratio=res.target,
        p_required_Pa=res.p_required,
        p_least_energy_Pa=None if least is None else least["p_0_Pa"],
        E_least_J=None if least is None else least["E_least_J"],
        rows=res.rows,
        least_opening_energy_J=[dict(p_0_Pa=p, E_J=e) for p, e in res.least_opening_energy.items()],
        solves=res.solves,
        pressure_search=res.pressure_row,
    )
    rows = [[r.get(c) for c in LEAST_ENERGY_COLUMNS] for r in res.rows]
    files = {
        csv_name: csv_table(LEAST_ENERGY_COLUMNS, rows),
        json_name: json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n",
        png_name: lambda p: plots.plot_least_energy(p, res),
    }
    return write_result_dir(out_dir, files, problem=prob.name, kind="least-energy", force=force)
