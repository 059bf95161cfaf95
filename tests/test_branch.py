"""The Fig 7a branch (frictional-collisional, smooth plane, 15 deg) through both folds."""

import csv
import json

import pytest

from granflow_fem.cli import main


def test_fig7a_branch_has_both_folds_and_extrema(tmp_path, capsys) -> None:
    out = tmp_path / "branch.csv"
    status = main(["branch", "--plane", "smooth", "--theta", "15", "--theory",
                  "frictional-collisional", "--from", "1", "--to", "30", "--out", str(out),
                  "--json"])
    assert status == 0
    summary = json.loads(capsys.readouterr().out)
    rows = list(csv.DictReader(open(out)))
    assert summary["points"] == len(rows) > 20
    for key in ("depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean",
                "nu_surface"):
        assert key in rows[0]
    depth = [float(r["depth"]) for r in rows]
    assert depth[0] == pytest.approx(1.0, abs=1e-9) and depth[-1] > 30.0
    # S-shaped: a fold back in h/d near 6.86 and a fold forward near 4.18
    folds = sorted(f["depth"] for f in summary["folds"])
    assert len(folds) == 2
    assert folds == pytest.approx([4.18444, 6.85605], abs=2e-4)
    kinds = [(e["kind"], e["mdot"]) for e in summary["mdot_extrema"]]
    assert [k for k, _ in kinds] == ["max", "min"]
    assert kinds[0][1] == pytest.approx(5.9537, abs=2e-3)
    assert kinds[1][1] == pytest.approx(1.4597, abs=2e-3)
    # a fold is where dh/ds changes sign: the CSV depths must turn back twice
    turns = sum(1 for a, b, c in zip(depth, depth[1:], depth[2:]) if (b - a) * (c - b) < 0)
    assert turns == 2
