"""``metacap-sim cap`` (alias ``shell``): the P-V law of a (ribbed) clamped spherical cap from
its geometry."""

import json
import math
import warnings

import click

from ..errors import MetacapError, MetacapWarning
from .app import cli
from .options import FIGURE, TABLE, Quantity, check_outputs, fmt


class Angle(click.ParamType):
    """An angle in degrees (bare number, ``deg``) or radians (``rad``), converted to radians."""

    name = "angle"

    def convert(self, value, param, ctx):
        if not isinstance(value, str):
            return value
        text = value.strip().lower()
        factor = math.pi / 180
        for suffix, f in (("deg", math.pi / 180), ("rad", 1.0), ("°", math.pi / 180)):
            if text.endswith(suffix):
                text, factor = text[: -len(suffix)], f
                break
        try:
            out = float(text) * factor
        except ValueError:
            self.fail(f"cannot read '{value}' as an angle (e.g. 57.85deg, 1.0rad)", param, ctx)
        if not math.isfinite(out):
            self.fail(f"'{value}' is not finite", param, ctx)
        return out


LENGTH = Quantity("length", "mm")
PRESSURE = Quantity("pressure", "Pa")


# the command-line option of every CapGeometry dimension (for one-line geometry errors)
OPTION_OF = {"radius": "--radius", "angle": "--angle", "thickness": "--thickness",
             "ring_thickness": "--ring-thickness", "ring_start": "--ring-start",
             "ring_angle": "--ring-angle", "ribs": "--ribs", "rib_thickness": "--rib-thickness",
             "rib_angle": "--rib-angle", "rib_width": "--rib-width",
             "ribs_outside": "--ribs-inside"}
MAX_ELEMENTS = {"shell": 480, "solid": 120, "3d": 48}  # 4 x the defaults: a solve of minutes at most
MAX_MODE = 24  # --modes: Fourier modes 2..24 (the metacap's first unstable one is n = 2 or 3)
LAW_SPAN = (1e-15, 1e3)  # [m^3]: the volume span of a P-V law (pvlaw)


def _check_volume_span(geometry, dv_max):
    """Refuse, before the solve, a cap whose volume range (``dv_max``, default 2.4 x the cap
    volume) a P-V law cannot hold: its features would all be null."""
    span = 2.4 * geometry.cap_volume if dv_max is None else dv_max
    if LAW_SPAN[0] <= span <= LAW_SPAN[1]:
        return
    what = (f"--dv-max = {span:.3g} m^3" if dv_max is not None else
            f"the volume range (2.4 x the cap volume) = {span:.3g} m^3")
    hint = ""
    if dv_max is None and span < LAW_SPAN[0]:  # small angle: cap volume ~ pi R^3 phi^4 / 4
        phi = (4 * LAW_SPAN[0] / (2.4 * math.pi * geometry.radius ** 3)) ** 0.25
        hint = (f"; at --radius {geometry.radius * 1e3:.4g} mm use --angle >= "
                f"{math.degrees(phi):.3g} deg" if phi < math.pi / 4 else
                "; use a larger --radius")
    raise click.UsageError(f"{what}: a P-V law spans {LAW_SPAN[0]:g} to {LAW_SPAN[1]:g} m^3"
                           f"{hint}")


# the keys of `metacap-sim characterize --json` (LawFeatures.to_dict), for a path whose law
# has no features
CHARACTERIZE_KEYS = ("law", "class", "peaks", "valleys", "zeros_m3", "everted_dv_m3",
                     "energy_barrier_j", "stored_energy_j", "loop_energy_j", "range_m3",
                     "interpolation", "noise_pa")


@cli.command("cap")
@click.option("--radius", type=LENGTH, default="30mm", show_default=True,
              help="Mid-surface radius R (bare numbers in mm).")
@click.option("--angle", type=Angle(), default="57.85deg", show_default=True,
              help="Polar half-angle phi of the cap (deg or rad).")
@click.option("--thickness", type=LENGTH, default="2.25mm", show_default=True,
              help="Shell thickness t.")
@click.option("--ring-thickness", type=LENGTH, default="4mm", show_default=True,
              help="Ring rib thickness t_c added to the shell (0: no ring).")
@click.option("--ring-start", type=Angle(), default="5deg", show_default=True,
              help="Polar angle phi_o where the ring starts.")
@click.option("--ring-angle", type=Angle(), default="8deg", show_default=True,
              help="Polar width phi_c of the ring.")
