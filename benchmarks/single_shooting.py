"""Single-shooting baseline: what a user would build without the tool.

The coil current is a cubic spline through ``n_knots`` values over [-t_pre, T + t_post]; scipy's
SLSQP maximises the exact simulator's time-area over the knot values, with the problem's limits as
inequality constraints (seat and buffer impact velocities, lift-off and seating inside the window
tolerance, p_min, a single opening), started from the step command. Each function evaluation is
one exact simulation; gradients by finite differences (what fmincon or minimize do by default).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize

from camless.baseline import step_baseline
from camless.current import CurrentTable
from camless.simulate import Simulator
from camless.timing import window_time
from camless.validate import check_run


def single_shooting(prob, n_knots: int = 16, max_evals: int = 4000, max_wall: float = 600.0,
                    dt: float = 10e-6) -> dict:
    """Run the baseline; return its figures, checks, wall time and evaluation count."""
    d, sc = prob.drive, prob.scenario
    T = window_time(sc.window_deg, sc.rpm)
    t0, t1 = -sc.t_pre, T + sc.t_post
    sim = Simulator(prob)
    wall0 = time.perf_counter()
    step = step_baseline(prob, sim)
    knots = np.linspace(t0, t1, n_knots)
    grid = t0 + dt * np.arange(int(round((t1 - t0) / dt)) + 1)
    x0 = step.table(knots) / d["i_max"]
    cache: dict[bytes, object] = {}
    evals = [0]

    def table(x):
        i = np.clip(CubicSpline(knots, x * d["i_max"])(grid), -d["i_max"], d["i_max"])
        return CurrentTable(grid, i)

    def run(x):
        key = np.round(x, 12).tobytes()
        if key not in cache:
            if evals[0] >= max_evals or time.perf_counter() - wall0 > max_wall:
                raise TimeoutError
            evals[0] += 1
            cache[key] = sim.run(table(x), n_out=400)
        return cache[key]

    def objective(x):
        return -run(x).figures["ta_ratio"]

    tol = prob.ocp["window_tol"] * T

    def constraints(x):
        f = run(x).figures
        lo = f["liftoff_s"] if f["liftoff_s"] is not None else -10 * T
        st = f["seating_s"] if f["seating_s"] is not None else 10 * T
        vs = f["seat_velocity_mps"] if f["seat_velocity_mps"] is not None else 10.0
        return np.array([tol - abs(lo), tol - abs(st - T), sc.v_seat_max - vs,
                         sc.v_buffer_max - f["buffer_velocity_mps"],
                         (f["min_pressure_Pa"] - d["p_min"]) / sc.p_0,
                         0.5 - (f["seat_hits"] - 1)])

    best = x0
    status = "finished"
    try:
        res = minimize(objective, x0, method="SLSQP", bounds=[(-1, 1)] * n_knots,
                       constraints=[{"type": "ineq", "fun": constraints}],
                       options={"maxiter": 200, "ftol": 1e-6, "eps": 1e-4})
        best = res.x
        status = res.message
    except TimeoutError:
        status = f"stopped at the cap ({evals[0]} simulations or {max_wall:g} s)"
        feas = [k for k, v in cache.items() if np.all(constraints(np.frombuffer(k)) >= 0)]
        if feas:
            best = max((np.frombuffer(k) for k in feas), key=lambda x: -objective(x))
    wall = time.perf_counter() - wall0
    final = sim.run(table(best))
    checks = check_run(prob, final)
    return dict(wall_s=wall, simulations=evals[0], status=str(status),
                valid=all(c["ok"] for c in checks), ta_ratio=final.figures["ta_ratio"],
                failed=[c["name"] for c in checks if not c["ok"]], figures=final.figures)
