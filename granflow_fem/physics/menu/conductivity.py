"""The conductivity family: f3(nu, nu0), the conductivity of pseudo-thermal energy per sqrt(T*).

OpenFOAM v1912's conductivityModel gives kappa = rho d sqrt(Theta) [bracket] [kg/(m s)], the
flux kappa grad Theta; in the chute's scaling f3 = bracket (the paper's flux f3 sqrt(T*) dT*/dy~).
"""

from __future__ import annotations

from ..closures import SQRT_PI, ClosureSet
from .base import MenuClosure
from .viscosity import hrenya_sinclair_lambda


def _collisional(nu, g, e):
    """The collisional part common to OpenFOAM's conductivities, 2 nu^2 g0 (1 + e)/sqrt(pi)."""
    return 2.0 * nu**2 * g * (1.0 + e) / SQRT_PI


def _k(e):
    """Syamlal's and Hrenya & Sinclair's k = 49/16 - 33 e/16."""
    return 49.0 / 16.0 - 33.0 * e / 16.0


def anderson_jackson(self, nu, nu0):
    """f3 = (25 sqrt(pi)/128) [(1 + 12/5 nu g0)^2/g0 + 512/(25 pi) nu^2 g0].

    Anderson & Jackson (1992) eqs. (6)-(7) with eta = 1; Lun et al. (1984)."""
    return ClosureSet.f3(self, nu, nu0)


def gidaspow(self, nu, nu0):
    """f3 = 2 nu^2 g0 (1+e)/sqrt(pi) + (9/8) sqrt(pi) g0 (1+e)/2 nu^2 + (15/16) sqrt(pi) nu
    + (25/64) sqrt(pi)/((1+e) g0); at e = 1 exactly the paper's f3.

    Gidaspow (1994), Multiphase Flow and Fluidization, ch. 9; OpenFOAM
    conductivityModel/Gidaspow/GidaspowConductivity.C 85-91."""
    e, g = self.constants["e"], self.g0(nu, nu0)
    return (_collisional(nu, g, e) + 9.0 / 8.0 * SQRT_PI * g * 0.5 * (1.0 + e) * nu**2
            + 15.0 / 16.0 * SQRT_PI * nu + 25.0 / 64.0 * SQRT_PI / ((1.0 + e) * g))


def syamlal(self, nu, nu0):
    """f3 = 2 nu^2 g0 (1+e)/sqrt(pi) + (9/8) sqrt(pi) g0 (1+e)^2/4 (2e-1) nu^2/k
    + (15/32) sqrt(pi) nu/k, k = 49/16 - 33e/16.

    Syamlal, Rogers & O'Brien (1993), MFIX theory guide; OpenFOAM
    conductivityModel/Syamlal/SyamlalConductivity.C 85-91."""
    e, g = self.constants["e"], self.g0(nu, nu0)
    return (_collisional(nu, g, e)
            + 9.0 / 8.0 * SQRT_PI * g * 0.25 * (1.0 + e) ** 2 * (2.0 * e - 1.0) * nu**2 / _k(e)
            + 15.0 / 32.0 * SQRT_PI * nu / _k(e))


def hrenya_sinclair(self, nu, nu0):
    """f3 = Syamlal's collisional terms + (15/16) sqrt(pi) nu (e^2/2 + e/4 - 3/4 + l)/(k l)
    + (25/64) sqrt(pi)/((1+e) k l g0), l = 1 + (d/L)/(6 sqrt(2)(nu + 1e-5)).

    Hrenya & Sinclair (1997), AIChE J. 43, 853; OpenFOAM
    conductivityModel/HrenyaSinclair/HrenyaSinclairConductivity.C 88-102."""
    e, g, lam = self.constants["e"], self.g0(nu, nu0), hrenya_sinclair_lambda(self, nu)
    k = _k(e)
    return (_collisional(nu, g, e)
            + 9.0 / 8.0 * SQRT_PI * g * 0.25 * (1.0 + e) ** 2 * (2.0 * e - 1.0) * nu**2 / k
            + 15.0 / 16.0 * SQRT_PI * nu * (0.5 * e**2 + 0.25 * e - 0.75 + lam) / (k * lam)
            + 25.0 / 64.0 * SQRT_PI / ((1.0 + e) * k * lam * g))


ENTRIES = (
    MenuClosure("conductivity", "AndersonJackson", {"f3": anderson_jackson}, default=True),
    MenuClosure("conductivity", "Gidaspow", {"f3": gidaspow}, ("e",), openfoam="kappa"),
    MenuClosure("conductivity", "Syamlal", {"f3": syamlal}, ("e",), openfoam="kappa"),
    MenuClosure("conductivity", "HrenyaSinclair", {"f3": hrenya_sinclair}, ("e", "L_over_d"),
                openfoam="kappa", chute="L/d = 10 (HRENYA_SINCLAIR_L_OVER_D)"),
)


def kappa(cs: ClosureSet, case: dict, alpha, Theta):
    """OpenFOAM's kappa [kg/(m s)]: rho d sqrt(Theta) f3(alpha) (kineticTheoryModel.C 430)."""
    return case["rho"] * case["d"] * Theta**0.5 * cs.f3(alpha, case["alphaMax"])
