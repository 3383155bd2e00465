"""Validation of an optimum by exact simulation (true sign, true square root, hybrid contacts).

An optimum is valid only if, in the exact run of its current table: the valve lifts off and seats
inside the window (within ``window_tol`` of the window length), opens once and stays seated after,
hits seat and buffer no faster than the limits, keeps its spool within the stroke, keeps both
chamber pressures within [p_min, p_max], and its time-area agrees with the NLP's within ``ta_tol``.
"""

from __future__ import annotations

from dataclasses import dataclass

from .ocp import OcpResult
from .simulate import SimResult, Simulator

SPOOL_TOL = 0.01  # relative overshoot of |x| over x_max accepted in the exact run


@dataclass
class Validation:
    """The verdict, each check (name, ok, value, limit, unit) and the exact simulation."""

    valid: bool
    checks: list[dict]
    sim: SimResult

    def failed(self) -> list[dict]:
        return [c for c in self.checks if not c["ok"]]

    def summary(self) -> dict:
        return dict(valid=self.valid, checks=self.checks)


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
    check("lift-off at the window start", lo is not None and abs(lo) <= tol,
          lo, f"|t| <= {tol:.3g}", "s")
    check("seating at the window end", st is not None and abs(st - T) <= tol,
          None if st is None else st - T, f"|t - T| <= {tol:.3g}", "s")
    relifts = [e for e in run.events if e["kind"] == "liftoff" and st is not None and e["t"] > st]
    check("stays seated after seating", not relifts, len(relifts), 0, "lift-offs")
    check("seat impact velocity", f["seat_velocity_mps"] is not None
          and f["seat_velocity_mps"] <= sc.v_seat_max, f["seat_velocity_mps"], sc.v_seat_max, "m/s")
    check("buffer impact velocity", f["buffer_velocity_mps"] <= sc.v_buffer_max,
          f["buffer_velocity_mps"], sc.v_buffer_max, "m/s")
    check("spool within its stroke", f["max_spool_m"] <= d["x_max"] * (1 + SPOOL_TOL),
          f["max_spool_m"], d["x_max"] * (1 + SPOOL_TOL), "m")
    check("no cavitation (p >= p_min)", f["min_pressure_Pa"] >= d["p_min"],
          f["min_pressure_Pa"], d["p_min"], "Pa")
    check("pressure below p_max", f["max_pressure_Pa"] <= d["p_max"], f["max_pressure_Pa"],
          d["p_max"], "Pa")
    return checks


def ta_agreement(res: OcpResult, run: SimResult) -> dict:
    """The check that the exact run's time-area agrees with the NLP's within ``ta_tol``."""
    f = run.figures
    rel = f["ta_m2s"] / res.figures["ta_m2s"] - 1 if res.figures["ta_m2s"] > 0 else float("inf")
    return dict(name="time-area agrees with the NLP", ok=bool(abs(rel) <= res.prob.ocp["ta_tol"]),
                value=rel, limit=res.prob.ocp["ta_tol"], unit="relative")


def verdict(res: OcpResult, run: SimResult) -> Validation:
    """The validation of an exact run of the optimum's current: :func:`check_run` and the
    time-area agreement."""
    checks = check_run(res.prob, run) + [ta_agreement(res, run)]
    return Validation(all(c["ok"] for c in checks), checks, run)


def validate(res: OcpResult, sim: Simulator | None = None, table=None) -> Validation:
    """Re-run the optimum's current (``table``, default the NLP's own) exactly and check it."""
    sim = sim or Simulator(res.prob)
    return verdict(res, sim.run(res.table if table is None else table))
