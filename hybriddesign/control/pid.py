"""Discrete PID/PI controller: filtered derivative, back-calculation anti-windup,
output limits, I+PD form and feed-forward (thesis sec. 5.5, fig. 5.12-5.15).

Per sample (sample time ``dt``), with ``x = e = r - y`` in the ``"pid"`` form and
``x = -y`` in the ``"i_pd"`` form (P and D on the measurement, I on the error)::

    P_k = K_p x_k
    D_k = (T_f D_(k-1) + K_p T_d (x_k - x_(k-1))) / (T_f + dt)      (backward Euler of
          K_p T_d s / (1 + T_f s); T_f = 0 is the plain backward difference)
    v_k = P_k + I_k + D_k + K_ff r_k + feedforward_k
    u_k = clip(v_k, u_min, u_max)
    I_(k+1) = I_k + dt (K_p / T_i) e_k + min(1, dt / T_t) (u_k - v_k)      (forward Euler)

The last term is back-calculation anti-windup: while the output saturates the
integrator is pulled back towards the value that would just reach the limit, with
tracking time ``T_t`` (at most the whole excess per sample; default ``sqrt(T_i T_d)`` for a PID, ``T_i`` for a PI, after
Astrom and Hagglund). The derivative state starts at the first measurement, so
the first call gives no derivative kick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from hybriddesign.models import ops


@dataclass(frozen=True)
class PIDGains:
    """Gains and limits; times in s.

    ``ti = inf`` removes the integral action, ``td = 0`` the derivative action,
    ``tt = inf`` the anti-windup (``None`` picks the default in the module doc).
    ``kff`` multiplies the reference (the I+PD / I+P lead, eq. 5.28 and 5.33).
    """

    kp: float
    ti: float = math.inf
    td: float = 0.0
    tf: float = 0.0
    form: str = "pid"
    kff: float = 0.0
    u_min: float = -math.inf
    u_max: float = math.inf
    tt: float | None = None

    def __post_init__(self) -> None:
        checks = [
            ("kp", math.isfinite(self.kp)),
            ("ti", self.ti > 0),
            ("td", 0 <= self.td < math.inf),
            ("tf", 0 <= self.tf < math.inf),
            ("kff", math.isfinite(self.kff)),
            ("tt", self.tt is None or self.tt > 0),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"PIDGains.{name} = {getattr(self, name)!r} is out of range")
        if self.form not in ("pid", "i_pd"):
            raise ValueError(f"PIDGains.form = {self.form!r}: expected 'pid' or 'i_pd'")
        if not self.u_min < self.u_max:
            raise ValueError(f"PIDGains: u_min = {self.u_min!r} must be below u_max = {self.u_max!r}")

    @property
    def tracking_time(self) -> float:
        """Back-calculation tracking time T_t [s]."""
        if self.tt is not None:
            return self.tt
        return math.sqrt(self.ti * self.td) if self.td > 0 else self.ti

    @classmethod
    def from_design(cls, design: Any, **options: Any) -> "PIDGains":
        """Gains of a :class:`~hybriddesign.control.damping_optimum.Design`.

        ``options`` sets the remaining fields (``tf``, ``u_min``, ``u_max``, ``tt``).
        The I+P / I+PD structures map to the ``"i_pd"`` form with their feed-forward.
        """
        form = "i_pd" if design.structure.startswith("I+") else "pid"
        return cls(
            kp=design.gain, ti=design.integral_time, td=design.derivative_time,
            form=form, kff=design.feedforward_gain, **options,
        )


class PID:
    """Stateful discrete PID with sample time ``dt`` [s]; see the module doc."""

    def __init__(self, gains: PIDGains, dt: float) -> None:
        if not dt > 0 or not math.isfinite(dt):
            raise ValueError(f"PID: dt = {dt!r}: expected a finite number > 0")
        self.gains = gains
        self.dt = float(dt)
        self.reset()

    def reset(self, integral: float = 0.0) -> None:
        """Clear the state (optionally preload the integrator, for bumpless start)."""
        self.integral = float(integral)
        self.derivative = 0.0
        self._x_prev: float | None = None

    def step(self, reference: float, measurement: float, feedforward: float = 0.0) -> float:
        """One sample: the saturated output ``u``."""
        x = reference - measurement if self.gains.form == "pid" else -measurement
        previous = x if self._x_prev is None else self._x_prev
        state = (self.integral, self.derivative, previous)
        u, (self.integral, self.derivative, self._x_prev) = pid_law(self.gains, self.dt, state, reference, measurement, feedforward)
        return float(u)


def coefficients(gains: PIDGains, dt: float) -> tuple[float, ...]:
    """The numbers one sample of :func:`pid_law` uses, computed once:
    ``(K_p, K_p T_d / (T_f + dt), T_f / (T_f + dt), dt K_p / T_i, min(1, dt / T_t), K_ff, u_min, u_max)``.

    A traced law passes them as kernel inputs (``TracedLaw.parameters``), so that laws
    differing only in their gains share one compiled kernel.
    """
    derivative = (gains.kp * gains.td / (gains.tf + dt), gains.tf / (gains.tf + dt)) if gains.td > 0 else (0.0, 0.0)
    integral = (0.0, 0.0)
    if math.isfinite(gains.ti):
        tracking = 1.0 if gains.tracking_time <= dt else dt / gains.tracking_time  # T_t may underflow to 0
        integral = (dt * gains.kp / gains.ti, tracking)
    return (gains.kp, *derivative, *integral, gains.kff, gains.u_min, gains.u_max)


def pid_law(gains: PIDGains, dt: float, state: Sequence[Any], reference: Any, measurement: Any,
            feedforward: Any = 0.0, values: Sequence[Any] | None = None) -> tuple[Any, tuple[Any, Any, Any]]:
    """One sample of the discrete PID (equations in :mod:`hybriddesign.control.pid`).

    Parameters
    ----------
    gains : the PID gains and limits (numbers); with ``values`` given, only their structure
        (form, whether there is derivative and integral action) is read.
    dt : sample time [s].
    state : ``(integral, derivative, x_prev)``: integrator and filtered-derivative
        states and the previous P/D signal ``x`` (``r - y`` in the ``"pid"`` form,
        ``-y`` in ``"i_pd"``). Start ``x_prev`` at the first ``x`` for no derivative kick.
    reference, measurement, feedforward : this sample's signals (floats or CasADi).
    values : :func:`coefficients` of ``gains`` (default), or symbols standing for them.

    Returns
    -------
    ``(u, (integral, derivative, x))``: the saturated output and the next state.
    """
    kp, kd, decay, ki, tracking, kff, u_min, u_max = coefficients(gains, dt) if values is None else values
    integral, derivative, x_prev = state
    error = reference - measurement
    x = error if gains.form == "pid" else -measurement
    if gains.td > 0:
        derivative = decay * derivative + kd * (x - x_prev)
    v = kp * x + integral + derivative + kff * reference + feedforward
    u = ops.hard_min(ops.hard_max(v, u_min), u_max)
    if math.isfinite(gains.ti):
        integral = integral + (ki * error + tracking * (u - v))
    return u, (integral, derivative, x)
