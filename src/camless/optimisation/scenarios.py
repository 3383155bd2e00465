"""Multi-scenario collocation: one current table for several drives.

Each scenario is a drive (a Problem with its own parameters and supply pressure, and the
amplifier's gain and offset error) on the mesh of a nominal optimum. Every scenario is a copy of
the one single-drive NLP (:meth:`Transcription.nlp_function`) with its own parameter vector,
bounds and states; the copies share the command: the current rate of scenario k is
``(1 + gain_k)`` times the nominal scenario's (scenario 0), and its current starts from the
amplified holding current ``(1 + gain_k) i_hold + offset_k``, so that its current is
``(1 + gain_k) i + offset_k`` at every point (one control, K state trajectories). On dwell meshes
the stroke shares are part of the table's time grid and shared as well.

The time grid is the nominal one: lift-off at t = 0 holds in every scenario, as in the
single-drive NLP; the command's scenario seats at t = T, and so do the others unless [ocp]
scenario_seat_slack lets them seat up to that share of the window tolerance later
(seat_slack). Every scenario's constraints (collocation, seat hold, lift-off, landing
envelopes, pressures, spool) are those of the single-drive NLP; the current limits apply to the
command (scenario 0). The objective is the nominal scenario's (``"nominal"``) or
the mean over the scenarios (``"mean"``). The K seatings and lift-offs are conditions on the one
current, nearly parallel across scenarios that are small changes of the first, so the KKT
matrix is close to singular: designs of [ocp] regularise_from scenarios or more have Ipopt
regularise its constraint block in every factorisation (perturb_always_cd), and designs of
[ocp] free_barrier_from or more keep its adaptive barrier in the free mode (NEAR_OPTS).

Variables (``ScenarioTranscription.x``): ``w0``, the nominal scenario's variable vector (its
Layout: Z, U, phases), and ``Z``, the scaled states and current of every other scenario (one
column each). Parameters (``.p``): ``p``, one single-drive parameter vector per scenario, and
``gain``, the factor from the command's scaled rate to each scenario's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from camless.errors import InfeasibleError, SolverError
from camless.optimisation.layout import Layout
from camless.optimisation.mesh import Mesh
from camless.optimisation.ocp import (
    INFEASIBLE,
    NEAR_OPTS,
    SUCCESS,
    WARM_OPTS,
    OcpResult,
    bounds,
    parameters,
    rate_scale,
    result_of,
    smoothing_widths,
    transcription_of,
    variable_scale,
)
from camless.optimisation.transcription import (
    FREE_BOUND,
    IPOPT_OPTS,
    IZ_I,
    SEAT_APPROACH,
    Transcription,
)
from camless.physics.model import IX
from camless.physics.timing import window_time
from camless.problem.parameters import Problem

OBJECTIVES = ("nominal", "mean")
# Ipopt iterations of a multi-scenario solve, times [ocp] max_iter: the converged solves at
# 3000 rpm / 6 MPa and 1 % of the spread took 77 (K = 2), 65 (K = 4) and 38 (K = 8); at the
# declared spread K = 4 and 8 did not converge in 300 (results/benchmark/robust_rows.txt)
ITER_FACTOR = 1
# bound of the spool [x_max] in the scenarios but the first: the exact model has no spool stop
# (the opening saturates, docs/model.md (g)); the command's NLP keeps |x| <= x_max, and the
# same bound in every scenario would ask one current to hold K spools exactly on x_max wherever
# the command's spool rides it (K = 4 at 1 % of the spread then does not converge in 150
# iterations; without it: 78, docs/robustness.md). It replaces every spool bound of those
# scenarios, the end's (x <= 0: the holding side) and the buffer's as well: with the end's kept,
# K = 8 at 1 % does not converge in 150 iterations (61 without); their exact runs judge them
SPOOL_BOUND = 3.0


@dataclass(frozen=True)
class Drive:
    """One design scenario: the drive (parameters and supply pressure at the operating point)
    and the amplifier's error: the coil carries ``(1 + gain) i + offset`` for the command i."""

    prob: Problem
    gain: float = 0.0
    offset: float = 0.0  # [A]

    def amplified(self) -> Problem:
        """The drive whose holding current is the amplified one (its NLP bounds and hold state)."""
        sc = self.prob.scenario
        i_hold = (1.0 + self.gain) * sc.i_hold + self.offset
        return replace(self.prob, scenario=replace(sc, i_hold=i_hold))


