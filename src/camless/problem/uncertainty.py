"""The ``[uncertainty]`` table of a problem file: the declared spread of the drive and its inputs.

Each entry names an input and gives exactly one spread, and a ``source`` (why this spread)::

    E_c = { rel = 0.20, source = "..." }               # uniform, +-20 % of the nominal value
    m   = { rel = [-0.03, 0.02], source = "..." }      # uniform, asymmetric bounds
    c_q = { sigma_rel = 0.01, source = "..." }         # normal, sigma 1 % of the nominal value
    p_0 = { abs = "0.18 MPa", source = "..." }         # uniform, +-0.18 MPa
    timing_jitter = { sigma = "2 us", source = "..." } # normal, sigma 2 us
    oil_temperature = { range = ["40 degC", "100 degC"], source = "..." }  # uniform, absolute

Inputs: any [drive] parameter, and the inputs of ``INPUTS`` (supply-pressure offset and ripple,
oil temperature, timing of the table, amplifier gain and offset). The table's entries form the
*scheduled* case: the residual a controller that schedules on measured oil temperature and rail
pressure cannot see. A sub-table ``[uncertainty.unscheduled]`` overrides entries for the case of
one table over the whole range (typically ``oil_temperature = { range = [...] }``).

The supply ripple: the simulator takes p_0 as a constant parameter, so the ripple enters as a
static offset ``a sin(phase)`` with the phase uniform per sample (docs/robustness.md).
Like :mod:`camless.problem.oil` this module depends only on ``errors`` (and ``problem.oil``); the
quantity parser and the [drive] schema come in as arguments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from camless.errors import InputError
from camless.problem.oil import KELVIN_AT_0C, Parse, parse_temperature, unknown_key

# input: (SI unit, meaning, nominal) - nominal None: the problem's own value
INPUTS: dict[str, tuple[str, str, float | None]] = {
    "p_0": ("Pa", "supply pressure, static offset from the operating value", None),
    "p_0_ripple": ("Pa", "supply-pressure ripple amplitude (static offset a sin(phase))", 0.0),
    "oil_temperature": (
        "kelvin",
        "oil temperature around the operating value (differences in K)",
        None,
    ),
    "timing_offset": ("s", "static offset of the table against the crank", 0.0),
    "timing_jitter": ("s", "cycle-to-cycle jitter of the table against the crank", 0.0),
    "amp_gain": ("", "current amplifier gain error (the table's current times 1 + error)", 0.0),
    "amp_offset": ("A", "current amplifier offset", 0.0),
}
SPREADS = ("rel", "abs", "sigma_rel", "sigma", "range")
CASES = ("scheduled", "unscheduled")
NORMAL_SIGMAS = 6.0  # a normal draw is cut at +-6 sigma (u kept inside (1e-9, 1 - 1e-9))
_ABS_ONLY = {"timing_offset", "timing_jitter", "amp_gain", "amp_offset"}


@dataclass(frozen=True)
class Spread:
    """One declared spread. ``dist``: "uniform" (offset lo..hi), "normal" (offset sigma),
    "sine" (offset hi sin(2 pi u)), "range" (the value itself lo..hi). ``relative``: offsets are
    fractions of the nominal value (of p_0 for the ripple), else absolute SI."""

    name: str
    dist: str
    relative: bool
    lo: float
    hi: float
    sigma: float
    source: str
    frequency: float | None = None
    unit: str = ""  # SI unit of absolute offsets and bounds

    def describe(self) -> str:
        """The spread as a person reads it ("uniform +-20 %", "normal sigma 2e-06 s")."""
        unit = "%" if self.relative else {"kelvin": "K"}.get(self.unit, self.unit)
        k = 100.0 if self.relative else 1.0
        if self.dist == "normal":
            return f"normal, sigma {self.sigma * k:g} {unit}"
        if self.dist == "range":
            if self.name == "oil_temperature":
                return (
                    f"uniform {self.lo - KELVIN_AT_0C:g} .. {self.hi - KELVIN_AT_0C:g} C (absolute)"
                )
            return f"uniform {self.lo:g} .. {self.hi:g} (absolute)"
        if self.dist == "sine":
            return f"sine, amplitude {self.hi * k:g} {unit} (static, random phase)"
        if -self.lo == self.hi:
            return f"uniform +-{self.hi * k:g} {unit}".rstrip()
        return f"uniform {self.lo * k:+g} .. {self.hi * k:+g} {unit}".rstrip()


@dataclass(frozen=True)
class Uncertainty:
    """The declared cases: input name -> Spread, in file order."""

    cases: dict[str, dict[str, Spread]]

    def case(self, name: str, where: str = "--case") -> dict[str, Spread]:
        if name not in CASES:
            raise InputError(f"unknown case {name!r}", where, f"one of {', '.join(CASES)}")
        if name not in self.cases:
            raise InputError(
                f"the problem file declares no {name} case",
                where,
                "add [uncertainty.unscheduled], see problems/intake_4ws2em10.toml",
            )
        return self.cases[name]


def _numbers(raw: Any, where: str) -> tuple[float, float]:
    """A symmetric +-x (x >= 0) or a [lo, hi] pair of plain numbers."""
    vals = raw if isinstance(raw, list) else [raw]
    if len(vals) not in (1, 2) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals
    ):
        raise InputError(
            f"expected a number or a list [low, high] of two numbers, got {raw!r}",
            where,
            "e.g. rel = 0.2 (+-20 %) or rel = [-0.1, 0.05]",
        )
    return _bounds([float(v) for v in vals], raw, where)


def _bounds(vals: list[float], raw: Any, where: str) -> tuple[float, float]:
    if len(vals) == 1:
        if vals[0] < 0:
            raise InputError(
                f"a symmetric spread must not be negative, got {raw!r}",
                where,
                "give the half-width, or [low, high]",
            )
        return -vals[0], vals[0]
    if not vals[0] <= vals[1]:
        raise InputError(f"low bound above the high bound in {raw!r}", where)
    return vals[0], vals[1]


def _quantities(raw: Any, unit: str, where: str, parse: Parse) -> tuple[float, float]:
    vals = raw if isinstance(raw, list) else [raw]
    if len(vals) not in (1, 2):
        raise InputError(f"expected a quantity or a list [low, high] of two, got {raw!r}", where)
    return _bounds([parse(v, unit, where) for v in vals], raw, where)


def _spread(name: str, raw: Any, where: str, parse: Parse, unit: str, positive: bool) -> Spread:
    """One entry, checked: exactly one spread, a source, bounds that keep positive values so."""
    kind, source = _entry_kind(name, raw, where)
    lo, hi, sigma = _read_values(name, kind, raw[kind], where, parse, unit)
    dist = {
        "rel": "uniform",
        "abs": "uniform",
        "sigma_rel": "normal",
        "sigma": "normal",
        "range": "range",
    }[kind]
    relative = kind in ("rel", "sigma_rel")
    if name == "p_0_ripple":
        if dist != "uniform" or lo != -hi:
            raise InputError(
                "the ripple is an amplitude: give rel = fraction of p_0 or abs = "
                '"... MPa" (one number)',
                where,
            )
        dist = "sine"
    if positive:
        _check_positive(name, dist, relative, lo, hi, sigma, where)
    freq = None
    if "frequency" in raw:
        freq = parse(raw["frequency"], "Hz", f"{where} frequency")
    return Spread(name, dist, relative, lo, hi, sigma, source, freq, unit)


def _entry_kind(name: str, raw: Any, where: str) -> tuple[str, str]:
    """The one spread key of an entry and its source; the input-specific refusals."""
    if not isinstance(raw, dict):
        raise InputError(
            f'expected an inline table such as {{ rel = 0.1, source = "..." }}, got {raw!r}', where
        )
    allowed = SPREADS + ("source", "meaning") + (("frequency",) if name == "p_0_ripple" else ())
    for k in raw:
        if k not in allowed:
            raise unknown_key(k, allowed, where)
    given = [k for k in SPREADS if k in raw]
    if len(given) != 1:
        raise InputError(
            f"give exactly one spread ({', '.join(SPREADS)}), got {', '.join(given) or 'none'}",
            where,
        )
    source = raw.get("source")
    if not isinstance(source, str) or not source.strip():
        raise InputError(
            "entry has no 'source' (a reference or the reason for this spread)",
            where,
            'add source = "..."',
        )
    kind = given[0]
    if kind in ("rel", "sigma_rel") and name in _ABS_ONLY:
        raise InputError(
            f"{name} has no nominal value to be relative to",
            where,
            'give abs = "..." or sigma = "..." with a unit',
        )
    if name == "oil_temperature" and kind in ("rel", "sigma_rel"):
        raise InputError(
            "a relative spread of a temperature is not defined",
            where,
            'give abs = "5 K", sigma = "2 K" or range = ["40 degC", "100 degC"]',
        )
    if name == "oil_temperature" and kind in ("abs", "sigma") and "degC" in str(raw[kind]):
        raise InputError(
            f"{raw[kind]!r}: a temperature difference is given in K", where, 'e.g. abs = "5 K"'
        )
    return kind, source.strip()


def _read_values(
    name: str, kind: str, val: Any, where: str, parse: Parse, unit: str
) -> tuple[float, float, float]:
    """(low, high, sigma) of a spread value (fractions for rel / sigma_rel, else SI)."""
    if kind == "rel":
        return (*_numbers(val, where), 0.0)
    if kind == "abs":
        return (*_quantities(val, unit, where, parse), 0.0)
    if kind == "sigma_rel":
        return 0.0, 0.0, _numbers(val, where)[1]
    if kind == "sigma":
        sigma = parse(val, unit, where)
        if sigma < 0:
            raise InputError(f"sigma must not be negative, got {val!r}", where)
        return 0.0, 0.0, sigma
    if not (isinstance(val, list) and len(val) == 2):  # range: absolute bounds of the value
        raise InputError(f"range must be a list [low, high], got {val!r}", where)
    conv = (
        (lambda v: parse_temperature(v, where, parse))
        if name == "oil_temperature"
        else (lambda v: parse(v, unit, where))
    )
    return (*_bounds([conv(v) for v in val], val, where), 0.0)


def _check_positive(name, dist, relative, lo, hi, sigma, where) -> None:
    """A positive parameter must stay positive at every draw (relative spreads; absolute ones
    are checked against the nominal value when sampled)."""
    if not relative:
        return
    low = -NORMAL_SIGMAS * sigma if dist == "normal" else lo
    if not low > -1.0:
        raise InputError(
            f"the spread reaches {low * 100:g} % of {name}, which must stay positive",
            where,
            "a relative spread below 100 % (a normal sigma below "
            f"{100 / NORMAL_SIGMAS:.1f} %, cut at {NORMAL_SIGMAS:g} sigma)",
        )


def read_uncertainty(
    table: Any, path: str, parse: Parse, drive_schema: dict[str, tuple[str, str, str | None]]
) -> Uncertainty | None:
    """The checked [uncertainty] table (None if the file has none)."""
    if table is None:
        return None
    where = f"{path}: [uncertainty]"
    if not isinstance(table, dict):
        raise InputError(f"[uncertainty] must be a table, got {table!r}", path)
    scheduled = _read_case(
        {k: v for k, v in table.items() if k != "unscheduled"}, where, parse, drive_schema
    )
    cases = {"scheduled": scheduled}
    if "unscheduled" in table:
        sub = table["unscheduled"]
        if not isinstance(sub, dict):
            raise InputError(f"[uncertainty.unscheduled] must be a table, got {sub!r}", path)
        cases["unscheduled"] = {
            **scheduled,
            **_read_case(sub, f"{where}.unscheduled", parse, drive_schema),
        }
    return Uncertainty(cases)


def _read_case(table: dict, where: str, parse: Parse, drive_schema) -> dict[str, Spread]:
    known = list(drive_schema) + list(INPUTS)
    out: dict[str, Spread] = {}
    for key, raw in table.items():
        if key in INPUTS:
            unit, positive = INPUTS[key][0], key == "p_0"
        elif key in drive_schema:
            unit, positive = drive_schema[key][0], drive_schema[key][2] == "pos"
        else:
            raise unknown_key(key, known, where)
        out[key] = _spread(key, raw, f"{where} {key}", parse, unit, positive)
    return out
