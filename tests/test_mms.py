"""Method of manufactured solutions for the residual F(w, w_dot) of docs/model.md §5a (model.py).

Exact fields of the mass coordinate xi (and of time t for the time tests), all smooth and not in
the finite-element space:

    nu_ex = (0.53 + 0.05 sin 2xi) (1 + 0.05 sin t)       in [0.53, 0.61) for t in [0, 1]:
                                                          nu < nu0 = 0.65, nu > nu_min = 0.5
                                                          (N_f active everywhere)
    u_ex  = (0.4 + 1.5 xi + 0.2 sin 5xi) (1 + 0.2 sin t)  slip u(0) = 0.4 (1 + 0.2 sin t) != 0,
                                                          shear rate > 0 everywhere (>> eps)
    T_ex  = (0.15 + 0.1 e^-xi cos xi) (1 + 0.2 sin t)     > 0

with the rough-plane parameters of Table 1 (phi' = 0.85, e_w = 0.80, delta = 28.5 deg; p_f = 1),
theta = 19.5 deg and the hold-up H = 5.  The manufactured problem is

    F_mms(w, w_dot) = F(w, w_dot) - F(w_ex, w_ex_dot),

the second term being the model's own residual with the exact transformed state
(z, u, s) = (logit(nu_ex/nu0), u_ex, ln T_ex) substituted by ``ufl.replace``; the surface volume
fraction nu_s is a given scalar (= nu_ex(1) at t = 0), so no constraint row is needed.  Every
term is active: the frictional normal and shear stresses, both wall laws (17)-(18) at xi = 0
(wall shear with collisions and wall friction, energy flux with both signs' terms), the surface
load W and shear B W at xi = 1, and in time the rates of all three fields including the
pressure-work term in dnu/dt.  The boundary conditions of the manufactured problem are the
model's, with the sources the substitution puts into the boundary terms.

Space: uniform meshes (Discretization(grading=0, surface_grading=0)) of 8, 16, 32, 64 cells, and
the package's graded mesh (grading 4, surface grading 1) on 16-128 cells; observed L2 orders of
nu, u and T (least-squares slope over the four meshes and the finest pair), asserted within 0.2
of 2 (P1) and 3 (P2).  Measured (slopes nu / u / T):
    uniform P1 2.00 / 2.01 / 2.00, P2 2.99 / 3.01 / 3.00 (64 cells: 9e-9 / 4e-7 / 2e-8);
    graded  P1 2.00 / 2.00 / 2.00, P2 3.00 / 3.00 / 3.09 (graded P2 T is 3.8 from 8 to 16 cells,
    pre-asymptotic, hence the finer graded meshes).
Time: P2 on 64 uniform cells (spatial error ~1e-8), t in [0, 1] with 8, 16, 32, 64 fixed steps
of timestep.Integrator.step (the error control disabled by a huge atol); the time-dependent
source enters through a Constant t set by the integrator's ``at_time`` hook and w_ex_dot is
ufl.diff of w_ex with respect to that Constant.  Asserted: BE within 0.2 of 1, BDF2 (one
backward-Euler first step) within 0.2 of 2.  Measured (slopes nu / u / T):
    BE 0.92 / 1.00 / 0.96 (finest pair 0.97 / 1.00 / 0.98), BDF2 1.95 / 2.01 / 1.98
    (finest pair 1.98 / 2.01 / 1.99); 64 steps: BE u error 8e-4, BDF2 1.5e-5.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import ufl

import granflow_fem  # noqa: F401  (first: it loads the wheel's MPI/PETSc libraries for dolfinx)
from dolfinx import fem
from granflow_fem.physics.closures import LUN_JOHNSON_JACKSON as paper
from granflow_fem.discretize.model import ChuteModel, Discretization
from granflow_fem.core.parameters import make_parameters
from granflow_fem.solvers.bordered import BorderedSystem

PARAMS = make_parameters("rough", theta=19.5)
HOLDUP = 5.0
MESHES = (8, 16, 32, 64)
MESHES_GRADED = (16, 32, 64, 128)   # the graded P2 T error is pre-asymptotic on 8 cells (3.8)


def exact_fields(xi, t=0.0):
    """nu_ex, u_ex, T_ex as UFL (xi, t UFL) or numpy (xi array, t float) expressions."""
    m = ufl if isinstance(xi, ufl.core.expr.Expr) else np
    nu = (0.53 + 0.05 * m.sin(2.0 * xi)) * (1.0 + 0.05 * m.sin(t))
    u = (0.4 + 1.5 * xi + 0.2 * m.sin(5.0 * xi)) * (1.0 + 0.2 * m.sin(t))
    T = (0.15 + 0.1 * m.exp(-xi) * m.cos(xi)) * (1.0 + 0.2 * m.sin(t))
    return nu, u, T


def exact_shear_stress(model: ChuteModel, nu, u, T, xi):
    """The shear stress of the exact fields by the forward Coulomb law (they shear everywhere):
    S = f2 sqrt(T*) (nu/H) du~/dxi + N_f sin(phi) inside, and at the plane the wall stress (17)
    phi' c sqrt(T*) u~ + N_f tan(delta_w); both smooth, so they serve as the exact S and S_w."""
    p, c = PARAMS, math.cos(math.radians(PARAMS.theta))
    Nf = paper.frictional_normal_stress(nu, p.nu0, p.nu_min, p.Fr_star, p.p, p.n, c, p.p_f)
    S = paper.f2(nu, p.nu0) * ufl.sqrt(T) * nu / HOLDUP * ufl.diff(u, xi) \
        + Nf * math.sin(math.radians(p.phi))
    S_wall = paper.wall_coefficient(nu, p.nu0) * p.specularity * ufl.sqrt(T) * u \
        + Nf * math.tan(math.radians(p.delta))
    return S, S_wall


