"""The command line's failure contract (issue 10): exit status 0 done, 1 failed with the
reason, 2 bad input naming the option or file, 130 interrupted with what was kept; never a
traceback, never a false success, no rows lost on a restart.

One table of cases (in-process ``cli.main``, on small meshes), then the cases that need
several runs: an interrupted transient continued from its checkpoint reproduces an
uninterrupted run's CSV byte for byte; an interrupted branch announces a resume file only when
there is one; a JIT cache left locked by a killed compile does not break later runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_interrupted

from granflow_fem.app import main as cli
from granflow_fem.io.xdmf import read_profile_series

FAST = ["--cells", "40"]

# (argv, exit status, words in the last stderr line); {tmp} is the test's directory with the
# files of `files` below
CASES = [
    # item 3: failures that were reported as success
    (["transient", "--holdup", "5.6107", "--perturb", "100", "--t-final", "10", *FAST],
     1, "before --t-final 10: step size below"),
    (["transient", "--holdup", "5", "--perturb", "nan", "--t-final", "1"], 2, "perturb = nan"),
    (["transient", "--holdup", "5", "--feed", "nan", "--t-final", "1"], 2, "feed = nan"),
    (["transient", "--holdup", "5", "--feed", "inf", "--t-final", "1"], 2, "feed = inf"),
    (["transient", "--holdup", "5", "--feed", "1e300", "--t-final", "1"], 2, "feed = 1e+300"),
    (["transient", "--holdup", "1e300", "--t-final", "1"], 2, "holdup = 1e+300 is above"),
    (["transient", "--from", "{tmp}/backwards.npz", "--t-final", "1", *FAST], 2,
     "negative next step"),
    (["transient", "--from", "{tmp}/nan_state.npz", "--t-final", "1", *FAST], 2, "non-finite"),
    (["transient", "--from", "{tmp}/nan.csv", "--holdup", "5", "--t-final", "1", *FAST], 2,
     "nan.csv: holds non-finite values"),
    # item 6: output paths, broken input files, degenerate options
    (["branch", "--out", "{tmp}", *FAST], 2, "is a directory"),
    (["branch", "--out", "{tmp}/plain.txt/b.csv", *FAST], 2, "cannot create the directory"),
    (["transient", "--holdup", "5", "--t-final", "1", "--csv", "{tmp}"], 2, "--csv"),
    (["transient", "--holdup", "5", "--t-final", "1", "--xdmf", "{tmp}"], 2, "--xdmf"),
    (["transient", "--holdup", "5", "--t-final", "1", "--checkpoint", "{tmp}"], 2,
     "--checkpoint"),
    (["transient", "--from", "{tmp}/missing.npz", "--t-final", "1"], 2,
     "missing.npz: no such file"),
    (["transient", "--from", "{tmp}/truncated.npz", "--t-final", "1"], 2,
     "truncated.npz: not a readable .npz"),
    (["transient", "--from", "{tmp}/empty.npz", "--t-final", "1"], 2,
     "empty.npz: not a readable .npz"),
    (["transient", "--from", "{tmp}/keyless.npz", "--t-final", "1"], 2,
     "keyless.npz: not a granflow checkpoint"),
    (["branch", "--resume", "--out", "{tmp}/nothing.csv", *FAST], 2,
     "no checkpoint {tmp}/nothing.csv.state.npz"),
    (["branch", "--resume", "--out", "{tmp}/torn.csv", *FAST], 2, "torn.csv.state.npz: not a"),
    (["haff", "--specularity", "0"], 2, "specularity = 0"),
    (["transient", "--holdup", "5", "--t-final", "1", "--checkpoint", "{tmp}/c.npz",
      "--checkpoint-every", "0"], 2, "checkpoint-every = 0"),
    (["transient", "--holdup", "5", "--t-final", "1", "--scheme", "ts-bdf", "--dt", "1e-300"],
     2, "dt = 1e-300 is below"),
    (["steady", "--depth", "5", "--cells", "1000000000"], 2, "cells = 1000000000 is above"),
    (["steady", "--depth", "1e300"], 2, "depth = 1e+300 is above"),
    # item 7: our messages, naming the file
    (["transient", "--from", "{tmp}/garbage.npz", "--t-final", "1"], 2, "garbage.npz"),
    (["transient", "--from", "{tmp}/binary.csv", "--holdup", "5", "--t-final", "1"], 2,
     "binary.csv: not a text CSV file"),
    (["transient", "--from", "{tmp}/short.csv", "--holdup", "5", "--t-final", "1"], 2,
     "short.csv: needs a header row and at least two data rows"),
    (["transient", "--from", "{tmp}/ragged.csv", "--holdup", "5", "--t-final", "1"], 2,
     "ragged.csv: line 3 has 3 values"),
    (["locked", "--depth", "1e300"], 2, "depth = 1e+300 is above"),
    (["transient", "--from", "{tmp}/ck40.npz", "--t-final", "1", *FAST, "--normal-inertia"],
     2, "this run has"),
    # item 8: accepted without a word
    (["steady", "--depth", "9.89", "--near-mdot", "nan"], 2, "near-mdot = nan"),
    (["steady", "--depth", "9.89", "--near-mdot", "inf"], 2, "near-mdot = inf"),
    (["transient", "--holdup", "5", "--feed", "-1", "--t-final", "1"], 2, "feed = -1"),
    (["transient", "--holdup", "5", "--t-final", "1", "--checkpoint", "{tmp}/c.npz",
      "--checkpoint-every", "-1"], 2, "checkpoint-every = -1"),
    (["transient", "--holdup", "5", "--t-final", "1", "--dt", "2", "--dt-max", "1"], 2,
     "dt = 2 is above dt-max = 1"),
    (["transient", "--from", "{tmp}/ck40.npz", "--holdup", "3", "--t-final", "1", *FAST], 2,
     "--holdup: a checkpoint"),
    (["transient", "--holdup", "5", "--t-final", "1", "--relax", "3"], 2, "give --feed too"),
    (["branch", "--relax", "3", *FAST], 2, "give --stability too"),
    (["steady", "--theory", "collisional", "--pf", "1", "--depth", "5"], 2,
     "--pf 1 contradicts --theory collisional"),
    (["stability", "--depth", "9.89", "--relax", "inf"], 2, "relax = inf"),
    (["haff", "--theta", "15.5"], 1, "theta0 = 15.49"),
    # a physical outcome (no locked flow at 26 deg) is no result, as Haff's: exit 1, not 2
    (["locked", "--theta", "26", "--depth", "9.89"], 1, "no locked flow: tan(theta)"),
    (["transient", "--holdup", "5", "--t-final", "1", "--perturb", "0.1", "--seed", "-1"], 2,
     "seed = -1"),
    # solver options at the ends of their range: refused, not a changed answer
    (["transient", "--holdup", "5", "--until-steady", "--steady-tol", "1"], 2,
     "steady-tol = 1 is above"),
    (["transient", "--holdup", "5", "--t-final", "1", "--rtol", "1"], 2, "rtol = 1.0 must be"),
    (["transient", "--holdup", "5", "--t-final", "1", "--rtol", "1e-300"], 2,
     "rtol = 1e-300 must be"),
    (["transient", "--holdup", "5", "--near-mdot", "3", "--t-final", "1"], 2,
     "--near-mdot picks the state of --from steady"),
    (["transient", "--holdup", "5", "--t-final", "1", "--csv", "{tmp}/x.csv", "--checkpoint",
      "{tmp}/x.csv"], 2, "different files"),
    # incomplete: a branch stopped by --max-points before --to is not done (exit 3, where)
    (["branch", "--from", "3", "--to", "3.5", "--cells", "20", "--max-points", "2", "--out",
      "{tmp}/mp.csv"], 3, "stopped after 2 points (--max-points) at depth = 3.0"),
    # done: a valid run still exits 0 (no false failure)
    (["transient", "--holdup", "5", "--t-final", "0.05", *FAST], 0, None),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """The input files the table names: broken checkpoints and profile tables."""
    tmp = tmp_path_factory.mktemp("inputs")
    assert _run(["transient", "--holdup", "5", "--t-final", "0.01", *FAST, "--checkpoint",
                 str(tmp / "ck40.npz")])[0] == 0
    with np.load(tmp / "ck40.npz") as data:
        ck = dict(data)
    np.savez(tmp / "backwards.npz", **dict(ck, dt_next=-1.0))
    states = ck["states"].copy()
    states[-1, 3] = np.nan
    np.savez(tmp / "nan_state.npz", **dict(ck, states=states))
    raw = (tmp / "ck40.npz").read_bytes()
    (tmp / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    (tmp / "empty.npz").write_bytes(b"")
    np.savez(tmp / "keyless.npz", a=np.arange(3))
    (tmp / "garbage.npz").write_bytes(b"\x80\x04garbage" * 10)
    (tmp / "torn.csv.state.npz").write_bytes(raw[:100])
    (tmp / "plain.txt").write_text("a file, not a directory\n")
    (tmp / "binary.csv").write_bytes(bytes(range(256)) * 4)
    (tmp / "short.csv").write_text("xi,nu,u,T\n0,0.3,0,1\n")
    (tmp / "ragged.csv").write_text("xi,nu,u,T\n0,0.3,0,1\n1,0.3,0\n")
    (tmp / "nan.csv").write_text("xi,nu,u,T\n0,0.3,0,1\n1,nan,1,1\n")
    return tmp


@pytest.mark.parametrize("argv, status, words", CASES,
                         ids=[" ".join(a)[:80] for a, _, _ in CASES])
def test_cli_case(capsys, files, argv, status, words) -> None:
    argv = [a.replace("{tmp}", str(files)) for a in argv]
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code == status, err
    assert "Traceback" not in err and "Warning" not in err, err
    if words is None:
        assert err == ""
        return
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"granflow {argv[0]}: "), err
    assert words.replace("{tmp}", str(files)) in last, err
    if status == 2:
        assert out == "" and last.startswith(f"granflow {argv[0]}: error: ")


def test_failure_json_has_the_reason(capsys) -> None:
    """--json on a failed run: one JSON document on stdout with the reason (exit 1)."""
    code = cli.main(["haff", "--theta", "15.5", "--json"])
    out, err = capsys.readouterr()
    data = json.loads(out)
    assert code == 1 and "theta0 = 15.49" in data["reason"] and data["depth"] is None


def _run(argv: list[str], interrupt: str = "", at: int = 0) -> tuple[int, str]:
    """(exit status, stderr) of ``cli.main(argv)`` in a new process; ``interrupt`` is
    "Class.method" of granflow_fem.io that raises KeyboardInterrupt on its ``at``-th call."""
    run = run_interrupted(argv, interrupt, at, timeout=300)
    return run.returncode, run.stderr


def test_interrupted_transient_continues_bit_for_bit(tmp_path) -> None:
    """Ctrl-C at step 25: exit 130 naming what was kept; --from its checkpoint with the same
    --csv appends the rest, and the CSV equals an uninterrupted run's byte for byte (the
    checkpoint has the next step size of the run); the --xdmf series is continued, its
    per-step depth and mdot* those of the CSV."""
    common = ["transient", "--holdup", "5", "--t-final", "40", *FAST]
    whole, part, ck = tmp_path / "whole.csv", tmp_path / "part.csv", tmp_path / "ck.npz"
    xdmf = tmp_path / "part.xdmf"
    assert _run(common + ["--csv", str(whole)])[0] == 0
    code, err = _run(common + ["--csv", str(part), "--checkpoint", str(ck),
                               "--checkpoint-every", "10", "--xdmf", str(xdmf), "--every", "4"],
                     "Progress.update", 25)
    assert code == 130 and "interrupted at t~ = " in err and "after 25 steps" in err
    assert f"kept {part}, {xdmf}, {ck}" in err and "Traceback" not in err
    assert len(part.read_text().splitlines()) == 1 + 25
    code, err = _run(["transient", "--from", str(ck), "--t-final", "40", *FAST, "--csv",
                      str(part), "--xdmf", str(xdmf), "--every", "4"])
    assert code == 0, err
    assert part.read_bytes() == whole.read_bytes()
    rows = {float(r.split(",")[0]): r.split(",") for r in part.read_text().splitlines()[1:]}
    series = read_profile_series(xdmf)
    times = [t for t, _ in series]
    assert times[0] == 0.0 and times[-1] == 40.0 and np.all(np.diff(times) > 0)
    assert 25 / 4 + 1 < len(series) < len(rows)
    for t, data in series[1:]:
        assert data["t"] == t
        row = rows[min(rows, key=lambda k: abs(k - t))]
        assert data["depth"] == pytest.approx(float(row[2]), rel=1e-11)
        assert data["mdot"] == pytest.approx(float(row[4]), rel=1e-11)


def test_interrupted_branch_names_its_resume_file_only_when_it_exists(tmp_path) -> None:
    out = tmp_path / "b.csv"
    argv = ["branch", "--from", "3.5", "--to", "8", *FAST, "--out", str(out)]
    code, err = _run(argv, "BranchRecorder.add", 1)
    assert code == 130 and "0 points kept" in err and "--resume" not in err
    assert "Traceback" not in err and not Path(str(out) + ".state.npz").exists()
    code, err = _run(argv, "BranchRecorder.add", 4)
    assert code == 130 and f"--resume continues from {out}.state.npz" in err
    kept = out.read_text().splitlines()
    assert _run(argv + ["--resume"])[0] == 0
    assert out.read_text().splitlines()[: len(kept)] == kept
    whole = tmp_path / "whole.csv"
    assert _run(argv[:-1] + [str(whole)])[0] == 0
    assert out.read_text() == whole.read_text()


def _granflow(*argv: str, env: dict, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "granflow_fem", *argv], env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_jit_cache_left_locked_by_a_killed_compile(tmp_path) -> None:
    """Kill a run during its first JIT compile (empty cache): the next run still succeeds
    (compiling in a private cache while the lock is fresh), and once the lock is older than
    any compile it is removed and the shared cache is used again."""
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path))
    cache = tmp_path / "fenics"
    argv = ("steady", "--depth", "9.89", "--cells", "20", "--json")
    proc = subprocess.Popen([sys.executable, "-m", "granflow_fem", *argv], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120

    def locks() -> list[Path]:
        return [c for c in cache.glob("*.c") if not c.with_suffix(".c.cached").exists()]

    while not locks() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    stale = locks()
    assert stale, "the run was not killed during a compile"

    run = _granflow(*argv, env=env)
    assert run.returncode == 0, run.stderr
    assert "compiling in a private cache" in run.stderr and "Traceback" not in run.stderr
    assert json.loads(run.stdout)["converged"] is True
    assert locks() == stale                          # a fresh lock is left alone

    old = time.time() - 2 * cli.JIT_STALE_S
    for lock in stale:
        os.utime(lock, (old, old))
    run = _granflow(*argv, env=env)
    assert run.returncode == 0 and run.stderr == "", run.stderr
    assert locks() == []


def test_sigterm_and_broken_pipe(tmp_path) -> None:
    """kill (SIGTERM) during a transient: exit 130 with the kept files and no traceback;
    stdout closed by its reader: a quiet exit."""
    env = dict(os.environ)
    table = tmp_path / "run.csv"
    proc = subprocess.Popen([sys.executable, "-m", "granflow_fem", "transient", "--holdup",
                             "5", "--t-final", "1e4", *FAST, "--csv", str(table)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not table.exists() or
                                           len(table.read_text().splitlines()) < 5):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "PETSC ERROR" not in err and f"kept {table}" in err
    rows = table.read_text().splitlines()
    assert len(rows) >= 5 and all(len(r.split(",")) == 11 for r in rows)

    shell = (f"{sys.executable} -m granflow_fem steady --depth 9.89 {' '.join(FAST)} "
             "--json --profiles | true")
    run = subprocess.run(["bash", "-c", shell + "; echo \" ${PIPESTATUS[0]}\""], env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.stderr == "" and run.stdout.split()[-1] in ("0", "141"), run


def test_a_branch_interrupted_while_writing_a_row_resumes_from_the_rows_on_disk(tmp_path
                                                                                ) -> None:
    """Ctrl-C while the 5th row is written: the point is not counted, so the checkpoint holds
    the 4 points of the CSV (it said 5, and --resume refused: "has 4 rows, its checkpoint
    5"); --resume then gives the uninterrupted branch's CSV."""
    out, whole = tmp_path / "b.csv", tmp_path / "whole.csv"
    argv = ["branch", "--from", "3.5", "--to", "8", *FAST, "--out", str(out)]
    code, err = _run(argv, "CsvSeries.write", 5)
    assert code == 130 and "4 points kept" in err and "Traceback" not in err, err
    assert len(out.read_text().splitlines()) == 1 + 4
    assert _run(argv + ["--resume"])[0] == 0
    assert _run(argv[:-1] + [str(whole)])[0] == 0
    assert out.read_text() == whole.read_text()
