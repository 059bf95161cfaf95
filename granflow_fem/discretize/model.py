"""The transient chute-flow model of docs/model.md §5a, written once in UFL.

Fully developed flow down a plane: fields depend on the distance y from the plane and time t.
The mass coordinate xi = m/M in [0, 1] (m the mass per unit area below y) makes continuity (1)
exact, puts the free surface at xi = 1 and turns the hold-up H = M/(rho_p d) into a parameter.
Scales: length d, velocity sqrt(g d cos theta), time sqrt(d/(g cos theta)), T* = T/(g d cos theta),
stress rho_p g d cos theta.  With d/dy~ = (nu/H) d/dxi the equations (1)-(3) read

    normal:      f1 T* + N_f* = H (1 - xi) + W(nu_s)                       (quasi-static, A1)
    tangential:  du~/dt~ = B + (1/H) dS/dxi                                            (2)
    friction:    f2 sqrt(T*) gamma = smax(S - N_f* sin(phi)) - smax(-S - N_f* sin(phi))
    energy:      (3/2) dT*/dt~ = (1/H) d/dxi[f3 sqrt(T*) (nu/H) dT*/dxi] + S_c gamma / nu
                                 - f5 T*^(3/2)/nu + (f1 T*/nu^2) dnu/dt~

with gamma = (nu/H) du~/dxi and S_c = f2 sqrt(T*) gamma the collisional + kinetic shear stress
(friction does no work on the pseudo-thermal energy, section 2).  Boundary conditions: at the
free surface xi = 1 zero energy flux and S = B W, at the plane xi = 0 the wall laws (17)-(18).

The friction law (``friction="inverse"``, the default) is the Coulomb law solved for the shear
rate: the shear stress S is a field of its own, discontinuous of degree k - 1 (the space of
du~/dxi, so that a linear law would give back the primal Galerkin method exactly), and the wall
shear stress S_w is a scalar unknown closed by the inverse wall law (17),

    phi' c(nu) sqrt(T*) u~(0) = smax(S_w - N_f* tan(delta_w)) - smax(-S_w - N_f* tan(delta_w)),

smax(x) = (x + sqrt(x^2 + delta^2))/2 with delta = eps (f1 T* + N_f*): where the stress is below
the yield stress the layer locks (the wall sticks) up to O(eps^2).  ``friction="regularized"``
is the forward law S = S_c + N_f* sin(phi) gamma/sqrt(gamma^2 + eps^2) with S_w from (17) in
the same form, which biases every result at O(eps).

With ``yield_vertices`` set, mesh vertices follow the yield surfaces of the locked parts (where
the shear stress S meets the yield stress N_f* sin(phi)): the mesh lives in eta in [0, 1] and
xi = X(eta) is piecewise linear with X(eta_kj) = xi_Yj, the scalar unknowns "xi_yield<j>" each
closed by the yield condition S = N_f* sin(phi) at its vertex.  With a fixed mesh the kink of
the shear rate crosses quadrature points as the state moves, so the discrete steady states are
only piecewise smooth in the parameters (slope jumps of mdot*(h/d) of 0.4 % at h/d 30) and
mdot* converges irregularly; with a vertex on each yield surface they are smooth and converge
at the regular order (docs/model.md §5a).

With ``normal_inertia=True`` the normal balance is the full normal momentum of docs/model.md §5b:
a normal velocity v~ (v~(0) = 0, its multiplier the base normal stress "reaction"), the
kinematics d(1/nu)/dt~ = (1/H) dv~/dxi, dv~/dt~ = -1 - (1/H) dSigma/dxi with Sigma = f1 T* + N_f*
minus the viscous normal stress [(4/3) f2 + bulk viscosity] sqrt(T*) dv~/dy~, Sigma(1) = W, and
the pressure and viscous normal work in the energy equation.

The closures (g0, f1 ... f5, N_f*, the Coulomb and wall laws, W) are the methods of the model's
closure set (:class:`granflow_fem.physics.closures.ClosureSet`, the paper's by default).

The unknowns are transformed so that every Newton iterate is physical:
    nu = nu0 / (1 + exp(-z))   (0 < nu < nu0),    T* = exp(lnT)   (T* > 0),    u~ = u.
The residual F(w, w_dot) is written once; the steady problem is F(w, 0).  Scalars (the hold-up H,
the surface volume fraction nu_s, the depth A and every physical parameter) are R-space
functions, so that any of them can be an unknown or a continuation parameter and UFL gives the
exact derivative with respect to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import ufl
from mpi4py import MPI

import basix.ufl
from dolfinx import fem, mesh

from ..core.errors import ParameterError
from ..core.parameters import REGISTRY, Parameters
from ..physics.closures import LUN_JOHNSON_JACKSON, ClosureSet, backend

BASE, SURFACE, YIELD = 1, 2, 3
TOL_CELLS = (25, 10000)    # the cells a tolerance-driven solve starts from and never exceeds

# the R-space scalars of the parameters that have one (continuable; angles in radians)
_SCALAR_PARAMS = tuple(p.scalar for p in REGISTRY.values() if p.to_model is not None)


@dataclass(frozen=True)
class Discretization:
    """Mesh and element choice.

    Attributes:
        cells: number of cells in xi.
        degree: Lagrange degree (1, 2 or 3) of every field.
        grading: strength of the geometric grading toward the plane (0 = uniform); cell sizes
            grow like exp(grading * xi).
        surface_grading: the same toward the free surface (0 = none).
    """

    cells: int = 200
    degree: int = 2
    grading: float = 4.0
    surface_grading: float = 1.0

    def __post_init__(self) -> None:
        if self.cells < 4:
            raise ValueError(f"cells = {self.cells} must be at least 4")
        if self.degree not in (1, 2, 3):
            raise ValueError(f"degree = {self.degree} must be 1, 2 or 3")
        if self.grading < 0 or self.surface_grading < 0:
            raise ValueError("grading must be non-negative")


def graded_points(disc: Discretization) -> np.ndarray:
    """Vertices in xi: a mapped uniform grid, fine near xi = 0 (and xi = 1 if asked)."""
    t = np.linspace(0.0, 1.0, disc.cells + 1)   # the uniform mesh parameter
    a, b = disc.grading, disc.surface_grading

    def density_integral(x):  # cell size ~ 1/density; density exp(-a x) + exp(-b (1 - x))
        base = x if a == 0 else (1.0 - np.exp(-a * x)) / a
        top = x if b == 0 else (np.exp(-b * (1.0 - x)) - np.exp(-b)) / b
        return base + (top if b > 0 else 0.0)

    x = invert_increasing(density_integral, t * density_integral(1.0), 0.0, 1.0)  # t = G/G(1)
    x[0], x[-1] = 0.0, 1.0
    return x


def invert_increasing(f, target: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """x in [lo, hi] with f(x) = target for an increasing vectorized f: bisection, elementwise,
    to the last bit (60 halvings)."""
    a, b = np.full_like(target, lo, dtype=float), np.full_like(target, hi, dtype=float)
    for _ in range(60):
        mid = 0.5 * (a + b)
        low = f(mid) < target
        a, b = np.where(low, mid, a), np.where(low, b, mid)
    return 0.5 * (a + b)


class _MappedMeasure:
    """dxi = J deta for the mapped coordinate xi = X(eta): ``integrand * dx`` is the form of
    integrand * J on the mesh."""

    def __init__(self, measure: ufl.Measure, J) -> None:
        self.measure, self.J = measure, J

    def __rmul__(self, integrand) -> ufl.Form:
        return (integrand * self.J) * self.measure


class ChuteModel:
    """Fields, scalars and the UFL residual of one chute configuration.

    Attributes:
        w, w_dot: the state (z, u, lnT[, v][, S]) and its time derivative (Functions on V).
        dofs: per field name ("z", "u", "lnT", "v", "S") its dofs in w, sorted by xi; xi the
            nodes of the continuous fields.
        scalars: R-space Functions by name: "H", "nu_s", "depth" and the physical parameters.
        F: the residual form F(w, w_dot) (tested with the test functions of every field).
        constraints: UFL functionals by name: "nu_s" (nu(1) - nu_s), "depth" (A(w) - depth) and
            with the inverse friction law "wall" (the inverse wall law for S_w).
        mdot_density: H sqrt(cos theta) u~, whose integral over xi is mdot*.
        functionals: UFL functionals of the state: "depth", "holdup", "mdot".
        closures: the closure set the forms are built from.
    """

    def __init__(self, params: Parameters, disc: Discretization = Discretization(),
                 comm: MPI.Comm = MPI.COMM_SELF, normal_inertia: bool = False,
                 yield_vertices: tuple[int, ...] = (),
                 closures: ClosureSet = LUN_JOHNSON_JACKSON) -> None:
        self.disc = disc
        self.closures = closures
        self.normal_inertia = normal_inertia
        x = graded_points(disc)
        if list(yield_vertices) != sorted(set(yield_vertices)) or \
                any(not 0 < k < disc.cells for k in yield_vertices):
            raise ValueError(f"yield_vertices {yield_vertices} must be increasing interior "
                             f"vertices (1 ... {disc.cells - 1})")
        if yield_vertices and normal_inertia:
            raise ValueError("yield vertices are for the quasi-static model (5a) only")
        self.yield_vertices = tuple(yield_vertices)
        self.vertices = x                       # eta of the mesh vertices, increasing
        cells = np.stack([np.arange(disc.cells), np.arange(1, disc.cells + 1)], axis=1)
        coord = basix.ufl.element("Lagrange", "interval", 1, shape=(1,))
        self.mesh = mesh.create_mesh(comm, cells.astype(np.int64), ufl.Mesh(coord),
                                     x.reshape(-1, 1))
        fdim = 0
        facets = mesh.locate_entities_boundary(self.mesh, fdim, lambda p: np.isclose(p[0], 0.0))
        top = mesh.locate_entities_boundary(self.mesh, fdim, lambda p: np.isclose(p[0], 1.0))
        idx = np.concatenate([facets, top]).astype(np.int32)
        val = np.concatenate([np.full(len(facets), BASE), np.full(len(top), SURFACE)]).astype(np.int32)
        order = np.argsort(idx)
        tags = mesh.meshtags(self.mesh, fdim, idx[order], val[order])
        ds = ufl.Measure("ds", domain=self.mesh, subdomain_data=tags)
        # a fixed quadrature degree 2k + 2: UFL's estimate for these nonpolynomial integrands
        # is 40, which made assembly 3x slower; the mdot* error stays at the discretization
        # error (Table 3, graded 200 cells 1.59e-7 -> 1.56e-7; 3k + 2 is no better)
        dx = ufl.Measure("dx", domain=self.mesh,
                         metadata={"quadrature_degree": 2 * disc.degree + 2})
        self.ds, self._dx_eta = ds, dx
        if yield_vertices:                    # the vertices as interior facets YIELD + j
            self.mesh.topology.create_connectivity(fdim, 1)
            found = [mesh.locate_entities(self.mesh, fdim, lambda p, e=x[k]: np.isclose(p[0], e))
                     for k in yield_vertices]
            idx = np.concatenate(found).astype(np.int32)
            val = np.concatenate([np.full(len(f), YIELD + j) for j, f in enumerate(found)])
            order = np.argsort(idx)
            self.dS = ufl.Measure("dS", domain=self.mesh, subdomain_data=mesh.meshtags(
                self.mesh, fdim, idx[order], val[order].astype(np.int32)))

        el = basix.ufl.element("Lagrange", "interval", disc.degree)
        flux_el = basix.ufl.element("DG", "interval", disc.degree - 1)   # the space of u~'
        self.inverse = params.friction == "inverse"
        if self.inverse and params.specularity == 0.0:
            raise ParameterError("specularity = 0 leaves the wall slip undetermined by the inverse "
                                 "friction law (no collisional wall drag): use --friction "
                                 "regularized")
        # the steady momentum rows of the inverse law and the kinematic rows of 5b have no
        # diagonal: their systems need LU with pivoting
        self.pivoting = self.inverse or normal_inertia
        # with normal inertia z is discontinuous of one degree less: the kinematic equation
        # d(1/nu)/dt = v'/H then pairs v' with its own space (equal-order continuous z leaves
        # a spurious neutral checkerboard mode of 1/nu)
        elements = [flux_el if normal_inertia else el, el, el] + [el] * normal_inertia \
            + [flux_el] * self.inverse
        self.V = fem.functionspace(self.mesh, basix.ufl.mixed_element(elements))
        self.R = fem.functionspace(self.mesh, basix.ufl.real_element("interval", ()))
        self.w = fem.Function(self.V, name="state")
        self.w_dot = fem.Function(self.V, name="rate")
        self.scalars: dict[str, fem.Function] = {}
        self.yield_names = tuple(f"xi_yield{j}" for j in range(len(yield_vertices)))
        for name in ("H", "nu_s", "depth", "reaction", "S_wall") + self.yield_names \
                + _SCALAR_PARAMS:
            self.scalars[name] = fem.Function(self.R, name=name)
        for name, k in zip(self.yield_names, yield_vertices):
            self.set_scalar(name, x[k])          # the identity map to start from
        # per field: its dofs in w sorted by xi ("z", "u", "lnT", ["v"], ["S"])
        names = ["z", "u", "lnT"] + ["v"] * normal_inertia + ["S"] * self.inverse
        self.dofs: dict[str, np.ndarray] = {}
        for i, name in enumerate(names):
            Vi, (dofs,) = self.V.sub(i).collapse()
            xs = Vi.tabulate_dof_coordinates()[:, 0]
            order = np.argsort(xs, kind="stable")
            self.dofs[name] = dofs[order]
            if name == "u":
                self.xi = xs[order]           # the nodes of the continuous fields
        self.nu0 = params.nu0  # fixed: sets the transform and the packing limit
        self.fixed = {"nu0": params.nu0, "p": params.p, "n": params.n, "k": params.k_surface,
                      "friction": params.friction}
        self.set_parameters(params)
        self._build_forms()

    # --- parameters -------------------------------------------------------------------------
    def set_parameters(self, params: Parameters) -> None:
        """Load a parameter set into the R-space scalars (forms are not recompiled)."""
        changed = {k: v for k, v in dict(nu0=params.nu0, p=params.p, n=params.n,
                                          k=params.k_surface, friction=params.friction).items()
                   if v != self.fixed[k]}
        if changed:
            raise ValueError(f"{sorted(changed)} change the compiled forms; build a new model")
        self.params = params
        for name, value in params.model_scalars().items():
            self.scalars[name].x.array[:] = value

    def scalar(self, name: str) -> float:
        return float(self.scalars[name].x.array[0])

    def _knots(self, scalar, vertex=float) -> tuple[list, list]:
        """The knots (eta, xi) of the map X: the ends and the yield vertices (``scalar`` gives a
        yield position from its name, ``vertex`` wraps a vertex position)."""
        return ([0.0] + [vertex(self.vertices[k]) for k in self.yield_vertices] + [1.0],
                [0.0] + [scalar(name) for name in self.yield_names] + [1.0])

    def stretches(self) -> np.ndarray:
        """dxi/deta on each segment between the knots of the map (empty without yield
        vertices)."""
        if not self.yield_vertices:
            return np.zeros(0)
        e, X = self._knots(self.scalar)
        return np.diff(X) / np.diff(e)

    def mapped(self, eta: np.ndarray) -> np.ndarray:
        """xi = X(eta) of mesh points (the identity without yield vertices)."""
        return np.interp(eta, *self._knots(self.scalar)) if self.yield_vertices else eta

    def set_scalar(self, name: str, value: float) -> None:
        self.scalars[name].x.array[:] = value

    # --- the residual ---------------------------------------------------------------------
    def _build_forms(self) -> None:
        c = self.scalars
        nu0, p, n, k = (self.fixed[key] for key in ("nu0", "p", "n", "k"))
        H, nu_s = c["H"], c["nu_s"]
        B, cos_t = ufl.tan(c["theta"]), ufl.cos(c["theta"])
        eps = c["eps"]
        eta = ufl.SpatialCoordinate(self.mesh)[0]
        ds = self.ds
        xi, J = eta, None
        if self.yield_vertices:   # xi = X(eta), piecewise linear through the knots
            # the vertices as constants: one compiled form for any choice of them
            e, X = self._knots(lambda name: c[name], lambda v: fem.Constant(self.mesh, v))
            for j in range(len(e) - 1, 0, -1):      # segment j - 1 below knot j, built downward
                slope = (X[j] - X[j - 1]) / (e[j] - e[j - 1])
                piece = X[j - 1] + (eta - e[j - 1]) * slope
                xi, J = (piece, slope) if J is None else \
                    (ufl.conditional(ufl.lt(eta, e[j]), piece, xi),
                     ufl.conditional(ufl.lt(eta, e[j]), slope, J))
        self.dx = dx = self._dx_eta if J is None else _MappedMeasure(self._dx_eta, J)

        def d(f):                 # d/dxi
            return f.dx(0) if J is None else f.dx(0) / J

        z, u, lnT, *rest = ufl.split(self.w)
        zd, ud, lnTd, *rest_d = ufl.split(self.w_dot)
        q_n, q_u, q_T, *q_rest = ufl.TestFunctions(self.V)
        nu = nu0 / (1.0 + ufl.exp(-z))
        T = ufl.exp(lnT)
        sqT = ufl.exp(0.5 * lnT)
        nu_dot = nu * (1.0 - nu / nu0) * zd
        T_dot = T * lnTd

        cs = self.closures
        P_c, Nf = self._normal_stresses(nu, T, c)
        W = cs.surface_load(nu_s, nu0, k)
        gamma = nu / H * d(u)                       # du~/dy~
        S_c = cs.f2(nu, nu0) * sqT * gamma             # collisional + kinetic shear stress
        wall = cs.wall_slip(nu, nu0, c["specularity"])
        Y, Y_wall = cs.yield_stress(Nf, c["phi"]), cs.wall_yield_stress(Nf, c["delta"])
        if self.inverse:          # S and S_w are unknowns; the Coulomb law gives the shear rates
            S, q_S = rest.pop(), q_rest.pop()
            rest_d.pop()
            S_wall = c["S_wall"]
            width = eps * (P_c + Nf)                    # delta, relative to the normal stress
            F_friction = (S_c - cs.coulomb_inverse(S, Y, width)) * q_S * dx
            wall_law = (wall * sqT * u - cs.coulomb_inverse(S_wall, Y_wall, width)) * ds(BASE)
        else:
            S = S_c + cs.coulomb_regularized(Y, gamma, eps)
            S_wall = wall * sqT * u + cs.coulomb_regularized(Y_wall, u, eps)           # (17)
        Q_in = cs.wall_energy_flux(nu, nu0, T, u, c["specularity"], c["e_w"]) * sqT   # (18)
        flux = cs.f3(nu, nu0) * sqT * nu / H * T * d(lnT)     # f3 sqrt(T) dT/dy~

        if self.normal_inertia:   # 5b: kinematics d(1/nu)/dt~ = v~'/H, normal momentum for v~
            (v,), (vd,), (q_v,) = rest, rest_d, q_rest
            sigma_v = (4.0 / 3.0 * cs.f2(nu, nu0) + cs.bulk_viscosity(nu, nu0)) * sqT * nu / H \
                * d(v)                                          # viscous normal stress
            Sigma = P_c + Nf - sigma_v
            F_normal = (-H * nu_dot / nu**2 - d(v)) * q_n * dx \
                + (H * vd * q_v + H * q_v - Sigma * d(q_v)) * dx \
                + W * q_v * ds(SURFACE) - c["reaction"] * q_v * ds(BASE)
            work = (P_c - sigma_v) * d(v)                      # -p dv/dy + viscous work
        else:                     # 5a: quasi-static normal balance
            F_normal = (P_c + Nf - H * (1.0 - xi) - W) * q_n * dx        # (A1)
            work = -H * P_c / nu**2 * nu_dot                      # pressure work, -p dv/dy
        F_momentum = (H * ud * q_u + S * d(q_u) - H * B * q_u) * dx \
            + S_wall * q_u * ds(BASE) - B * W * q_u * ds(SURFACE)
        if self.inverse:
            F_momentum += F_friction
        # the pseudo-thermal energy terms; F_energy tested with q_T = 1 is the budget
        # d/dt int (3/2) nu T* dy~ = production - dissipation + wall_flux + work (pressure work)
        rate, production = 1.5 * H * T_dot, S_c * d(u)
        dissipation = H * cs.f5(nu, nu0, c["e"]) * T * sqT / nu
        F_energy = ((rate - production + dissipation + work) * q_T + flux * d(q_T)) * dx \
            - Q_in * q_T * ds(BASE)
        self.F = F_normal + F_momentum + F_energy
        self._nodal_exprs = {"z": z, "S": S}
        self.energy_budget = {"rate": rate * dx, "production": production * dx,
                              "dissipation": dissipation * dx, "wall_flux": Q_in * ds(BASE),
                              "work": -work * dx}
        # F_momentum tested with q_u = u~: d/dt int nu u~^2/2 dy~ = gravity - dissipation
        # - wall + surface (the work of gravity, of the shear stress, at the plane, at the top)
        self.kinetic_budget = {"rate": H * u * ud * dx, "gravity": H * B * u * dx,
                               "dissipation": S * d(u) * dx, "wall": S_wall * u * ds(BASE),
                               "surface": B * W * u * ds(SURFACE)}
        zero = ufl.as_vector([0.0] * self.V.num_sub_spaces)
        self.F_steady = ufl.replace(self.F, {self.w_dot: zero})

        depth = H / nu * dx                                      # A = H int dxi / nu
        self.mdot_density = H * ufl.sqrt(cos_t) * u              # mdot* = int of it dxi
        mdot = self.mdot_density * dx
        self.constraints = {"nu_s": (nu - nu_s) * ds(SURFACE), "depth": depth - c["depth"] * dx}
        # algebraic scalars of the transient problem and the constraints that close them
        self.closure = [("nu_s", "nu_s")]
        if self.inverse:          # the wall shear stress, closed by the inverse wall law (17)
            self.constraints["wall"] = wall_law
            self.closure.append(("S_wall", "wall"))
        for j, name in enumerate(self.yield_names):   # the yield condition at its vertex
            self.constraints[name] = ufl.avg(S - Y) * self.dS(YIELD + j)
            self.closure.append((name, name))
        if self.normal_inertia:   # v~(0) = 0, with the base normal stress as its multiplier
            self.constraints["v_base"] = v * ds(BASE)
            self.closure.append(("reaction", "v_base"))
        self.functionals = {"depth": depth, "holdup": H * dx, "mdot": mdot,
                            "mass": nu * (H / nu) * dx,              # int nu dy~ (= H)
                            "kinetic": 0.5 * H * u**2 * dx,          # int nu u~^2/2 dy~
                            "thermal": 1.5 * H * T * dx}             # int (3/2) nu T* dy~
        self._compiled = {k: fem.form(self.functionals[k]) for k in ("depth", "holdup", "mdot")}
        self._budget: dict | None = None

    def _normal_stresses(self, nu, T, c):
        """The collisional-kinetic f1 T* and frictional N_f* parts of the normal stress (A1),
        eq. (4)-(5) and (14) of the model's closure set: in UFL with c the R-space scalars, or in numpy with c their
        current values."""
        cs = self.closures
        Nf = cs.frictional_normal_stress(nu, self.nu0, c["nu_min"], c["Fr_star"], self.fixed["p"],
                                         self.fixed["n"], backend(nu).cos(c["theta"]), c["p_f"])
        return cs.f1(nu, self.nu0) * T, Nf

    def _values(self) -> dict:
        """The current values of the scalars, by name."""
        return {k: self.scalar(k) for k in self.scalars}

    def normal_balance(self, T: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, float]:
        """nu at the points xi (the last one the surface) from the quasi-static normal balance
        (A1) f1(nu) T* + N_f(nu) = H (1 - xi) + W(nu_s) at the given T* and the current H:
        elementwise bisection in nu (the left side grows with nu) inside a fixed-point iteration
        for the surface value nu_s.  Returns nu and nu_s."""
        c = self._values()

        def stress(nu: np.ndarray) -> np.ndarray:
            return sum(self._normal_stresses(nu, T, c))

        nu_s = 0.5 * self.nu0                 # a fixed start: the result depends on T, H only
        for _ in range(40):
            load = c["H"] * (1.0 - xi) + self.closures.surface_load(nu_s, self.nu0,
                                                                     self.fixed["k"])
            nu = invert_increasing(stress, load, 0.0, self.nu0)
            converged = abs(nu[-1] - nu_s) < 1e-14
            nu_s = float(nu[-1])
            if converged:
                break
        return nu, nu_s

    # --- derived quantities (numpy, on the current state) ---------------------------------
    def evaluate(self) -> dict:
        """Scalar results of the current state (paper's starred quantities)."""
        vals = {k: fem.assemble_scalar(f) for k, f in self._compiled.items()}
        A, H = vals["depth"], vals["holdup"]
        z, u, lnT = (self.w.x.array[self.dofs[k][[0, -1]]] for k in ("z", "u", "lnT"))   # plane, surface
        scale = math.sqrt(A * math.tan(self.scalar("theta")))    # u* = u~ / sqrt(A B)
        with np.errstate(over="ignore"):     # a diverging state gives inf, not an exception
            T_base = float(np.exp(lnT[0]))
        return dict(depth=A, holdup=H, mdot=vals["mdot"], T_base=T_base,
                    u_slip=u[0] / scale, u_surface=u[1] / scale, nu_mean=H / A,
                    nu_surface=self.nu0 / (1.0 + float(np.exp(-min(z[1], 700.0)))))

    def budget(self) -> dict:
        """Mass int nu dy~ (= H exactly in the mass coordinate), kinetic and pseudo-thermal
        energy per unit area of the current state (units rho_p d, rho_p d^2 g cos theta)."""
        if self._budget is None:
            self._budget = {k: fem.form(self.functionals[k]) for k in ("mass", "kinetic", "thermal")}
        return {k: fem.assemble_scalar(f) for k, f in self._budget.items()}

    def profiles(self) -> dict:
        """Nodal profiles ordered in xi: xi, y/h, nu, u~, u*, T*, the shear stress S and the
        normal stress parts (and the normal velocity v~ with normal inertia)."""
        xs = self.mapped(self.xi)
        z, u, lnT = (self.w.x.array[self.dofs[k]] for k in ("z", "u", "lnT"))
        if self.normal_inertia:          # z is discontinuous: nu at the nodes of u, T, v
            z = self._nodal("z")
        nu = self.nu0 / (1.0 + np.exp(-z))
        T = np.exp(lnT)
        H = self.scalar("H")
        # depth coordinate: y~ = H int_0^xi dxi'/nu (trapezoid on the nodal values, exact for
        # the quadratic-in-xi profiles only to O(h^2); y/h is for plotting)
        y = np.concatenate([[0.0], np.cumsum(0.5 * (1 / nu[1:] + 1 / nu[:-1]) * np.diff(xs))]) * H
        c = self._values()                    # the scalars as loaded now
        P_c, Nf = self._normal_stresses(nu, T, c)
        scale = math.sqrt(fem.assemble_scalar(self._compiled["depth"]) * math.tan(c["theta"]))
        out = dict(xi=xs, y_over_h=y / y[-1], y=y, nu=nu, u=u, u_star=u / scale, T=T,
                   shear_stress=self._nodal("S"),
                   normal_stress_collisional=P_c, normal_stress_frictional=Nf)
        if self.normal_inertia:
            out["v"] = self.w.x.array[self.dofs["v"]]
        return out

    def _nodal(self, name: str) -> np.ndarray:
        """A field or expression of ``self._nodal_exprs`` ("z", "S") at the (continuous) nodes of
        u~, by interpolation (one cell's value at a node where a discontinuous one jumps)."""
        if not hasattr(self, "_nodal_out"):
            Vu, _ = self.V.sub(1).collapse()
            self._nodal_out = fem.Function(Vu)
            self._nodal_compiled = {k: fem.Expression(e, Vu.element.interpolation_points)
                                    for k, e in self._nodal_exprs.items()}
            _, self._u_order = np.unique(Vu.tabulate_dof_coordinates()[:, 0], return_index=True)
        self._nodal_out.interpolate(self._nodal_compiled[name])
        return self._nodal_out.x.array[self._u_order].copy()

    def load_state(self, other: "ChuteModel") -> None:
        """Take the state of another model of the chute: copied when the spaces match, else
        (other mesh, 5a <-> 5b, another friction law) the profiles interpolated in xi, with
        v~ = 0, the base normal stress equal to the total load H + W and S from ``set_state``."""
        for name in ("H", "nu_s"):
            self.set_scalar(name, other.scalar(name))
        if (other.disc, other.normal_inertia, other.inverse) == \
                (self.disc, self.normal_inertia, self.inverse) \
                and np.array_equal(other.mapped(other.xi), self.mapped(self.xi)):
            self.w.x.array[:] = other.w.x.array
            for name in ("reaction", "S_wall"):
                self.set_scalar(name, other.scalar(name))
            return
        prof = other.profiles()
        self.set_state(*(lambda x, k=k: np.interp(x, prof["xi"], prof[k]) for k in ("nu", "u", "T")))
        load = self.closures.surface_load(self.scalar("nu_s"), self.nu0, self.fixed["k"])
        self.set_scalar("reaction", self.scalar("H") + load)

    def set_state(self, nu, u, T) -> None:
        """Interpolate callables nu(xi), u(xi), T(xi) into the transformed state (v~ = 0); the
        shear stress S and the wall stress S_w take their steady values B (W + H (1 - xi)) of
        the momentum balance (2) at the current H and nu_s."""
        H, B = self.scalar("H"), math.tan(self.scalar("theta"))
        load = self.closures.surface_load(self.scalar("nu_s"), self.nu0, self.fixed["k"])
        funcs = [lambda x: np.log(nu(x) / (self.nu0 - nu(x))), u, lambda x: np.log(T(x))]
        funcs += [lambda x: 0.0 * x] * self.normal_inertia
        funcs += [lambda x: B * (load + H * (1.0 - x))] * self.inverse
        for i, f in enumerate(funcs):
            self.w.sub(i).interpolate(lambda x, f=f: f(self.mapped(x[0])) + 0.0 * x[0])
        self.w.x.scatter_forward()
        self.set_scalar("S_wall", B * (load + H))
