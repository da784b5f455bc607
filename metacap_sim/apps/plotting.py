"""Figures, drawn when asked for and written to a file. Matplotlib is imported only then, and
its backend is left as the user (or matplotlib) chose it: a library never switches it."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..laws.shell_geometry import DEG

if TYPE_CHECKING:
    from ..laws.cap_load import ApexPath
    from ..laws.shell import CapPath
    from ..laws.shell_geometry import CapGeometry


def _pyplot():
    import matplotlib.pyplot as plt

    return plt


def plot_laws(laws, path):
    """P(dV) of each law with its peaks, valleys and everted state, and its energy E(dV)."""
    plt = _pyplot()
    fig, (ax_p, ax_e) = plt.subplots(1, 2, figsize=(11, 4.2))
    for law in laws:
        feats = law.features()
        dv = np.linspace(0.0, law.dv_max, 600)
        (line,) = ax_p.plot(dv * 1e6, law.pressure(dv) * 1e-3,
                            label=f"{law.name} ({feats.law_class})")
        ax_e.plot(dv * 1e6, law.energy(dv) * 1e3, color=line.get_color())
        for pts, marker in ((feats.peaks, "^"), (feats.valleys, "v")):
            if pts:
                ax_p.plot([q.dv * 1e6 for q in pts], [q.p * 1e-3 for q in pts], marker,
                          color=line.get_color(), ms=7)
        if feats.everted_dv is not None:
            ax_p.plot(feats.everted_dv * 1e6, 0.0, "o", color="k", ms=6)
    ax_p.axhline(0.0, color="0.6", lw=0.8)
    ax_p.set(xlabel="volume change dV [mL]", ylabel="gauge pressure P [kPa]",
             title="P-V laws (^ peak, v valley, o everted state)")
    ax_e.set(xlabel="volume change dV [mL]", ylabel="strain energy E [mJ]",
             title="E(dV) = integral of P dV")
    ax_p.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_snap(law, result, gas, path):
    """Two panels: the paper's Fig. 3d view (the law, the gas curve from the onset for each V0,
    the landings, the released air energy shaded) and its Fig. 3f view (dE, dE_air, dE_cap
    against V0 over a range spanning the requested volumes)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from ..levels.snap import predict_snap

    plt = _pyplot()
    fig, (ax, ax_e) = plt.subplots(1, 2, figsize=(11.5, 4.4))
    dv = np.linspace(0.0, law.dv_max, 600)
    ax.plot(dv * 1e6, law.pressure(dv) * 1e-3, "k", lw=1.8, label=law.name)
    p0 = result.p0
    for i in np.flatnonzero(result.snaps):
        on, post, v0 = result.onset_dv[i], result.post_dv[i], result.v0[i]
        p_s = p0 + result.onset_p[i]
        xs = np.linspace(on, post, 200) if result.direction == "forward" else \
            np.linspace(post, on, 200)
        gauge = gas.pressure(p_s, v0 + on, v0 + xs) - p0
        (line,) = ax.plot(xs * 1e6, gauge * 1e-3, "--", label=f"gas, V0 = {v0 * 1e6:.4g} mL")
        ax.fill_between(xs * 1e6, 0.0, gauge * 1e-3, color=line.get_color(), alpha=0.15)
        ax.plot([on * 1e6, post * 1e6], [result.onset_p[i] * 1e-3, result.post_p[i] * 1e-3],
                "o", color=line.get_color())
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set(xlabel="cap volume change dV [mL]", ylabel="gauge pressure [kPa]",
           title=f"snap on a closed chamber ({result.gas}, onset {result.onset})")
    handles, _ = ax.get_legend_handles_labels()
    if np.any(result.snaps):  # one entry each for the shaded areas and the points, in grey
        handles += [Patch(color="0.5", alpha=0.3,
                          label="shaded: dE_air, the energy the gas releases\n"
                                "(integral of its gauge pressure, onset to landing)"),
                    Line2D([], [], ls="", marker="o", color="0.4",
                           label="onset and landing of the snap")]
    ax.legend(handles=handles, fontsize=9, loc="best")
    lo = min(5e-6, float(result.v0.min()))
    hi = max(200e-6, float(result.v0.max()))
    sweep = predict_snap(law, np.geomspace(lo, hi, 120), gas=gas, onset=result.onset, p0=p0,
                         direction=result.direction)
    v = sweep.v0 * 1e6
    ax_e.plot(v, sweep.de_total * 1e3, "k", label="dE = dE_air + dE_cap")
    ax_e.plot(v, sweep.de_air * 1e3, label="dE_air")
    ax_e.plot(v, sweep.de_cap * 1e3, label="dE_cap")
    if sweep.critical_v0:
        ax_e.axvline(sweep.critical_v0 * 1e6, color="0.5", ls=":", label="critical V0*")
    ax_e.axhline(0.0, color="0.6", lw=0.8)
    ax_e.set(xscale="log", xlabel="chamber volume V0 [mL]", ylabel="energy released [mJ]",
             title="energy release against chamber volume")
    ax_e.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_coupling(cap, actuator, result, path):
    """The paper's Fig. 4c/d view: cap and actuator laws with points I and II, and the
    actuator's released energy shaded."""
    plt = _pyplot()
    fig, (ax_c, ax_a) = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, law in ((ax_c, cap), (ax_a, actuator)):
        dv = np.linspace(0.0, law.dv_max, 500)
        ax.plot(dv * 1e6, law.pressure(dv) * 1e-3, "k", lw=1.6)
        ax.set(xlabel=f"{law.name} volume change [mL]", ylabel="gauge pressure [kPa]")
        ax.axhline(0.0, color="0.6", lw=0.8)
    if result.snaps:
        for k, label in enumerate(("I", "II")):
            for ax, dv in ((ax_c, result.cap_dv[k]), (ax_a, result.act_dv[k])):
                ax.plot(dv * 1e6, result.p[k] * 1e-3, "o", color="C3")
                ax.annotate(label, (dv * 1e6, result.p[k] * 1e-3), textcoords="offset points",
                            xytext=(6, 6))
        ys = np.linspace(min(result.act_dv), max(result.act_dv), 200)
        ax_a.fill_between(ys * 1e6, 0.0, actuator.pressure(ys) * 1e-3, color="C0", alpha=0.25,
                          label=f"actuator release {result.de_actuator * 1e3:.1f} mJ")
        ax_a.legend(fontsize=9)
    ax_c.set_title(f"cap ({result.fluid})")
    ax_a.set_title("actuator")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_geometry(geometry: CapGeometry, filename):
    """A drawing of the section (ring and radial ribs over the shell) and a top view of the
    ribs, with the dimensions."""
    plt = _pyplot()
    g = geometry
    R = g.radius * 1e3
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.6))
    s = 1.0 if g.ribs_outside else -1.0

    def band(p0, p1, lo, hi, **kw):
        ph = np.linspace(p0, p1, 60)
        r_lo, r_hi = R + lo * 1e3, R + hi * 1e3
        xs = np.concatenate([r_lo * np.sin(ph), r_hi * np.sin(ph[::-1])])
        ys = np.concatenate([r_lo * np.cos(ph), r_hi * np.cos(ph[::-1])])
        ax.fill(xs, ys, **kw)  # the right half carries the legend entry, the left none
        ax.fill(-xs, ys, **{k: v for k, v in kw.items() if k != "label"})

    t = g.thickness
    band(0, g.angle, -t / 2, t / 2, color="0.6", label=f"shell t = {t * 1e3:.3g} mm")
    if g.has_ribs:
        lo, hi = (t / 2, t / 2 + g.rib_thickness) if s > 0 else (-t / 2 - g.rib_thickness, -t / 2)
        band(g.angle - g.rib_angle, g.angle, lo, hi, color="tab:green", alpha=0.6,
             label=f"{g.ribs} radial ribs t_r = {g.rib_thickness * 1e3:.3g} mm, "
                   f"phi_r = {g.rib_angle / DEG:.4g} deg, theta_r = {g.rib_width / DEG:.3g} deg")
    if g.has_ring:
        lo, hi = (t / 2, t / 2 + g.ring_thickness) if s > 0 else (-t / 2 - g.ring_thickness,
                                                                   -t / 2)
        band(g.ring_start, g.ring_start + g.ring_angle, lo, hi, color="tab:red", alpha=0.8,
             label=f"ring t_c = {g.ring_thickness * 1e3:.3g} mm, phi_o = "
                   f"{g.ring_start / DEG:.3g} deg, phi_c = {g.ring_angle / DEG:.3g} deg")
    zc = R * math.cos(g.angle)
    a = R * math.sin(g.angle)
    ax.plot([-a * 1.15, a * 1.15], [zc, zc], "k", lw=2)
    ax.plot([0, a], [0, zc], "k:", lw=0.8)
    ax.plot([0, 0], [0, R], "k:", lw=0.8)
    ax.text(0.05 * a, 0.3 * zc, f"phi = {g.angle / DEG:.4g} deg", fontsize=9)
    ax.text(0.55 * a, 0.5 * zc, f"R = {R:.3g} mm", fontsize=9, va="top")  # right of its line
    ax.text(-a, zc - 0.08 * R, "clamped edge; chamber on the convex side", fontsize=9)
    ax.set_aspect("equal")
    ax.set(title="meridian section (mid-surface radius R)", xlabel="r [mm]", ylabel="z [mm]")
    # below the section, clear of its dimension texts
    ax.legend(fontsize=9, loc="upper center", bbox_to_anchor=(0.5, -0.14))
    # top view
    th = np.linspace(0, 2 * np.pi, 400)
    ax2.plot(a * np.cos(th), a * np.sin(th), "k")
    if g.has_ribs:
        r1 = R * math.sin(g.angle - g.rib_angle)
        for k in range(g.ribs):
            c = 2 * np.pi * k / g.ribs
            tt = np.linspace(c - g.rib_width / 2, c + g.rib_width / 2, 30)
            xs = np.concatenate([r1 * np.cos(tt), a * np.cos(tt[::-1])])
            ys = np.concatenate([r1 * np.sin(tt), a * np.sin(tt[::-1])])
            ax2.fill(xs, ys, color="tab:green", alpha=0.6)
    if g.has_ring:
        r_in = R * math.sin(g.ring_start)
        r_out = R * math.sin(g.ring_start + g.ring_angle)
        ax2.fill(np.concatenate([r_in * np.cos(th), r_out * np.cos(th[::-1])]),
                 np.concatenate([r_in * np.sin(th), r_out * np.sin(th[::-1])]),
                 color="tab:red", alpha=0.8)
    ax2.set_aspect("equal")
    ax2.set(title=f"top view (rib area fraction {g.rib_fraction:.3g})", xlabel="x [mm]",
            ylabel="y [mm]")
    fig.tight_layout()
    fig.savefig(filename, dpi=120)
    plt.close(fig)


