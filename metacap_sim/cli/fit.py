"""``metacap-sim fit``: calibrate a scene's numbers to a measured pressure trace."""

import json

import click

from .app import cli
from .options import FIGURE, check_outputs


@cli.command()
@click.argument("scene")
@click.option("--data", "data_path", required=True, type=click.Path(dir_okay=False),
              help="Pressure trace CSV with units in its header (t_s,p_gauge_Pa; "
              "'time [ms],pressure [kPa]'; p_abs_kPa for absolute pressure).")
@click.option("--free", required=True,
              help="Comma-separated parameter paths to fit, e.g. "
              "chamber.volume,aperture.conductance (the scene file's keys, as in sweeps; a "
              "wrong one lists the valid ones).")
@click.option("--bounds", multiple=True,
              help="PATH=LO:HI with units, e.g. 'chamber.volume=50mL:200mL' (either end may "
              "be empty; comma-separated or repeated). Default: a factor 1000 around the "
              "start.")
@click.option("--start", multiple=True,
              help="PATH=VALUE with units, e.g. 'aperture.conductance=0.8 dm3/(s*bar)' "
              "(default: the scene's values; bare numbers SI).")
@click.option("--model", type=click.Choice(["auto", "quasistatic", "hybrid", "inertial"]),
              default=None, help="Model level (default: the scene's; auto: the cheapest).")
@click.option("--max-evaluations", type=click.IntRange(min=1), default=200, show_default=True,
              help="Residual evaluations of the optimiser (the Jacobian's are extra).")
@click.option("-o", "--output", "toml_path", type=click.Path(dir_okay=False),
              help="Write the fitted scene (.toml): the input file with the fitted values.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
              help="Write a figure (.png, .pdf, .svg, ...) of data, fit and residuals.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
def fit(scene, data_path, free, bounds, start, model, max_evaluations, toml_path, plot_path,
        as_json):
    """Fit the --free numbers of SCENE (a shipped scene name or a TOML path) to the pressure
    trace --data: least squares on the simulated minus the measured pressure, robust to snaps
    a few samples early or late; estimates with standard errors and correlations."""
    from ..network.scene_file import load_scene, scene_files

    inputs = scene_files(scene) + [data_path]
    check_outputs({"--output": (toml_path, (".toml",)), "--plot": (plot_path, FIGURE)},
                  inputs)
    from ..apps.fit import fit as run_fit

    loaded = load_scene(scene)
    result = run_fit(loaded, data_path, free, bounds=list(bounds) or None,
                     start=list(start) or None, model=model, max_evaluations=max_evaluations)
    if toml_path:
        result.write_scene(toml_path, scene)
    if plot_path:
        result.plot(plot_path)
    if as_json:
        click.echo(json.dumps(result.to_dict(), indent=2))
        return
    click.echo(f"scene {loaded.name} fitted to {data_path}:")
    for line in result.summary():
        click.echo(line)
    if toml_path:
        click.echo(f"  fitted scene written to {toml_path}")
