"""Problem files: load, parse units at the boundary, check, and return SI values.

A problem file (TOML) has three tables:

* ``[drive]``: the physical parameters, named after the paper's symbols (see ``DRIVE``).
  Each entry is either a quantity string (``k_i = "1.6 N*m/A"``) or an inline table
  ``{ value = "1.6 N*m/A", meaning = "...", source = "..." }``.
* ``[scenario]``: engine speed, crank window, supply pressure, landing limits, gas-pressure trace.
* ``[ocp]``: optional transcription and solver settings (mesh, smoothing, tolerances).
* optional ``[oil]``, ``[uncertainty]`` (``problem.oil``, ``problem.uncertainty``) and
  ``[sensor]``, ``[controller]`` (the feedback controller's, ``problem.feedback``).

Everything returned is in SI units (Pa absolute, m, s, A, kg, N). The two engine quantities keep
their engine units and say so in their names: speeds in rpm, crank angles in degrees.

Values are read by :func:`parse_quantity`: a number and a unit expression (unit names with integer
powers joined by ``*``, ``/`` and parentheses); arithmetic is refused. An engine speed is a plain
number (rpm) or an angle per time: ``"3000 rpm"``, ``"50 rps"``, ``"50 rev/s"``, ``"314.16 rad/s"``.
A frequency without an angle (``"50 Hz"``, ``"50 1/s"``, ``"3000/min"``) is an error: pint would
read it as rad/s (50 Hz -> 477 rpm), and "per second" might as well count engine cycles (two
revolutions each). Speeds must lie in ``RPM_RANGE`` (100 .. 30000 rpm), and the pre-lift time, the
window and the post time together must fit in one engine cycle (720 deg) at every speed.

Everything that sets the size of a run or could make it intractable is bounded here, with the limit
in the message: the problem file's size (``problem.files``), the ``[ocp]`` counts
(``OCP_COUNT_RANGE``), the gas trace (``MAX_GAS_POINTS``, ``GAS_RANGE``), the slew rate (the
current must reach i_max within the window) and the drive's fastest time scale
(``MIN_TIME_SCALE``, the limit of the exact simulator). Pressures are absolute; a gauge pressure
("6 MPa gauge", "60 barg") is refused with its absolute equivalent.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from camless.errors import InputError
from camless.problem.feedback import Controller, Sensor, read_feedback
from camless.problem.files import MAX_PROBLEM_BYTES, read_input_file
from camless.problem.oil import Oil, read_oil
from camless.problem.uncertainty import Uncertainty, read_uncertainty

DEG_PER_REV = 360.0  # crank angle of one revolution [deg]
S_PER_MIN = 60.0  # [s] per minute: engine speeds are in revolutions per minute


def deg_per_s(rpm):
    """Crank angular speed [deg/s] at engine speed ``rpm``: 360 deg per revolution over 60 s per
    minute, 6 n (camless.physics.timing re-exports it)."""
    return DEG_PER_REV / S_PER_MIN * rpm


_UREG = None


def ureg():
    """The shared pint unit registry (created on first use)."""
    global _UREG
    if _UREG is None:
        import pint

        _UREG = pint.UnitRegistry()
        _UREG.define("rpm_engine = revolution / minute")
        _UREG.define("rev = revolution")
    return _UREG


# name: (SI unit for pint, meaning, lower bound kind)  kind: "pos" > 0, "nonneg" >= 0, None
DRIVE: dict[str, tuple[str, str, str | None]] = {
    "J_z": ("kg*m^2", "armature inertia", "pos"),
    "k_i": ("N*m/A", "torque-motor current gain", "pos"),
    "l_s": ("m", "feedback-spring lever arm", "pos"),
    "l_h": ("m", "nozzle lever arm", "pos"),
    "k_s": ("N/m", "feedback-spring stiffness", "pos"),
    "chi": ("", "flapper hydrodynamic coefficient", "nonneg"),
    "d_d": ("m", "nozzle diameter", "pos"),
    "k_phi": ("Pa", "pilot pressure differential per armature angle (Pa/rad)", "pos"),
    "c_phi": ("N*m*s", "armature viscous friction (N m s/rad)", "nonneg"),
    "m_s": ("kg", "spool mass", "pos"),
    "d_s": ("m", "spool diameter", "pos"),
    "xi": ("", "hydrodynamic resistance coefficient of the metering edge (flow force)", "pos"),
    "F_ts": ("N", "spool stiction (Coulomb) force", "nonneg"),
    "c_s": ("N*s/m", "spool viscous (effective) damping", "nonneg"),
    "x_max": ("m", "spool stroke to full port opening", "pos"),
    "c_q": ("", "orifice flow coefficient", "pos"),
    "rho": ("kg/m^3", "oil density", "pos"),
    "p_z": ("Pa", "return pressure (absolute)", "pos"),
    "p_min": (
        "Pa",
        "lowest admissible chamber pressure, cavitation / air release (absolute)",
        "pos",
    ),
    "p_max": ("Pa", "highest admissible chamber pressure (absolute)", "pos"),
    "A": ("m^2", "piston working area (annulus of the double-rod piston)", "pos"),
    "k_v": ("m^3/(s*Pa)", "piston leakage coefficient A<->B", "nonneg"),
    "E_c": ("Pa", "effective bulk modulus of the oil", "pos"),
    "V_A0": ("m^3", "chamber A volume at y = 0 (dead volume and line)", "pos"),
    "V_B0": ("m^3", "chamber B volume at y = y_max (dead volume and line)", "pos"),
    "m": ("kg", "moving mass: piston, rods, valve", "pos"),
    "F_t": ("N", "piston and stem stiction (Coulomb) force", "nonneg"),
    "C": ("N*s/m", "piston viscous friction", "nonneg"),
    "A_z": ("m^2", "valve-head area loaded by the cylinder gas pressure", "nonneg"),
    "d_v": ("m", "valve (seat) diameter for the curtain area", "pos"),
    "A_port": ("m^2", "port (throat) area capping the curtain area; 0 = no cap", "nonneg"),
    "y_max": ("m", "valve lift at the buffer", "pos"),
    "i_max": ("A", "largest coil current (rated current)", "pos"),
    "di_dt_max": ("A/s", "largest current slew rate of the amplifier", "pos"),
    "R_c": ("ohm", "coil resistance for the electrical energy i^2 R_c; 0 = not given", "nonneg"),
}
DRIVE_OPTIONAL = {"A_port": 0.0, "R_c": 0.0}
DRIVE_CHOICES = {"flow_force": ("metering", "pilot")}

SCENARIO: dict[str, tuple[str, str, str | None]] = {
    "rpm": ("rpm_engine", "engine speed (rpm)", "pos"),
    "window_deg": ("deg", "opening window, lift-off to seating, in crank degrees", "pos"),
    "p_0": ("Pa", "supply pressure (absolute)", "pos"),
    "i_hold": (
        "A",
        "holding current before lift-off and after seating (negative: B to supply)",
        None,
    ),
    "v_seat_max": ("m/s", "largest seating (impact) velocity", "pos"),
    "v_buffer_max": ("m/s", "largest buffer impact velocity", "pos"),
    "t_pre": ("s", "pre-lift time: current may move before lift-off by this much", "pos"),
    "t_post": ("s", "time simulated after the window ends", "pos"),
    "min_lift": ("m", "smallest peak lift worth an opening (default y_max / 2)", "pos"),
    "valves": ("", "valves of the engine, each driven like this one (its hydraulic power)", "pos"),
}
VALVES_PER_ENGINE = 16  # default [scenario] valves: four cylinders of four valves
# min_lift -1: y_max / 2
SCENARIO_OPTIONAL = {"t_post": 2e-3, "min_lift": -1.0, "valves": VALVES_PER_ENGINE}

OCP: dict[str, tuple[str, str, str | None]] = {
    "intervals": ("", "collocation intervals over the opening window", "pos"),
    "pre_intervals": ("", "collocation intervals over the pre-lift phase", "pos"),
    "degree": ("", "collocation polynomial degree", "pos"),
    "eps_v": ("m/s", "smoothing width of sign(v), valve", "pos"),
    "eps_xd": ("m/s", "smoothing width of sign(x_dot), spool", "pos"),
    "eps_p": ("Pa", "smoothing width of the signed square root", "pos"),
    "eps_x": ("m", "smoothing width of the flow switch at x = 0", "pos"),
    "homotopy_steps": ("", "smoothing reductions after the first solve", "nonneg"),
    "homotopy_factor": ("", "factor applied to every width per reduction", "pos"),
    "reg_weight": ("", "weight of the current-rate regularisation, relative to TA", "nonneg"),
    "ta_tol": ("", "allowed relative TA difference NLP vs. simulation", "pos"),
    "window_tol": ("", "allowed lift-off / seating offset, as a fraction of the window", "pos"),
    "max_iter": ("", "Ipopt iteration limit per solve", "pos"),
    "landing_margin": (
        "",
        "fraction of each impact limit the NLP may use (robustness margin)",
        "pos",
    ),
    "landing_decel": (
        "m/s^2",
        "deceleration of the landing envelopes towards seat and buffer",
        "pos",
    ),
    "coarse_start": (
        "",
        "flight intervals of the first cold solve, whose optimum starts the "
        "default mesh's (0: start the default mesh from the step command)",
        "nonneg",
    ),
    "seat_force_margin": (
        "",
        "after seating the opening force stays <= (1 - margin) F_t (and "
        "in the last two buffer intervals the closing force)",
        "nonneg",
    ),
    "stroke_share": (
        "",
        "share of the flight intervals in the two stroke zones (0: uniform flight mesh)",
        "nonneg",
    ),
    "stroke_zone": (
        "",
        "length of each stroke zone, in flow-limited full-stroke times y_max / v_max",
        "pos",
    ),
    "feedback_margin": (
        "",
        "share of i_max and di_dt_max the optimum leaves free in the braking phases "
        "before the buffer and the seat, for a feedback (0: none)",
        "nonneg",
    ),
    "max_energy": (
        "J",
        "largest supply energy per valve event, integral of p_0 Q_S (0: no limit)",
        "nonneg",
    ),
    "energy_weight": (
        "",
        "weight of the supply energy per event, over the stroke energy p_0 A y_max, in the "
        "objective (relative to TA over its rectangle; 0: none)",
        "nonneg",
    ),
    "scenario_seat_slack": (
        "",
        "lift a robust design's scenarios but the nominal may have left at t = T, as a share "
        "of what the slowest allowed seating speed covers in window_tol (0: all seat at T)",
        "nonneg",
    ),
    "regularise_from": (
        "",
        "robust designs of this many scenarios or more regularise the constraint block of "
        "Ipopt's KKT matrix (perturb_always_cd; 1: every design)",
        "pos",
    ),
    "free_barrier_from": (
        "",
        "robust designs of this many scenarios or more keep Ipopt's adaptive barrier in its "
        "free mode (adaptive_mu_globalization never-monotone-mode; 0: no design)",
        "nonneg",
    ),
    "scenario_corrections": (
        "",
        "re-solves of a robust design with the landing margins of the scenarios whose exact "
        "runs land too hard lowered (0: none)",
        "nonneg",
    ),
}
OCP_DEFAULTS: dict[str, float] = {
    "intervals": 60,
    "pre_intervals": 12,
    "degree": 3,
    "eps_v": 0.02,
    "eps_xd": 2e-3,
    "eps_p": 2e4,
    "eps_x": 2e-6,
    "homotopy_steps": 0,
    "homotopy_factor": 0.1,
    "reg_weight": 1e-2,
    "ta_tol": 0.01,
    "window_tol": 0.01,
    "max_iter": 1000,
    "landing_margin": 0.8,
    "landing_decel": 6000.0,
    "coarse_start": 40,
    "seat_force_margin": 1.0,
    "stroke_share": 0.0,
    "stroke_zone": 2.0,
    "feedback_margin": 0.0,
    "max_energy": 0.0,
    "energy_weight": 0.0,
    "scenario_seat_slack": 0.0,
    # the K = 13 and 16 designs at 3000 rpm / 6 MPa converge only with the regularisation, the
    # K = 8 one in 61 iterations without it against 126 with it (two BLAS threads,
    # docs/robustness.md)
    "regularise_from": 9,
    # with the regularisation, K = 11 / 13 / 16 at 3000 rpm / 6 MPa take 37 / 32 / 33 iterations
    # in the free mode against 95 / 91 / 92; K = 8 without it 89 against 57 (two BLAS threads,
    # docs/robustness.md)
    "free_barrier_from": 9,
    # the 6000 rpm / 10 MPa designs at 0.5-2 % of the spread keep one round; a second runs where
    # the first leaves a scenario too hard (docs/robustness.md, "Landing corrections")
    "scenario_corrections": 2,
}
_INTEGER_OCP = {
    "intervals",
    "pre_intervals",
    "degree",
    "homotopy_steps",
    "max_iter",
    "coarse_start",
    "regularise_from",
    "free_barrier_from",
    "scenario_corrections",
}
# the counts that set the size of the NLP or the work of a solve: (lowest, highest, why)
INTERVALS_RANGE = (5, 2000)  # flight intervals, the same as the command line's --intervals
OCP_COUNT_RANGE: dict[str, tuple[int, int, str]] = {
    "intervals": (*INTERVALS_RANGE, "the range of --intervals"),
    "pre_intervals": (1, 500, "the pre-lift phase is a few milliseconds"),
    "degree": (1, 9, "collocation polynomials beyond degree 9 are ill-conditioned"),
    "homotopy_steps": (0, 10, "each step is one more solve; 10 steps of 0.1 are 1e-10 widths"),
    "max_iter": (1, 100_000, "a solve that has not converged in 100000 iterations will not"),
    "coarse_start": (*INTERVALS_RANGE, "flight intervals of the coarse mesh; 0 for none"),
    "regularise_from": (1, 10_000, "a count of design scenarios"),
    "free_barrier_from": (0, 10_000, "a count of design scenarios (0: none)"),
    "scenario_corrections": (0, 10, "each round is one more multi-scenario solve"),
}


@dataclass(frozen=True)
class GasTrace:
    """Cylinder gas pressure (gauge, Pa) over crank angle relative to lift-off (deg)."""

    crank_deg: tuple[float, ...] = (0.0, 360.0)
    p_cyl: tuple[float, ...] = (0.0, 0.0)

    def __call__(self, crank_deg):
        """Gauge pressure [Pa] at crank angle(s) [deg]; held constant outside the table."""
        return np.interp(crank_deg, self.crank_deg, self.p_cyl)


@dataclass(frozen=True)
class Scenario:
    """Operating point in SI (speed in rpm and window in crank degrees, as named)."""

    rpm: float
    window_deg: float
    p_0: float
    i_hold: float
    v_seat_max: float
    v_buffer_max: float
    t_pre: float
    t_post: float
    min_lift: float
    gas: GasTrace = field(default_factory=GasTrace)
    rpm_list: tuple[float, ...] = ()
    valves: int = VALVES_PER_ENGINE


@dataclass(frozen=True)
class Problem:
    """A drive, an operating point and solver settings, all checked and in SI."""

    name: str
    path: str
    drive: dict[str, float]
    flow_force: str
    scenario: Scenario
    ocp: dict[str, float]
    notes: dict[str, dict[str, str]]
    oil: Oil | None = None  # [oil], camless.problem.oil
    uncertainty: Uncertainty | None = None  # [uncertainty], camless.problem.uncertainty
    sensor: Sensor | None = None  # [sensor], camless.problem.feedback
    controller: Controller | None = None  # [controller], camless.problem.feedback

    def with_operating_point(
        self,
        rpm: float | None = None,
        p_0: float | None = None,
        v_seat_max: float | None = None,
        v_buffer_max: float | None = None,
    ) -> Problem:
        """A copy at another speed / supply pressure / landing limit, checked again."""
        sc = self.scenario
        sc = replace(
            sc,
            rpm=sc.rpm if rpm is None else float(rpm),
            p_0=sc.p_0 if p_0 is None else float(p_0),
            v_seat_max=sc.v_seat_max if v_seat_max is None else float(v_seat_max),
            v_buffer_max=sc.v_buffer_max if v_buffer_max is None else float(v_buffer_max),
        )
        prob = replace(self, scenario=sc)
        check_consistency(prob, where="command line")
        return prob

    def with_energy(
        self, max_energy: float | None = None, energy_weight: float | None = None
    ) -> Problem:
        """A copy whose NLP bounds the supply energy per event [J] (0: no limit) and weighs it
        in the objective (``[ocp] max_energy``, ``energy_weight``); None keeps the file's."""
        ocp = dict(self.ocp)
        for key, value in (("max_energy", max_energy), ("energy_weight", energy_weight)):
            if value is None:
                continue
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"{key} must be a finite number >= 0, got {value!r}", key)
            ocp[key] = float(value)
        return replace(self, ocp=ocp)

    def resolved(self) -> dict[str, Any]:
        """All parameters in SI under the design's names, for summaries."""
        sc = self.scenario
        out: dict[str, Any] = dict(self.drive)
        out["flow_force"] = self.flow_force
        out.update(
            rpm=sc.rpm,
            window_deg=sc.window_deg,
            p_0=sc.p_0,
            i_hold=sc.i_hold,
            v_seat_max=sc.v_seat_max,
            v_buffer_max=sc.v_buffer_max,
            t_pre=sc.t_pre,
            t_post=sc.t_post,
            min_lift=sc.min_lift,
            valves=sc.valves,
            gas_crank_deg=list(sc.gas.crank_deg),
            gas_p_cyl_Pa=list(sc.gas.p_cyl),
        )
        return out