@click.option("--ribs", type=click.IntRange(min=0), default=8, show_default=True,
              help="Number N of radial ribs (0: none).")
@click.option("--rib-thickness", type=LENGTH, default="8mm", show_default=True,
              help="Radial rib thickness t_r added to the shell.")
@click.option("--rib-angle", type=Angle(), default="47.85deg", show_default=True,
              help="Polar extent phi_r of the radial ribs (ending at the clamped edge).")
@click.option("--rib-width", type=Angle(), default="35deg", show_default=True,
              help="Azimuthal width theta_r of each radial rib.")
@click.option("--ribs-inside", is_flag=True,
              help="Ribs on the concave surface (default: the convex, chamber side).")
@click.option("--plain", is_flag=True, help="No ribs: a cap of uniform thickness.")
@click.option("--material", "material_name",
              type=click.Choice(["neo-hookean", "mooney-rivlin", "gent"]),
              default="neo-hookean", show_default=True,
              help="Incompressible material of initial shear modulus --shear-modulus.")
@click.option("--shear-modulus", type=PRESSURE, default=None,
              help="Initial shear modulus mu of the incompressible --material (default "
                   "0.36MPa, Elite Double 32).")
@click.option("--mooney-ratio", type=click.FloatRange(0, 1, max_open=True), default=None,
              help="Mooney-Rivlin C01/(C10 + C01) (default 0.2; only with --material "
                   "mooney-rivlin).")
