"""Oil properties over temperature, and the drive parameters they change.

Viscosity: ASTM D341 (Walther), ``log10 log10(nu + 0.7) = A - B log10(T)`` with nu in mm^2/s and
T in K, fitted through the declared 40 and 100 C viscosities. Density:
``rho(T) = rho(T_ref) / (1 + alpha (T - T_ref))``. Effective bulk modulus:
``E_c(T) = E_c(T_ref) exp(beta_E (T - T_ref))``.

The oil enters the model only as the [drive] parameters it changes, scaled from the oil
temperature the problem's values are at (docs/robustness.md, "Oil and temperature", gives the
reasons and sources):

* ``C`` (piston viscous friction, shear of the oil film in seal and guide gaps) ~ dynamic
  viscosity mu = rho nu;
* ``k_v`` (piston leakage A <-> B, laminar gap flow) ~ 1 / mu;
* ``c_s`` (effective spool damping: the flow limit of the pilot stage, fed from the supply
  through fixed, turbulent orifices, conductance ~ rho^-1/2) ~ sqrt(rho);
* ``rho`` itself (metering-edge flow ~ rho^-1/2 through the model's K_Q);
* ``E_c`` by its temperature coefficient.

Not scaled: seal and spool stiction ``F_t``, ``F_ts`` (boundary friction of the seal material,
declared as uncertain instead), the armature damping ``c_phi`` (a dry torque motor) and the flow
coefficient ``c_q`` (turbulent sharp edges).
"""

from __future__ import annotations

import math
from dataclasses import replace

from camless.errors import InputError
from camless.problem.oil import KELVIN_AT_0C, Oil
from camless.problem.parameters import Problem

WALTHER_SHIFT = 0.7  # mm^2/s, ASTM D341 for nu >= 2 mm^2/s
T_40, T_100 = KELVIN_AT_0C + 40.0, KELVIN_AT_0C + 100.0
OIL_PARAMETERS = ("C", "k_v", "c_s", "rho", "E_c")


def walther_coefficients(nu_40: float, nu_100: float) -> tuple[float, float]:
    """(A, B) of the Walther equation through nu_40 and nu_100 [m^2/s]."""
    w40 = math.log10(math.log10(nu_40 * 1e6 + WALTHER_SHIFT))
    w100 = math.log10(math.log10(nu_100 * 1e6 + WALTHER_SHIFT))
    B = (w40 - w100) / (math.log10(T_100) - math.log10(T_40))
    return w40 + B * math.log10(T_40), B


def kinematic_viscosity(oil: Oil, T: float) -> float:
    """Kinematic viscosity [m^2/s] at temperature T [K] (ASTM D341)."""
    A, B = walther_coefficients(oil.nu_40, oil.nu_100)
    return (10.0**10.0 ** (A - B * math.log10(T)) - WALTHER_SHIFT) * 1e-6


def density_ratio(oil: Oil, T_from: float, T_to: float) -> float:
    """rho(T_to) / rho(T_from) by the volumetric thermal expansion."""
    a, T0 = oil.thermal_expansion, oil.T_ref
    return (1.0 + a * (T_from - T0)) / (1.0 + a * (T_to - T0))


def parameter_factors(oil: Oil, T_from: float, T_to: float) -> dict[str, float]:
    """Factor on each oil-dependent drive parameter from oil temperature T_from to T_to [K]."""
    r_rho = density_ratio(oil, T_from, T_to)
    r_mu = r_rho * kinematic_viscosity(oil, T_to) / kinematic_viscosity(oil, T_from)
    return {
        "C": r_mu,
        "k_v": 1.0 / r_mu,
        "c_s": math.sqrt(r_rho),
        "rho": r_rho,
        "E_c": math.exp(oil.E_c_temperature_coefficient * (T_to - T_from)),
    }


def at_temperature(prob: Problem, T: float) -> Problem:
    """The problem with its oil at temperature T [K]: the oil-dependent [drive] values scaled
    from the temperature they are at now. InputError if the file declares no [oil]."""
    oil = prob.oil
    if oil is None:
        raise InputError(
            "the problem file declares no [oil] table, so its drive cannot be moved "
            "to another oil temperature",
            prob.path,
            "add an [oil] table, see problems/intake_4ws2em10.toml",
        )
    if T == oil.temperature:
        return prob
    f = parameter_factors(oil, oil.temperature, T)
    drive = dict(prob.drive)
    for k, factor in f.items():
        drive[k] *= factor
    return replace(prob, drive=drive, oil=replace(oil, temperature=float(T)))


def oil_summary(prob: Problem) -> dict | None:
    """The oil state for a summary: temperature, viscosity, density (None without [oil])."""
    oil = prob.oil
    if oil is None:
        return None
    return dict(
        temperature_C=oil.temperature_C,
        T_ref_C=oil.T_ref - KELVIN_AT_0C,
        nu_m2ps=kinematic_viscosity(oil, oil.temperature),
        rho_kgpm3=prob.drive["rho"],
        E_c_Pa=prob.drive["E_c"],
    )
