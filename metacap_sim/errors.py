"""Exception classes of metacap-sim.

Every error a user can cause by bad input is a subclass of :class:`MetacapError` and of the
matching built-in class, so ``except ValueError`` keeps working in user code. The CLI turns each
into one line on stderr and exit status 2.
"""


class MetacapError(Exception):
    """Base class of every error raised on purpose by metacap-sim. Its message is one line:
    line breaks inside it (from a user's value, say) are shown as ``\\n``, ``\\x0c``, ..."""

    def __init__(self, message=""):
        super().__init__(str(message).translate(_LINE_BREAKS))


# every character str.splitlines() breaks at, written as its escape
_LINE_BREAKS = str.maketrans({c: repr(c)[1:-1] for c in "\r\n\v\f\x1c\x1d\x1e\x85\u2028\u2029"})


class PVLawError(MetacapError, ValueError):
    """A pressure-volume law is malformed, or is evaluated outside its table."""


class SceneError(MetacapError, ValueError):
    """A scene or a model parameter is missing, unknown or outside its valid range."""


class SolverError(MetacapError, RuntimeError):
    """A time integration failed; the message says where and what to try instead."""


class MetacapWarning(UserWarning):
    """Something the user should know about a result (a suspicious table, a dropped row); the
    CLI prints each as one line on stderr."""


class InputTypeError(MetacapError, TypeError):
    """A Python argument has the wrong type (a string where a number in SI is expected, a list
    where a law is expected, ...); the message says what to pass instead."""