@click.option("--gent-jm", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Gent locking parameter Jm, the largest I1 - 3 (default 30; only with "
                   "--material gent).")
@click.option("--youngs-modulus", type=PRESSURE, default=None,
              help="Compressible neo-Hookean: Young's modulus E (with --poisson; not with "
                   "--material mooney-rivlin or gent).")
@click.option("--poisson", type=float, default=None, help="Poisson's ratio (with E).")
@click.option("--model", "level", type=click.Choice(["shell", "solid", "3d"]),
              default="shell", show_default=True,
              help="'shell': the axisymmetric Kirchhoff shell (fast); 'solid': the section "
                   "meshed through its thickness (Q9 elements; for deep ribs, slower); '3d': "
                   "half a rib pitch in 3-D with discrete ribs (Q2 hexahedra; minutes).")
@click.option("--rib-model", type=click.Choice(["layer", "beam", "slotted", "bonded"]),
              default=None,
              help="Smeared radial ribs. Shell: 'layer' (default) bonded to the shell "
                   "(composite, upper bound of meridional bending) or 'beam' (own-axis "
                   "bending, lower bound). Solid: 'slotted' (default) free in the hoop "
                   "direction or 'bonded' hoop-continuous (the two bounds of hoop stiffness).")
@click.option("--elements", type=click.IntRange(min=8), default=None,
              help="Segments (shell, default 120, at most "
                   f"{MAX_ELEMENTS['shell']}) or Q9 elements (solid, default 30, at most "
                   f"{MAX_ELEMENTS['solid']}) along the meridian; 3d: hexahedra from pole to "
                   f"edge (default 12, at most {MAX_ELEMENTS['3d']}).")
@click.option("--dv-max", type=Quantity("volume", "mL"), default=None,
              help="Largest volume change (default 2.4 x the cap volume: past eversion).")
@click.option("--modes", "max_mode", type=click.IntRange(min=2, max=MAX_MODE), default=None,
              help="With --model solid: check the Fourier modes n = 2..N at every step and "
                   "report the first load where one becomes unstable (non-axisymmetric "
                   "onset).")
@click.option("--no-stability", is_flag=True,
              help="With --model 3d: skip the count of the tangent's negative eigenvalues at "
                   "every point (four sparse factorisations a point), so no bifurcation is "
                   "found or followed: the symmetric path only, in about half the time.")
@click.option("--load", type=click.Choice(["volume", "apex"]), default="volume",
              show_default=True,
              help="'volume': the P-V law under volume control; 'apex': the force law F(delta) "
                   "under an apex load (deflection control), CSV 'delta [mm],F [N]'.")
@click.option("--delta-max", type=LENGTH, default=None,
              help="With --load apex: the largest apex deflection, in (0, 3 H] (H the rise; "
                   "default 2 H).")
@click.option("--load-radius", type=LENGTH, default=None,
              help="With --load apex: radius of the loaded disc around the pole, in "
                   "[0, R phi/2] (default 0, a point load, on the shell; the thickness on the "
                   "solid, which needs > 0).")
@click.option("--normalised", is_flag=True, help="Write P/mu against dV/R^3.")
@click.option("--path", "full_path", is_flag=True,
              help="Write the whole equilibrium path in arc-length order (dV, or delta with "
                   "--load apex, not monotone where it folds) instead of the controlled law.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Law CSV to write.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON (SI).")
@click.option("--plot", type=click.Path(dir_okay=False), default=None,
              help="Figure of the P-V path and deformed meridians.")
@click.option("--plot-geometry", type=click.Path(dir_okay=False), default=None,
              help="Drawing of the geometry.")
def cap(radius, angle, thickness, ring_thickness, ring_start, ring_angle, ribs, rib_thickness,
        rib_angle, rib_width, ribs_inside, plain, material_name, shear_modulus, mooney_ratio,
        gent_jm, youngs_modulus, poisson, level, rib_model, elements, dv_max, normalised, full_path,
        output, as_json, plot, plot_geometry, max_mode, no_stability, load, delta_max,
        load_radius):
    """Compute the P-V law of a clamped, ribbed spherical cap (the metacap of Fig. 1c by
    default) with the axisymmetric shell model of metacap_sim.laws.shell, under volume control
    with arc-length continuation, and write it as a law CSV (`shell` is the same command).
    With --load apex: its force law F(delta) under an apex load instead (deflection
    control), written as 'delta [mm],F [N]'."""
    from ..laws.cap_solid import RIB_MODELS as SOLID_RIBS
    from ..laws.shell import RIB_MODELS as SHELL_RIBS
    from ..laws.shell import CapGeometry, CapGeometryError, solve_cap, write_path_csv
    from ..apps.plotting import plot_geometry as draw_geometry
    from ..apps.plotting import plot_path

    check_outputs({"--output": (output, TABLE), "--plot": (plot, FIGURE),
                   "--plot-geometry": (plot_geometry, FIGURE)})
    material = material_of(material_name, shear_modulus, mooney_ratio, gent_jm, youngs_modulus,
                           poisson)
    try:
        if plain:
            geometry = CapGeometry.plain(radius, angle, thickness)
        else:
            geometry = CapGeometry(radius=radius, angle=angle, thickness=thickness,
                                   ring_thickness=ring_thickness, ring_start=ring_start,
                                   ring_angle=ring_angle, ribs=ribs, rib_thickness=rib_thickness,
                                   rib_angle=rib_angle, rib_width=rib_width,
                                   ribs_outside=not ribs_inside)
    except CapGeometryError as err:
        raise click.UsageError(err.render(OPTION_OF)) from None
    _check_load_options(load, dv_max=dv_max, normalised=normalised,
                        delta_max=delta_max, load_radius=load_radius)
    if dv_max is not None and not dv_max > 0:
        raise click.UsageError(f"--dv-max must be > 0 (got {dv_max * 1e6:.6g} mL)")
    if load == "volume":
        _check_volume_span(geometry, dv_max)
    level_ribs = SOLID_RIBS if level == "solid" else SHELL_RIBS
    if level == "3d" and rib_model is not None:
        raise click.UsageError("--rib-model smears the ribs of the axisymmetric levels; "
                               "--model 3d meshes them as they are")
    if level != "3d" and rib_model is not None and rib_model not in level_ribs:
        raise click.UsageError(f"--rib-model {rib_model} is not a rib model of --model {level} "
                               f"(choose {' or '.join(level_ribs)})")
    rib_model = "discrete" if level == "3d" else rib_model or level_ribs[0]
    if elements is None:
        elements = {"shell": 120, "solid": 30, "3d": 12}[level]
    if elements > MAX_ELEMENTS[level]:
        raise click.UsageError(f"--elements {elements}: --model {level} takes 8 to "
                               f"{MAX_ELEMENTS[level]} elements")
    if max_mode is not None and level != "solid":
        raise click.UsageError("--modes needs --model solid (the shell level is axisymmetric "
                               "only)")
    if no_stability and (level != "3d" or load != "volume"):
        raise click.UsageError("--no-stability needs --model 3d under volume control (the "
                               "other levels count no eigenvalues unless --modes)")
    if plot_geometry:
        draw_geometry(geometry, plot_geometry)
    modes = range(2, max_mode + 1) if max_mode is not None else None
    if load == "apex":
        _apex(geometry, material, level=level, rib_model=rib_model, elements=elements,
              delta_max=delta_max, load_radius=load_radius, modes=modes, full_path=full_path,
              output=output, as_json=as_json, plot=plot, plot_geometry=plot_geometry)
        return
    if level == "3d":
        from ..laws.cap_3d import solve_cap_3d

        path = solve_cap_3d(geometry, material, n_phi=elements, n_theta=2, dv_max=dv_max,
                            stability=not no_stability)
    else:
        path = solve_cap(geometry, material, elements=elements, dv_max=dv_max, model=level,
                         rib_model=rib_model, modes=modes)
    if output:
        write_path_csv(path, output, full_path=full_path, normalised=normalised)
    if plot:
        plot_path(path, plot)
    try:
        feats = path.law().features()
    except MetacapError as err:
        warnings.warn(f"no law features (class, energies null): {err}", MetacapWarning)
        feats = None
    if as_json:
        out = dict(feats.to_dict()) if feats else dict.fromkeys(CHARACTERIZE_KEYS)
        out.update({"geometry": {k: getattr(geometry, k) for k in geometry.__dataclass_fields__},
                    "model": {"level": level, "shell": path.metadata.get("model"),
                              "rib_model": rib_model, "material": material.describe()},
                    "material": material.describe(),
                    "mesh": {"segments": path.elements, "description": path.metadata["mesh"],
                             "steps": path.steps,
                             "stop_reason": path.stop_reason},
                    "solve_s": path.solve_s,
                    "steps": path.steps,
                    "pressure_maxima": [{"dv_m3": v, "p_pa": p} for v, p in path.peaks],
                    "volume_folds": [{"dv_m3": v, "p_pa": p} for v, p in path.volume_folds],
                    "nonaxisymmetric_onset": path.asymmetric_onset,
                    "modes_checked": list(modes) if modes is not None else []})
        click.echo(json.dumps(out, indent=2))
        return
    click.echo(f"cap ({level}): {path.metadata['mesh']}, {path.steps} steps, {path.solve_s:.2f} s; "
               f"class: {feats.law_class if feats else '-'}")
    for v, p in path.peaks:
        click.echo(f"  pressure maximum  dV = {v * 1e6:8.4f} mL   P = {p * 1e-3:9.4f} kPa")
    for v, p in path.volume_folds:
        click.echo(f"  volume fold       dV = {v * 1e6:8.4f} mL   P = {p * 1e-3:9.4f} kPa")
    if modes is not None:
        o = path.asymmetric_onset
        click.echo(f"  mode n = {o['mode']} unstable at dV = {o['dv_m3'] * 1e6:8.4f} mL   P = "
                   f"{o['p_pa'] * 1e-3:9.4f} kPa" if o else
                   f"  no mode n = 2..{max_mode} unstable along the path")
    if feats:
        click.echo(f"  everted state [mL]: {fmt(feats.everted_dv, 1e6)}   E_r [mJ]: "
                   f"{fmt(feats.stored_energy, 1e3)}   E_b [mJ]: "
                   f"{fmt(feats.energy_barrier, 1e3)}")
    for name in (output, plot, plot_geometry):
        if name:
            click.echo(f"wrote {name}")



def material_of(material_name, shear_modulus, mooney_ratio, gent_jm, youngs_modulus, poisson):
    """The cap material of the ``--material`` options (moduli in Pa), refusing in one line
    the options that do not go together; the default shear modulus is 0.36 MPa."""
    from ..laws.shell import CompressibleNeoHookean, Gent, MooneyRivlin, NeoHookean

    for option, value, owner in (("--mooney-ratio", mooney_ratio, "mooney-rivlin"),
                                 ("--gent-jm", gent_jm, "gent")):
        if value is not None and material_name != owner:
            raise click.UsageError(f"{option} goes with --material {owner}, not "
                                   f"--material {material_name}")
    if youngs_modulus is not None or poisson is not None:
        if material_name != "neo-hookean":
            raise click.UsageError("--youngs-modulus/--poisson are the compressible neo-Hookean: "
                                   f"not with --material {material_name} (give "
                                   "--shear-modulus)")
        if shear_modulus is not None:
            raise click.UsageError("give --shear-modulus or --youngs-modulus/--poisson, not both")
        if youngs_modulus is None or poisson is None:
            raise click.UsageError("--youngs-modulus and --poisson go together")
        return CompressibleNeoHookean(youngs_modulus, poisson)
    mu = shear_modulus if shear_modulus is not None else 0.36e6
    if material_name == "mooney-rivlin":
        return MooneyRivlin(mu, 0.2 if mooney_ratio is None else mooney_ratio)
    if material_name == "gent":
        return Gent(mu) if gent_jm is None else Gent(mu, gent_jm)
    return NeoHookean(mu)

def _check_load_options(load, **given):
    """Refuse an option that does not go with ``--load`` (one line, exit 2)."""
    owners = {"dv_max": "volume", "normalised": "volume",
              "delta_max": "apex", "load_radius": "apex"}
    for key, value in given.items():
        if value not in (None, False) and owners[key] != load:
            option = "--" + key.replace("_", "-")
            raise click.UsageError(f"{option} goes with --load {owners[key]}, not --load {load}")


def _apex(geometry, material, *, level, rib_model, elements, delta_max, load_radius, modes,
          full_path, output, as_json, plot, plot_geometry):
    """``--load apex``: the force law F(delta) of the cap under an apex load."""
    from ..laws.cap_load import ApexLoadError, apex_load_curve, reissner_stiffness, write_force_csv
    from ..apps.plotting import plot_apex_load

    try:
        path = apex_load_curve(geometry, material, elements=elements, delta_max=delta_max,
                               load_radius=load_radius, model=level, rib_model=rib_model,
                               modes=modes)
    except ApexLoadError as err:
        raise click.UsageError(str(err).replace("delta_max", "--delta-max")
                               .replace("load_radius", "--load-radius")) from None
    if output:
        write_force_csv(path, output, full_path=full_path)
    if plot:
        plot_apex_load(path, plot)
    k_r = reissner_stiffness(material.youngs, material.poisson, geometry.thickness,
                             geometry.radius)
    try:
        feats = path.law().features()
    except MetacapError as err:
        warnings.warn(f"no force-law features (class, energies null): {err}", MetacapWarning)
        feats = None
    if as_json:
        out = (feats.to_dict() if feats else
               dict.fromkeys(("law", "class", "peaks", "valleys", "energy_barrier_j"))
               | {"initial_stiffness_n_per_m": path.initial_stiffness})
        out.update({"load": "apex", "load_radius_m": path.load_radius,
                    "reissner_stiffness_n_per_m": k_r,
                    "deflection_folds": [{"delta_m": d, "force_n": f}
                                         for d, f in path.deflection_folds],
                    "geometry": {k: getattr(geometry, k)
                                 for k in geometry.__dataclass_fields__},
                    "model": {"level": level, "shell": path.metadata.get("model"),
                              "rib_model": path.metadata.get("rib_model"),
                              "material": material.describe()},
                    "material": material.describe(),
                    "mesh": {"segments": path.elements, "description": path.metadata["mesh"],
                             "steps": path.steps, "stop_reason": path.stop_reason},
                    "solve_s": path.solve_s, "steps": path.steps,
                    "nonaxisymmetric_onset": path.asymmetric_onset,
                    "modes_checked": list(modes) if modes is not None else []})
        click.echo(json.dumps(out, indent=2))
        return
    click.echo(f"cap ({level}, apex load): {path.metadata['mesh']}, {path.steps} steps, "
               f"{path.solve_s:.2f} s; initial stiffness {path.initial_stiffness:.5g} N/m "
               f"(thin shallow sphere, Reissner: {k_r:.5g} N/m)")
    click.echo(f"  class: {feats.law_class if feats else '-'}   E_b [mJ]: "
               f"{fmt(feats.energy_barrier if feats else None, 1e3)}")
    for pts, what in ((path.peaks, "force maximum"), (path.valleys, "force minimum"),
                      (path.deflection_folds, "deflection fold")):
        for d, f in pts:
            click.echo(f"  {what:<16} delta = {d * 1e3:8.4f} mm   F = {f:10.5g} N")
    if modes is not None:
        o = path.asymmetric_onset
        click.echo(f"  mode n = {o['mode']} unstable at delta = {o['delta_m'] * 1e3:8.4f} mm   "
                   f"F = {o['force_n']:10.5g} N" if o else
                   f"  no mode n = {modes[0]}..{modes[-1]} unstable along the path")
    for name in (output, plot, plot_geometry):
        if name:
            click.echo(f"wrote {name}")


cli.add_command(cap, name="shell")  # the first name of the command, kept as an alias
