"""The menu's OpenFOAM-named closures in OpenFOAM's dimensional form: the fields that
twoPhaseEulerFoam's kineticTheory model writes (gs0, kappa, lambda, nut, nuFric and the
Johnson-Jackson wall values), from OpenFOAM's inputs (alpha, Theta [m^2/s^2], grad U [1/s])
and constants (rho, d, e, alphaMax, alphaMinFriction, Fr, eta, p, phi [deg], alphaDeltaMin,
L, maxNut: the keys of ``kineticTheoryCoeffs`` and of benchmarks/openfoam/reference.json).

Every field is the chute-scaled closure times its scale, evaluated on a set whose constants
are OpenFOAM's (:func:`case_set`), so that comparing these fields with OpenFOAM's checks the
closures the chute uses.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..closures import ClosureSet
from . import MENU, bind, conductivity, frictional, radial, viscosity, wall

# OpenFOAM's model keywords (turbulenceProperties) -> the menu's families
KEYWORDS: dict[str, str] = {"radialModel": "radial", "granularPressureModel": "pressure",
                            "viscosityModel": "viscosity", "conductivityModel": "conductivity",
                            "frictionalStressModel": "frictional"}


def case_constants(case: Mapping[str, float]) -> dict[str, float]:
    """The menu's constants for OpenFOAM's: pressure_scale_pa = rho d (g = 1, see
    :func:`granflow_fem.physics.menu.frictional.frictional_pressure`)."""
    return {"e": case["e"], "nu_min": case["alphaMinFriction"], "rho_si": case["rho"],
            "pressure_scale_pa": case["rho"] * case["d"], "L_over_d": case["L"] / case["d"],
            "alpha_delta_min": case["alphaDeltaMin"]}


def case_set(models: Mapping[str, str], case: Mapping[str, float],
             walls: tuple[str, ...] = ()) -> ClosureSet:
    """The closure set of an OpenFOAM run's models ({"radialModel": "SinclairJackson", ...})
    and wall conditions, with OpenFOAM's constants."""
    chosen = [MENU[KEYWORDS[k]][name] for k, name in models.items()]
    chosen += [MENU["wall"][name] for name in walls]
    return bind(chosen, case_constants(case))


def fields(models: Mapping[str, str], case: Mapping[str, float], alpha, Theta, Theta_old,
           gradU) -> dict[str, np.ndarray]:
    """The registered fields of one run: gs0, kappa (at the start-of-step Theta_old, as
    kineticTheoryModel.C 430 has it), lambda, nuFric and nut = nu_kinetic + nuFric with
    OpenFOAM's caps at maxNut (548-550)."""
    cs = case_set(models, case)
    alpha = np.asarray(alpha, dtype=float)
    a = np.maximum(alpha, 0.0)
    Theta, Theta_old = np.asarray(Theta, dtype=float), np.asarray(Theta_old, dtype=float)
    nu_k = np.minimum(viscosity.nut_kinetic(cs, case, a, Theta), case["maxNut"])
    nu_f = np.minimum(frictional.nu_fric(models["frictionalStressModel"], cs, case, alpha,
                                         gradU), case["maxNut"] - nu_k)
    return {"gs0": radial.gs0(cs, case, a), "kappa": conductivity.kappa(cs, case, a, Theta_old),
            "lambda": viscosity.bulk_lambda(cs, case, a, Theta), "nuFric": nu_f,
            "nut": nu_k + nu_f}


def wall_fields(models: Mapping[str, str], case: Mapping[str, float], rec: Mapping) -> dict:
    """The Johnson-Jackson wall conditions of one wall run of reference.json: the slip's
    valueFraction (from the previous step's wall alpha, Theta and our kinetic viscosity there)
    and Theta_wall - Theta_cell (from this step's wall alpha, kappa and velocity and the cells'
    old and new Theta)."""
    cs = case_set(models, case, ("JohnsonJacksonParticleSlip", "JohnsonJacksonParticleTheta"))
    w, prev = rec["wall"], rec["previous"]["wall"]
    spec, delta = rec["specularityCoefficient"], rec["deltaCoeff"]
    a_prev, theta_prev = np.asarray(prev["alpha"]), np.asarray(prev["Theta"])
    nu_k = viscosity.nut_kinetic(cs, case, a_prev, theta_prev)
    vf = wall.slip_value_fraction(cs, case, np.asarray(w["alpha"]), theta_prev, nu_k, spec, delta)
    theta_cell = np.asarray(rec["Theta"])
    t_wall = wall.theta_wall(cs, case, np.asarray(w["alpha"]), np.asarray(rec["previous"]["Theta"]),
                             theta_cell, np.asarray(w["kappa"]), w["U"], spec,
                             rec["restitutionCoefficient"], delta)
    return {"U slip valueFraction": vf, "Theta wall - cell": t_wall - theta_cell}
