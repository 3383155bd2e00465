"""The collocation mesh: interval counts of the three phases (pre-lift, flight, post-seat) and
their lengths, the stroke zones of a graded flight mesh, the buffer phase of a dwell mesh, and
the refined mesh that resolves the oil-column mode."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camless.physics.timing import max_piston_speed, window_time
from camless.problem.parameters import Problem

PRE_GRADING = 0.7  # ratio of neighbouring pre-lift interval lengths (shortest at lift-off)
HELD_MIN_INTERVALS = 4  # fewest post-seat intervals (and fewest buffer-phase intervals)
# dwell meshes: share of the flight intervals resting on the buffer, grading of the buffer
# phase, bounds of each stroke's share of the window
DWELL_SHARE = 0.2
DWELL_END_PERIODS = 0.5
TAU_STROKE = (0.02, 0.49)
# each stroke's share of the window where no run shows it (the valve never reaches the buffer)
DEFAULT_PHASES = (0.3, 0.3)
REFINE_PER_PERIOD = 6  # flight intervals per hydraulic period on the refined mesh
REFINE_STEP = 50  # refined flight intervals come in multiples of this
GRADING_ITERATIONS = 60  # bisection steps of Mesh.dwell_ratio
GRADING_MAX = 10.0  # largest grading ratio of the buffer phase


@dataclass(frozen=True)
class Mesh:
    """Interval counts of the three phases, the collocation degree, and the share of the flight
    intervals that the stroke zones get (0: a uniform flight mesh)."""

    n_pre: int
    n_flight: int
    n_post: int
    degree: int
    stroke_share: float = 0.0
    n_dwell: int = 0  # flight intervals resting on the buffer (0: no buffer phase)

    @property
    def n_open(self) -> int:
        """Flight intervals of the opening stroke (before the buffer phase; dwell meshes)."""
        return (self.n_flight - self.n_dwell) // 2

    @property
    def n_close(self) -> int:
        """Flight intervals of the closing stroke (after the buffer phase; dwell meshes)."""
        return self.n_flight - self.n_dwell - self.n_open

    def dwell_intervals(self) -> range:
        """Indices (over all K intervals) of the intervals resting on the buffer."""
        k0 = self.n_pre + self.n_open
        return range(k0, k0 + self.n_dwell)

    def flight_intervals(self) -> range:
        """Indices (over all K intervals) of the flight intervals."""
        return range(self.n_pre, self.n_pre + self.n_flight)

    def dwell_fractions(self, ratio: float) -> np.ndarray:
        """Interval lengths of the buffer phase as fractions of it: growing geometrically by
        ``ratio`` (>= 1) from both ends, where the valve arrives and where the pressures reverse
        to pull it off the buffer, towards the middle."""
        k = np.arange(self.n_dwell)
        g = float(ratio) ** np.minimum(k, self.n_dwell - 1 - k).astype(float)
        return g / g.sum()

    def dwell_ratio(self, t_dwell: float, h_end: float) -> float:
        """The grading ratio of dwell_fractions that makes the end intervals of a buffer phase
        of ``t_dwell`` [s] about ``h_end`` [s] long (1: uniform, where they would be longer)."""
        if t_dwell <= self.n_dwell * h_end:
            return 1.0
        lo, hi = 1.0, GRADING_MAX
        for _ in range(GRADING_ITERATIONS):
            r = 0.5 * (lo + hi)
            if t_dwell * self.dwell_fractions(r)[0] > h_end:
                lo = r
            else:
                hi = r
        return 0.5 * (lo + hi)

    @property
    def K(self) -> int:
        return self.n_pre + self.n_flight + self.n_post

    @property
    def n_points(self) -> int:
        """Variable columns: K intervals of degree + 1 points (interval starts included)."""
        return self.K * (self.degree + 1)

    @property
    def flight_start(self) -> int:
        """Variable column of lift-off (the first flight interval's start)."""
        return self.n_pre * (self.degree + 1)

    @property
    def flight_end(self) -> int:
        """Variable column of seating (the last flight interval's end point)."""
        return (self.n_pre + self.n_flight) * (self.degree + 1) - 1

    @property
    def n_stroke(self) -> int:
        """Flight intervals of each stroke zone (opening and closing)."""
        if self.n_dwell:
            return 0
        return min(int(round(self.n_flight * self.stroke_share / 2)), (self.n_flight - 1) // 2)

    def held_fractions(self) -> tuple[np.ndarray, np.ndarray]:
        """Interval lengths as fractions of the pre-lift and the post-seat phase. Pre-lift is
        graded geometrically (ratio PRE_GRADING) so that the intervals before lift-off are
        short: the lift-off time is only as sharp as the last pre-lift interval. Post-seat is
        graded the other way."""
        g = PRE_GRADING ** np.arange(self.n_pre)
        q = PRE_GRADING ** np.arange(self.n_post)[::-1]
        return g / g.sum(), q / q.sum()

    def fractions(self, T: float, t_zone: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Interval lengths as fractions of each phase (pre-lift, flight, post-seat); flight:
        see flight_fractions (window T [s], stroke zone t_zone [s])."""
        pre, post = self.held_fractions()
        return pre, flight_fractions(self.n_flight, self.n_stroke, T, t_zone), post

    def phase_fractions(self, tau_open: float, tau_close: float, ratio: float) -> np.ndarray:
        """Flight interval lengths as fractions of the window on a dwell mesh: the opening
        stroke lasts ``tau_open`` and the closing stroke ``tau_close`` of the window (equal
        intervals each), the buffer phase the rest (graded by ``ratio``, dwell_fractions)."""
        f_d = max(1.0 - tau_open - tau_close, 0.0)
        return np.concatenate(
            [
                np.full(self.n_open, tau_open / self.n_open),
                f_d * self.dwell_fractions(ratio),
                np.full(self.n_close, tau_close / self.n_close),
            ]
        )

    @staticmethod
    def of(prob: Problem, intervals: int | None = None, dwell: bool = False) -> Mesh:
        """The mesh of ``[ocp]`` (``intervals`` overrides the flight intervals); ``dwell``: with
        a buffer phase of DWELL_SHARE of the flight intervals (no stroke zones then)."""
        o = prob.ocp
        n = int(intervals or o["intervals"])
        n_pre = int(o["pre_intervals"])
        n_post = max(HELD_MIN_INTERVALS, n_pre // 2)
        if dwell:
            n_dw = max(HELD_MIN_INTERVALS, int(round(DWELL_SHARE * n)))
            return Mesh(n_pre, n, n_post, int(o["degree"]), 0.0, n_dw)
        return Mesh(n_pre, n, n_post, int(o["degree"]), float(o["stroke_share"]))


def flight_fractions(n: int, n_stroke: int, T: float, t_zone: float) -> np.ndarray:
    """Flight interval lengths as fractions of the window T [s]: ``n_stroke`` equal intervals
    over the first and over the last ``t_zone`` [s] (the opening and the closing stroke, which
    last about the same absolute time at every speed), the others equal over the dwell between.
    The zones never get longer intervals than the dwell: where T is short the mesh is uniform.
    The zones keep their absolute length, so interval k covers the same part of a stroke at
    neighbouring speeds."""
    if n_stroke <= 0:
        return np.full(n, 1.0 / n)
    n_dwell = n - 2 * n_stroke
    zone = min(t_zone, T * n_stroke / n)
    h_s, h_d = zone / n_stroke, (T - 2 * zone) / n_dwell
    h = np.concatenate([np.full(n_stroke, h_s), np.full(n_dwell, h_d), np.full(n_stroke, h_s)])
    return h / h.sum()


def stroke_zone(prob: Problem) -> float:
    """Length [s] of each stroke zone of the flight mesh: ``[ocp] stroke_zone`` times the
    flow-limited full-stroke time y_max / v_max at the supply pressure."""
    d = prob.drive
    return prob.ocp["stroke_zone"] * d["y_max"] / max_piston_speed(d, prob.scenario.p_0)


def hydraulic_period(prob: Problem) -> float:
    """Natural period [s] of the valve mass on the oil columns of both chambers (at their
    dead volumes): 2 pi sqrt(m / (E_c A^2 (1/V_A0 + 1/V_B0))); 0.63 ms for the bundled drive."""
    d = prob.drive
    k_h = d["E_c"] * d["A"] ** 2 * (1.0 / d["V_A0"] + 1.0 / d["V_B0"])
    return 2.0 * math.pi * math.sqrt(d["m"] / k_h)


def refined_intervals(prob: Problem, n: int) -> int:
    """Flight intervals of the refined mesh: at least twice ``n``, and enough that the intervals
    where the valve moves fast (the whole window on a uniform mesh, the stroke zones on a graded
    one) are no longer than 1/REFINE_PER_PERIOD of the hydraulic period (the default mesh leaves
    the ~1.6 kHz oil-column mode under-resolved, and Radau damps it numerically where the exact
    run rings); a multiple of REFINE_STEP, so that neighbouring speeds share one transcription."""
    T = window_time(prob.scenario.window_deg, prob.scenario.rpm)
    h_max = hydraulic_period(prob) / REFINE_PER_PERIOD
    mesh = Mesh.of(prob, n)
    m = int(REFINE_STEP * math.ceil(2 * n / REFINE_STEP))
    while True:
        trial = Mesh(mesh.n_pre, m, mesh.n_post, mesh.degree, mesh.stroke_share)
        fr = flight_fractions(m, trial.n_stroke, T, stroke_zone(prob))
        if T * fr[0] <= h_max * (1 + 1e-9):
            return m
        m += REFINE_STEP


def dwell_grading(prob: Problem, mesh: Mesh, phases) -> float:
    """Grading ratio of the buffer phase for the stroke shares ``phases``: end intervals of
    DWELL_END_PERIODS hydraulic periods (the leave, where the force falls through -F_t inside
    the last buffer interval, is as sharp as that interval)."""
    T = window_time(prob.scenario.window_deg, prob.scenario.rpm)
    t_dwell = T * max(1.0 - phases[0] - phases[1], 0.0)
    return mesh.dwell_ratio(t_dwell, DWELL_END_PERIODS * hydraulic_period(prob))
