# # Figure 7 of Anderson & Jackson (1992): the frictional-collisional theory, smooth plane, 15 deg
#
# ## What this demo shows
# The frictional-collisional theory ($p_f = 1$) on the smooth plane of Table 1 at 15 degrees:
# the collisional stresses of figure 6 plus the frictional normal stress (14)
#
# $$
# N_f^* = \frac{Fr^* (\nu - \nu_{min})^p}{\cos\theta\,(\nu_0 - \nu)^n}, \qquad
# S_f = N_f^* \sin\phi \quad \text{(Coulomb)},
# $$
#
# also at the wall (17), with $N_f^* \tan\delta_w$ (the friction law:
# [model.md §3](../docs/model.md#3-the-friction-law)).  Panel (a): mdot* against h/d from
# h/d = 1 to 30.  The branch follows the collisional curve of figure 6 (grey) up to a local
# maximum of mdot*, falls along a short arc to a local minimum and then rises without bound.
# It is S-shaped in h/d too: it folds back at h/d = 6.856 and forward at 4.184, so between
# these depths there are
# three steady states, and continuation has to go round both turning points.  Panels (b)-(d):
# nu, u* and T* at the numbered points.  Before the maximum the layer shears throughout; beyond
# the minimum it is a dense block of nearly uniform nu sliding on a thin shear layer at the plane
# ("locked" flow, Appendix), whose T* falls exponentially upward from the plane (7d, (A13)).
#
# Checked:
# - folds at h/d = 6.856 and 4.184; mdot* maximum 5.954 (h/d = 6.847) and minimum 1.460
#   (h/d = 4.300): our own measurement (200 P2 cells; mesh-converged to 1e-6,
#   docs/verification.md).  The paper
#   gives no numbers for them; its text (section 4) describes exactly this shape;
# - below the maximum the curve coincides with the collisional one (paper: "coincide closely"):
#   while nu < nu_min everywhere there is no frictional stress, and mdot* agrees to 1e-6;
# - the Table 3 point h/d = 9.89 (one of the paper's numbered points): mdot* 4.058 in the paper;
# - at h/d >= 9.89 the shear is confined to the base: u* makes 90 % of its rise in y/h < 0.15.
#   (The paper says the transition is "virtually complete by the minimum"; here at the minimum
#   the layer is already dense, nu 0.53-0.56, but still shears over most of its depth.)
#
# Outputs: fig07.png, fig07_branch.csv, fig07_points.csv, fig07_points.xdmf/.h5.
# On CI (environment variable CI set) the branch stops at h/d = 12, on 100 cells.
#
# ## Implementation

# +
import os
import time
from pathlib import Path

import numpy as np

from granflow_fem.chute.branch import trace_branch
from granflow_fem.io import figures
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
DISC = Discretization(cells=100) if CI else Discretization()   # CI: 100 P2 cells
THETA, UPPER = 15.0, (12.0 if CI else 30.0)
# numbered points: (depth, folds passed) picks an arc of the S; "max"/"min" the located extrema
MARKS = [2.0, 4.0, "max", (5.5, 1), "min", 9.89] + ([] if CI else [20.0, 30.0])
PAPER_TABLE3_MDOT = 4.058


def shear_layer(profiles: dict) -> float:
    """y/h where u* has made 90 % of its rise from the plane (Y_L of Table 3)."""
    rise = profiles["u_star"] - profiles["u_star"][0]
    return float(profiles["y_over_h"][(rise >= 0.9 * rise[-1]).argmax()])


# -

# ## The frictional-collisional branch, and the collisional one below its maximum

# +
params = make_parameters("smooth", "frictional-collisional", theta=THETA)
t0 = time.perf_counter()
chute = SteadyStates(params, DISC)
branch = trace_branch(chute, 1.0, UPPER, marks=MARKS, ds_max=0.3,
                              stability=True)
PROBE = [2.0, 4.0]                  # numbered points where the two theories are compared
collisional = trace_branch(SteadyStates(params.replace(p_f=0.0), DISC), 1.0, 7.0,
                                   marks=PROBE, ds_max=0.3)
elapsed = time.perf_counter() - t0

folds = [e["depth"] for e in branch.events_of("fold")]
(peak,), (trough,) = branch.events_of("max"), branch.events_of("min")
print(f"Figure 7: frictional-collisional theory, smooth plane, {THETA} deg, h/d 1..{UPPER:g} "
      f"({len(branch)} points, {chute.model.disc.cells} P{chute.model.disc.degree} cells, "
      f"{elapsed:.1f} s with the collisional comparison)")
