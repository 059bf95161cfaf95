"""A user's model file: a Python file that defines closures in place of the paper's.

The file defines, at module level, functions named as the closures of
:class:`granflow_fem.physics.closures.ClosureSet` (``g0``, ``f1``, ``f2``, ``bulk_viscosity``,
``f3``, ``f5``, ``frictional_normal_stress``, the Coulomb and wall laws, ``surface_load``), each
with the arguments of the closure it replaces, by the same names, optionally after ``self`` (the
set, to call the other closures: ``self.g0(nu, nu0)``).  Every closure it does not define stays
the paper's, and the paper's closures built on one it replaces use the replacement (a new g0
changes f1, f2, f3, f5, the bulk viscosity and the wall laws).  ``NAME = "..."`` names the set
(default: the file's stem); functions whose names start with "_" are helpers;
``CLOSURES = "radial=CarnahanStarling,..."`` puts closures of the menu
(:mod:`granflow_fem.physics.menu`) under the file's.  For example::

    NAME = "carnahan-starling"

    def g0(nu, nu0):
        x = nu / nu0
        return (1.0 - 0.5 * x) / (1.0 - x) ** 3

A closure must evaluate on numpy arrays and on UFL expressions alike (arithmetic, ``**`` and
the namespace ``backend(...)`` of :mod:`granflow_fem.physics.closures` for sqrt, exp, where, ...).
:func:`load_model` refuses, with a :class:`ModelFileError` naming the file and the function, a
file it cannot read or compile, one that raises when run, defines no closure or a function of
another name, a closure that is not callable or has other arguments, and a set whose closures
raise, return something else than numbers or non-finite values, or differ between numpy and UFL
on the probe (:func:`probe`: concentrations across (0, nu0) and the paper's parameters).
"""

from __future__ import annotations

import difflib
import math
import numbers
import types
from collections.abc import Callable
from pathlib import Path

import numpy as np
import ufl
import basix.ufl

from ..core.errors import ModelFileError, ParameterError
from ..core.parameters import Parameters
from .closures import CLOSURES, LUN_JOHNSON_JACKSON, ClosureSet, signature_of, takes_self

PROBE_POINTS = 41          # probe points across the range of each field (numpy)
PROBE_UFL_EVERY = 8        # every 8th of them is also evaluated as a UFL expression
PROBE_RTOL = 1e-9          # numpy and UFL values must agree to this (relative to the largest)


def load_model(path: Path | str, base: ClosureSet = LUN_JOHNSON_JACKSON,
               select: Callable[[str, ClosureSet], ClosureSet] | None = None) -> ClosureSet:
    """The closure set of the model file ``path``: ``base`` with the file's closures in place of
    its own, checked by :func:`probe`.  A file's CLOSURES selection is ``select(CLOSURES,
    base)`` under them (the menu's selection with the run's parameters).  Its name is the file's NAME or stem, its metadata the
    file and the sha256 of its text.  ModelFileError (one line: the file, the function, what
    is wrong) for a file that cannot be used."""
    path = Path(path)
    where = f"model file {path}"
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ModelFileError(f"{where}: cannot be read ({_line(err)})") from None
    try:
        code = compile(text, str(path), "exec")
    except (SyntaxError, ValueError) as err:
        at = f" at line {err.lineno}" if getattr(err, "lineno", None) else ""
        raise ModelFileError(f"{where}: syntax error{at}: {getattr(err, 'msg', _line(err))}"
                             ) from None
    namespace: dict = {"__name__": "granflow_model", "__file__": str(path)}
    try:
        exec(code, namespace)
    except Exception as err:      # whatever the user's code raises is the file's fault
        raise ModelFileError(f"{where}: raises when run: {_line(err)}") from None
    name = namespace.get("NAME", path.stem)
    if not (isinstance(name, str) and name.strip()):
        raise ModelFileError(f"{where}: NAME = {name!r} must be a non-empty string")
    strays = [k for k, v in namespace.items() if isinstance(v, types.FunctionType)
              and v.__code__.co_filename == str(path) and not k.startswith("_")
              and k not in CLOSURES]
    if strays:
        near = difflib.get_close_matches(strays[0], CLOSURES, n=1, cutoff=0.5)
        hint = f"did you mean {near[0]}? " if near else ""
        raise ModelFileError(f"{where}: function {strays[0]} is not a closure ({hint}helpers "
                             f"start with _; closures: {', '.join(CLOSURES)})")
    closures = {k: namespace[k] for k in CLOSURES if k in namespace}
    menu = namespace.get("CLOSURES")
    if menu is not None:
        if not (isinstance(menu, str) and select is not None):
            raise ModelFileError(f"{where}: CLOSURES = {menu!r} must be a string FAMILY=NAME"
                                 "[,...] read by the command line (--model)")
        try:
            base = select(menu, base)
        except ParameterError as err:
            raise ModelFileError(f"{where}: CLOSURES: {err}") from None
    if not closures and menu is None:
        raise ModelFileError(f"{where}: defines no closure (one of {', '.join(CLOSURES)})")
    for key, fn in closures.items():
        try:
            takes_self(key, fn)
        except TypeError as err:
            raise ModelFileError(f"{where}: {err}") from None
    result = base.replace(name.strip(), file=str(path), text=text, **closures)
    probe(result, where, tuple(closures))
    return result


