"""Single-shooting baseline: what a user would build without the tool.

The coil current is a cubic spline through ``n_knots`` values spread evenly over
[-t_pre, T + t_post], sampled on the controller's 10 us grid and clipped to +-i_max (a
camless.simulation.current.CurrentTable). scipy.optimize.minimize(method="SLSQP") maximises the time-area of
the exact simulation (camless.simulation.simulator.Simulator.run) over the knot values, with the problem's
limits as inequality constraints evaluated on the same run: lift-off and seating inside the window
tolerance, seat and buffer impact velocities, p_min (and p_max), the spool stroke, stays seated
after seating, and the amplifier's slew rate (from the spline, no simulation). Gradients are
forward differences (SLSQP's default, what a user of fmincon or minimize gets), one exact
simulation per knot and step. Start: the tuned step command (camless.simulation.baseline.step_baseline)
sampled at the knots. The final table is judged by camless.simulation.checks.check_run, the checks an
optimum of the tool passes (without the NLP time-area agreement, which has no NLP here).

The run is capped (``max_wall`` seconds, ``max_evals`` simulations). At the cap the best feasible
point seen is returned, or, if none was feasible, the last iterate: the result says which, and
whether it is valid.

    .venv/bin/python benchmarks/single_shooting.py [--rpm 3000] [--supply-pressure 6e6] [--max-wall 600]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize

from camless.optimisation.pipeline import DEFAULT_SAMPLE
from camless.physics.timing import window_time
from camless.simulation.baseline import step_baseline
from camless.simulation.checks import SPOOL_TOL, check_run
from camless.simulation.current import CurrentTable
from camless.simulation.simulator import Simulator

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "intake_4ws2em10.toml"


class _Cap(Exception):
    """The evaluation or wall-time cap was reached."""


def single_shooting(
    prob,
    n_knots: int = 16,
    max_wall: float = 600.0,
    max_evals: int = 20000,
    sample: float = DEFAULT_SAMPLE,
    fd_step: float = 1e-3,
    n_out: int = 400,
    progress=None,
) -> dict:
    """Run the baseline at the problem's operating point; return its figures and costs."""
    d, sc, o = prob.drive, prob.scenario, prob.ocp
    T = window_time(sc.window_deg, sc.rpm)
    t0, t1 = -sc.t_pre, T + sc.t_post
    tol = o["window_tol"] * T
    i_max = d["i_max"]
    wall0 = time.perf_counter()
    sim = Simulator(prob)
    step = step_baseline(prob, sim)
    t_step = time.perf_counter() - wall0
    knots = np.linspace(t0, t1, n_knots)
    grid = t0 + sample * np.arange(int(round((t1 - t0) / sample)) + 1)
    x0 = np.clip(step.table(knots) / i_max, -1.0, 1.0)
    cache: dict[bytes, dict] = {}
    state = dict(evals=0, best=None, best_ta=-np.inf, last=x0, iters=0)

    def table(x):
        return CurrentTable(grid, np.clip(CubicSpline(knots, x * i_max)(grid), -i_max, i_max))

    def slew(x):
        rate = CubicSpline(knots, x * i_max).derivative()(grid)
        return float(np.max(np.abs(rate)))

    def evaluate(x):
        key = np.asarray(x, dtype=float).tobytes()
        if key in cache:
            return cache[key]
        if state["evals"] >= max_evals or time.perf_counter() - wall0 > max_wall:
            raise _Cap
        state["evals"] += 1
        try:
            run = sim.run(table(x), n_out=n_out)
            f = dict(run.figures)
            st = f["seating_s"]
            f["relifts"] = sum(
                1 for e in run.events if e["kind"] == "liftoff" and st is not None and e["t"] > st
            )
        except Exception:  # noqa: BLE001 - a failed simulation is an infeasible point
            f = None
        cache[key] = dict(f=f, g=_constraints(f, slew(x)))
        g = cache[key]["g"]
        if f is not None and np.all(g >= 0) and f["ta_ratio"] > state["best_ta"]:
            state["best"], state["best_ta"] = np.array(x, dtype=float), f["ta_ratio"]
        return cache[key]

    def _constraints(f, rate):
        if f is None:
            return np.full(9, -10.0)
        lo = f["liftoff_s"]
        st = f["seating_s"]
        vs = f["seat_velocity_mps"]
        relifts = f["relifts"] if st is not None else 1
        return np.array(
            [
                (tol - abs(lo)) / tol if lo is not None else -10.0,
                (tol - abs(st - T)) / tol if st is not None else -10.0,
                (sc.v_seat_max - vs) / sc.v_seat_max if vs is not None else -10.0,
                (sc.v_buffer_max - f["buffer_velocity_mps"]) / sc.v_buffer_max,
                (f["min_pressure_Pa"] - d["p_min"]) / d["p_z"],
                (d["p_max"] - f["max_pressure_Pa"]) / d["p_max"],
                (d["x_max"] * (1 + SPOOL_TOL) - f["max_spool_m"]) / d["x_max"],
                -float(relifts),
                (d["di_dt_max"] - rate) / d["di_dt_max"],
            ]
        )

    def objective(x):
        f = evaluate(x)["f"]
        return -f["ta_ratio"] if f is not None else 0.0

    def callback(x):
        state["iters"] += 1
        state["last"] = np.array(x, dtype=float)
        if progress:
            f = evaluate(x)["f"]
            progress(
                f"iteration {state['iters']}: TA/TA_cam "
                f"{(f or {}).get('ta_ratio', float('nan')):.4f}, {state['evals']} simulations"
            )

    status = "finished"
    try:
        res = minimize(
            objective,
            x0,
            method="SLSQP",
            bounds=[(-1.0, 1.0)] * n_knots,
            constraints=[{"type": "ineq", "fun": lambda x: evaluate(x)["g"]}],
            callback=callback,
            options={"maxiter": 10000, "ftol": 1e-6, "eps": fd_step},
        )
        status = f"SLSQP: {res.message}"
        state["last"] = res.x
    except _Cap:
        status = (
            f"stopped at the cap ({state['evals']} simulations, "
            f"{time.perf_counter() - wall0:.0f} s; limit {max_wall:g} s / {max_evals})"
        )
    wall = time.perf_counter() - wall0
    x_best = state["best"] if state["best"] is not None else state["last"]
    returned = "best feasible point seen" if state["best"] is not None else "last iterate"
    final = sim.run(table(x_best))
    checks = check_run(prob, final)
    start = step.sim.figures
    return dict(
        rpm=sc.rpm,
        p_0_Pa=sc.p_0,
        n_knots=n_knots,
        wall_s=wall,
        step_baseline_s=t_step,
        simulations=state["evals"],
        iterations=state["iters"],
        status=status,
        returned=returned,
        valid=all(c["ok"] for c in checks),
        failed=[c["name"] for c in checks if not c["ok"]],
        ta_ratio=final.figures["ta_ratio"],
        start_ta_ratio=start["ta_ratio"],
        seat_velocity_mps=final.figures["seat_velocity_mps"],
        buffer_velocity_mps=final.figures["buffer_velocity_mps"],
        checks=checks,
        knots_s=knots,
        knots_A=x_best * i_max,
        max_wall_s=max_wall,
        max_evals=max_evals,
    )


def main() -> None:
    from camless.io.results import json_safe
    from camless.problem.parameters import load_problem

    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--rpm", type=float, default=3000.0)
    ap.add_argument("--supply-pressure", type=float, default=6e6, help="Pa (absolute)")
    ap.add_argument("--knots", type=int, default=16)
    ap.add_argument("--max-wall", type=float, default=600.0, help="s")
    ap.add_argument("--json", default=None, help="write the result here")
    a = ap.parse_args()
    prob = load_problem(PROBLEM).with_operating_point(rpm=a.rpm, p_0=a.supply_pressure)
    r = single_shooting(prob, n_knots=a.knots, max_wall=a.max_wall, progress=print)
    print(
        f"{r['status']}; {r['returned']}: TA/TA_cam {r['ta_ratio']:.4f}, valid {r['valid']} "
        f"{r['failed']}, {r['simulations']} simulations, {r['wall_s']:.1f} s"
    )
    if a.json:
        Path(a.json).write_text(json.dumps(json_safe(r), indent=2) + "\n")


if __name__ == "__main__":
    main()
