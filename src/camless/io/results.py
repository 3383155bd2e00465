"""Result files: atomic folder writing, trajectory and current CSV, JSON summary.

A result folder is written whole or not at all: :func:`write_result_dir` writes every file into a
temporary sibling folder and only then swaps it in place of the target. A run that fails half-way
leaves the earlier result untouched and no partial folder behind.

Column names carry their SI unit (``p_A_Pa``, ``y_m``, ``v_mps``, ``Q_A_m3s``); the JSON summary
uses the design's parameter names (SI) and turns NaN / infinity into ``null``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from camless.errors import InputError
from camless.physics.model import AUX_NAMES, STATE_NAMES, STATE_UNITS
from camless.physics.oil import oil_summary
from camless.problem.parameters import DRIVE, SCENARIO, Problem

FileContent = bytes | str | Callable[[Path], Any]

# unit -> column suffix (ASCII, no '/': the CSV header must survive spreadsheets and pandas)
_SUFFIX = {"rad": "rad", "rad/s": "radps", "m": "m", "m/s": "mps", "Pa": "Pa", "N": "N",
           "m^3/s": "m3s", "A": "A", "s": "s", "deg": "deg"}
AUX_UNITS = {"Q_A": "m^3/s", "Q_B": "m^3/s", "Q_p": "m^3/s", "F_net": "N", "F_spool": "N",
             "dp_s": "Pa", "F_hd": "N"}
STATE_COLUMNS = tuple(f"{n}_{_SUFFIX[u]}" for n, u in zip(STATE_NAMES, STATE_UNITS))
AUX_COLUMNS = tuple(f"{n}_{_SUFFIX[AUX_UNITS[n]]}" for n in AUX_NAMES)


# ---------------------------------------------------------------------------------------------
# atomic writing
def write_result_dir(out_dir: str | Path, files: Mapping[str, FileContent]) -> Path:
    """Write ``files`` (name -> bytes, str, or a callable that writes the given path) as the
    folder ``out_dir``, atomically.

    All files go into a temporary sibling folder first. Only when every one is complete does the
    new folder replace ``out_dir``: the old folder is renamed aside, the new one renamed in, the old
    one deleted (and restored if the swap fails). Any error removes the temporary folder, keeps the
    earlier result and raises InputError (cannot write) or the writer's own exception.
    """
    out = Path(out_dir)
    for name in files:
        if not name or Path(name).name != name or name in (".", ".."):
            raise ValueError(f"result file name {name!r} must be a plain file name")
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", str(out), "choose another --out")
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    except OSError as exc:
        raise InputError(f"cannot create the result folder ({exc.strerror or exc})", str(out),
                         "choose a writable --out") from None
    try:
        for name, content in files.items():
            target = tmp / name
            if callable(content):
                content(target)
                if not target.is_file():
                    raise RuntimeError(f"writer for {name!r} wrote no file")
            elif isinstance(content, bytes):
                target.write_bytes(content)
            else:
                target.write_text(content, encoding="utf-8")
        _fsync_dir_files(tmp)
        _swap_in(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise InputError(f"cannot write the results ({exc.strerror or exc})", str(out),
                         "check free space and permissions, or choose another --out") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _fsync_dir_files(folder: Path) -> None:
    for f in folder.iterdir():
        with f.open("rb") as fh:
            os.fsync(fh.fileno())


def _swap_in(tmp: Path, out: Path) -> None:
    """Rename ``tmp`` to ``out``, keeping the old ``out`` until the new one is in place."""
    if not out.exists():
        os.replace(tmp, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
    old.rmdir()
    os.replace(out, old)
    try:
        os.replace(tmp, out)
    except BaseException:
        os.replace(old, out)  # put the earlier result back
        raise
    shutil.rmtree(old, ignore_errors=True)


def write_file_atomic(path: str | Path, content: bytes | str) -> Path:
    """Write one file atomically (temporary sibling, then rename)."""
    p = Path(path)
    data = content.encode("utf-8") if isinstance(content, str) else content
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.tmp-", dir=p.parent)
    except OSError as exc:
        raise InputError(f"cannot write ({exc.strerror or exc})", str(p)) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise InputError(f"cannot write ({exc.strerror or exc})", str(p)) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


# ---------------------------------------------------------------------------------------------
# CSV
def _csv_text(header: list[str], rows: np.ndarray, digits: int = 10) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in np.asarray(rows, dtype=float):
        w.writerow(["" if not math.isfinite(v) else f"{v:.{digits}g}" for v in r])
    return buf.getvalue()


def trajectory_csv(run: Any, rpm: float) -> str:
    """CSV text of a trajectory: t_s, crank_deg, current_A, every state, then (if the run has
    them) the auxiliary quantities of :data:`camless.physics.model.AUX_NAMES` and the gas pressure.

    ``run`` is SimResult-like: ``.t`` [s], ``.states`` (n x 8, STATE_NAMES order), ``.current``
    [A]; optional ``.aux`` (n x len(AUX_NAMES)) and ``.p_cyl`` [Pa gauge]. An NLP trajectory with
    only t, states and current works as well.
    """
    t = np.asarray(run.t, dtype=float).ravel()
    states = np.asarray(run.states, dtype=float)
    if states.shape != (len(t), len(STATE_NAMES)):
        raise ValueError(f"states must be {len(t)} x {len(STATE_NAMES)}, got {states.shape}")
    cols = [t, 6.0 * rpm * t, np.asarray(run.current, dtype=float).ravel()]
    header = ["t_s", "crank_deg", "current_A", *STATE_COLUMNS]
    cols += [states[:, k] for k in range(states.shape[1])]
    aux = getattr(run, "aux", None)
    if aux is not None:
        aux = np.asarray(aux, dtype=float)
        if aux.shape == (len(t), len(AUX_NAMES)):
            header += list(AUX_COLUMNS)
            cols += [aux[:, k] for k in range(aux.shape[1])]
    p_cyl = getattr(run, "p_cyl", None)
    if p_cyl is not None and np.shape(p_cyl) == t.shape:
        header.append("p_cyl_gauge_Pa")
        cols.append(np.asarray(p_cyl, dtype=float))
    return _csv_text(header, np.column_stack(cols))


def current_csv(table, rpm: float) -> str:
    """CSV text of a current table: t_s, crank_deg, current_A (readable by read_current_csv)."""
    from camless.simulation.current import current_rows

    header, rows = current_rows(table, rpm)
    return _csv_text(list(header), rows, digits=17)  # round trip exact: the table is the product


# ---------------------------------------------------------------------------------------------
# JSON
def json_safe(obj: Any) -> Any:
    """A copy of ``obj`` that json.dumps accepts: numpy -> Python, NaN/inf -> None, Path -> str."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.ndarray):
        return [json_safe(v) for v in obj.tolist()]
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return json_safe(dataclasses.asdict(obj))
    return str(obj)


