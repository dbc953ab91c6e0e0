"""What the controller infers from the measurements: speeds, slip, traction, acceleration.

The controller's law needs the vehicle acceleration ``x1dot`` and the traction ``H``, which no
sensor gives directly (STCTV section 3: "Traction H can be estimated from the vehicle
acceleration or calculated with equation (7) in [1]"). Two estimators are offered:

``"acceleration"``
    ``H = M a + R(va_meas)``, ``x1dot = a - g sin(grade)``, with ``a`` the accelerometer's
    reading less its offset as :class:`GroundSpeedFilter` estimates it.
``"model"``
    ``H = H(i_meas, M g cos(grade))`` from the terrain model,
    ``x1dot = (H - R(va_meas)) / M - g sin(grade)``. Its error grows as
    ``(dH/di) sigma_v / D`` when the speed ``D`` falls: with realistic sensors it stalls a
    start from rest, and on the multibody it leaves out the shear's lag behind the slip
    (:func:`estimator_caution`; README, "The estimator near rest").

The accelerometer reads the specific force ``(H - R) / M``, in which a slope's pull does not
appear; the vehicle's acceleration is that less ``g sin(grade)``. The grade is the controller's
model of the ground (:func:`believed_terrain`): the scenario's, as for the snow, or level ground
with ``[controller] grade_known = false``. Blind to a slope, the ``"acceleration"`` estimate's
filter takes ``g sin(grade)`` for accelerometer offset and its H misses ``M g sin(grade)``; the
``"model"`` estimate's H is right but for ``cos(grade)`` and its x1dot misses ``g sin(grade)``
(README, "On a slope").

The estimators are plain functions (:func:`filter_gains`, :func:`ground_speed_step`,
:func:`estimate_state`) on floats (one run) or arrays (a batch of runs, where the method may
differ from run to run); :class:`GroundSpeedFilter` and :class:`StateEstimator` hold one run's
state and call them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .params import (
    ControllerParams,
    Scenario,
    SensorParams,
    TerrainParams,
    VehicleParams,
)
from .sensors import Measurements
from .terrain import (
    Number,
    TerrainModel,
    _any,
    _ops,
    compaction_resistance,
    normal_load,
    peak_slip,
    per_element,
)

#: Initial speed (m/s) from which the model estimate on realistic sensors was measured to reach
#: its target on ``accel_frozen_snow`` (from 1 m/s: 14.66 m/s after 5 s; from 0.5 m/s it creeps
#: at 0.75 m/s): below it, :func:`estimator_caution` warns of the start.
MODEL_ESTIMATE_START_SPEED = 1.0


def estimator_caution(scenario: Scenario, engines: Collection[str] = ()) -> str | None:
    """A one-line note when the scenario drives with the model estimate of H where it is known
    to go wrong (None otherwise): on realistic sensors from below
    :data:`MODEL_ESTIMATE_START_SPEED`, or on the ``"bullet"`` engine among ``engines``.

    Near rest H(i_meas) turns the speed sensors' noise and the encoder's first silent ticks
    into traction errors of the size of the peak traction: on ``accel_frozen_snow`` a start
    from rest stalls and one from 0.5 m/s creeps at 0.75 m/s, where the acceleration estimate
    reaches 13.8 and 14.3 m/s. On the multibody the track's shear lags the slip over the
    relaxation length, which H(i) leaves out: its error during the start is 8-13 times the
    acceleration estimate's (both tested). Braking from speed is not affected.
    """
    controller = scenario.controller
    driving = not scenario.braking and any(torque > 0.0 for torque in scenario.driver.demands())
    if not (controller.enabled and controller.estimator == "model" and driving):
        return None
    reasons = []
    if not scenario.sensors.ideal and scenario.initial.va < MODEL_ESTIMATE_START_SPEED:
        reasons.append("with realistic sensors its estimate of H near rest is mostly sensor "
                       "noise, and a start from rest may stall")
    if "bullet" in engines:
        reasons.append("on the bullet engine the track's shear lags the slip, which the "
                       "estimate leaves out, and the start falls behind")
    if not reasons:
        return None
    return (f'[controller] estimator = "model": {"; ".join(reasons)} (estimator = '
            '"acceleration" does neither; README, "The estimator near rest")')


def terrain_change_caution(scenario: Scenario, engines: Collection[str] = ()) -> str | None:
    """A one-line note on a ``[terrain_change]`` that does not do what its user may expect
    (None otherwise): a new ground no different from the first; or a controller whose model
    of the ground, the first ground's throughout (it knows nothing of the ground ahead), the
    change makes wrong: the resistance R of its estimate of H where the compaction changes,
    the shear law of the ``"model"`` estimate where that changes, the slip of a ``"peak"``
    target where the peak moves. ``engines`` is not used: every engine runs the change
    alike."""
    change = scenario.terrain_change
    if change is None:
        return None
    if not change.changed(scenario.terrain):
        return ("[terrain_change]: the new ground is the same as [terrain] (give it a preset "
                "or the keys that change); the run is the one-ground run but for rounding (the "
                "contact is summed in two parts across the boundary)")
    controller = scenario.controller
    if not controller.enabled:
        return None
    first, new, vehicle = scenario.terrain, change.terrain, scenario.vehicle
    weight = normal_load(vehicle, first)
    wrong = []
    if compaction_resistance(weight, vehicle, first) != compaction_resistance(weight, vehicle,
                                                                              new):
        wrong.append("the resistance in its estimate of H")
    if controller.estimator == "model" and (first.c, first.phi_deg, first.kr, first.kw) != (
            new.c, new.phi_deg, new.kr, new.kw):
        wrong.append('the shear law of estimator = "model"')
    if controller.slip_target == "peak" and peak_slip(vehicle, first) != peak_slip(vehicle,
                                                                                 new):
        wrong.append('the slip of slip_target = "peak"')
    if not wrong:
        return None
    return ("[terrain_change]: the controller's model is the ground at the start throughout; "
            f"past the change {' and '.join(wrong)} "
            f"{'are' if len(wrong) > 1 else 'is'} the first ground's (README, \"Onto another "
            "ground\")")


def believed_terrain(controller: ControllerParams, terrain: TerrainParams) -> TerrainParams:
    """The ground in the controller's model of it.

    Parameters
    ----------
    controller : ControllerParams
        Its ``grade_known`` says whether the controller knows the slope.
    terrain : TerrainParams
        The scenario's ground.

    Returns
    -------
    TerrainParams
        ``terrain`` itself, or the same snow on level ground when the slope is not known.
    """
    if controller.grade_known or terrain.grade_deg == 0.0:
        return terrain
    return replace(terrain, grade_deg=0.0)


@dataclass(frozen=True)
class Estimate:
    """The controller's view of the vehicle at one tick: floats in a single run, arrays of
    one value per run in the batch (the fields' hints give the single run's)."""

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
    #: The speed the slip is referred to, ``max(|va|, |vt|, v_floor)`` (m/s); None: not kept.
    denominator: float | None = None


def filter_gains(time_constant: Number, period: float, xp: Any) -> tuple[Number, Number]:
    """The gains of :class:`GroundSpeedFilter`: speed ``1 - p^2``, offset ``(1 - p)^2 / T``.

    ``p = exp(-T / tau)``: both poles of the discrete error dynamics
    ``z^2 - (2 - k_v - k_o T) z + (1 - k_v)`` at ``p``, the exact image of the critically
    damped ``(s + 1/tau)^2``, stable for every ``tau > 0`` and period. For ``T << tau`` the
    gains are ``2 T / tau`` and ``T / tau^2``; ``tau = 0`` follows the radar whenever it reads
    (gains 1 and 0).

    Parameters
    ----------
    time_constant : float or ndarray
        tau (s), >= 0.
    period : float
        Control period T (s).
    xp : module or class
        numpy or the float namespace.
    """
    positive = np.asarray(time_constant) > 0.0
    ratio = period / np.where(positive, time_constant, 1.0)  # T / tau
    # 1 - p^2 and (1 - p)^2 through expm1: no cancellation when T << tau. The math module's,
    # run by run: numpy's vectorised expm1 may differ in the last bit, and a batch lane must
    # compute what its run computes alone.
    speed_gain = np.where(positive, -per_element(math.expm1, -2.0 * ratio), 1.0)
    pole_gap = per_element(math.expm1, -ratio)  # p - 1
    # A product, not ** 2: a float's power and numpy's square can differ in the last bit.
    offset_gain = np.where(positive, pole_gap * pole_gap / period, 0.0)
    if xp is np:
        return speed_gain, offset_gain
    return float(speed_gain), float(offset_gain)  # once a run: a float state stays float


def ground_speed_step(
    speed: Number, offset: Number, last_accel: Number | None, ground_speed: Number,
    accel: Number, gains: tuple[Number, Number], period: float, xp: Any,
    grade_acceleration: Number = 0.0,
) -> tuple[Number, Number]:
    """One tick of the radar-accelerometer fusion: the new speed (m/s) and offset (m/s^2).

    The accelerometer less the slope's ``g sin(grade)`` and less its offset is integrated by
    the trapezoid rule from the last reading; the radar's innovation ``e = radar - predicted``
    (none when the radar reads NaN) corrects the speed by ``k_v e`` and the offset by
    ``-k_o e``; the speed never goes below 0.

    Parameters
    ----------
    speed, offset : float or ndarray
        Estimates so far (m/s, m/s^2).
    last_accel : float, ndarray or None
        The last tick's accelerometer reading; None at the first tick (nothing to integrate).
    ground_speed : float or ndarray
        Radar reading (m/s), NaN when none.
    accel : float or ndarray
        Accelerometer reading (m/s^2).
    gains : tuple
        :func:`filter_gains`.
    period : float
        Control period (s).
    xp : module or class
        numpy or the float namespace.
    grade_acceleration : float or ndarray
        ``g sin(grade)`` (m/s^2) of the controller's model of the ground; 0 on level ground.
    """
    speed_gain, offset_gain = gains
    if last_accel is None:
        predicted = speed
    else:
        predicted = speed + (0.5 * (last_accel + accel) - grade_acceleration - offset) * period
    innovation = ground_speed - predicted
    corrected = predicted + speed_gain * innovation
    new_offset = offset - offset_gain * innovation
    no_reading = xp.isnan(ground_speed)
    if _any(no_reading):  # on arrays, most ticks have a reading for every run: skip the where
        corrected = xp.where(no_reading, predicted, corrected)
        new_offset = xp.where(no_reading, offset, new_offset)
    return xp.maximum(corrected, 0.0), new_offset


class GroundSpeedFilter:
    """Radar-accelerometer fusion: ground speed and the accelerometer's offset.

    A second-order complementary filter (a steady-state Kalman filter of the states speed and
    offset): the accelerometer, less its estimated offset, is integrated (trapezoid rule over
    the control period); the radar's innovation ``e = radar - predicted`` corrects the speed
    and the offset by the gains of :func:`filter_gains`, which give the error a critically
    damped response of time constant tau (both discrete poles at ``exp(-T / tau)``).

    The offset is what the accelerometer reads beyond the vehicle's acceleration and the known
    slope's ``g sin(grade)``: its bias, and on a pitching hull ``g sin(pitch)``, which no model
    of the rigid plant foresees (and ``g sin(grade)`` too, were the slope not known). Left
    in, it biases the traction estimate ``H = M a + R`` and, through the law, the slip by
    ``offset (1 + i_d + b2 M) / (lam va)`` in braking (0.1 at 1 m/s for a 0.15 m/s^2 offset),
    ``offset (1 + (1 - i_d) b2 M) / (lam vt)`` in driving.
    While the radar has no reading (its dead band at low speed) the accelerometer alone carries
    the speed, with the last offset; the speed never goes below zero (forward motion only).

    The parameters and readings may be floats (one run) or arrays of one value per run.

    Parameters
    ----------
    time_constant : float or ndarray
        tau (s): the filter's response time; 0 follows the radar whenever it reads.
    period : float
        Control period T (s).
    initial_speed : float or ndarray
        Speed at t = 0 (m/s), known from the scenario's start.
    grade_acceleration : float or ndarray, optional
        ``g sin(grade)`` (m/s^2) of the ground as the controller knows it: the share of the
        reading that is the slope's, not the vehicle's acceleration nor an offset.
    """

    def __init__(self, time_constant: Number, period: float, initial_speed: Number,
                 grade_acceleration: Number = 0.0) -> None:
        self._xp = _ops(time_constant, initial_speed)
        self._gains = filter_gains(time_constant, period, self._xp)
        self._period = period
        self._grade_acceleration = grade_acceleration
        #: Estimated ground speed (m/s).
        self.speed = initial_speed
        #: Estimated accelerometer offset (m/s^2).
        self.offset: Number = 0.0
        self._last_accel: Number | None = None

    def update(self, ground_speed: Number, accel: Number) -> Number:
        """Fold in one tick's radar reading (NaN when none) and acceleration; return va (m/s)."""
        xp = self._xp
        if xp is not np and isinstance(ground_speed, np.ndarray):
            xp = self._xp = np  # a batch whose runs share the filter's parameters
        self.speed, self.offset = ground_speed_step(
            self.speed, self.offset, self._last_accel, ground_speed, accel, self._gains,
            self._period, xp, self._grade_acceleration)
        self._last_accel = accel
        return self.speed


