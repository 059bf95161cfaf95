"""The parameters of a chute flow: one registry, and what is generated from it.

Every physical and numerical parameter is declared once, in REGISTRY (:class:`Param`): its
name, the paper's symbol, unit and SI conversion, default on each plane of the paper's Table 1,
valid range, help text, command-line flag and, for those the model holds in an R-space scalar,
the conversion to that scalar (which makes it a continuation parameter).  Generated from it:
the :class:`Parameters` dataclass with its validation, PLANES, :func:`make_parameters`, the
continuation quantities CONTINUATION, the metadata of outputs and checkpoints
(:meth:`Parameters.metadata`, :func:`metadata_changes`) and the command-line option specs
(:func:`option_specs`).

Dimensional inputs follow Table 1 (cgs).  SI input is converted once, here, at the boundary of
the code; everything downstream is dimensionless (docs/model.md §1):

    A = h/d,  B = tan(theta),  C = 1 - e_w^2,  D = phi',  Fr* = Fr / (rho_p g d)     (A8, A21b)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from .errors import ParameterError

THEORIES = {"collisional": 0.0, "frictional-collisional": 1.0}
FRICTION_LAWS = ("inverse", "regularized")
# default width eps of each friction law: the inverse law's error is O(eps^2) with a large
# constant (the plug is cold, so its creep rate eps^2 N^2/(f2 sqrt(T*) ...) is amplified):
# mdot* at Table 3 moves 6e-6 from eps = 1e-4 to 0, 7e-10 from 1e-6 to 0
DEFAULT_EPS = {"inverse": 1e-6, "regularized": 1e-4}
PLANE_NAMES = ("smooth", "rough")


def _fr_star(p: Any, Fr: float) -> float:
    """Fr* = Fr / (rho_p g d), eq. (A21b), of the stress coefficient Fr with p's rho_p, g, d."""
    return Fr / (p.rho_p * p.g * p.d)


def _short(x: float) -> str:
    """A number as the help texts write it (15, 1e-4: not 15.0, 0.0001 or 1e-04)."""
    if x != 0 and abs(x) < 1e-3:
        mantissa, exponent = f"{x:.12e}".split("e")
        return f"{float(mantissa):g}e{int(exponent)}"
    return f"{x:g}"


@dataclass(frozen=True)
class Param:
    """The declaration of one parameter.

    Attributes:
        name: its field of :class:`Parameters` and keyword of :func:`make_parameters`.
        symbol: the paper's notation (docs/model.md §1).
        help: what it is: the command-line help, without the unit.
        default: its value on both planes of Table 1, or {plane: value}.
        range: the valid values as an interval, "(0, 1]": a bracket includes its bound, a
            parenthesis excludes it; a bound may name another parameter ("[0, nu0)"), "inf"
            leaves it open.  Empty for a choice.
        unit: its cgs unit ("deg": an angle in degrees; "": dimensionless).
        si_unit, si: a dimensional input's SI unit and the cgs value of one SI unit.
        flag: its command-line option.
        to_model: the model's R-space scalar at a value of this parameter, the others those
            of a parameter set (linear in the value; None: compiled into the forms or not used
            by the model).  A parameter with a scalar is a continuation parameter.
        scalar: the name of that scalar (default its own).
        branch: its name as a continuation parameter (default its own).
        choices: the values of a choice (the friction law).
        option_default: the command-line option defaults to ``default`` (shown in its help);
            otherwise an unset option leaves the plane's value.
    """

    name: str
    symbol: str
    help: str
    default: float | str | None | Mapping[str, float]
    range: str = ""
    unit: str = ""
    si_unit: str = ""
    si: float = 1.0
    flag: str = ""
    to_model: Callable[[Any, float], float] | None = None
    scalar: str = ""
    branch: str = ""
    choices: tuple[str, ...] = ()
    option_default: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "scalar", self.scalar or self.name)
        object.__setattr__(self, "branch", self.branch or self.name)

    def value(self, plane: str) -> float | str | None:
        """Its default on ``plane``."""
        return self.default[plane] if isinstance(self.default, Mapping) else self.default

    @property
    def type(self) -> Any:
        """The type of its Parameters field."""
        return str if self.choices else (float | None) if self.default is None else float

    def _ends(self) -> list[str]:
        """The two bounds of ``range`` as written: numbers, "inf" or parameter names."""
        return [b.strip() for b in self.range[1:-1].split(",")]

    def check(self, params: Any) -> None:
        """ParameterError "name = value is outside range" unless its value in ``params`` is a
        finite number in its range (or one of its choices)."""
        value = getattr(params, self.name)
        if self.choices:
            if value not in self.choices:
                raise ParameterError(f"{self.name} = {value!r} is not one of {list(self.choices)}")
            return
        lo, hi = (getattr(params, b) if b in REGISTRY else float(b) for b in self._ends())
        lo_in, hi_in = self.range[0] == "[", self.range[-1] == "]"
        ok = isinstance(value, (int, float)) and math.isfinite(value) \
            and (lo < value or lo_in and lo == value) and (value < hi or hi_in and value == hi)
        if not ok:
            shown = ", ".join(f"{b} = {getattr(params, b)}" if b in REGISTRY else b
                              for b in self._ends())
            where = f"{self.range[0]}{shown}{self.range[-1]}" + (" deg" if self.unit == "deg"
                                                                  else "")
            raise ParameterError(f"{self.name} = {value!r} is outside {where}")

    def help_text(self) -> str:
        """The command-line help: ``help``, the unit and the option's default."""
        unit = (f" [{self.unit}, or {self.si_unit} with --units si]" if self.si_unit
                else f" [{self.unit}]" if self.unit else "")
        if not self.option_default:
            return self.help + unit
        default = self.value(PLANE_NAMES[0])
        return self.help + unit + \
            f" (default {default if isinstance(default, str) else _short(default)})"


