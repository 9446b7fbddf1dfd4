"""LiPo battery pack: OCV(SoC) and R(SoC) maps, Rint and Thevenin models (sec. 3.6, 4.3).

The pack is ``cells_series`` x ``cells_parallel`` identical cells. Cell data are
stored per cell; pack figures scale as ``S * v_cell``, ``S / P * r_cell`` and
``P * q_cell``. The state of charge (eq. 3.90, 4.5) is ``1`` at 4.15 V per cell at
rest and ``0`` at 3.5 V per cell at rest, the window in which the thesis measured
the usable charge (9800 mAh for the Tattu 6S 10000 mAh pack). Current is positive
when discharging. Every function works on floats, numpy arrays and CasADi symbols.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from hybriddesign.models import ops
from hybriddesign.models.params import Params, quantity


@dataclass(frozen=True)
class BatteryParams(Params):
    """A LiPo pack with per-cell OCV and equivalent-resistance maps over SoC.

    ``resistance_points`` is the thesis' equivalent resistance ``R_ekv = R_b + R_c``
    (eq. 4.6-4.7, from continuous discharge): series plus polarisation resistance
    in steady discharge. The Thevenin model splits it into a polarisation branch
    ``R_1 || C_1`` and the remaining series part ``R_ekv - R_1``, so both models
    agree in steady discharge.
    """

    kind: ClassVar[str] = "battery"
    cells_series: int = quantity("count", ge=1, integer=True, doc="cells in series S")
    cells_parallel: int = quantity("count", ge=1, integer=True, doc="cells in parallel P")
    capacity: float = quantity("mah", gt=0, doc="usable charge per cell between SoC 0 and 1")
    rated_capacity: float = quantity("mah", gt=0, doc="label capacity per cell, basis of the C-rating")
    c_rating: float = quantity("1", gt=0, doc="max continuous discharge current in multiples of 1 C")
    soc_points: tuple = quantity("1", ge=0, le=1, monotone="increasing", doc="SoC grid of the maps")
    ocv_points: tuple = quantity("v", gt=0, monotone="increasing", doc="cell open-circuit voltage at rest")
    resistance_points: tuple = quantity("mohm", gt=0, doc="cell equivalent resistance R_ekv")
    polarisation_resistance: float = quantity("mohm", gt=0, doc="cell Thevenin R_1")
    polarisation_capacitance: float = quantity("f", gt=0, doc="cell Thevenin C_1")
    cutoff_voltage: float = quantity("v", gt=0, doc="lowest allowed cell terminal voltage")
    mass: float = quantity("kg", gt=0, doc="pack mass")

    def _check(self) -> None:
        n = len(self.soc_points)
        for name, edge in (("ocv_points", "ocv_points_v"), ("resistance_points", "resistance_points_mohm")):
            count = len(getattr(self, name))
            if count != n:
                raise ValueError(f"battery.{edge} has {count} values: expected {n}, one per soc_points entry")
        if self.soc_points[0] != 0.0 or self.soc_points[-1] != 1.0:
            raise ValueError(
                f"battery.soc_points = {list(self.soc_points)}: expected to start at 0 and end at 1"
            )
        if self.polarisation_resistance >= min(self.resistance_points):
            raise ValueError(
                f"battery.polarisation_resistance_mohm = {self.polarisation_resistance * 1e3:g}: "
                f"expected < {min(self.resistance_points) * 1e3:g} (the smallest resistance_points_mohm)"
            )

    @property
    def charge(self) -> float:
        """Usable pack charge ``Q = P * capacity``, C (A s)."""
        return self.cells_parallel * self.capacity


def check_soc(soc: float, name: str = "soc") -> float:
    """Return ``soc`` as a float if it lies in [0, 1], else raise ValueError naming it.

    For SoC given as a parameter (an initial state in a config); SoC computed during
    a simulation may leave [0, 1] and the maps extrapolate linearly there.
    """
    value = float(soc)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"battery {name} = {value:g}: expected 0 <= {name} <= 1")
    return value


def ocv(p: BatteryParams, soc: Any) -> Any:
    """Pack open-circuit voltage ``S * v_oc(SoC)``, V (sec. 4.3.2, fig. 4.22a).

    Smooth piecewise-linear interpolation of the cell table (``ops.interp_smooth``),
    linear beyond SoC 0 and 1.
    """
    return p.cells_series * ops.interp_smooth(soc, p.soc_points, p.ocv_points)


def resistance(p: BatteryParams, soc: Any) -> Any:
    """Pack equivalent internal resistance ``S / P * R_ekv(SoC)``, ohm (eq. 4.7, fig. 4.23)."""
    return p.cells_series / p.cells_parallel * ops.interp_smooth(soc, p.soc_points, p.resistance_points)


def soc_rhs(p: BatteryParams, current: Any) -> Any:
    """Charge counting ``dSoC/dt = -i / Q``, 1/s (eq. 3.90, 4.5); ``current`` in A, discharge > 0."""
    return -current / p.charge


def rint_voltage(p: BatteryParams, soc: Any, current: Any) -> Any:
    """Terminal voltage of the Rint model ``v_b = v_oc(SoC) - R_ekv(SoC) i_b``, V (eq. 3.86, 4.4, 4.6)."""
    return ocv(p, soc) - resistance(p, soc) * current


def polarisation(p: BatteryParams) -> tuple[float, float]:
    """Pack Thevenin branch ``(R_1, C_1)``: ohm and F."""
    ratio = p.cells_series / p.cells_parallel
    return ratio * p.polarisation_resistance, p.polarisation_capacitance / ratio


def thevenin_rhs(p: BatteryParams, soc: Any, v1: Any, current: Any) -> Any:
    """Thevenin model states' derivatives ``[dSoC/dt, dv_1/dt]`` (eq. 3.87, 3.90).

    ``dv_1/dt = -v_1 / (R_1 C_1) + i / C_1``; ``v1`` is the pack polarisation voltage,
    V; ``soc`` enters only through the charge counting (the branch is SoC-independent).
    """
    r1, c1 = polarisation(p)
    return ops.vector([soc_rhs(p, current), -v1 / (r1 * c1) + current / c1])


def thevenin_voltage(p: BatteryParams, soc: Any, v1: Any, current: Any) -> Any:
    """Terminal voltage ``v_b = v_oc - v_1 - (R_ekv - R_1) i``, V (eq. 3.88).

    In steady discharge ``v_1 = R_1 i`` and this equals :func:`rint_voltage`.
    """
    r1, _ = polarisation(p)
    return ocv(p, soc) - v1 - (resistance(p, soc) - r1) * current


def max_current(p: BatteryParams) -> float:
    """Max continuous discharge current ``C-rating * P * rated capacity / 1 h``, A."""
    return p.c_rating * p.cells_parallel * p.rated_capacity / 3600.0


def energy(p: BatteryParams) -> float:
    """Energy stored between SoC 0 and 1 at zero current, ``Q * integral v_oc dSoC``, J.

    Exact for the piecewise-linear OCV table (trapezoid rule on its points); the
    smoothing of :func:`ocv` changes it by less than 0.1 %.
    """
    soc, v = np.asarray(p.soc_points), np.asarray(p.ocv_points)
    mean_cell_ocv = float(np.sum(np.diff(soc) * (v[1:] + v[:-1]) / 2.0))
    return p.charge * p.cells_series * mean_cell_ocv


def margins(p: BatteryParams, current: Any, terminal_voltage: Any) -> dict[str, Any]:
    """Operating limits as margins, feasible when each is >= 0.

    ``current``: max continuous discharge current minus ``current``, A (C-rating);
    ``cutoff``: ``terminal_voltage`` minus the pack cut-off voltage, V.
    """
    return {
        "current": max_current(p) - current,
        "cutoff": terminal_voltage - p.cells_series * p.cutoff_voltage,
    }


def current_for_power(p: BatteryParams, soc: Any, power: Any) -> Any:
    """Discharge current, A, delivering ``power`` W at the terminals of the R_int model (eq. 4.5-4.7).

    The root of ``(v_oc - R i) i = P`` nearer zero: ``i = 2 P / (v_oc + sqrt(v_oc^2 - 4 R P))``
    (the form without cancellation; negative ``power`` charges). Real only while
    ``P <= v_oc^2 / (4 R)``, the pack's maximum power.
    """
    v_oc, r = ocv(p, soc), resistance(p, soc)
    return 2.0 * power / (v_oc + ops.sqrt(v_oc * v_oc - 4.0 * r * power))
