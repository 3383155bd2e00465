"""CSV tables: one convention for every table camless writes, and its reader.

Convention (trajectory.csv, current.csv, ecu_map.csv, sweep.csv, min_pressure.csv):

* UTF-8 without a byte-order mark, comma-separated, ``\\n`` line ends;
* one header row of column names (ASCII, the SI unit as suffix: ``t_s``, ``current_A``), then
  one row per record, every row as long as the header;
* a float as the shortest decimal that reads back as the same float (``repr``: exact round
  trip), infinities as ``inf`` / ``-inf``, NaN and missing values (None) as an empty cell;
  an integer as an integer, a boolean as ``true`` / ``false``; text as it is, quoted by the CSV
  rules where it holds a comma, a quote or a line break.

:func:`read_table` reads a numeric table back (empty cell -> NaN) through the one CSV row reader
of the package (:func:`camless.simulation.current.read_csv_rows`, which also reads current
tables: :func:`camless.simulation.current.read_current_csv`).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from camless.errors import InputError
from camless.simulation.current import read_csv_rows


def cell(value: Any) -> str:
    """One CSV cell of the convention (see the module docstring)."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return ""
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    return str(value)


def csv_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """CSV text of a table: the header, then the rows (cells as :func:`cell` writes them)."""
    header = [str(h) for h in header]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for k, row in enumerate(rows):
        row = list(row)
        if len(row) != len(header):
            raise ValueError(f"row {k + 1} has {len(row)} cells, the header {len(header)}")
        w.writerow([cell(v) for v in row])
    return buf.getvalue()


def array_table(header: Sequence[str], values: np.ndarray) -> str:
    """CSV text of a numeric table: ``values`` is rows x len(header)."""
    values = np.asarray(values, dtype=float)
    if values.ndim != 2 or values.shape[1] != len(header):
        raise ValueError(f"values must be n x {len(header)}, got {values.shape}")
    if not np.isfinite(values).all():
        return csv_table(header, values.tolist())
    # finite floats only: each cell is its repr (as cell() writes it), which needs no quoting;
    # joined directly, a trajectory of ~7000 rows is written several times faster
    lines = (",".join(map(repr, row)) for row in values.tolist())
    return csv_table(header, []) + "".join(line + "\n" for line in lines)


def read_table(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Header and values (rows x columns, empty cell -> NaN) of a numeric CSV table; InputError
    for a missing file, a short row or a cell that is not a number."""
    where = str(path)
    rows = read_csv_rows(path)
    if not rows:
        raise InputError("the file is empty", where)
    header = [h.strip() for h in rows[0][1]]
    values = np.empty((len(rows) - 1, len(header)))
    for k, (line, r) in enumerate(rows[1:]):
        if len(r) != len(header):
            raise InputError(f"line {line} has {len(r)} fields, expected {len(header)}", where)
        try:
            values[k] = [float(c) if c.strip() else math.nan for c in r]
        except ValueError:
            raise InputError(f"line {line}: a field is not a number", where) from None
    return header, values


def column(header: Sequence[str], values: np.ndarray, name: str, where: str) -> np.ndarray:
    """The column ``name`` of a table read by :func:`read_table` (InputError if it has none)."""
    if name not in header:
        raise InputError(f"no column {name!r} in the header", where)
    return values[:, list(header).index(name)]
