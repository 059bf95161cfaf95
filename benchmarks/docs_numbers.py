"""The benchmark numbers that README.md and docs/performance.md quote, rendered from the JSON the
benchmarks write, so that the prose cannot drift from the measurements.

Sources: ``benchmarks/results.json`` (``work_precision.py``, ``make bench``),
``benchmarks/friction.json`` (``friction_limit.py``, also run by ``make bench``) and
``benchmarks/sweep.json`` (``sweep_scaling.py``, ``make bench-sweep``).

A document holds a generated block between two marker comments, which Markdown renders as
nothing::

    <!-- numbers:NAME -->
    ...generated text...
    <!-- /numbers:NAME -->

``python benchmarks/docs_numbers.py`` rewrites every block of README.md and docs/*.md from the
JSON; ``--check`` rewrites nothing, lists the blocks whose text differs from what the JSON gives
(and markers that are unknown or unclosed) and exits 1 if there are any.  NAME is one of
``BLOCKS``; the same NAME may stand in several documents and renders the same there.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
import textwrap
from collections import Counter
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOURCES = {"results": "benchmarks/results.json", "friction": "benchmarks/friction.json",
           "sweep": "benchmarks/sweep.json"}
DOCUMENTS = ("README.md", "docs/*.md")
MARKER = re.compile(r"<!-- numbers:(?P<name>[\w-]+) -->\n(?P<body>.*?)"
                    r"<!-- /numbers:(?P=name) -->\n", re.S)
OPENING = re.compile(r"<!-- (/?)numbers:([\w-]+) -->")
TABLE3_KEYS = (("mdot", "mdot*"), ("u_surface", "u_L*"), ("u_slip", "u_sl*"), ("T_base", "T0*"))
EVENT_KEYS = ("fold_upper", "fold_lower", "mdot_max", "mdot_min")

Data = dict[str, object]
WIDTH = 96                       # the documents' line width


def para(text: str) -> str:
    """A paragraph wrapped at the documents' width."""
    return textwrap.fill(text, WIDTH, break_long_words=False, break_on_hyphens=False) + "\n"


def e(x: float, digits: int = 1) -> str:
    """``x`` in e-notation without the exponent's leading zero: 1.1e-7, not 1.1e-07."""
    mant, exp = f"{x:.{digits}e}".split("e")
    return f"{mant}e{int(exp)}"


def g(x: float, digits: int = 8) -> str:
    """``x`` to ``digits`` significant digits, trailing zeros kept."""
    return f"{x:#.{digits}g}".rstrip(".")


def tol(x: float) -> str:
    """A tolerance or eps as written on the command line: 1e-4, 0.5."""
    return e(x, 0) if x < 0.01 else f"{x:g}"


def span(values, fmt: Callable[[float], str] = lambda x: f"{x:.2f}") -> str:
    """'a-b' of the smallest and largest value ('a' when they print alike)."""
    lo, hi = fmt(min(values)), fmt(max(values))
    return lo if lo == hi else f"{lo}-{hi}"


def setting(cli: dict) -> str:
    """The label of a `granflow branch` row of results.json: its options beyond the defaults."""
    extra = cli["setting"].replace("--friction inverse", "").strip()
    return f"`{extra}`" if extra else f"defaults (P{cli['degree']}, {cli['cells']} cells)"


def inprocess(rows: list[dict], cli: dict) -> dict | None:
    """The in-process FE row of results.json's branch rows with the setting of a CLI row (the
    rule of work_precision.inprocess_row)."""
    want = ("package" if "--cells" not in cli["setting"]
            else f"P{cli.get('degree', 2)} {cli.get('cells')} cells")
    return next((r for r in rows if r["solver"] == "FE" and r["friction"] == cli["friction"]
                 and r["setting"].startswith(want)), None)


# --- the blocks -----------------------------------------------------------------------------
def table3(d: Data) -> str:
    t = d["friction"]["table3"]
    reg = t["regularized_by_eps"]["0.0001"]
    lines = ["| Table 3 (h/d = 9.89) | exact | defaults (200 cells) | error | "
             "regularized law, eps 1e-4 |", "|---|---|---|---|---|"]
    for key, label in TABLE3_KEYS:
        lines.append(f"| {label} | {g(t['exact'][key])} | {g(t['default'][key])} | "
                     f"{e(t['error_total'][key])} | {g(reg[key])} "
                     f"({e(t['regularized_default_error'][key])}) |")
    order = t["mesh_order"].values()
    return (para("The exact values are eps -> 0 and mesh -> 0 (Richardson over 200-1600 P2 "
                 f"cells, observed order {span(order, lambda x: f'{x:.2f}')}), from "
                 "`benchmarks/friction_limit.py` ([FRICTION.md](/benchmarks/FRICTION.md)):")
            + "\n" + "\n".join(lines) + "\n")


