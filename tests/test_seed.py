"""Warm starts as data: an OcpResult to NPZ bytes and back, and what is refused (never run)."""

from __future__ import annotations

import io
import json
import pickle

import numpy as np
import pytest

from camless.optimisation import seed
from camless.optimisation.ocp import Mesh, OcpResult
from camless.simulation.current import CurrentTable


def _result(prob) -> OcpResult:
    """A solution-shaped OcpResult (the fields a warm start carries, with awkward values)."""
    rng = np.random.default_rng(7)
    t = np.linspace(-1e-3, 12e-3, 41)
    figures = dict(
        window_s=11.8e-3,
        ta_ratio=1.0717476812345678,
        buffer_arrival_s=float("nan"),
        seat_velocity_mps=np.float64(0.05),
        none_value=None,
    )
    stats = dict(
        status="Solve_Succeeded",
        iterations=np.int64(29),
        n_variables=17,
        n_constraints=5,
        attempts=[dict(iterations=29, wall_s=2.3)],
        warm_started=True,
        mesh=dict(pre=4, flight=60, post=6, degree=3, scheme="radau", buffer_phase=0),
    )
    warm = dict(x=rng.normal(size=17), lam_x=rng.normal(size=17), lam_g=rng.normal(size=5))
    return OcpResult(
        prob,
        Mesh(4, 60, 6, 3, 0.3, 0),
        t,
        rng.normal(size=(41, 8)),
        rng.normal(size=41),
        CurrentTable(t[::2], rng.normal(size=21)),
        figures,
        stats,
        dict(level=2, eps_v_mps=1e-3),
        warm,
    )


def test_a_warm_start_round_trips_bit_for_bit(problem):
    res = _result(problem)
    back = seed.loads(seed.dumps(res), problem)
    assert back.prob is problem and back.mesh == res.mesh
    for name in ("t", "states", "current"):
        a, b = getattr(res, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert np.array_equal(back.table.t, res.table.t) and np.array_equal(back.table.i, res.table.i)
    assert set(back.warm) == set(res.warm)
    for k in res.warm:
        assert np.array_equal(back.warm[k], res.warm[k])
    assert back.figures["ta_ratio"] == res.figures["ta_ratio"]
    assert np.isnan(back.figures["buffer_arrival_s"]) and back.figures["none_value"] is None
    assert back.stats["iterations"] == 29 and back.stats["mesh"] == res.stats["mesh"]
    assert back.smoothing == res.smoothing


class _Marker:
    """Unpickling this object creates the marker file (what a crafted warm start would do)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_pickle_is_refused_and_never_run(problem, tmp_path):
    marker = tmp_path / "pwned"
    for payload in (_Marker(marker), {"x": np.zeros(3)}):
        with pytest.raises(seed.SeedError, match="not an NPZ archive"):
            seed.loads(pickle.dumps(payload), problem)
    # an NPZ archive whose entry is an object array (pickled inside the archive)
    good = seed.dumps(_result(problem))
    with np.load(io.BytesIO(good), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["t"] = np.array([_Marker(marker)], dtype=object)
    with pytest.raises(seed.SeedError, match="not an NPZ archive of arrays"):
        seed.loads(_npz(**arrays), problem)
    assert not marker.exists()


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def test_other_data_is_refused_with_the_reason(problem):
    good = seed.dumps(_result(problem))
    with np.load(io.BytesIO(good), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))

    def with_meta(**change):
        return _npz(**dict(arrays, meta=np.array(json.dumps(dict(meta, **change)))))

    cases = {
        b"": "not an NPZ archive",
        good[: len(good) // 2]: "not an NPZ archive",
        _npz(t=np.zeros(3)): "no metadata",
        with_meta(schema=99): "schema 99",
        with_meta(format="other"): "not a camless warm start",
        with_meta(mesh=dict(meta["mesh"], n_extra=1)): "mesh fields",
        _npz(**dict(arrays, t=np.zeros(5))): "differ in length",
        _npz(**dict(arrays, warm_x=np.zeros(3))): "solver vector 'x'",
    }
    buf = io.BytesIO()
    np.save(buf, np.zeros(3))
    cases[buf.getvalue()] = "a single array"
    for data, reason in cases.items():
        with pytest.raises(seed.SeedError, match=reason):
            seed.loads(data, problem)
    with pytest.raises(seed.SeedError, match="stored for 3000"):
        seed.loads(good, problem.with_operating_point(rpm=3500))
