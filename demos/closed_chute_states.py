# # A closed chute with three steady states: where a flow ends depends on how it starts
#
# ## What this demo shows
# On the smooth plane at 15 degrees the frictional-collisional branch of Fig 7a is not monotone in
# the hold-up H (mass per unit area / rho_p d): H rises to 3.48 near h/d = 6.8, falls to 2.31
# near h/d = 4.19 and rises again (docs/model.md §6).  A closed chute keeps H fixed, so for
# 2.31 < H < 3.48 it has three steady states: a fast, dilute, shearing flow; a slow, dense
# "locked" flow sliding on a thin shear layer; and between them a state that is unstable (its
# rightmost eigenvalue sigma > 0, from the pencil (J, M) of the same residual).
#
# At H = 3 the demo locates the three states, computes their stability, and integrates the
# transient equations (docs/model.md §5a, adaptive BDF2) from four initial states:
# - rest (u~ = 0, T* = 1e-3): the layer starts to slide as a block and ends on the locked state;
# - a hot, agitated layer (u~ = 0, T* = 3, nu from the normal balance): it ends on the fast
#   shearing state (at T* = 1 it still ends locked);
# - the unstable state plus or minus a small perturbation: it leaves, one way to each stable state.
# Each run is declared steady when the RMS rate |dX/dt~| < 1e-9; its end is checked against the
# located states (mdot* to 1e-6).  The perturbation runs cap the step at dt~ = 2: implicit steps
# much longer than 1/sigma would damp the growing mode and hide the instability.
#
# Outputs: closed_chute_states.png (trajectories in the (h/d, mdot*) plane over the steady branch,
# unstable part dashed), closed_chute_states.csv (the runs), closed_chute_states.json (states,
# growth rates, where each run ended).  On CI (environment variable CI set) the mesh is coarser.
#
# ## Implementation

# +
import json
import os
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from granflow_fem.chute.steady import SteadyStates
from granflow_fem.solvers.continuation import Point
from granflow_fem.chute.transient import Transient, branch_stability
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters
from granflow_fem.solvers.timestep import StepPolicy

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
H = 3.0
PERTURBATION = 1e-4
disc = Discretization(cells=100 if CI else 200)
params = make_parameters("smooth", "frictional-collisional", theta=15.0)
t_start = time.perf_counter()

# -

# ## The steady branch and its stability with H fixed

# +
chute = SteadyStates(params, disc)
model = chute.model
depth_system, _ = chute.system("depth")
points = [p for p in chute.branch(1.0, 9.0) if isinstance(p, Point)]
flow = Transient(model)
growth = np.array([s[0].real for s in branch_stability(flow, depth_system.set,
                                                       [p.X for p in points], nev=2)])
branch = {k: np.array([p.values[k] for p in points]) for k in ("depth", "holdup", "mdot")}

# -

# ## The three steady states at H: Newton at fixed H from the branch points around each crossing

# +
h_system, h_continuation = chute.system("H")
states = []
for i in np.flatnonzero(np.diff(np.sign(branch["holdup"] - H))):
    depth_system.set(points[i].X)
    point = h_continuation.solve_at(h_system.get(), H)
    sigma = flow.growth_rates(nev=2)[0].real
    states.append(dict(depth=point.values["depth"], mdot=point.values["mdot"],
                       growth_rate=sigma, stable=bool(sigma < 0), X=point.X))
assert len(states) == 3, f"expected three steady states at H = {H}, found {len(states)}"
print(f"closed chute, H = {H}: steady states (h/d, mdot*, growth rate):")
for s in states:
    print(f"  h/d = {s['depth']:.4f}  mdot* = {s['mdot']:.4f}  sigma = {s['growth_rate']:+.4f}  "
          f"({'stable' if s['stable'] else 'UNSTABLE'})")
fast, middle, locked = sorted(states, key=lambda s: -s["mdot"])
assert fast["stable"] and locked["stable"] and not middle["stable"]


# -

# ## Transient runs from four initial states

# +
def hot() -> None:
    # nu must satisfy the (algebraic) normal balance: an inconsistent start such as nu = 0.3
    # cannot take a first step of 1e-3 (Newton fails down to dt_min)
    flow.rest(H, T=3.0)