def fig7a(d: Data) -> str:
    f, t = d["friction"]["fig7a"], d["friction"]["table3"]
    x, reg = f["exact"], f["error_regularized"]
    inverse = {float(k.split()[1]): b for k, b in f["branches"].items()
               if k.startswith("inverse")}
    regular = [b["points"] for k, b in f["branches"].items() if k.startswith("regularized")]
    return para(f"Fig 7a (h/d 1 to 30): folds at h/d = {g(x['fold_upper'])} and "
            f"{g(x['fold_lower'])}, mdot* maximum {g(x['mdot_max'])} and minimum "
            f"{g(x['mdot_min'])} (exact), all within {e(max(f['error_default'].values()))} of "
            f"it with the defaults (the regularized law's lower fold is {e(reg['fold_lower'])} "
            f"off, its minimum {e(reg['mdot_min'])}). Halving eps moves Table 3 by at most "
            f"{e(max(t['halving_eps_moves'].values()))}. The continuation is indifferent to "
            f"eps: {span([b['points'] for b in inverse.values()], str)} points at every eps "
            f"from {tol(max(inverse))} to {tol(min(inverse))} (the regularized law: "
            f"{span(regular, str)}).")


def _auto_rows(d: Data) -> tuple[dict, dict, list[tuple[dict, dict | None]]]:
    R = d["results"]
    b = R["branch"]
    clis = [c for c in b["cli"] if "failed" not in c]
    return R["auto"]["timed"], b["bare_import"], [(c, inprocess(b["rows"], c)) for c in clis]


def auto(d: Data) -> str:
    R = d["results"]
    if "timed" not in R["auto"]:            # make bench without AUTO-07p
        return para(f"(`make bench` on {R['date']}: AUTO-07p was not run: "
                    f"{R['auto'].get('skipped', 'no result')}.)")
    a, bare, rows = _auto_rows(d)
    lines = ["| | setting | points | CPU [s] | / AUTO-07p | fold, extremum error |",
             "|---|---|---|---|---|---|",
             f"| AUTO-07p | NTST {a['ntst']}, NCOL 4 (two runs) | {a['points']} + "
             f"{a['points_mdot_run']} | {a['cpu_s']:.2f} | 1 | {e(a['fold_err'])}, "
             f"{e(a['extremum_err'])} |"]
    for c, inp in rows:
        lines.append(f"| granflow process | {setting(c)} | {c['points']} | {c['cpu_s']:.2f} | "
                     f"{c['cpu_s'] / a['cpu_s']:.2f} | {e(c['fold_err'])}, "
                     f"{e(c['extremum_err'])} |")
        if inp:
            lines.append(f"| granflow in-process | {setting(c)} | {inp['points']} | "
                         f"{inp['cpu_s']:.2f} | {inp['cpu_s'] / a['cpu_s']:.2f} | |")
    lines.append(f"| python | `import dolfinx` alone | | {bare['cpu_s']:.2f} | "
                 f"{bare['cpu_s'] / a['cpu_s']:.2f} | |")
    best = min(c["cpu_s"] for c, _ in rows) / a["cpu_s"]
    solve = min(inp["cpu_s"] for _, inp in rows if inp) / a["cpu_s"]
    verdict = "met" if best <= 0.5 else "missed"
    return ("\n".join(lines) + "\n\n" + para(
        (f"(`--fig7a` rerun on {R['fig7a_rerun']}" if "fig7a_rerun" in R
         else f"(`make bench` on {R['date']}") + f", 1-min load {R['load_side_by_side']:.2f} on "
        f"{R['cpus']} cores.) The goal of issue 12, at most half of AUTO-07p, is {verdict}: "
        f"the best process is {best:.2f}x AUTO and the solve itself {solve:.2f}x, while "
        f"`import dolfinx` alone is already {bare['cpu_s'] / a['cpu_s']:.2f}x."))


