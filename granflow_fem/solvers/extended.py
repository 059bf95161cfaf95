"""Curves of folds or extrema in two parameters: the minimally extended system of a
codimension-one point (:class:`ExtendedSystem`), factored by MUMPS (:class:`_Factor`), and its
pseudo-arclength continuation (:class:`CurveContinuation`); the turning points of such a curve
in its second parameter are cusps."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from petsc4py import PETSc

from ..core.errors import ConvergenceError
from .bordered import BorderedSystem, mumps_workspace
from .continuation import Continuation



class _Factor:
    """Sparse LU of a scipy matrix by MUMPS (threshold partial pivoting, its own fill-reducing
    ordering), with one step of iterative refinement per solve; ConvergenceError if singular.

    Measured on an 800-cell extended matrix (6409 unknowns, 6 dense border rows and columns):
    10-20 ms per factorization, against 0.7-1.1 s for SuperLU in any of its orderings."""

    def __init__(self, A: "sp.spmatrix") -> None:
        csr = A.tocsr()
        self.A = csr
        self.M = PETSc.Mat().createAIJ(size=csr.shape, comm=PETSc.COMM_SELF, csr=(
            csr.indptr.astype(PETSc.IntType), csr.indices.astype(PETSc.IntType), csr.data))
        self.M.assemble()
        self.ksp = PETSc.KSP().create(PETSc.COMM_SELF)
        self.ksp.setType("preonly")
        pc = self.ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        mumps_workspace(pc, self.M, "granflow_extended_")
        self.ksp.setOperators(self.M)
        try:
            self.ksp.setUp()
        except PETSc.Error as err:
            raise ConvergenceError(f"singular matrix (MUMPS factorization failed: {err})") \
                from None
        if pc.getFailedReason() != 0:
            raise ConvergenceError("singular matrix (zero pivot in its LU)")
        self.b, self.x = self.M.createVecs()

    def _apply(self, rhs: np.ndarray, transpose: bool) -> np.ndarray:
        self.b.array[:] = rhs
        (self.ksp.solveTranspose if transpose else self.ksp.solve)(self.b, self.x)
        if self.ksp.getConvergedReason() < 0:
            raise ConvergenceError("singular matrix (zero pivot in its LU)")
        return self.x.array_r.copy()

    def solve(self, rhs: np.ndarray, trans: str = "N") -> np.ndarray:
        transpose = trans == "T"
        y = self._apply(rhs, transpose)
        r = rhs - (self.A.T @ y if transpose else self.A @ y)
        return y + self._apply(r, transpose)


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

    The matrix [R_X, R_mu; g_X, g_mu; l] is approximate: R_mu a central difference in mu; g_X =
    (Hess phi t - psi^T d(dR/dX t)/dX)/||t|| with [dR/dX; l_t]^T psi = c (rows of R only), a
    central difference along t of c(X) - (dR/dX)^T psi as in Continuation.fold_newton; g_mu the
    same difference in mu, dotted with t.  The residual g, hence the located curve, is exact.
    All solves are sparse LU with threshold partial pivoting (:class:`_Factor`, MUMPS): the
    bordered matrices turn singular in their leading blocks along the curve.  (scipy is
    imported by this class only: a process that traces a branch need not pay its import,
    0.1-0.4 s.)
    """

    def __init__(self, base: BorderedSystem, mu, gradient: Callable[[], np.ndarray] | None = None,
                 fd_step: float = 1e-6, tol: float = 1e-10, max_its: int = 12) -> None:
        self.base, self.parameter, self.gradient = base, mu, gradient
        self.n, self.m = base.n, base.m + 1
        self.arclength = np.zeros(self.m)
        self.arclength_rhs = 0.0
        self.fd_step, self.tol, self.max_its = fd_step, tol, max_its
        self.weight = np.ones(self.m)
        self.weight[: self.n] = 1.0 / self.n
        self.reference: np.ndarray | None = None
        self._e = np.zeros(base.m)
        self._e[-1] = 1.0
        self.A: "sp.csr_matrix | None" = None
        self._lu = None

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

    def _base_matrix(self, X: np.ndarray) -> "sp.csr_matrix":
        """dR/dX at X (with the current mu) and the row ``base.arclength`` last."""
        import scipy.sparse as sp

        b = self.base
        b.jacobian(X)
        indptr, indices, values = b.A.getValuesCSR()
        return sp.csr_matrix((values, indices, indptr), shape=(b.m, b.m))

    def _kernel(self, X: np.ndarray, row: np.ndarray):
        """t with [dR/dX; row] t = e_last, and the LU of that matrix."""
        self.base.arclength[:] = row
        J = self._base_matrix(X)
        lu = _Factor(J)
        t = lu.solve(self._e)
        if not np.all(np.isfinite(t)):
            raise ConvergenceError("no kernel direction of dR/dX (singular bordered matrix)")
        return t, lu, J

    def _assemble(self, Y: np.ndarray) -> np.ndarray:
        """The residual at Y; the matrix at Y into ``A``."""
        if self.reference is None:
            raise ValueError("set the kernel reference first (a tangent of the base branch)")
        import scipy.sparse as sp

        b, X, mu, h = self.base, Y[:-1], Y[-1], self.fd_step
        self.set(Y)
        R = b.residual(X)[:-1]
        t, lu, J = self._kernel(X, self.reference)
        c = self._c()
        psi = lu.solve(c, trans="T")
        psi[-1] = 0.0                                     # only the rows of R
        scale = self.norm(t)
        g = float(c @ t) / scale

        def q(dX: np.ndarray | float, dmu: float) -> np.ndarray:
            self.parameter.x.array[:] = mu + dmu
            matrix = self._base_matrix(X + dX)
            return self._c() - matrix.T @ psi

        eps = h / scale
        g_X = (q(eps * t, 0.0) - q(-eps * t, 0.0)) / (2.0 * eps * scale)
        g_mu = float((q(0.0, h) - q(0.0, -h)) @ t) / (2.0 * h * scale)
        self.parameter.x.array[:] = mu + h
        R_mu = b.residual(X)[:-1]
        self.parameter.x.array[:] = mu - h
        R_mu = (R_mu - b.residual(X)[:-1]) / (2.0 * h)
        self.set(Y)
        self.reference = self.weight[: b.m] * t / scale
        rows = sp.hstack([J[:-1], sp.csr_matrix(R_mu[:, None])])
        border = np.vstack([np.concatenate([g_X, [g_mu]]), self.arclength])
        self.A = sp.vstack([rows, sp.csr_matrix(border)]).tocsr()
        self._lu = None
        return np.concatenate([R, [g, self.arclength @ Y - self.arclength_rhs]])

    def _restart(self, Y: np.ndarray) -> None:
        """The kernel reference at Y from the X part of the arclength row (a tangent of the
        curve, which has a component along the kernel): the Newton iterates of a step then do
        not depend on the references of earlier, possibly rejected, steps."""
        self.set(Y)
        try:
            t = self._kernel(Y[:-1], self.arclength[:-1])[0]
        except ConvergenceError:
            return
        self.reference = self.weight[: self.base.m] * t / self.norm(t)

    def residual(self, Y: np.ndarray | None = None) -> np.ndarray:
        return self._assemble(self.get() if Y is None else Y)

    def jacobian(self, Y: np.ndarray | None = None) -> "sp.csr_matrix":
        self._assemble(self.get() if Y is None else Y)
        return self.A

    def solve_linear(self, rhs: np.ndarray, transpose: bool = False) -> np.ndarray:
        """Solve A y = rhs (or A^T y = rhs) with the last assembled matrix."""
        if self._lu is None:
            self._lu = _Factor(self.A)
        return self._lu.solve(rhs, trans="T" if transpose else "N")

    def solve(self, Y0: np.ndarray | None = None, max_it: int | None = None) -> int:
        """Newton from Y0 (default: the current unknowns) in at most ``max_it`` iterations
        (default ``max_its``); returns the iteration count.  Raises ConvergenceError (state and
        reference restored) if the weighted correction does not fall below ``tol``."""
        Y0 = self.get() if Y0 is None else Y0.copy()
        reference = self.reference
        if np.any(self.arclength[:-1]):
            self._restart(Y0)
        Y, dY = Y0, np.full(self.m, np.nan)
        for its in range(1, (max_it or self.max_its) + 1):
            dY = self.solve_linear(-self._assemble(Y))
            Y = Y + dY
            if not np.all(np.isfinite(Y)):
                break
            if self.norm(dY) <= self.tol * (1.0 + self.norm(Y)):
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
