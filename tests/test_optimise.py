"""Optimal control in-process: optimise, validate by exact simulation, warm start.

The two operating points of the paper (3000 rpm / 6 MPa, 6000 rpm / 10 MPa) are each solved once
per module (module-scoped fixtures, about 6-10 s each on a 2-core machine); every test reads
them. No test depends on timing.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from camless.optimisation import ocp
from camless.optimisation.pipeline import EXTRA_LEVELS, optimise
from camless.physics.model import IX
from camless.simulation.baseline import step_baseline
from camless.simulation.simulator import Simulator

POINTS = {"3000rpm_6MPa": (3000.0, 6e6), "6000rpm_10MPa": (6000.0, 10e6)}
# the step command reaches the buffer at 3000 rpm / 6 MPa (8 mm), not at 6000 rpm / 10 MPa
# (5.8 mm, docs/model.md "Step command, intake")
STEP_HITS_BUFFER = {"3000rpm_6MPa": True, "6000rpm_10MPa": False}


@pytest.fixture(scope="module")
def optima(problem, optimum_3000):
    """Optimum (with its step command) at each of the two operating points, solved once (3000 rpm:
    the shared optimum_3000)."""
    out = {}
    for name, (rpm, p0) in POINTS.items():
        prob = problem.with_operating_point(rpm=rpm, p_0=p0)
        out[name] = (prob, optimum_3000 if prob == optimum_3000.prob else optimise(prob))
    return out


@pytest.fixture(params=list(POINTS))
def point(request, optima):
    name = request.param
    prob, opt = optima[name]
    return name, prob, opt


# --- (a) success and validation ------------------------------------------------------------------
def test_optimum_is_validated_by_every_check(point):
    name, prob, opt = point
    names = {c["name"] for c in opt.validation.checks}
    assert {
        "lift-off at the window start",
        "seating at the window end",
        "stays seated after seating",
        "seat impact velocity",
        "buffer impact velocity",
        "spool within its stroke",
        "no cavitation (p >= p_min)",
        "pressure below p_max",
        "time-area agrees with the NLP",
    } <= names
    failed = [(c["name"], c["value"], c["limit"]) for c in opt.validation.checks if not c["ok"]]
    assert failed == [], f"{name}: {failed}"
    assert opt.valid
    assert all(s["status"] in ocp.SUCCESS for s in opt.solves)
    # a cold start solves the coarse mesh first (level 0, from the step command); then the
    # homotopy ran from level 0 down to homotopy_steps (at least), one level per solve,
    # and further only while the validation failed; each solve converged
    assert opt.solves[0]["intervals"] == prob.ocp["coarse_start"] and not opt.solves[0]["warm"]
    default = [s["level"] for s in opt.solves if s["intervals"] == prob.ocp["intervals"]]
    assert default == list(range(len(default))) and default[0] == 0
    refined = [s for s in opt.solves[1:] if s["intervals"] != prob.ocp["intervals"]]
    assert len(refined) <= 1 and all(
        s["intervals"] == ocp.refined_intervals(prob, 60) for s in refined
    )
    assert (
        prob.ocp["homotopy_steps"]
        <= opt.result.smoothing["level"]
        <= prob.ocp["homotopy_steps"] + EXTRA_LEVELS
    )


def test_exact_run_opens_once_in_the_window(point):
    _, prob, opt = point
    f = opt.validation.sim.figures
    T = f["window_s"]
    tol = prob.ocp["window_tol"] * T
    assert abs(f["liftoff_s"]) <= tol and abs(f["seating_s"] - T) <= tol
    kinds = [e["kind"] for e in opt.validation.sim.events]
    assert kinds[0] == "liftoff" and kinds.count("liftoff") == 1
    assert kinds[-1] == "seat_impact" and f["seat_hits"] == 1
    assert f["max_lift_m"] >= prob.scenario.min_lift
    assert not f["cavitation"] and f["min_pressure_Pa"] >= prob.drive["p_min"]
    # the exported (sampled) table is what was simulated, and it ends in the holding state
    assert opt.table.t[1] - opt.table.t[0] == pytest.approx(10e-6)
    assert opt.table.i[-1] == pytest.approx(prob.scenario.i_hold, abs=1e-9)


# --- (b) soft landings against the step command's hard hits --------------------------------------
def test_landings_are_soft_and_far_below_the_step_command(point):
    name, prob, opt = point
    sc = prob.scenario
    assert (sc.v_seat_max, sc.v_buffer_max) == (0.05, 0.1)
    f = opt.validation.sim.figures
    step = opt.step.sim.figures
    # exact simulation of the optimum: every impact within its limit
    assert 0 < f["seat_velocity_mps"] <= sc.v_seat_max
    for e in opt.validation.sim.events:
        if e["kind"] == "buffer_impact":
            assert abs(e["v"]) <= sc.v_buffer_max
    assert f["buffer_velocity_mps"] <= sc.v_buffer_max
    # the step command hits hard, more than 20 times the optimum's seating velocity
    assert step["seat_velocity_mps"] > 1.0
    assert f["seat_velocity_mps"] < step["seat_velocity_mps"] / 20
    if STEP_HITS_BUFFER[name]:
        assert step["buffer_velocity_mps"] > 1.0
        assert f["buffer_velocity_mps"] < step["buffer_velocity_mps"] / 10
    else:
        assert step["buffer_hits"] == 0 and step["max_lift_m"] < prob.drive["y_max"]


# --- (c) time-area against the cam and the step command ------------------------------------------
def test_soft_landing_costs_part_of_the_step_commands_time_area(point):
    name, _, opt = point
    f = opt.validation.sim.figures
    step = opt.step.sim.figures
    cost = 1 - f["ta_m2s"] / step["ta_m2s"]
    assert 0 < cost < 0.15, f"{name}: soft landing costs {cost:.3f} of the step command's TA"
    assert f["ta_ratio"] < step["ta_ratio"]


def test_optimum_beats_the_cam_at_3000_rpm(optima):
    _, opt = optima["3000rpm_6MPa"]
    f = opt.validation.sim.figures
    assert f["ta_ratio"] > 1.0  # the paper: about +16 % with soft landings (step: +25 %)
    assert opt.step.sim.figures["ta_ratio"] == pytest.approx(1.25, abs=0.01)
    assert f["max_lift_m"] == pytest.approx(8e-3, rel=1e-6)  # reaches the buffer, softly


# --- the NLP optimum honours what the transcription promises -------------------------------------
def test_nlp_solution_respects_its_constraints(point):
    _, prob, opt = point
    res = opt.result
    d, sc = prob.drive, prob.scenario
    T = res.figures["window_s"]
    t, y, v, i = res.t, res.states[:, IX["y"]], res.states[:, IX["v"]], res.current
    held = (t < 0) | (t > T * (1 + 1e-9))
    assert np.all(y[held] == 0) and np.all(v[held] == 0)  # on the seat outside the window
    assert np.all(y >= -1e-7 * d["y_max"]) and np.all(y <= d["y_max"] * (1 + 1e-6))
    assert np.max(np.abs(i)) <= d["i_max"] * (1 + 1e-6)
    assert np.all(i[t > T * (1 + 1e-9)] <= 1e-9)  # after seating the current pulls shut
    assert i[0] == pytest.approx(sc.i_hold, abs=1e-9) and i[-1] == pytest.approx(
        sc.i_hold, abs=1e-9
    )
    m = prob.ocp["landing_margin"]
    assert (
        ocp.SEAT_APPROACH * m * sc.v_seat_max * (1 - 1e-6)
        <= res.figures["seat_velocity_mps"]
        <= m * sc.v_seat_max * (1 + 1e-6)
    )
    du = np.diff(i) / np.diff(t)
    assert np.max(np.abs(du)) <= d["di_dt_max"] * (1 + 1e-6)
    # the lower pressure bound of the NLP holds in the exact run as well (no cavitation)
    assert res.figures["min_pressure_Pa"] >= d["p_min"] * (1 - 1e-6)


# --- (e) warm start ------------------------------------------------------------------------------
def test_warm_start_from_a_neighbour_needs_fewer_iterations(problem, optima):
    """3500 rpm from the 3000 rpm optimum against a cold start from the step command,
    both at smoothing level 0; both must reach the same optimum."""
    _, o3000 = optima["3000rpm_6MPa"]
    prob = problem.with_operating_point(rpm=3500.0, p_0=6e6)
    step = step_baseline(prob, Simulator(prob))
    cold = ocp.solve(prob, level=0, guess=step.sim)
    warm = ocp.solve(prob, warm=o3000.result, level=0)
    assert cold.smoothing["level"] == warm.smoothing["level"] == 0
    assert not cold.stats["warm_started"] and warm.stats["warm_started"]
    assert len(cold.stats["attempts"]) == 1  # cold: one solve from the step command
    assert warm.stats["iterations"] < cold.stats["iterations"], (warm.stats, cold.stats)
    assert warm.figures["ta_ratio"] == pytest.approx(cold.figures["ta_ratio"], rel=1e-3)
    # the shorter window costs time-area against the cam, as with the step command
    assert warm.figures["ta_ratio"] < o3000.result.figures["ta_ratio"]


def test_a_warm_start_ipopt_calls_infeasible_falls_back_to_a_cold_start(
    problem, optima, monkeypatch
):
    """From a neighbour Ipopt may declare the problem locally infeasible (seen at 2500 rpm /
    10 MPa from the 2000 rpm optimum) where a cold start succeeds: only a cold verdict stands."""
    from camless.errors import InfeasibleError

    _, o3000 = optima["3000rpm_6MPa"]
    prob = problem.with_operating_point(rpm=3000.0, p_0=6e6)
    real = ocp.solve
    calls = []

    def solve(p, warm=None, **kw):
        calls.append(warm is not None)
        if warm is not None and warm.prob.scenario != p.scenario:
            raise InfeasibleError("locally infeasible from the neighbour", p.path, "-")
        return real(p, warm=warm, **kw)

    monkeypatch.setattr(ocp, "solve", solve)
    neighbour = o3000.result
    moved = problem.with_operating_point(rpm=3050.0, p_0=6e6)
    neighbour = type(neighbour)(**{**neighbour.__dict__, "prob": moved})
    opt = optimise(prob, warm=neighbour)
    assert calls[0] is True and calls[1] is False  # the warm attempt, then a cold start
    failed, cold = opt.solves[0], opt.solves[1]
    assert failed["status"] == "failed: InfeasibleError" and failed["warm"]  # counted
    assert opt.valid and not cold["warm"]
    assert opt.validation.sim.figures["ta_ratio"] == pytest.approx(
        o3000.validation.sim.figures["ta_ratio"], rel=1e-3
    )


def test_refined_mesh_resolves_the_oil_column_mode(problem):
    # 2 pi sqrt(m / (E_c A^2 (1/V_A0 + 1/V_B0))) with the bundled drive: 0.63 ms
    assert ocp.hydraulic_period(problem) == pytest.approx(0.6305e-3, rel=1e-3)
    for rpm, n in ((1000, 400), (3000, 150), (7000, 150)):
        prob = problem.with_operating_point(rpm=rpm, p_0=6e6)
        n_ref = ocp.refined_intervals(prob, 60)
        assert n_ref == n and n_ref % 50 == 0 and n_ref >= 120
        T = prob.scenario.window_deg / (6 * rpm)
        assert T / n_ref <= ocp.hydraulic_period(prob) / ocp.REFINE_PER_PERIOD


def test_flight_mesh_grading_keeps_the_stroke_zones_in_absolute_time(problem):
    assert np.allclose(ocp.flight_fractions(60, 0, 0.04, 3e-3), 1 / 60)
    n, n_s, zone = 60, 22, 3.4e-3
    for T in (0.0138, 0.0276, 0.0413):
        h = T * ocp.flight_fractions(n, n_s, T, zone)
        assert h.sum() == pytest.approx(T) and h.size == n
        assert np.allclose(h[:n_s], zone / n_s) and np.allclose(h[-n_s:], zone / n_s)
        assert np.allclose(h[n_s:-n_s], h[n_s]) and h[n_s] >= h[0]  # the dwell never finer
    # a short window: the zones would get longer intervals than the dwell, so the mesh is uniform
    assert np.allclose(ocp.flight_fractions(n, n_s, 6e-3, zone), 1 / n)
    prob = problem.with_operating_point(rpm=1000, p_0=10e6)
    graded = dataclasses.replace(prob, ocp=dict(prob.ocp, stroke_share=0.75))
    mesh = ocp.Mesh.of(graded)
    assert mesh.n_stroke == 22 and ocp.Mesh.of(prob).n_stroke == 0
    # y_max / v_max at 10 MPa: 8 mm / 3.52 m/s
    assert ocp.stroke_zone(graded) == pytest.approx(2.0 * 2.272e-3, rel=1e-3)
    t = ocp.transcription(mesh, prob.flow_force, prob.drive["A_port"] > 0).times(graded)
    assert np.all(np.diff(t) >= -1e-15) and t[0] == pytest.approx(-prob.scenario.t_pre)


def test_refined_graded_mesh_resolves_the_oil_column_mode_in_the_stroke_zones(problem):
    prob = problem.with_operating_point(rpm=1000, p_0=10e6)
    graded = dataclasses.replace(prob, ocp=dict(prob.ocp, stroke_share=0.75))
    n_ref = ocp.refined_intervals(graded, 60)
    # a uniform mesh needs 400 at this speed (test above); here twice the default is enough
    assert n_ref == 150
    T = prob.scenario.window_deg / (6 * 1000)
    h = T * ocp.flight_fractions(
        n_ref, ocp.Mesh.of(graded, n_ref).n_stroke, T, ocp.stroke_zone(graded)
    )
    assert h[0] <= ocp.hydraulic_period(prob) / ocp.REFINE_PER_PERIOD < h[n_ref // 2]
    # a longer stroke zone needs more intervals
    long = dataclasses.replace(graded, ocp=dict(graded.ocp, stroke_zone=4.0))
    assert ocp.refined_intervals(long, 60) == 250  # 6 x 9.09 ms / 0.63 ms = 87 per zone


def test_fine_meshes_scale_the_objective_except_a_polish(problem):
    """Ipopt's tolerances are absolute and the objective gradient per variable falls as
    1/intervals: finer meshes than OBJ_REF_INTERVALS get the objective scaled up; a polish on the
    refined mesh keeps the default mesh's scale."""

    def scale(n, **kw):
        tr = ocp.transcription(
            ocp.Mesh.of(problem, n), problem.flow_force, problem.drive["A_port"] > 0
        )
        s = tr.solver(50, **kw)
        return dict(next(k for k, v in tr._solvers.items() if v is s))["obj_scaling_factor"]

    assert scale(120) == pytest.approx(120 / ocp.OBJ_REF_INTERVALS)
    assert scale(120, polish=True) == 1.0
    assert scale(60) == 1.0 and scale(40) == 1.0


