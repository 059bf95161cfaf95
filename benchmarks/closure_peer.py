"""Every closure set of the closure workbench (demos/closure_workbench.py) checked by the
independent collocation peer (benchmarks/peer_bvp.py) on the same closure objects.

Both solvers take the set's closures (the FE model on UFL, the peer on numpy and complex
arrays) and solve the same exact model: the FE the inverse Coulomb law at its default eps =
1e-6 (mdot* within 1e-9 of exact locking at Table 3, docs/model.md §3) on the P2 mesh that
meets FE_TOL (``solve_to_tolerance``: the mesh doubled until mdot* changes by less than FE_TOL,
its error then about a seventh of that, the error falling as N^-3), the peer exact locking
(``exact=True``) at solve_bvp tolerance PEER_TOL (its mdot* error 6e-10 at Table 3 already at
tol 1e-5, benchmarks/REPORT.md), as work_precision.py compares them against the exact model
(eps -> 0, mesh -> 0).  A fixed mesh is not enough: the hot, dilute layers of the sets with
OpenFOAM's Johnson-Jackson wall flux need 1600 cells at h/d 20 for 2e-7.  States: the first steady state
at Table 3's hold-up (the FE's ``solve("holdup", H)``; the peer at the FE's hold-up
(:func:`at_holdup`) next to its state at the FE's depth, on the
crossing of its branch nearest that hold-up; where that crossing's hold-up differs by more than
SAME_STATE, the FE's state is another one, not on the peer's branch from a thin layer, and is
not compared) and the flowing branch (the first crossing from a thin layer on both) at h/d 5,
10 and 20.  Each row: mdot* of both, their relative difference,
that of the hold-up, the FE's cells and its error estimate.  A state the peer's branch does not reach (its continuation in u_sl* stalls, or the
state lies beyond it) is listed with the reason.

Writes the section "Closure sets against the collocation peer" of benchmarks/REPORT.md between
``<!-- numbers:closure-peer -->`` markers (appended where missing: work_precision.py rewrites
REPORT.md) and closure_peer.json beside this file.  Exit 1 if a compared mdot* differs by more
than TOL.

Usage:  python benchmarks/closure_peer.py [--sets KEY,...]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.openfoam.compare import HOLDUP  # noqa: E402
from benchmarks.peer_bvp import PeerBVP, PeerError, PeerState  # noqa: E402
from demos.closure_workbench import SETS, WorkbenchSet  # noqa: E402
from granflow_fem.chute.branch import STOPS  # noqa: E402
from granflow_fem.chute.refine import solve_to_tolerance  # noqa: E402
from granflow_fem.core.parameters import Parameters, make_parameters  # noqa: E402
from granflow_fem.io.tables import write_block  # noqa: E402

REPORT, OUT = ROOT / "benchmarks" / "REPORT.md", ROOT / "benchmarks" / "closure_peer.json"
TOL = 1e-6                  # mdot*, relative
FE_TOL = 1e-7               # the FE's mesh: mdot* changes by less on doubling it
PEER_TOL = 1e-6
PEER_NODES = 5000          # solve_bvp's mesh limit: a state that needs more is out of reach
DEPTHS = (5.0, 10.0, 20.0)
SAME_STATE = 1e-4           # the hold-ups of the two states at one depth: the same state


def peer_of(ws: WorkbenchSet, params: Parameters) -> PeerBVP:
    return PeerBVP(params, tol=PEER_TOL, exact=True, max_nodes=PEER_NODES,
                   closures=ws.closures(params))


def peer_at(peer: PeerBVP, branch: list[PeerState], depth: float,
            holdup: float | None = None) -> PeerState:
    """The peer's state at h/d = depth: its branch's first crossing of it, or with ``holdup``
    the crossing whose hold-up is nearest."""
    if holdup is None:
        return peer.on_branch_at_depth(branch, depth)
    return peer.nearest_at_depth(branch, depth, "holdup", holdup)


def at_holdup(peer: PeerBVP, st: PeerState, holdup: float) -> float:
    """The peer's mdot* at the hold-up ``holdup`` near its state ``st``: the FE's hold-up state
    is compared at equal hold-up, not at the FE's depth (the FE's refinement watches mdot* at
    fixed H, not the depth: gidaspow's hot layer at h/d 54.8 on 6400 P2 cells has mdot* to 8e-8
    and its depth off by 8.8e-7, which moves mdot* at that depth by 2.6e-6).  One more peer
    state at a depth 1e-5 deeper gives dmdot*/dH along the branch; the linear correction's error
    is of order (dH)^2."""
    near = peer.at_depth(st, st.A * (1.0 + 1e-5))
    slope = (near.values["mdot"] - st.values["mdot"]) / (near.values["holdup"]
                                                          - st.values["holdup"])
    return st.values["mdot"] + slope * (holdup - st.values["holdup"])


def compare(ws: WorkbenchSet, params: Parameters, states: list[tuple[str, float]],
            fe_tol: float = FE_TOL, log=lambda s: None) -> list[dict]:
    """FE (to ``fe_tol``) against peer at ``states`` ((name, h/d) of the flowing branch, or
    ("holdup", H) for the first state at that hold-up): one row each, with ``reason`` where one
    side has none."""
    cs = ws.closures(params)
    fe = []
    for name, target in states:
        try:
            chute, sol = solve_to_tolerance(params, "H" if name == "holdup" else "depth", target,
                                            fe_tol, closures=cs)
            fe.append((name, dict(sol.values, cells=chute.model.disc.cells,
                                  estimate=sol.error_estimate), None))
        except STOPS as err:
            fe.append((name, None, f"FE: {err}"))
    reach = max([v["depth"] for _, v, _ in fe if v is not None], default=0.0)
    peer = peer_of(ws, params)
    t0 = time.perf_counter()
    branch = peer.branch(1.05 * reach) if reach else []
    log(f"  peer branch: {len(branch)} states to h/d {branch[-1].A if branch else 0:.4g} "
        f"({time.perf_counter() - t0:.1f} s)" + (f"; {peer.stalled}" if peer.stalled else ""))
    rows = []
    for name, values, failure in fe:
        row = {"set": ws.key, "state": name}
        if values is None:
            rows.append(dict(row, reason=failure))
            continue
        try:
            st = peer_at(peer, branch, values["depth"],
                         values["holdup"] if name == "holdup" else None)
        except PeerError as err:
            reason = f"beyond the peer's reach: {peer.stalled}" if peer.stalled else f"peer: {err}"
            rows.append(dict(row, depth=values["depth"], fe_mdot=values["mdot"], reason=reason))
            continue
        p = st.values
        if abs(values["holdup"] / p["holdup"] - 1.0) > SAME_STATE:
            rows.append(dict(row, depth=values["depth"], fe_mdot=values["mdot"],
                             reason=f"another state: the peer's branch from a thin layer has "
                                    f"H = {p['holdup']:.6g} at this depth (the FE's state at "
                                    "this hold-up is not on that branch)"))
            continue
        peer_mdot = p["mdot"]
        if name == "holdup":
            peer_mdot = at_holdup(peer, st, values["holdup"])
        rows.append(dict(row, depth=values["depth"], fe_mdot=values["mdot"], peer_mdot=peer_mdot,
                         mdot_diff=abs(values["mdot"] / peer_mdot - 1.0),
                         holdup_diff=abs(values["holdup"] / p["holdup"] - 1.0),
                         fe_cells=values["cells"], fe_estimate=values["estimate"],
                         peer_nodes=st.nodes))
    return rows


def section(rows: list[dict], seconds: float) -> str:
    compared = [r for r in rows if "mdot_diff" in r]
    worst = max((r["mdot_diff"] for r in compared), default=float("nan"))
    lines = [f"Generated by `benchmarks/closure_peer.py` ({seconds:.0f} s): every closure set of "
             "the closure workbench (demos/closure_workbench.py, docs/closures.md), FE (inverse "
             f"law, eps 1e-6, P2, the mesh doubled until mdot* changes by less than {FE_TOL:g}) "
             "against the collocation peer on the same "
             f"closure objects (exact locking, solve_bvp tol {PEER_TOL:g}), smooth plane, 15 deg: "
             f"the first state at Table 3's hold-up H = {HOLDUP:.6f} and the flowing branch "
             f"at h/d {', '.join(f'{d:g}' for d in DEPTHS)}. {len(compared)} states compared, "
             f"worst mdot* difference {worst:.1e} (tolerance {TOL:g}); FE estimate: "
             "|mdot*(N/2 cells)/mdot*(N) - 1| on its last two meshes (low where the FE "
             "converges irregularly, a yield surface crossing quadrature points, docs/model.md "
             "§5a: there the difference can exceed it). The peer continues its branch in "
             "u_sl* from h/d 1 (in h/d where u_sl* turns, and back where h/d turns) with at "
             f"most {PEER_NODES} collocation nodes; where it stalls, "
             "the states beyond are not compared, with its reason.", "",
             "| set | state | h/d | mdot* FE | mdot* peer | mdot* diff | hold-up diff "
             "| FE cells | FE estimate | peer nodes |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "mdot_diff" in r:
            lines.append(f"| {r['set']} | {r['state']} | {r['depth']:.4f} | {r['fe_mdot']:.10f} "
                         f"| {r['peer_mdot']:.10f} | {r['mdot_diff']:.1e} | {r['holdup_diff']:.1e} "
                         f"| {r['fe_cells']} | {r['fe_estimate']:.1e} | {r['peer_nodes']} |")
        else:
            depth = f"{r['depth']:.4f}" if "depth" in r else ""
            fe = f"{r['fe_mdot']:.10f}" if "fe_mdot" in r else ""
            lines.append(f"| {r['set']} | {r['state']} | {depth} | {fe} | not compared: "
                         f"{r['reason']} | | | | | |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", help="comma-separated keys of the workbench's sets (default all)")
    args = ap.parse_args(argv)
    keys = args.sets.split(",") if args.sets else [s.key for s in SETS]
    params = make_parameters("smooth", "frictional-collisional", theta=15.0)
    states = [("holdup", HOLDUP)] + [(f"h/d {d:g}", d) for d in DEPTHS]
    t0 = time.perf_counter()
    rows = []
    for ws in (s for s in SETS if s.key in keys):
        t1 = time.perf_counter()
        print(f"{ws.key}: {ws.selection or 'the paper set'}", file=sys.stderr, flush=True)
        new = compare(ws, params, states, log=lambda s: print(s, file=sys.stderr, flush=True))
        for r in new:
            print("  " + (f"{r['state']}: h/d {r['depth']:.4f}, mdot* FE {r['fe_mdot']:.10f} "
                          f"({r['fe_cells']} cells) peer {r['peer_mdot']:.10f}, diff "
                          f"{r['mdot_diff']:.1e}"
                          if "mdot_diff" in r else f"{r['state']}: {r['reason']}"),
                  file=sys.stderr, flush=True)
        print(f"  ({time.perf_counter() - t1:.0f} s)", file=sys.stderr, flush=True)
        rows += new
    seconds = time.perf_counter() - t0
    write_block(REPORT, "numbers:closure-peer", section(rows, seconds),
                "## Closure sets against the collocation peer")
    OUT.write_text(json.dumps({"tol": TOL, "fe_tol": FE_TOL, "peer_tol": PEER_TOL,
                               "wall_time_s": seconds, "rows": rows}, indent=1) + "\n")
    bad = [r for r in rows if r.get("mdot_diff", 0.0) > TOL]
    print(f"closure_peer.py: {sum('mdot_diff' in r for r in rows)} of {len(rows)} states "
          f"compared, {len(bad)} beyond {TOL:g} ({seconds:.0f} s); wrote "
          f"{REPORT.relative_to(ROOT)}, {OUT.relative_to(ROOT)}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
