"""The mission harness: a controller drives the full power-train plant through a tabled mission.

Every energy manager (a host law) or bus loop (a traced law) runs on the same plant (the
full passive ``Plant``, not a controller's model) through :func:`simulate` at 10 ms
backward-Euler steps (compiled between the host laws' samples), and is scored the same
way by :func:`score`: fuel, final SoC, the SoC-corrected fuel, bus-voltage RMS error and
worst dip after a load rise, time outside any limit, and the wall time per control step.

Missions are tabled load profiles (``hybriddesign/data/load_profiles/*.toml``): segments of
``[duration_s, power_w, height_m at the end]`` (power held, height ramped) and optional
payload pulses, each file naming the source of its figures. A flown mission (the 6-DOF
flight's bus power, sampled) becomes a ``Mission`` through :func:`from_samples`.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from hybriddesign.control.laws import Controller
from hybriddesign.powertrain.plant import Plant
from hybriddesign.sim.simulate import SimResult, simulate

PROFILES = Path(__file__).resolve().parent.parent / "data" / "load_profiles"
EDGE = 0.05  # s: rise time of a tabled power step


@dataclass(frozen=True)
class Mission:
    """A tabled mission: breakpoints of load power [W] and height [m] against time [s]; ``start_power`` [W] the
    load the power unit is held at before t = 0 (None: the load at t = 0; a flown take-off's first samples
    are a transient no steady state holds)."""

    name: str
    time: np.ndarray
    power: np.ndarray
    height_time: np.ndarray
    height: np.ndarray
    source: str
    start_power: float | None = None

    @property
    def duration(self) -> float:
        return float(self.time[-1])

    @property
    def held_load(self) -> float:
        """The load [W] of the power unit's steady state at the start."""
        return float(self.load(0.0)) if self.start_power is None else self.start_power

    def load(self, t):
        return np.interp(t, self.time, self.power)

    def altitude(self, t):
        return np.interp(t, self.height_time, self.height)

    def forecast(self, error: float = 0.0) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """Load and height at future times; the load scaled by ``1 + error`` (a forecast error)."""
        return lambda t: ((1.0 + error) * self.load(t), self.altitude(t))

    def shortened(self, duration: float) -> "Mission":
        """The first ``duration`` seconds (short runs in tests)."""
        keep = self.time < duration
        t, p = np.r_[self.time[keep], duration], np.r_[self.power[keep], self.load(duration)]
        return Mission(self.name, t, p, np.r_[0.0, duration], self.altitude(np.r_[0.0, duration]), self.source,
                       self.start_power)

    def rises(self, threshold: float = 100.0) -> np.ndarray:
        """Times [s] at which the load steps up by more than ``threshold`` [W]."""
        up = (np.diff(self.power) > threshold) & (np.diff(self.time) <= EDGE + 1e-9)
        return self.time[:-1][up]


def _worst_dip(t: np.ndarray, v: np.ndarray, rises: np.ndarray, window: float) -> float:
    """Largest fall of ``v`` below its value at a load rise, within ``window`` [s] after it; NaN when the
    mission has no load step to measure against (a flown profile, sampled at 0.1 s, has none)."""
    if len(rises) == 0:
        return float("nan")
    worst = 0.0
    for s in rises:
        inside = (t >= s) & (t <= s + window)
        if inside.any():
            worst = max(worst, float(v[np.searchsorted(t, s)] - v[inside].min()))
    return worst


def load_mission(name: str, directory: Path = PROFILES) -> Mission:
    """The tabled mission ``name`` (a file of ``directory``)."""
    path = directory / f"{name}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in directory.glob("*.toml"))
        raise ValueError(f"mission {name!r}: no such load profile, expected one of {known}")
    data = tomllib.loads(path.read_text())
    return from_segments(name, data["segments"], data.get("pulses"), data.get("source", ""))


def from_segments(name: str, segments: Sequence[Sequence[float]], pulses: Mapping[str, float] | None = None,
                  source: str = "") -> Mission:
    """Breakpoints from ``[duration, power, end height]`` segments and ``pulses`` (start, end, period, width, power)."""
    t, times, powers, heights = 0.0, [0.0], [float(segments[0][1])], [0.0]
    for i, (duration, power, height) in enumerate(segments):
        if not duration > 0 or power < 0:
            raise ValueError(f"mission {name}: segment {i} = {list(segments[i])}, expected duration > 0 s, power >= 0 W")
        times += [t + EDGE, t + duration]
        powers += [float(power), float(power)]
        t += duration
        heights.append(float(height))
    edges = np.r_[0.0, np.cumsum([s[0] for s in segments])]
    time, power = np.array(times), np.array(powers)
    if pulses:
        starts = np.arange(pulses["start_s"], pulses["end_s"], pulses["period_s"])
        for s in starts:
            base = np.interp([s, s + pulses["width_s"] + EDGE], time, power)
            step = [(s, base[0]), (s + EDGE, pulses["power_w"]), (s + pulses["width_s"], pulses["power_w"]),
                    (s + pulses["width_s"] + EDGE, base[1])]
            keep = (time < s) | (time > s + pulses["width_s"] + EDGE)
            time, power = np.r_[time[keep], [p[0] for p in step]], np.r_[power[keep], [p[1] for p in step]]
            order = np.argsort(time, kind="stable")
            time, power = time[order], power[order]
    return Mission(name, time, power, edges, np.array(heights), source)


