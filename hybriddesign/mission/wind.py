"""Wind: a steady NED wind plus a 1-cosine gust or Dryden turbulence, sampled on a time grid.

- 1-cosine gust (the certification discrete gust): ``v = A/2 (1 - cos(2 pi (t - t0) / T))``
  for ``t0 <= t <= t0 + T`` along ``direction``.
- Dryden turbulence in its first-order (longitudinal) form on each axis: the shaping filter
  ``sigma sqrt(2 L / (pi V)) / (1 + (L / V) s)`` driven by white noise, discretised exactly
  as ``u_(k+1) = a u_k + sigma sqrt(1 - a^2) xi_k`` with ``a = exp(-V h / L)``; seeded, so
  a mission is reproducible. The lateral and vertical Dryden filters are of second order;
  the first-order form keeps their intensity ``sigma`` and scale ``L`` (a simplification).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GUSTS = ("none", "one_minus_cosine", "dryden")


@dataclass(frozen=True)
class Wind:
    """``steady`` NED wind (m/s); ``gust`` one of :data:`GUSTS` with ``amplitude`` (m/s, the 1-cosine
    peak or the Dryden sigma), ``start`` and ``duration`` (s, 1-cosine), ``direction`` (NED unit
    vector of the 1-cosine gust), ``length_scale`` (m) and ``airspeed`` (m/s) of Dryden, ``seed``."""

    steady: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust: str = "none"
    amplitude: float = 0.0
    start: float = 0.0
    duration: float = 1.0
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    length_scale: float = 200.0
    airspeed: float = 10.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.gust not in GUSTS:
            raise ValueError(f"wind.gust = {self.gust!r}: expected one of {', '.join(GUSTS)}")
        if len(self.steady) != 3 or len(self.direction) != 3:
            raise ValueError(f"wind.steady {self.steady} and wind.direction {self.direction}: expected 3 values (N, E, D)")
        for name in ("duration", "length_scale", "airspeed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"wind.{name} = {getattr(self, name)!r}: expected > 0")
        if self.amplitude < 0:
            raise ValueError(f"wind.amplitude = {self.amplitude!r} m/s: expected >= 0")


def sample(wind: Wind, t: np.ndarray) -> np.ndarray:
    """The NED wind at the times ``t`` (s, an even grid for Dryden): shape ``(3, len(t))``."""
    t = np.asarray(t, dtype=float)
    out = np.tile(np.asarray(wind.steady, float)[:, None], (1, t.size))
    if wind.gust == "one_minus_cosine":
        phase = np.clip((t - wind.start) / wind.duration, 0.0, 1.0)
        direction = np.asarray(wind.direction, float) / np.linalg.norm(wind.direction)
        out += direction[:, None] * (0.5 * wind.amplitude * (1.0 - np.cos(2.0 * math.pi * phase)))
    elif wind.gust == "dryden" and t.size > 1:
        h = float(t[1] - t[0])
        a = math.exp(-wind.airspeed * h / wind.length_scale)
        noise = np.random.default_rng(wind.seed).standard_normal((3, t.size))
        gust = np.zeros((3, t.size))
        gust[:, 0] = wind.amplitude * noise[:, 0]
        for k in range(1, t.size):
            gust[:, k] = a * gust[:, k - 1] + wind.amplitude * math.sqrt(1.0 - a * a) * noise[:, k]
        out += gust
    return out
