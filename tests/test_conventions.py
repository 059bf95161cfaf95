"""Command-line and ecosystem conventions: `granflow --version`, `python -m granflow_fem`, PETSc
options given by the user winning over the code's defaults, and one JSON document under mpiexec."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
MPIEXEC = BIN / "mpiexec"
STEADY = ["steady", "--depth", "9.89", "--cells", "40", "--json"]


def run(*argv: str, env: dict | None = None, prefix: tuple = ()) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, str(BIN / "granflow"), *argv], capture_output=True,
                          text=True, timeout=300, env={**os.environ, **(env or {})})


def test_version_and_module_entry_point() -> None:
    expected = f"granflow {version('granflow_fem')}"
    assert run("--version").stdout.strip() == expected
    module = subprocess.run([sys.executable, "-m", "granflow_fem", "--version"],
                            capture_output=True, text=True, timeout=60)
    assert module.returncode == 0 and module.stdout.strip() == expected
    haff = subprocess.run([sys.executable, "-m", "granflow_fem", "haff", "--json"],
                          capture_output=True, text=True, timeout=60)
    assert json.loads(haff.stdout)["theta0_deg"] == pytest.approx(15.49, abs=5e-3)


def steady_system():
    """The bordered system of `granflow steady --depth` with the default parameters."""
    from granflow_fem.chute.steady import SteadyStates
    from granflow_fem.discretize.model import Discretization
    from granflow_fem.core.parameters import make_parameters

    return SteadyStates(make_parameters(), Discretization(cells=8)).system("depth")[0]


@pytest.fixture(scope="module")
def prefix() -> str:
    """The PETSc options prefix of that system (granflow_depth_free_inv_)."""
    return steady_system().snes.getOptionsPrefix()


def test_user_petsc_options_win_over_the_defaults(prefix) -> None:
    from petsc4py import PETSc

    default_lu = steady_system().lu
    user_lu = "petsc" if default_lu == "mumps" else "mumps"
    opts = PETSc.Options()
    opts[prefix + "snes_max_it"] = 3
    opts[prefix + "pc_factor_mat_solver_type"] = user_lu
    try:
        snes = steady_system().snes
    finally:
        opts.delValue(prefix + "snes_max_it")
        opts.delValue(prefix + "pc_factor_mat_solver_type")
    rtol, atol, stol, max_it = snes.getTolerances()
    assert max_it == 3 and snes.getKSP().getPC().getFactorSolverType() == user_lu   # the user's
    assert (rtol, atol, stol) == (1e-9, 1e-9, 1e-9)                          # the code's defaults
    assert snes.getLineSearch().getType() == "bt"
    # the code's defaults stay with their SNES: none is left in the database for the next one
    assert not any(opts.hasName(prefix + k) for k in ("snes_rtol", "snes_max_it", "pc_type"))
    again = steady_system().snes
    assert again.getTolerances()[3] == 40
    assert again.getKSP().getPC().getFactorSolverType() == default_lu


@pytest.mark.parametrize("how", ["PETSC_OPTIONS", "command line"])
def test_cli_petsc_options_reach_the_solver(how, prefix) -> None:
    assert prefix.startswith("granflow_depth_free_")
    option = [f"-{prefix}snes_max_it", "1"]
    if how == "PETSC_OPTIONS":
        proc = run(*STEADY, env={"PETSC_OPTIONS": " ".join(option)})
        assert run(*STEADY).returncode == 0             # without it the default converges
    else:
        proc = run(*STEADY[:2], *option, *STEADY[2:])      # anywhere among the arguments
    assert proc.returncode == 1, proc.stderr
    assert "DIVERGED_MAX_IT after 1 iterations" in proc.stderr


@pytest.mark.skipif(not MPIEXEC.exists(), reason="no mpiexec next to the interpreter")
def test_single_run_under_mpiexec_prints_one_json_document(tmp_path) -> None:
    mpi = (str(MPIEXEC), "-n", "2")
    serial = json.loads(run(*STEADY).stdout)
    proc = run(*STEADY, prefix=mpi)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["mdot"] == serial["mdot"]     # one document: json.loads
    assert proc.stderr.count("rank 0 of 2") == 1 and "granflow atlas" in proc.stderr
    # two writers of one HDF5 file crashed on its lock; rank 0 alone writes it
    xdmf = tmp_path / "run.xdmf"
    proc = run("transient", "--holdup", "5.6", "--cells", "40", "--t-final", "2", "--json",
               "--xdmf", str(xdmf), prefix=mpi)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["xdmf"] == str(xdmf) and xdmf.with_suffix(".h5").exists()
    # the exit status of rank 0 is the exit status of the run: bad input is 2, said once
    proc = run("steady", "--depth", "-1", prefix=mpi)
    assert proc.returncode == 2 and proc.stderr.count("error: depth") == 1, proc.stderr


def test_a_closed_pipe_ends_the_run_quietly() -> None:
    """`granflow ... | head`: the reader goes away; the run ends by SIGPIPE without PETSc's error
    report (PETSc's own signal handler would abort with one)."""
    proc = subprocess.Popen([str(BIN / "granflow"), *STEADY, "--profiles"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.read(10).startswith("{")
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=300) in (0, -13) and "PETSC ERROR" not in err, err


def test_petsc_options_as_in_any_petsc_program() -> None:
    """Single-dash arguments go to PETSc's options database: an unprefixed -snes_monitor reaches
    every SNES and prints on stderr while stdout stays one JSON document; -help lists the
    options of the solvers in use (under their prefixes); PETSC_OPTIONS=-log_view and
    -options_left print at exit."""
    monitored = run(*STEADY, "-snes_monitor")
    assert monitored.returncode == 0, monitored.stderr
    assert json.loads(monitored.stdout)["converged"] is True
    assert "SNES Function norm" in monitored.stderr
    helped = run(*STEADY, "-help")
    assert helped.returncode == 0 and json.loads(helped.stdout)["converged"] is True
    assert "-granflow_depth_free_inv_snes_type" in helped.stderr
    logged = run(*STEADY[:-1], env={"PETSC_OPTIONS": "-log_view"})
    assert logged.returncode == 0 and "mdot:" in logged.stdout
    assert "Performance Summary" in logged.stderr
    left = run(*STEADY, "-options_left", "-no_such_option", "3")
    assert left.returncode == 0 and json.loads(left.stdout)["converged"] is True
    assert "no_such_option" in left.stderr
