"""Coil-current inputs: tables of time and current, their checks, CSV input and output.

A current table (CSV) has a time column ``t_s``, ``t_ms`` or ``t_us`` (t = 0 at the intended
lift-off) and a current column ``current_A`` or ``current_mA``; other columns are ignored, '#'
lines and blank lines skipped. It is refused (InputError, exit 2) for: no such column or a time /
current column in another unit (``t_min``, ``current_kA``), two time or two current columns, fewer
than 2 rows, a field that is not a number, NaN or infinity, time not strictly increasing, |i| above
i_max by more than I_MAX_TOL (1 ppm). Its span: a run simulates the table from its first to its
last row (starting in the holding state at the first current) and never extrapolates it, so
:func:`read_command` also refuses a table that starts after t = 0, ends before the window end T,
or spans more than one engine cycle.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from camless.errors import InputError
from camless.physics.timing import crank_angle, deg_per_s, window_time
from camless.problem.files import MAX_TABLE_BYTES, read_input_file

MAX_TABLE_ROWS = 2_000_000  # rows of a current table (1 us over a 100 rpm cycle: 1.2 million)


@dataclass(frozen=True)
class CurrentTable:
    """Current [A] over time [s], linear between samples, held constant outside.

    Time origin: lift-off at t = 0 (the pre-lift part has t < 0).
    """

    t: np.ndarray
    i: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        i = np.asarray(self.i, dtype=float)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "i", i)

    def __call__(self, t):
        """Current [A] at time(s) t [s]."""
        return np.interp(t, self.t, self.i)

    @property
    def t_start(self) -> float:
        return float(self.t[0])

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def resampled(
        self, dt: float, t0: float | None = None, t1: float | None = None
    ) -> CurrentTable:
        """The same input on a uniform grid of step dt [s] (the controller's sample grid)."""
        t0 = self.t_start if t0 is None else t0
        t1 = self.t_end if t1 is None else t1
        n = round((t1 - t0) / dt)
        tt = t0 + dt * np.arange(n + 1)
        return CurrentTable(tt, self(tt))


# |i| may exceed i_max by this fraction (30 nA at 30 mA): an optimum's current sits on its bound
# up to Ipopt's bound relaxation (~1e-8 relative), and its current.csv must read back.
I_MAX_TOL = 1e-6


def check_table(
    table: CurrentTable, i_max: float, where: str, lines: list[int] | None = None
) -> CurrentTable:
    """Raise InputError for NaN, non-increasing time, too few rows or |i| > i_max.

    ``lines`` are the file's line numbers of the rows (messages then name the line, else the row).
    """
    t, i = table.t, table.i

    def at(k: int) -> str:
        return f"line {lines[k]}" if lines is not None else f"row {k + 1}"

    if t.ndim != 1 or i.shape != t.shape:
        raise InputError("time and current columns differ in length", where)
    if len(t) < 2:
        raise InputError(
            f"a current table needs at least 2 rows, got {len(t)}",
            where,
            "give the current at two instants at least (linear in between)",
        )
    bad = np.flatnonzero(~(np.isfinite(t) & np.isfinite(i)))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"{at(k)}: t = {t[k]:g} s, current = {i[k]:g} A is not a finite number", where
        )
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise InputError(
            f"time does not increase at {at(k + 1)} (t = {t[k + 1]:g} s after {t[k]:g} s)",
            where,
            "sort the table by time, one row per instant",
        )
    over = np.flatnonzero(np.abs(i) > i_max * (1 + I_MAX_TOL))
    if over.size:
        k = int(over[0])
        raise InputError(
            f"current {i[k] * 1e3:g} mA at {at(k)} exceeds i_max = {i_max * 1e3:g} mA",
            where,
            "scale the table or raise i_max in the problem file",
        )
    return table


# a table's slope may exceed di_dt_max by this fraction: the NLP's rate sits on its bound up to
# Ipopt's bound relaxation, and resampling and CSV rounding move a slope by less than that
SLEW_TOL = 1e-6


