"""The ``granflow`` command line: steady states, branches, time stepping, stability, Haff's
analytic theory, the explicit locked flow and the regime atlas."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .params import FRICTION_LAWS, UNITS, ParameterError, make_parameters

# parameter overrides: option name -> (Parameters field, help)
_OVERRIDES = {
    "theta": ("theta", "inclination of the plane [deg]"),
    "e": ("e", "particle-particle restitution coefficient"),
    "e-w": ("e_w", "particle-wall restitution coefficient"),
    "phi": ("phi", "internal friction angle [deg]"),
    "delta": ("delta", "wall friction angle [deg]"),
    "specularity": ("specularity", "specularity phi' of wall collisions"),
    "nu0": ("nu0", "maximum volume fraction"),
    "nu-min": ("nu_min", "volume fraction where friction sets in"),
    "rho-p": ("rho_p", "particle density [g/cm^3, or kg/m^3 with --units si]"),
    "d": ("d", "particle diameter [cm, or m with --units si]"),
    "Fr": ("Fr", "frictional stress coefficient of eq. 14 [g/(cm s^2), or Pa with --units si]"),
    "p": ("p", "exponent p of eq. 14"),
    "n": ("n", "exponent n of eq. 14"),
    "g": ("g", "gravity [cm/s^2, or m/s^2 with --units si]"),
    "pf": ("p_f", "scale of the frictional stresses (0 collisional, 1 frictional-collisional)"),
    "k-surface": ("k_surface", "exponent k of the free-surface load (pi/6)(nu_s/nu0)^k"),
    "eps": ("eps", "width of the Coulomb friction law: relative to the normal stress with "
                   "--friction inverse (default 1e-6), a shear rate with regularized (1e-4)"),
}


def _parameter_options(p: argparse.ArgumentParser, theory: bool = True) -> None:
    g = p.add_argument_group("physical parameters (defaults: the paper's Table 1)")
    g.add_argument("--plane", choices=["smooth", "rough"], default="smooth",
                   help="parameter set of Table 1 (default smooth)")
    if theory:
        g.add_argument("--theory", choices=["collisional", "frictional-collisional"],
                       default="frictional-collisional", help="p_f = 0 or 1 (default %(default)s)")
    g.add_argument("--units", choices=sorted(UNITS), default="cgs",
                   help="units of the dimensional overrides rho_p, d, Fr, g (default cgs)")
    g.add_argument("--friction", choices=list(FRICTION_LAWS), default="inverse",
                   help="Coulomb friction law: 'inverse' solves it for the shear rate with the "
                        "shear stress as an unknown (exact locking, O(eps^2)); 'regularized' is "
                        "the forward law smoothed at O(eps) (default %(default)s)")
    for opt, (name, text) in _OVERRIDES.items():
        if opt == "pf" and not theory:
            continue
        g.add_argument(f"--{opt}", dest=name, type=float, default=15.0 if name == "theta" else None,
                       help=text + (" (default 15)" if name == "theta" else ""))


def _params(args: argparse.Namespace):
    over = {name: getattr(args, name, None) for _, (name, _) in _OVERRIDES.items()}
    return make_parameters(args.plane, getattr(args, "theory", None), args.units, args.friction,
                           **over)


def _where(args: argparse.Namespace) -> str:
    """The parameters of a run, for failure messages (what was being solved)."""
    p = _params(args)
    target = [f"{k} = {getattr(args, k)}" for k in ("depth", "holdup")
              if getattr(args, k, None) is not None]
    return (f"[{args.plane} plane, theta = {p.theta:g} deg, p_f = {p.p_f:g}, e = {p.e:g}, "
            f"e_w = {p.e_w:g}, specularity = {p.specularity:g}" + "".join(", " + t for t in target)
            + "]")


def _clean(obj):
    """JSON-safe: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _emit(result: dict, as_json: bool) -> None:
    result = _clean(result)
    if as_json:
        print(json.dumps(result, indent=2))
        return
    for key, val in result.items():
        if key != "profiles":
            print(f"{key:>18}: {val}")


class _NoState(Exception):
    """A steady state was asked for and not found (reported, exit status 1)."""


