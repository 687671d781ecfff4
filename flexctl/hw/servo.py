"""The emulator's servos.

The controller's model (docs/hardware.md) is :class:`flexctl.control.servo_model.ServoModel`:
``x(k+1) = x + clip((1 - a)(u + b - x), +-rate T)``, ``a = exp(-T / tau)``. The emulator's
:class:`EmulatedServos` is deliberately richer (see ``flexctl.config.hw.EmulatorConfig``):
per joint a proportional position loop with a deadband that grows with the load, saturated
at the servo's top speed, feeding the motor/load velocity through a lag ``motor_lag_s``,
and a play (backlash) between the servo's output and the link. With ``motor_lag_s -> 0``,
no deadband and no play it reduces to the controller's model with ``tau = 1 / gain``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EmulatedServos"]


def _vec(x: float | list[float] | np.ndarray, n: int = 6) -> np.ndarray:
    v = np.asarray(x, dtype=float)
    return np.full(n, float(v)) if v.ndim == 0 else v.reshape(n).copy()


class EmulatedServos:
    """The emulator's six servos (SI units; state ``m`` servo output, ``p`` link, rad; ``v`` rad/s).

    Parameters
    ----------
    gain_1_s, rate_limit_rad_s : float or array (6,)
        Position-loop gain and top speed.
    motor_lag_s : float or array (6,)
        Velocity lag of motor + gears + link (0 = none).
    deadband_rad : float or array (6,)
        The loop does not drive while ``|c - m|`` is below the deadband.
    p0 : array (6,)
        Initial angles (rad).
    backlash_rad : float or array (6,)
        Total play between the servo output ``m`` and the link ``p``: the link follows the
        output only when pushed by one side of the play (0 = rigid).
    deadband_load_rad : float or array (6,)
        Deadband added at full load: the band is ``deadband + deadband_load * load`` with
        the ``load`` (0..1) given to :meth:`step`.

    Attributes
    ----------
    limp : ndarray of bool (6,)
        Unloaded servos (board Cmd 20): their loop does not drive.
    """

    def __init__(self, gain_1_s, rate_limit_rad_s, motor_lag_s, deadband_rad, p0: np.ndarray, *,
                 backlash_rad=0.0, deadband_load_rad=0.0) -> None:
        self.gain = _vec(gain_1_s)
        self.vmax = _vec(rate_limit_rad_s)
        self.lag = _vec(motor_lag_s)
        self.deadband = _vec(deadband_rad)
        self.deadband_load = _vec(deadband_load_rad)
        self.backlash = _vec(backlash_rad)
        self.p = _vec(p0)
        self.m = self.p.copy()
        self.v = np.zeros(6)
        self.limp = np.zeros(6, dtype=bool)

    def step(self, command: np.ndarray, dt: float, load: np.ndarray | None = None) -> None:
        """Advance by ``dt`` seconds towards ``command`` (rad), semi-implicit Euler.

        ``load`` (6,), 0..1: the share of the full load each servo carries (widens its deadband).
        """
        e = np.asarray(command, dtype=float) - self.m
        band = self.deadband if load is None else self.deadband + self.deadband_load * np.abs(load)
        v_cmd = np.where((np.abs(e) < band) | self.limp, 0.0, np.clip(self.gain * e, -self.vmax, self.vmax))
        alpha = np.where(self.lag > 0.0, np.minimum(1.0, dt / np.maximum(self.lag, 1e-12)), 1.0)
        self.v = self.v + (v_cmd - self.v) * alpha
        self.m = self.m + self.v * dt
        half = 0.5 * self.backlash
        self.p = np.clip(self.p, self.m - half, self.m + half)
