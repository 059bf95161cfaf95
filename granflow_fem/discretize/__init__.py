"""Layer 3, discretize: the mesh, the function spaces and the one UFL residual F(w, w_dot) of
the chute (ChuteModel), built from a physics closure set.  Imports core and physics."""
