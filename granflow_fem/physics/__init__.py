"""Layer 2, physics: the constitutive closures, friction and wall laws, and the analytic
solutions (Haff, the locked flow), on numpy arrays and UFL expressions alike.

Knows nothing of meshes or solvers; imports only granflow_fem.core."""
