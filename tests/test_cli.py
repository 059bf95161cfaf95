"""The ``granflow`` command line: JSON output of steady/haff/locked, errors and help."""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from granflow_fem.physics import analytic
from granflow_fem.app import main as cli
from granflow_fem.core.parameters import make_parameters

STEADY_ARGS = ["steady", "--plane", "smooth", "--theta", "15", "--theory",
               "frictional-collisional", "--depth", "9.89", "--json"]
STEADY_KEYS = {"depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean",
               "nu_surface", "converged", "newton_iterations"}
PROFILE_KEYS = {"y_over_h", "nu", "u_star", "T_star", "normal_stress_collisional",
                "normal_stress_frictional"}
VALUE_KEYS = ("depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean", "nu_surface")


def granflow_command() -> list[str]:
    script = Path(sys.executable).parent / "granflow"
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", "granflow_fem"]


def run_main(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def check_steady_json(data, table3):
    assert STEADY_KEYS <= set(data)
    assert data["converged"] is True
    assert isinstance(data["newton_iterations"], int) and data["newton_iterations"] >= 1
    # the same discretization as the session's Table 3 solve: the same numbers
    for key in VALUE_KEYS:
        assert data[key] == pytest.approx(table3.values[key], rel=1e-9), key


# --- steady ---------------------------------------------------------------------------------------
def test_steady_json_subprocess(table3):
    proc = subprocess.run(granflow_command() + STEADY_ARGS, capture_output=True, text=True,
                          timeout=300)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)                    # the whole stdout is one JSON object
    assert isinstance(data, dict)
    check_steady_json(data, table3)
    assert "profiles" not in data


def test_steady_json_profiles_in_process(capsys, table3):
    code, out, err = run_main(capsys, STEADY_ARGS + ["--profiles"])
    assert code == 0, err
    data = json.loads(out)
    check_steady_json(data, table3)
    prof = data["profiles"]
    assert set(prof) == PROFILE_KEYS
    lengths = {len(v) for v in prof.values()}
    assert lengths == {len(table3.profiles["nu"])}
    assert prof["y_over_h"][0] == 0.0 and prof["y_over_h"][-1] == pytest.approx(1.0, rel=1e-14)
    assert prof["nu"] == pytest.approx(list(table3.profiles["nu"]), rel=1e-9)
    assert prof["T_star"] == pytest.approx(list(table3.profiles["T"]), rel=1e-9)
    assert prof["u_star"][0] == pytest.approx(data["u_slip"], rel=1e-6)
    assert prof["u_star"][-1] == pytest.approx(data["u_surface"], rel=1e-6)


# --- haff and locked --------------------------------------------------------------------------------
def test_haff_json(capsys):
    code, out, err = run_main(capsys, ["haff", "--plane", "smooth", "--theta", "15", "--json"])
    assert code == 0 and err == ""
    data = json.loads(out)
    assert data["case"] == 1
    assert round(data["theta0_deg"], 2) == 15.49
    assert data["depth"] == pytest.approx(17.10, abs=5e-3)
    for key in ("L", "M", "l", "m"):
        assert isinstance(data[key], float) and data[key] > 0, key
    assert data["L"] / data["M"] > data["l"] / data["m"]        # Case 1 (smooth plane)


def test_haff_above_theta0_has_no_solution(capsys):
    code, out, err = run_main(capsys, ["haff", "--theta", "15.5", "--json"])
    data = json.loads(out)
    assert code == 1 and data["case"] is None and data["depth"] is None
    assert "theta0 = 15.49" in data["reason"] and "no solution" in err


def test_haff_text_output(capsys):
    code, out, _ = run_main(capsys, ["haff", "--theta", "15"])
    assert code == 0
    lines = {line.split(":")[0].strip(): line.split(":", 1)[1].strip() for line in out.splitlines()}
    assert lines["case"] == "1"
    assert round(float(lines["theta0_deg"]), 2) == 15.49                 # paper section 4


