"""Red team of the ``granflow`` command line (issue 10): a few hundred generated cases over
every subcommand, judged by the failure contract of docs/cli.md.

Cases
    values   every numeric option of every subcommand, one at a time, set to a bad or extreme
             value (nan, inf, -1, 0, 1e-300, 1e300, a word) on top of a valid small run;
    files    missing, empty, truncated, foreign and key-less inputs (--from, --resume), output
             paths that are directories, under a file or in /proc;
    kills    SIGINT, SIGTERM or SIGKILL at a random time during branch, transient and their
             restarts (--resume, --from the checkpoint), repeated until the run completes; the
             final CSV is compared with an uninterrupted run's, and steady/stability runs are
             interrupted too;
    jit      a run killed during its first JIT compile (empty cache), then run again;
    outputs  (subprocesses; alone with ``--groups outputs`` or a comma-separated list of)
             collisions  two outputs of one run that are one file, named or a companion of a
                         format (.xdmf -> .h5), or an output that is the --from file;
             refused     a refused run with an existing --csv: no file changed or made;
             concurrency a second run on the output of a running one: one line, exit 2;
             enospc      a full disk (a 1 MiB tmpfs; skipped where mount fails): one line
                         naming the file, exit 1, no torn or empty output;
             cache       an unwritable HOME or XDG_CACHE_HOME: the run works, one line says
                         where it compiles;
             paths       names too long, folders for files and files for folders, parents
                         that cannot be made: exit 2 naming the option; a missing folder made;
             signals     SIGINT/SIGTERM sent from inside a PETSc solve's Python callback (a
                         SNES Jacobian or residual of steady, transient with BDF2 and PETSc's
                         TS, branch, atlas): 130 without a further Newton iteration; random
                         kills of a transient with every output and of 1500- and 6000-cell
                         steady solves, branches and atlases: 130 within INTERRUPT_S; a branch
                         stopped by --max-points: exit 3 saying where.
    answers  (issue 20, items 7-14) solver options at the ends of their range (--nev up to and
             beyond its limit) and selectors at extreme magnitudes (--near-mdot +-1e300, 1e17)
             keep the answer or are refused naming the option; sweep values that differ in
             late digits stay distinct tasks; each "arrests"/"accelerates" follows from the
             final state's numbers; a checkpoint resumed under other physics or numerics is
             refused listing the differences; under mpiexec an error on one rank ends every
             rank within seconds with one message; a profile table with a byte-order mark
             reads as one without; a second Ctrl-C ends cleanly.

Judged
    traceback      "Traceback" or a PETSc error dump on stderr, or an exception out of main;
    hang           no exit within the case's time limit;
    false success  exit 0 with a non-finite or missing result, or exit 0 where the input is bad;
    lost rows      rows of the uninterrupted run missing from (or changed in) a restarted CSV;
    bad exit       exit status outside 0/1/2/130 (141 for a closed pipe), an interrupted run
                   not 130, or a failure without a one-line "granflow <cmd>: ..." reason;
    unnamed        a refused option value whose message does not name the option;
    wrong answer   an answer that depends on a solver option or selector's magnitude, a
                   diagnosis the state's numbers contradict, a resume under other physics
                   accepted, sweep tasks that collide, an MPI run that outlives its error.

The value and file cases run in-process (``cli.main``, stdout/stderr captured, an alarm for
hangs); kills and the JIT case run as subprocesses.  Writes benchmarks/REDTEAM.md.  Run:
``python benchmarks/redteam.py`` (about 5-8 minutes on one core).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from granflow_fem.app import main as cli
from granflow_fem.core.parameters import option_specs

HERE = Path(__file__).parent
SIGNALLED = HERE.parent / "tests" / "signalled.py"     # a signal from inside a PETSc solve
SEED = 20261215
CELLS = ["--cells", "20"]
BAD = ["nan", "inf", "-1", "0", "1e-300", "1e300", "abc"]
CASE_TIME = 90          # s before an in-process case is called a hang
EXIT_OK = {0, 1, 2, 3}
START_UP = 0.2          # s: signals before granflow's handlers are in place (Python start-up,
                        # ~0.05 s) have their default effect; kills come later

# a valid, small run of each subcommand; one option at a time is then replaced
BASE = {
    "steady": ["--depth", "5", *CELLS],
    "stability": ["--depth", "5", *CELLS, "--nev", "2"],
    "branch": ["--from", "3", "--to", "3.5", *CELLS, "--max-points", "3"],
    "transient": ["--holdup", "2", "--t-final", "0.5", *CELLS],
    "haff": [],
    "locked": ["--depth", "9.89"],
}
# the finite result a successful run must report
RESULT_KEYS = {
    "steady": ("depth", "holdup", "mdot", "T_base"),
    "stability": ("growth_rate", "depth", "mdot"),
    "branch": ("points",),
    "transient": ("t_final", "depth", "mdot", "T_base"),
    "haff": ("depth", "theta0_deg"),
    "locked": ("mdot", "T_base", "u_slip"),
    "atlas": ("ranks", "wall_time_s"),
}
# parameter overrides tried on the finite-element subcommands (all of them on haff/locked)
FE_OVERRIDES = ("theta", "e", "phi", "nu0", "eps", "specularity")
PARAMETER_FLAGS = {s.flag for s in option_specs()}


@dataclass
class Outcome:
    category: str
    command: str
    argv: list[str]
    status: int | None = None
    problems: list[str] = field(default_factory=list)
    seconds: float = 0.0
    signals: list[tuple[str, int]] = field(default_factory=list)   # (signal, exit) of kills


class Hang(BaseException):
    """The alarm of an in-process case."""


def _alarm(signum, frame) -> None:
    _alarm.fired = True
    raise Hang


_alarm.fired = False


def judge_output(o: Outcome, out: str, err: str, bad_input: bool = False) -> None:
    """The failure contract for one finished run."""
    if "Traceback" in err or "PETSC ERROR" in err:
        o.problems.append(f"traceback: {err.strip()[-300:]!r}")
    if o.status not in EXIT_OK:
        o.problems.append(f"bad exit {o.status}")
    if o.status == 0:
        try:
            data = json.loads(out)
        except ValueError:
            o.problems.append("false success: stdout is not JSON")
            return
        bad = [k for k in RESULT_KEYS[o.command]
               if not (isinstance(data.get(k), (int, float)) and math.isfinite(data[k]))]
        if bad or (o.command == "branch" and not data.get("points")):
            o.problems.append(f"false success: non-finite {bad or 'points'}")
        if bad_input:
            o.problems.append("false success: bad input accepted")
    elif o.status in (1, 2, 3):
        lines = err.strip().splitlines()
        if not lines or not lines[-1].startswith(f"granflow {o.command}"):
            o.problems.append("failure without a reason")
        elif o.status == 2 and o.category == "values" and o.argv[-1].startswith("--"):
            option = o.argv[-1].split("=")[0][2:]
            if not any(name in lines[-1] for name in (option, option.replace("-", "_"))):
                o.problems.append(f"unnamed: the refusal does not name --{option}")
    if "Warning" in err:
        o.problems.append("warning on stderr")


def run_inprocess(o: Outcome, bad_input: bool = False) -> Outcome:
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    previous = signal.signal(signal.SIGALRM, _alarm)
    _alarm.fired = False
    signal.alarm(CASE_TIME)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            o.status = cli.main([o.command, *o.argv, "--json"])
    except SystemExit as exit_:                  # argparse
        o.status = exit_.code
    except BaseException as exc:                 # noqa: BLE001 - anything out of main
        if _alarm.fired:
            o.problems.append("hang")
        else:
            o.problems.append(f"traceback: {type(exc).__name__}: {str(exc)[:120]}")
        o.status = None
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    o.seconds = time.perf_counter() - t0
    if o.status is not None:
        judge_output(o, out.getvalue(), err.getvalue(), bad_input)
    return o


# --- generated cases -------------------------------------------------------------------------
def numeric_options(command: str) -> list[str]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [a.option_strings[0] for a in sub.choices[command]._actions
            if a.type in (int, float) and a.option_strings]


def with_option(base: list[str], option: str, value: str) -> list[str]:
    argv, i = list(base), 0
    while i < len(argv):                      # drop the base's own value of the option
        if argv[i] == option:
            del argv[i:i + 2]
        else:
            i += 1
    return argv + [f"{option}={value}"]


def value_cases() -> list[Outcome]:
    cases = []
    for command, base in BASE.items():
        for option in numeric_options(command):
            override = option in PARAMETER_FLAGS
            if override and command not in ("haff", "locked") and option[2:] not in FE_OVERRIDES:
                continue
            for value in BAD:
                # what the option needs beside it (the option stays last); a branch writes
                # into the temporary folder, not the working one
                extra = ["--out", "{tmp}/branch.csv"] if command == "branch" else []
                if command == "transient" and option in ("--checkpoint-every", "--every"):
                    extra = ["--checkpoint", "{tmp}/ck.npz"]
                if command in ("transient",) and option == "--relax":
                    extra = ["--feed", "1"]
                if command == "branch" and option in ("--depth", "--holdup"):
                    extra += ["--parameter", "theta", "--from", "15", "--to", "15.2"]
                if command == "branch" and option == "--relax":
                    extra += ["--stability"]
                cases.append(Outcome("values", command, with_option(base + extra, option, value)))
    return cases


def file_cases(tmp: Path) -> list[Outcome]:
    """Broken input files and unwritable outputs; every one is bad input."""
    ck = tmp / "good.npz"
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["transient", "--holdup", "2", "--t-final", "0.01", *CELLS,
                         "--checkpoint", str(ck)]) == 0
    raw = ck.read_bytes()
    with np.load(ck) as data:
        good = dict(data)
    broken = {
        "missing.npz": None, "empty.npz": b"", "half.npz": raw[: len(raw) // 2],
        "tail.npz": raw[: len(raw) - 10], "text.npz": b"not a zip\n" * 5,
        "pickle.npz": b"\x80\x04\x95" + os.urandom(64),
    }
    for name, content in broken.items():
        if content is not None:
            (tmp / name).write_bytes(content)
    variants = {"keyless.npz": {"a": np.ones(2)},
                "backwards.npz": dict(good, dt_next=-1.0),
                "nan_dt.npz": dict(good, dt_next=np.nan),
                "nan_state.npz": dict(good, states=good["states"] * np.nan),
                "short_state.npz": dict(good, states=good["states"][:, :-3]),
                "times.npz": dict(good, times=good["times"][::-1] * 0),
                "nan_H.npz": dict(good, H=np.nan)}
    for name, arrays in variants.items():
        np.savez(tmp / name, **arrays)
    tables = {"binary.csv": os.urandom(500), "empty.csv": b"",
              "header.csv": b"xi,nu,u,T\n", "short.csv": b"xi,nu,u,T\n0,0.3,0,1\n",
              "ragged.csv": b"xi,nu,u,T\n0,0.3,0,1\n1,0.3\n",
              "words.csv": b"xi,nu,u,T\n0,0.3,0,1\n1,a,b,c\n",
              "nan.csv": b"xi,nu,u,T\n0,0.3,0,1\n1,nan,0,1\n",
              "columns.csv": b"a,b\n0,1\n1,2\n",
              "range.csv": b"xi,nu,u,T\n0,0.9,0,1\n1,0.3,0,-1\n",
              "order.csv": b"xi,nu,u,T\n1,0.3,0,1\n0,0.3,0,1\n"}
    for name, content in tables.items():
        (tmp / name).write_bytes(content)
    (tmp / "plain").write_text("a file\n")
    (tmp / "adir").mkdir(exist_ok=True)
    for name in ("torn", "keyless"):
        (tmp / f"{name}.csv.state.npz").write_bytes(raw[:200] if name == "torn" else b"")
    cases = []
    t = ["transient", "--t-final", "0.5", *CELLS]
    for name in [*broken, *variants]:
        cases.append(Outcome("files", "transient", t[1:] + ["--from", str(tmp / name)]))
    cases.append(Outcome("files", "transient", t[1:] + ["--from", str(tmp / "good.npz"),
                                                        "--normal-inertia"]))
    cases.append(Outcome("files", "transient", t[1:] + ["--from", str(tmp / "good.npz"),
                                                        "--cells", "30"]))
    for name in tables:
        cases.append(Outcome("files", "transient", t[1:] + ["--holdup", "2", "--from",
                                                            str(tmp / name)]))
    for name in ("missing", "torn", "keyless"):
        cases.append(Outcome("files", "branch", BASE["branch"] + ["--resume", "--out",
                                                                  str(tmp / f"{name}.csv")]))
    for option in ("--csv", "--xdmf", "--checkpoint"):
        for path in (tmp / "adir", tmp / "plain" / "x", Path("/proc/granflow/x"), tmp):
            cases.append(Outcome("files", "transient", BASE["transient"] + [option, str(path)]))
    for path in (tmp / "adir", tmp / "plain" / "x.csv", Path("/proc/granflow/x.csv")):
        cases.append(Outcome("files", "branch", BASE["branch"] + ["--out", str(path)]))
    return cases


# --- kills -----------------------------------------------------------------------------------
GRANFLOW = [str(Path(sys.executable).parent / "granflow")]   # the installed command


def granflow(argv: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen([*GRANFLOW, *argv],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def kill_sequence(rng: random.Random, kind: str, tmp: Path, index: int,
                  reference: Path) -> Outcome:
    """Run, kill at a random time, restart (killing again at random) until done; compare the
    CSV with the uninterrupted run's."""
    stem = kind.replace(" --", "_")
    table = tmp / f"{stem}{index}.csv"
    ck = tmp / f"{stem}{index}.npz"
    fresh = KILL_RUNS[kind](table, ck)
    o = Outcome("kills", kind, fresh[1:])
    t0 = time.perf_counter()
    for attempt in range(8):
        if kind == "transient":
            argv = fresh if not ck.exists() else \
                ["transient", "--from", str(ck), *fresh[fresh.index("--t-final"):]]
        else:
            state = Path(str(table) + ".state.npz")
            argv = fresh + (["--resume"] if state.exists() else [])
        proc = granflow(argv)
        sig = rng.choice([signal.SIGINT, signal.SIGTERM, signal.SIGKILL]) if attempt < 4 else None
        try:
            if sig is None:
                out, err = proc.communicate(timeout=240)
            else:
                time.sleep(rng.uniform(START_UP, 4.0))
                proc.send_signal(sig)
                out, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            o.problems.append("hang")
            break
        status = proc.returncode
        if sig is not None:
            o.signals.append((sig.name, status))
        if "Traceback" in err or "PETSC ERROR" in err:
            o.problems.append(f"traceback after {sig!s}: {err.strip()[-300:]!r}")
        if status == 0:
            break
        if sig in (signal.SIGINT, signal.SIGTERM) and status not in (130, 0):
            o.problems.append(f"bad exit {status} after {sig.name}")
        if sig in (signal.SIGINT, signal.SIGTERM) and status == 130 and not (
                "kept" in err or "nothing was written" in err):
            o.problems.append("interrupted without saying what was kept")
        if sig is None:
            o.problems.append(f"bad exit {status} of the final run: {err.strip()[-200:]}")
            break
    o.status = status
    o.seconds = time.perf_counter() - t0
    if status == 0:
        want, got = reference.read_text().splitlines(), table.read_text().splitlines()
        lost = len(set(want) - set(got))
        if lost or len(got) != len(want):
            o.problems.append(f"lost rows: {lost} of {len(want)} missing, {len(got)} written")
        series = table.with_suffix(".xdmf")
        if series.exists():
            from granflow_fem.io.xdmf import read_profile_series

            times = [t for t, _ in read_profile_series(series)]
            if times != [t for t, _ in read_profile_series(reference.with_suffix(".xdmf"))]:
                o.problems.append("wrong answer: the resumed XDMF frames are at other times")
    return o