def _from_accelerometer(slip: Number, accel: Number, resistance: Number, terrain: TerrainModel,
                        mass: Number) -> tuple[Number, Number]:
    # "acceleration": x1dot = a_meas - g sin(grade), H = M a_meas + R(va).
    return accel - terrain.grade_acceleration, mass * accel + resistance


def _from_terrain_model(slip: Number, accel: Number, resistance: Number, terrain: TerrainModel,
                        mass: Number) -> tuple[Number, Number]:
    # "model": H = H(i_meas, M g cos(grade)), x1dot = (H - R(va)) / M - g sin(grade).
    traction = terrain.traction(slip)
    return (traction - resistance) / mass - terrain.grade_acceleration, traction


#: Each estimator of :data:`~stctv_bullet.params.ESTIMATORS` (the names a scenario may give),
#: as ``(slip, accel, resistance, terrain, mass) -> (x1dot, H)``: the measured slip (-), the
#: accelerometer's reading less its offset (m/s^2), R(va) (N), the controller's terrain model
#: and mass (kg); x1dot in m/s^2, H in N. A new estimator is a function here and its name there
#: (a test holds the two lists equal). What it is given is a specific force: on a slope it
#: holds ``g sin(grade)``, which x1dot (eq. 2's acceleration) leaves out, so an estimator
#: subtracts ``terrain.grade_acceleration`` itself, as both here do. Each argument is a float
#: in a single run and an array of one value per run in the batch (as :class:`Estimate`'s
#: fields are): write it with operators and ``terrain.xp``, no ``if`` on a value. It is
#: stateless: an estimator that keeps state between ticks needs it kept both in
#: :class:`StateEstimator` and in the batch's loop (``batch._Group``).
ESTIMATE_FUNCTIONS: dict[str, Callable[..., tuple[Number, Number]]] = {
    "acceleration": _from_accelerometer,
    "model": _from_terrain_model,
}


