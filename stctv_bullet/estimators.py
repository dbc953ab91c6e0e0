"""What the controller infers from the measurements: speeds, slip, traction, acceleration.

The controller's law needs the vehicle acceleration ``x1dot`` and the traction ``H``, which no
sensor gives directly (STCTV section 3: "Traction H can be estimated from the vehicle
acceleration or calculated with equation (7) in [1]"). Two estimators are offered:

``"acceleration"``
    ``H = M a_meas + R(va_meas)``, ``x1dot = a_meas``.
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
    """Complementary filter: the accelerometer integrated, pulled towards the radar.

    ``va <- va + a dt + k (radar - va - a dt)`` with ``k = dt / (tau + dt)``; while the radar has
    no reading (its dead band at low speed) the accelerometer alone carries the estimate, which
    never goes below zero (the vehicle only moves forward here).

    Parameters
    ----------
    time_constant : float
        Blend time constant tau (s); 0 follows the radar whenever it reads.
    period : float
        Control period (s).
    initial_speed : float
        Estimate at t = 0 (m/s).
    """

    def __init__(self, time_constant: float, period: float, initial_speed: float) -> None:
        self._gain = period / (time_constant + period)
        self._period = period
        self._speed = initial_speed
        self._started = False

    def update(self, ground_speed: float, accel: float) -> float:
        """Fold in one tick's radar reading (NaN when none) and acceleration; return va (m/s)."""
        predicted = self._speed + accel * self._period if self._started else self._speed
        self._started = True
        if not math.isnan(ground_speed):
            predicted += self._gain * (ground_speed - predicted)
        self._speed = max(predicted, 0.0)
        return self._speed


class StateEstimator:
    """Turns :class:`~stctv_bullet.sensors.Measurements` into an :class:`Estimate`.

    Parameters
    ----------
    method : str
        ``"acceleration"`` or ``"model"`` (module docstring).
    sensors : SensorParams
        With ``ideal = True`` the ground speed passes through unfiltered.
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
        self._filter = (
            None
            if sensors.ideal
            else GroundSpeedFilter(sensors.speed_filter_time, period, initial_speed)
        )

    def update(self, meas: Measurements) -> Estimate:
        """Estimate the state from one tick's measurements."""
        v = self._vehicle
        if self._filter is None:
            va = meas.ground_speed
        else:
            va = self._filter.update(meas.ground_speed, meas.accel)
        vt = 0.5 * (meas.omega_left + meas.omega_right) * v.r
        slip = slip_ratio(va, vt)
        resistance = motion_resistance(va, v, self._terrain, self._weight)
        if self._method == "acceleration":
            accel = meas.accel
            traction = v.mass * accel + resistance
        else:
            traction = tractive_force(slip, self._weight, v, self._terrain)
            accel = (traction - resistance) / v.mass
        return Estimate(va=va, vt=vt, slip=slip, accel=accel, traction=traction)
