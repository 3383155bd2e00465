"""Sets of ECU maps over a scheduling variable: one speed sweep per value of an axis.

An engine controller schedules its current maps (crank angle x speed) on what it measures: the
oil temperature (camless.campaigns.oil_maps) or the rail's supply pressure. A map set holds one
speed sweep per value of that variable, each in its own store; camless.io.sweep_store writes the
maps as one DCM file. The axis says how a controller takes a value between two maps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from camless.campaigns.sweep import SpeedStore, SweepResult, run_sweep, worst_exit_code
from camless.errors import InputError
from camless.problem.parameters import Problem

MAX_MAPS = 20  # maps in one set
PA_PER_KPA = 1e3
PA_PER_MPA = 1e6


@dataclass(frozen=True)
class MapAxis:
    """The scheduling variable of a map set.

    Attributes:
        name: what it is ("oil temperature", "supply pressure").
        option: the command-line option that gives its values.
        values: its values (SI, strictly increasing).
        label: a value's label in folder and map names ("40C", "6030kPa").
        text: a value as a reader reads it ("oil 40 C", "p_0 = 6.03 MPa abs").
        point: the problem at a value.
        between: how a controller takes a value between two maps (the DCM file's header).
        context: what all maps share, for the DCM file's header ("p_0 = 6 MPa abs").
    """

    name: str
    option: str
    values: tuple[float, ...]
    label: Callable[[float], str]
    text: Callable[[float], str]
    point: Callable[[Problem, float], Problem]
    between: str
    context: str = ""


def checked_values(values: Sequence[float], axis_name: str, option: str, label) -> tuple:
    """``values`` sorted, at most MAX_MAPS of them and no two with one label (InputError)."""
    vals = tuple(sorted(float(v) for v in values))
    if len(vals) > MAX_MAPS:
        raise InputError(
            f"{len(vals)} values of the {axis_name}: at most {MAX_MAPS} maps in one set",
            option,
            "split the range into sets",
        )
    labels = [label(v) for v in vals]
    shared = sorted({x for x in labels if labels.count(x) > 1})
    if shared:
        raise InputError(
            f"values of the {axis_name} share the map name {shared[0]!r} (names: "
            + ", ".join(labels)
            + ")",
            option,
            "space the values further apart",
        )
    return vals


def made(axis: MapAxis, prob: Problem) -> MapAxis:
    """``axis`` once every value's problem is made from ``prob`` (and so checked: the
    InputError of a value that gives no problem comes before any folder is claimed)."""
    for v in axis.values:
        axis.point(prob, v)
    return axis


def run_map_set(
    prob: Problem,
    rpms: Sequence[float],
    axis: MapAxis,
    store_of: Callable[[float], SpeedStore],
    on_value: Callable[[float, int, int], None] | None = None,
    **sweep_options,
) -> dict[float, SweepResult]:
    """One speed sweep per value of ``axis`` (the problem moved there by ``axis.point``), each
    into ``store_of(value)``; ``sweep_options`` go to :func:`camless.campaigns.sweep.run_sweep`.
    Every value's problem is made (and so checked) before the first sweep. Returns the results
    by value."""
    probs = {v: axis.point(prob, v) for v in axis.values}
    out = {}
    for k, v in enumerate(axis.values):
        if on_value:
            on_value(v, k, len(axis.values))
        out[v] = run_sweep(probs[v], rpms, store_of(v), **sweep_options)
    return out


def map_set_exit_code(results: dict[float, SweepResult]) -> int:
    """The worst exit code of the set's sweeps."""
    return worst_exit_code([res.exit_code for res in results.values()])


def pressure_label(p: float) -> str:
    """``6030kPa``: the label of a supply pressure [Pa] in folder and map names."""
    return f"{p / PA_PER_KPA:.0f}kPa"


def supply_pressure_axis(prob: Problem, pressures: Sequence[float]) -> MapAxis:
    """The axis of one map per supply pressure [Pa, absolute]: a controller that reads the
    rail pressure plays the map of the nearest pressure (docs/control.md, "A table per rail
    pressure", measures what that gives)."""
    option = "--supply-pressure"
    oil = "" if prob.oil is None else f"oil {prob.oil.temperature_C:g} C"
    axis = MapAxis(
        name="supply pressure",
        option=option,
        values=checked_values(pressures, "supply pressure", option, pressure_label),
        label=pressure_label,
        text=lambda p: f"p_0 = {p / PA_PER_MPA:g} MPa abs",
        point=lambda pr, p: pr.with_operating_point(p_0=p),
        between="a controller plays the map of the supply pressure nearest its reading",
        context=oil,
    )
    return made(axis, prob)
