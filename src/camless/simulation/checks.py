"""The checks of an exact run against the problem's limits.

A run meets the limits if the valve lifts off and seats inside the window (within ``window_tol``
of the window length), opens once and stays seated after, hits seat and buffer no faster than
the limits, keeps its spool within the stroke and keeps both chamber pressures within
[p_min, p_max]. The validation of an optimum (camless.optimisation.validate) adds the time-area
agreement with the NLP.
"""

from __future__ import annotations

from camless.simulation.simulator import SimResult

SPOOL_TOL = 0.01  # relative overshoot of |x| over x_max accepted in the exact run


def check_run(prob, run: SimResult) -> list[dict]:
    """The limit checks of an exact run (window, single opening, impacts, stroke, pressures)."""
    d, sc, o = prob.drive, prob.scenario, prob.ocp
    f = run.figures
    T = f["window_s"]
    tol = o["window_tol"] * T
    checks: list[dict] = []

    def check(name, ok, value, limit, unit):
        checks.append(dict(name=name, ok=bool(ok), value=value, limit=limit, unit=unit))

    lo, st = f["liftoff_s"], f["seating_s"]
    check(
        "lift-off at the window start",
        lo is not None and abs(lo) <= tol,
        lo,
        f"|t| <= {tol:.3g}",
        "s",
    )
    check(
        "seating at the window end",
        st is not None and abs(st - T) <= tol,
        None if st is None else st - T,
        f"|t - T| <= {tol:.3g}",
        "s",
    )
    relifts = [e for e in run.events if e["kind"] == "liftoff" and st is not None and e["t"] > st]
    check("stays seated after seating", not relifts, len(relifts), 0, "lift-offs")
    check(
        "seat impact velocity",
        f["seat_velocity_mps"] is not None and f["seat_velocity_mps"] <= sc.v_seat_max,
        f["seat_velocity_mps"],
        sc.v_seat_max,
        "m/s",
    )
    check(
        "buffer impact velocity",
        f["buffer_velocity_mps"] <= sc.v_buffer_max,
        f["buffer_velocity_mps"],
        sc.v_buffer_max,
        "m/s",
    )
    check(
        "spool within its stroke",
        f["max_spool_m"] <= d["x_max"] * (1 + SPOOL_TOL),
        f["max_spool_m"],
        d["x_max"] * (1 + SPOOL_TOL),
        "m",
    )
    check(
        "no cavitation (p >= p_min)",
        f["min_pressure_Pa"] >= d["p_min"],
        f["min_pressure_Pa"],
        d["p_min"],
        "Pa",
    )
    check(
        "pressure below p_max",
        f["max_pressure_Pa"] <= d["p_max"],
        f["max_pressure_Pa"],
        d["p_max"],
        "Pa",
    )
    return checks
