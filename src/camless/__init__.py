"""camless: coil-current design for an electrohydraulic camless valve drive by optimal control.

The public API (docstrings in Google style; see docs/api.md)::

    import camless

    prob = camless.load_problem("problems/intake_4ws2em10.toml")
    prob = prob.with_operating_point(rpm=3000, p_0=6e6)      # SI: rpm, Pa (absolute)
    opt = camless.optimise(prob)                              # an Optimum, validated
    camless.plot(opt, "lift.png")
    camless.write_result("results/3000rpm_6MPa", opt)        # the folder of `camless optimise`

* Problems: :func:`load_problem` reads a TOML problem file into a :class:`Problem` (SI).
* One operating point: :func:`simulate` runs a current command ("step", a CSV table or a
  :class:`CurrentTable`) exactly and returns a :class:`CommandRun`; :func:`optimise` solves
  the optimal-control problem, validates it by exact simulation and returns an
  :class:`Optimum`.
* Many operating points: :func:`sweep` (one optimum per speed, warm-started along the speed
  axis, ECU map) returns a :class:`SweepResult`; :func:`required_pressure` (one speed) and
  :func:`pressure_curve` (several) search the lowest supply pressure for a TA/TA_cam target;
  :func:`pareto_front` the front of TA/TA_cam against supply energy per event (a :class:`Front`);
  :func:`least_energy_pressure` the supply pressure with the least energy per event at a target
  TA/TA_cam (a :class:`LeastEnergy`).
* Robustness: :func:`robustness_block` runs a current table on samples of the problem's
  scheduled [uncertainty] (the block ``optimise`` and ``sweep`` results carry; set it on an
  :class:`Optimum` as ``opt.robustness`` before :func:`write_result`); :func:`robust_optimise`
  designs one table for the nominal drive and the worst drives of a spread (a
  :class:`RobustOptimum`), :func:`price_of_robustness` what that costs in time-area over a range
  of spreads and how wide a spread an open-loop table holds (a :class:`Price`), and
  :func:`held_tolerances` how far each declared input may move alone before a table (or a
  controller in the loop) lands hard (a :class:`Tolerances`); :func:`identify` fits a drive's
  declared inputs to its recorded cycles (:class:`Record`) and returns an
  :class:`Identification` (the identified drive and the command for it).
* Feedback: :func:`design_controller` designs the sampled position feedback around an
  :class:`Optimum` (TV-LQR and Kalman filter, a :class:`Design`), :func:`simulate_closed_loop`
  runs it in the exact simulator on any drive, :func:`closed_loop` does both with a Monte Carlo
  (the work of ``optimise --closed-loop``).
* Cycle-to-cycle adaptation: :func:`adapt` runs the landing-timing law (:class:`Law`) over a
  drifting drive (:class:`Drift`) and returns an :class:`Adaptation`.
* Strategies compared: :func:`compare` runs open-loop tables, controllers in the loop and the
  adaptation (each a :class:`Strategy`) on the same drawn drives and returns a
  :class:`Comparison`.
* Map sets: :func:`run_map_set` runs one sweep per value of a :class:`MapAxis`; over oil
  temperature :func:`run_oil_sweep` (:func:`oil_axis`), with the controller's table between two
  temperature maps, :func:`interpolate_maps` / :func:`interpolate_tables`; over supply pressure
  :func:`supply_pressure_axis`.
* Results: :func:`write_result` writes a result folder, :func:`plot` a figure.
* Errors: every user-facing error is a :class:`CamlessError` (:class:`InputError`,
  :class:`InfeasibleError`, :class:`SolverError`, :class:`ValidationFailed`) with one message
  and an exit code.
"""

import camless._threads  # noqa: F401  (first: the BLAS thread count, before any solver loads)
from camless.campaigns.adaptation import Adaptation, Drift, Law, adapt
from camless.campaigns.closed_loop import ClosedLoopResult, closed_loop
from camless.campaigns.comparison import Comparison, Strategy, compare
from camless.campaigns.least_energy import LeastEnergy, least_energy_pressure
from camless.campaigns.map_sets import MapAxis, run_map_set, supply_pressure_axis
from camless.campaigns.oil_maps import interpolate_maps, interpolate_tables, oil_axis, run_oil_sweep
from camless.campaigns.pareto import Front, pareto_front
from camless.campaigns.pressure import pressure_curve, required_pressure
from camless.campaigns.robust_price import Price, price_of_robustness
from camless.campaigns.sweep import SweepResult
from camless.campaigns.sweep import run_sweep as sweep
from camless.control.design import Design
from camless.control.design import design as design_controller
from camless.control.loop import simulate as simulate_closed_loop
from camless.errors import CamlessError, InfeasibleError, InputError, SolverError, ValidationFailed
from camless.io.report import plot, write_result
from camless.optimisation.ocp import OcpResult
from camless.optimisation.pipeline import DEFAULT_SAMPLE, Optimum, optimise
from camless.optimisation.validate import Validation
from camless.problem.parameters import Problem, load_problem
from camless.robustness.block import robustness_block
from camless.robustness.design import RobustOptimum, robust_optimise
from camless.robustness.identify import Identification, Record, identify, simulated_record
from camless.robustness.tolerance import Tolerances, held_tolerances
from camless.simulation.baseline import StepBaseline
from camless.simulation.current import CurrentTable
from camless.simulation.run import CommandRun
from camless.simulation.run import simulate_command as simulate
from camless.simulation.simulator import SimResult

__all__ = [
    "MapAxis",
    "DEFAULT_SAMPLE",
    "Adaptation",
    "CamlessError",
    "ClosedLoopResult",
    "CommandRun",
    "Comparison",
    "CurrentTable",
    "Design",
    "Drift",
    "Front",
    "Identification",
    "InfeasibleError",
    "InputError",
    "Law",
    "LeastEnergy",
    "OcpResult",
    "Optimum",
    "Price",
    "Problem",
    "Record",
    "RobustOptimum",
    "SimResult",
    "SolverError",
    "StepBaseline",
    "Strategy",
    "SweepResult",
    "Tolerances",
    "Validation",
    "ValidationFailed",
    "adapt",
    "closed_loop",
    "compare",
    "design_controller",
    "held_tolerances",
    "identify",
    "interpolate_maps",
    "interpolate_tables",
    "least_energy_pressure",
    "load_problem",
    "optimise",
    "plot",
    "pareto_front",
    "pressure_curve",
    "price_of_robustness",
    "required_pressure",
    "robust_optimise",
    "robustness_block",
    "oil_axis",
    "run_map_set",
    "run_oil_sweep",
    "supply_pressure_axis",
    "simulate",
    "simulate_closed_loop",
    "simulated_record",
    "sweep",
    "write_result",
]
