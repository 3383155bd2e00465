"""Simulate one current command at the problem's operating point: the work of ``camless simulate``.

:func:`simulate_command` takes the command ("step": the tuned step command of
:mod:`camless.simulation.baseline`; a path: a current table in CSV, read by
:func:`camless.simulation.current.read_command`; or a :class:`CurrentTable`), runs the exact
simulator, adds the flow-limited time-area ceiling to the run's figures and checks the run
against the problem's limits (:func:`camless.simulation.checks.check_run`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from camless.errors import InputError
from camless.physics.timing import ceiling_time_area, max_piston_speed
from camless.problem.parameters import Problem
from camless.simulation import baseline
from camless.simulation.baseline import StepBaseline
from camless.simulation.checks import check_run
from camless.simulation.current import CurrentTable, read_command
from camless.simulation.simulator import SimResult, Simulator

STEP = "step"  # the command name of the tuned step command
TABLE_LABEL = "current table"  # the label of a command given as a CurrentTable


@dataclass
class CommandRun:
    """An exact simulation of one current command and its verdict against the problem's limits.

    Attributes:
        prob: the problem at the simulated operating point.
        label: the command's name in titles and legends ("step command", a file name, ...).
        table: the current command that was simulated.
        run: the exact simulation.
        figures: the run's figures plus ``ta_ceiling_m2s``, ``ta_ceiling_ratio``,
            ``max_piston_speed_mps`` and ``valid`` (the run meets every limit check).
        checks: the limit checks (dicts: name, ok, value, limit, unit).
        step: the tuned step command (switching times) if the command was "step", else None.
        info: what the summary records about the command: ``command``, the step's ``t_on_s`` /
            ``t_off_s``, ``wall_s`` (tuning and simulation) and ``sim_wall_s``.
    """

    prob: Problem
    label: str
    table: CurrentTable
    run: SimResult
    figures: dict
    checks: list[dict]
    step: StepBaseline | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def valid(self) -> bool:
        """Whether the run meets every limit of the problem."""
        return bool(self.figures["valid"])

    def failed(self) -> list[dict]:
        """The limit checks the run does not pass."""
        return [c for c in self.checks if not c["ok"]]


def run_figures(prob: Problem, run: SimResult, checks: list[dict]) -> dict:
    """The run's figures with the flow-limited time-area ceiling and the limits' verdict."""
    d, sc = prob.drive, prob.scenario
    fig = dict(run.figures)
    v_cap = max_piston_speed(d, sc.p_0)
    ta_ceil = ceiling_time_area(fig["window_s"], d["y_max"], d["d_v"], v_cap, d["A_port"])
    fig.update(
        ta_ceiling_m2s=ta_ceil, ta_ceiling_ratio=fig["ta_m2s"] / ta_ceil, max_piston_speed_mps=v_cap
    )
    fig["valid"] = all(c["ok"] for c in checks)
    return fig


RESULT_TABLE = "current.csv"  # the current table of a result folder


def command_table(
    prob: Problem, command: str | Path, progress: Callable[[str], None] | None = None
) -> tuple[CurrentTable, str]:
    """The current table of a command and its label for titles and folder names.

    Args:
        prob: the problem at its operating point.
        command: "step" (the tuned step command), a CSV file of a current table, or a result
            folder holding one (its ``current.csv``).
        progress: called with a short text before the step command's tuning.

    Returns:
        (table, label): the label is "step", the folder's name or the file's stem.

    Raises:
        InputError: an unreadable or out-of-limits table, a folder without ``current.csv``.
        InfeasibleError: the step command cannot be tuned to the window.
    """
    if str(command) == STEP:
        if progress:
            progress("tuning the step command's switching times")
        return baseline.step_baseline(prob).table, STEP
    path = Path(command)
    if path.is_dir():
        if not (path / RESULT_TABLE).is_file():
            raise InputError(
                f"the folder holds no {RESULT_TABLE}",
                str(path),
                "give a result folder of 'camless optimise' or a CSV file",
            )
        return read_command(path / RESULT_TABLE, prob), path.name
    return read_command(path, prob), path.stem


def simulate_command(
    prob: Problem,
    command: str | Path | CurrentTable = STEP,
    progress: Callable[[str], None] | None = None,
) -> CommandRun:
    """Simulate a current command exactly and check it against the problem's limits.

    Args:
        prob: the problem at its operating point.
        command: "step" (full +i_max / -i_max, switching times tuned so that lift-off is at 0
            and seating at the window end), a CSV file of a current table (see
            :func:`camless.simulation.current.read_command`) or a :class:`CurrentTable`.
        progress: called with a short text before each stage.

    Returns:
        The :class:`CommandRun`.

    Raises:
        InputError: an unreadable or out-of-limits current table.
        InfeasibleError: the step command cannot be tuned to the window.
    """
    step, wall = None, time.perf_counter()
    if isinstance(command, CurrentTable):
        table, label, info = command, TABLE_LABEL, dict(command=TABLE_LABEL)
    elif str(command) == STEP:
        table, label, info = None, "step command", dict(command=STEP)
    else:
        table, label = read_command(command, prob), Path(command).name
        info = dict(command=str(command))
    if table is None:
        if progress:
            progress("tuning the step command's switching times")
        step = baseline.step_baseline(prob)
        table, res = step.table, step.sim
        info.update(t_on_s=step.t_on, t_off_s=step.t_off)
    else:
        if progress:
            progress("simulating")
        res = Simulator(prob).run(table)
    info.update(wall_s=time.perf_counter() - wall, sim_wall_s=res.wall_s)
    checks = check_run(prob, res)
    return CommandRun(prob, label, table, res, run_figures(prob, res, checks), checks, step, info)
