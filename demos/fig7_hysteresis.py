"""Hysteresis of the fed chute: the jumps in depth predicted in section 4 of Anderson & Jackson.

What this shows
---------------
The frictional-collisional theory on the smooth plane at 15 degrees has an S-shaped steady
branch (Fig 7a): between the local maximum of the mass flow rate, mdot* = 5.95, and its local
minimum, 1.46, three steady states share each flow rate.  A chute fed at a controlled rate
(docs/model.md §5c) obeys

    dH/dt~ = (mdot_feed - mdot*(t~)) / L~,

with the hold-up H an unknown, so that a steady state is stable only where mdot* rises with H:
the middle arc between the two extrema is unstable.  Raising the feed slowly, the layer follows
the shallow arc up to the maximum and then has nowhere to go but up: it jumps to the deep
("locked") arc.  Lowering the feed again, it follows the deep arc down to the minimum and
jumps back to the shallow arc.  Both jumps happen at an extremum of mdot* on the steady branch,
so the depth traces a hysteresis loop whose ends are the two extrema, not the folds in h/d.

The demo (1) traces the steady branch by continuation and computes the rightmost eigenvalue of
every point for the fed chute (SLEPc, the pencil of the same residual), (2) integrates the fed
chute in time (adaptive BDF2) while the feed rate is ramped up through the maximum and down
through the minimum at the rate RAMP (mdot* per unit t~), and (3) prints the feed rates of the
jumps next to the extrema.  A jump is dated by the feed at which the depth leaves the arc it was
on, i.e. passes the depth of the extremum that ends that arc; the slower the ramp, the closer this
is to the extremum (the delay of a slow passage through a saddle-node scales like RAMP^(2/3)).

Outputs: fig7_hysteresis.png, fig7_hysteresis_branch.csv (the steady branch with growth_rate
and stable), fig7_hysteresis_run.csv (t, feed, depth, holdup, mdot), fig7_hysteresis.xdmf/.h5
(profiles on y~ through the jumps, Time = t~).  On CI (environment variable CI set) the ramp is
four times faster and the mesh coarser.
"""

import csv
import os
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from granflow_fem.chute import Chute
from granflow_fem.continuation import Event, Point
from granflow_fem.dynamics import ChuteFlow, branch_stability
from granflow_fem.io import ProfileSeries
from granflow_fem.model import Discretization
from granflow_fem.params import make_parameters
from granflow_fem.timestep import StepPolicy

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
RAMP = float(os.environ.get("GRANFLOW_RAMP", 4e-3 if CI else 1e-3))   # d(mdot_feed)/dt~
FEED_LOW, FEED_HIGH = 0.8, 7.0        # the ramp goes FEED_LOW -> FEED_HIGH -> FEED_LOW
RELAX = 10.0                          # L~ of the fed chute, particle diameters
DT_MAX = float(os.environ.get("GRANFLOW_DT_MAX", 25.0))
# A jump comes after its extremum, by a lag that grows like sqrt(RAMP): measured (200 cells;
# 100 for 4e-3) +0.53/+1.17/+1.56 % past the maximum and -2.0/-4.3/-8.8 % past the minimum for
# RAMP = 2.5e-4/1e-3/4e-3.  Stated tolerance on |feed at jump / extremum - 1|:
TOLERANCE = 1.5 * RAMP**0.5           # 4.7 % at 1e-3, 9.5 % at 4e-3
disc = Discretization(cells=100 if CI else 200)
params = make_parameters("smooth", "frictional-collisional", theta=15.0)
t_start = time.perf_counter()

# %% 1. the steady branch, its folds and extrema, and its stability under flow-rate control
chute = Chute(params, disc)
system, _ = chute.system("depth")
points, events = [], []
for item in chute.branch(1.0, 16.0):
    (points if isinstance(item, Point) else events).append(item)
