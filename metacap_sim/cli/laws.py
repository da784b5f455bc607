"""Commands about laws: ``curves``, ``characterize``, ``plot`` (P-V laws and force laws)."""

import functools
import json
from pathlib import Path

import click

from ..laws.library import DEFAULT_LAW, get_law, shipped_law_names
from .app import cli
from .options import FIGURE, check_outputs, fmt, law_options


@cli.command()
def curves():
    """List the shipped P-V laws with their class and first peak."""
    click.echo(f"{'name':<18} {'class':<11} {'peak dV [mL]':>12} {'peak P [kPa]':>12}  points")
    for name in shipped_law_names():
        law = get_law(name)
        feats = law.features()
        pk = feats.peaks[0] if feats.peaks else None
        click.echo(f"{name:<18} {feats.law_class:<11} {fmt(pk and pk.dv, 1e6):>12} "
                   f"{fmt(pk and pk.p, 1e-3):>12}  {law.dv.size}")


def force_law_options(command):
    """Give a command that reads laws (after :func:`law_options`) ``--length-unit`` and
    ``--force-unit``, and make its ``read_law`` read force laws too: a shipped force law's
    name, a CSV whose header names a deflection and a force (``delta [mm],F [N]``), or an
    ``.rpt`` report with those two units."""

    @functools.wraps(command)
    def wrapper(*args, read_law, length_unit, force_unit, **kwargs):
        from ..laws.force_law import FORCE, get_force_law, shipped_force_law_names
        from ..laws.loaders import table_kind

        if bool(length_unit) != bool(force_unit):
            raise click.UsageError("--length-unit and --force-unit go together (an .rpt "
                                   "report of a force law)")

        def read(name):
            text = str(name)
            rpt = text.lower().endswith(".rpt")
            if length_unit and not rpt:
                raise click.UsageError(f"--length-unit and --force-unit go with an .rpt "
                                       f"report; law '{name}' names its units in its header")
            if (rpt and length_unit) or text in shipped_force_law_names() \
                    or table_kind(Path(text), (FORCE,)) is FORCE:
                interpolation = click.get_current_context().params.get("interpolation")
                units = {"length_unit": length_unit, "force_unit": force_unit} if rpt else {}
                return get_force_law(text, interpolation=interpolation or "auto", **units)
            return read_law(name)

        return command(*args, read_law=read, **kwargs)

    for option in reversed((
            click.option("--length-unit", default=None,
                         help="Deflection unit of a force law's .rpt report (e.g. mm)."),
            click.option("--force-unit", default=None,
                         help="Force unit of a force law's .rpt report (e.g. N)."))):
        wrapper = option(wrapper)
    return wrapper


@cli.command()
@click.argument("law", default=DEFAULT_LAW)
@law_options
@force_law_options
@click.option("--json", "as_json", is_flag=True, help="Print the features as JSON (SI units).")
def characterize(law, read_law, as_json):
    """Print the features of LAW (a shipped name or a file; a P-V law or a force law
    ``delta [mm],F [N]``): peaks, valleys, zeros, class, everted state, energy barrier,
    stored energy and hysteresis loop energy (and a force law's initial stiffness)."""
    loaded = read_law(law)
    feats = loaded.features()
    if as_json:
        click.echo(json.dumps(feats.to_dict(), indent=2))
        return
    kind = loaded.KIND
    force = kind.stiffness_key is not None
    (xu, xf), (yu, yf) = kind.shown, (("N", 1.0) if force else ("kPa", 1e-3))
    click.echo(f"law: {feats.law}   class: {feats.law_class}   table: "
               f"{feats.range[0] * xf:.4g}-{feats.range[1] * xf:.4g} {xu}")
    for label, pts in (("peak", feats.peaks), ("valley", feats.valleys)):
        for pt in pts:
            click.echo(f"  {label:<7} {kind.x} = {pt.x * xf:8.4f} {xu}   {kind.y} = "
                       f"{pt.y * yf:9.4f} {yu}")
    zeros = ", ".join(f"{z * xf:.4f}" for z in feats.zeros) or "-"
    click.echo(f"  zeros of {kind.y} [{xu}]:{' ' * (13 - len(kind.y) - len(xu))}{zeros}")
    click.echo(f"  everted state [{xu}]:       {fmt(feats.everted_dv, xf, 6)}")
    click.echo(f"  energy barrier E_b [mJ]:  {fmt(feats.energy_barrier, 1e3)}")
    click.echo(f"  stored energy E_r [mJ]:   {fmt(feats.stored_energy, 1e3)}")
    click.echo(f"  loop energy [mJ]:         {fmt(feats.loop_energy, 1e3)}")
    if force:
        click.echo(f"  initial stiffness [N/m]:  {fmt(feats.initial_stiffness)}")
    noise = ("not estimated: too few rows, the interpolant is exact" if feats.noise is None
             else f"{feats.noise * yf:.3g} {yu}")
    click.echo(f"  interpolation:            {feats.interpolation}, table noise {noise}")


@cli.command()
@click.argument("laws", nargs=-1)
@law_options
@force_law_options
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help=f"Figure to write ({', '.join(FIGURE)}).")
def plot(laws, read_law, output):
    """Draw LAWS (default: the metacap of Fig. 1d): P against dV with features marked, and
    the strain energy E(dV); force laws F against delta and E(delta)."""
    laws = laws or (DEFAULT_LAW,)
    check_outputs({"--output": (output, FIGURE)}, laws)
    loaded = [read_law(name) for name in laws]
    forces = [law.KIND.stiffness_key is not None for law in loaded]
    if any(forces) and not all(forces):
        raise click.UsageError("force laws and P-V laws do not share axes; plot them apart")
    if all(forces):
        from ..apps.force_figures import plot_force_laws

        plot_force_laws(loaded, output)
    else:
        from ..apps.plotting import plot_laws

        plot_laws(loaded, output)
    click.echo(f"wrote {output}")