KILL_RUNS = {
    "transient": lambda table, ck: ["transient", "--holdup", "5", "--t-final", "60",
                                    "--cells", "40", "--csv", str(table), "--checkpoint",
                                    str(ck), "--checkpoint-every", "3", "--xdmf",
                                    str(table.with_suffix(".xdmf")), "--every", "4"],
    "branch": lambda table, ck: ["branch", "--from", "3.5", "--to", "8", "--cells", "40",
                                 "--out", str(table)],
    # the passes of a tolerance run: a resume must choose the uninterrupted run's meshes
    "branch --tol": lambda table, ck: ["branch", "--from", "3.5", "--to", "8", "--tol",
                                       "1e-6", "--out", str(table)],
}


def interrupt_case(rng: random.Random, argv: list[str]) -> Outcome:
    o = Outcome("kills", argv[0], argv[1:])
    proc = granflow(argv)
    sig = rng.choice([signal.SIGINT, signal.SIGTERM])
    time.sleep(rng.uniform(START_UP, 3.0))
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        o.problems.append("hang")
        return o
    o.status = proc.returncode
    o.signals.append((sig.name, o.status))
    if "Traceback" in err or "PETSC ERROR" in err:
        o.problems.append("traceback")
    if o.status not in (0, 130):
        o.problems.append(f"bad exit {o.status} after {sig.name}")
    return o


