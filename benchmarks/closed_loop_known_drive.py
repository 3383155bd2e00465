"""What knowing the drive would give: each drawn drive's own optimum, open and closed loop.

The position feedback (camless.control) and the robust tables track or hedge one table for
every drive of the declared spread. This measures the other way round: for every drive drawn
from the scheduled [uncertainty], the optimum of that drive itself (the drive's persistent
inputs known, as an identification would give them), run on the drive by the exact simulator
- open loop, and with the controller designed around it in the loop. The inputs that change
from cycle to cycle (``--unknown``, default the supply ripple and the timing jitter) stay
unknown to the design: the drive gets its drawn values, the optimum the nominal ones. The
amplifier's gain and offset and the timing offset, persistent, are known: the command is the
drive's optimum mapped back through them ((i - offset) / (1 + gain), earlier by the offset),
so that the amplifier plays the optimum itself.

    python benchmarks/closed_loop_known_drive.py problems/intake_4ws2em10.toml \
        [--rpm 3000] [--supply-pressure 6MPa] [--margin 0.5] [--samples 40] \
        [--unknown p_0_ripple,timing_jitter] [--identify N [--rounds R] [--refit]] [--workers 2]
        [--landing-margin 0.5] [--pressure-step 0.005 [--cell-guard G] [--own-cell]]
        [--reference-step 0.001] [--pressure-noise 0.001]
        [--controller KEY=VALUE,...] [--drives K,...] [--out FILE.json [--rows]]

``--identify N``: the design does not know the drive; it identifies it
(camless.robustness.identify) from N learning cycles - the nominal optimum's table played on
the drive, each cycle with its own ripple and jitter, the lift read at the [sensor] rate with
its noise - and optimises the identified drive. ``--rounds R``: R times, each round N more
cycles with the last round's command, identified from all cycles so far. ``--refit``: N more
cycles with the last command, identified from all, and the controller designed on that drive
(its reference the last command as that drive's amplifier plays it); the table stays.

``--pressure-step S`` (with the ripple known, i.e. read): the design is not made at the
cycle's read supply pressure itself but at the nearest pressure of an axis p_0 (1 + k S), as an
ECU with one table per rail pressure would pick it, shifted so that a table serves the cell of
readings where the nominal optimum keeps the most landing margin (``window_centre``; S = 0: the
read pressure, shifted the same way; ``--cell-guard G``: the margin taken over the cell
widened by G on each side). ``--own-cell``: each drive's cell placed on its own table, as a
calibration on the drive would place it: the design's table run on the design's drive at
p (1 + r), each r with the table played on time and at the declared jitter's bounds; the cell
nearest the table's own pressure that keeps a landing margin of ``CELL_FLOOR`` (``near_cell``;
none: the cell with the most margin; none soft: the nominal cell); a reading outside the cell
takes the neighbouring table of the axis. ``--landing-margin`` and ``--controller`` set the
problem's [ocp] landing_margin and [controller] values for every design; ``--drives 1,3,15``
runs only those of the drawn drives. ``--reference-step S``: the controller's reference is the
table's run at the cycle's supply pressure as the design knows it (S = 0), or at the nearest
pressure of a grid p_table (1 + j S) of references a table holds (an ECU's set per cell);
default: the table's own pressure. ``--pressure-noise S`` (with the ripple read): the reading
of the cycle's supply pressure errs by a normal error of rms S p_0, drawn per drive
(``reading_error``); the table, its axis cell and the reference are those of the read value,
the drive runs at the true one.

Prints the soft landings of the open and the closed loop among the drawn drives (the same
drives as ``camless robustness --seed 0``), the largest seat and buffer impact velocities and
the median TA/TA_cam; ``--out`` writes that summary as JSON (``--rows``: with one row per
drive).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import dataclass, fields, replace
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from camless.control.design import design
from camless.control.loop import Runner
from camless.errors import CamlessError
from camless.optimisation.pipeline import optimise
from camless.problem.parameters import load_problem, parse_quantity
from camless.robustness import sampling
from camless.robustness.identify import (
    TABLE_INPUTS,
    command_of,
    drive_of,
    identify,
    simulated_record,
)
from camless.robustness.montecarlo import run_one
from camless.robustness.stats import rate_interval
from camless.simulation.current import CurrentTable

IDENTIFY_SEED = 1000  # with the drive's index: the learning cycles' draws and noise
PRESSURE_SEED = 3000  # with the drive's index: the error of its cycle's pressure reading
PER_CYCLE = ("p_0_ripple", "timing_jitter")
WINDOW_REACH, WINDOW_STEP = 0.02, 0.0005  # the nominal table's landing margins over p_0
OWN_REACH = 0.01  # --own-cell: a drive's own table's landing margins over p_0
CELL_FLOOR = 0.25  # --own-cell: the landing margin a drive's cell keeps (seat below 0.75 v_max)
_STATE: dict = {}


@dataclass(frozen=True)
class Schedule:
    """The supply pressure a design is made for, from the cycle's reading: the tables of a
    pressure axis p_set (1 + k step) (step 0: every pressure), the one made at
    p_read / (1 + centre) rounded to the axis: a table made at p serves the readings
    p (1 + centre +- step / 2), the cell ``window_centre`` finds the most margin in."""

    p_set: float
    step: float
    centre: float

    def pressure(self, p_read: float) -> float:
        p = p_read / (1.0 + self.centre)
        if not self.step:
            return p
        return self.p_set * (1.0 + self.step * round((p / self.p_set - 1.0) / self.step))


def landing_margins(
    prob, table, reach: float = WINDOW_REACH, step: float = WINDOW_STEP, jitters=(0.0,)
):
    """(r, margin): the drive of ``prob`` at supply pressures p_0 (1 + r) around the table's
    own, r in steps of ``step`` within +-``reach``, and the table's landing margin there, the
    smaller of 1 - v_seat / v_seat_max and 1 - v_buffer / v_buffer_max (negative: hard); with
    ``jitters`` [s], the smallest margin over the table played that much late."""
    sc = prob.scenario
    r = np.arange(-round(reach / step), round(reach / step) + 1) * step
    margin = []
    for x in r:
        worst = np.inf
        for jitter in jitters:
            row = np.array([sc.p_0 * (1 + x), jitter])
            f = run_one(prob, table, ["p_0", "timing_jitter"], row).figures
            seat, buffer = f["seat_velocity_mps"], f["buffer_velocity_mps"]
            worst = min(worst, 1 - seat / sc.v_seat_max, 1 - buffer / sc.v_buffer_max)
        margin.append(worst)
    return r, np.array(margin)


def best_cell(r: np.ndarray, margin: np.ndarray, step: float, guard: float = 0.0):
    """(centre, margin) of the cell r in [c - step / 2, c + step / 2] whose smallest landing
    margin over the cell widened by ``guard`` on each side is the largest, and that margin."""
    half = round((step / 2 + guard) / (r[1] - r[0]))
    cells = range(half, len(r) - half)
    best = max(cells, key=lambda k: (margin[k - half : k + half + 1].min(), -abs(r[k])))
    return float(r[best]), float(margin[best - half : best + half + 1].min())


def near_cell(r: np.ndarray, margin: np.ndarray, step: float, floor: float = CELL_FLOOR):
    """(centre, margin) of the cell nearest the table's own pressure whose smallest landing
    margin is at least ``floor`` (the ``best_cell`` where none is): readings near the table's
    pressure, where the neighbouring table of the axis lands as this one does."""
    half = round(step / 2 / (r[1] - r[0]))
    worst = {k: margin[k - half : k + half + 1].min() for k in range(half, len(r) - half)}
    good = [k for k, m in worst.items() if m >= floor]
    if not good:
        return best_cell(r, margin, step)
    k = min(good, key=lambda k: abs(r[k]))
    return float(r[k]), float(worst[k])


def window_centre(r: np.ndarray, margin: np.ndarray, step: float, guard: float = 0.0) -> float:
    """Where a table serves the readings of its pressure-axis cell (width ``step``): the
    ``best_cell`` (the guard keeps the cell off an edge whose place differs from drive to
    drive); a window with no soft cell is refused."""
    centre, worst = best_cell(r, margin, step, guard)
    if worst <= 0:
        raise SystemExit(
            f"no cell of {100 * step:g} % of p_0 (guard {100 * guard:g} %) the nominal optimum"
            " lands softly"
        )
    return centre


def known_values(names: list[str], row: np.ndarray, unknown) -> dict[str, float]:
    """The drawn values a known-drive design is given: every input of ``row`` but the
    unknown ones (which the design takes at their nominal values)."""
    return {n: float(v) for n, v in zip(names, row) if n not in unknown}


def _init(
    prob,
    unknown,
    cycles,
    rounds,
    schedule,
    own_cell=False,
    reference_step=None,
    refit=False,
    pressure_noise=0.0,
) -> None:
    nominal = optimise(prob)
    _STATE.update(prob=prob, unknown=unknown, warm=nominal.seed, table=nominal.table)
    _STATE.update(schedule=schedule, own_cell=own_cell, reference_step=reference_step)
    _STATE.update(refit=refit, pressure_noise=pressure_noise)
    _STATE.update(cycles=cycles, rounds=rounds, spreads=prob.uncertainty.case("scheduled"))
    _STATE["names"] = list(_STATE["spreads"])
    jitter = _STATE["spreads"].get("timing_jitter")
    unknown_jitter = jitter is not None and "timing_jitter" in unknown
    _STATE["jitters"] = (jitter.lo, 0.0, jitter.hi) if unknown_jitter else (0.0,)


def cycle_row(row: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The drive of ``row`` in another cycle: its ripple and jitter drawn anew."""
    out = row.copy()
    names, spreads, p_0 = _STATE["names"], _STATE["spreads"], _STATE["prob"].scenario.p_0
    for n in PER_CYCLE:
        if n in spreads:
            out[names.index(n)] = sampling.spread_value(spreads[n], rng.random(1), 0.0, p_0)[0]
    return out


