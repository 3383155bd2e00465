"""Warm starts as data: an NLP solution (OcpResult) to and from one NPZ file.

The file holds only numeric arrays (the trajectory, the current table, the solver's primal and
dual vectors) and one text entry, ``meta``: JSON with the format name, the schema version, the
mesh, the figures, the solver statistics and the smoothing level. It is read with
``allow_pickle=False``: a file that is not such data (a pickle, a truncated archive, another
schema) raises :class:`SeedError` and nothing in it is executed. The problem is not stored; the
caller supplies the problem the solution belongs to (the same speed and supply pressure).

A solution read back warm-starts the next solve exactly as the one written did: every array
round-trips bit for bit, and JSON keeps every float (NaN and infinity included).
"""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile
from typing import Any

import numpy as np

from camless.optimisation.ocp import Mesh, OcpResult
from camless.problem.parameters import Problem
from camless.simulation.current import CurrentTable

FORMAT = "camless-warm-start"
SCHEMA = 1
META = "meta"
WARM_PREFIX = "warm_"  # arrays of OcpResult.warm (the solver's x, lam_x, lam_g)
ARRAYS = ("t", "states", "current", "table_t", "table_i")
MAX_BYTES = 256 * 2**20  # a warm start of the largest mesh is a few MB


class SeedError(ValueError):
    """The data is not a warm start this code can use (the message says why)."""


def _plain(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays as Python numbers and lists (floats as they are)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def dumps(res: OcpResult) -> bytes:
    """The NPZ bytes of a solution (see the module docstring)."""
    meta = dict(
        format=FORMAT,
        schema=SCHEMA,
        rpm=res.prob.scenario.rpm,
        p_0_Pa=res.prob.scenario.p_0,
        problem=res.prob.name,
        mesh=dataclasses.asdict(res.mesh),
        figures=res.figures,
        stats=res.stats,
        smoothing=res.smoothing,
        warm_keys=sorted(res.warm),
    )
    arrays = dict(
        t=res.t, states=res.states, current=res.current, table_t=res.table.t, table_i=res.table.i
    )
    arrays.update({WARM_PREFIX + k: v for k, v in res.warm.items()})
    buf = io.BytesIO()
    np.savez(
        buf,
        **{k: np.asarray(v, dtype=float) for k, v in arrays.items()},
        **{META: np.array(json.dumps(_plain(meta), allow_nan=True))},
    )
    return buf.getvalue()


def _read(data: bytes) -> dict[str, np.ndarray]:
    if len(data) > MAX_BYTES:
        raise SeedError(f"{len(data)} bytes, more than a warm start holds ({MAX_BYTES})")
    try:
        npz = np.load(io.BytesIO(data), allow_pickle=False)
        if not isinstance(npz, np.lib.npyio.NpzFile):
            raise SeedError("a single array, not an NPZ archive")
        with npz:
            return {k: npz[k] for k in npz.files}
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        if isinstance(exc, SeedError):
            raise
        raise SeedError(f"not an NPZ archive of arrays ({type(exc).__name__}: {exc})") from None


def _meta(arrays: dict[str, np.ndarray]) -> dict:
    raw = arrays.get(META)
    if raw is None or raw.shape != () or raw.dtype.kind != "U":
        raise SeedError("no metadata entry")
    try:
        meta = json.loads(str(raw))
    except ValueError:
        raise SeedError("metadata is not JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise SeedError("not a camless warm start")
    if meta.get("schema") != SCHEMA:
        raise SeedError(f"schema {meta.get('schema')!r}, this code reads schema {SCHEMA}")
    for key, kind in (
        ("mesh", dict),
        ("figures", dict),
        ("stats", dict),
        ("smoothing", dict),
        ("warm_keys", list),
    ):
        if not isinstance(meta.get(key), kind):
            raise SeedError(f"metadata entry {key!r} missing or not a {kind.__name__}")
    return meta


def _mesh(entry: dict) -> Mesh:
    names = {f.name: f.type for f in dataclasses.fields(Mesh)}
    if set(entry) != set(names):
        raise SeedError(f"mesh fields {sorted(entry)} differ from {sorted(names)}")
    for k, v in entry.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SeedError(f"mesh field {k!r} is not a number")
    return Mesh(**entry)


def _float_array(arrays: dict[str, np.ndarray], name: str, ndim: int) -> np.ndarray:
    a = arrays.get(name)
    if a is None:
        raise SeedError(f"array {name!r} missing")
    if a.dtype != np.float64 or a.ndim != ndim:
        raise SeedError(f"array {name!r} is not {ndim}-d float64")
    return a


def loads(data: bytes, prob: Problem) -> OcpResult:
    """The solution stored in ``data`` for ``prob`` (its speed and supply pressure); raises
    SeedError if the data is not a warm start of this schema for that operating point."""
    arrays = _read(data)
    meta = _meta(arrays)
    sc = prob.scenario
    if meta.get("rpm") != sc.rpm or meta.get("p_0_Pa") != sc.p_0:
        raise SeedError(
            f"stored for {meta.get('rpm')} rpm / {meta.get('p_0_Pa')} Pa, not for "
            f"{sc.rpm:g} rpm / {sc.p_0:g} Pa"
        )
    t, states, current = (
        _float_array(arrays, "t", 1),
        _float_array(arrays, "states", 2),
        _float_array(arrays, "current", 1),
    )
    table = CurrentTable(_float_array(arrays, "table_t", 1), _float_array(arrays, "table_i", 1))
    if states.shape[0] != t.size or current.size != t.size or table.i.size != table.t.size:
        raise SeedError("trajectory or table arrays differ in length")
    warm = {k: _float_array(arrays, WARM_PREFIX + str(k), 1) for k in meta["warm_keys"]}
    n_w, n_g = meta["stats"].get("n_variables"), meta["stats"].get("n_constraints")
    for key, n in (("x", n_w), ("lam_x", n_w), ("lam_g", n_g)):
        if key in warm and n is not None and warm[key].size != n:
            raise SeedError(f"solver vector {key!r} has {warm[key].size} entries, not {n}")
    return OcpResult(
        prob,
        _mesh(meta["mesh"]),
        t,
        states,
        current,
        table,
        meta["figures"],
        meta["stats"],
        meta["smoothing"],
        warm,
    )