def pipe_case() -> Outcome:
    argv = ["steady", "--depth", "9.89", *CELLS, "--json", "--profiles"]
    o = Outcome("files", "steady", argv + ["| true"])
    shell = " ".join([*GRANFLOW, *argv]) + " | true; exit ${PIPESTATUS[0]}"
    run = subprocess.run(["bash", "-c", shell],
                         capture_output=True, text=True, timeout=120)
    o.status = run.returncode
    if run.stderr or run.returncode not in (0, 141):
        o.problems.append(f"closed pipe: exit {run.returncode}, stderr {run.stderr[-200:]!r}")
    return o


def jit_case(tmp: Path) -> Outcome:
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp / "jit"))
    argv = ["steady", "--depth", "9.89", *CELLS, "--json"]
    o = Outcome("jit", "steady", argv)
    proc = subprocess.Popen([*GRANFLOW, *argv], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cache, deadline = tmp / "jit" / "fenics", time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline and not any(
            not c.with_suffix(".c.cached").exists() for c in cache.glob("*.c")):
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    run = subprocess.run([*GRANFLOW, *argv], env=env,
                         capture_output=True, text=True, timeout=300)
    o.status = run.returncode
    judge_output(o, run.stdout, run.stderr)
    return o


# --- outputs (issue 20, items 1-6) -----------------------------------------------------------
# Subprocess cases over the outputs of a run: collisions of outputs and their companions,
# refused runs that must change no file, two runs on one output, a full disk (a 1 MiB tmpfs,
# where mount works), an unwritable HOME or JIT cache, and output paths the file system refuses.
OUTPUT_GROUPS = ("collisions", "refused", "concurrency", "enospc", "cache", "paths", "signals")
SHORT = ["transient", "--holdup", "2", "--t-final", "0.5", *CELLS]
LONG = ["transient", "--holdup", "5", "--t-final", "100", "--dt-max", "0.01", *CELLS]


def leftovers(folder: Path) -> list[str]:
    """Temporaries and lock files left in ``folder``."""
    return sorted(p.name for p in folder.rglob(".granflow-*.tmp")) + \
        sorted(p.name for p in folder.rglob(".*.lock"))


def output_case(category: str, argv: list[str], expect: int, folder: Path,
                env: dict | None = None, check=None, timeout: float = 300) -> Outcome:
    """Run ``granflow argv`` in ``folder``; the exit status must be ``expect``, a failure one
    line, no traceback or crash, no temporary or lock left; ``check(stderr)`` adds problems."""
    o = Outcome(category, argv[0], argv[1:])
    t0 = time.perf_counter()
    try:
        run = subprocess.run([*GRANFLOW, *argv], capture_output=True, text=True, cwd=folder,
                             timeout=timeout, env=None if env is None else dict(os.environ, **env))
    except subprocess.TimeoutExpired:
        o.problems.append("hang")
        return o
    o.seconds, o.status, err = time.perf_counter() - t0, run.returncode, run.stderr
    # the reason, without the progress line a run longer than 30 s writes off a terminal
    reason = [line for line in err.strip().splitlines() if not line.startswith(f"{argv[0]}: ")]
    if "Traceback" in err or "PETSC ERROR" in err or o.status < 0:
        o.problems.append(f"traceback or crash (exit {o.status}): {err.strip()[-300:]!r}")
    elif o.status != expect:
        o.problems.append(f"bad exit {o.status}, want {expect}: {err.strip()[-200:]!r}")
    elif o.status in (1, 2) and not (len(reason) == 1 and reason[0].startswith(
            f"granflow {argv[0]}")):
        o.problems.append(f"failure without a one-line reason: {err.strip()[-300:]!r}")
    if leftovers(folder):
        o.problems.append(f"left {leftovers(folder)}")
    if check is not None:
        o.problems += [p for p in [check(err)] if p]
    return o


def fresh(tmp: Path, name: str) -> Path:
    folder = tmp / name
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


def collision_cases(tmp: Path) -> list[Outcome]:
    """Two outputs of one run that are one file (named, or a companion of a format), or an
    output that is the --from file: exit 2 naming both, nothing created."""
    combos = [["--xdmf", "c.xdmf", "--csv", "c.h5"], ["--xdmf", "c.xdmf", "--checkpoint", "c.h5"],
              ["--xdmf", "s.xdmf", "--spacetime", "s.xdmf"], ["--xdmf", "y", "--spacetime",
                                                             "y.xdmf"],
              ["--spacetime", "m.xdmf", "--csv", "m.h5"], ["--csv", "a.csv", "--checkpoint",
                                                         "a.csv"],
              ["--csv", "d/e.csv", "--checkpoint", "d"], ["--csv", "./q.h5", "--xdmf",
                                                         "sub/../q.xdmf"],
              ["--xdmf", "v.xdmf", "--spacetime", "v.vtu", "--csv", "v.h5"]]
    cases = []
    for i, extra in enumerate(combos):
        folder = fresh(tmp, f"collide{i}")
        cases.append(output_case("collisions", SHORT + extra + ["--json"], 2, folder,
                                 check=lambda err, f=folder: "created files" if any(
                                     f.iterdir()) else None))
    folder = fresh(tmp, "collide_from")
    subprocess.run([*GRANFLOW, *SHORT, "--checkpoint", "ck.npz"], cwd=folder,
                   capture_output=True, timeout=300)
    (folder / "prof.csv").write_text("xi,nu,u,T\n0,0.3,0,1\n1,0.3,0,1\n")
    for source, output in (("ck.npz", "ck.npz"), ("./sub/../ck.npz", "ck.npz"),
                           ("prof.csv", "prof.csv")):
        cases.append(output_case("collisions", ["transient", "--from", source, "--t-final",
                                                "1", *CELLS, "--csv", output, "--json"]
                                 + ["--holdup", "2"] * source.endswith(".csv"), 2, folder))
    return cases


def refused_cases(tmp: Path) -> list[Outcome]:
    """A refused run (a bad combination, a bad output among good ones) changes no file."""
    bad = [["--spacetime", "keep.png"], ["--tol", "0.1", "--cells", "30"],
           ["--xdmf", "keep.xdmf", "--checkpoint", "keep.h5"], ["--checkpoint", "plain/ck.npz"],
           ["--relax", "5"],
           ["--xdmf", "x.xdmf", "--spacetime", "x.xdmf"]]
    cases = []
    for i, extra in enumerate(bad):
        folder = fresh(tmp, f"refused{i}")
        (folder / "keep.csv").write_text("precious\n")
        (folder / "plain").write_text("a file\n")
        before = sorted(p.name for p in folder.iterdir())

        def untouched(err, f=folder, before=before):
            if (f / "keep.csv").read_text() != "precious\n":
                return "keep.csv changed"
            if sorted(p.name for p in f.iterdir()) != before:
                return f"files made: {sorted(p.name for p in f.iterdir())}"
        cases.append(output_case("refused", SHORT + ["--csv", "keep.csv", *extra, "--json"], 2,
                                 folder, check=untouched))
    return cases


def concurrency_cases(tmp: Path) -> list[Outcome]:
    """A second run on an output another run is writing refuses at once (one line, exit 2);
    the first run's file stays whole."""
    cases = []
    for i, (first, second) in enumerate([
            (["--csv", "r.csv"], ["--csv", "r.csv"]),
            (["--xdmf", "r.xdmf"], ["--xdmf", "r.xdmf"]),
            (["--xdmf", "r.xdmf"], ["--csv", "r.h5"]),      # another run's companion
            (["--checkpoint", "ck.npz"], ["--checkpoint", "ck.npz"])]):
        folder = fresh(tmp, f"concurrent{i}")
        proc = subprocess.Popen([*GRANFLOW, *LONG, *first], cwd=folder,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while not list(folder.glob(".*.lock")) and time.monotonic() < deadline:
            time.sleep(0.1)
        o = Outcome("concurrency", "transient", SHORT[1:] + second)
        run = subprocess.run([*GRANFLOW, *SHORT, *second, "--json"], cwd=folder,
                             capture_output=True, text=True, timeout=300)
        o.status = run.returncode
        if run.returncode != 2 or "another granflow run" not in run.stderr or \
                len(run.stderr.strip().splitlines()) != 1:
            o.problems.append(f"second run: exit {run.returncode}, {run.stderr.strip()[-200:]!r}")
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=120)
        if proc.returncode != 130:
            o.problems.append(f"first run exit {proc.returncode}")
        if (folder / "r.csv").exists() and any(
                len(r.split(",")) != 11 for r in (folder / "r.csv").read_text().splitlines()):
            o.problems.append("torn CSV")
        if leftovers(folder):
            o.problems.append(f"left {leftovers(folder)}")
        cases.append(o)
    return cases


# --- answers (issue 20, items 7-14) -----------------------------------------------------------
def _json_run(o: Outcome) -> tuple[dict | None, str]:
    """Run ``o`` in-process (judged by the contract) and return its JSON and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        o.status = cli.main([o.command, *o.argv, "--json"])
    judge_output(o, out.getvalue(), err.getvalue())
    try:
        return json.loads(out.getvalue()), err.getvalue()
    except ValueError:
        return None, err.getvalue()


def extreme_cases() -> list[Outcome]:
    """--nev across its range: the verdict and growth rate of the default, or exit 2 naming
    --nev; --near-mdot at extreme magnitudes: the state nearest it."""
    cases = []
    base = ["--depth", "9.89", "--cells", "50"]
    default, _ = _json_run(Outcome("answers", "stability", base))
    for nev in ("1", "25", "50", "51", "400", "1000000"):
        o = Outcome("answers", "stability", base + ["--nev", nev])
        data, err = _json_run(o)
        if o.status == 0 and (data["stable"] != default["stable"] or abs(
                data["growth_rate"] - default["growth_rate"]) > 1e-9):
            o.problems.append(f"wrong answer: growth rate {data['growth_rate']:.3g} with "
                              f"--nev {nev}, {default['growth_rate']:.6g} by default")
        if o.status == 2 and "--nev" not in err:
            o.problems.append("unnamed: the refusal does not name --nev")
        cases.append(o)
    for target in ("-1e300", "1e300", "1e17", "-1e17", "0"):
        o = Outcome("answers", "steady", ["--holdup", "3.3", "--near-mdot", target,
                                          "--cells", "100"])
        data, _ = _json_run(o)
        if o.status == 0:
            found = [c["mdot"] for c in data["solutions_found"]]
            want = min(found, key=lambda m: abs(m - float(target))) \
                if abs(float(target)) < 1e10 else (max(found) if target[0] != "-" else
                                                   min(found))
            if data["mdot"] != want:
                o.problems.append(f"wrong answer: --near-mdot {target} gave mdot* "
                                  f"{data['mdot']:.6g}, not the nearest {want:.6g}")
        cases.append(o)
    return cases


def mount_tmpfs(folder: Path, options: str) -> str | None:
    """Mount a tmpfs on ``folder``; None, or why not."""
    folder.mkdir(parents=True, exist_ok=True)
    run = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)],
                         capture_output=True, text=True)
    return None if run.returncode == 0 else (run.stderr.strip() or "mount failed")


def enospc_cases(tmp: Path) -> list[Outcome]:
    """A full disk (a 1 MiB tmpfs): one line naming the file, exit 1, no partial output."""
    full = tmp / "full"
    why = mount_tmpfs(full, "size=1m")
    if why:
        print(f"enospc cases skipped: cannot mount a tmpfs ({why})", file=sys.stderr)
        return []
    runs = [LONG + ["--csv", "r.csv"], LONG + ["--xdmf", "r.xdmf", "--every", "1"],
            LONG + ["--spacetime", "r.vtu", "--every", "1"],
            LONG + ["--spacetime", "r.xdmf", "--every", "1"],
            ["transient", "--holdup", "5", "--t-final", "0.05", "--cells", "2000",
             "--checkpoint", "ck.npz", "--checkpoint-every", "1"],
            ["branch", "--from", "3", "--to", "30", *CELLS, "--out", "b.csv"],
            ["atlas", "--from", "14", "--to", "16", *CELLS, "--seeds", "2", "--out", "atlas"]]
    cases = []
    try:
        for argv in runs:
            for p in full.iterdir():
                shutil.rmtree(p) if p.is_dir() else p.unlink()
            filler = 1_030_000 if argv[0] in ("branch", "atlas") else 700_000 \
                if "--checkpoint" in argv else 0
            if filler:
                with contextlib.suppress(OSError), open(full / "filler", "wb") as f:
                    f.write(bytes(filler))

            def whole(err, argv=argv):
                if "No space left on device" not in err:
                    return "no 'No space left on device' in the message"
                for p in full.rglob("*"):
                    if p.suffix == ".csv" and any(len(r.split(",")) != len(
                            p.read_text().splitlines()[0].split(","))
                            for r in p.read_text().splitlines()):
                        return f"torn {p.name}"
                    if p.suffix in (".vtu", ".png", ".json") and p.stat().st_size == 0:
                        return f"empty {p.name}"
            cases.append(output_case("enospc", argv, 1, full, check=whole))
    finally:
        subprocess.run(["umount", str(full)], capture_output=True)
    return cases


def cache_cases(tmp: Path) -> list[Outcome]:
    """An unwritable HOME or XDG cache: the run works, one line on stderr says where it
    compiles instead."""
    folder = fresh(tmp, "cache")
    (folder / "plain").write_text("a file\n")
    envs = [{"XDG_CACHE_HOME": str(folder / "plain")}, {"HOME": "/proc/granflow-home"},
            {"HOME": "/proc/granflow-home", "XDG_CACHE_HOME": ""},
            {"XDG_CACHE_HOME": "/proc/granflow-cache"}]
    readonly = tmp / "readonly"
    if mount_tmpfs(readonly, "ro,size=64k") is None:
        envs += [{"HOME": str(readonly)}, {"XDG_CACHE_HOME": str(readonly / "cache")}]
    else:
        print("read-only tmpfs cache cases skipped: cannot mount", file=sys.stderr)

    def one_line(err):
        lines = err.strip().splitlines()
        if len(lines) != 1 or "compiling in" not in lines[0]:
            return f"want one line saying where it compiles: {err.strip()[-200:]!r}"
    cases = []
    try:
        for env in envs:
            for argv in (["steady", "--depth", "5", *CELLS, "--json"],
                         SHORT + ["--csv", "r.csv", "--json"]):
                o = output_case("cache", argv, 0, folder, env=env, check=one_line)
                o.argv = [f"{k}={v}" for k, v in env.items()] + o.argv
                cases.append(o)
        if (folder / "fenics").exists():
            cases[-1].problems.append("compiled into ./fenics")
    finally:
        subprocess.run(["umount", str(readonly)], capture_output=True)
    return cases


def path_cases(tmp: Path) -> list[Outcome]:
    """Output paths the file system refuses or that are the wrong kind: exit 2 naming the
    option, no file made; a missing folder is made (the one rule of docs/cli.md)."""
    folder = fresh(tmp, "paths")
    (folder / "plain").write_text("a file\n")
    (folder / "adir").mkdir()
    (folder / "b.csv.state.npz").mkdir()             # where branch --out b.csv checkpoints
    long, deep = "a" * 252 + ".csv", "b" * 300 + "/x.csv"
    branch = ["branch", "--from", "3", "--to", "3.5", *CELLS, "--max-points", "2"]
    atlas = ["atlas", "--from", "14", "--to", "15", *CELLS, "--seeds", "2"]
    bad = [SHORT + ["--csv", long], SHORT + ["--xdmf", "a" * 254],
           SHORT + ["--checkpoint", deep], SHORT + ["--spacetime", "c" * 252 + ".vtu"],
           SHORT + ["--csv", "adir"], SHORT + ["--xdmf", "adir"], SHORT + ["--csv", "plain/x.csv"],
           SHORT + ["--checkpoint", "/proc/granflow/ck.npz"], branch + ["--out", long],
           branch + ["--out", "adir"], branch + ["--out", "b.csv"],
           branch + ["--out", "plain/b.csv"], atlas + ["--out", "plain"],
           atlas + ["--out", "b" * 300], atlas + ["--out", "/proc/granflow/atlas"]]
    before = sorted(p.name for p in folder.iterdir())

    def names_option(option: str):
        def check(err):
            if option not in err:
                return f"the message does not name {option}"
            if sorted(p.name for p in folder.iterdir()) != before:
                return "a refused run made files"
        return check
    cases = [output_case("paths", argv + ["--json"], 2, folder, check=names_option(argv[-2]))
             for argv in bad]
    cases.append(output_case("paths", SHORT + ["--csv", "new/sub/r.csv", "--json"], 0, folder,
                             check=lambda err: None if (folder / "new/sub/r.csv").is_file()
                             else "missing folder not made"))
    return cases


INTERRUPT_S = 2.0       # s from a SIGINT/SIGTERM to the exit (a Newton iteration, one step)
TRANSIENT_ALL = ["transient", "--holdup", "5", "--t-final", "60", "--cells", "40", "--csv",
                 "{o}.csv", "--checkpoint", "{o}.npz", "--checkpoint-every", "3", "--xdmf",
                 "{o}.xdmf", "--every", "4"]
ATLAS_SMALL = ["atlas", "--from", "14", "--to", "15", "--cells", "20", "--seeds", "2",
               "--kinds", "depth_fold", "--out", "{o}"]


def signalled_case(folder: Path, argv: list[str], method: str, k: int, sig: signal.Signals,
                   after: int) -> Outcome:
    """A signal from inside the k-th ``method`` callback: exit 130, at most ``after`` further
    calls (the solve under way), no traceback."""
    o = Outcome("signals", argv[0], argv[1:] + [f"(signal {sig.name} in {method} #{k})"])
    t0 = time.perf_counter()
    try:
        run = subprocess.run([sys.executable, str(SIGNALLED), method, str(k), str(int(sig)),
                              *argv], capture_output=True, text=True, cwd=folder, timeout=300)
    except subprocess.TimeoutExpired:
        o.problems.append("hang")
        return o
    o.seconds, o.status, err = time.perf_counter() - t0, run.returncode, run.stderr
    o.signals.append((sig.name, o.status))
    calls = int(err.rsplit("calls after the signal: ", 1)[-1].split()[0]) \
        if "calls after the signal: " in err else None
    if "Traceback" in err or "PETSC ERROR" in err or o.status < 0:
        o.problems.append(f"traceback or crash (exit {o.status}): {err.strip()[-300:]!r}")
    elif o.status != 130:
        o.problems.append(f"bad exit {o.status} after {sig.name}: {err.strip()[-200:]!r}")
    elif calls is None or calls > after:
        o.problems.append(f"the run went on: {calls} calls of {method} after the signal")
    elif not any(w in err for w in ("kept", "nothing was written", "so far are in")):
        o.problems.append("interrupted without saying what was kept")
    return o


def random_interrupt(rng: random.Random, folder: Path, argv: list[str], lo: float,
                     hi: float) -> Outcome:
    """SIGINT or SIGTERM at U(lo, hi) s after the start: 0 (it had finished) or 130 within
    INTERRUPT_S, no traceback or crash."""
    stem = f"r{rng.randrange(10 ** 9)}"
    argv = [a.replace("{o}", stem) for a in argv]
    o = Outcome("signals", argv[0], argv[1:])
    sig = rng.choice([signal.SIGINT, signal.SIGTERM])
    t0 = time.perf_counter()
    proc = subprocess.Popen([*GRANFLOW, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=folder)
    time.sleep(rng.uniform(lo, hi))
    proc.send_signal(sig)
    sent = time.perf_counter()
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        o.problems.append("hang")
        return o
    latency = time.perf_counter() - sent
    o.seconds, o.status = time.perf_counter() - t0, proc.returncode
    o.signals.append((sig.name, o.status))
    if "Traceback" in err or "PETSC ERROR" in err or "Exception ignored" in err \
            or o.status < 0:
        o.problems.append(f"traceback or crash (exit {o.status}) after {sig.name}: "
                          f"{err.strip()[-300:]!r}")
    elif o.status not in (0, 130):
        o.problems.append(f"bad exit {o.status} after {sig.name}: {err.strip()[-200:]!r}")
    elif o.status == 130 and latency > INTERRUPT_S:
        o.problems.append(f"slow interrupt: {latency:.1f} s from {sig.name} to the exit")
    return o


def signal_cases(tmp: Path) -> list[Outcome]:
    """Signals inside PETSc's callbacks, random kills and a branch stopped by --max-points."""
    folder = fresh(tmp, "signals")
    rng = random.Random(SEED + 20)
    steady = ["steady", "--depth", "9.89", "--cells", "400"]
    transient = ["transient", "--holdup", "5", "--t-final", "40", "--cells", "40", "--csv",
                 "s.csv"]
    branch = ["branch", "--from", "3.5", "--to", "8", "--cells", "40", "--out", "b.csv"]
    cases = [signalled_case(folder, steady, "_snes_J", 2, signal.SIGINT, 0),
             signalled_case(folder, steady, "_snes_F", 2, signal.SIGTERM, 2),
             signalled_case(folder, transient, "jacobian", 30, signal.SIGTERM, 1),
             signalled_case(folder, transient + ["--scheme", "ts-bdf"], "jacobian", 30,
                            signal.SIGINT, 20),
             signalled_case(folder, branch, "_snes_J", 20, signal.SIGINT, 0),
             signalled_case(folder, [a.replace("{o}", "a") for a in ATLAS_SMALL], "_snes_J", 5,
                            signal.SIGTERM, 0)]
    for argv, lo, hi, n in ((TRANSIENT_ALL, 0.8, 3.0, 12),
                            (["steady", "--depth", "9.89", "--cells", "1500"], 0.8, 3.0, 12),
                            (["steady", "--depth", "9.89", "--cells", "6000"], 1.2, 3.0, 6),
                            (branch[:-1] + ["{o}.csv"], 1.0, 5.0, 6),
                            (ATLAS_SMALL, 1.0, 6.0, 6)):
        cases += [random_interrupt(rng, folder, argv, lo, hi) for _ in range(n)]
    stopped = output_case("signals", ["branch", "--from", "3", "--to", "3.5", *CELLS,
                                      "--max-points", "2", "--out", "mp.csv"], 3, folder,
                          check=lambda err: None if "stopped after 2 points (--max-points) at "
                          "depth = " in err and len((folder / "mp.csv").read_text().splitlines())
                          == 3 else f"no line saying where it stopped, or rows lost: {err!r}")
    return cases + [stopped]


OUTPUT_CASES = {"collisions": collision_cases, "refused": refused_cases,
                "concurrency": concurrency_cases, "enospc": enospc_cases, "cache": cache_cases,
                "paths": path_cases, "signals": signal_cases}


def sweep_cases(tmp: Path) -> list[Outcome]:
    """Sweeps whose values differ only in late digits: one task file per value."""
    from granflow_fem.chute.sweep import parse_sweep, task_name

    cases = []
    for spec in ("e=0.9:0.9000000001:3", "e=0.9:0.900000000001:5", "phi=28.5:28.5000001:4",
                 "specularity=1e-300:2e-300:3", "e=0.9:0.9000000000000001:3"):
        o = Outcome("answers", "atlas", ["--sweep", spec])
        try:
            field, values = parse_sweep(spec)
            o.status = 0
            if len({task_name(field, v) for v in values}) != len(values):
                o.problems.append(f"wrong answer: --sweep {spec}: task names collide")
        except ValueError as err:
            o.status = 2
            if "--sweep" not in str(err):
                o.problems.append("unnamed: the refusal does not name --sweep")
        cases.append(o)
    out = tmp / "close_sweep"
    o = Outcome("answers", "atlas", ["--from", "14", "--to", "15", "--cells", "20", "--seeds",
                                     "2", "--kinds", "depth_fold", "--sweep",
                                     "e=0.9:0.9000000001:3", "--out", str(out)])
    data, _ = _json_run(o)
    if o.status == 0 and len(list((out / "tasks").glob("*.json"))) != 3:
        o.problems.append("wrong answer: three sweep values, fewer task files")
    cases.append(o)
    return cases


def diagnosis_cases() -> list[Outcome]:
    """A layer released from rest that locks, one that accelerates, one that runs away: what
    the message says follows from the final state in the JSON."""
    cases = []
    for theta, holdup, t_final in (("12", "3", "50"), ("10", "2", "100"), ("25", "2", "100"),
                                   ("30", "1", "3000")):
        o = Outcome("answers", "transient", ["--holdup", holdup, "--theta", theta,
                                             "--until-steady", "--t-final", t_final,
                                             "--cells", "30"])
        data, err = _json_run(o)
        if data is None:
            cases.append(o)
            continue
        locked = data["mdot"] < 1e-3 and data["T_base"] < 1e-3
        if ("arrests" in err) != (locked and not data["steady"]):
            o.problems.append(f"wrong answer: the message {err.strip()[-160:]!r} with mdot* "
                              f"{data['mdot']:.3g}, T* at the plane {data['T_base']:.3g}")
        cases.append(o)
    return cases


def physics_cases(tmp: Path) -> list[Outcome]:
    """Checkpoints resumed under other physics or numerics: refused, listing the items."""
    ck = tmp / "physics.npz"
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["transient", "--holdup", "2", "--t-final", "0.01", *CELLS,
                         "--checkpoint", str(ck)]) == 0
    cases = []
    for extra, item in ((["--theta", "16"], "theta 15.0 -> 16.0"),
                        (["--plane", "rough"], "plane 'smooth' -> 'rough'"),
                        (["--e", "0.95"], "e 0.91 -> 0.95"),
                        (["--theory", "collisional"], "p_f 1.0 -> 0.0"),
                        (["--degree", "3"], "degree 2 -> 3"),
                        (["--normal-inertia"], "model '5a' -> '5b'")):
        o = Outcome("answers", "transient", ["--from", str(ck), "--t-final", "0.02", *CELLS,
                                             *extra])
        _, err = _json_run(o)
        if o.status != 2 or item not in err:
            o.problems.append(f"wrong answer: a checkpoint resumed with {' '.join(extra)}: "
                              f"exit {o.status}, {err.strip()[-160:]!r}")
        cases.append(o)
    table = tmp / "physics_branch.csv"
    with contextlib.redirect_stdout(io.StringIO()):
        cli.main(["branch", *BASE["branch"], "--out", str(table)])
    for extra, item in ((["--theta", "15.5"], "theta 15.0 -> 15.5"),
                        (["--plane", "rough"], "plane 'smooth' -> 'rough'")):
        o = Outcome("answers", "branch", [*BASE["branch"], "--out", str(table), "--resume",
                                          *extra])
        _, err = _json_run(o)
        if o.status != 2 or item not in err:
            o.problems.append(f"wrong answer: a branch resumed with {' '.join(extra)}: "
                              f"exit {o.status}")
        cases.append(o)
    return cases


