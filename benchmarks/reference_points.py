"""Cold optimise() on the 14 reference points of docs/optimisation.md (section 7): validity,
time-area and NLP solve time per point, with optional [ocp] overrides.

    .venv/bin/python benchmarks/reference_points.py                   # the problem file as is
    .venv/bin/python benchmarks/reference_points.py coarse_start=0    # e.g. without the coarse start

Points: 1000, 2000, 3000, 3100, 4000, 5000 rpm at 6 MPa; 1000, 2000, 3000, 4000, 5000, 6000,
1500, 3500 rpm at 10 MPa (intake). About 40 s on an otherwise idle 2-core machine.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

from camless.errors import InfeasibleError, SolverError
from camless.optimisation.pipeline import optimise
from camless.problem.parameters import load_problem

PROBLEM = Path(__file__).resolve().parent.parent / "problems" / "intake_4ws2em10.toml"
POINTS = (
    [(r, 6) for r in (1000, 2000, 3000, 3100, 4000, 5000)]
    + [(r, 10) for r in (1000, 2000, 3000, 4000, 5000, 6000)]
    + [(1500, 10), (3500, 10)]
)


def main(args: list[str]) -> None:
    base = load_problem(PROBLEM)
    over = {}
    for a in args:
        k, v = a.split("=")
        over[k] = float(v) if any(c in v for c in ".e") else int(v)
    base = dataclasses.replace(base, ocp=dict(base.ocp, **over))
    n_valid, solve_s, ta_sum, wall0 = 0, 0.0, 0.0, time.time()
    for rpm, p0 in POINTS:
        prob = base.with_operating_point(rpm=rpm, p_0=p0 * 1e6)
        try:
            opt = optimise(prob)
        except (InfeasibleError, SolverError) as exc:
            print(f"{rpm} rpm {p0} MPa: {type(exc).__name__}: {str(exc).splitlines()[0][:90]}")
            continue
        f = opt.validation.sim.figures
        s = sum(x["wall_s"] for x in opt.solves)
        solve_s += s
        n_valid += opt.valid
        ta_sum += f["ta_ratio"] if opt.valid else 0.0
        ph = "" if opt.phasing is None else f", re-timed {opt.phasing.delta_s * 1e6:+.1f} us"
        print(
            f"{rpm} rpm {p0} MPa: {'VALID' if opt.valid else 'invalid'}, TA/TA_cam "
            f"{f['ta_ratio']:.4f}, seat {f['seat_velocity_mps'] or -1:.3f} m/s, buffer "
            f"{f['buffer_velocity_mps']:.3f} m/s, solves (intervals, level, iterations) "
            f"{[(x['intervals'], x['level'], x['iterations']) for x in opt.solves]}, "
            f"{s:.1f} s{ph}; failed {[c['name'] for c in opt.validation.failed()]}",
            flush=True,
        )
    print(
        f"overrides {over}: {n_valid}/{len(POINTS)} valid, NLP solves {solve_s:.1f} s, sum of "
        f"the valid TA/TA_cam {ta_sum:.4f}, wall {time.time() - wall0:.0f} s"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