def plot_path(path: CapPath, filename):
    """P against dV along the path (peaks, volume folds marked) and a few deformed meridians."""
    plt = _pyplot()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.4))
    ax.plot(path.dv * 1e6, path.p * 1e-3, "-", lw=1.4, label="equilibrium path")
    idx = path.inflation_indices()
    ax.plot(path.dv[idx] * 1e6, path.p[idx] * 1e-3, ":", color="k", lw=1,
            label="volume-controlled inflation")
    for pts, marker, label in ((path.peaks, "^", "pressure maxima"),
                               (path.volume_folds, "s", "volume folds")):
        if pts:
            ax.plot([v * 1e6 for v, _ in pts], [p * 1e-3 for _, p in pts], marker, ms=6,
                    label=label)
    ax.axhline(0, color="0.6", lw=0.8)
    ax.set(xlabel="dV [mL]", ylabel="P [kPa]", title="cap P-V path")
    ax.legend(fontsize=9)
    for k in np.linspace(0, path.dv.size - 1, 7).astype(int):
        ax2.plot(path.r[k] * 1e3, path.z[k] * 1e3, lw=1,
                 label=f"dV = {path.dv[k] * 1e6:.3g} mL")
    ax2.set_aspect("equal")
    ax2.set(xlabel="r [mm]", ylabel="z [mm]", title="meridian (mid-surface)")
    ax2.legend(fontsize=8.5)
    fig.tight_layout()
    fig.savefig(filename, dpi=120)
    plt.close(fig)