def exact_state(model: ChuteModel, xi, t=0.0):
    """The model's unknowns (z, u, s[, S]) of the exact fields as a UFL vector, and the
    replacements that put them (and the exact wall stress S_w) into a form."""
    xv = ufl.variable(xi)
    nu, u, T = exact_fields(xv, t)
    fields = [ufl.ln(nu / (model.nu0 - nu)), u, ufl.ln(T)]
    replace = {}
    if model.inverse:
        S, S_wall = exact_shear_stress(model, nu, u, T, xv)
        fields.append(S)
        replace[model.scalars["S_wall"]] = S_wall
    return ufl.as_vector(fields), replace


def manufactured(model: ChuteModel, F, w_ex, extra: dict, rates: dict | None = None):
    """F(w) - F(w_ex) and, with the inverse law, the wall-law rows G(w, S_w) - G(w_ex, S_w_ex)
    with S_w as the unknown scalar: (form, scalars, constraints)."""
    sub = {model.w: w_ex, **extra, **(rates or {})}
    F = F - ufl.replace(F, sub)
    if not model.inverse:
        return F, [], []
    G = model.constraints["wall"]
    return F, [model.scalars["S_wall"]], [G - ufl.replace(G, sub)]


def make_model(cells: int, degree: int, graded: bool = False,
               friction: str = "inverse") -> ChuteModel:
    """The model on a uniform mesh, or graded as the package default (grading 4, surface 1)."""
    disc = Discretization(cells=cells, degree=degree) if graded else \
        Discretization(cells=cells, degree=degree, grading=0.0, surface_grading=0.0)
    model = ChuteModel(PARAMS.replace(friction=friction), disc)
    model.set_scalar("H", HOLDUP)
    model.set_scalar("nu_s", float(exact_fields(np.array(1.0))[0]))
    return model


def interpolate_exact(model: ChuteModel, t: float = 0.0, perturb: float = 0.0) -> None:
    """w <- the exact state at time t, optionally perturbed smoothly (a Newton guess)."""
    nu, u, T = (lambda x, i=i: exact_fields(x, t)[i] for i in range(3))
    model.set_state(lambda x: nu(x) * (1.0 + 0.01 * perturb * np.sin(7.0 * x)),
                    lambda x: u(x) + 0.05 * perturb * np.cos(3.0 * x),
                    lambda x: T(x) * (1.0 + 0.05 * perturb * np.cos(4.0 * x)))


def l2_errors(model: ChuteModel, t=0.0) -> np.ndarray:
    """L2(0, 1) errors in xi of nu, u, T* (and S with the inverse law) of the current state
    against the exact fields."""
    xi = ufl.SpatialCoordinate(model.mesh)[0]
    z, u, s, *S = ufl.split(model.w)
    computed = [model.nu0 / (1.0 + ufl.exp(-z)), u, ufl.exp(s)] + S
    w_ex, _ = exact_state(model, xi, t)
    exact = list(exact_fields(xi, t)) + ([w_ex[3]] if S else [])
    dxq = ufl.Measure("dx", domain=model.mesh, metadata={"quadrature_degree": 12})
    return np.array([math.sqrt(fem.assemble_scalar(fem.form((a - b) ** 2 * dxq)))
                     for a, b in zip(computed, exact)])


