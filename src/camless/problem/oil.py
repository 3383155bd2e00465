"""The ``[oil]`` table of a problem file: which oil fills the drive, and at what temperature the
``[drive]`` values hold.

Keys (every entry a value with its unit, or an inline table ``{ value, meaning, source }``):

* ``grade``: an ISO VG grade (``"ISO VG 46"``) standing for typical 40 / 100 C kinematic
  viscosities of a mineral oil of viscosity index ~100 (``ISO_VG``); or
* ``nu_40`` and ``nu_100``: kinematic viscosity at 40 and 100 C (``"46 mm^2/s"``); given with a
  grade they override it;
* ``T_ref``: the oil temperature at which the file's [drive] values hold (``"40 degC"``);
* ``thermal_expansion``: volumetric expansion coefficient alpha [1/K] (density
  rho(T) = rho(T_ref) / (1 + alpha (T - T_ref)));
* ``E_c_temperature_coefficient``: relative change of the effective bulk modulus per kelvin
  beta_E [1/K] (E_c(T) = E_c(T_ref) exp(beta_E (T - T_ref))).

Which drive parameters follow the oil, and why, is :mod:`camless.physics.oil` and
docs/robustness.md. This module only reads and checks; it depends on nothing above ``errors``:
the quantity parser comes in as an argument from :mod:`camless.problem.parameters`.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from camless.errors import InputError

KELVIN_AT_0C = 273.15
# typical kinematic viscosities [mm^2/s] at 40 / 100 C of ISO VG mineral oils of viscosity index
# ~100 (e.g. Shell Tellus S2 M datasheet: VG 22 4.3, VG 32 5.4, VG 46 6.8, VG 68 8.7, VG 100 11.1)
ISO_VG = {22: (22.0, 4.3), 32: (32.0, 5.4), 46: (46.0, 6.8), 68: (68.0, 8.7), 100: (100.0, 11.1)}
# temperatures a problem file may name [K]: the Walther fit of 40 / 100 C data is used from
# about the pour point of a VG 46 oil to above its normal service range
T_RANGE = (KELVIN_AT_0C - 30.0, KELVIN_AT_0C + 150.0)

Parse = Callable[[Any, str, str], float]

# key: (SI unit, meaning)
OIL: dict[str, tuple[str, str]] = {
    "grade": ("", 'ISO VG viscosity grade, e.g. "ISO VG 46"'),
    "nu_40": ("m^2/s", "kinematic viscosity at 40 C"),
    "nu_100": ("m^2/s", "kinematic viscosity at 100 C"),
    "T_ref": ("kelvin", "oil temperature at which the [drive] values hold"),
    "thermal_expansion": ("1/kelvin", "volumetric thermal expansion coefficient of the oil"),
    "E_c_temperature_coefficient": ("1/kelvin", "relative change of E_c per kelvin"),
}


@dataclass(frozen=True)
class Oil:
    """The drive's oil in SI: viscosities [m^2/s] at 40 and 100 C, the reference temperature of
    the [drive] values and the temperature they are at now [K], and the thermal coefficients."""

    nu_40: float
    nu_100: float
    T_ref: float
    thermal_expansion: float
    E_c_temperature_coefficient: float
    temperature: float  # K: the oil temperature the problem's [drive] values are at

    @property
    def temperature_C(self) -> float:
        return self.temperature - KELVIN_AT_0C


def unknown_key(key: str, known, where: str) -> InputError:
    """An unknown key, with the nearest known one as the hint."""
    near = difflib.get_close_matches(key, list(known), n=1)
    hint = f"did you mean '{near[0]}'?" if near else f"valid keys: {', '.join(sorted(known))}"
    return InputError(f"unknown key '{key}'", where, hint)


def entry(raw: Any, where: str, extra: tuple[str, ...] = ()) -> tuple[Any, dict]:
    """The value of an entry (plain, or an inline table with value / meaning / source) and the
    inline table's other keys."""
    if not isinstance(raw, dict):
        return raw, {}
    allowed = ("value", "meaning", "source") + extra
    for k in raw:
        if k not in allowed:
            raise unknown_key(k, allowed, where)
    if "value" not in raw:
        raise InputError("entry has no 'value'", where)
    return raw["value"], {k: v for k, v in raw.items() if k != "value"}


