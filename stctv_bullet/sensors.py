"""The measurement chain: sprocket encoders, a ground-speed radar and an accelerometer.

The controller never sees a :class:`~stctv_bullet.plants.base.PlantState`; it sees the
:class:`Measurements` made from it here. All randomness of a run comes from one seeded
generator, drawn in a fixed order every control tick (two standard normals: radar, then
accelerometer), so a run is reproducible and both plants see the same noise sequence.

The sensor models are plain functions (:func:`noise_terms`, :func:`radar_reading`,
:func:`accelerometer_reading`) and an :class:`Encoder` whose state may be floats (one run) or
arrays (a batch of runs, :mod:`stctv_bullet.batch`): one copy of each model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .params import SensorParams, VehicleParams
from .plants.base import PlantState
from .terrain import Number, _max_of, _min_of, _ops, _ScalarOps

#: Tolerance (s) of "the sample is at least one window old": the old sample times are sums of
#: steps, so a window of exactly k periods must not miss its sample by a rounding error.
WINDOW_TOLERANCE = 1e-12

#: Ticks of noise drawn from the generator at a time: drawing (K, 2) normals at once gives the
#: same sequence as K draws of two (numpy's Generator fills arrays in order) for 1/10 the cost.
NOISE_BLOCK = 256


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


def noise_draws(rng: np.random.Generator, ticks: int,
                out: np.ndarray | None = None) -> np.ndarray:
    """The standard normals of ``ticks`` control ticks, shape (ticks, 2): per tick the radar's
    draw, then the accelerometer's.

    The one place that fixes the order of a run's draws: a run's noise then depends on its
    seed and the tick only, whether it runs alone or in a batch. ``out`` (ticks, 2) is filled
    in place when given.
    """
    if out is None:
        return rng.standard_normal((ticks, 2))
    return rng.standard_normal(out=out)


def noise_terms(radar_draw: Number, accel_draw: Number,
                params: SensorParams) -> tuple[Number, Number]:
    """What the random draws add to the radar (m/s) and to the accelerometer (m/s^2).

    Parameters
    ----------
    radar_draw, accel_draw : float or ndarray
        Standard normal draws (-), any shape that broadcasts against the parameters.
    params : SensorParams
        Noise standard deviations and the accelerometer bias (floats or per-run arrays).
    """
    return params.radar_noise * radar_draw, params.accel_bias + params.accel_noise * accel_draw


def radar_reading(va: Number, noise: Number, min_speed: Number, xp: Any) -> Number:
    """The ground speed the radar reports (m/s): truth plus noise, NaN inside its dead band."""
    if xp is np and not _min_of(va, axis=None) < (
            _max_of(min_speed, axis=None) if isinstance(min_speed, np.ndarray) else min_speed):
        return va + noise  # every run outside the dead band (same values as below)
    return xp.where(xp.abs(va) < min_speed, xp.nan, va + noise)


def accelerometer_reading(accel: Number, error: Number) -> Number:
    """The specific force the accelerometer reports (m/s^2): truth plus bias and noise."""
    return accel + error


class Encoder:
    """An incremental encoder on a sprocket, with a speed estimate that works at low speed.

    The angle is quantised to whole counts. The speed is the count change over a window whose
    length is set by the previous estimate: long enough to span ``min_counts`` counts at that
    speed, and between ``min_window`` and ``max_window``. Short windows when fast (little lag),
    long ones when slow, where fewer than one count per control period would otherwise read as
    zero or as bursts. The window is chosen before the counts are looked at, so the quantisation
    error averages out instead of biasing the estimate, once the windows start at random
    phases of a count: the first ones of a run start at the angle of t = 0, on a count's
    edge, and read low by up to a count (braking from 15 m/s, 14.28 m/s at 1 ms, a window of
    one period; within 0.3 rad/s once the 10 ms window has filled).

    The encoder is read once per control period. It keeps the counts of the last
    ``ceil(max_window / period) + 1`` reads in a ring buffer, one slot per tick. A window of
    ``w`` seconds is the smallest whole number of periods ``n`` with ``n period >= w`` (within
    :data:`WINDOW_TOLERANCE`); early in a run, while fewer than ``n`` periods have passed, the
    first reading stands in for the missing one. Before the second read the estimate is the
    initial speed.

    The parameters and the angles may be floats (one run) or arrays of one value per run (a
    batch): the arithmetic is the same.

    Parameters
    ----------
    counts_per_rev : int or ndarray
        Resolution (counts per revolution).
    min_window, max_window : float or ndarray
        Bounds of the measuring window (s).
    min_counts : int or ndarray
        Counts the window should span at the current speed.
    period : float
        Control period (s): the encoder is read once per period.
    initial_speed : float or ndarray
        What the first read reports (rad/s), before there is a window to count over: the
        speed a run starts at, which the encoder has been measuring before it.
    """

    def __init__(
        self, counts_per_rev: Number, min_window: Number, max_window: Number,
        min_counts: Number, period: float, initial_speed: Number = 0.0,
    ) -> None:
        self._rad_per_count = 2.0 * math.pi / counts_per_rev
        self._counts_per_rad = counts_per_rev / (2.0 * math.pi)
        self._min_window = min_window
        self._max_window = max_window
        self._min_counts = min_counts
        self._period = period
        self._xp: Any = None  # floats or numpy, known at the first read
        self._speed: Number = initial_speed
        self._ring: Any = None
        self._tick = -1
        self._t0 = 0.0

    def count(self, theta: Number) -> Number:
        """The whole count for a sprocket angle (rad)."""
        return _ops(theta, self._counts_per_rad).floor(theta * self._counts_per_rad)

    def window_ticks(self, speed: Number, ticks_so_far: int) -> Number:
        """Measuring window (whole periods) for the previous speed estimate (rad/s).

        ``n = ceil((min_counts / (|speed| counts_per_rad) - tol) / period)`` clipped to the
        windows' bounds in periods and to ``ticks_so_far`` (the reads made since the first).
        """
        xp = self._xp
        # Clipped at the longest window before rounding: near rest the quotient overflows to
        # infinity, which has no whole number of periods (and the clip below takes it anyway).
        ratio = xp.minimum(self._ticks_per_speed / xp.maximum(xp.abs(speed), 1e-300),
                           self._ticks_max)
        wanted = xp.ceil(ratio - self._tol_ticks)
        cap = xp.minimum(self._ticks_max, ticks_so_far)
        return xp.minimum(cap, xp.maximum(self._ticks_min, wanted))

    def read(self, t: float, theta: Number) -> Number:
        """Record the angle at time ``t`` (s) and return the speed estimate (rad/s).

        Raises
        ------
        ValueError
            When the reads do not come once per control period.
        """
        xp = self._xp
        if xp is None:
            xp = self._start(theta)
        count = xp.floor(theta * self._counts_per_rad)
        tick = self._tick + 1
        self._tick = tick
        if tick == 0:
            self._t0 = t
            self._make_ring(count)
            return self._speed
        period = self._period
        if abs(t - self._t0 - tick * period) > 0.01 * period:
            raise ValueError(f"encoder read at t = {t!r} s: reads must come once per control "
                             f"period ({period!r} s)")
        ring = self._ring
        depth = self._depth
        # Each count is kept twice, depth slots apart, so that the one n ticks back is at
        # slot + depth - n without a modulo (0 < n < depth).
        slot = tick % depth
        ring[slot] = count
        ring[slot + depth] = count
        speed = self._speed
        if (xp is np and tick >= self._ticks_max_all
                and _min_of(speed, axis=None) >= self._fast_speed):
            # Every run fast enough for the shortest window, and the run long enough for any:
            # the same n as window_ticks gives, for one row instead of a gather.
            n = self._ticks_min_all
            old = ring[slot + depth - n]
            self._speed = (count - old) * self._speed_per_count / n
            return self._speed
        n = self.window_ticks(speed, tick)
        if xp is np:
            # ring is (2 depth, lanes): gather each lane's count n[lane] ticks back.
            lanes = self._lanes
            old = ring.reshape(-1).take((slot + depth) * lanes + self._lane_index
                                        - n.astype(np.intp) * lanes)
        else:
            old = ring[slot + depth - n]
        self._speed = (count - old) * self._speed_per_count / n
        return self._speed

    def _start(self, theta: Number) -> Any:
        """Choose floats or arrays from the first angle read and the parameters."""
        xp = self._xp = _ops(theta, self._counts_per_rad, self._min_window, self._max_window,
                             self._min_counts)
        if xp is np:
            shape = np.broadcast_shapes(np.shape(theta), np.shape(self._counts_per_rad),
                                        np.shape(self._min_window), np.shape(self._max_window),
                                        np.shape(self._min_counts))
            if len(shape) != 1:
                raise ValueError(f"a batch encoder reads one angle per run, not shape {shape}")
            self._speed = np.array(np.broadcast_to(np.asarray(self._speed, dtype=float), shape))
            self._lanes = shape[0]
            self._lane_index = np.arange(shape[0])
        return xp

    def _make_ring(self, first_count: Number) -> None:
        """Size the ring for the period and store the first count in it."""
        period = self._period
        if not period > 0.0:
            raise ValueError(f"encoder period must be > 0 s, not {period!r}")
        xp = self._xp
        # Windows in whole periods: at least one, whatever min_window is.
        self._ticks_min = xp.maximum(xp.ceil((self._min_window - WINDOW_TOLERANCE) / period), 1)
        self._ticks_max = xp.maximum(xp.ceil((self._max_window - WINDOW_TOLERANCE) / period),
                                     self._ticks_min)
        self._ticks_per_speed = self._min_counts / (self._counts_per_rad * period)
        self._tol_ticks = WINDOW_TOLERANCE / period
        self._speed_per_count = self._rad_per_count / period
        self._depth = int(np.max(self._ticks_max)) + 1
        # Above this speed (rad/s), tps / |speed| - tol <= ticks_min: the window is the
        # shortest. With a margin far above rounding, so that the shortcut is exact.
        ticks_min = np.asarray(self._ticks_min, dtype=float)
        if ticks_min.size and np.all(ticks_min == ticks_min.flat[0]):
            self._ticks_min_all = int(ticks_min.flat[0])
            self._fast_speed = float(np.max(self._ticks_per_speed / (ticks_min + self._tol_ticks))
                                     * (1.0 + 1e-9))
        else:  # runs with different shortest windows: no shortcut
            self._ticks_min_all = 0
            self._fast_speed = math.inf
        self._ticks_max_all = int(np.max(self._ticks_max))
        if xp is np:
            self._ring = np.zeros((2 * self._depth, self._lanes))
        else:
            self._ring = [0] * (2 * self._depth)
        self._ring[0] = self._ring[self._depth] = first_count


class SensorSuite:
    """All the vehicle's sensors, read once per control tick.

    Parameters
    ----------
    params : SensorParams
        ``ideal = True`` passes the truth through.
    vehicle : VehicleParams
        For the sprocket radius (the truth of an ideal encoder is ``vt / r``).
    period : float
        Control period (s): the suite is read once per period.
    initial_track_speed : float
        Track speed the run starts at (m/s): the encoders' first reading.
    """

    def __init__(self, params: SensorParams, vehicle: VehicleParams, period: float,
                 initial_track_speed: float = 0.0) -> None:
        self._params = params
        self._radius = vehicle.r
        self._rng = np.random.default_rng(params.seed)
        self._encoders = [
            Encoder(
                params.encoder_counts,
                params.encoder_min_window,
                params.encoder_max_window,
                params.encoder_min_counts,
                period,
                initial_track_speed / vehicle.r,
            )
            for _ in range(2)
        ]
        self._noise: list[tuple[float, float]] = []
        self._next = 0

    def _draw(self) -> tuple[float, float]:
        """This tick's noise (radar m/s, accelerometer m/s^2), from blocks drawn in order."""
        if self._next == len(self._noise):
            draws = noise_draws(self._rng, NOISE_BLOCK)
            radar, accel = noise_terms(draws[:, 0], draws[:, 1], self._params)
            self._noise = list(zip(radar.tolist(), accel.tolist()))
            self._next = 0
        self._next += 1
        return self._noise[self._next - 1]

    def read(self, state: PlantState) -> Measurements:
        """Measure a plant state."""
        p = self._params
        if p.ideal:
            return Measurements(
                t=state.t,
                omega_left=state.vt_left / self._radius,
                omega_right=state.vt_right / self._radius,
                ground_speed=state.sensor_speed,
                accel=state.accel,
            )
        # Always two draws per tick, in this order, whatever the readings: the noise sequence
        # then depends on the seed and the tick only, not on the trajectory.
        radar_noise, accel_error = self._draw()
        left, right = self._encoders
        return Measurements(
            t=state.t,
            omega_left=left.read(state.t, state.theta_left),
            omega_right=right.read(state.t, state.theta_right),
            ground_speed=radar_reading(state.sensor_speed, radar_noise, p.radar_min_speed, _ScalarOps),
            accel=accelerometer_reading(state.accel, accel_error),
        )

