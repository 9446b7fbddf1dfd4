"""State estimation for the bus MPC from what the bus PID measures (:mod:`hybriddesign.control.mpc.bus`).

The PID of sec. 5.3 sees the bus voltage through a first-order sensor lag (fig. 5.4,
:func:`hybriddesign.control.loops.bus_controller`). For a like-for-like comparison the MPC reads the
same lagged voltage, plus engine speed and SoC, and a steady-state Kalman filter on each local
(linearised, ZOH-discrete) model estimates the rest; two random-walk disturbances make the
prediction offset-free.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hybriddesign.powertrain.plant import Plant

if TYPE_CHECKING:
    from hybriddesign.control.mpc.bus import LocalModel


@dataclass(frozen=True)
class Measurement:
    """What the measured bus MPC reads, and the noise of its Kalman filter (standard deviations per
    sample: V, rad/s, SoC; ``state_sd`` as a fraction of each state's scale, ``Plant.scale``).

    The bus voltage through the PID's own sensor lag ``sensor_lag`` [s] (its filtered value,
    :func:`hybriddesign.control.loops.bus_controller`), the engine speed, the SoC (the battery
    management's figure) and the load power. Two random-walk disturbances make the prediction
    offset-free: a load error (W) on the bus and a speed-rate error (rad/s per sample) on the shaft.
    """

    sensor_lag: float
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
        if not self.sensor_lag >= 0:
            raise ValueError(f"bus MPC measurement: sensor_lag = {self.sensor_lag!r} s, expected >= 0")


MEASURED = ("speed_rpm", "soc")  # outputs read directly; the bus voltage only through the sensor lag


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
    """Steady-state Kalman filter on one local model, augmented with the sensor and two disturbances.

    State ``z = [x, e, s]``: the plant's, the disturbances ``e`` (entering as ``w = Bd e``, the
    state disturbance the condensed prediction holds over the horizon) and the sensed voltage
    ``s_k = (1 - a) s_k-1 + a v_k`` with ``a = T / (T_s + T)``, the PID's backward-Euler lag.
    Measured ``y = [s, speed_rpm, soc]``. Deviations about the model's point; the filter keeps
    the estimate in absolute values so that the MPC may switch models between samples.
    """

    def __init__(self, plant: Plant, model: LocalModel, period: float, measurement: Measurement) -> None:
        lin, nx = model.lin, model.lin.A.shape[0]
        a = period / (measurement.sensor_lag + period)
        bd = np.zeros((nx, 2))
        bd[:, 0] = model.e
        bd[plant.index("states", "speed"), 1] = 1.0
        v = plant.index("outputs", "bus_voltage")
        c_v, d_v, f_v = lin.C[v], lin.D[v, plant.index("inputs", "throttle_cmd")], lin.F[v]
        rows = [plant.index("outputs", n) for n in MEASURED]
        self.bd = bd
        self.Az = np.block([[lin.A, bd, np.zeros((nx, 1))], [np.zeros((2, nx)), np.eye(2), np.zeros((2, 1))],
                            [(a * c_v @ lin.A)[None], (a * c_v @ bd)[None], np.array([[1.0 - a]])]])
        self.Bz = np.r_[model.b, 0.0, 0.0, a * (c_v @ model.b + d_v)]
        self.Ez = np.r_[model.e, 0.0, 0.0, a * (c_v @ model.e + f_v[plant.index("disturbances", "load_power")])]
        self.Cz = np.zeros((1 + len(rows), nx + 3))
        self.Cz[0, -1] = 1.0
        self.Cz[1:, :nx] = lin.C[rows]
        m = measurement
        q = np.r_[m.state_sd * plant.scale("states"), m.load_error_sd, m.speed_error_sd, 0.0] ** 2
        r = np.array([m.voltage_sd, m.speed_sd * 30.0 / np.pi, m.soc_sd]) ** 2
        self.gain = steady_gain(self.Az, self.Cz, np.diag(q), np.diag(r))
        self.z0 = np.r_[model.x, 0.0, 0.0, model.y]
        self.y0 = np.r_[model.y, [lin.point.outputs[n] for n in MEASURED]]
        self.model, self.nx = model, nx

    def initial(self, y: np.ndarray) -> np.ndarray:
        """The first estimate: the model's point corrected by the first measurement ``y``."""
        return self.z0 + self.gain @ (y - self.y0)

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The plant state and the state disturbance ``w = Bd e`` of an estimate."""
        return z[:self.nx], self.bd @ z[self.nx:self.nx + 2]

    def update(self, z: np.ndarray, u: float, load: float, y: np.ndarray) -> np.ndarray:
        """The estimate at this sample from the last one ``z`` (absolute), the input and load held since
        and this sample's measurement ``y``."""
        m = self.model
        prior = self.z0 + self.Az @ (z - self.z0) + self.Bz * (u - m.u) + self.Ez * (load - m.load)
        return prior + self.gain @ (y - self.y0 - self.Cz @ (prior - self.z0))
