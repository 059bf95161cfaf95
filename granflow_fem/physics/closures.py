"""Closure sets: the constitutive closures, friction and wall laws of the chute model as one
object that evaluates on numpy arrays and UFL expressions alike.

A :class:`ClosureSet` holds every closure as a method written once for both backends (the math
namespace is picked from the arguments, :func:`backend`).  The derived closures call the basic
ones through ``self`` (f1, f2, f3, f5, the bulk viscosity and the wall laws call ``self.g0``; f6,
f7, f8 call ``self.f2``, ``self.f3`` and ``self.wall_coefficient``), so that replacing one
closure changes everything built on it consistently.  The closures come in the families of
:data:`FAMILIES` (radial distribution, pressure, viscosity, ...): a family's closures can be
replaced together or one at a time, by a subclass or by :meth:`ClosureSet.replace` (which
:mod:`granflow_fem.physics.modelfile` uses to load a user's model file).

The paper's set, :data:`LUN_JOHNSON_JACKSON`, is the closure of Lun et al. (1984) with the wall
laws of Johnson & Jackson (1987), as used by Johnson, Nott & Jackson (1990) and Anderson &
Jackson (1992); it is the default everywhere.  Stresses are scaled by rho_p g d cos(theta), the
particle temperature by g d cos(theta) (T*), lengths by d; eta = (1 + e)/2 is set to 1 except in
the dissipation, as in the paper (section 2).  Equation numbers refer to Anderson & Jackson
(1992), docs/model.md §2-3.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import marshal
import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Callable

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
    sin = staticmethod(np.sin)
    tan = staticmethod(np.tan)


class _UFL:
    sqrt = staticmethod(ufl.sqrt)
    exp = staticmethod(ufl.exp)
    max0 = staticmethod(lambda x: ufl.max_value(x, 0.0))
    where = staticmethod(lambda c, a, b: ufl.conditional(c, a, b))
    cos = staticmethod(ufl.cos)
    sin = staticmethod(ufl.sin)
    tan = staticmethod(ufl.tan)


def backend(*args):
    """The math namespace for the arguments: UFL if any is a UFL expression, else numpy."""
    return _UFL if any(isinstance(a, ufl.core.expr.Expr) for a in args) else _Numpy


# --- the smooth Coulomb law (helpers of the friction closures) -----------------------------------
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
    smax(S - Y) - smax(-S - Y) -> sgn(S) max(|S| - Y, 0) as delta -> 0."""
    return smooth_max(S - Y, delta) - smooth_max(-S - Y, delta)


# --- dense-limit (g0 >> 1) constants of Table 2 ---------------------------------------------------
F1_DENSE = 4.0
F2_DENSE = 5.0 * SQRT_PI / 72.0 * (64.0 / 25.0 + 768.0 / (25.0 * math.pi))
F3_DENSE = 25.0 * SQRT_PI / 128.0 * (144.0 / 25.0 + 512.0 / (25.0 * math.pi))

# the closures of a set by family; the order is the order a model file is checked in (the basic
# closure of each family before those built on it)
FAMILIES: dict[str, tuple[str, ...]] = {
    "radial": ("g0",),
    "pressure": ("f1",),
    "viscosity": ("f2", "bulk_viscosity"),
    "conductivity": ("f3",),
    "dissipation": ("f5",),
    "frictional": ("frictional_normal_stress", "yield_stress", "coulomb_inverse",
                   "coulomb_regularized"),
    "wall": ("wall_coefficient", "wall_slip", "wall_energy_flux", "wall_yield_stress",
             "f6", "f7", "f8"),
    "surface": ("surface_load",),
}
CLOSURES: tuple[str, ...] = sum(FAMILIES.values(), ())


