"""The errors granflow raises on purpose; each message says what went wrong and with what value.

The command line maps each to its exit code (docs/cli.md): a ParameterError is a refused input
(exit 2), the others are runs that did not reach their result (exit 1)."""

from __future__ import annotations



class ParameterError(ValueError):
    """A parameter outside its physical range; the message names it and the range."""



class ModelFileError(ParameterError):
    """A user's model file of closures that cannot be used; the one-line message names the file
    and the function (docs/model.md, "A model of your own")."""



class ConvergenceError(RuntimeError):
    """Newton failed; the message gives the reason in one line."""



class NoSteadyState(RuntimeError):
    """No steady state was found; the message says what the branch did instead."""



# --- tolerance-driven runs ----------------------------------------------------------------
class ToleranceNotMet(RuntimeError):
    """A run to a tolerance stopped early, or the tolerance needs more cells or a tighter rtol
    than the limits allow; the message says which."""