# ---------------------------------------------------------------------------------------------
# A quantity is a number and a unit expression of unit names with small integer powers, joined by
# "*", "/", spaces and parentheses ("6 MPa", "2.0e-13 m^3/(s*Pa)", "50 1/s"). Anything else is
# refused before pint sees it: pint evaluates arithmetic ("10**10**10 Pa" never returns) and fails
# on some inputs with exceptions of its own.
_NUMBER = re.compile(
    r"\s*([+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:e[+-]?\d+)?"
    r"|(?:nan|inf(?:inity)?)(?!\w)))\s*(.*?)\s*",
    re.IGNORECASE | re.DOTALL,
)
_UNIT_CHARS = re.compile(r"[\w\s*/^().+-]*")
_FACTOR = re.compile(r"1|[^\W\d]\w*(?:\^[+-]?\d{1,2})?")
_MAX_TEXT = 200
# engine speed: an angle per time. A bare frequency ("50 Hz", "50 1/s", "3000/min") is refused:
# pint reads it as rad/s (50 Hz -> 477 rpm), and "per second" may as well mean engine cycles.
_SPEED_ANGLES = {
    "radian",
    "degree",
    "turn",
    "rev",
    "rpm_engine",
    "revolutions_per_minute",
    "revolutions_per_second",
}
_DIMENSION_NAMES = {
    "Pa": "a pressure",
    "m": "a length",
    "s": "a time",
    "A": "a current",
    "kg": "a mass",
    "N": "a force",
    "m/s": "a velocity",
    "m^2": "an area",
    "m^3": "a volume",
    "deg": "an angle",
    "rpm_engine": "an engine speed",
    "A/s": "a current rate",
    "m^3/s": "a flow",
    "N/m": "a stiffness",
    "": "a plain number",
}
_HINT = 'a number and a unit, e.g. "6 MPa", "3000 rpm", "0.05 m/s"'
_SHOWN = 60  # characters of a long value echoed in a message
P_ATM = 101325.0  # Pa: standard atmosphere, the offset between gauge and absolute pressures
_GAUGE_WORDS = {"gauge": "", "gage": "", "barg": "bar", "psig": "psi"}
_ABSOLUTE_WORDS = {"abs", "absolute", "bara", "psia"}


