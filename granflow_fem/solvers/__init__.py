"""Layer 4, solvers: bordered Newton systems on PETSc SNES, pseudo-arclength continuation with
folds and extrema, extended (fold) systems, implicit time stepping and SLEPc eigenvalues.

Generic: they take UFL forms and DOLFINx Functions and know nothing of granular physics.
Imports only granflow_fem.core."""
