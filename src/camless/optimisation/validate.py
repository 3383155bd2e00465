"""Validation of an optimum by exact simulation (true sign, true square root, hybrid contacts).

An optimum is valid only if, in the exact run of its current table: the valve lifts off and seats
inside the window (within ``window_tol`` of the window length), opens once and stays seated after,
hits seat and buffer no faster than the limits, keeps its spool within the stroke, keeps both
chamber pressures within [p_min, p_max], and its time-area agrees with the NLP's within ``ta_tol``.
"""

from __future__ import annotations

from dataclasses import dataclass

from camless.optimisation.ocp import OcpResult
from camless.simulation.checks import check_run
from camless.simulation.simulator import SimResult, Simulator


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


def ta_agreement(res: OcpResult, run: SimResult) -> dict:
    """The check that the exact run's time-area agrees with the NLP's within ``ta_tol``."""
    f = run.figures
    rel = f["ta_m2s"] / res.figures["ta_m2s"] - 1 if res.figures["ta_m2s"] > 0 else float("inf")
    return dict(
        name="time-area agrees with the NLP",
        ok=bool(abs(rel) <= res.prob.ocp["ta_tol"]),
        value=rel,
        limit=res.prob.ocp["ta_tol"],
        unit="relative",
    )


def verdict(res: OcpResult, run: SimResult) -> Validation:
    """The validation of an exact run of the optimum's current: :func:`check_run` and the
    time-area agreement."""
    checks = check_run(res.prob, run) + [ta_agreement(res, run)]
    return Validation(all(c["ok"] for c in checks), checks, run)


def validate(res: OcpResult, sim: Simulator | None = None, table=None) -> Validation:
    """Re-run the optimum's current (``table``, default the NLP's own) exactly and check it."""
    sim = sim or Simulator(res.prob)
    return verdict(res, sim.run(res.table if table is None else table))
