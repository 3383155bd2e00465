"""Checks of the exact hybrid simulator: its numeric plumbing, the physics it integrates (chamber
mass balance, free flight against the analytic impact), and the paper's step-command figures."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from camless.errors import SolverError
from camless.physics import model
from camless.physics.model import AUX_NAMES, IX, NX
from camless.physics.timing import window_time
from camless.problem.parameters import GasTrace, load_problem
from camless.simulation import simulator as simulate
from camless.simulation.baseline import step_baseline
from camless.simulation.current import CurrentTable, read_command, step_command
from camless.simulation.simulator import MAX_SEGMENTS, Simulator
from camless.simulation.stepping import LsodaStepper


@pytest.fixture(scope="module")
def step(problem):
    """The tuned step command at the file's operating point (3000 rpm, 6 MPa); several runs."""
    return step_baseline(problem, Simulator(problem))


def _trap(y, t):
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


# -- numeric plumbing ----------------------------------------------------------------------------
def test_buffered_functions_match_casadi_calls(problem, step):
    """The FunctionBuffer path (rhs, column-major Jacobian, event forces) equals ordinary CasADi
    calls of the model, and the Jacobian equals central differences of the rhs."""
    sim = Simulator(problem)
    funcs = simulate._functions(problem.flow_force)
    num = sim._numeric(step.table)
    r = step.sim
    k = int(np.argmin(np.abs(r.t - 2e-3)))  # in flight, spool moving
    t, s = float(r.t[k]), np.append(r.states[k], 1e-6)
    w = [1.0, 1.0, 1.0, 1.0]
    num.set_mode(w)
    i, pc = float(step.table(t)), float(sim.p_cyl(t))
    rhs, aux = model.build("exact", problem.flow_force).f(s[:NX], i, pc, sim._par, w[:2])
    rhs, aux = np.array(rhs).ravel(), np.array(aux).ravel()
    f = num.rhs(t, s)
    np.testing.assert_allclose(f[:NX], rhs, rtol=1e-14, atol=0)
    later = num.rhs_buffer(t + 1e-6, s).copy()  # LSODA's callback: the output buffer itself
    np.testing.assert_array_equal(later, num.rhs(t + 1e-6, s))
    assert not np.array_equal(later, f)  # the inputs of the new time
    assert f[NX] == pytest.approx(math.pi * problem.drive["d_v"] * s[IX["y"]], rel=1e-14)
    F_net, F_sp = num.forces(t, s)
    assert F_net == pytest.approx(aux[AUX_NAMES.index("F_net")], rel=1e-14)
    assert F_sp == pytest.approx(aux[AUX_NAMES.index("F_spool")], rel=1e-14)
    J = num.jac(t, s)
    z = np.concatenate([s, [i, pc], sim._par, w])
    np.testing.assert_allclose(J, np.array(funcs[1](z)), rtol=1e-14, atol=0)
    assert not np.allclose(J, J.T)  # so a row/column mix-up would show
    # central differences, column by column, each with its own step
    scale = np.maximum(np.abs(s), sim._atol * 1e3)
    for c in range(len(s)):
        h = 1e-6 * scale[c]
        sp, sm = s.copy(), s.copy()
        sp[c] += h
        sm[c] -= h
        fd = (num.rhs(t, sp) - num.rhs(t, sm)) / (2 * h)
        np.testing.assert_allclose(
            J[:, c], fd, rtol=1e-4, atol=1e-6 * np.abs(J).max(), err_msg=f"column {c}"
        )


