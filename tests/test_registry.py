"""The parameter registry (core.parameters.REGISTRY) and what is generated from it, and the first
point of every parameter branch (issue 19 item 2).

- Registry: every Parameters field is declared once, in the field order of the dataclass; the
  command-line flags keep their spellings and are unique, and the parser offers them with the
  registry's help; SI input converts to Table 1's cgs values and back; a range refuses its open
  bounds and takes its closed ones, with the messages of tests/test_params.py; the metadata
  holds every parameter, and metadata_changes lists the items two of them differ in.
- Branch start: for every continuable parameter, the first point of its branch from a FROM
  other than the plane's value is the state SteadyStates(params with FROM).solve(hold, at) finds
  (mdot*, depth, hold-up to 1e-9), on a 40-cell mesh (which takes the coarse walk of a cold
  start); the branch leaves the walk table of the plane's parameters as it was (a walk of the
  FROM parameters stored under their key made the next steady solve at the plane's values fail);
  a FROM without a steady state is named in the failure.
"""

from __future__ import annotations

import argparse
import json
import dataclasses
import math

import pytest

from granflow_fem.chute import steady as chute_module
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.core.errors import NoSteadyState, ParameterError
from granflow_fem.core.parameters import (CONTINUATION, REGISTRY, UNITS, Parameters, continuation,
                                          make_parameters, metadata_changes, option_specs,
                                          to_cgs)
from granflow_fem.discretize.model import ChuteModel, Discretization

FIELDS = ("theta", "e", "e_w", "phi", "delta", "specularity", "nu0", "nu_min", "rho_p", "d", "Fr",
          "p", "n", "g", "p_f", "k_surface", "eps", "friction")
FLAGS = ("--theta", "--e", "--e-w", "--phi", "--delta", "--specularity", "--nu0", "--nu-min",
         "--rho-p", "--d", "--Fr", "--p", "--n", "--g", "--pf", "--k-surface", "--eps",
         "--friction")


# --- registry ----------------------------------------------------------------------------------
def test_every_field_declared_once_in_field_order() -> None:
    fields = [f.name for f in dataclasses.fields(Parameters)]
    assert tuple(fields) == FIELDS == tuple(REGISTRY)
    assert all(REGISTRY[name].name == name for name in REGISTRY)
    # positional construction keeps the field order of the dataclass
    assert Parameters(16.0, 0.9).theta == 16.0 and Parameters(16.0, 0.9).e == 0.9


def test_flags_unique_and_spelled_as_before() -> None:
    specs = option_specs()
    assert tuple(s.flag for s in specs) == FLAGS
    assert len({s.dest for s in specs}) == len(specs) == len(FIELDS)
    assert [s.flag for s in option_specs(exclude={"p_f"})] == [f for f in FLAGS if f != "--pf"]
    helps = {s.dest: s.help for s in specs}
    assert helps["theta"] == "inclination of the plane [deg] (default 15)"
    assert helps["rho_p"] == "particle density [g/cm^3, or kg/m^3 with --units si]"
    assert helps["eps"].endswith("(default 1e-6), a shear rate with regularized (1e-4)")


def test_parser_offers_the_registry_options() -> None:
    """Every finite-element subcommand of the parser has each option of the registry with its
    dest, default and help."""
    from granflow_fem.app import main as cli

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    actions = {a.option_strings[0]: a for a in sub.choices["steady"]._actions if a.option_strings}
    for spec in option_specs():
        a = actions[spec.flag]
        assert (a.dest, a.default) == (spec.dest, spec.default), spec.flag
        assert a.help % {"default": a.default} == spec.help, spec.flag


def test_parsed_options_make_the_parameters() -> None:
    parser = argparse.ArgumentParser()
    for s in option_specs():
        parser.add_argument(s.flag, dest=s.dest, type=s.type, default=s.default, help=s.help,
                            choices=s.choices)
    args = parser.parse_args(["--e-w", "0.8", "--nu-min", "0.4", "--pf", "0.5", "--Fr", "0.6"])
    p = make_parameters("smooth", None, "cgs", **{k: v for k, v in vars(args).items()
                                                  if k != "friction"}, friction=args.friction)
    assert (p.theta, p.e_w, p.nu_min, p.p_f, p.Fr, p.friction) == (15.0, 0.8, 0.4, 0.5, 0.6,
                                                                   "inverse")


@pytest.mark.parametrize("name, si, cgs", [("rho_p", 2900.0, 2.9), ("d", 0.001, 0.1),
                                           ("Fr", 0.05, 0.5), ("g", 9.81, 981.0)])
def test_si_round_trip(name, si, cgs) -> None:
    assert to_cgs(name, si, "si") == pytest.approx(cgs, rel=1e-15)
    assert to_cgs(name, si, "si") / REGISTRY[name].si == pytest.approx(si, rel=1e-15)
    assert to_cgs(name, cgs) == cgs
    assert getattr(make_parameters(units="si", **{name: si}), name) == pytest.approx(cgs,
                                                                                    rel=1e-15)
    assert UNITS["si"][name] == REGISTRY[name].si_unit and UNITS["cgs"][name] == \
        REGISTRY[name].unit
    assert to_cgs("theta", 20.0, "si") == 20.0        # dimensionless and angles: no factor


