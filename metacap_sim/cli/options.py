"""What the sub-commands share: quantities with units parsed at the edge, the options of a
command that reads laws or runs a solver, and the checks of output files."""

import contextlib
import functools
import os
from pathlib import Path

import click

from ..errors import MetacapError
from ..inputs import MAX_POINTS
from ..laws.pvlaw import INTERPOLATIONS
from ..units import parse_dv_offset, parse_list, parse_quantity
from .progress import working

FIGURE = (".png", ".pdf", ".svg", ".jpg", ".jpeg")  # formats of --plot (by matplotlib)
TABLE = (".csv",)


class Quantity(click.ParamType):
    """A number with an optional unit, converted to SI (bare numbers are in ``default``)."""

    name = "quantity"

    def __init__(self, kind, default, many=False):
        self.kind, self.default, self.many = kind, default, many

    def convert(self, value, param, ctx):
        if not isinstance(value, str):
            return value
        label = f"--{param.name.replace('_', '-')}" if param else "value"
        try:
            if self.many:
                return parse_list(value, self.kind, self.default, label)
            return parse_quantity(value, self.kind, self.default, label)
        except MetacapError as err:
            self.fail(str(err), param, ctx)


BIG_TABLE_BYTES = 10_000_000  # about 2 s of reading, interpolating and features (~4e5 rows)


def law_options(command):
    """Give ``command`` the options of every command that reads laws (``--interpolation``,
    ``--volume-unit``, ``--pressure-unit``, ``--dv-offset``) and pass it
    ``read_law(name_or_path) -> PVLaw`` in their place."""

    @functools.wraps(command)
    def wrapper(*args, interpolation, volume_unit, pressure_unit, dv_offset, **kwargs):
        offset = None if dv_offset is None else parse_dv_offset(dv_offset, "--dv-offset")

        def read_law(name):
            from ..laws.library import get_law

            units = {"volume_unit": volume_unit, "pressure_unit": pressure_unit}
            if any(units.values()) and not str(name).lower().endswith(".rpt"):
                raise click.UsageError(f"--volume-unit and --pressure-unit go with an .rpt "
                                       f"report; law '{name}' names its units in its header")
            path = Path(str(name))
            size = path.stat().st_size if path.is_file() else 0
            busy = (working(f"reading {path.name}", expected_s=size / BIG_TABLE_BYTES)
                    if size >= BIG_TABLE_BYTES else contextlib.nullcontext())
            with busy:
                return get_law(name, interpolation=interpolation, dv_offset=offset, **units)

        return command(*args, read_law=read_law, **kwargs)

    for option in reversed((
            click.option("--interpolation", type=click.Choice(list(INTERPOLATIONS)),
                         default="auto", show_default=True, help="Interpolant of the tables."),
            click.option("--volume-unit", default=None,
                         help="Volume unit of an .rpt report's first column (e.g. mL)."),
            click.option("--pressure-unit", default=None,
                         help="Pressure unit of an .rpt report's second column (e.g. kPa)."),
            click.option("--dv-offset", default=None,
                         help="Shift the tables' volumes: 'first' (an FE run that does not "
                              "start at dV = 0) or a volume (bare number in mL)."))):
        wrapper = option(wrapper)
    return wrapper


def solver_options(command):
    """Give ``command`` the options of the time integration: ``--solver``, ``--rtol``,
    ``--atol`` and ``--max-steps`` (None: the model's default)."""
    for option in reversed((
            click.option("--solver", default=None,
                         help="diffrax solver: auto, tsit5, dopri5, dopri8, kvaerno5 "
                              "(default: auto for hybrid, Tsit5 or Kvaerno5 from the "
                              "network's time constants; kvaerno5 for inertial)."),
            click.option("--rtol", type=float, default=None, help="Relative tolerance."),
            click.option("--atol", type=float, default=None,
                         help="Absolute tolerance (scaled states)."),
            click.option("--max-steps", type=click.IntRange(min=1, max=MAX_POINTS),
                         default=None, help="Step budget of each solve segment (1 to "
                         f"{MAX_POINTS:,})."))):
        command = option(command)
    return command


def check_outputs(outputs, inputs=()):
    """Refuse, before anything is computed, every output that would fail late or destroy an
    input. ``outputs`` maps an option to (path or None, accepted extensions); ``inputs`` are
    the files the command reads. Raises click.BadParameter naming the option when a path has
    no accepted extension, its folder is missing or not writable, or it is one of the inputs
    (also through a link)."""
    for option, (path, formats) in outputs.items():
        if path is None:
            continue
        target = Path(path)
        ext = target.suffix.lower()
        if ext not in formats:
            what = f"unsupported format '{ext}'" if ext else "no file extension"
            raise click.BadParameter(f"'{path}': {what}; supported: {', '.join(formats)}",
                                     param_hint=f"'{option}'")
        folder = target.parent
        if not folder.is_dir():
            raise click.BadParameter(f"'{path}': folder '{folder}' does not exist",
                                     param_hint=f"'{option}'")
        if not os.access(folder, os.W_OK) or (target.exists()
                                              and not os.access(target, os.W_OK)):
            raise click.BadParameter(f"'{path}': not writable", param_hint=f"'{option}'")
        for source in inputs:
            if target.exists() and Path(source).is_file() and os.path.samefile(target, source):
                raise click.BadParameter(f"'{path}' is the input file '{source}'; writing it "
                                         "would destroy it", param_hint=f"'{option}'")


def fmt(x, scale=1.0, digits=4, style="g"):
    """A value scaled for display (``style`` "g" or "f"), or "-" for a missing one."""
    return "-" if x is None else f"{x * scale:.{digits}{style}}"