def test_the_lsoda_stepper_takes_scipys_lsoda_steps():
    """LsodaStepper takes the steps of scipy's LSODA solver class (same times and states, to the
    last bit, never past the end), its last step's dense output is scipy's, and the dense output
    of all steps equals scipy's per-step dense output to rounding: on a stiff, oscillating linear
    system that makes LSODA switch methods and orders."""
    from scipy.integrate import LSODA

    A = np.array([[-2e3, 1e3, 0.0], [-50.0, -1.0, 40.0], [0.0, -40.0, -0.5]])

    def fun(t, y):
        return A @ y + np.array([math.sin(300.0 * t), 0.0, 0.0])

    def jac(t, y):
        return A

    y0, t_end, kw = np.array([1.0, 0.5, -0.2]), 0.2, dict(rtol=1e-7, atol=1e-9, max_step=5e-3)
    ref = LSODA(fun, 0.0, y0, t_end, jac=jac, **kw)
    ours = LsodaStepper(fun, jac, 0.0, y0, t_end, kw["rtol"], kw["atol"], kw["max_step"])
    ts, dense, mids = [0.0], [], []
    while ref.status == "running":
        ref.step()
        assert ours.step()
        assert (ours.t, ours.t_old) == (ref.t, ref.t_old)
        np.testing.assert_array_equal(ours.y, ref.y)
        d_ref, mid = ref.dense_output(), 0.5 * (ref.t + ref.t_old)
        np.testing.assert_array_equal(ours.dense()(mid), d_ref(mid))
        ts.append(ref.t)
        dense.append(d_ref)
        mids.append(mid)
    assert ours.finished and ours.t == t_end and len(ts) > 50
    got = ours.solution(np.array(ts))(np.array(mids))
    want = np.column_stack([d(m) for d, m in zip(dense, mids)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_a_restarted_lsoda_stepper_steps_as_a_new_one():
    """restart(t0, y0, t_bound) after a run takes the steps of a new LsodaStepper from (t0, y0)
    to the last bit (times, states, the dense output of its steps only): the simulator restarts
    one stepper per run at every segment."""
    A = np.array([[-2e3, 1e3, 0.0], [-50.0, -1.0, 40.0], [0.0, -40.0, -0.5]])

    def fun(t, y):
        return A @ y + np.array([math.sin(300.0 * t), 0.0, 0.0])

    def jac(t, y):
        return A

    tol = (1e-7, 1e-9, 5e-3)
    ours = LsodaStepper(fun, jac, 0.0, np.array([1.0, 0.5, -0.2]), 0.05, *tol)
    while not ours.finished:
        assert ours.step()
    t0, y0 = 0.07, np.array([-0.3, 0.2, 0.9])
    ours.restart(t0, y0, 0.2)
    new = LsodaStepper(fun, jac, t0, y0, 0.2, *tol)
    ts = [t0]
    while not new.finished:
        assert new.step() and ours.step()
        assert (ours.t, ours.t_old) == (new.t, new.t_old)
        np.testing.assert_array_equal(ours.y, new.y)
        ts.append(new.t)
    assert ours.finished and len(ts) > 20
    mids = 0.5 * (np.array(ts[1:]) + np.array(ts[:-1]))
    got, want = ours.solution(ts), new.solution(ts)
    np.testing.assert_array_equal(got.ends, want.ends)  # no step of the run before the restart
    np.testing.assert_array_equal(got(mids), want(mids))


def test_aux_on_output_grid_matches_pointwise_model(problem, step):
    """The mapped, chunked aux evaluation equals the model at every output point (n > chunk)."""
    r = Simulator(problem).run(step.table, n_out=3 * simulate._CHUNK + 7)
    assert len(r.t) > simulate._CHUNK
    f = model.build("exact", problem.flow_force).f
    par = model.param_vector(problem)
    for k in np.linspace(0, len(r.t) - 1, 40).astype(int):
        _, aux = f(r.states[k], r.current[k], r.p_cyl[k], par, [0.0, 0.0])
        np.testing.assert_allclose(r.aux[k], np.array(aux).ravel(), rtol=1e-13, atol=1e-20)


def test_output_grid_respects_the_plastic_impacts(problem, step):
    """Between the buffer impact and leaving the buffer the output shows the valve at rest at
    y_max, and after seating at rest at 0 (no interpolation across the velocity resets)."""
    r = step.sim
    ev = {e["kind"]: e["t"] for e in r.events}
    on_buffer = (r.t > ev["buffer_impact"]) & (r.t < ev["leave_buffer"])
    seated = r.t > ev["seat_impact"]
    assert on_buffer.sum() > 100 and seated.sum() > 100
    assert np.all(r.column("v")[on_buffer] == 0.0)
    assert np.all(r.column("y")[on_buffer] == problem.drive["y_max"])
    assert np.all(r.column("v")[seated] == 0.0)
    assert np.all(r.column("y")[seated] == 0.0)
    # in flight no jumps between neighbouring output points: |dv/dt| below the largest force
    d = problem.drive
    a_max = (d["A"] * problem.scenario.p_0 + d["F_t"] + d["C"] * 5.0) / d["m"]
    fly = np.flatnonzero((r.t > ev["liftoff"]) & (r.t < ev["buffer_impact"]))
    dvdt = np.diff(r.column("v")[fly]) / np.diff(r.t[fly])
    assert fly.size > 100 and np.max(np.abs(dvdt)) < a_max


# -- physics ---------------------------------------------------------------------------------------
def test_zero_current_centred_spool_equal_pressures_stays_at_rest(problem):
    """(a) Zero current, armature and spool centred, equal chamber pressures: nothing flows and
    nothing moves over 5 ms; the valve stays seated."""
    s0 = np.zeros(NX)
    s0[IX["p_A"]] = s0[IX["p_B"]] = 2e6
    table = CurrentTable(np.array([0.0, 5e-3]), np.array([0.0, 0.0]))
    r = Simulator(problem).run(table, s0=s0, n_out=200)
    assert r.events == []
    assert r.figures["liftoff_s"] is None
    np.testing.assert_array_equal(r.states, np.tile(s0, (len(r.t), 1)))
    for name in ("Q_A", "Q_B", "Q_p"):
        assert np.all(r.column(name) == 0.0), name


@pytest.mark.parametrize("window", ["to_buffer", "whole_run"])
def test_chamber_mass_balance(problem, step, window):
    """(b) Continuity of each chamber (model.py, eq. 6) integrated over the step-command run:
    int Q_A = A (y_end - y_0) + int Q_p + int V_A/E_c dp_A and
    int Q_B = -A (y_end - y_0) - int Q_p + int V_B/E_c dp_B.

    The residual is a roundoff of everything that flowed through the chamber, so it is held to
    1e-5 of the gross volume int |Q| dt (in and out), not to the net terms: over the whole run
    (y back at 0) the net terms are leakage and compressibility, three orders below the gross
    flow. Up to the buffer impact the piston displacement dominates; over the whole run the
    leakage and compressibility terms are well above that tolerance, so they are what balances."""
    d = problem.drive
    r = Simulator(problem).run(step.table, n_out=20000)
    t, y = r.t, r.column("y")
    if window == "to_buffer":
        t_b = next(e["t"] for e in r.events if e["kind"] == "buffer_impact")
        k = int(np.searchsorted(t, t_b)) + 1
    else:
        k = len(t)
    t, y = t[:k], y[:k]
    pA, pB = r.column("p_A")[:k], r.column("p_B")[:k]
    V_A = d["V_A0"] + d["A"] * y
    V_B = d["V_B0"] + d["A"] * (d["y_max"] - y)
    disp = d["A"] * (y[-1] - y[0])
    leak = _trap(r.column("Q_p")[:k], t)
    comp_A = float(np.sum(0.5 * (V_A[1:] + V_A[:-1]) / d["E_c"] * np.diff(pA)))
    comp_B = float(np.sum(0.5 * (V_B[1:] + V_B[:-1]) / d["E_c"] * np.diff(pB)))
    in_A = _trap(r.column("Q_A")[:k], t)
    in_B = _trap(r.column("Q_B")[:k], t)
    gross = max(_trap(np.abs(r.column(q)[:k]), t) for q in ("Q_A", "Q_B"))
    tol = 1e-5 * gross
    for inflow, rhs_terms in ((in_A, (disp, leak, comp_A)), (in_B, (-disp, -leak, comp_B))):
        assert abs(inflow - sum(rhs_terms)) <= tol, (inflow, rhs_terms, tol)
    if window == "to_buffer":
        # the displacement term dominates
        assert abs(disp) > 0.9 * max(abs(leak), abs(comp_A), abs(in_A))
    else:
        assert y[-1] == 0.0, "the run ends seated"
        assert abs(leak) > 10 * tol and abs(comp_A) > 10 * tol and abs(comp_B) > 10 * tol


def _free_flight_problem(problem, p_A, p_B, p_hold):
    """No friction (F_t = C = 0), huge chambers (pressures fixed), spool centred at zero current.

    The valve-head area A_z stays only to hold the valve shut until t = 0: the gas pressure drops
    from p_hold to 0 within 1e-4 crank degrees (6 ns at 3000 rpm), so the opening force
    A (p_A - p_B) - A_z p_cyl rises through zero there (the simulator lifts off on that crossing)
    and is the constant F = A (p_A - p_B) afterwards.
    """
    drive = dict(problem.drive, F_t=0.0, C=0.0, V_A0=100.0, V_B0=100.0)
    gas = GasTrace((0.0, 1e-4), (p_hold, 0.0))
    return replace(problem, drive=drive, scenario=replace(problem.scenario, gas=gas))


@pytest.mark.parametrize("dp", [0.5e6, 2e6])
def test_free_flight_hits_the_buffer_with_the_analytic_velocity(problem, dp):
    """(c) Constant force F = A dp on the mass m from rest: the buffer impact comes at
    t = sqrt(2 m y_max / F) after lift-off with v = sqrt(2 F y_max / m)."""
    p_B = 1e6
    p_A = p_B + dp
    F = problem.drive["A"] * dp
    pr = _free_flight_problem(problem, p_A, p_B, p_hold=2 * F / problem.drive["A_z"])
    d = pr.drive
    s0 = np.zeros(NX)
    s0[IX["p_A"]], s0[IX["p_B"]] = p_A, p_B
    table = CurrentTable(np.array([-1e-3, 20e-3]), np.array([0.0, 0.0]))
    r = Simulator(pr).run(table, s0=s0, n_out=500)
    kinds = [e["kind"] for e in r.events]
    assert kinds[:2] == ["liftoff", "buffer_impact"], kinds
    lo, buf = r.events[0], r.events[1]
    assert abs(lo["t"]) < 1e-8
    v_exact = math.sqrt(2 * F * d["y_max"] / d["m"])
    t_exact = math.sqrt(2 * d["m"] * d["y_max"] / F)
    assert buf["v"] == pytest.approx(v_exact, rel=1e-3)
    assert buf["t"] - lo["t"] == pytest.approx(t_exact, rel=1e-3)
    # the premise: the chambers did not change and the spool never moved
    assert np.ptp(r.column("p_A")) < 1e-4 * dp and np.ptp(r.column("p_B")) < 1e-4 * dp
    assert np.all(r.column("x") == 0.0)
    # and the buffer holds the valve afterwards (the force keeps pushing it open)
    assert r.figures["buffer_hits"] == 1 and r.states[-1, IX["y"]] == d["y_max"]


def test_step_command_reproduces_the_paper(problem, step):
    """(d) Step command at 3000 rpm and 6 MPa: lift-off at the window start and seating at its
    end (within 1 us), about +25 % time-area over the cam, hard landings, no cavitation."""
    sc = problem.scenario
    assert (sc.rpm, sc.p_0) == (3000.0, 6e6)
    f = step.sim.figures
    T = window_time(sc.window_deg, sc.rpm)
    assert abs(f["liftoff_s"]) < 1e-6
    assert abs(f["seating_s"] - T) < 1e-6
    assert 1.15 < f["ta_ratio"] < 1.35
    assert f["buffer_velocity_mps"] > 1.0
    assert f["seat_velocity_mps"] > 1.0
    assert not f["cavitation"]
    assert f["min_pressure_Pa"] > problem.drive["p_min"]
    assert [e["kind"] for e in step.sim.events] == [
        "liftoff",
        "buffer_impact",
        "leave_buffer",
        "seat_impact",
    ]


def test_step_command_tuning_simulates_each_table_once(problem, step):
    """The root finding on the switching times runs no table twice (its bracket checks and
    brentq's first calls evaluate the same ends; the final run of the tuned table asks for the
    full output grid), and ends at the fixture's switching times."""
    sim = Simulator(problem)
    seen, run = [], sim.run

    def counting(table, **kw):
        seen.append((tuple(table.t), tuple(table.i), tuple(sorted(kw.items()))))
        return run(table, **kw)

    sim.run = counting
    again = step_baseline(problem, sim)
    assert len(seen) == len(set(seen)) > 5
    assert (again.t_on, again.t_off) == (step.t_on, step.t_off)


def test_integrators_agree_on_the_step_command(problem, step):
    """LSODA (default), Radau and BDF give the same figures to 1e-5 (times: of the window)."""
    T = step.sim.figures["window_s"]
    ref = step.sim.figures
    for method in ("Radau", "BDF"):
        f = Simulator(problem, method=method).run(step.table, n_out=100).figures
        for key in ("ta_m2s", "buffer_velocity_mps", "seat_velocity_mps"):
            assert f[key] == pytest.approx(ref[key], rel=1e-5), (method, key)
        for key in ("liftoff_s", "seating_s"):
            assert abs(f[key] - ref[key]) < 1e-5 * T, (method, key)


def test_stops_are_the_bends_of_the_inputs(problem, step):
    """No step crosses a knot where the current table or the gas trace bends; knots on a
    straight stretch (a table resampled on a fine grid) are no stops, and a resampled table
    gives the original's run (to the roundoff of the interpolated current)."""
    sim = Simulator(problem)
    t0, t1 = step.table.t_start, step.table.t_end
    gas = sim.stops(CurrentTable(np.array([t0, t1]), np.array([0.0, 0.0])))
    tab = CurrentTable(np.array([t0, 0.0, 30e-6, 31e-6, t1]), np.array([0.0, 0.0, 0.01, 0.0, 0.0]))
    assert {0.0, 30e-6, 31e-6} <= set(sim.stops(tab)) <= {0.0, 30e-6, 31e-6} | set(gas)
    fine = np.union1d(step.table.t, np.arange(t0, t1, 10e-6))
    resampled = CurrentTable(fine, step.table(fine))
    assert np.array_equal(sim.stops(resampled), sim.stops(step.table))
    a, b = sim.run(step.table, n_out=200), sim.run(resampled, n_out=200)
    assert [e["kind"] for e in a.events] == [e["kind"] for e in b.events]
    assert max(abs(e["t"] - f["t"]) for e, f in zip(a.events, b.events)) < 1e-8
    for key in ("ta_m2s", "seat_velocity_mps", "peak_current_A"):
        assert b.figures[key] == pytest.approx(a.figures[key], rel=1e-6), key


def test_no_step_crosses_a_stop(problem, step):
    """The integrator's steps end at every stop inside the run (the dense output's segment
    ends hold each of them)."""
    sim = Simulator(problem)
    stops = sim.stops(step.table)
    run = sim._start(step.table, None, step.table.t_end, None)
    sim._integrate(run, step.table, step.table.t_end, False)
    ends = np.concatenate([ts for ts, _, _ in run.segs])
    inside = stops[(stops > step.table.t_start) & (stops < step.table.t_end)]
    assert inside.size >= 4
    assert all(np.min(np.abs(ends - t)) <= 1e-12 for t in inside)


# -- checkpoints (the landing re-timing's prefix) -----------------------------------------------
def _phased(table, a, delta):
    """``table`` with everything after the knot ``a`` [s] delayed by ``delta`` [s] over 0.3 ms."""
    from camless.optimisation import landing

    return landing.phase(table, (a, a + 0.3e-3), delta)


def test_a_continued_checkpoint_equals_the_full_run(problem, step):
    """A run continued from a checkpoint at a knot mid-stroke gives the full run's figures and
    trajectory (the integrator restarts at the knot: agreement to its tolerance); a second
    continuation re-uses the stored head of the output grid and equals the first exactly."""
    sim = Simulator(problem)
    table = step.table.resampled(10e-6)
    T = step.sim.figures["window_s"]
    leave = next(e["t"] for e in step.sim.events if e["kind"] == "leave_buffer")
    a = float(table.t[np.searchsorted(table.t, leave + 0.5e-3)])  # closing stroke under way
    cp = sim.checkpoint(table, a)
    assert cp.t == a and cp.events[0]["kind"] == "liftoff" and cp.mode.valve == "down"
    for delta in (0.0, 5e-6):
        tab = _phased(table, a, delta)
        full, cont = sim.run(tab), sim.run(tab, resume=cp)
        again = sim.run(tab, resume=cp)
        for key in ("ta_m2s", "seat_velocity_mps", "buffer_velocity_mps", "max_lift_m"):
            assert cont.figures[key] == pytest.approx(full.figures[key], rel=1e-5), (delta, key)
        for key in ("liftoff_s", "seating_s"):
            assert abs(cont.figures[key] - full.figures[key]) < 1e-6 * T, (delta, key)
        assert [e["kind"] for e in cont.events] == [e["kind"] for e in full.events]
        y_full = np.interp(cont.t, full.t, full.states[:, IX["y"]])
        assert np.max(np.abs(cont.states[:, IX["y"]] - y_full)) < 1e-3 * problem.drive["y_max"]
        assert np.array_equal(again.t, cont.t) and np.array_equal(again.states, cont.states)
    # the checkpoint itself is left as it was: its events are the prefix's alone
    assert all(e["t"] <= a for e in cp.events)
    assert 0.6 < sim.run(_phased(table, a, 0.0), resume=cp).figures["seating_s"] / T < 1.2


def test_a_checkpoint_refuses_a_table_that_differs_before_it(problem, step):
    """Continuing a checkpoint with a table that differs before the checkpoint time, or taking
    one between knots, is a ValueError (a wrong prefix would pass silently otherwise)."""
    sim = Simulator(problem)
    table = step.table.resampled(10e-6)
    a = float(table.t[np.searchsorted(table.t, step.t_off + 1e-3)])
    cp = sim.checkpoint(table, a)
    early = float(table.t[np.searchsorted(table.t, step.t_off)])
    with pytest.raises(ValueError, match="differs"):
        sim.run(_phased(table, early, 5e-6), resume=cp)
    with pytest.raises(ValueError, match="no inner knot"):
        sim.checkpoint(table, a + 3e-6)


def test_chattering_friction_stops_with_a_message():
    """A spool stiction force far below its other forces (F_ts = 1e-12 N in the fuzz script's
    base problem and table) makes the spool switch between stuck and sliding without end: the
    run stops after MAX_SEGMENTS switches with a SolverError (exit 4) that names the friction
    forces, instead of running for minutes."""
    base = Path(__file__).parent / "bad_inputs"
    prob = load_problem(base / "valid.toml")
    pr = replace(prob, drive=dict(prob.drive, F_ts=1e-12))
    table = read_command(base / "valid.csv", pr)
    with pytest.raises(SolverError, match=f"more than {MAX_SEGMENTS} switches") as err:
        Simulator(pr).run(table)
    assert err.value.exit_code == 4 and "F_ts" in str(err.value)


def test_valve_leaves_the_buffer_at_once_under_a_closing_force(problem):
    """A step command reversed 4.4 ms after lift-off: the closing force exceeds the stiction
    F_t by the time the valve hits the buffer, so it leaves the buffer at the impact (it is
    not held there until the force happens to cross -F_t again)."""
    d, sc = problem.drive, problem.scenario
    table = step_command(d["i_max"], sc.i_hold, d["di_dt_max"], -0.8e-3, 4.4e-3, -2e-3, 16e-3)
    res = Simulator(problem).run(table)
    kinds = [e["kind"] for e in res.events]
    k = kinds.index("buffer_impact")
    assert kinds[k + 1] == "leave_buffer"
    assert res.events[k + 1]["t"] == res.events[k]["t"]


def test_a_flight_of_no_length_holds_the_valve_where_it_is(problem):
    """A valve that left rest (a lift-off at a seat impact, a stop with the force just past the
    stiction) and whose velocity passes zero at that same instant is held: seated at the seat,
    stuck mid-stroke. In a flight mode the same event would come back at that instant without
    end (runs stopped so, docs/simulator.md). A stop at a later instant keeps the friction
    rule."""
    d, sc = problem.drive, problem.scenario
    table = step_command(d["i_max"], sc.i_hold, d["di_dt_max"], -0.8e-3, 4.4e-3, -2e-3, 16e-3)
    sim = Simulator(problem)
    res = sim.run(table)
    num = sim._numeric(table)
    t = float(res.t[-1])
    for y, before, held in ((0.0, "liftoff", "seat"), (7.8e-5, "valve_stop", "stuck")):
        s = np.append(res.states[-1], 0.0)  # and the time-area integral
        s[IX["y"]], s[IX["v"]] = y, 0.0
        while num.forces(t, s)[0] <= d["F_t"] + 0.5:  # an opening force past the stiction
            s[IX["p_A"]] += 1e4
        mode, events = simulate._Mode(spool=1, valve="up"), [dict(kind=before, t=t)]
        assert not sim._switch(mode, "valve_zero", t, s, num, events, d["y_max"])
        assert mode.valve == held and s[IX["y"]] == y
        # it never left: a lift-off is taken back (the contact the controller's reference
        # reads from the events stays seated), a stop before it stays the one stop
        assert [e["kind"] for e in events] == ([] if before == "liftoff" else ["valve_stop"])
        later = simulate._Mode(spool=1, valve="up")
        sim._switch(later, "valve_zero", t, s, num, [dict(kind=before, t=t - 1e-6)], d["y_max"])
        assert later.valve == "up"  # the friction rule: the force is past the stiction
