"""The chamber node in JAX: gas state, cap and actuator on the gas volume, stable branches.

A chamber of rigid volume V0 [m^3] carries a cap (law P_c(x), x its volume change) and
optionally a bending actuator on the same gas (law P_a(y)). Its gas volume is

    V = V0 + x + y            [m^3]

and its gas obeys one of three models (p absolute [Pa], m gas mass [kg], R [J/(kg K)]):

- ``isothermal``:  p = m R T / V                       (T fixed)
- ``polytropic``:  p = p_r (rho / rho_r)^n,  rho = m/V   (p_r = P0 + P_init the initial
                   pressure, rho_r = p_r/(R T0))
- ``energy``:      p = (gamma - 1) U / V,  T = U/(m c_v),  c_v = R/(gamma - 1), with
                   dU/dt = sum_k h_k q_k - p dV/dt + hA (T_wall - T)   (inertial model only)

The actuator is quasi-static on the gas: P_a(y) = p - P0 for p > P0, y = 0 otherwise.

Quasi-static cap (the hybrid model): the cap sits on its law, p = P0 + P_c(x). For the
isothermal and polytropic gases the gas mass on that path is the content function

    F(x) = rho(p(x)) V(x),   rho(p) = rho_r (p/p_r)^(1/n)   [kg]

(n = 1 for the isothermal gas). Where F' > 0 the cap is stable; F' = 0 is the stability limit
of DESIGN.md (F' is proportional to P_c'(x) V + n p for a bare cap), so the gas mass itself is
the natural state: on a stable branch x = F^-1(m). A snap is a change of branch at fixed mass,
from the top of one branch to the point of the next branch with the same mass, which is the
landing of DESIGN.md (beyond the onset P_gas - P_c > 0 exactly while F < F(onset)).

Supported here: laws with at most one unstable interval [x_a, x_b] (one peak and one valley),
giving the stable branches [0, x_a] and [x_b, dV_max].

All functions take the parameter dict ``prm`` (floats or JAX values) so that designs can be
vmapped; root finding is bisection followed by one Newton step through which derivatives flow
(the implicit-function derivative), so implicit solvers see exact Jacobians.
"""

from __future__ import annotations

from ._jax import jax_module, jax_numpy
from .numerics import jax_root, law_grid


