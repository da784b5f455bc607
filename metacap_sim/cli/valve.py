"""The ``valve`` command: period, duty, gas use and regimes of the oscillating valve.

The quasi-static level (the default) imports neither JAX nor CoolProp; ``--model hybrid`` and
``--model inertial`` run the time-domain scene over ``--cycles`` cycles after the start-up one
(:func:`metacap_sim.apps.valve.dynamic_cycle`) and fill the same JSON rows, plus
``cycles_averaged``.
"""

import json
from dataclasses import replace

import click

from ..units import P_ATM
from .app import cli
from .options import FIGURE, Quantity, check_outputs, fmt, law_options, solver_options


@cli.command()
@click.argument("law", default="valve_cap")
@law_options
@click.option("--chamber", type=Quantity("volume", "mL"), default="100mL", show_default=True,
              help="Chamber gas volume V0 (bare number in mL).")
@click.option("--inflow", type=Quantity("mass_flow", "kg/s", many=True), default=None,
              help="Constant inflow: a comma list for a sweep; bare numbers in kg/s, or "
              "units (1e-5kg/s, 0.5L/min standard flow at 1.185 kg/m^3).")
@click.option("--supply", type=Quantity("pressure", "Pa", many=True), default=None,
              help="Regulated supply gauge pressure(s) feeding through --inlet-c "
              "(comma list; bare numbers in Pa).")
@click.option("--inlet-c", type=Quantity("conductance", "m3/(s*Pa)"), default=None,
              help="ISO 6358 conductance C of the inlet, with --supply (bare: m^3/(s Pa); "
              "or e.g. 0.01dm3/(s*bar)).")
@click.option("--inlet-b", type=float, default=0.5, show_default=True,
              help="Critical pressure ratio b of the inlet.")
@click.option("--orifice-c", type=Quantity("conductance", "m3/(s*Pa)"), default=None,
              help="ISO 6358 conductance C of the aperture (bare: m^3/(s Pa); "
              "or e.g. 0.2dm3/(s*bar)).")
@click.option("--orifice-b", type=float, default=None,
              help="Critical pressure ratio b of the aperture [default: 0.5 with "
              "--orifice-c, 0.528 (ideal nozzle) with --aperture].")
@click.option("--aperture", type=Quantity("length", "m"), default=None,
              help="Aperture diameter (bare: m; e.g. 3mm), instead of --orifice-c.")
@click.option("--cd", type=float, default=None,
              help="Discharge coefficient of --aperture [default: 0.7].")
@click.option("--open-dv", type=Quantity("volume", "mL"), default=None,
              help="Cap volume change at which the membrane opens (bare: mL) "
              "[default: midway between the law's peak and valley].")
@click.option("--model", type=click.Choice(["quasistatic", "hybrid", "inertial"]),
              default="quasistatic", show_default=True, help="Model level (DESIGN.md s. 2).")
@click.option("--cycles", type=click.IntRange(min=1), default=4, show_default=True,
              help="Hybrid/inertial: cycles averaged after the start-up cycle.")
@click.option("--inertance", type=Quantity("inertance", "Pa*s2/m3"), default=None,
              help="Inertial: cap inertance M (bare: Pa s^2/m^3) [default: from the cap's "
              "shell, 1.2e3]; damping at the critical ratio.")
@solver_options
@click.option("--gas", type=click.Choice(["air", "co2"]), default="air", show_default=True,
              help="Gas in the chamber (ideal, isothermal).")
@click.option("--canister", type=Quantity("mass", "kg"), default="12g", show_default=True,
              help="Gas canister mass for the endurance (bare: kg).")
@click.option("--p0", type=Quantity("pressure", "Pa"), default=str(P_ATM), show_default=True,
              help="Ambient pressure (bare: Pa).")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
              help="Write a figure (.png, .pdf, .svg, ...): frequency against inflow, and one "
              "cycle's pressure.")