GRADED_REFINED_HERE = 120  # refined flight intervals of the stroke-zone test below


def test_stroke_zones_find_more_time_area_at_low_speed(problem, monkeypatch):
    """1000 rpm / 10 MPa: the uniform default mesh under-resolves the strokes (a 41 ms window in
    60 intervals: 0.69 ms each, longer than the 0.63 ms oil-column period); with the stroke
    zones (stroke_share 0.75) the validated optimum has more time-area (measured 1.7792 on the
    150-interval refined mesh, 1.7744 on the GRADED_REFINED_HERE one, against 1.7482 uniform).
    The buffer phase, which would follow, is switched off here (with it the pipeline took the
    buffer-phase optimum)."""
    import camless.optimisation.pipeline as pipeline

    monkeypatch.setattr(pipeline, "hovers_at_buffer", lambda res: False)
    prob = problem.with_operating_point(rpm=1000, p_0=10e6)
    graded = dataclasses.replace(prob, ocp=dict(prob.ocp, stroke_share=0.75))
    assert ocp.refined_intervals(graded, prob.ocp["intervals"]) == 150
    monkeypatch.setattr(ocp, "refined_intervals", lambda prob, n: GRADED_REFINED_HERE)
    opt = optimise(graded)
    assert opt.valid, opt.validation.failed()
    assert opt.result.mesh.stroke_share == 0.75
    assert opt.result.mesh.n_flight == GRADED_REFINED_HERE
    assert opt.validation.sim.figures["ta_ratio"] > 1.76


