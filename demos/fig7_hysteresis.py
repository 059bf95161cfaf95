# # Hysteresis of the fed chute (Anderson & Jackson 1992, section 4 and figure 7)
#
# This demo shows
# - the S-shaped steady branch of the frictional-collisional theory on the smooth plane at
#   15 degrees (Fig 7a), traced by arclength continuation, with the stability of every point
#   under flow-rate control (SLEPc, the pencil of the same residual);
# - a fed chute whose feed rate is ramped slowly up and down: the depth follows the shallow arc
#   to the maximum of the mass flow rate, jumps to the deep locked arc, follows it down to the
#   minimum and jumps back, a hysteresis loop between the two extrema of $\dot m^*$, not between
#   the folds in $h/d$;
# - the upward jump in space and time: one mesh over $(\tilde t, \tilde y)$ of every profile
#   (`granflow_fem.io.spacetime`, written by meshio), and a picture of $\nu$ and $T^*$ over
#   depth and time as the layer thickens and locks.
#
# Outputs in `$GRANFLOW_OUT` (default `out/`): `fig7_hysteresis.png`,
# `fig7_hysteresis_spacetime.png`, `fig7_hysteresis_jump.vtu` (the space-time mesh of the
# jump), `fig7_hysteresis_branch.csv` (the steady branch with `growth_rate` and `stable`),
# `fig7_hysteresis_run.csv` (`t, feed, depth, holdup, mdot`), `fig7_hysteresis.xdmf/.h5`
# (profiles on $\tilde y$ through the jumps, Time = $\tilde t$).  With `CI` set the ramp is four
# times faster and the mesh coarser.
#
# ## The fed chute
#
# Between the local maximum of the steady mass flow rate, $\dot m^* = 5.95$, and its local
# minimum, $1.46$, three steady states share each flow rate.  A chute fed at a controlled rate
# ([model.md §5c](../docs/model.md#5c-the-fed-chute---feed-m---relax-l)) has the hold-up $H$
# as an unknown with the lumped balance
#
# $$
# \frac{dH}{d\tilde t} = \frac{\dot m^*_{feed}(\tilde t) - \dot m^*(\tilde t)}{\tilde L},
# $$
#
# $\tilde L$ a relaxation length in particle diameters, $\tilde t$ the time in units of
# $\sqrt{d/(g\cos\theta)}$.  Its steady states are those of the closed chute with
# $\dot m^* = \dot m^*_{feed}$, but their stability differs: the growth rate changes sign exactly
# where $\dot m^*$ turns along the branch, so the arc between the maximum and the minimum is
# unstable ([model.md §6](../docs/model.md#6-stability-of-steady-states)).
#
# The feed is ramped at the rate $r$ (RAMP, $\dot m^*$ per unit $\tilde t$) from 0.8 to 7 and
# back.  Past the maximum the shallow arc ends and the layer has nowhere to go but up; past the
# minimum the deep arc ends and it falls back.  A jump is dated by the feed at which the depth
# leaves its arc (passes the depth of the extremum that ends it).  It lags the extremum by an
# amount that shrinks like $\sqrt{r}$; the demo asserts
#
# $$
# \left|\frac{\dot m^*_{feed}\ \text{at the jump}}{\dot m^*\ \text{at the extremum}} - 1\right|
# < 1.5\sqrt{r}
# $$
#
# and the sign of the lag.  The steepest part of each jump comes later still: the layer first
# creeps through the bottleneck left by the vanished steady state.
#
# ## Implementation

# +
import os
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from granflow_fem.chute.steady import SteadyStates
from granflow_fem.chute.transient import Transient
from granflow_fem.io.figures import plot_branch, plot_feed_jumps
from granflow_fem.chute.branch import BranchRecorder, branch_growth
from granflow_fem.io.xdmf import ProfileSeries
from granflow_fem.io.tables import write_csv
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters
from granflow_fem.io.spacetime import render_spacetime, write_spacetime
from granflow_fem.solvers.timestep import StepPolicy

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
RAMP = float(os.environ.get("GRANFLOW_RAMP", 4e-3 if CI else 1e-3))   # d(mdot_feed)/dt~
FEED_LOW, FEED_HIGH = 0.8, 7.0        # the ramp goes FEED_LOW -> FEED_HIGH -> FEED_LOW
RELAX = 10.0                          # L~ of the fed chute, particle diameters
DT_MAX = float(os.environ.get("GRANFLOW_DT_MAX", 25.0))
# A jump comes after its extremum, by a lag that grows like sqrt(RAMP): measured (regularized
# friction law, 200 cells; 100 for 4e-3) +0.53/+1.17/+1.56 % past the maximum and
# -2.0/-4.3/-8.8 % past the minimum for RAMP = 2.5e-4/1e-3/4e-3 (inverse law at 1e-3: +1.17 %,
# -3.93 %).  Stated tolerance on |feed at jump / extremum - 1|:
TOLERANCE = 1.5 * RAMP**0.5           # 4.7 % at 1e-3, 9.5 % at 4e-3
disc = Discretization(cells=100 if CI else 200)
params = make_parameters("smooth", "frictional-collisional", theta=15.0)
t_start = time.perf_counter()
# -

