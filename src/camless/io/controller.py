"""The controller tables of a closed-loop result folder: write them, read them back, refuse bad ones.

A folder of ``camless optimise --closed-loop`` holds, besides the optimum's files:

* ``reference.csv``: the reference on the controller grid: ``t_s``, ``crank_deg``,
  ``current_A`` (the feedforward at the instant), every state (the trajectory.csv columns),
  ``contact`` (0 flight, 1 seat, 2 buffer) and, for a deadband with ``pressure_rms``,
  ``dlift_dp0_up_m_per_Pa`` and ``dlift_dp0_down_m_per_Pa`` (the lift's sensitivity to the
  supply pressure from a step up and a step down);
* ``gains.csv``: per instant the regulator's gains ``K_current_<x>`` and ``K_clock_<x>`` (x: the
  8 states and ``c``, the correction), the cost to go's ``H_cc``, ``H_cu``, ``H_uu`` (empty in
  the last row: no decision there), the Kalman gains ``L_<state>`` and ``L_y_lag<j>``;
* ``model.csv``: per interval the discrete model ``Phi_<row>_<col>``, ``G1_<row>``,
  ``G2_<row>``, ``Gd_<row>`` (what the observer predicts with);
* ``controller.dcm``: reference, gains and Kalman gains (and the lift's sensitivity to p_0,
  where the reference holds it) as DCM KENNFELDs for a calibration tool (X = the column's
  index, Y = time [us]);
* ``summary.json`` ``closed_loop``: the sensor and controller settings, the state scales, the
  delay, the nominal closed-loop figures and the closed-loop robustness block.

Every gain works in scaled coordinates (each state per ``scale``, the current per
``i_scale``): docs/control.md. :func:`read_controller` rebuilds the design from the folder and
refuses (InputError, exit 2) a folder whose tables are missing, short, not finite or do not
agree with each other or with its current.csv.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from camless.control.design import BUFFER, FLIGHT, SEAT, Design, Reference, gradient
from camless.errors import InputError
from camless.io.ecu import dcm_name, kennfelder_dcm
from camless.io.results import STATE_COLUMNS, json_safe
from camless.io.tables import array_table, column, read_table
from camless.physics.model import NX, STATE_NAMES
from camless.physics.timing import crank_angle
from camless.problem.feedback import Controller, Sensor
from camless.problem.parameters import Problem
from camless.simulation.current import read_current_csv

REFERENCE, GAINS, MODEL, DCM = "reference.csv", "gains.csv", "model.csv", "controller.dcm"
TABLES = (REFERENCE, GAINS, MODEL)
BLOCK = "closed_loop"  # the summary.json entry of a closed-loop folder
_REG = (*STATE_NAMES, "c")  # the regulator state: deviations and the correction
GRID_TOL = 1e-9  # relative tolerance of a time column against the controller grid
CURRENT_TOL = 1e-9  # A: reference current against the folder's current.csv
LIFT_DP = ("dlift_dp0_up_m_per_Pa", "dlift_dp0_down_m_per_Pa")  # reference.csv: per p_0


def gain_header(delay: int) -> list[str]:
    return (
        ["t_s"]
        + [f"K_current_{n}" for n in _REG]
        + [f"K_clock_{n}" for n in _REG]
        + ["H_cc", "H_cu", "H_uu"]
        + [f"L_{n}" for n in STATE_NAMES]
        + [f"L_y_lag{j + 1}" for j in range(delay)]
    )


def model_header() -> list[str]:
    phi = [f"Phi_{r}_{c}" for r in STATE_NAMES for c in STATE_NAMES]
    return ["t_s", *phi] + [f"{g}_{r}" for g in ("G1", "G2", "Gd") for r in STATE_NAMES]


def reference_csv(des: Design, rpm: float) -> str:
    r = des.ref
    cols = [r.t, crank_angle(r.t, rpm), r.current, *r.states.T, r.contact.astype(float)]
    header = ["t_s", "crank_deg", "current_A", *STATE_COLUMNS, "contact"]
    if r.lift_dp is not None:
        cols += list(r.lift_dp.T)
        header += LIFT_DP
    return array_table(header, np.column_stack(cols))


def gains_csv(des: Design) -> str:
    n = len(des.ref.t)
    pad = np.full((1, NX + 1), np.nan)
    K = [np.vstack([des.K[:, j, :], pad]) for j in (0, 1)]
    H = np.vstack([des.H[:, [0, 0, 1], [0, 1, 1]], np.full((1, 3), np.nan)])
    values = np.column_stack([des.ref.t, *K, H, des.L])
    assert values.shape == (n, len(gain_header(des.delay)))
    return array_table(gain_header(des.delay), values)


def model_csv(des: Design) -> str:
    m = len(des.Phi)
    values = np.column_stack([des.ref.t[:-1], des.Phi.reshape(m, -1), des.G1, des.G2, des.Gd])
    return array_table(model_header(), values)


def controller_dcm(des: Design, name: str) -> str:
    """The reference, the regulator's and the Kalman gains as DCM KENNFELDs (Y: time [us])."""
    t_us = des.ref.t * 1e6
    m = len(des.K)
    blocks = [
        (f"{name}_reference", np.arange(NX), t_us, des.ref.states, "SI", "reference states"),
        (f"{name}_K_current", np.arange(NX + 1), t_us[:m], des.K[:, 0, :], "-", "gain to c"),
        (f"{name}_K_clock", np.arange(NX + 1), t_us[:m], des.K[:, 1, :], "-", "gain to u"),
        (f"{name}_L", np.arange(NX + des.delay), t_us, des.L, "-", "Kalman gain"),
    ]
    if des.ref.lift_dp is not None:
        dp = des.ref.lift_dp
        blocks.append((f"{name}_dlift_dp0", np.arange(2), t_us, dp, "m/Pa", "lift per p_0"))
    return kennfelder_dcm(
        [(dcm_name(b[0]), b[1], b[2], b[3], ("index", "us", b[4]), b[5]) for b in blocks],
        comment=[
            f"camless closed-loop controller {name}: scaled gains (docs/control.md)",
            "X: " + ", ".join(_REG) + (f", y_lag1..{des.delay}" if des.delay else ""),
            *(["dlift_dp0 X: 0 a step of p_0 up, 1 down"] if des.ref.lift_dp is not None else []),
        ],
    )