MPIEXEC = Path(sys.executable).parent / "mpiexec"
RANK_FAILURE = SIGNALLED.with_name("rank_failure.py")   # a failure on one rank


def mpi_cases(tmp: Path) -> list[Outcome]:
    """Under mpiexec -n 2: a failure injected on rank 0 or rank 1 of a sweep, a bad sweep
    and a bad single run: every rank ends within 60 s, with the error said once."""
    if not MPIEXEC.exists():
        return []
    sweep = ["atlas", "--from", "14", "--to", "15", "--cells", "20", "--seeds", "2", "--kinds",
             "depth_fold", "--sweep", "e=0.9:0.91:4"]
    runs = [([str(RANK_FAILURE), str(rank), *sweep, "--out", str(tmp / f"mpi{rank}")],
             "injected failure") for rank in (0, 1)]
    runs += [([*GRANFLOW, "atlas", "--from", "14", "--to", "15", "--sweep", "e=1:1:3"],
              "error: --sweep"), ([*GRANFLOW, "steady", "--depth", "-1"], "error: depth")]
    cases = []
    for argv, words in runs:
        command = [sys.executable, *argv] if argv[0] == str(RANK_FAILURE) else argv
        o = Outcome("answers", "mpiexec", argv[1:])
        t0 = time.perf_counter()
        try:
            run = subprocess.run([str(MPIEXEC), "-n", "2", *command], capture_output=True,
                                 text=True, timeout=120)
        except subprocess.TimeoutExpired:
            o.problems.append("hang: a rank outlived the error")
            cases.append(o)
            continue
        o.status, o.seconds = run.returncode, time.perf_counter() - t0
        if run.returncode == 0 or run.stderr.count(words) != 1 or o.seconds > 60:
            o.problems.append(f"wrong answer: exit {run.returncode} after {o.seconds:.0f} s, "
                              f"{run.stderr.count(words)} messages")
        cases.append(o)
    return cases


