"""Shared, expensive steady solves (one per configuration and session).

The Table 3 point of Anderson & Jackson (1992) -- smooth plane, 15 deg, frictional-collisional,
h/d = 9.89 -- is solved once at the default discretization and once at twice the cells; every
test that needs a steady state takes it from here.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass

import pytest


def pytest_configure(config: pytest.Config) -> None:
    """Every session starts from an empty walk table of its own (the cold start's cache,
    chute.steady.WALKS): a test's numbers never depend on what earlier runs on this machine
    cached; subprocesses inherit it through GRANFLOW_CACHE."""
    if "GRANFLOW_CACHE" not in os.environ:
        config._granflow_cache = tempfile.mkdtemp(prefix="granflow-test-cache-")
        os.environ["GRANFLOW_CACHE"] = config._granflow_cache


def pytest_unconfigure(config: pytest.Config) -> None:
    if getattr(config, "_granflow_cache", None):
        shutil.rmtree(config._granflow_cache, ignore_errors=True)
        del os.environ["GRANFLOW_CACHE"]

TABLE3_DEPTH = 9.89


# granflow's main in a new process; "Class.method" of granflow_fem.io or granflow_fem.chute
# raises KeyboardInterrupt at its k-th call (a Ctrl-C at a known point of a run)
_INTERRUPTED = """
import sys
from granflow_fem.app import main as cli
from granflow_fem.chute import branch, transient
from granflow_fem.io import console, tables, xdmf
if sys.argv[1]:
    owner, name = sys.argv[1].split(".")
    cls = next(getattr(m, owner) for m in (console, tables, xdmf, branch, transient)
               if hasattr(m, owner))
    original, count = getattr(cls, name), [0]
    def wrapper(self, *args, **kwargs):
        count[0] += 1
        if count[0] == int(sys.argv[2]):
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)
    setattr(cls, name, wrapper)
sys.exit(cli.main(sys.argv[3:]))
"""


def run_interrupted(argv: list[str], interrupt: str = "", at: int = 0,
                    timeout: float = 600) -> subprocess.CompletedProcess:
    """``granflow argv`` in a new process (the library allows a few hundred models per process,
    and the suite is near that), interrupted at the ``at``-th call of ``interrupt``
    ("Class.method") when one is named."""
    return subprocess.run([sys.executable, "-c", _INTERRUPTED, interrupt, str(at), *argv],
                          capture_output=True, text=True, timeout=timeout)


def rel(a: float, b: float) -> float:
    """|a - b| / |b|: how far a is from the reference b, relative to it."""
    return abs(a - b) / abs(b)


@dataclass
class Steady:
    """One located steady state: the evaluate() values, the nodal profiles and the inputs."""

    params: object
    disc: object
    values: dict
    profiles: dict
    newton_iterations: int
    index: int
    candidates: list


def _solve(theory: str, parameter: str, target: float, cells: int | None = None,
           near_mdot: float | None = None) -> Steady:
    from granflow_fem.chute.steady import SteadyStates
    from granflow_fem.discretize.model import Discretization
    from granflow_fem.core.parameters import make_parameters

    params = make_parameters("smooth", theory, theta=15.0)
    disc = Discretization() if cells is None else Discretization(cells=cells)
    chute = SteadyStates(params, disc)
    sol = chute.solve(parameter, target, near_mdot=near_mdot)
    values = {k: float(v) for k, v in sol.values.items()}
    profiles = {k: v.copy() for k, v in chute.model.profiles().items()}
    return Steady(params, disc, values, profiles, sol.newton_iterations, sol.index,
                  [dict(c) for c in sol.candidates])


@pytest.fixture(scope="session")
def steady():
    """A cached solver: steady(theory, parameter, target, cells=None, near_mdot=None)."""
    cache: dict = {}

    def get(theory: str, parameter: str, target: float, cells: int | None = None,
            near_mdot: float | None = None) -> Steady:
        key = (theory, parameter, float(target), cells, near_mdot)
        if key not in cache:
            cache[key] = _solve(theory, parameter, target, cells, near_mdot)
        return cache[key]

    return get


@pytest.fixture(scope="session")
def table3(steady) -> Steady:
    """The Table 3 point at the default Discretization()."""
    return steady("frictional-collisional", "depth", TABLE3_DEPTH)


@pytest.fixture(scope="session")
def coarse(steady) -> Steady:
    """The Table 3 point on 60 cells (the transient, stability and CLI tests' cheap state)."""
    return steady("frictional-collisional", "depth", TABLE3_DEPTH, cells=60)


@pytest.fixture(scope="session")
def table3_fine(steady) -> Steady:
    """The Table 3 point at twice the default number of cells."""
    from granflow_fem.discretize.model import Discretization

    return steady("frictional-collisional", "depth", TABLE3_DEPTH,
                  cells=2 * Discretization().cells)


@pytest.fixture(scope="session")
def settled_flow():
    """settled_flow(state, cells=None, normal_inertia=False): a Transient at the steady state of
    a Steady above, its profiles interpolated into a new model (5a or 5b, any mesh) and settled
    by Newton on the steady problem."""
    import numpy as np

    from granflow_fem.chute.transient import Transient
    from granflow_fem.discretize.model import ChuteModel, Discretization

    def make(state: Steady, cells: int | None = None, normal_inertia: bool = False):
        disc = state.disc if cells is None else Discretization(cells=cells)
        m = ChuteModel(state.params, disc, normal_inertia=normal_inertia)
        H, nu_s = state.values["holdup"], state.values["nu_surface"]
        m.set_scalar("H", H)
        m.set_scalar("nu_s", nu_s)
        m.set_scalar("reaction", H + m.closures.surface_load(nu_s, m.nu0, m.fixed["k"]))
        prof = state.profiles
        m.set_state(*(lambda x, k=k: np.interp(x, prof["xi"], prof[k]) for k in ("nu", "u", "T")))
        flow = Transient(m)
        flow.settle()
        return flow

    return make


@pytest.fixture(scope="session")
def dense_spectrum():
    """dense_spectrum(J, M): the finite eigenvalues of J x = -sigma M x by dense QZ (scipy), by
    decreasing real part (M is singular: the algebraic rows give infinite ones, |sigma| > 1e6)."""
    import numpy as np
    import scipy.linalg
    import scipy.sparse

    def spectrum(J, M):
        Jd, Md = (scipy.sparse.csr_matrix(A.getValuesCSR()[::-1], shape=A.getSize()).toarray()
                  for A in (J, M))
        sigma = scipy.linalg.eig(Jd, -Md, right=False)
        sigma = sigma[np.isfinite(sigma) & (np.abs(sigma) < 1e6)]
        return sigma[np.argsort(-sigma.real)]

    return spectrum