def check_slew(table: CurrentTable, di_dt_max: float, where: str) -> CurrentTable:
    """Raise InputError where the current changes faster than ``di_dt_max`` [A/s] between two
    rows (the slew limit of the coil amplifier that an optimum's table keeps)."""
    rate = np.abs(np.diff(table.i)) / np.diff(table.t)
    over = np.flatnonzero(rate > di_dt_max * (1 + SLEW_TOL))
    if over.size:
        k = int(over[0])
        raise InputError(
            f"the current changes at {rate[k]:.6g} A/s between rows {k + 1} and "
            f"{k + 2}, faster than di_dt_max = {di_dt_max:g} A/s",
            where,
            "keep the table within the slew limit or raise di_dt_max",
        )
    return table


def check_span(table: CurrentTable, window_s: float, cycle_s: float, where: str) -> CurrentTable:
    """Raise InputError unless the table covers the opening window [0, T] and spans at most one
    engine cycle.

    A run spans its table: it starts at the first row (in the holding state at that current) and
    ends at the last; nothing is extrapolated. A table that starts after the intended lift-off
    (t = 0) or ends before the window end T cannot show the opening it is meant to drive, and one
    longer than an engine cycle is not a single valve event.
    """
    t0, t1 = table.t_start, table.t_end
    ms = 1e3
    if t0 > 0.0:
        raise InputError(
            f"the table starts at t = {t0 * ms:g} ms, after the intended lift-off at t = 0",
            where,
            "start it at or before 0 (the pre-lift part is negative time), e.g. at -t_pre",
        )
    if t1 < window_s:
        raise InputError(
            f"the table ends at t = {t1 * ms:g} ms, before the window end T = "
            f"{window_s * ms:.4g} ms",
            where,
            "extend it to T at least (to T + t_post to see the landing)",
        )
    if t1 - t0 > cycle_s:
        raise InputError(
            f"the table spans {(t1 - t0) * ms:g} ms, longer than one engine cycle "
            f"({cycle_s * ms:.4g} ms)",
            where,
            "one valve event per table",
        )
    return table


_TIME_COLS = {"t_s": 1.0, "t_ms": 1e-3, "t_us": 1e-6}
_CURR_COLS = {"current_A": 1.0, "current_mA": 1e-3}
_TIME_LIKE = re.compile(r"(t|time)([_ \[(].*)?", re.IGNORECASE)
_CURR_LIKE = re.compile(r"(i|current|coil_current)([_ \[(].*)?", re.IGNORECASE)


def _columns(header: list[str], where: str) -> tuple[int, str, int, str]:
    """Index and name of the time and the current column of a header."""
    found = {}
    for kind, cols, like in (("time", _TIME_COLS, _TIME_LIKE), ("current", _CURR_COLS, _CURR_LIKE)):
        names = [h for h in header if h in cols]
        valid = ", ".join(cols)
        if len(names) > 1:
            raise InputError(
                f"the header has {len(names)} {kind} columns ({', '.join(names)})",
                where,
                f"keep one {kind} column",
            )
        if not names:
            sep = next((c for c in (";", "\t", "|") if len(header) == 1 and c in header[0]), None)
            if sep:
                raise InputError(
                    f"the header {header[0]!r} is one field: the file separates its "
                    f"fields by {sep!r}, not by commas",
                    where,
                    "save it as comma-separated CSV",
                )
            near = [h for h in header if like.fullmatch(h)]
            if near:
                raise InputError(
                    f"column {near[0]!r} is a {kind} in a unit the table does not "
                    f"take; expected one of {valid}",
                    where,
                    f"convert and rename it, e.g. to {next(iter(cols))}",
                )
            raise InputError(
                f"no {kind} column ({valid}) in the header {header}",
                where,
                "name the columns with their units, e.g. t_s,current_A",
            )
        found[kind] = names[0]
    return (
        header.index(found["time"]),
        found["time"],
        header.index(found["current"]),
        found["current"],
    )


