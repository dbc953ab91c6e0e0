"""The torque actuator between the controller and the sprockets: saturation and rate limit.

:func:`actuator_step` is the law, on floats (one run) or arrays (a batch of runs);
:class:`Actuator` holds one run's torque (or one array of them) and calls it.
"""

from __future__ import annotations

from typing import Any

from .terrain import Number, _ops


def torque_step_max(rate_max: Number, period: float) -> Number:
    """The largest change of torque in one control period (N m): the rate limit (N m/s) times
    the period (s). The actuator moves by it and the metrics tell a rate-limited tick by it, so
    both take it from here."""
    return rate_max * period


def actuator_step(torque: Number, command: Number, step_max: Number, torque_max: Number,
                  xp: Any) -> Number:
    """Move from ``torque`` towards ``command`` by at most ``step_max``, within ``torque_max``.

    Parameters
    ----------
    torque : float or ndarray
        Torque held so far (N m).
    command : float or ndarray
        Torque asked for (N m).
    step_max : float or ndarray
        Largest change in one control period (N m): rate limit times period.
    torque_max : float or ndarray
        Largest torque magnitude (N m).
    xp : module or class
        numpy or the float namespace (:func:`stctv_bullet.terrain.ops_for`).

    Returns
    -------
    float or ndarray
        The torque to hold over the next period (N m).
    """
    step = xp.maximum(-step_max, xp.minimum(step_max, command - torque))
    return xp.maximum(-torque_max, xp.minimum(torque_max, torque + step))


class Actuator:
    """Torque saturation and rate limit between the controller and the sprocket.

    Parameters
    ----------
    torque_max : float or ndarray
        Largest torque magnitude per sprocket (N m).
    rate_max : float or ndarray
        Largest torque rate (N m/s).
    period : float
        Control period (s): the torque moves at most ``rate_max * period`` per tick.
    initial_torque : float or ndarray
        Torque at t = 0 (N m).
    """

    def __init__(self, torque_max: Number, rate_max: Number, period: float,
                 initial_torque: Number) -> None:
        self._torque_max = torque_max
        self._step_max = torque_step_max(rate_max, period)
        self.torque = initial_torque
        self._xp: Any = None  # chosen at the first command: floats, or arrays for a batch

    def apply(self, command: Number) -> Number:
        """Move towards the command within the limits; return the torque to hold (N m)."""
        xp = self._xp
        if xp is None:
            xp = self._xp = _ops(command, self.torque, self._step_max, self._torque_max)
        self.torque = actuator_step(self.torque, command, self._step_max, self._torque_max, xp)
        return self.torque
