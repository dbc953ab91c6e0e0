"""The torque actuator between the controller and the sprockets: saturation and rate limit."""

from __future__ import annotations


class Actuator:
    """Torque saturation and rate limit between the controller and the sprocket.

    Parameters
    ----------
    torque_max : float
        Largest torque magnitude per sprocket (N m).
    rate_max : float
        Largest torque rate (N m/s).
    period : float
        Control period (s): the torque moves at most ``rate_max * period`` per tick.
    initial_torque : float
        Torque at t = 0 (N m).
    """

    def __init__(self, torque_max: float, rate_max: float, period: float,
                 initial_torque: float) -> None:
        self._torque_max = torque_max
        self._step_max = rate_max * period
        self.torque = initial_torque

    def apply(self, command: float) -> float:
        """Move towards the command within the limits; return the torque to hold (N m)."""
        step = max(-self._step_max, min(self._step_max, command - self.torque))
        self.torque = max(-self._torque_max, min(self._torque_max, self.torque + step))
        return self.torque