def message_cases(tmp: Path) -> list[Outcome]:
    """A profile table with a UTF-8 byte-order mark reads as one without; a second Ctrl-C
    right after the first ends the run with 130, no "Exception ignored", whole CSV rows."""
    rows = b"xi,nu,u,T\n0,0.5,0,0.1\n1,0.3,0,0.1\n"
    results, cases = [], []
    for name, text in (("plain.csv", rows), ("bom.csv", b"\xef\xbb\xbf" + rows)):
        (tmp / name).write_bytes(text)
        o = Outcome("answers", "transient", ["--from", str(tmp / name), "--holdup", "3",
                                             "--t-final", "0.01", *CELLS])
        data, _ = _json_run(o)
        results.append(data and {k: v for k, v in data.items() if k not in ("wall_time_s",
                                                                            "start")})
        cases.append(o)
    if results[0] != results[1]:
        cases[-1].problems.append("wrong answer: the table with a byte-order mark differs")
    for gap in (0.0, 0.02, 0.3):
        table = tmp / f"twice{gap}.csv"
        argv = ["transient", "--holdup", "5", "--t-final", "4000", "--cells", "400", "--csv",
                str(table), "--checkpoint", str(tmp / f"twice{gap}.npz"),
                "--checkpoint-every", "1"]
        o = Outcome("answers", "transient", argv[1:] + ["(SIGINT twice)"])
        proc = granflow(argv)
        deadline = time.monotonic() + 120       # signalled while it writes its rows
        while proc.poll() is None and time.monotonic() < deadline and (
                not table.exists() or len(table.read_text().splitlines()) < 5):
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        time.sleep(gap)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        o.status = proc.returncode
        lines = table.read_text().splitlines() if table.exists() else []
        if o.status != 130 or "Exception ignored" in err or "Traceback" in err or any(
                len(r.split(",")) != len(lines[0].split(",")) for r in lines):
            o.problems.append(f"wrong answer: a second Ctrl-C: exit {o.status}, "
                              f"{err.strip()[-160:]!r}")
        cases.append(o)
    return cases