def _steady_state(args: argparse.Namespace, check: tuple = ()):
    """The chute and its steady state at --depth or --holdup (exactly one), from a cold start;
    ``check`` are extra (condition, message) input checks.  Raises _NoState when not found."""
    from .chute import Chute, NoSteadyState, solve_to_tolerance
    from .model import Discretization
    from .solver import ConvergenceError

    if (args.depth is None) == (args.holdup is None):
        raise ParameterError("give exactly one of --depth and --holdup")
    target = args.depth if args.depth is not None else args.holdup
    if not (math.isfinite(target) and target > 0):
        raise ParameterError(f"{'depth' if args.depth is not None else 'holdup'} = {target} "
                             "must be positive")
    for bad, message in check:
        if bad:
            raise ParameterError(message)
    parameter = "depth" if args.depth is not None else "H"
    tol = getattr(args, "tol", None)
    try:
        if tol is not None:          # the mesh is chosen to meet the tolerance on mdot*
            if not (math.isfinite(tol) and 0 < tol < 1):
                raise ParameterError(f"tol = {tol} must be in (0, 1)")
            return solve_to_tolerance(_params(args), parameter, target, tol, args.near_mdot,
                                      args.degree)
        chute = Chute(_params(args), Discretization(cells=args.cells, degree=args.degree))
        return chute, chute.solve(parameter, target, near_mdot=args.near_mdot)
    except (NoSteadyState, ConvergenceError) as err:
        if args.json:
            _emit({"converged": False, "reason": str(err)}, True)
        print(f"granflow {args.command}: {err} {_where(args)}", file=sys.stderr)
        raise _NoState from err