print(f"  folds in h/d: {', '.join(f'{f:.4f}' for f in folds)}   (asserted: 6.856, 4.184 +- 2e-3)")
print(f"  mdot* maximum {peak['mdot']:.4f} at h/d = {peak['depth']:.4f}, minimum "
      f"{trough['mdot']:.4f} at h/d = {trough['depth']:.4f}   (asserted: 5.954, 1.460 +- 2e-3)")

# below the maximum: the same curve as the collisional theory (while nu < nu_min, N_f = 0)
fc = {mk.spec: mk for mk in branch.marks}
gap = np.array([abs(fc[d].values["mdot"] / mk.values["mdot"] - 1)
                for d, mk in zip(PROBE, collisional.marks)])
print("  below the maximum, |mdot* frictional-collisional / collisional - 1| at h/d = "
      + ", ".join(f"{d:g}: {g:.1e} (max nu {fc[d].profiles['nu'].max():.3f})"
                  for d, g in zip(PROBE, gap)))

table3 = next(mk for mk in branch.marks if mk.spec == 9.89)
print(f"  h/d = 9.89: mdot* = {table3.values['mdot']:.4f} (paper, Table 3: {PAPER_TABLE3_MDOT}; "
      f"{100 * (table3.values['mdot'] / PAPER_TABLE3_MDOT - 1):+.2f} %)")
for mk in branch.marks:
    p = mk.profiles
    v = mk.values
    print(f"  point {mk.number} ({mk.spec}): h/d = {v['depth']:7.3f}  mdot* = {v['mdot']:7.4f}"
          f"  nu range {p['nu'].min():.3f}-{p['nu'].max():.3f}  u_sl* = {v['u_slip']:.3f}"
          f"  u_L* = {v['u_surface']:.3f}  shear layer y/h < {shear_layer(p):.3f}"
          f"  T*(plane) = {p['T'][0]:.4f}")
print("  paper (section 4, figure 7): below the maximum the curve and profiles coincide with the "
      "collisional ones; the short descending arc is the transition to a dense block sliding on "
      "a thin shear layer, complete by the minimum; beyond it mdot* grows with the depth of the "
      "block; T* increases exponentially downward from the surface")

# -

# ## Linear stability with the hold-up fixed (closed chute): rightmost eigenvalue per point

# +
branch.report_stability()        # checks: it changes exactly where the hold-up turns

# -

# ## Outputs

# +
OUT.mkdir(parents=True, exist_ok=True)
fig = figures.branch_figure(
    branch, f"Frictional-collisional theory, smooth plane, {THETA:g}$^\\circ$ "
    "(Anderson & Jackson 1992, figure 7)",
    extra_curves=[(collisional.depth, collisional.mdot,
                   dict(color="0.75", lw=4, zorder=1, label="collisional (figure 6)"))],
    zoom=(3.5, 7.5, 1.0, 6.5))
ax = fig.axes[0]
ax.plot(table3.values["depth"], PAPER_TABLE3_MDOT, "kx", label="paper, Table 3 ($h/d$ = 9.89)")
ax.legend(fontsize=8, loc="upper left")
png = figures.save(fig, OUT / "fig07.png")
figures.write_branch_csv(OUT / "fig07_branch.csv", branch,
                         extra={"growth_rate": branch.values["growth_rate"],
                                "stable": branch.verdicts})
figures.write_marks(OUT / "fig07_points", branch)
print(f"wrote {png}, fig07_branch.csv, fig07_points.csv, fig07_points.xdmf in {OUT}")

# -

# ## Checks

# +
assert len(folds) == 2 and abs(folds[0] - 6.856) < 2e-3 and abs(folds[1] - 4.184) < 2e-3, folds
assert abs(peak["mdot"] - 5.954) < 2e-3 and abs(trough["mdot"] - 1.460) < 2e-3
assert gap.max() < 1e-6, "below the maximum the curve leaves the collisional one"
assert abs(table3.values["mdot"] / PAPER_TABLE3_MDOT - 1) < 0.02, "Table 3 mdot* off by > 2 %"
locked = [mk for mk in branch.marks if mk.values["depth"] >= 9.0]
assert locked and all(shear_layer(mk.profiles) < 0.15 for mk in locked), "no locked flow"
assert np.all(np.diff(branch.mdot[branch.depth > 8.0]) > 0), "mdot* not rising beyond h/d = 8"
# -
