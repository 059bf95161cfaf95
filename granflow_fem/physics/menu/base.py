"""What every entry of the closure menu is: :class:`MenuClosure`, and the constants it binds.

A menu closure is one named model of one family (radial, pressure, viscosity, conductivity,
frictional, wall) as the closure methods of :class:`granflow_fem.physics.closures.ClosureSet`
it puts in place of the paper's, in the chute's scaling (stresses / (rho_p g d cos theta),
T* = T/(g d cos theta), lengths / d).  The first function of ``methods`` carries the docstring
the menu lists: its first paragraph is the formula, its second the source and equation.

The paper's closures have no restitution coefficient outside the dissipation (eta = 1,
section 2); a closure of a CFD code has, and some have a constant of their own (the onset of
friction in SinclairJackson's cap, the particle density in JohnsonJacksonParticleTheta).  Such
a closure reads them from ``self.constants`` (:data:`BOUND`), which the selection fills from
the run's parameters once, when the set is made: a run that continues in one of them is refused
(:func:`granflow_fem.physics.menu.bound_parameters`).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Callable

# the constants a menu closure may read from self.constants, by name: what each is, in the
# chute's scaling, and the Parameters field it comes from
BOUND: dict[str, str] = {
    "e": "the particle-particle restitution coefficient e (Parameters.e)",
    "nu_min": "the volume fraction where friction sets in, OpenFOAM's alphaMinFriction "
              "(Parameters.nu_min)",
    "rho_si": "the particle density in kg/m^3 as a number (Parameters.rho_p)",
    "pressure_scale_pa": "rho_p g d in Pa as a number, the chute's stress scale over "
                         "cos(theta) (Parameters.rho_p, g, d)",
    "L_over_d": "Hrenya & Sinclair's length L over d (HRENYA_SINCLAIR_L_OVER_D, no parameter)",
    "alpha_delta_min": "OpenFOAM's alphaDeltaMin, the least nu0 - nu in JohnsonJackson's pf "
                       "(ALPHA_DELTA_MIN, no parameter)",
}
# the Parameters fields each constant is made from
BOUND_FROM: dict[str, tuple[str, ...]] = {
    "e": ("e",), "nu_min": ("nu_min",), "rho_si": ("rho_p",),
    "pressure_scale_pa": ("rho_p", "g", "d"), "L_over_d": (), "alpha_delta_min": ()}
HRENYA_SINCLAIR_L_OVER_D = 10.0    # L/d on the chute: about Table 3's depth h/d = 9.89
ALPHA_DELTA_MIN = 0.05             # OpenFOAM's alphaDeltaMin of its tutorials (and the probe)


@dataclass(frozen=True)
class MenuClosure:
    """One model of a family of the menu.

    Attributes:
        family: radial, pressure, viscosity, conductivity, frictional or wall.
        name: the model's name: OpenFOAM's where OpenFOAM has it (its keyword in
            turbulenceProperties or the boundary condition's type), else its authors'.
        methods: the closures of :data:`granflow_fem.physics.closures.CLOSURES` it replaces,
            each a function taking the set first (``self.g0``, ``self.constants``).
        binds: the constants of :data:`BOUND` it reads.
        openfoam: the field OpenFOAM registers that it gives (gs0, nut, kappa, nuFric, ...),
            or None for a closure that is not OpenFOAM's or reaches no registered field.
        chute: how the closure enters the 1-D chute where that differs from what the CFD code
            does with it (empty: it enters as the code uses it).
        refused: why the chute cannot use it (empty: it can); it is listed for the comparison.
        default: part of the paper's set.
    """

    family: str
    name: str
    methods: dict[str, Callable]
    binds: tuple[str, ...] = ()
    openfoam: str | None = None
    chute: str = ""
    refused: str = ""
    default: bool = False

    def _paragraphs(self) -> list[str]:
        doc = inspect.getdoc(next(iter(self.methods.values()))) or ""
        return [" ".join(p.split()) for p in doc.split("\n\n")]

    @property
    def formula(self) -> str:
        """The closure's formula (its docstring's first paragraph)."""
        return self._paragraphs()[0]

    @property
    def source(self) -> str:
        """Its source and equation (the docstring's second paragraph)."""
        parts = self._paragraphs()
        return parts[1] if len(parts) > 1 else ""

    def row(self) -> dict:
        """The menu's listing of it (``granflow closures``)."""
        return {"family": self.family, "name": self.name, "formula": self.formula,
                "source": self.source, "replaces": list(self.methods), "binds": list(self.binds),
                "openfoam_field": self.openfoam, "chute": self.chute or self.refused,
                "usable": not self.refused, "default": self.default}
