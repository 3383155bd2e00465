"""Identification of a drive's declared inputs from recorded cycles (lift readings).

A drive on the engine differs from the problem file by its draw from the declared spread
(camless.problem.uncertainty). Its persistent inputs - every declared input but the supply
ripple and the timing jitter, which change from cycle to cycle - can be estimated from what the
controller records: the command it played and the position sensor's readings of the lift.

:func:`identify` is an output-error fit with the declared spread as the prior (a maximum a
posteriori estimate): it minimises

    sum over records and readings of ((reading - lift of the model) / sigma)^2 + |z|^2 + |nu|^2

over z, each persistent input per its spread's standard deviation around the spread's mean,
and nu, each record's own ripple and jitter per theirs. sigma is the reading's noise (the
sensor's rms and its quantisation, [sensor]); the model is the exact simulator of the drawn drive
(camless.robustness.sampling.drawn_drive) playing the record's command. The search is scipy's
bounded trust-region least squares (``least_squares``, method "trf": every input within its
declared bounds) on a forward-difference Jacobian, one exact run per input per distinct command
at the current estimate (each record's ripple and jitter at their means there).

What the fit gives is a drive that reproduces the records; inputs whose effects on the lift
compensate each other (the valve mass and the viscous friction, for instance) are not told
apart (the fit moves them together along the direction the lift does not see).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.optimize import least_squares

from camless.errors import InputError, SolverError
from camless.optimisation import pipeline
from camless.physics.model import IX
from camless.problem.feedback import Sensor
from camless.problem.parameters import Problem
from camless.problem.uncertainty import Spread
from camless.robustness import sampling
from camless.simulation.current import CurrentTable
from camless.simulation.simulator import SimResult, Simulator

PER_CYCLE = ("p_0_ripple", "timing_jitter")  # change from cycle to cycle: one value per record
TABLE_INPUTS = ("timing_offset", "timing_jitter", "amp_gain", "amp_offset")
DEFAULT_MAX_ITER = 40  # objective evaluations of the trust-region search
JACOBIAN_STEP = 0.2  # forward-difference step, per the input's standard deviation
FAILED_RESIDUAL = 1e6  # per reading, of a run the simulator could not do
NOISE_FLOOR = 1e-7  # m: the reading's sigma of a noise-free, unquantised sensor


@dataclass
class Record:
    """One recorded cycle: the command the controller played and the lift readings [m] at the
    times t [s]."""

    table: CurrentTable
    t: np.ndarray
    lift: np.ndarray


@dataclass
class Identification:
    """The fitted inputs of one drive.

    Attributes:
        names: the persistent inputs fitted.
        values: their fitted values (SI, as the spread draws them).
        prior_std: their declared standard deviations.
        cycles: per record, the fitted ripple and jitter (the per-cycle inputs declared).
        chi2: the mean squared residual of the readings per their sigma (1: the noise).
        evaluations: evaluations of the objective (each one exact run per record).
        wall_s: wall time [s].
        case: the uncertainty case whose spreads were the prior.
    """

    names: list[str]
    values: dict[str, float]
    prior_std: dict[str, float]
    cycles: list[dict[str, float]]
    chi2: float
    evaluations: int
    wall_s: float
    case: str = "scheduled"
    z: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def drive(self, prob: Problem) -> Problem:
        """The identified drive (:func:`drive_of` the fitted values)."""
        return drive_of(prob, self.values)

    def command(self, table: CurrentTable) -> CurrentTable:
        """The command for ``table`` on the identified drive (:func:`command_of`)."""
        return command_of(table, self.values)


def drive_of(prob: Problem, values: dict[str, float]) -> Problem:
    """``prob`` with the physical inputs among ``values`` (a drawn drive without its table
    inputs, which act on the command: :func:`command_of`)."""
    phys = [n for n in values if n not in TABLE_INPUTS]
    placeholder = CurrentTable(np.array([0.0, 1.0]), np.zeros(2))
    row = np.array([values[n] for n in phys])
    return sampling.drawn_drive(prob, placeholder, phys, row)[0]


def command_of(table: CurrentTable, values: dict[str, float]) -> CurrentTable:
    """The command whose amplifier output is ``table`` on a drive of the table inputs among
    ``values``: the offset and gain undone, earlier by the timing offset and jitter (the
    inverse of sampling.drawn_drive's mapping of the table)."""
    v = values
    gain, offset = v.get("amp_gain", 0.0), v.get("amp_offset", 0.0)
    shift = v.get("timing_offset", 0.0) + v.get("timing_jitter", 0.0)
    return CurrentTable(table.t - shift, (table.i - offset) / (1 + gain))


class _Prior:
    """The inputs' means, standard deviations and bounds; rows of drawn values from z, nu."""

    def __init__(self, prob: Problem, spreads: dict[str, Spread], inputs):
        self.all = list(spreads)
        p_0 = prob.scenario.p_0
        mom = {
            n: sampling.spread_moments(spreads[n], sampling.nominal_value(prob, n), p_0)
            for n in self.all
        }
        spread = [n for n in self.all if mom[n][1] > 0]  # an input of no spread stays put
        self.names = [n for n in (inputs or spread) if n not in PER_CYCLE and n in spread]
        self.cycle = [n for n in PER_CYCLE if n in spread]
        self.nominal = sampling.nominal_row(prob, self.all)
        self.mean = np.array([mom[n][0] for n in self.names + self.cycle])
        self.std = np.array([mom[n][1] for n in self.names + self.cycle])
        lo = np.array([mom[n][2] for n in self.names + self.cycle])
        hi = np.array([mom[n][3] for n in self.names + self.cycle])
        self.z_lo, self.z_hi = (lo - self.mean) / self.std, (hi - self.mean) / self.std

    def row(self, z: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """The drawn row of every declared input: the fitted ones from z and the record's nu
        (scaled), the others at their nominal values."""
        row = self.nominal.copy()
        zz = np.concatenate([z, nu])
        for j, n in enumerate(self.names + self.cycle):
            row[self.all.index(n)] = self.mean[j] + zz[j] * self.std[j]
        return row


def lift_at(prob: Problem, table: CurrentTable, names, row, t: np.ndarray) -> np.ndarray:
    """The exact run's lift [m] at the times t of the drawn drive ``row`` playing ``table``
    (NaN where the simulator fails: the objective then rejects the step)."""
    drive, played = sampling.drawn_drive(prob, table, names, row)
    try:
        run = Simulator(drive).run(played)
    except (SolverError, InputError):
        return np.full(len(t), np.nan)
    return run_lift(run, t)


def run_lift(run: SimResult, t: np.ndarray) -> np.ndarray:
    """A run's lift [m] at the times t: its output (every integrator step, a few us apart)
    interpolated with its velocity (cubic Hermite), the first and last values outside."""
    tr, keep = np.unique(run.t, return_index=True)
    y, v = run.states[keep, IX["y"]], run.states[keep, IX["v"]]
    return CubicHermiteSpline(tr, y, v, extrapolate=False)(np.clip(t, tr[0], tr[-1]))


def identify(
    prob: Problem,
    records: list[Record],
    inputs: list[str] | None = None,
    case: str = "scheduled",
    max_iter: int = DEFAULT_MAX_ITER,
    start: Identification | None = None,
) -> Identification:
    """Fit the persistent declared inputs of a drive to its recorded cycles (module doc).

    Args:
        prob: the problem at the records' operating point (its [sensor] gives the noise).
        records: recorded cycles; each may have its own command.
        inputs: the persistent inputs to fit (default: every declared one); the others stay at
            their nominal values. The declared ripple and jitter are fitted per record.
        case: the uncertainty case whose spreads are the prior.
        max_iter: evaluations of the objective at most (its Jacobians are not counted).
        start: an earlier identification of the same drive to start from.

    Raises:
        InputError: no records, no [uncertainty], or an input the case does not declare.
    """
    spreads = _spreads(prob, records, inputs, case)
    wall = time.perf_counter()
    pr = _Prior(prob, spreads, inputs)
    sen = prob.sensor or Sensor()
    sigma = float(np.hypot(sen.noise, sen.resolution / np.sqrt(12.0))) or NOISE_FLOOR
    z = np.zeros(len(pr.names)) if start is None else _start(pr, start)
    fit = _Fit(prob, pr, records, sigma)
    x0 = np.concatenate([z, np.zeros(len(records) * len(pr.cycle))])
    lo, hi = fit.bounds()
    sol = least_squares(
        fit.stacked,
        np.clip(x0, lo, hi),
        jac=fit.stacked_jacobian,
        bounds=(lo, hi),
        method="trf",
        max_nfev=max_iter,
    )
    z, nu = fit.split(sol.x)
    res = fit.residuals(z, nu)
    steps = int(sol.nfev)
    k = len(pr.names)
    values = pr.mean[:k] + z * pr.std[:k]
    return Identification(
        pr.names,
        dict(zip(pr.names, values.tolist())),
        dict(zip(pr.names, pr.std[:k].tolist())),
        [dict(zip(pr.cycle, (pr.mean[k:] + v * pr.std[k:]).tolist())) for v in nu],
        float(sum(r @ r for r in res) / sum(len(r) for r in res)),
        steps,
        time.perf_counter() - wall,
        case,
        z,
    )


def _spreads(prob: Problem, records, inputs, case: str) -> dict[str, Spread]:
    if not records:
        raise InputError("no recorded cycle to identify from", "identify", "give one or more")
    if prob.uncertainty is None:
        raise InputError(
            "the problem file declares no [uncertainty]: nothing to identify",
            prob.path,
            "add an [uncertainty] table, see problems/intake_4ws2em10.toml",
        )
    spreads = prob.uncertainty.case(case, f"{prob.path}: [uncertainty]")
    unknown = [n for n in inputs or () if n not in spreads]
    if unknown:
        raise InputError(
            f"input {unknown[0]!r} is not declared in the {case} case",
            f"{prob.path}: [uncertainty]",
            f"one of {', '.join(spreads)}",
        )
    return spreads


def _start(pr: _Prior, start: Identification) -> np.ndarray:
    k = len(pr.names)
    vals = np.array([start.values.get(n, pr.mean[j]) for j, n in enumerate(pr.names)])
    return (vals - pr.mean[:k]) / pr.std[:k]


def _key(rec: Record) -> tuple:
    """Records of one command read at the same times share their Jacobian."""
    return id(rec.table), np.asarray(rec.t, dtype=float).tobytes()


class _Fit:
    """The stacked residuals of the objective over x = (z, nu of every record) and their
    Jacobian."""

    def __init__(self, prob: Problem, pr: _Prior, records, sigma: float):
        self.prob, self.pr, self.records, self.sigma = prob, pr, records, sigma
        self.distinct = {_key(r): r for r in reversed(records)}  # the first of each key

    def model(self, rec: Record, z, nu_c) -> np.ndarray:
        return lift_at(self.prob, rec.table, self.pr.all, self.pr.row(z, nu_c), rec.t)

    def residuals(self, z, nu) -> list[np.ndarray]:
        return [(r.lift - self.model(r, z, nu[c])) / self.sigma for c, r in enumerate(self.records)]

    def jacobians(self, z) -> dict[tuple, np.ndarray]:
        """Per distinct command and reading times: d (lift / sigma) / d (z, nu) at z, nu at its
        mean, by forward differences of JACOBIAN_STEP (one exact run per column)."""
        nz, nc = len(z), len(self.pr.cycle)
        out = {}
        for key, rec in self.distinct.items():
            zero = np.zeros(nc)
            base = self.model(rec, z, zero)
            cols = []
            for j in range(nz + nc):
                dz = np.zeros(nz + nc)
                dz[j] = JACOBIAN_STEP
                y = self.model(rec, z + dz[:nz], zero + dz[nz:])
                cols.append((y - base) / JACOBIAN_STEP / self.sigma)
            out[key] = -np.column_stack(cols)  # of the residual: minus the model's
        return out

    def split(self, x):
        nz = len(self.pr.names)
        return x[:nz], x[nz:].reshape(len(self.records), len(self.pr.cycle))

    def bounds(self):
        pr, nz, n_rec = self.pr, len(self.pr.names), len(self.records)
        lo = np.concatenate([pr.z_lo[:nz], np.tile(pr.z_lo[nz:], n_rec)])
        hi = np.concatenate([pr.z_hi[:nz], np.tile(pr.z_hi[nz:], n_rec)])
        return lo, hi

    def stacked(self, x) -> np.ndarray:
        """The readings' residuals of every record, then the prior's (x itself); a failed run
        counts as a residual of FAILED_RESIDUAL per reading."""
        res = np.concatenate(self.residuals(*self.split(x)))
        return np.concatenate([np.nan_to_num(res, nan=FAILED_RESIDUAL), x])

    def stacked_jacobian(self, x) -> np.ndarray:
        """d stacked / d x: per record the shared inputs' columns and its own ripple and
        jitter's, then the prior's unit matrix."""
        z, _ = self.split(x)
        nz, nc = len(z), len(self.pr.cycle)
        J = self.jacobians(z)
        rows = []
        for c, rec in enumerate(self.records):
            Jr = np.nan_to_num(J[_key(rec)])
            Jc = np.zeros((Jr.shape[0], len(x)))
            Jc[:, :nz] = Jr[:, :nz]
            Jc[:, nz + c * nc : nz + (c + 1) * nc] = Jr[:, nz:]
            rows.append(Jc)
        return np.vstack([*rows, np.eye(len(x))])


def sensor_times(prob: Problem, t0: float, t1: float) -> np.ndarray:
    """The [sensor]'s reading times from t0 to t1 [s]."""
    dt = 1.0 / (prob.sensor or Sensor()).rate
    return t0 + dt * np.arange(int(np.floor((t1 - t0) / dt * (1 + 1e-12))) + 1)


def simulated_record(
    prob: Problem,
    table: CurrentTable,
    names: list[str],
    row: np.ndarray,
    rng: np.random.Generator | None,
) -> Record:
    """A record of the drawn drive ``row`` (``names``: its inputs; none: ``prob`` itself)
    playing ``table``: its exact lift read at the [sensor] rate (``Sensor.read``)."""
    t = sensor_times(prob, table.t[0], table.t[-1])
    return Record(
        table, t, (prob.sensor or Sensor()).read(lift_at(prob, table, names, row, t), rng)
    )


def record_of_run(prob: Problem, table: CurrentTable, run: SimResult, seed: int | None) -> Record:
    """A record of a run (``table``: the current the drive got) as the [sensor] reads it, its
    noise seeded by ``seed`` (None: none)."""
    t = sensor_times(prob, table.t[0], table.t[-1])
    rng = None if seed is None else np.random.default_rng(seed)
    return Record(table, t, (prob.sensor or Sensor()).read(run_lift(run, t), rng))


def identified_optimum(prob: Problem, ident: Identification, warm=None):
    """The optimum of the identified drive and the command that plays it there:
    (Optimum, CurrentTable). Raises what optimise raises."""
    opt = pipeline.optimise(ident.drive(prob), warm=warm)
    return opt, ident.command(opt.table)
