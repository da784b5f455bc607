"""A Griffe extension for the API pages: the docstrings' Sphinx roles (:class:`Scene`,
:meth:`~metacap_sim.laws.pvlaw.PVLaw.from_arrays`, :mod:`.model`) become the name in code, linked to
its entry where the site documents it (an optional autorefs cross-reference: no warning where it
does not)."""

import re

import griffe

ROLE = re.compile(r":(?:class|meth|func|attr|mod|data|exc|obj):`(~?)(\.?[A-Za-z_][\w.]*)`")


def _identifier(obj, name):
    """The full path of ``name`` as written in the docstring of ``obj``, when Griffe can tell."""
    if name.startswith("."):
        module = obj.module
        base = module if module.is_init_module else module.parent
        return f"{base.path}{name}"
    package = obj.package
    head, _, rest = name.partition(".")
    try:
        path = package.path if head == package.name else obj.resolve(head)
    except griffe.NameResolutionError:
        return name
    path = f"{path}.{rest}" if rest else path
    while path.startswith(f"{package.path}."):  # follow imports (aliases) to the definition
        try:
            target = package[path.removeprefix(f"{package.path}.")]
        except (KeyError, griffe.AliasResolutionError):
            break
        if not target.is_alias or target.target_path == path:
            break
        path = target.target_path
    return path


class SphinxRoles(griffe.Extension):
    def on_package(self, *, pkg, **kwargs):
        todo = [pkg]
        while todo:
            obj = todo.pop()
            todo.extend(m for m in obj.members.values() if not m.is_alias)
            if obj.docstring:
                obj.docstring.value = ROLE.sub(lambda m: self._ref(obj, m), obj.docstring.value)

    @staticmethod
    def _ref(obj, match):
        tilde, name = match.groups()
        title = name.rpartition(".")[2] if tilde else name.lstrip(".")
        return (f'<autoref identifier="{_identifier(obj, name)}" optional>'
                f"<code>{title}</code></autoref>")
