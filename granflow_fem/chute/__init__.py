"""Layer 5, chute: the problems a user solves, composed from a discretized model and the
generic solvers: steady states from a cold start, branches, transients and their stability,
tolerance-driven refinement and the regime atlas.  Imports the layers below; never io or app."""
