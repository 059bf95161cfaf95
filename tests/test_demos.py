"""Every demo runs as a new user would run it: a subprocess, output in a temporary folder, exit
0 and a non-empty result file.  The main demo (``make demo``) runs in ``make test``; the others
reproduce the paper's figures, whose numbers the faster tests check (test_branch, test_stability,
test_analytic, ...), and run in ``make verify``."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

DEMOS = sorted((Path(__file__).parents[1] / "demos").glob("*.py"))
MAIN = "fig7_hysteresis"                 # the Makefile's `make demo`


@pytest.mark.parametrize("demo", [pytest.param(d, id=d.stem, marks=() if d.stem == MAIN
                                               else pytest.mark.verify) for d in DEMOS])
def test_demo_runs(demo: Path, tmp_path: Path) -> None:
    env = dict(os.environ, GRANFLOW_OUT=str(tmp_path), MPLBACKEND="Agg")
    run = subprocess.run([sys.executable, str(demo)], env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    written = list(tmp_path.iterdir())
    assert written, "the demo wrote no result file"
    assert all(f.stat().st_size > 0 for f in written)
