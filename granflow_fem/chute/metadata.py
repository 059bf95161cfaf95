"""What a checkpoint records of the problem it continues: the physics (every parameter, the
plane of Table 1 its values come from, the theory, the friction law, the closures) and the
numerics (the discretization: cells, degree, grading, yield vertices; the model 5a/5b).  A
run resumed from a checkpoint compares these with its own and refuses any difference
(:func:`granflow_fem.core.parameters.metadata_changes` lists them as "theta 19.5 -> 20.0")."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from ..core.parameters import PLANES, THEORIES, Parameters

if TYPE_CHECKING:            # imported by the parser's modules: nothing of DOLFINx
    from ..discretize.model import ChuteModel, Discretization

DEFAULT_CLOSURES = "lun-johnson-jackson"   # the closures of physics.closures (docs/model.md)


def _plane(params: Parameters) -> str:
    """The plane of Table 1 whose values of its plane-dependent parameters ``params`` has
    ("custom" where they are those of neither)."""
    for plane, values in PLANES.items():
        if all(getattr(params, k) == v for k, v in values.items()):
            return plane
    return "custom"


def _theory(params: Parameters) -> str:
    return next((name for name, p_f in THEORIES.items() if params.p_f == p_f),
                f"p_f = {params.p_f!r}")


def physics_metadata(params: Parameters, closures: Mapping[str, Any] | None = None
                     ) -> dict[str, Any]:
    """Every parameter (:meth:`Parameters.metadata`, the friction law among them), the plane
    and the theory they make, and the closures {"name", "sha256"} (None: the default set,
    DEFAULT_CLOSURES, which has no model file to hash)."""
    closures = {"name": DEFAULT_CLOSURES, "sha256": None} if closures is None else \
        {"name": closures["name"], "sha256": closures.get("sha256")}
    return dict(params.metadata(), plane=_plane(params), theory=_theory(params),
                closures=closures)


def numerics_metadata(disc: Discretization, yield_vertices: tuple[int, ...] = (),
                      normal_inertia: bool = False) -> dict[str, Any]:
    """The discretization: cells, degree, grading (toward the plane and the surface), the
    vertices fitted to yield surfaces, and the model (5a quasi-static, 5b normal inertia)."""
    return {"cells": disc.cells, "degree": disc.degree, "grading": disc.grading,
            "surface_grading": disc.surface_grading, "yield_vertices": list(yield_vertices),
            "model": "5b" if normal_inertia else "5a"}


def run_metadata(model: ChuteModel, closures: Mapping[str, Any] | None = None
                 ) -> dict[str, Any]:
    """:func:`physics_metadata` and :func:`numerics_metadata` of a chute model (its closure
    set's unless ``closures`` is given), one dict (as JSON gives it back: a checkpoint's copy
    compares equal)."""
    closures = model.closures.metadata() if closures is None else closures
    return dict(physics_metadata(model.params, closures),
                **numerics_metadata(model.disc, model.yield_vertices, model.normal_inertia))
