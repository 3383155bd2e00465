"""Recorded cycles (record CSV) and the files of ``camless identify``.

* A record CSV holds one recorded cycle's lift readings: columns ``t_s`` (the time of the
  reading on the command's clock [s]) and ``lift_m`` [m], one row per reading, times rising.
  ``camless simulate ... --record FILE`` writes one of a simulated drive; the command played
  is a current CSV beside it (``--command``).
* identified.json: the operating point, the records, the fit (objective evaluations, chi2,
  wall time) and per fitted input its nominal value, prior mean and standard deviation, the
  fitted value and its shift in prior standard deviations; the per-record ripple and jitter.
* identified.csv: the inputs' rows (SI, unit in the column).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from camless.errors import InputError
from camless.io.folders import write_file_atomic
from camless.io.results import json_safe, point_header
from camless.io.robustness import input_unit
from camless.io.tables import array_table, column, csv_table, read_table
from camless.problem.parameters import Problem
from camless.robustness import sampling
from camless.robustness.identify import Identification, Record
from camless.simulation.current import CurrentTable

RECORD_HEADER = ("t_s", "lift_m")
INPUT_HEADER = ("input", "unit", "nominal", "prior_mean", "prior_std", "fitted", "shift_std")
MAX_LIFT = 1.0  # m: a reading beyond is no valve lift in metres (a unit slip)


def record_csv(rec: Record) -> str:
    """The record CSV of one recorded cycle."""
    return array_table(RECORD_HEADER, np.column_stack([rec.t, rec.lift]))


def read_record(path: str | Path, table: CurrentTable) -> Record:
    """One recorded cycle: the readings of ``path`` and the command ``table`` played; InputError
    for a missing column, a non-finite cell, times that do not rise or lie outside the
    command's span, or readings that are no lift in metres."""
    where = str(path)
    header, values = read_table(path)
    t = column(header, values, "t_s", where)
    y = column(header, values, "lift_m", where)
    if len(t) < 2 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise InputError("a record needs two or more readings, every cell a number", where)
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0)) + 2  # the first reading out of order, from 1
        raise InputError(
            f"reading {k}: the times must rise", where, "one row per reading, in order"
        )
    if t[0] < table.t[0] - 1e-9 or t[-1] > table.t[-1] + 1e-9:
        raise InputError(
            f"the readings span {t[0]:g} .. {t[-1]:g} s, outside the command's "
            f"{table.t[0]:g} .. {table.t[-1]:g} s",
            where,
            "record on the command's clock (t_s of current.csv)",
        )
    if np.max(np.abs(y)) > MAX_LIFT:
        raise InputError(
            f"a reading of {np.max(np.abs(y)):g} m is no valve lift",
            where,
            "lift_m is the lift in metres (e.g. 0.008 for 8 mm)",
        )
    return Record(table, t, y)


def check_record_target(path: str | Path) -> None:
    """A record may replace a record CSV, never another file or a folder (InputError)."""
    p = Path(path)
    if p.is_dir():
        raise InputError(
            "the record's path is a folder", str(p), "give a file name, e.g. cycle1.csv"
        )
    if p.exists():
        try:
            first = p.read_text(encoding="utf-8").splitlines()[:1]
        except (OSError, UnicodeDecodeError):
            first = []
        if first != [",".join(RECORD_HEADER)]:
            raise InputError(
                "the file exists and is not a record CSV; it is left as it is",
                str(p),
                "choose another name or remove the file",
            )


def write_record(path: str | Path, rec: Record) -> Path:
    """Write a record CSV atomically (after check_record_target)."""
    check_record_target(path)
    return write_file_atomic(path, record_csv(rec))


def input_rows(prob: Problem, ident: Identification) -> list[dict]:
    """One row per fitted input (identified.json's ``inputs``)."""
    spreads = prob.uncertainty.case(ident.case)
    rows = []
    for n in ident.names:
        nominal = sampling.nominal_value(prob, n)
        mean, std, _, _ = sampling.spread_moments(spreads[n], nominal, prob.scenario.p_0)
        rows.append(
            dict(
                input=n,
                unit=input_unit(n),
                nominal=nominal,
                prior_mean=mean,
                prior_std=std,
                fitted=ident.values[n],
                shift_std=(ident.values[n] - mean) / std,
            )
        )
    return rows


def optimum_block(opt) -> dict:
    """The identified drive's optimum as identified.json holds it."""
    fig = opt.figures
    return dict(
        valid=opt.valid,
        ta_ratio=fig["ta_ratio"],
        seat_velocity_mps=fig.get("seat_velocity_mps"),
        buffer_velocity_mps=fig.get("buffer_velocity_mps"),
        meaning="the identified drive's optimum, validated on that drive by exact simulation; "
        "command.csv is its table with the identified amplifier gain, offset and timing undone",
    )


def identification_files(
    prob: Problem, ident: Identification, records: list[str], opt=None
) -> dict:
    """identified.json and identified.csv of one identification (with the identified drive's
    optimum ``opt``: its block in identified.json)."""
    rows = input_rows(prob, ident)
    report = dict(
        point_header(prob),
        case=ident.case,
        records=records,
        fit=dict(
            evaluations=ident.evaluations,
            chi2=ident.chi2,
            wall_s=ident.wall_s,
            meaning="chi2: mean squared residual of the readings per their noise (1: the noise)",
        ),
        inputs=rows,
        cycles=ident.cycles,
    )
    if opt is not None:
        report["optimum"] = optimum_block(opt)
    return {
        "identified.json": json.dumps(json_safe(report), indent=2) + "\n",
        "identified.csv": csv_table(INPUT_HEADER, ([r[k] for k in INPUT_HEADER] for r in rows)),
    }
