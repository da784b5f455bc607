"""Two caps on one gas node (metacap_sim.levels.shared_gas): the node's pressure against its gas
content as it is filled, with each snap, for three nodes:

- `thin_cap` + `swimmer_cap` on 90 mL: the lower peak (thin_cap, 23.4 kPa) snaps first, at
  23.07 kPa, then swimmer_cap at 29.78 kPa;
- two `swimmer_cap` on 1 mL: equal peaks snap at the peak (30 kPa) though one cap alone on
  1 mL never snaps (V0* = 8.3 mL); one everts, the other goes back; the second one snaps at
  25.99 kPa, past its peak, held by the everted cap's compliance;
- `thin_cap` + `metacap_fig1` on 2 mL: thin_cap crosses its falling branch without a snap
  (g_N > 0 all along), so the higher peak (metacap_fig1) snaps first, at 39.74 kPa.

Isothermal air at 293.15 K; the content is shown as the gas mass m = C/(R T) above the start
(the time at a constant mass flow q is that over q). Each path takes ~0.1 s to compute.

Run:  python benchmarks/shared_gas.py   (results/shared_gas.json and results/shared_gas.png)
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from common import RESULTS, dump

from metacap_sim.laws.library import get_law
from metacap_sim.levels.shared_gas import follow_node
from metacap_sim.units import P_ATM, R_AIR, T_REF

NODES = (("thin_cap", "swimmer_cap", 90e-6), ("swimmer_cap", "swimmer_cap", 1e-6),
         ("thin_cap", "metacap_fig1", 2e-6))
RT = R_AIR * T_REF


def run():
    out = []
    for a, b, v0 in NODES:
        laws = [get_law(a), get_law(b)]
        c_end = (P_ATM + 35e3) * (v0 + 0.9 * sum(law.dv_max for law in laws))
        path = follow_node(laws, v0, c_end)
        out.append({"caps": [a, b], "v0_m3": v0, "path": path,
                    "snaps": [{"cap": [a, b][s.element], "element": s.element,
                               "gas_mass_kg": s.content / RT, "p_before_pa": s.p_before,
                               "p_after_pa": s.p_after, "dv_before_m3": list(s.dv_before),
                               "dv_after_m3": list(s.dv_after)} for s in path.snaps]})
    return out


def figure(results, target):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.6))
    for ax, res in zip(axes, results):
        path = res["path"]
        m = (path.content - path.content[0]) / RT * 1e6  # mg
        ax.plot(m, path.p_gauge / 1e3, lw=1.2)
        for s in path.snaps:
            mm = (s.content - path.content[0]) / RT * 1e6
            ax.plot([mm, mm], [s.p_before / 1e3, s.p_after / 1e3], "r:", lw=1)
            ax.annotate(res["caps"][s.element], (mm, s.p_before / 1e3), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
        ax.set_title(f"{' + '.join(res['caps'])}, V0 = {res['v0_m3'] * 1e6:g} mL", fontsize=8)
        ax.set_xlabel("gas added [mg]")
        ax.set_ylabel("P [kPa gauge]")
    fig.tight_layout()
    fig.savefig(target, dpi=120)


def main():
    results = run()
    dump("shared_gas.json", [{k: v for k, v in r.items() if k != "path"}
                                     for r in results])
    figure(results, RESULTS / "shared_gas.png")
    for r in results:
        print(r["caps"], r["v0_m3"], [(s["cap"], round(s["p_before_pa"]), round(s["p_after_pa"]))
                                      for s in r["snaps"]])


if __name__ == "__main__":
    main()
