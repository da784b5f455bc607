"""The package's import graph (issue 19): no import circle, and no import from a lower layer
to a higher one. Every import counts, at module level or inside a function; an import of a
package counts as one of its ``__init__``.

Each folder of the package is one layer; lowest first (a module may import its own layer and
those below):

- base (the modules at the package root): errors, units, inputs, numerics, JAX set-up, the
  version, the result table, the shipped data;
- laws: what a cap or an actuator is (P-V and force laws, interpolation, features, loaders,
  paths, the shipped library, families, the cap models from geometry);
- physics: gas models, species, the gas content law, flow devices, waveforms;
- network: what a scene is (one-chamber and impact scenes, networks, scene files);
- levels: what holds at an instant or over time (algebraic snap, snap on a path, coupling,
  shared gas, the quadrature, the hybrid and inertial equations, impact);
- solve: running a scene (simulate and sweep, the network run, its events and results);
- apps: valve, swimmer, landscapes, fit, figures (and the package's own ``__init__``);
- cli.
"""

import ast
from pathlib import Path

import metacap_sim

PACKAGE = Path(metacap_sim.__file__).resolve().parent
LAYERS = {
    "base": ["errors", "units", "inputs", "numerics", "_jax", "_version", "result_table",
             "data"],
    "laws": ["laws"],
    "physics": ["physics"],
    "network": ["network"],
    "levels": ["levels"],
    "solve": ["solve"],
    "apps": ["apps", ""],
    "cli": ["cli"],
}


def module_names():
    names = {}
    for path in PACKAGE.rglob("*.py"):
        parts = ("metacap_sim",) + path.relative_to(PACKAGE).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


def imports_of(name, path, names):
    """The package's modules that module ``name`` imports, anywhere in its source."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = package
            for _ in range(max(node.level - 1, 0)):
                base = base.rsplit(".", 1)[0]
            target = (f"{base}.{node.module}" if node.module else base) if node.level \
                else node.module or ""
            # ``from pkg import module`` imports that module; ``from pkg import name``, pkg
            candidates = [f"{target}.{alias.name}" if f"{target}.{alias.name}" in names
                          else target for alias in node.names]
        elif isinstance(node, ast.Import):
            candidates = [alias.name for alias in node.names]
        else:
            continue
        for candidate in candidates:
            while candidate not in names and "." in candidate:
                candidate = candidate.rsplit(".", 1)[0]
            if candidate in names and candidate != name:
                found.add(candidate)
    return found


def import_graph():
    names = module_names()
    return {name: imports_of(name, path, names) for name, path in names.items()}


def layer_of(module):
    """Index of the layer of ``module`` (the longest listed prefix decides)."""
    rel = module.removeprefix("metacap_sim").removeprefix(".")
    best = None
    for i, (_, members) in enumerate(LAYERS.items()):
        for member in members:
            if rel == member or (member and rel.startswith(member + ".")) or member == "" == rel:
                if best is None or len(member) > best[1]:
                    best = (i, len(member))
    assert best is not None, f"module {module} is in no layer of LAYERS"
    return best[0]


def circles(graph):
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_tools_see_circles_and_layers():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]
    assert layer_of("metacap_sim.solve.run") > layer_of("metacap_sim.levels.network_model")
    assert layer_of("metacap_sim.cli.simulate") == len(LAYERS) - 1
    graph = import_graph()  # relative, absolute and in-function imports are all seen
    assert "metacap_sim.physics.content" in graph["metacap_sim.levels.network_model"]
    assert any(m.startswith("metacap_sim.network.") for m in graph["metacap_sim.solve.simulation"])
    assert "metacap_sim.levels.coupling" in graph["metacap_sim.apps.swimmer"]


def test_no_import_circle():
    assert circles(import_graph()) == []


def test_no_import_runs_up_a_layer():
    names = list(LAYERS)
    upward = [f"{a} ({names[layer_of(a)]}) -> {b} ({names[layer_of(b)]})"
              for a, targets in sorted(import_graph().items()) for b in sorted(targets)
              if layer_of(b) > layer_of(a)]
    assert not upward, "imports from a lower layer to a higher one: " + "; ".join(upward)
