"""One entry point for time-domain runs: the lowest model level that answers the scene.

Levels (DESIGN.md section 2), cheapest first:

- ``quasistatic``: one chamber, isothermal, sources and vents that depend on the pressure and
  the cap volume only: time along the branches by quadrature (:mod:`metacap_sim.levels.quasistatic`,
  NumPy only, no JAX).
- ``hybrid``: the gas ODE with the caps quasi-static on their laws and snap events, on the
  network engine (:mod:`metacap_sim.network`; one chamber is a one-node network).
- ``inertial``: the caps' inertance and damping, for snap durations and overshoot.

``model="auto"`` (the default of scene files) takes the first level that can run the scene;
the choice and its reason are in ``result.stats["model_choice"]``.
"""

from __future__ import annotations

from ..errors import InputTypeError, SceneError
from ..network.impact_scene import ImpactScene
from ..inputs import MAX_POINTS, NETWORK_POINTS, as_choice, as_count, as_positive, as_times, show
from ..network.scene import SCENE_MODELS, Scene


def choose_model(scene, model=None, ode_options=False):
    """(model level, reason) for ``scene`` (a Scene or Network) and the requested ``model``
    (None: the scene's own); ``ode_options``: the caller set solver options, so ``auto``
    takes an ODE level."""
    from ..network.description import Network

    if isinstance(scene, ImpactScene):  # a ball on a force law: its own level
        if model not in (None, "auto", "impact"):
            raise SceneError(f"model = '{model}': an impact scene runs the impact level "
                             "(model = 'auto')")
        return "impact", "an impact scene: the impact level (metacap_sim.levels.impact)"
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
        if model == "quasistatic":
            raise SceneError("model = 'quasistatic': a source with a waveform runs on the ODE "
                             "levels (model = 'auto', 'hybrid' or 'inertial')")
        if model == "auto":
            return "hybrid", "a source with a waveform: the hybrid model"
    if model != "auto":
        return model, "requested"
    if ode_options:
        return "hybrid", "solver options given: the hybrid model"
    from ..levels.quasistatic import quasistatic_eligible

    eligible, reason = quasistatic_eligible(scene)
    if eligible:
        return "quasistatic", "one isothermal chamber with pressure-driven flows: quadrature"
    return "hybrid", f"not quasistatic ({reason}): the hybrid model"


def simulate(scene, t1=None, *, model=None, solver=None, rtol=None, atol=None,
             max_steps=None, save_at=None):
    """Simulate ``scene`` (:class:`~metacap_sim.network.scene.Scene` or
    :class:`~metacap_sim.network.description.Network`) from 0 to ``t1`` [s] (None: the scene's) with
    the model level ``model`` (None: the scene's; ``auto`` picks the cheapest that answers it);
    ``save_at``: output times [s] (the event points are always added). The solver options
    (``solver``, ``rtol``, ``atol``, ``max_steps``: see
    :func:`metacap_sim.solve.run.simulate_network`) apply to the ODE levels; given with ``auto``
    they select one. The ODE levels run on the network engine (a one-chamber scene as the
    one-node network of :meth:`Network.from_scene`) and return a NetworkResult, which also
    presents a one-chamber run's ``series``; the quadrature returns a SimulationResult with
    the same table interface. Output times and step budgets beyond :func:`output_limit` are
    refused before any work."""
    from ..network.description import Network
    from .run import simulate_network

    options = {"solver": solver, "rtol": rtol, "atol": atol, "max_steps": max_steps}
    given = [k for k, v in options.items() if v is not None]
    level, reason = choose_model(scene, model, bool(given))
    if level == "impact":
        from ..levels.impact import simulate_impact

        if solver is not None:
            raise SceneError("solver: the impact level runs Tsit5 between its events (it "
                             "takes rtol, atol and max_steps)")
        result = simulate_impact(scene, t1, save_at=save_at, rtol=rtol, atol=atol,
                                 max_steps=max_steps)
        result.stats["model_choice"] = reason
        return result
    t_end = scene.t1 if t1 is None else as_positive(t1, "t1", "s")
    limit = output_limit(scene, level)
    if save_at is not None:
        save_at = as_times(save_at, t_end, limit=limit)
    if level == "quasistatic":
        from ..levels.quasistatic import simulate_quasistatic

        if given:
            raise SceneError(f"{', '.join(given)}: options of the ODE levels; the quasistatic "
                             "level is a quadrature (choose model = 'hybrid' to use them)")
        result = simulate_quasistatic(scene, t1, save_at=save_at)
    else:
        _check_budget(max_steps, level, t_end, limit)
        net = scene if isinstance(scene, Network) else Network.from_scene(scene)
        result = simulate_network(net, t1, model=level, save_at=save_at, limit=limit,
                                  **options)
    result.stats["model_choice"] = reason
    return result