def scheduled(drive):
    """The drive at the supply pressure its design is made for (``--pressure-step``)."""
    sch = _STATE["schedule"]
    return (
        drive if sch is None else drive.with_operating_point(p_0=sch.pressure(drive.scenario.p_0))
    )


@dataclass(frozen=True)
class Designed:
    """What the design makes for one drive.

    Attributes:
        opt: the optimum of the drive as the design knows it.
        command: the command that plays it on the drive.
        extra: figures of the design (for the drive's row).
        p_read: the cycle's supply pressure as the design knows it [Pa].
        basis: the drive the controller is designed on (at the table's pressure) and the
            table its amplifier plays; None: the optimum's own problem and table.
    """

    opt: object
    command: CurrentTable
    extra: dict
    p_read: float
    basis: tuple | None = None


def designed(k: int, row: np.ndarray) -> Designed:
    """The design of drive k: from the drawn values themselves, or (``--identify``) from an
    identification of learning cycles (``--refit``: the controller on the drive fitted to the
    last command's own cycles too)."""
    prob, unknown, names = _STATE["prob"], _STATE["unknown"], _STATE["names"]
    if not _STATE["cycles"]:
        known = known_values(names, row, unknown)
        if "p_0_ripple" in known:
            known["p_0_ripple"] += reading_error(k)
        drive = drive_of(prob, known)
        opt, extra = _axis_optimum(drive)
        return Designed(opt, command_of(opt.table, known), extra, drive.scenario.p_0)
    rng = np.random.default_rng([IDENTIFY_SEED, k])
    command, records, ident = _STATE["table"], [], None
    for _ in range(_STATE["rounds"]):
        records += _learning_cycles(command, row, rng)
        ident = identify(prob, records, start=ident)
        drive = _read_drive(ident, row, k)
        opt, extra = _axis_optimum(drive)
        command = ident.command(opt.table)
    extra.update(chi2=ident.chi2, identify_s=ident.wall_s)
    if not _STATE["refit"]:
        return Designed(opt, command, extra, drive.scenario.p_0)
    refit = identify(prob, records + _learning_cycles(command, row, rng), start=ident)
    drive = _read_drive(refit, row, k)
    extra.update(refit_chi2=refit.chi2, refit_s=refit.wall_s)
    basis = (drive.with_operating_point(p_0=opt.prob.scenario.p_0), played(command, refit))
    return Designed(opt, command, extra, drive.scenario.p_0, basis)


