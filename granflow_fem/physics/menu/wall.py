"""The wall family: the wall laws at the plane, slip (17) and pseudo-thermal energy flux (18).

OpenFOAM v1912 has them as boundary conditions: JohnsonJacksonParticleSlip on the particle
velocity, JohnsonJacksonParticleTheta on Theta; each replaces part of the paper's wall, so both
can be selected together (``wall=JohnsonJacksonParticleSlip,wall=JohnsonJacksonParticleTheta``).
"""

from __future__ import annotations

import numpy as np

from ..closures import ClosureSet
from .base import MenuClosure
from .frictional import SMALL


def anderson_jackson(self, nu, nu0, specularity):
    """S_w = phi' (pi sqrt(3)/(6 nu0)) nu g0 sqrt(T*) u~ + N_f tan(delta_w); -n.q = (pi sqrt(3)/
    (6 nu0)) nu g0 [phi' u~^2 - (3/2)(1 - e_w^2) T*] sqrt(T*).

    Anderson & Jackson (1992) eqs. (17)-(19) with a = c = pi/(6 nu0); Johnson & Jackson (1987),
    J. Fluid Mech. 176, 67."""
    return ClosureSet.wall_slip(self, nu, nu0, specularity)


def johnson_jackson_slip(self, nu, nu0, specularity):
    """S_w = phi' (pi sqrt(3)/(6 nu0)) nu g0 sqrt(T*) u~, without wall friction N_f tan(delta_w).

    Johnson & Jackson (1987); OpenFOAM derivedFvPatchFields/JohnsonJacksonParticleSlip/
    JohnsonJacksonParticleSlipFvPatchVectorField.C 222-232 (a partialSlip with
    c = pi alpha g0 phi' sqrt(3 Theta)/(6 nu_kinetic alphaMax))."""
    return ClosureSet.wall_slip(self, nu, nu0, specularity)


def no_wall_friction(self, N_f, delta):
    """No Coulomb friction at the wall (OpenFOAM's partialSlip has none).

    OpenFOAM JohnsonJacksonParticleSlipFvPatchVectorField.C 222-232."""
    return 0.0 * N_f


def johnson_jackson_theta(self, nu, nu0, T, u, specularity, e_w):
    """-n.q = (pi sqrt(3)/(6 nu0)) nu g0 [phi' u~^2 - (3/2)(1 - e_w^2) T*] sqrt(T*)/rho_p, rho_p
    in kg/m^3: the paper's (18) divided by the particle density, as OpenFOAM divides by kappa,
    which holds it.

    Johnson & Jackson (1987); OpenFOAM derivedFvPatchFields/JohnsonJacksonParticleTheta/
    JohnsonJacksonParticleThetaFvPatchScalarField.C 233-268 (c = pi alpha g0 (1 - e_w^2)
    sqrt(3 Theta)/(4 kappa alphaMax), kappa in kg/(m s))."""
    return ClosureSet.wall_energy_flux(self, nu, nu0, T, u, specularity, e_w) \
        / self.constants["rho_si"]


ENTRIES = (
    MenuClosure("wall", "AndersonJackson",
                {"wall_slip": anderson_jackson, "wall_yield_stress": ClosureSet.wall_yield_stress,
                 "wall_energy_flux": ClosureSet.wall_energy_flux}, default=True),
    MenuClosure("wall", "JohnsonJacksonParticleSlip",
                {"wall_slip": johnson_jackson_slip, "wall_yield_stress": no_wall_friction},
                openfoam="U", chute="no Coulomb wall friction N_f tan(delta_w)"),
    MenuClosure("wall", "JohnsonJacksonParticleTheta",
                {"wall_energy_flux": johnson_jackson_theta}, ("rho_si",), openfoam="Theta",
                chute="the wall flux is the paper's / (rho_p in kg/m^3): OpenFOAM's c divides "
                      "by kappa, which includes rho"),
)


def slip_value_fraction(cs: ClosureSet, case: dict, alpha, Theta, nu_kinetic, specularity,
                        delta_coeffs):
    """JohnsonJacksonParticleSlip's valueFraction c/(c + deltaCoeffs) (U_wall = (1 - it)
    U_cell), with c = rho S_w/(rho nu_kinetic U) = wall_slip sqrt(Theta)/nu_kinetic [1/m]
    (OpenFOAM's max(6 nu amax, SMALL) kept)."""
    amax = case["alphaMax"]
    c = cs.wall_slip(alpha, amax, specularity) * np.sqrt(Theta) * 6.0 * amax \
        / np.maximum(6.0 * nu_kinetic * amax, SMALL)
    return c / (c + delta_coeffs)


def theta_wall(cs: ClosureSet, case: dict, alpha, Theta_old, Theta, kappa, U_wall, specularity,
               e_w, delta_coeffs):
    """JohnsonJacksonParticleTheta's wall value: the flux into the material is
    rho sqrt(Theta_old) q(Theta_wall) = kappa (Theta_wall - Theta) deltaCoeffs, q linear in its
    temperature (the closure's wall_energy_flux at T = Theta, u = |U_wall| in SI, times rho; the
    square root at the old cell value, OpenFOAM's patchInternalField at assembly)."""
    amax, rho = case["alphaMax"], case["rho"]
    speed = np.linalg.norm(np.asarray(U_wall), axis=-1)
    gain = rho * np.sqrt(Theta_old) * cs.wall_energy_flux(alpha, amax, 0.0, speed,
                                                          specularity, e_w)
    loss = -rho * np.sqrt(Theta_old) * cs.wall_energy_flux(alpha, amax, 1.0, 0.0,
                                                           specularity, e_w)
    conductance = kappa * delta_coeffs
    return (conductance * Theta + gain) / (conductance + loss)
