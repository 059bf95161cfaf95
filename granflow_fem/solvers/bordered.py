"""Bordered nonlinear systems on DOLFINx forms, solved with PETSc SNES (physics-free).

A system couples a finite-element state w (residual form F, one row per dof) with k global
scalars s_j (R-space Functions) that close it through k scalar functionals G_j:

    F(w, s; lam) = 0,   G_j(w, s; lam) = 0,                (n + k equations)

optionally with a parameter lam promoted to an unknown and one more linear row l . X = r
(pseudo-arclength).  Every block of the Jacobian comes from UFL differentiation of the same
forms, so the derivative with respect to a scalar or to the parameter is exact.  The matrix is a
PETSc AIJ matrix with dense border rows and columns, factorized by LU.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence

import basix.ufl
import numpy as np
import ufl
from petsc4py import PETSc

from dolfinx import fem

from ..core.errors import ConvergenceError
from ..core.signals import deferred_interrupt, interrupt_pending


# The MUMPS controls (ICNTL) of the solvers, where the user's PETSc options do not set them.
# Every LU by MUMPS: 14, the workspace in percent of the analysis's estimate; with numerical
# pivoting (zero diagonals) MUMPS may need far more fill than its analysis of the first matrix
# estimated (FACTOR_OUTMEMORY later along a run): room for 5x the estimate.
MUMPS_ICNTL = {14: 400}
# The Newton solves (the SNES of BorderedSystem) besides: 8, MUMPS's own row and column scaling,
# off: it costs 40 % of a factorization of these small matrices and is not needed for its
# pivoting (measured: identical branches); a Newton system that needs equilibration gets it
# from set_scaling.
NEWTON_ICNTL = {8: 0}


# the kinds of PETSc options that a user may give without a solver's prefix
SOLVER_OPTIONS = ("snes_", "ksp_", "pc_", "mat_", "eps_", "st_", "bv_", "ds_", "rg_")


def unprefixed_options(prefix: str) -> dict[str, str]:
    """The user's solver options given without a prefix (-snes_monitor, -ksp_view, -eps_view:
    every solver of that kind takes them, as in a PETSc program with one solver), under
    ``prefix``, where the user did not set them under the prefix itself.  The code inserts
    only prefixed options, so every unprefixed one in the database is the user's."""
    opts = PETSc.Options()
    given = {k: v for k, v in opts.getAll().items()
             if k.startswith(SOLVER_OPTIONS) and not k.startswith("granflow_")}
    for name in given:                 # read here: -options_left does not call them unused
        opts.getString(name, "")
    return {prefix + k: v for k, v in given.items() if not opts.hasName(prefix + k)}


def mumps_option(icntl: int) -> str:
    """The PETSc option (without its prefix) of the MUMPS control ICNTL(icntl)."""
    return f"mat_mumps_icntl_{icntl}"


def _unset(prefix: str, icntl: dict[int, int]) -> dict[int, int]:
    """The controls of ``icntl`` that the user's PETSc options do not set under ``prefix``."""
    opts = PETSc.Options()
    return {k: v for k, v in icntl.items() if not opts.hasName(prefix + mumps_option(k))}


def mumps_options(prefix: str) -> dict[str, int]:
    """The controls MUMPS_ICNTL that the user's PETSc options do not set under ``prefix``, as
    PETSc options, for a solver that reads them from the options database."""
    return {prefix + mumps_option(k): v for k, v in _unset(prefix, MUMPS_ICNTL).items()}


def mumps_workspace(pc: PETSc.PC, A: PETSc.Mat, prefix: str) -> None:
    """Give an LU-by-MUMPS preconditioner on A the controls MUMPS_ICNTL that the user's PETSc
    options do not set under ``prefix``."""
    controls = _unset(prefix, MUMPS_ICNTL)
    if pc.getType() != "lu" or pc.getFactorSolverType() != "mumps" or not controls:
        return
    pc.setOperators(A)
    pc.setFactorSetUpSolverType()
    for k, v in controls.items():
        pc.getFactorMatrix().setMumpsIcntl(k, v)


