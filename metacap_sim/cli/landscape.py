"""The ``landscape`` command: measures over a family of laws (and chamber volumes, inflows),
stored as Zarr, resumable, on this process or on Dask workers. With ``--grid`` the family is
a grid of cap geometries instead (t_c/R x t_r/R, the paper's Fig. 1f/1g), each point's law
solved by the cap model with the ``cap`` command's geometry, material and model options.

Start a cluster by hand with ``dask scheduler`` (it prints its address, tcp://HOST:8786) and
``dask worker tcp://HOST:8786 --nthreads 1`` on each machine (with metacap-sim installed), then
pass ``--scheduler tcp://HOST:8786``.
"""

import copy
import json
import re

import click

from ..units import P_ATM
from .app import cli
from .options import FIGURE, Quantity, check_outputs

STORE = (".zarr",)


class Axis(click.ParamType):
    """An axis: start:stop:n[:log] or a comma list, with units (bare numbers in ``default``)."""

    name = "axis"

    def __init__(self, kind, default):
        self.kind, self.default = kind, default

    def convert(self, value, param, ctx):
        from ..errors import MetacapError
        from ..apps.landscape import parse_axis

        if not isinstance(value, str):
            return value
        label = f"--{param.name.replace('_', '-')}" if param else "axis"
        try:
            return parse_axis(value, self.kind, self.default, label)
        except MetacapError as err:
            self.fail(str(err), param, ctx)


# the options of `metacap-sim cap` that fix the caps of a --grid (taken from that command)
CAP_OPTIONS = ("radius", "angle", "thickness", "ring_thickness", "ring_start", "ring_angle",
               "ribs", "rib_thickness", "rib_angle", "rib_width", "ribs_inside",
               "material_name", "shear_modulus", "mooney_ratio", "gent_jm", "youngs_modulus",
               "poisson", "level", "rib_model", "elements", "dv_max")
GRID_OPTION = {"t_c": "ring_thickness", "t_r": "rib_thickness"}  # a grid coordinate's option
_NEXT_AXIS = re.compile(r",(?=\s*[A-Za-z_]\w*\s*=)")  # the comma before 'name='


def parse_grid(text):
    """``t_c=0:0.33:5,t_r=0.05,0.1`` -> {name: values of name/R}: each axis in the syntax of
    :func:`metacap_sim.apps.landscape.parse_axis`, bare numbers (thickness over R)."""
    from ..errors import SceneError
    from ..apps.landscape import parse_axis

    out = {}
    for part in _NEXT_AXIS.split(text.strip()):
        name, eq, axis = part.partition("=")
        name = name.strip()
        if not eq or not axis.strip():
            raise SceneError(f"--grid: '{part}' is not NAME=AXIS (e.g. t_c=0:0.33:5)")
        if name not in GRID_OPTION:
            raise SceneError(f"--grid: unknown coordinate '{name}'; choose t_c or t_r")
        if name in out:
            raise SceneError(f"--grid: {name} is given twice")
        out[name] = parse_axis(axis, "dimensionless", "", f"--grid {name}")
    return out


@cli.command()
@click.argument("family", required=False)
@click.option("--grid", default=None,
              help="Instead of FAMILY: a grid of caps solved from their geometry, over the "
              "ring and rib thicknesses as ratios to the radius, NAME=AXIS[,NAME=AXIS] with "
              "NAME t_c or t_r and AXIS start:stop:n or a list (e.g. t_c=0:0.33:5,"
              "t_r=0:0.33:5); the other dimensions, the material and --model are the cap "
              "command's options below. Default measures: class, E_r, E_b, first peak and "
              "valley.")
@click.option("--measure", "measures", default=None,
              help="Comma list of measures (required with FAMILY): class, energy_barrier_j, "
              "stored_energy_j, "
              "loop_energy_j, peak_dv_m3, peak_p_pa, valley_dv_m3, valley_p_pa, de_total_j, "
              "de_air_j, de_cap_j, onset_dv_m3, post_dv_m3, critical_v0_m3, de_actuator_j, "
              "frequency_hz, mass_per_cycle_kg, duty.")
@click.option("--coords", default=None,
              help="Metadata keys that are the family's coordinates (comma list; default: "
              "every numeric key that varies between the files).")
@click.option("--v0", type=Axis("volume", "mL"), default=None,
              help="Chamber volumes, an axis of the snap measures: start:stop:n, "
              "start:stop:n:log or a comma list (bare numbers in mL), e.g. 10mL:200mL:20.")
@click.option("--gas", type=click.Choice(["isothermal", "polytropic", "real"]),
              default="isothermal", show_default=True, help="Gas process during the snap.")