def closed_loop_block(des: Design, nominal: dict, robustness: dict | None) -> dict:
    """The summary.json entry of a closed-loop folder (what read_controller needs and the
    figures of its nominal closed-loop run and Monte Carlo)."""
    return json_safe(
        dict(
            sensor=des.sensor,
            controller=des.controller,
            dt_s=des.dt,
            delay_samples=des.delay,
            scale=dict(zip(STATE_NAMES, des.scale.tolist())),
            i_scale_A=des.i_scale,
            y_max_m=des.y_max,
            design_wall_s=des.wall_s,
            nominal=nominal,
            robustness=robustness,
            tables=[*TABLES, DCM],
        )
    )


def controller_files(des: Design, name: str) -> dict[str, str]:
    rpm = des.prob.scenario.rpm
    return {
        REFERENCE: reference_csv(des, rpm),
        GAINS: gains_csv(des),
        MODEL: model_csv(des),
        DCM: controller_dcm(des, name),
    }


def is_closed_loop(folder: Path) -> bool:
    """Whether ``folder`` is (meant to be) a closed-loop result: it holds any controller table."""
    return folder.is_dir() and any((folder / f).exists() for f in TABLES)


def read_controller(folder: str | Path, prob: Problem) -> Design:
    """The design stored in a closed-loop folder, to run on ``prob`` (any drive)."""
    folder = Path(folder)
    where = str(folder)
    for f in (*TABLES, "summary.json", "current.csv"):
        if not (folder / f).is_file():
            raise InputError(
                f"the closed-loop folder holds no {f}",
                where,
                "write it again with 'camless optimise --closed-loop'",
            )
    block = _block(folder / "summary.json")
    sensor, ctl = _settings(block, where)
    dt, delay = float(block["dt_s"]), int(block["delay_samples"])
    if not np.isclose(dt, ctl.dt, rtol=GRID_TOL):
        raise InputError(f"dt_s = {dt:g} s does not match the controller rate", where)
    scale = np.array([float(block["scale"].get(n, np.nan)) for n in STATE_NAMES])
    if not np.all(np.isfinite(scale) & (scale > 0)):
        raise InputError("the state scales in summary.json are not all positive", where)
    ref = _reference(folder / REFERENCE, dt)
    if ctl.deadband > 0 and ctl.pressure_rms > 0 and ref.lift_dp is None:
        raise InputError(
            f"the controller's deadband takes pressure_rms, and reference.csv has no {LIFT_DP[0]}"
            f" and {LIFT_DP[1]}",
            where,
            "the tables come from different designs: write the folder again",
        )
    K, H, L = _gains(folder / GAINS, ref.t, delay)
    Phi, G1, G2, Gd = _model(folder / MODEL, ref.t)
    table = read_current_csv(folder / "current.csv", prob.drive["i_max"])
    off = np.abs(table(ref.t) - ref.current).max()
    if off > CURRENT_TOL:
        raise InputError(
            f"reference.csv's current differs from current.csv by {off * 1e3:.3g} mA",
            where,
            "the tables come from different designs: write the folder again",
        )
    M = gradient(H, K)
    return Design(
        prob,
        sensor,
        ctl,
        table,
        ref,
        scale,
        Phi,
        G1,
        G2,
        Gd,
        K,
        H,
        M,
        L,
        delay,
        float(block["i_scale_A"]),
        float(block["y_max_m"]),
        dict(block.get("design_wall_s", {})),
    )