class ClosureSet:
    """The closures of the chute model; this class is the paper's set (Lun et al. 1984, the
    wall laws of Johnson & Jackson 1987), every other set a subclass or a :meth:`replace` of it.

    Every closure takes numpy arrays or UFL expressions (the arguments named in its signature:
    nu the volume fraction, nu0 its packing limit, T the temperature T*, u the slip velocity u~,
    the rest as in :class:`granflow_fem.core.parameters.Parameters`, angles in radians).

    Attributes:
        name: the set's name (in metadata and cache keys).
        file: the model file it was loaded from, or None.
        text: that file's text, or None.
        constants: the constants its closures read (``self.constants["e"]``), fixed when it
            is made (the closure menu's, :mod:`granflow_fem.physics.menu`).
        selection: the menu's closures it was made of, family -> names (empty: none).
    """

    name: str = "lun-johnson-jackson"
    file: str | None = None
    text: str | None = None
    constants: Mapping[str, float] = MappingProxyType({})
    selection: Mapping[str, list[str]] = MappingProxyType({})

    # --- radial distribution ---------------------------------------------------------------------
    def g0(self, nu, nu0):
        """Radial distribution function at contact, g0 = 1 / (1 - (nu/nu0)^(1/3)) (section 2,
        after (8)); it diverges at the packing limit nu0."""
        return 1.0 / (1.0 - (nu / nu0) ** (1.0 / 3.0))

    # --- pressure --------------------------------------------------------------------------------
    def f1(self, nu, nu0):
        """Kinetic + collisional normal stress per unit T*: f1 = nu (1 + 4 nu g0), the normal
        part of sigma_k + sigma_c, eq. (4)-(5) with eta = 1."""
        return nu * (1.0 + 4.0 * nu * self.g0(nu, nu0))

    # --- viscosity -------------------------------------------------------------------------------
    def f2(self, nu, nu0):
        """Shear viscosity per sqrt(T*), the shear part of (4)-(5) with mu of (5) and eta = 1:
        f2 = (5 sqrt(pi)/72) [(1 + 8/5 nu g0)^2/g0 + 768/(25 pi) nu^2 g0]."""
        g = self.g0(nu, nu0)
        return 5.0 * SQRT_PI / 72.0 * ((1.0 + 1.6 * nu * g) ** 2 / g
                                       + 768.0 / (25.0 * math.pi) * nu**2 * g)

    def bulk_viscosity(self, nu, nu0):
        """Bulk viscosity per sqrt(T*): mu_b* = (8/(3 sqrt(pi))) nu^2 g0, from mu_b = 256 mu nu^2
        g0/(5 pi) after (5) (the normal-inertia model, docs/model.md §5b)."""
        return 8.0 / (3.0 * SQRT_PI) * nu**2 * self.g0(nu, nu0)

    # --- conductivity ----------------------------------------------------------------------------
    def f3(self, nu, nu0):
        """Conductivity of pseudo-thermal energy per sqrt(T*), (6)-(7) with eta = 1:
        f3 = (25 sqrt(pi)/128) [(1 + 12/5 nu g0)^2/g0 + 512/(25 pi) nu^2 g0]."""
        g = self.g0(nu, nu0)
        return 25.0 * SQRT_PI / 128.0 * ((1.0 + 2.4 * nu * g) ** 2 / g
                                         + 512.0 / (25.0 * math.pi) * nu**2 * g)

    # --- dissipation -----------------------------------------------------------------------------
    def f5(self, nu, nu0, e):
        """Collisional dissipation per T*^(3/2): f5 = (12/sqrt(pi)) (1 - e^2) nu^2 g0, eq. (8)
        with 4 eta (1 - eta) = 1 - e^2."""
        return 12.0 / SQRT_PI * (1.0 - e**2) * nu**2 * self.g0(nu, nu0)

    # --- frictional stress and the Coulomb law ---------------------------------------------------
    def frictional_normal_stress(self, nu, nu0, nu_min, Fr_star, p, n, cos_theta, p_f):
        """N_f* = p_f Fr* (nu - nu_min)^p / (cos(theta) (nu0 - nu)^n) for nu > nu_min, else 0.

        Eq. (14) scaled as (A7), (A21); p_f scales every frictional stress (section 4, Fig 9).
        """
        m = backend(nu)
        return p_f * Fr_star * m.max0(nu - nu_min) ** p / (cos_theta * (nu0 - nu) ** n)

    def yield_stress(self, N_f, phi):
        """The Coulomb yield stress of the layer, S_f = N_f sin(phi), eq. (13)."""
        return N_f * backend(N_f, phi).sin(phi)

    def coulomb_inverse(self, S, Y, width):
        """The inverse (stress-controlled) Coulomb law: the part of the shear stress S that
        drives shear against the yield stress Y, smax(S - Y) - smax(-S - Y) (docs/model.md §2).

        Inside the layer f2 sqrt(T*) du~/dy~ = coulomb_inverse(S, N_f sin(phi), width), at the
        plane the collisional slip of (17) phi' c sqrt(T*) u~ = coulomb_inverse(S_w, N_f
        tan(delta), width); it vanishes where the stress cannot overcome friction (the layer
        locks, the wall sticks), up to O(width^2).
        """
        return coulomb_excess(S, Y, width)

    def coulomb_regularized(self, Y, rate, eps):
        """The regularized (forward) Coulomb law: the frictional shear stress Y sgn(rate),
        sgn(x) ~ x/sqrt(x^2 + eps^2), at the shear rate (the layer) or slip velocity (the wall)
        ``rate``; it biases results at O(eps) (docs/model.md §2)."""
        return Y * regularized_sign(rate, eps)

    # --- wall laws (17)-(18) ---------------------------------------------------------------------
    def wall_coefficient(self, nu, nu0):
        """Collision rate factor of the wall laws (17)-(18) with a = c = pi/(6 nu0), eq. (19):
        c nu sqrt(3) g0 = pi sqrt(3)/(6 nu0) nu g0 (1/(1 - (nu/nu0)^(1/3)) being g0)."""
        return math.pi * SQRT3 / (6.0 * nu0) * nu * self.g0(nu, nu0)

    def wall_slip(self, nu, nu0, specularity):
        """The slip coefficient of (17), (A5): the collisional wall shear stress per sqrt(T*) u~,
        phi' c nu sqrt(3) g0 (S_w = wall_slip sqrt(T*) u~ + N_f tan(delta))."""
        return self.wall_coefficient(nu, nu0) * specularity

    def wall_yield_stress(self, N_f, delta):
        """The wall friction of (17), N_f tan(delta)."""
        return N_f * backend(N_f, delta).tan(delta)

    def wall_energy_flux(self, nu, nu0, T, u, specularity, e_w):
        """The flux of pseudo-thermal energy from the plane into the material per sqrt(T*),
        eq. (18), (A6): -n.q / sqrt(T*) = phi' c nu sqrt(3) g0 u~^2 - (3/2) c nu sqrt(3) g0
        (1 - e_w^2) T* (slip work less the collisional loss at the wall, a = c)."""
        return self.wall_slip(nu, nu0, specularity) * u**2 \
            - 1.5 * self.wall_coefficient(nu, nu0) * (1.0 - e_w**2) * T

    def f6(self, nu, nu0, conductivity=None):
        """Wall function f6 = pi sqrt(3) nu g0 / (4 nu0 f3) = (3/2) wall_coefficient / f3 of
        (A6); ``conductivity`` in place of f3 if given."""
        return 1.5 * self.wall_coefficient(nu, nu0) / (
            self.f3(nu, nu0) if conductivity is None else conductivity)

    def f7(self, nu, nu0, conductivity=None):
        """Wall function f7 = pi nu g0 / (2 sqrt(3) nu0 f3) = wall_coefficient / f3 of (A6)."""
        return self.wall_coefficient(nu, nu0) / (
            self.f3(nu, nu0) if conductivity is None else conductivity)

    def f8(self, nu, nu0, viscosity=None):
        """Wall function f8 = pi nu g0 / (2 sqrt(3) nu0 f2) = wall_coefficient / f2 of (A5);
        ``viscosity`` in place of f2 if given."""
        return self.wall_coefficient(nu, nu0) / (
            self.f2(nu, nu0) if viscosity is None else viscosity)

    # --- free surface ----------------------------------------------------------------------------
    def surface_load(self, nu_s, nu0, k):
        """Normal stress at the free surface: the weight of the top layer,
        W = (pi/6)(nu_s/nu0)^k (docs/model.md §3; the last term of (A1))."""
        return math.pi / 6.0 * (nu_s / nu0) ** k

    # --- Table 2 ---------------------------------------------------------------------------------
    def dense_limit(self, nu, nu0, e) -> dict:
        """Table 2: f1, f2, f3, f5 ~ const * nu^2 g0 and f6, f7, f8 built from them (g0 >> 1),
        the functions of the explicit locked-flow solution (A9)-(A22)."""
        g = self.g0(nu, nu0)
        out = {"f1": F1_DENSE * nu**2 * g, "f2": F2_DENSE * nu**2 * g,
               "f3": F3_DENSE * nu**2 * g, "f5": self.f5(nu, nu0, e)}
        out["f6"] = self.f6(nu, nu0, out["f3"])
        out["f7"] = self.f7(nu, nu0, out["f3"])
        out["f8"] = self.f8(nu, nu0, out["f2"])
        return out

    # --- identity --------------------------------------------------------------------------------
    def replace(self, name: str, file: str | None = None, text: str | None = None,
                constants: Mapping[str, float] | None = None,
                selection: Mapping[str, list[str]] | None = None,
                **closures: Callable) -> "ClosureSet":
        """A set named ``name`` with the given closures in place of this set's.

        Each function takes the arguments of the closure it replaces, by the same names
        (:func:`signature_of`), optionally after a first argument ``self``: the set, through
        which it reaches the other closures (``self.g0(nu, nu0)``).  ``file`` and ``text``
        record a model file the closures come from, ``constants`` and ``selection`` (kept from
        this set when not given) the menu's.  TypeError for an unknown name, something not
        callable or a wrong signature.
        """
        attrs: dict[str, Any] = {"name": name, "file": file, "text": text}
        if constants is not None:
            attrs["constants"] = MappingProxyType(dict(constants))
        if selection is not None:
            attrs["selection"] = MappingProxyType({k: list(v) for k, v in selection.items()})
        for key, fn in closures.items():
            attrs[key] = fn if takes_self(key, fn) else staticmethod(fn)
        return type(f"ClosureSet[{name}]", (type(self),), attrs)()

    @functools.cached_property
    def _fingerprint(self) -> str:
        digest = hashlib.sha256(self.name.encode())
        for key in CLOSURES:
            fn = getattr(type(self), key)
            code = getattr(fn, "__code__", None)
            if self.file is None or code is None or code.co_filename != self.file:
                digest.update(_source(fn))
        digest.update((self.text or "").encode())
        if self.constants:
            digest.update(repr(sorted(self.constants.items())).encode())
        return digest.hexdigest()

    def fingerprint(self) -> str:
        """sha256 (hex) of the name and the definitions: the source of every closure, for
        those of a model file the file's text, and the constants (stable across runs; a key of
        caches)."""
        return self._fingerprint

    def metadata(self) -> dict:
        """The set's name and a sha256 (hex) of its definitions, for results and checkpoints:
        of the model file's text (with "file") for a loaded set, else :meth:`fingerprint`; for
        a set of the menu also its closures by family and the constants they hold."""
        if self.text is None:
            out = {"name": self.name, "sha256": self.fingerprint()}
        else:
            out = {"name": self.name, "file": self.file,
                   "sha256": hashlib.sha256(self.text.encode()).hexdigest()}
        if self.selection:
            out["closures"] = {k: list(v) for k, v in self.selection.items()}
            out["constants"] = dict(self.constants)
        return out

    def __repr__(self) -> str:
        return f"<closure set {self.name!r} {self.fingerprint()[:12]}>"


