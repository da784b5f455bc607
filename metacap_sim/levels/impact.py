"""The impact level: a cap on its force-deflection law F(delta), struck at its apex by an
impactor (the paper's passive gripper, Fig. 2), and the energy balance that decides a catch.

Equations (apex deflection delta [m] and its speed u [m/s]; impactor position x [m], with
x = 0 at contact, and speed v [m/s]; impactor mass m, cap effective mass mc [kg], dashpot
c [N s/m], actuator force Fa(t) >= 0 pushing the apex back [N]):

- rigid contact, touching (x = delta, v = u): one body,
      (m + mc) u' = -F(delta) - c u - Fa(t),
  with the contact force N = m (F(delta) + c u + Fa) / (m + mc) (from m v' = -N).
  At t = 0 the impactor meets the resting cap in a perfectly plastic collision:
  u(0) = m v0 / (m + mc), losing m mc v0^2 / (2 (m + mc)).
- apart: m v' = 0 and mc u' = -F(delta) - c u - Fa(t) (a massless cap: c u = -F - Fa; with
  no damping either it jumps to its everted state when it snaps);
- penalty contact (``contact_stiffness`` kc): N = kc max(x - delta, 0), m v' = -N,
  mc u' = N - F(delta) - c u - Fa(t).

Events (``kind``): ``contact`` (t = 0, and when the impactor catches the cap again: x - delta
rises through 0; a rigid contact is then a plastic collision), ``separation`` (N falls to 0:
the contact would pull), ``snap`` (delta passes z_down, the zero of F after its peak: beyond
it the cap goes on into the everted state by itself), ``closed`` (delta reaches the everted
state z_e). All are located by diffrax's root finder and the run restarts from each.

Energy: m v^2/2 + mc u^2/2 + E(delta) + kc max(x - delta, 0)^2/2 + W_c + W_hit = m v0^2/2 + W_a,
with E(delta) = int_0^delta F, W_c = int c u^2 dt (dashpot), W_hit the collisions' losses and
W_a = -int Fa u dt the actuator's work; the run reports the residual (``energy_error_j``).

The catch (:func:`threshold_speed`). With a rigid contact and no damping the pair moves as
one body from t = 0 until z_down (F >= 0 before it, so N >= 0), so the cap snaps iff the
kinetic energy after the collision exceeds the barrier E_b = E(z_down):

    m^2 v0^2 / (2 (m + mc)) > E_b   <=>   v0 > v* = sqrt(2 E_b (m + mc)) / m,

which is m v0^2/2 > E_b for a massless cap. The cap's mass raises v* by sqrt(1 + mc/m) (the
collision's loss), damping raises it further (W_c; no closed form: see
:func:`simulated_threshold_speed`), and a soft contact (kc) lets the impactor bounce back
before it has given all its energy. The time to snap of that undamped case is a quadrature,

    t_snap = int_0^z_down d(delta) / sqrt(u0^2 - 2 E(delta) / (m + mc)),   u0 = m v0/(m + mc),

and a massless undamped cap closes at t_snap (it jumps to z_e); with mass it runs on to z_e
ahead of the impactor (the ``closed`` event).

Outside the table the law continues linearly (the cap rebounding through its rest shape takes
delta < 0 with the stiffness F'(0)); a trajectory beyond the table's far end raises
:class:`SolverError`.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from ..errors import SceneError, SolverError
from ..network.impact_scene import ImpactScene
from ..inputs import MAX_POINTS, as_instance, as_positive, as_times
from ..laws.pvlaw import evaluate_cubic

__all__ = ["ImpactResult", "simulate_impact", "threshold_speed", "simulated_threshold_speed",
           "snap_time_quadrature"]

EVENTS = ("separation", "contact", "snap", "closed")
RTOL, ATOL = 1e-10, 1e-13
MAX_SEGMENTS = 64
_PROGRAMS = {}  # (contact model, waveform, max_steps) -> jitted segment


def threshold_speed(barrier, impactor_mass, cap_mass=0.0):
    """The impact speed above which a rigid, undamped impact snaps the cap [m/s]:
    v* = sqrt(2 E_b (m + mc)) / m (module docstring); vectorised over NumPy arrays of the
    barrier E_b [J], the impactor mass m [kg] and the cap's effective mass mc [kg]. A design
    whose barrier is None or NaN (its force never returns to zero: it cannot snap) gets inf."""
    e_b = np.asarray(np.nan if barrier is None else barrier, dtype=float)
    m = np.asarray(impactor_mass, dtype=float)
    mc = np.asarray(cap_mass, dtype=float)
    if np.any(~(m > 0)) or np.any(~(mc >= 0)):
        raise SceneError("threshold_speed: impactor_mass must be > 0 kg and cap_mass >= 0 kg")
    v = np.sqrt(2.0 * e_b * (m + mc)) / m
    return np.where(np.isnan(e_b), np.inf, v)


def snap_time_quadrature(law, impactor_mass, speed, cap_mass=0.0, n=200):
    """t_snap [s] of a rigid, undamped impact on ``law`` (module docstring): n-point
    Gauss-Legendre quadrature of 1/sqrt(u0^2 - 2E(delta)/(m + mc)) over [0, z_down] (a smooth
    integrand when the impact clears the barrier); None when it does not snap."""
    feats = law.features()
    if feats.law_class != "bistable":
        return None
    z = _z_down(feats)
    m, mc = float(impactor_mass), float(cap_mass)
    u0 = m * float(speed) / (m + mc)
    if u0**2 <= 2 * feats.energy_barrier / (m + mc):
        return None
    x, w = _gauss_legendre(int(n))
    d = 0.5 * z * (x + 1.0)
    rate = np.sqrt(u0**2 - 2.0 * law.energy(d) / (m + mc))
    return float(0.5 * z * np.sum(w / rate))


@functools.lru_cache(maxsize=4)
def _gauss_legendre(n):
    """Nodes and weights of n-point Gauss-Legendre on [-1, 1] (NumPy's costs O(n^3))."""
    return np.polynomial.legendre.leggauss(n)


def _z_down(feats):
    """The first downward zero of F after its first peak [m] (a bistable law's)."""
    peak = feats.peaks[0].x
    return next(z for z in feats.zeros if z > peak)


class ImpactResult:
    """One impact run: ``series`` (NumPy arrays, SI: ``t``, ``delta``, ``speed`` of the
    apex, ``impactor_x``, ``impactor_speed``, ``contact_force``, ``kinetic_energy``,
    ``strain_energy``, ``dissipated`` (dashpot and collisions), ``actuator_work``,
    ``actuator_force``), ``events`` (dicts: ``kind``, ``t_s``, ``delta_m``, ``speed_m_s``,
    ``contact_force_n``), ``stats`` and the scene's name; ``final()`` is the state at t1."""

    model = "impact"
    solver = "Tsit5"
    COLUMNS = (("t", "t_s"), ("delta", "delta_m"), ("speed", "speed_m_s"),
               ("impactor_x", "impactor_x_m"), ("impactor_speed", "impactor_speed_m_s"),
               ("contact_force", "contact_force_n"), ("actuator_force", "actuator_force_n"),
               ("kinetic_energy", "kinetic_energy_j"), ("strain_energy", "strain_energy_j"),
               ("dissipated", "dissipated_j"), ("actuator_work", "actuator_work_j"))

    def __init__(self, scene, series, events, stats, at_t1=None):
        self.scene, self.series, self.events, self.stats = scene, series, events, stats
        self.t1 = float(series["t"][-1]) if at_t1 is None else float(at_t1["t"])
        self._at_t1 = at_t1

    def final(self):
        """The state at t1 (SI)."""
        s = self._at_t1 or {k: v[-1] for k, v in self.series.items()}
        return {head: float(s[key]) for key, head in self.COLUMNS}

    @property
    def snapped(self) -> bool:
        return any(e["kind"] == "snap" for e in self.events)

    def event_time(self, kind):
        """The time of the first event of ``kind`` [s], or None."""
        return next((e["t_s"] for e in self.events if e["kind"] == kind), None)

    def columns(self):
        """(header, array) pairs of the series, SI units in the headers."""
        return [(head, self.series[key]) for key, head in self.COLUMNS]

    def to_csv(self, path):
        """Write the series as CSV (SI units in the header)."""
        from ..result_table import write_csv

        write_csv(path, f"scene: {self.scene}; model: impact; solver: {self.solver}",
                  self.columns())

    def to_dict(self):
        """The JSON contract of ``metacap-sim simulate --json`` (SI)."""
        return {"scene": self.scene, "model": self.model, "solver": self.solver,
                "t1_s": self.t1, "stats": self.stats, "events": self.events,
                "final": self.final()}

    def summary(self):
        """Lines for the command line: the verdict, each event, the final state."""
        st = self.stats
        lines = [f"  {st['verdict']}"]
        for ev in self.events:
            lines.append(f"  {ev['kind']:<10} at t = {ev['t_s'] * 1e3:.5g} ms: delta = "
                         f"{ev['delta_m'] * 1e3:.4g} mm, speed {ev['speed_m_s']:.4g} m/s")
        fin = self.final()
        lines.append(f"  final: delta = {fin['delta_m'] * 1e3:.4g} mm, impactor "
                     f"{fin['impactor_speed_m_s']:.4g} m/s, kinetic energy "
                     f"{fin['kinetic_energy_j'] * 1e3:.4g} mJ")
        return "\n".join(lines)

    def plot(self, path):
        """Draw deflection and impactor position, speeds, contact force and energies against
        time [ms], with the events marked (matplotlib's backend left as it is)."""
        import matplotlib.pyplot as plt

        s = self.series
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
        for ev in self.events:
            for ax in axes.flat:
                ax.axvline(ev["t_s"] * 1e3, color="0.5", lw=0.8, ls=styles[ev["kind"]],
                           label=None if ev["kind"] in shown or ax is not ax_d else ev["kind"])
            shown.add(ev["kind"])
        for ax in axes.flat:
            ax.legend(fontsize=8)
        fig.suptitle(f"{self.scene}: {self.stats['verdict']}", fontsize=10)
        fig.savefig(path, dpi=120)
        plt.close(fig)


def simulate_impact(scene, t1=None, *, save_at=None, rtol=None, atol=None,
                    max_steps=None) -> ImpactResult:
    """Run the impact scene ``scene`` (:class:`~metacap_sim.network.impact_scene.ImpactScene`) from
    0 to ``t1`` [s] (None: the scene's): diffrax Tsit5 segments between the events (module
    docstring), float64, ``rtol``/``atol`` (default 1e-10, 1e-13 m). ``save_at``: output times
    [s] (the event points are added); None: the solver's steps."""
    scene = as_instance(scene, ImpactScene, "scene")
    t_end = scene.t1 if t1 is None else as_positive(t1, "t1", "s")
    rtol = RTOL if rtol is None else as_positive(rtol, "rtol", "")
    atol = ATOL if atol is None else as_positive(atol, "atol", "m")
    max_steps = 4096 if max_steps is None else int(max_steps)
    times = None if save_at is None else as_times(save_at, t_end, limit=MAX_POINTS)
    if scene.actuator is not None and scene.actuator.displacement is not None:
        return _imposed(scene, t_end, times)
    return _Run(scene, t_end, rtol, atol, max_steps, times).result()


class _Run:
    """The segments of one run and their bookkeeping (events, collision losses)."""

    def __init__(self, scene, t1, rtol, atol, max_steps, times, until=()):
        self.scene, self.t1, self.times, self.until = scene, t1, times, until
        cap, hit, act = scene.cap, scene.impactor, scene.actuator
        law = cap.law
        feats = law.features()
        self.feats = feats
        self.z_down = _z_down(feats) if feats.law_class == "bistable" else None
        self.z_ev = feats.everted_dv
        self.m = hit.mass if hit else 0.0
        self.v0 = hit.speed if hit else 0.0
        self.mc, self.c = cap.mass, cap.damping
        self.kc = hit.contact_stiffness if hit else None
        self.rigid = self.kc is None
        self.law = law
        self.prm = {"m": self.m, "mc": self.mc, "c": self.c, "kc": self.kc or 0.0,
                    "rigid": float(self.rigid), "fa": act.force if act else 0.0,
                    "z_down": self.z_down or 0.0, "z_ev": self.z_ev or 0.0,
                    "f_scale": float(np.max(np.abs(law.f))), "l_scale": law.delta_max,
                    **_padded_table(law)}
        self.wave = act.waveform if act else None
        self.segment = _program(self.wave, max_steps)
        self.rtol, self.atol, self.max_steps = rtol, atol, max_steps

    def result(self):
        t0 = time.perf_counter()
        prm = self.segment.device(self.prm)
        delta0 = self.z_ev if self.scene.cap.start == "everted" else 0.0
        m, mc = self.m, self.mc
        w_hit = 0.0
        together = touching = m > 0
        u0 = 0.0
        if m > 0 and self.rigid:  # the plastic collision at t = 0
            u0 = m * self.v0 / (m + mc)
            w_hit = 0.5 * m * self.v0**2 - 0.5 * (m + mc) * u0**2
        together = together and self.rigid
        y = np.array([delta0, u0 if together else self.v0, delta0, u0, 0.0, 0.0])
        can_snap = self.z_down is not None
        active = np.array([touching, False, can_snap and delta0 < self.z_down,
                           self.z_ev is not None and delta0 < self.z_ev])
        t, parts, events, steps, rejected, compile_s = 0.0, [], [], 0, 0, 0.0
        if m > 0:
            events.append(self._event("contact", 0.0, y, together, w_hit))
        for _ in range(MAX_SEGMENTS):
            mode = 0 if together else 1
            out, seconds = self.segment(prm, self.rtol, self.atol, t, self.t1, y, mode,
                                        touching, active)
            compile_s += seconds
            ts, ys, code, gaps, n = (np.asarray(a) for a in out)
            keep = np.isfinite(ts)
            ts, ys = ts[keep], ys[keep]
            if int(code) not in self.segment.ok:
                raise SolverError(f"scene '{self.scene.name}': the impact run stopped at "
                                  f"t = {float(ts[-1]):.6g} s of {self.t1:g} s (diffrax: "
                                  f"{self.segment.message(int(code))}); try a larger max_steps "
                                  "or a looser rtol")
            steps, rejected = steps + int(n[0]), rejected + int(n[1])
            parts.append((ts, ys, together, w_hit))
            t, y = float(ts[-1]), ys[-1].copy()
            if int(code) != self.segment.ok[1] or t >= self.t1:
                break
            due = gaps <= 1e-9  # the events at this time (simultaneous ones too)
            fired = [EVENTS[k] for k in (2, 3, 0, 1) if due[k]] or [EVENTS[int(np.argmin(gaps))]]
            while fired:
                kind = fired.pop(0)
                if kind in ("snap", "closed"):
                    active[EVENTS.index(kind)] = False
                elif kind == "separation":
                    touching = together = False
                    active[0], active[1] = False, m > 0
                    if mc == 0 and self.c == 0:  # a massless, undamped cap: at equilibrium
                        if can_snap and active[2] and y[2] >= self.z_down * (1 - 1e-9):
                            active[2] = False
                            events.append(self._event("snap", t, y, False, w_hit))
                        if can_snap and not active[2] and self.z_ev is not None:
                            released = self.law.energy(y[2]) - self.law.energy(self.z_ev)
                            w_hit += float(released)  # lost in the jump: nothing to carry it
                            y[2] = self.z_ev  # it jumps to the everted state
                        y[3] = 0.0
                else:  # contact again
                    touching, active[0], active[1] = True, True, False
                    if self.rigid:
                        together = True
                        u = (m * y[1] + mc * y[3]) / (m + mc)
                        w_hit += 0.5 * (m * y[1]**2 + mc * y[3]**2) - 0.5 * (m + mc) * u**2
                        y[0], y[1], y[3] = y[2], u, u
                events.append(self._event(kind, t, y, together, w_hit))
                if kind == "separation" and active[3] and y[2] == self.z_ev:
                    active[3] = False
                    events.append(self._event("closed", t, y, together, w_hit))
                if not fired and together and self._pulls(t, y):
                    fired.append("separation")  # e.g. at z_down of an undamped cap
            if any(e["kind"] in self.until for e in events[1:]):
                break
        else:
            raise SolverError(f"scene '{self.scene.name}': more than {MAX_SEGMENTS} contact "
                              "events before t1 (a chattering contact); give the cap some "
                              "damping or a contact_stiffness")
        run_s = time.perf_counter() - t0 - compile_s
        series = self._series(parts)
        if not self.until:
            self._check_range(series)
        stats = self._stats(series, events, (steps, rejected), len(parts), run_s, compile_s)
        if self.times is not None:
            series = _resampled(series, self.times, [e["t_s"] for e in events])
        return ImpactResult(self.scene.name, series, events, stats)

    def _pulls(self, t, y):
        """True when a rigid contact pulls after an event: N < 0 (a collision on the cap's
        falling branch), or N = 0 and falling, dN/dt ~ F'(delta) u < 0 (an undamped cap at
        z_down)."""
        n = self._observe(np.array([t]), y[None, :], True, 0.0)["contact_force"][0]
        eps = 1e-9 * float(np.max(np.abs(self.law.f)))
        law = self.law
        slope = float(evaluate_cubic(np, law.breaks, law.coeffs, law.energy_at_breaks,
                                     np.array(y[2]), (1,))[0])
        return n < -eps or (n <= eps and slope * y[3] < 0)

    def _observe(self, ts, ys, together, w_hit):
        """The series of one segment (NumPy) from its states."""
        x, v, d, u, w_c, w_a = ys.T
        xp = np
        f, e = evaluate_cubic(xp, self.law.breaks, self.law.coeffs, self.law.energy_at_breaks,
                              d, (0, -1))
        fa = self.prm["fa"] * (np.asarray(self._factor(ts)))
        m, mc, c = self.m, self.mc, self.c
        if together:
            speed = u
            n = m * (f + c * u + fa) / (m + mc)
        else:
            speed = u if mc > 0 else (np.where(c > 0, -(f + fa) / (c or 1.0), 0.0))
            n = self.kc * np.maximum(x - d, 0.0) if not self.rigid else np.zeros_like(ts)
        spring = 0.5 * (self.kc or 0.0) * np.maximum(x - d, 0.0)**2
        kinetic = 0.5 * m * v**2 + 0.5 * mc * speed**2
        return {"t": ts, "delta": d, "speed": speed, "impactor_x": x, "impactor_speed": v,
                "contact_force": n, "actuator_force": fa, "kinetic_energy": kinetic + spring,
                "strain_energy": e, "dissipated": w_c + w_hit, "actuator_work": w_a}

    def _factor(self, t):
        return np.ones_like(t) if self.wave is None else self.wave.value(np.asarray(t))

    def _series(self, parts):
        pieces = [self._observe(*p) for p in parts]
        return {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}

    def _event(self, kind, t, y, together, w_hit):
        ob = self._observe(np.array([t]), y[None, :], together, w_hit)
        return {"kind": kind, "t_s": float(t), "delta_m": float(ob["delta"][0]),
                "speed_m_s": float(ob["speed"][0]),
                "impactor_speed_m_s": float(ob["impactor_speed"][0]),
                "contact_force_n": float(ob["contact_force"][0])}

    def _check_range(self, series):
        top = float(np.max(series["delta"]))
        if top > self.law.delta_max * (1 + 1e-9):
            raise SolverError(f"scene '{self.scene.name}': the apex reached delta = "
                              f"{top * 1e3:.4g} mm, beyond force law '{self.law.name}' (to "
                              f"{self.law.delta_max * 1e3:.4g} mm); extend the table or lower "
                              "the impact speed")

    def _stats(self, series, events, steps, segments, run_s, compile_s):
        feats, m = self.feats, self.m
        kinds = [e["kind"] for e in events]
        total = (series["kinetic_energy"] + series["strain_energy"] + series["dissipated"]
                 - series["actuator_work"])
        start = 0.5 * m * self.v0**2 + float(series["strain_energy"][0]) * (
            self.scene.cap.start == "everted")
        stats = {"law_class": feats.law_class, "can_snap": self.z_down is not None,
                 "snapped": "snap" in kinds, "closed": "closed" in kinds,
                 "energy_barrier_j": feats.energy_barrier,
                 "threshold_speed_m_s": None, "steps": steps[0], "rejected_steps": steps[1],
                 "segments": segments,
                 "energy_error_j": float(np.max(np.abs(total - start))),
                 "run_s": run_s, "compile_s": compile_s}
        if self.scene.cap.start == "everted":
            low = float(np.min(series["delta"]))
            verdict = ("started everted; pushed back open past z_down (min delta "
                       f"{low * 1e3:.4g} mm)" if low < self.z_down else
                       f"started everted; stays closed (min delta {low * 1e3:.4g} mm)")
        elif self.z_down is None:
            verdict = (f"cannot snap: force law '{self.law.name}' never returns to zero after "
                       f"its peak (class {feats.law_class}), so no impact closes it")
        else:
            if m > 0:
                stats["threshold_speed_m_s"] = float(threshold_speed(
                    feats.energy_barrier, m, self.mc))
            snap = next((e for e in events if e["kind"] == "snap"), None)
            verdict = (f"snap at t = {snap['t_s'] * 1e3:.5g} ms" if snap else "no snap")
            if m > 0:
                verdict += (f" (rigid undamped threshold {stats['threshold_speed_m_s']:.4g} "
                            f"m/s, impact {self.v0:.4g} m/s)")
        stats["verdict"] = verdict
        return stats


def _resampled(series, times, event_times):
    """The series at the output times and the event times, linear between the solver's
    steps (which rtol makes dense)."""
    t = series["t"]
    want = np.unique(np.concatenate([times, np.asarray(event_times, float)]))
    return {k: (want if k == "t" else np.interp(want, t, v)) for k, v in series.items()}


def _imposed(scene, t1, times):
    """A displacement actuator: the apex follows delta(t) = delta(0) - D w(t), and the push
    it takes is Fa = -(F(delta) + c delta' + mc delta'') [N] (positive toward the undeformed
    state). No ODE: the motion is given; delta' and delta'' by central differences of w on
    the output times (None: 2001 points from 0 to t1). ``stats['max_actuator_force_n']`` is
    the push the actuator must deliver."""
    start = time.perf_counter()
    cap, act = scene.cap, scene.actuator
    law = cap.law
    t = np.linspace(0.0, t1, 2001) if times is None else np.asarray(times, float)
    delta0 = law.features().everted_dv if cap.start == "everted" else 0.0
    d = delta0 - act.displacement * np.asarray(act.factor(t), float) * np.ones_like(t)
    u = np.gradient(d, t)
    f, e = evaluate_cubic(np, law.breaks, law.coeffs, law.energy_at_breaks, d, (0, -1))
    push = -(f + cap.damping * u + cap.mass * np.gradient(u, t))
    work = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * (push[1:] * -u[1:]
                                                               + push[:-1] * -u[:-1]))])
    dashpot = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * cap.damping
                                               * (u[1:]**2 + u[:-1]**2))])
    zero = np.zeros_like(t)
    series = {"t": t, "delta": d, "speed": u, "impactor_x": zero, "impactor_speed": zero,
              "contact_force": zero, "actuator_force": push,
              "kinetic_energy": 0.5 * cap.mass * u**2, "strain_energy": e,
              "dissipated": dashpot, "actuator_work": work}
    top = float(np.max(push))
    stats = {"law_class": law.features().law_class, "max_actuator_force_n": top,
             "run_s": time.perf_counter() - start,
             "verdict": f"imposed motion: the actuator pushes up to {top:.4g} N"}
    return ImpactResult(scene.name, series, [], stats)


