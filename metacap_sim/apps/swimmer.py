"""The swimming robot (Jin, Yang et al. 2023, Figs. 4-5): a bending actuator on the chamber gas.

A stroke is the fast spring-back of the fin actuator when the cap snaps: the gas mass is fixed
during the snap, the cap jumps out, the pressure drops and the actuator, of law P_a(y)
(y its volume change [m^3]), releases

    dE_act = E_a(y_I) - E_a(y_II),   E_a(y) = integral_0^y P_a dy'   [J]

between the onset I and the landing II (DESIGN.md s. 1, "Cap coupled to an actuator").

- Tethered swimmer (the shipped ``swimmer`` scene): a pump fills a chamber with the bistable
  ``swimmer_cap`` and the actuator; one stroke per snap. Quasi-static energy:
  :func:`metacap_sim.levels.coupling.couple` with the chamber as gas volume.
- Untethered swimmer: a gas source feeds the oscillating valve (``valve_cap``) whose chamber
  also fills the actuator, so every valve cycle is a stroke; stroke frequency = valve
  frequency, from :mod:`metacap_sim.apps.valve` (the valve's gas content includes y(P)).
"""

from __future__ import annotations

import numpy as np

from ..physics.flow import Orifice
from .valve import Valve


def tethered_stroke_energy(cap, actuator, gas_volumes, onset="stability"):
    """Quasi-static actuator energy per stroke dE_act [J] for each chamber gas volume [m^3]
    (isothermal ideal gas; NaN where nothing snaps), from the coupled snap of
    :func:`metacap_sim.levels.coupling.couple`."""
    from ..levels.coupling import couple_sweep

    return np.array([r.de_actuator if r.snaps else np.nan
                     for r in couple_sweep(cap, actuator, np.atleast_1d(gas_volumes),
                                           onset=onset)])


def stroke_energies(run, actuator):
    """Actuator energy released at each snap of a hybrid run, E_a(y_I) - E_a(y_II) [J]: y_I the
    actuator volume at the snap, y_II at the landing (the next stored point, same gas mass)."""
    t, y = run.series["t"], run.series["actuator_dv"]
    out = []
    for event in run.events:
        if event["kind"] != "snap":
            continue
        i = int(np.flatnonzero(t == event["t_s"])[0])
        out.append(float(actuator.energy(y[i]) - actuator.energy(y[i + 1])))
    return np.array(out)


def untethered_valve(law, actuator, chamber=100e-6, orifice=None, gas="co2"):
    """The untethered swimmer's valve: ``law`` (a monostable valve cap) on ``chamber`` [m^3]
    of ``gas`` with the fin ``actuator`` on the same gas, venting through ``orifice`` (default:
    the 3 mm aperture, cd = 0.7)."""
    orifice = orifice or Orifice.from_aperture(3e-3, 0.7)
    return Valve(law, chamber, orifice, gas=gas, actuator=actuator)


def valve_stroke_energy(valve):
    """Actuator energy of one untethered stroke [J]: the valve's forward snap at fixed gas
    mass takes the pressure from P(x_s) to P(x_f), and the actuator from y(P(x_s)) to
    y(P(x_f)): dE_act = E_a(y_s) - E_a(y_f)."""
    th = valve.thresholds
    if th.reason:
        return np.nan
    y = valve.actuator_dv(np.array([th.p["open_onset"], th.p["open_landing"]]))
    return float(valve.actuator.energy(y[0]) - valve.actuator.energy(y[1]))