def probe(closures: ClosureSet, where: str, own: tuple[str, ...] = CLOSURES) -> None:
    """Evaluate every closure of the set on numpy arrays across the probe's ranges, then on UFL
    expressions of the same values: ModelFileError (prefixed by ``where``) for the first closure
    that raises, returns something else than numbers, non-finite values or a UFL value that
    differs from the numpy one; a closure not in ``own`` (the file's) is named as using them."""
    x = np.linspace(0.0, 1.0, PROBE_POINTS)
    domain = ufl.Mesh(basix.ufl.element("Lagrange", "interval", 1, shape=(1,)))
    s = ufl.SpatialCoordinate(domain)[0]
    for key in CLOSURES:
        fn = getattr(closures, key)
        via = "" if key in own else f" (using the file's {', '.join(own)})"
        args = [a for a in signature_of(key) if a in PROBE_FIELDS or a in PROBE_CONSTANTS]

        def evaluate(on: str, at, m):
            try:
                with np.errstate(all="ignore"):
                    return fn(**{a: _probe_value(a, at, m) for a in args})
            except Exception as err:     # the user's code may raise anything
                raise ModelFileError(f"{where}: {key}{via} raises on {on}: {_line(err)}"
                                     ) from None

        values = evaluate("numpy arrays", x, np)
        problem = _numpy_problem(values, x) or \
            _ufl_problem(evaluate("UFL expressions", s, ufl), x, values)
        if problem:
            raise ModelFileError(f"{where}: {key}{via} {problem}")


def _probe_parameters() -> dict[str, float]:
    p = Parameters()
    return {"nu0": p.nu0, "e": p.e, "e_w": p.e_w, "specularity": p.specularity,
            "nu_min": p.nu_min, "Fr_star": p.Fr_star, "p": p.p, "n": p.n,
            "cos_theta": math.cos(math.radians(p.theta)), "p_f": p.p_f,
            "phi": math.radians(p.phi), "delta": math.radians(p.delta), "k": p.k_surface,
            "eps": p.eps}


PROBE_CONSTANTS = _probe_parameters()
FIXED = ("nu0", "p", "n", "k")      # plain numbers in the model's forms too
# the fields of the probe as functions of x in [0, 1] and the math namespace (numpy or ufl)
PROBE_FIELDS = {
    "nu": lambda x, m: PROBE_CONSTANTS["nu0"] * (0.005 + 0.99 * x),     # (0, nu0)
    "nu_s": lambda x, m: PROBE_CONSTANTS["nu0"] * (0.005 + 0.99 * x),
    "T": lambda x, m: m.exp(-9.0 + 12.0 * x),                           # 1.2e-4 ... 20
    "u": lambda x, m: 4.0 * x,
    "N_f": lambda x, m: 2.0 * x,
    "S": lambda x, m: 4.0 * x - 2.0,
    "Y": lambda x, m: x,
    "rate": lambda x, m: 2.0 * x - 1.0,
    "width": lambda x, m: 1e-3 * (1.0 + x),
}


def _probe_value(name: str, x, m):
    """The probe's value of an argument: a field of x, or a parameter (in UFL an expression
    equal to it, not a plain number, as the model's R-space scalars are)."""
    if name in PROBE_FIELDS:
        return PROBE_FIELDS[name](x, m)
    value = PROBE_CONSTANTS[name]
    return value if m is np or name in FIXED else value * (1.0 + x) / (1.0 + x)


def _numpy_problem(values, x: np.ndarray) -> str | None:
    """What is wrong with a closure's values on the numpy probe at x, or None."""
    if not isinstance(values, (numbers.Real, np.ndarray)) or \
            np.asarray(values).dtype.kind not in "biuf":
        return f"returns a {type(values).__name__} on numpy arrays, not numbers"
    if np.ndim(values) != 0 and np.shape(values) != x.shape:
        return f"returns an array of shape {np.shape(values)} for arguments of {x.shape}"
    bad = ~np.isfinite(np.broadcast_to(values, x.shape))
    if bad.any():
        nu = PROBE_FIELDS["nu"](x[bad][0], np)
        return f"returns non-finite values on the probe (first at nu = {nu:.4g}, " \
            f"nu0 = {PROBE_CONSTANTS['nu0']})"
    return None


def _ufl_problem(expr, x: np.ndarray, values) -> str | None:
    """What is wrong with a closure's UFL expression of the probe's coordinate, evaluated at
    every PROBE_UFL_EVERY-th point of x against its numpy ``values``, or None."""
    if not isinstance(expr, (ufl.core.expr.Expr, numbers.Real)):
        return f"returns a {type(expr).__name__} on UFL expressions, not a UFL expression"
    points = x[::PROBE_UFL_EVERY]
    try:
        at = np.array([float(ufl.as_ufl(expr)((t,))) for t in points])
    except Exception as err:         # UFL's pointwise evaluation of the user's expression
        return f"gives a UFL expression that cannot be evaluated ({_line(err)})"
    expected = np.broadcast_to(np.asarray(values, dtype=float), x.shape)[::PROBE_UFL_EVERY]
    scale = np.max(np.abs(expected))
    if not np.allclose(at, expected, rtol=PROBE_RTOL, atol=PROBE_RTOL * scale):
        return "gives other values on UFL expressions than on numpy arrays"
    return None


def _line(err: BaseException) -> str:
    """An exception as one line: its type and the first line of its message."""
    message = str(err).strip().splitlines()
    return f"{type(err).__name__}: {message[0]}" if message else type(err).__name__
