"""The ``camless`` command (typer, rich tables): parse the options, call the library, print.

The work of each command is a library function: ``simulate`` -> camless.simulation.run,
``optimise`` / ``lift-figure`` -> camless.optimisation.pipeline, ``sweep`` ->
camless.campaigns.sweep, ``min-pressure`` -> camless.campaigns.pressure, ``pareto`` ->
camless.campaigns.pareto, ``min-energy`` -> camless.campaigns.least_energy, ``calibrate`` ->
camless.physics.calibration; result folders, their names and titles -> camless.io.report.

Every command runs inside :func:`_guarded`, the one place that turns a
:class:`camless.errors.CamlessError` into its message on stderr and its exit code (see
``camless/errors.py``), and Ctrl-C into exit 130. The option parsers (:func:`parse_pressure`,
:func:`parse_rpm`, :func:`parse_velocity`, :func:`parse_sample`, :func:`operating_point`,
:func:`limits_point`) are shared by all commands.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from camless.campaigns.adaptation import DEFAULT_GAIN, MC_CYCLES, Drift, Law, adapted_monte_carlo
from camless.campaigns.adaptation import adapt as run_adaptation
from camless.campaigns.closed_loop import closed_loop
from camless.campaigns.comparison import compare as run_comparison
from camless.campaigns.least_energy import FACTORS as LEAST_ENERGY_FACTORS
from camless.campaigns.least_energy import check_factors, least_energy_pressure
from camless.campaigns.map_sets import map_set_exit_code, run_map_set, supply_pressure_axis
from camless.campaigns.oil_maps import celsius, oil_axis
from camless.campaigns.pareto import MAX_POINTS, MIN_POINTS, pareto_front
from camless.campaigns.pressure import pressure_curve
from camless.campaigns.robust_price import (
    DEFAULT_FRACTIONS,
    DEFAULT_PRICE_SAMPLES,
    check_fractions,
    price_of_robustness,
)
from camless.campaigns.sweep import parse_rpm_list, run_sweep
from camless.control.loop import Runner, command_run
from camless.errors import CamlessError, InfeasibleError, InputError, SolverError, ValidationFailed
from camless.io import report
from camless.io.adaptation import result_files as adaptation_files
from camless.io.comparison import adapted_strategy, strategy_of
from camless.io.comparison import result_files as comparison_files
from camless.io.controller import (
    is_closed_loop,
    read_controller,
)
from camless.io.folders import make_result_dir
from camless.io.identification import (
    check_record_target,
    identification_files,
    read_record,
    write_record,
)
from camless.io.report import default_out_dir
from camless.io.results import write_result_dir
from camless.io.robust_price import write_price
from camless.io.robustness import result_files as robustness_files
from camless.io.sweep_store import MAP_SET_DCM, FolderStore, map_set_store, write_map_set
from camless.io.tables import array_table
from camless.io.tolerances import result_files as tolerance_files
from camless.optimisation import pipeline
from camless.optimisation.pipeline import DEFAULT_SAMPLE
from camless.optimisation.scenarios import OBJECTIVES
from camless.physics import calibration
from camless.physics.oil import at_temperature
from camless.physics.timing import window_time
from camless.problem.oil import parse_temperature
from camless.problem.parameters import Problem, load_problem, parse_quantity
from camless.robustness.block import (
    DEFAULT_OPTIMISE_SAMPLES,
    DEFAULT_SWEEP_SAMPLES,
    robustness_block,
)
from camless.robustness.design import (
    DEFAULT_SAMPLES,
    DEFAULT_SCENARIOS,
    DEFAULT_TARGET_RATE,
    robust_optimise,
    scaled_spreads,
)
from camless.robustness.design import summary as robust_summary
from camless.robustness.identify import DEFAULT_MAX_ITER as DEFAULT_IDENTIFY_ITER
from camless.robustness.identify import identified_optimum, record_of_run
from camless.robustness.identify import identify as run_identify
from camless.robustness.montecarlo import monte_carlo
from camless.robustness.tolerance import BISECT_STEPS as TOLERANCE_BISECTIONS
from camless.robustness.tolerance import LEVELS as TOLERANCE_LEVELS
from camless.robustness.tolerance import held_tolerances
from camless.simulation.current import current_rows
from camless.simulation.run import STEP, CommandRun, command_table, simulate_command

app = typer.Typer(
    name="camless",
    help="Coil-current design for an electrohydraulic camless valve drive. "
    'Pressures are absolute; give every value with its unit ("6 MPa", "60 bar").',
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts hold units in [brackets]; print them verbatim
)
out_console = Console(highlight=False)
err_console = Console(stderr=True, highlight=False)


# ---------------------------------------------------------------------------------------------
# shared helpers
def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def parse_pressure(text: str, where: str = "--supply-pressure") -> float:
    """Absolute pressure [Pa] from "6MPa", "6 MPa", "60 bar" (a bare number is rejected)."""
    if _number(text.strip()) is not None:
        raise InputError(
            f"{text.strip()!r} has no unit; expected an absolute pressure",
            where,
            f'"{text.strip()} MPa" or "{text.strip()} bar"',
        )
    return parse_quantity(text, "Pa", where)


def parse_rpm(text: str, where: str = "--rpm") -> float:
    """Engine speed [rpm] from "3000", "3000 rpm", "50 rps" or "50 rev/s"; a frequency without an
    angle ("50 Hz", "50 1/s") is refused as ambiguous (see
    camless.problem.parameters.parse_quantity)."""
    num = _number(text.strip())
    return parse_quantity(text if num is None else num, "rpm_engine", where)


def operating_point(prob: Problem, rpm: str | None, supply_pressure: str | None) -> Problem:
    """The problem at the speed / supply pressure given on the command line (None: the file's)."""
    return prob.with_operating_point(
        rpm=None if rpm is None else parse_rpm(rpm),
        p_0=None if supply_pressure is None else parse_pressure(supply_pressure),
    )


def _guarded(fn):
    """Run a command: CamlessError -> message on stderr and its exit code; Ctrl-C -> 130."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except CamlessError as err:
            typer.echo(f"camless: error: {err}", err=True)
            raise typer.Exit(err.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("camless: interrupted", err=True)
            raise typer.Exit(130) from None

    return wrapper


def command(**kwargs):
    """``@app.command`` with the shared error handling."""

    def deco(fn):
        return app.command(**kwargs)(_guarded(fn))

    return deco


def _fmt(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value * scale:.{digits}f}"


def _table(title: str, rows: list[tuple[str, str, str]]) -> Table:
    tab = Table(title=title, title_justify="left")
    tab.add_column("figure")
    tab.add_column("value", justify="right")
    tab.add_column("unit / note")
    for r in rows:
        tab.add_row(*r)
    return tab


# ---------------------------------------------------------------------------------------------
ProblemArg = Annotated[
    Path,
    typer.Argument(
        help="problem file (TOML), e.g. problems/intake_4ws2em10.toml", show_default=False
    ),
]
RpmOpt = Annotated[
    str | None,
    typer.Option(
        "--rpm",
        help='engine speed [rpm], e.g. 3000 or "3000 rpm" (default: the problem file\'s)',
        show_default=False,
    ),
]
PressureOpt = Annotated[
    str | None,
    typer.Option(
        "--supply-pressure",
        help='supply pressure p_0, absolute, with unit: "6MPa", "6 MPa", '
        '"60 bar" (default: the problem file\'s)',
        show_default=False,
    ),
]
PressureSetOpt = Annotated[
    str | None,
    typer.Option(
        "--supply-pressure",
        help='supply pressure p_0, absolute, with unit: "6MPa", "6 MPa", "60 bar" (default: the '
        'problem file\'s); a range "5.97MPa:6.03MPa:0.03MPa" or a list "5.97MPa,6MPa" (each '
        "with its unit): one sweep per pressure and the maps as one DCM set",
        show_default=False,
    ),
]
OilTempOpt = Annotated[
    str | None,
    typer.Option(
        "--oil-temperature",
        help='oil temperature, e.g. 70 or "70 degC" (bare number: C); the '
        "[oil] table's drive values are scaled to it (default: the [oil] table's T_ref)",
        show_default=False,
    ),
]


RobustnessOpt = Annotated[
    int,
    typer.Option(
        "--robustness",
        min=0,
        max=100_000,
        help="Monte Carlo samples of the problem's scheduled [uncertainty] run on the result's "
        "current table (summary.json's robustness block); 0 skips it. Default: "
        f"{DEFAULT_OPTIMISE_SAMPLES} for optimise, {DEFAULT_SWEEP_SAMPLES} per sweep speed "
        "(about the cost of the solve)",
    ),
]
RobustnessSeedOpt = Annotated[
    int,
    typer.Option("--robustness-seed", min=0, help="seed of the robustness samples' draws"),
]


def oil_point(prob: Problem, oil_temperature: str | None) -> Problem:
    """The problem at the oil temperature given on the command line (None: the file's)."""
    if oil_temperature is None:
        return prob
    return at_temperature(
        prob, parse_temperature(oil_temperature, "--oil-temperature", parse_quantity)
    )


MaxEnergyOpt = Annotated[
    str | None,
    typer.Option(
        "--max-energy",
        help='largest supply energy per valve event (integral of p_0 Q_S), e.g. "6 J" or 6 [J]: '
        "a constraint of the NLP (default: the problem's [ocp] max_energy, 0 = none)",
        show_default=False,
    ),
]
EnergyWeightOpt = Annotated[
    float | None,
    typer.Option(
        "--energy-weight",
        min=0.0,
        help="weight of the supply energy per event (over the stroke energy p_0 A y_max) in the "
        "objective, against TA over its rectangle (default: [ocp] energy_weight, 0 = none)",
        show_default=False,
    ),
]
ForceOpt = Annotated[
    bool,
    typer.Option(
        "--force",
        help="replace --out even if it is a folder that is not a camless result (never a "
        "file, the current or the home folder)",
    ),
]


@command()
def simulate(
    problem: ProblemArg,
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    oil_temperature: OilTempOpt = None,
    command_: Annotated[
        str,
        typer.Option(
            "--command",
            help="coil current: 'step' (full +i_max / -i_max, switching times tuned so "
            "that lift-off is at 0 and seating at the window end), a CSV file with a time column "
            "t_s / t_ms / t_us [s / ms / us, 0 = lift-off] and current_A / current_mA [A / mA], "
            "or a closed-loop result folder (optimise --closed-loop): its controller in the loop",
        ),
    ] = STEP,
    sensor_seed: Annotated[
        int,
        typer.Option(
            "--sensor-seed", min=0, help="seed of a closed loop's or a --record's sensor noise"
        ),
    ] = 0,
    record: Annotated[
        Path | None,
        typer.Option(
            "--record",
            help="also write the run's lift as the [sensor] reads it (rate, noise seeded by "
            "--sensor-seed, resolution) to this record CSV (t_s, lift_m), for camless identify",
            show_default=False,
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="result folder (default: results/<problem>/<rpm>rpm_<p0>MPa/); replaced "
            "atomically",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
) -> None:
    """Simulate the exact drive for a current command (step or CSV table).

    Writes trajectory.csv, current.csv, summary.json and lift.png into the result folder.
    """
    prob = operating_point(oil_point(load_problem(problem), oil_temperature), rpm, supply_pressure)
    out_dir = default_out_dir(prob) if out is None else out
    report.check_out(out_dir, force=force)
    if record is not None:
        check_record_target(record)
    with err_console.status("reading the command ...") as status:
        if is_closed_loop(Path(command_)):
            des = read_controller(command_, prob)
            status.update("simulating the closed loop ...")
            run = command_run(prob, des, sensor_seed, f"closed loop {Path(command_).name}")
        else:
            run = simulate_command(
                prob, command_, progress=lambda text: status.update(text + " ...")
            )
    with err_console.status("writing results ..."):
        report.write_result(out_dir, run, force=force)
        if record is not None:
            write_record(record, record_of_run(prob, run.table, run.run, sensor_seed))
    out_console.print(_table(report.run_title(run), run_rows(run)))
    out_console.print(
        f"results: {out_dir}/ (trajectory.csv, current.csv, summary.json, lift.png)", markup=False
    )
    if record is not None:
        out_console.print(f"record: {record} (the command played: {out_dir}/current.csv)")


def energy_rows(fig: dict) -> list[tuple[str, str, str]]:
    """The energy rows of a printed table, from an exact simulation's figures (docs/energy.md)."""
    coil = fig["E_coil_J"]
    return [
        (
            "supply energy per event",
            _fmt(fig["E_supply_J"]),
            f"J (returned {_fmt(fig['E_return_J'])} J; pilot stage not counted)",
        ),
        (
            "throttling / piston work",
            f"{_fmt(fig['E_throttle_J'])} / {_fmt(fig['W_piston_J'])}",
            f"J (leakage {_fmt(fig['E_leak_J'])} J, balance residual "
            f"{_fmt(fig['E_balance_residual_J'], 1e3)} mJ)",
        ),
        (
            "coil energy per event",
            _fmt(coil, 1e3),
            "mJ (i^2 R_c)" if coil is not None else "no R_c",
        ),
        (
            "hydraulic power per valve",
            _fmt(fig["P_valve_W"], 1, 1),
            f"W ({fig['valves']} valves: {_fmt(fig['P_engine_W'] * 1e-3, 1, 2)} kW)",
        ),
    ]


def run_rows(run: CommandRun) -> list[tuple[str, str, str]]:
    """The printed table of a simulated command."""
    d, sc = run.prob.drive, run.prob.scenario
    fig = run.figures
    ms = 1e3
    cav = "CAVITATION" if fig["cavitation"] else "no cavitation"
    rows = [
        ("window T", _fmt(fig["window_s"], ms), f"ms ({sc.window_deg:g} deg at {sc.rpm:g} rpm)"),
        ("lift-off", _fmt(fig["liftoff_s"], ms), "ms after window start"),
        ("seating", _fmt(fig["seating_s"], ms), "ms after window start"),
        ("seat impact velocity", _fmt(fig["seat_velocity_mps"]), f"m/s (limit {sc.v_seat_max:g})"),
        (
            "buffer impact velocity",
            _fmt(fig["buffer_velocity_mps"]),
            f"m/s (limit {sc.v_buffer_max:g}, {fig['buffer_hits']} hit(s))",
        ),
        ("time-area TA", _fmt(fig["ta_m2s"], 1e6), "mm^2 s"),
        ("TA / TA_cam", _fmt(fig["ta_ratio"]), "harmonic cam, same window and lift"),
        (
            "TA / TA_ceiling",
            _fmt(fig["ta_ceiling_ratio"]),
            f"flow-limited ceiling, piston speed {fig['max_piston_speed_mps']:.2f} m/s",
        ),
        (
            "lowest chamber pressure",
            _fmt(fig["min_pressure_Pa"], 1e-6),
            f"MPa abs, {cav} (p_min {d['p_min'] / 1e6:g} MPa)",
        ),
        ("highest chamber pressure", _fmt(fig["max_pressure_Pa"], 1e-6), "MPa abs"),
        ("peak current", _fmt(fig["peak_current_A"], ms, 2), f"mA (i_max {d['i_max'] * ms:g})"),
        (
            "max spool position",
            _fmt(fig["max_spool_m"], ms, 4),
            f"mm ({fig['max_spool_m'] / d['x_max']:.2f} x_max)",
        ),
        *energy_rows(fig),
        ("wall time", _fmt(run.info["wall_s"], 1, 1), "s"),
        (
            "meets the problem's limits",
            "yes" if run.valid else "no",
            "; ".join(c["name"] for c in run.failed()) or "all checks passed",
        ),
    ]
    if run.step is not None:
        rows.insert(
            3,
            (
                "step switching on / off",
                f"{run.step.t_on * ms:.3f} / {run.step.t_off * ms:.3f}",
                "ms (+i_max from / -i_max from)",
            ),
        )
    return rows


@command()
def calibrate(
    problem: ProblemArg,
    rated_flow: Annotated[
        str | None,
        typer.Option(
            "--rated-flow",
            help="datasheet rated flow at rated current and 70 bar valve drop, with "
            'unit, e.g. "10 l/min" (compared with the model)',
            show_default=False,
        ),
    ] = None,
    json_file: Annotated[
        Path | None,
        typer.Option(
            "--json", help="also write the figures (SI units) to this JSON file", show_default=False
        ),
    ] = None,
) -> None:
    """Servovalve calibration figures: rated flow, spool step response, armature frequency.

    The bench of the datasheet: 70 bar valve drop (35 bar per metering edge), no load.
    """
    prob = load_problem(problem)
    q_sheet = None if rated_flow is None else parse_quantity(rated_flow, "m^3/s", "--rated-flow")
    if q_sheet is not None and not q_sheet > 0:
        raise InputError(
            f"the datasheet's rated flow must be positive, got {rated_flow!r}",
            "--rated-flow",
            'e.g. "10 l/min"',
        )
    rep = calibration.report(prob, q_sheet)
    r, s = rep["rated"], rep["step"]
    lpm = 6e4
    if q_sheet is not None:
        sheet = f"l/min (datasheet {q_sheet * lpm:g}, {100 * rep['rated_flow_error']:+.2f} %)"
    else:
        sheet = "l/min (datasheet: give --rated-flow)"
    rows = [
        ("rated current", _fmt(r["i_A"], 1e3, 2), "mA"),
        ("rated flow", _fmt(r["Q_m3s"], lpm, 3), sheet),
        (
            "spool at rated current x / x_max",
            _fmt(r["x_over_x_max"], 1, 4),
            f"(x = {r['x_m'] * 1e3:.4f} mm)",
        ),
        ("pilot differential at rated current", _fmt(r["dp_s_Pa"], 1e-6), "MPa"),
        ("step response t10", _fmt(s["t10_s"], 1e3), "ms"),
        ("step response t63", _fmt(s["t63_s"], 1e3), "ms"),
        ("step response t90", _fmt(s["t90_s"], 1e3), "ms"),
        ("overshoot", _fmt(s["overshoot"], 100, 2), "% of the final stroke"),
        ("peak pilot differential", _fmt(s["peak_dp_s_Pa"], 1e-6), "MPa"),
        ("armature natural frequency", _fmt(s["armature_hz"], 1, 0), "Hz"),
        ("spool reverses during the step", "yes" if s["spool_reverses"] else "no", ""),
    ]
    out_console.print(
        _table(
            f"{prob.name}: servovalve on the rated-flow bench (70 bar valve drop, no load)", rows
        )
    )
    if json_file is not None:
        report.write_json(json_file, dict(problem=prob.name, problem_file=prob.path, **rep))
        out_console.print(f"written: {json_file}", markup=False)


SeatOpt = Annotated[
    str | None,
    typer.Option(
        "--seat-velocity",
        help='largest seating velocity [m/s], e.g. 0.05 or "0.05 m/s" '
        "(default: the problem file's v_seat_max)",
        show_default=False,
    ),
]
BufferOpt = Annotated[
    str | None,
    typer.Option(
        "--buffer-velocity",
        help="largest buffer impact velocity [m/s] (default: the problem file's v_buffer_max)",
        show_default=False,
    ),
]
IntervalsOpt = Annotated[
    int | None,
    typer.Option(
        "--intervals",
        min=5,
        max=2000,
        help="collocation intervals over the window (default: the problem file's [ocp] intervals)",
        show_default=False,
    ),
]
DEFAULT_SAMPLE_TEXT = f"{DEFAULT_SAMPLE * 1e6:g} us"  # the --sample default, as typed
SampleOpt = Annotated[
    str,
    typer.Option(
        "--sample",
        help="sample time of current.csv, the controller's grid [s / ms / us], e.g. "
        '"10 us"; the exact validation runs on this sampled table',
    ),
]


def parse_velocity(text: str | None, where: str) -> float | None:
    """Velocity [m/s] from "0.05" or "0.05 m/s" (None stays None)."""
    if text is None:
        return None
    num = _number(text.strip())
    value = parse_quantity(text if num is None else f"{num} m/s", "m/s", where)
    if not value > 0:
        raise InputError(f"must be positive, got {text!r}", where)
    if value > 100.0:
        raise InputError(
            f"{value:g} m/s is not a landing velocity (the drive's piston speed is a "
            "few m/s; the step command lands at about 2 m/s)",
            where,
        )
    return value


def limits_point(prob: Problem, rpm, supply_pressure, seat_velocity=None, buffer_velocity=None):
    """The problem at the command line's operating point and landing limits."""
    return prob.with_operating_point(
        rpm=None if rpm is None else parse_rpm(rpm),
        p_0=None if supply_pressure is None else parse_pressure(supply_pressure),
        v_seat_max=parse_velocity(seat_velocity, "--seat-velocity"),
        v_buffer_max=parse_velocity(buffer_velocity, "--buffer-velocity"),
    )


def energy_point(prob: Problem, max_energy: str | None, energy_weight: float | None) -> Problem:
    """The problem with the command line's energy limit ("5 J", "5"; J) and weight."""
    e_max = None
    if max_energy is not None:
        num = _number(max_energy.strip())
        e_max = parse_quantity(max_energy if num is None else f"{num} J", "J", "--max-energy")
        if not e_max > 0:
            raise InputError(f"the energy limit must be > 0 J, got {e_max:g} J", "--max-energy")
    return prob.with_energy(e_max, energy_weight)


def parse_sample(text: str) -> float:
    """Sample time [s] of the exported current table (1 us .. 1 ms)."""
    num = _number(text.strip())
    dt = parse_quantity(text if num is None else f"{num} s", "s", "--sample")
    if not 1e-6 <= dt <= 1e-3:
        raise InputError(f"sample time {dt:g} s is outside 1 us .. 1 ms", "--sample")
    return dt


def optimum_rows(prob: Problem, opt, skipped: str = "--robustness 0") -> list[tuple[str, str, str]]:
    """The printed table of an optimum: NLP and exact simulation side by side, the nominal
    verdict and the robustness block (``skipped``: why there is none, if the problem declares
    an [uncertainty])."""
    d, sc = prob.drive, prob.scenario
    res, val = opt.result, opt.validation
    n, s = res.figures, val.sim.figures
    st = res.stats
    ms = 1e3
    both = lambda a, b, k=1.0, dg=3: f"{_fmt(a, k, dg)} / {_fmt(b, k, dg)}"  # noqa: E731
    rows = [
        ("window T", _fmt(s["window_s"], ms), f"ms ({sc.window_deg:g} deg at {sc.rpm:g} rpm)"),
        (
            "TA / TA_cam  (NLP / exact)",
            both(n["ta_ratio"], s["ta_ratio"]),
            "harmonic cam, same window and lift",
        ),
        (
            "TA / TA_ceiling",
            both(n["ta_ceiling_ratio"], s["ta_m2s"] / n["ta_ceiling_m2s"]),
            f"flow-limited ceiling, piston speed {n['v_ceiling_mps']:.2f} m/s",
        ),
        (
            "seat impact velocity",
            both(n["seat_velocity_mps"], s["seat_velocity_mps"]),
            f"m/s (limit {sc.v_seat_max:g})",
        ),
        (
            "buffer impact velocity",
            both(n["buffer_velocity_mps"], s["buffer_velocity_mps"]),
            f"m/s (limit {sc.v_buffer_max:g})",
        ),
        (
            "lift-off / seating (exact)",
            f"{_fmt(s['liftoff_s'], ms)} / {_fmt(s['seating_s'], ms)}",
            "ms after window start",
        ),
        (
            "peak lift",
            both(n["max_lift_m"], s["max_lift_m"], ms),
            f"mm (y_max {d['y_max'] * ms:g})",
        ),
        ("peak current", both(n["peak_current_A"], s["peak_current_A"], ms, 2), "mA"),
        (
            "lowest pressure",
            both(n["min_pressure_Pa"], s["min_pressure_Pa"], 1e-6),
            f"MPa abs (p_min {d['p_min'] / 1e6:g})",
        ),
        *energy_rows(s),
    ]
    if opt.step is not None:
        f = opt.step.sim.figures
        rows.append(
            (
                "step command TA / TA_cam",
                _fmt(f["ta_ratio"]),
                f"hard hits: seat {_fmt(f['seat_velocity_mps'], 1, 2)}, buffer "
                f"{_fmt(f['buffer_velocity_mps'], 1, 2)} m/s",
            )
        )
        rows.append(
            (
                "soft landing costs",
                _fmt(100 * opt.figures["soft_landing_cost"], 1, 1),
                "% of the step command's TA",
            )
        )
        rows.append(("step command supply energy", _fmt(f["E_supply_J"]), "J per event"))
    if opt.phasing is not None:
        ph = opt.phasing
        rows.append(
            (
                "closing stroke re-timed",
                _fmt(ph.delta_s, 1e6, 1),
                f"us (exact landing; passes for {_fmt(ph.valid_range_s[0], 1e6, 1)} .. "
                f"{_fmt(ph.valid_range_s[1], 1e6, 1)} us)",
            )
        )
    rows += [
        (
            "solve time",
            _fmt(sum(x["wall_s"] for x in opt.solves), 1, 2),
            f"s, {sum(x['iterations'] for x in opt.solves)} Ipopt iterations, "
            f"{len(opt.solves)} solves, {st['n_variables']} variables",
        ),
        (
            "nominal validation",
            "VALID" if val.valid else "FAILED",
            "the nominal drive: all checks passed"
            if val.valid
            else "; ".join(c["name"] for c in val.failed()),
        ),
        robustness_row(prob, opt.robustness, skipped),
    ]
    return rows


def block_rate(block: dict | None, digits: int = 0) -> str:
    """A block's soft-landing rate and 95 % interval: "12 % [8, 17]" ("-" without a block)."""
    if not block:
        return "-"
    sl = block["soft_landing"]
    pct = lambda v: f"{100 * v:.{digits}f}"  # noqa: E731
    return f"{pct(sl['rate'])} % [{pct(sl['low'])}, {pct(sl['high'])}]"


def robustness_row(
    prob: Problem, block: dict | None, skipped: str = "--robustness 0"
) -> tuple[str, str, str]:
    """The printed row of a robustness block, beside the nominal verdict."""
    if block is None:
        why = "the problem file declares no [uncertainty]" if prob.uncertainty is None else skipped
        return ("soft landing over the spread", "-", escape(f"not measured ({why})"))
    p = block["percentiles"]
    return (
        f"soft landing over the {block['case']} spread",
        block_rate(block),
        f"95 % interval, of {block['samples']} drives (seed {block['seed']}); "
        f"seat / buffer v p95 {_fmt(p['seat_velocity_mps']['p95'], 1, 2)} / "
        f"{_fmt(p['buffer_velocity_mps']['p95'], 1, 2)} m/s",
    )


@command()
def optimise(
    problem: ProblemArg,
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    seat_velocity: SeatOpt = None,
    buffer_velocity: BufferOpt = None,
    intervals: IntervalsOpt = None,
    sample: SampleOpt = DEFAULT_SAMPLE_TEXT,
    oil_temperature: OilTempOpt = None,
    robustness: RobustnessOpt = DEFAULT_OPTIMISE_SAMPLES,
    robustness_seed: RobustnessSeedOpt = 0,
    workers: Annotated[
        int,
        typer.Option(
            "--workers", min=1, max=64, help="parallel processes for the robustness samples"
        ),
    ] = 1,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="result folder (default: results/<problem>/<rpm>rpm_<p0>MPa/); replaced "
            "atomically, and only by a validated optimum",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
    robust: RobustOpt = False,
    scenarios: ScenariosOpt = DEFAULT_SCENARIOS,
    target_rate: TargetRateOpt = DEFAULT_TARGET_RATE,
    objective: ObjectiveOpt = "nominal",
    robust_samples: RobustSamplesOpt = DEFAULT_SAMPLES,
    robust_seed: RobustSeedOpt = 1,
    spread_fraction: SpreadFractionOpt = 1.0,
    max_energy: MaxEnergyOpt = None,
    energy_weight: EnergyWeightOpt = None,
    closed_loop_: Annotated[
        bool,
        typer.Option(
            "--closed-loop",
            help="also design the position feedback around the optimum (with --robust: around "
            "the robust table; [sensor], "
            "[controller]; docs/control.md): writes reference.csv, gains.csv, model.csv, "
            "controller.dcm and summary.json's closed_loop block (its nominal run and a "
            "--robustness Monte Carlo of the controller in the loop)",
        ),
    ] = False,
) -> None:
    """Optimise the coil current (max time-area, soft landing) and validate it by exact simulation.

    Writes current.csv (t_s, crank_deg, current_A on the --sample grid), trajectory.csv (exact
    simulation), nlp_trajectory.csv, summary.json and lift.png. Exit 0 only for a validated
    optimum; a failed validation (exit 5) writes into <out>.failed/ instead, never over <out>.
    VALID is the verdict of the nominal drive; summary.json's "robustness" block (--robustness
    samples of the scheduled [uncertainty]) says how many drawn drives land softly.
    """
    prob = limits_point(
        oil_point(load_problem(problem), oil_temperature),
        rpm,
        supply_pressure,
        seat_velocity,
        buffer_velocity,
    )
    prob = energy_point(prob, max_energy, energy_weight)
    dt = parse_sample(sample)
    out_dir = default_out_dir(prob) if out is None else out
    report.check_out(out_dir, force=force, failed_too=True)
    if robust:
        design = robust_options(
            prob, scenarios, target_rate, objective, robust_samples, robust_seed, spread_fraction
        )
        closed = (robustness, robustness_seed, workers) if closed_loop_ else None
        return optimise_robust(prob, out_dir, dt, force, design, closed)
    with err_console.status("optimising ...") as status:
        opt = pipeline.optimise(
            prob, intervals=intervals, sample=dt, progress=lambda text: status.update(text + " ...")
        )
    with _progress_bar() as bar:
        task = bar.add_task(f"robustness: {robustness} samples", total=robustness)
        opt.robustness = robustness_block(
            prob,
            opt.table,
            robustness,
            robustness_seed,
            workers,
            on_progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    val = opt.validation
    title = report.optimum_title(opt)
    files, rows = None, optimum_rows(prob, opt)
    if closed_loop_:
        files, cl_rows = _closed_loop_files(opt, title, robustness, robustness_seed, workers)
        rows += cl_rows
    with err_console.status("writing results ..."):
        target = report.write_result(out_dir, opt, force=force, files=files)
    out_console.print(_table(title, rows))
    out_console.print(f"results: {target}/", markup=False)
    if not val.valid:
        raise ValidationFailed(
            "the optimum failed validation: "
            + "; ".join(
                f"{c['name']} ({c['value']} vs {c['limit']} {c['unit']})" for c in val.failed()
            ),
            prob.path,
            "raise [ocp] intervals or homotopy_steps, or relax the limits; the "
            f"failed result is in {target}/",
        )


def _closed_loop_files(opt, title: str, samples: int, seed: int, workers: int):
    """The files of a closed-loop optimum folder and the printed rows of its controller."""
    res, rows = _closed_loop_run(opt, samples, seed, workers)
    return report.closed_loop_files(opt, res, title), rows


def _closed_loop_run(opt, samples: int, seed: int, workers: int):
    """The controller of ``opt`` with its nominal run and Monte Carlo, and its printed rows."""
    with _progress_bar() as bar:
        task = bar.add_task(f"closed loop: design, {samples} samples", total=samples)
        res = closed_loop(
            opt, samples, seed, workers, lambda done, total: bar.update(task, completed=done)
        )
    f = res.figures
    rows = [
        (
            "closed loop, nominal (sensor noise)",
            f"{_fmt(f['seat_velocity_mps'])} / {_fmt(f['buffer_velocity_mps'])}",
            f"m/s seat / buffer; TA/TA_cam {_fmt(f['ta_ratio'])}, feedback peak "
            f"{_fmt(f['feedback_peak_A'], 1e3, 2)} mA",
        ),
        (
            "closed-loop design",
            _fmt(sum(res.design.wall_s.values()), 1, 2),
            "s (reference run, linearisation, LQR and Kalman gains)",
        ),
    ]
    if res.robustness is not None:
        rows.append(("closed loop over the spread", block_rate(res.robustness), "soft landings"))
    return res, rows


# ---------------------------------------------------------------------------------------------
# robust design: one table for a set of drives of the declared uncertainty
# (camless.robustness.design)
ROBUST_PANEL = "Robust design (--robust)"
RobustOpt = Annotated[
    bool,
    typer.Option(
        "--robust/--nominal",
        help="--robust: design one table for the nominal drive and the worst drives of the "
        "declared [uncertainty] (multi-scenario collocation), validated on fresh Monte Carlo "
        "samples; --nominal (the default, docs/robustness.md says why): the nominal drive's "
        "optimum",
        rich_help_panel=ROBUST_PANEL,
    ),
]
ScenariosOpt = Annotated[
    int,
    typer.Option(
        "--scenarios",
        min=1,
        max=32,
        help="design scenarios K, the nominal drive included",
        rich_help_panel=ROBUST_PANEL,
    ),
]
TargetRateOpt = Annotated[
    float,
    typer.Option(
        "--target-rate",
        min=0.0,
        max=1.0,
        help="soft-landing rate on fresh samples below which the robust optimum fails (exit 5)",
        rich_help_panel=ROBUST_PANEL,
    ),
]
ObjectiveOpt = Annotated[
    str,
    typer.Option(
        "--objective",
        help="'nominal' (the nominal drive's time-area) or 'mean' (over the scenarios)",
        rich_help_panel=ROBUST_PANEL,
    ),
]
RobustSamplesOpt = Annotated[
    int,
    typer.Option(
        "--robust-samples",
        min=1,
        max=1_000_000,
        help="fresh Monte Carlo samples",
        rich_help_panel=ROBUST_PANEL,
    ),
]
RobustSeedOpt = Annotated[
    int,
    typer.Option(
        "--robust-seed",
        min=0,
        help="seed of the fresh Monte Carlo samples",
        rich_help_panel=ROBUST_PANEL,
    ),
]
SpreadFractionOpt = Annotated[
    float,
    typer.Option(
        "--spread-fraction",
        min=0.0,
        max=10.0,
        help="the declared (scheduled) spread times this factor (0: the nominal drive only)",
        rich_help_panel=ROBUST_PANEL,
    ),
]


def robust_options(
    prob: Problem,
    scenarios: int,
    target_rate: float,
    objective: str,
    samples: int,
    seed: int,
    spread_fraction: float,
) -> dict:
    """The robust design's options (robust_optimise's keywords and the scheduled spreads), or
    InputError for a problem without [uncertainty] or an unknown objective."""
    if prob.uncertainty is None:
        raise InputError(
            "--robust needs an [uncertainty] table in the problem file",
            prob.path,
            "add one, see problems/intake_4ws2em10.toml and docs/robustness.md",
        )
    if objective not in OBJECTIVES:
        raise InputError(f"unknown objective {objective!r}", "--objective", "'nominal' or 'mean'")
    return dict(
        spreads=prob.uncertainty.case("scheduled"),
        scenarios=scenarios,
        target_rate=target_rate,
        objective=objective,
        samples=samples,
        seed=seed,
        spread_fraction=spread_fraction,
    )


def optimise_robust(
    prob: Problem, out_dir: Path, dt: float, force: bool, design: dict, closed=None
) -> None:
    """``optimise --robust``: the robust optimum, its folder, its table; exit 5 below the
    target rate or where a design scenario or the nominal drive fails. ``design``:
    :func:`robust_options`; ``closed``: (samples, seed, workers) of ``--closed-loop``, the
    controller designed around the robust table."""
    with err_console.status("robust design ...") as status:
        rob = robust_optimise(
            prob, sample=dt, progress=lambda text: status.update(text + " ..."), **design
        )
    ta = rob.optimum.validation.sim.figures["ta_ratio"]
    title = report.result_title(prob, "robust optimum", ta, rob.passes)
    rows = optimum_rows(prob, rob.optimum, "the robust design's fresh Monte Carlo: below")
    res = None
    if closed is not None:
        res, cl_rows = _closed_loop_run(rob.optimum, *closed)
        rows += cl_rows
    with err_console.status("writing results ..."):
        target = report.write_robust(out_dir, rob, force=force, closed=res)
    out_console.print(_table(title, rows))
    _print_wide(_table("robust design", robust_rows(prob, rob)))
    out_console.print(f"results: {target}/", markup=False)
    if not rob.passes:
        raise ValidationFailed(
            f"the robust optimum lands softly in {rob.rate:.1%} of the fresh samples (target "
            f"{rob.target_rate:.0%}); design scenarios land: {rob.scenarios_land}; nominal "
            f"validation: {'VALID' if rob.optimum.valid else 'FAILED'}",
            prob.path,
            f"narrow --spread-fraction or raise --scenarios; the failed result is in {target}/",
        )


def _no_negative_zero(v: float) -> float:
    """A share rounded to 0.1 %, without the sign of a value that rounds to zero ("-0.0 %")."""
    return round(v, 3) + 0.0


def _distinct_note(rep: dict) -> str:
    """Why a robust design has fewer scenarios than asked for (empty if it has as many)."""
    asked, got = rep["scenarios_requested"], rep["scenario_count"]
    drives = "drive" if got == 1 else "drives"
    return f"; {asked} asked, the spread has {got} distinct {drives}" if got < asked else ""


def _corrections_note(rep: dict) -> str:
    """The landing corrections of a robust design (empty without any)."""
    rounds = rep["corrections"]
    if not rounds:
        return ""
    kept = sum(bool(r["kept"]) for r in rounds)
    lowest = min(s["landing_margin"] for s in rep["scenarios"])
    noun = "correction" if len(rounds) == 1 else "corrections"
    return f"; {len(rounds)} landing {noun}, {kept} kept (lowest margin {lowest:.2f})"


def robust_rows(prob: Problem, rob) -> list[tuple[str, str, str]]:
    """The printed rows of a robust design: scenarios and their exact landings, the fresh
    Monte Carlo rate, the time-area against the nominal optimum."""
    sc = prob.scenario
    rep = robust_summary(rob)
    mc = rep["monte_carlo"]["soft_landing"]
    rows = [
        (
            "design scenarios",
            str(rep["scenario_count"]),
            f"objective {rep['objective']}, spread x {rep['spread_fraction']:g}"
            + _distinct_note(rep),
        )
    ]
    for s in rep["scenarios"]:
        inputs = ", ".join(f"{k} {v:.4g}" for k, v in s["inputs"].items()) or "nominal"
        rows.append(
            (
                f"  {s['label']}",
                f"{_fmt(s['seat_velocity_mps'])} / {_fmt(s['buffer_velocity_mps'])}",
                f"m/s seat / buffer (limits {sc.v_seat_max:g} / {sc.v_buffer_max:g}), "
                f"{'soft' if s['soft'] else 'HARD'}; {inputs}",
            )
        )
    rows += [
        (
            "fresh Monte Carlo soft landing",
            f"{mc['rate']:.1%}",
            f"{mc['k']} of {mc['n']}, 95 % CI {mc['low']:.1%} .. {mc['high']:.1%}, "
            f"seed {rep['monte_carlo']['seed']} (target {rep['target_rate']:.0%})",
        ),
        (
            "TA / TA_cam robust / nominal",
            f"{_fmt(rep['ta_ratio'])} / {_fmt(rep['nominal_optimum']['ta_ratio'])}",
            f"loss {100 * _no_negative_zero(rep['ta_loss']):.1f} % of the nominal optimum's "
            "time-area",
        ),
        (
            "robust solve",
            _fmt(rep["solve"]["total_wall_s"], 1, 2),
            f"s, {rep['solve']['total_iterations']} Ipopt iterations, "
            f"{rep['solve']['n_variables']} variables" + _corrections_note(rep),
        ),
        ("robust verdict", "PASS" if rep["passes"] else "FAILED", ""),
    ]
    return rows


# ---------------------------------------------------------------------------------------------
# speed sweeps, ECU map, required supply pressure (camless.campaigns.sweep, camless.io.ecu,
# camless.campaigns.pressure)
RpmListArg = Annotated[
    str,
    typer.Option(
        "--rpm",
        help="engine speeds [rpm]: START:STOP:STEP (stop included), e.g. 1000:7000:500, "
        "or a list 1000,3000,6000",
        show_default=False,
    ),
]


def _progress_bar():
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    )


def sweep_table(res) -> Table:
    """The printed sweep table: one row per speed."""
    sc = res.prob.scenario
    tab = Table(
        title=f"{res.prob.name}: sweep at p_0 = {sc.p_0 / 1e6:g} MPa "
        f"(TA/TA_cam exact / NLP; velocities exact, m/s; E: supply energy per event; soft % "
        f"spread: soft landings over "
        f"the scheduled \\[uncertainty], 95 % interval)",
        title_justify="left",
    )
    for name in (
        "rpm",
        "window ms",
        "TA/TA_cam",
        "NLP",
        "TA/ceil",
        "step TA/TA_cam",
        "seat v",
        "buffer v",
        "step seat/buffer v",
        "min p MPa",
        "E J",
        "iter",
        "solve s",
        "soft % spread",
        "nominal valid",
    ):
        tab.add_column(name, justify="left" if name == "nominal valid" else "right")
    closed = any(
        (res.records.get(r) or {}).get("cl_seat_velocity_mps") is not None for r in res.rpms
    )
    if closed:
        tab.add_column("closed loop seat/buffer v, soft %", justify="right")
    robust = any("robust_status" in (res.records.get(r) or {}) for r in res.rpms)
    if robust:
        tab.add_column("robust TA/TA_cam, soft % fresh", justify="right")
    for r in res.rpms:
        rec = res.records.get(r) or {}
        ok = rec.get("status", "not run")
        if ok == "valid":
            ok = "yes (re-used)" if rec.get("reused") else "yes"
        tab.add_row(
            f"{r:g}",
            _fmt(window_time(sc.window_deg, r), 1e3, 2),
            _fmt(rec.get("ta_ratio")),
            _fmt(rec.get("ta_ratio_nlp")),
            _fmt(rec.get("ta_ceiling_ratio")),
            _fmt(rec.get("ta_ratio_step")),
            _fmt(rec.get("seat_velocity_mps")),
            _fmt(rec.get("buffer_velocity_mps")),
            f"{_fmt(rec.get('step_seat_velocity_mps'), 1, 2)} / "
            f"{_fmt(rec.get('step_buffer_velocity_mps'), 1, 2)}",
            _fmt(rec.get("min_pressure_Pa"), 1e-6),
            _fmt(rec.get("E_supply_J"), 1, 2),
            str(rec.get("iterations", "-")),
            _fmt(rec.get("solve_s"), 1, 1),
            block_rate(rec.get("robustness")),
            ok,
            *([_closed_loop_cell(rec)] if closed else []),
            *([_robust_cell(rec)] if robust else []),
        )
    return tab


def _robust_cell(rec: dict) -> str:
    """A sweep row's robust design: TA/TA_cam and fresh soft-landing rate, or its status."""
    if rec.get("robust_rate") is None:
        return rec.get("robust_status") or "-"
    verdict = "passes" if rec["robust_passes"] else "below target"
    return f"{_fmt(rec['robust_ta_ratio'])}, {100 * rec['robust_rate']:.1f} % ({verdict})"


def _closed_loop_cell(rec: dict) -> str:
    """A sweep row's closed-loop figures: nominal seat / buffer velocity, soft rate."""
    if rec.get("cl_seat_velocity_mps") is None:
        return "-"
    rate = rec.get("cl_soft_rate")
    return f"{_fmt(rec['cl_seat_velocity_mps'])} / {_fmt(rec.get('cl_buffer_velocity_mps'))}, " + (
        "-" if rate is None else f"{100 * rate:.0f} %"
    )


@command()
def sweep(
    problem: ProblemArg,
    rpm: RpmListArg,
    supply_pressure: PressureSetOpt = None,
    seat_velocity: SeatOpt = None,
    buffer_velocity: BufferOpt = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            min=1,
            max=64,
            help="parallel processes; the speeds are split into this many "
            "contiguous chunks, each a warm-start chain (default: 1; with --scheduler: 2)",
            show_default=False,
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="address of a dask.distributed scheduler (e.g. tcp://127.0.0.1:8786): "
            "run the --workers chunks there instead of local processes (needs camless[dask]; the "
            "workers write into --out, which they must share)",
            show_default=False,
        ),
    ] = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="re-use every speed already finished with a valid optimum in --out "
            "(same problem and options)",
        ),
    ] = False,
    intervals: IntervalsOpt = None,
    sample: SampleOpt = DEFAULT_SAMPLE_TEXT,
    oil_temperature: OilTempOpt = None,
    robustness: RobustnessOpt = DEFAULT_SWEEP_SAMPLES,
    robustness_seed: RobustnessSeedOpt = 0,
    closed_loop_: Annotated[
        bool,
        typer.Option(
            "--closed-loop",
            help="also design every valid speed's position feedback ([sensor], [controller]; "
            "docs/control.md): each speed folder gets reference.csv, gains.csv, model.csv, "
            "controller.dcm and summary.json's closed_loop block; sweep.csv the cl_ columns",
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="sweep folder (default: results/<problem>/sweep_<p0>MPa/)",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
    robust: RobustOpt = False,
    scenarios: ScenariosOpt = DEFAULT_SCENARIOS,
    target_rate: TargetRateOpt = DEFAULT_TARGET_RATE,
    objective: ObjectiveOpt = "nominal",
    robust_samples: RobustSamplesOpt = DEFAULT_SAMPLES,
    robust_seed: RobustSeedOpt = 1,
    spread_fraction: SpreadFractionOpt = 1.0,
) -> None:
    """Optimise and validate every speed, warm-started along the speed axis; ECU map.

    Writes <out>/<rpm>rpm/ per speed (the files of 'optimise', plus record.json and warm.npz;
    <rpm>rpm.failed/ for a speed without a valid optimum), and sweep.csv, sweep.png,
    ecu_map.csv, ecu_map.dcm (KENNFELD: X speed [rpm], Y crank angle after lift-off [deg],
    current [A]) and manifest.json (with every file's SHA-256). --resume re-uses a stored speed
    only if it verifies; one that does not is solved again and reported. Every solved speed's
    table is run on --robustness samples of the scheduled [uncertainty] (record.json and
    summary.json: "robustness"; sweep.csv: robust_soft_rate / _low / _high); "nominal valid"
    is the verdict of the nominal drive alone. A failed speed does not stop the others. Exit 0
    if every speed is valid, else the largest exit code among the failed speeds (3, 4, 5; 1 for
    a bug); 2 for bad input, e.g. more than 200 speeds.

    --robust: also the robust optimum of every valid speed, started from its nominal optimum
    (robust_current.csv and robust.json in its folder; sweep.csv's robust_ columns), and
    ecu_map_robust.csv / .dcm of the speeds whose robust optimum passes; a speed whose robust
    design misses --target-rate counts 5 in the exit code (3 / 4 if the design fails).

    --oil-temperature 40:100:20 (or 40,70,100; C): one sweep per temperature, each in
    <out>/<T>C/ as above, and <out>/ecu_maps.dcm with one KENNFELD per temperature (default
    <out>: results/<problem>/sweep_<p0>MPa_oil/); docs/result-folders.md. --supply-pressure
    9.95MPa:10.05MPa:0.05MPa (or a list): the same per supply pressure, in <out>/<p>kPa/
    (default <out>: results/<problem>/sweep_rail/), for a controller that reads the rail
    pressure and plays the map of the nearest pressure.
    """
    temperatures = oil_temperatures(oil_temperature)
    pressures = supply_pressures(supply_pressure)
    if temperatures and pressures:
        raise InputError(
            "a map set is over one variable: several oil temperatures and several supply "
            "pressures were given",
            "--oil-temperature, --supply-pressure",
            "give one of them a single value",
        )
    prob = limits_point(
        oil_point(load_problem(problem), None if temperatures else oil_temperature),
        None,
        None if pressures else supply_pressure,
        seat_velocity,
        buffer_velocity,
    )
    rpms = parse_rpm_list(rpm, parse_rpm)
    dt = parse_sample(sample)
    options = dict(
        workers=workers,
        scheduler=scheduler,
        resume=resume,
        intervals=intervals,
        sample=dt,
        robustness=robustness,
        robustness_seed=robustness_seed,
        closed_loop=closed_loop_,
        robust=robust_options(
            prob, scenarios, target_rate, objective, robust_samples, robust_seed, spread_fraction
        )
        if robust
        else None,
    )
    if temperatures or pressures:
        axis = (
            oil_axis(prob, temperatures) if temperatures else supply_pressure_axis(prob, pressures)
        )
        default = report.oil_sweep_out_dir if temperatures else report.pressure_sweep_out_dir
        _map_set_sweep(prob, rpms, axis, default(prob) if out is None else out, force, options)
        return
    out_dir = report.sweep_out_dir(prob) if out is None else out
    report.check_out(out_dir, force=force)
    with _progress_bar() as bar:
        task = bar.add_task(f"sweep {rpms[0]:g}..{rpms[-1]:g} rpm", total=len(rpms))

        def on_progress(done, total, rpm_, text):
            bar.update(task, completed=done, description=text)

        res = run_sweep(
            prob, rpms, FolderStore(out_dir, force=force), on_progress=on_progress, **options
        )
    _print_sweep(res, robustness)
    out_console.print(
        f"results: {out_dir}/ (sweep.csv, sweep.png, ecu_map.csv, ecu_map.dcm, "
        f"manifest.json, <rpm>rpm/)",
        markup=False,
    )
    code = res.exit_code
    if code:
        raise typer.Exit(code)


def oil_temperatures(text: str | None) -> list[float] | None:
    """Oil temperatures [K] of a range "40:100:20" or a list "40,70,100" (C; the stop
    included), or None for one temperature (or none)."""
    if text is None or not any(c in text for c in ":,"):
        return None
    where = "--oil-temperature"
    degc = parse_rpm_list(
        text, lambda p: celsius(parse_temperature(p, where, parse_quantity)), where
    )
    return [parse_temperature(f"{c!r}", where, parse_quantity) for c in degc]


def _print_sweep(res, robustness: int) -> None:
    """A sweep's table, the speeds that failed and why, and the robustness note."""
    _print_wide(sweep_table(res))
    if robustness and res.prob.uncertainty is None:
        out_console.print(
            "robustness: not measured (the problem file declares no [uncertainty])", markup=False
        )
    for line in res.resume_notes:
        out_console.print(line, markup=False)
    for r in res.rpms:
        rec = res.records[r]
        if not rec.get("valid"):
            msg = (rec.get("message") or "").splitlines()[0]
            out_console.print(
                f"{r:g} rpm: {rec['status']} (exit {rec['exit_code']}): {msg}", markup=False
            )


def supply_pressures(text: str | None) -> list[float] | None:
    """Supply pressures [Pa] of a range "9.95MPa:10.05MPa:0.05MPa" or a list "9.95MPa,10MPa"
    (each with its unit; the stop included), or None for one pressure (or none)."""
    if text is None or not any(c in text for c in ":,"):
        return None
    where = "--supply-pressure"
    return parse_rpm_list(text, lambda p: parse_pressure(p, where), where)


def _map_set_sweep(prob, rpms, axis, out_dir, force, options) -> None:
    """``sweep --oil-temperature A:B:S`` or ``--supply-pressure A:B:S``: one sweep folder per
    value of the axis in ``out_dir``, the maps as one DCM set (camless.campaigns.map_sets,
    camless.io.sweep_store.write_map_set)."""
    report.check_out(out_dir, force=force)
    make_result_dir(out_dir, problem=prob.name, kind=f"{axis.name} sweep", force=force)
    with _progress_bar() as bar:
        task = bar.add_task(f"{axis.name} sweep", total=len(rpms) * len(axis.values))
        base = {"k": 0}

        def at_value(v, k, n):
            base["k"] = k * len(rpms)

        def on_progress(done, total, rpm_, text):
            bar.update(task, completed=base["k"] + done, description=text)

        results = run_map_set(
            prob,
            rpms,
            axis,
            lambda v: map_set_store(out_dir, axis, v, force=force),
            on_value=at_value,
            on_progress=on_progress,
            **options,
        )
    for v, res in results.items():
        out_console.print(f"{axis.text(v)}:", markup=False)
        _print_sweep(res, options["robustness"])
    write_map_set(out_dir, prob, axis, results)
    labels = ", ".join(f"{axis.label(v)}/" for v in results)
    out_console.print(
        f"results: {out_dir}/ ({MAP_SET_DCM}: one KENNFELD per {axis.name}; {labels} "
        f"one sweep folder each)",
        markup=False,
    )
    code = map_set_exit_code(results)
    if code:
        raise typer.Exit(code)


def _print_wide(tab: Table) -> None:
    """Print a wide table; into a file or pipe at 160 columns rather than rich's default 80."""
    con = out_console if out_console.is_terminal else Console(highlight=False, width=160)
    con.print(tab)


def _pressure_or_none(text: str | None, where: str) -> float | None:
    return None if text is None else parse_pressure(text, where)


TargetRatioOpt = Annotated[
    float,
    typer.Option(
        "--target-ratio",
        help="required TA/TA_cam of the validated optimum, e.g. 1.0 or 1.25",
        show_default=False,
    ),
]
PressureTolOpt = Annotated[
    str,
    typer.Option("--tol", help='width of the final pressure bracket, with unit, e.g. "0.1 MPa"'),
]


def check_target_ratio(target_ratio: float) -> None:
    """Refuse a TA/TA_cam target no lift reaches (exit 2)."""
    if not 0 < target_ratio < 2:
        raise InputError(
            f"{target_ratio:g} is outside 0 < R < 2 (TA/TA_cam of any lift is < 2)",
            "--target-ratio",
        )


def _pressure_tol(tol: str) -> float:
    p_tol = parse_pressure(tol, "--tol")
    if not p_tol > 0:
        raise InputError(f"must be positive, got {tol!r}", "--tol")
    return p_tol


def _start_pressure(prob: Problem, start: str | None) -> float | None:
    p_start = _pressure_or_none(start, "--start")
    if p_start is not None:
        limits_point(prob, None, start)  # checks p_z < start < p_max
    return p_start


@command(name="min-pressure")
def min_pressure(
    problem: ProblemArg,
    rpm: RpmListArg,
    target_ratio: TargetRatioOpt,
    tol: PressureTolOpt = "0.1 MPa",
    start: Annotated[
        str | None,
        typer.Option(
            "--start",
            help="first pressure tried (default: the problem file's p_0; along a curve "
            "each speed starts from the previous speed's answer times the squared speed ratio)",
            show_default=False,
        ),
    ] = None,
    seat_velocity: SeatOpt = None,
    buffer_velocity: BufferOpt = None,
    intervals: IntervalsOpt = None,
    sample: SampleOpt = DEFAULT_SAMPLE_TEXT,
    no_step: Annotated[
        bool, typer.Option("--no-step", help="skip the step command's required pressure")
    ] = False,
    oil_temperature: OilTempOpt = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="folder for min_pressure.csv / .json / .png (default: "
            "results/<problem>/min_pressure_R<R>/)",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
    robust: RobustOpt = False,
    scenarios: ScenariosOpt = DEFAULT_SCENARIOS,
    target_rate: TargetRateOpt = DEFAULT_TARGET_RATE,
    objective: ObjectiveOpt = "nominal",
    robust_samples: RobustSamplesOpt = DEFAULT_SAMPLES,
    robust_seed: RobustSeedOpt = 1,
    spread_fraction: SpreadFractionOpt = 1.0,
) -> None:
    """Lowest supply pressure whose validated optimum reaches TA/TA_cam >= R (and the step
    command's), at one speed or over a range of speeds.

    Search: bracket (the pressure divided or multiplied by 1.25 from the start), then bisection
    down to --tol; every solve warm-started from the nearest pressure solved. Writes
    min_pressure.csv, min_pressure.json (every solve of the search) and min_pressure.png. Exit 0
    if every speed reaches R below p_max, 3 if some cannot (reported), 2 for bad input.
    --robust: a pressure meets R only where the robust optimum started from its nominal one
    passes (every design scenario soft, --target-rate of fresh drives) with TA/TA_cam >= R; its
    table at the answer is robust_current_<rpm>rpm.csv.
    """
    prob = limits_point(
        oil_point(load_problem(problem), oil_temperature),
        None,
        None,
        seat_velocity,
        buffer_velocity,
    )
    rpms = parse_rpm_list(rpm, parse_rpm)
    dt = parse_sample(sample)
    p_tol = _pressure_tol(tol)
    check_target_ratio(target_ratio)
    p_start = _start_pressure(prob, start)
    design = (
        robust_options(
            prob, scenarios, target_rate, objective, robust_samples, robust_seed, spread_fraction
        )
        if robust
        else None
    )
    out_dir = report.min_pressure_out_dir(prob, target_ratio) if out is None else out
    report.check_out(out_dir, force=force)
    with err_console.status("searching ...") as status:
        results = pressure_curve(
            prob,
            rpms,
            target_ratio,
            p_tol,
            p_start,
            intervals,
            dt,
            progress=lambda text: status.update(text + " ..."),
            with_step=not no_step,
            robust=design,
        )
    report.write_min_pressure(out_dir, prob, target_ratio, p_tol, results, force=force)
    rows = [r["row"] for r in results]

    what = "robust optimum (passes its design)" if robust else "optimum"
    tab = Table(
        title=f"{prob.name}: lowest p_0 for TA/TA_cam >= {target_ratio:g}, {what} "
        f"(bracket: fails at / meets at, MPa abs)",
        title_justify="left",
    )
    for name in (
        "rpm",
        "optimum p_0",
        "TA/TA_cam there",
        "fails at",
        "TA/TA_cam there",
        "why",
        "solves",
        "step p_0",
        "step fails at",
        *(("robust TA/TA_cam", "soft (fresh)") if robust else ()),
    ):
        tab.add_column(name, justify="right")
    mpa = lambda v: _fmt(v, 1e-6, 3)  # noqa: E731
    for r in rows:
        p_opt = (
            mpa(r["p_required_Pa"])
            if r["reachable"]
            else f"> {r['p_ceil_Pa'] / 1e6:.1f} (not reached)"
        )
        p_st = (
            "-"
            if no_step
            else (
                mpa(r.get("step_p_required_Pa"))
                if r.get("step_reachable")
                else f"> {r['p_ceil_Pa'] / 1e6:.1f} (not reached)"
            )
        )
        tab.add_row(
            f"{r['rpm']:g}",
            p_opt + (" (floor)" if r["at_floor"] else ""),
            _fmt(r["ratio_at_p_required"]),
            mpa(r["p_below_Pa"]),
            _fmt(r["ratio_at_p_below"]),
            (r["status_at_p_below"] or "-")[:40],
            str(r["solves"]),
            p_st,
            "-" if no_step else mpa(r.get("step_p_below_Pa")),
            *(
                (_fmt(r["robust_ta_ratio"]), _fmt(r["robust_rate"], 100, 1) + " %")
                if robust and r["robust_rate"] is not None
                else ("-", "-")
                if robust
                else ()
            ),
        )
    _print_wide(tab)
    out_console.print(
        f"results: {out_dir}/ (min_pressure.csv, min_pressure.json, min_pressure.png)", markup=False
    )
    if not all(r["reachable"] for r in rows):
        raise typer.Exit(3)


@command()
def pareto(
    problem: ProblemArg,
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    points: Annotated[
        int,
        typer.Option(
            "--points",
            min=MIN_POINTS,
            max=MAX_POINTS,
            help="points of the front: the free optimum and points - 1 energy limits",
        ),
    ] = 5,
    intervals: IntervalsOpt = None,
    sample: SampleOpt = DEFAULT_SAMPLE_TEXT,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="folder for front.csv / .json / .png (default: "
            "results/<problem>/pareto_<rpm>rpm_<p0>MPa/)",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
) -> None:
    """The front of validated TA/TA_cam against supply energy per valve event at one point.

    The free optimum, then optima with the supply energy limited (--max-energy) at points - 1
    levels evenly from its energy down to 10 % above the least opening energy (2 p_0 A
    min_lift), each warm-started from the last; every point validated by exact simulation.
    Writes front.csv, front.json and front.png (with the step command and the cam's reference).
    Exit 0 if every point validates, 5 if some do not (the folder records them), 3 if the free
    optimum is infeasible.
    """
    prob = limits_point(load_problem(problem), rpm, supply_pressure)
    dt = parse_sample(sample)
    out_dir = report.pareto_out_dir(prob) if out is None else out
    report.check_out(out_dir, force=force)
    with err_console.status("front ...") as status:
        front = pareto_front(
            prob, points, intervals, dt, progress=lambda text: status.update(text + " ...")
        )
    target = report.write_front(out_dir, front, force=force)
    sc = prob.scenario
    tab = Table(
        title=f"{prob.name}: time-area / energy front at {sc.rpm:g} rpm, p_0 = "
        f"{sc.p_0 / 1e6:g} MPa (exact simulation; least opening energy "
        f"{front.least_energy_J:.3f} J)",
        title_justify="left",
    )
    for name in ("point", "limit J", "E J", "TA/TA_cam", "NLP", "lift mm", "P valve W", "valid"):
        tab.add_column(name, justify="right")
    for r in front.rows:
        tab.add_row(
            str(r["point"]),
            "free" if r["max_energy_J"] is None else _fmt(r["max_energy_J"]),
            _fmt(r["E_supply_J"]),
            _fmt(r["ta_ratio"]),
            _fmt(r["ta_ratio_nlp"]),
            _fmt(r["max_lift_m"], 1e3, 2),
            _fmt(r["P_valve_W"], 1, 1),
            "yes" if r["valid"] else r["status"],
        )
    _print_wide(tab)
    step = front.step
    if step is not None:
        out_console.print(
            f"step command: TA/TA_cam {step['ta_ratio']:.3f} at {step['E_supply_J']:.3f} J "
            f"per event (hard landing); monotone front: {'yes' if front.monotone() else 'NO'}",
            markup=False,
        )
    out_console.print(f"results: {target}/ (front.csv, front.json, front.png)", markup=False)
    bad = [r for r in front.rows if not r["valid"]]
    if bad:
        raise ValidationFailed(
            f"{len(bad)} of {len(front.rows)} points of the front did not validate "
            f"(points {', '.join(str(r['point']) for r in bad)})",
            prob.path,
            f"see {target}/front.csv; more --intervals or fewer --points may help",
        )


def parse_numbers(text: str, where: str, example: str) -> list[float]:
    """A comma-separated list of numbers (``where``: the option, ``example``: a good value)."""
    try:
        return [float(f) for f in text.split(",") if f.strip()]
    except ValueError:
        raise InputError(
            f"give numbers separated by commas (e.g. {example}), got {text!r}", where
        ) from None


def parse_factors(text: str) -> list[float]:
    """``--factors``: comma-separated multiples of p_R, each >= 1, e.g. "1,1.15,1.3"."""
    factors = parse_numbers(text, "--factors", "1,1.15,1.3")
    check_factors(factors, "--factors")
    return factors


@command(name="min-energy")
def min_energy(
    problem: ProblemArg,
    target_ratio: TargetRatioOpt,
    rpm: RpmOpt = None,
    factors: Annotated[
        str,
        typer.Option(
            "--factors",
            help="supply pressures searched, as multiples of p_R (the lowest pressure reaching "
            "R), comma-separated; those above p_max are left out",
        ),
    ] = ",".join(f"{f:g}" for f in LEAST_ENERGY_FACTORS),
    tol: PressureTolOpt = "0.1 MPa",
    start: Annotated[
        str | None,
        typer.Option(
            "--start",
            help="first pressure of the p_R search (default: the problem file's p_0)",
            show_default=False,
        ),
    ] = None,
    intervals: IntervalsOpt = None,
    sample: SampleOpt = DEFAULT_SAMPLE_TEXT,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="folder for least_energy.csv / .json / .png (default: "
            "results/<problem>/least_energy_R<R>/<rpm>rpm/)",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
) -> None:
    """The supply pressure with the least supply energy per valve event at TA/TA_cam >= R.

    Finds p_R as min-pressure does, then at each p = factor x p_R the lowest energy limit
    (--max-energy) whose validated optimum still reaches R: a safeguarded secant between the
    least opening energy 2 p_0 A min_lift and the free optimum's energy, down to max(1 %, 0.02
    J), each solve warm-started from the last that met R. Writes least_energy.csv, .json (every
    solve) and .png. Exit 0 if R is met at some pressure, 3 if R is not reached below p_max.
    """
    prob = limits_point(load_problem(problem), rpm, None)
    check_target_ratio(target_ratio)
    fs = parse_factors(factors)
    p_tol = _pressure_tol(tol)
    p_start = _start_pressure(prob, start)
    dt = parse_sample(sample)
    out_dir = report.least_energy_out_dir(prob, target_ratio) if out is None else out
    report.check_out(out_dir, force=force)
    with err_console.status("searching ...") as status:
        res = least_energy_pressure(
            prob,
            target_ratio,
            fs,
            p_tol,
            p_start,
            intervals,
            dt,
            progress=lambda text: status.update(text + " ..."),
        )
    target = report.write_least_energy(out_dir, res, force=force)
    _print_wide(least_energy_table(res))
    least = res.least
    if least is None:
        raise InfeasibleError(
            f"no pressure searched reaches TA/TA_cam >= {target_ratio:g} with a validated optimum",
            prob.path,
            f"see {target}/least_energy.json; other --factors or more --intervals",
        )
    out_console.print(
        f"least energy: {least['E_least_J']:.3f} J per event at {least['p_0_Pa'] / 1e6:.3f} MPa "
        f"(TA/TA_cam {least['ta_ratio']:.3f}); p_R = {res.p_required / 1e6:.3f} MPa",
        markup=False,
    )
    out_console.print(
        f"results: {target}/ (least_energy.csv, least_energy.json, least_energy.png)", markup=False
    )


def least_energy_table(res) -> Table:
    """The printed table of a least-energy search: one row per pressure."""
    sc = res.prob.scenario
    tab = Table(
        title=f"{res.prob.name}: least supply energy per event for TA/TA_cam >= {res.target:g} "
        f"at {sc.rpm:g} rpm (exact simulation; p_R = {res.p_required / 1e6:.3f} MPa)",
        title_justify="left",
    )
    for name in (
        "x p_R",
        "p_0 MPa",
        "E* J",
        "fails at J",
        "TA/TA_cam",
        "free E J",
        "free TA/TA_cam",
        "lift mm",
        "P valve W",
        "solves",
        "status",
    ):
        tab.add_column(name, justify="right")
    least = res.least
    for r in res.rows:
        mark = " *" if r is least else ""
        tab.add_row(
            f"{r['factor']:g}",
            _fmt(r["p_0_Pa"], 1e-6) + mark,
            _fmt(r["E_least_J"]),
            _fmt(r["limit_below_J"]),
            _fmt(r["ta_ratio"]),
            _fmt(r["E_free_J"]),
            _fmt(r["ta_ratio_free"]),
            _fmt(r["max_lift_m"], 1e3, 2),
            _fmt(r["P_valve_W"], 1, 1),
            str(r["solves"]),
            r["status"] if r["message"] is None else f"{r['status']}: {r['message']}"[:40],
        )
    return tab


@command(name="lift-figure")
def lift_figure(
    problem: ProblemArg,
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="result folder (default: results/<problem>/<rpm>rpm_<p0>MPa/)",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
) -> None:
    """Optimise one operating point and draw lift over crank angle: cam, step command, optimum.

    Writes the files of 'optimise' into the folder, plus lift_vs_crank.png (one panel: the
    harmonic cam of the same window and lift, the tuned step command and the validated optimum,
    both by exact simulation).
    """
    prob = limits_point(load_problem(problem), rpm, supply_pressure)
    out_dir = default_out_dir(prob) if out is None else out
    report.check_out(out_dir, force=force, failed_too=True)
    with err_console.status("optimising ...") as status:
        opt = pipeline.optimise(prob, progress=lambda text: status.update(text + " ..."))
    title = report.optimum_title(opt)
    target = report.write_result(
        out_dir, opt, force=force, files=report.lift_figure_files(prob, opt, title)
    )
    out_console.print(_table(title, optimum_rows(prob, opt, skipped="camless optimise runs it")))
    out_console.print(f"results: {target}/ ({report.LIFT_COMPARE_PNG})", markup=False)
    if not opt.valid:
        raise ValidationFailed(
            "the optimum failed validation", prob.path, f"the failed result is in {target}/"
        )


# ---------------------------------------------------------------------------------------------
# robustness of a current table (camless.robustness, camless.io.robustness)
SampleCommandOpt = Annotated[
    str,
    typer.Option(
        "--command",
        help="coil current: 'step', a CSV table (t_s / t_ms / t_us and current_A / "
        "current_mA), a result folder holding current.csv, or a closed-loop folder "
        "(optimise --closed-loop): its controller in the loop of every run",
        show_default=False,
    ),
]
CaseOpt = Annotated[
    str,
    typer.Option(
        "--case",
        help="uncertainty case: 'scheduled' ([uncertainty]: what a controller "
        "scheduling on oil temperature and rail pressure cannot see) or 'unscheduled' "
        "([uncertainty.unscheduled] over it)",
    ),
]


def uncertain_point(
    problem: Path, oil_temperature, rpm, supply_pressure
) -> tuple[Problem, Problem]:
    """(the problem file as read, the problem at the options' point) of a command that needs
    the file's [uncertainty]; InputError without it."""
    base = load_problem(problem)
    if base.uncertainty is None:
        raise InputError(
            "the problem file declares no [uncertainty] table",
            base.path,
            "add one, see problems/intake_4ws2em10.toml and docs/robustness.md",
        )
    return base, operating_point(oil_point(base, oil_temperature), rpm, supply_pressure)


@command()
def robustness(
    problem: ProblemArg,
    command_: SampleCommandOpt,
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    oil_temperature: OilTempOpt = None,
    case: CaseOpt = "scheduled",
    samples: Annotated[
        int, typer.Option("--samples", min=1, max=1_000_000, help="Monte Carlo samples")
    ] = 200,
    seed: Annotated[
        int,
        typer.Option(
            "--seed",
            min=0,
            help="seed of the quasi-random sequence; the same seed draws the same samples",
        ),
    ] = 0,
    one_at_a_time: Annotated[
        bool,
        typer.Option(
            "--one-at-a-time/--no-one-at-a-time",
            help="also run every input at its low and high "
            "bound alone (two runs per input: the tornado chart)",
        ),
    ] = True,
    workers: Annotated[
        int, typer.Option("--workers", min=1, max=64, help="parallel processes")
    ] = 1,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="address of a dask.distributed scheduler (e.g. "
            "tcp://127.0.0.1:8786) to run the samples on (needs camless[dask])",
            show_default=False,
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="result folder (default: results/<problem>/robustness/<rpm>rpm_<p0>MPa_"
            "<command>_<case>/); replaced atomically",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
    spread_fraction: Annotated[
        float,
        typer.Option(
            "--spread-fraction",
            min=0.0,
            max=10.0,
            help="the case's declared spread times this factor around the nominal drive (0: "
            "the nominal drive only), as optimise --robust designs for",
        ),
    ] = 1.0,
) -> None:
    """Monte Carlo of a current table over the problem's declared [uncertainty], each sample
    run by the exact simulator.

    Prints and writes the soft-landing rate with its 95 % interval, percentiles, check pass
    rates, the worst sample, a one-at-a-time table and sensitivity indices: robustness.json,
    samples.csv, impact_histograms.png, landing_fan.png, tornado.png (docs/robustness.md).
    """
    base, prob = uncertain_point(problem, oil_temperature, rpm, supply_pressure)
    spreads = scaled_spreads(base.uncertainty.case(case), spread_fraction, prob)
    if out is None:
        out_dir = report.robustness_out_dir(
            prob, Path(command_), case, spread_fraction=spread_fraction
        )
    else:
        out_dir = out
    report.check_out(out_dir, force=force)
    table, label, runner = _command_and_runner(prob, command_, seed)
    sc = prob.scenario
    with _progress_bar() as bar:
        task = bar.add_task(f"{samples} samples, {case}", total=1)
        mc = monte_carlo(
            prob,
            table,
            spreads,
            samples,
            seed,
            workers,
            scheduler,
            oat=one_at_a_time,
            on_progress=lambda done, total: bar.update(task, completed=done, total=total),
            runner=runner,
        )
    scale = "" if spread_fraction == 1.0 else f" x {spread_fraction:g}"
    title = (
        f"{prob.name}: {label} at {sc.rpm:g} rpm, p_0 = {sc.p_0 / 1e6:g} MPa, {case} spread{scale}"
    )
    files = robustness_files(
        prob, mc, title, command=command_, case=case, spread_fraction=spread_fraction
    )
    with err_console.status("writing results ..."):
        export_dir = write_result_dir(
            out_dir, files, problem=prob.name, kind="robustness", force=force
        )
    _print_robustness(title, files["robustness.json"])
    out_console.print(f"results: {export_dir}/ ({', '.join(files)})", markup=False)


def _command_and_runner(prob: Problem, command_: str, seed: int, noise_per_drive: bool = True):
    """(table, label, runner) of a --command: a closed-loop folder's feedforward and its
    controller in the loop (sensor noise seeded by ``seed``, and by each drive's inputs with
    ``noise_per_drive``), else the table alone (no runner)."""
    with err_console.status("reading the command ...") as status:
        if is_closed_loop(Path(command_)):
            des = read_controller(command_, prob)
            runner = Runner(des, seed, noise_per_drive)
            return des.table, f"closed loop {Path(command_).name}", runner
        table, label = command_table(
            prob, command_, progress=lambda text: status.update(text + " ...")
        )
    return table, label, None


def _print_robustness(title: str, text: str) -> None:
    rep = json.loads(text)
    sl = rep["soft_landing"]
    pc = rep["percentiles"]
    pct = lambda v, k=1.0, d=3: "-" if v is None else f"{v * k:.{d}f}"  # noqa: E731
    rows = [
        (
            "soft landing",
            f"{sl['rate']:.1%}",
            f"{sl['k']} of {sl['n']}, 95 % CI {sl['low']:.1%} .. {sl['high']:.1%}",
        ),
        ("all checks", f"{rep['all_checks']['rate']:.1%}", "window, impacts, stroke, pressure"),
    ]
    for key, name, k, unit in (
        ("seat_velocity_mps", "seat velocity", 1, "m/s"),
        ("buffer_velocity_mps", "buffer velocity", 1, "m/s"),
        ("ta_ratio", "TA/TA_cam", 1, ""),
        ("liftoff_s", "lift-off", 1e3, "ms"),
        ("seating_s", "seating", 1e3, "ms"),
    ):
        p = pc[key]
        rows.append(
            (
                f"{name} p50 / p95 / p99",
                " / ".join(pct(p[q], k) for q in ("p50", "p95", "p99")),
                unit + (f", {p['missing']} missing" if p["missing"] else ""),
            )
        )
    for name, c in rep["checks"].items():
        rows.append((f"pass: {name}", f"{c['rate']:.1%}", ""))
    lead = [r for r in rep["sensitivity"]["indices"] if r["S1"]][:4]
    rows.append(
        (
            "leading sensitivities (S1, seat v)",
            ", ".join(f"{r['input']} {r['S1']:.2f}" for r in lead) or "-",
            "",
        )
    )
    top = rep["one_at_a_time"][:3]
    rows.append(("one at a time, largest", ", ".join(r["input"] for r in top), "seat v swing"))
    rows.append(("worst sample", str(rep["worst"]["sample"]), "inputs in robustness.json"))
    rows.append(("exact simulation p50", pct(rep["sim_wall_s"]["p50"], 1e3, 0), "ms per run"))
    rows.append(("wall time", pct(rep["wall_s"], 1, 1), "s"))
    _print_wide(_table(title, rows))


@command(name="tolerances")
def tolerances(
    problem: ProblemArg,
    command_: SampleCommandOpt,
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    oil_temperature: OilTempOpt = None,
    case: CaseOpt = "scheduled",
    levels: Annotated[
        int,
        typer.Option(
            "--levels",
            min=0,
            max=20,
            help="the scan's smallest fraction of the way to a bound is 2^-LEVELS",
        ),
    ] = TOLERANCE_LEVELS,
    bisections: Annotated[
        int,
        typer.Option("--bisections", min=0, max=20, help="bisections after the first hard landing"),
    ] = TOLERANCE_BISECTIONS,
    seed: Annotated[
        int,
        typer.Option(
            "--seed",
            min=0,
            help="seed of a closed loop's sensor noise: one noise sequence for every run",
        ),
    ] = 0,
    workers: Annotated[
        int, typer.Option("--workers", min=1, max=64, help="parallel processes")
    ] = 1,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="result folder (default: results/<problem>/tolerances/<rpm>rpm_<p0>MPa_"
            "<command>_<case>/); replaced atomically",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
) -> None:
    """How far each declared input may move alone before the command lands hard: per input
    and side, the held fraction of the way from the nominal value to the declared bound.

    Prints the inputs from the tightest and writes tolerances.json, tolerances.csv and
    tolerances.png (docs/robustness.md, "Held tolerances").
    """
    base, prob = uncertain_point(problem, oil_temperature, rpm, supply_pressure)
    spreads = base.uncertainty.case(case)
    out_dir = out or report.robustness_out_dir(prob, Path(command_), case, kind="tolerances")
    report.check_out(out_dir, force=force)
    table, label, runner = _command_and_runner(prob, command_, seed, noise_per_drive=False)
    with _progress_bar() as bar:
        task = bar.add_task(f"{len(spreads)} inputs, two sides", total=1)
        tol = held_tolerances(
            prob,
            table,
            spreads,
            workers,
            runner,
            levels,
            bisections,
            on_progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    sc = prob.scenario
    title = f"{prob.name}: {label} at {sc.rpm:g} rpm, p_0 = {sc.p_0 / 1e6:g} MPa, {case} spread"
    noise = None if runner is None else f"one sensor-noise sequence for every run, seed {seed}"
    files = tolerance_files(prob, tol, title, command=command_, case=case, sensor_noise=noise)
    with err_console.status("writing results ..."):
        export_dir = write_result_dir(
            out_dir, files, problem=prob.name, kind="tolerances", force=force
        )
    _print_tolerances(title, json.loads(files["tolerances.json"]))
    out_console.print(f"results: {export_dir}/ ({', '.join(files)})", markup=False)


def _offset_text(value: float | None, unit: str) -> str:
    """A held or declared offset as a person reads it (%, us, mA, K, SI otherwise)."""
    if value is None:
        return "-"
    k, shown = {"fraction": (100.0, "%"), "s": (1e6, "us"), "A": (1e3, "mA")}.get(unit, (1.0, unit))
    return f"{value * k:+.3g} {shown}".rstrip()


def _print_tolerances(title: str, rep: dict) -> None:
    nom = rep["nominal"]
    rows = [
        (
            "nominal drive",
            "soft" if nom["soft_landing"] else "HARD",
            f"seat {_fmt(nom['seat_velocity_mps'])} / buffer {_fmt(nom['buffer_velocity_mps'])}"
            " m/s" + ("" if nom["soft_landing"] else ": no input holds anything"),
        )
    ]
    for r in rep["held"]:
        held = "whole bound" if r["first_hard_fraction"] is None else f"{r['held_fraction']:.2%}"
        if r["first_hard_fraction"] is None:
            hard = "soft up to the bound"
        elif r["hard_message"]:
            hard = f"from {r['first_hard_fraction']:.2%} the run fails (tolerances.json)"
        else:
            hard = (
                f"hard from {r['first_hard_fraction']:.2%}: seat {_fmt(r['hard_seat_velocity_mps'])}"
                f" / buffer {_fmt(r['hard_buffer_velocity_mps'])} m/s"
            )
        rows.append(
            (
                f"{r['input']} {r['side']}",
                held,
                f"holds {_offset_text(r['held_offset'], r['offset_unit'])} of "
                f"{r['spread']}; {hard}",
            )
        )
    s = rep["search"]
    rows.append(("runs", str(s["runs"]), f"exact runs, {s['wall_s']:.1f} s"))
    _print_wide(_table(title, rows))


# ---------------------------------------------------------------------------------------------
# identification of a drive from recorded cycles (camless.robustness.identify)
@command(name="identify")
def identify(
    problem: ProblemArg,
    command_: Annotated[
        str,
        typer.Option(
            "--command",
            help="the command the records played: a CSV table (t_s / t_ms / t_us and "
            "current_A / current_mA) or a result folder holding current.csv",
        ),
    ],
    records: Annotated[
        list[Path],
        typer.Option(
            "--record",
            help="a recorded cycle: CSV with t_s (on the command's clock) and lift_m; "
            "repeat for more cycles",
        ),
    ],
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    inputs: Annotated[
        str | None,
        typer.Option(
            "--inputs",
            help="the inputs to fit, comma-separated (default: every declared one)",
            show_default=False,
        ),
    ] = None,
    max_iter: Annotated[
        int,
        typer.Option("--max-iter", min=1, max=1000, help="objective evaluations at most"),
    ] = DEFAULT_IDENTIFY_ITER,
    optimise_: Annotated[
        bool,
        typer.Option(
            "--optimise",
            help="also optimise the identified drive and write command.csv, the command "
            "its amplifier plays as the optimum",
        ),
    ] = False,
    out: Annotated[
        Path,
        typer.Option("--out", help="result folder; replaced atomically"),
    ] = Path("results/identified"),
    force: ForceOpt = False,
) -> None:
    """Fit a drive's declared inputs to its recorded cycles (lift readings), the declared
    spread as the prior (docs/robustness.md, "Identification").

    Writes identified.json and identified.csv (with --optimise: command.csv too).
    """
    prob = operating_point(load_problem(problem), rpm, supply_pressure)
    report.check_out(out, force=force)
    names = None if inputs is None else [n.strip() for n in inputs.split(",") if n.strip()]
    table, _ = command_table(prob, command_)
    recs = [read_record(r, table) for r in records]
    with err_console.status(f"fitting {len(recs)} recorded cycle(s) ..."):
        ident = run_identify(prob, recs, names, max_iter=max_iter)
    opt, cmd, failure = None, None, None
    if optimise_:
        with err_console.status("optimising the identified drive ..."):
            try:
                opt, cmd = identified_optimum(prob, ident)
            except (InfeasibleError, SolverError) as exc:
                failure = exc  # the identification is written all the same
    files = identification_files(prob, ident, [str(r) for r in records], opt)
    if opt is not None and opt.valid:
        files["command.csv"] = array_table(*current_rows(cmd, prob.scenario.rpm))
    with err_console.status("writing results ..."):
        write_result_dir(out, files, problem=prob.name, kind="identification", force=force)
    _print_identification(prob, json.loads(files["identified.json"]))
    out_console.print(f"results: {out}/ ({', '.join(files)})", markup=False)
    if failure is not None:
        raise failure
    if opt is not None and not opt.valid:
        raise ValidationFailed(
            "the identified drive's optimum failed validation by exact simulation",
            f"{out}/identified.json",
            "see its optimum block; try more records or --inputs with fewer inputs",
        )


def _print_identification(prob: Problem, rep: dict) -> None:
    fit = rep["fit"]
    rows = [
        (
            r["input"],
            f"{r['fitted']:.6g} {r['unit']}".rstrip(),
            f"nominal {r['nominal']:.6g}, {r['shift_std']:+.2f} prior std",
        )
        for r in rep["inputs"]
    ]
    rows.append(
        (
            "fit",
            f"chi2 {fit['chi2']:.3g}",
            f"{fit['evaluations']} evaluations, {fit['wall_s']:.1f} s",
        )
    )
    best = rep.get("optimum")
    if best is not None:
        rows.append(
            (
                "optimum",
                f"TA/TA_cam {best['ta_ratio']:.4f}",
                f"{'valid' if best['valid'] else 'NOT VALID'}: seat "
                f"{_fmt(best['seat_velocity_mps'])} / buffer {_fmt(best['buffer_velocity_mps'])} m/s",
            )
        )
    sc = prob.scenario
    _print_wide(
        _table(f"{prob.name}: identified at {sc.rpm:g} rpm, p_0 = {sc.p_0 / 1e6:g} MPa", rows)
    )


# ---------------------------------------------------------------------------------------------
# cycle-to-cycle landing adaptation (camless.campaigns.adaptation, camless.io.adaptation)
def parse_fraction(text: str, where: str) -> float:
    """A relative amount from "1%", "1 %" or "0.01"."""
    t = text.strip()
    num = _number(t[:-1].strip() if t.endswith("%") else t)
    if num is None or not math.isfinite(num):
        raise InputError(f"cannot read {text!r} as a fraction", where, 'e.g. "1%" or 0.01')
    return num / 100.0 if t.endswith("%") else num


def parse_duration(text: str, where: str) -> float:
    """A time [s] with its unit ("20 us")."""
    if _number(text.strip()) is not None:
        raise InputError(f"{text.strip()!r} has no unit", where, f'"{text.strip()} us"')
    return parse_quantity(text, "s", where)


def _oil_temperature(text: str, where: str) -> float:
    return parse_temperature(text, where, parse_quantity)


@command()
def adapt(
    problem: ProblemArg,
    command_: Annotated[
        Path,
        typer.Option(
            "--command",
            help="result folder of 'camless optimise' (its current.csv is the nominal table)",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", help="result folder; replaced atomically", show_default=False)
    ],
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    cycles: Annotated[
        int, typer.Option("--cycles", min=1, max=100_000, help="engine cycles")
    ] = 300,
    oil_from: Annotated[
        str, typer.Option("--oil-from", help="oil temperature at the first cycle")
    ] = "20C",
    oil_to: Annotated[
        str, typer.Option("--oil-to", help="oil temperature at the last cycle")
    ] = "90C",
    ripple: Annotated[
        str, typer.Option("--ripple", help="supply-pressure ripple amplitude, relative")
    ] = "1%",
    ripple_period: Annotated[
        float, typer.Option("--ripple-period", min=1e-9, help="ripple period [cycles]")
    ] = 50.0,
    p0_noise: Annotated[
        str, typer.Option("--p0-noise", help="cycle-to-cycle supply-pressure noise, relative rms")
    ] = "0.1%",
    timing_noise: Annotated[
        str, typer.Option("--timing-noise", help="cycle-to-cycle command timing noise, rms")
    ] = "2 us",
    sensor_noise: Annotated[
        str, typer.Option("--sensor-noise", help="timing noise of the contact sensor, rms")
    ] = "0 us",
    gain: Annotated[
        float, typer.Option("--gain", help="the law's integral gain per cycle")
    ] = DEFAULT_GAIN,
    seed: Annotated[
        int, typer.Option("--seed", min=0, help="seed of the drive's and the sensor's noise")
    ] = 0,
    samples: Annotated[
        int,
        typer.Option(
            "--samples",
            min=0,
            max=100_000,
            help="also adapt on this many Monte Carlo drives of the problem's [uncertainty] "
            "(summary.json's monte_carlo block); 0 skips it",
        ),
    ] = 0,
    workers: Annotated[
        int, typer.Option("--workers", min=1, max=64, help="parallel processes")
    ] = 1,
    force: ForceOpt = False,
) -> None:
    """Adapt an optimum's landing timing cycle to cycle from the seat-contact, buffer-contact
    and lift-off times (no position sensor) over a drifting drive, the fixed table beside it.

    Writes cycles.csv, current.csv (the adapted table), summary.json and convergence.png.
    """
    base = load_problem(problem)
    prob = operating_point(base, rpm, supply_pressure)
    if not command_.is_dir():
        raise InputError(
            "--command must be a result folder of 'camless optimise'",
            str(command_),
            "give the folder that holds its current.csv",
        )
    law = Law(gain=gain, sensor_noise=parse_duration(sensor_noise, "--sensor-noise"))
    drift = Drift(
        oil_from=_oil_temperature(oil_from, "--oil-from"),
        oil_to=_oil_temperature(oil_to, "--oil-to"),
        cycles=cycles,
        ripple=parse_fraction(ripple, "--ripple"),
        ripple_period=ripple_period,
        p0_noise=parse_fraction(p0_noise, "--p0-noise"),
        timing_noise=parse_duration(timing_noise, "--timing-noise"),
    )
    spreads = None
    if samples:
        if base.uncertainty is None:
            raise InputError("--samples needs an [uncertainty] table", base.path)
        spreads = base.uncertainty.case("scheduled")
    report.check_out(out, force=force)
    table, label = command_table(prob, command_)
    with _progress_bar() as bar:
        task = bar.add_task(f"{cycles} cycles", total=cycles)
        ad = run_adaptation(
            prob,
            table,
            law,
            drift,
            seed,
            on_progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
        extra = {}
        if spreads:
            task = bar.add_task(f"{samples} drives", total=samples)
            mc = adapted_monte_carlo(
                prob,
                table,
                spreads,
                samples,
                seed,
                law,
                workers=workers,
                on_progress=lambda done, total: bar.update(task, completed=done, total=total),
            )
            extra["monte_carlo"] = mc.summary()
    sc = prob.scenario
    title = f"{prob.name}: {label} adapted at {sc.rpm:g} rpm, p_0 = {sc.p_0 / 1e6:g} MPa"
    files = adaptation_files(prob, ad, title, command=str(command_), **extra)
    with err_console.status("writing results ..."):
        target = write_result_dir(out, files, problem=prob.name, kind="adaptation", force=force)
    _print_adaptation(title, json.loads(files["summary.json"]))
    out_console.print(f"results: {target}/ ({', '.join(files)})", markup=False)


def _print_adaptation(title: str, rep: dict) -> None:
    pct = lambda v, d=3: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
    conv = rep["converged_at_cycle"]
    rows = [
        (
            "converged at cycle",
            "-" if conv is None else str(conv),
            f"{rep['converged_run']} soft in a row",
        )
    ]
    blocks = [("adapted", rep["adapted"]), ("fixed", rep.get("fixed"))]
    if "monte_carlo" in rep:
        mc = rep["monte_carlo"]
        blocks += [
            (f"MC {mc['samples']} adapted", mc["adapted"]),
            (f"MC {mc['samples']} fixed", mc["fixed"]),
        ]
    for who, b in blocks:
        if b is None:
            continue
        sl = b["soft_landing"]
        rows.append(
            (
                f"{who}: soft landing",
                "-" if sl["rate"] is None else f"{sl['rate']:.1%}",
                f"{sl['k']} of {sl['n']}",
            )
        )
        for key, name in (
            ("seat_velocity_mps", "seat v"),
            ("buffer_velocity_mps", "buffer v"),
            ("ta_ratio", "TA/TA_cam"),
        ):
            p = b["percentiles"][key]
            rows.append((f"{who}: {name} p50 / p95", f"{pct(p['p50'])} / {pct(p['p95'])}", ""))
    _print_wide(_table(title, rows))


if __name__ == "__main__":  # pragma: no cover
    app()


# ---------------------------------------------------------------------------------------------
# landing strategies on the same drawn drives (camless.campaigns.comparison)
@command()
def compare(
    problem: ProblemArg,
    open_loop: Annotated[
        Path,
        typer.Option(
            "--open-loop",
            help="result folder of 'camless optimise' (the nominal optimum: the open-loop "
            "strategy, and the table the adaptation starts from)",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", help="result folder; replaced atomically", show_default=False)
    ],
    robust: Annotated[
        Path | None,
        typer.Option(
            "--robust",
            help="result folder of 'camless optimise --robust' (its table in open loop)",
            show_default=False,
        ),
    ] = None,
    closed_loop_: Annotated[
        Path | None,
        typer.Option(
            "--closed-loop",
            help="result folder of 'camless optimise --closed-loop' (its controller in the loop)",
            show_default=False,
        ),
    ] = None,
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    case: Annotated[
        str, typer.Option("--case", help="uncertainty case: 'scheduled' or 'unscheduled'")
    ] = "scheduled",
    samples: Annotated[
        int, typer.Option("--samples", min=1, max=1_000_000, help="drawn drives")
    ] = 1000,
    seed: Annotated[
        int, typer.Option("--seed", min=0, help="seed of the draws and of the sensor noise")
    ] = 0,
    adapt_samples: Annotated[
        int,
        typer.Option(
            "--adapt-samples",
            min=0,
            max=1_000_000,
            help="adapt cycle to cycle on the first this many drives (0 skips the "
            "adaptation; default: every drive)",
            show_default=False,
        ),
    ] = -1,
    adapt_cycles: Annotated[
        int,
        typer.Option("--adapt-cycles", min=1, max=10_000, help="adapted cycles per drive"),
    ] = MC_CYCLES,
    workers: Annotated[
        int, typer.Option("--workers", min=1, max=64, help="parallel processes")
    ] = 1,
    force: ForceOpt = False,
) -> None:
    """Soft landing of the nominal optimum, a robust optimum, the closed loop and the
    cycle-to-cycle adaptation on the same drawn drives of the declared [uncertainty].

    Writes comparison.json, comparison.csv, samples.csv and comparison.png.
    """
    base = load_problem(problem)
    if base.uncertainty is None:
        raise InputError("the problem file declares no [uncertainty] table", base.path)
    spreads = base.uncertainty.case(case)
    prob = operating_point(base, rpm, supply_pressure)
    report.check_out(out, force=force)
    strategies = [strategy_of(prob, "nominal open loop", open_loop)]
    if robust is not None:
        strategies.append(strategy_of(prob, "robust open loop", robust))
    if closed_loop_ is not None:
        strategies.append(strategy_of(prob, "closed loop", closed_loop_, seed))
    n_adapt = samples if adapt_samples < 0 else adapt_samples
    if n_adapt:
        strategies.append(adapted_strategy(prob, open_loop, Law()))
    with _progress_bar() as bar:
        tasks = {s.name: bar.add_task(s.name, total=1) for s in strategies}
        cmp = run_comparison(
            prob,
            spreads,
            strategies,
            samples,
            seed,
            n_adapt or None,
            adapt_cycles,
            workers,
            lambda name, done, total: bar.update(tasks[name], completed=done, total=total),
        )
    sc = prob.scenario
    title = f"{prob.name}: landing strategies at {sc.rpm:g} rpm, p_0 = {sc.p_0 / 1e6:g} MPa, {case}"
    files = comparison_files(prob, cmp, title, case=case)
    with err_console.status("writing results ..."):
        target = write_result_dir(out, files, problem=prob.name, kind="comparison", force=force)
    _print_comparison(title, json.loads(files["comparison.json"]))
    out_console.print(f"results: {target}/ ({', '.join(files)})", markup=False)


def _print_comparison(title: str, rep: dict) -> None:
    pct = lambda p, k=1.0, d=3: "-" if p is None else f"{p * k:.{d}f}"  # noqa: E731
    rows = []
    for s in rep["strategies"]:
        sl, pc = s["soft_landing"], s["percentiles"]
        rows.append(
            (
                s["strategy"],
                f"{sl['rate']:.1%}",
                f"{sl['k']} of {sl['n']} soft (95 % CI {sl['low']:.1%} .. {sl['high']:.1%}); "
                f"seat p50/p95 {pct(pc['seat_velocity_mps']['p50'])} / "
                f"{pct(pc['seat_velocity_mps']['p95'])} m/s; buffer p95 "
                f"{pct(pc['buffer_velocity_mps']['p95'])} m/s; TA/TA_cam p50 "
                f"{pct(pc['ta_ratio']['p50'], d=4)}; peak current p99 "
                f"{pct(pc['peak_current_A']['p99'], 1e3, 2)} mA",
            )
        )
    _print_wide(_table(title, rows))


def parse_fractions(text: str) -> list[float]:
    """``--fractions``: comma-separated spread fractions, e.g. "0,0.25,0.5,1"."""
    return check_fractions(parse_numbers(text, "--fractions", "0,0.25,0.5,1"))


@command(name="robust-price")
def robust_price(
    problem: ProblemArg,
    rpm: RpmOpt = None,
    supply_pressure: PressureOpt = None,
    fractions: Annotated[
        str,
        typer.Option(
            "--fractions",
            help="spread fractions, comma-separated (1: the declared scheduled spread)",
        ),
    ] = ",".join(f"{f:g}" for f in DEFAULT_FRACTIONS),
    scenarios: ScenariosOpt = DEFAULT_SCENARIOS,
    target_rate: TargetRateOpt = DEFAULT_TARGET_RATE,
    samples: Annotated[
        int,
        typer.Option(
            "--samples", min=1, max=1_000_000, help="fresh drives per fraction and per table"
        ),
    ] = DEFAULT_PRICE_SAMPLES,
    input_samples: Annotated[
        int | None,
        typer.Option(
            "--input-samples",
            min=0,
            max=1_000_000,
            help="drives per input with its spread alone (0 skips; default: --samples)",
            show_default=False,
        ),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="seed of the fresh drives")] = 1,
    max_iterations: Annotated[
        int | None,
        typer.Option(
            "--max-iterations",
            min=1,
            max=100_000,
            help="Ipopt iterations of each robust solve (default: [ocp] max_iter)",
            show_default=False,
        ),
    ] = None,
    workers: Annotated[
        int, typer.Option("--workers", min=1, max=64, help="parallel processes")
    ] = 1,
    sample: SampleOpt = DEFAULT_SAMPLE_TEXT,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="folder for price.csv / .json / .png (default: "
            "results/<problem>/robust_price_<rpm>rpm_<p0>MPa/)",
            show_default=False,
        ),
    ] = None,
    force: ForceOpt = False,
) -> None:
    """The price of robustness: TA/TA_cam of the robust optimum against the spread it is
    designed for, each point's soft-landing rate on fresh drives beside the nominal table's,
    the largest spread at which the nominal table reaches --target-rate, and each input's rate
    with its spread alone.

    Writes price.csv, price.json and price.png. Exit 0 when every fraction was designed (passing
    or not: the table says which reach the target), 4 if a robust design did not converge, 3 if
    one was infeasible, 2 for bad input.
    """
    base = load_problem(problem)
    if base.uncertainty is None:
        raise InputError(
            "robust-price needs an [uncertainty] table in the problem file",
            base.path,
            "add one, see problems/intake_4ws2em10.toml and docs/robustness.md",
        )
    prob = operating_point(base, rpm, supply_pressure)
    fracs = parse_fractions(fractions)
    dt = parse_sample(sample)
    out_dir = report.robust_price_out_dir(prob) if out is None else out
    report.check_out(out_dir, force=force)
    with err_console.status("price of robustness ...") as status:
        price = price_of_robustness(
            prob,
            base.uncertainty.case("scheduled"),
            fracs,
            scenarios,
            samples,
            seed,
            target_rate,
            input_samples,
            max_iterations,
            workers,
            sample=dt,
            progress=lambda text: status.update(text + " ..."),
        )
    sc = prob.scenario
    title = f"{prob.name}: price of robustness at {sc.rpm:g} rpm, p_0 = {sc.p_0 / 1e6:g} MPa"
    with err_console.status("writing results ..."):
        target = write_price(out_dir, price, title, force=force)
    _print_wide(_table(title, price_rows(price)))
    out_console.print(f"results: {target}/ (price.csv, price.json, price.png)", markup=False)
    if price.exit_code:
        raise typer.Exit(price.exit_code)


def price_rows(price) -> list[tuple[str, str, str]]:
    """The printed rows of a price of robustness: one per fraction, the limit, the inputs."""
    pct = lambda v: "-" if v is None else f"{v:.1%}"  # noqa: E731
    rows = [
        (
            "nominal optimum",
            _fmt(price.nominal.figures["ta_ratio"]),
            f"TA/TA_cam ({'VALID' if price.nominal.valid else 'FAILED'}); {price.samples} "
            f"fresh drives per fraction, seed {price.seed}, {price.scenarios} design scenarios",
        )
    ]
    for r in price.rows:
        robust = (
            f"robust {pct(r['robust_rate'])} soft, loss {pct(_no_negative_zero(r['ta_loss']))}"
            if r["ta_ratio"] is not None
            else f"robust design: {r['status']} ({r['message']})"
        )
        rows.append(
            (
                f"spread x {r['spread_fraction']:g}",
                _fmt(r["ta_ratio"]),
                f"{robust}; nominal table {pct(r['nominal_rate'])} soft",
            )
        )
    lim = price.limit
    fails, robust = lim["nominal_fails_at"], lim["robust_fraction"]
    fails_text = "no fraction fails" if fails is None else f"fails at {fails:.4g}"
    robust_text = (
        "no robust table passes" if robust is None else f"robust tables pass up to {robust:g}"
    )
    rows.append(
        (
            "open-loop limit",
            "-" if lim["nominal_fraction"] is None else f"{lim['nominal_fraction']:.4g}",
            f"largest spread fraction where the nominal table lands softly in >= "
            f"{price.target_rate:.0%} ({fails_text}); {robust_text}",
        )
    )
    for e in price.inputs[:5]:
        rows.append((f"  {e['input']} alone", pct(e["rate"]["rate"]), "nominal table, soft"))
    return rows