# ## 1. The steady branch and its stability under flow-rate control
#
# `SteadyStates.branch` yields the points and the events (folds, extrema) of the branch from a thin
# layer; a `BranchRecorder` sorts them and adds the rightmost eigenvalue of each point for the
# fed chute (`branch_growth`).

# +
chute = SteadyStates(params, disc)
system, _ = chute.system("depth")
recorder = BranchRecorder(branch_growth(chute, relax=RELAX))    # fed chute stability
points, rows = [], []
for item in chute.branch(1.0, 16.0):
    if (values := recorder.add(item)) is not None:
        points.append(item)
        rows.append(values)
extremum = {e["kind"]: e for e in recorder.of_kind("max", "min") if e["name"] == "mdot"}
fold = sorted(recorder.of_kind("fold"), key=lambda v: v["depth"])
folds = [v["depth"] for v in fold]
T_TURN = (FEED_HIGH - FEED_LOW) / RAMP                       # time of the top of the ramp
flow = Transient(chute.model, fed=True, relax=RELAX,
                 feed=lambda t: FEED_LOW + RAMP * min(t, 2 * T_TURN - t))
branch = {k: np.array([r[k] for r in rows]) for k in ("depth", "holdup", "mdot", "growth_rate")}
marginal = np.array([r["stable"] == "marginal" for r in rows])   # sign not resolved
stable = (branch["growth_rate"] < 0) & ~marginal
print(f"steady branch: {len(points)} points, folds at h/d = {folds[1]:.4f} and {folds[0]:.4f}; "
      f"mdot* max {extremum['max']['mdot']:.4f} (h/d {extremum['max']['depth']:.4f}), "
      f"min {extremum['min']['mdot']:.4f} (h/d {extremum['min']['depth']:.4f}); "
      f"{np.count_nonzero(~stable & ~marginal)} points unstable under flow-rate control, "
      f"{np.count_nonzero(marginal)} marginal")
# -

# ## 2. The fed chute, the feed ramped up and down
#
# The run starts on the shallow arc, from the steady fed state at exactly
# $\dot m^*_{feed} = 0.8$ (Newton on the steady fed problem), and is integrated by adaptive
# BDF2.  Every step's profiles are kept for the space-time picture; the XDMF series gets the
# profiles whenever the depth has moved by 0.25.

# +
start = next(p for p in points if p.values["mdot"] > FEED_LOW)   # first point past FEED_LOW
system.set(start.X)
flow.set_feed(FEED_LOW)
flow.settle()                         # the steady fed state at exactly mdot* = FEED_LOW
run, frames = [], []
series = ProfileSeries(OUT / "fig7_hysteresis.xdmf")
series.write(0.0, chute.model.profiles())

written = [0.0]                       # depth of the last profile written


def record(rec) -> None:
    v = chute.model.evaluate()
    run.append((rec.t, flow.feed(rec.t), v["depth"], v["holdup"], v["mdot"]))
    frames.append((rec.t, chute.model.profiles()))
    if abs(v["depth"] - written[0]) > 0.25 or len(run) % 100 == 0:   # the jumps in detail
        series.write(rec.t, chute.model.profiles())
        written[0] = v["depth"]


result = flow.run("bdf2", t_final=2 * T_TURN, until_steady=False, on_step=record,
                  policy=StepPolicy(dt=1.0, dt_max=DT_MAX, rtol=1e-5, atol=1e-5))
series.close()
t, feed, depth, holdup, mdot = np.array(run).T
print(f"fed chute (L~ = {RELAX:g}, ramp {RAMP:g} per t~): {result.steps} steps "
      f"({result.rejected_steps} rejected) to t~ = {result.t_final:.0f}, {result.reason}")
# -

# ## 3. The jumps
#
# Where the depth leaves the shallow arc (feed rising) and the deep arc (feed falling), and
# where it changes fastest.

# +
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
# -

# ## 4. Results on disk
#
# The branch with its stability, the run, and the figure of depth against feed over the
# steady branch: its three arcs named, the jumps at fixed feed drawn as arrows from the
# maximum of $\dot m^*$ up to the deep arc (1 -> 2) and from the minimum down (3 -> 4).