def simulated_threshold_speed(scene, lo=None, hi=None, rel=1e-4):
    """The impact speed above which ``scene``'s impactor snaps its cap [m/s], to the relative
    width ``rel``, by bisection on runs of the ODE (for damping and soft contacts, where the
    energy balance has no closed form), from [lo, hi] (default: 0.5 and 1.5 times the rigid
    undamped v*, widened until the upper end snaps); inf when the law cannot snap."""
    import dataclasses

    feats = scene.cap.law.features()
    if feats.law_class != "bistable":
        return float("inf")
    base = float(threshold_speed(feats.energy_barrier, scene.impactor.mass, scene.cap.mass))
    lo = base * 0.5 if lo is None else lo
    hi = base * 1.5 if hi is None else hi

    # each run ends at the snap, or when a rigid contact lets go on the way back (the cap
    # alone then turns back too), or at a t1 long enough for a start just above the threshold
    until = ("snap",) + (("separation",) if scene.impactor.contact_stiffness is None else ())
    t1 = max(scene.t1, 1e3 * _z_down(feats) / base)

    def snaps(v):
        hit = dataclasses.replace(scene.impactor, speed=v)
        return _Run(dataclasses.replace(scene, impactor=hit), t1, RTOL, ATOL, 4096, None,
                    until=until).result().snapped

    while not snaps(hi):
        lo, hi = hi, hi * 1.5
        if hi > 1e3 * base:
            return float("inf")
    while hi - lo > rel * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if snaps(mid) else (mid, hi)
    return 0.5 * (lo + hi)


