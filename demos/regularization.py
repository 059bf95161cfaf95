# # How the regularized Coulomb law approaches the locked (rigid-block) steady state
#
# ## What this demo shows
# Coulomb friction S_f = N_f sin(phi) sgn(gamma) is multivalued at gamma = 0, where a dense block
# moves rigidly.  granflow_fem regularizes it (docs/model.md §3) as
#
#     S_f = N_f sin(phi) gamma / sqrt(gamma^2 + eps^2),
#
# gamma = du~/dy~ the shear rate in units sqrt(g cos(theta)/d), the same at the wall with the slip
# velocity.  Inside a block that is locked in the exact theory, the regularized one creeps with a
# shear rate of order eps, so every steady quantity carries an O(eps) error.  The demo takes the
# Table 3 state (smooth plane, 15 deg, hold-up of h/d = 9.89 at eps = 1e-4) and lowers eps
# step by step to 1e-7, each time integrating the closed chute in time to its new steady state
# (the transient path needs no continuation through the stiff regularization), and reports
# mdot*, u_L*, u_sl*, T0* and the largest shear rate in the upper half of the layer (the block).
#
# Checked: the change of mdot* per decade of eps falls by a factor of about 10 (first order in eps),
# and the creep rate of the block falls with eps, while the shear layer at the plane keeps shearing.
# The extrapolated eps -> 0 values are the locked steady state of the discretized equations; the
# paper's explicit locked-flow solution (Appendix, with the Table-2 approximations) is printed
# beside them for comparison.
#
# Outputs: regularization.csv, regularization.png.  On CI (environment variable CI set) the sweep
# stops at eps = 1e-6.
#
# ## Implementation

# +
import csv
import os
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from granflow_fem.analytic import locked_flow
from granflow_fem.chute import Chute
from granflow_fem.dynamics import ChuteFlow
from granflow_fem.model import Discretization
from granflow_fem.params import make_parameters
from granflow_fem.timestep import StepPolicy

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
EPS = [1e-4, 3e-5, 1e-5, 3e-6, 1e-6] + ([] if CI else [3e-7, 1e-7])
KEYS = ("mdot", "u_surface", "u_slip", "T_base")
params = make_parameters("smooth", "frictional-collisional", theta=15.0)
t_start = time.perf_counter()

# -

# ## The Table 3 state at the default eps, then the closed chute relaxed at each smaller eps

# +
chute = Chute(params, Discretization(cells=200))   # at 100 cells eps = 1e-6 stalls the steps
chute.solve("depth", 9.89)
model = chute.model
flow = ChuteFlow(model)
rows = []
for eps in EPS:
    model.set_scalar("eps", eps)
    flow.reset()
    result = flow.run("bdf2", policy=StepPolicy(dt=1e-2), max_steps=2000)
    assert result.steady, f"eps = {eps:g}: {result.reason}"
    v = model.evaluate()
    prof = model.profiles()
    shear = np.gradient(prof["u"], prof["y"])                 # du~/dy~
    block = np.abs(shear[prof["y_over_h"] > 0.5]).max()
    rows.append(dict(eps=eps, **{k: v[k] for k in KEYS}, depth=v["depth"], block_shear=block,
                     base_shear=abs(shear[0]), steps=result.steps))
    print(f"eps = {eps:7.1e}: mdot* = {v['mdot']:.7f}  u_L* = {v['u_surface']:.7f}  u_sl* = "
          f"{v['u_slip']:.7f}  T0* = {v['T_base']:.7f}  block shear {block:.2e}  "
          f"({result.steps} steps)")

# -

# ## First order in eps: Richardson extrapolation of the last two to eps -> 0

# +
e = np.array([r["eps"] for r in rows])
limit = {k: rows[-1][k] - (rows[-2][k] - rows[-1][k]) * e[-1] / (e[-2] - e[-1]) for k in KEYS}
explicit = locked_flow(params, rows[-1]["depth"])
print("eps -> 0 (extrapolated):  " + "  ".join(f"{k} = {limit[k]:.6f}" for k in KEYS))
print("explicit locked flow (Appendix, Table-2 closures):  "
      + "  ".join(f"{k} = {explicit[k]:.6f}" for k in KEYS))
err = np.array([abs(r["mdot"] / limit["mdot"] - 1) for r in rows])
print("relative distance of mdot* from the limit: " + ", ".join(f"{x:.1e}" for x in err))

# -

# ## Results on disk

# +
OUT.mkdir(parents=True, exist_ok=True)
with open(OUT / "regularization.csv", "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
fig = Figure(figsize=(10, 4.2), layout="constrained")
a, b = fig.subplots(1, 2)
for k, label in (("mdot", r"$\dot m^*$"), ("u_surface", r"$u_L^*$"), ("u_slip", r"$u_{sl}^*$")):
    a.loglog(e[:-1], [abs(r[k] / limit[k] - 1) for r in rows[:-1]], "o-", label=label)
a.loglog(e, 10 * e, "k:", label=r"slope 1")
a.set_xlabel(r"regularization $\varepsilon$ (shear rate, units $(g\cos\theta/d)^{1/2}$)")
a.set_ylabel(r"relative distance from $\varepsilon \to 0$")
a.legend(fontsize=8)
b.loglog(e, [r["block_shear"] for r in rows], "s-", label="largest shear rate, upper half (block)")
b.loglog(e, [r["base_shear"] for r in rows], "^-", label="shear rate at the plane")
b.loglog(e, e, "k:", label=r"$\varepsilon$")
b.set_xlabel(r"$\varepsilon$")
b.set_ylabel(r"$|du^\sim/dy^\sim|$")
b.legend(fontsize=8)
fig.suptitle("Regularized Coulomb friction, smooth plane, 15 deg, Table 3 hold-up", fontsize=10)
fig.savefig(OUT / "regularization.png", dpi=130)
print(f"wrote {OUT / 'regularization.png'} and regularization.csv "
      f"({time.perf_counter() - t_start:.1f} s)")

# first order in eps: each decade of eps brings mdot* 5-20 times closer to the limit
ratio = err[:-3] / err[2:-1]                 # eps steps of a factor 10 (two table rows)
assert np.all((ratio > 5) & (ratio < 20)), ratio
assert rows[-1]["block_shear"] < rows[0]["block_shear"] / 10
# -
