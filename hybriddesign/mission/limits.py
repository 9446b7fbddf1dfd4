"""Mission constraints (:class:`Limits`) and whether the power unit can fly a mission at all (:func:`power_shortfall`).

Both serve the trajectory optimisation of :mod:`.trajectory`, which re-exports them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybriddesign.mission import flight as fl
from hybriddesign.mission import segments as sg
from hybriddesign.models import battery as bt
from hybriddesign.models.constants import GRAVITY


@dataclass(frozen=True)
class Limits:
    """Constraints: ``max_speed``, ``max_climb`` (vertical speed, m/s), ``max_tilt`` (rad),
    ``thrust_to_weight`` (of the take-off weight), ``generator_power`` (continuous, W),
    ``battery_power`` and ``charge_power`` (W), ``soc`` window, ``soc_final`` (SoC at the end
    at least; None: the initial SoC, charge-sustaining)."""

    max_speed: float = 20.0
    max_climb: float = 3.0
    max_tilt: float = math.radians(30.0)
    thrust_to_weight: float = 2.0
    generator_power: float = 1200.0
    battery_power: float = 2000.0
    charge_power: float = 500.0
    soc: tuple[float, float] = (0.2, 0.95)
    soc_final: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_climb", "max_tilt", "generator_power", "battery_power"):
            if not getattr(self, name) > 0:
                raise ValueError(f"limits.{name} = {getattr(self, name)!r}: expected > 0")
        if not 0 <= self.soc[0] < self.soc[1] <= 1:
            raise ValueError(f"limits.soc = {self.soc!r}: expected (low, high) with 0 <= low < high <= 1")
        if self.soc_final is not None and not self.soc[0] <= self.soc_final <= self.soc[1]:
            raise ValueError(f"limits.soc_final = {self.soc_final!r}: expected inside the SoC window {self.soc}")


def power_shortfall(v: fl.Vehicle, battery: bt.BatteryParams, mission: sg.Mission, limits: Limits = Limits(),
                    soc0: float = 0.8) -> str:
    """Why the power unit cannot fly ``mission``, or ``""``: hover and level flight draw at least the hover power
    of the leg's mass (thrust at least the weight, eq. 2.12; drive power rising with thrust, eq. 3.133-3.135), so
    with the generator below it the battery must deliver the difference over the hover legs and the level legs at
    ``max_speed``; more than the SoC window from ``soc0`` down to the final SoC holds (or a difference above the
    battery's power limit) cannot be flown. The hover power is taken at the leg's take-off mass: the fuel burnt
    lightens it by a few per cent, so a mission at the margin is left to the solver."""
    generator, need, worst, mass = limits.generator_power, 0.0, 0.0, v.airframe.mass
    for segment, start, end, steps in sg.plan(mission, 0.01):
        mass += segment.mass_change
        hover = float(fl.thrust_power(v, mass * GRAVITY))
        worst = max(worst, hover)
        moving = float(np.linalg.norm(end - start))
        if start[2] == end[2] and hover > generator:
            need += (hover - generator) * (moving / limits.max_speed if moving else steps * 0.01)
    floor = max(limits.soc[0], soc0 if limits.soc_final is None else limits.soc_final)
    allowed = max(0.0, soc0 - floor) * bt.energy(battery)
    if worst <= generator or (need <= allowed and worst - generator <= limits.battery_power):
        return ""
    return (f"generator {generator:.0f} W below hover {worst:.0f} W: hover and level flight need about "
            f"{need / 3600:.1f} Wh from the battery (SoC window {soc0:g} -> {floor:g} allows {allowed / 3600:.1f} Wh, "
            f"battery power limit {limits.battery_power:.0f} W)")