def perturbed(sign: float):
    def start() -> None:
        h_system.set(middle["X"])
        noise = np.random.default_rng(1).standard_normal(h_system.n)
        model.w.x.array[: h_system.n] += sign * PERTURBATION * noise
        flow.reset()
    return start


runs = {"rest": (lambda: flow.rest(H), 1e6), "hot": (hot, 1e6),
        "unstable state + perturbation": (perturbed(+1.0), 2.0),
        "unstable state - perturbation": (perturbed(-1.0), 2.0)}
trajectories, ends = {}, {}
for name, (start, dt_max) in runs.items():
    start()
    path = []
    result = flow.run("bdf2", policy=StepPolicy(dt=1e-3, dt_max=dt_max),
                      on_step=lambda rec: path.append(
                          (rec.t, *(model.evaluate()[k] for k in ("depth", "mdot")))))
    end = flow.observe()
    target = min(states, key=lambda s: abs(s["mdot"] - end["mdot"]))
    which = "fast" if target is fast else "locked" if target is locked else "unstable"
    trajectories[name] = np.array(path)
    ends[name] = dict(end_state=which, depth=end["depth"], mdot=end["mdot"],
                      t_final=result.t_final, steps=result.steps, steady=result.steady,
                      mdot_error=abs(end["mdot"] / target["mdot"] - 1))
    print(f"  from {name:<31}: {result.steps:4d} steps to t~ = {result.t_final:9.1f}, "
          f"ends on the {which} state (mdot* {end['mdot']:.6f}, off by "
          f"{ends[name]['mdot_error']:.1e})")

# -

# ## Results on disk

# +
OUT.mkdir(parents=True, exist_ok=True)
with open(OUT / "closed_chute_states.csv", "w") as f:
    f.write("run,t,depth,mdot\n")
    for name, path in trajectories.items():
        f.writelines(f"{name},{t:.10g},{d:.10g},{m:.10g}\n" for t, d, m in path)
with open(OUT / "closed_chute_states.json", "w") as f:
    json.dump({"holdup": H, "states": [{k: v for k, v in s.items() if k != "X"} for s in states],
               "runs": ends}, f, indent=1)

fig = Figure(figsize=(7.5, 5.2), layout="constrained")
ax = fig.add_subplot()
stable = growth < 0
for seg in np.split(np.arange(len(stable)), np.flatnonzero(np.diff(stable.astype(int))) + 1):
    seg = np.r_[seg, seg[-1] + 1] if seg[-1] + 1 < len(stable) else seg
    ax.plot(branch["depth"][seg], branch["mdot"][seg], "k", lw=1.4,
            ls="-" if stable[seg[0]] else "--")
ax.plot([], [], "k-", label="steady branch (stable with H fixed)")
ax.plot([], [], "k--", label="steady branch (unstable with H fixed)")
colors = dict(zip(runs, ("tab:brown", "tab:red", "tab:blue", "tab:green")))
for name, path in trajectories.items():
    ax.plot(path[:, 1], path[:, 2], color=colors[name], lw=1, label=f"from {name}")
    ax.plot(path[0, 1], path[0, 2], "o", color=colors[name], ms=4)
for s in states:
    ax.plot(s["depth"], s["mdot"], "o" if s["stable"] else "x", color="k", ms=9,
            mfc="none" if s["stable"] else None)
ax.set_xlabel(r"depth $h/d$")
ax.set_ylabel(r"$\dot m^* = \dot m/\rho_p (g d^3)^{1/2}$")
ax.set_title(f"Closed chute, smooth plane, 15 deg, hold-up H = {H:g}: three steady states "
             "(circles stable, cross unstable)", fontsize=9)
ax.set_xlim(1, 9)
ax.set_ylim(0, 7)
fig.legend(handles=ax.get_legend_handles_labels()[0], fontsize=8, loc="outside lower center",
           ncol=3)                    # below the axes: the trajectories fill the plane
fig.savefig(OUT / "closed_chute_states.png", dpi=130)
print(f"wrote {OUT / 'closed_chute_states.png'}, closed_chute_states.csv/.json "
      f"({time.perf_counter() - t_start:.1f} s)")

assert ends["rest"]["end_state"] == "locked" and ends["hot"]["end_state"] == "fast"
assert {ends[k]["end_state"] for k in runs if "perturbation" in k} == {"fast", "locked"}
assert all(e["steady"] and e["mdot_error"] < 1e-6 for e in ends.values())
# -
