"""``metacap-sim simulate``: time-domain run of a scene (TOML file or shipped scene name)."""

import json

import click

from .app import cli
from ..inputs import MAX_POINTS, NETWORK_POINTS
from .options import FIGURE, TABLE, Quantity, check_outputs, solver_options


@cli.command()
@click.argument("scene")
@click.option("--t1", type=Quantity("time", "s"), default=None,
              help="End time (bare number in s; default: the scene's t1).")
@click.option("--model", type=click.Choice(["auto", "quasistatic", "hybrid", "inertial"]),
              default=None, help="Model level (default: the scene's; auto: the cheapest that "
              "answers the scene).")
@solver_options
@click.option("--dt", type=Quantity("time", "s"), default=None,
              help="Output every DT (bare number in s) from 0 to t1, plus the events; at most "
              f"{MAX_POINTS:,} output times ({NETWORK_POINTS:,} on the network engine).")
@click.option("--times", type=Quantity("time", "s", many=True), default=None,
              help="Output at these times (comma-separated, strictly increasing, e.g. "
              "'0.1,0.5s,800ms'), plus the events; at most as many as --dt allows.")
@click.option("-o", "--output", "csv_path", type=click.Path(dir_okay=False),
              help="Write the time series as CSV (SI units in the header).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
              help="Write a figure (.png, .pdf, .svg, ...) of pressure and cap volume against "
              "time.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units): events and the "
              "final state at t1; with --dt or --times also 'series', every column at those "
              "times (and the event points).")
def simulate(scene, t1, model, solver, rtol, atol, max_steps, dt, times, csv_path, plot_path,
             as_json):
    """Simulate SCENE (a shipped scene name such as gripper_90mL, or a TOML path)."""
    from ..network.scene_file import load_scene, scene_files

    check_outputs({"--output": (csv_path, TABLE), "--plot": (plot_path, FIGURE)},
                  scene_files(scene))
    from ..solve.simulation import choose_model, output_limit, simulate as run

    loaded = load_scene(scene)
    t_end = loaded.t1 if t1 is None else t1
    ode_options = any(v is not None for v in (solver, rtol, atol, max_steps))
    level, _ = choose_model(loaded, model, ode_options)
    save_at = _output_times(dt, times, t_end, output_limit(loaded, level))
    result = run(loaded, t1, model=model, solver=solver, rtol=rtol, atol=atol,
                 max_steps=max_steps, save_at=save_at)
    if csv_path:
        result.to_csv(csv_path)
    if plot_path:
        result.plot(plot_path) if hasattr(result, "plot") else _plot(result, plot_path)
    if as_json:
        doc = result.to_dict()
        if save_at is not None:  # the series the user asked for: every column at those times
            doc["series"] = {head: [float(v) for v in values] for head, values in
                             result.columns()}
        click.echo(json.dumps(doc, indent=2))
        return
    st = result.stats
    cost = (f"{st['steps']} steps ({st['rejected_steps']} rejected), "
            if "steps" in st else "")
    if "compile_s" in st:
        cost += f"compile {st['compile_s']:.2f} s, "
    click.echo(f"scene {result.scene}: {result.model} model ({st['model_choice']}), "
               f"{result.solver}, t1 = {result.t1:g} s; {cost}run {st['run_s'] * 1e3:.1f} ms")
    if hasattr(result, "summary"):  # an impact run says its own verdict and events
        click.echo(result.summary())
        return
    if hasattr(result, "nodes") and len(result.nodes) > 1:
        _network_summary(result, loaded)
        return
    for ev in result.events:
        if "dv_before_m3" not in ev:  # a gated vent opening or closing
            click.echo(f"  {ev['kind']} {ev.get('vent', '')} at t = {ev['t_s']:.6g} s: P = "
                       f"{ev['p_pa'] / 1e3:.3f} kPa")
            continue
        extra = (f", rise time {ev['duration_s'] * 1e3:.3f} ms" if "duration_s" in ev else "")
        click.echo(f"  {ev['kind']} at t = {ev['t_s']:.6g} s: P = {ev['p_pa'] / 1e3:.3f} kPa, "
                   f"cap {ev['dv_before_m3'] * 1e6:.3f} -> {ev['dv_after_m3'] * 1e6:.3f} mL"
                   + extra)
    if not result.events:
        click.echo(_no_snap(loaded, result.series["t"], result.series["p_gauge"]))
    fin = result.final()
    click.echo(f"  final: P = {fin['p_gauge_pa'] / 1e3:.3f} kPa, cap {fin['cap_dv_m3'] * 1e6:.3f}"
               f" mL, gas {fin['gas_mass_kg'] * 1e3:.5g} g")


def _output_times(dt, times, t1, limit):
    """The output times of --dt / --times (not both), or None; at most ``limit`` of them,
    counted before the grid of --dt is built."""
    import math

    import numpy as np

    from ..inputs import as_times

    if dt is not None and times is not None:
        raise click.UsageError("give --dt or --times, not both")
    if times is not None:
        return as_times(times, t1, "--times", limit)
    if dt is None:
        return None
    if not 0 < dt <= t1:
        raise click.BadParameter(f"{dt:g} s: must be in (0, t1 = {t1:g} s]", param_hint="--dt")
    steps = math.floor(t1 / dt * (1 + 1e-12))
    count = steps + 1 + (steps * dt < t1 * (1 - 1e-12))  # the grid, and t1 when off it
    engine = " on the network engine" if limit == NETWORK_POINTS else ""
    if count > limit:
        raise click.BadParameter(f"{dt:g} s: {count:,} output times from 0 to t1 = "
                                 f"{t1:g} s, more than the limit of {limit:,}{engine}; "
                                 f"use --dt >= {t1 / (limit - 1):.3g} s", param_hint="--dt")
    grid = dt * np.arange(steps + 1)
    return as_times(np.append(grid[grid < t1 * (1 - 1e-12)], t1), t1, "--dt", limit)