def shown(value: Any) -> str:
    """``repr(value)``, cut to a readable length for messages (the length said)."""
    text = repr(value)
    if len(text) <= _SHOWN + 20:
        return text
    return f"{text[:_SHOWN]}... ({len(text)} characters)"


def _unit_factors(text: str, where: str, raw: Any) -> list[str]:
    """The unit names of a unit expression (checked against the grammar above)."""
    if not _UNIT_CHARS.fullmatch(text):
        raise InputError(
            f"cannot read {raw!r} as a quantity: the unit holds characters that are "
            "not part of a unit",
            where,
            _HINT,
        )
    depth = 0
    for ch in text:
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth < 0:
            break
    if depth != 0:
        raise InputError(f"cannot read {raw!r} as a quantity: unbalanced parentheses", where, _HINT)
    names = []
    for tok in re.split(r"[\s*/()]+", text.replace("**", "^")):
        if not tok:
            continue
        if not _FACTOR.fullmatch(tok):
            raise InputError(
                f"cannot read {raw!r} as a quantity: {tok!r} is not a unit (unit "
                "names with integer powers, joined by '*' and '/')",
                where,
                _HINT,
            )
        if tok != "1":
            names.append(tok.split("^")[0])
    return names


def parse_quantity(text: Any, unit: str, where: str) -> float:
    """A value with units (string "6 MPa", or a number for dimensionless keys) in `unit`.

    ``unit == "rpm_engine"`` (engine speed) accepts a plain number as rpm and any angle per time
    ("3000 rpm", "50 rps", "50 rev/s", "314.16 rad/s", "18000 deg/s"); a frequency without an
    angle ("50 Hz", "50 1/s") is refused, see ``_SPEED_ANGLES``.
    """
    import pint

    if isinstance(text, bool):
        raise InputError(
            f'expected a quantity such as "6 MPa", got the boolean {str(text).lower()}', where
        )
    if isinstance(text, (int, float)):
        if unit in ("", "rpm_engine") or float(text) == 0.0:
            value = float(text)
            if not math.isfinite(value):
                raise InputError(f"value {text!r} is not finite", where)
            return value
        raise InputError(
            f"value {text!r} has no unit; expected {_dimension(unit)} in {unit_label(unit)}",
            where,
            f'write it with its unit, e.g. "{text} {unit_label(unit)}"',
        )
    if not isinstance(text, str):
        raise InputError(f'expected a quantity string such as "6 MPa", got {shown(text)}', where)
    if len(text) > _MAX_TEXT:
        raise InputError(
            f"{shown(text)} is too long for a quantity: a number and a unit take at "
            f"most {_MAX_TEXT} characters",
            where,
            _HINT,
        )
    m = _NUMBER.fullmatch(text)
    if m is None:
        raise InputError(
            f"cannot read {text!r} as a quantity: it does not start with a number", where, _HINT
        )
    number, unit_text = m.group(1), m.group(2)
    if unit_text.startswith("/"):  # "3000/min"
        unit_text = "1" + unit_text
    names = _unit_factors(unit_text, where, text)
    if unit == "Pa":
        _check_not_gauge(text, number, names, where)
    if unit == "rpm_engine" and not names:  # "3000": rpm, as on the command line
        names, unit_text = ["rpm_engine"], "rpm_engine"
    u = ureg()
    try:
        units = u.parse_units(unit_text) if names else u.dimensionless
        q = u.Quantity(float(number), units)
    except Exception as exc:  # pint raises its own, ValueError, AssertionError, ...
        raise InputError(f"cannot read {text!r} as a quantity ({exc})", where, _HINT) from None
    try:
        value = float(q.to(unit or "dimensionless").magnitude)
    except pint.errors.DimensionalityError:
        expected = (
            "a plain number (dimensionless)"
            if unit == ""
            else f"{_dimension(unit)} in {unit_label(unit)} "
            f"({u.Quantity(1.0, unit).dimensionality})"
        )
        raise InputError(
            f"{text!r} has dimension {q.dimensionality}, expected {expected}", where
        ) from None
    except Exception as exc:
        raise InputError(f"cannot convert {text!r} to {unit_label(unit)} ({exc})", where) from None
    if not math.isfinite(value):
        raise InputError(f"value {text!r} is not finite", where)
    if unit == "rpm_engine" and value != 0.0:
        _check_speed_units(text, names, where)
    return value