def cold_ratios(d: Data) -> str:
    rows = [r for r in d["results"]["cold_steady"]["rows"] if not r.get("failed")]
    cases = ", ".join(f"{r['plane']} {r['theory']} {r['theta']:g} deg" for r in rows)
    ratios = ", ".join(f"{r['ratio']:.2f}x" for r in rows)
    errors = ", ".join(e(r["error"]) for r in rows)
    return para(f"A cold `granflow steady --depth 9.89` process is {ratios} a bare `import "
                f"dolfinx` ({cases}; goal 2x); its mdot* is {errors} off a `--tol` solve of the "
                "same state.")


def sweep(d: Data) -> str:
    runs = d["sweep"]
    pairs = [(one, two) for one, two in zip(runs[::2], runs[1::2])
             if one["ranks"] == 1 and two["ranks"] == 2]
    speedups = [one["wall_s"] / two["wall_s"] for one, two in pairs]
    efficiency = [two["task_s"] / (2 * two["wall_s"]) for _, two in pairs]
    single = span([one["wall_s"] for one, _ in pairs], lambda x: f"{x:.0f}")
    return para(f"A sweep of {pairs[0][0]['tasks']} atlases on the default mesh ran "
            f"{span(speedups)}x faster on 2 ranks than on 1 ({len(pairs)} rounds of 1 rank and "
            f"2 ranks in turn, median {statistics.median(speedups):.2f}; `make bench-sweep`, "
            "[SWEEP.md](/benchmarks/SWEEP.md)). The ratio moves with this shared machine's speed "
            f"(the same sweep took {single} s on 1 rank); the scheduler's own efficiency is "
            f"{span(efficiency)}.")


def run(d: Data) -> str:
    R = d["results"]
    return para(
        "The numbers between marker comments here come from `benchmarks/results.json` of the "
        f"last `make bench` ({R['date']}, {R['machine']}, {R['cpus']} cores shared, 1-min load "
        f"{R['load_start']:.2f} at the start and {R['load_end']:.2f} at the end, "
        f"{R['runtime_s'] / 60:.0f} minutes), `benchmarks/friction.json` and "
        "`benchmarks/sweep.json`, through `benchmarks/docs_numbers.py`.")


def targets(d: Data) -> str:
    lines = ["| target | measured | met |", "|---|---|---|"]
    lines += [f"| {t['target']} | {t['measured']} | {'yes' if t['met'] else '**no**'} |"
              for t in d["results"]["targets"]]
    return "\n".join(lines) + "\n"


def cold(d: Data) -> str:
    c = d["results"]["cold_steady"]
    lines = [para(f"Against a bare `import dolfinx` process ({c['bare']['cpu_s']:.2f} s CPU); "
                  "mdot* against a `--tol` solve of the same state:"),
             "| plane | theory | theta | CPU [s] | / bare import | mdot* | error (reference tol) |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['plane']} | {r['theory']} | {r['theta']:g} | {r['cpu_s']:.2f} | "
              f"{r['ratio']:.2f} | {g(r['mdot'])} | {e(r['error'])} ({tol(r['reference_tol'])}) |"
              for r in c["rows"] if not r.get("failed")]
    return "\n".join(lines) + "\n"


def branch(d: Data) -> str:
    lines = ["| solver | law | setting | CPU [s] | points | fold error | extremum error |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['solver']} | {r['friction']} | {r['setting']} | {r['cpu_s']:.2f} | "
              f"{r['points']} | {e(r['fold_err'])} | {e(r['extremum_err'])} |"
              for r in d["results"]["branch"]["rows"]]
    return "\n".join(lines) + "\n"


def branch_tol(d: Data) -> str:
    lines = ["| --tol | cells | CPU [s] | error_estimate | fold, extremum error |",
             "|---|---|---|---|---|"]
    lines += [f"| {tol(float(c['setting'].split()[-1]))} | {c['cells']} | {c['cpu_s']:.2f} | "
              f"{e(c['error_estimate'])} | {e(c['fold_err'])}, {e(c['extremum_err'])} |"
              for c in d["results"]["branch"]["tol"] if "failed" not in c]
    return "\n".join(lines) + "\n"


def transient(d: Data) -> str:
    lines = ["| scheme | steps (rejected) | wall [s] | mdot* against the steady solve |",
             "|---|---|---|---|"]
    rows = d["results"]["transient"]["to_steady"]
    lines += [f"| {r['scheme']} | {r['steps']} ({r['rejected']}) | {r['wall_s']:.2f} | "
              f"{e(r['mdot_vs_steady'])} |" for r in rows]
    return (para("Closed chute at the Table 3 hold-up from rest, FE P2 100 cells, rtol = atol "
                 f"= {tol(rows[0]['tol'])}, until the RMS rate is below 1e-9:")
            + "\n" + "\n".join(lines) + "\n")