def _estimate_function(method: str) -> Callable[..., tuple[Number, Number]]:
    try:
        return ESTIMATE_FUNCTIONS[method]
    except (KeyError, TypeError):
        raise ValueError(f"estimator must be one of {tuple(ESTIMATE_FUNCTIONS)}, "
                         f"not {method!r}") from None


def estimate_state(va: Number, omega_left: Number, omega_right: Number, accel: Number,
                   radius: Number, mass: Number, terrain: TerrainModel,
                   method: str | Mapping[str, np.ndarray]) -> Estimate:
    """The controller's estimate from the ground speed, the encoders and the accelerometer.

    Parameters
    ----------
    va : float or ndarray
        Ground speed as estimated (m/s).
    omega_left, omega_right : float or ndarray
        Encoder speeds (rad/s).
    accel : float or ndarray
        Accelerometer reading less its estimated offset (m/s^2); only the "acceleration"
        estimator uses it.
    radius, mass : float or ndarray
        Sprocket radius (m) and vehicle mass (kg) of the controller's model.
    terrain : TerrainModel
        The controller's model of the ground under the vehicle: the snow, and the slope's
        ``g sin(grade)``, which x1dot leaves out.
    method : str or mapping of str to ndarray of bool
        The estimator's name (:data:`ESTIMATE_FUNCTIONS`); for a batch mixing estimators,
        each name with the runs that take it (:func:`estimator_lanes`).

    Raises
    ------
    ValueError
        For a name that is not an estimator's.
    """
    vt = (omega_left + omega_right) * (0.5 * radius)
    abs_va = terrain.xp.abs(va)
    slip, denominator = terrain.slip_and_denominator(va, vt, abs_va)
    resistance = terrain.resistance(va, abs_va)
    if isinstance(method, str):
        x1dot, traction = _estimate_function(method)(slip, accel, resistance, terrain, mass)
    else:  # a batch mixing estimators: each run takes its own
        x1dot = traction = 0.0
        for name, lanes in method.items():
            x1dot_of, traction_of = _estimate_function(name)(slip, accel, resistance, terrain,
                                                             mass)
            x1dot = np.where(lanes, x1dot_of, x1dot)
            traction = np.where(lanes, traction_of, traction)
    return Estimate(va=va, vt=vt, slip=slip, accel=x1dot, traction=traction,
                    denominator=denominator)


