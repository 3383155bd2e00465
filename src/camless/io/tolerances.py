"""Result files of ``camless tolerances``: tolerances.json, tolerances.csv, tolerances.png.

* tolerances.json: the operating point, the search (levels, bisections, runs, wall time), the
  nominal run's landings and, per input and side, the declared bound, the held fraction of the
  way to it, the held value and offset, and the landings at the first hard fraction found,
  ordered by the held fraction (the tightest first);
* tolerances.csv: the same rows, one per input and side (SI, unit in the column name);
* tolerances.png: the held fraction of every input's declared bound, low and high side.

The folder is written by :func:`camless.io.results.write_result_dir`: whole or not at all.
"""

from __future__ import annotations

import json
from pathlib import Path

from camless.io.results import json_safe, point_header
from camless.io.robustness import agg_figure, input_unit
from camless.io.tables import csv_table
from camless.problem.parameters import Problem
from camless.robustness.tolerance import HeldSide, Tolerances, offset

CSV_HEADER = (
    "input",
    "side",
    "spread",
    "unit",
    "nominal",
    "bound",
    "held_fraction",
    "held_value",
    "held_offset",
    "offset_unit",
    "first_hard_fraction",
    "hard_seat_velocity_mps",
    "hard_buffer_velocity_mps",
    "runs",
)


def side_row(prob: Problem, tol: Tolerances, s: HeldSide) -> dict:
    """One input on one side as tolerances.json holds it."""
    sp = tol.spreads[s.input]
    hard = s.hard.figures if s.hard is not None else {}
    return dict(
        input=s.input,
        side=s.side,
        spread=sp.describe(),
        unit=input_unit(s.input),
        nominal=s.nominal,
        bound=s.bound,
        held_fraction=s.held,
        held_value=s.value,
        held_offset=offset(sp, s, prob.scenario.p_0),
        offset_unit="fraction" if sp.relative else input_unit(s.input),
        first_hard_fraction=s.first_hard,
        hard_seat_velocity_mps=hard.get("seat_velocity_mps"),
        hard_buffer_velocity_mps=hard.get("buffer_velocity_mps"),
        hard_message=s.hard.message if s.hard is not None else "",
        runs=s.runs,
    )


def report(prob: Problem, tol: Tolerances, **extra) -> dict:
    """tolerances.json's content."""
    f = tol.nominal.figures
    rows = [side_row(prob, tol, s) for s in tol.limiting()]
    return json_safe(
        dict(
            point_header(prob),
            **extra,
            search=dict(
                scan_levels=tol.levels,
                smallest_scanned_fraction=2.0**-tol.levels,
                bisections=tol.steps,
                runs=tol.runs,
                wall_s=tol.wall_s,
                meaning="held_fraction: the largest fraction of the way from the nominal value "
                "to the declared bound at which the drive, with only this input moved, still "
                "lands softly (soft at every scanned fraction below it)",
            ),
            nominal=dict(
                soft_landing=tol.nominal.soft,
                seat_velocity_mps=f.get("seat_velocity_mps"),
                buffer_velocity_mps=f.get("buffer_velocity_mps"),
                message=tol.nominal.message,
            ),
            v_seat_max_mps=prob.scenario.v_seat_max,
            v_buffer_max_mps=prob.scenario.v_buffer_max,
            held=rows,
        )
    )


def tolerances_csv(rep: dict) -> str:
    return csv_table(CSV_HEADER, [[r[k] for k in CSV_HEADER] for r in rep["held"]])


def result_files(prob: Problem, tol: Tolerances, title: str, **extra) -> dict:
    """The files of a tolerances folder (name -> content or writer)."""
    rep = report(prob, tol, **extra)
    files = {
        "tolerances.json": json.dumps(rep, indent=2, allow_nan=False) + "\n",
        "tolerances.csv": tolerances_csv(rep),
    }
    if rep["held"]:
        files["tolerances.png"] = lambda p: plot_tolerances(p, rep, title)
    return files


def plot_tolerances(path: Path, rep: dict, title: str) -> None:
    """Held fraction of the declared bound per input, low side left of the axis, high right."""
    by_input: dict[str, dict] = {}
    for r in rep["held"]:
        by_input.setdefault(r["input"], {"spread": r["spread"]})[r["side"]] = r["held_fraction"]
    names = sorted(by_input, key=lambda k: -min(v for s, v in by_input[k].items() if s != "spread"))
    fig = agg_figure((9, 0.35 * len(names) + 2))
    ax = fig.subplots()
    for k, name in enumerate(names):
        row = by_input[name]
        for side, sign, colour in (("low", -1, "tab:blue"), ("high", 1, "tab:orange")):
            if side in row:
                ax.barh(
                    k,
                    sign * row[side],
                    color=colour,
                    alpha=0.7,
                    height=0.7,
                    label=f"{side} side" if k == 0 else None,
                )
    ax.set_yticks(range(len(names)), [f"{n} ({by_input[n]['spread']})" for n in names], fontsize=7)
    ax.set_xscale("symlog", linthresh=2.0 ** -rep["search"]["scan_levels"])
    ax.set_xlim(-1.05, 1.05)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("held fraction of the declared bound (symmetric log scale; 1 = the whole bound)")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"{title}\neach input alone: how far the landing stays soft", fontsize=10)
    fig.savefig(path, format="png")