def test_buffer_phase_mesh_spans_the_window_with_short_end_intervals(problem):
    prob = problem.with_operating_point(rpm=1000, p_0=10e6)
    mesh = ocp.Mesh.of(prob, dwell=True)
    assert (mesh.n_open, mesh.n_dwell, mesh.n_close) == (24, 12, 24) and mesh.n_stroke == 0
    assert list(mesh.dwell_intervals()) == list(range(mesh.n_pre + 24, mesh.n_pre + 36))
    T = prob.scenario.window_deg / (6 * 1000)
    h_end = ocp.DWELL_END_PERIODS * ocp.hydraulic_period(prob)
    ratio = ocp.dwell_grading(prob, mesh, (0.1, 0.15))
    fr = mesh.phase_fractions(0.1, 0.15, ratio)
    assert fr.sum() == pytest.approx(1.0) and fr.size == 60
    dw = T * fr[24:36]
    assert dw[0] == pytest.approx(h_end, rel=1e-6) and dw[-1] == pytest.approx(h_end, rel=1e-6)
    assert dw[6] > 5 * dw[0]  # coarse in the middle of the buffer phase
    # a buffer phase shorter than n_dwell end intervals is uniform
    assert ocp.dwell_grading(prob, mesh, (0.48, 0.48)) == 1.0
    tr = ocp.transcription(mesh, prob.flow_force, prob.drive["A_port"] > 0)
    t = tr.times(prob, (0.1, 0.15))
    assert np.all(np.diff(t) >= -1e-15)
    k_arrive = (mesh.n_pre + 24) * (mesh.degree + 1) - 1
    assert t[k_arrive] == pytest.approx(0.1 * T)


