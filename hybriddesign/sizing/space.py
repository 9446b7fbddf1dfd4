"""The sizing space: the cross product of catalogue parts, counts, fuel masses and payloads.

A :class:`SizingSpace` is a list of axes (propulsor set, rotor count, battery pack,
packs in series, packs in parallel, engine, generator, fuel mass, payload), each
holding one numpy array per physical field (SI units, read from the catalogue's
columns by :data:`PART_COLUMNS`). A candidate is one index per axis; its flat index
runs over the axes in C order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from hybriddesign.models.params import to_si

# Catalogue columns read per part table: field -> (column, unit, required).
PART_COLUMNS: dict[str, dict[str, tuple[str, str, bool]]] = {
    "propulsor": {
        "diameter": ("prop_diameter_in", "in", True),
        "prop_voltage": ("voltage_v", "v", True),
        "thrust_50": ("thrust_50pct_n", "n", True),
        "thrust_75": ("thrust_75pct_n", "n", True),
        "thrust_100": ("thrust_100pct_n", "n", True),
        "power_50": ("input_power_50pct_w", "w", False),
        "power_75": ("input_power_75pct_w", "w", False),
        "power_100": ("input_power_100pct_w", "w", False),
        "prop_mass": ("mass_kg", "kg", True),
        "esc_current": ("max_current_a", "a", True),
        "prop_price": ("price_usd", "", False),
    },
    "battery": {
        "cells": ("cells_series", "count", True),
        "capacity": ("capacity_mah", "mah", True),
        "c_rate": ("c_rating", "1", True),
        "battery_mass": ("mass_kg", "kg", True),
        "battery_price": ("price_usd", "", False),
    },
    "engine": {
        "engine_power": ("max_power_w", "w", True),
        "engine_speed": ("max_power_speed_rpm", "rpm", False),
        "engine_torque": ("max_torque_nm", "nm", False),
        "engine_mass": ("mass_kg", "kg", True),
        "bsfc": ("bsfc_g_per_kwh", "g_per_kwh", True),
        "engine_price": ("price_usd", "", False),
    },
    "generator": {
        "kv": ("kv_rpm_per_v", "rpm_per_v", True),
        "generator_current": ("max_current_a", "a", True),
        "generator_continuous_current": ("continuous_current_a", "a", False),
        "generator_resistance": ("resistance_ohm", "ohm", True),
        "generator_inductance": ("inductance_h", "h", False),
        "generator_pole_pairs": ("pole_pairs", "count", False),
        "generator_power": ("max_power_w", "w", True),
        "generator_mass": ("mass_kg", "kg", True),
        "generator_price": ("price_usd", "", False),
    },
}
PART_AXES = tuple(PART_COLUMNS)  # axes whose entries are catalogue rows
COUNT_AXES = {"rotors": "rotors", "battery_series": "series", "battery_parallel": "parallel"}
VALUE_AXES = {"fuel_mass": "fuel", "payload": "payload"}
AXIS_ORDER = ("propulsor", "rotors", "battery", "battery_series", "battery_parallel",
              "engine", "generator", "fuel_mass", "payload")


@dataclass(frozen=True)
class Axis:
    """One dimension of the cross product: entry labels and their field arrays (SI)."""

    name: str
    labels: tuple[str, ...]
    values: Mapping[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.labels)


def part_fields(role: str, table: pd.DataFrame) -> dict[str, np.ndarray]:
    """The SI field arrays of one part table (catalogue columns of :data:`PART_COLUMNS`).

    A missing optional column becomes NaN (price unknown, power curve missing:
    filled later by momentum theory, continuous current: by a fraction of the max).
    """
    out = {}
    for name, (column, unit, required) in PART_COLUMNS[role].items():
        if column in table:
            out[name] = np.asarray(to_si(table[column].to_numpy(dtype=float), unit), dtype=float)
        elif required:
            raise KeyError(f"{role} table has no column {column!r} (needed for {name}; columns: {', '.join(table)})")
        else:
            out[name] = np.full(len(table), np.nan)
    return out


@dataclass(frozen=True)
class SizingSpace:
    """The cross product of candidate parts and choices, one :class:`Axis` per dimension."""

    axes: tuple[Axis, ...]

    @classmethod
    def from_tables(
        cls,
        tables: Mapping[str, pd.DataFrame],
        rotor_counts: Sequence[int] = (4, 6, 8),
        battery_series: Sequence[int] = (1,),
        battery_parallel: Sequence[int] = (1,),
        fuel_masses: Sequence[float] = (1.0,),
        payloads: Sequence[float] = (1.0,),
    ) -> "SizingSpace":
        """Build from part tables (``propulsor``, ``battery``, ``engine``, ``generator``;
        each with a ``name`` column) and the count and value choices (fuel, payload in kg)."""
        axes = {role: Axis(role, tuple(map(str, tables[role]["name"])), part_fields(role, tables[role]))
                for role in PART_AXES}
        choices = {"rotors": rotor_counts, "battery_series": battery_series, "battery_parallel": battery_parallel,
                   "fuel_mass": fuel_masses, "payload": payloads}
        for name, values in choices.items():
            field = COUNT_AXES.get(name) or VALUE_AXES[name]
            arr = np.asarray(values, dtype=float)
            if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ValueError(f"{name} = {list(values)!r}: expected a non-empty list of numbers >= 0")
            axes[name] = Axis(name, tuple(f"{v:g}" for v in arr), {field: arr})
        return cls(tuple(axes[name] for name in AXIS_ORDER))

    @classmethod
    def from_catalogue(cls, catalogue: Any, **choices: Any) -> "SizingSpace":
        """Build from a :class:`hybriddesign.sizing.catalogue.Catalogue` (its tables)."""
        names = {"propulsor": "propulsors", "battery": "batteries", "engine": "engines", "generator": "generators"}
        return cls.from_tables({role: catalogue.table(table) for role, table in names.items()}, **choices)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.axes)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def axis(self, name: str) -> Axis:
        for a in self.axes:
            if a.name == name:
                return a
        raise KeyError(f"no axis {name!r} (axes: {', '.join(a.name for a in self.axes)})")

    def subset(self, **keep: Sequence[int]) -> "SizingSpace":
        """The space restricted to the given entry indices on some axes."""
        axes = []
        for a in self.axes:
            idx = np.asarray(keep.get(a.name, range(len(a))), dtype=int)
            axes.append(Axis(a.name, tuple(a.labels[i] for i in idx), {k: v[idx] for k, v in a.values.items()}))
        return SizingSpace(tuple(axes))

    def labels(self, flat_index: np.ndarray) -> pd.DataFrame:
        """The choices of candidates given by flat index: part names, counts, fuel and payload (kg)."""
        idx = np.unravel_index(np.asarray(flat_index, dtype=np.int64), self.shape)
        out = {}
        for a, i in zip(self.axes, idx):
            if a.name in PART_AXES:
                out[a.name] = np.asarray(a.labels, dtype=object)[i]
            else:
                (values,) = a.values.values()
                out[a.name] = values[i].astype(int) if a.name in COUNT_AXES else values[i]
        return pd.DataFrame(out)


__all__ = ["PART_COLUMNS", "PART_AXES", "COUNT_AXES", "VALUE_AXES", "AXIS_ORDER", "Axis", "part_fields", "SizingSpace"]
