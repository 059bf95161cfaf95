"""Haff's high-density theory (paper §3) solved by the finite-element machinery, against the
analytic Bessel solution of granflow_fem.analytic.

Equations (paper (9)-(11), (20)-(22), (15)-(16); the scaling of analytic.py: z/d measured down
from the free surface, v and u in units of sqrt(g d cos theta), stresses in rho0 g d cos theta).
The normal balance (21), z = t v^2/s~ (s~ = s/d), is used to eliminate the separation s~, so
v/s~ = z/(t v).  What is left is the momentum balance dS/dz = B with the shear stress of (9) and
the pseudo-thermal energy balance (22) with the flux (10), the viscous heating and the
dissipation (11):

    S = -q (z/(t v)) du/dz,                            dS/dz = B = tan(theta),
    d/dz[r (z/t) dv/dz] + q (z/(t v)) (du/dz)^2 - gamma (1 - e^2) z v/t = 0,

with, at the free surface z = 0, S = 0 and zero flux (both natural: the weight z vanishes) and, at
the plane z = h, the wall laws (15) and (16) (N_f = 0) with n = -e_z:

    S = c phi' u v/s~ = c phi' u z/(t v),
    r (z/t) dv/dz = c phi' u^2 z/(t v) - (a/2)(1 - e_w^2) v z/t.

These reduce to (23)-(28) -- u' = -(t/q) B v, (z v')' = (L - M B^2) z v, u = t B v/(c phi') and
v' = (m B^2 - l) v at z = h -- but the finite-element problem solves them as the coupled
nonlinear system above, not the reduced linear one.  The depth h is not given: it is an R-space
scalar unknown, and the amplitude of the solution (A = v at the free surface, Haff's "A") closes
it, one bordered row.  On x = z/h in [0, 1] (times t, then the momentum row times -t):

    momentum:  int q x/v u_x psi_x dx + c phi' h u/v psi |_{x=1} - t B h int psi dx = 0
    energy:    int r x v_x p_x dx - int [q x u_x^2/v - gamma (1 - e^2) h^2 x v] p dx
               - h [c phi' u^2/v - (a/2)(1 - e_w^2) v] p |_{x=1} = 0
    amplitude: v(0) - A = 0.

The exact solution is v = A I0(W z) (Case 1, smooth plane, 15 deg) or A J0(Omega z) (Case 2,
rough plane, 18.5 deg), u from (33)/(36), the depth h/d from (30), T* = v^2/3, and
mdot* = nu0 sqrt(cos theta) int_0^h u dz/(1 + s/d)^3 (37)-(38).  Newton starts from a crude guess
(v = A, u uniform, h 30 % off; 11-36 iterations).  Uniform meshes; errors of the profiles are L2
in x relative to the field's maximum, of depth and mdot* relative.  Measured orders (finest pair):

    smooth P1 (32-256 cells): v, u, T 2.01, depth 2.00, mdot 2.00; on 256 cells v 2.4e-4,
        u 6.1e-4, depth 2.3e-4, mdot 8.7e-4 (the I0 profile rises 9x: P1 needs many cells)
    rough  P1 (32-256 cells): v 2.03, u 2.02, depth 2.00, mdot 2.01; on 256 cells 6e-6 - 5e-5
    smooth P2 (16-128 cells): v 3.4, u 3.9, depth 4.00, mdot 4.00; on 128 cells v 4e-8, depth 2e-8
    rough  P2 (16-128 cells): v 3.8, u 3.5, depth 3.9, mdot 3.9; on 128 cells v 1.5e-9,
        depth 1e-10

The depth converges at order 2k (it is an eigenvalue of the linear problem behind (24), (27)),
mdot* with it; the P2 profiles follow the depth error, O(h^4), on these meshes, because their
own O(h^3) part is still smaller (the smooth-plane v rate falls 3.9 -> 3.7 -> 3.4 toward 3).
Asserted: depth and mdot* orders within 0.2 of 2k, profile orders above k + 1 - 0.2, errors
decreasing and small.

Reusable: ``HaffProblem`` is self-contained (it needs only analytic.haff_constants and
solver.BorderedSystem); it could move to granflow_fem as the FE form of Haff's theory.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import ufl
from mpi4py import MPI
from scipy import special

import basix.ufl
import granflow_fem  # noqa: F401  (first: it loads the wheel's MPI/PETSc libraries for dolfinx)
from dolfinx import fem, mesh
from granflow_fem.physics import analytic
from granflow_fem.core.parameters import Parameters, make_parameters
from granflow_fem.solvers.bordered import BorderedSystem

SURFACE, BASE = 1, 2                  # x = 0 (free surface), x = 1 (the plane)
# smooth 15 deg: Case 1, h/d = 17.10, v rises 9x from the surface to the plane;
# rough 18.5 deg: Case 2, h/d = 20.41, v falls to 0.82 of its surface value (at the paper's
# 19.5 deg the rough-plane layer is 0.75 d deep and v varies by 0.3 %: too easy a test)
CASES = {"smooth": make_parameters("smooth", theta=15.0),
         "rough": make_parameters("rough", theta=18.5)}
AMPLITUDE = 0.5                       # A, v at the free surface, in sqrt(g d cos theta)
MESHES = {1: (32, 64, 128, 256), 2: (16, 32, 64, 128)}   # P1 is pre-asymptotic below 32 cells
OPTIONS = {"snes_rtol": 1e-12, "snes_atol": 1e-12, "snes_stol": 0.0}


class HaffProblem:
    """Haff's steady chute flow on x = z/h in [0, 1] in UFL, depth h an R-space unknown.

    Attributes:
        w: the state (v, u), P-degree Lagrange each.
        h: the depth h/d (R-space Function), closed by v(0) = amplitude.
        system: the BorderedSystem [F; v(0) - A] in (w, h).
    """

    def __init__(self, params: Parameters, cells: int, degree: int, amplitude: float) -> None:
        self.params, self.amplitude = params, amplitude
        msh = mesh.create_unit_interval(MPI.COMM_SELF, cells)
        facets = [mesh.locate_entities_boundary(msh, 0, lambda p, x0=x0: np.isclose(p[0], x0))
                  for x0 in (0.0, 1.0)]
        idx = np.concatenate(facets).astype(np.int32)
        val = np.concatenate([np.full(len(facets[0]), SURFACE),
                              np.full(len(facets[1]), BASE)]).astype(np.int32)
        order = np.argsort(idx)
        tags = mesh.meshtags(msh, 0, idx[order], val[order])
        self.mesh, self.dx = msh, ufl.Measure("dx", domain=msh)
        ds = ufl.Measure("ds", domain=msh, subdomain_data=tags)
        el = basix.ufl.element("Lagrange", "interval", degree)
        self.V = fem.functionspace(msh, basix.ufl.mixed_element([el, el]))
        self.w = fem.Function(self.V)
        self.h = fem.Function(fem.functionspace(msh, basix.ufl.real_element("interval", ())))

        k = analytic.haff_constants(params.nu0)
        t, q, r, gam, a, c = (k[name] for name in ("t", "q", "r", "gamma", "a", "c"))
        B, e, e_w, spec = params.B, params.e, params.e_w, params.specularity
        x = ufl.SpatialCoordinate(msh)[0]
        v, u = ufl.split(self.w)
        p, psi = ufl.TestFunctions(self.V)
        h, dx = self.h, self.dx
        F_momentum = (q * x / v * u.dx(0) * psi.dx(0) - t * B * h * psi) * dx \
            + c * spec * h * u / v * psi * ds(BASE)
        F_energy = (r * x * v.dx(0) * p.dx(0)
                    - (q * x * u.dx(0) ** 2 / v - gam * (1 - e**2) * h**2 * x * v) * p) * dx \
            - h * (c * spec * u**2 / v - 0.5 * a * (1 - e_w**2) * v) * p * ds(BASE)
        self.F = F_momentum + F_energy
        self.amplitude_row = (v - amplitude) * ds(SURFACE)
        self.system = BorderedSystem(self.F, self.w, [self.h], [self.amplitude_row],
                                     options=OPTIONS, prefix=f"haff_{cells}_{degree}_")
        # mdot* = nu0 sqrt(cos theta) h int_0^1 u (z/(z + t v^2))^3 dx, z = h x   (37)
        z = h * x
        self.mdot = fem.form(params.nu0 * math.sqrt(math.cos(math.radians(params.theta)))
                             * h * u * (z / (z + t * v**2)) ** 3 * dx)

    def solve(self, depth_guess: float) -> int:
        """Newton from v = A, a uniform u = the slip velocity of (26) for v = A, and h given."""
        k = analytic.haff_constants(self.params.nu0)
        u0 = k["t"] * self.params.B * self.amplitude / (k["c"] * self.params.specularity)
        self.w.sub(0).interpolate(lambda x: np.full(x.shape[1], self.amplitude))
        self.w.sub(1).interpolate(lambda x: np.full(x.shape[1], u0))
        self.h.x.array[:] = depth_guess
        return self.system.solve()

    @property
    def depth(self) -> float:
        return float(self.h.x.array[0])

    def errors(self) -> dict[str, float]:
        """L2 errors of v, u, T* = v^2/3 on [0, 1] in x, relative to each field's maximum, and
        relative errors of the depth and of mdot*, against the analytic solution."""
        params, A = self.params, self.amplitude
        sol = analytic.haff(params)
        h_ex = sol["depth"]
        kappa = math.sqrt(abs(sol["L"] - sol["M"] * params.B**2))
        shape = {1: special.i0, 2: special.j0}[sol["case"]]
        # the exact profiles interpolated in degree + 4 (its error is far below the FE error)
        Q = fem.functionspace(self.mesh, ("Lagrange", self.V.sub(0).element.basix_element.degree
                                          + 4))
        v_ex, u_ex = fem.Function(Q), fem.Function(Q)
        v_ex.interpolate(lambda x: A * shape(kappa * h_ex * x[0]))
        u_ex.interpolate(lambda x: analytic.haff_velocity(params, A, h_ex * x[0]))
        v, u = ufl.split(self.w)
        dxq = ufl.Measure("dx", domain=self.mesh, metadata={"quadrature_degree": 14})

        def rel_l2(a, b, scale):
            return math.sqrt(fem.assemble_scalar(fem.form((a - b) ** 2 * dxq))) / scale

        v_max = A * max(shape(0.0), shape(kappa * h_ex))
        u_max = float(np.max(analytic.haff_velocity(params, A, np.linspace(0.0, h_ex, 201))))
        return {"v": rel_l2(v, v_ex, v_max), "u": rel_l2(u, u_ex, u_max),
                "T": rel_l2(v**2 / 3, v_ex**2 / 3, v_max**2 / 3),
                "depth": abs(self.depth / h_ex - 1.0),
                "mdot": abs(fem.assemble_scalar(self.mdot) / analytic.haff_mass_flow(params, A)
                            - 1.0)}


def solve_case(plane: str, cells: int, degree: int) -> tuple[HaffProblem, int]:
    params = CASES[plane]
    prob = HaffProblem(params, cells, degree, AMPLITUDE)
    its = prob.solve(1.3 * analytic.haff(params)["depth"])
    return prob, its


def orders(values, sizes) -> np.ndarray:
    return np.diff(np.log(values)) / np.diff(-np.log(np.asarray(sizes, float)))


@pytest.mark.parametrize("plane", ["smooth", "rough"])
def test_haff_cases_are_the_papers(plane):
    """15 deg smooth is Case 1 (I0, T hottest at the plane), 18.5 deg rough is Case 2 (J0,
    T hottest at the free surface) -- and the FE solution shows the same ordering."""
    prob, _ = solve_case(plane, 16, 2)
    sol = analytic.haff(prob.params)
    assert sol["case"] == {"smooth": 1, "rough": 2}[plane]
    v = prob.w.sub(0).collapse()
    xs = v.function_space.tabulate_dof_coordinates()[:, 0]
    v_surface, v_base = (v.x.array[np.argmin(abs(xs - x0))] for x0 in (0.0, 1.0))
    assert (v_base > v_surface) == (plane == "smooth")
    assert v_surface == pytest.approx(AMPLITUDE, rel=1e-12)


@pytest.mark.parametrize("plane", ["smooth", "rough"])
@pytest.mark.parametrize("degree", [1, 2])
def test_haff_fe_converges_to_bessel_solution(plane, degree):
    """Depth and mdot* converge at order 2k (the depth is an eigenvalue-like scalar), the L2
    errors of v, u, T at least at order k + 1 -- with P2 they follow the depth error, O(h^4),
    on these meshes, because the O(h^3) part is smaller there."""
    meshes = MESHES[degree]
    results = []
    for n in meshes:
        prob, its = solve_case(plane, n, degree)
        assert np.max(np.abs(prob.system.residual())) < 1e-10
        results.append(prob.errors())
    table = {key: np.array([r[key] for r in results]) for key in results[0]}
    print(f"\nHaff {plane} P{degree} on {meshes} cells: " + "; ".join(
        f"{k} {np.array2string(v, precision=3)} (orders {np.round(orders(v, meshes), 2).tolist()})"
        for k, v in table.items()))
    for key in ("depth", "mdot"):
        rates = orders(table[key], meshes)
        assert abs(rates[-1] - 2 * degree) < 0.2, (key, table[key], rates)
    for key in ("v", "u", "T"):
        rates = orders(table[key], meshes)
        assert rates[-1] > degree + 1 - 0.2, (key, table[key], rates)
        assert np.all(np.diff(table[key]) < 0), (key, table[key])
    bounds = {1: dict(v=1e-3, u=2e-3, T=2e-3, depth=1e-3, mdot=3e-3),
              2: dict(v=1e-7, u=1e-7, T=1e-7, depth=1e-7, mdot=1e-7)}[degree]
    for key, bound in bounds.items():
        assert table[key][-1] < bound, (key, table[key][-1])
