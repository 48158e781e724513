"""Exception hierarchy of the solver (in the style of qpsolvers).

Every error the solver raises on purpose derives from :class:`StepBalanceError`, so callers
(the CLI, the Blender add-on) can catch one type and show its message, which always names
the offending parameter, landmark or body.
"""


class StepBalanceError(Exception):
    """Base class of all errors raised by the solver."""


class InvalidInputError(StepBalanceError, ValueError):
    """A parameter, skeleton or push is malformed; the message names it."""


class QPError(StepBalanceError):
    """The quadratic program could not be solved."""


class QPInfeasibleError(QPError):
    """The constraints of the balance QP admit no solution at this frame."""


class FallUnstableError(StepBalanceError):
    """MuJoCo's integration of a passive fall blew up (it resets the state when it does)."""
