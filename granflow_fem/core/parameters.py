"""Physical parameters of a chute flow, their validation and the dimensionless groups.

Dimensional inputs follow the paper's Table 1 (cgs).  SI input is converted once, here, at the
boundary of the code; everything downstream is dimensionless (docs/model.md §1):

    A = h/d,  B = tan(theta),  C = 1 - e_w^2,  D = phi',  Fr* = Fr / (rho_p g d)     (A8, A21b)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .errors import ParameterError

THEORIES = {"collisional": 0.0, "frictional-collisional": 1.0}
FRICTION_LAWS = ("inverse", "regularized")
# default width eps of each friction law: the inverse law's error is O(eps^2) with a large
# constant (the plug is cold, so its creep rate eps^2 N^2/(f2 sqrt(T*) ...) is amplified):
# mdot* at Table 3 moves 6e-6 from eps = 1e-4 to 0, 7e-10 from 1e-6 to 0
DEFAULT_EPS = {"inverse": 1e-6, "regularized": 1e-4}

# cgs value of one SI unit, for the dimensional inputs
_SI_TO_CGS = {"rho_p": 1e-3, "d": 1e2, "Fr": 10.0, "g": 1e2}
UNITS = {
    "cgs": {"rho_p": "g/cm^3", "d": "cm", "Fr": "g/(cm s^2)", "g": "cm/s^2"},
    "si": {"rho_p": "kg/m^3", "d": "m", "Fr": "Pa", "g": "m/s^2"},
}


@dataclass(frozen=True)
class Parameters:
    """Dimensional parameters in cgs units (angles in degrees).

    Attributes:
        theta: inclination of the plane [deg].
        e, e_w: particle-particle and particle-wall restitution coefficients.
        phi, delta: internal and wall friction angles [deg].
        specularity: phi', fraction of tangential momentum a wall collision transfers.
        nu0: maximum (random close packed) volume fraction.
        nu_min: volume fraction at which frictional stress sets in, eq. (14).
        rho_p: particle density [g/cm^3]; d: particle diameter [cm].
        Fr: frictional stress coefficient of eq. (14) [g/(cm s^2)]; p, n: its exponents.
        g: gravity [cm/s^2].
        p_f: scale of every frictional stress (0 collisional, 1 frictional-collisional theory).
        k_surface: exponent of the free-surface load W = (pi/6)(nu_s/nu0)^k (docs/model.md §4).
        friction: form of the Coulomb friction law (docs/model.md §3):
            "inverse" (default) solves the law for the shear rate with the shear stress S as
            an unknown, f2 sqrt(T*) gamma = smax(S - N_f sin phi) - smax(-S - N_f sin phi) with
            the smooth max of width delta = eps (f1 T* + N_f): a locked layer moves at
            O(eps^2); "regularized" is the forward law S = f2 sqrt(T*) gamma
            + N_f sin(phi) gamma/sqrt(gamma^2 + eps^2), with an O(eps) bias.
        eps: width of the friction law: relative to the local normal stress (inverse) or a
            shear rate gamma = du~/dy~ in units of sqrt(g cos(theta)/d) (regularized); None
            (default) takes the law's DEFAULT_EPS.
    """

    theta: float = 15.0
    e: float = 0.91
    e_w: float = 0.91
    phi: float = 28.5
    delta: float = 12.3
    specularity: float = 0.25
    nu0: float = 0.65
    nu_min: float = 0.5
    rho_p: float = 2.9
    d: float = 0.1
    Fr: float = 0.5
    p: float = 2.0
    n: float = 5.0
    g: float = 981.0
    p_f: float = 1.0
    k_surface: float = 2.0 / 3.0
    eps: float | None = None
    friction: str = "inverse"

    def __post_init__(self) -> None:
        if self.friction not in FRICTION_LAWS:
            raise ParameterError(f"friction = {self.friction!r} is not one of {list(FRICTION_LAWS)}")
        if self.eps is None:
            object.__setattr__(self, "eps", DEFAULT_EPS[self.friction])
        checks = [
            ("e", 0.0 < self.e <= 1.0, "(0, 1]"),
            ("e_w", 0.0 < self.e_w <= 1.0, "(0, 1]"),
            ("nu0", 0.0 < self.nu0 <= 0.74, "(0, 0.74]"),
            ("nu_min", 0.0 <= self.nu_min < self.nu0, f"[0, nu0 = {self.nu0})"),
            ("theta", 0.0 < self.theta < 90.0, "(0, 90) deg"),
            ("phi", 0.0 <= self.phi < 90.0, "[0, 90) deg"),
            ("delta", 0.0 <= self.delta < 90.0, "[0, 90) deg"),
            ("specularity", 0.0 <= self.specularity <= 1.0, "[0, 1]"),
            ("rho_p", self.rho_p > 0.0, "(0, inf)"),
            ("d", self.d > 0.0, "(0, inf)"),
            ("Fr", self.Fr >= 0.0, "[0, inf)"),
            ("p", self.p >= 1.0, "[1, inf)"),
            ("n", self.n > 0.0, "(0, inf)"),
            ("g", self.g > 0.0, "(0, inf)"),
            ("p_f", 0.0 <= self.p_f <= 1.0, "[0, 1]"),
            ("k_surface", self.k_surface > 0.0, "(0, inf)"),
            ("eps", self.eps > 0.0, "(0, inf)"),
        ]
        for name, ok, rng in checks:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and ok):
                raise ParameterError(f"{name} = {value!r} is outside {rng}")

    # --- dimensionless groups (A8, A21b), the one place they are derived -----------------------
    @property
    def B(self) -> float:
        """B = tan(theta)."""
        return math.tan(math.radians(self.theta))

    @property
    def C(self) -> float:
        """C = 1 - e_w^2."""
        return 1.0 - self.e_w**2

    @property
    def D(self) -> float:
        """D = phi' (specularity)."""
        return self.specularity

    @property
    def Fr_star(self) -> float:
        """Fr* = Fr / (rho_p g d), eq. (A21b)."""
        return self.Fr / (self.rho_p * self.g * self.d)

    def replace(self, **changes: float) -> "Parameters":
        """A copy with some parameters changed (validated again); a change of the friction law
        alone also resets eps if it was the old law's default."""
        if "friction" in changes and "eps" not in changes \
                and self.eps == DEFAULT_EPS[self.friction]:
            changes["eps"] = None
        return dataclasses.replace(self, **changes)


