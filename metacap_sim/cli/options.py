"""Option types shared by the sub-commands: quantities with units, parsed at the edge."""

import click

from ..errors import MetacapError
from ..units import parse_list, parse_quantity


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



def fmt(x, scale=1.0, digits=4, style="g"):
    """A value scaled for display (``style`` "g" or "f"), or "-" for a missing one."""
    return "-" if x is None else f"{x * scale:.{digits}{style}}"
