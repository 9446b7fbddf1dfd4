"""The Design: the parts and choices of one sizing candidate with its derived figures."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from hybriddesign.models.params import from_si

# Derived figures: name -> unit at the edges (a params.UNITS key, or one of _EXTRA_UNITS).
FIGURE_UNITS: dict[str, str] = {
    "take_off_mass": "kg",
    "hover_power": "w",
    "climb_power": "w",
    "cruise_power": "w",
    "peak_power": "w",
    "bus_voltage": "v",
    "endurance": "min",
    "battery_only_endurance": "min",
    "battery_energy": "wh",
    "cost": "usd",
    "priced_parts": "count",
    "generator_speed": "rpm",
}
_EXTRA_UNITS = {"min": 60.0, "usd": 1.0}  # edge units params.UNITS lacks: SI factor (s per min; USD as is)


def edge_value(value: Any, unit: str) -> Any:
    """An SI value in the edge ``unit``: :func:`params.from_si`, or minutes and US dollars."""
    return value / _EXTRA_UNITS[unit] if unit in _EXTRA_UNITS else from_si(value, unit)


def figure_column(name: str) -> str:
    """Edge name of a figure: ``endurance`` -> ``endurance_min``; a count keeps its name."""
    unit = FIGURE_UNITS[name]
    return name if unit == "count" else f"{name}_{unit}"


@dataclass(frozen=True)
class Design:
    """One candidate: chosen parts, counts, fuel and payload, and what they give.

    ``figures`` are SI (kg, W, V, s, J; see :data:`FIGURE_UNITS`), ``slacks`` the
    relative constraint margins in evaluation order (feasible where all >= 0).
    """

    propulsor: str
    rotors: int
    battery: str
    battery_series: int
    battery_parallel: int
    engine: str
    generator: str
    fuel_mass: float
    payload: float
    figures: Mapping[str, float] = field(default_factory=dict)
    slacks: Mapping[str, float] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return all(s >= 0 for s in self.slacks.values())

    @property
    def failing(self) -> str | None:
        """The first violated constraint (constraints run from basic to specific), or ``None``."""
        return next((k for k, s in self.slacks.items() if not s >= 0), None)

    def to_dict(self) -> dict[str, Any]:
        """Plain values with edge units in the keys, for reports and tables."""
        out: dict[str, Any] = {
            "propulsor": self.propulsor, "rotors": self.rotors, "battery": self.battery,
            "battery_series": self.battery_series, "battery_parallel": self.battery_parallel,
            "engine": self.engine, "generator": self.generator,
            "fuel_mass_kg": self.fuel_mass, "payload_kg": self.payload,
        }
        for name, value in self.figures.items():
            out[figure_column(name)] = edge_value(float(value), FIGURE_UNITS[name])
        out["feasible"] = self.feasible
        out["failing"] = self.failing
        out.update({f"slack_{k}": float(v) for k, v in self.slacks.items()})
        return out
