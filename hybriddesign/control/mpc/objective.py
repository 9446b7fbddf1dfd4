"""What the energy manager optimises and the limits it keeps (shared by NMPC, LTV-MPC, DP, rules)."""

from __future__ import annotations

from dataclasses import dataclass

from hybriddesign.models.params import check_quantities, quantity


@dataclass(frozen=True)
class Objective:
    """Fuel, plus the value of the SoC spent, plus effort; limits softened by slacks.

    Stage cost ``fuel h + soc_value (soc_k - soc_k+1) + effort (du)^2``, in kg of fuel;
    limits are soft with weight ``slack_weight`` per unit of violation (kg per V or per
    unit SoC), so a plan always exists.
    """

    soc_value: float = quantity("kg", gt=0, doc="fuel worth one whole unit of SoC (the equivalence factor)")
    effort: float = quantity("kg", 1e-5, ge=0, doc="weight of a squared throttle change per step")
    bus_max: float = quantity("v", 52.0, gt=0, doc="upper edge of the bus-voltage band")
    bus_min: float = quantity("v", 40.0, gt=0, doc="lower edge of the bus-voltage band")
    throttle_min: float = quantity("1", 0.3, ge=0, lt=1, doc="lowest throttle planned (keeps the bridge conducting)")
    soc_min: float = quantity("1", 0.2, ge=0, le=1, doc="lowest SoC allowed (the landing reserve)")
    battery_current_max: float = quantity("a", 250.0, gt=0, doc="battery current limit (C rate x capacity)")
    slack_weight: float = quantity("kg", 1e-3, gt=0, doc="weight of a unit of limit violation")

    def __post_init__(self) -> None:
        check_quantities(self, "Objective")
        if self.bus_min >= self.bus_max:
            raise ValueError(f"Objective: bus_min = {self.bus_min} V, expected below bus_max = {self.bus_max} V")