def _source(fn: Callable) -> bytes:
    """The source text of a function, or its compiled code where there is no source."""
    try:
        return inspect.getsource(fn).encode()
    except (OSError, TypeError):
        code = getattr(fn, "__code__", None)
        return repr(fn).encode() if code is None else marshal.dumps(code)


def signature_of(key: str) -> list[str]:
    """The argument names of the closure ``key`` (without self)."""
    return list(inspect.signature(getattr(ClosureSet, key)).parameters)[1:]


def takes_self(key: str, fn: Callable) -> bool:
    """Whether ``fn`` can stand for the closure ``key``, taking the set first (True) or not
    (False); TypeError naming what is wrong otherwise."""
    if key not in CLOSURES:
        raise TypeError(f"{key} is not a closure (closures: {', '.join(CLOSURES)})")
    if not callable(fn):
        raise TypeError(f"{key} is not callable (a {type(fn).__name__})")
    try:
        names = list(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        raise TypeError(f"{key} has no inspectable signature") from None
    expected = signature_of(key)
    if names == expected or names == ["self"] + expected:
        return names[:1] == ["self"]
    raise TypeError(f"{key}({', '.join(names)}) has the wrong arguments: expected "
                    f"{key}({', '.join(expected)}), optionally after self")


LUN_JOHNSON_JACKSON = ClosureSet()   # the paper's set, the default
