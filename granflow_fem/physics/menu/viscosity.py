"""The viscosity family: f2(nu, nu0), the shear viscosity per sqrt(T*), and the bulk viscosity.

OpenFOAM v1912's viscosityModel gives the kinetic part of nut = d sqrt(Theta) [bracket] [m^2/s]
(kinematic, the phase's mu/rho with the solids fraction in it); the stress is rho nut 2D, so in
the chute's scaling f2 = bracket.  Its bulk viscosity lambda = (4/3) alpha^2 d g0 (1 + e)
sqrt(Theta)/sqrt(pi) is no selectable model (kineticTheoryModel.C 378, 525): every OpenFOAM
viscosity here carries it as bulk_viscosity = (4/3) (1 + e) nu^2 g0/sqrt(pi).
"""

from __future__ import annotations

import math

from ..closures import SQRT_PI, ClosureSet
from .base import MenuClosure


def _collisional(nu, g, e):
    """The collisional part common to OpenFOAM's viscosities, (4/5) nu^2 g0 (1 + e)/sqrt(pi)."""
    return 0.8 * nu**2 * g * (1.0 + e) / SQRT_PI


def hrenya_sinclair_lambda(self, nu):
    """Hrenya & Sinclair's mean-free-path factor 1 + (d/L)/(6 sqrt(2) (nu + 1e-5))."""
    return 1.0 + 1.0 / (6.0 * math.sqrt(2.0) * (nu + 1e-5) * self.constants["L_over_d"])


def openfoam_bulk_viscosity(self, nu, nu0):
    """mu_b = (4/3) (1 + e) nu^2 g0/sqrt(pi), the paper's (8/(3 sqrt(pi))) nu^2 g0 at e = 1.

    OpenFOAM kineticTheoryModel.C 525 (lambda); Lun et al. (1984)."""
    return 4.0 / 3.0 * (1.0 + self.constants["e"]) * nu**2 * self.g0(nu, nu0) / SQRT_PI


def anderson_jackson(self, nu, nu0):
    """f2 = (5 sqrt(pi)/72) [(1 + 8/5 nu g0)^2/g0 + 768/(25 pi) nu^2 g0], bulk (8/(3 sqrt(pi)))
    nu^2 g0.

    Anderson & Jackson (1992) eqs. (4)-(5) with eta = 1; Lun et al. (1984)."""
    return ClosureSet.f2(self, nu, nu0)


def gidaspow(self, nu, nu0):
    """f2 = (4/5) nu^2 g0 (1+e)/sqrt(pi) + (1/15) sqrt(pi) g0 (1+e) nu^2 + (1/6) sqrt(pi) nu
    + (10/96) sqrt(pi)/((1+e) g0); at e = 1 the paper's f2 with 5 sqrt(pi)/96 for 5 sqrt(pi)/72.

    Gidaspow (1994), Multiphase Flow and Fluidization, Academic Press, ch. 9; OpenFOAM
    viscosityModel/Gidaspow/GidaspowViscosity.C 79-85."""
    e, g = self.constants["e"], self.g0(nu, nu0)
    return (_collisional(nu, g, e) + SQRT_PI / 15.0 * g * (1.0 + e) * nu**2
            + SQRT_PI / 6.0 * nu + 10.0 / 96.0 * SQRT_PI / ((1.0 + e) * g))


def syamlal(self, nu, nu0):
    """f2 = (4/5) nu^2 g0 (1+e)/sqrt(pi) + (1/15) sqrt(pi) g0 (1+e)(3e-1) nu^2/(3-e)
    + (1/6) sqrt(pi) nu/(3-e).

    Syamlal, Rogers & O'Brien (1993), MFIX theory guide, DOE/METC-94/1004; OpenFOAM
    viscosityModel/Syamlal/SyamlalViscosity.C 79-84."""
    e, g = self.constants["e"], self.g0(nu, nu0)
    return (_collisional(nu, g, e)
            + SQRT_PI / 15.0 * g * (1.0 + e) * (3.0 * e - 1.0) * nu**2 / (3.0 - e)
            + SQRT_PI / 6.0 * nu / (3.0 - e))


def hrenya_sinclair(self, nu, nu0):
    """f2 = Syamlal's collisional terms + (1/6) sqrt(pi) nu (l/2 + (3e-1)/4)/((3-e) l/2)
    + (10/96) sqrt(pi)/((1+e)(3-e)/2 g0 l), l = 1 + (d/L)/(6 sqrt(2)(nu + 1e-5)).

    Hrenya & Sinclair (1997), AIChE J. 43, 853; OpenFOAM
    viscosityModel/HrenyaSinclair/HrenyaSinclairViscosity.C 87-99."""
    e, g, lam = self.constants["e"], self.g0(nu, nu0), hrenya_sinclair_lambda(self, nu)
    return (_collisional(nu, g, e)
            + SQRT_PI / 15.0 * g * (1.0 + e) * (3.0 * e - 1.0) * nu**2 / (3.0 - e)
            + SQRT_PI / 6.0 * nu * (0.5 * lam + 0.25 * (3.0 * e - 1.0)) / (0.5 * (3.0 - e) * lam)
            + 10.0 / 96.0 * SQRT_PI / ((1.0 + e) * 0.5 * (3.0 - e) * g * lam))


def none(self, nu, nu0):
    """f2 = 0: no kinetic viscosity.

    OpenFOAM viscosityModel/none/noneViscosity.C 68."""
    return 0.0 * nu


L_OVER_D = "L/d = 10 (HRENYA_SINCLAIR_L_OVER_D, about Table 3's depth; OpenFOAM's L is a length " \
    "of the flow, here fixed, not the layer's depth)"
ENTRIES = (
    MenuClosure("viscosity", "AndersonJackson",
                {"f2": anderson_jackson, "bulk_viscosity": ClosureSet.bulk_viscosity},
                default=True),
    MenuClosure("viscosity", "Gidaspow",
                {"f2": gidaspow, "bulk_viscosity": openfoam_bulk_viscosity}, ("e",),
                openfoam="nut"),
    MenuClosure("viscosity", "Syamlal",
                {"f2": syamlal, "bulk_viscosity": openfoam_bulk_viscosity}, ("e",),
                openfoam="nut"),
    MenuClosure("viscosity", "HrenyaSinclair",
                {"f2": hrenya_sinclair, "bulk_viscosity": openfoam_bulk_viscosity},
                ("e", "L_over_d"), openfoam="nut", chute=L_OVER_D),
    MenuClosure("viscosity", "none", {"f2": none, "bulk_viscosity": openfoam_bulk_viscosity},
                ("e",), openfoam="nut",
                refused="refused on the chute: without a kinetic viscosity the 1-D model has no "
                      "shear rate (f2 sqrt(T*) du~/dy~ carries the sheared layer's stress)"),
)


def nut_kinetic(cs: ClosureSet, case: dict, alpha, Theta):
    """OpenFOAM's kinetic part of nut [m^2/s]: d sqrt(Theta) f2(alpha) (kineticTheoryModel.C 520)."""
    return case["d"] * Theta**0.5 * cs.f2(alpha, case["alphaMax"])


def bulk_lambda(cs: ClosureSet, case: dict, alpha, Theta):
    """OpenFOAM's lambda field [m^2/s]: d sqrt(Theta) mu_b(alpha) (kineticTheoryModel.C 525)."""
    return case["d"] * Theta**0.5 * cs.bulk_viscosity(alpha, case["alphaMax"])
