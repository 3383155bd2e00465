"""The position feedback around an optimum (camless.control, docs/control.md): the [sensor] and
[controller] tables, the sampled-input hook of the simulator, the linearisation, the nominal
closed loop and a perturbed drive. The tests share the session's 3000 rpm optimum."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from camless.cli import app
from camless.control import design as cdesign
from camless.control import loop
from camless.errors import InputError
from camless.io.controller import DCM, closed_loop_block, controller_files, read_controller
from camless.io.results import current_csv
from camless.physics import model
from camless.physics.model import IX, NX
from camless.problem.parameters import problem_from_dict
from camless.simulation.current import CurrentTable
from camless.simulation.simulator import Sampled, Simulator


@pytest.fixture(scope="session")
def controller_3000(optimum_3000):
    """The design of the shared 3000 rpm optimum on its problem's [sensor] and [controller]."""
    return cdesign.design(optimum_3000)


def _noise_free(des):
    sen = dataclasses.replace(des.sensor, noise=0.0, resolution=0.0)
    return dataclasses.replace(des, sensor=sen)


# -- [sensor] and [controller] ----------------------------------------------------------------
def test_feedback_tables_defaults_and_values(problem_data):
    data = dict(problem_data)
    data.pop("sensor", None)
    data.pop("controller", None)
    p = problem_from_dict(data, "x.toml")
    assert p.sensor.rate == 20e3 and p.sensor.noise == pytest.approx(1e-6)
    assert p.controller.current_limit == p.drive["i_max"]
    assert p.controller.slew == p.drive["di_dt_max"]
    data["sensor"] = {"rate": "40 kHz", "delay": "0 us", "noise": "2 um"}
    data["controller"] = {"rate": "20 kHz", "current_limit": "20 mA", "weight_lift": 5}
    p = problem_from_dict(data, "x.toml")
    assert p.sensor.rate == 40e3 and p.sensor.delay == 0.0 and p.sensor.noise == pytest.approx(2e-6)
    assert p.controller.current_limit == pytest.approx(0.02) and p.controller.weight_lift == 5


@pytest.mark.parametrize(
    "table, entry, words",
    [
        ("sensor", {"rate": "30 kHz"}, "no whole multiple"),
        ("sensor", {"delay": "30 us"}, "no whole number of controller periods"),
        ("sensor", {"noise": "-1 um"}, "must be positive"),
        ("sensor", {"noize": "1 um"}, "unknown key"),
        ("controller", {"rate": "10 Hz"}, "outside"),
        ("controller", {"current_limit": "40 mA"}, "exceeds the drive's i_max"),
        ("controller", {"slew": "2 m"}, "has dimension"),
        ("controller", {"deadband": -1}, "must be non-negative"),
        ("controller", {"pressure_rms": "10 kPa"}, "deadband is 0"),
        ("controller", {"deadband": 6, "pressure_rms": "-1 kPa"}, "must be non-negative"),
    ],
)
def test_feedback_tables_refused(problem_data, table, entry, words):
    data = dict(problem_data)
    data[table] = dict(data.get(table, {}), **entry)
    with pytest.raises(InputError, match=words):
        problem_from_dict(data, "x.toml")


# -- the simulator's sampled input ------------------------------------------------------------
def test_zero_correction_runs_the_table(optimum_3000):
    """A sampled run whose policy returns 0 is the open-loop run (to the integrator's
    tolerance), and the policy sees every instant once, with the run's states."""
    prob, table = optimum_3000.prob, optimum_3000.table
    seen = []
    res = Simulator(prob).run(table, sampled=Sampled(50e-6, lambda t, s: seen.append(t) or 0.0))
    ref = optimum_3000.validation.sim.figures
    assert np.allclose(np.diff(seen), 50e-6)
    assert res.figures["ta_ratio"] == pytest.approx(ref["ta_ratio"], rel=1e-5)
    assert res.figures["seat_velocity_mps"] == pytest.approx(ref["seat_velocity_mps"], rel=1e-3)
    assert np.allclose(res.current, table(res.t))