@pytest.fixture(scope="module")
def low_speed(problem):
    """The optimum at 1500 rpm / 10 MPa, solved once, and the ends of the tables that
    landing.trim re-timed on the way."""
    from camless.optimisation import landing

    calls = []
    real = landing.trim

    def trim(prob, sim, table, extra_ok=lambda run: True):
        calls.append(table.t_end)
        return real(prob, sim, table, extra_ok)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(landing, "trim", trim)
        opt = optimise(problem.with_operating_point(rpm=1500, p_0=10e6))
    return opt, calls


def test_low_speed_optimum_rests_on_the_buffer_and_validates(problem, low_speed):
    """1500 rpm / 10 MPa: without contact in the NLP the valve hovers below the buffer on
    balanced pressures (valid there, TA/TA_cam 1.6605 on the default mesh); with the buffer
    phase it is pressed against the buffer, the spool open towards A, and leaves it when the
    closing force reaches F_t. Measured: valid, 1.6689 on the default mesh (the uniform mesh
    needs 400 intervals for 1.6707). 2000 rpm warm-started from it solves the buffer phase
    straight from it (measured: one solve of 70 iterations, 1.5590; uniform mesh 1.5551)."""
    prob = problem.with_operating_point(rpm=1500, p_0=10e6)
    opt = low_speed[0]
    assert opt.prob == prob and opt.valid, opt.validation.failed()
    assert opt.validation.sim.figures["ta_ratio"] > 1.665
    assert opt.seed is opt.result
    res = opt.result
    assert res.mesh.n_dwell > 0 and res.mesh.n_flight == prob.ocp["intervals"]
    # the solve at the start point's stroke shares, then once more at its own
    assert len(res.stats["attempts"]) == 2
    f = res.figures
    assert 0 < f["buffer_arrival_s"] < f["buffer_leave_s"] < f["window_s"]
    on = (res.t > f["buffer_arrival_s"] + 1e-9) & (res.t < f["buffer_leave_s"] - 1e-9)
    assert np.allclose(res.states[on, IX["y"]], prob.drive["y_max"])
    assert np.allclose(res.states[on, IX["v"]], 0.0)
    assert any(s.get("buffer_phase") for s in opt.solves)
    # the exact run reaches the buffer, and leaves it, inside the window
    kinds = [e["kind"] for e in opt.validation.sim.events]
    assert "buffer_impact" in kinds and "leave_buffer" in kinds
    # the strokes kept, a faster engine leaves less of its window for the buffer phase
    from camless.optimisation.pipeline import _rest_share

    share = 1.0 - (f["buffer_arrival_s"] + f["window_s"] - f["buffer_leave_s"]) / f["window_s"]
    assert _rest_share(res, prob) == pytest.approx(share)
    nxt_prob = problem.with_operating_point(rpm=2000, p_0=10e6)
    assert _rest_share(res, nxt_prob) < share
    nxt = optimise(nxt_prob, warm=opt.seed)
    assert nxt.valid, nxt.validation.failed()
    assert [(s["buffer_phase"], s["warm"]) for s in nxt.solves] == [(True, True)]
    assert nxt.result.mesh.n_dwell > 0
    assert nxt.validation.sim.figures["ta_ratio"] > 1.557


