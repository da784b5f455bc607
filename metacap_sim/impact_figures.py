"""Figures of force laws and impact runs (they take results; they compute nothing)."""

from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib.pyplot as plt  # the backend is the user's (or matplotlib's) choice

    return plt


def plot_force_laws(laws, path):
    """F against delta [mm, N] with peaks, valleys and everted states marked, and the strain
    energy E(delta) [mJ], of each :class:`~metacap_sim.force_law.ForceLaw`."""
    plt = _pyplot()
    fig, (ax_f, ax_e) = plt.subplots(1, 2, figsize=(9, 3.6), layout="constrained")
    for law in laws:
        d = np.linspace(0.0, law.delta_max, 600)
        (line,) = ax_f.plot(d * 1e3, law.force(d), label=law.name)
        ax_e.plot(d * 1e3, law.energy(d) * 1e3, color=line.get_color(), label=law.name)
        feats = law.features()
        for pt in feats.peaks + feats.valleys:
            ax_f.plot(pt.x * 1e3, pt.y, "o", color=line.get_color(), ms=4)
        if feats.everted_dv is not None:
            ax_f.plot(feats.everted_dv * 1e3, 0.0, "s", color=line.get_color(), ms=5)
    ax_f.axhline(0.0, color="0.6", lw=0.8)
    ax_f.set(xlabel="apex deflection delta [mm]", ylabel="force F [N]",
             title="force laws (o: extrema, square: everted state)")
    ax_e.set(xlabel="apex deflection delta [mm]", ylabel="strain energy E [mJ]")
    ax_f.legend(fontsize=9)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_impact(result, path):
    """Deflection and impactor position, speeds, contact force and energies of an
    :class:`~metacap_sim.impact.ImpactResult` against time [ms], with its events marked."""
    plt = _pyplot()
    s = result.series
    t = s["t"] * 1e3
    fig, axes = plt.subplots(2, 2, figsize=(9, 5.6), sharex=True, layout="constrained")
    (ax_d, ax_v), (ax_n, ax_e) = axes
    ax_d.plot(t, s["delta"] * 1e3, label="apex deflection")
    ax_d.plot(t, s["impactor_x"] * 1e3, "--", label="impactor")
    ax_d.set(ylabel="position [mm]")
    ax_v.plot(t, s["speed"], label="apex")
    ax_v.plot(t, s["impactor_speed"], "--", label="impactor")
    ax_v.set(ylabel="speed [m/s]")
    ax_n.plot(t, s["contact_force"], label="contact")
    if np.any(s["actuator_force"]):
        ax_n.plot(t, s["actuator_force"], label="actuator")
    ax_n.set(xlabel="time [ms]", ylabel="force [N]")
    for key, label in (("kinetic_energy", "kinetic"), ("strain_energy", "strain"),
                       ("dissipated", "dissipated")):
        ax_e.plot(t, s[key] * 1e3, label=label)
    ax_e.set(xlabel="time [ms]", ylabel="energy [mJ]")
    styles = {"contact": ":", "separation": "-.", "snap": "-", "closed": "--"}
    shown = set()
    for ev in result.events:
        for ax in axes.flat:
            ax.axvline(ev["t_s"] * 1e3, color="0.5", lw=0.8, ls=styles[ev["kind"]],
                       label=None if ev["kind"] in shown or ax is not ax_d else ev["kind"])
        shown.add(ev["kind"])
    for ax in axes.flat:
        ax.legend(fontsize=8)
    fig.suptitle(f"{result.scene}: {result.stats['verdict']}", fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