def _jnp():
    from .._jax import jax_numpy

    return jax_numpy()


def _padded_table(law, size=256):
    """The law's piecewise cubic with at least ``size`` pieces (a power of two), so that every
    table up to that size runs the same compiled program: the extra pieces sit at the last
    break, holding the end value, slope and energy (the same function, extrapolated
    linearly)."""
    n = law.breaks.size - 1
    pieces = max(size, 1 << (n - 1).bit_length())
    end = law.breaks[-1]
    f_end, slope_end, e_end = evaluate_cubic(np, law.breaks, law.coeffs, law.energy_at_breaks,
                                             np.array(end), (0, 1, -1))
    pad = pieces - n
    breaks = np.concatenate([law.breaks, np.full(pad, end)])
    extra = np.tile(np.array([[0.0], [0.0], [float(slope_end)], [float(f_end)]]), (1, pad))
    return {"breaks": breaks, "coeffs": np.concatenate([law.coeffs, extra], axis=1),
            "e_breaks": np.concatenate([law.energy_at_breaks, np.full(pad, float(e_end))])}


def _program(wave, max_steps):
    """The jitted segment for an actuator waveform (None: none, or a constant push): one
    diffeqsolve from t0 to t1 stopped by the first active event."""
    key = (repr(wave), max_steps)
    if key not in _PROGRAMS:
        _PROGRAMS[key] = _Segment(wave, max_steps)
    return _PROGRAMS[key]


