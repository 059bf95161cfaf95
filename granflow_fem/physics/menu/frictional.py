"""The frictional family: the frictional normal stress N_f* and its shear part.

OpenFOAM v1912's frictionalStressModel gives a frictional pressure pf [Pa] and a frictional
viscosity nuFric [m^2/s] = (shear stress)/(rho |2D|); in the chute's scaling
N_f* = pf/(rho_p g d cos theta).  How the shear part enters the chute: as the Coulomb yield
stress N_f* sin(phi) of eq. (13) (``yield_stress``, kept from the paper for every model here).
For Schaeffer and JohnsonJacksonSchaeffer that is exactly OpenFOAM's stress in the chute's
simple shear (nuFric = pf sin(phi)/(2 rho sqrt(D':D'/2)) gives rho nuFric du/dy = pf sin(phi)).
JohnsonJackson's nuFric = 0.5 [s] pf sin(phi)/rho is a viscosity independent of the strain
rate (its stress pf sin(phi) |du/dy| x 0.5 s), which no Coulomb law equals: on the chute it
enters as JohnsonJacksonSchaeffer does, with its pf and Coulomb's stress (documented in
docs/closures.md; the difference is in the metadata's ``chute`` note, not silent).
"""

from __future__ import annotations

import math

import numpy as np

from ..closures import ClosureSet, backend
from .base import MenuClosure

SCHAEFFER_PF_PA = 1e24        # Schaeffer's pf coefficient in OpenFOAM [Pa]
SCHAEFFER_EXPONENT = 10.0     # and its exponent
SMALL = 1e-15                 # OpenFOAM's SMALL (double)


def anderson_jackson(self, nu, nu0, nu_min, Fr_star, p, n, cos_theta, p_f):
    """N_f* = p_f Fr* (nu - nu_min)^p/(cos(theta) (nu0 - nu)^n) for nu > nu_min, shear
    N_f* sin(phi).

    Anderson & Jackson (1992) eqs. (13)-(14) scaled as (A21); Johnson, Nott & Jackson (1990)."""
    return ClosureSet.frictional_normal_stress(self, nu, nu0, nu_min, Fr_star, p, n,
                                               cos_theta, p_f)


def johnson_jackson(self, nu, nu0, nu_min, Fr_star, p, n, cos_theta, p_f):
    """N_f* = p_f Fr* max(nu - nu_min, 0)^p/(cos(theta) max(nu0 - nu, alphaDeltaMin)^n) (OpenFOAM's
    eta, p are the paper's p, n), shear N_f* sin(phi) on the chute.

    Johnson & Jackson (1987), J. Fluid Mech. 176, 67; OpenFOAM
    frictionalStressModel/JohnsonJackson/JohnsonJacksonFrictionalStress.C 94-96 (pf), 130
    (nuFric = 0.5 s pf sin(phi)/rho)."""
    m = backend(nu)
    gap = nu0 - nu
    gap = m.where(gap > self.constants["alpha_delta_min"], gap, self.constants["alpha_delta_min"])
    return p_f * Fr_star * m.max0(nu - nu_min) ** p / (cos_theta * gap**n)


def johnson_jackson_schaeffer(self, nu, nu0, nu_min, Fr_star, p, n, cos_theta, p_f):
    """N_f* as JohnsonJackson's, shear N_f* sin(phi) (Schaeffer's nuFric in simple shear).

    OpenFOAM's combination of Johnson & Jackson (1987) pf with Schaeffer (1987) nuFric,
    frictionalStressModel/JohnsonJacksonSchaeffer/JohnsonJacksonSchaefferFrictionalStress.C
    94-96, 153-164."""
    return johnson_jackson(self, nu, nu0, nu_min, Fr_star, p, n, cos_theta, p_f)


def schaeffer(self, nu, nu0, nu_min, Fr_star, p, n, cos_theta, p_f):
    """N_f* = p_f 1e24 Pa max(nu - nu_min, 0)^10/(rho_p g d cos(theta)) (Fr, p, n and nu0 do not
    enter), shear N_f* sin(phi).

    Schaeffer (1987), J. Differ. Equations 66, 19; OpenFOAM
    frictionalStressModel/Schaeffer/SchaefferFrictionalStress.C 88-90, 143-154."""
    scale = SCHAEFFER_PF_PA / self.constants["pressure_scale_pa"]
    return p_f * scale * backend(nu).max0(nu - nu_min) ** SCHAEFFER_EXPONENT / cos_theta


ENTRIES = (
    MenuClosure("frictional", "AndersonJackson", {"frictional_normal_stress": anderson_jackson},
                default=True),
    MenuClosure("frictional", "JohnsonJackson", {"frictional_normal_stress": johnson_jackson},
                ("alpha_delta_min",), openfoam="nuFric",
                chute="OpenFOAM's nuFric = 0.5 s pf sin(phi)/rho (no strain rate) is not a "
                      "Coulomb law: the chute takes Coulomb's N_f sin(phi) with this pf"),
    MenuClosure("frictional", "Schaeffer", {"frictional_normal_stress": schaeffer},
                ("pressure_scale_pa",), openfoam="nuFric"),
    MenuClosure("frictional", "JohnsonJacksonSchaeffer",
                {"frictional_normal_stress": johnson_jackson_schaeffer}, ("alpha_delta_min",),
                openfoam="nuFric"),
)


def frictional_pressure(cs: ClosureSet, case: dict, alpha):
    """OpenFOAM's pf [Pa] = (rho g d) N_f* with cos(theta) = 1, p_f = 1 and g = 1 (the set's
    pressure_scale_pa = rho d)."""
    scale = case["rho"] * case["d"]
    return scale * cs.frictional_normal_stress(alpha, case["alphaMax"], case["alphaMinFriction"],
                                               case["Fr"] / scale, case["eta"], case["p"],
                                               1.0, 1.0)


def strain_norm(gradU):
    """sqrt(tr(D)^2/3 - II(D)) of D = symm(grad U), per cell of a (N, 9) or (N, 3, 3) array."""
    g = np.asarray(gradU, dtype=float).reshape(-1, 3, 3)
    d = 0.5 * (g + np.swapaxes(g, 1, 2))
    tr = np.trace(d, axis1=1, axis2=2)
    ii = 0.5 * (tr**2 - np.einsum("nij,nji->n", d, d))
    return np.sqrt(np.maximum(tr**2 / 3.0 - ii, 0.0))


def nu_fric(name: str, cs: ClosureSet, case: dict, alpha, gradU):
    """OpenFOAM's nuFric [m^2/s] of the model ``name`` (its pf through ``cs``)."""
    pf = frictional_pressure(cs, case, np.asarray(alpha)) / case["rho"]
    sin_phi = math.sin(math.radians(case["phi"]))
    if name == "JohnsonJackson":
        return 0.5 * pf * sin_phi                       # times 1 s: no strain rate
    return np.where(np.asarray(alpha) > case["alphaMinFriction"],
                    0.5 * pf * sin_phi / (strain_norm(gradU) + SMALL), 0.0)