# the values of a steady state that every branch point, CSV row and JSON summary reports
BRANCH_COLUMNS = ("depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean",
                  "nu_surface")


PLANES = {
    "smooth": dict(e=0.91, e_w=0.91, phi=28.5, delta=12.3, specularity=0.25),
    "rough": dict(e=0.91, e_w=0.80, phi=12.3, delta=28.5, specularity=0.85),
}


def make_parameters(plane: str = "smooth", theory: str | None = None, units: str = "cgs",
                    friction: str | None = None, **overrides: float | None) -> Parameters:
    """Parameters of the paper's smooth or rough plane (Table 1) with overrides.

    Args:
        plane: "smooth" or "rough".
        theory: "collisional" (p_f = 0) or "frictional-collisional" (p_f = 1); an explicit
            ``p_f`` override wins.
        units: unit system of the dimensional overrides rho_p, d, Fr, g: "cgs" or "si".
        friction: "inverse" (default) or "regularized" (see :class:`Parameters`).
        overrides: any field of :class:`Parameters`; ``None`` values are ignored.
    """
    if plane not in PLANES:
        raise ParameterError(f"plane {plane!r} is not one of {sorted(PLANES)}")
    if units not in UNITS:
        raise ParameterError(f"units {units!r} is not one of {sorted(UNITS)}")
    values: dict = dict(PLANES[plane])
    if theory is not None:
        if theory not in THEORIES:
            raise ParameterError(f"theory {theory!r} is not one of {sorted(THEORIES)}")
        values["p_f"] = THEORIES[theory]
    if friction is not None:
        values["friction"] = friction
    known = {f.name for f in dataclasses.fields(Parameters)} - {"friction"}
    for name, value in overrides.items():
        if value is None:
            continue
        if name not in known:
            raise ParameterError(f"unknown parameter {name!r}")
        values[name] = float(value) * (_SI_TO_CGS.get(name, 1.0) if units == "si" else 1.0)
    try:
        return Parameters(**values)
    except ParameterError as err:
        if units == "si":
            raise ParameterError(f"{err} (cgs value of the SI input)") from None
        raise
