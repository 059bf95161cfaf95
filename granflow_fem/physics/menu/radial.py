"""The radial family: g0(nu, nu0), the radial distribution function at contact.

OpenFOAM v1912's radialModel (``radialModel/<Name>/<Name>Radial.C``) has CarnahanStarling,
LunSavage and SinclairJackson; OpenFOAM passes alpha, alphaMinFriction and alphaMax, the chute
nu and its packing limit nu0 (OpenFOAM's alphaMax) and, for SinclairJackson's cap, nu_min
(OpenFOAM's alphaMinFriction) from the run's parameters.  OpenFOAM's field: gs0 = g0(alpha).
"""

from __future__ import annotations

from ..closures import ClosureSet, backend
from .base import MenuClosure

TORQUATO_FREEZING = 0.49     # Torquato (1995): the freezing point of hard spheres


def anderson_jackson(self, nu, nu0):
    """g0 = 1/(1 - (nu/nu0)^(1/3)), diverging at the packing limit nu0.

    Lun et al. (1984) as printed in Anderson & Jackson (1992) section 2, after (8); the paper's
    set (OpenFOAM's SinclairJackson without its cap)."""
    return ClosureSet.g0(self, nu, nu0)


def carnahan_starling(self, nu, nu0):
    """g0 = 1/(1 - nu) + 3 nu/(2 (1 - nu)^2) + nu^2/(2 (1 - nu)^3); nu0 does not enter (finite
    at packing: 15.7 at 0.65).

    Carnahan & Starling (1969), J. Chem. Phys. 51, 635 (their equation of state as a contact value); OpenFOAM
    radialModel/CarnahanStarling/CarnahanStarlingRadial.C 80-83."""
    return 1.0 / (1.0 - nu) + 1.5 * nu / (1.0 - nu) ** 2 + 0.5 * nu**2 / (1.0 - nu) ** 3


def lun_savage(self, nu, nu0):
    """g0 = (1 - nu/nu0)^(-5 nu0/2).

    Lun & Savage (1986), Acta Mech. 63, 15; OpenFOAM
    radialModel/LunSavage/LunSavageRadial.C 80."""
    return (1.0 - nu / nu0) ** (-2.5 * nu0)


def sinclair_jackson(self, nu, nu0):
    """g0 = 1/(1 - (min(nu, nu_min)/nu0)^(1/3)): the paper's g0 frozen above the onset of
    friction nu_min (OpenFOAM's alphaMinFriction).

    Sinclair & Jackson (1989), AIChE J. 35, 1473; OpenFOAM
    radialModel/SinclairJackson/SinclairJacksonRadial.C 79 (the cap at alphaMinFriction)."""
    nu_min = self.constants["nu_min"]
    capped = backend(nu).where(nu < nu_min, nu, nu_min)
    return 1.0 / (1.0 - (capped / nu0) ** (1.0 / 3.0))


def ma_ahmadi(self, nu, nu0):
    """g0 = (1 + 2.5 nu + 4.5904 nu^2 + 4.515439 nu^3)/(1 - (nu/nu0)^3)^0.67802.

    Ma & Ahmadi (1986), J. Chem. Phys. 84, 3449, their fit of the contact value to molecular
    dynamics up to random close packing (here nu0); not in OpenFOAM."""
    return (1.0 + 2.5 * nu + 4.5904 * nu**2 + 4.515439 * nu**3) \
        / (1.0 - (nu / nu0) ** 3) ** 0.67802


def torquato(self, nu, nu0):
    """g0 = (1 - nu/2)/(1 - nu)^3 below the freezing point nu_f = 0.49, above it
    g0(nu_f) (nu0 - nu_f)/(nu0 - nu), diverging at nu0 (Torquato's random close packing).

    Torquato (1995), Phys. Rev. E 51, 3170 (the fluid branch is Carnahan & Starling's); not
    in OpenFOAM."""
    nf = TORQUATO_FREEZING
    fluid = (1.0 - 0.5 * nu) / (1.0 - nu) ** 3
    frozen = (1.0 - 0.5 * nf) / (1.0 - nf) ** 3 * (nu0 - nf) / (nu0 - nu)
    return backend(nu).where(nu < nf, fluid, frozen)


def percus_yevick(self, nu, nu0):
    """g0 = (1 + nu/2)/(1 - nu)^2; nu0 does not enter.

    The contact value of the Percus-Yevick solution for hard spheres, Wertheim (1963), Phys.
    Rev. Lett. 10, 321, and Thiele (1963), J. Chem. Phys. 39, 474; not in OpenFOAM."""
    return (1.0 + 0.5 * nu) / (1.0 - nu) ** 2


ENTRIES = (
    MenuClosure("radial", "AndersonJackson", {"g0": anderson_jackson}, default=True),
    MenuClosure("radial", "CarnahanStarling", {"g0": carnahan_starling}, openfoam="gs0"),
    MenuClosure("radial", "LunSavage", {"g0": lun_savage}, openfoam="gs0"),
    MenuClosure("radial", "SinclairJackson", {"g0": sinclair_jackson}, ("nu_min",),
                openfoam="gs0"),
    MenuClosure("radial", "MaAhmadi", {"g0": ma_ahmadi}),
    MenuClosure("radial", "Torquato", {"g0": torquato}),
    MenuClosure("radial", "PercusYevick", {"g0": percus_yevick}),
)


def gs0(cs: ClosureSet, case: dict, alpha):
    """OpenFOAM's gs0 field: g0(max(alpha, 0), alphaMax) (kineticTheoryModel.C 368)."""
    return cs.g0(backend(alpha).max0(alpha), case["alphaMax"])