def test_locked_json(capsys):
    code, out, err = run_main(capsys, ["locked", "--plane", "smooth", "--theta", "15",
                                       "--depth", "9.89", "--json"])
    assert code == 0 and err == ""
    data = json.loads(out)
    assert {"mdot", "T_base", "u_slip", "u_surface", "nu_mean", "Y_L"} <= set(data)
    direct = analytic.locked_flow(make_parameters("smooth", theta=15.0), 9.89)
    for key in ("mdot", "T_base", "u_slip", "u_surface", "nu_mean", "Y_L"):
        assert data[key] == pytest.approx(direct[key], rel=1e-12), key
    # Table 3, explicit column, within 1 %
    explicit = {"nu_mean": 0.566, "T_base": 0.1195, "u_slip": 0.4236, "Y_L": 0.0744,
                "u_surface": 0.4445, "mdot": 3.980}
    for key, value in explicit.items():
        assert data[key] == pytest.approx(value, rel=0.01), key


# --- errors -------------------------------------------------------------------------------------------
BAD_INPUT = [
    (["steady", "--e", "1.5", "--depth", "9.89"], "e = 1.5"),
    (["steady", "--depth", "-1"], "depth = -1"),
    (["steady", "--holdup", "0"], "holdup = 0"),
    (["steady", "--depth", "3", "--holdup", "2"], "--depth and --holdup"),
    (["steady", "--nu0", "0.8", "--depth", "3"], "nu0 = 0.8"),
    (["steady", "--nu-min", "0.7", "--depth", "3"], "nu_min = 0.7"),
    (["steady", "--theta", "95", "--depth", "3"], "theta = 95"),
    (["steady", "--pf", "2", "--depth", "3"], "p_f = 2"),
    (["steady", "--units", "si", "--rho-p", "-2900", "--depth", "3"], "rho_p = "),
    (["steady", "--cells", "2", "--depth", "3"], "cells = 2"),
    (["haff", "--e", "1.5"], "e = 1.5"),
    (["haff", "--d", "-0.1"], "d = -0.1"),
    (["locked", "--depth", "-1"], "depth = -1"),
    (["locked", "--e-w", "0", "--depth", "9.89"], "e_w = 0"),
]


@pytest.mark.parametrize("argv, names", BAD_INPUT, ids=[" ".join(a) for a, _ in BAD_INPUT])
def test_bad_input_exits_2_with_one_line(capsys, argv, names):
    code, out, err = run_main(capsys, argv)
    assert code == 2
    assert out == ""
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"granflow {argv[0]}: error: ")
    assert names in lines[0]


@pytest.mark.parametrize("argv, option", [
    (["steady", "--theory", "kinetic", "--depth", "3"], "--theory"),
    (["steady", "--plane", "wavy", "--depth", "3"], "--plane"),
    (["locked", "--theta", "15"], "--depth"),
    (["haff", "--e", "abc"], "--e"),
])
def test_argparse_errors_exit_2(capsys, argv, option):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and option in err.strip().splitlines()[-1]


# --- help ---------------------------------------------------------------------------------------------
def subcommands():
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(action.choices)


def test_subcommands_present():
    assert {"steady", "haff", "locked"} <= set(subcommands())


@pytest.mark.parametrize("argv", [[]] + [[name] for name in subcommands()])
def test_help(capsys, argv):
    with pytest.raises(SystemExit) as info:
        cli.main(argv + ["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: granflow" + (f" {argv[0]}" if argv else ""))
    if argv:
        assert "--plane" in out and "--json" in out


def test_an_option_that_needs_another_is_refused(capsys):
    """--profiles only has a meaning in the JSON document: without --json it is refused before
    any work (exit 2), naming both options."""
    code, out, err = run_main(capsys, ["steady", "--depth", "9.89", "--profiles"])
    assert code == 2 and out == ""
    assert "--profiles" in err and "--json" in err and len(err.strip().splitlines()) == 1
