"""Robust design (camless.robustness.design, camless.optimisation.scenarios, optimise --robust).

The robust designs start from the shared nominal optimum at 3000 rpm / 6 MPa
(``optimum_3000``). The zero spread makes every one-at-a-time row the nominal drive: the design
has that one scenario, returns the nominal optimum and passes; two copies of the nominal drive in
the multi-scenario NLP stay at the nominal optimum. A drive with 0.75 % more supply
pressure checks the NLP's structure: one command, its own states per scenario.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

import camless.optimisation.pipeline
from camless.cli import app
from camless.optimisation import scenarios
from camless.optimisation.ocp import transcription_of, variable_scale
from camless.optimisation.scenarios import Drive, scenario_transcription, solve_scenarios
from camless.optimisation.transcription import IZ_I, SEAT_APPROACH
from camless.physics.model import IX
from camless.physics.timing import window_time
from camless.robustness.design import choose, robust_optimise, scaled_spreads
from camless.simulation.current import read_current_csv

runner = CliRunner()
RPM, P0 = 3000, 6e6


@pytest.fixture(scope="module")
def prob(problem):
    return problem.with_operating_point(rpm=RPM, p_0=P0)


# the design of the command-line test below: eight scenarios asked for at zero spread (one
# distinct drive), three fresh samples of seed 7
DESIGN = dict(scenarios=8, samples=3, seed=7, spread_fraction=0)


@pytest.fixture(scope="module")
def nominal(optimum_3000):
    return optimum_3000


@pytest.fixture(scope="module")
def zero_spread(prob, nominal):
    return robust_optimise(prob, prob.uncertainty.case("scheduled"), nominal=nominal, **DESIGN)


def test_zero_spread_robust_optimum_is_the_nominal_one(zero_spread, nominal):
    """At zero spread every one-at-a-time row is the nominal drive: the design has the one
    distinct scenario, whatever K was asked for, and its optimum is the nominal one."""
    rob = zero_spread
    assert rob.requested == 8 and [s.label for s in rob.scenarios] == ["nominal"]
    assert rob.optimum.valid == nominal.valid
    ta, ta_nom = rob.optimum.figures["ta_ratio"], nominal.figures["ta_ratio"]
    assert abs(ta / ta_nom - 1) <= 1e-3
    assert rob.passes and rob.rate == 1.0


def test_identical_scenarios_stay_at_the_nominal_optimum(prob, nominal):
    """The multi-scenario NLP of two copies of the nominal drive starts at a KKT point of its
    own (the nominal optimum and its multipliers) and stays there."""
    solved = solve_scenarios([Drive(prob), Drive(prob)], nominal.result)
    ta = [r.figures["ta_m2s"] for r in solved.results]
    assert ta[0] == pytest.approx(nominal.result.figures["ta_m2s"], rel=1e-3)
    assert ta[1] == pytest.approx(ta[0], rel=1e-6)


def test_the_choice_skips_a_drive_chosen_before(prob, nominal):
    """Only c_s spread (1 % of its bounds), every other input without: all their rows are the
    nominal drive, and they rank with the nominal table's own severity. Asked for five, the
    choice has the three distinct drives (the nominal one, c_s low and high), each once."""
    declared = prob.uncertainty.case("scheduled")
    spreads = scaled_spreads(declared, 0.0, prob)
    spreads["c_s"] = scaled_spreads({"c_s": declared["c_s"]}, 0.01, prob)["c_s"]
    chosen, ranking = choose(prob, nominal.table, spreads, 5)
    assert sorted(s.label for s in chosen) == ["c_s high", "c_s low", "nominal"]
    assert len({tuple(s.row) for s in chosen}) == 3
    assert len(ranking) > 5  # the rows that repeat the nominal drive were there to take


@pytest.fixture(scope="module")
def four(prob, nominal):
    return design_at_one_percent(prob, nominal, 4)


def test_every_design_scenario_lands_within_the_limits(four, prob):
    rob = four
    assert len(rob.runs) == 4
    sc = prob.scenario
    for r in rob.runs:
        assert r.soft and all(r.checks.values())
        assert r.figures["seat_velocity_mps"] <= sc.v_seat_max
        assert r.figures["buffer_velocity_mps"] <= sc.v_buffer_max


def design_at_one_percent(prob, nominal, k: int, max_iter: int | None = None):
    """The robust optimum of k scenarios at 1 % of the declared spread (3 fresh samples),
    asserted converged."""
    spreads = prob.uncertainty.case("scheduled")
    rob = robust_optimise(
        prob,
        spreads,
        nominal=nominal,
        scenarios=k,
        samples=3,
        spread_fraction=0.01,
        max_iter=max_iter,
    )
    assert rob.solve.stats["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    return rob


def test_four_scenarios_at_one_percent_converge_and_land(prob, four):
    """Four design scenarios at 1 % of the declared spread: the spools of the scenarios but the
    command's run free past x_max (scenarios.SPOOL_BOUND), where the command's spool rides its
    bound; the design converges and every scenario lands within the limits in the exact run."""
    rob = four
    assert len(rob.runs) == 4 and rob.scenarios_land and rob.optimum.valid
    x_max = prob.drive["x_max"]
    spools = [np.max(np.abs(r.states[:, IX["x"]])) for r in rob.solve.results]
    assert spools[0] <= x_max * (1 + 1e-6) < max(spools[1:])


def slack(prob, share: float):
    return replace(prob, ocp={**prob.ocp, "scenario_seat_slack": share})


def test_scenarios_seat_at_T_or_within_the_seat_slack(prob, nominal):
    """Every scenario seats at t = T by default; with [ocp] scenario_seat_slack the scenarios
    but the command's may have that share of what the slowest allowed seating speed covers in
    the window tolerance left, with the same seating speed band."""
    tr = transcription_of(prob, nominal.result.mesh)
    f1, y, v = tr.mesh.flight_end, IX["y"], IX["v"]
    lo0, hi0 = scenarios._z_bounds(tr, prob, True)
    lo1, hi1 = scenarios._z_bounds(tr, prob, False)
    assert lo0[y, f1] == hi0[y, f1] == lo1[y, f1] == hi1[y, f1] == 0.0
    wide = slack(prob, 0.5)
    lo2, hi2 = scenarios._z_bounds(tr, wide, False)
    assert scenarios._z_bounds(tr, wide, True)[1][y, f1] == 0.0 < hi2[y, f1] < 1e-3
    assert (lo2[v, f1], hi2[v, f1]) == (lo0[v, f1], hi0[v, f1])
    sc, o = prob.scenario, prob.ocp
    slowest = SEAT_APPROACH * o["landing_margin"] * sc.v_seat_max
    T = window_time(sc.window_deg, sc.rpm)
    left = hi2[y, f1] * variable_scale(prob)[y]
    assert left == pytest.approx(0.5 * slowest * o["window_tol"] * T, rel=1e-12)


def test_thirteen_scenarios_converge_with_the_constraint_regularisation(prob, nominal):
    """Thirteen design scenarios at 1 % of the declared spread, each seated at t = T: at least
    [ocp] regularise_from, so Ipopt regularises the constraint block (without it, 150 iterations
    do not converge: docs/robustness.md); every scenario lands within the limits in the exact
    run."""
    assert 13 >= prob.ocp["regularise_from"] > 8
    rob = design_at_one_percent(prob, nominal, 13, max_iter=150)
    assert rob.solve.stats["regularised"] and rob.solve.stats["free_barrier"]
    assert len(rob.runs) == 13 and rob.scenarios_land and rob.optimum.valid


def test_regularise_from_sets_the_constraint_regularisation(prob, nominal, four):
    """[ocp] regularise_from = 1 regularises every design: four scenarios at 1 % of the spread
    then converge too, to another table whose scenarios all land (the default, unregularised
    design is ``four``)."""
    assert not four.solve.stats["regularised"]
    every = replace(prob, ocp={**prob.ocp, "regularise_from": 1})
    rob = design_at_one_percent(every, nominal, 4)
    assert rob.solve.stats["regularised"] and rob.scenarios_land
    assert rob.solve.stats["iterations"] != four.solve.stats["iterations"]


def test_free_barrier_from_sets_the_barrier_mode(prob, nominal, four):
    """[ocp] free_barrier_from = 1 keeps Ipopt's adaptive barrier in its free mode for every
    design: four scenarios at 1 % of the spread then take another path to a table whose
    scenarios all land (the default design ``four`` has it off: K < free_barrier_from)."""
    assert not four.solve.stats["free_barrier"]
    assert 4 < prob.ocp["free_barrier_from"] <= 16
    free = replace(prob, ocp={**prob.ocp, "free_barrier_from": 1})
    rob = design_at_one_percent(free, nominal, 4)
    assert rob.solve.stats["free_barrier"] and rob.scenarios_land
    assert rob.solve.stats["iterations"] != four.solve.stats["iterations"]


def test_scenarios_with_the_seat_slack_seat_within_it_and_in_the_window(prob, nominal):
    """Four design scenarios at 1 % of the declared spread with the full seat slack: the NLP
    leaves each scenario at most the slack at t = T, and every exact run lifts off and seats
    within the window tolerance."""
    wide = slack(prob, 1.0)
    rob = design_at_one_percent(wide, nominal, 4)
    assert rob.optimum.valid
    left = scenarios.seat_slack(wide)
    T = window_time(prob.scenario.window_deg, prob.scenario.rpm)
    for res in rob.solve.results[1:]:
        at_T = int(np.argmin(np.abs(res.t - T)))  # the flight's end (the first point at T)
        assert res.states[at_T, IX["y"]] <= left * (1 + 1e-6)
    for r in rob.runs:
        assert r.checks["lift-off at the window start"] and r.checks["seating at the window end"]


def test_scaled_spread_of_zero_draws_the_nominal_drive(prob):
    spreads = scaled_spreads(prob.uncertainty.case("scheduled"), 0.0, prob)
    for sp in spreads.values():
        assert sp.sigma == 0 and (sp.dist == "range" and sp.lo == sp.hi or sp.lo == sp.hi == 0)


@pytest.fixture(scope="module")
def high_pair(prob, nominal):
    """The nominal drive and one at 0.75 % more supply pressure, solved from the nominal
    optimum."""
    drives = [Drive(prob), Drive(prob.with_operating_point(p_0=P0 * 1.0075))]
    return drives, solve_scenarios(drives, nominal.result)


def test_scenarios_share_one_command_with_their_own_states(prob, high_pair):
    """A drive at 0.75 % more supply pressure: its current is the command, its states its own,
    and both scenarios meet the NLP's seating bounds."""
    _, sr = high_pair
    a, b = sr.results
    np.testing.assert_allclose(a.current, b.current, rtol=0, atol=1e-12)
    assert np.max(np.abs(a.states[:, IX["p_B"]] - b.states[:, IX["p_B"]])) > 1e3
    v_land = prob.ocp["landing_margin"] * prob.scenario.v_seat_max
    for r in sr.results:
        assert r.figures["seat_velocity_mps"] <= v_land * (1 + 1e-6)