def _radians(_: Any, degrees: float) -> float:
    return math.radians(degrees)


def _itself(_: Any, value: float) -> float:
    return value


def _per_plane(smooth: float, rough: float) -> dict[str, float]:
    return dict(zip(PLANE_NAMES, (smooth, rough)))


REGISTRY: dict[str, Param] = {p.name: p for p in (
    Param("theta", "theta", "inclination of the plane", 15.0, "(0, 90)", "deg", flag="--theta",
          to_model=_radians, option_default=True),
    Param("e", "e", "particle-particle restitution coefficient",
          _per_plane(0.91, 0.91), "(0, 1]", flag="--e", to_model=_itself),
    Param("e_w", "e_w", "particle-wall restitution coefficient",
          _per_plane(0.91, 0.80), "(0, 1]", flag="--e-w", to_model=_itself),
    Param("phi", "phi", "internal friction angle", _per_plane(28.5, 12.3),
          "[0, 90)", "deg", flag="--phi", to_model=_radians),
    Param("delta", "delta_w", "wall friction angle", _per_plane(12.3, 28.5),
          "[0, 90)", "deg", flag="--delta", to_model=_radians),
    Param("specularity", "phi'", "specularity phi' of wall collisions",
          _per_plane(0.25, 0.85), "[0, 1]", flag="--specularity",
          to_model=_itself),
    Param("nu0", "nu0", "maximum volume fraction", 0.65, "(0, 0.74]", flag="--nu0"),
    Param("nu_min", "nu_min", "volume fraction where friction sets in", 0.5, "[0, nu0)",
          flag="--nu-min", to_model=_itself),
    Param("rho_p", "rho_p", "particle density", 2.9, "(0, inf)", "g/cm^3", "kg/m^3", 1e-3,
          flag="--rho-p"),
    Param("d", "d", "particle diameter", 0.1, "(0, inf)", "cm", "m", 1e2, flag="--d"),
    Param("Fr", "Fr", "frictional stress coefficient of eq. 14", 0.5, "[0, inf)",
          "g/(cm s^2)", "Pa", 10.0, flag="--Fr", to_model=_fr_star, scalar="Fr_star"),
    Param("p", "p", "exponent p of eq. 14", 2.0, "[1, inf)", flag="--p"),
    Param("n", "n", "exponent n of eq. 14", 5.0, "(0, inf)", flag="--n"),
    Param("g", "g", "gravity", 981.0, "(0, inf)", "cm/s^2", "m/s^2", 1e2, flag="--g"),
    Param("p_f", "p_f", "scale of the frictional stresses (0 collisional, 1 "
          "frictional-collisional)", 1.0, "[0, 1]", flag="--pf", to_model=_itself,
          branch="pf"),
    Param("k_surface", "k", "exponent k of the free-surface load (pi/6)(nu_s/nu0)^k",
          2.0 / 3.0, "(0, inf)", flag="--k-surface"),
    Param("eps", "eps", "width of the Coulomb friction law: relative to the normal stress "
          f"with --friction inverse (default {_short(DEFAULT_EPS['inverse'])}), a shear rate "
          f"with regularized ({_short(DEFAULT_EPS['regularized'])})", None, "(0, inf)",
          flag="--eps", to_model=_itself),
    Param("friction", "", "Coulomb friction law: 'inverse' solves it for the shear rate with "
          "the shear stress as an unknown (exact locking, O(eps^2)); 'regularized' is the "
          "forward law smoothed at O(eps)", "inverse", flag="--friction",
          choices=FRICTION_LAWS, option_default=True),
)}