@dataclass
class ScenarioResult:
    """A multi-scenario solution: every scenario's OcpResult (scenario 0 holds the command and
    its table), the solver statistics and the objective."""

    results: list[OcpResult]
    stats: dict
    objective: str
    warm: dict | None = None  # the multi-scenario NLP's x, lam_x, lam_g: a later solve's start

    @property
    def nominal(self) -> OcpResult:
        return self.results[0]


class ScenarioTranscription:
    """K copies of one Transcription sharing the command; see the module doc."""

    def __init__(self, tr: Transcription, n: int, objective: str):
        self.tr, self.n, self.objective = tr, n, objective
        self.n_z = tr.x.shape("Z")[0] * tr.x.shape("Z")[1]
        self.x = Layout([("w0", tr.n_w), ("Z", (self.n_z, n - 1))])
        self.p = Layout([("p", (tr.n_p, n)), ("gain", n)])
        W, P = self.x.sym("W"), self.p.sym("P")
        ws = self._scenario_vectors(W, P)
        ps = [self.p.views(P)["p"][:, k] for k in range(n)]
        self._weights = [1.0] + [0.0] * (n - 1) if objective == "nominal" else [1.0 / n] * n
        F = tr.nlp_function()
        fs, gs = zip(*(F(w, pk) for w, pk in zip(ws, ps)))
        f = sum(c * fk for c, fk in zip(self._weights, fs) if c)
        self.lbg, self.ubg = np.tile(tr.lbg, n), np.tile(tr.ubg, n)
        self._w = ca.Function("scenario_w", [W, P], [ca.horzcat(*ws)]).expand()
        self._nlp = {"x": W, "p": P, "f": f, "g": ca.vertcat(*gs)}
        self._derivatives = self._composed(W, P, ws, ps)
        self._solvers: dict = {}

    def _composed(self, W, P, ws, ps) -> dict:
        """The multi-scenario NLP's derivative functions (Ipopt's grad_f, jac_g, hess_lag) as
        calls of the single-drive NLP's (Transcription.scenario_derivatives): scenario k's
        variables are a linear map w_k = A_k W of the multi-scenario ones (its own states, the
        command times its rate factor), so its gradient, Jacobian and Hessian of the Lagrangian
        enter as A_k' grad, J A_k and A_k' H A_k. Nothing of size K is expanded or
        differentiated symbolically (0.42 s to build 16 scenarios, docs/robustness.md)."""
        d = self.tr.scenario_derivatives()
        n_g = self.tr.n_g
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self.n * n_g)
        f, grad, gs, jacs, hess = 0, 0, [], [], 0
        for k, (w, pk, c) in enumerate(zip(ws, ps, self._weights)):
            A = ca.jacobian(w, W)
            if c:
                fk, gk = d["grad_f"](w, pk)
                f, grad = f + c * fk, grad + c * ca.mtimes(A.T, gk)
            g, J = d["jac_g"](w, pk)
            gs.append(g)
            jacs.append(ca.mtimes(J, A))
            lam_k = lam_g[k * n_g : (k + 1) * n_g]
            Hu = d["hess_lag"](w, pk, c * lam_f, lam_k) if c else d["hess_g"](w, pk, lam_k)
            H = Hu + Hu.T - ca.diag(ca.diag(Hu))  # the whole symmetric matrix of its triangle
            hess = hess + ca.mtimes(A.T, ca.mtimes(H, A))
        io = (["x", "p"], ["f", "grad_f_x"])
        return {
            # Ipopt takes the gradient and the constraints as dense vectors
            "grad_f": ca.Function("nlp_grad_f", [W, P], [f, ca.densify(grad)], *io),
            "jac_g": ca.Function(
                "nlp_jac_g",
                [W, P],
                [ca.densify(ca.vertcat(*gs)), ca.vertcat(*jacs)],
                ["x", "p"],
                ["g", "jac_g_x"],
            ),
            "hess_lag": ca.Function(
                "nlp_hess_l",
                [W, P, lam_f, lam_g],
                [ca.triu(hess)],
                ["x", "p", "lam_f", "lam_g"],
                ["triu_hess_gamma_x_x"],
            ),
        }

    def _scenario_vectors(self, W, P) -> list:
        """Every scenario's single-drive variable vector from the multi-scenario variables."""
        tr, xv, pv = self.tr, self.x.views(W), self.p.views(P)
        w0 = xv["w0"]
        out = [w0]
        for k in range(1, self.n):
            blocks = dict(Z=xv["Z"][:, k - 1], U=pv["gain"][k] * w0[tr.x.slice("U")])
            if "phases" in tr.x:
                blocks["phases"] = w0[tr.x.slice("phases")]
            out.append(ca.vertcat(*[blocks[name] for name in tr.x.names]))
        return out

    def solver(self, max_iter: int, regularise: bool, free_barrier: bool = False):
        """Ipopt on the multi-scenario NLP, started warm (WARM_OPTS: the start is the nominal
        optimum with its multipliers); ``regularise``: the constraint block of every KKT
        factorisation regularised (perturb_always_cd, [ocp] regularise_from);
        ``free_barrier``: the adaptive barrier never falls back to its monotone mode
        (NEAR_OPTS, [ocp] free_barrier_from)."""
        key = (max_iter, regularise, free_barrier)
        if key not in self._solvers:
            opts = dict(IPOPT_OPTS, **WARM_OPTS, max_iter=max_iter)
            if regularise:
                opts["perturb_always_cd"] = "yes"
            if free_barrier:
                opts.update(NEAR_OPTS)
            nopts = {"print_time": False, "calc_lam_p": False, "ipopt": opts}
            self._solvers[key] = ca.nlpsol(
                "camless_scenarios", "ipopt", self._nlp, dict(nopts, **self._derivatives)
            )
        return self._solvers[key]

    def scenario_vectors(self, W: np.ndarray, P: np.ndarray) -> list[np.ndarray]:
        """Every scenario's single-drive variable vector (numeric)."""
        full = np.array(self._w(W, P))
        return [full[:, k] for k in range(self.n)]


