# # Figure 9 of Anderson & Jackson (1992): from the collisional to the frictional-collisional theory
#
# ## What this demo shows
# Every frictional stress (the normal stress N_f* of (14), its Coulomb shear N_f* sin(phi) and
# the wall friction N_f* tan(delta)) is multiplied by p_f: p_f = 0 is the collisional theory
# (figure 6a), p_f = 1 the frictional-collisional theory (figure 7a).  The paper superimposes the
# mdot*-h/d curves for p_f = 0, 1e-15, 1e-6, 1e-2 and 1 (smooth plane, 15 deg).  Its findings
# (section 4): at small depths all curves coincide with the collisional one; each curve with
# p_f > 0 breaks away from it, drops below it, passes a minimum and then rises monotonically; the
# breakaway moves to smaller depths as p_f grows; and however small p_f, the curve breaks away
# before the collisional curve reaches mdot* = 0.
#
# Checked: the same (the breakaway is taken as the first fold in h/d, where the curve turns back;
# all the curves with p_f > 0 fold twice here).  The paper gives no numbers for figure 9.
#
# Outputs: fig09.png, fig09_branches.csv (p_f, the branch columns), fig09_events.csv.
# 100 P2 cells (60 on CI, where the curves stop at h/d = 22, with the default step).
#
# ## Implementation

# +
import os
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from granflow_fem.chute.branch import trace_branch
from granflow_fem.io import figures
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
THETA, UPPER = 15.0, (22.0 if CI else 30.0)
P_F = [0.0, 1e-15, 1e-6, 1e-2, 1.0]
DS_MAX = None if CI else 0.4
DISC = Discretization(cells=60 if CI else 100)   # folds within 1e-5 of 200 cells

# -

# ## One branch per p_f; one model each (p_f is an R-space scalar, but the chute keeps its

# +
# continuation state, so separate chutes keep the runs independent)
branches = {}
t0 = time.perf_counter()
for p_f in P_F:
    params = make_parameters("smooth", theta=THETA, p_f=p_f)
    # at p_f = 1e-6 the two folds are 0.02 apart in h/d (11.506, 11.487): the step control
    # resolves them by the branch's curvature there
    branches[p_f] = trace_branch(SteadyStates(params, DISC), 1.0, UPPER, marks=[2.0],
                                         ds_max=DS_MAX)
elapsed = time.perf_counter() - t0

coll = branches[0.0]
print(f"Figure 9: p_f from 0 to 1, smooth plane, {THETA} deg, h/d 1..{UPPER:g} "
      f"({DISC.cells} P{DISC.degree} cells, {elapsed:.1f} s for the five branches)")
print(f"  p_f = 0 (collisional): max mdot* {coll.events_of('max')[0]['mdot']:.4f}, "
      f"mdot* -> 0 at h/d = {coll.end_depth:.3f}")
summary = []
for p_f in P_F[1:]:
    b = branches[p_f]
    folds = b.events_of("fold")
    (low,) = b.events_of("min")
    rising = b.mdot[low["index"] + 1:]                # the branch beyond its minimum
    gap = abs(b.marks[0].values["mdot"] / coll.marks[0].values["mdot"] - 1)
    summary.append((p_f, folds[0]["depth"], folds[0]["mdot"], low["depth"], low["mdot"], gap,
                    bool(rising.size and np.all(np.diff(rising) > 0))))
    print(f"  p_f = {p_f:g}: folds at h/d = "
          + ", ".join(f"{f['depth']:.3f} (mdot* {f['mdot']:.3f})" for f in folds)
          + f"; minimum mdot* {low['mdot']:.4f} at h/d = {low['depth']:.3f}; at h/d = 2 "
          f"|mdot*/collisional - 1| = {gap:.1e}; end h/d = {b.depth[-1]:.2f}, "
          f"mdot* = {b.mdot[-1]:.3f}")

# -

# ## The figure: all five curves, and a zoom on the breakaways

# +
OUT.mkdir(parents=True, exist_ok=True)
fig = Figure(figsize=(11, 4.8), layout="constrained")
a, z = fig.subplots(1, 2)
styles = {0.0: dict(color="k", lw=2.0), 1e-15: dict(color="C0"), 1e-6: dict(color="C1"),
          1e-2: dict(color="C2"), 1.0: dict(color="C3")}
for ax in (a, z):
    for p_f, b in branches.items():
        label = "$p_f$ = 0 (collisional)" if p_f == 0 else (
            "$p_f$ = 1 (frictional-collisional)" if p_f == 1 else f"$p_f$ = {p_f:g}")
        figures.plot_branch(ax, b.depth, b.mdot, label=label, **styles[p_f])
a.legend(fontsize=8, loc="upper left")
a.set_title("(a) mdot* against depth", loc="left", fontsize=10)
z.set_xlim(3.0, 21.0)
z.set_ylim(0.0, 11.0)
z.set_title("(b) the breakaways from the collisional curve", loc="left", fontsize=10)
fig.suptitle(f"Frictional stresses scaled by $p_f$, smooth plane, {THETA:g}$^\\circ$ "
             "(Anderson & Jackson 1992, figure 9)")
png = figures.save(fig, OUT / "fig09.png")
with open(OUT / "fig09_branches.csv", "w") as f:
    f.write("p_f," + ",".join(figures.BRANCH_COLUMNS) + "\n")
    for p_f, b in branches.items():
        for i in range(len(b)):
            f.write(f"{p_f:g}," + ",".join(f"{b.values[k][i]:.10g}" for k in
                                            figures.BRANCH_COLUMNS) + "\n")
with open(OUT / "fig09_events.csv", "w") as f:
    f.write("p_f,kind,depth,mdot,holdup\n")
    for p_f, b in branches.items():
        f.writelines(f"{p_f:g},{e['kind']},{e['depth']:.10g},{e['mdot']:.10g},"
                     f"{e['holdup']:.10g}\n" for e in b.events)
print(f"wrote {png}, fig09_branches.csv, fig09_events.csv in {OUT}")

# -

# ## Checks (section 4)

# +
breakaway = [s[1] for s in summary]
print("  breakaway (first fold) h/d for p_f = 1e-15, 1e-6, 1e-2, 1: "
      + ", ".join(f"{d:.3f}" for d in breakaway) + f"; the collisional curve ends at "
      f"{coll.end_depth:.3f}")
assert all(s[5] < 1e-6 for s in summary), "the curves differ at small depth"
assert np.all(np.diff(breakaway) < 0), "the breakaway does not move to smaller depths with p_f"
assert all(s[1] < coll.end_depth and s[2] > 0.1 for s in summary), \
    "a curve does not break away before the collisional one reaches mdot* = 0"
assert all(s[4] < s[2] for s in summary), "no minimum below the breakaway"
assert all(s[6] for s in summary), "mdot* does not rise monotonically beyond the minimum"
# -
