"""Force-deflection laws F(delta) of caps under a point load at the apex.

A force law gives the force F [N] that holds a cap's apex at the deflection delta [m] from its
undeformed state (delta >= 0, toward eversion), as a deflection-controlled FE run, a bench
test or ``metacap-sim cap ... --load apex`` reports it. It is the P-V law's twin: the same
table checks, interpolants, range policies and features
(:class:`~metacap_sim.laws.pvlaw.TabulatedLaw` with the kind :data:`FORCE`), with

    dF/d(delta) [N/m]   and   E(delta) = integral_0^delta F(u) du  [J]  (exact antiderivative).

Features (:mod:`metacap_sim.laws.features`): peaks and valleys of F, zeros, the class
(``bistable`` when F returns to zero after its first peak), the everted state (the first
upward zero after that), the initial stiffness F'(0) [N/m], and the energy barrier

    E_b = E(z_down),   z_down the first downward zero of F after the first peak,

the work an impactor must do on the cap to push it past the point beyond which it snaps into
the everted state by itself (for a P-V law the barrier is the reverse one; see features).

Files: CSV with ``#`` comment and ``# key: value`` metadata lines and a header naming the
units, ``delta [mm],F [N]`` (the file contract of ``cap --load apex``), ``delta_m,F_N``,
``deflection_mm,force_mN`` (lengths m, cm, mm, um; forces N, mN, kN, uN); Abaqus ``.rpt`` XY
reports with the units given (``length_unit=``, ``force_unit=``; CLI ``--length-unit``,
``--force-unit``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputTypeError, PVLawError
from .interpolation import INTERPOLATIONS
from .loaders import check_options, read_law_table
from .path import FoldingPath
from .pvlaw import LawKind, TabulatedLaw

__all__ = ["FORCE", "ForceLaw", "ForcePath", "as_force_law", "get_force_law",
           "load_force_law", "load_force_path", "shipped_force_law_names"]

FORCE = LawKind(
    short="force", x="delta", y="F", x_word="deflection", y_word="force", x_si="m", y_si="N",
    shown=("mm", 1e3), x_span=(1e-9, 10.0, "1e-9 to 10"), y_top=(1e7, "1e7"), zero="force",
    options=("f0_tol", "shift_force", "delta_offset"),
    offset_hint="pass delta_offset='first'", arg="delta",
    x_stems=("delta", "d", "deflection", "displacement", "apex_deflection", "u", "w"),
    y_stems=("f", "force", "load", "apex_force", "reaction"),
    x_units="length", y_units="force",
    header_example="'delta [mm],F [N]', 'delta_m,F_N' or 'deflection_mm,force_mN'",
    unit_options=("--length-unit and --force-unit", "length_unit= and force_unit=",
                  "mm and N"),
    keys=("delta_m", "f_n", "zeros_m", "everted_delta_m", "range_m", "noise_n"),
    barrier="forward", stiffness_key="initial_stiffness_n_per_m",
    path_words=("deflection", "deflection", "deflecting", "deflection-controlled"))

OPTIONS = ("interpolation", "extrapolate", "shift_force", "delta_offset", "f0_tol",
           "smoothing")


class ForceLaw(TabulatedLaw):
    """A validated, interpolated force-deflection law F(delta): ``delta`` [m] and ``f`` [N]
    are its table. Build it with :meth:`from_arrays` (SI arrays) or :func:`load_force_law`."""

    KIND = FORCE

    @classmethod
    def from_arrays(cls, delta, force, *, name="force_law", interpolation="auto",
                    extrapolate="error", metadata=None, source=None, lines=None, f0_tol=None,
                    shift_force=False, delta_offset=None, smoothing=None) -> ForceLaw:
        """Validate a table (delta [m], F [N]) and build its interpolant.

        Checks: at least 4 points, all finite, delta strictly increasing (exact duplicate rows
        dropped with a warning), delta[0] = 0 (``delta_offset`` = a number [m] or ``"first"``
        shifts it), |F(0)| <= ``f0_tol`` (default 1e-4 max|F|; ``shift_force=True`` subtracts
        F(0)); deflections span 1e-9 to 10 m and forces stay below 1e7 N (anything else is a
        unit mistake). ``interpolation``, ``smoothing``, ``extrapolate``, ``source`` and
        ``lines`` as for :meth:`metacap_sim.laws.pvlaw.PVLaw.from_arrays`.
        """
        return cls._build(delta, force, name=name, interpolation=interpolation,
                          extrapolate=extrapolate, metadata=metadata, source=source,
                          lines=lines, p0_tol=f0_tol, shift_pressure=shift_force,
                          dv_offset=delta_offset, smoothing=smoothing)

    @property
    def delta(self) -> np.ndarray:
        """The tabulated deflections [m]."""
        return self.x

    @property
    def f(self) -> np.ndarray:
        """The tabulated forces [N]."""
        return self.y

    @property
    def delta_max(self) -> float:
        """Largest tabulated deflection [m]."""
        return self.x_max

    def force(self, delta):
        """F(delta) [N] of the interpolant at apex deflection ``delta`` [m]."""
        return self._evaluate(delta, (0,))[0]

    def stiffness(self, delta):
        """dF/d(delta) [N/m] at ``delta`` [m]."""
        return self._evaluate(delta, (1,))[0]

    def energy(self, delta):
        """Strain energy E(delta) = integral_0^delta F du [J] (exact for the interpolant)."""
        return self._evaluate(delta, (-1,))[0]


def load_force_law(path, length_unit=None, force_unit=None, *, name=None,
                   **options) -> ForceLaw:
    """Load a force-deflection law from a CSV table (``delta [mm],F [N]``, ...) or an Abaqus
    ``.rpt`` report (``length_unit`` and ``force_unit`` required, e.g. ``"mm"``, ``"N"``).
    Other keyword arguments (``interpolation``, ``extrapolate``, ``shift_force``,
    ``delta_offset``, ``f0_tol``, ``smoothing``) go to :meth:`ForceLaw.from_arrays`; a file's
    ``# interpolation: pchip`` line is its default interpolation. Errors (PVLawError) name the
    file and the line."""
    check_options(options, OPTIONS, "load_force_law")
    metadata, delta, force, lines = read_law_table(path, FORCE, length_unit, force_unit)
    if "interpolation" not in options and metadata.get("interpolation") in INTERPOLATIONS:
        options["interpolation"] = metadata["interpolation"]
    source = str(path)
    law_name = name or metadata.get("name") or Path(source).stem
    try:
        return ForceLaw.from_arrays(delta, force, name=law_name, metadata=metadata,
                                    source=source, lines=lines, **options)
    except PVLawError as err:
        if "strictly increasing" not in str(err):
            raise
        raise PVLawError(f"{err}; if the table is an equilibrium path that folds in "
                         "deflection, load it as a path: load_force_path(...)") from None


class ForcePath(FoldingPath):
    """A force-deflection equilibrium path (delta [m], F [N]) in path order, delta not
    necessarily monotone (a cap that snaps back under a rigid indenter, an arc-length run):
    :class:`~metacap_sim.laws.path.FoldingPath` with a force law's words and units. Its
    ``inflation_law()`` is the deflection-controlled push as a :class:`ForceLaw` (a jump at
    fixed delta at each deflection fold), ``deflation_law()`` the pull back; ``dv`` and ``p``
    hold delta and F. ``f0_tol``/``shift_force`` as for :meth:`ForceLaw.from_arrays`."""

    LAW = ForceLaw

    def __init__(self, delta, force, *, name="path", metadata=None, interpolation="auto",
                 source=None, lines=None, f0_tol=None, shift_force=False):
        super().__init__(delta, force, name=name, metadata=metadata,
                         interpolation=interpolation, source=source, lines=lines,
                         p0_tol=f0_tol, shift_pressure=shift_force)


def load_force_path(path, length_unit=None, force_unit=None, *, name=None,
                    **options) -> ForcePath:
    """Load a force-deflection path (delta need not be monotone) from a CSV table or an
    ``.rpt`` report, as :func:`load_force_law` reads it without the check that delta
    increases; ``options`` (``interpolation``, ``f0_tol``, ``shift_force``) go to
    :class:`ForcePath`."""
    check_options(options, ("interpolation", "f0_tol", "shift_force"), "load_force_path")
    metadata, delta, force, lines = read_law_table(path, FORCE, length_unit, force_unit)
    return ForcePath(delta, force, name=name or metadata.get("name") or Path(str(path)).stem,
                     metadata=metadata, source=str(path), lines=lines, **options)


def shipped_force_law_names() -> list[str]:
    """Names of the shipped force laws (``data/force_laws/``), sorted."""
    from .library import data_dir

    return sorted(p.stem for p in (data_dir() / "force_laws").glob("*.csv"))


def get_force_law(name_or_path, **options) -> ForceLaw:
    """A shipped force law by name (``passive_gripper_flex80``) or a force table by path;
    an unknown name that is no file gets the closest shipped names. Keyword options go to
    :func:`load_force_law`."""
    import difflib

    from .library import data_dir

    text = str(name_or_path)
    shipped = data_dir() / "force_laws" / f"{text}.csv"
    if shipped.is_file():
        return load_force_law(shipped, **options)
    if Path(text).exists() or Path(text).suffix:
        return load_force_law(text, **options)
    names = shipped_force_law_names()
    close = difflib.get_close_matches(text, names, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    raise PVLawError(f"unknown force law '{text}'{hint}: not a shipped force law nor a file; "
                     f"shipped: {', '.join(names)}")


def as_force_law(law, where="force_law") -> ForceLaw:
    """``law`` if it is a :class:`ForceLaw`, else a shipped name or a path loaded as one
    (:func:`get_force_law`); anything else raises InputTypeError naming ``where``."""
    if isinstance(law, ForceLaw):
        return law
    if isinstance(law, str) or hasattr(law, "__fspath__"):
        return get_force_law(law)
    raise InputTypeError(f"{where}: expected a ForceLaw or the path of a force table "
                     f"('delta [mm],F [N]'), got {type(law).__name__}")
