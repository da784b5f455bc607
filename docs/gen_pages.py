"""Pages generated at build time (mkdocs-gen-files), so that they cannot drift from the code:
the scene-file reference from the schema in ``metacap_sim.network.scene``, the command-line reference
from the click commands, the studies from ``notebooks/`` and the benchmark charts.

The studies are the executed notebooks: the copies the test run left in ``build/notebooks/``
when they are current, else executed here (``notebooks/executor.py``); the build stops when a
page would lack a figure its notebook drew."""

import importlib.util
import logging
import sys
from pathlib import Path

import click
import mkdocs_gen_files
import nbformat

from metacap_sim.network import scene as scene_module
from metacap_sim.cli import _register, cli
from metacap_sim.network.scene_file import NETWORK_KEYS

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "notebooks"))
from executor import check_figures, execute, kept  # noqa: E402

log = logging.getLogger("mkdocs.gen_pages")
for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
    nb = kept(notebook)
    if nb is None:
        log.info("%s: no current executed copy in build/notebooks/, executing it",
                 notebook.name)
        nb = execute(notebook)
    images = check_figures(nb, notebook.name)
    log.info("%s: %d images", notebook.name, images)
    with mkdocs_gen_files.open(f"studies/{notebook.name}", "w") as out:
        nbformat.write(nb, out)

# MathJax, so that the maths render without reaching any server: the combined TeX component,
# the TeX extensions it loads on demand and its fonts, from the package that ships MathJax 3.
MATHJAX = Path(importlib.util.find_spec("mathjax").submodule_search_locations[0], "static",
               "mathjax")
ES5 = MATHJAX / "es5"
for path in [ES5 / "tex-mml-chtml.js", *(ES5 / "input" / "tex" / "extensions").rglob("*.js"),
             *(ES5 / "output" / "chtml" / "fonts" / "woff-v2").glob("*.woff")]:
    with mkdocs_gen_files.open(f"javascripts/mathjax/{path.relative_to(ES5)}", "wb") as out:
        out.write(path.read_bytes())
with mkdocs_gen_files.open("javascripts/mathjax/LICENSE", "wb") as out:
    out.write((MATHJAX / "LICENSE").read_bytes())

for chart in sorted((ROOT / "benchmarks" / "results").glob("*.png")):
    with mkdocs_gen_files.open(f"images/{chart.name}", "wb") as out:
        out.write(chart.read_bytes())


def _default(kind, unit, default):
    if default is scene_module.REQUIRED:
        return "**required**"
    if default is None:
        return "none"
    if kind in ("text", "number", "raw", "law"):
        return f"`{default}`"
    return f"`{default:g}` (SI)"


with mkdocs_gen_files.open("reference/scene.md", "w") as page:
    page.write("# Scene files\n\nEvery key each component type accepts, generated from the "
               "schema the loader checks files against (`metacap_sim.network.scene.SCHEMA`). A "
               "quantity is written with its unit (`\"90 mL\"`); a bare number is read in the "
               "default unit. Keys marked *network* make the file a network "
               "(`metacap_sim.network`).\n\n")
    page.write("Top-level keys: " + ", ".join(f"`{k}`" for k in scene_module.TOP_KEYS)
               + ". A connection takes " + ", ".join(f"`{k}`" for k in
                                                      scene_module.CONNECTION_KEYS) + ".\n\n")
    for ctype, schema in scene_module.SCHEMA.items():
        page.write(f"## `{ctype}`\n\n| key | meaning | kind | default unit | default |\n"
                   "| --- | --- | --- | --- | --- |\n")
        for key, (kind, unit, default) in schema.items():
            network = " *network*" if key in NETWORK_KEYS.get(ctype, ()) else ""
            meaning = scene_module.MEANINGS[ctype][key].replace("|", "\\|")
            page.write(f"| `{key}`{network} | {meaning} | {kind} | {unit or '-'} | "
                       f"{_default(kind, unit, default)} |\n")
        page.write("\n")

_register()
with mkdocs_gen_files.open("reference/cli.md", "w") as page:
    page.write("# Command line\n\nThe help of every `metacap-sim` command, as the installed "
               "command prints it.\n\n")
    for name in sorted(cli.commands):
        command = cli.commands[name]
        with click.Context(command, info_name=f"metacap-sim {name}") as ctx:
            page.write(f"## `{name}`\n\n```text\n{command.get_help(ctx)}\n```\n\n")
