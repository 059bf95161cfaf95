"""Layer 1, core: the parameters of a chute flow (one registry), units, errors, file primitives.

Imports nothing else of granflow_fem; every other layer may import it."""
