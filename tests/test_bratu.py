"""The 1-D Bratu problem through the same bordered system and continuation as the chute.

    -u'' = lam exp(u) on (0, 1),   u(0) = u(1) = 0.

Its solutions are u(x) = -2 ln(cosh(theta (x - 1/2) / 2) / cosh(theta / 4)) with
lam = theta^2 / (2 cosh^2(theta / 4)); lam is largest, a fold of the branch, where
(theta/4) tanh(theta/4) = 1: lam_c = 3.513830719..., u(1/2) = 2 ln cosh(theta/4) = 1.186842...
The Dirichlet conditions are imposed weakly (symmetric Nitsche), so the residual is one UFL form
and the physics-free BorderedSystem needs no Dirichlet support.
"""

import math

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import basix.ufl
from dolfinx import fem, mesh

from granflow_fem.solvers.continuation import Continuation, Event, Point, StepControl
from granflow_fem.solvers.bordered import BorderedSystem


def bratu_fold() -> tuple[float, float]:
    """(lam_c, u(1/2)) at the fold, from x tanh x = 1 (Newton), x = theta/4."""
    x = 1.2
    for _ in range(50):
        x -= (x * math.tanh(x) - 1.0) / (math.tanh(x) + x / math.cosh(x) ** 2)
    return 8.0 * x**2 / math.cosh(x) ** 2, 2.0 * math.log(math.cosh(x))


def bratu_system(cells: int, degree: int) -> BorderedSystem:
    msh = mesh.create_interval(MPI.COMM_SELF, cells, [0.0, 1.0])
    V = fem.functionspace(msh, ("Lagrange", degree))
    R = fem.functionspace(msh, basix.ufl.real_element("interval", ()))
    u, v = fem.Function(V), ufl.TestFunction(V)
    lam = fem.Function(R)
    n, h = ufl.FacetNormal(msh), ufl.CellDiameter(msh)
    gamma = 10.0 * degree**2                                   # Nitsche penalty
    F = (ufl.inner(ufl.grad(u), ufl.grad(v)) - lam * ufl.exp(u) * v) * ufl.dx \
        - (ufl.inner(ufl.grad(u), n) * v + ufl.inner(ufl.grad(v), n) * u) * ufl.ds \
        + gamma / h * u * v * ufl.ds
    return BorderedSystem(F, u, parameter=lam, prefix=f"bratu_{cells}_{degree}_")


def trace(cells: int, degree: int) -> tuple[Continuation, list[Point], list[Event]]:
    """The branch from u = 0 at lam = 0 round the fold and back to lam = 1."""
    system = bratu_system(cells, degree)
    cont = Continuation(system, control=StepControl(ds=0.2, ds_max=0.5))
    start = cont.solve_at(np.zeros(system.m), 0.0)
    points, events = [], []
    for item in cont.march(start, lambda p: p.X[-1] < 1.0 and p.tangent[-1] < 0.0):
        (events if isinstance(item, Event) else points).append(item)
    return cont, points, events


@pytest.fixture(scope="module")
def p2():
    return trace(64, 2)


def test_bratu_fold_at_the_exact_value(p2) -> None:
    """The fold of 64 P2 cells is the exact one to 1e-6 (measured 6e-9: the error is O(h^4))."""
    lam_c, u_c = bratu_fold()
    assert lam_c == pytest.approx(3.513830719, abs=1e-9)
    assert u_c == pytest.approx(1.186842, abs=1e-6)
    cont, points, events = p2
    folds = [e for e in events if e.kind == "fold"]
    assert len(folds) == 1
    fold = folds[0].point
    n = cont.sys.n
    assert abs(fold.X[-1] - lam_c) / lam_c < 1e-6
    assert abs(fold.X[:n].max() - u_c) / u_c < 1e-5
    # the branch went round: the last point is on the upper branch (u(1/2) > u at the fold)
    assert points[-1].X[:n].max() > u_c and points[-1].X[-1] < 1.0


def test_bratu_fold_refinement(p2) -> None:
    """The located fold satisfies the fold condition, and solving the extended system directly
    (from the fold, and from the last point before it) finds the same fold."""
    cont, points, events = p2
    fold = next(e.point for e in events if e.kind == "fold")
    assert abs(fold.tangent[-1]) < 1e-8                       # dlam/ds = 0 there
    direct = cont.fold_newton(fold)
    assert abs(direct.tangent[-1]) < 1e-10
    assert abs(direct.X[-1] - fold.X[-1]) / fold.X[-1] < 1e-8
    before = max((p for p in points if p.arclength < fold.arclength), key=lambda p: p.arclength)
    assert before.tangent[-1] > 0.1                           # visibly off the fold
    assert abs(cont.fold_newton(before).X[-1] - fold.X[-1]) / fold.X[-1] < 1e-10
