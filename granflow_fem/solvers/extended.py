"""Curves of folds or extrema in two parameters: the minimally extended system of a
codimension-one point (:class:`ExtendedSystem`), factored by MUMPS (:class:`_Factor`), and its
pseudo-arclength continuation (:class:`CurveContinuation`); the turning points of such a curve
in its second parameter are cusps."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import ufl
from petsc4py import PETSc

from dolfinx import fem

from ..core.errors import ConvergenceError
from .bordered import BorderedSystem, compile_form, mumps_workspace, scalar_derivative, stacked
from .continuation import Continuation, converged


class _Factor:
    """Sparse LU by MUMPS (threshold partial pivoting, its own fill-reducing ordering) of a
    private copy of a PETSc matrix whose values change but not its pattern: the analysis
    (ordering, symbolic factorization) is done once, each :meth:`factor` is numeric only;
    ConvergenceError if singular.

    Measured on an 800-cell extended matrix (6409 unknowns, 6 dense border rows and columns):
    10-20 ms per factorization, against 0.7-1.1 s for SuperLU in any of its orderings."""

    def __init__(self, A: PETSc.Mat, prefix: str) -> None:
        self.M = A.copy()
        self.prefix = prefix
        self.ksp: PETSc.KSP | None = None
        self.b, self.x = self.M.createVecs()

    def factor(self, A: PETSc.Mat) -> None:
        """Factorize the values of A (the pattern of the matrix it was made from)."""
        A.copy(self.M, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        if self.ksp is None:         # new, or after a failed factorization (not reusable)
            self.ksp = PETSc.KSP().create(PETSc.COMM_SELF)
            self.ksp.setType("preonly")
            pc = self.ksp.getPC()
            pc.setType("lu")
            pc.setFactorSolverType("mumps")
            mumps_workspace(pc, self.M, self.prefix)
        self.ksp.setOperators(self.M)
        try:
            self.ksp.setUp()
            failed = self.ksp.getPC().getFailedReason() != 0
        except PETSc.Error:
            failed = True
        if failed:
            self.ksp.destroy()
            self.ksp = None
            raise ConvergenceError("singular matrix (zero pivot in its LU)")

    def solve(self, rhs: np.ndarray, transpose: bool = False) -> np.ndarray:
        self.b.array[:] = rhs
        (self.ksp.solveTranspose if transpose else self.ksp.solve)(self.b, self.x)
        if self.ksp.getConvergedReason() < 0:
            raise ConvergenceError("singular matrix (zero pivot in its LU)")
        return self.x.array_r.copy()

    def mult(self, y: np.ndarray, transpose: bool = False) -> np.ndarray:
        """M y (M^T y) with the values last factorized."""
        self.x.array[:] = y
        (self.M.multTranspose if transpose else self.M.mult)(self.x, self.b)
        return self.b.array_r.copy()


class Curvature:
    """The derivatives of R and g in the border of an extended matrix, exact from UFL, for
    every extended system on ``base`` with the second parameter ``mu``.

    With psi (the rows of R) and t held fixed, L(X; mu) = phi(X; mu) - psi . R(X; mu) has the
    gradient c - (dR/dX)^T psi, so its derivative along t, D_t L = dL/dX . t, gives the border
    row of g = c . t / ||t|| (the variation of ||t|| drops out where g = 0):

        g_X ||t|| = d(D_t L)/dX,   g_mu ||t|| = d(D_t L)/dmu,

    the second derivatives of R and phi contracted with psi and t: per part of L (psi . R
    here, phi in :meth:`of`) one vector form, one form tested in the scalars' R^c and one
    functional.  R_mu = dR/dmu: F and the stacked constraints differentiated in mu."""

    def __init__(self, base: BorderedSystem, mu) -> None:
        F, constraints = base.forms
        V = base.w.function_space
        self.base, self.mu, self.n, self.k = base, mu, base.n, base.k
        self.psi, self.t = fem.Function(V), fem.Function(V)
        self.psi_s = fem.Constant(V.mesh, np.zeros(base.k))
        self.t_s = fem.Constant(V.mesh, np.zeros(len(base.columns)))
        self._R = self._forms(ufl.action(F, self.psi) + stacked(constraints, self.psi_s))
        G = stacked(constraints, base._real(base.k))
        self._mu = (compile_form(scalar_derivative(F, mu), F, mu),
                    compile_form(scalar_derivative(G, mu), G, mu))

    def _forms(self, L: ufl.Form) -> tuple:
        """The forms of d(D_t L)/dX (w, then the columns' scalars) and d(D_t L)/dmu."""
        b, w, t = self.base, self.base.w, self.t
        DL = ufl.derivative(L, w, t) + sum(
            (self.t_s[j] * scalar_derivative(L, s) for j, s in enumerate(b.columns)),
            start=ufl.Form([]))
        q = b._real(len(b.columns))
        DL_s = sum((ufl.derivative(DL, s, q[j]) for j, s in enumerate(b.columns)),
                   start=ufl.Form([]))
        return (compile_form(ufl.derivative(DL, w, ufl.TestFunction(w.function_space)), DL, w),
                compile_form(DL_s, DL, *b.columns),
                compile_form(scalar_derivative(DL, self.mu), DL, self.mu))

    def _apply(self, forms: tuple) -> tuple[np.ndarray, float]:
        b = self.base
        dw, ds, dmu = forms
        g_X = np.concatenate([b._vector(dw), b._vector(ds, len(b.columns))])
        return g_X, 0.0 if dmu is None else float(fem.assemble_scalar(dmu))

    def of(self, functional: ufl.Form) -> Callable[[], tuple[np.ndarray, float]]:
        """(Hess phi t, d(grad phi . t)/dmu) at the current state and the t of the last call,
        for phi = ``functional`` (a UFL functional of the state, scalars and mu)."""
        forms = self._forms(functional)
        return lambda: self._apply(forms)

    def __call__(self, t: np.ndarray, psi: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """(psi^T d(dR/dX t)/dX, psi^T d(dR/dX t)/dmu, R_mu) at the current state for the
        direction t and the multiplier psi (the rows of R: its first n + k entries)."""
        n, k, b = self.n, self.k, self.base
        self.t.x.array[:n] = t[:n]
        self.psi.x.array[:n] = psi[:n]
        self.t.x.scatter_forward()
        self.psi.x.scatter_forward()
        self.t_s.value[:] = t[n:]
        self.psi_s.value[:] = psi[n:n + k]
        H_X, H_mu = self._apply(self._R)
        F_mu, G_mu = self._mu
        return H_X, H_mu, np.concatenate([b._vector(F_mu), b._vector(G_mu, k)])


class ExtendedSystem:
    """The minimally extended system of a codimension-one point, with a second parameter mu.

    Unknowns Y = (X, mu): X those of the one-parameter system ``base`` (state, scalars and its
    parameter lam) and mu, an R-space scalar of the same forms promoted to an unknown.  Equations

        R(X; mu) = 0,   g(X; mu) = 0,   l . Y = r   (the pseudo-arclength row),

    with g = c . t / ||t||: t the kernel direction of dR/dX, from [dR/dX; l_t] t = e_last (l_t,
    ``reference``, the weighted kernel of the previous evaluation, so that t keeps its sign),
    and c the gradient of a functional phi of X (``gradient``; None: phi = lam).  g = 0 is a
    fold of the one-parameter branch (phi = lam: t_lam = 0) or an extremum of phi along it
    (dphi/ds = 0), so the solutions form a curve in (X, mu), traced by a CurveContinuation; its
    turning points in mu are where two such points merge (a cusp).

    The matrix [R_X, R_mu; g_X, g_mu; l] is exact where g = 0: R_mu = dR/dmu and g_X =
    (Hess phi t - psi^T d(dR/dX t)/dX)/||t|| with [dR/dX; l_t]^T psi = c (rows of R only), g_mu
    likewise in mu, from UFL's second derivatives of the forms (:class:`Curvature`, ``functional``
    phi in UFL where it is nonlinear; ``curvature`` shared by the systems on one ``base``
    and ``mu``).  Every solve is by block elimination on B = [dR/dX; l_t], the matrix of the
    kernel direction, regular along the curve (the leading blocks of the bordered matrices turn
    singular there): one sparse LU with threshold partial pivoting per matrix (:class:`_Factor`,
    MUMPS).  (scipy is
    imported by this class only: a process that traces a branch need not pay its import,
    0.1-0.4 s.)
    """

    def __init__(self, base: BorderedSystem, mu, gradient: Callable[[], np.ndarray] | None = None,
                 functional: ufl.Form | None = None, curvature: Curvature | None = None,
                 tol: float = 1e-10, max_its: int = 12) -> None:
        self.base, self.parameter, self.gradient = base, mu, gradient
        self.n, self.m = base.n, base.m + 1
        self.arclength = np.zeros(self.m)
        self.arclength_rhs = 0.0
        self.tol, self.max_its = tol, max_its
        self.curvature = curvature or Curvature(base, mu)
        self._hessian = None if functional is None else self.curvature.of(functional)
        self.weight = np.ones(self.m)
        self.weight[: self.n] = 1.0 / self.n
        self.reference: np.ndarray | None = None
        self._e = np.zeros(base.m)
        self._e[-1] = 1.0
        self._lu: _Factor | None = None
        self._border: tuple | None = None

    def norm(self, v: np.ndarray) -> float:
        with np.errstate(over="ignore"):         # a diverged iterate has an infinite norm
            return math.sqrt(float(np.sum(self.weight[: len(v)] * v * v)))

    def get(self) -> np.ndarray:
        return np.concatenate([self.base.get(), self.parameter.x.array[:1]])

    def set(self, Y: np.ndarray) -> None:
        self.parameter.x.array[:] = Y[-1]
        self.base.set(Y[:-1])

    def _c(self) -> np.ndarray:
        return self._e if self.gradient is None else self.gradient()

    def _kernel(self, X: np.ndarray, row: np.ndarray) -> np.ndarray:
        """t with B t = e_last, B = [dR/dX; row] at X, factorized into ``_lu``."""
        b = self.base
        b.arclength[:] = row
        b.jacobian(X)
        if self._lu is None:
            self._lu = _Factor(b.A, "granflow_extended_")
        self._lu.factor(b.A)
        t = self._lu.solve(self._e)
        if not np.all(np.isfinite(t)):
            raise ConvergenceError("no kernel direction of dR/dX (singular bordered matrix)")
        return t

    def _assemble(self, Y: np.ndarray) -> np.ndarray:
        """The residual at Y; the border of the matrix at Y (``_border``) with B factorized."""
        if self.reference is None:
            raise ValueError("set the kernel reference first (a tangent of the base branch)")
        b, X = self.base, Y[:-1]
        self.set(Y)
        R = b.residual(X)[:-1]
        t = self._kernel(X, self.reference)
        c = self._c()
        psi = self._lu.solve(c, transpose=True)
        scale = self.norm(t)
        g = float(c @ t) / scale
        H_X, H_mu, R_mu = self.curvature(t, psi)
        if self._hessian is not None:
            phi_X, phi_mu = self._hessian()
            H_X, H_mu = phi_X - H_X, phi_mu - H_mu
        else:
            H_X, H_mu = -H_X, -H_mu
        self.reference = self.weight[: b.m] * t / scale
        R_mu = np.append(R_mu, 0.0)
        self._border = (t, R_mu, self._lu.solve(R_mu), H_X / scale, H_mu / scale,
                        self.arclength.copy())
        return np.concatenate([R, [g, self.arclength @ Y - self.arclength_rhs]])

    def residual(self, Y: np.ndarray | None = None) -> np.ndarray:
        return self._assemble(self.get() if Y is None else Y)

    def jacobian(self, Y: np.ndarray | None = None) -> None:
        """Assemble the matrix at Y (default: the current unknowns) for :meth:`solve_linear`,
        which works on its blocks (:meth:`matrix`: the whole)."""
        self._assemble(self.get() if Y is None else Y)

    def matrix(self) -> "sp.csr_matrix":
        """The last assembled matrix [R_X, R_mu; g_X, g_mu; l] as a scipy matrix."""
        import scipy.sparse as sp

        indptr, indices, values = self._lu.M.getValuesCSR()
        B = sp.csr_matrix((values, indices, indptr), shape=(self.base.m, self.base.m))
        _, R_mu, _, g_X, g_mu, row = self._border
        return sp.vstack([sp.hstack([B[:-1], sp.csr_matrix(R_mu[:-1, None])]),
                          sp.csr_matrix(np.vstack([np.append(g_X, g_mu), row]))]).tocsr()

    def _eliminate(self, rhs: np.ndarray) -> np.ndarray:
        """y with A y = rhs by block elimination on B = [R_X; l_t] (its LU): with s = l_t .
        y_X, y_X = B^-1 [r_R; 0] - y_mu B^-1 [R_mu; 0] + s t, and the rows of g and of the
        arclength give y_mu and s (a 2 x 2 system)."""
        t, _, b, g_X, g_mu, row = self._border
        a = self._lu.solve(np.append(rhs[:-2], 0.0))
        lhs = np.array([[g_mu - g_X @ b, g_X @ t],
                        [row[-1] - row[:-1] @ b, row[:-1] @ t]])
        try:
            y_mu, s = np.linalg.solve(lhs, rhs[-2:] - np.array([g_X @ a, row[:-1] @ a]))
        except np.linalg.LinAlgError:
            raise ConvergenceError("singular extended matrix (its 2 x 2 border block)") from None
        return np.append(a - y_mu * b + s * t, y_mu)

    def _mult(self, y: np.ndarray) -> np.ndarray:
        """A y with the blocks of the last assembled matrix."""
        _, R_mu, _, g_X, g_mu, row = self._border
        y_X, y_mu = y[:-1], y[-1]
        return np.concatenate([self._lu.mult(y_X)[:-1] + y_mu * R_mu[:-1],
                               [g_X @ y_X + g_mu * y_mu, row @ y]])

    def solve_linear(self, rhs: np.ndarray, transpose: bool = False) -> np.ndarray:
        """Solve A y = rhs with the last assembled matrix (:meth:`_eliminate`, one step of
        iterative refinement); the transposed system is not needed by the curves' march."""
        if transpose:
            raise ValueError("the extended matrix is solved by block elimination, untransposed")
        y = self._eliminate(rhs)
        return y + self._eliminate(rhs - self._mult(y))

    def solve(self, Y0: np.ndarray | None = None, max_it: int | None = None) -> int:
        """Newton from Y0 (default: the current unknowns) in at most ``max_it`` iterations
        (default ``max_its``); returns the iteration count.  Raises ConvergenceError (state and
        reference restored) if the weighted correction does not fall below ``tol``
        (:func:`~granflow_fem.solvers.continuation.converged`).  (The
        iterates do not depend on the kernel reference, only on the kernel: g is normalized,
        and a reference of the other sign flips g and its row together.)"""
        Y0 = self.get() if Y0 is None else Y0.copy()
        reference = self.reference
        Y, dY = Y0, np.full(self.m, np.nan)
        for its in range(1, (max_it or self.max_its) + 1):
            dY = self.solve_linear(-self._assemble(Y))
            Y = Y + dY
            if not math.isfinite(self.norm(Y)):       # ran away (or its norm overflows)
                break
            if converged(self.norm(dY), self.norm(Y0), self.norm(Y), self.tol):
                self.set(Y)
                return its
        self.set(Y0)
        self.reference = reference
        raise ConvergenceError(f"extended Newton did not converge in {its} iterations "
                               f"(last correction {self.norm(dY):.3e})")


class CurveContinuation(Continuation):
    """Pseudo-arclength continuation of an ExtendedSystem: a curve of folds or extrema in two
    parameters.  Its "fold" events (sign changes of dmu/ds) are the curve's turning points in mu."""

    def _solve(self, rhs: np.ndarray, transpose: bool = False, refine: int = 1) -> np.ndarray:
        return self.sys.solve_linear(rhs, transpose)