class _ScaledLU:
    """A PETSc python preconditioner: exact LU of the symmetrically scaled matrix D A D,
    applied as x = D (D A D)^-1 D r (the same solve, equilibrated for the factorization).
    ``update(A)`` must follow every change of A (BorderedSystem.jacobian calls it)."""

    def __init__(self, solver: str, prefix: str) -> None:
        self.d, self.solver, self.prefix = None, solver, prefix
        self.inner = self.scaled = self.work = None

    def update(self, A: PETSc.Mat) -> None:
        if self.inner is None:           # new, or after a failed factorization (not reusable)
            self.inner = PETSc.KSP().create(PETSc.COMM_SELF)
            self.inner.setType("preonly")
            self.inner.getPC().setType("lu")
            self.inner.getPC().setFactorSolverType(self.solver)
            self.scaled = A.copy()
            self.work = self.scaled.createVecRight()
            mumps_workspace(self.inner.getPC(), self.scaled, self.prefix)
        else:
            A.copy(self.scaled, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        self.scaled.diagonalScale(self.d, self.d)
        self.inner.setOperators(self.scaled)

    def apply(self, pc: PETSc.PC, x: PETSc.Vec, y: PETSc.Vec) -> None:
        t = self.work                       # no allocation per application
        t.pointwiseMult(x, self.d)
        try:
            self.inner.solve(t, y)
            failed = self.inner.getConvergedReason() < 0
        except PETSc.Error:                 # a singular factor
            failed = True
        if failed:                          # a failed Newton step; refactorize from scratch
            self.inner.destroy()
            self.inner = None
            y.set(math.nan)
            return
        y.pointwiseMult(y, self.d)


_REASONS = {v: k for k, v in PETSc.SNES.ConvergedReason.__dict__.items() if not k.startswith("_")}
_REASONS[PETSc.SNES.ConvergedReason.DIVERGED_DTOL] = "no contraction"  # BorderedSystem._watch


def compile_form(form: ufl.Form, of: ufl.Form, *depends) -> fem.Form | None:
    """fem.form of ``form``, a derivative of the form ``of`` in the coefficients ``depends``,
    or None when none of them appears in ``of`` (the derivative is zero; the derivative's own
    coefficients name them all).  Compiled as written: FFCx expands the derivatives when it
    compiles, so that on a JIT cache hit only the small unexpanded form's signature is
    computed (expanding them here took 0.17 s of a 0.41 s cold steady solve)."""
    present = set(of.coefficients()) | set(of.constants())
    return fem.form(form) if present & set(depends) else None


def stacked(forms: Sequence[ufl.Form], q) -> ufl.Form:
    """The functionals G_i as one linear form sum_i q[i] G_i (q a test function of R^k): its
    vector is (G_1, ..., G_k)."""
    def test(itg, i):         # on an interior facet the (continuous) R test function is restricted
        return q[i]("+") if itg.integral_type() == "interior_facet" else q[i]

    return sum((ufl.Form([itg.reconstruct(integrand=test(itg, i) * itg.integrand())
                          for itg in g.integrals()]) for i, g in enumerate(forms)),
               start=ufl.Form([]))


def scalar_derivative(form, scalar: fem.Function):
    """Derivative of a form with respect to an R-space scalar (direction 1)."""
    return ufl.derivative(form, scalar, ufl.as_ufl(1.0))


class BorderedSystem:
    """The square system [F; G; arclength] in the unknowns X = [w dofs, s, (lam)].

    Args:
        F: residual form, linear in the test function of w's space.
        w: the finite-element unknown.
        scalars: unknown R-space scalars s_j.
        constraints: scalar functionals G_j, as many as scalars.
        parameter: an R-space scalar made an unknown, closed by the arclength row.
        options: PETSc options for the SNES (prefix given by ``prefix``).
        pivoting: the matrix has zero diagonal entries (algebraic rows, saddle points): LU
            with pivoting (MUMPS) instead of PETSc's own LU.
    """

    def __init__(self, F: ufl.Form, w: fem.Function, scalars: Sequence[fem.Function] = (),
                 constraints: Sequence[ufl.Form] = (), parameter: fem.Function | None = None,
                 options: dict | None = None, prefix: str = "granflow_",
                 pivoting: bool = False) -> None:
        if len(scalars) != len(constraints):
            raise ValueError("one constraint per unknown scalar is needed")
        self.w, self.scalars, self.parameter = w, list(scalars), parameter
        self.lu = "mumps" if pivoting else "petsc"
        self.columns = self.scalars + ([parameter] if parameter is not None else [])
        V = w.function_space
        v = ufl.TestFunction(V)
        self.n = w.x.index_map.size_local * w.x.block_size
        self.m = self.n + len(self.columns)            # total unknowns

        self.k = len(constraints)
        self.forms = (F, tuple(constraints))  # in UFL, for systems built on this one
        self.F = fem.form(F)
        self.J = fem.form(ufl.derivative(F, w, ufl.TrialFunction(V)))
        self.dF = [compile_form(scalar_derivative(F, s), F, s) for s in self.columns]
        # the scalar rows in as few forms as possible (each form costs its UFL processing at
        # set-up and a call per assembly): the k constraints as one form tested in R^k, the
        # derivatives of a functional in all the scalars as one form tested in R^c
        self._real = lambda size: ufl.TestFunction(fem.functionspace(
            V.mesh, basix.ufl.real_element(V.mesh.topology.cell_name(), (size,))))
        self.G = fem.form(stacked(constraints, self._real(self.k))) if self.k else None
        self.dGdw = [compile_form(ufl.derivative(g, w, v), g, w) for g in constraints]
        self.dGds = [self._scalar_gradient(g) for g in constraints]
        self.arclength = np.zeros(self.m)              # row l of l . X = r
        self.arclength_rhs = 0.0

        self._Jcsr = fem.create_matrix(self.J)
        self._b = np.zeros(self.n)
        self._build_pattern()
        self._snes_setup(options or {}, prefix)

    # --- matrix layout ------------------------------------------------------------------------
    def _build_pattern(self) -> None:
        n, c = self.n, len(self.columns)
        rows = n + self.k + (1 if self.parameter is not None else 0)
        assert rows == self.m, "system is not square"
        ip, ind = self._Jcsr.indptr[: n + 1], self._Jcsr.indices
        counts = np.diff(ip) + c
        indptr = np.concatenate([[0], np.cumsum(counts), ])
        dense_rows = self.m - n
        indptr = np.concatenate([indptr, indptr[-1] + self.m * np.arange(1, dense_rows + 1)])
        indices = np.empty(indptr[-1], dtype=np.int32)
        row_of = np.repeat(np.arange(n), np.diff(ip))
        pos_in_row = np.arange(len(ind[: ip[-1]])) - ip[row_of]
        self._pos_J = indptr[row_of] + pos_in_row
        indices[self._pos_J] = ind[: ip[-1]]
        self._pos_cols = (indptr[1:n + 1, None] - c + np.arange(c)[None, :])  # n x c
        indices[self._pos_cols] = n + np.arange(c)[None, :]
        start = indptr[n]
        indices[start:] = np.tile(np.arange(self.m), dense_rows)
        self._indptr, self._indices = indptr.astype(np.int32), indices
        self._data = np.zeros(len(indices))
        self.A = PETSc.Mat().createAIJ((self.m, self.m), csr=(self._indptr, self._indices, self._data),
                                       comm=PETSc.COMM_SELF)
        self.A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)

    # --- state <-> vector ---------------------------------------------------------------------
    def get(self) -> np.ndarray:
        """The current unknowns X as a numpy array."""
        return np.concatenate([self.w.x.array[: self.n]] + [s.x.array[:1] for s in self.columns])

    def set(self, X: np.ndarray) -> None:
        self.w.x.array[: self.n] = X[: self.n]
        for j, s in enumerate(self.columns):
            s.x.array[:] = X[self.n + j]
        self.w.x.scatter_forward()

    # --- assembly -------------------------------------------------------------------------
    def residual(self, X: np.ndarray | None = None) -> np.ndarray:
        if X is not None:
            self.set(X)
        self._b[:] = 0.0
        fem.assemble_vector(self._b, self.F)
        g = [self._vector(self.G, self.k)]
        if self.parameter is not None:
            g.append([self.arclength @ self.get() - self.arclength_rhs])
        return np.concatenate([self._b] + g)

    def jacobian(self, X: np.ndarray | None = None) -> PETSc.Mat:
        if X is not None:
            self.set(X)
        Jc = self._Jcsr
        Jc.data[:] = 0.0
        fem.assemble_matrix(Jc, self.J)
        d = self._data
        d[self._pos_J] = Jc.data[: len(self._pos_J)]
        n, m = self.n, self.m
        for j, form in enumerate(self.dF):
            d[self._pos_cols[:, j]] = self._vector(form)
        start = self._indptr[n]
        for i in range(self.k):
            row = d[start + i * m: start + (i + 1) * m]
            row[:n] = self._vector(self.dGdw[i])
            row[n:] = self._vector(self.dGds[i], len(self.columns))
        if self.parameter is not None:
            d[start + self.k * m:] = self.arclength
        with deferred_interrupt():       # A and its scaled copy are assembled whole
            self.A.setValuesCSR(self._indptr, self._indices, d)
            self.A.assemble()
            if self._scaled is not None:
                self._scaled.update(self.A)
        return self.A

    def gradient(self, functional: ufl.Form):
        """A callable giving d functional / dX at the current state, in the layout of X (its
        forms compiled at the first call: a solve that never asks costs nothing)."""
        forms: list = []

        def gradient() -> np.ndarray:
            if not forms:
                test = ufl.TestFunction(self.w.function_space)
                forms.append(compile_form(ufl.derivative(functional, self.w, test),
                                          functional, self.w))
                forms.append(self._scalar_gradient(functional))
            dw, ds = forms
            return np.concatenate([self._vector(dw), self._vector(ds, len(self.columns))])

        return gradient

    def _scalar_gradient(self, functional: ufl.Form):
        """One form, tested in R^c, of the derivatives of a functional in the c columns'
        scalars (None when they all vanish)."""
        if not self.columns:
            return None
        q = self._real(len(self.columns))
        return compile_form(sum((ufl.derivative(functional, s, q[j])
                                 for j, s in enumerate(self.columns)), start=ufl.Form([])),
                            functional, *self.columns)

    def _vector(self, form, size: int | None = None) -> np.ndarray:
        """The assembled vector of a form (zeros for None), of length ``size`` (default n)."""
        out = np.zeros(self.n if size is None else size)
        if form is not None:
            fem.assemble_vector(out, form)
        return out

    # --- SNES -------------------------------------------------------------------------------
    def _snes_setup(self, options: dict, prefix: str) -> None:
        opts = PETSc.Options()
        # at least one Newton iteration: a guess within atol (a refinement step of 1e-6 along
        # the branch) is otherwise returned as it is, off the branch by up to atol
        defaults = {"snes_type": "newtonls", "snes_linesearch_type": "bt", "snes_rtol": 1e-9,
                    "snes_atol": 1e-9, "snes_stol": 1e-9, "snes_max_it": 40,
                    "snes_force_iteration": True,
                    "ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": self.lu}
        if self.lu == "petsc":  # the banded FE block first, the dense border last: a border
            # row with no diagonal (a fixed unknown scalar) is then no zero pivot
            defaults["pc_factor_mat_ordering_type"] = "natural"
        else:
            defaults.update({mumps_option(k): v for k, v in NEWTON_ICNTL.items()})
        # the user's options (PETSC_OPTIONS, the command line) win: ours only fill the gaps, and
        # only for this SNES (removed from the database once it has read them)
        ours = {prefix + key: val for key, val in {**defaults, **options}.items()
                if not opts.hasName(prefix + key)}
        ours.update(unprefixed_options(prefix))
        for name, val in ours.items():
            opts[name] = val
        self.prefix = prefix
        snes = PETSc.SNES().create(PETSc.COMM_SELF)
        snes.setOptionsPrefix(prefix)
        self._x, self._r = self.A.createVecs()
        self._rhs, self._sol = self.A.createVecs()
        # the callbacks hold the system weakly: a PETSc object is invisible to Python's cycle
        # collector, so a bound method would keep every system (its mesh, its MPI
        # communicators) alive until the communicators run out
        me = weakref.ref(self)
        snes.setFunction(lambda snes, x, r: me()._snes_F(snes, x, r), self._r)
        snes.setJacobian(lambda snes, x, A, P: me()._snes_J(snes, x, A, P), self.A)
        self._contraction: float | None = None
        snes.setMonitor(lambda snes, its, fnorm: me()._watch(snes, its, fnorm))
        snes.setFromOptions()
        mumps_workspace(snes.getKSP().getPC(), self.A, prefix)
        for name in ours:
            opts.delValue(name)
        self.snes = snes
        self._scaled: _ScaledLU | None = None

    def set_scaling(self, d: np.ndarray) -> None:
        """Solve every Newton system from now on as (D A D) y = D r, x = D y with D = diag(d):
        the same solution, factorized in equilibrated form (a time step of a system with
        algebraic unknowns of index-2 type has entries ~1/dt beside ~0, ill-conditioned
        unscaled as dt -> 0)."""
        if self._scaled is None:
            self._scaled = _ScaledLU(self.lu, self.prefix + "scaled_")
            pc = self.snes.getKSP().getPC()
            pc.setType("python")
            pc.setPythonContext(self._scaled)
            self._scaled.d = self.A.createVecRight()
        self._scaled.d.array[:] = d

    def _snes_F(self, snes, x, r) -> None:
        with x.localForm() as xl:
            val = self.residual(xl.array_r.copy())
        with r.localForm() as rl:  # a non-finite residual becomes huge: the line search backtracks
            rl.array[:] = np.nan_to_num(val, nan=1e100, posinf=1e100, neginf=-1e100)

    def _snes_J(self, snes, x, A, P) -> None:
        with x.localForm() as xl:
            self.jacobian(xl.array_r.copy())

    def _watch(self, snes, its: int, fnorm: float) -> None:
        """SNES monitor (called after the convergence test of each iteration): an interrupt
        ends Newton here (:mod:`granflow_fem.core.signals`; :meth:`solve` raises it); with a
        ``contraction`` factor set, Newton is given up (DIVERGED_DTOL) once an iteration from
        the second on reduces the residual norm by less than it."""
        if interrupt_pending():
            snes.setConvergedReason(PETSc.SNES.ConvergedReason.DIVERGED_FUNCTION_COUNT)
            return
        if its == 0:
            self._fnorm = fnorm
            return
        if self._contraction is not None and its >= 2 and snes.getConvergedReason() == 0 \
                and fnorm > self._contraction * self._fnorm:
            snes.setConvergedReason(PETSc.SNES.ConvergedReason.DIVERGED_DTOL)
        self._fnorm = fnorm

    def solve(self, X0: np.ndarray | None = None, max_it: int | None = None,
              contraction: float | None = None) -> int:
        """Newton from X0 (default: the current state) in at most ``max_it`` iterations
        (default: the SNES option); returns the iteration count.  ``contraction``: give up as
        soon as an iteration (the second or later) reduces the residual norm by less than
        this factor -- for a trial step that is rejected anyway when Newton is slow (a Newton
        that converges from a good guess reduces it by orders of magnitude per iteration).
        An interrupt (SIGINT, SIGTERM) ends Newton after the iteration under way and is raised
        as KeyboardInterrupt with the state left at X0."""
        X0 = self.get() if X0 is None else X0
        self._x.array[:] = X0
        default = self.snes.getTolerances()[3]
        self.snes.setTolerances(max_it=max_it or default)
        self._contraction = contraction
        try:
            with deferred_interrupt():      # not inside PETSc's frames: core.signals
                self.snes.solve(None, self._x)
        except PETSc.Error as err:          # the linear solver failed inside Newton
            self.set(X0)
            raise ConvergenceError(f"Newton did not converge (linear solver error {err.ierr})") \
                from None
        except KeyboardInterrupt:
            self.set(X0)
            raise
        finally:
            self.snes.setTolerances(max_it=default)
            self._contraction = None
        reason = self.snes.getConvergedReason()
        its = self.snes.getIterationNumber()
        stalled = (reason == PETSc.SNES.ConvergedReason.CONVERGED_SNORM_RELATIVE and its == 0) \
            or reason == PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH
        if stalled:
            # a line search that finds no acceptable step: at the guess PETSc ends on the step
            # test with the guess unchanged (it checks stol first), later on DIVERGED_LINE_SEARCH
            # -- also when the residual has reached its round-off floor (rows carrying 1/dt in
            # a tiny time step put it above atol).  Converged only if a full Newton correction
            # from there is negligible, and then not otherwise.
            X = self._x.array_r.copy()
            self.jacobian(X)
            dX = self.solve_linear(self.residual(X))
            small = np.linalg.norm(dX) <= self.snes.getTolerances()[2] * max(np.linalg.norm(X), 1.0)
            reason = PETSc.SNES.ConvergedReason.CONVERGED_SNORM_RELATIVE if small \
                else PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH
        if reason <= 0:
            self.set(X0)
            raise ConvergenceError(f"Newton did not converge ({_REASONS.get(reason, reason)} after "
                                   f"{its} iterations, residual {self.snes.getFunctionNorm():.3e})")
        self.set(self._x.array_r.copy())
        return its

    def solve_linear(self, rhs: np.ndarray) -> np.ndarray:
        """Solve A y = rhs with the last assembled Jacobian (LU refactorized when it changed)."""
        ksp = self.snes.getKSP()
        self._rhs.array[:] = rhs
        ksp.setOperators(self.A)
        with deferred_interrupt():          # its preconditioner may be Python's: _ScaledLU
            ksp.solve(self._rhs, self._sol)
        return self._sol.array_r.copy()