extremum = {e.kind: e.point.values for e in events if isinstance(e, Event) and e.name == "mdot"}
fold = sorted((e.point.values for e in events if e.kind == "fold"), key=lambda v: v["depth"])
folds = [v["depth"] for v in fold]
T_TURN = (FEED_HIGH - FEED_LOW) / RAMP                       # time of the top of the ramp
flow = ChuteFlow(chute.model, fed=True,
                 feed=lambda t: FEED_LOW + RAMP * min(t, 2 * T_TURN - t))
flow.set_feed(0.0, RELAX)
growth = np.array([s[0].real for s in branch_stability(flow, system.set, [p.X for p in points])])
branch = {k: np.array([p.values[k] for p in points]) for k in ("depth", "holdup", "mdot")}
stable = growth < 0
print(f"steady branch: {len(points)} points, folds at h/d = {folds[1]:.4f} and {folds[0]:.4f}; "
      f"mdot* max {extremum['max']['mdot']:.4f} (h/d {extremum['max']['depth']:.4f}), "
      f"min {extremum['min']['mdot']:.4f} (h/d {extremum['min']['depth']:.4f}); "
      f"{np.count_nonzero(~stable)} points unstable under flow-rate control")

# %% 2. the fed chute, feed ramped up and down, starting on the shallow arc at FEED_LOW
start = next(p for p in points if p.values["mdot"] > FEED_LOW)   # first point past FEED_LOW
system.set(start.X)
flow.set_feed(FEED_LOW)
flow.settle()                         # the steady fed state at exactly mdot* = FEED_LOW
run = []
series = ProfileSeries(OUT / "fig7_hysteresis.xdmf")
series.write(0.0, chute.model.profiles())


written = [0.0]                       # depth of the last profile written


def record(rec) -> None:
    v = chute.model.evaluate()
    run.append((rec.t, flow.feed(rec.t), v["depth"], v["holdup"], v["mdot"]))
    if abs(v["depth"] - written[0]) > 0.25 or len(run) % 100 == 0:   # the jumps in detail
        series.write(rec.t, chute.model.profiles())
        written[0] = v["depth"]


result = flow.run("bdf2", t_final=2 * T_TURN, until_steady=False, on_step=record,
                  policy=StepPolicy(dt=1.0, dt_max=DT_MAX, rtol=1e-5, atol=1e-5))
series.close()
t, feed, depth, holdup, mdot = np.array(run).T
print(f"fed chute (L~ = {RELAX:g}, ramp {RAMP:g} per t~): {result.steps} steps "
      f"({result.rejected_steps} rejected) to t~ = {result.t_final:.0f}, {result.reason}")

# %% 3. the jumps: where the depth leaves the shallow arc (up) and the deep arc (down)
up, down = t <= T_TURN, t > T_TURN
jump_up = feed[up][np.argmax(depth[up] > extremum["max"]["depth"])]
jump_down = feed[down][np.argmax(depth[down] < extremum["min"]["depth"])]
rel_up = jump_up / extremum["max"]["mdot"] - 1
rel_down = jump_down / extremum["min"]["mdot"] - 1
# the steepest part of each jump comes later: the layer crosses the bottleneck left by the
# vanished steady state slowly before it accelerates
rate = np.gradient(depth, t)
steep_up, steep_down = feed[up][np.argmax(rate[up])], feed[down][np.argmin(rate[down])]
print(f"tolerance for ramp {RAMP:g}: 1.5 sqrt(ramp) = {100 * TOLERANCE:.1f} %")
print(f"upward jump: leaves the shallow arc at mdot_feed = {jump_up:.4f}, local maximum of "
      f"mdot* {extremum['max']['mdot']:.4f} ({100 * rel_up:+.2f} %; steepest climb at "
      f"{steep_up:.4f}); the fold in h/d is at mdot* {fold[1]['mdot']:.4f}")
print(f"downward jump: leaves the deep arc at mdot_feed = {jump_down:.4f}, local minimum of "
      f"mdot* {extremum['min']['mdot']:.4f} ({100 * rel_down:+.2f} %; steepest fall at "
      f"{steep_down:.4f}); the fold in h/d is at mdot* {fold[0]['mdot']:.4f}")

