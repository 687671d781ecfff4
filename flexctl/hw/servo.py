"""The emulator's servos.

The controller's model (docs/hardware.md) is :class:`flexctl.control.servo_model.ServoModel`:
``x(k+1) = x + clip((1 - a)(u + b - x), +-rate T)``, ``a = exp(-T / tau)``. The emulator's
:class:`EmulatedServos` is deliberately richer (see ``flexctl.config.hw.EmulatorConfig``):
a proportional position loop with a deadband, saturated at the servo's top speed, feeding
the motor/load velocity through a lag ``motor_lag_s``. With ``motor_lag_s -> 0`` and no deadband it reduces to the
controller's model with ``tau = 1 / gain``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EmulatedServos"]


def _vec(x: float | list[float], n: int = 6) -> np.ndarray:
    v = np.asarray(x, dtype=float)
    return np.full(n, float(v)) if v.ndim == 0 else v.reshape(n).copy()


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