class StateValues:
    """The values of a steady or computed state (``values``: BRANCH_COLUMNS and more) with the
    paper's three reported quantities as attributes."""

    values: dict

    @property
    def mdot(self) -> float:
        """mdot* = mdot/(rho_p sqrt(g d^3))."""
        return self.values["mdot"]

    @property
    def holdup(self) -> float:
        """The hold-up H = mass per unit area/(rho_p d)."""
        return self.values["holdup"]

    @property
    def depth(self) -> float:
        """The depth h/d."""
        return self.values["depth"]


PLANES = {plane: {p.name: p.value(plane) for p in REGISTRY.values()
                  if isinstance(p.default, Mapping)} for plane in PLANE_NAMES}
UNITS = {"cgs": {p.name: p.unit for p in REGISTRY.values() if p.si_unit},
         "si": {p.name: p.si_unit for p in REGISTRY.values() if p.si_unit}}


class _ParameterSet:
    """The methods of :class:`Parameters` (its fields are generated from REGISTRY)."""

    def __post_init__(self) -> None:
        REGISTRY["friction"].check(self)
        if self.eps is None:
            object.__setattr__(self, "eps", DEFAULT_EPS[self.friction])
        for p in REGISTRY.values():
            p.check(self)

    # --- dimensionless groups (A8, A21b), the one place they are derived -----------------------
    @property
    def B(self) -> float:
        """B = tan(theta)."""
        return math.tan(math.radians(self.theta))

    @property
    def C(self) -> float:
        """C = 1 - e_w^2."""
        return 1.0 - self.e_w**2

    @property
    def D(self) -> float:
        """D = phi' (specularity)."""
        return self.specularity

    @property
    def Fr_star(self) -> float:
        """Fr* = Fr / (rho_p g d), eq. (A21b)."""
        return _fr_star(self, self.Fr)

    def replace(self, **changes: float) -> "Parameters":
        """A copy with some parameters changed (validated again); a change of the friction law
        alone also resets eps if it was the old law's default."""
        if "friction" in changes and "eps" not in changes \
                and self.eps == DEFAULT_EPS[self.friction]:
            changes["eps"] = None
        return dataclasses.replace(self, **changes)

    def metadata(self) -> dict[str, float | str]:
        """Every parameter and its value (cgs, degrees), for outputs and checkpoints."""
        return {name: getattr(self, name) for name in REGISTRY}

    def model_scalars(self) -> dict[str, float]:
        """The values of the model's R-space scalars, by scalar name (angles in radians)."""
        return {p.scalar: p.to_model(self, getattr(self, p.name))
                for p in REGISTRY.values() if p.to_model is not None}


def _doc() -> str:
    lines = []
    for p in REGISTRY.values():
        unit = f" [{p.unit}]" if p.unit else ""
        symbol = f" ({p.symbol})" if p.symbol and p.symbol != p.name else ""
        lines.append(f"    {p.name}{symbol}: {p.help}{unit}.")
    return ("Dimensional parameters in cgs units (angles in degrees), one field per parameter "
            "of REGISTRY\nwith its smooth-plane default.\n\nAttributes:\n" + "\n".join(lines)
            + "\n\nThe friction law (docs/model.md §3): \"inverse\" solves it for the shear rate "
            "with the shear\nstress S as an unknown, f2 sqrt(T*) gamma = smax(S - N_f sin phi) - "
            "smax(-S - N_f sin phi)\nwith the smooth max of width delta = eps (f1 T* + N_f): a "
            "locked layer moves at O(eps^2);\n\"regularized\" is the forward law S = f2 sqrt(T*) "
            "gamma + N_f sin(phi) gamma/sqrt(gamma^2 + eps^2),\nwith an O(eps) bias.  eps is "
            "relative to the local normal stress (inverse) or a shear rate\ngamma = du~/dy~ in "
            "units of sqrt(g cos(theta)/d) (regularized); None takes the law's DEFAULT_EPS.")


Parameters = dataclasses.make_dataclass(
    "Parameters",
    [(p.name, p.type, dataclasses.field(default=p.value(PLANE_NAMES[0])))
     for p in REGISTRY.values()],
    bases=(_ParameterSet,), frozen=True, module=__name__)
Parameters.__doc__ = _doc()