class ChamberPhysics:
    """Static structure of a chamber (laws, gas model) with functions of ``prm``.

    ``prm`` keys used (the scene's parameter paths): ``chamber.volume`` [m^3], ``p0`` [Pa]
    (ambient), ``chamber.pressure`` [Pa] (initial gauge pressure), ``chamber.temperature`` [K]
    (gas temperature at the start), ``chamber.gas_constant`` [J/(kg K)], ``chamber.n`` [-]
    (polytropic index), ``chamber.gamma`` [-].
    """

    def __init__(self, cap_law, gas="isothermal", actuator_law=None):
        self.cap = cap_law
        self.act = actuator_law
        self.gas = gas
        self.grid = law_grid(cap_law, 0.0, cap_law.dv_max, minimum=600)

    # ---------------------------------------------------------------- gas
    def index(self, prm):
        """Polytropic index of the quasi-static content function: 1, n or gamma."""
        return {"isothermal": 1.0, "polytropic": prm["chamber.n"],
                "energy": prm["chamber.gamma"]}[self.gas]

    def p_ref(self, prm):
        """Absolute pressure at the start, P0 + P_init [Pa] (the polytropic reference)."""
        return prm["p0"] + prm["chamber.pressure"]

    def rho_ref(self, prm):
        """Gas density at the start, p_ref/(R T0) [kg/m^3]."""
        return self.p_ref(prm) / (prm["chamber.gas_constant"] * prm["chamber.temperature"])

    def start_volumes(self, prm):
        """Cap and actuator volumes [m^3] in equilibrium with the initial gauge pressure
        P_init (on the cap's rising branch below its first peak)."""
        peaks = self.cap.features().peaks
        top = peaks[0].dv if peaks else self.cap.dv_max
        v0 = prm["chamber.volume"]
        x0 = jax_root(lambda x: self.cap.pressure(x) - prm["chamber.pressure"], 0.0 * v0,
                      top + 0.0 * v0)
        return x0, self.actuator_volume(prm["chamber.pressure"] + 0.0 * x0)

    def pressure(self, prm, m, volume, u=None):
        """Absolute gas pressure [Pa] of mass m [kg] in ``volume`` [m^3] (energy U [J])."""
        if self.gas == "isothermal":
            return m * prm["chamber.gas_constant"] * prm["chamber.temperature"] / volume
        if self.gas == "polytropic":
            return self.p_ref(prm) * (m / (self.rho_ref(prm) * volume)) ** prm["chamber.n"]
        return (prm["chamber.gamma"] - 1.0) * u / volume

    def temperature(self, prm, m, volume, p):
        """Gas temperature T = p V/(m R) [K]."""
        return p * volume / (m * prm["chamber.gas_constant"])

    # ---------------------------------------------------------------- actuator
    def actuator_volume(self, p_gauge):
        """Actuator volume y(P) [m^3] with P_a(y) = P (y = 0 for P <= 0)."""
        jnp = jax_numpy()
        if self.act is None:
            return 0.0 * p_gauge
        y = jax_root(lambda v: self.act.pressure(v) - p_gauge, 0.0, 1.5 * self.act.dv_max)
        return jnp.where(p_gauge > 0, y, 0.0)

    def actuator_volume_at_mass(self, prm, m, x, u=None):
        """Actuator volume y [m^3] where P_a(y) = p(m, V0 + x + y) - P0 (inertial model)."""
        jnp = jax_numpy()
        if self.act is None:
            return 0.0 * x

        def excess(y):  # increasing in y: actuator pressure minus gas gauge pressure
            return self.act.pressure(y) - (self.pressure(prm, m, prm["chamber.volume"] + x + y,
                                                         u)
                                           - prm["p0"])

        y = jax_root(excess, 0.0, 1.5 * self.act.dv_max)
        return jnp.where(excess(0.0 * x) < 0, y, 0.0)

    # ---------------------------------------------------------------- quasi-static cap
    def content(self, prm, x):
        """F(x) = rho(p(x)) V(x): gas mass [kg] with the cap in equilibrium at x [m^3]."""
        p_gauge = self.cap.pressure(x)
        p = prm["p0"] + p_gauge
        n = self.index(prm)
        volume = prm["chamber.volume"] + x + self.actuator_volume(p_gauge)
        return self.rho_ref(prm) * (p / self.p_ref(prm)) ** (1.0 / n) * volume

    def folds(self, prm):
        """Stability limits (x_a, x_b) [m^3] of the first unstable interval, where F' < 0.

        Without one, x_a = x_b = dV_max (a single stable branch). If F' stays negative to the
        end of the table, x_b = dV_max (a snap would leave the table).
        """
        x_a, x_b, _, _ = first_unstable_interval(lambda x: self.content(prm, x), self.grid,
                                                 self.cap.dv_max)
        return x_a, x_b

    def branch_bounds(self, prm, branch, folds):
        """Search interval of stable branch 0 ([0, x_a]) or 1 ([x_b, dV_max]) [m^3], extended
        beyond the table so that a trajectory leaving it is detected rather than clamped."""
        jnp = jax_numpy()
        x_a, x_b = folds[0], folds[1]
        lo = jnp.where(branch == 0, -0.5 * self.cap.dv_max, x_b)
        end = self.cap.dv_max
        hi = jnp.where((branch == 0) & (x_a < end), x_a, 1.5 * end)
        return lo, hi

    def cap_volume(self, prm, m, branch, folds):
        """x = F^-1(m) on the stable branch [m^3] (beyond the table by linear extension).

        Past the branch's fold (m > F(x_a) on branch 0, m < F(x_b) on branch 1, as a step
        or an event iteration probes just beyond it) the root is not bracketed: x is held
        at the fold, with zero derivative, rather than taking the Newton step of
        :func:`~metacap_sim.numerics.jax_root` with F' ~ 0 there (whose derivative, or value
        if F' underflows, is meaningless). ``folds`` = (x_a, x_b, F(x_a), F(x_b), ...)."""
        jnp = jax_numpy()
        lo, hi = self.branch_bounds(prm, branch, folds)
        x = jax_root(lambda x: self.content(prm, x) - m, lo, hi)
        past_top = (branch == 0) & (m >= folds[2])  # F(x_a) = +huge without a fold
        past_bottom = (branch != 0) & (m <= folds[3])  # F(x_b) = -huge without one
        return jnp.where(past_top, folds[0] + 0.0 * x,
                         jnp.where(past_bottom, folds[1] + 0.0 * x, x))

    # ---------------------------------------------------------------- linearisation
    def start_stiffness(self, prm):
        """Stiffness of the cap against the trapped gas at the start state [Pa/m^3]:

            k = P_c'(x0) + 1 / (V/K0 + 1/P_a'(y0)),   V = V0 + x0 + y0,  K0 = n_eff p_ref,

        the gas (bulk modulus K0, n_eff = 1, n or gamma) and the actuator (if any) being
        compliances in parallel behind the cap."""
        x0, y0 = self.start_volumes(prm)
        compliance = (prm["chamber.volume"] + x0 + y0) / (self.index(prm) * self.p_ref(prm))
        if self.act is not None:
            compliance = compliance + 1.0 / self.act.stiffness(y0)
        return self.cap.stiffness(x0) + 1.0 / compliance


def first_unstable_interval(content, grid, end):
    """(x_a, x_b, has_fold, lands) of the content function ``content`` (JAX, scalar in and
    out) on the first interval where it falls, located on ``grid`` [m^3] and refined by
    bisection on its slope: x_a the stability limit (its maximum), x_b the end of the
    unstable interval (its minimum); ``end`` for both without a fold, and x_b = ``end`` with
    ``lands`` False when the content still falls at the end of the table."""
    jax, jnp = jax_module(), jax_numpy()
    grid = jnp.asarray(grid)
    dfdx = jax.grad(content)
    falling = jax.vmap(dfdx)(grid) < 0
    ia = jnp.argmax(falling)
    rising_after = (~falling) & (jnp.arange(grid.size) > ia)
    ib = jnp.argmax(rising_after)
    has_fold = jnp.any(falling)
    lands = jnp.any(rising_after)
    top = jax_root(lambda x: -dfdx(x), grid[jnp.maximum(ia - 1, 0)], grid[ia])
    bottom = jax_root(dfdx, grid[jnp.maximum(ib - 1, 0)], grid[ib])
    return (jnp.where(has_fold, top, end), jnp.where(has_fold & lands, bottom, end), has_fold,
            lands)


def check_law_for_hybrid(law):
    """The hybrid model's branch bookkeeping handles laws with at most one peak."""
    from .errors import SceneError

    peaks = law.features().peaks
    if len(peaks) > 1:
        raise SceneError(f"law '{law.name}' has {len(peaks)} pressure peaks; the hybrid model "
                         "handles at most one unstable interval (use model='inertial')")

