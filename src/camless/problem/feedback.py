"""The ``[sensor]`` and ``[controller]`` tables of a problem file: the position sensor and the
sampled feedback controller that ``camless.control`` designs around an optimum.

Both tables are optional; a missing table or key takes the default of ``SENSOR`` /
``CONTROLLER`` (a 20 kHz position transducer of about 1 um noise and resolution, one sample of
delay, a controller at the same rate within the drive's current and slew limits). Every entry is
a value with its unit, or an inline table ``{ value, meaning, source }``.

[sensor] (valve-lift transducer on the actuator piston):

* ``rate``: position sample rate [Hz];
* ``noise``: rms of the white measurement noise [m];
* ``resolution``: quantisation step of the reading [m] (0: none);
* ``delay``: age of a reading when the controller gets it [s], a whole number of controller
  periods (conversion and transfer).

[controller] (the sampled state feedback, docs/control.md):

* ``rate``: sample rate [Hz]; the sensor rate must be a whole multiple of it;
* ``current_limit``: |i| the controller may command [A], at most the drive's i_max (default);
* ``slew``: largest change of the commanded current [A/s] (default the drive's di_dt_max);
* ``weight_lift``, ``weight_velocity``, ``weight_spool``, ``weight_pressure``: LQR weights
  on the deviations from the reference, each per its scale (y_max, 1 m/s, x_max, p_0);
* ``weight_current``, ``weight_rate``: weights on the feedback current and its change per
  sample, per i_max;
* ``process_noise``: the observer's process noise, as a share of each state's scale per
  square root of a millisecond (how fast the drive may wander off its model);
* ``deadband``: the feedback acts on the estimated deviation only where it stands out of what
  the sensor's noise alone gives the estimate, by more than this many standard deviations
  (0: everywhere);
* ``pressure_rms``: with a deadband, the rms offset [Pa] of the cycle's supply pressure from
  the reference's (the rail-pressure reading's error) whose deviations the deadband ignores
  too: the spread it scales by is the noise's plus that offset's (0: the noise's alone).

This module only reads and checks; the quantity parser comes in as an argument from
:mod:`camless.problem.parameters` (as for ``[oil]``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from camless.errors import InputError
from camless.problem.oil import Parse, entry, unknown_key

# key: (SI unit, meaning, default; None: the drive's value)
SENSOR: dict[str, tuple[str, str, float | None]] = {
    "rate": ("Hz", "position sample rate", 20e3),
    "noise": ("m", "rms of the position measurement noise", 1e-6),
    "resolution": ("m", "quantisation step of the position reading (0: none)", 1e-6),
    "delay": ("s", "age of a reading when the controller gets it", 50e-6),
}
CONTROLLER: dict[str, tuple[str, str, float | None]] = {
    "rate": ("Hz", "controller sample rate", 20e3),
    "current_limit": ("A", "largest |current| the controller commands (default i_max)", None),
    "slew": ("A/s", "largest rate of the commanded current (default di_dt_max)", None),
    "weight_lift": ("", "LQR weight of the lift deviation per y_max", 1e4),
    "weight_velocity": ("", "LQR weight of the valve-velocity deviation per 1 m/s", 1e2),
    "weight_spool": ("", "LQR weight of the spool deviation per x_max", 1e-2),
    "weight_pressure": ("", "LQR weight of each chamber-pressure deviation per p_0", 1e-2),
    "weight_current": ("", "LQR weight of the feedback current per i_max", 1.0),
    "weight_rate": ("", "LQR weight of the feedback current's change per sample per i_max", 1.0),
    "process_noise": ("", "observer process noise, share of each state's scale per sqrt(ms)", 0.05),
    "weight_clock": ("", "LQR weight of the reference clock's rate deviation", 1.0),
    "clock_rate": ("", "largest |rate deviation| of the reference clock (0.5: 0.5x .. 1.5x)", 0.5),
    "clock_shift": ("s", "largest |offset| of the reference clock from the run's", 0.3e-3),
    "weight_landing": ("", "extra LQR weight of the velocity deviation before an impact", 1e4),
    "landing_time": (
        "s",
        "time before each impact of the reference that weight_landing covers",
        0.5e-3,
    ),
    "deadband": (
        "",
        "standard deviations of the noise-only estimate the feedback ignores (0: none)",
        0.0,
    ),
    "pressure_rms": (
        "Pa",
        "rms supply-pressure offset from the reference's that the deadband ignores too (0: none)",
        0.0,
    ),
}
MAX_RATE = 1e6  # Hz: a 1 us controller period; faster has no meaning for a ~1 kHz drive
MIN_RATE = 1e3  # Hz: slower than the drive's ~0.5-1.3 kHz modes cannot control them


@dataclass(frozen=True)
class Sensor:
    """The position sensor in SI: rate [Hz], noise rms [m], resolution [m], delay [s]."""

    rate: float = SENSOR["rate"][2]
    noise: float = SENSOR["noise"][2]
    resolution: float = SENSOR["resolution"][2]
    delay: float = SENSOR["delay"][2]

    def read(self, y, rng=None):
        """The readings of lift y [m] (a number or an array): white noise of ``noise`` rms
        drawn from ``rng`` (a numpy Generator; None: none), then quantisation to
        ``resolution``."""
        if rng is not None and self.noise > 0:
            y = y + self.noise * rng.standard_normal(np.shape(y))
        if self.resolution > 0:
            y = self.resolution * np.round(np.asarray(y) / self.resolution)
        return y


@dataclass(frozen=True)
class Controller:
    """The sampled controller in SI; ``current_limit`` and ``slew`` are resolved against the
    drive (never None once read)."""

    rate: float
    current_limit: float
    slew: float
    weight_lift: float = CONTROLLER["weight_lift"][2]
    weight_velocity: float = CONTROLLER["weight_velocity"][2]
    weight_spool: float = CONTROLLER["weight_spool"][2]
    weight_pressure: float = CONTROLLER["weight_pressure"][2]
    weight_current: float = CONTROLLER["weight_current"][2]
    weight_rate: float = CONTROLLER["weight_rate"][2]
    process_noise: float = CONTROLLER["process_noise"][2]
    weight_clock: float = CONTROLLER["weight_clock"][2]
    clock_rate: float = CONTROLLER["clock_rate"][2]
    clock_shift: float = CONTROLLER["clock_shift"][2]
    weight_landing: float = CONTROLLER["weight_landing"][2]
    landing_time: float = CONTROLLER["landing_time"][2]
    deadband: float = CONTROLLER["deadband"][2]
    pressure_rms: float = CONTROLLER["pressure_rms"][2]

    @property
    def dt(self) -> float:
        """The sample period [s]."""
        return 1.0 / self.rate


def _read(table: Any, name: str, schema, path: str, parse: Parse) -> dict[str, float]:
    where = f"{path}: [{name}]"
    if table is None:
        table = {}
    if not isinstance(table, dict):
        raise InputError(f"[{name}] must be a table, got {table!r}", path)
    vals: dict[str, float] = {}
    for key, raw in table.items():
        if key not in schema:
            raise unknown_key(key, schema, where)
        value, _ = entry(raw, f"{where} {key}")
        vals[key] = parse(value, schema[key][0], f"{where} {key}")
        may_be_zero = key in ("resolution", "delay", "deadband", "pressure_rms")
        if not (vals[key] >= 0 if may_be_zero else vals[key] > 0):
            raise InputError(
                f"{key} = {value!r} must be {'non-negative' if may_be_zero else 'positive'}",
                f"{where} {key}",
                f"{schema[key][1]}; default {_default(schema, key)}",
            )
    return vals


def _default(schema, key: str) -> str:
    d = schema[key][2]
    return "the drive's value" if d is None else f"{d:g} {schema[key][0]}".strip()


def read_feedback(
    sensor: Any, controller: Any, drive: dict[str, float], path: str, parse: Parse
) -> tuple[Sensor, Controller]:
    """The checked [sensor] and [controller] tables (defaults for missing tables and keys)."""
    s = _read(sensor, "sensor", SENSOR, path, parse)
    c = _read(controller, "controller", CONTROLLER, path, parse)
    c.setdefault("current_limit", drive["i_max"])
    c.setdefault("slew", drive["di_dt_max"])
    sen = Sensor(**s)
    ctl = Controller(**{k: c.get(k, v[2]) for k, v in CONTROLLER.items()})
    _check(sen, ctl, drive, path)
    _check_deadband(ctl, path)
    return sen, ctl


def _check(sen: Sensor, ctl: Controller, drive: dict[str, float], path: str) -> None:
    for name, rate in (("sensor", sen.rate), ("controller", ctl.rate)):
        if not MIN_RATE <= rate <= MAX_RATE:
            raise InputError(
                f"rate {rate:g} Hz is outside {MIN_RATE:g} .. {MAX_RATE:g} Hz",
                f"{path}: [{name}] rate",
                "the drive's modes lie near 0.5-1.3 kHz: sample at 10-100 kHz, e.g. 20 kHz",
            )
    ratio = sen.rate / ctl.rate
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise InputError(
            f"the sensor's {sen.rate:g} Hz is no whole multiple of the controller's "
            f"{ctl.rate:g} Hz",
            f"{path}: [sensor] rate",
            "sample the position at the controller rate or a multiple of it",
        )
    lag = sen.delay * ctl.rate
    if abs(lag - round(lag)) > 1e-6:
        raise InputError(
            f"delay {sen.delay * 1e6:g} us is no whole number of controller periods "
            f"({ctl.dt * 1e6:g} us)",
            f"{path}: [sensor] delay",
            f"e.g. {ctl.dt * 1e6:g} us (one sample) or 0",
        )
    if ctl.current_limit > drive["i_max"] * (1 + 1e-9):
        raise InputError(
            f"current_limit {ctl.current_limit * 1e3:g} mA exceeds the drive's i_max "
            f"{drive['i_max'] * 1e3:g} mA",
            f"{path}: [controller] current_limit",
            "at most i_max (the default)",
        )


def _check_deadband(ctl: Controller, path: str) -> None:
    if ctl.pressure_rms > 0 and ctl.deadband <= 0:
        raise InputError(
            "pressure_rms widens the deadband, and deadband is 0",
            f"{path}: [controller] pressure_rms",
            "set deadband too (e.g. 6), or leave pressure_rms out",
        )