def _learning_cycles(command: CurrentTable, row: np.ndarray, rng) -> list:
    """``--identify`` records of ``command`` played on the drive of ``row``, each cycle with
    its own ripple, jitter and sensor noise."""
    prob, names = _STATE["prob"], _STATE["names"]
    return [
        simulated_record(prob, command, names, cycle_row(row, rng), rng)
        for _ in range(_STATE["cycles"])
    ]


def _read_drive(ident, row: np.ndarray, k: int):
    """The identified drive of drive k, at the cycle's read supply pressure if the ripple is
    read."""
    drive = ident.drive(_STATE["prob"])
    if "p_0_ripple" in _STATE["unknown"]:
        return drive
    ripple = row[_STATE["names"].index("p_0_ripple")]
    return drive.with_operating_point(p_0=drive.scenario.p_0 + ripple + reading_error(k))


def reading_error(k: int) -> float:
    """The error [Pa] of drive k's supply-pressure reading (``--pressure-noise``): normal, of
    that rms share of p_0, seeded by the drive's index; 0 without the option."""
    rms = _STATE.get("pressure_noise", 0.0)
    if not rms:
        return 0.0
    rng = np.random.default_rng([PRESSURE_SEED, k])
    return float(rms * _STATE["prob"].scenario.p_0 * rng.standard_normal())


