"""Quasi-static commands: ``energy`` (snap on a chamber) and ``couple`` (cap + actuator)."""

import csv
import json

import click

from ..errors import SceneError
from ..laws.library import DEFAULT_LAW
from ..units import P_ATM
from .app import cli
from .options import FIGURE, TABLE, Quantity, check_outputs, fmt, law_options


def fixed(x, scale, digits):
    """A value in fixed-point notation for the tables, or "-"."""
    return fmt(x, scale, digits, style="f")


@cli.command()
@click.argument("law", default=DEFAULT_LAW)
@law_options
@click.option("--v0", "v0", type=Quantity("volume", "mL", many=True), default="10,90",
              show_default=True, help="Chamber volumes: a comma list, bare numbers in mL "
              "(e.g. 10mL,0.09L).")
@click.option("--gas", type=click.Choice(["isothermal", "polytropic", "real"]),
              default="isothermal", show_default=True, help="Gas process during the snap.")
@click.option("--n", "n", type=float, default=None,
              help="Polytropic index (>= 1; default 1.4 with --gas polytropic).")
@click.option("--fluid", default="Air", show_default=True,
              help="CoolProp fluid for --gas real (Air, CarbonDioxide, ...).")
@click.option("--onset", type=click.Choice(["stability", "peak"]), default="stability",
              show_default=True, help="Snap onset: the exact stability limit of the closed "
              "chamber, or the pressure peak (the paper's model).")
@click.option("--p0", type=Quantity("pressure", "Pa"), default=str(P_ATM), show_default=True,
              help="Ambient pressure (bare number in Pa).")
@click.option("--reverse", is_flag=True, help="Predict the reverse snap (everted -> undeformed).")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), help="Write a CSV table.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
              help="Write a figure (.png, .pdf, .svg, ...): the law with gas curves and "
              "landings, and dE against V0.")
def energy(law, read_law, v0, gas, n, fluid, onset, p0, reverse, as_json, csv_path,
           plot_path):
    """Snap state and energy released by LAW on closed chambers of volume V0.

    Prints the onset, the landing, dE_air, dE_cap and dE for each V0, and the critical
    chamber volume V0* below which the cap does not snap.
    """
    from ..physics.gas import make_gas
    from ..levels.snap import predict_snap

    if n is not None and gas != "polytropic":
        raise click.UsageError("--n goes with --gas polytropic")
    if fluid != "Air" and gas != "real":
        raise click.UsageError("--fluid goes with --gas real")
    check_outputs({"--csv": (csv_path, TABLE), "--plot": (plot_path, FIGURE)}, [law])
    law_obj = read_law(law)
    if not law_obj.features().peaks:
        raise SceneError(f"law '{law_obj.name}' has no pressure peak, so nothing snaps "
                         f"(class {law_obj.features().law_class}); choose a snapping law")
    gas_model = make_gas(gas, n=n, fluid=fluid)
    result = predict_snap(law_obj, v0, gas=gas_model, onset=onset, p0=p0,
                          direction="reverse" if reverse else "forward")
    rows = result.rows()
    if csv_path:
        with open(csv_path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    if plot_path:
        from ..apps.plotting import plot_snap

        plot_snap(law_obj, result, gas_model, plot_path)
    if as_json:
        click.echo(json.dumps({"law": result.law, "gas": result.gas, "n": result.n,
                               "onset": onset, "direction": result.direction,
                               "p0_pa": result.p0, "critical_v0_m3": result.critical_v0,
                               "results": rows}, indent=2))
        return
    crit = result.critical_v0
    click.echo(f"law {result.law}, gas {result.gas}"
               f"{'' if result.n in (None, 1.0) else f' (n = {result.n})'}, onset {onset}, "
               f"P0 = {p0 / 1e3:.4g} kPa, critical V0* = "
               f"{'-' if crit is None else f'{crit * 1e6:.3f} mL'}")
    click.echo(f"{'V0 mL':>9} {'onset mL':>9} {'P_s kPa':>8} {'post mL':>9} {'P_t kPa':>8} "
               f"{'dE_air mJ':>10} {'dE_cap mJ':>10} {'dE mJ':>9}")
    for row in rows:
        click.echo(f"{row['v0_m3'] * 1e6:9.3f} {fixed(row['onset_dv_m3'], 1e6, 3):>9} "
                   f"{fixed(row['onset_p_pa'], 1e-3, 2):>8} {fixed(row['post_dv_m3'], 1e6, 3):>9} "
                   f"{fixed(row['post_p_pa'], 1e-3, 2):>8} {fixed(row['de_air_j'], 1e3, 2):>10} "
                   f"{fixed(row['de_cap_j'], 1e3, 2):>10} {fixed(row['de_total_j'], 1e3, 2):>9}"
                   + ("" if row["snaps"] else f"  no snap: {row['reason']}"))


@cli.command()
@click.argument("cap", default="swimmer_cap")
@click.argument("actuator", default="bending_actuator")
@law_options
@click.option("--fluid", type=click.Choice(["incompressible"]), default=None,
              help="Couple through an incompressible fluid (the default without --gas-volume).")
@click.option("--gas-volume", type=Quantity("volume", "mL"), default=None,
              help="Couple through gas of this volume at the undeformed state (bare: mL).")
@click.option("--onset", type=click.Choice(["peak", "stability"]), default="peak",
              show_default=True, help="Point I: the cap's pressure peak or the stability limit.")
@click.option("--p0", type=Quantity("pressure", "Pa"), default=str(P_ATM), show_default=True,
              help="Ambient pressure (bare number in Pa).")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
              help="Write a figure (.png, .pdf, .svg, ...) of both laws with points I and II "
              "(the paper's Fig. 4c/d).")
def couple(cap, actuator, read_law, fluid, gas_volume, onset, p0, as_json, plot_path):
    """Snap of CAP coupled to ACTUATOR (paper eq. 3): points I and II and the energy the
    actuator releases."""
    from ..levels.coupling import couple as couple_laws

    if fluid and gas_volume is not None:
        raise click.UsageError("--fluid incompressible and --gas-volume exclude each other")
    check_outputs({"--plot": (plot_path, FIGURE)}, [cap, actuator])
    cap_law, act_law = read_law(cap), read_law(actuator)
    result = couple_laws(cap_law, act_law, gas_volume=gas_volume, onset=onset, p0=p0)
    if plot_path:
        from ..apps.plotting import plot_coupling

        plot_coupling(cap_law, act_law, result, plot_path)
    if as_json:
        click.echo(json.dumps({"cap": cap_law.name, "actuator": act_law.name, "onset": onset,
                               **result.to_dict()}, indent=2))
        return
    medium = ("incompressible fluid" if gas_volume is None
              else f"gas, Vg = {gas_volume * 1e6:.4g} mL")
    click.echo(f"cap {cap_law.name} + actuator {act_law.name} through {medium}, onset {onset}")
    if not result.snaps:
        click.echo(f"no snap: {result.reason}")
        return
    for k, label in enumerate(("I ", "II")):
        click.echo(f"  point {label}: cap dV = {result.cap_dv[k] * 1e6:8.3f} mL, actuator dV = "
                   f"{result.act_dv[k] * 1e6:8.3f} mL, P = {result.p[k] / 1e3:8.3f} kPa")
    click.echo(f"  actuator energy release: {result.de_actuator * 1e3:.3f} mJ "
               f"(cap: {result.de_cap * 1e3:.3f} mJ)")
