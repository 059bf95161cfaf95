"""The border of the atlas's extended matrix (granflow_fem.solvers.extended.Curvature): its
second derivatives of the residual, exact from UFL, against central differences of the
Jacobian (and of the residual in the second parameter), which must approach them at second
order in the step.  Checked at the mdot* extremum of the 15 deg branch (40 cells), where the
functional mdot* adds its own second derivative, and at the fold in h/d."""

import numpy as np
import pytest
import scipy.sparse as sp

from granflow_fem.chute.atlas import Atlas
from granflow_fem.core.parameters import make_parameters
from granflow_fem.discretize.model import Discretization

STEPS = (1e-3, 5e-4, 2.5e-4)    # (weighted norm, radians) longer steps along t reach a
                                # threshold of the friction law: differences not smooth there


@pytest.fixture(scope="module")
def atlas():
    atlas = Atlas(make_parameters("smooth", "frictional-collisional"),
                  Discretization(cells=40), "theta", 14.0, 16.0, seeds=1)
    seeds, failure = atlas.seeds_at(15.0)
    assert failure is None
    return atlas, seeds


def _differences(ext, Y: np.ndarray, h: float) -> np.ndarray:
    """The border row (g_X, g_mu) and the column R_mu of the extended matrix at Y by central
    differences with step h (along the kernel direction t for g_X, in mu otherwise)."""
    X, mu = Y[:-1], Y[-1]
    reference = ext.reference
    t = ext._kernel(X, reference)
    c = ext._c()
    psi = ext._lu.solve(c, transpose=True)
    psi[-1] = 0.0                                   # the rows of R only
    scale = ext.norm(t)

    def q(dX, dmu: float) -> np.ndarray:            # c - (dR/dX)^T psi at (X + dX, mu + dmu)
        ext.parameter.x.array[:] = mu + dmu
        ext.base.jacobian(X + dX)
        indptr, indices, values = ext.base.A.getValuesCSR()
        J = sp.csr_matrix((values, indices, indptr), shape=(ext.base.m, ext.base.m))
        return ext._c() - J.T @ psi

    eps = h / scale
    g_X = (q(eps * t, 0.0) - q(-eps * t, 0.0)) / (2.0 * eps * scale)
    g_mu = float((q(0.0, h) - q(0.0, -h)) @ t) / (2.0 * h * scale)
    ext.parameter.x.array[:] = mu + h
    R_mu = ext.base.residual(X)[:-1]
    ext.parameter.x.array[:] = mu - h
    R_mu = (R_mu - ext.base.residual(X)[:-1]) / (2.0 * h)
    ext.set(Y)
    ext.reference = reference
    return np.concatenate([g_X, [g_mu], R_mu])


@pytest.mark.parametrize("kind", ["mdot_extremum", "depth_fold"])
def test_exact_second_derivatives_match_differences_of_the_jacobian(atlas, kind) -> None:
    """The differences of g_X, g_mu and R_mu each converge to the exact border at order 2
    (error ratio 4 per halving of the step, within 3.2 to 4.8; measured 3.9-4.4) and agree
    with it to 2e-7 at the smallest step (measured 1e-7 and 4e-8)."""
    atlas, seeds = atlas
    seed = next(p for k, p in seeds if k == kind)
    start = atlas._start(kind, seed, 15.0)
    ext = atlas.curves_of[kind].sys
    Y = start.X
    reference = ext.reference
    differences = [_differences(ext, Y, h) for h in STEPS]
    ext.reference = reference
    ext.jacobian(Y)
    A = ext.matrix().toarray()
    row = ext.base.m - 1                            # g's row; R's rows above it
    exact = np.concatenate([A[row], A[:row, -1]])
    for part in (slice(0, ext.m - 1), slice(ext.m - 1, ext.m), slice(ext.m, None)):
        size = np.linalg.norm(exact[part])
        errors = [np.linalg.norm(d[part] - exact[part]) / size for d in differences]
        assert errors[-1] < 2e-7
        for coarse, fine in zip(errors, errors[1:]):
            assert 3.2 < coarse / fine < 4.8