def valve(law, read_law, chamber, inflow, supply, inlet_c, inlet_b, orifice_c, orifice_b,
          aperture, cd, open_dv, model, cycles, inertance, solver, rtol, atol, max_steps, gas,
          canister, p0, as_json, plot_path):
    """Oscillating valve made of the monostable cap LAW on a chamber: frequency, duty cycle,
    opening and snap-back pressures, gas per cycle and canister endurance for each inflow,
    and the inflow range in which it oscillates."""
    from ..physics.flow import Orifice, RegulatedSupply
    from ..apps.valve import Valve, dynamic_cycle, quasistatic_cycle, valve_inflows

    if inertance is not None and model != "inertial":
        raise click.UsageError("--inertance goes with --model inertial")
    solve = {key: value for key, value in (("solver", solver), ("rtol", rtol), ("atol", atol),
                                           ("max_steps", max_steps)) if value is not None}
    if solve and model == "quasistatic":
        raise click.UsageError("--solver, --rtol, --atol and --max-steps go with --model "
                               "hybrid or inertial")
    if (inflow is None) == (supply is None):
        raise click.UsageError("give the inflow: --inflow Q or --supply P with --inlet-c C")
    if (supply is None) != (inlet_c is None):
        raise click.UsageError("--supply and --inlet-c go together")
    if (orifice_c is None) == (aperture is None):
        raise click.UsageError("give the aperture: --orifice-c C or --aperture D")
    if cd is not None and aperture is None:
        raise click.UsageError("--cd goes with --aperture")
    check_outputs({"--plot": (plot_path, FIGURE)}, [law])
    b = {} if orifice_b is None else {"b": orifice_b}
    if aperture is None:
        orifice = Orifice(orifice_c, **b)
    else:
        orifice = Orifice.from_aperture(aperture, 0.7 if cd is None else cd, **b)
    the_valve = Valve(read_law(law), chamber, orifice, gas=gas, open_dv=open_dv, p0=p0)
    if supply is None:
        source = valve_inflows(the_valve, inflow)
    else:
        inlet = Orifice(inlet_c, b=inlet_b)
        source = valve_inflows(the_valve, [
            RegulatedSupply(p, inlet, species=gas, temperature=the_valve.temperature)
            for p in supply])
    if model == "quasistatic":
        result = quasistatic_cycle(the_valve, source.sources, canister=canister)
    else:
        result = dynamic_cycle(the_valve, source.sources, model=model, cycles=cycles,
                               canister=canister, inertance=inertance, **solve)
    th = the_valve.thresholds
    if supply is None:
        limits, quantity = the_valve.inflow_range(), "inflow_kg_s"
    else:
        limits, quantity = the_valve.supply_range(source.inlet), "supply_p_pa"
    if plot_path:
        _plot(the_valve, source, result, limits, plot_path)
    if as_json:
        click.echo(json.dumps({
            "law": result.law, "model": result.model, "gas": gas, "chamber_m3": chamber,
            "orifice_c_m3_s_pa": orifice.conductance, "orifice_b": orifice.b,
            "open_dv_m3": the_valve.open_dv, "thresholds_reason": th.reason,
            "oscillation_range": None if limits is None else
            {"quantity": quantity, "min": limits[0], "max": limits[1]},
            "results": result.rows()}, indent=2, allow_nan=False))
        return
    click.echo(f"valve ({result.model}): law {result.law} on {chamber * 1e6:.4g} mL of {gas}, "
               f"aperture C = {orifice.conductance:.4g} m^3/(s Pa), b = {orifice.b:.3g}, "
               f"membrane opens at {the_valve.open_dv * 1e6:.4g} mL")
    if th.reason:
        click.echo(f"  {th.reason}")
    else:
        click.echo(f"  opens at {th.p['open_onset'] / 1e3:.4g} kPa "
                   f"(cap {th.dv['open_onset'] * 1e6:.4g}"
                   f" -> {th.dv['open_landing'] * 1e6:.4g} mL), snaps back at "
                   f"{th.p['close_onset'] / 1e3:.4g} kPa (cap {th.dv['close_onset'] * 1e6:.4g} -> "
                   f"{th.dv['charge_start'] * 1e6:.4g} mL)")
        lo, hi = limits
        if hi <= lo:
            click.echo("  oscillates for no " + ("inflow" if supply is None else "supply"))
        elif supply is None:
            click.echo(f"  oscillates for inflows in ({lo:.4g}, {hi:.4g}) kg/s")
        else:
            click.echo(f"  oscillates for supplies in ({lo / 1e3:.4g}, {hi / 1e3:.4g}) kPa")
    click.echo(f"{'inflow kg/s' if supply is None else 'supply':>12} {'f Hz':>8} {'T s':>8} "
               f"{'charge s':>9} {'disch s':>8} "
               f"{'duty':>6} {'gas/cyc mg':>10} {'endur. s':>9}")
    for row in result.rows():
        head = (f"{fmt(row['inflow_kg_s']):>12}" if supply is None
                else f"{row['supply_p_pa'] / 1e3:>8.4g} kPa")
        if not row["oscillates"]:
            click.echo(f"{head}  no oscillation: {row['reason']}")
            continue
        click.echo(f"{head} {fmt(row['frequency_hz']):>8} {fmt(row['period_s']):>8} "
                   f"{fmt(row['t_charge_s']):>9} {fmt(row['t_discharge_s']):>8} "
                   f"{fmt(row['duty'], 1, 3):>6} {fmt(row['mass_per_cycle_kg'], 1e6):>10} "
                   f"{fmt(row['endurance_s']):>9}")