def from_samples(name: str, time: np.ndarray, power: np.ndarray, height: np.ndarray, source: str = "",
                 start_power: float | None = None) -> Mission:
    """A mission from sampled load power [W] and height [m] at ``time`` [s] (e.g. a flown mission), held from t = 0."""
    time, power, height = (np.asarray(a, dtype=float) for a in (time, power, height))
    if time.ndim != 1 or time.size < 2 or np.any(np.diff(time) <= 0) or not power.shape == time.shape == height.shape:
        raise ValueError(f"mission {name}: time has shape {time.shape}, expected increasing samples matching power "
                         f"{power.shape} and height {height.shape}")
    if np.any(power < 0):
        raise ValueError(f"mission {name}: power down to {power.min():.1f} W, expected >= 0 W")
    if time[0] > 0:
        time, power, height = np.r_[0.0, time], np.r_[power[0], power], np.r_[height[0], height]
    return Mission(name, time, power, time, height, source, start_power)


def fly(plant: Plant, x0: Mapping[str, float], laws: Sequence[Controller], mission: Mission,
        u0: Mapping[str, float], parameters: Mapping[str, float] | None = None, step: float = 1e-2,
        newton_iterations: int = 8, limits: Mapping[str, tuple[float, float]] | None = None) -> SimResult:
    """The full plant under ``laws`` through ``mission`` (backward Euler, unrolled Newton iterations;
    4 left one step of a 20-min mission unconverged); leaving a validity range of ``limits`` ends the run."""
    return simulate(plant, x0, laws, {"load_power": mission.load}, mission.duration, step=step,
                    method="backward_euler", newton_iterations=newton_iterations, u0=u0, parameters=parameters,
                    limits=limits)


def burnt(frame) -> np.ndarray:
    """Fuel burnt up to each sample of a run's frame [kg]: its fuel flow held over each interval."""
    t = frame.index.to_numpy()
    return np.cumsum(frame["fuel_mass_flow"].to_numpy() * np.diff(t, append=t[-1]))


def score(run: SimResult, mission: Mission, law: str | None, soc_value: float, soc0: float, nominal_voltage: float,
          limits: Mapping[str, tuple[float, float]], soc_floor: Callable[[np.ndarray], np.ndarray]) -> dict[str, float]:
    """The comparison figures of one run (fuel in g; ``law`` names the host law whose step time is reported).

    ``equiv_fuel_g`` adds the SoC spent valued at ``soc_value`` [kg per unit SoC];
    ``bus_rms_error_v`` is the RMS deviation from ``nominal_voltage``; ``violation_s`` the
    time any of ``limits`` (column -> (low, high)) or the SoC floor ``soc_floor(t)`` is broken,
    ``first_violation`` which limit broke first and when (empty if none).
    """
    f = run.frame
    t = f.index.to_numpy()
    dt = np.diff(t, append=t[-1])
    fuel = float(burnt(f)[-1])
    soc = f["soc"].to_numpy()
    broken = {"soc_floor": soc < soc_floor(t) - 1e-9}
    for column, (lo, hi) in limits.items():
        values = f[column].to_numpy()
        broken[column] = (values < lo) | (values > hi)
    outside = np.any(list(broken.values()), axis=0)
    first = min(((t[np.argmax(b)], name) for name, b in broken.items() if b.any()), default=None)
    v = f["bus_voltage"].to_numpy()
    out = {"fuel_g": 1e3 * fuel, "final_soc": float(soc[-1]),
           "equiv_fuel_g": 1e3 * (fuel + soc_value * (soc0 - soc[-1])),
           "bus_rms_error_v": float(np.sqrt(np.mean((v - nominal_voltage) ** 2))),
           "worst_dip_v": _worst_dip(t, v, mission.rises(), 2.0),
           "violation_s": float(np.sum(dt[outside])), "completed": float(run.completed),
           "first_violation": f"{first[1]} at {first[0]:.1f} s" if first else "",
           "event": f"{run.events[0].kind} at {run.events[0].time:.2f} s" if run.events else ""}
    calls = run.diagnostics.get(law) if law else None
    if calls is not None and len(calls):
        ms = 1e3 * calls["call_s"].to_numpy()
        out.update(step_median_ms=float(np.median(ms)), step_p99_ms=float(np.percentile(ms, 99)),
                   step_max_ms=float(ms.max()), fallbacks=float(calls.get("fallback", 0 * ms).sum()))
    else:  # a traced law runs inside the compiled loop: its time per step is the loop's
        ms = 1e3 * run.settings["run_s"] / max(len(t) - 1, 1)
        out.update(step_median_ms=ms, step_p99_ms=ms, step_max_ms=ms, fallbacks=0.0)
    return out