def _check_not_gauge(text: str, number: str, names: list[str], where: str) -> None:
    """Refuse "6 MPa gauge", "60 barg" and "6 MPa abs": every pressure is absolute, with its unit
    alone; a gauge pressure is told as its absolute equivalent."""
    low = [n.lower() for n in names]
    gauge = next((n for n in low if n in _GAUGE_WORDS), None)
    if gauge is not None:
        rest = " ".join(_GAUGE_WORDS[n] if n == gauge else n for n in names).strip()
        try:
            p_abs = parse_quantity(f"{number} {rest}", "Pa", where) + P_ATM
            example = f"{text} is {p_abs / 1e6:.5g} MPa absolute"
        except InputError:
            example = "6 MPa gauge is 6.1013 MPa absolute"
        raise InputError(
            f"{shown(text)}: pressures are absolute; a gauge pressure is not accepted",
            where,
            f"write the absolute pressure, p_abs = p_gauge + 0.1013 MPa ({example})",
        )
    if any(n in _ABSOLUTE_WORDS for n in low):
        raise InputError(
            f"{shown(text)}: pressures are absolute already; give the number and the "
            "pressure unit alone",
            where,
            'e.g. "6 MPa" or "60 bar"',
        )


def _check_speed_units(text: str, names: list[str], where: str) -> None:
    u = ureg()
    canon = {c[1] for n in names for c in u.parse_unit_name(n)}
    if any(n.lower().startswith("cycle") for n in names) or not canon & _SPEED_ANGLES:
        raise InputError(
            f"{text!r} is a frequency without an angle: as an engine speed it is ambiguous "
            "(revolutions or engine cycles per second?) and would be read as rad/s",
            where,
            'give revolutions: "3000 rpm", "50 rps" or "50 rev/s" (= 3000 rpm), or "314.16 rad/s"',
        )


