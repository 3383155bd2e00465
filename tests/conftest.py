"""Shared fixtures: the shipped problem file, loaded once, and its raw TOML data; the optimum at
the problem's own operating point, solved once per test process and shared by every test that
only reads it."""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

import camless
import camless.campaigns.pressure
import camless.optimisation.pipeline
from camless.optimisation.pipeline import DEFAULT_SAMPLE
from camless.problem.parameters import load_problem

ROOT = Path(__file__).resolve().parents[1]
PROBLEM_FILE = ROOT / "problems" / "intake_4ws2em10.toml"
_RAW = tomllib.loads(PROBLEM_FILE.read_text(encoding="utf-8"))
# every place that calls optimise() by a name that a test run reaches through
OPTIMISE_NAMES = (camless, camless.optimisation.pipeline, camless.campaigns.pressure)


@pytest.fixture(scope="session")
def problem_file() -> Path:
    return PROBLEM_FILE


COARSE_INTERVALS = 40  # the pipeline's coarse start: one solve per operating point


@pytest.fixture(scope="session")
def coarse_problem_file(tmp_path_factory) -> Path:
    """The shipped problem on a coarser flight mesh ([ocp] intervals = COARSE_INTERVALS): the
    campaigns' tests check what a sweep or a search does with its optima, not the optima, and
    each cold solve is one instead of two."""
    path = tmp_path_factory.mktemp("coarse") / PROBLEM_FILE.name
    text = PROBLEM_FILE.read_text(encoding="utf-8")
    path.write_text(f"{text}\n[ocp]\nintervals = {COARSE_INTERVALS}\n", encoding="utf-8")
    return path


@pytest.fixture(scope="session")
def problem():
    """The intake problem at its own operating point (3000 rpm, 6 MPa)."""
    return load_problem(PROBLEM_FILE)


@pytest.fixture
def problem_data() -> dict:
    """A fresh deep copy of the problem file's parsed TOML, free to modify."""
    return copy.deepcopy(_RAW)


@pytest.fixture(scope="session")
def optimum_3000(problem):
    """optimise() at 3000 rpm / 6 MPa (cold, default mesh, 10 us grid), solved once."""
    return camless.optimisation.pipeline.optimise(problem)


def _same_request(opt, prob, warm, intervals, sample) -> bool:
    """Whether optimise(prob, ...) asks for what ``opt`` answers: the same problem (wherever it
    was read from), a cold start, the default mesh and the same sample time (to rounding: the
    command line's "10 us" parses to 9.999999999999999e-06 s)."""
    same_prob = dataclasses.replace(prob, path=opt.prob.path) == opt.prob
    same_sample = math.isclose(sample, DEFAULT_SAMPLE, rel_tol=1e-12)
    return same_prob and warm is None and intervals is None and same_sample


@contextlib.contextmanager
def _sharing(opt):
    """Within: optimise() of the request that ``opt`` answers returns ``opt`` (with the caller's
    problem, so that its file name is the caller's); any other request is solved."""
    real = camless.optimisation.pipeline.optimise

    def optimise(prob, warm=None, sim=None, intervals=None, progress=None, step=None, **kw):
        sample = kw.get("sample", DEFAULT_SAMPLE)
        if _same_request(opt, prob, warm, intervals, sample):
            if prob is opt.prob:
                return opt
            return dataclasses.replace(opt, result=dataclasses.replace(opt.result, prob=prob))
        return real(prob, warm, sim, intervals, progress, step, **kw)

    with pytest.MonkeyPatch.context() as mp:
        for module in OPTIMISE_NAMES:
            mp.setattr(module, "optimise", optimise)
        yield


@pytest.fixture(scope="session")
def sharing_optimum_3000(optimum_3000):
    """A context manager: within it, optimise() at 3000 rpm / 6 MPa returns ``optimum_3000``."""
    return lambda: _sharing(optimum_3000)


# --- xdist work units --------------------------------------------------------------------------
# `--dist loadgroup`: the tests that share a module- or session-scoped fixture of this suite
# (directly or through other fixtures) form one group, run by one worker, so that the fixture is
# built once; every other test is a work unit of its own, which spreads the long independent
# solves over the workers. Fixtures too cheap to matter do not join groups. A test that takes a
# shared fixture by request.getfixturevalue() names it in @pytest.mark.usefixtures as well.
CHEAP_SHARED = {"problem", "problem_file", "coarse_problem_file"}


def _shared_keys(item) -> list[str]:
    """The shared fixture instances ``item`` uses: 'name' (session) or 'file::name' (module)."""
    keys = []
    for name in item._fixtureinfo.names_closure:
        defs = item._fixtureinfo.name2fixturedefs.get(name)
        if not defs or name in CHEAP_SHARED or not defs[-1].baseid:  # pytest's own, plugins'
            continue
        scope = defs[-1].scope
        if scope == "session":
            keys.append(name)
        elif scope in ("module", "package"):
            keys.append(f"{item.path.name}::{name}")
    return keys


def pytest_collection_modifyitems(config, items):
    parent: dict[str, str] = {}

    def root(k):
        while parent.setdefault(k, k) != k:
            k = parent[k]
        return k

    keyed = [(item, _shared_keys(item)) for item in items]
    for _, keys in keyed:
        for k in keys[1:]:
            parent[root(k)] = root(keys[0])
    for item, keys in keyed:
        if keys and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(root(keys[0])))


@pytest.fixture
def check_map_set():
    """The check of a map set's folder (sweep --oil-temperature / --supply-pressure):
    ``check(out, labels)`` asserts one sweep folder per label, ecu_maps.dcm holding one
    KENNFELD per label in that order (one DCM header), each read back by dcmReader as its
    folder's ecu_map.csv; returns the DCM file's text."""
    from camless.io import ecu

    def check(out: Path, labels: list[str]) -> str:
        names = [f"camless_intake_4ws2em10_i_coil_{label}" for label in labels]
        assert {*labels, "ecu_maps.dcm"} <= {p.name for p in out.iterdir()}
        text = (out / "ecu_maps.dcm").read_text()
        lines = text.splitlines()
        assert [ln.split()[1] for ln in lines if ln.startswith("KENNFELD ")] == names
        assert lines.count("KONSERVIERUNG_FORMAT 2.0") == 1
        dcm_reader = pytest.importorskip("dcmReader.dcm_reader")
        rd = dcm_reader.DcmReader()
        rd.read(str(out / "ecu_maps.dcm"))
        maps = {m.name: m for m in rd.get_characteristic_maps()}
        assert set(maps) == set(names)
        for label, name in zip(labels, names):
            crank, rpms, values = ecu.read_map_csv(out / label / "ecu_map.csv")
            kf = maps[name]
            assert list(kf.values) == list(crank) and rpms == [3000.0]
            got = np.array([list(kf.values[th].values()) for th in crank])
            np.testing.assert_allclose(got, values, rtol=1e-9, atol=1e-15)
        return text

    return check