def _plot(the_valve, source, result, limits, path):
    """Frequency against inflow (or supply) over the oscillation range with the requested
    points (the paper's Fig. 5d view), and the chamber pressure over one cycle."""
    import numpy as np

    from ..apps.plotting import _pyplot
    from ..apps.valve import cycle_trace, quasistatic_cycle

    plt = _pyplot()
    fig, (ax_f, ax_p) = plt.subplots(1, 2, figsize=(11, 4.2))
    mass_mode = not source.supply
    if limits and limits[1] > limits[0]:
        lo, hi = limits[0], limits[1] if np.isfinite(limits[1]) else 4 * limits[0]
        grid = np.linspace(lo, hi, 302)[1:-1]
        sweep = quasistatic_cycle(the_valve, grid if mass_mode else [
            replace(source.sources[0], pressure=p) for p in grid])
        scale = 1e6 if mass_mode else 1e-3
        ax_f.plot(grid * scale, sweep.frequency, "k", label="quasi-static model")
        given = source.values
        asked = "requested " + ("inflows" if mass_mode else "supplies")
        # the quasi-static points lie on the line: they are the requested values, no model
        ax_f.plot(given * scale, result.frequency, "o",
                  label=asked if result.model == "quasistatic" else
                  f"{asked}, {result.model} model (mean over the cycles after start-up)")
        ax_f.legend(fontsize=8)
    ax_f.set(xlabel="inflow [mg/s]" if mass_mode else "supply pressure [kPa]",
             ylabel="frequency [Hz]",
             title="valve frequency over the oscillation range")
    live = np.flatnonzero(result.oscillates)
    if live.size:
        i = live[live.size // 2]
        t, p, _ = cycle_trace(the_valve, source.sources[i])
        at = (f"{source.values[i] * 1e6:.3g} mg/s" if mass_mode
              else f"{source.values[i] * 1e-3:.3g} kPa")
        title = f"two quasi-static cycles at {at} (f = {1.0 / t[-1]:.3g} Hz)"
        t = np.concatenate((t, t[1:] + t[-1]))  # two cycles
        p = np.concatenate((p, p[1:]))
        ax_p.plot(t, p * 1e-3, "k")
        ax_p.set(title=title)
    ax_p.set(xlabel="time [s]", ylabel="chamber gauge pressure [kPa]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