def test_sampled_correction_reaches_the_drive(optimum_3000):
    """A constant correction from the first instant on: the current is the table plus it
    (after the first ramp), and the run differs from the open-loop one."""
    prob, table = optimum_3000.prob, optimum_3000.table
    res = Simulator(prob).run(table, sampled=Sampled(50e-6, lambda t, s: -1e-3))
    late = res.t > table.t_start + 50e-6
    assert np.allclose(res.current[late], table(res.t[late]) - 1e-3)
    ref = optimum_3000.validation.sim.figures
    assert abs(res.figures["seating_s"] - ref["seating_s"]) > 1e-6


def test_a_policy_error_passes_through_the_run(optimum_3000):
    """A policy's own exception, raised mid-run (a ValueError subclass, as numpy's
    LinAlgError is), reaches the caller as it was raised, not as an event the simulator could
    not locate."""
    prob, table = optimum_3000.prob, optimum_3000.table
    t_raise = table.t_start + 1e-3

    def policy(t, s):
        if t >= t_raise:
            raise np.linalg.LinAlgError("singular matrix in the policy")
        return 0.0

    with pytest.raises(np.linalg.LinAlgError, match="singular matrix in the policy"):
        Simulator(prob).run(table, sampled=Sampled(50e-6, policy))


# -- design -----------------------------------------------------------------------------------
def test_linearisation_matches_finite_differences(optimum_3000, controller_3000):
    """A, B of the design's linearisation against central differences of the smooth model
    at points along the reference (flight and contact)."""
    des, prob = controller_3000, optimum_3000.prob
    widths = cdesign.smoothing_widths(prob, int(optimum_3000.result.smoothing["level"]))
    f = model.build("smooth", prob.flow_force).f
    par = model.param_vector(prob)
    picks = np.linspace(0, len(des.ref.t) - 1, 9).astype(int)
    pc = Simulator(prob).p_cyl(des.ref.t[picks])
    A, B = cdesign.linearise(prob, widths, des.ref.states[picks], des.ref.current[picks], pc)
    for n, k in enumerate(picks):
        s, i = des.ref.states[k], des.ref.current[k]

        def rhs(ss, ii, p_cyl=pc[n]):
            return np.array(f(ss, ii, p_cyl, par, widths)[0]).ravel()

        h = 1e-6 * des.scale
        fd = np.column_stack(
            [
                (rhs(s + h[j] * e, i) - rhs(s - h[j] * e, i)) / (2 * h[j])
                for j, e in enumerate(np.eye(NX))
            ]
        )
        hi = 1e-6 * prob.drive["i_max"]
        fdb = (rhs(s, i + hi) - rhs(s, i - hi)) / (2 * hi)
        col = np.maximum(np.abs(fd).max(axis=0), 1e-12)
        assert np.all(np.abs(A[n] - fd) <= 1e-4 * col + 1e-9), k
        assert np.allclose(B[n], fdb, rtol=1e-5, atol=1e-6 * np.abs(fdb).max())


def test_design_holds_the_valve_rows_in_contact(controller_3000):
    """Where the reference valve is on the seat, the lift and velocity do not move in the
    discrete model and the current does not reach them."""
    des = controller_3000
    c = des.ref.contact
    held = np.flatnonzero((c[:-1] == cdesign.SEAT) & (c[1:] == cdesign.SEAT))
    assert held.size
    for k in held[[0, -1]]:
        for G in (des.G1[k], des.G2[k]):
            assert abs(G[IX["y"]]) < 1e-9 and abs(G[IX["v"]]) < 1e-9
        assert des.Phi[k][IX["y"]] == pytest.approx(np.eye(NX)[IX["y"]], abs=1e-9)


