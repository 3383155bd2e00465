"""Property-based checks of the exact simulator on arbitrary current tables within the bounds.

Any table with |i| <= i_max at increasing times within [-t_pre, T + t_post] either gives a result
or a CamlessError with a message naming the problem file and what to try, and a documented
exit code, never another exception; and on every result each chamber's continuity holds
(model.py, eq. 6), integrated over the whole run:

    int Q_A dt = A (y_end - y_0) + int Q_p dt + int V_A / E_c dp_A
    int Q_B dt = -A (y_end - y_0) - int Q_p dt + int V_B / E_c dp_B

to 1e-3 of the largest term, plus 1e-9 of the swept volume for runs in which nothing
flows (tests/test_simulate.py checks the same for the step command).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camless.errors import CamlessError, InputError
from camless.physics import model
from camless.physics.timing import window_time
from camless.problem.parameters import load_problem
from camless.simulation.current import CurrentTable
from camless.simulation.simulator import MIN_SPAN, Simulator

PROBLEM_FILE = Path(__file__).resolve().parents[1] / "problems" / "intake_4ws2em10.toml"
PROB = load_problem(PROBLEM_FILE)
D, SC = PROB.drive, PROB.scenario
T = window_time(SC.window_deg, SC.rpm)
T0, T1 = -SC.t_pre, T + SC.t_post
I_MAX = D["i_max"]
FLOOR = 1e-9 * D["A"] * D["y_max"]  # m^3: rounding when nothing flows (spool centred at i = 0)


@st.composite
def tables(draw):
    """Random knots: 2 to 8 strictly increasing times in [-t_pre, T + t_post], |i| <= i_max."""
    times = draw(st.lists(st.floats(T0, T1, allow_nan=False), min_size=2, max_size=8, unique=True))
    n = len(times)
    cur = draw(st.lists(st.floats(-I_MAX, I_MAX, allow_nan=False), min_size=n, max_size=n))
    return CurrentTable(np.array(sorted(times)), np.array(cur))


@pytest.fixture(scope="module")
def sim():
    return Simulator(PROB)


def _trap(y, t) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def _balance(r) -> list[tuple[float, tuple[float, ...]]]:
    """(inflow, the terms it must equal) for chambers A and B over the whole run."""
    t, y = r.t, r.column("y")
    pA, pB = r.column("p_A"), r.column("p_B")
    V_A = D["V_A0"] + D["A"] * y
    V_B = D["V_B0"] + D["A"] * (D["y_max"] - y)
    disp = D["A"] * (y[-1] - y[0])
    leak = _trap(r.column("Q_p"), t)
    comp_A = float(np.sum(0.5 * (V_A[1:] + V_A[:-1]) / D["E_c"] * np.diff(pA)))
    comp_B = float(np.sum(0.5 * (V_B[1:] + V_B[:-1]) / D["E_c"] * np.diff(pB)))
    return [
        (_trap(r.column("Q_A"), t), (disp, leak, comp_A)),
        (_trap(r.column("Q_B"), t), (-disp, -leak, comp_B)),
    ]


@settings(
    max_examples=15,
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(table=tables())
def test_any_table_within_bounds_gives_a_result_or_a_clear_error(sim, table):
    try:
        r = sim.run(table, n_out=20000)
    except CamlessError as err:  # an input the drive cannot start from, or an integrator failure
        # one message naming the problem file, with what to try, and the documented code
        assert err.exit_code in (2, 3, 4) and type(err).exit_code == err.exit_code
        assert str(err).startswith(f"{PROB.path}: ") and "\nTry: " in str(err), str(err)
        return
    assert r.t[0] == table.t_start and r.t[-1] == pytest.approx(table.t_end, abs=1e-12)
    assert np.all(np.diff(r.t) > 0) and np.all(np.isfinite(r.states))
    assert np.all(np.abs(r.current) <= I_MAX * (1 + 1e-12))
    y = r.column("y")
    assert y.min() >= -1e-9 and y.max() <= D["y_max"] * (1 + 1e-9)
    for inflow, terms in _balance(r):
        largest = max(abs(inflow), *map(abs, terms))
        assert abs(inflow - sum(terms)) <= 1e-3 * largest + FLOOR, (inflow, terms)


# -- edge cases the property test found (fixed): start above stiction, zero current, tiny span ---
@pytest.mark.parametrize("i0", [0.01, 0.03])
def test_a_table_starting_at_opening_current_lifts_the_valve_at_once(sim, i0):
    s0 = model.hold_state(PROB, i0)
    F_net = D["A"] * (s0[model.IX["p_A"]] - s0[model.IX["p_B"]]) - D["A_z"] * SC.gas(0.0)
    assert F_net > 10 * D["F_t"]  # the premise: far more than stiction holds it on the seat
    table = CurrentTable(np.array([T0, 0.0, 2e-3]), np.array([i0, i0, i0]))
    r = sim.run(table, n_out=200)
    assert r.figures["liftoff_s"] is not None and r.figures["liftoff_s"] < T0 + 1e-4


def test_the_hold_state_at_zero_current_is_physical_or_refused():
    try:
        s0 = model.hold_state(PROB, 0.0)
    except CamlessError as err:  # spool centred: both chambers shut off, no defined state
        assert "holding state" in str(err)
        return
    for name in ("p_A", "p_B"):
        assert D["p_min"] <= s0[model.IX[name]] <= SC.p_0, (name, s0[model.IX[name]])


def test_a_table_shorter_than_the_shortest_run_is_refused_with_its_span(sim):
    """A span below MIN_SPAN is refused as input (exit 2) naming the span and the limit; a span
    just above it runs."""
    table = CurrentTable(np.array([0.0, 1e-13]), np.array([SC.i_hold, SC.i_hold]))
    with pytest.raises(InputError) as exc:
        sim.run(table, n_out=10)
    assert exc.value.exit_code == 2
    assert str(exc.value) == (
        f"{PROB.path}: the simulated span 0 .. 1e-13 s is shorter than "
        f"{MIN_SPAN:g} s\nTry: give a current table that covers the window"
    )
    short = CurrentTable(np.array([0.0, 2 * MIN_SPAN]), np.array([SC.i_hold, SC.i_hold]))
    r = sim.run(short, n_out=10)
    assert r.t[-1] == pytest.approx(2 * MIN_SPAN) and r.figures["liftoff_s"] is None
