"""Rightmost eigenvalues of a linearized residual with SLEPc (physics-free).

A steady state X of R(X, X_dot) = 0 perturbed as X + x exp(sigma t) obeys, to first order,

    J x + sigma M x = 0,     J = dR/dX,  M = dR/dX_dot,

i.e. the generalized eigenproblem J x = sigma (-M) x.  Algebraic rows (constraints, the
quasi-static normal balance) have zero rows in M and give infinite eigenvalues; shift-and-invert
about a target tau maps every eigenvalue to 1/(sigma - tau), which sends the infinite ones to 0
and the ones nearest tau to the largest magnitudes, so they never pollute the result.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc
from slepc4py import SLEPc

from .bordered import mumps_options, unprefixed_options


NEV_SHARE = 0.25        # max_nev: the share of the unknowns with a rate
FINITE_LIMIT = 1e3      # |sigma| <= FINITE_LIMIT ||J||/||M||: a finite eigenvalue
RESIDUAL_TOL = 1e-8     # relative residual of a reported eigenpair
EIGEN_TOL = 1e-10       # SLEPc's convergence tolerance of rightmost


def _rate_rows(M: PETSc.Mat) -> int:
    """The rows of M that are not zero: the unknowns with a rate, an upper bound on the count of
    finite eigenvalues of the pencil."""
    indptr, _, data = M.getValuesCSR()
    rows = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    return int(np.unique(rows[data != 0]).size)


def max_nev(M: PETSc.Mat) -> int:
    """The most eigenvalues :func:`rightmost` computes for a pencil with this M: a quarter of
    its unknowns with a rate (NEV_SHARE).  Further left the spectrum reaches the stiffest modes
    of the discretization, whose magnitude approaches that of the infinite eigenvalues moved
    by round-off."""
    return max(1, int(NEV_SHARE * _rate_rows(M)))


def resolution(J: PETSc.Mat, M: PETSc.Mat, tol: float = EIGEN_TOL) -> float:
    """The smallest |Re sigma| that :func:`rightmost` with tolerance ``tol`` tells from zero:
    tol ||J||/||M|| (infinity norms), its tolerance relative to the scale of the finite
    spectrum (which lies within a few tens of that ratio).  At a fold of a branch an
    eigenvalue crosses zero; a growth rate within this of zero has no resolved sign."""
    return tol * J.norm(PETSc.NormType.INFINITY) / M.norm(PETSc.NormType.INFINITY)


def verdict(growth: float, accuracy: float) -> bool | str:
    """The stability a growth rate (rightmost Re sigma) shows: True (stable) below -accuracy,
    False (unstable) above accuracy, else "marginal" (its sign not resolved:
    :func:`resolution`)."""
    if abs(growth) <= accuracy:
        return "marginal"
    return growth < 0


def rightmost(J: PETSc.Mat, M: PETSc.Mat, nev: int = 6, target: float = 0.05,
              tol: float = EIGEN_TOL) -> np.ndarray:
    """The ``nev`` finite eigenvalues sigma of J x = sigma (-M) x nearest ``target``, sorted by
    decreasing real part (the first is the growth rate of the least stable mode).

    The target should lie to the right of (or near) the rightmost eigenvalue; growth rates are in
    the time unit of the residual.  Every eigenvalue reported has a relative residual
    ||J x + sigma M x|| / (|sigma| ||x||) (SLEPc's computeError RELATIVE) of at most
    RESIDUAL_TOL and |sigma| at most FINITE_LIMIT ||J||/||M|| (infinity norms): the finite
    eigenvalues of a discretized operator lie within a few tens of that ratio (20-24 measured
    on 25-200 cells at Table 3), while the infinite eigenvalues of the algebraic rows come out
    of the shift-invert as round-off of magnitude 1e9 and more, with residuals as small.
    ValueError (naming nev) where nev is above :func:`max_nev`, or fewer than nev eigenvalues
    pass these checks.
    """
    limit = max_nev(M)
    if not 1 <= nev <= limit:
        raise ValueError(f"nev = {nev} must be between 1 and {limit}, a quarter of the "
                         f"{_rate_rows(M)} unknowns with a rate (further left the spectrum "
                         "reaches the stiffest modes of the mesh, where round-off mixes them "
                         "with the infinite eigenvalues of the algebraic rows)")
    largest = FINITE_LIMIT * J.norm(PETSc.NormType.INFINITY) / M.norm(PETSc.NormType.INFINITY)
    B = M.copy()
    B.scale(-1.0)
    eps = SLEPc.EPS().create(PETSc.COMM_SELF)
    eps.setOptionsPrefix("granflow_stability_")
    eps.setOperators(J, B)
    eps.setProblemType(SLEPc.EPS.ProblemType.GNHEP)
    eps.setDimensions(nev=nev)
    eps.setTarget(target)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
    eps.setTolerances(tol=tol, max_it=500)
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    st.setShift(target)
    ksp = st.getKSP()
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")      # pivoting: algebraic rows have no diagonal
    opts = PETSc.Options()                        # the ST's LU reads them at eps.setFromOptions
    for name, value in {**mumps_options("granflow_stability_st_"),
                        **unprefixed_options("granflow_stability_")}.items():
        opts[name] = value
    eps.setFromOptions()
    eps.solve()
    relative = SLEPc.EPS.ErrorType.RELATIVE
    pairs = [(eps.getEigenvalue(i), eps.computeError(i, relative))
             for i in range(eps.getConverged())]
    eps.destroy()
    B.destroy()
    values = np.array([s for s, error in pairs if np.isfinite(s) and abs(s) <= largest
                       and error <= RESIDUAL_TOL], dtype=complex)
    if len(values) < nev:
        raise ValueError(f"nev = {nev}: only {len(values)} eigenvalues converged with a "
                         f"relative residual below {RESIDUAL_TOL:g} and |sigma| below "
                         f"{largest:.3g} (ask for fewer)")
    return values[np.argsort(-values.real)][:nev]
