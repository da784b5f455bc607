"""One entry point for time-domain runs: the lowest model level that answers the scene.

Levels (DESIGN.md section 2), cheapest first:

- ``quasistatic``: one chamber, isothermal, sources and vents that depend on the pressure and
  the cap volume only: time along the branches by quadrature (:mod:`metacap_sim.quasistatic`,
  NumPy only, no JAX).
- ``hybrid``: the gas ODE with the caps quasi-static on their laws and snap events; one
  chamber (:mod:`metacap_sim.dynamics`) or a network (:mod:`metacap_sim.network`).
- ``inertial``: the cap's inertance and damping, for snap durations and overshoot (one
  chamber).

``model="auto"`` (the default of scene files) takes the first level that can run the scene;
the choice and its reason are in ``result.stats["model_choice"]``.
"""

from __future__ import annotations

from .errors import InputTypeError, SceneError
from .inputs import MAX_POINTS, NETWORK_POINTS, as_choice, as_count, as_positive, as_times, show
from .scene import SCENE_MODELS, Scene


def choose_model(scene, model=None, ode_options=False):
    """(model level, reason) for ``scene`` (a Scene or Network) and the requested ``model``
    (None: the scene's own); ``ode_options``: the caller set solver options, so ``auto``
    takes an ODE level."""
    from .network import Network

    if isinstance(scene, Network):
        model = scene.model if model is None else as_choice(model, SCENE_MODELS, "model")
        if model == "quasistatic":
            raise SceneError("model = 'quasistatic': that level runs one chamber; a network "
                             "runs model = 'auto', 'hybrid' or 'inertial'")
        if model != "auto":
            return model, "requested"
        return "hybrid", "a network: the hybrid model with snap events"
    if not isinstance(scene, Scene):
        raise InputTypeError(f"scene = {show(scene)}: expected a Scene or a Network "
                             f"(load_scene(name)), got {type(scene).__name__}")
    model = scene.model if model is None else as_choice(model, SCENE_MODELS, "model")
    if _modulated(scene):
        if model not in ("auto", "hybrid"):
            raise SceneError(f"model = '{model}': a source with a waveform runs in the "
                             "network engine's hybrid model (model = 'auto' or 'hybrid')")
        return "hybrid", "a source with a waveform: the network engine's hybrid model"
    if model != "auto":
        return model, "requested"
    if ode_options:
        return "hybrid", "solver options given: the hybrid model"
    from .quasistatic import quasistatic_eligible

    eligible, reason = quasistatic_eligible(scene)
    if eligible:
        return "quasistatic", "one isothermal chamber with pressure-driven flows: quadrature"
    return "hybrid", f"not quasistatic ({reason}): the hybrid model"


def simulate(scene, t1=None, *, model=None, solver=None, rtol=None, atol=None,
             max_steps=None, max_segments=None, save_at=None):
    """Simulate ``scene`` (:class:`~metacap_sim.scene.Scene` or
    :class:`~metacap_sim.network.Network`) from 0 to ``t1`` [s] (None: the scene's) with the
    model level ``model`` (None: the scene's; ``auto`` picks the cheapest that answers it);
    ``save_at``: output times [s] (the event points are always added). The solver options
    (``solver``, ``rtol``, ``atol``, ``max_steps``, ``max_segments``: see
    :func:`metacap_sim.dynamics.simulate`) apply to the ODE levels; given with ``auto`` they
    select one. Returns a SimulationResult (one chamber) or NetworkResult. Output times and
    step budgets beyond :func:`output_limit` are refused before any work."""
    from .network import Network, simulate_network

    options = {"solver": solver, "rtol": rtol, "atol": atol, "max_steps": max_steps,
               "max_segments": max_segments}
    given = [k for k, v in options.items() if v is not None]
    level, reason = choose_model(scene, model, bool(given))
    t_end = scene.t1 if t1 is None else as_positive(t1, "t1", "s")
    limit = output_limit(scene, level)
    if save_at is not None:
        save_at = as_times(save_at, t_end, limit=limit)
    if level != "quasistatic":
        _check_budget(max_steps, level, t_end, limit)
    if level == "quasistatic":
        from .quasistatic import simulate_quasistatic

        if given:
            raise SceneError(f"{', '.join(given)}: options of the ODE levels; the quasistatic "
                             "level is a quadrature (choose model = 'hybrid' to use them)")
        result = simulate_quasistatic(scene, t1, save_at=save_at)
    elif _on_network(scene, level):
        # the one-chamber hybrid engine takes closed-mass gas laws of air only; the network
        # engine has the energy equation in its hybrid model and a mass for each species
        net = scene if isinstance(scene, Network) else Network.from_scene(scene)
        if max_segments is not None:
            raise SceneError("max_segments: an option of the one-chamber engine; the network "
                             "engine restarts after every event without a budget")
        result = simulate_network(net, t1, model=level, solver=solver, rtol=rtol, atol=atol,
                                  max_steps=max_steps, save_at=save_at)
    else:
        from .dynamics import simulate as simulate_chamber

        options["max_segments"] = 4 if max_segments is None else max_segments
        result = simulate_chamber(scene, t1, model=level, save_at=save_at, **options)
    result.stats["model_choice"] = reason
    return result