# (field, bound, accepted): the bounds of each range as tests/test_params.py and
# tests/test_properties.py state them
BOUNDS = [
    ("theta", 0.0, False), ("theta", 90.0, False), ("e", 0.0, False), ("e", 1.0, True),
    ("e_w", 0.0, False), ("e_w", 1.0, True), ("phi", 0.0, True), ("phi", 90.0, False),
    ("delta", 0.0, True), ("delta", 90.0, False), ("specularity", 0.0, True),
    ("specularity", 1.0, True), ("nu0", 0.0, False), ("nu0", 0.74, True),
    ("nu_min", 0.0, True), ("nu_min", 0.65, False), ("rho_p", 0.0, False), ("d", 0.0, False),
    ("Fr", 0.0, True), ("p", 1.0, True), ("n", 0.0, False), ("g", 0.0, False),
    ("p_f", 0.0, True), ("p_f", 1.0, True), ("k_surface", 0.0, False), ("eps", 0.0, False),
]


@pytest.mark.parametrize("name, bound, accepted", BOUNDS)
def test_range_bounds(name, bound, accepted) -> None:
    if accepted:
        assert getattr(Parameters(**{name: bound}), name) == bound
    else:
        with pytest.raises(ParameterError, match=rf"^{name} = {bound!r} is outside "):
            Parameters(**{name: bound})


def test_bounds_cover_every_range() -> None:
    assert {n for n, _, _ in BOUNDS} == {n for n, p in REGISTRY.items() if p.range}
    assert {n for n, _, _ in BOUNDS} == set(FIELDS) - {"friction"}


@pytest.mark.parametrize("kwargs, message", [
    (dict(theta=90.0), "theta = 90.0 is outside (0, 90) deg"),
    (dict(e=1.5), "e = 1.5 is outside (0, 1]"),
    (dict(nu_min=0.65), "nu_min = 0.65 is outside [0, nu0 = 0.65)"),
    (dict(p=0.5), "p = 0.5 is outside [1, inf)"),
    (dict(g=math.inf), "g = inf is outside (0, inf)"),
    (dict(friction="forward"), "friction = 'forward' is not one of ['inverse', 'regularized']"),
])
def test_messages(kwargs, message) -> None:
    with pytest.raises(ParameterError) as info:
        Parameters(**kwargs)
    assert str(info.value) == message


def test_metadata_and_changes() -> None:
    p = make_parameters("rough", theta=19.5)
    meta = p.metadata()
    assert list(meta) == list(FIELDS) and meta["eps"] == 1e-6 and meta["friction"] == "inverse"
    assert all(meta[k] == getattr(p, k) for k in FIELDS)
    assert metadata_changes(meta, dict(meta)) == []
    q = p.replace(theta=20.0, friction="regularized")
    assert metadata_changes(meta, q.metadata()) == [
        "theta 19.5 -> 20.0", "eps 1e-06 -> 0.0001", "friction 'inverse' -> 'regularized'"]
    assert metadata_changes({"theta": 15.0}, {"theta": 15.0, "cells": 40}) == ["cells None -> 40"]


def test_continuation_quantities() -> None:
    """Every parameter with a model scalar is continuable, and every R-space scalar of the model
    that is a parameter is one of them, with the conversion set_parameters loads."""
    labels = {c.label for c in CONTINUATION.values()}
    assert labels == {"depth", "holdup", "theta", "e", "e_w", "phi", "delta", "specularity",
                      "nu_min", "Fr", "pf", "eps"}
    assert continuation("p_f").label == "pf" == continuation("pf").label
    assert continuation("H").label == "holdup" and continuation("Fr_star").label == "Fr"
    with pytest.raises(ValueError, match="unknown continuation parameter 'nu0'"):
        continuation("nu0")
    p = make_parameters("rough", theta=19.5)
    model = ChuteModel(p, Discretization(cells=4))
    for c in CONTINUATION.values():
        assert c.scalar in model.scalars
        if c.field is not None:
            assert model.scalar(c.scalar) == pytest.approx(getattr(p, c.field) * c.scale(p),
                                                           rel=1e-15), c.label
    assert CONTINUATION["theta"].scale(p) == math.pi / 180.0
    assert model.scalar("Fr_star") == p.Fr_star


# --- the first point of a parameter branch -----------------------------------------------------
DISC = Discretization(cells=40)
DEPTH = 9.89
# a FROM of each continuable parameter other than the smooth plane's value, with a steady state
# at h/d 9.89 (mdot* 13.5 at theta 16, 2.9 to 4.1 for the others; 4.12 at the plane's values)
FROM = {"theta": 16.0, "e": 0.9, "e_w": 0.9, "phi": 30.0, "delta": 13.0, "specularity": 0.3,
        "nu_min": 0.49, "Fr": 0.6, "pf": 0.9, "eps": 1e-4}
