"""Figures of force-deflection laws (they take laws; they compute nothing)."""

from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib.pyplot as plt  # the backend is the user's (or matplotlib's) choice

    return plt


def plot_force_laws(laws, path):
    """F against delta [mm, N] with peaks, valleys and everted states marked, and the strain
    energy E(delta) [mJ], of each :class:`~metacap_sim.laws.force_law.ForceLaw`."""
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