def test_slowest_speed_rests_on_the_buffer_without_the_refined_mesh(problem):
    """1000 rpm / 10 MPa: the buffer-phase optimum validates on the default mesh (measured:
    TA/TA_cam 1.7791, against 1.7482 from the 400-interval uniform mesh without a buffer
    phase); the dwell reward, the arrival bound and the spool cap on the buffer keep it from
    hovering below the buffer."""
    prob = problem.with_operating_point(rpm=1000, p_0=10e6)
    opt = optimise(prob)
    assert opt.valid, opt.validation.failed()
    assert opt.result.mesh.n_dwell > 0
    assert max(s["intervals"] for s in opt.solves) == prob.ocp["intervals"]
    assert opt.validation.sim.figures["ta_ratio"] > 1.77
    # the NLP arrives where the exact valve does (no hover below the buffer before arriving)
    hit = next(e for e in opt.validation.sim.events if e["kind"] == "buffer_impact")
    assert hit["t"] == pytest.approx(opt.result.figures["buffer_arrival_s"], abs=0.2e-3)


def test_a_buffer_phase_that_fails_validation_is_solved_again_from_its_exact_run(
    problem, monkeypatch
):
    """The first buffer-phase optimum is declared invalid: the pipeline solves the buffer phase
    once more, started from the exact run of that optimum's table, and takes that one."""
    import camless.optimisation.pipeline as pipeline

    prob = problem.with_operating_point(rpm=1500, p_0=10e6)
    real = pipeline.validated_table
    seen = []

    def validated_table(res, sim, sample, progress=None, retime=True):
        val, table, phasing = real(res, sim, sample, progress, retime)
        if res.mesh.n_dwell and not seen:
            seen.append(val.sim)
            val.checks.append(dict(name="forced failure", ok=False, value=1, limit=0, unit="-"))
            val.valid = False
        return val, table, phasing

    monkeypatch.setattr(pipeline, "validated_table", validated_table)
    opt = optimise(prob)
    assert len(seen) == 1
    assert opt.valid and opt.result.mesh.n_dwell > 0
    dwell_solves = [s for s in opt.solves if s["buffer_phase"]]
    assert len(dwell_solves) == 2 and not opt.result.stats["warm_started"]


