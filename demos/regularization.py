# # The two Coulomb friction laws and their approach to exact locking (docs/model.md §3)
#
# ## What this demo shows
# Coulomb friction is multivalued at zero shear rate: below the yield stress N_f sin(phi) a dense
# block moves rigidly.  granflow_fem offers two smooth forms of the law:
#
# - ``--friction regularized``, the forward law S = f2 sqrt(T*) gamma + N_f sin(phi) gamma /
#   sqrt(gamma^2 + eps^2) with gamma = du~/dy~: a locked block creeps at a shear rate of order
#   eps, so every steady quantity carries an O(eps) error;
# - ``--friction inverse`` (the default), the law solved for the shear rate with the shear
#   stress S as an unknown field,
#
#       f2 sqrt(T*) gamma = smax(S - N_f sin phi) - smax(-S - N_f sin phi),
#       smax(x) = (x + sqrt(x^2 + delta^2)) / 2,   delta = eps (f1 T* + N_f),
#
#   where a locked block moves at O(delta^2): the error is O(eps^2).
#
# The demo takes the Table 3 state (smooth plane, 15 deg, h/d = 9.89) and lowers eps:
# the inverse law by Newton at the fixed hold-up from the state at the previous eps (eps = 1e-3
# to 1e-8), the regularized law by integrating the closed chute in time to its new steady state
# (eps = 1e-4 to 1e-6; Newton continuation in this law stalls at small eps).  It reports mdot*,
# u_L*, u_sl*, T0* and the largest shear rate in the locked block.
#
# Checked: the regularized law converges at first order (each decade of eps brings mdot* 5-20 times
# closer to the limit), the inverse law at second order (50-200 times per decade), both to the
# same eps -> 0 limit (within 1e-6), and the inverse law's block shears at less than 1e-6 of the
# rate at the plane at the default eps.
#
# Outputs: regularization.csv, regularization.png.  On CI (environment variable CI set) the
# regularized sweep stops at eps = 1e-5.
#
# ## Implementation

# Setup: the Table 3 hold-up, both laws on the default mesh (200 P2 cells).

# +
import csv
import math
import os
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from granflow_fem.chute.steady import SteadyStates
from granflow_fem.chute.transient import Transient
from granflow_fem.core.parameters import DEFAULT_EPS, make_parameters
from granflow_fem.solvers.timestep import StepPolicy

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
EPS_INVERSE = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]
EPS_REGULARIZED = [1e-4, 3e-5, 1e-5] + ([] if CI else [3e-6, 1e-6])
KEYS = ("mdot", "u_surface", "u_slip", "T_base")
t_start = time.perf_counter()


def observe(chute: SteadyStates, law: str, eps: float, steps: int = 0) -> dict:
    """The Table 3 quantities and the shear rates of the block (y/h > 0.5) and at the plane."""
    v = chute.model.evaluate()
    prof = chute.model.profiles()
    shear = np.gradient(prof["u"], prof["y"])                 # du~/dy~
    row = dict(law=law, eps=eps, **{k: v[k] for k in KEYS}, depth=v["depth"],
               block_shear=np.abs(shear[prof["y_over_h"] > 0.5]).max(),
               base_shear=abs(shear[0]), steps=steps)
    print(f"{law:>11} eps = {eps:7.1e}: mdot* = {v['mdot']:.9f}  u_L* = {v['u_surface']:.9f}  "
          f"u_sl* = {v['u_slip']:.9f}  T0* = {v['T_base']:.9f}  block shear "
          f"{row['block_shear']:.2e}")
    return row


# -

# The inverse law: Newton at the fixed depth h/d = 9.89 for each eps, from the previous state.

# +
inverse = SteadyStates(make_parameters(friction="inverse", eps=EPS_INVERSE[0]))
inverse.solve("depth", 9.89)
system, continuation = inverse.system("depth")
rows = []
for eps in EPS_INVERSE:
    inverse.model.set_scalar("eps", eps)
    continuation.solve_at(system.get(), 9.89)
    rows.append(observe(inverse, "inverse", eps))
limit = {k: rows[-1][k] for k in KEYS}         # eps = 1e-8: O(eps^2) error ~ 1e-13

# -

# The regularized law: the closed chute at the Table 3 hold-up relaxed in time at each eps.

