"""Analytic solutions of Anderson & Jackson (1992): Haff's theory (section 3) and locked flow
(Appendix).

Haff (1983) high-density collisional theory, section 3, eqs. (9)-(38).  With the constants (12)
and a = c = pi/(6 nu0) (19) the r.m.s. fluctuation speed v obeys the Bessel equation (24)

    v'' + v'/z - (L - M tan^2 theta) v / d^2 = 0,   L = gamma (1 - e^2)/r,  M = t^2/(r q)   (25)

(z measured down from the free surface), with the base condition (27)
dv/dz = (m tan^2 theta - l) v/d, l = a (1 - e_w^2)/(2 r), m = t^2/(r c phi') (28).  Case 1
(L - M tan^2 theta = W^2 > 0, "smooth plane"): v = A I0(W z/d); Case 2 (= -Omega^2 < 0, "rough
plane"): v = A J0(Omega z/d).  The depth h depends on theta only; the amplitude A of v (not h/d!)
sets the flow rate (38).  Here A is made dimensionless by sqrt(g d cos theta), z by d, u likewise
by sqrt(g d cos theta), and mdot* = mdot/(rho_p sqrt(g d^3)) with rho = rho_p nu0.

Locked flow, Appendix (A9)-(A22): a dense block of uniform nu sliding on a thin shear layer, with
the g0 >> 1 functions of Table 2 (ClosureSet.dense_limit of a closure set, the paper's by
default) and u* = u/sqrt(g h sin theta).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike
from scipy import integrate, optimize, special

from .closures import LUN_JOHNSON_JACKSON, ClosureSet
from ..core.parameters import Parameters

J0_FIRST_ZERO = float(special.jn_zeros(0, 1)[0])


# --- Haff's high-density theory (section 3) ---------------------------------------------------
def haff_constants(nu0: float) -> dict[str, float]:
    """t, q, r, gamma of (12) and a = c = pi/(6 nu0) of (19)."""
    root = math.sqrt(math.pi / 3.0)
    return {"t": 4.0 * nu0 / 3.0,
            "q": nu0 * root * (8.0 / 45.0 + 32.0 / (15.0 * math.pi)),
            "r": nu0 * root * (3.0 / 4.0 + 8.0 / (3.0 * math.pi)),
            "gamma": 4.0 * nu0 / math.sqrt(3.0 * math.pi),
            "a": math.pi / (6.0 * nu0), "c": math.pi / (6.0 * nu0)}


def haff_groups(params: Parameters) -> tuple[float, float, float, float]:
    """L, M of (25) and l, m of (28)."""
    k = haff_constants(params.nu0)
    L = k["gamma"] * (1.0 - params.e**2) / k["r"]
    M = k["t"] ** 2 / (k["r"] * k["q"])
    l = k["a"] * (1.0 - params.e_w**2) / (2.0 * k["r"])
    m = k["t"] ** 2 / (k["r"] * k["c"] * params.specularity)
    return L, M, l, m


def _theta0_deg(L: float, M: float, l: float, m: float) -> float | None:
    """Root of (32), m tan^2 theta0 - l = sqrt(L - M tan^2 theta0) (the OCR prints "- 1").

    The left side increases and the right side decreases in x = tan^2 theta0, so there is one
    root in (l/m, L/M) when l/m < L/M (a Case-1 range exists) and none otherwise (the squared
    equation's root then has m x - l < 0 and is spurious): None.
    """
    if l / m >= L / M:
        return None
    x = optimize.brentq(lambda x: m * x - l - math.sqrt(max(L - M * x, 0.0)), l / m, L / M,
                        xtol=1e-15)
    return math.degrees(math.atan(math.sqrt(x)))


def _haff_depth(kind: int, ratio: float) -> float:
    """zeta = kappa h/d from the thermal condition (30): (1/v) dv/dzeta = ratio at the base.

    Case 1: I1/I0 = ratio in (0, 1); by Amos' bound I1/I0 > x/(1 + sqrt(1 + x^2)) the root lies
    below 2 ratio/(1 - ratio^2).  Case 2: -J1/J0 = ratio < 0 with zeta below the first zero of J0.
    """
    if kind == 1:
        return optimize.brentq(lambda z: special.i1e(z) / special.i0e(z) - ratio, 0.0,
                               2.0 * ratio / (1.0 - ratio**2), xtol=1e-14)
    return optimize.brentq(lambda z: special.j1(z) + ratio * special.j0(z), 0.0, J0_FIRST_ZERO,
                           xtol=1e-14)


def haff(params: Parameters) -> dict:
    """Haff's solution at the inclination params.theta (section 3).

    Returns:
        "case": 1 (I0, inequality 31), 2 (J0, inequality 35) or None (no solution);
        "depth": h/d from (30), None without a solution;
        "theta0_deg": upper end theta0 of the Case-1 range from (32); None when there is no
            Case-1 range (l/m >= L/M), for then (32) has no root;
        "case2_range_deg": [arctan sqrt(L/M), arctan sqrt(l/m)] when L/M < l/m, else None;
        "L", "M", "l", "m": the groups (25), (28).
    """
    L, M, l, m = haff_groups(params)
    x = params.B**2
    theta0 = _theta0_deg(L, M, l, m)
    case, depth = None, None
    if theta0 is not None and l / m < x < math.tan(math.radians(theta0)) ** 2:
        kappa = math.sqrt(L - M * x)
        case, depth = 1, _haff_depth(1, (m * x - l) / kappa) / kappa
    elif L / M < x < l / m:
        kappa = math.sqrt(M * x - L)
        case, depth = 2, _haff_depth(2, (m * x - l) / kappa) / kappa
    case2 = None
    if L / M < l / m:
        case2 = [math.degrees(math.atan(math.sqrt(ratio))) for ratio in (L / M, l / m)]
    return {"case": case, "theta0_deg": theta0, "depth": depth, "L": L, "M": M, "l": l, "m": m,
            "case2_range_deg": case2}


def haff_depth_curve(params: Parameters, thetas_deg: ArrayLike) -> np.ndarray:
    """Depth h/d against inclination (figures 3 and 5); NaN where there is no solution."""
    depths = [haff(params.replace(theta=float(th)))["depth"] for th in np.ravel(thetas_deg)]
    return np.array([np.nan if h is None else h for h in depths]).reshape(np.shape(thetas_deg))


def _haff_profile(params: Parameters) -> tuple[float, float, Callable, Callable]:
    """kappa (W or Omega), h/d, the shape v/A = I0 or J0 and its integral from 0."""
    sol = haff(params)
    if sol["case"] is None:
        raise ValueError(f"Haff's theory has no solution at theta = {params.theta} deg")
    L, M = sol["L"], sol["M"]
    kappa = math.sqrt(abs(L - M * params.B**2))
    if sol["case"] == 1:
        return kappa, sol["depth"], special.i0, lambda x: special.iti0k0(x)[0]
    return kappa, sol["depth"], special.j0, lambda x: special.itj0y0(x)[0]


def _velocity(params: Parameters, profile: tuple, amplitude: float, z: ArrayLike) -> np.ndarray:
    """u/sqrt(g d cos theta) of (33)/(36) at z/d below the free surface."""
    kappa, h, shape, integral = profile
    k = haff_constants(params.nu0)
    inner = (integral(kappa * h) - integral(kappa * np.asarray(z, float))) / kappa
    slip = k["q"] / (k["c"] * params.specularity) * shape(kappa * h)
    return amplitude * k["t"] * params.B / k["q"] * (inner + slip)


def haff_velocity(params: Parameters, amplitude: float, z: ArrayLike) -> np.ndarray:
    """Velocity profile (33) (Case 1) or (36) (Case 2), u/sqrt(g d cos theta).

    Args:
        amplitude: A, the amplitude of v, in units of sqrt(g d cos theta).
        z: distance below the free surface in particle diameters, 0 <= z <= h/d.
    """
    return _velocity(params, _haff_profile(params), amplitude, z)


def haff_mass_flow(params: Parameters, amplitude: float) -> float:
    """mdot* = mdot/(rho_p sqrt(g d^3)) from (37)-(38) with rho = rho_p nu0.

    mdot* = nu0 sqrt(cos theta) int_0^h u~ dz/(1 + s/d)^3 with s/d = t A^2 v^2(z)/z from (21).
    """
    if not amplitude > 0.0:
        raise ValueError(f"amplitude A = {amplitude} must be positive")
    profile = _haff_profile(params)
    kappa, h, shape, _ = profile
    t = haff_constants(params.nu0)["t"]

    def integrand(z: float) -> float:
        density = (z / (z + t * (amplitude * shape(kappa * z)) ** 2)) ** 3    # 1/(1 + s/d)^3
        return _velocity(params, profile, amplitude, z) * density

    # the density rises from 0 to rho over s/d ~ 1, i.e. z ~ t A^2: tell quad where
    edge = min(t * amplitude**2, 0.5 * h)
    value = integrate.quad(integrand, 0.0, h, points=[edge], epsabs=0.0, epsrel=1e-10, limit=200)[0]
    return params.nu0 * math.sqrt(math.cos(math.radians(params.theta))) * value


def haff_max_mass_flow(params: Parameters) -> tuple[float, float]:
    """(amplitude, mdot*) at the single maximum of mdot*(A) (section 3, after (38))."""
    logs = np.linspace(-6.0, 4.0, 41)
    best = int(np.argmax([haff_mass_flow(params, 10.0**s) for s in logs]))
    bounds = (logs[max(best - 1, 0)], logs[min(best + 1, logs.size - 1)])
    res = optimize.minimize_scalar(lambda s: -haff_mass_flow(params, 10.0**s), method="bounded",
                                   bounds=bounds, options={"xatol": 1e-10})
    return 10.0**res.x, -res.fun


def haff_solutions(params: Parameters, mdot_star: float) -> tuple[float, float]:
    """The two amplitudes (slow-dense, fast-dilute) giving mdot_star < max mdot* (section 3)."""
    a_max, mdot_max = haff_max_mass_flow(params)
    if not 0.0 < mdot_star < mdot_max:
        raise ValueError(f"mdot* = {mdot_star} is outside (0, {mdot_max:.6g}), the range of "
                         f"Haff's solution at theta = {params.theta} deg")

    def excess(a: float) -> float:
        return haff_mass_flow(params, a) - mdot_star

    lo = hi = a_max
    while excess(lo) > 0.0:
        lo /= 10.0
    while excess(hi) > 0.0:
        hi *= 10.0
    return (optimize.brentq(excess, lo, a_max, xtol=1e-14, rtol=1e-13),
            optimize.brentq(excess, a_max, hi, xtol=1e-14, rtol=1e-13))


# --- explicit solution for locked flow (Appendix) ---------------------------------------------
def locked_flow(params: Parameters, depth: float, nu: float | None = None,
                closures: ClosureSet = LUN_JOHNSON_JACKSON) -> dict:
    """Explicit locked-flow solution (A9)-(A22) at A = h/d = depth.

    Steps, with the Table-2 functions f_i(nu) and the surface load W = (pi/6)(nu/nu0)^k,
    k = params.k_surface (k = 2/3 reproduces Table 3; the printed 3/2 does not, see below):

    - nu from (A22), i.e. (A9) averaged over the layer: (sin phi/B) N_f*(nu) = A nu/2 + W, solved
      with a bracketing root finder (unique root in (nu_min, nu0)); or nu given by the caller;
    - lambda = A (3 f5/(2 f3))^(1/2) (A12), T* = T0* exp(-2 lambda Y/3) (A13);
    - (A6) with dT*/dY(0) = -(2/3) lambda T0* gives (A14),
      u_sl* = [(A C f6 + 2 lambda/3)/(A^2 B D f7)]^(1/2) T0*^(1/2)  (the OCR prints f2 for f7);
    - (A5) with the base shear (A nu + W) B and N_f* = A nu + W - f1 T0* from (A1) gives (A15),
      T0* = (B - tan delta)(A nu + W) / {(D/A)^(1/2) f2 f8 (A C f6 + 2 lambda/3)^(1/2) / f7^(1/2)
      - f1 tan delta}  (the OCR prints f6 for f8);
    - Y_L from (A18) by successive substitution, T_L* = T0* exp(-2 lambda Y_L/3);
    - u_L* from (A19), the integral of (A17) from 0 to Y_L; the bracket [A nu (1 - Y) + W] of its
      first term is taken at Y = 0, i.e. A nu + W (the integral gives this; Y = Y_L adds 2.5 %);
    - mdot* = A^(3/2) (sin theta)^(1/2) nu u_L* (A20).

    Table 3 (smooth plane, 15 deg, h/d = 9.89) prints nu 0.566, T0* 0.1195, u_sl* 0.4236,
    Y_L 0.0744, u_L* 0.4445, mdot* 3.980.  With k = 2/3, (A22) gives nu = 0.56566 and then
    0.1199, 0.4242, 0.0740, 0.4449, 3.982; with nu = 0.566, the value the table prints and carries
    on with, the rest become 0.1195, 0.4236, 0.0744, 0.44442, 3.980 (u_L* = 0.4445 appears when
    u_L* - u_sl* is added to the rounded u_sl* = 0.4236).  k = 3/2 gives nu = 0.565 (0.56548)
    and 0.1191, 0.4227, 0.0740, 0.4433, 3.966, or with nu = 0.566: 0.1185, 0.4218, 0.0746, 0.4426,
    3.964.

    Args:
        params: frictional-collisional parameters (p_f > 0, Fr > 0).
        depth: A = h/d.
        nu: the volume fraction of the block; None solves (A22).
        closures: the closure set of W, N_f* and the Table-2 functions (its g0 in the
            constants of Table 2).

    Returns:
        dict with "depth", "mdot" (mdot*), "T_base" (T0*), "u_slip" (u_sl*), "u_surface" (u_L*),
        "nu_mean" (nu), "Y_L", "lambda".

    Raises:
        ValueError: when the inputs give no locked flow (no friction, tan theta >= sin phi,
            T0* <= 0, no shear layer 0 < Y_L < 1) or the substitution for Y_L does not converge.
    """
    A, B, C, D = depth, params.B, params.C, params.D
    theta = math.radians(params.theta)
    sin_phi, tan_delta = math.sin(math.radians(params.phi)), math.tan(math.radians(params.delta))
    if not depth > 0.0:
        raise ValueError(f"depth h/d = {depth} must be positive")
    if B >= sin_phi:
        raise ValueError(f"no locked flow: tan(theta) = {B:.4g} >= sin(phi) = {sin_phi:.4g}, "
                         "friction cannot hold the block")

    def load(nu: float) -> float:
        return closures.surface_load(nu, params.nu0, params.k_surface)

    if nu is None:
        if params.p_f * params.Fr <= 0.0:
            raise ValueError("no locked flow without frictional stress (p_f Fr = 0)")

        def a9_mean(nu: float) -> float:
            n_f = closures.frictional_normal_stress(nu, params.nu0, params.nu_min, params.Fr_star,
                                                    params.p, params.n, math.cos(theta), params.p_f)
            return sin_phi / B * n_f - (0.5 * A * nu + load(nu))

        span = params.nu0 - params.nu_min
        nu = optimize.brentq(a9_mean, params.nu_min + 1e-12 * span, params.nu0 - 1e-12 * span,
                             xtol=1e-15)
    elif not params.nu_min < nu < params.nu0:
        raise ValueError(f"nu = {nu} is outside (nu_min, nu0) = ({params.nu_min}, {params.nu0})")

    f = closures.dense_limit(nu, params.nu0, params.e)
    w = load(nu)
    n_base = A * nu + w                                              # normal stress at Y = 0
    lam = A * math.sqrt(1.5 * f["f5"] / f["f3"])                      # (A12)
    wall = A * C * f["f6"] + 2.0 * lam / 3.0
    denominator = (math.sqrt(D / A) * f["f2"] * f["f8"] * math.sqrt(wall / f["f7"])
                   - f["f1"] * tan_delta)
    T0 = (B - tan_delta) * n_base / denominator                      # (A15)
    if not (denominator > 0.0 and T0 > 0.0):
        raise ValueError(f"no locked flow: (A15) gives no positive T0* ({T0:.4g}; "
                         f"tan(theta) = {B:.4g}, tan(delta) = {tan_delta:.4g})")
    u_sl = math.sqrt(wall / (A * A * B * D * f["f7"]) * T0)         # (A14)

    def a18(y: float) -> float:
        arg = A * nu * (1.0 - y) + w
        if arg <= 0.0:
            raise ValueError("no locked flow: the successive substitution for Y_L (A18) left "
                             "the layer (Y_L > 1), the shear layer is not thin")
        return -1.5 / lam * (math.log(1.0 - B / sin_phi) + math.log(arg) - math.log(f["f1"] * T0))

    Y_L = 0.0
    for _ in range(200):
        Y_L, previous = a18(Y_L), Y_L
        if abs(Y_L - previous) <= 1e-13:
            break
    else:
        raise ValueError(f"successive substitution for Y_L (A18) did not converge "
                         f"(lambda = {lam:.4g})")
    if not 0.0 < Y_L < 1.0:
        raise ValueError(f"no locked flow: Y_L = {Y_L:.4g} is outside (0, 1)")

    T_L = T0 * math.exp(-2.0 * lam * Y_L / 3.0)
    s = sin_phi / B
    dT_inv = T0**-0.5 - T_L**-0.5
    u_L = u_sl + 3.0 * math.sqrt(A * B) / (lam * f["f2"]) * (        # (A19)
        (s - 1.0) * n_base * dT_inv
        + (s - 1.0) * A * nu * Y_L * T_L**-0.5
        + s * f["f1"] * (math.sqrt(T0) - math.sqrt(T_L))
        + (s - 1.0) * A * nu * (3.0 / lam) * dT_inv)
    mdot = A**1.5 * math.sqrt(math.sin(theta)) * nu * u_L             # (A20)
    return {"depth": depth, "mdot": mdot, "T_base": T0, "u_slip": u_sl, "u_surface": u_L,
            "nu_mean": nu, "Y_L": Y_L, "lambda": lam}


def locked_temperature(solution: dict, Y: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """T*(Y) of the locked flow from (A11) and from its exponential form (A13) (figure 12).

    Args:
        solution: the dict returned by :func:`locked_flow`.
        Y: y/h in [0, 1].
    """
    Y = np.asarray(Y, float)
    T0, lam = solution["T_base"], solution["lambda"]
    braces = (1.0 + np.exp(-2.0 * lam * (1.0 - Y))) / (1.0 + math.exp(-2.0 * lam))
    a11 = T0 * (np.exp(-lam * Y) * braces) ** (2.0 / 3.0)
    return a11, T0 * np.exp(-2.0 * lam * Y / 3.0)
