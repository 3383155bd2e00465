"""Validate the controller's table between two oil-temperature maps.

Given three result folders of ``camless optimise --oil-temperature`` at one speed and pressure
(temperatures T_lo < T_mid < T_hi, read from their summary.json), interpolate the T_lo and T_hi
current tables to T_mid cell by cell (camless.campaigns.oil_maps.interpolate_tables), simulate
that table exactly at T_mid and print its landing velocities and TA/TA_cam against the table
optimised directly at T_mid (and both end tables run at T_mid).

    for T in 40 70 100; do camless optimise problems/intake_4ws2em10.toml --rpm 3000 \
        --supply-pressure 6MPa --oil-temperature $T --robustness 0 --out /tmp/oil_$T; done
    python benchmarks/oil_interpolation.py problems/intake_4ws2em10.toml /tmp/oil_40 /tmp/oil_70 /tmp/oil_100
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from camless.campaigns.oil_maps import interpolate_tables
from camless.physics.oil import at_temperature
from camless.problem.oil import KELVIN_AT_0C
from camless.problem.parameters import load_problem
from camless.simulation.checks import check_run
from camless.simulation.current import read_command
from camless.simulation.simulator import Simulator


def folder_point(folder: Path) -> tuple[float, float, float]:
    """(oil temperature [K], rpm, p_0 [Pa]) of an optimise result folder."""
    s = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    par = s["parameters"]
    return s["oil"]["temperature_C"] + KELVIN_AT_0C, par["rpm"], par["p_0"]


def run(prob, table) -> tuple[dict, bool]:
    res = Simulator(prob).run(table)
    checks = check_run(prob, res)
    return res.figures, all(c["ok"] for c in checks)


def main(problem: str, lo: str, mid: str, hi: str) -> None:
    base = load_problem(problem)
    points = {Path(f): folder_point(Path(f)) for f in (lo, mid, hi)}
    (T_lo, rpm, p_0), (T_mid, _, _), (T_hi, _, _) = points.values()
    prob0 = base.with_operating_point(rpm=rpm, p_0=p_0)
    prob_mid = at_temperature(prob0, T_mid)
    tables = {
        T: read_command(Path(f) / "current.csv", at_temperature(prob0, T))
        for f, (T, _, _) in points.items()
    }
    interp = interpolate_tables({T_lo: tables[T_lo], T_hi: tables[T_hi]}, T_mid)
    rows = [
        (f"interpolated {T_lo - KELVIN_AT_0C:g}/{T_hi - KELVIN_AT_0C:g} C", interp),
        (f"optimised at {T_mid - KELVIN_AT_0C:g} C", tables[T_mid]),
        (f"{T_lo - KELVIN_AT_0C:g} C table", tables[T_lo]),
        (f"{T_hi - KELVIN_AT_0C:g} C table", tables[T_hi]),
    ]
    print(
        f"{base.name}: {rpm:g} rpm, p_0 = {p_0 / 1e6:g} MPa, every table run exactly at "
        f"oil {T_mid - KELVIN_AT_0C:g} C"
    )
    print(f"{'table':<28} {'seat v m/s':>10} {'buffer v m/s':>12} {'TA/TA_cam':>9}  all checks")
    for name, table in rows:
        f, ok = run(prob_mid, table)
        seat, buf = f["seat_velocity_mps"], f["buffer_velocity_mps"]
        print(
            f"{name:<28} {seat if seat is not None else float('nan'):>10.3f} "
            f"{buf if buf is not None else float('nan'):>12.3f} {f['ta_ratio']:>9.4f}  "
            f"{'pass' if ok else 'FAIL'}"
        )


if __name__ == "__main__":
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    main(*sys.argv[1:])
