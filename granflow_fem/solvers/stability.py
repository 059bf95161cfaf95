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


def rightmost(J: PETSc.Mat, M: PETSc.Mat, nev: int = 6, target: float = 0.05,
              tol: float = 1e-10) -> np.ndarray:
    """The ``nev`` finite eigenvalues sigma of J x = sigma (-M) x nearest ``target``, sorted by
    decreasing real part (the first is the growth rate of the least stable mode).

    The target should lie to the right of (or near) the rightmost eigenvalue; growth rates are in
    the time unit of the residual.
    """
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
    values = np.array([eps.getEigenvalue(i) for i in range(eps.getConverged())], dtype=complex)
    eps.destroy()
    B.destroy()
    values = values[np.isfinite(values) & (np.abs(values) < 1e12)]
    return values[np.argsort(-values.real)][:nev]