def answer_cases(tmp: Path) -> list[Outcome]:
    return (extreme_cases() + sweep_cases(tmp) + diagnosis_cases() + physics_cases(tmp)
            + mpi_cases(tmp) + message_cases(tmp))


# --- report ----------------------------------------------------------------------------------
def report(outcomes: list[Outcome], seconds: float) -> str:
    kinds = ("traceback", "hang", "false success", "lost rows")

    def count(rows, kind):
        return sum(any(p.startswith(kind) for p in o.problems) for o in rows)

    def other(rows):
        return sum(any(not p.startswith(kinds) for p in o.problems) for o in rows)

    groups = sorted({(o.category, o.command) for o in outcomes})
    lines = ["# Red team of the granflow command line", "",
             "Generated by `python benchmarks/redteam.py` (seed "
             f"{SEED}); {len(outcomes)} cases in {seconds:.0f} s.  The contract is in "
             "docs/cli.md: exit 0 done, 1 failed with the reason, 2 bad input naming the "
             "option or file, 3 stopped at an option's limit saying where, 130 interrupted "
             "with what was kept.", "",
             "| category | subcommand | cases | tracebacks | hangs | false successes | "
             "lost rows | other | exit 0/1/2/3/130 |", "|---|---|---|---|---|---|---|---|---|"]
    for cat, cmd in groups:
        rows = [o for o in outcomes if (o.category, o.command) == (cat, cmd)]
        statuses = "/".join(str(sum(o.status == s for o in rows)) for s in (0, 1, 2, 3, 130))
        lines.append(f"| {cat} | {cmd} | {len(rows)} | {count(rows, 'traceback')} | "
                     f"{count(rows, 'hang')} | {count(rows, 'false success')} | "
                     f"{count(rows, 'lost rows')} | {other(rows)} | {statuses} |")
    lines.append(f"| **all** | | **{len(outcomes)}** | **{count(outcomes, 'traceback')}** | "
                 f"**{count(outcomes, 'hang')}** | **{count(outcomes, 'false success')}** | "
                 f"**{count(outcomes, 'lost rows')}** | **{other(outcomes)}** | |")
    bad = [o for o in outcomes if o.problems]
    sent = [sx for o in outcomes for sx in o.signals]
    tally = {name: [x for n, x in sent if n == name] for name in ("SIGINT", "SIGTERM", "SIGKILL")}
    lines += ["", "Kills: each sequence kills a run (SIGINT, SIGTERM or SIGKILL, at a random "
              f"time from {START_UP} s after its start) and its restarts up to four times, then "
              "lets it finish; its CSV must equal the uninterrupted run's line for line "
              "(transient: `--from` the checkpoint with the same `--csv`; branch: `--resume`). "
              f"Signals sent: {len(sent)}; " + ", ".join(
                  f"{name} {len(x)} ({sum(v == 130 for v in x)} exited 130, "
                  f"{sum(v == 0 for v in x)} had finished)" for name, x in tally.items()) +
              ".  A signal in Python's own start-up (the first ~0.05 s, before granflow_fem "
              "is imported) keeps its default effect.", ""]
    if bad:
        lines += ["## Problems", ""]
        lines += [f"- `{o.command} {' '.join(o.argv)}`: {'; '.join(o.problems)}" for o in bad]
    else:
        lines.append("No problems found.")
    slow = sorted(outcomes, key=lambda o: -o.seconds)[:5]
    lines += ["", "Slowest cases: " + "; ".join(
        f"`{' '.join(Path(a).name if '/' in a else a for a in o.argv)}` {o.seconds:.1f} s"
        for o in slow), ""]
    return "\n".join(lines)


