"""The measurement chain: sprocket encoders, a ground-speed radar and an accelerometer.

The controller never sees a :class:`~stctv_bullet.plants.base.PlantState`; it sees the
:class:`Measurements` made from it here. All randomness of a run comes from one seeded
generator, drawn in a fixed order every control tick, so a run is reproducible and both plants
see the same noise sequence.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .params import SensorParams, VehicleParams
from .plants.base import PlantState


@dataclass(frozen=True)
class Measurements:
    """What the sensors report at one control tick."""

    #: Time of the reading (s).
    t: float
    #: Sprocket speeds from the encoders (rad/s).
    omega_left: float
    omega_right: float
    #: Ground speed from the radar (m/s); NaN when the radar has no reading.
    ground_speed: float
    #: Longitudinal specific force from the accelerometer (m/s^2).
    accel: float


class Encoder:
    """An incremental encoder on a sprocket, with a speed estimate that works at low speed.

    The angle is quantised to whole counts. The speed is the count change over a window whose
    length is set by the previous estimate: long enough to span ``min_counts`` counts at that
    speed, and between ``min_window`` and ``max_window``. Short windows when fast (little lag),
    long ones when slow, where fewer than one count per control period would otherwise read as
    zero or as bursts. The window is chosen before the counts are looked at, so the quantisation
    error averages out instead of biasing the estimate.

    Parameters
    ----------
    counts_per_rev : int
        Resolution (counts per revolution).
    min_window, max_window : float
        Bounds of the measuring window (s).
    min_counts : int
        Counts the window should span at the current speed.
    """

    def __init__(
        self, counts_per_rev: int, min_window: float, max_window: float, min_counts: int
    ) -> None:
        self._rad_per_count = 2.0 * math.pi / counts_per_rev
        self._counts_per_rad = counts_per_rev / (2.0 * math.pi)
        self._min_window = min_window
        self._max_window = max_window
        self._min_counts = min_counts
        self._history: deque[tuple[float, int]] = deque()
        self._speed = 0.0

    def count(self, theta: float) -> int:
        """The whole count for a sprocket angle (rad)."""
        return math.floor(theta * self._counts_per_rad)

    def read(self, t: float, theta: float) -> float:
        """Record the angle at time ``t`` (s) and return the speed estimate (rad/s)."""
        count = self.count(theta)
        history = self._history
        history.append((t, count))
        while len(history) > 1 and t - history[1][0] >= self._max_window - 1e-12:
            history.popleft()  # keep one sample at or beyond the longest window
        counts_per_s = abs(self._speed) * self._counts_per_rad
        window = self._max_window
        if counts_per_s * self._max_window > self._min_counts:
            window = max(self._min_window, self._min_counts / counts_per_s)
        t_old, count_old = history[0]
        for sample in reversed(history):
            if t - sample[0] >= window - 1e-12:
                t_old, count_old = sample
                break
        if t > t_old:
            self._speed = (count - count_old) * self._rad_per_count / (t - t_old)
        return self._speed


class SensorSuite:
    """All the vehicle's sensors, read once per control tick.

    Parameters
    ----------
    params : SensorParams
        ``ideal = True`` passes the truth through.
    vehicle : VehicleParams
        For the sprocket radius (the truth of an ideal encoder is ``vt / r``).
    """

    def __init__(self, params: SensorParams, vehicle: VehicleParams) -> None:
        self._params = params
        self._radius = vehicle.r
        self._rng = np.random.default_rng(params.seed)
        self._encoders = [
            Encoder(
                params.encoder_counts,
                params.encoder_min_window,
                params.encoder_max_window,
                params.encoder_min_counts,
            )
            for _ in range(2)
        ]

    def read(self, state: PlantState) -> Measurements:
        """Measure a plant state."""
        p = self._params
        if p.ideal:
            return Measurements(
                t=state.t,
                omega_left=state.vt_left / self._radius,
                omega_right=state.vt_right / self._radius,
                ground_speed=state.va,
                accel=state.accel,
            )
        # Always two draws per tick, in this order, whatever the readings: the noise sequence
        # then depends on the seed and the tick only, not on the trajectory.
        radar_noise, accel_noise = (float(x) for x in self._rng.standard_normal(2))
        left, right = self._encoders
        ground_speed = state.va + p.radar_noise * radar_noise
        if abs(state.va) < p.radar_min_speed:
            ground_speed = math.nan
        return Measurements(
            t=state.t,
            omega_left=left.read(state.t, state.theta_left),
            omega_right=right.read(state.t, state.theta_right),
            ground_speed=ground_speed,
            accel=state.accel + p.accel_bias + p.accel_noise * accel_noise,
        )