@click.option("--n", "n", type=float, default=None,
              help="Polytropic index (with --gas polytropic; default 1.4).")
@click.option("--fluid", default="Air", show_default=True, help="CoolProp fluid (--gas real).")
@click.option("--onset", type=click.Choice(["stability", "peak"]), default="stability",
              show_default=True, help="Snap onset of the closed-chamber measures.")
@click.option("--p0", type=Quantity("pressure", "Pa"), default=str(P_ATM), show_default=True,
              help="Ambient pressure (bare number in Pa).")
@click.option("--actuator", default=None,
              help="Actuator law (name or file) for de_actuator_j (incompressible fluid, "
              "peak onset).")
@click.option("--inflow", type=Axis("mass_flow", "kg/s"), default=None,
              help="Valve inflows, an axis of the valve measures (bare: kg/s; e.g. "
              "1e-6:1e-5:10 or 0.1L/min,0.5L/min).")
@click.option("--chamber", type=Quantity("volume", "mL"), default=None,
              help="Valve chamber volume (bare: mL), with the valve measures.")
@click.option("--orifice-c", type=Quantity("conductance", "m3/(s*Pa)"), default=None,
              help="ISO 6358 conductance of the valve aperture (bare: m^3/(s Pa)).")
@click.option("--orifice-b", type=float, default=0.5, show_default=True,
              help="Critical pressure ratio of the valve aperture.")
@click.option("--interpolation", type=click.Choice(["auto", "cubic", "pchip", "smoothing"]),
              default="auto", show_default=True, help="Interpolant of the family's tables.")
@click.option("-o", "--output", "store", type=click.Path(file_okay=False), default=None,
              help="Zarr store (a .zarr folder) to save to; rerunning resumes and extends it.")
@click.option("--overwrite", is_flag=True,
              help="Start the -o store afresh (also replaces a damaged store or another "
              "program's Zarr store; never a folder of other files).")
@click.option("--max-points", type=click.IntRange(min=1), default=None,
              help="Largest grid (family grid x axes) to compute [default: 1000000].")
@click.option("--retry-failed", is_flag=True, help="Compute the stored failed points again.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
              help="Write a figure (.png, .pdf, .svg, ...): contour maps over two coordinates "
              "with the monostable region shaded, or lines over one.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Run on a local Dask cluster of N worker processes (default: this process).")
@click.option("--scheduler", default=None,
              help="Run on an existing Dask cluster (tcp://HOST:PORT; see 'dask scheduler').")
def landscape(family, grid, measures, coords, v0, gas, n, fluid, onset, p0, actuator, inflow,
              chamber, orifice_c, orifice_b, interpolation, store, overwrite, max_points,
              retry_failed, plot_path, as_json, workers, scheduler, **cap_options):
    """Measures of every law of FAMILY (a folder or glob of law files whose '# t_c: 4 mm'
    metadata lines are its coordinates) over the coordinates and the --v0 / --inflow axes;
    or, with --grid instead of FAMILY, of the caps of a geometry grid (each solved as
    `metacap-sim cap` solves it, with the cap options below fixing the rest).

    Progress (points done, rate, time left) goes to stderr on a terminal; a run of 10,000
    points or more also prints its point count and, after the second batch, a time estimate.
    A grid over --max-points is refused before any work.
    """
    from ..apps.landscape import (MAX_POINTS, check_measures, landscape as run, plot_landscape,
                                  to_json)
    from ..laws.library import get_law

    ctx = click.get_current_context()
    given = [o for o in CAP_OPTIONS
             if ctx.get_parameter_source(o) is not click.core.ParameterSource.DEFAULT]
    if (family is None) == (grid is None):
        raise click.UsageError("give FAMILY (a folder or glob of law files) or --grid, "
                               "one of them")
    if grid is None and given:
        raise click.UsageError(f"{_option(given[0])} goes with --grid (the caps of a "
                               "geometry grid)")
    if grid is not None:
        for name in ("coords", "interpolation"):
            if ctx.get_parameter_source(name) is not click.core.ParameterSource.DEFAULT:
                raise click.UsageError(f"--{name} goes with FAMILY (law files), not --grid")
    if grid is None and measures is None:
        raise click.UsageError("--measure is required with FAMILY")
    if workers is not None and scheduler is not None:
        raise click.UsageError("--workers and --scheduler exclude each other")
    if n is not None and gas != "polytropic":
        raise click.UsageError("--n goes with --gas polytropic")
    check_outputs({"-o": (store, STORE), "--plot": (plot_path, FIGURE)},
                  [actuator] if actuator else [])
    if grid is not None:
        from ..apps.cap_landscape import MEASURES as CAP_MEASURES

        family = _cap_grid(grid, given, **cap_options)
        measures = measures or ",".join(CAP_MEASURES)
    measures = check_measures(measures)
    act = get_law(actuator, interpolation=interpolation) if actuator else None
    ds = run(family, measures, v0=v0, actuator=act, store=store, workers=workers,
             scheduler=scheduler, inflow=inflow, chamber=chamber, orifice_c=orifice_c,
             orifice_b=orifice_b, gas=gas, n=n, fluid=fluid, onset=onset, p0=p0,
             coords=coords, interpolation=interpolation, retry_failed=retry_failed,
             overwrite=overwrite, max_points=max_points or MAX_POINTS)
    if plot_path:
        plot_landscape(ds, plot_path, measures)
    if as_json:
        click.echo(json.dumps(to_json(ds, measures)))
        return
    dims = ", ".join(f"{d} ({ds.sizes[d]})" for d in ds["done"].dims)
    click.echo(f"landscape of {ds.attrs['laws']} laws over {dims}: {ds.attrs['points']} "
               f"points, {ds.attrs['computed']} computed, {ds.attrs['reused']} reused, "
               f"{ds.attrs['failed']} failed ({ds.attrs['elapsed_s']:.2f} s)")
    classes = {}
    for c in ds["class"].values.ravel():
        if c:
            classes[str(c)] = classes.get(str(c), 0) + 1
    click.echo("classes: " + ", ".join(f"{k} {v}" for k, v in sorted(classes.items())))
    for m in measures:
        if m == "class":
            continue
        var = ds[m]
        unit = var.attrs.get("units", "")
        if int(var.count()):
            click.echo(f"  {m:18s} min {float(var.min()):.6g} {unit}, max "
                       f"{float(var.max()):.6g} {unit} ({int(var.count())} of {var.size} "
                       "values)")
        else:
            click.echo(f"  {m:18s} no values")
    if store:
        click.echo(f"stored in {store}")