def played(command: CurrentTable, ident) -> CurrentTable:
    """The table the identified drive's amplifier makes of ``command`` (its identified gain,
    offset and timing offset: the inverse of :func:`command_of`)."""
    inputs = [n for n in TABLE_INPUTS if n in ident.values]
    row = np.array([ident.values[n] for n in inputs])
    return sampling.drawn_drive(_STATE["prob"], command, inputs, row)[1]


def _axis_optimum(drive):
    """The optimum of ``drive`` (at its read supply pressure) at the pressure its table is made
    for; with ``--own-cell`` the drive's own cell: the landing margins of that table on the
    drive (as the design knows it) place the cell, and a reading outside it takes the
    neighbouring table."""
    opt = optimise(scheduled(drive), warm=_STATE["warm"])
    sch = _STATE["schedule"]
    if not _STATE["own_cell"] or not opt.valid:
        return opt, {}
    r, margin = landing_margins(opt.prob, opt.table, OWN_REACH, jitters=_STATE["jitters"])
    centre, worst = near_cell(r, margin, sch.step)
    if worst <= 0:  # no soft cell of the drive's own: the nominal one
        return opt, dict(centre=sch.centre, own_margin=worst)
    p = replace(sch, centre=centre).pressure(drive.scenario.p_0)
    if not np.isclose(p, opt.prob.scenario.p_0, rtol=1e-9, atol=0.0):
        opt = optimise(drive.with_operating_point(p_0=p), warm=_STATE["warm"])
    return opt, dict(centre=centre, own_margin=worst)


def reference_pressure(p_table: float, p_read: float, step: float | None) -> float:
    """The supply pressure [Pa] of the controller's reference (``--reference-step``): the
    table's own (None), the reading (0), or the reading rounded to a grid p_table (1 + j step)
    of references the table holds."""
    if step is None:
        return p_table
    if not step:
        return p_read
    return p_table * (1.0 + step * round((p_read / p_table - 1.0) / step))


def controller(d: Designed):
    """The controller around the design's table: on its basis (the optimum's own problem and
    table, or ``--refit``'s), the reference at the pressure ``--reference-step`` gives."""
    step = _STATE["reference_step"]
    if step is None and d.basis is None:  # the optimum's own design
        return design(d.opt)
    drive, table = d.basis or (d.opt.prob, d.opt.table)
    p_ref = reference_pressure(d.opt.prob.scenario.p_0, d.p_read, step)
    return design(replace(d.opt, table=table), drive.with_operating_point(p_0=p_ref))


