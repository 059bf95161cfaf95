"""Constitutive closures of Lun et al. (1984) as used by Johnson, Nott & Jackson (1990).

Each function is written once and evaluates on numpy arrays or on UFL expressions alike (the
backend is picked from the argument).  Stresses are scaled by rho_p g d cos(theta), the particle
temperature by g d cos(theta) (T*), lengths by d; eta = (1 + e)/2 is set to 1 except in the
dissipation, as in the paper (section 2).  Equation numbers refer to Anderson & Jackson (1992).
"""

from __future__ import annotations

import math

import numpy as np
import ufl

SQRT_PI = math.sqrt(math.pi)
SQRT3 = math.sqrt(3.0)


class _Numpy:
    sqrt = staticmethod(np.sqrt)
    exp = staticmethod(np.exp)
    max0 = staticmethod(lambda x: np.maximum(x, 0.0))
    where = staticmethod(np.where)
    cos = staticmethod(np.cos)


class _UFL:
    sqrt = staticmethod(ufl.sqrt)
    exp = staticmethod(ufl.exp)
    max0 = staticmethod(lambda x: ufl.max_value(x, 0.0))
    where = staticmethod(lambda c, a, b: ufl.conditional(c, a, b))
    cos = staticmethod(ufl.cos)


def backend(*args):
    """The math namespace for the arguments: UFL if any is a UFL expression, else numpy."""
    return _UFL if any(isinstance(a, ufl.core.expr.Expr) for a in args) else _Numpy


def g0(nu, nu0):
    """Radial distribution function g0 = 1 / (1 - (nu/nu0)^(1/3)) (section 2)."""
    return 1.0 / (1.0 - (nu / nu0) ** (1.0 / 3.0))


def f1(nu, nu0):
    """Kinetic + collisional normal stress per unit T*: f1 = nu (1 + 4 nu g0), eq. (4)-(5)."""
    return nu * (1.0 + 4.0 * nu * g0(nu, nu0))


def f2(nu, nu0):
    """Shear viscosity per sqrt(T*): (5 sqrt(pi)/72) [(1 + 8/5 nu g0)^2/g0 + 768/(25 pi) nu^2 g0]."""
    g = g0(nu, nu0)
    return 5.0 * SQRT_PI / 72.0 * ((1.0 + 1.6 * nu * g) ** 2 / g + 768.0 / (25.0 * math.pi) * nu**2 * g)


def f3(nu, nu0):
    """Conductivity per sqrt(T*): (25 sqrt(pi)/128) [(1 + 12/5 nu g0)^2/g0 + 512/(25 pi) nu^2 g0]."""
    g = g0(nu, nu0)
    return 25.0 * SQRT_PI / 128.0 * ((1.0 + 2.4 * nu * g) ** 2 / g + 512.0 / (25.0 * math.pi) * nu**2 * g)


def f5(nu, nu0, e):
    """Collisional dissipation per T*^(3/2): (12/sqrt(pi)) (1 - e^2) nu^2 g0, eq. (8)."""
    return 12.0 / SQRT_PI * (1.0 - e**2) * nu**2 * g0(nu, nu0)


def bulk_viscosity(nu, nu0):
    """Bulk viscosity per sqrt(T*): mu_b* = (8/(3 sqrt(pi))) nu^2 g0 (used by the model of 5b)."""
    return 8.0 / (3.0 * SQRT_PI) * nu**2 * g0(nu, nu0)


def wall_coefficient(nu, nu0):
    """Collision rate factor of the wall laws (17)-(18) with a = c = pi/(6 nu0), eq. (19).

    Returns pi sqrt(3)/(6 nu0) nu g0; the wall shear stress is this times phi' sqrt(T*) u~.
    """
    return math.pi * SQRT3 / (6.0 * nu0) * nu * g0(nu, nu0)


def f6(nu, nu0, conductivity=None):
    """Wall function f6 = pi sqrt(3) nu g0 / (4 nu0 f3) = (3/2) wall_coefficient / f3 (eq. 18)."""
    return 1.5 * wall_coefficient(nu, nu0) / (f3(nu, nu0) if conductivity is None else conductivity)