def test_a_warm_solve_that_raises_is_counted_before_the_cold_start(optima, monkeypatch):
    """A neighbour's warm start whose Ipopt call raises (as 3500 rpm from 4000 rpm at 10 MPa:
    locally infeasible) is recorded with its iterations and wall time before the cold start
    that replaces it: the sweep's and the benchmark's solve times count what it cost."""
    import camless.optimisation.pipeline as pipeline
    from camless.errors import SolverError

    prob, opt = optima["3000rpm_6MPa"]
    real = pipeline.ocp.solve

    def solve(p, warm=None, **kw):
        if warm is opt.seed:
            real(p, warm=warm, **kw)  # the real cost, then a failure that reports it
            err = SolverError("forced failure")
            err.attempts = (
                {"status": "Maximum_Iterations_Exceeded", "iterations": 37, "wall_s": 0.5},
            )
            raise err
        return real(p, warm=warm, **kw)

    monkeypatch.setattr(pipeline.ocp, "solve", solve)
    again = optimise(prob, warm=opt.seed)
    first = again.solves[0]
    assert first["status"] == "failed: SolverError" and first["warm"]
    assert first["iterations"] == 37 and first["wall_s"] > 0
    assert [s["iterations"] for s in again.solves[1:]] == [s["iterations"] for s in opt.solves]
    assert again.valid and again.validation.sim.figures["ta_ratio"] == pytest.approx(
        opt.validation.sim.figures["ta_ratio"], rel=1e-6
    )


REFINED_HERE = 80


def test_a_failed_validation_ends_with_a_solve_on_the_refined_mesh(
    problem, optimum_3000, monkeypatch
):
    """Every default-mesh result is declared invalid: the pipeline must go on to the refined
    mesh (from the last default-mesh solution) and report that result and its validation. The
    default-mesh solve starts warm from the shared optimum, which it then reproduces; the
    refined mesh is REFINED_HERE intervals instead of ocp.refined_intervals' 150 (a cheaper
    solve, the same path)."""
    import camless.optimisation.pipeline as pipeline
    from camless.optimisation.validate import validate as real_validate

    prob = problem.with_operating_point(rpm=3000.0, p_0=6e6)

    def validate(res, sim, table):
        val = real_validate(res, sim, table)
        if res.mesh.n_flight == prob.ocp["intervals"]:
            val.checks.append(dict(name="forced failure", ok=False, value=1, limit=0, unit="-"))
            val.valid = False
        return val

    monkeypatch.setattr(pipeline, "validate", validate)
    assert ocp.refined_intervals(prob, prob.ocp["intervals"]) == 150
    monkeypatch.setattr(ocp, "refined_intervals", lambda prob, n: REFINED_HERE)
    opt = optimise(prob, warm=optimum_3000.result)
    assert [s["intervals"] for s in opt.solves][-1] == REFINED_HERE == opt.result.mesh.n_flight
    assert opt.solves[-1]["warm"]  # started from the default-mesh solution
    assert opt.valid, opt.validation.failed()
    f, fs = opt.result.figures, opt.validation.sim.figures
    assert fs["ta_m2s"] / f["ta_m2s"] - 1 == pytest.approx(0, abs=prob.ocp["ta_tol"])
    assert fs["ta_ratio"] > 1.15 and fs["seat_velocity_mps"] <= prob.scenario.v_seat_max


def test_a_refined_solve_that_fails_leaves_the_coarse_result_and_its_verdict(problem, monkeypatch):
    """Ipopt failing (or calling the problem infeasible) on the refined mesh is no verdict on
    the request: the default-mesh result is returned with its failed validation (exit 5)."""
    import camless.optimisation.pipeline as pipeline
    from camless.errors import InfeasibleError
    from camless.optimisation.validate import validate as real_validate

    prob = problem.with_operating_point(rpm=3000.0, p_0=6e6)
    real_solve = ocp.solve

    def validate(res, sim, table):
        val = real_validate(res, sim, table)
        val.checks.append(dict(name="forced failure", ok=False, value=1, limit=0, unit="-"))
        val.valid = False
        return val

    def solve(p, warm=None, intervals=None, **kw):
        if intervals is not None and intervals != p.ocp["intervals"]:
            raise InfeasibleError("refined mesh: locally infeasible", p.path, "-")
        return real_solve(p, warm=warm, intervals=intervals, **kw)

    monkeypatch.setattr(pipeline, "validate", validate)
    monkeypatch.setattr(ocp, "solve", solve)
    opt = optimise(prob)
    assert not opt.valid and opt.result.mesh.n_flight == prob.ocp["intervals"]
    solved = [s for s in opt.solves if not s["status"].startswith("failed")]
    assert solved and all(s["intervals"] == prob.ocp["intervals"] for s in solved)
    # the failed ones are recorded: the coarse start (forced to fail too) and the refined mesh
    failed = [s["intervals"] for s in opt.solves if s["status"].startswith("failed")]
    assert failed == [prob.ocp["coarse_start"], ocp.refined_intervals(prob, prob.ocp["intervals"])]


