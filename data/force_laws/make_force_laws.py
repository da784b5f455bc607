"""Write the shipped force-deflection laws: bistable cubics F(delta) for the passive gripper.

    F(delta) = k0 delta (1 - delta / z_down) (1 - delta / z_e)      [N], delta in [0, 1.5 z_e]

k0 [N/m] is the initial stiffness of the paper's metacap (R = 30 mm, t = 2.25 mm, Fig. 1f/g
geometry) under an apex point load computed by metacap_sim.laws.cap_load (shell level, 60
elements, neo-Hookean mu = 0.36 MPa): 2275.5 N/m, scaled by mu (a neo-Hookean cap's forces
are proportional to mu). z_e = 2 H = 28.07 mm (the mirror image of the cap's rise H =
14.04 mm) and z_down = 0.55 z_e (so the everted state stores a little energy and the
reverse snap needs a push, as the paper's linear actuator gives). The shell model does not
give the metacap's whole bistable path (its continuation stops near 4.7 mm, and it finds the
metacap monostable under pressure; see README.md), so the shape beyond the initial slope is
this cubic, not a computation: a stand-in with the paper's geometry, not material data.

Run: python data/force_laws/make_force_laws.py
"""

from pathlib import Path

import numpy as np

K0_ELITE32 = 2275.5  # [N/m] at mu = 0.36 MPa (metacap_sim.laws.cap_load, see above)
MU = {"elite32": 0.36e6, "flex80": 1.55e6}  # [Pa], the paper's two elastomers
Z_E = 28.07e-3  # [m]
Z_DOWN = 0.55 * Z_E  # [m]
ROWS = 201


def cubic(delta, k0, z_down=Z_DOWN, z_e=Z_E):
    """F(delta) [N] of the bistable cubic (module docstring)."""
    return k0 * delta * (1 - delta / z_down) * (1 - delta / z_e)


def write(name, mu, folder):
    k0 = K0_ELITE32 * mu / MU["elite32"]
    delta = np.linspace(0.0, 1.5 * Z_E, ROWS)
    lines = [
        f"# name: {name}",
        "# source: bistable cubic F = k0 delta (1 - delta/z_down) (1 - delta/z_e) (see "
        "make_force_laws.py); k0 from metacap_sim.laws.cap_load at the paper's geometry",
        f"# shear_modulus: {mu / 1e6:g} MPa",
        f"# k0: {k0:.6g} N/m",
        f"# z_down: {Z_DOWN * 1e3:.6g} mm",
        f"# z_e: {Z_E * 1e3:.6g} mm",
        "delta [mm],F [N]",
    ]
    lines += [f"{d * 1e3:.10g},{f:.10g}" for d, f in zip(delta, cubic(delta, k0))]
    (folder / f"{name}.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    write("passive_gripper_flex80", MU["flex80"], here)
    write("passive_gripper_elite32", MU["elite32"], here)
