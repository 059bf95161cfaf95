# # Figure 8 of Anderson & Jackson (1992): normal stress profiles, smooth plane, 15 degrees
#
# ## What this demo shows
# The normal stress on planes parallel to the chute, in units of rho_p g d cos(theta), against
# y/h, at the numbered points of figures 6(a) and 7(a) (the same points as fig06_collisional.py
# and fig07_frictional.py):
#
# (a) the collisional theory: the kinetic + collisional stress f1(nu) T* is the whole normal
#     stress and balances the overburden, f1 T* = H (1 - xi) + W (model.md §5a; xi = m/M), i.e.
#     A int_Y^1 nu dY + W (A1): nearly linear in y/h, bent only by the density variation;
# (b) the frictional-collisional theory, kinetic + collisional part f1(nu) T*;
# (c) the frictional-collisional theory, frictional part N_f*(nu) of (14).
#
# Checked (section 4): in (a) the stress is the overburden; at large depth (locked flow) the
# frictional part carries most of the load in the block and grows linearly with depth, and near
# the plane it falls while the collisional part rises (the shear layer).
#
# Outputs: fig08.png, fig08_points.csv (per point: h/d, mdot*, stress at the plane and mid-depth),
# fig08_collisional.csv/.xdmf/.h5 and fig08_frictional.csv/.xdmf/.h5 (the numbered points and
# their profiles, Time = point number).
# On CI the frictional-collisional branch stops at h/d = 21 (its last numbered point h/d = 20),
# on 100 cells.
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
from granflow_fem.physics.closures import LUN_JOHNSON_JACKSON
from granflow_fem.core.parameters import make_parameters

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
DISC = Discretization(cells=100) if CI else Discretization()   # CI: 100 P2 cells
THETA = 15.0
MARKS_6 = [1.5, 4.0, 8.0, "max", 14.0, 16.0, "end"]                     # as fig06_collisional
MARKS_7 = [2.0, 4.0, "max", (5.5, 1), "min", 9.89, 20.0] + ([] if CI else [30.0])   # fig07
UPPER_7 = 21.0 if CI else 30.0

# -

# ## The two branches with their numbered points

# +
t0 = time.perf_counter()
coll_params = make_parameters("smooth", "collisional", theta=THETA)
coll = trace_branch(SteadyStates(coll_params, DISC), 1.0, 30.0, marks=MARKS_6, ds_max=0.3)
fric_params = make_parameters("smooth", "frictional-collisional", theta=THETA)
fric = trace_branch(SteadyStates(fric_params, DISC), 1.0, UPPER_7, marks=MARKS_7, ds_max=0.3)
elapsed = time.perf_counter() - t0
nu0 = fric_params.nu0


def overburden(values: dict, p: dict) -> np.ndarray:
    """H (1 - xi) + W(nu_s): the weight above each point (A1)."""
    W = LUN_JOHNSON_JACKSON.surface_load(p["nu"][-1], nu0, fric_params.k_surface)
    return values["holdup"] * (1.0 - p["xi"]) + W


print(f"Figure 8: normal stress, smooth plane, {THETA} deg ({elapsed:.1f} s for both branches)")
print("  (a) collisional theory: stress / overburden - 1 (max over the layer), and the largest "
      "departure from a straight line in y/h, relative to the plane value")
worst_balance = 0.0
for mk in coll.marks:
    p, v = mk.profiles, mk.values
    n = p["normal_stress_collisional"]
    balance = np.max(np.abs(n / overburden(v, p) - 1))
    line = n[0] * (1 - p["y_over_h"]) + n[-1] * p["y_over_h"]
    worst_balance = max(worst_balance, balance)
    print(f"    point {mk.number}: h/d = {v['depth']:7.3f}  N(plane) = {n[0]:7.3f}  "
          f"balance {balance:.1e}  non-linearity {np.max(np.abs(n - line)) / n[0]:.3f}")
print("  (b, c) frictional-collisional: at the plane and at y/h = 0.5, collisional + kinetic and "
      "frictional parts")