def _option(name):
    """The command-line spelling of the cap option ``name``."""
    from .shell import cap

    return next(p.opts[0] for p in cap.params if p.name == name)


def _cap_grid(text, given, *, radius, angle, thickness, ring_thickness, ring_start, ring_angle,
              ribs, rib_thickness, rib_angle, rib_width, ribs_inside, material_name,
              shear_modulus, mooney_ratio, gent_jm, youngs_modulus, poisson, level, rib_model,
              elements, dv_max):
    """The :class:`~metacap_sim.apps.cap_landscape.CapGrid` of ``--grid`` with the cap options
    (values in SI, as the cap command converts them), refusing what the cap command refuses."""
    from ..apps.cap_landscape import CapGrid
    from ..errors import MetacapError
    from ..laws.shell import CapGeometry, CapGeometryError
    from .shell import MAX_ELEMENTS, OPTION_OF, material_of

    try:
        ratios = parse_grid(text)
    except MetacapError as err:
        raise click.UsageError(str(err)) from None
    for name in ratios:
        option = GRID_OPTION[name]
        if option in given:
            raise click.UsageError(f"{_option(option)} and --grid {name} exclude each other")
    material = material_of(material_name, shear_modulus, mooney_ratio, gent_jm, youngs_modulus,
                           poisson)
    try:
        geometry = CapGeometry(radius=radius, angle=angle, thickness=thickness,
                               ring_thickness=ring_thickness, ring_start=ring_start,
                               ring_angle=ring_angle, ribs=ribs, rib_thickness=rib_thickness,
                               rib_angle=rib_angle, rib_width=rib_width,
                               ribs_outside=not ribs_inside)
    except CapGeometryError as err:
        raise click.UsageError(err.render(OPTION_OF)) from None
    if dv_max is not None and not dv_max > 0:
        raise click.UsageError(f"--dv-max must be > 0 (got {dv_max * 1e6:.6g} mL)")
    if elements is None:
        elements = 120 if level == "shell" else 30
    if elements > MAX_ELEMENTS[level]:
        raise click.UsageError(f"--elements {elements}: --model {level} takes 8 to "
                               f"{MAX_ELEMENTS[level]} elements")
    values = {name: r * radius for name, r in ratios.items()}
    try:
        return CapGrid(values, geometry, material, model=level, rib_model=rib_model,
                       elements=elements, dv_max=dv_max, names=OPTION_OF)
    except MetacapError as err:
        raise click.UsageError(re.sub(r"^(t_[cr])\b", r"--grid \1", str(err))) from None


def _copy_cap_options():
    """Give the landscape command the cap command's options of :data:`CAP_OPTIONS` (their
    types, defaults and help, one declaration for both commands)."""
    from .shell import cap

    for param in cap.params:
        if param.name in CAP_OPTIONS:
            landscape.params.append(copy.copy(param))


_copy_cap_options()