def test_a_solve_continued_from_its_own_solution_stays_there(high_pair, nominal):
    """The continuation's start (ScenarioResult.warm): started from its own solution, the
    multi-scenario NLP is at a KKT point and stays there."""
    drives, sr = high_pair
    again = solve_scenarios(drives, nominal.result, start=sr)
    assert again.stats["continued"] and not sr.stats["continued"]
    assert again.stats["iterations"] < min(10, sr.stats["iterations"])
    i_max = sr.nominal.prob.drive["i_max"]  # the current is flat to about 1e-4 i_max
    np.testing.assert_allclose(again.nominal.current, sr.nominal.current, rtol=0, atol=1e-3 * i_max)


def test_amplifier_scenario_gets_the_amplified_command(prob, nominal):
    """A scenario with an amplifier gain and offset error: its current rate is (1 + gain) times
    the command's and its start the amplified holding current."""
    gain, offset = 0.02, 1.5e-4
    drives = [Drive(prob), Drive(prob, gain=gain, offset=offset)]
    probs = [d.amplified() for d in drives]
    tr = transcription_of(prob, nominal.result.mesh)
    st = scenario_transcription(tr, 2, "nominal")
    P = st.p.pack(p=np.zeros((tr.n_p, 2)), gain=[1.0, 1.0 + gain])
    w0, w1 = st.scenario_vectors(scenarios._start(st, probs, drives, nominal.result.warm["x"]), P)
    np.testing.assert_allclose(tr.x.get(w1, "U"), (1 + gain) * tr.x.get(w0, "U"), atol=1e-12)
    i_max = prob.drive["i_max"]
    i0, i1 = tr.x.get(w0, "Z")[IZ_I] * i_max, tr.x.get(w1, "Z")[IZ_I] * i_max
    np.testing.assert_allclose(i1, (1 + gain) * i0 + offset, atol=1e-12)
    assert probs[1].scenario.i_hold == pytest.approx((1 + gain) * prob.scenario.i_hold + offset)