rows = []
for mk in fric.marks:
    p, v = mk.profiles, mk.values
    nc, nf = p["normal_stress_collisional"], p["normal_stress_frictional"]
    mid = int(np.searchsorted(p["y_over_h"], 0.5))
    share = nf[mid] / (nc[mid] + nf[mid])
    rows.append((mk.number, v["depth"], v["mdot"], nc[0], nf[0], nc[mid], nf[mid]))
    print(f"    point {mk.number}: h/d = {v['depth']:7.3f}  plane: {nc[0]:7.3f} + {nf[0]:7.3f}   "
          f"mid-depth: {nc[mid]:7.3f} + {nf[mid]:7.3f} (frictional share {share:.3f})")

# the deepest locked layer: frictional part linear in depth through the block
deep = fric.marks[-1]
p = deep.profiles
nc, nf = p["normal_stress_collisional"], p["normal_stress_frictional"]
block = (p["y_over_h"] > 0.35) & (p["y_over_h"] < 0.95)
fit = np.polyfit(p["y_over_h"][block], nf[block], 1)
linearity = np.max(np.abs(np.polyval(fit, p["y_over_h"][block]) - nf[block])) / nf[block].max()
peak_f = p["y_over_h"][np.argmax(nf)]
print(f"  deepest point {deep.number} (h/d = {deep.values['depth']:.2f}): frictional part in "
      f"0.35 < y/h < 0.95 departs from a straight line by {linearity:.2e} of its largest value; "
      f"it peaks at y/h = {peak_f:.3f} and falls to {nf[0]:.2f} at the plane, where the "
      f"collisional part is {nc[0]:.2f} ({nc[block][0]:.3f} at y/h = 0.35)")

# -

# ## The figure

# +
OUT.mkdir(parents=True, exist_ok=True)
fig = Figure(figsize=(13, 4.6), layout="constrained")
a, b, c = fig.subplots(1, 3, sharey=True)
figures.plot_profiles(a, coll.marks, "normal_stress_collisional", legend=True, label_y=0.0)
figures.plot_profiles(b, fric.marks, "normal_stress_collisional", legend=True, label_y=0.0)
figures.plot_profiles(c, fric.marks, "normal_stress_frictional", label_y=0.0)
a.set_xlabel(figures.LABELS["normal_stress"])
a.set_title("(a) collisional theory, points of 6(a)", loc="left", fontsize=10)
b.set_title("(b) frictional-collisional, points of 7(a):\n     collisional + kinetic part",
            loc="left", fontsize=10)
c.set_title("(c) frictional-collisional, points of 7(a):\n     frictional part", loc="left",
            fontsize=10)
b.set_ylabel("")
c.set_ylabel("")
fig.suptitle(f"Normal stress, smooth plane, {THETA:g}$^\\circ$ (Anderson & Jackson 1992, "
             "figure 8)")
png = figures.save(fig, OUT / "fig08.png")
with open(OUT / "fig08_points.csv", "w") as f:
    f.write("theory,point,depth,mdot,N_plane,N_mid\n")
    for mk in coll.marks:
        n = mk.profiles["normal_stress_collisional"]
        mid = int(np.searchsorted(mk.profiles["y_over_h"], 0.5))
        f.write(f"collisional,{mk.number},{mk.values['depth']:.10g},{mk.values['mdot']:.10g},"
                f"{n[0]:.10g},{n[mid]:.10g}\n")
    f.write("theory,point,depth,mdot,Nc_plane,Nf_plane,Nc_mid,Nf_mid\n")
    for r in rows:
        f.write("frictional-collisional," + ",".join(f"{x:.10g}" for x in r) + "\n")
figures.write_marks(OUT / "fig08_collisional", coll)
figures.write_marks(OUT / "fig08_frictional", fric)
print(f"wrote {png}, fig08_points.csv, fig08_collisional.xdmf, fig08_frictional.xdmf in {OUT}")

# -

# ## Checks

# +
assert worst_balance < 1e-3, "(a): the normal stress does not balance the overburden"
deep_share = rows[-1][6] / (rows[-1][5] + rows[-1][6])
assert deep.values["depth"] > 20.0 - 1e-6 and deep_share > 0.95, \
    "locked block not carried by friction"
assert linearity < 0.03, "the frictional stress of the block is not linear in depth"
assert nf[0] < nf.max() and nc[0] > 5 * nc[block][0], "no collisional shear layer at the plane"
assert all(r[4] == 0.0 and r[6] == 0.0 for r in rows[:2]), "friction in the thin, loose layers"
# -