def read_csv_rows(path: str | Path, what: str = "table") -> list[tuple[int, list[str]]]:
    """(line number, fields) of every row of a CSV file, the header included: UTF-8 (a
    byte-order mark accepted), lines starting with '#' and blank lines skipped. InputError for a
    folder, a missing or unreadable file, text that is not UTF-8 or not CSV."""
    p = Path(path)
    where = str(p)
    raw = read_input_file(p, what, MAX_TABLE_BYTES, "give the path of a CSV file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(
            f"the file is not UTF-8 text (byte {exc.start} on line {line}: "
            f"{raw[exc.start : exc.start + 1]!r})",
            where,
            "save it as UTF-8 CSV",
        ) from None
    try:
        reader = csv.reader(io.StringIO(text, newline=""))
        rows = []
        for r in reader:
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#"):
                rows.append((reader.line_num, r))
                if len(rows) > MAX_TABLE_ROWS + 1:
                    raise InputError(
                        f"the table has more than {MAX_TABLE_ROWS} rows",
                        where,
                        "sample it more coarsely: 1 us over one engine cycle at "
                        "100 rpm is 1.2 million rows",
                    )
    except csv.Error as exc:
        raise InputError(f"cannot read as CSV ({exc})", where) from None
    return rows


def read_current_csv(path: str | Path, i_max: float) -> CurrentTable:
    """Read a current table: a time column (t_s, t_ms or t_us) and a current column
    (current_A or current_mA); other columns (e.g. crank_deg) are ignored. Lines starting with
    '#' and blank lines are skipped; a UTF-8 byte-order mark is accepted. The one reader of
    current tables (a result folder's current.csv included)."""
    where = str(path)
    rows = read_csv_rows(path, "current table")
    if not rows:
        raise InputError("the file is empty", where, "a header t_s,current_A and rows below it")
    header = [h.strip() for h in rows[0][1]]
    kt, tcol, ki, icol = _columns(header, where)
    t, i, lines = [], [], []
    for n, r in rows[1:]:
        if len(r) <= max(kt, ki):
            raise InputError(f"line {n} has {len(r)} fields, expected {len(header)}", where)
        try:
            t.append(float(r[kt]))
            i.append(float(r[ki]))
        except ValueError:
            raise InputError(
                f"line {n}: {r[kt]!r} ({tcol}) / {r[ki]!r} ({icol}) is not a number", where
            ) from None
        lines.append(n)
    table = CurrentTable(np.array(t) * _TIME_COLS[tcol], np.array(i) * _CURR_COLS[icol])
    return check_table(table, i_max, where, lines)


def read_command(path: str | Path, prob) -> CurrentTable:
    """A current table for a run of ``prob`` (a parameters.Problem): read_current_csv, then
    check_span against the problem's window and engine cycle at its speed."""
    sc = prob.scenario
    table = read_current_csv(path, prob.drive["i_max"])
    return check_span(
        table, window_time(sc.window_deg, sc.rpm), 720.0 / deg_per_s(sc.rpm), str(path)
    )


def current_rows(table: CurrentTable, rpm: float) -> tuple[list[str], np.ndarray]:
    """Header and rows (t_s, crank_deg, current_A) of a current table at engine speed [rpm]."""
    return ["t_s", "crank_deg", "current_A"], np.column_stack(
        [table.t, crank_angle(table.t, rpm), table.i]
    )


def step_command(
    i_max: float,
    i_hold: float,
    di_dt: float,
    t_on: float,
    t_off: float,
    t_start: float,
    t_end: float,
) -> CurrentTable:
    """Step command: hold, full +i_max from t_on, reversed to -i_max at t_off, ramps at di_dt."""
    r_up = (i_max - i_hold) / di_dt
    r_dn = 2 * i_max / di_dt
    t_off = max(t_off, t_on + r_up)
    knots = [
        (t_start, i_hold),
        (t_on, i_hold),
        (t_on + r_up, i_max),
        (t_off, i_max),
        (t_off + r_dn, -i_max),
        (t_end, -i_max),
    ]
    t = np.array([k[0] for k in knots])
    i = np.array([k[1] for k in knots])
    keep = np.concatenate([[True], np.diff(t) > 0])
    return CurrentTable(t[keep], i[keep])
