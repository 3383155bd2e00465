"""The sweep folder: camless.campaigns.sweep's store of per-speed results, verified on resume.

Layout of a sweep folder (every folder and file written atomically, by the process that finished
the speed: the chain's, or its background process):

* ``<rpm>rpm/`` for a valid optimum: the files of ``camless optimise``, ``record.json`` (the
  sweep's row of figures, the status, the schema and a fingerprint of the problem and the
  options) and ``warm.npz`` (the NLP solution as data, camless.optimisation.seed, so that a
  resumed chain warm-starts its next speed exactly as the uninterrupted one did);
* ``<rpm>rpm.failed/`` otherwise: ``record.json`` with the error, plus the result files if the
  optimum converged but failed validation;
* ``manifest.json``: every speed's status and the SHA-256 of each file of its folder, rewritten
  by the sweep's process as speeds finish; ``sweep.csv``, ``sweep.png``, ``ecu_map.csv`` and
  ``ecu_map.dcm`` once the sweep ends;
* with ``--robust``: in each valid speed's folder ``robust_current.csv`` (the robust optimum's
  table) and ``robust.json`` (its design, camless.robustness.design.summary), and
  ``ecu_map_robust.csv`` / ``ecu_map_robust.dcm``: the map of the speeds whose robust optimum
  passes.

A stored speed is re-used on resume only if it verifies (:meth:`FolderStore.load`): its files
are those the manifest lists, byte for byte; its record has this schema and fingerprint and
agrees with its summary.json; its current.csv reads back within the problem's current and slew
limits and spans the window; its warm start is data of this schema for that operating point.
The ECU map takes a table only if its file still has the hash the manifest holds.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from camless.campaigns.map_sets import MapAxis
from camless.campaigns.outcome import NOT_RUN, VALID
from camless.campaigns.sweep import ROBUST_COLUMNS, Outcome, Stored, SweepResult
from camless.errors import InputError
from camless.io import ecu, plots, report
from camless.io import results as export
from camless.io.folders import make_result_dir
from camless.io.tables import csv_table
from camless.optimisation import seed
from camless.physics.timing import cam_time_area, ceiling_time_area, max_piston_speed, window_time
from camless.problem.parameters import Problem
from camless.robustness.design import summary as robust_summary
from camless.simulation.current import check_slew, read_command, read_current_csv
from camless.simulation.energy import ENERGY_COLUMNS

RECORD = "record.json"
WARM = "warm.npz"
MANIFEST = "manifest.json"
CURRENT = "current.csv"
SUMMARY = "summary.json"
ROBUST_CURRENT = "robust_current.csv"  # sweep --robust: the speed's robust table
ROBUST_JSON = "robust.json"  # sweep --robust: the speed's robust design
RECORD_SCHEMA = 1
MAX_STORED_BYTES = 64 * 2**20  # a stored file larger than this is not a sweep's
# figures a valid record shares with its summary.json, compared to this relative tolerance
SHARED_FIGURES = (
    "window_s",
    "ta_ratio",
    "ta_ratio_nlp",
    "ta_ceiling_ratio",
    "seat_velocity_mps",
    "buffer_velocity_mps",
    "min_pressure_Pa",
    "max_lift_m",
    "ta_ratio_step",
)
FIGURE_RTOL = 1e-12

COLUMNS = (
    "rpm",
    "p_0_Pa",
    "window_s",
    "ta_ratio",
    "ta_ratio_nlp",
    "ta_ceiling_ratio",
    "ta_ratio_step",
    "seat_velocity_mps",
    "buffer_velocity_mps",
    "step_seat_velocity_mps",
    "step_buffer_velocity_mps",
    "min_pressure_Pa",
    "max_lift_m",
    *ENERGY_COLUMNS,
    "E_supply_step_J",
    "robust_soft_rate",
    "robust_soft_low",
    "robust_soft_high",
    "robust_samples",
    "cl_seat_velocity_mps",
    "cl_buffer_velocity_mps",
    "cl_ta_ratio",
    "cl_feedback_peak_A",
    "cl_soft_rate",
    "cl_soft_low",
    "cl_soft_high",
    "iterations",
    "solve_s",
    "retime_s",
    "wall_s",
    "warm_started",
    "cold_retry",
    "reused",
    "valid",
    "status",
    "message",
)


class NotVerified(Exception):
    """A stored speed that does not verify; the message names the file and the reason."""


def speed_dir(out: Path, rpm: float, failed: bool = False) -> Path:
    """The folder of one speed: ``<rpm>rpm`` (valid optimum) or ``<rpm>rpm.failed``."""
    return Path(out) / (f"{rpm:g}rpm" + (".failed" if failed else ""))


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def folder_hashes(folder: Path) -> dict[str, str]:
    """SHA-256 of every file of a speed's folder."""
    return {p.name: sha256(p.read_bytes()) for p in sorted(Path(folder).iterdir()) if p.is_file()}


