"""The ``metacap-sim`` command. Each sub-command lives in a module of this package.

Every error the user can cause (bad file, bad value, unknown name) ends as one line on stderr
and exit status 2; every warning is one line on stderr too (stdout stays pure JSON with
--json); nothing the user wrote is overwritten unless they name it as an output, and never an
input.
"""

import os
import re
import sys
import warnings

import click

from ..errors import MetacapError
from .app import cli


def _register():
    from . import energy, laws  # noqa: F401  (each module adds its commands to `cli`)
    from . import shell  # noqa: F401
    from . import landscape  # noqa: F401
    from . import fit  # noqa: F401  (metacap-sim fit)

    for optional in ("simulate", "valve"):
        try:
            __import__(f"{__name__}.{optional}")
        except ModuleNotFoundError as err:
            if err.name != f"{__name__}.{optional}":
                raise


def fail(message):
    """Print one error line and exit with status 2: a control character in the message (a
    line break or carriage return inside a value the user typed, which it echoes) is written
    as its escape, so the line stays one."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(message).strip())
    click.echo(f"metacap-sim: error: {text}", err=True)
    sys.exit(2)


def show_warning(message, category, filename, lineno, file=None, line=None):
    """Print a warning as one line on stderr, without the file and line that raised it."""
    text = " ".join(str(message).split())
    click.echo(f"metacap-sim: warning: {text}", err=True)


def _cli_names(message):
    """``message`` of the library with the solver options it names as the command's options
    (``solver='kvaerno5'`` -> ``--solver kvaerno5``, ``rtol`` -> ``--rtol``, ``max_steps`` ->
    ``--max-steps``), so that a remedy names what the user can type."""
    message = re.sub(r"(?<![-\w])solver='(\w+)'", r"--solver \1", message)
    message = re.sub(r"(?<![-\w])(rtol|atol)\b", r"--\1", message)
    return re.sub(r"(?<![-\w])max_steps\b", "--max-steps", message)


def main(argv=None):
    """Entry point of the console script."""
    # In equinox's default error mode diffrax checks output times (--dt, --times) through a
    # host callback, and a program with one cannot be kept on disk (jax.export), so every
    # such run traced and compiled again (10 s of swimmer_channel's 16). The command checks
    # its times itself (inputs.as_times) and reads failures from the solver's result codes,
    # so its process takes the mode without callbacks; set before equinox is imported.
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    from .._jax import set_compile_notice
    from .progress import working

    _register()
    set_compile_notice(lambda what: working(
        "compiling (first run of this scene structure; cached afterwards)", expected_s=30.0))
    with warnings.catch_warnings():
        warnings.showwarning = show_warning
        try:
            code = cli.main(args=argv, prog_name="metacap-sim", standalone_mode=False)
        except click.exceptions.Exit as exit_:
            code = exit_.exit_code
        except click.Abort:
            fail("aborted")
        except click.ClickException as err:
            fail(err.format_message())
        except MetacapError as err:
            fail(_cli_names(str(err)))
        except OSError as err:  # an output file that cannot be written
            fail(f"{err.filename or 'output'}: {err.strerror or err}")
        finally:  # the library is silent again for a caller that goes on in this process
            set_compile_notice(None)
    sys.exit(code or 0)
