"""Result folders: refused targets, atomic replace under faults, lock, recovery, umask; CSV tables."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from camless.cli import app
from camless.errors import InputError
from camless.io import ecu, folders
from camless.io import results as export
from camless.io.tables import array_table, cell, csv_table, read_table
from camless.simulation.current import CurrentTable, read_current_csv

SRC = Path(__file__).resolve().parents[1] / "src"
# the first lines of a child writer: camless as a bare package, so that the child loads
# camless.io.folders alone, not the public API of camless/__init__.py (CasADi, matplotlib)
_FOLDERS_ONLY = f"""
import sys, types
sys.modules["camless"] = types.ModuleType("camless")
sys.modules["camless"].__path__ = [{str(SRC / "camless")!r}]
"""
OLD = {"a.txt": "old", "b.txt": "old"}
NEW = {"a.txt": "new", "b.txt": "new"}
runner = CliRunner()


def _content(folder: Path) -> str | None:
    """'old' / 'new' for a complete result of OLD / NEW, None for a missing folder; fails on a
    mixed or incomplete one."""
    if not folder.exists():
        return None
    names = {p.name for p in folder.iterdir()}
    assert names == {"a.txt", "b.txt", folders.MARKER}, names
    a, b = (folder / "a.txt").read_text(), (folder / "b.txt").read_text()
    assert a == b and folders.read_marker(folder) is not None
    return a


def _siblings(target: Path) -> list[str]:
    return sorted(p.name for p in target.parent.iterdir() if p.name != target.name)


# --- what may be replaced ----------------------------------------------------------------------
def test_a_foreign_folder_is_refused_and_kept(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    with pytest.raises(InputError, match="not a camless result"):
        folders.check_target(out)
    with pytest.raises(InputError, match="not a camless result") as err:
        export.write_result_dir(out, NEW)
    assert err.value.exit_code == 2
    assert [p.name for p in out.iterdir()] == ["thesis.tex"]
    assert _siblings(out) == []  # no temporary folder, no lock file left


def test_simulate_into_a_foreign_folder_exits_2_and_keeps_its_files(problem_file, tmp_path):
    out = tmp_path / "folder-with-user-files"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    res = runner.invoke(
        app,
        [
            "simulate",
            str(problem_file),
            "--rpm",
            "3000",
            "--supply-pressure",
            "6MPa",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 2, res.output
    assert "not a camless result" in res.stderr and "Traceback" not in res.output
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "keep me"


def test_force_replaces_a_foreign_folder_but_never_the_current_one(tmp_path, monkeypatch):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "x").write_text("x")
    export.write_result_dir(out, NEW, force=True)
    assert _content(out) == "new"
    monkeypatch.chdir(out)
    for p in (".", "", str(out), str(tmp_path)):
        with pytest.raises(InputError):
            folders.check_target(p, force=True)
    assert _content(out) == "new"


def test_an_empty_folder_and_a_camless_result_are_replaced(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    export.write_result_dir(out, OLD, problem="p1", kind="simulate")
    assert _content(out) == "old"
    marker = folders.read_marker(out)
    assert marker["tool"] == "camless" and marker["problem"] == "p1"
    assert marker["kind"] == "simulate" and "version" in marker
    export.write_result_dir(out, NEW)
    assert _content(out) == "new" and _siblings(out) == []


@pytest.mark.parametrize("marker", ['{"tool": "other"}', "not json", "[1]"])
def test_a_marker_of_another_tool_or_not_json_is_not_ours(tmp_path, marker):
    out = tmp_path / "r"
    out.mkdir()
    (out / folders.MARKER).write_text(marker)
    with pytest.raises(InputError, match="not a camless result"):
        folders.check_target(out)


@pytest.mark.parametrize(
    "name, data",
    [
        ("summary.json", {"camless_version": "0.1", "parameters": {}, "parameter_units": {}}),
        ("record.json", {"fingerprint": "ab", "run_id": "cd", "status": "valid"}),
        ("manifest.json", {"fingerprint": "ab", "speeds": [], "options": {}}),
    ],
)
def test_a_result_written_before_the_marker_is_replaced(tmp_path, name, data):
    out = tmp_path / "r"
    out.mkdir()
    (out / name).write_text(json.dumps(data))
    (out / "current.csv").write_text("t_s,current_A\n")
    export.write_result_dir(out, NEW)
    assert _content(out) == "new"
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / name).write_text(json.dumps({"camless_version": "0.1"}))  # not all keys
    with pytest.raises(InputError, match="not a camless result"):
        folders.check_target(tmp_path / "s")


def test_a_symlinked_marker_is_not_ours(tmp_path):
    good = tmp_path / "good"
    export.write_result_dir(good, OLD)
    out = tmp_path / "r"
    out.mkdir()
    (out / folders.MARKER).symlink_to(good / folders.MARKER)
    with pytest.raises(InputError, match="not a camless result"):
        folders.check_target(out)


def test_files_and_impossible_places_are_refused(tmp_path):
    (tmp_path / "f").write_text("keep")
    cases = {
        tmp_path / "f": "not a folder",
        tmp_path / "f" / "sub": "is a file",
        Path("/proc/camless-test-out"): "nothing can be written",
        tmp_path / ("n" * 240): "has 240 bytes; at most 215",
        tmp_path / ("n" * 300) / "3000rpm": "has 300 bytes; at most 255",
    }
    for path, msg in cases.items():
        with pytest.raises(InputError, match=msg) as err:
            folders.check_target(path)
        assert err.value.exit_code == 2
        with pytest.raises(InputError, match=msg):
            export.write_result_dir(path, NEW)
    assert (tmp_path / "f").read_text() == "keep"
    with pytest.raises(InputError, match="empty path"):
        folders.check_target("")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # no probe left


def test_a_symlink_loop_is_refused(tmp_path):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    with pytest.raises(InputError, match="resolved"):
        folders.check_target(tmp_path / "a")


def test_a_symlinked_target_keeps_the_link_and_replaces_what_it_points_to(tmp_path):
    real = tmp_path / "store" / "run"
    export.write_result_dir(real, OLD)
    link = tmp_path / "latest"
    link.symlink_to(real)
    export.write_result_dir(link, NEW)
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert _content(real) == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest", "store"]
    assert _siblings(real) == []  # no stray .old-* beside the real folder


# --- atomic replace under faults ---------------------------------------------------------------
@pytest.fixture(params=["exchange", "two renames"])
def swap_mode(request, monkeypatch):
    if request.param == "two renames":
        monkeypatch.setattr(folders, "_RENAMEAT2", None)
    elif folders._RENAMEAT2 is None:
        pytest.skip("renameat2 is not available here")
    return request.param


# the steps of a swap over an existing result, by kind of swap
STEPS = {
    "exchange": ("tmp written", "locked", "exchanged", "old removed"),
    "two renames": ("tmp written", "locked", "old moved aside", "new moved in", "old removed"),
}


@pytest.mark.parametrize("point", folders.FAULT_POINTS)
def test_a_fault_at_any_step_leaves_the_old_or_the_new_result(
    tmp_path, monkeypatch, swap_mode, point
):
    out = tmp_path / "r"
    export.write_result_dir(out, OLD)

    def fault(p):
        if p == point:
            raise RuntimeError(f"fault at {p}")

    monkeypatch.setattr(folders, "_FAULT", fault)
    if point in STEPS[swap_mode]:
        with pytest.raises(RuntimeError, match="fault at"):
            export.write_result_dir(out, NEW)
    else:
        export.write_result_dir(out, NEW)
    assert _content(out) in ("old", "new")
    assert _siblings(out) == []  # the writer cleaned up after itself
    monkeypatch.setattr(folders, "_FAULT", None)
    export.write_result_dir(out, NEW)
    assert _content(out) == "new" and _siblings(out) == []


_KILLER = """
import os, sys
from camless.io import folders
if sys.argv[3] == "two renames":
    folders._RENAMEAT2 = None