@pytest.mark.parametrize("objective", ["nominal", "mean"])
def test_composed_derivatives_are_those_of_the_multi_scenario_nlp(prob, nominal, objective):
    """The multi-scenario NLP's gradient, constraint Jacobian and Hessian of the Lagrangian,
    composed of calls of the single-drive NLP's, equal CasADi's derivatives of the whole
    multi-scenario NLP (three scenarios, two with a rate factor), at a random point."""
    import casadi as ca

    tr = transcription_of(prob, nominal.result.mesh)
    st = scenario_transcription(tr, 3, objective)
    rng = np.random.default_rng(3)
    P = st.p.pack(p=rng.uniform(0.5, 1.5, (tr.n_p, 3)), gain=[1.0, 1.02, 0.97])
    W, lam_f, lam_g = rng.uniform(0.1, 0.9, st.x.size), 0.7, rng.standard_normal(st.lbg.size)
    nlp = st._nlp
    lf, lg = ca.MX.sym("lf"), ca.MX.sym("lg", st.lbg.size)
    L = lf * nlp["f"] + ca.dot(lg, nlp["g"])
    whole = ca.Function(
        "whole",
        [nlp["x"], nlp["p"], lf, lg],
        [
            ca.gradient(nlp["f"], nlp["x"]),
            ca.jacobian(nlp["g"], nlp["x"]),
            ca.triu(ca.hessian(L, nlp["x"])[0]),
        ],
    )
    d = st._derivatives
    composed = (
        d["grad_f"](W, P)[1],
        d["jac_g"](W, P)[1],
        d["hess_lag"](W, P, lam_f, lam_g),
    )
    for ref, got in zip(whole(W, P, lam_f, lam_g), composed):
        # compared on the union of the two sparsities: the dense Hessian would be 0.5 GB
        ref, got = ca.DM(ref), ca.DM(got)
        assert ref.shape == got.shape
        both = ref.sparsity().unite(got.sparsity())
        ref_nz = np.array(ca.project(ref, both).nonzeros())
        got_nz = np.array(ca.project(got, both).nonzeros())
        np.testing.assert_allclose(got_nz, ref_nz, rtol=1e-12, atol=1e-12 * np.abs(ref_nz).max())
    assert d["grad_f"].sparsity_out(1).is_dense()  # Ipopt reads the gradient as a dense vector


