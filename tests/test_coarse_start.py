"""The cold start of SteadyStates.solve from a coarse walk (issue 12): where it is taken it returns
the state the walk on the mesh itself returns (the first crossing of the target on the branch from a
thin layer, or the one nearest --near-mdot), also in the depth range of three steady states;
near a fold it declines and the walk decides.  And the ``granflow`` command imports no
MPI/PETSc/DOLFINx before its arguments are parsed."""

from __future__ import annotations

import subprocess
import sys

import pytest

import granflow_fem.chute.steady as chute_module
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters

MESH = Discretization(cells=60)
# mdot* at Table 3 (smooth plane, 15 deg, h/d 9.89, inverse friction law) of the exact model:
# the eps -> 0, mesh -> 0 limit of benchmarks/FRICTION.md; the default mesh is 1.1e-7 off it
TABLE3_MDOT = 4.1199823215
SAME = 1e-8      # relative: both paths end in Newton solves stopped at rtol/stol 1e-9


@pytest.fixture
def fresh_walks(tmp_path, monkeypatch):
    """An empty walk table, and a record of whether each solve took the coarse start."""
    monkeypatch.setattr(chute_module, "WALKS", tmp_path)
    taken: list[bool] = []
    real = SteadyStates._by_coarse_walk

    def spy(self, *args):
        found = real(self, *args)
        taken.append(found is not None)
        return found

    monkeypatch.setattr(SteadyStates, "_by_coarse_walk", spy)
    return taken


def both(params, disc, parameter, target, near_mdot=None):
    """The solution by the coarse start and by the walk on the mesh itself."""
    fast = SteadyStates(params, disc).solve(parameter, target, near_mdot=near_mdot)
    walked = SteadyStates(params, disc).solve(parameter, target, near_mdot=near_mdot, walk=True)
    return fast, walked


# (plane, theory, theta, parameter, target, near_mdot); at 15 deg on the smooth plane the
# branch folds at h/d 6.856 and 4.184 (docs/atlas.md), so h/d 4.5-6.5 has three states, of
# which the walk meets the agitated one first
CASES = [
    ("smooth", "frictional-collisional", 15.0, "depth", 1.0, None),
    ("smooth", "frictional-collisional", 15.0, "depth", 4.5, None),
    ("smooth", "frictional-collisional", 15.0, "depth", 5.5, None),
    ("smooth", "frictional-collisional", 15.0, "depth", 6.5, None),
    ("smooth", "frictional-collisional", 15.0, "depth", 15.0, None),
    ("smooth", "frictional-collisional", 15.0, "depth", 5.5, 1.5),
    ("smooth", "frictional-collisional", 15.0, "H", 3.3, None),
    ("smooth", "frictional-collisional", 15.0, "H", 3.3, 1.5),
    ("smooth", "frictional-collisional", 15.0, "H", 5.6107, None),
    ("smooth", "collisional", 15.0, "depth", 9.89, None),
    ("rough", "frictional-collisional", 28.0, "depth", 3.48799, None),
    ("rough", "frictional-collisional", 28.0, "depth", 9.89, None),
    ("rough", "collisional", 20.0, "depth", 5.0, None),
]


@pytest.mark.parametrize("plane, theory, theta, parameter, target, near_mdot", CASES)
def test_coarse_start_returns_the_walks_state(fresh_walks, plane, theory, theta, parameter,
                                              target, near_mdot):
    params = make_parameters(plane, theory, "cgs", theta=theta)
    fast, walked = both(params, MESH, parameter, target, near_mdot)
    if target <= chute_module.THIN_TARGETS[parameter]:      # next to the thin layer: a walk
        assert fresh_walks == []
    else:
        assert fresh_walks[0], "the coarse start declined"
    for key in ("mdot", "depth", "holdup", "T_base"):
        assert fast.values[key] == pytest.approx(walked.values[key], rel=SAME)
    assert fast.index == walked.index
    assert len(fast.candidates) == len(walked.candidates)


def test_three_states_the_first_is_the_agitated_one(fresh_walks):
    """h/d 5.5 between the folds: the coarse start returns the walk's first crossing (mdot*
    3.9), not the dense state that Newton from the locked flow reaches (mdot* 1.85), and with
    --near-mdot 1.5 that dense state."""
    params = make_parameters("smooth", None, "cgs")
    first = SteadyStates(params, MESH).solve("depth", 5.5).values
    dense = SteadyStates(params, MESH).solve("depth", 5.5, near_mdot=1.5).values
    assert all(fresh_walks)
    assert first["mdot"] == pytest.approx(3.908, abs=5e-3)
    assert dense["mdot"] == pytest.approx(1.851, abs=5e-3)
    assert first["nu_mean"] < dense["nu_mean"]


def test_near_a_fold_the_walk_decides(fresh_walks):
    """h/d 7.0 is 2 % above the fold at 6.856: the coarse start declines and the walk returns
    the dense state (the agitated branch has turned back at the fold)."""
    params = make_parameters("smooth", None, "cgs")
    v = SteadyStates(params, MESH).solve("depth", 7.0).values
    assert fresh_walks == [False]
    assert v["mdot"] == pytest.approx(2.550, abs=5e-3)


def test_table3_default_mesh(fresh_walks):
    """The default mesh at Table 3: the coarse start gives the walk's state, within the default
    mesh's error (1.1e-7) of the exact model."""
    fast, walked = both(make_parameters("smooth", None, "cgs"), Discretization(), "depth", 9.89)
    assert fresh_walks[0]
    assert fast.values["mdot"] == pytest.approx(walked.values["mdot"], rel=1e-9)
    assert fast.values["mdot"] == pytest.approx(TABLE3_MDOT, rel=2e-7)


HEAVY = ("dolfinx", "petsc4py", "mpi4py", "dolfinx_solver", "ufl", "basix", "ffcx", "h5py")


@pytest.mark.parametrize("argv, status", [(["--help"], 0), (["--version"], 0),
                                          (["steady", "--help"], 0),
                                          (["steady", "--plane", "wet"], 2),
                                          (["branch", "--cells", "many"], 2)])
def test_command_line_parses_before_the_solver_stack(argv, status):
    """`granflow --help` and bad arguments end before MPI, PETSc, DOLFINx or h5py is imported
    (the list of -X importtime), with their exit status."""
    from tests.test_cli import granflow_command

    command = granflow_command()
    if command[0] == sys.executable:
        pytest.skip("no granflow script next to the interpreter")
    run = subprocess.run([sys.executable, "-X", "importtime", *command, *argv],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == status
    imported = {line.rsplit("|", 1)[-1].strip().split(".")[0]
                for line in run.stderr.splitlines() if line.startswith("import time:")}
    assert "granflow_fem" in imported
    assert not imported & set(HEAVY)