def _no_snap(scene, t, p_gauge):
    """The line of a one-chamber run that ended before its cap snapped: for a cap alone on an
    isothermal chamber, the gauge pressure reached against the one at which the cap snaps on
    it (the stability onset of the algebraic snap, :func:`~metacap_sim.levels.snap.predict_snap`),
    and while the pressure still rises, the time it would take at the final rate dP/dt."""
    from ..network.scene import Scene
    from ..levels.snap import predict_snap

    if not isinstance(scene, Scene) or scene.actuator is not None \
            or scene.chamber.gas != "isothermal":
        return "  no snap"  # the bare cap's isothermal onset would not be this scene's
    need = float(predict_snap(scene.cap.law, scene.chamber.volume, p0=scene.p0).onset_p[0])
    if not need == need:  # NaN: the cap cannot snap on this chamber
        return (f"  no snap (the cap cannot snap on {scene.chamber.volume * 1e6:.4g} mL: the "
                "gas content along its law has no maximum)")
    reached = float(p_gauge[-1])
    line = f"  no snap: P reached {reached / 1e3:.4g} of the {need / 1e3:.4g} kPa needed"
    rate = (p_gauge[-1] - p_gauge[-2]) / (t[-1] - t[-2]) if len(t) > 1 and t[-1] > t[-2] else 0
    if rate > 0:
        line += (f"; at its final rate ({rate / 1e3:.3g} kPa/s) it would snap near t = "
                 f"{t[-1] + (need - reached) / rate:.3g} s (try --t1)")
    return line


def _network_summary(result, scene):
    """Events and final state of a network run, one line each."""
    for ev in result.events:
        where = f"{ev['element']} on {ev['node']}"
        if ev["kind"].startswith("snap"):
            click.echo(f"  {ev['kind']} of {where} at t = {ev['t_s']:.6g} s: P = "
                       f"{ev['p_pa'] / 1e3:.3f} kPa, {ev['dv_before_m3'] * 1e6:.3f} -> "
                       f"{ev['dv_after_m3'] * 1e6:.3f} mL")
        else:
            click.echo(f"  {ev['kind']} {where} at t = {ev['t_s']:.6g} s")
    if not result.events:
        chamber = result.nodes.get("chamber")
        click.echo(_no_snap(scene, result.t, chamber["p_gauge"]) if chamber is not None
                   and len(result.nodes) == 1 else "  no snap")
    fin = result.final()
    for name, node in fin["nodes"].items():
        mass = ", ".join(f"{k} {v * 1e3:.5g} g" for k, v in node["mass_kg"].items() if v)
        click.echo(f"  final {name}: P = {node['p_gauge_pa'] / 1e3:.3f} kPa, T = "
                   f"{node['temperature_k']:.2f} K, {mass}")
    for name, el in fin["elements"].items():
        click.echo(f"  final {name}: {el['dv_m3'] * 1e6:.3f} mL")


def _plot(result, path):
    """Pressure and cap volume against time, with a zoom on the first snap (matplotlib's
    backend left as it is)."""
    import matplotlib.pyplot as plt

    s = result.series
    zoom = bool(result.events)
    fig, axes = plt.subplots(2, 2 if zoom else 1, figsize=(10 if zoom else 6, 6),
                             sharex="col", squeeze=False)
    spans = [(s["t"][0], s["t"][-1])]
    if zoom:
        ev = result.events[0]
        width = max(10 * ev.get("duration_s", 0.0), 0.01 * result.t1)
        spans.append((ev["t_s"] - width, ev["t_s"] + 2 * width))
    for col, (lo, hi) in enumerate(spans):
        sel = (s["t"] >= lo) & (s["t"] <= hi)
        axes[0, col].plot(s["t"][sel], s["p_gauge"][sel] / 1e3, ".-" if col else "-", ms=2)
        axes[1, col].plot(s["t"][sel], s["cap_dv"][sel] * 1e6, ".-" if col else "-", ms=2,
                          label="cap")
        if s["actuator_dv"].any():
            axes[1, col].plot(s["t"][sel], s["actuator_dv"][sel] * 1e6, label="actuator")
            axes[1, col].legend()
        axes[1, col].set_xlabel("time [s]")
        for ev in result.events:
            for ax in axes[:, col]:
                if lo <= ev["t_s"] <= hi:
                    ax.axvline(ev["t_s"], color="0.6", lw=0.8, ls="--")
    if result.events:  # one legend entry for the dashed event lines
        kinds = ", ".join(dict.fromkeys(str(ev.get("kind", "event")) for ev in result.events))
        axes[0, 0].plot([], [], color="0.6", lw=0.8, ls="--", label=f"events ({kinds})")
        axes[0, 0].legend(fontsize=9)
    axes[0, 0].set_ylabel("gauge pressure [kPa]")
    axes[1, 0].set_ylabel("volume change [mL]" if s["actuator_dv"].any()
                          else "cap volume change [mL]")
    axes[0, 0].set_title(f"{result.scene} ({result.model})")
    if zoom:
        axes[0, 1].set_title("around the first snap (dots: the saved points)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