def test_cli_records_the_choice_and_writes_the_librarys_table(tmp_path, nominal, zero_spread):
    """``optimise --robust`` with the design of ``zero_spread``: the same table as the library's
    robust_optimise (the design is deterministic), the choice and the fresh samples recorded."""
    args = [
        "optimise",
        "problems/intake_4ws2em10.toml",
        "--rpm",
        str(RPM),
        "--supply-pressure",
        "6MPa",
        "--robust",
        "--scenarios",
        str(DESIGN["scenarios"]),
        "--robust-samples",
        str(DESIGN["samples"]),
        "--robust-seed",
        str(DESIGN["seed"]),
        "--spread-fraction",
        str(DESIGN["spread_fraction"]),
        "--out",
        str(tmp_path / "a"),
    ]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(camless.optimisation.pipeline, "optimise", lambda *a, **k: nominal)
        res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "robust design" in res.output and "fresh Monte Carlo" in res.output
    table = read_current_csv(tmp_path / "a" / "current.csv", nominal.prob.drive["i_max"])
    expected = zero_spread.optimum.table
    np.testing.assert_allclose(table.t, expected.t, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(table.i, expected.i, rtol=1e-6, atol=1e-9)
    rep = json.loads((tmp_path / "a" / "summary.json").read_text())["robust"]
    assert rep["scenario_count"] == 1 and len(rep["scenarios"]) == 1
    assert rep["scenarios_requested"] == 8 and "8 asked" in res.output
    assert rep["scenarios"][0]["label"] == "nominal"
    assert rep["monte_carlo"]["seed"] == 7 and rep["monte_carlo"]["samples"] == 3
    assert rep["choice"]["method"] and len(rep["choice"]["ranking"]) >= 2
    assert rep["passes"] is True


def test_cli_closed_loop_designs_the_controller_around_the_robust_table(tmp_path, nominal):
    """``optimise --robust --closed-loop``: the folder holds the robust table, the robust block
    and the controller designed around that table (its tables, the closed_loop block), which
    io.controller reads back for ``simulate`` / ``robustness --command``."""
    from camless.io.controller import read_controller

    out = tmp_path / "rcl"
    args = ["optimise", "problems/intake_4ws2em10.toml", "--rpm", str(RPM)]
    args += ["--supply-pressure", "6MPa", "--robust", "--scenarios", "2", "--spread-fraction"]
    args += ["0", "--robust-samples", "2", "--closed-loop", "--robustness", "0"]
    args += ["--out", str(out)]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(camless.optimisation.pipeline, "optimise", lambda *a, **k: nominal)
        res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "closed loop, nominal" in res.output and "robust design" in res.output
    names = {p.name for p in out.iterdir()}
    assert {"reference.csv", "gains.csv", "model.csv", "controller.dcm"} <= names
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robust"]["passes"] is True
    cl = summary["closed_loop"]["nominal"]
    assert cl["valid"] and cl["seat_velocity_mps"] <= nominal.prob.scenario.v_seat_max
    des = read_controller(out, nominal.prob)
    table = read_current_csv(out / "current.csv", nominal.prob.drive["i_max"])
    np.testing.assert_allclose(des.table.i, table.i, rtol=0, atol=1e-9)
