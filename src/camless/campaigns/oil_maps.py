"""Maps scheduled on oil temperature: one speed sweep per temperature, and the controller's table
between two of them.

An engine controller measures the oil temperature and schedules its current tables on it. A
calibration holds one map (crank angle x speed) per temperature; the table at a temperature
between two maps is their linear interpolation in temperature, cell by cell: at every (crank
angle, speed) cell, ``i(T) = i_a + (T - T_a) / (T_b - T_a) (i_b - i_a)`` with ``T_a <= T <= T_b``
the two neighbouring map temperatures. :func:`interpolate_maps` does that for maps,
:func:`interpolate_tables` for the current tables of one speed (the cells of that speed's column
on the tables' own time grid). Outside the maps' range nothing is extrapolated (InputError).
docs/result-folders.md and docs/robustness.md give the validation at 3000 rpm / 6 MPa.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from camless.campaigns.map_sets import (
    PA_PER_MPA,
    MapAxis,
    checked_values,
    made,
    run_map_set,
)
from camless.campaigns.sweep import SpeedStore, SweepResult
from camless.errors import InputError
from camless.physics.oil import at_temperature
from camless.problem.oil import KELVIN_AT_0C
from camless.problem.parameters import Problem
from camless.simulation.current import CurrentTable

GRID_ATOL_S = 1e-12  # two tables share a time grid if their times agree to this


def celsius(T: float) -> float:
    """A temperature [K] in degrees Celsius (names of folders and maps)."""
    return round(T - KELVIN_AT_0C, 9)


def temperature_label(T: float) -> str:
    """``40C``: the label of a temperature [K] in folder and map names."""
    return f"{celsius(T):g}C".replace("-", "m").replace(".", "p")


def _bracket(temperatures: Sequence[float], T: float) -> tuple[int, float]:
    """Index k and weight w with T = (1 - w) T_k + w T_{k+1} (temperatures increasing)."""
    Ts = np.asarray(temperatures, dtype=float)
    if len(Ts) < 1 or np.any(np.diff(Ts) <= 0):
        raise InputError("the map temperatures must increase strictly", "oil maps")
    if not Ts[0] <= T <= Ts[-1]:
        raise InputError(
            f"oil temperature {celsius(T):g} C is outside the maps' "
            f"{celsius(Ts[0]):g} .. {celsius(Ts[-1]):g} C",
            "oil maps",
            "a controller's table is interpolated between maps, never extrapolated",
        )
    if len(Ts) == 1:
        return 0, 0.0
    k = int(min(np.searchsorted(Ts, T, side="right") - 1, len(Ts) - 2))
    return k, float((T - Ts[k]) / (Ts[k + 1] - Ts[k]))


def interpolate_maps(
    temperatures: Sequence[float], maps: Sequence[np.ndarray], T: float
) -> np.ndarray:
    """The map at oil temperature T [K]: cell by cell linear in temperature between the two
    neighbouring maps (``maps[k]`` holds at ``temperatures[k]`` [K], all of one shape)."""
    arrays = [np.asarray(m, dtype=float) for m in maps]
    if len(arrays) != len(temperatures) or len({a.shape for a in arrays}) != 1:
        raise InputError("one map of one shape per temperature is needed", "oil maps")
    k, w = _bracket(temperatures, T)
    if w == 0.0:
        return arrays[k].copy()
    return (1.0 - w) * arrays[k] + w * arrays[k + 1]


def interpolate_tables(tables: dict[float, CurrentTable], T: float) -> CurrentTable:
    """The current table at oil temperature T [K] from tables of one speed at other
    temperatures (keys [K]) on one time grid: :func:`interpolate_maps` of their currents."""
    temps = sorted(tables)
    t = tables[temps[0]].t
    for Tk in temps:
        if len(tables[Tk].t) != len(t) or not np.allclose(tables[Tk].t, t, 0, GRID_ATOL_S):
            raise InputError(
                "the tables do not share a time grid",
                "oil maps",
                "interpolate the tables of one speed and one --sample",
            )
    i = interpolate_maps(temps, [tables[Tk].i for Tk in temps], T)
    return CurrentTable(t.copy(), i)


def oil_axis(prob: Problem, temperatures: Sequence[float]) -> MapAxis:
    """The axis of one map per oil temperature [K] (the problem moved there by
    :func:`camless.physics.oil.at_temperature`; InputError without an [oil] table)."""
    option = "--oil-temperature"
    if prob.oil is None:
        raise InputError(
            f"{option} needs an [oil] table in the problem file",
            prob.path,
            "add an [oil] table, see problems/intake_4ws2em10.toml",
        )
    axis = MapAxis(
        name="oil temperature",
        option=option,
        values=checked_values(temperatures, "oil temperature", option, temperature_label),
        label=temperature_label,
        text=lambda T: f"oil {celsius(T):g} C",
        point=at_temperature,
        between="between two temperatures a controller interpolates each cell linearly in "
        "temperature",
        context=f"p_0 = {prob.scenario.p_0 / PA_PER_MPA:g} MPa abs",
    )
    return made(axis, prob)


def run_oil_sweep(
    prob: Problem,
    rpms: Sequence[float],
    temperatures: Sequence[float],
    store_of: Callable[[float], SpeedStore],
    on_temperature: Callable[[float, int, int], None] | None = None,
    **sweep_options,
) -> dict[float, SweepResult]:
    """One speed sweep per oil temperature [K] (:func:`oil_axis`), each into
    ``store_of(T)``; ``sweep_options`` go to :func:`camless.campaigns.sweep.run_sweep`.
    Returns the results by temperature."""
    axis = oil_axis(prob, temperatures)
    return run_map_set(prob, rpms, axis, store_of, on_temperature, **sweep_options)
