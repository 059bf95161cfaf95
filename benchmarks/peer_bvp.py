"""An independent peer: the steady equations in the paper's own form, by collocation.

This solver shares nothing with the finite-element package but the closure set (any
:class:`granflow_fem.physics.closures.ClosureSet`, the paper's by default: the same objects the
FE model evaluates on UFL, here on numpy and complex arrays) and the parameter set
(``granflow_fem.core.parameters``): no UFL, no mass coordinate, no PETSc, no continuation code.
It takes from the set f1, f2, f3, f5, N_f*, the yield stresses (13), the wall laws (17)-(18)
and W; its Coulomb law is its own (exact locking, or the regularized law solved below), so a
set that replaces ``coulomb_regularized`` or ``coulomb_inverse`` is refused.  It solves docs/model.md §7 (the paper's Appendix
A1-A6) in Y = y/h in [0, 1] with ``scipy.integrate.solve_bvp`` (4th-order Lobatto IIIA
collocation with residual control and mesh adaptation).

Unknowns (all functions of Y), chosen so that every collocation iterate is physical:

    L = ln N      N = A int_Y^1 nu dY + W, the normal stress (> 0)
    s = ln T*     (T* > 0)
    Q = f3 sqrt(T*) dT*/dY     the conductive flux, in Y units
    u = u*        u / sqrt(g h sin theta)
    M = int_0^Y nu u* dY       (for the mass flow rate)

The volume fraction is not a state: it is the root of (A1), f1(nu) T* + N_f*(nu) = N, which
is unique in (0, nu0) because the left side rises from 0 to infinity; it is found by a
vectorized Newton iteration on ln(f1 T* + N_f*) - ln N in z = logit(nu/nu0), derivatives by
complex step through the same closure functions, and where Newton fails (a stiff N_f*, as
Schaeffer's (nu - nu_min)^10, sends it past the root) by Newton safeguarded by bisection on a
bracket of the root, which converges for every increasing left side.  The ODEs are

    dL/dY = -A nu / N                                              (definition of N, A1)
    ds/dY = Q / (f3 sqrt(T*) T*)
    dQ/dY = -A^2 f2 sqrt(T*) gamma^2 + A^2 f5 T*^(3/2)             (A3)
    du/dY = sqrt(A/B) gamma                                        (A2)
    dM/dY = nu u

with gamma = du~/dy~ (u~ = u/sqrt(g d cos theta), y~ = y/d) the root of the shear balance (A2)
    f2 sqrt(T*) gamma + S_f gamma/sqrt(gamma^2 + eps^2) = B N,   S_f = N_f* sin(phi) (13),
the Coulomb law regularized exactly as in the finite-element model (docs/model.md §3, eps in
the same units), so that the two solvers solve the same continuous problem.  The root is found
by a vectorized Newton iteration that is globally convergent here (the left side is increasing
and concave for gamma > 0, and the iteration is started at the upper bound B N/(f2 sqrt T*)).

Boundary conditions: Y = 1: N = W(nu_s), Q = 0;  Y = 0: (A5) with the regularized wall
friction, B N = s_w sqrt(T*) u~ + Y_w u~/sqrt(u~^2 + eps^2), u~ = sqrt(A B) u*, s_w the set's
``wall_slip`` (the paper's phi' pi sqrt(3)/(6 nu0) nu g0) and Y_w its ``wall_yield_stress``
(N_f* tan(delta)), and (A6), Q = -A q_w sqrt(T*) with q_w the set's ``wall_energy_flux`` (for
the paper's, f3 sqrt(T*) (A C f6 T* - A^2 B D f7 u*^2)); M(0) = 0.  Outputs: mdot* = A^(3/2) sqrt(sin theta) M(1), hold-up H = N(0) - N(1).

Branches.  The slip velocity u_sl* = u*(0) falls monotonically along the whole steady branch of
both theories at 15 deg on the smooth plane (the peer checks this on its own branch: every step
must lower u_sl* and converge).  So the peer continues in u_sl*, with the depth A an unknown
parameter of the BVP and u*(0) = u_sl* one more boundary condition: the folds of the S-shaped
curve of Fig 7a are regular points of A(u_sl*) and need no arclength.  They, and the extrema
of mdot*, are located by Brent's method on A(u_sl*) and mdot*(u_sl*).  The start is a thin
layer at h/d = 1 from a uniform guess (nothing from the finite-element solver); a given depth
is then reached by solving with A fixed from the bracketing branch state.  Other closure sets
can turn in u_sl*: there the continuation goes on in A, and back in u_sl* at a fold in A.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_bvp
from scipy.optimize import minimize_scalar

from granflow_fem.core.parameters import Parameters
from granflow_fem.physics.closures import LUN_JOHNSON_JACKSON, ClosureSet


MIN_STEP = 1e-4          # the smallest continuation step, in u_sl* or in h/d
DEPTH_STEP, DEPTH_STEP_MAX = 0.05, 1.0   # the first and the largest step in h/d


class PeerError(RuntimeError):
    """solve_bvp did not converge."""


@dataclass
class PeerState:
    """One converged collocation solution."""

    x: np.ndarray            # collocation mesh in Y
    y: np.ndarray            # states (L, s, Q, u*, M) at the mesh
    A: float                 # depth h/d
    values: dict = field(default_factory=dict)
    nodes: int = 0
    niter: int = 0
    sol: object = None       # the collocation interpolant (cubic, C1) of the states


class PeerBVP:
    """Collocation solver of A1-A6 at given depth or given slip velocity.

    Args:
        params: the physical parameters (Table 1 plus theta, p_f, eps, k_surface).
        tol: solve_bvp ``tol`` (relative collocation residual) and ``bc_tol``.
        max_nodes: solve_bvp mesh limit.
        exact: exact Coulomb locking instead of the eps-regularized law: gamma =
            max(0, B N - S_f)/(f2 sqrt T*) (A2) and at the wall u~ = max(0, B N - Y_w)/(s_w
            sqrt T*) (A5); ``params.eps`` is then not used.
        closures: the closure set (its closures must take complex arrays: the volume
            fraction's derivative is a complex step).
    """

    def __init__(self, params: Parameters, tol: float = 1e-8, max_nodes: int = 20000,
                 exact: bool = False, closures: ClosureSet = LUN_JOHNSON_JACKSON) -> None:
        own = [k for k in ("coulomb_regularized", "coulomb_inverse")
               if getattr(type(closures), k) is not getattr(ClosureSet, k)]
        if own:
            raise ValueError(f"the peer has its own Coulomb law; {closures.name} replaces "
                             f"{', '.join(own)}")
        self.p, self.cs = params, closures
        self.tol, self.max_nodes = tol, max_nodes
        th = math.radians(params.theta)
        self.B = params.B
        self.cos_t, self.sin_t = math.cos(th), math.sin(th)
        self.phi, self.delta = math.radians(params.phi), math.radians(params.delta)
        self.nu0, self.eps = params.nu0, 0.0 if exact else params.eps

    # --- closures -----------------------------------------------------------------------
    def _Nf(self, nu):
        p = self.p
        return self.cs.frictional_normal_stress(nu, p.nu0, p.nu_min, p.Fr_star, p.p, p.n,
                                                self.cos_t, p.p_f)

    def _load(self, nu):
        return self.cs.surface_load(nu, self.nu0, self.p.k_surface)

    def _logit_residual(self, z, T, lnN):
        """phi(z) = ln(f1(nu) T + N_f(nu)) - ln N at nu = nu0/(1 + e^-z) (A1) and dphi/dz, the
        derivative by complex step in nu through the set's closures."""
        h = 1e-30
        nu = self.nu0 / (1.0 + np.exp(-z))
        lhs = self.cs.f1(nu + 1j * h, self.nu0) * T + self._Nf(nu + 1j * h)
        val, dval = lhs.real, lhs.imag / h                     # value and d/dnu
        return np.log(val) - lnN, dval / val * nu * (1.0 - nu / self.nu0)

    def volume_fraction(self, N, T):
        """nu from (A1): f1(nu) T + N_f(nu) = N, vectorized Newton in z = logit(nu/nu0); the
        entries where it fails (a stiff N_f, Schaeffer's (nu - nu_min)^10, makes it overshoot)
        are solved again by Newton safeguarded by bisection on a bracket of the root."""
        N, T = np.broadcast_arrays(np.asarray(N, float), np.asarray(T, float))
        lnN = np.log(N)
        # start: the dilute estimate nu ~ N/T, capped
        z = np.clip(np.log(np.minimum(N / T, 0.5 * self.nu0) / self.nu0)
                    - np.log1p(-np.minimum(N / T, 0.5 * self.nu0) / self.nu0), -30.0, 3.0)
        for _ in range(20):           # the paper's set: at most 7
            phi, dphi = self._logit_residual(z, T, lnN)
            dz = np.clip(-phi / dphi, -2.0, 2.0)
            z = z + dz
            if np.all((np.abs(dz) < 1e-12) | (np.abs(phi) < 1e-15)):
                break
        else:
            # near nu0 the closures see nu0 - nu with a relative round-off of ~1e-16/(nu0 - nu):
            # Newton then stalls at that level, which is accepted (it is far below every tol)
            bad = ~(np.abs(dz) < 1e-8)
            if np.any(bad):
                z = np.array(z)
                z[bad] = self._safeguarded_logit(T[bad], lnN[bad])
        return self.nu0 / (1.0 + np.exp(-z))

    def _safeguarded_logit(self, T, lnN):
        """The root z of phi (``_logit_residual``, increasing in z) by Newton safeguarded by
        bisection (a Newton step that leaves the bracket, or does not halve the previous step,
        is replaced by the bracket's midpoint), vectorized.  The bracket: z = -40 (nu/nu0 =
        4e-18) up to z = 33 (nu0 - nu = 3e-15, a few units in the last place of nu0), widened
        below while phi(lo) > 0."""
        lo, hi = np.full_like(T, -40.0), np.full_like(T, 33.0)
        for _ in range(20):
            up = self._logit_residual(lo, T, lnN)[0] > 0
            if not np.any(up):
                break
            lo[up] -= 40.0
        if np.any(self._logit_residual(lo, T, lnN)[0] > 0) or \
                np.any(~(self._logit_residual(hi, T, lnN)[0] > 0)):
            raise PeerError("volume fraction: no bracket of the root of (A1)")
        z, step = 0.5 * (lo + hi), hi - lo
        for _ in range(200):
            phi, dphi = self._logit_residual(z, T, lnN)
            lo, hi = np.where(phi < 0, z, lo), np.where(phi > 0, z, hi)
            newton = z - phi / dphi
            bisect = ~((newton > lo) & (newton < hi) & (np.abs(newton - z) < 0.5 * np.abs(step)))
            z_new = np.where(bisect, 0.5 * (lo + hi), newton)
            step, z = z_new - z, z_new
            # converged: a step or bracket at the resolution of z, or phi at round-off
            if np.all((np.abs(step) < 1e-12) | (hi - lo < 1e-12) | (np.abs(phi) < 1e-15)):
                return z
        raise PeerError("volume fraction iteration did not converge")

    def shear_rate(self, S, a, b):
        """gamma >= 0 with a gamma + b gamma/sqrt(gamma^2 + eps^2) = S (S >= 0, a > 0, b >= 0);
        for eps = 0 (exact locking) the root max(S - b, 0)/a."""
        eps = self.eps
        if eps == 0.0:
            return np.maximum(S - b, 0.0) / a
        g = S / a                                              # upper bound of the root
        lo = np.maximum(S - b, 0.0) / a                        # lower bound of the root
        for _ in range(200):
            r = np.sqrt(g * g + eps * eps)
            f = a * g + b * g / r - S
            df = a + b * eps * eps / r**3
            g_new = np.maximum(g - f / df, lo)
            # converged: a relative step of 1e-12, or a residual at round-off (the iteration
            # then only flips the last bits)
            done = (np.abs(g_new - g) <= 1e-12 * (g_new + eps)) | (np.abs(f) <= 1e-15 * (S + b))
            if np.all(done):
                return g_new
            g = g_new
        raise PeerError("shear-rate iteration did not converge")

    # --- the BVP ------------------------------------------------------------------------
    def _fields(self, y, A):
        L, s = y[0], y[1]
        N, T = np.exp(L), np.exp(s)
        sqT = np.exp(0.5 * s)
        nu = self.volume_fraction(N, T)
        return N, T, sqT, nu

    def rhs(self, Y, y, A):
        N, T, sqT, nu = self._fields(y, A)
        cs = self.cs
        f2, f3, f5 = cs.f2(nu, self.nu0), cs.f3(nu, self.nu0), cs.f5(nu, self.nu0, self.p.e)
        g = self.shear_rate(self.B * N, f2 * sqT, cs.yield_stress(self._Nf(nu), self.phi))
        return np.vstack([-A * nu / N,
                          y[2] / (f3 * sqT * T),
                          A * A * (f5 * T * sqT - f2 * sqT * g * g),
                          np.sqrt(A / self.B) * g,
                          nu * y[3]])

    def bc(self, ya, yb, A):
        B, eps, cs, p = self.B, self.eps, self.cs, self.p
        N0, T0, sq0, nu_b = (v[0] for v in self._fields(ya[:, None], A))
        N1, _, _, nu_s = (v[0] for v in self._fields(yb[:, None], A))
        ut = np.sqrt(A * B) * ya[3]                          # u~ at the plane
        slip = cs.wall_slip(nu_b, self.nu0, p.specularity) * sq0 * ut
        friction = cs.wall_yield_stress(self._Nf(nu_b), self.delta)
        if eps == 0.0:                                       # (A5), exact: slip where B N > friction
            shear = slip + np.minimum(friction, B * N0)
        else:                                                # (A5), regularized as the FE
            shear = slip + friction * ut / np.sqrt(ut * ut + eps * eps)
        # (A6): Q = f3 sqrt(T*) dT*/dY = A f3 sqrt(T*) dT*/dy~ = -A (18) at the plane
        flux = -A * sq0 * cs.wall_energy_flux(nu_b, self.nu0, T0, ut, p.specularity, p.e_w)
        return np.array([(B * N0 - shear) / N0, ya[2] - flux, ya[4],
                         yb[0] - np.log(self._load(nu_s)), yb[2]])

    def _solve(self, x, y, A, slip=None) -> PeerState:
        if slip is None:
            fun = lambda Y, yy: self.rhs(Y, yy, A)                          # noqa: E731
            bc = lambda ya, yb: self.bc(ya, yb, A)                          # noqa: E731
            kw = {}
        else:
            fun = lambda Y, yy, p: self.rhs(Y, yy, p[0])                    # noqa: E731
            bc = lambda ya, yb, p: np.append(self.bc(ya, yb, p[0]), ya[3] - slip)  # noqa: E731
            kw = {"p": [A]}
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            try:
                sol = solve_bvp(fun, bc, x, y, tol=self.tol, bc_tol=self.tol,
                                max_nodes=self.max_nodes, **kw)
            except (PeerError, ValueError, ZeroDivisionError, np.linalg.LinAlgError) as err:
                raise PeerError(f"solve_bvp failed: {err}") from None
        if sol.status != 0 or not np.all(np.isfinite(sol.y)):
            raise PeerError(f"solve_bvp: {sol.message}")
        A = float(sol.p[0]) if slip is not None else A
        state = PeerState(sol.x, sol.y, A, nodes=sol.x.size, niter=sol.niter, sol=sol.sol)
        state.values = self.values(state)
        return state

    def values(self, st: PeerState) -> dict:
        A, y = st.A, st.y
        N, T, _, nu = self._fields(y[:, [0, -1]], A)
        H = N[0] - N[1]
        return dict(depth=A, holdup=H, mdot=A**1.5 * math.sqrt(self.sin_t) * y[4, -1],
                    T_base=T[0], u_slip=y[3, 0], u_surface=y[3, -1], nu_mean=H / A,
                    nu_surface=nu[1])

    def profiles(self, st: PeerState, Y: np.ndarray | None = None) -> dict:
        """nu, u*, T* on Y (default the collocation mesh) and the mass coordinate xi(Y)."""
        Y = st.x if Y is None else Y
        y = st.y if Y is st.x else _interp(st, Y)
        N, T, _, nu = self._fields(y, st.A)
        return dict(Y=Y, xi=(N[0] - N) / (N[0] - N[-1]), nu=nu, u_star=y[3], T=T)

    # --- solves ------------------------------------------------------------------------
    def thin_layer(self, A: float = 1.0, nodes: int = 41) -> PeerState:
        """A steady layer at h/d = A from a uniform guess (nu 0.25, T* 0.3, u* 1.2)."""
        x = np.linspace(0.0, 1.0, nodes)
        nu, T, u = 0.25, 0.3, 1.2
        N = A * nu * (1.0 - x) + self._load(nu)
        y = np.vstack([np.log(N), np.full_like(x, math.log(T)), np.zeros_like(x),
                       np.full_like(x, u), nu * u * x])
        return self._solve(x, y, A)

    def at_depth(self, guess: PeerState, A: float) -> PeerState:
        return self._solve(guess.x, guess.y, A)

    def on_branch_at_depth(self, states: list[PeerState], A: float,
                           which: int = 0) -> PeerState:
        """The state at depth A between two consecutive branch states that bracket it (the
        ``which``-th crossing of A along the branch), from their linear interpolant in A."""
        cross = [i for i in range(1, len(states))
                 if (states[i - 1].A - A) * (states[i].A - A) <= 0]
        if len(cross) <= which:
            raise PeerError(f"the branch does not reach h/d = {A} ({len(cross)} crossings)")
        a, b = states[cross[which] - 1], states[cross[which]]
        w = (A - a.A) / (b.A - a.A)
        guess = PeerState(b.x, (1 - w) * _interp(a, b.x) + w * b.y, A)
        return self.at_depth(guess, A)

    def nearest_at_depth(self, states: list[PeerState], A: float, key: str,
                         value: float) -> PeerState:
        """Of the branch's crossings of depth A, the state whose ``key`` (a value, e.g. mdot or
        holdup) is nearest ``value``."""
        best = None
        for which in range(len(states)):
            try:
                st = self.on_branch_at_depth(states, A, which)
            except PeerError:
                break
            if best is None or abs(st.values[key] - value) < abs(best.values[key] - value):
                best = st
        if best is None:
            raise PeerError(f"the peer's branch does not reach h/d = {A:.6g}")
        return best

    def at_slip(self, guess: PeerState, u_sl: float) -> PeerState:
        return self._solve(guess.x, guess.y, guess.A, slip=u_sl)

    def branch(self, upper: float, lower_slip: float = 0.0, du: float = 0.02,
               du_max: float = 0.05, start: PeerState | None = None) -> list[PeerState]:
        """The branch from a thin layer (h/d = 1) by natural continuation in u_sl* (falling),
        with a secant predictor, until the depth exceeds ``upper`` or u_sl* < lower_slip.

        Where u_sl* turns (closure sets other than the paper's: the step in u_sl* falls below
        MIN_STEP) the continuation goes on in the depth, and back in u_sl* where the depth
        turns, each in the direction of the last secant.  A stall (the step below MIN_STEP in
        both, one after the other) ends the branch early; ``self.stalled`` then says where and
        why (None otherwise)."""
        self.stalled = None
        st = start or self.thin_layer(1.0)
        states = [st]
        key, step, largest, switched = "u_slip", du, du_max, False

        def value(state: PeerState) -> float:       # the continuation parameter
            return state.values["u_slip"] if key == "u_slip" else state.A

        while st.A <= upper and st.values["u_slip"] > lower_slip:
            sign = -1.0 if len(states) < 2 else math.copysign(1.0, value(st) - value(states[-2]))
            target = value(st) + sign * step
            try:
                guess = st
                if len(states) > 1:        # secant predictor in the parameter, on the common mesh
                    a, b = states[-2], states[-1]
                    w = (target - value(b)) / (value(b) - value(a))
                    yb, ya = b.y, _interp(a, b.x)
                    guess = PeerState(b.x, yb + w * (yb - ya), b.A + w * (b.A - a.A))
                new = (self.at_slip(guess, target) if key == "u_slip"
                       else self.at_depth(guess, target))
                if abs(new.A - st.A) > max(1.0, 0.25 * st.A):
                    raise PeerError("step jumped")
            except PeerError as err:
                step *= 0.5
                if step < MIN_STEP:
                    if switched or len(states) < 2:
                        self.stalled = (f"peer continuation stalled at u_sl* = "
                                        f"{st.values['u_slip']:.6g}, h/d = {st.A:.6g}: {err}")
                        return states
                    key, switched = ("depth", True) if key == "u_slip" else ("u_slip", True)
                    step, largest = (DEPTH_STEP if key == "depth" else du), \
                        (DEPTH_STEP_MAX if key == "depth" else du_max)
                continue
            states.append(new)
            st, switched = new, False
            step = min(step * (1.5 if new.niter <= 3 else 1.0), largest)
        return states

    def locate(self, states: list[PeerState], key: str, kind: str,
               xatol: float = 1e-9) -> PeerState | None:
        """The extremum (kind "max"/"min") of ``key`` ("depth" or "mdot") along the branch,
        by Brent's method in u_sl* on the bracket of the branch points around it."""
        v = np.array([s.values[key] for s in states])
        sign = -1.0 if kind == "max" else 1.0
        inner = [i for i in range(1, len(v) - 1)
                 if sign * (v[i] - v[i - 1]) < 0 and sign * (v[i + 1] - v[i]) > 0]
        if not inner:
            return None
        i = inner[0]
        lo, mid, hi = states[i + 1], states[i], states[i - 1]
        cache = {}

        def f(u):
            guess = mid
            st = self.at_slip(guess, u)
            cache[u] = st
            return sign * st.values[key]

        res = minimize_scalar(f, bracket=(lo.values["u_slip"], mid.values["u_slip"],
                                          hi.values["u_slip"]),
                              method="brent", options={"xtol": xatol})
        return cache.get(res.x) or self.at_slip(mid, res.x)


def _interp(st: PeerState, Y: np.ndarray) -> np.ndarray:
    """States at Y from the collocation interpolant (cubic, C1, as accurate as the solution)."""
    if st.sol is not None:
        return st.sol(Y)
    from scipy.interpolate import CubicSpline
    return CubicSpline(st.x, st.y, axis=1)(Y)
