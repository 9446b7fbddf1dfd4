"""State estimation for the bus MPC from what its unit's PID measures (:mod:`hybriddesign.control.mpc.bus`).

The passive unit's PID of sec. 5.3 sees the bus voltage through a first-order sensor lag of its own
(fig. 5.4, :func:`hybriddesign.control.loops.bus_controller`). For a like-for-like comparison the MPC
reads the same lagged voltage, plus engine speed and SoC, and a steady-state Kalman filter on each
local (linearised, ZOH-discrete) model estimates the rest; two random-walk disturbances make the
prediction offset-free. On the semi-active unit the sensor is the plant's
(``rigs.with_sensor_lags``: the load-sharing PI reads ``bus_voltage_measured``), so the filter reads
that output and SoC, with the load error the one disturbance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hybriddesign.powertrain.plant import Plant

MEASURED = ("speed_rpm", "soc")  # the passive unit's outputs read directly; its bus voltage through the lag
NOISE = {"speed_rpm": "speed_sd", "soc": "soc_sd", "bus_voltage_measured": "voltage_sd"}  # output: its noise

if TYPE_CHECKING:
    from hybriddesign.control.mpc.bus import LocalModel


@dataclass(frozen=True)
class Measurement:
    """What the measured bus MPC reads, and the noise of its Kalman filter (standard deviations per
    sample: V, rad/s, SoC; ``state_sd`` as a fraction of each state's scale, ``Plant.scale``).

    The bus voltage through the PID's own sensor lag ``sensor_lag`` [s] (its filtered value,
    :func:`hybriddesign.control.loops.bus_controller`; ``None``: the plant's own sensor, one of
    ``outputs``), the plant ``outputs`` read directly (default the engine speed and the SoC, the battery
    management's figure) and the load power. Random-walk disturbances make the prediction offset-free:
    a load error (W) on the bus and, on the state ``shaft`` (``None``: none), a speed-rate error
    (rad/s per sample).
    """

    sensor_lag: float | None
    outputs: tuple[str, ...] = MEASURED
    shaft: str | None = "speed"
    voltage_sd: float = 0.01
    speed_sd: float = 1.0
    soc_sd: float = 1e-4
    state_sd: float = 1e-3
    load_error_sd: float = 20.0
    speed_error_sd: float = 0.5

    def __post_init__(self) -> None:
        for name in ("voltage_sd", "speed_sd", "soc_sd", "state_sd", "load_error_sd", "speed_error_sd"):
            if not getattr(self, name) > 0:
                raise ValueError(f"bus MPC measurement: {name} = {getattr(self, name)!r}, expected > 0")
        if self.sensor_lag is not None and not self.sensor_lag >= 0:
            raise ValueError(f"bus MPC measurement: sensor_lag = {self.sensor_lag!r} s, expected >= 0 or None")
        unknown = [n for n in self.outputs if n not in NOISE]
        if unknown or not self.outputs:
            raise ValueError(f"bus MPC measurement: outputs = {self.outputs!r}, expected a non-empty tuple of "
                             f"{sorted(NOISE)}")

    def output_sd(self, name: str) -> float:
        """The noise of output ``name`` in its plant unit (speed in rpm)."""
        sd = getattr(self, NOISE[name])
        return sd * 30.0 / np.pi if name == "speed_rpm" else sd




def steady_gain(A: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray, iterations: int = 60,
                tol: float = 1e-12) -> np.ndarray:
    """The Kalman filter's steady measurement-update gain ``P C' (C P C' + R)^-1``, ``P`` the prior
    covariance from the filter Riccati equation solved by doubling (each iteration doubles the horizon
    of the recursion; robust where a blocked battery leaves modes no measurement sees)."""
    a, g, h = A.T, C.T @ np.linalg.solve(R, C), Q
    eye = np.eye(A.shape[0])
    for _ in range(iterations):
        inv = np.linalg.inv(eye + g @ h)
        a, g, h_next = a @ inv @ a, g + a @ inv @ g @ a.T, h + a.T @ h @ inv @ a
        if np.max(np.abs(h_next - h)) <= tol * np.max(np.abs(h_next)):
            return h_next @ C.T @ np.linalg.inv(C @ h_next @ C.T + R)
        h = h_next
    raise RuntimeError(f"bus MPC: the Kalman covariance did not converge in {iterations} doubling steps")


class KalmanFilter:
    """Steady-state Kalman filter on one local model, augmented with the disturbances (and the sensor).

    State ``z = [x, e(, s)]``: the plant's, the disturbances ``e`` (entering as ``w = Bd e``, the
    state disturbance the condensed prediction holds over the horizon) and, with the measurement's
    ``sensor_lag``, the sensed voltage ``s_k = (1 - a) s_k-1 + a v_k`` with ``a = T / (T_s + T)``, the
    PID's backward-Euler lag. Measured ``y = [(s,) outputs]``. Deviations about the model's point; the
    filter keeps the estimate in absolute values so that the MPC may switch models between samples.
    """

    def __init__(self, plant: Plant, model: LocalModel, period: float, measurement: Measurement) -> None:
        lin, nx, m = model.lin, model.lin.A.shape[0], measurement
        nd = 1 if m.shaft is None else 2
        bd = np.zeros((nx, nd))
        bd[:, 0] = model.e
        if m.shaft is not None:
            bd[plant.index("states", m.shaft), 1] = 1.0
        rows = [plant.index("outputs", n) for n in m.outputs]
        self.bd, lagged = bd, m.sensor_lag is not None
        self.Az = np.block([[lin.A, bd], [np.zeros((nd, nx)), np.eye(nd)]])
        self.Bz, self.Ez = np.r_[model.b, np.zeros(nd)], np.r_[model.e, np.zeros(nd)]
        self.Cz = np.c_[lin.C[rows], np.zeros((len(rows), nd))]
        if lagged:
            self._sensor(plant, model, period / (m.sensor_lag + period))
        q = np.r_[m.state_sd * plant.scale("states"), m.load_error_sd, [m.speed_error_sd] * (nd - 1),
                  [0.0] * lagged] ** 2
        r = np.array([m.voltage_sd] * lagged + [m.output_sd(n) for n in m.outputs]) ** 2
        self.gain = steady_gain(self.Az, self.Cz, np.diag(q), np.diag(r))
        self.z0 = np.r_[model.x, np.zeros(nd), [model.y] * lagged]
        self.y0 = np.r_[[model.y] * lagged, [lin.point.outputs[n] for n in m.outputs]]
        self.model, self.nx, self.nd = model, nx, nd

    def _sensor(self, plant: Plant, model: LocalModel, a: float) -> None:
        """Append the sensed voltage to the filter's state, its first measurement (the PID's lag)."""
        lin = model.lin
        v = plant.index("outputs", "bus_voltage")
        c_v, d_v, f_v = lin.C[v], lin.D[v, model.input_index], lin.F[v]
        self.Az = np.block([[self.Az, np.zeros((self.Az.shape[0], 1))],
                            [np.r_[a * c_v @ lin.A, a * c_v @ self.bd][None], np.array([[1.0 - a]])]])
        self.Bz = np.r_[self.Bz, a * (c_v @ model.b + d_v)]
        self.Ez = np.r_[self.Ez, a * (c_v @ model.e + f_v[plant.index("disturbances", "load_power")])]
        rows, cols = self.Cz.shape
        self.Cz = np.block([[np.zeros((1, cols)), np.ones((1, 1))], [self.Cz, np.zeros((rows, 1))]])

    def initial(self, y: np.ndarray) -> np.ndarray:
        """The first estimate: the model's point corrected by the first measurement ``y``."""
        return self.z0 + self.gain @ (y - self.y0)

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The plant state and the state disturbance ``w = Bd e`` of an estimate."""
        return z[:self.nx], self.bd @ z[self.nx:self.nx + self.nd]

    def update(self, z: np.ndarray, u: float, load: float, y: np.ndarray) -> np.ndarray:
        """The estimate at this sample from the last one ``z`` (absolute), the input and load held since
        and this sample's measurement ``y``."""
        m = self.model
        prior = self.z0 + self.Az @ (z - self.z0) + self.Bz * (u - m.u) + self.Ez * (load - m.load)
        return prior + self.gain @ (y - self.y0 - self.Cz @ (prior - self.z0))
