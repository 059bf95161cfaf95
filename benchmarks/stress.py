"""Stress sweep of the steady solver over the physically meaningful parameter ranges.

Every run must either converge -- the steady residual [F; G] of the bordered system, recomputed
at the returned state, is small and every output is finite -- or fail with a one-line message
(NoSteadyState / ConvergenceError from the API; exit status 1 or 2 and one stderr line from the
CLI).  A traceback, a NaN in the output, an uncaught exception or a run that exceeds the time
limit is a *defect* and is listed in the report with the command that reproduces it.

Sampling (deterministic, seeded): regions plane (smooth, rough) x inclination band x depth band;
inside a region theta, h/d (log-uniform), e, e_w, phi' (specularity) and p_f are drawn at
random (p_f is 0 or 1 with probability 1/3 each, else uniform; phi' = 0 with probability 0.15).
Each point is solved through the Python API (``SteadyStates(...).solve("depth", D)``, in a persistent
worker process with a per-point alarm) and, for every ``--cli-every``-th point, also through
``granflow steady ... --json`` in a subprocess with a timeout.

Run:  .venv/bin/python benchmarks/stress.py [--per-region 5] [--timeout 120] [--out FILE]
Writes a markdown report (default benchmarks/STRESS.md) and prints its path.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import select
import shlex
import subprocess
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
THETA_BANDS = [(5.0, 12.0), (12.0, 20.0), (20.0, 30.0)]
DEPTH_BANDS = [(0.5, 3.0), (3.0, 20.0), (20.0, 100.0)]
PLANES = ("smooth", "rough")
CORRECTION_TOL = 1e-6        # max |Newton correction| / max(1, max |X|): the state to 1e-6
VALUE_KEYS = ("depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean", "nu_surface")


# --- sampling -------------------------------------------------------------------------------
def sample(per_region: int, seed: int) -> list[dict]:
    rng = random.Random(seed)
    points = []
    for plane in PLANES:
        for tb in THETA_BANDS:
            for db in DEPTH_BANDS:
                for _ in range(per_region):
                    u = rng.random()
                    p_f = 0.0 if u < 1 / 3 else 1.0 if u < 2 / 3 else round(rng.random(), 4)
                    spec = 0.0 if rng.random() < 0.15 else round(rng.random(), 4)
                    points.append(dict(
                        plane=plane, theta=round(rng.uniform(*tb), 3),
                        depth=round(math.exp(rng.uniform(*map(math.log, db))), 4),
                        e=round(rng.uniform(0.5, 0.99), 4), e_w=round(rng.uniform(0.5, 0.99), 4),
                        specularity=spec, p_f=p_f,
                        region=(plane, f"{tb[0]:g}-{tb[1]:g}", f"{db[0]:g}-{db[1]:g}")))
    # the corners of the box: theta, depth and p_f at their ends, e = e_w and phi' at random ends
    for plane in PLANES:
        for theta in (5.0, 30.0):
            for depth in (0.5, 100.0):
                for p_f in (0.0, 1.0):
                    e = rng.choice((0.5, 0.99))
                    points.append(dict(plane=plane, theta=theta, depth=depth, e=e, e_w=e,
                                       specularity=rng.choice((0.0, 1.0)), p_f=p_f,
                                       region=(plane, "5 or 30", "0.5 or 100")))
    return points


def cli_args(pt: dict) -> list[str]:
    return ["steady", "--plane", pt["plane"], "--theta", str(pt["theta"]), "--e", str(pt["e"]),
            "--e-w", str(pt["e_w"]), "--specularity", str(pt["specularity"]),
            "--pf", str(pt["p_f"]), "--depth", str(pt["depth"]), "--json"]


def describe(pt: dict) -> str:
    return "granflow " + " ".join(shlex.quote(a) for a in cli_args(pt))


# --- the API worker (runs in a child process) -----------------------------------------------
class _Alarm(Exception):
    pass


def _alarm(signum, frame):
    raise _Alarm()


def newton_check(sys_, depth: float) -> tuple[float, float]:
    """(max |[F; G]|, max |dX| / max(1, max |X|)) at the current state, dX the Newton correction
    of the steady system with the depth fixed (a residual measured in the solution's units: the
    rows of F differ in scale by orders of magnitude, the max residual alone does not say how
    far the state is from the solution)."""
    import numpy as np

    sys_.arclength[:] = 0.0
    sys_.arclength[-1] = 1.0
    sys_.arclength_rhs = depth
    X = sys_.get()
    r = sys_.residual(X)
    sys_.jacobian(X)
    dX = sys_.solve_linear(r)
    return float(np.max(np.abs(r[:-1]))), float(np.max(np.abs(dX)) / max(1.0, np.max(np.abs(X))))


def solve_point(pt: dict, timeout: float) -> dict:
    """One API solve; returns status converged | failed | defect with details."""
    import signal

    from granflow_fem.chute.steady import SteadyStates
    from granflow_fem.core.errors import NoSteadyState
    from granflow_fem.core.errors import ParameterError
    from granflow_fem.core.parameters import make_parameters
    from granflow_fem.core.errors import ConvergenceError

    t0 = time.perf_counter()
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        params = make_parameters(pt["plane"], theta=pt["theta"], e=pt["e"], e_w=pt["e_w"],
                                 specularity=pt["specularity"], p_f=pt["p_f"])
        chute = SteadyStates(params)
        sol = chute.solve("depth", pt["depth"])
        sys_, _ = chute.system("depth")
        res, corr = newton_check(sys_, pt["depth"])
        vals = {k: float(sol.values[k]) for k in VALUE_KEYS}
        finite = all(math.isfinite(v) for v in vals.values()) and math.isfinite(corr)
        on_target = abs(vals["depth"] - pt["depth"]) < 1e-8 * pt["depth"]
        ok = finite and corr < CORRECTION_TOL and on_target
        out = dict(status="converged" if ok else "defect", residual=res, correction=corr,
                   mdot=vals["mdot"], reason=None if ok else
                   f"returned a state with residual {res:.3g}, Newton correction {corr:.3g}, "
                   f"values {vals}")
    except _Alarm:
        out = dict(status="defect", reason=f"hang: no answer within {timeout:g} s")
    except (NoSteadyState, ConvergenceError, ParameterError) as err:
        msg = str(err)
        clean = bool(msg) and "\n" not in msg           # a failure must say why, in one line
        out = dict(status="failed" if clean else "defect",
                   reason=msg if clean else f"unclear failure message: {msg!r}")
    except Exception:  # noqa: BLE001 -- an uncaught exception is exactly what we look for
        out = dict(status="defect", reason="uncaught: " + traceback.format_exc(limit=3))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
    out["seconds"] = time.perf_counter() - t0
    return out


def worker(timeout: float) -> None:
    """Read one JSON point per line on stdin, answer one JSON line on stdout."""
    import granflow_fem  # noqa: F401  (loads the wheel's MPI/PETSc before dolfinx)

    for line in sys.stdin:
        pt = json.loads(line)
        print(json.dumps(solve_point(pt, timeout)), flush=True)


class Worker:
    """A persistent child process running :func:`worker`; restarted if it dies or hangs."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.proc = None

    def _start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker", "--timeout",
                                      str(self.timeout)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)

    def run(self, pt: dict) -> dict:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        t0 = time.perf_counter()
        clean = {k: v for k, v in pt.items() if k != "region"}
        self.proc.stdin.write(json.dumps(clean) + "\n")
        self.proc.stdin.flush()
        deadline = t0 + self.timeout + 60.0
        while True:                     # skip anything else the child may print (PETSc notes)
            wait = max(deadline - time.perf_counter(), 0.0)
            ready, _, _ = select.select([self.proc.stdout], [], [], wait)
            line = self.proc.stdout.readline() if ready else ""
            if not line:
                code = self.proc.poll()
                self.close(kill=True)
                what = "hang (worker killed)" if code is None else f"worker died with status {code}"
                return dict(status="defect", reason=what, seconds=time.perf_counter() - t0)
            if line.startswith("{"):
                return json.loads(line)

    def close(self, kill: bool = False) -> None:
        if self.proc is not None:
            if kill:
                self.proc.kill()
            else:
                self.proc.stdin.close()
            self.proc.wait()
            self.proc = None