@lru_cache(maxsize=4)
def scenario_transcription(tr: Transcription, n: int, objective: str) -> ScenarioTranscription:
    """The cached multi-scenario NLP of ``n`` scenarios on ``tr`` (built once per process)."""
    return ScenarioTranscription(tr, n, objective)


def _z_bounds(tr: Transcription, prob: Problem, first: bool):
    """(lo, hi) of one scenario's Z block; in the scenarios but the first the current rows are
    free but for their start (the amplified command, bounded as the command), the spool
    within +-SPOOL_BOUND everywhere (the stroke's, the buffer's and the end's bounds alike) and
    the lift at t = T within seat_slack(prob)."""
    lo, hi = (tr.x.get(b, "Z") for b in bounds(tr, prob))
    if not first:
        lo[IZ_I, 1:], hi[IZ_I, 1:] = -FREE_BOUND, FREE_BOUND
        lo[IX["x"]], hi[IX["x"]] = -SPOOL_BOUND, SPOOL_BOUND
        hi[IX["y"], tr.mesh.flight_end] = seat_slack(prob) / variable_scale(prob)[IX["y"]]
    return lo, hi


def seat_slack(prob: Problem) -> float:
    """The lift [m] a scenario but the first may have left at t = T: [ocp] scenario_seat_slack
    times what the slowest seating speed the NLP allows (SEAT_APPROACH of the landing limit)
    covers within the window tolerance. K equalities y(T) = 0 on one current are nearly
    parallel (each scenario a small change of the first); the slack makes many scenarios
    converge, but the NLP holds the rest of the lift seated, so the exact landings come out
    harder (docs/robustness.md, "Seating of the scenarios")."""
    sc, o = prob.scenario, prob.ocp
    v_slow = SEAT_APPROACH * o["landing_margin"] * sc.v_seat_max
    return o["scenario_seat_slack"] * v_slow * o["window_tol"] * window_time(sc.window_deg, sc.rpm)


