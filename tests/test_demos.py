"""Every demo runs as a new user would run it: a subprocess, output in a temporary folder."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

DEMOS = sorted((Path(__file__).parents[1] / "demos").glob("*.py"))


@pytest.mark.parametrize("demo", DEMOS, ids=[d.stem for d in DEMOS])
def test_demo_runs(demo: Path, tmp_path: Path) -> None:
    env = dict(os.environ, GRANFLOW_OUT=str(tmp_path), MPLBACKEND="Agg")
    run = subprocess.run([sys.executable, str(demo)], env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    written = list(tmp_path.iterdir())
    assert written, "the demo wrote no result file"
    assert all(f.stat().st_size > 0 for f in written)