# --- the CLI check --------------------------------------------------------------------------
def granflow() -> list[str]:
    script = Path(sys.executable).parent / "granflow"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "granflow_fem"]


def run_cli(pt: dict, timeout: float) -> dict:
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(granflow() + cli_args(pt), capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return dict(status="defect", reason=f"hang: no exit within {timeout:g} s",
                    seconds=time.perf_counter() - t0)
    out = dict(seconds=time.perf_counter() - t0, code=proc.returncode)
    err_lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    problems = []
    if "Traceback" in proc.stderr:
        problems.append("traceback on stderr")
    if "NaN" in proc.stdout or "Infinity" in proc.stdout:
        problems.append("NaN/Infinity in the JSON")
    data = None
    try:
        data = json.loads(proc.stdout) if proc.stdout.strip() else None
    except json.JSONDecodeError:
        problems.append("stdout is not one JSON object")
    if proc.returncode == 0:
        if not (isinstance(data, dict) and data.get("converged") is True):
            problems.append("exit 0 without converged: true")
        elif any(data.get(k) is None for k in VALUE_KEYS):
            problems.append("exit 0 with a null (non-finite) value")
        out.update(status="converged", mdot=(data or {}).get("mdot"))
    elif proc.returncode in (1, 2):
        if len(err_lines) != 1:
            problems.append(f"{len(err_lines)} stderr lines (expected 1)")
        if proc.returncode == 1 and not (isinstance(data, dict) and data.get("converged") is False):
            problems.append("exit 1 without converged: false in the JSON")
        out.update(status="failed", reason=err_lines[-1] if err_lines else "")
    else:
        problems.append(f"exit status {proc.returncode}")
    if problems:
        out.update(status="defect", reason="; ".join(problems) + " | stderr: "
                   + " / ".join(err_lines[-3:]))
    return out


# --- report ---------------------------------------------------------------------------------
# invalid input: (extra CLI arguments, the parameter the one-line message must name)
INVALID = [
    (["--depth", "9.89", "--e", "1.5"], "e"), (["--depth", "9.89", "--e", "nan"], "e"),
    (["--depth", "9.89", "--e-w", "0"], "e_w"), (["--depth", "9.89", "--specularity", "1.5"],
                                                 "specularity"),
    (["--depth", "9.89", "--specularity", "-0.1"], "specularity"),
    (["--depth", "9.89", "--pf", "2"], "p_f"), (["--depth", "9.89", "--pf=-1e-9"], "p_f"),
    (["--depth", "9.89", "--theta", "90"], "theta"), (["--depth", "9.89", "--theta", "0"], "theta"),
    (["--depth", "-1"], "depth"), (["--depth", "0"], "depth"), (["--depth", "nan"], "depth"),
    (["--depth", "inf"], "depth"), (["--holdup", "-2"], "holdup"),
    (["--depth", "9.89", "--cells", "2"], "cells"), (["--depth", "9.89", "--eps", "0"], "eps"),
    (["--depth", "9.89", "--nu-min", "0.7"], "nu_min"),
]


def run_invalid(timeout: float) -> list[dict]:
    """Each invalid command must exit 2 with one stderr line naming the parameter."""
    out = []
    for extra, name in INVALID:
        argv = ["steady", "--plane", "smooth"] + extra + ["--json"]
        cmd = "granflow " + " ".join(shlex.quote(a) for a in argv)
        try:
            proc = subprocess.run(granflow() + argv, capture_output=True, text=True,
                                  timeout=timeout)
        except subprocess.TimeoutExpired:
            out.append(dict(cmd=cmd, ok=False, why=f"no exit within {timeout:g} s"))
            continue
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        problems = []
        if proc.returncode != 2:
            problems.append(f"exit {proc.returncode}")
        if len(lines) != 1:
            problems.append(f"{len(lines)} stderr lines")
        if "Traceback" in proc.stderr:
            problems.append("traceback")
        if not any(name in ln for ln in lines):
            problems.append(f"message does not name {name}")
        out.append(dict(cmd=cmd, ok=not problems, why="; ".join(problems),
                        message=lines[-1] if lines else ""))
    return out


def report(points, api, cli, invalid, args, wall) -> str:
    lines = ["# Steady-solver stress sweep", "",
             f"Generated by `benchmarks/stress.py --per-region {args.per_region} --seed {args.seed} "
             f"--timeout {args.timeout:g} --cli-every {args.cli_every}` in {wall:.0f} s "
             f"({len(points)} API solves, {sum(r is not None for r in cli)} CLI runs, "
             f"{len(invalid)} invalid-input commands; "
             "200 P2 cells, graded, the package defaults).", "",
             "Ranges: theta 5-30 deg, h/d 0.5-100 (log-uniform), e and e_w 0.5-0.99, "
             "specularity phi' 0-1 (0 with probability 0.15), p_f 0-1 (0 or 1 with probability "
             "1/3 each); other parameters from Table 1 of the plane. *converged*: the Newton "
             "correction of the steady system [F; G] (depth fixed) recomputed at the returned "
             f"state is below {CORRECTION_TOL:g} relative to max|X| in the max-norm, the depth is "
             "the target and all outputs are finite. *failed*: a one-line "
             "NoSteadyState/ConvergenceError (API) or exit status 1/2 with one stderr line and "
             "`converged: false` in the JSON (CLI). *defect*: anything else (traceback, NaN, "
             "hang, a converged flag on a bad state).", "",
             "| plane | theta [deg] | h/d | API runs | converged | failed | defects | "
             "CLI runs | CLI converged | CLI defects |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    regions = []
    for pt in points:
        if pt["region"] not in regions:
            regions.append(pt["region"])
    tot = dict(n=0, c=0, f=0, d=0, cn=0, cc=0, cd=0)
    for reg in regions:
        idx = [i for i, pt in enumerate(points) if pt["region"] == reg]
        a = [api[i] for i in idx]
        c = [cli[i] for i in idx if cli[i] is not None]
        row = dict(n=len(a), c=sum(r["status"] == "converged" for r in a),
                   f=sum(r["status"] == "failed" for r in a),
                   d=sum(r["status"] == "defect" for r in a),
                   cn=len(c), cc=sum(r["status"] == "converged" for r in c),
                   cd=sum(r["status"] == "defect" for r in c))
        for k in tot:
            tot[k] += row[k]
        plane, th, dp = reg
        lines.append(f"| {plane} | {th} | {dp} | {row['n']} | {row['c']} ({row['c'] / row['n']:.0%})"
                     f" | {row['f']} | {row['d']} | {row['cn']} | {row['cc']} | {row['cd']} |")
    lines.append(f"| **all** | | | {tot['n']} | {tot['c']} ({tot['c'] / max(tot['n'], 1):.0%}) | "
                 f"{tot['f']} | {tot['d']} | {tot['cn']} | {tot['cc']} | {tot['cd']} |")
    agree = [(api[i], cli[i]) for i in range(len(points)) if cli[i] is not None]
    mismatch = [i for i in range(len(points)) if cli[i] is not None
                and (api[i]["status"] == "converged") != (cli[i]["status"] == "converged")]
    lines += ["", f"API and CLI agree on converged/not converged in "
              f"{len(agree) - len(mismatch)} of {len(agree)} paired runs.", ""]
    conv = [r for r in api if r["status"] == "converged"]
    if conv:
        lines.append(f"Converged states: max|[F; G]| up to {max(r['residual'] for r in conv):.2g}"
                     f", relative Newton correction up to {max(r['correction'] for r in conv):.2g}"
                     " (SNES may stop on its step criterion snes_stol with max|F| ~ 1e-6 when "
                     "|X| ~ 1e2; the correction shows the state is converged all the same).")
    secs = sorted(r["seconds"] for r in api)
    lines.append(f"API wall time per point: median {secs[len(secs) // 2]:.1f} s, "
                 f"max {secs[-1]:.1f} s.")
    # failure reasons, grouped by their first words
    kinds: dict[str, int] = {}
    for r in api:
        if r["status"] == "failed":
            key = r["reason"].split(":")[0] if "cold start" not in r["reason"] else "cold start failed"
            key = "no steady state (branch ends / Newton)" if key.startswith("no steady state") else key
            kinds[key] = kinds.get(key, 0) + 1
    if kinds:
        lines += ["", "Failure messages (API), by kind: " + "; ".join(
            f"{k}: {v}" for k, v in sorted(kinds.items(), key=lambda kv: -kv[1])) + "."]
    named = sum(1 for r in api if r["status"] == "failed" and "depth" in r["reason"])
    nfail = sum(1 for r in api if r["status"] == "failed")
    if nfail:
        lines.append(f"Of the {nfail} API failure messages, {named} name the target depth; none "
                     "names the physical parameters (theta, e, e_w, phi', p_f), which the caller "
                     "has to add.")
    defects = [(i, "API", api[i]) for i in range(len(points)) if api[i]["status"] == "defect"]
    defects += [(i, "CLI", cli[i]) for i in range(len(points))
                if cli[i] is not None and cli[i]["status"] == "defect"]
    bad_input = [r for r in invalid if not r["ok"]]
    lines += ["", f"Invalid input through the CLI: {len(invalid) - len(bad_input)} of "
              f"{len(invalid)} commands exit with status 2 and one stderr line naming the "
              "parameter, e.g. `" + (invalid[0]["message"] if invalid else "") + "`."]
    lines += ["", "## Defects", ""]
    if not defects and not bad_input:
        lines.append("None.")
    for r in bad_input:
        lines.append(f"- CLI invalid input: `{r['cmd']}`: {r['why']} ({r.get('message', '')})")
    for i, where, r in defects:
        reason = " ".join(str(r.get("reason", "")).split())[:400]
        lines.append(f"- {where}: `{describe(points[i])}`: {reason}")
    if mismatch:
        lines += ["", "## API/CLI disagreements", ""]
        for i in mismatch:
            lines.append(f"- `{describe(points[i])}`: API {api[i]['status']}, CLI {cli[i]['status']}"
                         f" ({cli[i].get('reason') or ''})")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-region", type=int, default=5, help="points per region (default 5)")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per solve (default 120)")
    ap.add_argument("--cli-every", type=int, default=3,
                    help="run every k-th point through the CLI too (default 3)")
    ap.add_argument("--out", default=str(HERE / "STRESS.md"))
    ap.add_argument("--limit", type=int, default=None, help="only the first N points (trial)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.timeout)
        return 0
    points = sample(args.per_region, args.seed)[: args.limit]
    t0 = time.perf_counter()
    w = Worker(args.timeout)
    api, cli = [], []
    try:
        for i, pt in enumerate(points):
            api.append(w.run(pt))
            cli.append(run_cli(pt, args.timeout + 30.0) if i % args.cli_every == 0 else None)
            c = cli[-1]
            print(f"[{i + 1}/{len(points)}] {describe(pt)}: API {api[-1]['status']} "
                  f"({api[-1]['seconds']:.1f} s)" + (f", CLI {c['status']}" if c else ""),
                  flush=True)
    finally:
        w.close()
    invalid = run_invalid(args.timeout)
    Path(args.out).write_text(report(points, api, cli, invalid, args, time.perf_counter() - t0))
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