def one_drive(args) -> dict:
    """The design's optimum of drawn drive k, open and closed loop on the drive."""
    k, row = args
    prob, names = _STATE["prob"], _STATE["names"]
    wall = time.perf_counter()
    try:
        d = designed(k, row)
        opt, command, extra = d.opt, d.command, d.extra
        open_loop = run_one(prob, command, names, row)
        closed = run_one(prob, command, names, row, runner=Runner(controller(d), 0))
    except CamlessError as exc:
        return dict(k=k, error=str(exc).splitlines()[0])
    return dict(
        k=k,
        valid=opt.valid,
        ta_ratio=opt.figures["ta_ratio"],
        wall_s=time.perf_counter() - wall,
        **extra,
        **{
            f"{name}_{key}": s.figures[fig]
            for name, s in (("open", open_loop), ("closed", closed))
            for key, fig in (
                ("seat", "seat_velocity_mps"),
                ("buffer", "buffer_velocity_mps"),
                ("ta", "ta_ratio"),
            )
        },
        open_soft=open_loop.soft,
        closed_soft=closed.soft,
    )


def summary(rows: list[dict], n: int) -> dict:
    ok = [r for r in rows if "error" not in r]
    out = dict(samples=n, failed=n - len(ok), valid=sum(r["valid"] for r in ok))
    for loop in ("open", "closed"):
        out[loop] = dict(
            soft_landing=rate_interval(sum(r[f"{loop}_soft"] for r in ok), n),
            seat_max_mps=max((r[f"{loop}_seat"] for r in ok), default=None),
            buffer_max_mps=max((r[f"{loop}_buffer"] for r in ok), default=None),
            ta_ratio_p50=statistics.median(r[f"{loop}_ta"] for r in ok) if ok else None,
        )
    return out


def controller_of(ctl, settings: str):
    """``ctl`` with the SI values of ``settings`` ("key=value,...", keys of [controller])."""
    keys = {f.name for f in fields(ctl)}
    kv = dict(item.split("=", 1) for item in settings.split(","))
    if not set(kv) <= keys:
        raise SystemExit(
            f"--controller: unknown keys {sorted(set(kv) - keys)}; known: {sorted(keys)}"
        )
    return replace(ctl, **{k: float(v) for k, v in kv.items()})


def problem_of(a, p_0: float):
    """The problem of the command line: its operating point, [ocp] and [controller] options."""
    prob = load_problem(a.problem).with_operating_point(rpm=a.rpm, p_0=p_0)
    prob = replace(prob, ocp=dict(prob.ocp, feedback_margin=a.margin))
    if a.landing_margin is not None:
        prob = replace(prob, ocp=dict(prob.ocp, landing_margin=a.landing_margin))
    if a.controller:
        prob = replace(prob, controller=controller_of(prob.controller, a.controller))
    return prob


