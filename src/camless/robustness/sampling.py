"""Drawing drives from the declared uncertainty, and building a drawn drive.

A sample is one value per declared input (:mod:`camless.problem.uncertainty`), drawn from a
scrambled Halton sequence (``scipy.stats.qmc``; same seed, same samples) and mapped through each
spread's quantile function. A drawn drive is an ordinary :class:`Problem` with changed values and
a changed current table, run by the one exact simulator:

* ``oil_temperature`` moves the oil-dependent [drive] values (:func:`camless.physics.oil.at_temperature`);
* a [drive] input multiplies its parameter by value / nominal after that, so a drawn viscous
  friction keeps the temperature's effect;
* ``p_0`` and ``p_0_ripple`` add up to the supply pressure of the run;
* ``timing_offset`` and ``timing_jitter`` shift the table in time (later for positive values);
* ``amp_gain`` and ``amp_offset`` map the table's current i to (1 + gain) i + offset.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.special import ndtr, ndtri

from camless.errors import InputError
from camless.physics.oil import at_temperature
from camless.problem.parameters import DRIVE, Problem
from camless.problem.uncertainty import INPUTS, NORMAL_SIGMAS, Spread
from camless.simulation.current import CurrentTable

_U_EDGE = ndtr(-NORMAL_SIGMAS)  # normal draws are cut at +-NORMAL_SIGMAS sigma
OAT_SIGMAS = 2.0  # one-at-a-time bounds of a normal spread: +-2 sigma (95.4 %)


def nominal_value(prob: Problem, name: str) -> float:
    """The nominal value of an input: the drive's, the supply pressure, the oil temperature [K]
    (T_ref without [oil]), or the neutral value of a table input."""
    if name in prob.drive:
        return float(prob.drive[name])
    if name == "p_0":
        return float(prob.scenario.p_0)
    if name == "oil_temperature":
        if prob.oil is None:
            raise InputError(
                "[uncertainty] oil_temperature needs an [oil] table",
                prob.path,
                "add an [oil] table, see problems/intake_4ws2em10.toml",
            )
        return float(prob.oil.temperature)
    return float(INPUTS[name][2])


def spread_value(sp: Spread, u: np.ndarray, nominal: float, p_0: float) -> np.ndarray:
    """Input values for unit-interval draws u under spread sp (nominal: the input's own)."""
    u = np.asarray(u, dtype=float)
    if sp.dist == "range":
        return sp.lo + u * (sp.hi - sp.lo)
    if sp.dist == "normal":
        off = sp.sigma * ndtri(np.clip(u, _U_EDGE, 1.0 - _U_EDGE))
    elif sp.dist == "sine":
        off = sp.hi * np.sin(2.0 * np.pi * u)
    else:
        off = sp.lo + u * (sp.hi - sp.lo)
    base = p_0 if sp.name == "p_0_ripple" else nominal
    return nominal + off * base if sp.relative else nominal + off


def spread_moments(sp: Spread, nominal: float, p_0: float) -> tuple[float, float, float, float]:
    """Mean, standard deviation and the bounds (lowest, highest) of the value a spread draws
    (nominal: the input's own; a normal spread's bounds are its cut at NORMAL_SIGMAS)."""
    if sp.dist == "range":
        return 0.5 * (sp.lo + sp.hi), (sp.hi - sp.lo) / np.sqrt(12.0), sp.lo, sp.hi
    if sp.dist == "normal":
        mean, std, lo, hi = 0.0, sp.sigma, -NORMAL_SIGMAS * sp.sigma, NORMAL_SIGMAS * sp.sigma
    elif sp.dist == "sine":
        mean, std, lo, hi = 0.0, sp.hi / np.sqrt(2.0), -sp.hi, sp.hi
    else:
        mean, std, lo, hi = 0.5 * (sp.lo + sp.hi), (sp.hi - sp.lo) / np.sqrt(12.0), sp.lo, sp.hi
    base = (p_0 if sp.name == "p_0_ripple" else nominal) if sp.relative else 1.0
    return nominal + mean * base, std * base, nominal + lo * base, nominal + hi * base


def draw(prob: Problem, spreads: dict[str, Spread], n: int, seed: int) -> np.ndarray:
    """n samples (rows) of the inputs of ``spreads`` (columns, in their order)."""
    names = list(spreads)
    if not names:
        raise InputError(
            "the uncertainty case declares no input", prob.path, "add entries to [uncertainty]"
        )
    from scipy.stats import qmc  # scipy.stats costs ~1 s to import: only where drawn

    u = qmc.Halton(d=len(names), scramble=True, seed=np.random.default_rng(seed)).random(n)
    p_0 = prob.scenario.p_0
    cols = [
        spread_value(spreads[k], u[:, j], nominal_value(prob, k), p_0) for j, k in enumerate(names)
    ]
    for k, col in zip(names, cols):
        if (k in DRIVE and DRIVE[k][2] == "pos" or k == "p_0") and not np.all(col > 0):
            raise InputError(
                f"the spread of {k} draws values <= 0 (lowest {col.min():g} "
                f"{DRIVE.get(k, ('Pa',))[0]})",
                f"{prob.path}: [uncertainty] {k}",
                "narrow the spread; it must keep the parameter positive",
            )
    return np.column_stack(cols)


def one_at_a_time(
    prob: Problem, spreads: dict[str, Spread]
) -> tuple[list[tuple[str, str]], np.ndarray]:
    """Rows with every input nominal but one at its low or high bound (uniform and range: the
    bounds; normal: +-OAT_SIGMAS sigma; ripple: +-amplitude); labels (input, "low"/"high")."""
    names = list(spreads)
    p_0 = prob.scenario.p_0
    nominal = np.array([nominal_value(prob, k) for k in names])
    u_bounds = (ndtr(-OAT_SIGMAS), ndtr(OAT_SIGMAS))
    labels, rows = [], []
    for j, k in enumerate(names):
        sp = spreads[k]
        us = {"normal": u_bounds, "sine": (0.75, 0.25)}.get(sp.dist, (0.0, 1.0))
        for side, u in zip(("low", "high"), us):
            row = nominal.copy()
            row[j] = float(spread_value(sp, np.array([u]), nominal[j], p_0)[0])
            labels.append((k, side))
            rows.append(row)
    return labels, np.array(rows)


def nominal_row(prob: Problem, names: list[str]) -> np.ndarray:
    """Every input at its nominal value (the drive of the problem file itself)."""
    return np.array([nominal_value(prob, k) for k in names])


def drawn_drive(
    prob: Problem, table: CurrentTable, names: list[str], row: np.ndarray
) -> tuple[Problem, CurrentTable]:
    """The problem and current table of one sample (every input at its value in ``row``)."""
    x = dict(zip(names, (float(v) for v in row)))
    factors = {k: x[k] / prob.drive[k] for k in names if k in prob.drive}
    out = prob
    if "oil_temperature" in x:
        out = at_temperature(out, x["oil_temperature"])
    if factors:
        drive = dict(out.drive)
        for k, f in factors.items():
            drive[k] *= f
        out = replace(out, drive=drive)
    p_0 = x.get("p_0", prob.scenario.p_0) + x.get("p_0_ripple", 0.0)
    if p_0 != out.scenario.p_0:
        out = out.with_operating_point(p_0=p_0)
    shift = x.get("timing_offset", 0.0) + x.get("timing_jitter", 0.0)
    gain, offset = x.get("amp_gain", 0.0), x.get("amp_offset", 0.0)
    if shift or gain or offset:
        table = CurrentTable(table.t + shift, table.i * (1.0 + gain) + offset)
    return out, table