def _dimension(unit: str) -> str:
    return _DIMENSION_NAMES.get(unit, "a quantity")


def unit_label(unit: str) -> str:
    return {"": "a plain number", "rpm_engine": "rpm", "deg": "deg"}.get(unit, unit)


def _check_bound(value: float, kind: str | None, where: str, raw: Any) -> None:
    if kind == "pos" and not value > 0:
        raise InputError(f"must be positive, got {shown(raw)}", where)
    if kind == "nonneg" and value < 0:
        raise InputError(f"must not be negative, got {shown(raw)}", where)


def _unknown(key: str, known, where: str) -> InputError:
    near = difflib.get_close_matches(key, list(known), n=1)
    hint = f"did you mean '{near[0]}'?" if near else f"valid keys: {', '.join(sorted(known))}"
    return InputError(f"unknown key {shown(key)}", where, hint)


def _entry_value(raw: Any, where: str) -> tuple[Any, dict[str, str]]:
    if isinstance(raw, dict):
        extra = set(raw) - {"value", "meaning", "source"}
        if extra:
            raise _unknown(sorted(extra)[0], ("value", "meaning", "source"), where)
        if "value" not in raw:
            raise InputError("entry has no 'value'", where)
        return raw["value"], {k: str(raw[k]) for k in ("meaning", "source") if k in raw}
    return raw, {}


def _read_table(
    table: Any, schema, optional: dict[str, float], where: str, path: str, notes: dict, skip=()
) -> dict[str, float]:
    if not isinstance(table, dict):
        raise InputError(f"[{where}] must be a table, got {table!r}", path)
    out: dict[str, float] = {}
    for key, raw in table.items():
        if key in skip:
            continue
        w = f"{path}: [{where}] {key}"
        if key not in schema:
            raise _unknown(key, list(schema) + list(skip), f"{path}: [{where}]")
        unit, _meaning, kind = schema[key]
        value, note = _entry_value(raw, w)
        out[key] = parse_quantity(value, unit, w)
        _check_bound(out[key], kind, w, value)
        if note:
            notes[key] = note
    missing = [k for k in schema if k not in out and k not in optional]
    if missing:
        raise InputError(
            f"missing key(s): {', '.join(missing)}",
            f"{path}: [{where}]",
            "add them with value and unit, see problems/intake_4ws2em10.toml",
        )
    for k, v in optional.items():
        out.setdefault(k, v)
    return out


MAX_GAS_POINTS = 100_000  # points of a gas trace: one per 0.01 deg over two crank revolutions
GAS_RANGE = (-P_ATM, 50e6)  # Pa gauge: vacuum to beyond any engine's peak cylinder pressure


def _read_gas(raw: Any, path: str) -> GasTrace:
    where = f"{path}: [scenario.gas]"
    if not isinstance(raw, dict):
        raise InputError("must be a table with 'crank_deg' and 'p_cyl'", where)
    extra = set(raw) - {"crank_deg", "p_cyl", "unit", "source", "meaning"}
    if extra:
        raise _unknown(sorted(extra)[0], ("crank_deg", "p_cyl", "unit", "source", "meaning"), where)
    for key in ("crank_deg", "p_cyl", "unit"):
        if key not in raw:
            raise InputError(
                f"missing key '{key}'",
                where,
                'crank_deg = [0, 60], p_cyl = [0.2, 0.0], unit = "MPa"',
            )
    cr, pc = raw["crank_deg"], raw["p_cyl"]
    if not (isinstance(cr, list) and isinstance(pc, list)) or len(cr) != len(pc) or len(cr) < 1:
        raise InputError(
            f"'crank_deg' and 'p_cyl' must be lists of the same length, got "
            f"{shown(cr)} and {shown(pc)}",
            where,
        )
    if len(cr) > MAX_GAS_POINTS:
        raise InputError(
            f"the gas trace has {len(cr)} points, more than {MAX_GAS_POINTS}",
            where,
            "sample it more coarsely (it is interpolated linearly)",
        )
    crank, pres = _numbers(cr, "crank_deg", where), _numbers(pc, "p_cyl", where)
    if np.any(np.diff(crank) <= 0):
        raise InputError(f"'crank_deg' must increase strictly, got {shown(cr)}", where)
    unit = raw["unit"]
    if not isinstance(unit, str):
        raise InputError(
            f"'unit' must be a pressure unit such as \"MPa\", got {shown(unit)}", where
        )
    # the trace is a gauge pressure by definition: "MPa gauge" says the same as "MPa"
    unit = " ".join(w for w in unit.split() if w.lower() not in ("gauge", "gage"))
    scale = parse_quantity(f"1 {unit}", "Pa", f"{where} unit")
    lo, hi = GAS_RANGE
    for k, v in enumerate(pres):
        if not lo <= float(v) * scale <= hi:
            raise InputError(
                f"p_cyl[{k}] = {v:g} {unit} (gauge) lies outside {lo / 1e6:.4g} "
                f".. {hi / 1e6:.4g} MPa: below -0.1013 MPa the absolute pressure "
                "would be negative, above the highest cylinder pressure of an engine",
                where,
            )
    return GasTrace(tuple(crank.tolist()), tuple((pres * scale).tolist()))