def sweep(scene, t1, parameter, values, *, model=None, **options):
    """Run ``scene`` (:class:`~metacap_sim.network.scene.Scene` or
    :class:`~metacap_sim.network.description.Network`) to ``t1`` [s] (None: the scene's) once per
    value of the number at path ``parameter`` (a key of ``scene.parameters()``, e.g.
    ``"chamber.volume"``); a list of results, one per value, each as :func:`simulate` gives
    it for the scene with that value (validated the same way). ``model`` and ``options``
    (``solver``, ``rtol``, ``atol``, ``max_steps``, ``save_at``) as for :func:`simulate`; the
    level is chosen once, as :func:`simulate` chooses it.

    The level decides how: the quadrature takes all values in one vectorised NumPy pass
    (:func:`metacap_sim.levels.quasistatic.sweep_quasistatic`: events and final state at once, each
    series built when it is read); the ODE levels solve all values in one ``jax.vmap`` on
    the network engine, compiled once per network structure and number of values
    (:func:`metacap_sim.solve.run.sweep_network`)."""
    unknown = sorted(set(options) - {"solver", "rtol", "atol", "max_steps", "save_at"})
    if unknown:
        raise InputTypeError(f"sweep: unknown option(s) {', '.join(unknown)}; valid options: "
                             "model, solver, rtol, atol, max_steps, save_at")
    ode = any(options.get(k) is not None for k in ("solver", "rtol", "atol", "max_steps"))
    level, reason = choose_model(scene, model, ode)
    if level == "quasistatic":
        return _sweep_quadrature(scene, t1, parameter, values, reason, ode, options)
    from ..network.description import Network
    from .run import sweep_network
    from ..network.scene import designs_of

    _, designs = designs_of(scene, parameter, values)
    if not isinstance(scene, Network):
        designs = [Network.from_scene(d) for d in designs]
    t_end = scene.t1 if t1 is None else as_positive(t1, "t1", "s")
    limit = output_limit(scene, level)
    save_at = options.pop("save_at", None)
    if save_at is not None:
        save_at = as_times(save_at, t_end, limit=limit)
    _check_budget(options.get("max_steps"), level, t_end, limit)
    results = sweep_network(designs, t1, model=level, save_at=save_at, limit=limit, **options)
    for result in results:
        result.stats["model_choice"] = reason
    return results


def _sweep_quadrature(scene, t1, parameter, values, reason, ode, options):
    """:func:`sweep` at the quasistatic level: all values in one pass
    (:func:`metacap_sim.levels.quasistatic.sweep_quasistatic`); the ODE solver options are refused
    as :func:`simulate` refuses them."""
    from ..levels.quasistatic import sweep_quasistatic

    if ode:
        simulate(scene, t1, model="quasistatic", **options)  # raises: no solver options
    results = sweep_quasistatic(scene, t1, parameter, values, save_at=options.get("save_at"))
    for result in results:
        result.stats["model_choice"] = reason
    return results


def _check_budget(max_steps, level, t1, limit):
    """Refuse a step budget beyond ``limit`` steps (the solver holds every step it may take):
    ``max_steps``, or without it the inertial level's default for the horizon ``t1``."""
    from .run import default_max_steps

    engine = " on the network engine" if limit == NETWORK_POINTS else ""
    if max_steps is not None:
        if as_count(max_steps, "max_steps") > limit:
            raise SceneError(f"max_steps = {max_steps:g}: more than the limit of {limit:,} "
                             f"steps{engine}")
    elif level == "inertial":
        budget = default_max_steps(level, t1)
        if budget > limit:
            raise SceneError(f"t1 = {t1:g} s: the inertial model's step budget (4096 + 2000 "
                             f"a second) is {budget:,} steps, more than the limit of {limit:,}"
                             f"{engine}; use t1 <= {(limit - 4096) / 2000:.4g} s")


def output_limit(scene, level):
    """The most output times (and steps) a run of ``scene`` at the model ``level`` takes:
    :data:`~metacap_sim.inputs.NETWORK_POINTS` for a network at an ODE level, else (one
    chamber, on the quadrature or as a one-node network) :data:`~metacap_sim.inputs.MAX_POINTS`."""
    from ..network.description import Network

    return NETWORK_POINTS if level != "quasistatic" and isinstance(scene, Network) \
        else MAX_POINTS


def _modulated(scene):
    """True when a source of the one-chamber ``scene`` follows a waveform."""
    return any(getattr(d, "waveform", None) is not None for d in scene.sources.values())