def _rate_factor(drive: Drive, nominal: Problem) -> float:
    """Scenario's scaled rate over the command's scaled rate: (1 + gain) in SI, rescaled."""
    return (1.0 + drive.gain) * rate_scale(nominal) / rate_scale(drive.prob)


def _start(st: ScenarioTranscription, probs: list[Problem], drives, w_nom: np.ndarray):
    """Every scenario from the nominal optimum: its states, and its current amplified."""
    tr = st.tr
    Z0 = tr.x.get(w_nom, "Z")
    S0 = variable_scale(probs[0])
    cols = []
    for d, p in zip(drives[1:], probs[1:]):
        Z = Z0.copy()
        i_si = (1.0 + d.gain) * Z0[IZ_I] * S0[IZ_I] + d.offset
        Z[IZ_I] = i_si / variable_scale(p)[IZ_I]
        cols.append(Z.ravel(order="F"))
    return st.x.pack(w0=w_nom, Z=np.column_stack(cols) if cols else np.zeros((st.n_z, 0)))


def _start_multipliers(st: ScenarioTranscription, nominal: OcpResult):
    """The nominal optimum's multipliers on the nominal scenario, zero on the others: at zero
    spread every scenario repeats the nominal one, and this is a KKT point of the
    multi-scenario NLP (Ipopt then stays at the nominal optimum instead of leaving it)."""
    lam_x = np.asarray(nominal.warm["lam_x"], dtype=float)
    lam_g = np.asarray(nominal.warm["lam_g"], dtype=float)
    lam_x0 = st.x.pack(w0=lam_x, Z=np.zeros((st.n_z, st.n - 1)))
    lam_g0 = np.concatenate([lam_g, np.zeros(lam_g.size * (st.n - 1))])
    return lam_x0, lam_g0