def _numbers(values: list, key: str, where: str) -> np.ndarray:
    """A list of plain finite numbers (TOML integers or floats) as an array."""
    for k, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(
                f"'{key}' must hold plain numbers, got {shown(v)} at position {k}",
                where,
                'crank_deg = [0, 60], p_cyl = [0.2, 0.0], unit = "MPa"',
            )
        if not math.isfinite(v):
            raise InputError(f"'{key}' holds the non-finite number {v!r} at position {k}", where)
    return np.array(values, dtype=float)


def load_problem(path: str | Path) -> Problem:
    """Read and check a problem file.

    Every value is parsed with its unit into SI ([drive], [scenario], [limits], [ocp], [oil],
    [uncertainty]); the drive values hold at the [oil] table's reference temperature.

    Args:
        path: the TOML problem file (UTF-8; at most MAX_PROBLEM_BYTES).

    Returns:
        The :class:`Problem` at the file's operating point and oil temperature
        (``Problem.with_operating_point`` and ``camless.physics.oil.at_temperature`` give
        others).

    Raises:
        InputError: the file cannot be read, is no TOML, or a table, key, value or unit is
            missing, unknown or out of range (the message names the file, key and value).
    """
    p = Path(path)
    hint = "give the path of a .toml problem file, e.g. problems/intake_4ws2em10.toml"
    raw = read_input_file(p, "problem file", MAX_PROBLEM_BYTES, hint)
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark (some editors write one) is dropped
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(
            f"file is not UTF-8 text (byte {exc.start} on line {line}: "
            f"{raw[exc.start : exc.start + 1]!r})",
            str(p),
            "save it as UTF-8; a problem file is TOML text",
        ) from None
    if not text.strip():
        raise InputError(
            "the file is empty",
            str(p),
            "a problem file has [drive] and [scenario], see problems/intake_4ws2em10.toml",
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _toml_error(exc, text, str(p)) from None
    return problem_from_dict(data, str(p))


_TOML_AT = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$|\s*\(at end of document\)\s*$")


def _toml_error(exc: Exception, text: str, where: str) -> InputError:
    """A TOMLDecodeError as one message: what, line and column, the line itself; duplicate keys
    and tables by name (tomllib says only "Cannot overwrite a value")."""
    msg = str(exc)
    m = _TOML_AT.search(msg)
    what = msg[: m.start()] if m else msg
    lines = text.splitlines()
    if m and m.group(1):
        lineno, col = int(m.group(1)), int(m.group(2))
    else:  # end of document
        lineno = max(len(lines), 1)
        col = len(lines[-1]) + 1 if lines else 1
    line = lines[lineno - 1] if 0 < lineno <= len(lines) else ""
    header = next(
        (ln.strip() for ln in reversed(lines[: lineno - 1]) if re.match(r"\s*\[", ln)), None
    )
    table = f" in {header}" if header else " at the top level"
    shown = f"\n  line {lineno}: {line.strip()[:120]}" if line.strip() else ""
    hint = "fix the syntax at that line and column"
    if what.startswith("Cannot overwrite a value"):
        key = line.split("=", 1)[0].strip() if "=" in line else "?"
        what = f"duplicate key '{key}'{table}: it is already defined above"
        hint = "keep one definition of each key per table"
    elif what.startswith("Cannot declare"):
        t = re.search(r"\((.*)\)", what)
        name = ".".join(x.strip(" '\"") for x in t.group(1).split(",") if x.strip()) if t else "?"
        what = f"table [{name}] is declared twice"
        hint = "merge the two tables into one"
    elif what.startswith("Duplicate inline table key"):
        what = f"d{what[1:]} (an inline table holds each key once)"
        hint = "keep one definition of each key"
    elif what.startswith("Illegal character") and line.count('"') % 2:
        what += " (unterminated string: a closing quote is missing)"
        hint = "close the string on the same line"
    return InputError(f"malformed TOML at line {lineno}, column {col}: {what}{shown}", where, hint)


MAX_NAME_BYTES = 255  # the longest file name of common file systems (ext4, XFS, APFS, NTFS)


def problem_from_dict(data: dict, path: str = "<problem>") -> Problem:
    """Build a checked Problem from parsed TOML data."""
    known = {
        "name",
        "description",
        "drive",
        "scenario",
        "ocp",
        "oil",
        "uncertainty",
        "sensor",
        "controller",
    }
    for key in data:
        if key not in known:
            raise _unknown(key, known, path)
    for key in ("drive", "scenario"):
        if key not in data:
            raise InputError(f"missing table [{key}]", path)
    notes: dict[str, dict[str, str]] = {}
    drive_tab = data["drive"]
    drive = _read_table(
        drive_tab, DRIVE, DRIVE_OPTIONAL, "drive", path, notes, skip=("flow_force",)
    )
    flow_force = (
        drive_tab.get("flow_force", "metering") if isinstance(drive_tab, dict) else "metering"
    )
    flow_force, _ = _entry_value(flow_force, f"{path}: [drive] flow_force")
    if flow_force not in DRIVE_CHOICES["flow_force"]:
        raise InputError(
            f"flow_force must be one of {DRIVE_CHOICES['flow_force']}, got {flow_force!r}",
            f"{path}: [drive] flow_force",
        )

    sc_tab = data["scenario"]
    if not isinstance(sc_tab, dict):
        raise InputError("[scenario] must be a table", path)
    sc_plain = {k: v for k, v in sc_tab.items() if k not in ("gas", "rpm")}
    rpm_raw = sc_tab.get("rpm")
    if rpm_raw is None:
        raise InputError("missing key(s): rpm", f"{path}: [scenario]")
    rpm_list: tuple[float, ...] = ()
    if isinstance(rpm_raw, list):
        if not rpm_raw:
            raise InputError("rpm list is empty", f"{path}: [scenario] rpm")
        rpm_list = tuple(
            parse_quantity(r, "rpm_engine", f"{path}: [scenario] rpm") for r in rpm_raw
        )
        sc_plain["rpm"] = rpm_raw[0]
    else:
        sc_plain["rpm"] = rpm_raw
    sc = _read_table(sc_plain, SCENARIO, SCENARIO_OPTIONAL, "scenario", path, notes)
    if sc["min_lift"] < 0:
        sc["min_lift"] = 0.5 * drive["y_max"]
    if sc["valves"] != int(sc["valves"]):
        raise InputError(
            f"must be a whole number, got {sc['valves']!r}", f"{path}: [scenario] valves"
        )
    sc["valves"] = int(sc["valves"])
    gas = _read_gas(sc_tab["gas"], path) if "gas" in sc_tab else GasTrace()
    scenario = Scenario(gas=gas, rpm_list=rpm_list, **sc)

    ocp_tab = data.get("ocp", {})
    ocp = dict(OCP_DEFAULTS)
    ocp.update(_read_table(ocp_tab, OCP, OCP_DEFAULTS, "ocp", path, notes))
    for k in sorted(_INTEGER_OCP):
        if ocp[k] != int(ocp[k]):
            raise InputError(f"must be a whole number, got {ocp[k]!r}", f"{path}: [ocp] {k}")
        lo, hi, why = OCP_COUNT_RANGE[k]
        if not (lo <= ocp[k] <= hi or (k == "coarse_start" and ocp[k] == 0)):
            raise InputError(
                f"{k} = {ocp[k]:g} is outside {lo} .. {hi} ({why})",
                f"{path}: [ocp] {k}",
                f"{OCP[k][1]}: default {OCP_DEFAULTS[k]:g}",
            )
        ocp[k] = int(ocp[k])
    if not ocp["stroke_share"] <= 0.9:
        raise InputError(
            f"the stroke zones' share of the flight intervals must be 0..0.9 (the "
            f"dwell between keeps the rest), got {ocp['stroke_share']:g}",
            f"{path}: [ocp] stroke_share",
            "e.g. 0.75, or 0 for a uniform mesh",
        )

    name = data.get("name", Path(path).stem)
    if not isinstance(name, str) or not name.strip():
        raise InputError(f"'name' must be a non-empty string, got {name!r}", path)
    if re.search(r"[/\\\x00-\x1f]", name) or name.strip() in (".", ".."):
        raise InputError(
            f"'name' = {shown(name)} names the result folder (results/<name>/): it "
            "may not hold a path separator or be '.' or '..'",
            path,
            'e.g. name = "intake_4ws2em10"',
        )
    if len(name.encode("utf-8")) > MAX_NAME_BYTES:
        raise InputError(
            f"'name' = {shown(name)} names the result folder (results/<name>/) and is "
            f"{len(name.encode('utf-8'))} bytes long; a folder name has at most "
            f"{MAX_NAME_BYTES}",
            path,
            "give a shorter name",
        )
    if not isinstance(data.get("description", ""), str):
        raise InputError(f"'description' must be a string, got {data['description']!r}", path)
    prob = Problem(
        name=name,
        path=path,
        drive=drive,
        flow_force=flow_force,
        scenario=scenario,
        ocp=ocp,
        notes=notes,
        oil=read_oil(data.get("oil"), path, parse_quantity),
        uncertainty=read_uncertainty(data.get("uncertainty"), path, parse_quantity, DRIVE),
    )
    sensor, controller = read_feedback(
        data.get("sensor"), data.get("controller"), drive, path, parse_quantity
    )
    prob = replace(prob, sensor=sensor, controller=controller)
    check_consistency(prob, where=path)
    return prob


RPM_RANGE = (100.0, 30000.0)  # engine speeds accepted [rpm]: cranking to far beyond any engine


def check_consistency(prob: Problem, where: str) -> None:
    """Cross-parameter checks: ranges that involve more than one key.

    ``where`` is the problem file, or "command line" for an operating point given there (the
    messages then name the file keys the value is checked against).
    """
    d, s, o = prob.drive, prob.scenario, prob.ocp
    cli = where != prob.path
    src = f" of {prob.path}" if cli else ""
    mpa = lambda v: f"{v / 1e6:g} MPa"  # noqa: E731
    if not s.p_0 > d["p_z"]:
        raise InputError(
            f"supply pressure p_0 = {mpa(s.p_0)} must exceed the return pressure "
            f"[drive] p_z = {mpa(d['p_z'])}{src} (both absolute)",
            where,
            "pressures are absolute: 6 MPa gauge is 6.1 MPa absolute",
        )
    if not d["p_min"] < d["p_z"]:
        raise InputError(
            f"[drive] p_min = {mpa(d['p_min'])} must lie below the return pressure "
            f"[drive] p_z = {mpa(d['p_z'])}",
            where,
        )
    if not d["p_max"] > s.p_0:
        raise InputError(
            f"supply pressure p_0 = {mpa(s.p_0)} must lie below the highest "
            f"admissible pressure [drive] p_max = {mpa(d['p_max'])}{src}",
            where,
            "raise p_max or lower the supply pressure",
        )
    if s.p_0 > 1e9:
        raise InputError(f"supply pressure {mpa(s.p_0)} is not a hydraulic pressure", where)
    lo, hi = RPM_RANGE
    for r in (s.rpm, *s.rpm_list):
        if not lo <= r <= hi:
            raise InputError(f"engine speed {r:g} rpm is outside {lo:g} .. {hi:g} rpm", where)
    if not s.window_deg < 720.0:
        raise InputError(
            f"[scenario] window_deg = {s.window_deg:g} deg must be shorter than one "
            "engine cycle (720 deg)",
            where,
        )
    for r in (s.rpm, *s.rpm_list):
        cycle = 2 * DEG_PER_REV / deg_per_s(r)
        span = s.t_pre + s.window_deg / deg_per_s(r) + s.t_post
        if span > cycle:
            raise InputError(
                f"at {r:g} rpm, [scenario] t_pre + window + t_post = {s.t_pre * 1e3:g} + "
                f"{s.window_deg / deg_per_s(r) * 1e3:.3g} + {s.t_post * 1e3:g} ms = "
                f"{span * 1e3:.3g} ms exceeds one engine cycle (720 deg = {cycle * 1e3:.3g} ms)",
                where,
                "shorten t_pre / t_post or lower the speed",
            )
    for r in (s.rpm, *s.rpm_list):
        _check_slew_rate(d, s, r, where)
    if not d["c_q"] <= 1.0:
        raise InputError(
            f"[drive] c_q = {d['c_q']:g} must lie in 0 < c_q <= 1: a discharge "
            "coefficient is the fraction of the ideal orifice flow",
            where,
            "sharp-edged orifices have c_q = 0.6 .. 0.7",
        )
    check_time_scales(d, where, s.p_0)
    if not abs(s.i_hold) <= d["i_max"]:
        raise InputError(
            f"[scenario] |i_hold| = {abs(s.i_hold) * 1e3:g} mA exceeds i_max = "
            f"{d['i_max'] * 1e3:g} mA",
            where,
        )
    if not s.i_hold < 0:
        raise InputError(
            f"[scenario] i_hold = {s.i_hold * 1e3:g} mA must be negative: the valve is "
            "held shut with chamber B on supply",
            where,
        )
    if not s.min_lift <= d["y_max"]:
        raise InputError(
            f"[scenario] min_lift = {s.min_lift * 1e3:g} mm exceeds [drive] y_max = "
            f"{d['y_max'] * 1e3:g} mm",
            where,
        )
    for key, top, closed in (
        ("landing_margin", 1.0, True),
        ("feedback_margin", 1.0, False),
        ("homotopy_factor", 1.0, False),
        ("ta_tol", 1.0, False),
        ("window_tol", 1.0, False),
        ("scenario_seat_slack", 1.0, True),
    ):
        if not (o[key] <= top if closed else o[key] < top):
            raise InputError(
                f"[ocp] {key} = {o[key]:g} must be {'<=' if closed else '<'} {top:g}"
                f" ({OCP[key][1]})",
                where,
            )


def _check_slew_rate(d: dict[str, float], s: Scenario, rpm: float, where: str) -> None:
    """The current must be able to rise from i_hold to i_max before the window ends, starting at
    the beginning of the pre-lift phase; a slower amplifier can open no valve in the window (and
    its ramps would span hours: the step command would simulate all of them)."""
    rise = (d["i_max"] - s.i_hold) / d["di_dt_max"]
    span = s.t_pre + s.window_deg / deg_per_s(rpm)
    if rise > span:
        raise InputError(
            f"at {rpm:g} rpm the current cannot reach i_max within the window: at [drive] "
            f"di_dt_max = {d['di_dt_max']:.3g} A/s it rises from i_hold = {s.i_hold * 1e3:g} mA to "
            f"i_max = {d['i_max'] * 1e3:g} mA in {_duration(rise)}, longer than t_pre + window = "
            f"{_duration(span)}",
            where,
            f"di_dt_max of at least {(d['i_max'] - s.i_hold) / span:.3g} A/s (the shipped "
            "problem's amplifier: 200 A/s, 30 mA in 0.15 ms)",
        )


def _duration(t: float) -> str:
    return f"{t * 1e3:.3g} ms" if t < 10.0 else f"{t:.3g} s"


# The exact simulator integrates the drive with LSODA and finds stick-slip and impacts as events;
# a time scale far below the drive's (tens of microseconds to milliseconds) makes the steps too
# small to follow or the event functions too steep to bracket: such parameters are refused.
MIN_TIME_SCALE = 1e-7  # s: a mode above 1.6 MHz, far faster than any part of a servovalve drive


def time_scales(
    d: dict[str, float], p_0: float | None = None
) -> list[tuple[float, str, tuple[str, ...]]]:
    """The drive's fastest time scales [s]: (value, formula, the keys behind it); with the supply
    pressure ``p_0`` [Pa] also the chamber's pressure time constant V_0 / (E_c G), G the flow
    conductance of a fully open metering edge at half the supply drop."""
    K_a = d["k_s"] * d["l_s"] ** 2 + d["chi"] * math.pi * d["d_d"] ** 2 / 4 * d["l_h"] * d["k_phi"]
    V = min(d["V_A0"], d["V_B0"])
    out = [
        (math.sqrt(d["J_z"] / K_a), "sqrt(J_z / K_armature)", ("J_z", "k_s", "l_s", "k_phi")),
        (
            math.sqrt(d["m"] * V / (d["E_c"] * d["A"] ** 2)),
            "sqrt(m V_0 / (E_c A^2))",
            ("m", "V_A0", "V_B0", "E_c", "A"),
        ),
    ]
    for mass, damping, what in (
        ("J_z", "c_phi", "armature"),
        ("m_s", "c_s", "spool"),
        ("m", "C", "piston"),
    ):
        if d[damping] > 0:
            out.append((d[mass] / d[damping], f"{mass} / {damping} ({what})", (mass, damping)))
    if p_0 is not None and p_0 > d["p_z"]:
        area = d["c_q"] * math.pi * d["d_s"] * d["x_max"]
        G = area / math.sqrt(d["rho"] * (p_0 - d["p_z"]))  # dQ/dp at (p_0 - p_z) / 2 per edge
        out.append(
            (
                V / (d["E_c"] * G),
                "V_0 / (E_c G) (chamber pressure)",
                ("V_A0", "c_q", "d_s", "x_max", "E_c"),
            )
        )
    return out


def check_time_scales(d: dict[str, float], where: str, p_0: float | None = None) -> None:
    """InputError if a time scale of the drive is below MIN_TIME_SCALE (named, with its keys)."""
    tau, formula, keys = min(time_scales(d, p_0))
    if not tau >= MIN_TIME_SCALE:
        values = ", ".join(f"{k} = {d[k]:.3g} {DRIVE[k][0]}" for k in keys)
        raise InputError(
            f"[drive] {values} give the time scale {formula} = {tau:.3g} s, below the "
            f"{MIN_TIME_SCALE:g} s the exact simulator can integrate: no part of a servovalve "
            "drive moves that fast (the shipped problem's time scales are 46 us .. 4.5 ms)",
            where,
            f"check {' and '.join(keys[:2])} against the data of the drive",
        )