def cmd_steady(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    chute, sol = _steady_state(args)
    out = dict(sol.values, converged=True, newton_iterations=sol.newton_iterations,
               solution_index=sol.index,
               solutions_found=[{k: c[k] for k in ("depth", "holdup", "mdot")} for c in sol.candidates],
               theory=args.theory if args.p_f is None else f"p_f={args.p_f}",
               friction=args.friction, cells=chute.model.disc.cells, degree=args.degree,
               error_estimate=sol.error_estimate, wall_time_s=time.perf_counter() - t0)
    if args.profiles:
        prof = chute.model.profiles()
        out["profiles"] = {"y_over_h": prof["y_over_h"], "nu": prof["nu"], "u_star": prof["u_star"],
                           "T_star": prof["T"],
                           "normal_stress_collisional": prof["normal_stress_collisional"],
                           "normal_stress_frictional": prof["normal_stress_frictional"]}
    _emit(out, args.json)
    return 0


BRANCH_COLUMNS = ("depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean",
                  "nu_surface")


def _branch_setup(args: argparse.Namespace) -> tuple[dict, dict]:
    """Check the branch arguments; the keyword arguments of Chute.branch and the run's
    defining arguments (those a resumed run must repeat)."""
    depth_like = args.parameter in ("depth", "holdup")
    if depth_like:
        if args.depth is not None or args.holdup is not None:
            raise ParameterError(f"--depth/--holdup fix the depth or hold-up of a parameter "
                                 f"branch; a {args.parameter} branch takes --from/--to only")
        args.lower = 1.0 if args.lower is None else args.lower
        args.upper = 30.0 if args.upper is None else args.upper
    else:
        if (args.depth is None) == (args.holdup is None):
            raise ParameterError(f"a {args.parameter} branch needs exactly one of --depth and "
                                 "--holdup (held fixed)")
        if args.lower is None or args.upper is None:
            raise ParameterError(f"a {args.parameter} branch needs --from and --to")
    if args.max_points is not None and args.max_points < 1:
        raise ParameterError(f"max-points = {args.max_points} must be at least 1")
    kw = dict(parameter=args.parameter)
    if not depth_like:
        kw.update(hold="depth" if args.depth is not None else "H",
                  at=args.depth if args.depth is not None else args.holdup)
    run = {k: v for k, v in vars(args).items()
           if k not in ("func", "command", "out", "json", "resume", "max_points")}
    return kw, run


def _branch_stability(args: argparse.Namespace, chute, label: str, hold: str | None):
    """growth_rate and stable (1/0) of a branch point X: closed chute, or fed with --relax."""
    from .chute import PARAMETERS
    from .dynamics import ChuteFlow, growth_rate

    flow = ChuteFlow(chute.model, fed=args.relax is not None)
    if args.relax is not None:
        flow.set_feed(0.0, args.relax)
    system, _ = chute.system(PARAMETERS[label][0], hold or "depth")

    def growth(X: np.ndarray) -> dict:
        sigma = growth_rate(flow, system.set, X)
        return {"growth_rate": sigma, "stable": int(sigma < 0)}

    return growth


def cmd_branch(args: argparse.Namespace) -> int:
    from .chute import Chute
    from .continuation import Event, load_checkpoint, progress, save_checkpoint
    from .model import Discretization
    from .solver import ConvergenceError

    kw, run = _branch_setup(args)
    params = _params(args)
    label = args.parameter
    columns = tuple(dict.fromkeys((label,) + BRANCH_COLUMNS))
    fold_keys = tuple(dict.fromkeys((label, "depth", "mdot", "holdup")))
    where_keys = tuple(dict.fromkeys((label, "depth")))
    state = args.out + ".state.npz"        # checkpoint: the last point, for --resume
    meta = {"args": run, "points": 0, "folds": [], "mdot_extrema": [], "summary": None}
    resume = None
    if args.resume:
        try:
            resume, meta = load_checkpoint(state)
        except FileNotFoundError:
            raise ParameterError(f"--resume: no checkpoint {state} (from an earlier run with "
                                 f"--out {args.out})") from None
        old = json.loads(json.dumps(run))
        if meta["args"] != old:
            diff = ", ".join(f"{k} {meta['args'].get(k)!r} -> {old.get(k)!r}"
                             for k in sorted(set(meta["args"]) | set(old))
                             if meta["args"].get(k) != old.get(k))
            raise ParameterError(f"--resume with other arguments than the run in {state}: {diff}")
        if meta["summary"] is not None:        # that run had finished: nothing to add
            _emit(dict(meta["summary"], wall_time_s=0.0), args.json)
            return 0 if meta["summary"]["completed"] else 1
        try:
            with open(args.out) as f:          # rows past the checkpoint are redone
                lines = f.readlines()[: meta["points"] + 1]
        except FileNotFoundError:
            lines = []
        if len(lines) != meta["points"] + 1:
            raise ParameterError(f"--resume: {args.out} has fewer rows than its checkpoint")
        with open(args.out, "w") as f:
            f.writelines(lines)
    chute = Chute(params, Discretization(cells=args.cells, degree=args.degree))
    items = chute.branch(args.lower, args.upper, resume=resume, **kw)   # validates first
    if args.relax is not None and not (math.isfinite(args.relax) and args.relax > 0):
        raise ParameterError(f"relax = {args.relax} must be positive")
    growth = _branch_stability(args, chute, label, kw.get("hold")) if args.stability else None
    if growth:
        columns += ("growth_rate", "stable")
    folds, extrema, count = meta["folds"], meta["mdot_extrema"], meta["points"]
    status, reason, completed, asymptote, last = 0, None, True, None, None
    t0 = time.perf_counter()
    with open(args.out, "a" if resume is not None else "w") as csv:  # written and flushed per point
        if resume is None:
            csv.write(",".join(columns) + ",newton_iterations\n")
        try:
            for item in items:
                if isinstance(item, Event):
                    v = item.point.values
                    if item.kind == "fold":
                        folds.append({k: v[k] for k in fold_keys})
                    elif item.name == "mdot":
                        extrema.append({"kind": item.kind, **{k: v[k] for k in where_keys},
                                        "mdot": v["mdot"]})
                    elif item.kind in ("asymptote", "end"):
                        reason = item.message
                        if item.kind == "asymptote":
                            asymptote = {k: item.values[k] for k in where_keys + ("holdup",)}
                    continue
                v = dict(item.values, **growth(item.X)) if growth else item.values
                csv.write(",".join(f"{float(v[k]):.12g}" for k in columns)
                          + f",{item.newton_its}\n")
                csv.flush()
                count, last = count + 1, item
                save_checkpoint(state, item, dict(meta, points=count, folds=folds,
                                                  mdot_extrema=extrema))
                progress(f"branch: {count} points, {label} = {v[label]:.6g}, h/d = "
                         f"{v['depth']:.4f}, mdot* = {v['mdot']:.4f}, folds {len(folds)}, "
                         f"{time.perf_counter() - t0:.1f} s")
                if args.max_points is not None and count >= args.max_points:
                    completed, reason = False, (f"stopped after {count} points (--max-points); "
                                                "--resume continues")
                    break
        except (ConvergenceError, KeyboardInterrupt) as err:
            status, reason, completed = 1, str(err) or "interrupted", False
            print(f"\ngranflow branch: stopped early: {reason} {_where(args)}; {count} points kept "
                  f"in {args.out}"
                  f" (--resume continues from {state})", file=sys.stderr)
    progress("")
    summary = {"points": count, "folds": folds, "mdot_extrema": extrema, "out": args.out,
               "parameter": label, "completed": completed, "friction": args.friction,
               "wall_time_s": time.perf_counter() - t0}
    if asymptote:
        summary["asymptote"] = asymptote
    if reason:
        summary["reason"] = reason
    if completed and last is not None:         # a --resume of a finished run only reports
        save_checkpoint(state, last, dict(meta, points=count, folds=folds, mdot_extrema=extrema,
                                          summary=_clean(summary)))
    if args.json:
        _emit(summary, True)
    else:
        print(f"{count} points written to {args.out}; folds at {label} = "
              f"{[round(f[label], 6) for f in folds]}; mdot* extrema "
              f"{[(e['kind'], round(e['mdot'], 6)) for e in extrema]}"
              + (f"; {reason}" if reason else ""))
    return status


def cmd_haff(args: argparse.Namespace) -> int:
    from .analytic import haff
    _emit(haff(_params(args)), args.json)
    return 0


def cmd_locked(args: argparse.Namespace) -> int:
    from .analytic import locked_flow
    if not (math.isfinite(args.depth) and args.depth > 0):
        raise ParameterError(f"depth = {args.depth} must be positive")
    _emit(locked_flow(_params(args), args.depth), args.json)
    return 0


SERIES_COLUMNS = ("t", "dt", "depth", "holdup", "mdot", "T_base", "kinetic", "thermal",
                  "mass_error", "rate", "newton_iterations")


def _initial_state(args: argparse.Namespace, flow) -> str:
    """Load the initial state named by --from into the flow; returns its description."""
    from .chute import Chute

    source = args.start
    if source.endswith(".npz"):
        flow.load(source)
        return f"checkpoint {source} at t~ = {flow.integrator.t:g}"
    if args.holdup is None:
        raise ParameterError("--holdup is needed unless --from is a checkpoint (.npz)")
    if not (math.isfinite(args.holdup) and args.holdup > 0):
        raise ParameterError(f"holdup = {args.holdup} must be positive")
    m = flow.model
    if source == "rest":
        flow.rest(args.holdup)
    elif source == "steady":
        chute = Chute(m.params, m.disc)
        chute.solve("H", args.holdup, near_mdot=args.near_mdot)
        m.load_state(chute.model)
    elif source.endswith(".csv"):
        data = np.genfromtxt(source, delimiter=",", names=True)
        missing = {"xi", "nu", "u", "T"} - set(data.dtype.names or ())
        if missing:
            raise ParameterError(f"{source}: needs columns xi,nu,u,T (missing {sorted(missing)})")
        if np.any(data["nu"] <= 0) or np.any(data["nu"] >= m.nu0) or np.any(data["T"] <= 0):
            raise ParameterError(f"{source}: needs 0 < nu < nu0 = {m.nu0} and T > 0")
        m.set_scalar("H", args.holdup)
        m.set_scalar("nu_s", float(data["nu"][-1]))
        m.set_state(*(lambda x, c=c: np.interp(x, data["xi"], data[c]) for c in ("nu", "u", "T")))
    else:
        raise ParameterError(f"--from {source!r}: use rest, steady, a checkpoint .npz or a "
                             "profile .csv (columns xi,nu,u,T)")
    if args.perturb:
        rng = np.random.default_rng(args.seed)
        n = flow.integrator.sys.n
        m.w.x.array[:n] += args.perturb * rng.standard_normal(n)
    flow.reset()
    return source


def cmd_transient(args: argparse.Namespace) -> int:
    from .continuation import progress
    from .dynamics import ChuteFlow
    from .io import ProfileSeries
    from .model import ChuteModel, Discretization
    from .spacetime import write_spacetime
    from .timestep import StepPolicy

    if not args.until_steady and args.t_final is None:
        raise ParameterError("give --until-steady and/or --t-final")
    for name in ("t_final", "dt", "dt_max", "rtol", "steady_tol"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{name.replace('_', '-')} = {value} must be positive")
    if args.every < 1:
        raise ParameterError(f"every = {args.every} must be at least 1")
    model = ChuteModel(_params(args), Discretization(cells=args.cells, degree=args.degree),
                       normal_inertia=args.normal_inertia)
    fed = args.feed is not None
    flow = ChuteFlow(model, fed=fed)
    start = _initial_state(args, flow)
    if fed:
        flow.set_feed(args.feed, args.relax)
    policy = StepPolicy(dt=args.dt, dt_max=args.dt_max, rtol=args.rtol, atol=args.rtol)
    series = ProfileSeries(args.xdmf) if args.xdmf else None
    frames = _spacetime_frames(args.spacetime)
    for path in (args.csv, args.checkpoint):
        if path:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
    csv = open(args.csv, "w") if args.csv else None
    if csv:
        csv.write(",".join(SERIES_COLUMNS) + "\n")
    t0 = time.perf_counter()
    steps = 0

    def write_profiles(t: float) -> None:
        if series:
            series.write(t, model.profiles())
        if frames is not None:
            frames.append((t, model.profiles()))

    def on_step(rec) -> None:
        nonlocal steps
        steps += 1
        obs = flow.observe()
        if csv:
            row = dict(obs, t=rec.t, dt=rec.dt, rate=rec.rate, newton_iterations=rec.newton_its)
            csv.write(",".join(f"{float(row[k]):.12g}" for k in SERIES_COLUMNS) + "\n")
            csv.flush()
        if steps % args.every == 0:
            write_profiles(rec.t)
        if args.checkpoint and steps % args.checkpoint_every == 0:
            flow.save(args.checkpoint)
        progress(f"transient: step {steps}, t~ = {rec.t:.4g}, dt = {rec.dt:.3g}, "
                 f"h/d = {obs['depth']:.4f}, mdot* = {obs['mdot']:.4f}, rate {rec.rate:.2e}")

    write_profiles(flow.integrator.t)
    try:
        res = flow.run(args.scheme, t_final=args.t_final or math.inf,
                       until_steady=args.until_steady, steady_tol=args.steady_tol,
                       policy=policy, on_step=on_step)
        reason, status = res.reason, 0
    except KeyboardInterrupt:
        res, reason, status = None, "interrupted", 1
    progress("")
    if args.checkpoint:
        flow.save(args.checkpoint)
    if (series or frames is not None) and (res is None or steps % args.every):
        write_profiles(flow.integrator.t)
    spacetime = None
    if frames is not None and len({t for t, _ in frames}) > 1:   # no step taken: no mesh
        spacetime = args.spacetime
        write_spacetime(spacetime, frames)
    if csv:
        csv.close()
    obs = flow.observe()
    out = dict(t_final=flow.integrator.t, steps=res.steps if res else steps,
               rejected_steps=res.rejected_steps if res else None, depth=obs["depth"],
               holdup=obs["holdup"], mdot=obs["mdot"], T_base=obs["T_base"],
               steady=bool(res and res.steady), mass_error=obs["mass_error"],
               steady_residual=flow.steady_residual(), reason=reason, scheme=args.scheme,
               start=start, fed=fed, friction=args.friction,
               wall_time_s=time.perf_counter() - t0,
               xdmf=str(series.path) if series else None, csv=args.csv,
               checkpoint=args.checkpoint, spacetime=spacetime)
    if series:
        series.close()
    if args.until_steady and not out["steady"]:
        status = 1
        print(f"granflow transient: not steady: {reason} {_where(args)}", file=sys.stderr)
    _emit(out, args.json)
    return status


def _spacetime_frames(path: str | None) -> list | None:
    """The list that collects (t~, profiles) for --spacetime, after checking the format."""
    from .spacetime import check_format

    if path is None:
        return None
    try:
        check_format(path)
    except ValueError as err:
        raise ParameterError(f"--spacetime: {err}") from None
    return []


def cmd_stability(args: argparse.Namespace) -> int:
    from .dynamics import ChuteFlow
    from .model import ChuteModel

    chute, sol = _steady_state(args, check=(
        (args.nev < 1, f"nev = {args.nev} must be at least 1"),
        (args.relax is not None and not args.relax > 0, f"relax = {args.relax} must be positive")))
    fed = args.relax is not None
    model = chute.model
    if args.normal_inertia:          # the same steady state, with the normal momentum (5b)
        model = ChuteModel(chute.params, chute.model.disc, normal_inertia=True)
        model.load_state(chute.model)
    flow = ChuteFlow(model, fed=fed)
    if fed:
        flow.set_feed(sol.values["mdot"], args.relax)
    if args.normal_inertia:
        flow.settle()
    sigma = flow.growth_rates(nev=args.nev)
    v = sol.values
    out = dict(growth_rate=float(sigma[0].real), stable=bool(sigma[0].real < 0),
               eigenvalues=[{"real": float(s.real), "imag": float(s.imag)} for s in sigma],
               depth=v["depth"], holdup=v["holdup"], mdot=v["mdot"],
               chute="fed" if fed else "closed", relax=args.relax,
               model="5b" if args.normal_inertia else "5a", friction=args.friction)
    _emit(out, args.json)
    return 0


def _subcommand(sub, func, name: str, help: str, description: str, theory: bool = True,
                mesh: bool = False) -> argparse.ArgumentParser:
    """A subcommand with the parameter options, --json and (if asked) the mesh options."""
    p = sub.add_parser(name, help=help, description=description)
    _parameter_options(p, theory)
    if mesh:
        p.add_argument("--cells", type=int, default=200, help="cells in the mass coordinate")
        p.add_argument("--degree", type=int, default=2, choices=[1, 2, 3], help="Lagrange degree")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=func)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="granflow",
        description="Fully developed granular flow down an inclined plane (Anderson & Jackson "
                    "1992): finite-element steady states and branches, time stepping, linear "
                    "stability, Haff's analytic theory, the explicit locked-flow solution and the regime atlas. Results are dimensionless as in the paper: "
                    "depth h/d, hold-up H = mass per area/(rho_p d), mdot* = mdot/(rho_p "
                    "sqrt(g d^3)), u* = u/sqrt(g h sin theta), T* = T/(g d cos theta).")
    parser.add_argument("--version", action="version", version=f"granflow {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = _subcommand(sub, cmd_steady, "steady", "steady state at a given depth or hold-up",
                    "Steady fully developed flow at a given depth h/d or hold-up H, found from a "
                    "cold start by continuation from a thin layer.", mesh=True)
    grp = p.add_argument_group("target (exactly one)")
    grp.add_argument("--depth", type=float, help="layer depth h/d")
    grp.add_argument("--holdup", type=float, help="hold-up H (mass per unit area / (rho_p d))")
    p.add_argument("--near-mdot", type=float, help="where several steady states share the target, "
                   "pick the one with mdot* nearest this value (default: the first one met on "
                   "the branch from a thin layer)")
    p.add_argument("--profiles", action="store_true", help="include the profiles in the output")
    p.add_argument("--tol", type=float, help="relative accuracy of mdot*: the cells are chosen "
                   "(doubled from 25 until two meshes agree to REL; overrides --cells) and the "
                   "JSON reports error_estimate")

    p = _subcommand(sub, cmd_branch, "branch", "steady branch by arclength continuation in "
                    "depth or a parameter", "The steady branch from --from to --to through its "
                    "folds, in depth h/d (default: from h/d = FROM upward until h/d leaves "
                    "[FROM, TO]), hold-up or a physical parameter at fixed depth or hold-up; each "
                    "point is written to the CSV as it is found and checkpointed in OUT.state.npz "
                    "(an interrupted run keeps them, and --resume continues it).", mesh=True)
    p.add_argument("--parameter", default="depth",
                   choices=["depth", "holdup", "theta", "pf", "e", "e_w", "specularity", "phi",
                            "delta"],
                   help="continuation parameter (default depth); theta, phi, delta in degrees; "
                   "a physical parameter overrides its option (e.g. --theta) along the branch")
    p.add_argument("--from", dest="lower", type=float, default=None,
                   help="first value of the parameter (depth: default 1)")
    p.add_argument("--to", dest="upper", type=float, default=None,
                   help="last value of the parameter (depth: default 30); below --from the "
                   "branch is traced downward")
    grp = p.add_argument_group("held fixed on a parameter branch (exactly one)")
    grp.add_argument("--depth", type=float, help="layer depth h/d")
    grp.add_argument("--holdup", type=float, help="hold-up H")
    p.add_argument("--out", default="branch.csv", help="CSV file (default branch.csv)")
    p.add_argument("--resume", action="store_true", help="continue the interrupted run of the "
                   "same arguments from the checkpoint OUT.state.npz")
    p.add_argument("--max-points", type=int, default=None,
                   help="stop after this many points in the CSV (--resume continues)")
    p.add_argument("--stability", action="store_true", help="add columns growth_rate (rightmost "
                   "eigenvalue, unit sqrt(g cos theta/d)) and stable (1/0) of every point")
    p.add_argument("--relax", type=float, help="with --stability: fed chute (docs/model.md §5c) "
                   "with this relaxation length L~ (default: closed chute, H fixed)")

    _subcommand(sub, cmd_haff, "haff", "Haff's high-density theory (paper section 3)",
                "Case, limiting inclination theta0 (eq. 32), depth (eq. 30) and the constants "
                "L, M, l, m of eqs. (25), (28).", theory=False)
    p = _subcommand(sub, cmd_locked, "locked", "explicit locked-flow solution (Appendix A9-A22)",
                    "The paper's explicit solution for dense 'locked' flow with the Table-2 "
                    "(g0 >> 1) functions.", theory=False)
    p.add_argument("--depth", type=float, required=True, help="layer depth h/d")

    p = _subcommand(sub, cmd_transient, "transient", "time stepping of the transient equations",
                    "Integrate the equations of docs/model.md §5a in time from an initial "
                    "state, implicitly (adaptive BE/BDF2 or PETSc TS), to a final time or until "
                    "steady (RMS of dX/dt~ below --steady-tol). Time t~ in units "
                    "sqrt(d/(g cos theta)).", mesh=True)
    p.add_argument("--holdup", type=float, help="hold-up H (closed chute: fixed; fed: initial)")
    p.add_argument("--from", dest="start", default="rest", help="initial state: rest, steady "
                   "(the steady state at --holdup), a checkpoint .npz, or a profile .csv with "
                   "columns xi,nu,u,T (default rest)")
    p.add_argument("--near-mdot", type=float, help="with --from steady: the state nearest this mdot*")
    p.add_argument("--perturb", type=float, default=0.0, help="add this amplitude of random "
                   "noise to the transformed initial state (z, u~, ln T*)")
    p.add_argument("--seed", type=int, default=0, help="seed of --perturb")
    p.add_argument("--scheme", choices=["be", "bdf2", "ts-bdf", "ts-arkimex", "ts-pseudo"],
                   default="bdf2", help="time scheme (default bdf2)")
    p.add_argument("--until-steady", action="store_true", help="stop when steady")
    p.add_argument("--t-final", type=float, help="final time t~ (a cap with --until-steady)")
    p.add_argument("--dt", type=float, default=1e-3, help="first time step (default 1e-3)")
    p.add_argument("--dt-max", type=float, default=1e6, help="largest time step (default 1e6); "
                   "keep it below 1/growth rate to see an instability grow: implicit steps much "
                   "longer than that damp a growing mode (backward Euler: 1/(1 - sigma dt))")
    p.add_argument("--rtol", type=float, default=1e-4, help="local error tolerance (default 1e-4)")
    p.add_argument("--steady-tol", type=float, default=1e-9, help="steady when RMS |dX/dt~| "
                   "is below this (default 1e-9)")
    p.add_argument("--feed", type=float, help="fed chute (docs/model.md §5c) with this mdot_feed*")
    p.add_argument("--relax", type=float, default=10.0, help="relaxation length L~ of the fed "
                   "chute (default 10)")
    p.add_argument("--xdmf", help="XDMF time series of the profiles (nu, u, T on y~)")
    p.add_argument("--every", type=int, default=10, help="write profiles every k steps (10)")
    p.add_argument("--spacetime", metavar="FILE", help="the profiles of every --every steps as "
                   "one mesh over (t~, y~), written by meshio (format from the extension: "
                   ".vtu, .xdmf, .vtk, ...)")
    p.add_argument("--csv", help="CSV time series (%s)" % ",".join(SERIES_COLUMNS))
    p.add_argument("--checkpoint", help="checkpoint .npz, written every --checkpoint-every "
                   "steps and at the end; continue with --from FILE.npz")
    p.add_argument("--checkpoint-every", type=int, default=50, help="(default 50)")
    p.add_argument("--normal-inertia", action="store_true", help="the full normal momentum "
                   "(docs/model.md §5b, normal velocity v~) instead of the quasi-static 5a")

    p = _subcommand(sub, cmd_stability, "stability", "linear stability of a steady state",
                    "Rightmost eigenvalues sigma of J x = -sigma M x (J = dF/dw, M = dF/dw_dot "
                    "of the same residual) at the steady state, by SLEPc shift-invert; growth "
                    "rates in units sqrt(g cos theta/d). Closed chute (fixed H) by default, "
                    "the fed chute of docs/model.md §5c with --relax.", mesh=True)
    grp = p.add_argument_group("target (exactly one)")
    grp.add_argument("--depth", type=float, help="layer depth h/d")
    grp.add_argument("--holdup", type=float, help="hold-up H")
    p.add_argument("--near-mdot", type=float, help="the steady state nearest this mdot*")
    p.add_argument("--relax", type=float, help="fed chute with relaxation length L~")
    p.add_argument("--nev", type=int, default=6, help="eigenvalues to report (default 6)")
    p.add_argument("--normal-inertia", action="store_true", help="the full normal momentum "
                   "(docs/model.md §5b): adds the normal (compaction) modes")

    from . import atlas
    atlas.add_arguments(_subcommand(
        sub, lambda a: atlas.command(a, _params(a)), "atlas", "regime atlas: fold and extremum "
        "curves in two parameters", "Curves of the folds in h/d, the mdot* extrema and the "
        "hold-up extrema of the steady branch over a second parameter (--over), their cusps and "
        "ends; CSVs and a regime map in OUT. With --sweep, one atlas per value of a third "
        "parameter, distributed over MPI ranks (mpiexec -n N granflow atlas ...).", mesh=True))
    return parser