def _block(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read summary.json ({exc})", str(path)) from None
    block = data.get(BLOCK) if isinstance(data, dict) else None
    need = ("sensor", "controller", "dt_s", "delay_samples", "scale", "i_scale_A", "y_max_m")
    if not isinstance(block, dict) or any(k not in block for k in need):
        raise InputError(
            f"summary.json has no complete '{BLOCK}' entry",
            str(path),
            "write the folder with 'camless optimise --closed-loop'",
        )
    return block


def _settings(block: dict, where: str) -> tuple[Sensor, Controller]:
    try:
        return Sensor(**block["sensor"]), Controller(**block["controller"])
    except (TypeError, ValueError) as exc:
        raise InputError(f"summary.json's sensor / controller settings: {exc}", where) from None


def _finite(values: np.ndarray, what: str, where: str) -> None:
    if not np.all(np.isfinite(values)):
        raise InputError(f"{what} holds an empty or non-finite value", where)


def _same_grid(t: np.ndarray, ref_t: np.ndarray, where: str) -> None:
    if len(t) != len(ref_t) or not np.allclose(t, ref_t, rtol=0, atol=GRID_TOL * abs(ref_t).max()):
        raise InputError(
            f"{len(t)} rows whose times differ from reference.csv's {len(ref_t)} instants",
            where,
            "the tables come from different designs: write the folder again",
        )


def _reference(path: Path, dt: float) -> Reference:
    where = str(path)
    header, v = read_table(path)
    t = column(header, v, "t_s", where)
    states = np.column_stack([column(header, v, c, where) for c in STATE_COLUMNS])
    current = column(header, v, "current_A", where)
    contact = column(header, v, "contact", where)
    lift_dp = None
    if any(c in header for c in LIFT_DP):
        lift_dp = np.column_stack([column(header, v, c, where) for c in LIFT_DP])
    extra = () if lift_dp is None else (lift_dp,)
    _finite(np.column_stack([t, states, current, contact, *extra]), "reference.csv", where)
    steps = np.diff(t)
    last_ok = steps.size and 0 < steps[-1] <= dt * (1 + 1e-6)  # the run's end may come sooner
    if not (last_ok and np.allclose(steps[:-1], dt, rtol=1e-6, atol=0)):
        raise InputError(f"the instants are not {dt * 1e6:g} us apart", where)
    if not np.all(np.isin(contact, (FLIGHT, SEAT, BUFFER))):
        raise InputError("contact must be 0 (flight), 1 (seat) or 2 (buffer)", where)
    return Reference(t, states, current, contact.astype(int), lift_dp=lift_dp)


def _gains(path: Path, ref_t: np.ndarray, delay: int):
    where = str(path)
    header, v = read_table(path)
    want = gain_header(delay)
    if header != want:
        raise InputError(
            f"the header is not the {len(want)} columns of a design with {delay} samples of delay",
            where,
        )
    _same_grid(v[:, 0], ref_t, where)
    m = len(ref_t) - 1
    K = np.stack([v[:m, 1 : 2 + NX], v[:m, 2 + NX : 3 + 2 * NX]], axis=1)
    h = v[:m, 3 + 2 * NX : 6 + 2 * NX]
    L = v[:, 6 + 2 * NX :]
    _finite(np.column_stack([K.reshape(m, -1), h]), "K / H (but the last row)", where)
    _finite(L, "L", where)
    H = np.stack([np.column_stack([h[:, 0], h[:, 1]]), np.column_stack([h[:, 1], h[:, 2]])], axis=1)
    return K, H, L


def _model(path: Path, ref_t: np.ndarray):
    where = str(path)
    header, v = read_table(path)
    if header != model_header():
        raise InputError("the header is not the discrete model's (Phi, G1, G2, Gd)", where)
    _same_grid(np.append(v[:, 0], ref_t[-1]), ref_t, where)
    _finite(v, "model.csv", where)
    m = len(v)
    Phi = v[:, 1 : 1 + NX * NX].reshape(m, NX, NX)
    G1, G2, Gd = (v[:, 1 + NX * NX + k * NX : 1 + NX * NX + (k + 1) * NX] for k in range(3))
    return Phi, G1, G2, Gd
