"""Landing corrections of a robust design (camless.robustness.design, step 5 of its module doc).

The rule on made-up runs: a scenario whose exact run lands too hard gets [ocp] landing_margin
over the ratio of its exact impact to its NLP's, the nominal scenario keeps its margin, no
margin rises, none falls below MIN_MARGIN_SHARE of landing_margin. Then the case it is for, at
6000 rpm / 10 MPa and 1 % of the declared spread with 16 scenarios: without the corrections
the design's c_s-high scenario seats at the NLP's 0.040 m/s but harder than the 0.05 m/s limit
in its exact run; with them every scenario lands within the limits.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from camless.cli import _corrections_note
from camless.optimisation.pipeline import optimise
from camless.robustness.design import (
    MIN_MARGIN_SHARE,
    MIN_NLP_IMPACT,
    corrected_margins,
    improves,
    landing_ratio,
    robust_optimise,
    summary,
)
from camless.robustness.montecarlo import Sample

RPM, P0, FRACTION, K = 6000, 10e6, 0.01, 16


@pytest.fixture(scope="module")
def prob(problem):
    return problem.with_operating_point(rpm=RPM, p_0=P0)


def run(seat: float, buffer: float = 0.0) -> Sample:
    return Sample(dict(seat_velocity_mps=seat, buffer_velocity_mps=buffer), {})


def test_the_ratio_is_the_exact_impact_over_the_nlps_at_the_limit_it_exceeds(prob):
    sc = prob.scenario
    nlp = dict(seat_velocity_mps=-0.04, buffer_velocity_mps=0.02)
    assert landing_ratio(prob, run(0.063), nlp) == pytest.approx(0.063 / 0.04)
    assert landing_ratio(prob, run(0.9 * sc.v_seat_max), nlp) == 1.0
    # the buffer over its limit, the seat within its own
    hard_buffer = run(0.01, 1.5 * sc.v_buffer_max)
    assert landing_ratio(prob, hard_buffer, nlp) == pytest.approx(1.5 * sc.v_buffer_max / 0.02)
    # an NLP that does not touch the buffer: its impact counts as MIN_NLP_IMPACT of the limit
    untouched = dict(nlp, buffer_velocity_mps=0.0)
    assert landing_ratio(prob, hard_buffer, untouched) == pytest.approx(1.5 / MIN_NLP_IMPACT)
    assert landing_ratio(prob, run(float("nan")), nlp) == 1.0  # no seating: nothing to scale


def test_hard_scenarios_get_the_margin_over_their_ratio_and_the_nominal_keeps_its_own(prob):
    aim = prob.ocp["landing_margin"]
    margins = np.array([aim, aim, aim, aim, 0.5])
    ratios = np.array([2.0, 1.25, 1.0, 100.0, 1.1])
    new = corrected_margins(prob, margins, ratios)
    assert new[0] == aim  # the nominal scenario: re-timed on its own drive
    assert new[1] == pytest.approx(aim / 1.25)
    assert new[2] == aim  # lands within the limits
    assert new[3] == pytest.approx(MIN_MARGIN_SHARE * aim)
    assert new[4] == 0.5  # aim / 1.1 would be more than its margin


def test_a_round_is_kept_only_if_neither_the_count_nor_the_worst_landing_is_worse():
    assert improves((14, 1.21), (16, 0.65))
    assert improves((14, 1.21), (14, 1.21))
    # one more scenario lands, but the worst hits almost twice as hard: not kept
    assert not improves((14, 1.21), (15, 2.28))
    assert not improves((14, 1.21), (13, 0.9))


@pytest.fixture(scope="module")
def nominal(prob):
    return optimise(prob)


def design(prob, nominal, corrections: int):
    p = replace(prob, ocp={**prob.ocp, "scenario_corrections": corrections})
    spreads = p.uncertainty.case("scheduled")
    return robust_optimise(
        p, spreads, scenarios=K, samples=2, nominal=nominal, spread_fraction=FRACTION
    )


def test_without_corrections_a_scenario_lands_harder_than_its_nlp(prob, nominal):
    rob = design(prob, nominal, 0)
    assert rob.corrections == [] and not rob.scenarios_land
    sc = prob.scenario
    hard = [
        (r, res)
        for r, res in zip(rob.runs, rob.solve.results)
        if r.figures["seat_velocity_mps"] > sc.v_seat_max
    ]
    assert hard
    v_nlp = prob.ocp["landing_margin"] * sc.v_seat_max  # the NLP's seat bound (Ipopt's tol)
    for r, res in hard:
        assert abs(res.figures["seat_velocity_mps"]) <= v_nlp * (1 + 1e-6)
        assert landing_ratio(prob, r, res.figures) > sc.v_seat_max / v_nlp


def test_the_corrected_design_lands_every_scenario_and_records_its_margins(prob, nominal):
    rob = design(prob, nominal, 2)
    assert rob.optimum.valid and rob.scenarios_land
    assert rob.corrections and rob.corrections[0]["kept"]
    aim = prob.ocp["landing_margin"]
    margins = rob.landing_margins
    assert margins[0] == aim and min(margins) < aim
    rep = json.loads(json.dumps(summary(rob)))
    assert rep["corrections"][0]["round"] == 1
    assert [s["landing_margin"] for s in rep["scenarios"]] == pytest.approx(margins)
    st = rep["solve"]  # the totals count the first solve and the kept round
    assert st["total_iterations"] > st["iterations"] == rep["corrections"][0]["iterations"]
    assert rob.ta_loss < 0.01


def test_the_printed_solve_row_names_the_corrections():
    assert _corrections_note(dict(corrections=[], scenarios=[])) == ""
    rep = dict(
        corrections=[dict(kept=True), dict(kept=False)],
        scenarios=[dict(landing_margin=0.8), dict(landing_margin=0.509)],
    )
    assert _corrections_note(rep) == "; 2 landing corrections, 1 kept (lowest margin 0.51)"
    one = dict(rep, corrections=[dict(kept=True)])
    assert _corrections_note(one).startswith("; 1 landing correction, 1 kept")