def metadata_changes(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """The items in which two metadata dicts (:meth:`Parameters.metadata`) differ, as
    "name old -> new" (None for a name one of them lacks), in registry order."""
    names = list(REGISTRY) + sorted((set(old) | set(new)) - set(REGISTRY))
    return [f"{k} {old.get(k)!r} -> {new.get(k)!r}" for k in names if old.get(k) != new.get(k)]


# the values of a steady state that every branch point, CSV row and JSON summary reports
BRANCH_COLUMNS = ("depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean",
                  "nu_surface")


@dataclass(frozen=True)
class Continuable:
    """A quantity a steady branch is continued in: the depth h/d, the hold-up H or a parameter
    the model holds in an R-space scalar.

    Attributes:
        label: its name on a branch (``granflow branch --parameter``, CSV column, JSON).
        scalar: the model's R-space scalar.
        field: the :class:`Parameters` field (None for depth and hold-up, state quantities).
    """

    label: str
    scalar: str
    field: str | None = None

    def scale(self, params: "Parameters") -> float:
        """The model scalar per unit of the label (in cgs, degrees), with the other values of
        ``params`` (radians per degree for an angle, 1/(rho_p g d) for Fr)."""
        return 1.0 if self.field is None else REGISTRY[self.field].to_model(params, 1.0)

    def at(self, params: "Parameters", value: float) -> "Parameters":
        """``params`` with this parameter at ``value`` (validated)."""
        if self.field is None:
            raise ValueError(f"{self.label} is a state quantity, not a parameter")
        return params.replace(**{self.field: value})


CONTINUATION: dict[str, Continuable] = {
    "depth": Continuable("depth", "depth"), "holdup": Continuable("holdup", "H"),
    **{p.branch: Continuable(p.branch, p.scalar, p.name) for p in REGISTRY.values()
       if p.to_model is not None}}


def continuation(name: str) -> Continuable:
    """The continuation quantity of a branch label, model scalar or Parameters field ("pf",
    "p_f"; "holdup", "H"); ValueError naming the labels if there is none."""
    for c in CONTINUATION.values():
        if name in (c.label, c.scalar, c.field):
            return c
    raise ValueError(f"unknown continuation parameter {name!r}; one of {sorted(CONTINUATION)}")


class OptionSpec(NamedTuple):
    """A command-line option of one parameter: argparse's add_argument(flag, dest=dest,
    type=type, default=default, help=help, choices=choices)."""

    flag: str
    dest: str
    type: type
    default: float | str | None
    help: str
    choices: tuple[str, ...] | None


def option_specs(exclude: Collection[str] = ()) -> list[OptionSpec]:
    """The options of every parameter not named in ``exclude``, in registry order: an unset
    option is None (the plane's value applies) unless the parameter has an option default."""
    return [OptionSpec(p.flag, p.name, str if p.choices else float,
                       p.value(PLANE_NAMES[0]) if p.option_default else None, p.help_text(),
                       p.choices or None)
            for p in REGISTRY.values() if p.name not in exclude]


def to_cgs(name: str, value: float, units: str = "cgs") -> float:
    """The cgs value of parameter ``name`` given as ``value`` in ``units`` ("cgs" or "si")."""
    return float(value) * (REGISTRY[name].si if units == "si" else 1.0)


# a parameter by its command-line name (--pf -> "pf"; --e-w -> "e_w" is its field already)
_BY_OPTION = {p.flag.lstrip("-").replace("-", "_"): p.name for p in REGISTRY.values()}


def make_parameters(plane: str = "smooth", theory: str | None = None, units: str = "cgs",
                    friction: str | None = None, **overrides: float | None) -> "Parameters":
    """Parameters of the paper's smooth or rough plane (Table 1) with overrides.

    Args:
        plane: "smooth" or "rough".
        theory: "collisional" (p_f = 0) or "frictional-collisional" (p_f = 1); an explicit
            ``p_f`` override wins.
        units: unit system of the dimensional overrides rho_p, d, Fr, g: "cgs" or "si".
        friction: "inverse" (default) or "regularized" (see :class:`Parameters`).
        overrides: any field of :class:`Parameters`, or its command-line name (``pf`` for
            ``p_f``, as ``--pf``); ``None`` values are ignored.
    """
    if plane not in PLANES:
        raise ParameterError(f"plane {plane!r} is not one of {sorted(PLANES)}")
    if units not in UNITS:
        raise ParameterError(f"units {units!r} is not one of {sorted(UNITS)}")
    values: dict = dict(PLANES[plane])
    if theory is not None:
        if theory not in THEORIES:
            raise ParameterError(f"theory {theory!r} is not one of {sorted(THEORIES)}")
        values["p_f"] = THEORIES[theory]
    if friction is not None:
        values["friction"] = friction
    for name, value in overrides.items():
        if value is None:
            continue
        name = _BY_OPTION.get(name, name)
        if name not in REGISTRY:
            raise ParameterError(f"unknown parameter {name!r}")
        values[name] = to_cgs(name, value, units)
    try:
        return Parameters(**values)
    except ParameterError as err:
        if units == "si":
            raise ParameterError(f"{err} (cgs value of the SI input)") from None
        raise