# +
regular = SteadyStates(make_parameters(friction="regularized"))
regular.solve("depth", 9.89)
flow = Transient(regular.model)
for eps in EPS_REGULARIZED:
    regular.model.set_scalar("eps", eps)
    flow.reset()
    result = flow.run("bdf2", policy=StepPolicy(dt=1e-2), max_steps=2000)
    assert result.steady, f"regularized eps = {eps:g}: {result.reason}"
    rows.append(observe(regular, "regularized", eps, result.steps))


def distance(law: str, key: str = "mdot") -> tuple[np.ndarray, np.ndarray]:
    """eps and the relative distance of ``key`` from the inverse law's eps -> 0 limit."""
    sel = [r for r in rows if r["law"] == law]
    return (np.array([r["eps"] for r in sel]),
            np.array([abs(r[key] / limit[key] - 1.0) for r in sel]))


# -

# Orders: the regularized law extrapolated to eps -> 0 (first order) meets the inverse limit.

# +
reg = [r for r in rows if r["law"] == "regularized"]
e = np.array([r["eps"] for r in reg])
extrapolated = {k: reg[-1][k] - (reg[-2][k] - reg[-1][k]) * e[-1] / (e[-2] - e[-1]) for k in KEYS}
print("eps -> 0, inverse law at eps = 1e-8:      "
      + "  ".join(f"{k} = {limit[k]:.9f}" for k in KEYS))
print("eps -> 0, regularized law (Richardson):   "
      + "  ".join(f"{k} = {extrapolated[k]:.9f}" for k in KEYS))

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
for law, marker in (("inverse", "o-"), ("regularized", "s-")):
    eps, dist = distance(law)
    keep = dist > 0
    a.loglog(eps[keep], dist[keep], marker, label=rf"$\dot m^*$, {law}")
    sel = [r for r in rows if r["law"] == law]
    b.loglog([r["eps"] for r in sel], [r["block_shear"] for r in sel], marker,
             label=f"block (y/h > 0.5), {law}")
grid = np.array([1e-8, 1e-3])
a.loglog(grid, 30 * grid, "k:", label="slope 1")
a.loglog(grid, 600 * grid**2, "k--", label="slope 2")
a.axvline(DEFAULT_EPS["inverse"], color="0.7", lw=0.8)
a.set_xlabel(r"$\varepsilon$ (inverse: relative to the normal stress; regularized: shear rate)")
a.set_ylabel(r"relative distance from $\varepsilon \to 0$")
a.legend(fontsize=8)
a.text(1.2e-8, 3e-2, "inverse, eps <= 1e-6: changes below\nthe Newton tolerance (O(eps^2) < 1e-9)",
       fontsize=7, va="top")
b.axhline(rows[0]["base_shear"], color="0.5", lw=0.8, label="shear rate at the plane")
b.set_xlabel(r"$\varepsilon$")
b.set_ylabel(r"largest $|d\tilde u/d\tilde y|$ in the block")
b.legend(fontsize=8)
fig.suptitle("Coulomb friction laws, smooth plane, 15 deg, h/d = 9.89 (Table 3)", fontsize=10)
fig.savefig(OUT / "regularization.png", dpi=130)
print(f"wrote {OUT / 'regularization.png'} and regularization.csv "
      f"({time.perf_counter() - t_start:.1f} s)")

# -

# ## Checks

# +
_, d_reg = distance("regularized")
_, d_inv = distance("inverse")
ratio_reg = d_reg[:-2] / d_reg[2:]             # a factor 10 in eps (two rows apart)
assert np.all((ratio_reg > 5) & (ratio_reg < 20)), ratio_reg
ratio_inv = d_inv[:2] / d_inv[1:3]             # 1e-3 -> 1e-4 -> 1e-5
assert np.all((ratio_inv > 50) & (ratio_inv < 200)), ratio_inv
assert all(abs(extrapolated[k] / limit[k] - 1.0) < 1e-6 for k in KEYS), extrapolated
default = next(r for r in rows if r["law"] == "inverse" and r["eps"] == DEFAULT_EPS["inverse"])
assert default["block_shear"] < 1e-6 * default["base_shear"], default
assert math.isclose(default["mdot"], limit["mdot"], rel_tol=1e-9)
# -