# --- landing re-timing ---------------------------------------------------------------------------
def test_phase_moves_only_what_follows_the_stretch_and_keeps_the_end():
    from camless.optimisation import landing
    from camless.simulation.current import CurrentTable

    # constant, a ramp from 6 ms to 7 ms, constant again (the "post-seat" hold from 7 ms)
    t = np.linspace(0.0, 10e-3, 1001)
    i = np.clip(0.02 - 8.0 * (t - 6e-3), 0.012, 0.02)
    table = CurrentTable(t, i)
    T = 7e-3
    stretch = landing.quiet_stretch(table, T, di_dt_max=100.0)
    back = landing.return_stretch(table, T, di_dt_max=100.0)
    assert stretch == pytest.approx((0.7e-3, 6e-3)) and back == pytest.approx((7.5e-3, 10e-3))
    assert np.array_equal(landing.phase(table, stretch, 0.0, back).i, i)
    later = landing.phase(table, stretch, 20e-6, back)
    assert np.array_equal(later.i[t <= 0.7e-3], i[t <= 0.7e-3])  # before the stretch: untouched
    ramp = (t >= 6e-3 + 20e-6) & (t <= 7e-3)
    assert later(t[ramp]) == pytest.approx(table(t[ramp] - 20e-6), abs=1e-12)  # delayed
    assert later.i[-1] == i[-1]  # the table still ends where it ended (the holding current)
    # the slope never exceeds the original's: the shifts sit where the current is flat
    assert np.max(np.abs(np.diff(later.i) / np.diff(t))) <= 8.0 * (1 + 1e-9)


@pytest.mark.parametrize("best_us", [-14.0, -3.0, 0.4, 1.8, 7.0, 19.0])
def test_the_retiming_scan_stops_where_the_merit_only_grows(best_us):
    """On a merit that grows with the distance from its best re-timing (the impact speed's
    V over the phase error), the scan that stops on each side after a failing, worsening
    re-timing finds the full scan's best, its neighbours and its passing run, in fewer trials."""
    from camless.optimisation import landing

    def merit(delta):
        return 0.5 + abs(delta - best_us * 1e-6) / 2e-6  # passes within +-1 us of the best

    full = {0.0: merit(0.0)}
    for s in landing.PHASE_STEPS:
        full[s], full[-s] = merit(s), merit(-s)
    seen = {}

    def evaluate(delta):
        seen[delta] = merit(delta)
        return seen[delta]

    landing._scan(evaluate)
    assert len(seen) < len(full)
    grid, full_grid = sorted(seen), sorted(full)
    best = min(full, key=full.get)
    assert min(seen, key=seen.get) == best
    k, j = grid.index(best), full_grid.index(best)
    assert grid[max(k - 1, 0) : k + 2] == full_grid[max(j - 1, 0) : j + 2]
    passing = [d for d in grid if seen[d] <= 1.0]
    full_passing = [d for d in full_grid if full[d] <= 1.0]
    if best in full_passing:
        assert landing._margin(grid, passing, best) == landing._margin(
            full_grid, full_passing, best
        )


def test_retiming_recovers_a_landing_spoiled_by_a_phase_error(optima):
    """The 3000 rpm optimum's closing stroke delayed by 10 us lands too hard (about 0.01 m/s
    per us on the braking parabola); the re-timing must find a passing table again, close to
    the undone delay, and validated_table must hand it over with its verdict."""
    import dataclasses

    from camless.optimisation import landing
    from camless.optimisation.pipeline import validated_table

    prob, opt = optima["3000rpm_6MPa"]
    res = opt.result
    T = opt.validation.sim.figures["window_s"]
    stretch = landing.quiet_stretch(opt.table, T, prob.drive["di_dt_max"])
    back = landing.return_stretch(opt.table, T, prob.drive["di_dt_max"])
    spoiled = landing.phase(res.table, stretch, 10e-6, back)
    sim = Simulator(prob)
    bad = dataclasses.replace(res, table=spoiled)
    from camless.optimisation.validate import validate

    first = validate(bad, sim, spoiled.resampled(10e-6))
    assert not first.valid
    assert {c["name"] for c in first.failed()} <= set(landing.LANDING_CHECKS)
    val, table, ph = validated_table(bad, sim, 10e-6)
    assert val.valid, val.failed()
    assert ph is not None and -landing.PHASE_MAX <= ph.delta_s < 0
    assert ph.valid_range_s[0] <= ph.delta_s <= ph.valid_range_s[1]
    assert val.sim.figures["seat_velocity_mps"] <= prob.scenario.v_seat_max
    # the handed-over table is the re-timed one, and re-simulating it gives the same verdict
    assert not np.array_equal(table.i, spoiled.resampled(10e-6).i)
    assert validate(bad, sim, table).valid
    assert table.i[-1] == spoiled.resampled(10e-6).i[-1]  # the end is not re-timed