# -- closed loop ------------------------------------------------------------------------------
def test_nominal_noise_free_closed_loop_is_the_optimum(optimum_3000, controller_3000):
    """No noise, the nominal drive: the feedback is zero and the run is the open-loop
    optimum's (time-area, lift-off, seating, impacts)."""
    cl = loop.simulate(_noise_free(controller_3000), seed=None)
    assert cl.feedback_peak() == 0.0
    ref = optimum_3000.validation.sim.figures
    f = cl.figures
    assert f["ta_ratio"] == pytest.approx(ref["ta_ratio"], rel=1e-5)
    for k in ("liftoff_s", "seating_s"):
        assert f[k] == pytest.approx(ref[k], abs=1e-6)
    for k in ("seat_velocity_mps", "buffer_velocity_mps"):
        assert f[k] == pytest.approx(ref[k], rel=0.01)


@pytest.fixture(scope="session")
def deadband_3000(optimum_3000):
    """The shared optimum's design with a deadband of 6 noise standard deviations."""
    prob = optimum_3000.prob
    ctl = dataclasses.replace(prob.controller, deadband=6.0)
    return cdesign.design(optimum_3000, dataclasses.replace(prob, controller=ctl))


def test_deadband_spread_is_the_noise_only_estimates(controller_3000):
    """noise_spread against a Monte Carlo of the observer driven by reading noise alone: the
    covariance of the regulator's gradient at instants over the run, within the sampling
    error of 4000 runs."""
    des = controller_3000
    spread = cdesign.noise_spread(des.Phi, des.L, des.M, des.sensor, des.scale, des.delay)
    rng = np.random.default_rng(0)
    no, d = NX + des.delay, des.delay
    sigma = np.sqrt(des.sensor.noise**2 + des.sensor.resolution**2 / 12) / des.scale[IX["y"]]
    xi = np.zeros((4000, no))
    F = np.zeros((no, no))
    picks = np.linspace(len(des.Phi) // 10, len(des.Phi) - 1, 6).astype(int)
    for k in range(len(des.Phi)):
        h = xi[:, cdesign.reading_row(d)]
        xi += np.outer(sigma * rng.standard_normal(len(xi)) - h, des.L[k])
        if k in picks:
            g = xi[:, :NX] @ des.M[k][:, :NX].T
            emp = np.cov(g.T)
            np.testing.assert_allclose(np.diag(emp), np.diag(spread[k]), rtol=0.1)
        cdesign._observer_matrix(F, des.Phi[k], d)
        xi = xi @ F.T


def test_a_copy_with_another_sensor_or_controller_derives_its_own_spread(deadband_3000):
    """dataclasses.replace of a design with a noisier sensor gives the spread of that sensor,
    and one without the deadband none (the derived tables are not copied)."""
    des = deadband_3000
    loud = dataclasses.replace(des.sensor, noise=3.0 * des.sensor.noise)
    copy = dataclasses.replace(des, sensor=loud)
    expected = cdesign.noise_spread(des.Phi, des.L, des.M, loud, des.scale, des.delay)
    np.testing.assert_allclose(copy.noise, expected, rtol=1e-12)
    assert np.trace(copy.noise[len(des.Phi) // 2]) > 2.0 * np.trace(des.noise[len(des.Phi) // 2])
    off = dataclasses.replace(des.controller, deadband=0.0)
    assert dataclasses.replace(des, controller=off).noise is None


def test_deadband_keeps_the_nominal_drive_open_loop(optimum_3000, controller_3000, deadband_3000):
    """The nominal drive with the sensor's noise: without a deadband the feedback acts on the
    noise (and moves the landings); with 6 standard deviations it stays zero and the run is
    the open-loop optimum's."""
    assert loop.simulate(controller_3000, seed=1).feedback_peak() > 1e-4
    cl = loop.simulate(deadband_3000, seed=1)
    assert cl.feedback_peak() == 0.0
    ref = optimum_3000.validation.sim.figures
    for k in ("ta_ratio", "seat_velocity_mps", "buffer_velocity_mps"):
        assert cl.figures[k] == pytest.approx(ref[k], rel=1e-3)


@pytest.mark.parametrize("deadband", [False, True])
def test_perturbed_drive_lands_softly_in_closed_loop(
    optimum_3000, controller_3000, deadband_3000, deadband
):
    """Supply pressure 3 % low: the open-loop table lands harder than the seat limit, the
    controller (sensor noise seeded) lands it within the limits, with its deadband too (the
    deviation stands far out of the noise)."""
    prob, table = optimum_3000.prob, optimum_3000.table
    controller_3000 = deadband_3000 if deadband else controller_3000
    weak = prob.with_operating_point(p_0=0.97 * prob.scenario.p_0)
    v_max = prob.scenario.v_seat_max
    open_loop = Simulator(weak).run(table).figures
    assert open_loop["seat_velocity_mps"] > v_max
    closed = loop.simulate(controller_3000, weak, seed=1).figures
    assert closed["seat_velocity_mps"] <= v_max
    assert closed["buffer_velocity_mps"] <= prob.scenario.v_buffer_max


def test_runner_seeds_the_noise_from_the_sample(optimum_3000, controller_3000):
    """The Monte Carlo's runner: the same inputs draw the same sensor noise (the same run),
    other inputs other noise."""
    prob, table = optimum_3000.prob, optimum_3000.table
    run = loop.Runner(controller_3000, seed=3)
    a = run(prob, table, {"E_c": 1.4e9, "amp_gain": 0.0})
    b = run(prob, table, {"E_c": 1.4e9, "amp_gain": 0.0})
    c = run(prob, table, {"E_c": 1.4e9 * (1 + 1e-12), "amp_gain": 0.0})
    assert np.array_equal(a.current, b.current)
    assert not np.array_equal(a.current[: len(c.current)], c.current[: len(a.current)])
    # one noise sequence for every drive (the tolerance search): the same run for both inputs
    fixed = loop.Runner(controller_3000, seed=3, noise_per_drive=False)
    d = fixed(prob, table, {"E_c": 1.4e9, "amp_gain": 0.0})
    e = fixed(prob, table, {"E_c": 1.4e9 * (1 + 1e-12), "amp_gain": 0.0})
    assert np.allclose(d.current[:100], e.current[:100], rtol=0, atol=1e-9)
    assert not np.array_equal(d.current[:100], a.current[:100])


# -- the closed-loop folder -------------------------------------------------------------------
def _folder(tmp_path, des, prob):
    folder = tmp_path / "cl"
    folder.mkdir()
    for name, text in controller_files(des, prob.name).items():
        (folder / name).write_text(text)
    (folder / "current.csv").write_text(current_csv(des.table, prob.scenario.rpm))
    block = closed_loop_block(des, {}, None)
    (folder / "summary.json").write_text(json.dumps({"closed_loop": block}))
    return folder


def test_controller_tables_round_trip(tmp_path, optimum_3000, controller_3000):
    """reference.csv, gains.csv, model.csv and summary.json read back to the same design, and
    it runs the same closed loop."""
    des, prob = controller_3000, optimum_3000.prob
    back = read_controller(_folder(tmp_path, des, prob), prob)
    for name in ("Phi", "G1", "G2", "Gd", "K", "H", "M", "L", "scale", "ff"):
        np.testing.assert_allclose(getattr(back, name), getattr(des, name), rtol=1e-12, atol=0)
    assert back.noise is None  # no deadband
    for name in ("t", "states", "current", "contact"):
        assert np.array_equal(getattr(back.ref, name), getattr(des.ref, name))
    assert (back.sensor, back.controller, back.delay) == (des.sensor, des.controller, des.delay)
    a = loop.simulate(des, seed=2).run.figures
    b = loop.simulate(back, seed=2).run.figures
    assert a["seat_velocity_mps"] == pytest.approx(b["seat_velocity_mps"], rel=1e-9)


@pytest.fixture(scope="session")
def pressure_deadband_3000(optimum_3000):
    """The shared optimum's design with a deadband of 6 standard deviations of the noise and
    of a supply-pressure offset of 0.1 % of p_0 rms; its sensor unquantised (the loop's
    readings of a seedless run are then the drive's lift itself)."""
    prob = optimum_3000.prob
    ctl = dataclasses.replace(
        prob.controller, deadband=6.0, pressure_rms=cdesign.PRESSURE_STEP * prob.scenario.p_0
    )
    sen = dataclasses.replace(prob.sensor, resolution=0.0)
    return cdesign.design(optimum_3000, dataclasses.replace(prob, controller=ctl, sensor=sen))


@pytest.mark.parametrize("side", [0, 1])
def test_the_pressure_spread_is_the_loops_estimate_at_one_rms(
    optimum_3000, pressure_deadband_3000, monkeypatch, side
):
    """The drive at p_0 (1 +- PRESSURE_STEP), one pressure_rms off, read without noise: the
    loop's own observer gives the regulator gradients g_k whose outer products are
    pressure_spread of that side's lift sensitivity, and within the deadband the run is the
    table's open loop there."""
    des, prob = pressure_deadband_3000, optimum_3000.prob
    seen = {}
    kept = loop.Feedback._kept

    def record(self, j, g):
        seen.setdefault(j, g.copy())
        return kept(self, j, g)

    monkeypatch.setattr(loop.Feedback, "_kept", record)
    sign = (1, -1)[side]
    drive = prob.with_operating_point(p_0=prob.scenario.p_0 * (1 + sign * cdesign.PRESSURE_STEP))
    cl = loop.simulate(des, drive, seed=None)
    dy = des.ref.lift_dp[:, [side]] * des.controller.pressure_rms / des.scale[IX["y"]]
    part = cdesign.pressure_spread(des.Phi, des.L, des.M, dy, des.delay)
    flown = [j for j in seen if des.ref.contact[j] == cdesign.FLIGHT]
    assert len(flown) > 50
    got = np.array([np.outer(seen[j], seen[j]) for j in flown])
    scale = np.abs(part[flown]).max()
    np.testing.assert_allclose(got, part[flown], rtol=0, atol=1e-3 * scale)
    assert cl.feedback_peak() == 0.0
    open_loop = Simulator(drive).run(des.table).figures
    assert cl.figures["seat_velocity_mps"] == pytest.approx(
        open_loop["seat_velocity_mps"], rel=1e-3
    )


def test_the_deadband_ignores_a_pressure_offset_within_its_spread_and_not_beyond(
    optimum_3000, deadband_3000, pressure_deadband_3000
):
    """The drive at p_0 - 0.2 % (2 pressure_rms), the sensor's noise seeded: the noise's
    deadband alone lets the feedback act on the offset; with pressure_rms it stays zero. At
    p_0 - 3 % (30 rms) the feedback acts again and lands the drive softer than the table."""
    prob = optimum_3000.prob
    near = prob.with_operating_point(p_0=prob.scenario.p_0 * 0.998)
    assert loop.simulate(deadband_3000, near, seed=1).feedback_peak() > 1e-3
    assert loop.simulate(pressure_deadband_3000, near, seed=1).feedback_peak() == 0.0
    weak = prob.with_operating_point(p_0=prob.scenario.p_0 * 0.97)
    cl = loop.simulate(pressure_deadband_3000, weak, seed=1)
    assert cl.feedback_peak() > 1e-2
    open_loop = Simulator(weak).run(optimum_3000.table).figures["seat_velocity_mps"]
    assert cl.figures["seat_velocity_mps"] < open_loop - 0.01


def test_a_pressure_deadband_reads_back_and_without_its_sensitivity_is_refused(
    tmp_path, optimum_3000, pressure_deadband_3000
):
    """The lift's sensitivity to p_0 goes into reference.csv and reads back with the same
    spread; a folder whose reference.csv lacks it is refused."""
    des, prob = pressure_deadband_3000, optimum_3000.prob
    folder = _folder(tmp_path, des, prob)
    back = read_controller(folder, prob)
    np.testing.assert_allclose(back.ref.lift_dp, des.ref.lift_dp, rtol=1e-9, atol=0)
    np.testing.assert_allclose(back.noise, des.noise, rtol=1e-9, atol=0)
    ref = folder / "reference.csv"
    rows = [line.rsplit(",", 1)[0] for line in ref.read_text().splitlines()]
    rows = [line.rsplit(",", 1)[0] for line in rows]
    ref.write_text("\n".join(rows) + "\n")
    with pytest.raises(InputError, match="dlift_dp0_up_m_per_Pa"):
        read_controller(folder, prob)


def test_a_deadband_reads_back_with_its_spread(tmp_path, optimum_3000, deadband_3000):
    back = read_controller(_folder(tmp_path, deadband_3000, optimum_3000.prob), optimum_3000.prob)
    assert back.controller.deadband == 6.0
    np.testing.assert_allclose(back.noise, deadband_3000.noise, rtol=1e-9, atol=0)


def _dcm_maps(tmp_path, des) -> dict:
    """The KENNFELDs of a design's controller.dcm as dcmReader reads them, by name."""
    dcm_reader = pytest.importorskip("dcmReader.dcm_reader")
    p = tmp_path / "c.dcm"
    p.write_text(controller_files(des, "intake")[DCM])
    rd = dcm_reader.DcmReader()
    rd.read(str(p))
    return {m.name: m for m in rd.get_characteristic_maps()}


def test_controller_dcm_reads_back(tmp_path, controller_3000):
    des = controller_3000
    maps = _dcm_maps(tmp_path, des)
    kf = maps["intake_K_current"]
    t_us = sorted(kf.values)
    np.testing.assert_allclose(t_us, des.ref.t[: len(des.K)] * 1e6, rtol=1e-9)
    got = np.array([[kf.values[t][j] for j in range(NX + 1)] for t in t_us])
    np.testing.assert_allclose(got, des.K[:, 0, :], rtol=1e-9, atol=1e-12 * np.abs(des.K).max())
    assert set(maps) == {f"intake_{n}" for n in ("reference", "K_current", "K_clock", "L")}


def test_the_lift_sensitivity_reads_back_from_the_dcm(tmp_path, pressure_deadband_3000):
    des = pressure_deadband_3000
    kf = _dcm_maps(tmp_path, des)["intake_dlift_dp0"]
    t_us = sorted(kf.values)
    got = np.array([[kf.values[t][j] for j in range(2)] for t in t_us])
    np.testing.assert_allclose(got, des.ref.lift_dp, rtol=1e-9, atol=1e-9 * np.abs(got).max())


@pytest.mark.parametrize(
    "damage", ["missing gains", "short reference", "other current", "no block"]
)
def test_bad_closed_loop_folder_exits_2(
    tmp_path, problem_file, optimum_3000, controller_3000, damage
):
    """A closed-loop folder with a missing table, tables of different lengths, a current.csv
    of another design or no closed_loop entry: `camless simulate --command` refuses it, exit 2."""
    folder = _folder(tmp_path, controller_3000, optimum_3000.prob)
    if damage == "missing gains":
        (folder / "gains.csv").unlink()
    elif damage == "short reference":
        lines = (folder / "reference.csv").read_text().splitlines(keepends=True)
        (folder / "reference.csv").write_text("".join(lines[:-3]))
    elif damage == "other current":
        table = controller_3000.table
        other = CurrentTable(table.t, table.i * 0.99)
        (folder / "current.csv").write_text(current_csv(other, 3000.0))
    else:
        (folder / "summary.json").write_text("{}")
    res = CliRunner().invoke(
        app, ["simulate", str(problem_file), "--command", str(folder), "--out", str(tmp_path / "o")]
    )
    assert res.exit_code == 2, res.output
    assert not (tmp_path / "o").exists()