def observed_orders(errors: np.ndarray, sizes) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares slopes of log(error) against log(1/size) per field, and the pairwise rates."""
    logh = -np.log(np.asarray(sizes, float))
    loge = np.log(errors)
    slopes = np.polyfit(logh, loge, 1)[0]
    pairs = np.diff(loge, axis=0) / np.diff(logh)[:, None]
    return slopes, pairs


# --- space -----------------------------------------------------------------------------------
def steady_mms_error(cells: int, degree: int, graded: bool = False,
                     friction: str = "inverse") -> np.ndarray:
    model = make_model(cells, degree, graded, friction)
    xi = ufl.SpatialCoordinate(model.mesh)[0]
    w_ex, extra = exact_state(model, xi)
    F, scalars, rows = manufactured(model, model.F_steady, w_ex, extra)
    system = BorderedSystem(F, model.w, scalars, rows, pivoting=model.pivoting,
                            prefix=f"mms_space_{degree}_{cells}_{graded:d}_{friction}_")
    interpolate_exact(model, perturb=1.0)
    system.solve()
    assert np.max(np.abs(system.residual())) < 1e-8
    return l2_errors(model)


@pytest.mark.parametrize("friction", ["inverse", "regularized"])
@pytest.mark.parametrize("degree, order, graded", [(1, 2.0, False), (2, 3.0, False),
                                                   (1, 2.0, True), (2, 3.0, True)])
def test_spatial_order(degree, order, graded, friction):
    """nu, u~, T* at order k + 1; the shear stress S of the inverse law (discontinuous, degree
    k - 1: the flux of the primal method) at order k."""
    meshes = MESHES_GRADED if graded else MESHES
    errors = np.array([steady_mms_error(n, degree, graded, friction) for n in meshes])
    slopes, pairs = observed_orders(errors, meshes)
    print(f"P{degree} {'graded' if graded else 'uniform'} {friction} L2 errors (nu, u, T[, S]) "
          f"on {meshes} cells:\n{errors}\n"
          f"orders {slopes}, pairwise {pairs.tolist()}")
    expected = np.array([order] * 3 + [order - 1.0] * (errors.shape[1] - 3))
    assert np.all(np.abs(slopes - expected) < 0.2), (slopes, errors)
    assert np.all(np.abs(pairs[-1] - expected) < 0.2), (pairs, errors)   # the finest pair too
    # and the errors are small in absolute terms (fields are O(0.1-1))
    assert errors[-1][:3].max() < (3e-4 if degree == 1 else 2e-6)


# --- time ------------------------------------------------------------------------------------
T_FINAL = 1.0
STEPS = (8, 16, 32, 64)


def transient_mms_error(scheme: str, steps: int) -> np.ndarray:
    from granflow_fem.solvers.timestep import Integrator, StepPolicy

    model = make_model(64, 2)
    xi = ufl.SpatialCoordinate(model.mesh)[0]
    time = fem.Constant(model.mesh, 0.0)
    tv = ufl.variable(time)
    w_ex, extra = exact_state(model, xi, tv)
    F, scalars, rows = manufactured(model, model.F, w_ex, extra,
                                    {model.w_dot: ufl.diff(w_ex, tv)})

    def at_time(t: float) -> None:
        time.value = t

    integ = Integrator(F, model.w, model.w_dot, scalars, rows, at_time=at_time,
                       pivoting=model.pivoting, prefix=f"mms_time_{scheme}_{steps}_")
    interpolate_exact(model, 0.0)
    integ.initialize(0.0)
    dt = T_FINAL / steps
    fixed = StepPolicy(atol=1e30, rtol=0.0, max_newton=20)   # never rejects on the error
    order = 1 if scheme == "be" else 2
    for _ in range(steps):
        its, err = integ.step(dt, order, fixed)
        assert err <= 1.0, f"step at t = {integ.t} failed ({its} Newton iterations)"
    assert integ.t == pytest.approx(T_FINAL, rel=1e-12)
    return l2_errors(model, T_FINAL)


@pytest.mark.parametrize("scheme, order", [("be", 1.0), ("bdf2", 2.0)])
def test_time_order(scheme, order):
    errors = np.array([transient_mms_error(scheme, n) for n in STEPS])[:, :3]   # nu, u, T
    slopes, pairs = observed_orders(errors, STEPS)
    print(f"{scheme} L2 errors at t = {T_FINAL} (nu, u, T) with {STEPS} steps:\n{errors}\n"
          f"orders {slopes}, pairwise {pairs.tolist()}")
    assert np.all(np.abs(slopes - order) < 0.2), (slopes, errors)
    assert np.all(np.abs(pairs[-1] - order) < 0.2), (pairs, errors)