def parse_temperature(text: Any, where: str, parse: Parse) -> float:
    """An oil temperature [K] from "70 degC", "343 K" or a bare number (degrees Celsius)."""
    if isinstance(text, str) and re.fullmatch(r"\s*[+-]?\d+(\.\d*)?\s*", text):
        text = float(text)
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text) + KELVIN_AT_0C
    else:
        s = str(text).strip()
        s = re.sub(r"(?<=[\d\s])(C|°C|celsius)$", " degC", s)
        value = parse(s, "kelvin", where)
    lo, hi = T_RANGE
    if not lo <= value <= hi:
        raise InputError(
            f"oil temperature {value - KELVIN_AT_0C:g} C is outside "
            f"{lo - KELVIN_AT_0C:g} .. {hi - KELVIN_AT_0C:g} C",
            where,
            'give it in degrees Celsius, e.g. "70 degC" or 70',
        )
    return value


def _grade(raw: Any, where: str) -> tuple[float, float]:
    m = re.fullmatch(r"\s*(?:ISO\s*)?VG\s*(\d+)\s*", str(raw), re.IGNORECASE)
    if m is None or int(m.group(1)) not in ISO_VG:
        raise InputError(
            f"unknown grade {raw!r}",
            where,
            f"one of {', '.join(f'ISO VG {g}' for g in ISO_VG)}, or give nu_40 and nu_100",
        )
    nu40, nu100 = ISO_VG[int(m.group(1))]
    return nu40 * 1e-6, nu100 * 1e-6


def read_oil(table: Any, path: str, parse: Parse) -> Oil | None:
    """The checked [oil] table (None if the file has none)."""
    if table is None:
        return None
    where = f"{path}: [oil]"
    if not isinstance(table, dict):
        raise InputError(f"[oil] must be a table, got {table!r}", path)
    vals: dict[str, float] = {}
    for key, raw in table.items():
        w = f"{where} {key}"
        if key not in OIL:
            raise unknown_key(key, OIL, where)
        value, _ = entry(raw, w)
        if key == "grade":
            vals["nu_40"], vals["nu_100"] = _grade(value, w)
        elif key == "T_ref":
            vals[key] = parse_temperature(value, w, parse)
        else:
            vals[key] = parse(value, OIL[key][0], w)
    for key in ("nu_40", "nu_100"):  # explicit viscosities override the grade's
        if key in table:
            vals[key] = parse(entry(table[key], f"{where} {key}")[0], "m^2/s", f"{where} {key}")
    missing = [
        k
        for k in ("nu_40", "nu_100", "T_ref", "thermal_expansion", "E_c_temperature_coefficient")
        if k not in vals
    ]
    if missing:
        raise InputError(
            f"missing key(s): {', '.join(missing)}",
            where,
            "see the [oil] table of problems/intake_4ws2em10.toml (a grade stands "
            "for nu_40 and nu_100)",
        )
    if not vals["nu_40"] > vals["nu_100"] > 0:
        raise InputError(
            f"nu_40 = {vals['nu_40'] * 1e6:g} mm^2/s must exceed nu_100 = "
            f"{vals['nu_100'] * 1e6:g} mm^2/s > 0 (oil thins as it warms)",
            where,
        )
    if not 0 <= vals["thermal_expansion"] < 0.01:
        raise InputError(
            f"thermal_expansion = {vals['thermal_expansion']:g} 1/K is not an oil's "
            "(mineral oils: about 7e-4 1/K)",
            f"{where} thermal_expansion",
        )
    if not -0.05 < vals["E_c_temperature_coefficient"] <= 0.0:
        raise InputError(
            f"E_c_temperature_coefficient = {vals['E_c_temperature_coefficient']:g}"
            " 1/K must lie in -0.05 .. 0 (the bulk modulus falls as oil warms)",
            f"{where} E_c_temperature_coefficient",
        )
    return Oil(temperature=vals["T_ref"], **vals)
