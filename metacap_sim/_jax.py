"""The one place where JAX is imported.

JAX, diffrax and CoolProp are heavy to import, so metacap-sim loads them only on the paths that
need them. Every module that needs JAX calls :func:`jax_numpy` (or :func:`jax_module`), which
switches on float64 once, before any array is made, and turns on JAX's persistent compilation
cache in ``$METACAP_SIM_CACHE_DIR`` (default ``~/.cache/metacap-sim/jax``; set the variable to
``off`` to disable it).
"""

import os
from pathlib import Path

_configured = False


def cache_dir():
    """The folder of metacap-sim's caches ($METACAP_SIM_CACHE_DIR, default
    ``~/.cache/metacap-sim/jax``), created if needed; None when it is ``off`` or cannot be
    created (a read-only home: run without caches rather than fail)."""
    cache = os.environ.get("METACAP_SIM_CACHE_DIR", "")
    if cache.lower() == "off":
        return None
    path = Path(cache) if cache else Path.home() / ".cache" / "metacap-sim" / "jax"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return path


def jax_module():
    """Return the ``jax`` module, configured for float64 and the compilation cache."""
    global _configured
    import jax

    if not _configured:
        jax.config.update("jax_enable_x64", True)
        path = cache_dir()
        if path is not None:
            jax.config.update("jax_compilation_cache_dir", str(path))
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
        _configured = True
    return jax


def jax_numpy():
    """Return ``jax.numpy`` with float64 enabled."""
    jax_module()
    import jax.numpy as jnp

    return jnp


def is_jax_array(x) -> bool:
    """True for JAX arrays and tracers, without importing JAX when it is not loaded."""
    return type(x).__module__.startswith("jax")


def is_tracer(x) -> bool:
    """True for a traced JAX value (inside ``jit``, ``vmap``, ``grad``), whose numbers are not
    known yet; False for concrete arrays, which can be checked like NumPy ones."""
    import jax

    return isinstance(x, jax.core.Tracer)


_compile_notice = None


def set_compile_notice(notice):
    """Let ``notice(what)``, a context manager factory (the CLI's progress bar), run around
    every first call of a compiled program in this process, or None for silence (the
    default: a library prints nothing)."""
    global _compile_notice
    _compile_notice = notice


def compiling(what):
    """The context of a first call of the program ``what`` (trace or load, and compile)."""
    from contextlib import nullcontext

    return nullcontext() if _compile_notice is None else _compile_notice(what)