def function(where: str) -> str:
    """The function of a cProfile entry 'file.py:line(name)'."""
    return where.partition("(")[2].rstrip(")") or where


def profile(d: Data) -> str:
    out = []
    for name, rows in d["results"]["profile"].items():
        total = rows[0][2]
        top = ", ".join(f"`{function(where)}` {share:.0f} %" for where, _, _, share in rows[1:6])
        out.append(textwrap.fill(f"- {PROFILES.get(name, name)} ({total:.2f} s): {top}", WIDTH,
                                 subsequent_indent="  ", break_long_words=False,
                                 break_on_hyphens=False))
    return para("cProfile of the hot path (own time):") + "\n" + "\n".join(out) + "\n"


def steady(d: Data) -> str:
    r = next(r for r in d["results"]["steady_fe"] if r["solver"] == "FE P2"
             and r["cells"] == 200 and r["grading"] == 4 and r["friction"] == "inverse")
    return para(
        f"On the default mesh (P2, 200 cells, grading 4; mdot* error {e(r['mdot_err'])}) a "
        f"Newton solve from a nearby state takes {1e3 * r['warm_cpu_s']:.1f} ms CPU "
        f"({r['warm_its']} iterations), from the explicit locked-flow solution "
        f"(`analytic.locked_flow`) {1e3 * r['locked_cpu_s']:.1f} ms ({r['locked_its']} "
        f"iterations), and `SteadyStates.solve` from a thin layer {r['cold_cpu_s']:.2f} s.")


PROFILES = {"branch": "the Fig 7a branch, P2 200 cells", "steady_x50": "50 warm steady solves"}

BLOCKS: dict[str, Callable[[Data], str]] = {
    "table3": table3, "fig7a": fig7a, "auto": auto, "cold-ratios": cold_ratios, "steady": steady,
    "sweep": sweep, "run": run, "targets": targets, "cold": cold, "branch": branch,
    "branch-tol": branch_tol, "transient": transient, "profile": profile}


# --- rewriting and checking -----------------------------------------------------------------
def load(root: Path = ROOT) -> Data:
    return {key: json.loads((root / path).read_text()) for key, path in SOURCES.items()}


def documents(root: Path = ROOT) -> list[Path]:
    return sorted({p for pattern in DOCUMENTS for p in root.glob(pattern)})


def render(text: str, data: Data, prefix: str = "") -> tuple[str, list[str], list[str]]:
    """``text`` with every block regenerated, its links from the repository root made relative
    by ``prefix`` (the way from the document to the root); the blocks that changed; the markers
    that are unknown or not closed."""
    changed, errors = [], []
    blocks = Counter(m.group("name") for m in MARKER.finditer(text))
    markers = Counter(m.groups() for m in OPENING.finditer(text))
    errors += [f"numbers:{name}: {markers['', name]} opening and {markers['/', name]} closing "
               f"markers for {blocks[name]} blocks (each on a line of its own, in pairs)"
               for name in sorted({name for _, name in markers})
               if not markers["", name] == markers["/", name] == blocks[name]]

    def block(m: re.Match) -> str:
        name = m.group("name")
        if name not in BLOCKS:
            errors.append(f"numbers:{name} is not a block of benchmarks/docs_numbers.py")
            return m.group(0)
        body = BLOCKS[name](data).replace("](/", f"]({prefix}")
        if body != m.group("body"):
            changed.append(f"numbers:{name}")
        return f"<!-- numbers:{name} -->\n{body}<!-- /numbers:{name} -->\n"

    return MARKER.sub(block, text), changed, errors


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true",
                    help="rewrite nothing; list the blocks that drifted and exit 1 if any did")
    args = ap.parse_args(argv)
    data = load()
    failed = False
    for path in documents():
        text = path.read_text()
        name = path.relative_to(ROOT)
        new, changed, errors = render(text, data, "../" * (len(name.parts) - 1))
        for err in errors:
            print(f"{name}: {err}")
        if args.check:
            for block in changed:
                print(f"{name}: {block} differs from what the benchmarks' JSON gives; "
                      "run python benchmarks/docs_numbers.py")
        elif new != text:
            path.write_text(new)
            print(f"{name}: rewrote {', '.join(changed)}")
        failed |= bool(errors) or (args.check and bool(changed))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