PLANE = make_parameters("smooth", "frictional-collisional")
KEYS = ("mdot", "depth", "holdup")


def close(a: dict, b: dict) -> bool:
    return all(abs(a[k] - b[k]) <= 1e-9 * abs(b[k]) for k in KEYS)


@pytest.fixture(scope="module")
def plane_state(tmp_path_factory) -> dict:
    """The steady state at h/d 9.89 for the plane's parameters, from an empty walk table."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(chute_module, "WALKS", tmp_path_factory.mktemp("plane"))
        return SteadyStates(PLANE, DISC).solve("depth", DEPTH).values


def test_every_continuable_parameter_has_a_from() -> None:
    assert set(FROM) == {c.label for c in CONTINUATION.values() if c.field is not None}
    assert all(FROM[c.label] != getattr(PLANE, c.field) for c in CONTINUATION.values()
               if c.field is not None)


@pytest.mark.parametrize("label", sorted(FROM))
def test_branch_starts_at_the_steady_state_of_from(label, tmp_path, monkeypatch,
                                                   plane_state) -> None:
    c = CONTINUATION[label]
    value = FROM[label]
    monkeypatch.setattr(chute_module, "WALKS", tmp_path / "branch")
    chute = SteadyStates(PLANE, DISC)
    items = chute.branch(value, value * 1.01, parameter=label, hold="depth", at=DEPTH)
    first = next(items)
    assert chute.params == c.at(PLANE, value)         # the parameters in use while it runs
    items.close()
    assert chute.params == PLANE
    assert first.values[label] == pytest.approx(value, rel=1e-14)
    # the walk table the branch wrote leaves the plane's own state as it was
    assert close(SteadyStates(PLANE, DISC).solve("depth", DEPTH).values, plane_state)
    monkeypatch.setattr(chute_module, "WALKS", tmp_path / "steady")
    direct = SteadyStates(c.at(PLANE, value), DISC).solve("depth", DEPTH).values
    assert close(first.values, direct), (first.values, direct)
    assert not close(direct, plane_state)              # FROM is a different state


def test_branch_at_fixed_holdup_starts_at_the_steady_state_of_from(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(chute_module, "WALKS", tmp_path / "branch")
    holdup = 3.57
    items = SteadyStates(PLANE, DISC).branch(16.0, 15.9, parameter="theta", hold="H", at=holdup)
    first = next(items)
    items.close()
    monkeypatch.setattr(chute_module, "WALKS", tmp_path / "steady")
    direct = SteadyStates(PLANE.replace(theta=16.0), DISC).solve("H", holdup).values
    assert close(first.values, direct), (first.values, direct)


def test_no_first_point_names_from(tmp_path, monkeypatch) -> None:
    """At theta 12 deg the layer of h/d 9.89 locks: the failure names theta = 12, not the
    plane's 15."""
    monkeypatch.setattr(chute_module, "WALKS", tmp_path)
    chute = SteadyStates(PLANE, DISC)
    with pytest.raises(NoSteadyState, match=r"^no first point of the theta branch at theta = 12 "
                                            r"deg: no steady state at depth = 9.89"):
        next(chute.branch(12.0, 12.5, parameter="theta", hold="depth", at=DEPTH))
    assert chute.params == PLANE


@pytest.mark.parametrize("flag, label, value", [("--theta", "theta", "16"), ("--e", "e", "0.9"),
                                                ("--phi", "phi", "30")])
def test_branch_command_starts_where_steady_finds_the_state(tmp_path, capsys, flag, label,
                                                            value) -> None:
    """The issue's reproducer on the command line: the first row of a parameter branch from
    FROM is the state `granflow steady` finds with the parameter's option at FROM."""
    from granflow_fem.app.main import main

    out = tmp_path / "b.csv"
    argv = ["--depth", "9.89", "--cells", "40"]
    assert main(["branch", "--parameter", label, "--from", value, "--to",
                 str(float(value) * 0.99), *argv, "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["steady", flag, value, *argv, "--json"]) == 0
    steady = json.loads(capsys.readouterr().out)
    first = dict(zip(*(line.split(",") for line in out.read_text().splitlines()[:2])))
    assert float(first[label]) == float(value)
    for key in ("mdot", "holdup", "depth"):
        assert float(first[key]) == pytest.approx(steady[key], rel=1e-10), key


def test_make_parameters_takes_the_command_line_names() -> None:
    """make_parameters takes a parameter by its field or by its command-line name (--pf ->
    pf), in the units of ``units`` as the options are."""
    assert make_parameters(pf=0.5) == make_parameters(p_f=0.5)
    assert make_parameters(units="si", rho_p=2900.0).rho_p == pytest.approx(2.9, rel=1e-15)