def schedule_of(prob, a) -> Schedule | None:
    """The pressure axis of ``--pressure-step``, its cell placed on the nominal optimum's
    landing margins (None without the option)."""
    if a.pressure_step is None:
        if a.own_cell:
            raise SystemExit("--own-cell places a cell of --pressure-step: give that too")
        return None
    r, margin = landing_margins(prob, optimise(prob).table)
    centre = window_centre(r, margin, a.pressure_step, a.cell_guard)
    print(
        f"a table serves the readings {100 * centre:+.2f} +- {50 * a.pressure_step:g} % of its p_0"
    )
    return Schedule(prob.scenario.p_0, a.pressure_step, centre)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem")
    ap.add_argument("--rpm", type=float, default=3000.0)
    ap.add_argument("--supply-pressure", default="6MPa")
    ap.add_argument("--margin", type=float, default=0.0, help="[ocp] feedback_margin")
    ap.add_argument("--samples", type=int, default=40)
    ap.add_argument("--unknown", default=",".join(PER_CYCLE))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--identify", type=int, default=0, help="learning cycles per round")
    ap.add_argument("--rounds", type=int, default=1, help="identification rounds")
    ap.add_argument("--landing-margin", type=float, help="[ocp] landing_margin")
    ap.add_argument(
        "--pressure-step",
        type=float,
        help="design at the read pressure's table of a pressure axis of this step (share of p_0;"
        " 0: at the read pressure), its cell where the nominal optimum keeps the most margin",
    )
    ap.add_argument(
        "--controller",
        default="",
        help="[controller] settings, e.g. process_noise=0.01,weight_current=10",
    )
    ap.add_argument(
        "--cell-guard",
        type=float,
        default=0.0,
        help="the axis cell's guard (share of p_0): its margin is taken over the cell widened by it",
    )
    ap.add_argument(
        "--own-cell",
        action="store_true",
        help="with --pressure-step: each drive's cell placed on its own table's landing margins",
    )
    ap.add_argument(
        "--reference-step",
        type=float,
        help="the controller's reference at the cycle's read supply pressure (0), or at the"
        " nearest of the table's references every STEP (share of p_0); default: the table's own",
    )
    ap.add_argument(
        "--refit",
        action="store_true",
        help="with --identify: the controller designed on the drive identified from the last"
        " command's own cycles too (one more set of learning cycles; the table stays)",
    )
    ap.add_argument(
        "--pressure-noise",
        type=float,
        default=0.0,
        help="rms error of the cycle's supply-pressure reading (share of p_0; normal, seeded"
        " per drive); the design takes the read value, the drive the true one",
    )
    ap.add_argument("--drives", help="only these of the drawn drives, e.g. 1,3,15")
    ap.add_argument("--out")
    ap.add_argument("--rows", action="store_true", help="--out holds one row per drive too")
    return ap


def main(argv: list[str]) -> int:
    a = parser().parse_args(argv)
    if a.refit and not a.identify:
        raise SystemExit("--refit refits an identification: give --identify N too")
    if a.pressure_noise and "p_0_ripple" in a.unknown.split(","):
        raise SystemExit(
            "--pressure-noise is the error of a read ripple: leave p_0_ripple out of --unknown"
        )
    if a.pressure_noise < 0:
        raise SystemExit("--pressure-noise is an rms: give 0 or more")
    p_0 = parse_quantity(a.supply_pressure, "Pa", "--supply-pressure")
    prob = problem_of(a, p_0)
    schedule = schedule_of(prob, a)
    unknown = tuple(u for u in a.unknown.split(",") if u)
    spreads = prob.uncertainty.case("scheduled")
    X = sampling.draw(prob, spreads, a.samples, 0)
    drives = list(enumerate(X))
    if a.drives:
        drives = [drives[int(k)] for k in a.drives.split(",")]
    wall = time.perf_counter()
    with Pool(
        a.workers,
        initializer=_init,
        initargs=(
            prob,
            unknown,
            a.identify,
            a.rounds,
            schedule,
            a.own_cell,
            a.reference_step,
            a.refit,
            a.pressure_noise,
        ),
    ) as pool:
        rows = sorted(pool.imap_unordered(one_drive, drives), key=lambda r: r["k"])
    res = dict(
        rpm=a.rpm,
        p_0_Pa=p_0,
        feedback_margin=a.margin,
        landing_margin=prob.ocp["landing_margin"],
        pressure_step=a.pressure_step,
        centre=schedule and schedule.centre,
        cell_guard=a.cell_guard,
        own_cell=a.own_cell,
        reference_step=a.reference_step,
        refit=a.refit,
        pressure_noise=a.pressure_noise,
        controller=a.controller,
        unknown=list(unknown),
        wall_s=time.perf_counter() - wall,
        drives=a.drives,
        **summary(rows, len(drives)),
    )
    for r in rows:
        if "error" in r:
            print(f"drive {r['k']}: {r['error']}")
    for loop in ("open", "closed"):
        s = res[loop]
        sl = s["soft_landing"]
        print(
            f"{loop:6s} soft {sl['k']}/{sl['n']} ({100 * sl['rate']:.1f} %, "
            f"{100 * sl['low']:.1f} .. {100 * sl['high']:.1f} %), seat max {s['seat_max_mps']:.3f}, "
            f"buffer max {s['buffer_max_mps']:.3f} m/s, TA/TA_cam p50 {s['ta_ratio_p50']:.4f}"
        )
    if a.out:
        if a.rows:
            res["rows"] = rows
        Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
