"""Issue 20, items 7-14: right answers at the ends of the options' ranges, resumes that equal
the uninterrupted run, checkpoints that record their physics and numerics, MPI runs that end
together, and messages and exit statuses that follow docs/cli.md."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import run_interrupted

from granflow_fem.app import main as cli
from granflow_fem.chute.metadata import DEFAULT_CLOSURES, physics_metadata
from granflow_fem.chute.steady import nearest
from granflow_fem.chute.sweep import parse_sweep, task_name
from granflow_fem.core.parameters import make_parameters
from granflow_fem.io.xdmf import read_profile_series

BIN = Path(sys.executable).parent
MPIEXEC = BIN / "mpiexec"
FAST = ["--cells", "40"]

def _run(argv: list[str], interrupt: str = "", at: int = 0) -> tuple[int, str, str]:
    run = run_interrupted(argv, interrupt, at)
    return run.returncode, run.stdout, run.stderr


def _main(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


# --- item 7: solver options at the ends of their range --------------------------------------
def test_many_eigenvalues_keep_the_verdict_or_are_refused(capsys) -> None:
    """Table 3 on 50 cells: with the most eigenvalues the solver computes (a quarter of the
    101 x 2 unknowns with a rate) the growth rate is the default run's and the state stable
    (a large --nev used to report the round-off images of the infinite eigenvalues, growth
    3e9); one more is refused, naming --nev."""
    base = ["stability", "--depth", "9.89", "--cells", "50", "--json"]
    code, out, err = _main(capsys, base)
    assert code == 0, err
    default = json.loads(out)
    code, out, err = _main(capsys, base + ["--nev", "50"])
    assert code == 0, err
    many = json.loads(out)
    assert many["stable"] and len(many["eigenvalues"]) == 50
    assert abs(many["growth_rate"] - default["growth_rate"]) < 1e-10
    assert max(abs(complex(e["real"], e["imag"])) for e in many["eigenvalues"]) < 1e6
    for nev in ("51", "100000"):
        code, out, err = _main(capsys, base + ["--nev", nev])
        assert code == 2 and out == "" and f"--nev = {nev} must be between 1 and 50" in err


# --- item 8: selectors at extreme magnitudes ----------------------------------------------------
def test_nearest_is_exact_at_any_magnitude() -> None:
    values = [5.85, 4.59, 2.02]
    for target, index in ((1e300, 0), (-1e300, 2), (1e17, 0), (-1e17, 2), (4.0, 1),
                          (5.85, 0), (0.0, 2), (np.finfo(float).max, 0)):
        assert nearest(values, target) == index, target


def test_near_mdot_far_below_every_state_picks_the_smallest(capsys) -> None:
    """Three states at H = 3.3: --near-mdot -1e300 is nearest the smallest mdot*, 1e300 the
    largest (-1e300 used to pick the first: every |mdot* - target| rounds to 1e300)."""
    picked = {}
    for target in ("-1e300", "1e300"):
        code, out, err = _main(capsys, ["steady", "--holdup", "3.3", "--near-mdot", target,
                                        "--cells", "100", "--json"])
        assert code == 0, err
        data = json.loads(out)
        found = [c["mdot"] for c in data["solutions_found"]]
        assert len(found) == 3
        picked[target] = data["mdot"]
        assert data["mdot"] == (min(found) if target.startswith("-") else max(found))
    assert picked["-1e300"] < picked["1e300"]


# --- item 9: sweep values that differ in late digits ---------------------------------------------
def test_sweep_values_keep_their_digits() -> None:
    field, values = parse_sweep("e=0.9:0.9000000001:3")
    names = [task_name(field, v) for v in values]
    assert names == ["e=0.9", "e=0.90000000005", "e=0.9000000001"]
    assert [float(n.split("=")[1]) for n in names] == values.tolist()
    with pytest.raises(ValueError, match="not distinct in double precision"):
        parse_sweep("e=0.9:0.9000000000000001:3")


def test_sweep_of_close_values_writes_every_task(capsys, tmp_path) -> None:
    """e = 0.9, 0.90000000005, 0.9000000001: three task files, three JSON tasks, and CSV rows
    that keep the digits (names by %.10g collided: two tasks in one file); no library
    warning (matplotlib's empty-legend warning) on stderr."""
    out = tmp_path / "sweep"
    code, stdout, err = _main(capsys, [
        "atlas", "--from", "14", "--to", "15", "--cells", "20", "--seeds", "2", "--kinds",
        "depth_fold", "--sweep", "e=0.9:0.9000000001:3", "--out", str(out), "--json"])
    assert code == 0, err
    assert "Warning" not in err, err
    summary = json.loads(stdout)
    assert sorted(f.name for f in (out / "tasks").glob("*.json")) == [
        "e=0.9.json", "e=0.90000000005.json", "e=0.9000000001.json"]
    assert [t["value"] for t in summary["tasks"]] == [0.9, 0.90000000005, 0.9000000001]
    rows = (out / "sweep_cusps.csv").read_text().splitlines()[1:]
    assert {r.split(",")[0] for r in rows} <= {"0.9", "0.90000000005", "0.9000000001"}


# --- item 10: diagnoses that follow from the state --------------------------------------------
def _fate(mdot: float, T_base: float, peak: float, reason: str = "t_final",
          depth: float = 10.0, start: float = 5.0) -> str:
    from granflow_fem.chute.transient import Transient

    state = {"mdot": mdot, "T_base": T_base, "depth": depth}
    flow = SimpleNamespace(model=SimpleNamespace(evaluate=lambda: state),
                           integrator=SimpleNamespace(t=1e4))
    return Transient.fate(flow, peak, reason, start)


def test_a_layer_arrests_only_when_its_flow_stops() -> None:
    """"arrests" only where mdot* -> 0 and T* at the plane -> 0 at the end: a cold base under
    a flowing layer (mdot* 5) used to be called arrested."""
    assert "arrests" in _fate(8e-7, 3e-10, 8e-7)
    assert "arrests" not in _fate(5.0, 1e-6, 6.0) and "keeps" in _fate(5.0, 1e-6, 6.0)
    assert "arrests" not in _fate(5.0, 1e-6, 5.0) and "accelerates" in _fate(5.0, 1e-6, 5.0)
    assert "arrests" not in _fate(0.0, 1.0, 0.0)
    assert "without bound" in _fate(1e3, 5e3, 1e3, "runaway: depth 1.2e4", 1.2e4, 3.0)
    # a layer deeper than the runaway limit from its start (steady --depth 9999 released a
    # layer of h/d 1.04e4) has not accelerated: "accelerates without bound" was said
    deep = _fate(0.319, 1e-3, 0.319, "runaway: depth 1.04e4", 1.042e4, 1.04e4)
    assert "accelerates" not in deep and "beyond what can be followed" in deep
    assert "cannot be followed" in _fate(0.3, 1e-7, 0.3, "step size below 1e-06 at t = 0.1")


def test_transient_end_message_says_what_the_layer_does(capsys) -> None:
    code, out, err = _main(capsys, ["transient", "--holdup", "3", "--theta", "12",
                                    "--until-steady", "--t-final", "50", "--cells", "30"])
    assert code == 1
    assert "not steady: t_final; the layer arrests or stays at rest" in err, err


# --- item 11: a resumed run equals the uninterrupted one ---------------------------------------
@pytest.mark.verify       # --tol 1e-6 (up to 1080 cells); a resumed branch: test_cli_errors
def test_resumed_branch_to_a_tolerance_ends_on_the_same_mesh(tmp_path) -> None:
    """branch --tol interrupted in its second pass and resumed: the same passes, the same
    last mesh and estimate, the CSV byte for byte (the resume forgot the passes before its
    checkpoint and chose other meshes: 745 cells instead of 1080 at --from 1 --to 30)."""
    common = ["branch", "--from", "3.5", "--to", "8", "--tol", "1e-6", "--json"]
    whole, part = tmp_path / "whole.csv", tmp_path / "part.csv"
    code, out, err = _run(common + ["--out", str(whole)])
    assert code == 0, err
    reference = json.loads(out)
    code, _, err = _run(common + ["--out", str(part)], "BranchRecorder.add", 70)
    assert code == 130, err
    state = np.load(str(part) + ".state.npz")
    meta = json.loads(str(state["meta"]))
    assert meta["history"] and meta["cells"] > 25        # interrupted after the first pass
    code, out, err = _run(common + ["--out", str(part), "--resume"])
    assert code == 0, err
    resumed = json.loads(out)
    assert part.read_bytes() == whole.read_bytes()
    for key in ("cells", "error_estimate", "points", "folds", "mdot_extrema", "completed"):
        assert resumed[key] == reference[key], key


def test_resumed_transient_writes_the_uninterrupted_frames(tmp_path) -> None:
    """Interrupted at step 25 (not a multiple of --every 4) and continued --from its
    checkpoint: the CSV byte for byte, the XDMF frames at the uninterrupted run's times (the
    resume counted --every from its own start: frames at steps 29, 33, ...), with the same
    values, and the same final state in the JSON."""
    common = ["transient", "--holdup", "5", "--t-final", "40", *FAST, "--every", "4", "--json"]
    whole, part, ck = tmp_path / "whole.csv", tmp_path / "part.csv", tmp_path / "ck.npz"
    wx, px = tmp_path / "whole.xdmf", tmp_path / "part.xdmf"
    code, out, err = _run(common + ["--csv", str(whole), "--xdmf", str(wx)])
    assert code == 0, err
    reference = json.loads(out)
    code, _, err = _run(common + ["--csv", str(part), "--xdmf", str(px), "--checkpoint",
                                  str(ck), "--checkpoint-every", "10"], "Progress.update", 25)
    assert code == 130 and "after 25 steps" in err, err
    code, out, err = _run(["transient", "--from", str(ck), *common[3:], "--csv", str(part),
                           "--xdmf", str(px)])
    assert code == 0, err
    resumed = json.loads(out)
    assert part.read_bytes() == whole.read_bytes()
    a, b = read_profile_series(wx), read_profile_series(px)
    assert [t for t, _ in b] == [t for t, _ in a]
    for (_, fa), (_, fb) in zip(a, b):
        for key in ("nu", "u", "T", "y"):
            assert np.max(np.abs(np.asarray(fa[key]) - np.asarray(fb[key]))) <= 1e-12, key
    for key in ("t_final", "depth", "holdup", "mdot", "T_base", "mass_error"):
        assert resumed[key] == reference[key], key


# --- item 12: a checkpoint records its physics and numerics -----------------------------------
def test_physics_metadata_has_every_parameter_and_a_closures_entry() -> None:
    meta = physics_metadata(make_parameters("rough", "collisional"))
    assert meta["plane"] == "rough" and meta["theory"] == "collisional"
    assert meta["friction"] == "inverse" and meta["closures"] == {"name": DEFAULT_CLOSURES,
                                                                  "sha256": None}
    assert set(make_parameters().metadata()) <= set(meta)
    assert physics_metadata(make_parameters(), {"name": "x", "sha256": "ab"})["closures"] == {
        "name": "x", "sha256": "ab"}


def test_resume_under_other_physics_is_refused(capsys, tmp_path) -> None:
    """A transient checkpoint, a branch checkpoint and a sweep resumed with another
    inclination, plane or mesh grading: exit 2 with the differing items (a checkpoint of one
    plane continued on another)."""
    ck = tmp_path / "ck.npz"
    assert _main(capsys, ["transient", "--holdup", "5", "--t-final", "0.05", *FAST,
                          "--checkpoint", str(ck)])[0] == 0
    for extra, item in ((["--theta", "16"], "theta 15.0 -> 16.0"),
                        (["--plane", "rough"], "plane 'smooth' -> 'rough'"),
                        (["--friction", "regularized"], "friction 'inverse' -> 'regularized'")):
        code, out, err = _main(capsys, ["transient", "--from", str(ck), "--t-final", "0.1",
                                        *FAST, *extra])
        assert code == 2 and item in err and "other physics or numerics" in err, err
    csv = tmp_path / "b.csv"
    branch = ["branch", "--from", "3", "--to", "3.5", *FAST, "--out", str(csv),
              "--max-points", "2"]
    assert _main(capsys, branch)[0] == 3                   # incomplete: --max-points
    code, out, err = _main(capsys, branch + ["--resume", "--theta", "15.5"])
    assert code == 2 and "theta 15.0 -> 15.5" in err, err
    atlas = ["atlas", "--from", "14", "--to", "15", "--cells", "20", "--seeds", "2",
             "--kinds", "depth_fold", "--sweep", "e=0.9:0.91:2", "--out", str(tmp_path / "a")]
    meta = tmp_path / "a" / "sweep.json"
    meta.parent.mkdir()
    from granflow_fem.chute.metadata import numerics_metadata
    from granflow_fem.discretize.model import Discretization
    args = cli.build_parser().parse_args(atlas)
    defining = {k: v for k, v in vars(args).items()
                if k not in ("func", "json", "resume", "out")}
    meta.write_text(json.dumps({"args": defining, "metadata": dict(
        physics_metadata(make_parameters(theta=15.0)),
        **numerics_metadata(Discretization(cells=20)))}))
    code, out, err = _main(capsys, atlas + ["--resume", "--plane", "rough"])
    assert code == 2 and "plane 'smooth' -> 'rough'" in err and "e_w" in err, err


# --- item 13: MPI: an error on one rank ends every rank ------------------------------------------
RANK_FAILURE = Path(__file__).with_name("rank_failure.py")   # its docstring


@pytest.mark.skipif(not MPIEXEC.exists(), reason="no mpiexec next to the interpreter")
@pytest.mark.parametrize("failing", [0, 1])
def test_an_error_on_one_rank_ends_every_rank(tmp_path, failing) -> None:
    argv = ["atlas", "--from", "14", "--to", "15", "--cells", "20", "--seeds", "2", "--kinds",
            "depth_fold", "--sweep", "e=0.9:0.91:4", "--out", str(tmp_path / "a")]
    t0 = time.monotonic()
    run = subprocess.run([str(MPIEXEC), "-n", "2", sys.executable, str(RANK_FAILURE),
                          str(failing), *argv], capture_output=True, text=True, timeout=120)
    assert run.returncode != 0
    assert run.stderr.count("injected failure") == 1, run.stderr
    assert time.monotonic() - t0 < 60


@pytest.mark.skipif(not MPIEXEC.exists(), reason="no mpiexec next to the interpreter")
def test_bad_sweep_input_under_mpiexec_is_said_once(tmp_path) -> None:
    run = subprocess.run([str(MPIEXEC), "-n", "2", str(BIN / "granflow"), "atlas", "--from",
                          "14", "--to", "15", "--sweep", "e=0.9:0.9:3", "--out",
                          str(tmp_path / "a")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and run.stderr.count("error: --sweep") == 1, run.stderr


# --- item 14: messages and exit statuses ---------------------------------------------------------
def test_a_profile_table_with_a_byte_order_mark_reads_as_without(capsys, tmp_path) -> None:
    rows = "xi,nu,u,T\n0,0.5,0,0.1\n1,0.3,0,0.1\n"
    results = []
    for name, text in (("plain.csv", rows.encode()), ("bom.csv", b"\xef\xbb\xbf" + rows.encode())):
        (tmp_path / name).write_bytes(text)
        code, out, err = _main(capsys, ["transient", "--from", str(tmp_path / name),
                                        "--holdup", "3", "--t-final", "0.01", "--cells", "20",
                                        "--json"])
        assert code == 0, err
        results.append({k: v for k, v in json.loads(out).items()
                        if k not in ("wall_time_s", "start")})
    assert results[0] == results[1]


def test_a_second_ctrl_c_ends_cleanly(tmp_path) -> None:
    """Two SIGINTs in a row: exit 130 with the first's message, no "Exception ignored" nor a
    traceback, every CSV row whole."""
    table = tmp_path / "run.csv"
    proc = subprocess.Popen([str(BIN / "granflow"), "transient", "--holdup", "5", "--t-final",
                             "4000", "--cells", "400", "--csv", str(table), "--checkpoint",
                             str(tmp_path / "ck.npz"), "--checkpoint-every", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not table.exists()
                                           or len(table.read_text().splitlines()) < 5):
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.02)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Exception ignored" not in err and "Traceback" not in err, err
    lines = table.read_text().splitlines()
    assert all(len(line.split(",")) == len(lines[0].split(",")) for line in lines)
    assert np.load(tmp_path / "ck.npz")["states"].ndim == 2
    assert os.path.getsize(table) > 0
