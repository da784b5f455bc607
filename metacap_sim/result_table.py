"""The table of every result type (one chamber, network, quadrature), from its ``columns()``
(header ``name_unit``, SI): a CSV file (one ``# comment`` line, the header, the rows) or a
labelled xarray Dataset; and :class:`SimulationResult`, the one-chamber result of the
quadrature level (the ODE levels return a NetworkResult, which presents the same series,
columns, CSV, JSON ``final`` and ``to_xarray()``)."""

import csv
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np


def write_csv(path, comment, cols):
    """Write (header, array) columns as CSV after one ``# comment`` line, 12 digits."""
    with open(path, "w", newline="") as handle:
        handle.write(f"# {comment}\n")
        writer = csv.writer(handle)
        writer.writerow([h for h, _ in cols])
        for row in zip(*(c for _, c in cols)):
            writer.writerow([f"{v:.12g}" for v in row])


def to_xarray(cols, attrs):
    """An ``xarray.Dataset`` of the (header, array) columns along the dimension ``point``
    (the saved points; a snap's onset and landing share a time), with ``t_s`` as its time
    coordinate; each variable keeps its unit in its name, as in the CSV; ``attrs``: the
    dataset's attributes (scene, model, solver, t1)."""
    import xarray as xr

    (_, t), rest = cols[0], cols[1:]
    return xr.Dataset({head: ("point", values) for head, values in rest},
                      coords={"t_s": ("point", t)}, attrs=attrs)


class TableResult:
    """The CSV file and the xarray Dataset of a result whose ``columns()`` gives its
    (header, array) pairs and whose ``scene``, ``model``, ``solver`` and ``t1`` name the run."""

    def to_csv(self, path):
        """Write the time series as CSV; each header names its unit (SI)."""
        write_csv(path, f"scene: {self.scene}; model: {self.model}; solver: {self.solver}",
                  self.columns())

    def to_xarray(self):
        """The time series as an ``xarray.Dataset`` (the CSV's columns, SI)."""
        return to_xarray(self.columns(), {"scene": self.scene, "model": self.model,
                                          "solver": self.solver, "t1_s": self.t1})


class LazyMapping(Mapping):
    """A read-only mapping built on first use by ``build()`` (a dict): a sweep's results
    carry their events and final state, and build their series (and the rarely read parts
    of ``folds``) only if they are read."""

    def __init__(self, build):
        self._build, self._table = build, None

    def _series(self):
        if self._table is None:
            self._table = self._build()
        return self._table

    def __getitem__(self, key):
        return self._series()[key]

    def __iter__(self):
        return iter(self._series())

    def __len__(self):
        return len(self._series())


@dataclass
class SimulationResult(TableResult):
    """Time series (SI), events and solver statistics of one run."""

    scene: str
    model: str
    solver: str
    t1: float
    series: dict
    events: list
    stats: dict
    folds: dict = field(default_factory=dict)
    device_names: tuple = ()
    at_t1: dict | None = None  # the series' keys at t1 (one row), when t1 is not output

    COLUMNS = (("t", "t_s"), ("p_gauge", "p_gauge_pa"), ("cap_dv", "cap_dv_m3"),
               ("cap_rate", "cap_rate_m3_s"), ("actuator_dv", "actuator_dv_m3"),
               ("gas_mass", "gas_mass_kg"), ("temperature", "temperature_k"))

    def columns(self):
        """(header, array) pairs: the fixed columns, then one flow and one delivered-mass
        column per device."""
        cols = [(head, self.series[key]) for key, head in self.COLUMNS]
        for k, name in enumerate(self.device_names):
            cols.append((f"q_{name}_kg_s", self.series["flows"][:, k]))
        for k, name in enumerate(self.device_names):
            cols.append((f"delivered_{name}_kg", self.series["delivered"][:, k]))
        return cols

    def final(self):
        """The state at t1 (SI), whether or not t1 is one of the output times: the one-chamber
        keys, and the same as a network's (node ``chamber``, elements ``cap`` and
        ``actuator``; the chamber's gas counted as air)."""
        s = self.series if self.at_t1 is None else self.at_t1
        out = {"t_s": float(s["t"][-1]), "p_gauge_pa": float(s["p_gauge"][-1]),
               "cap_dv_m3": float(s["cap_dv"][-1]),
               "actuator_dv_m3": float(s["actuator_dv"][-1]),
               "gas_mass_kg": float(s["gas_mass"][-1]),
               "temperature_k": float(s["temperature"][-1])}
        out["nodes"] = {"chamber": {"p_gauge_pa": out["p_gauge_pa"],
                                    "temperature_k": out["temperature_k"],
                                    "mass_kg": {"air": out["gas_mass_kg"], "co2": 0.0}}}
        out["elements"] = {"cap": {"dv_m3": out["cap_dv_m3"]}}
        if np.any(s["actuator_dv"]):
            out["elements"]["actuator"] = {"dv_m3": out["actuator_dv_m3"]}
        return out

    def to_dict(self):
        """The JSON contract of ``metacap-sim simulate --json`` (SI)."""
        events = [{"element": e.get("vent", "cap"), "node": "chamber", **e}
                  for e in self.events]
        return {"scene": self.scene, "model": self.model, "solver": self.solver,
                "t1_s": self.t1, "stats": self.stats, "events": events,
                "final": self.final()}

    @property
    def snap_times(self):
        return [e["t_s"] for e in self.events]