# %% 4. results on disk: the branch with its stability, the run, the figure
OUT.mkdir(parents=True, exist_ok=True)
with open(OUT / "fig7_hysteresis_branch.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["depth", "holdup", "mdot", "growth_rate", "stable"])
    w.writerows(zip(branch["depth"], branch["holdup"], branch["mdot"], growth, stable.astype(int)))
with open(OUT / "fig7_hysteresis_run.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["t", "feed", "depth", "holdup", "mdot"])
    w.writerows(run)

fig = Figure(figsize=(7.5, 5.5), layout="constrained")
ax = fig.add_subplot()
edges = np.flatnonzero(np.diff(stable.astype(int))) + 1
for seg in np.split(np.arange(len(stable)), edges):
    seg = np.r_[seg, seg[-1] + 1] if seg[-1] + 1 < len(stable) else seg
    ok = stable[seg[0]]
    ax.plot(branch["mdot"][seg], branch["depth"][seg], color="k", lw=1.6 if ok else 1.2,
            ls="-" if ok else "--")
ax.plot([], [], "k-", label="steady branch, stable under flow-rate control")
ax.plot([], [], "k--", label="steady branch, unstable")
ax.plot(feed[up], depth[up], color="tab:red", lw=1, label="fed chute, feed rising")
ax.plot(feed[down], depth[down], color="tab:blue", lw=1, label="fed chute, feed falling")
for (kind, v), jump in zip(sorted(extremum.items()), (jump_up, jump_down)):
    ax.plot(v["mdot"], v["depth"], "o", mfc="none", mec="k", ms=8)
    ax.annotate(f"local {kind}imum {v['mdot']:.3f}", (v["mdot"], v["depth"]),
                textcoords="offset points", xytext=(8, -12 if kind == "max" else 6), fontsize=8)
for x, y, color, text in ((jump_up, extremum["max"]["depth"], "tab:red", "leaves the arc"),
                          (jump_down, extremum["min"]["depth"], "tab:blue", "leaves the arc")):
    ax.plot(x, y, "v" if color == "tab:blue" else "^", color=color, ms=7)
    ax.annotate(f"{text} at {x:.3f}", (x, y), textcoords="offset points", fontsize=8,
                xytext=(6, 10) if color == "tab:red" else (-112, -4), color=color)
ax.set_xlabel(r"mass flow rate $\dot m^*$ (steady) / feed rate $\dot m^*_{feed}$ (fed chute)")
ax.set_ylabel(r"depth $h/d$")
ax.set_xlim(0, FEED_HIGH + 0.3)
ax.set_ylim(0, 16)
ax.set_title(f"Fed chute, smooth plane, 15 deg: feed ramped at {RAMP:g} per $t^*$, "
             f"$L^* = {RELAX:g}$", fontsize=10)
ax.legend(loc="upper left", fontsize=8)
fig.savefig(OUT / "fig7_hysteresis.png", dpi=130)
print(f"wrote {OUT / 'fig7_hysteresis.png'}, fig7_hysteresis_branch.csv, "
      f"fig7_hysteresis_run.csv, fig7_hysteresis.xdmf ({len(series.keys)} profiles); "
      f"{time.perf_counter() - t_start:.1f} s")

# the stability changes sign at the extrema of mdot* (flow-rate control) ...
sign_changes = branch["mdot"][np.flatnonzero(np.diff(stable.astype(int)))]
assert len(sign_changes) == 2 and np.allclose(np.sort(sign_changes), [extremum["min"]["mdot"],
                                                                      extremum["max"]["mdot"]],
                                              rtol=0.01), sign_changes
# ... and the jumps happen there: just after passing them, within the ramp-rate tolerance
assert 0 < rel_up < TOLERANCE and -TOLERANCE < rel_down < 0, (rel_up, rel_down, TOLERANCE)
