"""The shipped reference laws and scenes, found after a plain ``pip install`` too.

They live in the package data ``metacap_sim/data`` (the repository's ``data/`` folder).
"""

from __future__ import annotations

import difflib
import os
from importlib import resources
from pathlib import Path

from ..errors import InputTypeError, PVLawError
from ..inputs import show

DEFAULT_LAW = "metacap_fig1"


def data_dir() -> Path:
    """Folder of the shipped data (``pv_curves/``, ``scenes/``)."""
    return Path(str(resources.files("metacap_sim.data")))


def shipped_law_names() -> list[str]:
    """Names of the shipped P-V laws, sorted."""
    return sorted(p.stem for p in (data_dir() / "pv_curves").glob("*.csv"))


def get_law(name_or_path=DEFAULT_LAW, **options):
    """A shipped law by name, or a law file by path; unknown names get the closest matches.

    Keyword options go to :func:`metacap_sim.laws.loaders.load_law`.
    """
    from .loaders import load_law

    text = str(name_or_path)
    shipped = data_dir() / "pv_curves" / f"{text}.csv"
    if shipped.is_file():
        return load_law(shipped, **options)
    if Path(text).exists():
        return load_law(text, **options)
    names = shipped_law_names()
    close = difflib.get_close_matches(text, names, n=3, cutoff=0.5)
    hint = f"did you mean {', '.join(repr(c) for c in close)}? " if close else ""
    raise PVLawError(f"unknown law '{text}': not a shipped law nor a file; {hint}"
                     f"shipped laws: {', '.join(names)}")


def as_law(obj, where):
    """A :class:`~metacap_sim.laws.pvlaw.PVLaw`, or the law of that name or path (:func:`get_law`);
    InputTypeError naming ``where`` otherwise."""
    from .pvlaw import PVLaw

    if isinstance(obj, PVLaw):
        return obj
    if isinstance(obj, (str, os.PathLike)):
        return get_law(obj)
    raise InputTypeError(f"{where} = {show(obj)}: expected a PVLaw or the name or path of a "
                         f"law, got {type(obj).__name__}")
