"""What limits the position feedback: the sensor and observer, or the regulator itself.

Runs the optimum's controller (camless.control) on drives with one input changed at a time,
twice: as designed (the Kalman filter on the delayed, noisy lift reading) and with the
regulator fed the drive's true state at every instant (no sensor, no delay, no estimation
error: what the same time-varying LQR does with perfect knowledge). If the true-state loop
still lands hard, a better sensor (a spool LVDT, chamber pressures) or observer cannot make
the loop land softly; the regulator's authority is the limit (docs/control.md, "Limits").

    python benchmarks/closed_loop_limits.py problems/intake_4ws2em10.toml [rpm] [p_0_MPa]

Prints one row per drive: seat / buffer impact velocity [m/s] of the open loop (the table
alone), the closed loop as designed (sensor noise seeded 0) and the true-state loop, and the
largest correction each loop commanded.
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np

from camless.control.design import design
from camless.control.loop import Feedback, simulate
from camless.optimisation.pipeline import optimise
from camless.physics.model import NX
from camless.problem.parameters import load_problem
from camless.simulation.simulator import Sampled, Simulator

DRIVES = (  # (input, factor): one input of the declared spread at a time
    ("c_s", 0.90),
    ("c_s", 0.97),
    ("c_s", 1.03),
    ("c_s", 1.10),
    ("F_t", 0.67),
    ("E_c", 0.80),
    ("p_0", 0.97),
    ("p_0", 1.03),
)


class TrueState(Feedback):
    """The design's regulator on the drive's true state: the estimate is replaced by the
    true deviation from the reference (at the reference's clock) before every decision."""

    def __call__(self, t: float, s: np.ndarray) -> float:
        self._state = np.asarray(s[:NX], dtype=float).copy()
        return super().__call__(t, s)

    def _update(self, j: int, measured: float) -> None:
        tau = self.des.ref.t[self.k] + self.delta
        ref = self.track._at(tau, slice(0, NX))
        self.xi[:NX] = (self._state - ref) / self.des.scale[:NX]


def drive(prob, name: str, factor: float):
    if name == "p_0":
        return prob.with_operating_point(p_0=prob.scenario.p_0 * factor)
    d = dict(prob.drive)
    d[name] *= factor
    return replace(prob, drive=d)


def landing(run) -> str:
    f = run.figures
    return f"{f['seat_velocity_mps']:.3f} / {f['buffer_velocity_mps']:.3f}"


def main(problem: str, rpm: float = 3000.0, p_0_MPa: float = 6.0) -> None:
    prob = load_problem(problem).with_operating_point(rpm=rpm, p_0=p_0_MPa * 1e6)
    opt = optimise(prob)
    des = design(opt)
    print(
        f"{prob.name} at {rpm:g} rpm / {p_0_MPa:g} MPa: TA/TA_cam "
        f"{opt.validation.sim.figures['ta_ratio']:.4f}, valid {opt.validation.valid}"
    )
    print("drive          open loop        closed loop (peak)        true state (peak)")
    for name, factor in DRIVES:
        p = drive(prob, name, factor)
        sim = Simulator(p)
        open_run = sim.run(des.table)
        closed = simulate(des, p, seed=0, sim=sim)
        fb = TrueState(des)
        true_run = sim.run(des.table, sampled=Sampled(des.dt, fb))
        peak = lambda c: 1e3 * float(np.max(np.abs(c))) if c else 0.0  # noqa: E731
        print(
            f"{name} x{factor:<5g}  {landing(open_run):>15}  "
            f"{landing(closed.run):>15} ({peak(closed.log.c):4.1f} mA)  "
            f"{landing(true_run):>15} ({peak(fb.log.c):4.1f} mA)"
        )


if __name__ == "__main__":
    main(sys.argv[1], *(float(a) for a in sys.argv[2:4]))
