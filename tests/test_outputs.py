"""Outputs of the command line (issue 20, items 1-6): every output of a run, with the files its
format adds, is checked before any work (distinct files, names the file system allows, folders
where folders are wanted, not another run's); a refused run changes no file; writes are atomic
and leave no temporary; a second run writing the same file refuses; a full disk is one line and
exit 1; an unwritable JIT cache falls back to a temporary one.  Small runs (--cells 20)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from granflow_fem.app import main as cli
from granflow_fem.core.files import TEMPORARY

CELLS = ["--cells", "20"]
T = ["transient", "--holdup", "2", "--t-final", "0.5", *CELLS]
GRANFLOW = str(Path(sys.executable).parent / "granflow")


def run(capsys, argv: list[str]) -> tuple[int, str]:
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    return code, err[-1] if err else ""


def temporaries(folder: Path) -> list[Path]:
    return list(folder.rglob(TEMPORARY.format(pid="*", n="*"))) + list(folder.rglob(".*.lock"))


@pytest.mark.parametrize("extra, words", [
    (["--xdmf", "c.xdmf", "--csv", "c.h5"], ["--csv c.h5", "--xdmf c.xdmf (its HDF5 file"]),
    (["--xdmf", "c.xdmf", "--checkpoint", "c.h5"], ["--checkpoint c.h5", "--xdmf c.xdmf"]),
    (["--xdmf", "s.xdmf", "--spacetime", "s.xdmf"], ["--xdmf s.xdmf", "--spacetime s.xdmf"]),
    (["--spacetime", "m.xdmf", "--csv", "m.h5"], ["--csv m.h5", "--spacetime m.xdmf (its"]),
    (["--csv", "a.csv", "--checkpoint", "a.csv"], ["--csv a.csv", "--checkpoint a.csv"]),
    (["--csv", "d/e.csv", "--checkpoint", "d"], ["lies inside --checkpoint d"]),
])
def test_outputs_that_are_one_file_are_refused(capsys, tmp_path, monkeypatch, extra, words):
    monkeypatch.chdir(tmp_path)
    code, last = run(capsys, T + extra)
    assert code == 2 and all(w in last for w in words), last
    assert list(tmp_path.iterdir()) == []                    # nothing made


def test_an_output_that_is_the_from_file(capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert cli.main(T + ["--checkpoint", "ck.npz", "--xdmf", "p.xdmf"]) == 0
    capsys.readouterr()
    code, last = run(capsys, ["transient", "--from", "ck.npz", "--t-final", "1", *CELLS,
                              "--csv", "ck.npz"])
    assert code == 2 and "--csv ck.npz is the --from file" in last
    code, last = run(capsys, ["transient", "--from", "ck.npz", "--t-final", "1", *CELLS,
                              "--checkpoint", "ck.npz"])       # a checkpoint continued
    assert code == 0, last


def test_a_refused_run_keeps_every_file(capsys, tmp_path) -> None:
    keep = tmp_path / "keep.csv"
    keep.write_text("precious\n")
    for extra in (["--spacetime", str(tmp_path / "keep.png")],
                  ["--xdmf", str(tmp_path / "x.xdmf"), "--spacetime", str(tmp_path / "x.xdmf")],
                  ["--tol", "0.1", "--cells", "30"]):
        code, _ = run(capsys, T + ["--csv", str(keep)] + extra)
        assert code == 2 and keep.read_text() == "precious\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.csv"]


def test_outputs_are_whole_and_leave_no_temporary(capsys, tmp_path) -> None:
    out = tmp_path / "o"
    argv = T + ["--csv", f"{out}/r.csv", "--xdmf", f"{out}/r.xdmf", "--checkpoint",
                f"{out}/ck.npz", "--spacetime", f"{out}/st.xdmf"]
    assert cli.main(argv) == 0
    assert sorted(p.name for p in out.iterdir()) == ["ck.npz", "r.csv", "r.h5", "r.xdmf",
                                                     "st.h5", "st.xdmf"]
    lines = (out / "r.csv").read_text().splitlines()
    assert len(lines) > 3 and all(len(x.split(",")) == 11 for x in lines)
    assert temporaries(tmp_path) == []


def test_a_killed_run_leaves_temporaries_the_next_run_removes(capsys, tmp_path) -> None:
    stale = tmp_path / TEMPORARY.format(pid=2 ** 22 + 1, n=0)     # no such process
    stale.write_text("torn")
    assert cli.main(T + ["--csv", str(tmp_path / "r.csv")]) == 0
    assert not stale.exists()


@pytest.mark.parametrize("argv, words", [
    (T + ["--csv", "{tmp}"], "--csv '{tmp}': is a directory"),
    (T + ["--xdmf", "{tmp}"], "--xdmf '{tmp}': is a directory"),
    (T + ["--csv", "{tmp}/plain/x.csv"], "--csv {tmp}/plain/x.csv: cannot create the directory"),
    (T + ["--csv", "{tmp}/" + "a" * 252], "longer than the"),
    (T + ["--checkpoint", "{tmp}/" + "b" * 300 + "/ck.npz"], "is 300 bytes, longer than"),
    (T + ["--checkpoint", "/proc/granflow/ck.npz"], "--checkpoint /proc/granflow/ck.npz"),
    (["branch", "--from", "3", "--to", "3.5", *CELLS, "--out", "{tmp}/" + "c" * 250], "--out"),
    (["atlas", "--from", "14", "--to", "15", *CELLS, "--out", "{tmp}/plain"],
     "--out {tmp}/plain: is a file, give a folder"),
])
def test_bad_output_paths(capsys, tmp_path, argv, words) -> None:
    (tmp_path / "plain").write_text("a file\n")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code, last = run(capsys, argv)
    assert code == 2 and words.replace("{tmp}", str(tmp_path)) in last, last
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain"]


def test_a_missing_folder_is_made(capsys, tmp_path) -> None:
    assert cli.main(T + ["--csv", str(tmp_path / "a" / "b" / "r.csv")]) == 0
    assert (tmp_path / "a" / "b" / "r.csv").is_file()


def test_a_second_run_on_the_same_output_refuses(tmp_path) -> None:
    csv = tmp_path / "r.csv"
    first = subprocess.Popen([GRANFLOW, "transient", "--holdup", "5", "--t-final", "100",
                              "--dt-max", "0.01", *CELLS, "--csv", str(csv)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / ".r.csv.lock").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        second = subprocess.run([GRANFLOW, *T, "--csv", str(csv)], capture_output=True,
                                text=True, timeout=120)
        assert second.returncode == 2, second.stderr
        assert "another granflow run" in second.stderr and "--csv" in second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
    finally:
        first.terminate()
        first.communicate(timeout=60)
    assert first.returncode == 130
    rows = csv.read_text().splitlines()
    assert len(rows) > 2 and all(len(r.split(",")) == 11 for r in rows)
    assert temporaries(tmp_path) == []


@pytest.fixture
def full_disk(tmp_path):
    """A 1 MiB tmpfs (needs mount rights: skipped otherwise)."""
    folder = tmp_path / "full"
    folder.mkdir()
    if shutil.which("mount") is None or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(folder)],
            capture_output=True).returncode != 0:
        pytest.skip("cannot mount a 1 MiB tmpfs here (needs root or CAP_SYS_ADMIN)")
    (folder / "filler").write_bytes(b"\0" * (1024 - 96) * 1024)   # 96 KiB left: full soon
    yield folder
    subprocess.run(["umount", str(folder)], capture_output=True)


@pytest.mark.parametrize("option, name, t_final", [("--csv", "r.csv", "100"),
                                                   ("--xdmf", "r.xdmf", "100"),
                                                   ("--spacetime", "r.vtu", "5")])
def test_a_full_disk_is_one_line_and_exit_1(full_disk, option, name, t_final) -> None:
    argv = [GRANFLOW, "transient", "--holdup", "5", "--t-final", t_final, "--dt-max", "0.01",
            *CELLS, "--every", "1", option, str(full_disk / name)]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0]
    assert str(full_disk) in lines[0] and "Traceback" not in proc.stderr
    if option == "--csv":             # the rows so far, each whole
        rows = (full_disk / name).read_text().splitlines()
        assert len(rows) > 100 and all(len(r.split(",")) == 11 for r in rows)
    if option == "--spacetime":       # written whole or not at all
        assert not (full_disk / name).exists()
    assert temporaries(full_disk) == []


@pytest.mark.parametrize("env", [{"XDG_CACHE_HOME": "{tmp}/plain"},
                                 {"HOME": "/proc/granflow-home", "XDG_CACHE_HOME": ""}])
def test_an_unwritable_jit_cache_falls_back(tmp_path, env) -> None:
    (tmp_path / "plain").write_text("a file\n")
    environ = dict(os.environ, **{k: v.replace("{tmp}", str(tmp_path)) for k, v in env.items()})
    proc = subprocess.run([GRANFLOW, "steady", "--depth", "5", *CELLS, "--json"], env=environ,
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot be written" in lines[0] and "compiling in" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain"]   # no ./fenics