def f7(nu, nu0, conductivity=None):
    """Wall function f7 = pi nu g0 / (2 sqrt(3) nu0 f3) = wall_coefficient / f3 (eq. 18)."""
    return wall_coefficient(nu, nu0) / (f3(nu, nu0) if conductivity is None else conductivity)


def f8(nu, nu0, viscosity=None):
    """Wall function f8 = pi nu g0 / (2 sqrt(3) nu0 f2) = wall_coefficient / f2 (eq. 17)."""
    return wall_coefficient(nu, nu0) / (f2(nu, nu0) if viscosity is None else viscosity)


def frictional_normal_stress(nu, nu0, nu_min, Fr_star, p, n, cos_theta, p_f):
    """N_f* = p_f Fr* (nu - nu_min)^p / (cos(theta) (nu0 - nu)^n) for nu > nu_min, else 0.

    Eq. (14) scaled as (A21); p_f scales every frictional stress (section 4, Fig 9).
    """
    m = backend(nu)
    return p_f * Fr_star * m.max0(nu - nu_min) ** p / (cos_theta * (nu0 - nu) ** n)


def surface_load(nu_s, nu0, k):
    """Normal stress at the free surface: weight of the top layer, W = (pi/6)(nu_s/nu0)^k."""
    return math.pi / 6.0 * (nu_s / nu0) ** k


def regularized_sign(x, eps):
    """x / sqrt(x^2 + eps^2): the smooth Coulomb direction of the regularized friction law."""
    return x / backend(x).sqrt(x**2 + eps**2)


def smooth_max(x, delta):
    """smax(x) = (x + sqrt(x^2 + delta^2))/2, a smooth max(x, 0) within delta/2 of it.

    For x < 0 it is evaluated as delta^2 / (2 (sqrt(x^2 + delta^2) - x)), which has no
    cancellation: far below zero smax ~ delta^2/(4|x|), so a locked region moves at O(delta^2).
    """
    m = backend(x, delta)
    r = m.sqrt(x**2 + delta**2)
    with np.errstate(divide="ignore", invalid="ignore"):   # numpy evaluates both branches
        return m.where(x > 0, 0.5 * (x + r), 0.5 * delta**2 / (r - x))


def coulomb_excess(S, Y, delta):
    """The shear stress in excess of the Coulomb yield stress Y >= 0, with its sign:
    smax(S - Y) - smax(-S - Y) -> sgn(S) max(|S| - Y, 0) as delta -> 0.

    This is the inverse (stress-controlled) Coulomb law: what drives the collisional shear,
    f2 sqrt(T*) du~/dy~ = coulomb_excess(S, N_f sin(phi), delta) inside the layer and the
    collisional wall slip, phi' c sqrt(T*) u~ = coulomb_excess(S, N_f tan(delta_w), delta) at the
    plane (17); it vanishes where the stress cannot overcome friction (the layer locks, the wall
    sticks).
    """
    return smooth_max(S - Y, delta) - smooth_max(-S - Y, delta)


# --- dense-limit (g0 >> 1) forms of Table 2, used by the explicit locked-flow solution -----------
F1_DENSE = 4.0
F2_DENSE = 5.0 * SQRT_PI / 72.0 * (64.0 / 25.0 + 768.0 / (25.0 * math.pi))
F3_DENSE = 25.0 * SQRT_PI / 128.0 * (144.0 / 25.0 + 512.0 / (25.0 * math.pi))


def dense_limit(nu, nu0, e) -> dict:
    """Table 2: f1, f2, f3, f5 ~ const * nu^2 g0 and f6, f7, f8 built from them (g0 >> 1)."""
    g = g0(nu, nu0)
    out = {"f1": F1_DENSE * nu**2 * g, "f2": F2_DENSE * nu**2 * g, "f3": F3_DENSE * nu**2 * g,
           "f5": f5(nu, nu0, e)}
    out["f6"] = f6(nu, nu0, out["f3"])
    out["f7"] = f7(nu, nu0, out["f3"])
    out["f8"] = f8(nu, nu0, out["f2"])
    return out
