"""Commands about P-V laws: ``curves``, ``characterize``, ``plot``."""

import json

import click

from ..library import DEFAULT_LAW, get_law, shipped_law_names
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


@cli.command()
@click.argument("law", default=DEFAULT_LAW)
@law_options
@click.option("--json", "as_json", is_flag=True, help="Print the features as JSON (SI units).")
def characterize(law, read_law, as_json):
    """Print the features of LAW (a shipped name or a file): peaks, valleys, zeros, class,
    everted state, energy barrier, stored energy and hysteresis loop energy."""
    feats = read_law(law).features()
    if as_json:
        click.echo(json.dumps(feats.to_dict(), indent=2))
        return
    click.echo(f"law: {feats.law}   class: {feats.law_class}   table: "
               f"{feats.range[0] * 1e6:.4g}-{feats.range[1] * 1e6:.4g} mL")
    for label, pts in (("peak", feats.peaks), ("valley", feats.valleys)):
        for pt in pts:
            click.echo(f"  {label:<7} dV = {pt.dv * 1e6:8.4f} mL   P = {pt.p * 1e-3:9.4f} kPa")
    zeros = ", ".join(f"{z * 1e6:.4f}" for z in feats.zeros) or "-"
    click.echo(f"  zeros of P [mL]:          {zeros}")
    click.echo(f"  everted state [mL]:       {fmt(feats.everted_dv, 1e6, 6)}")
    click.echo(f"  energy barrier E_b [mJ]:  {fmt(feats.energy_barrier, 1e3)}")
    click.echo(f"  stored energy E_r [mJ]:   {fmt(feats.stored_energy, 1e3)}")
    click.echo(f"  loop energy [mJ]:         {fmt(feats.loop_energy, 1e3)}")
    noise = ("not estimated: too few rows, the interpolant is exact" if feats.noise is None
             else f"{feats.noise * 1e-3:.3g} kPa")
    click.echo(f"  interpolation:            {feats.interpolation}, table noise {noise}")


@cli.command()
@click.argument("laws", nargs=-1)
@law_options
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help=f"Figure to write ({', '.join(FIGURE)}).")
def plot(laws, read_law, output):
    """Draw LAWS (default: the metacap of Fig. 1d): P against dV with features marked, and
    the strain energy E(dV)."""
    from ..plotting import plot_laws

    laws = laws or (DEFAULT_LAW,)
    check_outputs({"--output": (output, FIGURE)}, laws)
    loaded = [read_law(name) for name in laws]
    plot_laws(loaded, output)
    click.echo(f"wrote {output}")
