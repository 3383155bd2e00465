"""Coil-current inputs: tables of time and current, their checks, CSV input and output."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError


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

    def resampled(self, dt: float, t0: float | None = None, t1: float | None = None) -> "CurrentTable":
        """The same input on a uniform grid of step dt [s] (the controller's sample grid)."""
        t0 = self.t_start if t0 is None else t0
        t1 = self.t_end if t1 is None else t1
        n = int(round((t1 - t0) / dt))
        tt = t0 + dt * np.arange(n + 1)
        return CurrentTable(tt, self(tt))


def check_table(table: CurrentTable, i_max: float, where: str) -> CurrentTable:
    """Raise InputError for NaN, non-increasing time, too few rows or |i| > i_max."""
    t, i = table.t, table.i
    if t.ndim != 1 or i.shape != t.shape:
        raise InputError("time and current columns differ in length", where)
    if len(t) < 2:
        raise InputError(f"a current table needs at least 2 rows, got {len(t)}", where)
    bad = np.flatnonzero(~(np.isfinite(t) & np.isfinite(i)))
    if bad.size:
        raise InputError(f"row {bad[0] + 1} holds a value that is not a finite number", where)
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise InputError(f"time does not increase at row {k + 2} (t = {t[k + 1]:g} s after "
                         f"{t[k]:g} s)", where, "sort the table by time, one row per instant")
    over = np.flatnonzero(np.abs(i) > i_max * (1 + 1e-9))
    if over.size:
        k = int(over[0])
        raise InputError(f"current {i[k]*1e3:g} mA at row {k + 1} exceeds i_max = {i_max*1e3:g} mA",
                         where, "scale the table or raise i_max in the problem file")
    return table


_TIME_COLS = {"t_s": 1.0, "t_ms": 1e-3, "t_us": 1e-6}
_CURR_COLS = {"current_A": 1.0, "current_mA": 1e-3}


def read_current_csv(path: str | Path, i_max: float) -> CurrentTable:
    """Read a current table: a time column (t_s, t_ms or t_us) and a current column
    (current_A or current_mA); other columns (e.g. crank_deg) are ignored."""
    p = Path(path)
    where = str(p)
    if not p.is_file():
        raise InputError("current table not found", where, "give the path of a CSV file")
    try:
        with p.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"cannot read as CSV ({exc})", where) from None
    rows = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise InputError("the file is empty", where)
    header = [h.strip() for h in rows[0]]
    tcol = next((c for c in header if c in _TIME_COLS), None)
    icol = next((c for c in header if c in _CURR_COLS), None)
    if tcol is None or icol is None:
        raise InputError(f"header {header} lacks a time column ({', '.join(_TIME_COLS)}) or a "
                         f"current column ({', '.join(_CURR_COLS)})", where,
                         "name the columns with their units, e.g. t_s,current_A")
    kt, ki = header.index(tcol), header.index(icol)
    t, i = [], []
    for n, r in enumerate(rows[1:], start=2):
        if len(r) <= max(kt, ki):
            raise InputError(f"line {n} has {len(r)} fields, expected {len(header)}", where)
        try:
            t.append(float(r[kt]))
            i.append(float(r[ki]))
        except ValueError:
            raise InputError(f"line {n}: {r[kt]!r} / {r[ki]!r} is not a number", where) from None
    table = CurrentTable(np.array(t) * _TIME_COLS[tcol], np.array(i) * _CURR_COLS[icol])
    return check_table(table, i_max, where)


def current_rows(table: CurrentTable, rpm: float) -> tuple[list[str], np.ndarray]:
    """Header and rows (t_s, crank_deg, current_A) of a current table at engine speed [rpm]."""
    return ["t_s", "crank_deg", "current_A"], np.column_stack([table.t, 6.0 * rpm * table.t,
                                                               table.i])


def step_command(i_max: float, i_hold: float, di_dt: float, t_on: float, t_off: float,
                 t_start: float, t_end: float) -> CurrentTable:
    """Step command: hold, full +i_max from t_on, reversed to -i_max at t_off, ramps at di_dt."""
    r_up = (i_max - i_hold) / di_dt
    r_dn = 2 * i_max / di_dt
    t_off = max(t_off, t_on + r_up)
    knots = [(t_start, i_hold), (t_on, i_hold), (t_on + r_up, i_max), (t_off, i_max),
             (t_off + r_dn, -i_max), (t_end, -i_max)]
    t = np.array([k[0] for k in knots])
    i = np.array([k[1] for k in knots])
    keep = np.concatenate([[True], np.diff(t) > 0])
    return CurrentTable(t[keep], i[keep])