# +
OUT.mkdir(parents=True, exist_ok=True)
write_csv(OUT / "fig7_hysteresis_branch.csv", ("depth", "holdup", "mdot", "growth_rate", "stable"),
          rows)
RUN_COLUMNS = ("t", "feed", "depth", "holdup", "mdot")
write_csv(OUT / "fig7_hysteresis_run.csv", RUN_COLUMNS, [dict(zip(RUN_COLUMNS, r)) for r in run])

fig = Figure(figsize=(7, 5.4), layout="constrained")
ax = fig.add_subplot()
plot_branch(ax, branch["depth"], branch["mdot"], stable=stable, marginal=marginal, color="k",
            transpose=True,
            label="steady, stable with the feed fixed",
            unstable_label="steady, unstable with the feed fixed")
ax.plot(feed[up], depth[up], color="tab:red", lw=1, label="fed chute, feed rising")
ax.plot(feed[down], depth[down], color="tab:blue", lw=1, label="fed chute, feed falling")
ax.plot(jump_up, extremum["max"]["depth"], "^", color="tab:red", ms=7,
        label=f"leaves the shallow arc at feed {jump_up:.3f}")
ax.plot(jump_down, extremum["min"]["depth"], "v", color="tab:blue", ms=7,
        label=f"leaves the deep arc at feed {jump_down:.3f}")
ax.set_xlabel(r"mass flow rate $\dot m^*$ (steady) / feed rate $\dot m^*_{feed}$ (fed chute)")
ax.set_ylabel(r"depth $h/d$")
ax.set_xlim(0, FEED_HIGH + 0.3)
ax.set_ylim(0, 16)
plot_feed_jumps(ax, branch["depth"], branch["mdot"], transpose=True,
                peak=(extremum["max"]["depth"], extremum["max"]["mdot"]),
                trough=(extremum["min"]["depth"], extremum["min"]["mdot"]),
                colors=("tab:red", "tab:blue"))
ax.text(0.015, 0.985, f"1: maximum of $\\dot m^*$, {extremum['max']['mdot']:.3f}\n"
        f"2: deep arc at that $\\dot m^*$\n3: minimum of $\\dot m^*$, "
        f"{extremum['min']['mdot']:.3f}\n4: shallow arc at that $\\dot m^*$",
        transform=ax.transAxes, ha="left", va="top", fontsize=9, linespacing=1.4)
ax.set_title(f"Fed chute, smooth plane, 15$^\\circ$: feed ramped at {RAMP:g} per $\\tilde t$, "
             f"$\\tilde L = {RELAX:g}$", fontsize=11)
ax.legend(loc="lower right", fontsize=9)
fig.savefig(OUT / "fig7_hysteresis.png", dpi=130)
# -

# ## 5. The upward jump in space and time
#
# The frames from shortly before the depth leaves the shallow arc to shortly after the
# steepest climb make one mesh over $(\tilde t, \tilde y)$; the layer thickens from
# $h/d \approx 6.9$ to $13.5$ while a dense, cold block forms above the hot basal shear layer.

# +
window = [(tt, pr) for tt, pr in frames if tt <= T_TURN
          and jump_up - 0.3 <= flow.feed(tt) <= steep_up + 0.3]
jump_mesh = write_spacetime(OUT / "fig7_hysteresis_jump.vtu", window)
picture = render_spacetime(jump_mesh, OUT / "fig7_hysteresis_spacetime.png", title=(
    f"upward jump, feed $\\dot m^*_{{feed}}$ {flow.feed(window[0][0]):.2f} $\\to$ "
    f"{flow.feed(window[-1][0]):.2f}"))
print(f"wrote {OUT / 'fig7_hysteresis.png'}, {picture.name} and fig7_hysteresis_jump.vtu "
      f"({len(window)} times), fig7_hysteresis_branch.csv, fig7_hysteresis_run.csv, "
      f"fig7_hysteresis.xdmf ({len(series.keys)} profiles); "
      f"{time.perf_counter() - t_start:.1f} s")
# -

# ## Checks

# the stability changes sign at the extrema of mdot* (flow-rate control) ...
resolved = np.flatnonzero(~marginal)
sign_changes = branch["mdot"][resolved[np.flatnonzero(np.diff(stable[resolved].astype(int)))]]
assert len(sign_changes) == 2 and np.allclose(np.sort(sign_changes), [extremum["min"]["mdot"],
                                                                      extremum["max"]["mdot"]],
                                              rtol=0.01), sign_changes
# ... and the jumps happen there: just after passing them, within the ramp-rate tolerance
assert 0 < rel_up < TOLERANCE and -TOLERANCE < rel_down < 0, (rel_up, rel_down, TOLERANCE)