def _negative_values(argv: list[str]) -> list[str]:
    """Join "--opt -1e-9" into "--opt=-1e-9": argparse takes a negative number in scientific
    notation for an option."""
    out: list[str] = []
    for tok in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and tok.startswith("-"):
            try:
                float(tok)
            except ValueError:
                pass
            else:
                out[-1] += "=" + tok
                continue
        out.append(tok)
    return out


def _petsc_options(argv: list[str]) -> tuple[list[str], list[str]]:
    """Split the solvers' PETSc options ("-granflow_closed_snes_max_it 2": one dash, a solver
    prefix granflow_...) with their values from the other arguments.  A value is the next token unless that starts with a
    dash (a negative number is a value).  Global options (-log_view) go in PETSC_OPTIONS."""
    def is_value(tok: str) -> bool:
        try:
            return float(tok) is not None
        except ValueError:
            return not tok.startswith("-")

    rest, petsc, i = [], [], 0
    while i < len(argv):
        if argv[i].startswith("-granflow_"):
            takes_value = i + 1 < len(argv) and is_value(argv[i + 1])
            petsc += argv[i:i + 1 + takes_value]
            i += 1 + takes_value
        else:
            rest.append(argv[i])
            i += 1
    return rest, petsc


# subcommands that use all MPI ranks; every other one is a single serial run
PARALLEL_COMMANDS = ("atlas",)


