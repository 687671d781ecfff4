"""Servo models: the controller's first-order lag + rate limit, and the emulator's servo.

The controller (docs/hardware.md) predicts each joint with ``x(k+1) = x + clip((1 - a)(u + b - x),
+-rate T)``, ``a = exp(-T / tau)``, ``u`` the set point and ``b`` an input bias.

The emulator's :class:`EmulatedServos` is deliberately richer (see
``flexctl.config.hw.EmulatorConfig``): a proportional position loop with a deadband,
saturated at the servo's top speed, feeding the motor/load velocity through a lag
``motor_lag_s``. With ``motor_lag_s -> 0`` and no deadband it reduces to the
controller's model with ``tau = 1 / gain``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ServoModel", "EmulatedServos"]


def _vec(x: float | list[float], n: int = 6) -> np.ndarray:
    v = np.asarray(x, dtype=float)
    return np.full(n, float(v)) if v.ndim == 0 else v.reshape(n).copy()


@dataclass(frozen=True)
class ServoModel:
    """Per-joint first-order lag plus rate limit, discretised at ``period_s``.

    Attributes
    ----------
    a : ndarray (6,)
        ``exp(-T / tau)``.
    rate : ndarray (6,)
        Rate limit (rad/s).
    period_s : float
    """

    a: np.ndarray
    rate: np.ndarray
    period_s: float

    @classmethod
    def from_config(cls, cfg, period_s: float) -> "ServoModel":
        """From a :class:`flexctl.config.hw.ServoModelConfig`."""
        return cls.from_params(cfg.time_constant_s, cfg.rate_limit_deg_s, period_s)

    @classmethod
    def from_params(cls, time_constant_s, rate_limit_deg_s, period_s: float) -> "ServoModel":
        tau = _vec(time_constant_s)
        return cls(np.exp(-period_s / tau), np.radians(_vec(rate_limit_deg_s)), float(period_s))

    def step(self, x: np.ndarray, u: np.ndarray, bias: np.ndarray | float = 0.0) -> np.ndarray:
        """One period of the model from ``x`` under set point ``u`` (rad)."""
        dx = (1.0 - self.a) * (np.asarray(u) + bias - x)
        lim = self.rate * self.period_s
        return x + np.clip(dx, -lim, lim)


class EmulatedServos:
    """The emulator's six servos (SI units; state ``p`` rad, ``v`` rad/s).

    Parameters
    ----------
    gain_1_s, rate_limit_rad_s : array (6,)
        Position-loop gain and top speed.
    motor_lag_s : float
        Velocity lag of motor + gears + link (0 = none).
    deadband_rad : float
        The loop does not drive while ``|c - p|`` is below this.
    p0 : array (6,)
        Initial angles (rad).
    """

    def __init__(self, gain_1_s: np.ndarray, rate_limit_rad_s: np.ndarray, motor_lag_s: float,
                 deadband_rad: float, p0: np.ndarray) -> None:
        self.gain = _vec(gain_1_s)
        self.vmax = _vec(rate_limit_rad_s)
        self.lag = float(motor_lag_s)
        self.deadband = float(deadband_rad)
        self.p = _vec(p0)
        self.v = np.zeros(6)

    def step(self, command: np.ndarray, dt: float) -> None:
        """Advance by ``dt`` seconds towards ``command`` (rad), semi-implicit Euler."""
        e = np.asarray(command, dtype=float) - self.p
        v_cmd = np.where(np.abs(e) < self.deadband, 0.0, np.clip(self.gain * e, -self.vmax, self.vmax))
        if self.lag > 0.0:
            self.v = self.v + (v_cmd - self.v) * min(1.0, dt / self.lag)
        else:
            self.v = v_cmd
        self.p = self.p + self.v * dt
