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
        [--unknown p_0_ripple,timing_jitter] [--identify N [--rounds R]] [--workers 2]
        [--out FILE.json]

``--identify N``: the design does not know the drive; it identifies it
(camless.robustness.identify) from N learning cycles - the nominal optimum's table played on
the drive, each cycle with its own ripple and jitter, the lift read at the [sensor] rate with
its noise - and optimises the identified drive. ``--rounds R``: R times, each round N more
cycles with the last round's command, identified from all cycles so far.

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
from dataclasses import replace
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from camless.control.design import design
from camless.control.loop import Runner
from camless.errors import CamlessError
from camless.optimisation.pipeline import optimise
from camless.problem.parameters import load_problem, parse_quantity
from camless.robustness import sampling
from camless.robustness.identify import command_of, drive_of, identify, simulated_record
from camless.robustness.montecarlo import run_one
from camless.robustness.stats import rate_interval

IDENTIFY_SEED = 1000  # with the drive's index: the learning cycles' draws and noise
PER_CYCLE = ("p_0_ripple", "timing_jitter")
_STATE: dict = {}


def known_values(names: list[str], row: np.ndarray, unknown) -> dict[str, float]:
    """The drawn values a known-drive design is given: every input of ``row`` but the
    unknown ones (which the design takes at their nominal values)."""
    return {n: float(v) for n, v in zip(names, row) if n not in unknown}


def _init(prob, unknown, cycles: int, rounds: int) -> None:
    nominal = optimise(prob)
    _STATE.update(prob=prob, unknown=unknown, warm=nominal.seed, table=nominal.table)
    _STATE.update(cycles=cycles, rounds=rounds, spreads=prob.uncertainty.case("scheduled"))
    _STATE["names"] = list(_STATE["spreads"])


def cycle_row(row: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The drive of ``row`` in another cycle: its ripple and jitter drawn anew."""
    out = row.copy()
    names, spreads, p_0 = _STATE["names"], _STATE["spreads"], _STATE["prob"].scenario.p_0
    for n in PER_CYCLE:
        if n in spreads:
            out[names.index(n)] = sampling.spread_value(spreads[n], rng.random(1), 0.0, p_0)[0]
    return out


def designed(k: int, row: np.ndarray):
    """The optimum the design makes for drive k and the command that plays it: from the drawn
    values themselves, or (``--identify``) from an identification of learning cycles."""
    prob, unknown, names = _STATE["prob"], _STATE["unknown"], _STATE["names"]
    if not _STATE["cycles"]:
        known = known_values(names, row, unknown)
        opt = optimise(drive_of(prob, known), warm=_STATE["warm"])
        return opt, command_of(opt.table, known), {}
    rng = np.random.default_rng([IDENTIFY_SEED, k])
    command, records, ident = _STATE["table"], [], None
    for _ in range(_STATE["rounds"]):
        records += [
            simulated_record(prob, command, names, cycle_row(row, rng), rng)
            for _ in range(_STATE["cycles"])
        ]
        ident = identify(prob, records, start=ident)
        drive = ident.drive(prob)
        if "p_0_ripple" not in unknown:  # the cycle's supply pressure read
            ripple = row[names.index("p_0_ripple")]
            drive = drive.with_operating_point(p_0=drive.scenario.p_0 + ripple)
        opt = optimise(drive, warm=_STATE["warm"])
        command = ident.command(opt.table)
    return opt, command, dict(chi2=ident.chi2, identify_s=ident.wall_s)


def one_drive(args) -> dict:
    """The design's optimum of drawn drive k, open and closed loop on the drive."""
    k, row = args
    prob, names = _STATE["prob"], _STATE["names"]
    wall = time.perf_counter()
    try:
        opt, command, extra = designed(k, row)
        open_loop = run_one(prob, command, names, row)
        closed = run_one(prob, command, names, row, runner=Runner(design(opt), 0))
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


def main(argv: list[str]) -> int:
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
    ap.add_argument("--out")
    ap.add_argument("--rows", action="store_true", help="--out holds one row per drive too")
    a = ap.parse_args(argv)
    p_0 = parse_quantity(a.supply_pressure, "Pa", "--supply-pressure")
    prob = load_problem(a.problem).with_operating_point(rpm=a.rpm, p_0=p_0)
    prob = replace(prob, ocp=dict(prob.ocp, feedback_margin=a.margin))
    unknown = tuple(u for u in a.unknown.split(",") if u)
    spreads = prob.uncertainty.case("scheduled")
    X = sampling.draw(prob, spreads, a.samples, 0)
    wall = time.perf_counter()
    with Pool(a.workers, initializer=_init, initargs=(prob, unknown, a.identify, a.rounds)) as pool:
        rows = sorted(pool.imap_unordered(one_drive, enumerate(X)), key=lambda r: r["k"])
    res = dict(
        rpm=a.rpm,
        p_0_Pa=p_0,
        feedback_margin=a.margin,
        unknown=list(unknown),
        wall_s=time.perf_counter() - wall,
        **summary(rows, a.samples),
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