def _serial_run(args: argparse.Namespace, petsc: list[str]) -> int:
    """Run the subcommand with the PETSc options petsc added to PETSc's database (where they
    win over the code's defaults).  Under mpiexec a single-run subcommand runs on rank 0 only
    (one JSON document, one writer of each file); the other ranks wait, without spinning, for
    its exit status."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    serial = comm.size > 1 and args.command not in PARALLEL_COMMANDS
    if serial and comm.rank > 0:
        request = comm.irecv(source=0)
        while not (reply := request.test())[0]:
            time.sleep(0.05)
        return reply[1]
    if serial:   # PETSc's world is rank 0 alone: none of its collectives waits for the others
        import petsc4py

        petsc4py.init(comm=MPI.COMM_SELF)
    from petsc4py import PETSc

    # `granflow ... | head`: end quietly when the reader goes away, as a Unix filter does (PETSc's
    # signal handler would abort with an error report)
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    if petsc:
        PETSc.Options().insertString(" ".join(petsc))
    if not serial:
        return _run(args)
    print(f"granflow {args.command}: a single run is serial: rank 0 of {comm.size} runs it and "
          "the other ranks wait (a parallel sweep: granflow atlas)", file=sys.stderr)
    status = 1
    try:
        status = _run(args)
    finally:                              # the waiting ranks exit with rank 0's status
        for rank in range(1, comm.size):
            comm.send(status, dest=rank)
    return status


def main(argv: list[str] | None = None) -> int:
    argv, petsc = _petsc_options(list(sys.argv[1:] if argv is None else argv))
    return _serial_run(build_parser().parse_args(_negative_values(argv)), petsc)


def _run(args: argparse.Namespace) -> int:
    try:
        return args.func(args)
    except _NoState:
        return 1
    except ParameterError as err:
        print(f"granflow {args.command}: error: {err}", file=sys.stderr)
        return 2
    except ValueError as err:  # validation in the solvers and the analytic parts
        print(f"granflow {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