def test_the_retiming_changes_the_time_area_within_its_bound(optima):
    """retime_ta_bound bounds what a re-timing does to TA/TA_cam: the 3000 rpm optimum's
    re-timed run against its table's run without it, and the largest re-timings tried. The
    bound takes the full flow area; here the valve is nearly closed during the stretch."""
    from camless.optimisation import landing
    from camless.optimisation.pipeline import retime_ta_bound

    prob, opt = optima["3000rpm_6MPa"]
    assert opt.phasing is not None
    sim = Simulator(prob)
    plain = sim.run(opt.result.table.resampled(10e-6)).figures["ta_ratio"]
    bound = retime_ta_bound(prob)
    assert abs(opt.validation.sim.figures["ta_ratio"] - plain) <= bound
    T = opt.validation.sim.figures["window_s"]
    table = opt.result.table.resampled(10e-6)
    stretch = landing.quiet_stretch(table, T, prob.drive["di_dt_max"])
    back = landing.return_stretch(table, T, prob.drive["di_dt_max"])
    for delta in (-landing.PHASE_MAX, landing.PHASE_MAX):
        moved = sim.run(landing.phase(table, stretch, delta, back)).figures["ta_ratio"]
        assert 0 < abs(moved - plain) <= bound  # measured: 3.8e-4 against 5.8e-3 (cautious)


def test_a_uniform_optimum_beaten_by_its_buffer_phase_is_not_re_timed(low_speed):
    """At 1500 rpm / 10 MPa the buffer-phase optimum beats the uniform one by more than any
    re-timing could change it: only the buffer phase's table is re-timed (one trim, not two),
    and the buffer-phase optimum is taken, valid."""
    opt, calls = low_speed
    assert opt.valid and opt.result.mesh.n_dwell > 0
    assert len(calls) == 1 and opt.phasing is not None


@pytest.mark.parametrize(
    "status, error",
    [("Solved_To_Acceptable_Level", "SolverError"), ("Solve_Succeeded", "InfeasibleError")],
)
def test_a_low_lift_is_infeasible_only_from_a_converged_solve(optima, monkeypatch, status, error):
    """A peak lift below min_lift proves infeasibility only at a converged optimum; Ipopt's
    'acceptable' point can be far from it (400 intervals: 3.1 mm where 200 give 8 mm)."""
    import dataclasses

    import camless.optimisation.pipeline as pipeline
    from camless import errors

    prob, opt = optima["3000rpm_6MPa"]
    low = dataclasses.replace(
        opt.result,
        figures=dict(opt.result.figures, max_lift_m=3.1e-3),
        stats=dict(opt.result.stats, status=status),
    )
    monkeypatch.setattr(
        pipeline,
        "_solve_and_validate",
        lambda *a, **k: (low, opt.validation, opt.step, opt.table, None),
    )
    with pytest.raises(getattr(errors, error)) as exc:
        optimise(prob)
    assert "3.10 mm" in str(exc.value)


def test_a_retiming_the_exact_run_cannot_follow_fails_that_trial_only(optima):
    """A trial re-timing whose exact run stops (the simulator raises SolverError, as on a
    drive whose friction chatters) counts as failing; the re-timing goes on with the others
    and still returns a passing table, never one whose run failed."""
    from camless.errors import SolverError
    from camless.optimisation import landing

    prob, opt = optima["3000rpm_6MPa"]
    table = opt.result.table.resampled(10e-6)
    sim = Simulator(prob)
    real, calls, stopped = sim.run, [], []

    def run(tab, **kw):
        calls.append(1)
        if len(calls) == 3:  # the first trial on the re-timing's side cannot be simulated
            stopped.append(tab)
            raise SolverError("chatter", prob.path, "-")
        return real(tab, **kw)

    sim.run = run
    ph = landing.trim(prob, sim, table)
    assert stopped and ph is not None
    assert ph.run.figures["seat_velocity_mps"] <= prob.scenario.v_seat_max
    assert all(not np.array_equal(ph.table.i, t.i) for t in stopped)