def parameter_units() -> dict[str, str]:
    """SI unit of every resolved parameter (``Problem.resolved()`` keys)."""
    units = {k: v[0] for k, v in DRIVE.items()}
    units.update({k: v[0] for k, v in SCENARIO.items()})
    units.update(rpm="rpm", window_deg="deg", flow_force="", gas_crank_deg="deg",
                 gas_p_cyl_Pa="Pa (gauge)")
    return units


def summary(prob: Problem, figures: Mapping[str, Any], events: list[dict] | None = None,
            **extra: Any) -> dict:
    """The JSON summary: headline figures at the top level, then ``parameters`` (SI, the design's
    names), their ``parameter_units``, the ``events`` and any ``extra`` entries."""
    out: dict[str, Any] = {"problem": prob.name, "problem_file": prob.path,
                           "camless_version": _version()}
    out.update(figures)
    out.update(extra)
    out["oil"] = oil_summary(prob)  # temperature and properties of the [oil] (None without)
    out["parameters"] = prob.resolved()
    out["parameter_units"] = parameter_units()
    out["events"] = list(events or [])
    return json_safe(out)


def _version() -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("camless")
    except PackageNotFoundError:
        return None


def summary_json(prob: Problem, figures: Mapping[str, Any], events: list[dict] | None = None,
                 **extra: Any) -> str:
    """:func:`summary` as indented JSON text (strict JSON: no NaN)."""
    return json.dumps(summary(prob, figures, events, **extra), indent=2, allow_nan=False) + "\n"