def sweep(scene, t1, parameter, values, *, model=None, **options):
    """Run ``scene`` (:class:`~metacap_sim.scene.Scene` or
    :class:`~metacap_sim.network.Network`) to ``t1`` [s] (None: the scene's) once per value of
    the number at path ``parameter`` (a key of ``scene.parameters()``, e.g.
    ``"chamber.volume"``); a list of results, one per value, each as :func:`simulate` gives
    it for the scene with that value (validated the same way). ``model`` and ``options``
    (``solver``, ``rtol``, ``atol``, ``max_steps``, ``max_segments``, ``save_at``) as for
    :func:`simulate`; the level is chosen once, as :func:`simulate` chooses it.

    The level decides how: the quadrature runs each value (NumPy, nothing to compile); the
    one-chamber engine solves all values in one ``jax.vmap`` (:func:`metacap_sim.dynamics.sweep`);
    the network engine solves all values in one ``jax.vmap`` too, compiled once per network
    structure and number of values (:func:`metacap_sim.network.solve.sweep_network`)."""
    from .network import Network
    from .scene import designs_of

    unknown = sorted(set(options) - {"solver", "rtol", "atol", "max_steps", "max_segments",
                                     "save_at"})
    if unknown:
        raise InputTypeError(f"sweep: unknown option(s) {', '.join(unknown)}; valid options: "
                             "model, solver, rtol, atol, max_steps, max_segments, save_at")
    ode = any(options.get(k) is not None for k in ("solver", "rtol", "atol", "max_steps",
                                                    "max_segments"))
    level, reason = choose_model(scene, model, ode)
    if level != "quasistatic" and not _on_network(scene, level):
        from .dynamics import sweep as sweep_chamber

        t_end = scene.t1 if t1 is None else as_positive(t1, "t1", "s")
        _check_budget(options.get("max_steps"), level, t_end, output_limit(scene, level))
        results = sweep_chamber(scene, t1, parameter, values, model=level, **options)
        for result in results:
            result.stats["model_choice"] = reason
        return results
    _, designs = designs_of(scene, parameter, values)
    if level == "quasistatic":
        return [simulate(d, t1, model=level, **options) for d in designs]
    from .network.solve import sweep_network

    if not isinstance(scene, Network):
        designs = [Network.from_scene(d) for d in designs]
    t_end = scene.t1 if t1 is None else as_positive(t1, "t1", "s")
    if options.get("max_segments") is not None:
        raise SceneError("max_segments: an option of the one-chamber engine; the network "
                         "engine restarts after every event without a budget")
    save_at = options.pop("save_at", None)
    if save_at is not None:
        save_at = as_times(save_at, t_end, limit=NETWORK_POINTS)
    _check_budget(options.get("max_steps"), level, t_end, NETWORK_POINTS)
    options.pop("max_segments", None)
    results = sweep_network(designs, t1, model=level, save_at=save_at, **options)
    for result in results:
        result.stats["model_choice"] = reason
    return results


def _check_budget(max_steps, level, t1, limit):
    """Refuse a step budget beyond ``limit`` steps (the solver holds every step it may take):
    ``max_steps``, or without it the inertial level's default for the horizon ``t1``."""
    engine = " on the network engine" if limit == NETWORK_POINTS else ""
    if max_steps is not None:
        if as_count(max_steps, "max_steps") > limit:
            raise SceneError(f"max_steps = {max_steps:g}: more than the limit of {limit:,} "
                             f"steps{engine}")
    elif level == "inertial":
        from .dynamics import default_max_steps

        budget = default_max_steps(level, t1)
        if budget > limit:
            raise SceneError(f"t1 = {t1:g} s: the inertial model's step budget (4096 + 2000 "
                             f"a second) is {budget:,} steps, more than the limit of {limit:,}"
                             f"{engine}; use t1 <= {(limit - 4096) / 2000:.4g} s")


def output_limit(scene, level):
    """The most output times (and steps) a run of ``scene`` at the model ``level`` takes:
    :data:`~metacap_sim.inputs.NETWORK_POINTS` on the network engine, else
    :data:`~metacap_sim.inputs.MAX_POINTS`."""
    return NETWORK_POINTS if level != "quasistatic" and _on_network(scene, level) else MAX_POINTS


def _on_network(scene, level):
    """True when the ODE ``level`` runs ``scene`` on the network engine: a network, or one
    chamber the one-chamber engine cannot run (a waveform, a gas other than air, the energy
    equation: that engine takes closed-mass gas laws of air only)."""
    from .network import Network

    return isinstance(scene, Network) or _modulated(scene) or _foreign_gas(scene) or (
        level == "hybrid" and scene.chamber.gas == "energy")


def _foreign_gas(scene):
    """True when a source of the one-chamber ``scene`` feeds a gas other than air (the
    network engine carries the mass of each species; the one-chamber engine has air only)."""
    return any(getattr(d, "species", "air") != "air" for d in scene.sources.values())


def _modulated(scene):
    """True when a source of the one-chamber ``scene`` follows a waveform."""
    return any(getattr(d, "waveform", None) is not None for d in scene.sources.values())
