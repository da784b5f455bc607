"""Exception classes of metacap-sim.

Every error a user can cause by bad input is a subclass of :class:`MetacapError` and of the
matching built-in class, so ``except ValueError`` keeps working in user code. The CLI turns each
into one line on stderr and exit status 2.
"""


class MetacapError(Exception):
    """Base class of every error raised on purpose by metacap-sim."""


class PVLawError(MetacapError, ValueError):
    """A pressure-volume law is malformed, or is evaluated outside its table."""


class SceneError(MetacapError, ValueError):
    """A scene or a model parameter is missing, unknown or outside its valid range."""


class SolverError(MetacapError, RuntimeError):
    """A time integration failed; the message says where and what to try instead."""
