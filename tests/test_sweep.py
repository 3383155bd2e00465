"""camless sweep: warm-started chain, ECU map, DCM read-back, dask path, kill and resume.

One reference sweep (3500:3600:50 rpm at 6 MPa, --workers 1) is solved once per session; the
other tests compare against it. Speeds 50 rpm apart keep the warm starts short.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from camless.campaigns import sweep
from camless.cli import app
from camless.io import ecu
from camless.simulation.current import read_current_csv

runner = CliRunner()
RPM = "3500:3600:50"
SPEEDS = [3500.0, 3550.0, 3600.0]
ARGS = ["--rpm", RPM, "--supply-pressure", "6MPa"]


def _sweep(problem_file, out, *extra):
    return runner.invoke(app, ["sweep", str(problem_file), *ARGS, "--out", str(out), *extra])


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="session")
def reference(tmp_path_factory, problem_file):
    out = tmp_path_factory.mktemp("sweep") / "ref"
    res = _sweep(problem_file, out)
    return res, out


# --- pure helpers --------------------------------------------------------------------------
def test_rpm_ranges_and_chunks():
    one = float
    assert sweep.parse_rpm_list("1000:7000:500", one) == [1000.0 + 500 * k for k in range(13)]
    assert sweep.parse_rpm_list("3000", one) == [3000.0]
    assert sweep.parse_rpm_list("4000,1000,1000", one) == [1000.0, 4000.0]
    assert sweep.chunks(list(range(13)), 2) == [list(range(7)), list(range(7, 13))]
    assert sweep.chunks([1, 2, 3], 5) == [[1], [2], [3]]
    assert sweep.worst_exit_code([0, 0]) == 0
    assert sweep.worst_exit_code([0, 3, 5, 4]) == 5
    assert sweep.worst_exit_code([5, 1, 3]) == 1


def test_failed_speeds_are_reported_and_do_not_stop_the_sweep(tmp_path, problem_file):
    # at 0.3 MPa the opening force cannot beat stiction and gas: infeasible before any solve
    res = runner.invoke(app, ["sweep", str(problem_file), "--rpm", "3000,4000",
                              "--supply-pressure", "0.3MPa", "--out", str(tmp_path / "s")])
    assert res.exit_code == 3, res.output
    rows = _rows(tmp_path / "s" / "sweep.csv")
    assert [r["status"] for r in rows] == ["infeasible", "infeasible"]
    assert all(r["valid"] == "false" for r in rows)
    for r in ("3000", "4000"):
        rec = json.loads((tmp_path / "s" / f"{r}rpm.failed" / "record.json").read_text())
        assert rec["exit_code"] == 3 and rec["status"] == "infeasible" and rec["message"]
    assert not (tmp_path / "s" / "ecu_map.csv").exists()  # no valid speed, no map
    man = json.loads((tmp_path / "s" / "manifest.json").read_text())
    assert man["complete"] and [s["status"] for s in man["speeds"]] == ["infeasible"] * 2


# --- the reference sweep -------------------------------------------------------------------
def test_sweep_solves_every_speed_warm_started_and_valid(reference):
    res, out = reference
    assert res.exit_code == 0, res.output
    rows = _rows(out / "sweep.csv")
    assert [float(r["rpm"]) for r in rows] == SPEEDS
    assert all(r["valid"] == "true" and r["status"] == "valid" for r in rows)
    assert [r["warm_started"] for r in rows] == ["false", "true", "true"]
    for r in rows:
        ta, ta_nlp, step = float(r["ta_ratio"]), float(r["ta_ratio_nlp"]), float(r["ta_ratio_step"])
        assert 0.9 < ta < 1.5 and abs(ta / ta_nlp - 1) < 0.01
        assert float(r["seat_velocity_mps"]) <= 0.05 and float(r["buffer_velocity_mps"]) <= 0.1
        assert float(r["step_seat_velocity_mps"]) > 1.0  # the step command lands hard
        assert step > ta  # ... and that is what the soft landing costs
    # a shorter window gives a smaller ratio
    assert float(rows[0]["ta_ratio"]) > float(rows[-1]["ta_ratio"])
    for name in ("sweep.png", "ecu_map.csv", "ecu_map.dcm", "manifest.json"):
        assert (out / name).is_file()
    for rpm in SPEEDS:
        d = out / f"{rpm:g}rpm"
        assert {"current.csv", "trajectory.csv", "summary.json", "lift.png", "record.json",
                "warm.npz"} <= {p.name for p in d.iterdir()}
        assert json.loads((d / "summary.json").read_text())["valid"] is True
    assert "3550" in res.output and "valid" in res.output
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left


def test_map_columns_are_the_current_tables_on_the_crank_grid(reference, problem):
    _, out = reference
    crank, rpms, values = ecu.read_map_csv(out / "ecu_map.csv")
    assert rpms == SPEEDS
    sc = problem.scenario
    assert np.all(np.diff(crank) == 1.0)
    assert crank[0] == np.floor(-6 * 3600 * sc.t_pre) and crank[-1] == np.ceil(
        sc.window_deg + 6 * 3600 * sc.t_post)
    for k, rpm in enumerate(rpms):
        table = read_current_csv(out / f"{rpm:g}rpm" / "current.csv", problem.drive["i_max"])
        # the whole table lies inside the grid
        assert crank[0] <= 6 * rpm * table.t[0] and 6 * rpm * table.t[-1] <= crank[-1]
        np.testing.assert_allclose(values[:, k], table(crank / (6 * rpm)), rtol=0, atol=1e-12)
        assert values[-1, k] == table.i[-1]  # held at the table's last sample after it
    # the holding current before lift-off, +-i_max reached in between
    np.testing.assert_allclose(values[0], sc.i_hold, rtol=1e-12)
    assert np.max(np.abs(values)) == pytest.approx(problem.drive["i_max"], rel=1e-6)


def test_dcm_reads_back_with_dcmreader_to_the_same_numbers(reference):
    dcm_reader = pytest.importorskip("dcmReader.dcm_reader")
    _, out = reference
    crank, rpms, values = ecu.read_map_csv(out / "ecu_map.csv")
    rd = dcm_reader.DcmReader()
    rd.read(str(out / "ecu_map.dcm"))
    (kf,) = rd.get_characteristic_maps()
    assert kf.name == "camless_intake_4ws2em10_i_coil"
    assert (kf.x_dimension, kf.y_dimension) == (len(rpms), len(crank))
    assert (kf.unit_x, kf.unit_y, kf.unit_values) == ("rpm", "deg", "A")
    assert list(kf.values) == list(crank)  # outer keys: ST/Y = crank angle
    for j, th in enumerate(crank):
        row = kf.values[th]
        assert list(row) == rpms  # inner keys: ST/X = speed
        np.testing.assert_allclose(list(row.values()), values[j], rtol=1e-9, atol=1e-15)


def test_dask_scheduler_gives_the_same_figures_as_one_worker(reference, tmp_path, problem_file):
    distributed = pytest.importorskip("distributed")
    _, ref = reference
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        res = _sweep(problem_file, tmp_path / "dask", "--workers", "2",
                     "--scheduler", cluster.scheduler_address)
    assert res.exit_code == 0, res.output
    a, b = _rows(ref / "sweep.csv"), _rows(tmp_path / "dask" / "sweep.csv")
    # two chunks: [3500, 3550] and [3600]; 3600 starts cold there, warm in the reference
    assert [r["warm_started"] for r in b] == ["false", "true", "false"]
    for ra, rb in zip(a, b):
        assert rb["valid"] == "true"
        assert float(rb["ta_ratio"]) == pytest.approx(float(ra["ta_ratio"]), rel=1e-6)
        assert float(rb["ta_ratio_nlp"]) == pytest.approx(float(ra["ta_ratio_nlp"]), rel=1e-6)


def test_killed_sweep_resumes_to_the_uninterrupted_map(reference, tmp_path, problem_file):
    _, ref = reference
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "camless.cli", "sweep", str(problem_file), *ARGS,
           "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        first = out / "3500rpm" / "record.json"
        deadline = time.monotonic() + 300
        while not first.exists():
            assert proc.poll() is None, "the sweep ended before its first speed finished"
            assert time.monotonic() < deadline
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep's own process group
        proc.wait()
    assert not (out / "3600rpm").exists() and not (out / "sweep.csv").exists()
    man = json.loads((out / "manifest.json").read_text())
    assert not man["complete"]
    res = _sweep(problem_file, out, "--resume")
    assert res.exit_code == 0, res.output
    rows = _rows(out / "sweep.csv")
    assert [r["reused"] for r in rows][0] == "true"
    assert [r["valid"] for r in rows] == ["true"] * 3
    c0, r0, v0 = ecu.read_map_csv(ref / "ecu_map.csv")
    c1, r1, v1 = ecu.read_map_csv(out / "ecu_map.csv")
    assert r0 == r1 and np.array_equal(c0, c1)
    np.testing.assert_allclose(v1, v0, rtol=0, atol=1e-6)
    # a second resume re-uses everything and solves nothing
    again = _sweep(problem_file, out, "--resume")
    assert again.exit_code == 0
    assert all(r["reused"] == "true" for r in _rows(out / "sweep.csv"))
