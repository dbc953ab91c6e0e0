"""What the controller infers from the measurements: speeds, slip, traction, acceleration.

The controller's law needs the vehicle acceleration ``x1dot`` and the traction ``H``, which no
sensor gives directly (STCTV section 3: "Traction H can be estimated from the vehicle
acceleration or calculated with equation (7) in [1]"). Two estimators are offered:

``"acceleration"``
    ``H = M a + R(va_meas)``, ``x1dot = a``, with ``a`` the accelerometer's reading less its
    offset as :class:`GroundSpeedFilter` estimates it.
``"model"``
    ``H = H(i_meas, M g)`` from the terrain model, ``x1dot = (H - R(va_meas)) / M``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .params import SensorParams, TerrainParams, VehicleParams
from .sensors import Measurements
from .terrain import motion_resistance, slip_ratio, tractive_force

ESTIMATORS = ("acceleration", "model")


@dataclass(frozen=True)
class Estimate:
    """The controller's view of the vehicle at one tick."""

    #: Ground speed (m/s).
    va: float
    #: Track speed r omega, mean of both sides (m/s).
    vt: float
    #: Unified slip ratio (-).
    slip: float
    #: Vehicle acceleration x1dot (m/s^2).
    accel: float
    #: Total traction H (N).
    traction: float


class GroundSpeedFilter:
    """Radar-accelerometer fusion: ground speed and the accelerometer's offset.

    A second-order complementary filter (a steady-state Kalman filter of the states speed and
    offset): the accelerometer, less its estimated offset, is integrated (trapezoid rule over
    the control period); the radar's innovation ``e = radar - predicted`` corrects the speed
    by ``2 w T e`` and the offset by ``-w^2 T e``, with ``w = 1 / tau``, a critically damped
    error dynamics ``s^2 + 2 w s + w^2``.

    The offset is what the accelerometer reads beyond the vehicle's acceleration: its bias, and
    on a pitching hull ``g sin(pitch)``, which no model of the flat-ground plant foresees. Left
    in, it biases the traction estimate ``H = M a + R`` and, through the law, the slip by
    ``offset (1 + b2 M / (1 + i_d)) / (lam va)``: 0.1 at 1 m/s for a 0.15 m/s^2 offset in braking.
    While the radar has no reading (its dead band at low speed) the accelerometer alone carries
    the speed, with the last offset; the speed never goes below zero (forward motion only).

    Parameters
    ----------
    time_constant : float
        tau (s): the filter's response time; 0 follows the radar whenever it reads.
    period : float
        Control period T (s).
    initial_speed : float
        Speed at t = 0 (m/s), known from the scenario's start.
    """

    def __init__(self, time_constant: float, period: float, initial_speed: float) -> None:
        if time_constant > 0.0:
            bandwidth = 1.0 / time_constant
            self._speed_gain = min(2.0 * bandwidth * period, 1.0)
            self._offset_gain = bandwidth * bandwidth * period
        else:
            self._speed_gain, self._offset_gain = 1.0, 0.0
        self._period = period
        self.speed = initial_speed
        #: Estimated accelerometer offset (m/s^2).
        self.offset = 0.0
        self._last_accel: float | None = None

    def update(self, ground_speed: float, accel: float) -> float:
        """Fold in one tick's radar reading (NaN when none) and acceleration; return va (m/s)."""
        if self._last_accel is None:
            predicted = self.speed
        else:
            predicted = self.speed + (0.5 * (self._last_accel + accel) - self.offset) * self._period
        self._last_accel = accel
        if not math.isnan(ground_speed):
            innovation = ground_speed - predicted
            predicted += self._speed_gain * innovation
            self.offset -= self._offset_gain * innovation
        self.speed = max(predicted, 0.0)
        return self.speed


class StateEstimator:
    """Turns :class:`~stctv_bullet.sensors.Measurements` into an :class:`Estimate`.

    Parameters
    ----------
    method : str
        ``"acceleration"`` or ``"model"`` (module docstring).
    sensors : SensorParams
        With ``ideal = True`` the ground speed passes through unfiltered; the accelerometer's
        offset is estimated either way.
    vehicle, terrain :
        The controller's model of the vehicle and the snow.
    period : float
        Control period (s).
    initial_speed : float
        Ground speed the estimate starts from (m/s).
    """

    def __init__(
        self,
        method: str,
        sensors: SensorParams,
        vehicle: VehicleParams,
        terrain: TerrainParams,
        period: float,
        initial_speed: float,
    ) -> None:
        if method not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, not {method!r}")
        self._method = method
        self._vehicle = vehicle
        self._terrain = terrain
        self._weight = vehicle.weight
        # Ideal sensors read the radar exactly: the filter then only estimates the offset
        # (a pitching hull's gravity component is in an ideal accelerometer's reading too).
        self._ideal = sensors.ideal
        self._filter = GroundSpeedFilter(sensors.speed_filter_time, period, initial_speed)

    def update(self, meas: Measurements) -> Estimate:
        """Estimate the state from one tick's measurements."""
        v = self._vehicle
        va = self._filter.update(meas.ground_speed, meas.accel)
        if self._ideal:
            va = meas.ground_speed
        vt = 0.5 * (meas.omega_left + meas.omega_right) * v.r
        slip = slip_ratio(va, vt)
        resistance = motion_resistance(va, v, self._terrain, self._weight)
        if self._method == "acceleration":
            accel = meas.accel - self._filter.offset
            traction = v.mass * accel + resistance
        else:
            traction = tractive_force(slip, self._weight, v, self._terrain)
            accel = (traction - resistance) / v.mass
        return Estimate(va=va, vt=vt, slip=slip, accel=accel, traction=traction)