def plot_apex_load(path: ApexPath, filename=None, *, shapes=7, reference_stiffness=None):
    """The force law of a cap under an apex load (a :class:`metacap_sim.laws.cap_load.ApexPath`):
    F against delta along the path (force maxima and minima, deflection folds marked; the
    initial slope and, if given, a ``reference_stiffness`` [N/m] such as Reissner's
    k = 4 E t^2 / (R sqrt(3 (1 - nu^2))) as lines), and ``shapes`` deformed meridians: the
    inverted dimple spreading from the apex. Written to ``filename``, or returned as the
    matplotlib figure when it is None (for a notebook)."""
    plt = _pyplot()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.4))
    d_mm, f = path.delta * 1e3, path.force
    ax.plot(d_mm, f, "-", lw=1.4, label="equilibrium path")
    d_lin = np.array([0.0, min(0.25 * d_mm.max(), 0.6e3 * f.max() / path.initial_stiffness)])
    ax.plot(d_lin, path.initial_stiffness * d_lin * 1e-3, ":", color="k", lw=1,
            label=f"initial stiffness {path.initial_stiffness:.4g} N/m")
    if reference_stiffness is not None:
        ax.plot(d_lin, reference_stiffness * d_lin * 1e-3, "--", color="0.4", lw=1,
                label=f"reference {reference_stiffness:.4g} N/m")
    for pts, marker, label in ((path.peaks, "^", "force maxima"),
                               (path.valleys, "v", "force minima"),
                               (path.deflection_folds, "s", "deflection folds")):
        if pts:
            ax.plot([d * 1e3 for d, _ in pts], [p for _, p in pts], marker, ms=6, label=label)
    ax.axhline(0, color="0.6", lw=0.8)
    ax.set(xlabel="apex deflection delta [mm]", ylabel="apex force F [N]",
           title="cap under an apex load", ylim=(min(0.0, f.min()) * 1.1, f.max() * 1.1))
    ax.legend(fontsize=9)
    if path.r.size:
        for k in np.linspace(0, path.delta.size - 1, shapes).astype(int):
            ax2.plot(path.r[k] * 1e3, path.z[k] * 1e3, lw=1,
                     label=f"delta = {path.delta[k] * 1e3:.3g} mm")
        ax2.set_aspect("equal")
        ax2.legend(fontsize=8.5)
    ax2.set(xlabel="r [mm]", ylabel="z [mm]", title="meridian (mid-surface)")
    fig.tight_layout()
    if filename is None:
        return fig
    fig.savefig(filename, dpi=120)
    plt.close(fig)
    return None
