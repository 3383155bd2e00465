"""Step-by-step integrators for the exact simulator's event loop, with cheap dense output.

The simulator takes one step, tests its events, and goes on (camless.simulation.simulator). It
needs per step: the new time and state, the step's dense output (for the root finding of an
event) and, at the end, the dense output of all steps at once (for the output grid).

``LsodaStepper`` drives ODEPACK's LSODA through the integrator object of ``scipy.integrate.ode``
the way scipy's own ``LSODA`` solver class does (itask 5: one step, never past ``t_bound``), with
the same validated settings, so it takes the same steps; it keeps each step's Nordsieck history
(ODEPACK's ``rwork`` layout, as scipy's ``LsodaDenseOutput`` reads it) in arrays and evaluates
all of them at once. Per step that costs a few microseconds of Python instead of scipy's event
and dense-output objects (docs/simulator.md, "Timing"). ``SolverStepper`` wraps any
``scipy.integrate.OdeSolver`` (Radau, BDF) with the same interface.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import LSODA, OdeSolution, Radau

_RW_H, _RW_HU, _RW_YH = 11, 10, 20  # rwork: next step size, last step size, Nordsieck array
_IW_NQU, _IW_NQCUR = 13, 14  # iwork: order of the last step, order of the next
_MAX_ORDER = 12  # Adams; BDF stops at 5


class LsodaStepper:
    """LSODA one step at a time; ``dense()`` of the last step, ``solution()`` of all steps."""

    def __init__(self, fun, jac, t0, y0, t_bound, rtol, atol, max_step):
        # the public solver class validates and sets up the ODEPACK integrator
        self._solver = LSODA(fun, t0, y0, t_bound, rtol=rtol, atol=atol, max_step=max_step, jac=jac)
        ode = self._solver._lsoda_solver
        self._ode, self._int = ode, ode._integrator
        self._int.call_args[2] = 5  # itask 5: one step, not past rwork[0] = t_bound
        self._fun, self._jac = fun, jac  # called directly, without the solver's wrappers
        self.n = len(y0)
        self.t_bound = t_bound
        self.t, self.t_old, self.y = t0, None, np.array(y0, dtype=float)
        self._t, self._h, self._order, self._yh = [], [], [], []

    @property
    def finished(self) -> bool:
        return self.t >= self.t_bound

    def step(self) -> bool:
        """One step; False if LSODA could not keep its error within the tolerance."""
        ode, integ = self._ode, self._int
        ode._y, ode.t = integ.run(self._fun, self._jac, ode._y, ode.t, self.t_bound, (), ())
        if not integ.success:
            return False
        self.t_old, self.t = self.t, ode.t
        self.y = ode._y.copy()
        self._keep()
        return True

    def _keep(self) -> None:
        """The last step's Nordsieck history, scaled to the step size LSODA reports (as
        scipy.integrate's LSODA dense output: the last column may lag one order change)."""
        iw, rw = self._int.iwork, self._int.rwork
        order, h = int(iw[_IW_NQU]), float(rw[_RW_H])
        yh = rw[_RW_YH : _RW_YH + (order + 1) * self.n].reshape(self.n, order + 1, order="F")
        yh = yh.copy()
        if iw[_IW_NQCUR] < order:
            yh[:, order] *= (h / rw[_RW_HU]) ** order
        self._t.append(self.t)
        self._h.append(h)
        self._order.append(order)
        self._yh.append(yh)

    def dense(self):
        """The last step's dense output: state(t) for t in [t_old, t]."""
        t, h, yh = self._t[-1], self._h[-1], self._yh[-1]
        p = np.arange(self._order[-1] + 1)
        return lambda tq: np.dot(yh, ((tq - t) / h) ** p)

    def drop_last(self) -> None:
        """Forget the last step's dense output (a step that ended where the previous did)."""
        for a in (self._t, self._h, self._order, self._yh):
            a.pop()

    def solution(self, ts):
        """Dense output of all steps: a callable of an array of times -> states (n, m)."""
        yh = np.zeros((len(self._yh), self.n, _MAX_ORDER + 1))
        for k, (order, y) in enumerate(zip(self._order, self._yh)):
            yh[k, :, : order + 1] = y
        return _Nordsieck(np.array(self._t), np.array(self._h), yh)


class _Nordsieck:
    """Piecewise Nordsieck polynomials: step k ends at ends[k] and covers back to ends[k-1]
    (the first step back to the segment's start)."""

    def __init__(self, ends, h, yh):
        self.ends, self.h, self.yh = ends, h, yh

    def __call__(self, tq):
        tq = np.asarray(tq, dtype=float)
        k = np.minimum(np.searchsorted(self.ends, tq, side="left"), len(self.ends) - 1)
        x = (tq - self.ends[k]) / self.h[k]
        powers = x[:, None] ** np.arange(_MAX_ORDER + 1)  # (m, orders)
        return np.einsum("mno,mo->nm", self.yh[k], powers)


class SolverStepper:
    """A ``scipy.integrate.OdeSolver`` class (Radau, BDF) behind LsodaStepper's interface."""

    def __init__(self, cls, fun, jac, t0, y0, t_bound, rtol, atol, max_step):
        self._solver = cls(fun, t0, y0, t_bound, rtol=rtol, atol=atol, max_step=max_step, jac=jac)
        self._dense = []
        self.t, self.t_old, self.y = t0, None, np.array(y0, dtype=float)
        self._alt = cls is not Radau

    @property
    def finished(self) -> bool:
        return self._solver.status == "finished"

    def step(self) -> bool:
        s = self._solver
        s.step()
        if s.status == "failed":
            return False
        self.t_old, self.t, self.y = s.t_old, s.t, s.y
        self._dense.append(s.dense_output())
        return True

    def dense(self):
        return self._dense[-1]

    def drop_last(self) -> None:
        self._dense.pop()

    def solution(self, ts):
        # at a step end the later step's dense output holds for BDF (as solve_ivp)
        return OdeSolution(ts, self._dense, alt_segment=self._alt)