def fingerprint(
    prob: Problem,
    intervals: int | None,
    sample: float,
    robustness: dict | None = None,
    closed_loop: bool = False,
    robust: dict | None = None,
) -> str:
    """Hash of everything but the speed that a speed's optimum, its robustness block and its
    controller depend on (resume check): parameters, options, the robustness samples and seed,
    the declared spread and, with a controller, the [sensor] and [controller] settings."""
    par = dict(prob.resolved())
    par.pop("rpm", None)
    spread = None if prob.uncertainty is None else repr(prob.uncertainty)
    data = dict(
        problem=prob.name,
        parameters=par,
        ocp=prob.ocp,
        intervals=intervals,
        sample=sample,
        version=export._version(),
        robustness=robustness,
        spread=spread,
    )
    if closed_loop:
        data["closed_loop"] = dict(sensor=repr(prob.sensor), controller=repr(prob.controller))
    if robust is not None:
        data["robust"] = robust
    text = json.dumps(export.json_safe(data), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _json_text(data) -> str:
    return json.dumps(export.json_safe(data), indent=2, allow_nan=False) + "\n"


def read_record(folder: Path) -> dict | None:
    """A speed folder's record, or None if it has none that reads as a JSON object."""
    try:
        rec = json.loads((Path(folder) / RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


class FolderStore:
    """camless.campaigns.sweep.SpeedStore over a sweep folder (see the module docstring).

    Picklable: worker processes and dask workers write their speeds' folders themselves (with
    a remote scheduler the folder must be on a file system the workers share).
    """

    def __init__(self, out: str | Path, force: bool = False):
        self.out = Path(out)
        self.force = force
        self.prob: Problem | None = None
        self.fp: str | None = None
        self.rpms: list[float] = []
        self.options: dict = {}
        self.stored: dict[float, dict] = {}  # resume: manifest entries of an earlier run
        self._hashes: dict[float, dict[str, str]] = {}  # this run's: rpm -> file -> SHA-256

    # --- the SpeedStore protocol ---------------------------------------------------------
    def begin(
        self,
        prob: Problem,
        rpms: Sequence[float],
        intervals: int | None,
        sample: float,
        options: dict,
        resume: bool,
    ) -> None:
        make_result_dir(self.out, problem=prob.name, kind="sweep", force=self.force)
        self.prob, self.rpms, self.options = prob, list(rpms), dict(options)
        self.fp = fingerprint(
            prob,
            intervals,
            sample,
            self.options.get("robustness"),
            bool(self.options.get("closed_loop")),
            self.options.get("robust"),
        )
        self.stored = self._stored_entries() if resume else {}

    def load(self, rpm: float) -> Stored:
        folder = speed_dir(self.out, rpm)
        if not folder.is_dir():
            return Stored()
        try:
            rec, warm = self._verified(rpm, folder)
        except NotVerified as why:
            return Stored(rejected=str(why))
        return Stored(record=rec, seed=warm)

    def save(self, outcome: Outcome) -> dict:
        rec = dict(outcome.record, schema=RECORD_SCHEMA, fingerprint=self.fp)
        files: dict = {}
        opt = outcome.optimum
        if outcome.closed is not None:
            files.update(report.closed_loop_files(opt, outcome.closed, report.optimum_title(opt)))
        elif opt is not None:
            files.update(report.optimum_files(outcome.prob, opt, report.optimum_title(opt)))
        if outcome.robust is not None:
            rob = outcome.robust
            files[ROBUST_CURRENT] = export.current_csv(rob.optimum.table, outcome.rpm)
            files[ROBUST_JSON] = _json_text(robust_summary(rob))
        files[RECORD] = _json_text(rec)
        if rec["valid"]:
            files[WARM] = seed.dumps(opt.seed)
        export.write_result_dir(
            speed_dir(self.out, outcome.rpm, failed=not rec["valid"]),
            files,
            problem=outcome.prob.name,
            kind="sweep speed",
        )
        stale = speed_dir(self.out, outcome.rpm, failed=True)
        if rec["valid"] and stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
        return rec

    def prepare(self) -> None:
        plots.prepare(self.prob)

    def finished(self, rpm: float, run_id: str) -> dict | None:
        for failed in (False, True):
            rec = read_record(speed_dir(self.out, rpm, failed))
            if rec and rec.get("run_id") == run_id:
                return rec
        return None

    def note_manifest(self, records: dict[float, dict], complete: bool) -> None:
        speeds = [self._entry(r, records.get(r)) for r in self.rpms]
        data = dict(
            problem=self.prob.name,
            problem_file=self.prob.path,
            p_0_Pa=self.prob.scenario.p_0,
            fingerprint=self.fp,
            complete=complete,
            options=self.options,
            speeds=speeds,
        )
        export.write_file_atomic(self.out / MANIFEST, _json_text(data))

    def write_outputs(self, res: SweepResult, map_step_deg: float) -> None:
        export.write_file_atomic(self.out / "sweep.csv", sweep_csv(res))
        self.build_map(res, map_step_deg)
        if res.map_values is not None:
            export.write_file_atomic(
                self.out / "ecu_map.csv", ecu.map_csv(res.crank_deg, res.map_rpms, res.map_values)
            )
            export.write_file_atomic(self.out / "ecu_map.dcm", _map_dcm(res))
        if self.options.get("robust") is not None:
            self._robust_map(res)
        tmp = self.out / ".sweep.png.tmp.png"
        plot_sweep(tmp, res)
        tmp.replace(self.out / "sweep.png")

    # --- manifest ------------------------------------------------------------------------
    def _entry(self, rpm: float, rec: dict | None) -> dict:
        if rec is None:  # not done in this run: what an earlier run left, if resumed
            return self.stored.get(rpm, dict(rpm=rpm, status="pending", folder=None))
        folder = speed_dir(self.out, rpm, not rec["valid"])
        if rpm not in self._hashes:
            self._hashes[rpm] = (
                self.stored[rpm]["files"] if rec.get("reused") else folder_hashes(folder)
            )
        return dict(
            rpm=rpm,
            status=rec["status"],
            exit_code=rec["exit_code"],
            folder=folder.name,
            reused=rec.get("reused", False),
            message=rec.get("message"),
            resume_note=rec.get("resume_note"),
            files=self._hashes[rpm],
        )

    def _stored_entries(self) -> dict[float, dict]:
        """The manifest's entries of valid speeds with file hashes (an earlier run's)."""
        try:
            data = json.loads((self.out / MANIFEST).read_text(encoding="utf-8"))
            speeds = data["speeds"] if isinstance(data, dict) else []
            return {
                float(s["rpm"]): s
                for s in speeds
                if isinstance(s, dict)
                and s.get("status") == VALID
                and isinstance(s.get("files"), dict)
            }
        except (OSError, ValueError, KeyError, TypeError):
            return {}

    # --- verification --------------------------------------------------------------------
    def _verified(self, rpm: float, folder: Path) -> tuple[dict, seed.OcpResult]:
        """The record and warm start of a stored valid speed, or NotVerified(why)."""
        data = self._check_files(rpm, folder)
        rec = _check_record(data[RECORD], self.fp, rpm)
        _check_summary(rec, data[SUMMARY])
        prob = self.prob.with_operating_point(rpm=rpm)
        _check_table(folder / CURRENT, prob)
        try:
            warm = seed.loads(data[WARM], prob)
        except seed.SeedError as exc:
            raise NotVerified(f"{WARM}: {exc}") from None
        return rec, warm

    def _check_files(self, rpm: float, folder: Path) -> dict[str, bytes]:
        """Every file the manifest lists, read, with the hash listed (NotVerified otherwise)."""
        listed = (self.stored.get(rpm) or {}).get("files")
        if not listed:
            raise NotVerified(f"no file hashes in {MANIFEST}")
        data = {}
        for name in sorted(set(listed) | {RECORD, CURRENT, SUMMARY, WARM}):
            path = folder / name
            if name not in listed:
                raise NotVerified(f"{name} not in {MANIFEST}")
            if not path.is_file():
                raise NotVerified(f"{name} missing")
            if path.stat().st_size > MAX_STORED_BYTES:
                raise NotVerified(f"{name} too large")
            data[name] = path.read_bytes()
            if sha256(data[name]) != listed[name]:
                raise NotVerified(f"{name} hash")
        return data

    def _robust_map(self, res: SweepResult) -> None:
        """ecu_map_robust.csv / .dcm on the nominal map's crank grid (build_map's): the robust
        tables of the speeds whose robust optimum passes (none passing: no map, and an earlier
        one removed)."""
        tables = self._tables(res, ROBUST_CURRENT, "robust_passes")
        for name in ("ecu_map_robust.csv", "ecu_map_robust.dcm"):
            (self.out / name).unlink(missing_ok=True)
        if not tables:
            return
        grid = res.crank_deg
        values, rpms = ecu.current_map(tables, grid), sorted(tables)
        export.write_file_atomic(self.out / "ecu_map_robust.csv", ecu.map_csv(grid, rpms, values))
        text = _map_dcm(res, grid, rpms, values, ROBUST_MAP_NOTE)
        export.write_file_atomic(self.out / "ecu_map_robust.dcm", text)

    def _tables(self, res: SweepResult, name: str, flag: str) -> dict:
        """The current tables ``name`` of the speeds whose record has ``flag`` true, each only
        if its file still has the hash the manifest holds."""
        tables = {}
        for r in res.rpms:
            rec = res.records.get(r)
            path = speed_dir(self.out, r) / name
            expected = self._hashes.get(r, {}).get(name)
            if rec and rec.get(flag) and path.is_file() and expected == sha256(path.read_bytes()):
                tables[r] = read_current_csv(path, res.prob.drive["i_max"])
        return tables

    def build_map(self, res: SweepResult, step_deg: float = 1.0) -> None:
        """Fill res.crank_deg / map_rpms / map_values from the valid speeds' current tables
        (a table whose file no longer has its manifest hash is left out)."""
        sc = res.prob.scenario
        res.crank_deg = ecu.crank_grid(sc.window_deg, sc.t_pre, sc.t_post, res.rpms, step_deg)
        tables = self._tables(res, CURRENT, "valid")
        res.map_rpms = sorted(tables)
        res.map_values = ecu.current_map(tables, res.crank_deg) if tables else None


def _check_record(raw: bytes, fp: str | None, rpm: float) -> dict:
    try:
        rec = json.loads(raw.decode("utf-8"))
    except ValueError:
        raise NotVerified(f"{RECORD} is not JSON") from None
    if not isinstance(rec, dict):
        raise NotVerified(f"{RECORD} is not a record")
    if rec.get("schema") != RECORD_SCHEMA:
        raise NotVerified(f"{RECORD} schema {rec.get('schema')!r}, not {RECORD_SCHEMA}")
    if rec.get("fingerprint") != fp:
        raise NotVerified(f"{RECORD} fingerprint: another problem, option or version")
    if rec.get("rpm") != rpm or rec.get("status") != VALID or rec.get("valid") is not True:
        raise NotVerified(f"{RECORD} is not the valid record of {rpm:g} rpm")
    return rec


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is b
    if (
        isinstance(a, bool)
        or isinstance(b, bool)
        or not isinstance(a, (int, float))
        or not isinstance(b, (int, float))
    ):
        return False
    return math.isclose(a, b, rel_tol=FIGURE_RTOL, abs_tol=0.0)


def _check_summary(rec: dict, raw: bytes) -> None:
    try:
        summ = json.loads(raw.decode("utf-8"))
    except ValueError:
        raise NotVerified(f"{SUMMARY} is not JSON") from None
    if not isinstance(summ, dict) or summ.get("valid") is not True:
        raise NotVerified(f"{SUMMARY} is not a valid optimum's summary")
    for key in SHARED_FIGURES:
        if not _same(rec.get(key), summ.get(key)):
            raise NotVerified(f"{RECORD} disagrees with {SUMMARY} ({key})")
    if rec.get("robustness") != summ.get("robustness"):
        raise NotVerified(f"{RECORD} disagrees with {SUMMARY} (robustness)")


def _check_table(path: Path, prob: Problem) -> None:
    """The current table reads back within the problem's limits (NotVerified otherwise)."""
    try:
        check_slew(read_command(path, prob), prob.drive["di_dt_max"], str(path))
    except InputError as exc:
        raise NotVerified(f"{CURRENT}: {exc.what}") from None


# ---------------------------------------------------------------------------------------------
# aggregate outputs
def sweep_csv(res: SweepResult) -> str:
    """sweep.csv: one row per speed (io.tables' convention; a message's first line only), with
    ROBUST_COLUMNS in a robust sweep."""
    robust = any("robust_status" in (rec or {}) for rec in res.records.values())
    cols = COLUMNS + (ROBUST_COLUMNS if robust else ())
    rows = []
    for r in res.rpms:
        rec = res.records.get(r, dict(rpm=r, status=NOT_RUN, valid=False))
        if rec.get("window_s") is None:
            rec = dict(rec, window_s=window_time(res.prob.scenario.window_deg, r))
        rows.append([_first_line(rec.get(c)) for c in cols])
    return csv_table(cols, rows)


def _first_line(value):
    return str(value).splitlines()[0] if isinstance(value, str) and value else value


NOMINAL_MAP_NOTE = (
    "each column: the validated optimum's current table of that speed, sampled; "
    "linear interpolation",
    "speeds without a valid optimum (not in the map): ",
)
ROBUST_MAP_NOTE = (
    "each column: the robust optimum's current table of that speed (it passes its design: "
    "every design scenario soft, the target rate of fresh drives soft), sampled; linear "
    "interpolation",
    "speeds without a passing robust optimum (not in the map): ",
)


def _map_dcm(res: SweepResult, grid=None, rpms=None, values=None, note=NOMINAL_MAP_NOTE) -> str:
    """The DCM of the sweep's map (default: the nominal one, res.map_*) with its comment."""
    grid = res.crank_deg if grid is None else grid
    rpms = res.map_rpms if rpms is None else rpms
    values = res.map_values if values is None else values
    sc = res.prob.scenario
    missing = [r for r in res.rpms if r not in rpms]
    comment = [
        f"camless ECU map: {res.prob.name} ({res.prob.path}), p_0 = {sc.p_0 / 1e6:g} MPa abs",
        "X: engine speed [rpm]; Y: crank angle after lift-off [deg] (0 = lift-off, "
        f"{sc.window_deg:g} = seating); W: coil current [A]",
        note[0],
    ]
    if missing:
        comment.append(note[1] + ", ".join(f"{r:g}" for r in missing))
    return ecu.map_dcm(res.prob.name, grid, rpms, values, sc.p_0, comment)


def _col(res: SweepResult, key: str, only_valid: bool = True) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for r in res.rpms:
        rec = res.records.get(r)
        if rec is None or (only_valid and not rec.get("valid")) or rec.get(key) is None:
            continue
        xs.append(r)
        ys.append(float(rec[key]))
    return np.array(xs), np.array(ys)


def plot_sweep(path: str | Path, res: SweepResult, dpi: int = 110) -> Path:
    """TA/TA_cam and impact velocities over speed, optimum against the step command."""
    prob, sc, d = res.prob, res.prob.scenario, res.prob.drive
    fig = Figure(figsize=(9, 8), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    fig.suptitle(
        f"{prob.name}: speed sweep at p_0 = {sc.p_0 / 1e6:g} MPa ({sc.window_deg:g} deg window)"
    )
    n = np.linspace(min(res.rpms), max(res.rpms), 200)
    v_max = max_piston_speed(d, sc.p_0)
    windows = [window_time(sc.window_deg, x) for x in n]
    ceil = [
        ceiling_time_area(T, d["y_max"], d["d_v"], v_max, d["A_port"])
        / cam_time_area(T, d["y_max"], d["d_v"], d["A_port"])
        for T in windows
    ]
    ax1.plot(n, ceil, color="0.6", ls=":", label="flow-limited ceiling")
    x, y = _col(res, "ta_ratio")
    ax1.plot(x, y, "o-", color="tab:blue", lw=2, label="optimum, soft landing (exact simulation)")
    x, y = _col(res, "ta_ratio_nlp")
    ax1.plot(x, y, "+", color="tab:blue", ms=9, label="optimum, NLP")
    x, y = _col(res, "ta_ratio_step", only_valid=False)
    ax1.plot(x, y, "s--", color="tab:orange", label="step command (hard landings)")
    bad = [r for r in res.rpms if not (res.records.get(r) or {}).get("valid")]
    if bad:
        ax1.plot(
            bad,
            np.zeros(len(bad)) + 0.02,
            "x",
            color="tab:red",
            ms=10,
            mew=2,
            transform=ax1.get_xaxis_transform(),
            label="no valid optimum",
        )
    ax1.axhline(1.0, color="k", lw=0.8)
    ax1.set_ylabel("TA / TA_cam")
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize=8)
    for key, lab, st in (
        ("seat_velocity_mps", "optimum: seat", "o-"),
        ("buffer_velocity_mps", "optimum: buffer", "^-"),
    ):
        x, y = _col(res, key)
        ax2.plot(x, np.maximum(y, 1e-3), st, color="tab:blue", label=lab)
    for key, lab, st in (
        ("step_seat_velocity_mps", "step command: seat", "o--"),
        ("step_buffer_velocity_mps", "step command: buffer", "^--"),
    ):
        x, y = _col(res, key, only_valid=False)
        ax2.plot(x, np.maximum(y, 1e-3), st, color="tab:orange", label=lab)
    ax2.axhline(sc.v_seat_max, color="tab:blue", ls=":", lw=0.9, label="seat limit")
    ax2.axhline(sc.v_buffer_max, color="tab:green", ls=":", lw=0.9, label="buffer limit")
    ax2.set_yscale("log")
    ax2.set_ylabel("impact velocity [m/s] (0 shown at 1e-3)")
    ax2.set_xlabel("engine speed [rpm]")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=8, ncol=2)
    fig.savefig(Path(path), format="png")
    return Path(path)


# ---------------------------------------------------------------------------------------------
# map sets (over oil temperature, over supply pressure): one sweep folder per value, the maps as
# one DCM set
MAP_SET_DCM = "ecu_maps.dcm"


def map_set_store(out: str | Path, axis: MapAxis, value: float, force: bool = False) -> FolderStore:
    """The store of one value's sweep: ``<out>/<label>/`` (camless.campaigns.map_sets)."""
    return FolderStore(Path(out) / axis.label(value), force=force)


def write_map_set(
    out: str | Path, prob: Problem, axis: MapAxis, results: dict[float, SweepResult]
) -> Path:
    """``<out>/ecu_maps.dcm``: every value's map as one KENNFELD of one DCM file (name
    ``camless_<problem>_i_coil_<label>``), the set a calibration tool loads; values without a
    valid speed are left out (and named in the header)."""
    done = {v: r for v, r in sorted(results.items()) if r.map_values is not None}
    missing = [axis.text(v) for v in results if v not in done]
    context = f", {axis.context}" if axis.context else ""
    comment = [
        f"camless ECU maps over {axis.name}: {prob.name} ({prob.path}){context}",
        f"one KENNFELD per {axis.name} (name ends in its label); X: engine speed [rpm]; "
        "Y: crank angle after lift-off [deg]; W: coil current [A]",
        axis.between,
    ]
    if missing:
        comment.append(f"{axis.name} values without a valid speed (no map): " + ", ".join(missing))
    if not done:
        return Path(out)
    crank = next(iter(done.values())).crank_deg
    maps = [
        (axis.label(v), r.map_rpms, r.map_values, f"coil current at {axis.text(v)}{context}")
        for v, r in done.items()
    ]
    return export.write_file_atomic(
        Path(out) / MAP_SET_DCM, ecu.maps_dcm(prob.name, crank, maps, comment)
    )
