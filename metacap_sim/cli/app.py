"""The ``metacap-sim`` click group; each command module adds its commands to it."""

import click


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="metacap-sim")
def cli():
    """Reduced-order simulator of snapping metacaps, gas chambers, orifices and actuators.

    All inputs accept units ("90 mL", "50kPa"); bare numbers are read in the unit each
    option's help names. JSON output is always SI.
    """