folders._FAULT = lambda p: os._exit(9) if p == sys.argv[2] else None
folders.write_result_dir(sys.argv[1], {"a.txt": "new", "b.txt": "new"})
"""


@pytest.mark.parametrize("point", folders.FAULT_POINTS)
def test_a_kill_at_any_step_is_recovered_by_the_next_write(tmp_path, swap_mode, point):
    out = tmp_path / "r"
    if point != "renamed":
        export.write_result_dir(out, OLD)
    env = dict(os.environ, PYTHONPATH=str(SRC))
    proc = subprocess.run(
        [sys.executable, "-c", _FOLDERS_ONLY + _KILLER, str(out), point, swap_mode],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode in (0, 9), proc.stderr
    state = _content(out)
    if point == "old moved aside" and proc.returncode == 9:
        assert state is None  # between the two renames: only recovery can tell
        folders.recover(out)
        assert _content(out) == "old"
    else:
        assert state in (("new",) if point == "renamed" else ("old", "new"))
    export.write_result_dir(out, NEW)  # the next write cleans what the dead writer left
    assert _content(out) == "new" and _siblings(out) == []


_HALF_WRITER = """
import os, sys
from camless.io import folders
def die(path):
    path.write_text("half")
    os._exit(9)
folders.write_result_dir(sys.argv[1], {"a.txt": "new", "b.txt": die})
"""


def test_a_half_written_temporary_folder_of_a_killed_writer_is_deleted(tmp_path):
    out = tmp_path / "r"
    export.write_result_dir(out, OLD)
    env = dict(os.environ, PYTHONPATH=str(SRC))
    proc = subprocess.run(
        [sys.executable, "-c", _FOLDERS_ONLY + _HALF_WRITER, str(out)],
        env=env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 9 and _content(out) == "old"
    assert [n for n in _siblings(out) if ".tmp-" in n]  # the half folder of the dead writer
    export.write_result_dir(out, NEW)
    assert _content(out) == "new" and _siblings(out) == []


def test_a_stale_old_folder_whose_target_is_missing_is_renamed_back(tmp_path, monkeypatch):
    monkeypatch.setattr(folders, "_RENAMEAT2", None)
    out = tmp_path / "r"
    export.write_result_dir(out, OLD)
    env = dict(os.environ, PYTHONPATH=str(SRC))
    subprocess.run(
        [sys.executable, "-c", _FOLDERS_ONLY + _KILLER, str(out), "old moved aside", "two renames"],
        env=env,
        timeout=120,
        check=False,
    )
    assert not out.exists() and any(".old-" in n for n in _siblings(out))
    folders.check_target(out)  # a missing target is fine
    export.write_result_dir(out, NEW)
    assert _content(out) == "new" and _siblings(out) == []


def test_leftovers_of_a_live_process_are_not_touched(tmp_path):
    out = tmp_path / "r"
    export.write_result_dir(out, OLD)
    live = tmp_path / f".r.tmp-{folders._HOST}-{os.getppid()}-0123abcd"
    live.mkdir()
    other_host = tmp_path / ".r.tmp-00000000-1-0123abcd"
    other_host.mkdir()
    export.write_result_dir(out, NEW)
    assert live.is_dir() and other_host.is_dir()


# --- the lock ----------------------------------------------------------------------------------
def test_a_second_writer_during_the_swap_is_refused_after_its_wait(tmp_path, monkeypatch):
    out = tmp_path / "r"
    export.write_result_dir(out, OLD)
    monkeypatch.setattr(folders, "LOCK_WAIT_S", 0.2)
    seen = []

    def second_writer(point):
        if point == "locked" and not seen:
            with pytest.raises(InputError, match=rf"another camless process \(pid {os.getpid()}\)"):
                export.write_result_dir(out, {"a.txt": "2nd", "b.txt": "2nd"})
            seen.append(point)

    monkeypatch.setattr(folders, "_FAULT", second_writer)
    export.write_result_dir(out, NEW)
    assert seen and _content(out) == "new" and _siblings(out) == []


def test_a_second_writer_waits_for_the_first(tmp_path, monkeypatch):
    out = tmp_path / "r"
    export.write_result_dir(out, OLD)
    errors, threads = [], []

    def run_second():
        try:
            export.write_result_dir(out, {"a.txt": "2nd", "b.txt": "2nd"})
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    def start_second(point):
        if point == "locked" and not threads:
            threads.append(threading.Thread(target=run_second))
            threads[0].start()

    monkeypatch.setattr(folders, "_FAULT", start_second)
    export.write_result_dir(out, NEW)
    threads[0].join(timeout=60)
    assert not errors and _content(out) == "2nd" and _siblings(out) == []


# --- modes ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("umask, fmode, dmode", [(0o022, 0o644, 0o755), (0o027, 0o640, 0o750)])
def test_files_and_folders_follow_the_umask(tmp_path, umask, fmode, dmode):
    old = os.umask(umask)
    try:
        out = tmp_path / "r"
        export.write_result_dir(
            out, {"a.txt": "x", "b.bin": b"y", "c.png": lambda p: p.write_bytes(b"z")}
        )
        export.write_result_dir(out, {"a.txt": "x"})
        sweep = folders.make_result_dir(tmp_path / "s", problem="p", kind="sweep")
        export.write_file_atomic(sweep / "manifest.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == dmode
    assert stat.S_IMODE(sweep.stat().st_mode) == dmode
    for f in (out / "a.txt", out / folders.MARKER, sweep / "manifest.json", sweep / folders.MARKER):
        assert stat.S_IMODE(f.stat().st_mode) == fmode, f


def test_make_result_dir_claims_once_and_refuses_a_foreign_folder(tmp_path):
    s = folders.make_result_dir(tmp_path / "sweep", problem="p", kind="sweep")
    (s / "3000rpm").mkdir()
    assert folders.make_result_dir(s, problem="p", kind="sweep") == s  # resume: its own
    assert folders.read_marker(s)["kind"] == "sweep"
    foreign = tmp_path / "f"
    foreign.mkdir()
    (foreign / "x").write_text("x")
    with pytest.raises(InputError, match="not a camless result"):
        folders.make_result_dir(foreign, problem="p", kind="sweep")
    assert [p.name for p in foreign.iterdir()] == ["x"]


# --- CSV tables ----------------------------------------------------------------------------------
def test_numeric_tables_round_trip_exactly(tmp_path):
    rng = np.random.default_rng(3)
    vals = np.concatenate(
        [
            rng.normal(size=(50, 3)) * 10.0 ** rng.integers(-300, 300, (50, 3)),
            [[5e-324, -0.0, 1e308], [math.inf, -math.inf, math.nan], [0.1, 1 / 3, 3000.0]],
        ]
    )
    p = tmp_path / "t.csv"
    p.write_text(array_table(["x_m", "y_s", "z_Pa"], vals))
    header, back = read_table(p)
    assert header == ["x_m", "y_s", "z_Pa"]
    assert np.array_equal(back, vals, equal_nan=True)
    assert np.array_equal(np.signbit(back[~np.isnan(back)]), np.signbit(vals[~np.isnan(vals)]))


def test_current_csv_reads_back_exactly(tmp_path):
    t = np.linspace(-2e-3, 9e-3, 1101)
    table = CurrentTable(t, 0.03 * np.sin(t * 997.0))
    p = tmp_path / "current.csv"
    p.write_text(export.current_csv(table, 3000.0))
    back = read_current_csv(p, 0.03)
    assert np.array_equal(back.t, table.t) and np.array_equal(back.i, table.i)


def test_the_ecu_map_uses_the_one_convention(tmp_path):
    crank = np.array([-84.0, 0.5, 1.0 / 3.0])
    vals = np.array([[0.1, 1e-17], [0.2, -0.03], [1 / 7, 2 / 7]])
    text = ecu.map_csv(crank, [1000.0, 1500.0], vals)
    assert text == array_table(
        ["crank_deg", "current_A_1000rpm", "current_A_1500rpm"], np.column_stack([crank, vals])
    )
    (tmp_path / "m.csv").write_text(text)
    c, r, v = ecu.read_map_csv(tmp_path / "m.csv")
    assert np.array_equal(c, crank) and r == [1000.0, 1500.0] and np.array_equal(v, vals)


def test_cells_of_every_kind(tmp_path):
    assert [
        cell(v)
        for v in (None, True, np.bool_(False), 3, np.int64(-2), 2.5, math.nan, -math.inf, "a")
    ] == ["", "true", "false", "3", "-2", "2.5", "", "-inf", "a"]
    text = csv_table(["rpm", "message"], [[3000, 'bad, "quoted"\nsecond line']])
    assert list(csv.reader(io.StringIO(text, newline=""))) == [
        ["rpm", "message"],
        ["3000", 'bad, "quoted"\nsecond line'],
    ]
    with pytest.raises(ValueError, match="row 1 has 1 cells"):
        csv_table(["a", "b"], [[1]])


def test_read_table_refuses_a_short_row_or_text(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("a,b\n1,2\n3\n")
    with pytest.raises(InputError, match="line 3 has 1 fields"):
        read_table(p)
    p.write_text("a,b\n1,x\n")
    with pytest.raises(InputError, match="line 2"):
        read_table(p)
    with pytest.raises(InputError, match="not found"):
        read_table(tmp_path / "missing.csv")
    assert json.loads(folders.marker_json("p", "k"))["kind"] == "k"


def test_a_planted_lock_link_truncates_nothing(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "r"
    (tmp_path / ".r.lock").symlink_to(victim)
    with pytest.raises(InputError, match="cannot write"):
        export.write_result_dir(out, NEW)
    assert victim.read_text() == "precious" and not out.exists()


def test_a_fifo_or_a_link_to_a_device_is_not_a_folder(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "null").symlink_to("/dev/null")
    for name in ("fifo", "null"):
        with pytest.raises(InputError, match="not a folder"):
            export.write_result_dir(tmp_path / name, NEW)
    assert stat.S_ISFIFO((tmp_path / "fifo").stat().st_mode)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a 0555 folder")
def test_a_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    with pytest.raises(InputError, match="nothing can be written"):
        folders.check_target(ro / "run")


def test_a_dangling_link_is_written_where_it_points(tmp_path):
    link = tmp_path / "latest"
    link.symlink_to(tmp_path / "store" / "run")
    export.write_result_dir(link, NEW)
    assert link.is_symlink() and _content(tmp_path / "store" / "run") == "new"


def test_write_file_atomic_deletes_the_temporary_file_of_a_dead_writer(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead = tmp_path / f".m.json.tmp-{folders._HOST}-{int(proc.stdout)}-0123abcd"
    dead.write_text("half")
    old = os.umask(0o022)
    try:
        export.write_file_atomic(tmp_path / "m.json", "{}")
    finally:
        os.umask(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]
    assert stat.S_IMODE((tmp_path / "m.json").stat().st_mode) == 0o644


_REPEAT_WRITER = """
import sys
from camless.io import folders
for k in range(int(sys.argv[3])):
    folders.write_result_dir(sys.argv[1], {"a.txt": sys.argv[2], "b.txt": sys.argv[2]})
"""


def test_two_processes_writing_one_folder_leave_one_complete_result(tmp_path):
    out = tmp_path / "r"
    env = dict(os.environ, PYTHONPATH=str(SRC))
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _FOLDERS_ONLY + _REPEAT_WRITER, str(out), who, "100"],
            env=env,
            stderr=subprocess.PIPE,
            text=True,
        )
        for who in ("old", "new")
    ]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    assert _content(out) in ("old", "new") and _siblings(out) == []
