"""The pressure family: f1(nu, nu0), the kinetic + collisional normal stress per unit T*.

OpenFOAM v1912's granularPressureModel gives p_s = Theta granularPressureCoeff(alpha) [Pa];
in the chute's scaling f1 = granularPressureCoeff/rho_p, and p_s/(rho_p g d cos theta) = f1 T*.
How it enters: the chute's normal balance (A1) and the pressure work hold f1 T* itself;
OpenFOAM's momentum equation sees only pPrime = Theta d(coeff)/d(alpha) (the pressure's
derivative in alpha at fixed Theta, kineticTheoryModel.C 258-294), no force from grad Theta, and
its Theta equation the coefficient.  The pressure reaches no field OpenFOAM registers.
"""

from __future__ import annotations

from ..closures import ClosureSet
from .base import MenuClosure


def anderson_jackson(self, nu, nu0):
    """f1 = nu (1 + 4 nu g0), Lun's with eta = (1 + e)/2 set to 1.

    Anderson & Jackson (1992) eqs. (4)-(5) with eta = 1 (section 2); Lun et al. (1984), J.
    Fluid Mech. 140, 223."""
    return ClosureSet.f1(self, nu, nu0)


def lun(self, nu, nu0):
    """f1 = nu (1 + 2 (1 + e) nu g0), i.e. nu (1 + 4 eta nu g0) with eta = (1 + e)/2.

    Lun et al. (1984), J. Fluid Mech. 140, 223; OpenFOAM
    granularPressureModel/Lun/LunPressure.C 81 (coefficient rho alpha (1 + 2 (1 + e) alpha g0))."""
    return nu * (1.0 + 2.0 * (1.0 + self.constants["e"]) * nu * self.g0(nu, nu0))


def syamlal_rogers_obrien(self, nu, nu0):
    """f1 = 2 (1 + e) nu^2 g0: Lun's without the kinetic part nu.

    Syamlal, Rogers & O'Brien (1993), MFIX documentation, theory guide, DOE/METC-94/1004;
    OpenFOAM granularPressureModel/SyamlalRogersOBrien/SyamlalRogersOBrienPressure.C 84."""
    return 2.0 * (1.0 + self.constants["e"]) * nu**2 * self.g0(nu, nu0)


PRESSURE_ENTERS = ("the normal balance (A1) holds f1 T* itself; OpenFOAM's momentum equation "
                   "only its alpha-derivative at fixed Theta (pPrime)")
ENTRIES = (
    MenuClosure("pressure", "AndersonJackson", {"f1": anderson_jackson}, default=True),
    MenuClosure("pressure", "Lun", {"f1": lun}, ("e",), chute=PRESSURE_ENTERS),
    MenuClosure("pressure", "SyamlalRogersOBrien", {"f1": syamlal_rogers_obrien}, ("e",),
                chute=PRESSURE_ENTERS),
)


def granular_pressure_coeff(cs: ClosureSet, case: dict, alpha):
    """OpenFOAM's granularPressureCoeff [kg/m^3]: rho f1(alpha) (p_s = Theta times it)."""
    return case["rho"] * cs.f1(alpha, case["alphaMax"])
