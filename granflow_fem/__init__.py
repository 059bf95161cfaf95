"""granflow_fem: finite-element solver for rapid granular flow down inclined chutes."""

try:  # the dolfinx-solver-real wheel puts its MPI/PETSc libraries on the path
    import dolfinx_solver  # noqa: F401
except ModuleNotFoundError:  # official DOLFINx images have no such module
    pass

__version__ = "0.1.0"