def output_groups(groups: list[str]) -> int:
    """Run only the output case groups named (``--groups``); print their table, write no file."""
    t0 = time.perf_counter()
    outcomes: list[Outcome] = []
    with tempfile.TemporaryDirectory(prefix="granflow-redteam-") as tmpdir:
        for group in groups:
            outcomes += OUTPUT_CASES[group](Path(tmpdir))
            print(f"{group}: {sum(o.category == group for o in outcomes)} cases, "
                  f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    print(report(outcomes, time.perf_counter() - t0))
    return 0 if not any(o.problems for o in outcomes) else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--groups", help="comma-separated output groups to run alone ("
                        + ",".join(OUTPUT_GROUPS) + "; all: 'outputs'), printing their table")
    ns = parser.parse_args()
    if ns.groups:
        return output_groups(list(OUTPUT_GROUPS) if ns.groups == "outputs"
                             else ns.groups.split(","))
    rng = random.Random(SEED)
    t0 = time.perf_counter()
    outcomes: list[Outcome] = []
    with tempfile.TemporaryDirectory(prefix="granflow-redteam-") as tmpdir:
        tmp = Path(tmpdir)
        cases = value_cases()
        for o in cases:
            o.argv = [a.replace("{tmp}", str(tmp)) for a in o.argv]
        cases += file_cases(tmp)
        for i, o in enumerate(cases):
            run_inprocess(o, bad_input=o.category == "files")
            outcomes.append(o)
            print(f"\r{i + 1}/{len(cases)} in-process cases, {time.perf_counter() - t0:.0f} s",
                  end="", file=sys.stderr)
        print(file=sys.stderr)
        references = {}
        for kind, make in KILL_RUNS.items():
            ref = tmp / f"{kind.replace(' --', '_')}_ref.csv"
            run = subprocess.run([*GRANFLOW, *make(ref, tmp / f"{kind}_ref.npz")],
                                 capture_output=True, text=True, timeout=300)
            assert run.returncode == 0, run.stderr
            references[kind] = ref
        for i in range(8):
            for kind in KILL_RUNS:
                outcomes.append(kill_sequence(rng, kind, tmp, i, references[kind]))
                print(f"\rkill sequences: {len(outcomes) - len(cases)}, "
                      f"{time.perf_counter() - t0:.0f} s", end="", file=sys.stderr)
        for argv in (["steady", "--depth", "9.89", "--cells", "1500"],
                     ["stability", "--depth", "9.89", "--cells", "1500"],
                     ["steady", "--holdup", "3.3", "--near-mdot", "5.9", "--cells", "800"],
                     ["stability", "--holdup", "5", "--relax", "10", "--cells", "1500"]):
            outcomes.append(interrupt_case(rng, argv))
        outcomes.append(pipe_case())
        outcomes.append(jit_case(tmp))
        for group in OUTPUT_GROUPS:
            outcomes += OUTPUT_CASES[group](tmp)
        for o in answer_cases(tmp):
            outcomes.append(o)
            print(f"\ranswer cases: {o.command} {time.perf_counter() - t0:.0f} s", end="",
                  file=sys.stderr)
        print(file=sys.stderr)
    seconds = time.perf_counter() - t0
    text = report(outcomes, seconds)
    (HERE / "REDTEAM.md").write_text(text)
    print(text)
    return 0 if not any(o.problems for o in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