def estimator_lanes(methods: Sequence[str]) -> str | dict[str, np.ndarray]:
    """The ``method`` of :func:`estimate_state` for a batch whose runs name ``methods``: the
    one name if they share it, else each name with its runs' mask.

    Raises
    ------
    ValueError
        For a name that is not an estimator's.
    """
    for method in methods:
        _estimate_function(method)
    names = np.asarray(methods)
    if len(set(methods)) == 1:
        return methods[0]
    return {name: names == name for name in ESTIMATE_FUNCTIONS if name in methods}


class StateEstimator:
    """Turns :class:`~stctv_bullet.sensors.Measurements` into an :class:`Estimate`.

    Parameters
    ----------
    method : str
        ``"acceleration"`` or ``"model"`` (module docstring).
    sensors : SensorParams
        With ``ideal = True`` the ground speed passes through unfiltered; the accelerometer's
        offset is estimated either way (on the multibody it is the pitch's g sin(pitch)).
        Its filter reads the start's quadrature error as an offset (the slip builds within
        milliseconds, faster than a trapezoid of two readings follows): ~2e-3 m/s^2 over the
        first 0.3 s of the shipped acceleration, 25 N of H, and S falls at 5.7/s there for
        lam = 8/s. A filter time of 1e9 s holds the offset at 0 and shows the law's own
        S' = -lam S on the paper's plant (tests/test_controller.py); on the multibody the
        offset is needed. (A radar gain of 1 for the ideal radar left 6e-5 m/s^2 at the start
        but learnt the pitch over 10 s: the multibody's slip error rms rose from 0.0029 to
        0.0074.)
    vehicle, terrain :
        The controller's model of the vehicle and the ground (:func:`believed_terrain`).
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
        _estimate_function(method)  # an unknown name stops here, not at the first tick
        self._method = method
        self._radius = vehicle.r
        self._mass = vehicle.mass
        self._terrain = TerrainModel(vehicle, terrain)
        # Ideal sensors read the radar exactly: the filter then only estimates the offset
        # (a pitching hull's gravity component is in an ideal accelerometer's reading too).
        self._ideal = sensors.ideal
        self._filter = GroundSpeedFilter(sensors.speed_filter_time, period, initial_speed,
                                         self._terrain.grade_acceleration)
        #: The last tick's estimate, and its accelerometer reading less offset (m/s^2).
        self._last: Estimate | None = None
        self._last_accel_reading = 0.0

    @property
    def terrain(self) -> TerrainModel:
        """The estimator's terrain model (shared with the controller's law)."""
        return self._terrain

    def update(self, meas: Measurements) -> Estimate:
        """Estimate the state from one tick's measurements."""
        f = self._filter
        va = f.update(meas.ground_speed, meas.accel)
        if self._ideal:
            va = meas.ground_speed
        self._last_accel_reading = accel = meas.accel - f.offset
        self._last = estimate_state(va, meas.omega_left, meas.omega_right, accel, self._radius,
                                    self._mass, self._terrain, self._method)
        return self._last

    def side_estimates(self, meas: Measurements) -> tuple[Estimate, Estimate]:
        """Each track's own estimate (left, right) at the tick :meth:`update` last took.

        The track speed and slip are that side's encoder's; the ground speed and the vehicle's
        acceleration x1dot are :meth:`update`'s, shared. H is what both tracks would pull at
        that side's slip, so that the law's ``b2 H`` stays each sprocket's share of it: the
        accelerometer's total (shared), or with the ``"model"`` estimator the terrain law at
        the side's slip. Encoder speeds enter as ``(w + w) r / 2``, the mean of two equal
        readings: bit for bit ``w r``, so with equal encoders both sides give exactly
        :meth:`update`'s estimate.
        """
        common = self._last
        if common is None:
            raise RuntimeError("side_estimates() needs an update() first")
        left, right = (replace(estimate_state(common.va, omega, omega, self._last_accel_reading,
                                              self._radius, self._mass, self._terrain,
                                              self._method), accel=common.accel)
                       for omega in (meas.omega_left, meas.omega_right))
        return left, right
