"""The ``granflow transient`` and ``granflow stability`` commands (in-process ``cli.main``).

Everything runs on 60 P2 cells against the steady solver's Table 3 state on the same mesh (the
session fixture ``steady``), so that the commands are checked against independent computations:
the transient command from rest must end on the steady solver's state, the stability command's
eigenvalues must be eigenvalues of dense QZ of the same pencil.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import rel

import granflow_fem.io.console
from granflow_fem.app import main as cli
from granflow_fem.app.transient import SERIES_COLUMNS
from granflow_fem.chute.transient import Transient
from granflow_fem.io.figures import read_branch_csv
from granflow_fem.io.xdmf import read_profile_series
from granflow_fem.discretize.model import ChuteModel
from granflow_fem.solvers.timestep import StepPolicy
from granflow_fem.solvers.stability import verdict

CELLS = ["--cells", "60"]
TRANSIENT_KEYS = {"t_final", "steps", "rejected_steps", "depth", "mdot", "steady", "mass_error"}


def _main(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err



def test_transient_from_rest_json_xdmf_csv(coarse, capsys, tmp_path, monkeypatch) -> None:
    """Rest -> steady at the Table 3 hold-up: the JSON keys and values (mdot* of the steady
    solver to 1e-6), a readable XDMF series (initial, every 20 steps, final) and a CSV row per
    step that is on disk when the step is reported (flushed)."""
    H = coarse.values["holdup"]
    xdmf, table = tmp_path / "out" / "run.xdmf", tmp_path / "out" / "run.csv"
    rows_on_disk = []

    def progress(self, message) -> None:     # called after each step's CSV row
        rows_on_disk.append(len(table.read_text().splitlines()) - 1)

    monkeypatch.setattr(granflow_fem.io.console.Progress, "update", progress)
    code, out, err = _main(capsys, ["transient", "--holdup", repr(H), "--until-steady", *CELLS,
                                    "--xdmf", str(xdmf), "--csv", str(table), "--every", "20",
                                    "--json"])
    assert code == 0, err
    data = json.loads(out)
    assert TRANSIENT_KEYS <= set(data)
    assert data["steady"] is True and data["reason"] == "steady"
    assert isinstance(data["steps"], int) and isinstance(data["rejected_steps"], int)
    assert rel(data["mdot"], coarse.values["mdot"]) < 1e-6
    assert rel(data["depth"], 9.89) < 1e-6
    assert data["mass_error"] < 1e-12
    assert data["steady_residual"] < 1e-9
    steps = data["steps"]
    assert rows_on_disk == list(range(1, steps + 1))

    with open(table) as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == list(SERIES_COLUMNS)
    assert len(rows) == steps
    t = np.array([float(r["t"]) for r in rows])
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(data["t_final"], rel=1e-11)
    assert float(rows[-1]["mdot"]) == pytest.approx(data["mdot"], rel=1e-11)
    assert max(float(r["mass_error"]) for r in rows) < 1e-12
    assert float(rows[0]["mdot"]) < 1e-2 * data["mdot"]          # it started from rest

    series = read_profile_series(xdmf)
    times = [key for key, _ in series]
    assert times[0] == 0.0 and times[-1] == pytest.approx(data["t_final"], rel=1e-11)
    assert np.all(np.diff(times) > 0)
    assert len(series) == 1 + steps // 20 + (1 if steps % 20 else 0)
    first, last = series[0][1], series[-1][1]
    assert np.max(np.abs(first["u"])) == 0.0
    for key in ("nu", "u", "T"):
        ref = coarse.profiles[key]
        assert np.max(np.abs(last[key] - ref)) < 1e-5 * np.max(np.abs(ref)), key
    assert last["y"][-1] == pytest.approx(9.89, rel=1e-3)        # trapezoid depth coordinate


def test_transient_from_a_profile_csv(coarse, capsys, tmp_path) -> None:
    """--from a CSV of the steady profiles (columns xi,nu,u,T) at the same hold-up: steady at
    once, on the same state."""
    prof = coarse.profiles
    path = tmp_path / "profile.csv"
    np.savetxt(path, np.column_stack([prof[k] for k in ("xi", "nu", "u", "T")]), delimiter=",",
               header="xi,nu,u,T", comments="", fmt="%.17g")
    code, out, err = _main(capsys, ["transient", "--from", str(path), "--holdup",
                                    repr(coarse.values["holdup"]), "--until-steady", *CELLS,
                                    "--json"])
    assert code == 0, err
    data = json.loads(out)
    assert data["steady"] and data["steps"] < 10
    assert rel(data["mdot"], coarse.values["mdot"]) < 1e-6


def test_transient_checkpoint_restart_bit_for_bit(coarse, capsys, tmp_path) -> None:
    """--t-final 20 with --checkpoint, then --from the checkpoint to 40 == an in-process run to
    20 continued to 40 (bit for bit); a checkpoint of another mesh is refused (exit 2)."""
    H = coarse.values["holdup"]
    ck = tmp_path / "ck" / "run.npz"
    code, out, err = _main(capsys, ["transient", "--holdup", repr(H), "--t-final", "20",
                                    *CELLS, "--checkpoint", str(ck), "--json"])
    assert code == 0, err
    half = json.loads(out)
    assert half["t_final"] == 20.0 and half["steady"] is False and ck.is_file()
    code, out, err = _main(capsys, ["transient", "--from", str(ck), "--t-final", "40", *CELLS,
                                    "--json"])
    assert code == 0, err
    resumed = json.loads(out)
    assert resumed["t_final"] == 40.0 and resumed["start"].startswith("checkpoint")

    flow = Transient(ChuteModel(coarse.params, coarse.disc))   # the CLI's defaults
    flow.rest(H)
    policy = StepPolicy(dt=1e-3, dt_max=1e6, rtol=1e-4, atol=1e-4)
    first = flow.run("bdf2", t_final=20.0, until_steady=False, policy=policy)
    second = flow.run("bdf2", t_final=40.0, until_steady=False, policy=policy)
    obs = flow.observe()
    assert (half["steps"], resumed["steps"]) == (first.steps, second.steps)
    for key in ("mdot", "depth", "T_base"):
        assert resumed[key] == obs[key], key

    code, out, err = _main(capsys, ["transient", "--from", str(ck), "--t-final", "40",
                                    "--cells", "64"])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "checkpoint of 60 P2 cells" in err


def test_transient_not_steady_by_t_final_exits_1(coarse, capsys) -> None:
    code, out, err = _main(capsys, ["transient", "--holdup", repr(coarse.values["holdup"]),
                                    "--until-steady", "--t-final", "1", *CELLS, "--json"])
    assert code == 1
    data = json.loads(out)
    assert data["steady"] is False and data["t_final"] == 1.0
    assert err.count("\n") == 1 and "not steady" in err


@pytest.mark.parametrize("argv, words", [
    (["transient", "--holdup", "-1", "--until-steady"], "holdup = -1.0 must be positive"),
    (["transient", "--holdup", "5"], "--until-steady and/or --t-final"),
    (["transient", "--holdup", "5", "--until-steady", "--from", "bogus"], "--from 'bogus'"),
    (["transient", "--until-steady"], "--holdup is needed"),
    (["transient", "--holdup", "5", "--t-final", "-3"], "t-final = -3.0 must be positive"),
    (["stability", "--depth", "9.89", "--holdup", "5"], "exactly one of --depth and --holdup"),
    (["stability", "--depth", "-2"], "depth = -2.0 must be positive"),
], ids=["negative-holdup", "no-end", "unknown-from", "no-holdup", "negative-t-final",
        "two-targets", "negative-depth"])
def test_bad_input_exits_2_with_one_line(capsys, argv, words) -> None:
    code, out, err = _main(capsys, argv)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith(f"granflow {argv[0]}: error: "), err
    assert words in err


def test_stability_json_against_dense_eigenvalues(coarse, capsys, settled_flow,
                                                  dense_spectrum) -> None:
    """granflow stability --depth 9.89: stable (closed chute), growth_rate = the first of the
    eigenvalues sorted by real part; each eigenvalue is one of dense QZ on the same state."""
    code, out, err = _main(capsys, ["stability", "--depth", "9.89", *CELLS, "--json"])
    assert code == 0, err
    data = json.loads(out)
    assert {"growth_rate", "stable", "eigenvalues"} <= set(data)
    assert data["stable"] is True and data["growth_rate"] < 0 and data["chute"] == "closed"
    eig = np.array([e["real"] + 1j * e["imag"] for e in data["eigenvalues"]])
    assert len(eig) == 6 and np.all(np.diff(eig.real) <= 0)
    assert data["growth_rate"] == eig[0].real
    assert rel(data["holdup"], coarse.values["holdup"]) < 1e-9
    assert rel(data["mdot"], coarse.values["mdot"]) < 1e-9

    flow = settled_flow(coarse)                        # the same state, independently
    J, M = flow.integrator.linearization()
    dense = dense_spectrum(J, M)
    J.destroy()
    M.destroy()
    assert np.max(dense.real) == pytest.approx(data["growth_rate"], abs=1e-7)
    for lam in eig:
        assert np.min(np.abs(dense - lam)) < 1e-7 * max(1.0, abs(lam))
    # the verdict's accuracy bounds the distance to dense QZ's rightmost; within it of zero a
    # growth rate has no resolved sign: "marginal", not a guessed 1 or 0
    accuracy = data["growth_accuracy"]
    assert abs(np.max(dense.real) - data["growth_rate"]) <= accuracy < abs(data["growth_rate"])
    assert [verdict(g, accuracy) for g in (-accuracy / 2, accuracy / 2, 2 * accuracy)] == \
        ["marginal", "marginal", False]


@pytest.mark.parametrize("relax", [None, 10.0])
def test_branch_stability_columns_change_sign_at_the_turns(capsys, tmp_path, relax) -> None:
    """`branch --stability`: growth_rate/stable per point; with H fixed the sign changes where
    the hold-up turns along the branch, for the fed chute (--relax) where mdot* turns."""
    out = tmp_path / "b.csv"
    argv = ["branch", "--from", "3.5", "--to", "8", "--cells", "60", "--stability",
            "--out", str(out), "--json"] + ([] if relax is None else ["--relax", str(relax)])
    code, out_text, _ = _main(capsys, argv)
    summary = json.loads(out_text)
    assert code == 0 and summary["completed"]
    col = read_branch_csv(out)                 # stable: 1, 0 or marginal (sign unresolved)
    resolved = np.flatnonzero(~col["marginal"])
    assert np.array_equal(col["stable"][resolved], col["growth_rate"][resolved] < 0)
    turning = col["holdup" if relax is None else "mdot"]
    turns = np.flatnonzero(np.diff(np.sign(np.diff(turning)))) + 1      # interior extrema
    flips = np.flatnonzero(np.diff(col["stable"][resolved].astype(int)))
    changes = (resolved[flips] + resolved[flips + 1]) / 2              # between two points
    assert len(turns) == len(changes) == 2
    assert np.all(np.abs(np.sort(changes) - np.sort(turns)) <= 1.0)