class _Segment:
    def __init__(self, wave, max_steps):
        import diffrax as dfx
        import optimistix as optx

        from .._jax import jax_module

        jax, jnp = jax_module(), _jnp()

        def factor(t):
            return 1.0 if wave is None else wave.value(t)

        def forces(t, y, args):
            prm, mode, touching, active = args
            x, v, d, u = y[0], y[1], y[2], y[3]
            f = evaluate_cubic(jnp, prm["breaks"], prm["coeffs"], prm["e_breaks"], d, (0,))[0]
            fa = prm["fa"] * factor(t)
            return x, v, d, u, f, fa

        def field(t, y, args):
            prm, mode, touching, active = args
            x, v, d, u, f, fa = forces(t, y, args)
            m, mc, c = prm["m"], prm["mc"], prm["c"]
            free = mc > 0
            n = prm["kc"] * jnp.maximum(x - d, 0.0) * (prm["rigid"] == 0)  # penalty contact
            a_joint = (-f - c * u - fa) / jnp.where(m + mc > 0, m + mc, 1.0)
            a_cap = jnp.where(free, (n - f - c * u - fa) / jnp.where(free, mc, 1.0), 0.0)
            rate = jnp.where(free, u, jnp.where(c > 0, -(f + fa) / jnp.where(c > 0, c, 1.0),
                                                0.0))
            joint = mode == 0  # rigid and touching: one body
            dx = jnp.where(joint, u, v)
            dv = jnp.where(joint, a_joint, -n / jnp.where(m > 0, m, 1.0))
            dd = jnp.where(joint, u, rate)
            du = jnp.where(joint, a_joint, a_cap)
            return jnp.stack([dx, dv, dd, du, c * dd**2, -fa * dd])

        def distances(t, y, args):
            """How far each event is, scaled to order one: each g_i > 0 before event i and
            0 at it (1 while inactive): the contact force (a rigid contact's N, a penalty
            contact's overlap x - delta), the gap delta - x while apart, z_down - delta and
            z_e - delta."""
            prm, mode, touching, active = args
            x, v, d, u, f, fa = forces(t, y, args)
            rigid = prm["rigid"] > 0
            n = prm["m"] * (f + prm["c"] * u + fa) / jnp.where(rigid, prm["m"] + prm["mc"], 1.0)
            push = jnp.where(rigid, n / prm["f_scale"], (x - d) / prm["l_scale"])
            return jnp.stack([
                jnp.where(active[0] & jnp.where(rigid, mode == 0, touching), push, 1.0),
                jnp.where(active[1], (d - x) / prm["l_scale"], 1.0),
                jnp.where(active[2], (prm["z_down"] - d) / prm["l_scale"], 1.0),
                jnp.where(active[3], (prm["z_ev"] - d) / prm["l_scale"], 1.0)])

        def first(t, y, args, **kwargs):
            return jnp.min(distances(t, y, args))

        term = dfx.ODETerm(field)
        # one scalar condition: the first event to come; bisection between the steps, as the
        # minimum has kinks where the nearest event changes
        event = dfx.Event(first, root_finder=optx.Bisection(rtol=1e-13, atol=1e-15),
                          direction=False)

        def segment(prm, rtol, atol, t0, t1, y0, mode, touching, active):
            args = (prm, mode, touching, active)
            sol = dfx.diffeqsolve(term, dfx.Tsit5(), t0, t1, None, y0, args=args,
                                  saveat=dfx.SaveAt(t0=True, steps=True),
                                  stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
                                  event=event, max_steps=max_steps, throw=False)
            last = jnp.max(jnp.where(jnp.isfinite(sol.ts), jnp.arange(sol.ts.size), 0))
            return (sol.ts, sol.ys, sol.result._value,
                    distances(sol.ts[last], sol.ys[last], args),
                    jnp.stack([sol.stats["num_steps"], sol.stats["num_rejected_steps"]]))

        self._jit = jax.jit(segment)
        self.device = lambda prm: jax.device_put({k: np.asarray(v, float)
                                                  for k, v in prm.items()})
        self._seen = set()
        self.ok = (dfx.RESULTS.successful._value, dfx.RESULTS.event_occurred._value)
        self.message = lambda code: dfx.RESULTS._index_to_message[code].split("\n")[0]

    def __call__(self, prm, rtol, atol, t0, t1, y0, mode, touching, active):
        """(outputs, compile seconds: the first call of a table size, else 0); ``prm``:
        :meth:`device` parameters."""
        args = (prm, np.float64(rtol), np.float64(atol), np.float64(t0), np.float64(t1),
                np.asarray(y0, float), np.int64(mode), np.bool_(touching),
                np.asarray(active, bool))
        shape = prm["breaks"].shape
        start = time.perf_counter()
        out = self._jit(*args)
        if shape in self._seen:
            return out, 0.0
        np.asarray(out[0])
        self._seen.add(shape)
        return out, time.perf_counter() - start
