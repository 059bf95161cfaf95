"""Signals at deterministic points of a run (issue 20): SIGINT/SIGTERM sent from inside a PETSc
solve's Python callback (a SNES Jacobian or residual, the TS's) end the run at once with exit
130 -- the solve is not taken for a failed Newton solve and retried -- and the sections of
:mod:`granflow_fem.core.signals` raise a deferred interrupt where they end."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_interrupted

from granflow_fem.core.signals import defer_interrupt, deferred_interrupt, interrupt_pending
from granflow_fem.io.xdmf import read_profile_series


# granflow with a signal sent from inside a PETSc solve's callback (its docstring)
SIGNALLED = Path(__file__).with_name("signalled.py")


def _signalled(method: str, k: int, sig: int, argv: list[str]) -> tuple[int, str, int]:
    """(exit status, stderr, calls of ``method`` after the signal) of ``granflow argv``."""
    run = subprocess.run([sys.executable, str(SIGNALLED), method, str(k), str(sig), *argv],
                         capture_output=True, text=True, timeout=300)
    after = int(run.stderr.rsplit("calls after the signal: ", 1)[1].split()[0])
    return run.returncode, run.stderr, after


@pytest.mark.parametrize("method, sig", [("_snes_J", signal.SIGINT),
                                         ("_snes_F", signal.SIGTERM)])
def test_a_signal_inside_a_newton_solve_ends_the_run_at_once(method, sig) -> None:
    """On 400 cells the steady solve marches from a cold start through several Newton solves;
    a signal in the second callback ends it after the iteration under way: no further
    Jacobian (the interrupt taken for a failed solve was retried, for 36-46 s on 6000 cells)."""
    code, err, after = _signalled(method, 2, sig, ["steady", "--depth", "9.89", "--cells",
                                                   "400"])
    assert code == 130, err
    assert "interrupted before a result; nothing was written" in err
    assert "Traceback" not in err and "PETSC ERROR" not in err
    assert after <= (0 if method == "_snes_J" else 2), err


@pytest.mark.parametrize("scheme", ["bdf2", "ts-bdf"])
def test_a_signal_inside_a_time_step_keeps_the_rows_and_the_state(tmp_path, scheme) -> None:
    """SIGTERM in the 30th Jacobian of a transient (our BDF2 or PETSc's TS): exit 130 naming
    the kept CSV, whose rows are whole, one per step taken.  BDF2 stops in the Newton
    iteration under way, PETSc's TS after the step under way (its Newton iterations and
    retries: 11 Jacobians), where it went on to t~ = 40 (200 more)."""
    table = tmp_path / "run.csv"
    code, err, after = _signalled("jacobian", 30, signal.SIGTERM, [
        "transient", "--holdup", "5", "--t-final", "40", "--cells", "40", "--scheme", scheme,
        "--csv", str(table)])
    assert code == 130, err
    assert f"kept {table}" in err and "Traceback" not in err and "PETSC ERROR" not in err
    assert after <= (1 if scheme == "bdf2" else 20), err
    rows = table.read_text().splitlines()
    assert len(rows) >= 2 and all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)
    steps = int(err.split(" steps; kept")[0].rsplit("after ", 1)[1])
    assert steps == len(rows) - 1


def test_a_section_raises_a_deferred_interrupt_where_it_ends() -> None:
    """Outside a section the handler interrupts at once; inside one the interrupt waits for the
    outermost section's end, also where the section raises (then from that error)."""
    assert not defer_interrupt() and not interrupt_pending()
    with pytest.raises(KeyboardInterrupt):
        with deferred_interrupt():
            with deferred_interrupt():
                assert defer_interrupt() and interrupt_pending()
            assert interrupt_pending()              # the inner end is not the outermost
    assert not interrupt_pending()
    with pytest.raises(KeyboardInterrupt) as caught:
        with deferred_interrupt():
            defer_interrupt()
            raise ValueError("a solve the interrupt stopped")
    assert isinstance(caught.value.__cause__, ValueError)
    with pytest.raises(ValueError):                # no interrupt: the error goes on
        with deferred_interrupt():
            raise ValueError("a failure")
    assert not interrupt_pending()


def test_an_interrupt_in_the_transient_summary_names_the_files_on_disk(tmp_path) -> None:
    """A Ctrl-C after the outputs are closed, in the summary (its steady residual): exit 130
    naming the files kept, which are whole (ten steps of 1e-3 to t~ = 0.01: eleven frames, ten
    CSV rows, the last at t~ = 0.01), not "nothing was written"."""
    table, xdmf = tmp_path / "run.csv", tmp_path / "run.xdmf"
    run = run_interrupted(["transient", "--holdup", "5", "--t-final", "0.01", "--cells", "20",
                           "--dt", "1e-3", "--dt-max", "1e-3", "--every", "1", "--csv",
                           str(table), "--xdmf", str(xdmf)], "Transient.steady_residual", 1)
    assert run.returncode == 130, run.stderr
    assert f"interrupted in its summary at t~ = 0.01 after 10 steps; kept {table}, {xdmf}" \
        in run.stderr and "nothing was written" not in run.stderr, run.stderr
    rows = table.read_text().splitlines()
    assert len(rows) == 11 and float(rows[-1].split(",")[0]) == pytest.approx(0.01, rel=1e-12)
    assert len(read_profile_series(xdmf)) == 11