def solve_scenarios(
    drives: list[Drive],
    nominal: OcpResult,
    objective: str = "nominal",
    max_iter: int | None = None,
    start: ScenarioResult | None = None,
) -> ScenarioResult:
    """One command for every drive of ``drives`` (the first the nominal one, no amplifier
    error), on the mesh and at the smoothing level of the nominal optimum ``nominal``, every
    scenario warm-started from it, or, with ``start``, from an earlier solution of as many
    scenarios on that mesh (a continuation, e.g. over the spread). Raises InfeasibleError or
    SolverError."""
    if objective not in OBJECTIVES:
        raise ValueError(f"objective {objective!r}: one of {OBJECTIVES}")
    probs = [d.amplified() for d in drives]
    mesh: Mesh = nominal.mesh
    tr = transcription_of(probs[0], mesh)
    st = scenario_transcription(tr, len(drives), objective)
    level = nominal.smoothing["level"]
    w_nom = np.asarray(nominal.warm["x"], dtype=float)
    phases = tr.phases(w_nom)
    eps = smoothing_widths(probs[0], level)
    P = st.p.pack(
        p=np.column_stack([parameters(tr, p, eps, phases) for p in probs]),
        gain=[_rate_factor(d, probs[0]) for d in drives],
    )
    zb = [_z_bounds(tr, p, k == 0) for k, p in enumerate(probs)]
    lb0, ub0 = bounds(tr, probs[0])
    stack = lambda j: np.column_stack([b[j].ravel(order="F") for b in zb[1:]])  # noqa: E731
    empty = np.zeros((st.n_z, 0))
    lbx = st.x.pack(w0=lb0, Z=stack(0) if len(zb) > 1 else empty)
    ubx = st.x.pack(w0=ub0, Z=stack(1) if len(zb) > 1 else empty)
    if _continues(start, st):
        x0 = np.clip(start.warm["x"], lbx, ubx)
        lam_x0, lam_g0 = start.warm["lam_x"], start.warm["lam_g"]
    else:
        x0 = np.clip(_start(st, probs, drives, w_nom), lbx, ubx)
        lam_x0, lam_g0 = _start_multipliers(st, nominal)
    it = int(max_iter or ITER_FACTOR * probs[0].ocp["max_iter"])
    wall0 = time.perf_counter()
    regularise = len(drives) >= probs[0].ocp["regularise_from"]
    free = 0 < probs[0].ocp["free_barrier_from"] <= len(drives)
    solver = st.solver(it, regularise, free)
    sol = solver(x0=x0, p=P, lbx=lbx, ubx=ubx, lbg=st.lbg, ubg=st.ubg, lam_x0=lam_x0, lam_g0=lam_g0)
    ist = solver.stats()
    attempt = dict(
        status=ist["return_status"],
        iterations=ist["iter_count"],
        wall_s=time.perf_counter() - wall0,
        continued=_continues(start, st),
        regularised=regularise,
        free_barrier=free,
    )
    if ist["return_status"] not in SUCCESS:
        _raise(probs[0], ist["return_status"], attempt, len(drives))
    return _split(st, probs, sol, P, level, phases, attempt, wall0, objective)


def _split(st, probs, sol, P, level, phases, attempt, wall0, objective) -> ScenarioResult:
    """Every scenario's OcpResult of the multi-scenario solution ``sol``."""
    tr = st.tr
    W = np.array(sol["x"]).ravel()
    lam_x, lam_g = np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel()
    ws = st.scenario_vectors(W, P)
    results = []
    for k, (p, w) in enumerate(zip(probs, ws)):
        lx = lam_x[st.x.slice("w0")] if k == 0 else np.zeros(tr.n_w)
        lg = lam_g[k * tr.n_g : (k + 1) * tr.n_g]
        s = dict(x=w, lam_x=lx, lam_g=lg)
        results.append(result_of(p, tr.mesh, s, attempt["status"], level, phases, [attempt], wall0))
    stats = dict(
        attempt,
        scenarios=st.n,
        n_variables=st.x.size,
        n_constraints=int(st.lbg.size),
        objective=objective,
    )
    return ScenarioResult(results, stats, objective, dict(x=W, lam_x=lam_x, lam_g=lam_g))


def _continues(start: ScenarioResult | None, st: ScenarioTranscription) -> bool:
    """Whether ``start`` is a solution of the same multi-scenario NLP's size to start from."""
    return start is not None and start.warm is not None and start.warm["x"].size == st.x.size


def _raise(prob: Problem, status: str, attempt: dict, n: int) -> None:
    where = prob.path
    if status == INFEASIBLE:
        err: Exception = InfeasibleError(
            f"Ipopt found no one current table that lands every one of the {n} design "
            "scenarios within the limits (a locally infeasible point)",
            where,
            "use fewer --scenarios, or narrow the [uncertainty] spread of the leading inputs",
        )
    else:
        err = SolverError(
            f"the multi-scenario NLP of {n} scenarios did not converge ({status}, "
            f"{attempt['iterations']} iterations)",
            where,
            "use fewer --scenarios, raise [ocp] max_iter, or set [ocp] regularise_from = 1 "
            "(the constraint regularisation for every design)",
        )
    err.attempts = (attempt,)
    raise err
