"""The paper's two-state longitudinal model (eq. 2-3), integrated by fixed-step RK4.

    d(va)/dt = (H - R(va)) / M - g sin(grade)
    d(vt)/dt = -Tw(vt) r / Jw - r^2 / (2 Jw) H + r / Jw T

``H`` is the total traction of both tracks, ``T`` the net torque on ONE sprocket and ``Jw`` one
side's inertia referred to its sprocket (PHYSICS section 2). The grade's term is zero on the
paper's level ground; on a slope the ground also carries only M g cos(grade), which H and the
compaction resistance take (``terrain.normal_load``; on both presets the sinkage is at the
snow's depth and the compaction does not change, and the running gear's resistance is per
tonne of mass). Both sides are alike in this model:
the plant drives them with the mean of the two torques it is given. Where the ground changes
ahead (``[terrain_change]``), H and R are those of the contact across the boundary at the
distance travelled (``terrain.TerrainCrossing``), which the integration carries as a state.

The model is a few plain functions (:func:`plant_forces`, :func:`plant_rates`, :func:`rk4_step`)
that work on floats for one run and on numpy arrays for a batch of runs
(:mod:`stctv_bullet.batch`): one copy of the dynamics, whatever the number of runs.
:class:`AnalyticPlant` holds one run's state and calls them.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from ..params import REST_SMOOTHING_SPEED, Scenario, TerrainChange, VehicleParams
from ..terrain import (
    FADE_SATURATED_SPEED,
    Number,
    TerrainCrossing,
    TerrainModel,
    TerrainParams,
    _denominator,
)
from .base import PlantDivergence, PlantState

#: Slip (-) at which the traction curve's slope at the origin is sampled.
SLOPE_PROBE_SLIP = 1.0e-6


class PlantModel:
    """The constants of eq. 2-3 for one run, or arrays of them for a batch.

    Parameters
    ----------
    vehicle : VehicleParams
        Scalar or "array dataclass" (fields of one value per run).
    terrain : TerrainParams
        Likewise.
    xp : module, optional
        ``numpy`` to work on arrays even when every parameter is a float.
    terrain_change : TerrainChange, optional
        A second ground ahead (scalar, or with arrays of one value per run); None: the same
        ground throughout.

    Attributes
    ----------
    terrain : TerrainModel
        Traction, resistance and friction of this vehicle on this snow (on the ground at the
        start, where the ground changes).
    crossing : TerrainCrossing or None
        Traction and resistance across the change of ground, None without one.
    xp : module or class
        numpy or the float namespace.
    mass : float or ndarray
        M (kg).
    r : float or ndarray
        Sprocket radius (m).
    b2 : float or ndarray
        ``r^2 / (2 Jw)`` (1/kg): how the traction of both tracks slows one sprocket.
    b3 : float or ndarray
        ``r / Jw`` (1/(kg m)): how one sprocket's torque speeds its track up.
    grade_acceleration : float or ndarray
        ``g sin(grade)`` (m/s^2): how the slope slows the vehicle (0 on level ground).
    slip_stiffness : float or ndarray
        dH/di at zero slip (N), the traction curve's steepest slope; where the ground
        changes, the larger of the two grounds' (:meth:`slip_stiffness_at`: where the
        contact is).
    drag_stiffness : float or ndarray
        ``2 (0.5 rho Cd A) / M`` (1/m): the air drag's stiffness per unit speed.
    """

    __slots__ = ("terrain", "crossing", "xp", "mass", "r", "b2", "b3", "grade_acceleration",
                 "slip_stiffness", "inverse_inertia", "drag_stiffness", "fade_stiffness",
                 "friction_stiffness", "_friction_rate", "_stiffness_before",
                 "_stiffness_after")

    def __init__(self, vehicle: VehicleParams, terrain: TerrainParams, xp: Any = None,
                 terrain_change: TerrainChange | None = None) -> None:
        if terrain_change is None:
            self.crossing = None
            self.terrain = TerrainModel(vehicle, terrain, xp=xp)
        else:
            self.crossing = TerrainCrossing(vehicle, terrain, terrain_change.terrain,
                                            terrain_change.distance, xp=xp)
            self.terrain = self.crossing.before
        self.xp = self.terrain.xp
        self.mass = vehicle.mass
        self.r = vehicle.r
        self.b2 = vehicle.b2
        self.b3 = vehicle.b3
        self.grade_acceleration = self.terrain.grade_acceleration
        # Tw(vt) r / Jw = b3 Tw0 tanh(vt / 0.1): the tanh factor from the terrain module.
        self._friction_rate = vehicle.friction_rate
        #: dH/di at zero slip (N), the traction curve's steepest slope (it is concave beyond).
        probe = SLOPE_PROBE_SLIP if self.xp is not np else np.full(
            np.shape(self.terrain.weight) or (1,), SLOPE_PROBE_SLIP)
        self.slip_stiffness = self.terrain.traction(probe) / SLOPE_PROBE_SLIP
        if self.crossing is not None:
            # Across the boundary the slope lies between the two grounds' (a sum of pieces);
            # slip_stiffness is the most it is anywhere, slip_stiffness_at where it is.
            self._stiffness_before = self.slip_stiffness
            self._stiffness_after = self.crossing.after.traction(probe) / SLOPE_PROBE_SLIP
            self.slip_stiffness = self.xp.maximum(self._stiffness_before,
                                                  self._stiffness_after)
        #: d(drag / M)/d|va| per unit speed, 2 (0.5 rho Cd A) / M (1/m): the drag's stiffness,
        #: |va| times this, which only a very light vehicle with a large front feels.
        self.drag_stiffness = 2.0 * self.terrain.drag_coefficient / self.mass
        #: ``1/M + r^2 / (2 Jw)`` (1/kg): how a traction change moves track and vehicle apart.
        self.inverse_inertia = 1.0 / self.mass + self.b2
        #: The steepest rate (1/s) of the sprocket friction's fade-in at rest, ``Tw0 r / Jw /
        #: 0.1 m/s``, and with the resistance's, ``R_rest / M / 0.1 m/s``, beside it: 6 1/s for
        #: the M113 beside the traction's 3 378; what a stiff friction (Tw0 = 1e8 N m) needs
        #: substeps for.
        self.friction_stiffness = self._friction_rate / REST_SMOOTHING_SPEED
        self.fade_stiffness = ((self.terrain.resistance_at_rest / self.mass + self._friction_rate)
                               / REST_SMOOTHING_SPEED)

    def slip_stiffness_at(self, distance: Number | None) -> Number:
        """dH/di at zero slip (N) of the ground under the contact after travelling
        ``distance`` (m): the old ground's before the boundary, the new one's past it, the
        larger of the two across; :attr:`slip_stiffness` where the ground does not change or
        the distance is None (anywhere)."""
        crossing = self.crossing
        if crossing is None or distance is None:
            return self.slip_stiffness
        on_new = crossing.on_new_ground(distance)
        if self.xp is not np:
            if on_new <= 0.0:
                return self._stiffness_before
            return self._stiffness_after if on_new >= crossing.length else self.slip_stiffness
        return np.where(on_new <= 0.0, self._stiffness_before,
                        np.where(on_new >= crossing.length, self._stiffness_after,
                                 self.slip_stiffness))

    def drive_rate(self, torque: Number) -> Number:
        """``r T / Jw`` (m/s^2): the track acceleration one sprocket's torque gives."""
        return self.b3 * torque


#: What :func:`plant_forces` returns: traction H (N), resistance R (N), sprocket-friction rate
#: ``Tw r / Jw`` (m/s^2) and the slip they were computed at (-).
Forces = tuple[Number, Number, Number, Number]


def plant_forces(va: Number, vt: Number, distance: Number, model: PlantModel) -> Forces:
    """The state-dependent terms of eq. 2-3 at (va, vt) after travelling ``distance`` (m):
    ``(H, R, Tw r / Jw, slip)``; the distance matters only where the ground changes.

    Shared by the integrator and the plant's report: the report's forces are the next step's
    first RK4 stage, and its slip is the trajectory's.
    """
    tm = model.terrain
    abs_va = model.xp.abs(va)
    slip = tm.slip_and_denominator(va, vt, abs_va)[0]
    friction = model._friction_rate * tm.rest_fade(vt)
    crossing = model.crossing
    if crossing is None:
        return tm.traction(slip), tm.resistance(va, abs_va), friction, slip
    return (crossing.traction(slip, distance), crossing.resistance(va, abs_va, distance),
            friction, slip)


def plant_rates(vt: Number, forces: Forces, drive: Number, holding: Any,
                model: PlantModel) -> tuple[Number, Number]:
    """Right-hand side of eq. 2-3: ``(va', vt')`` (m/s^2).

    Parameters
    ----------
    vt : float or ndarray
        Track speed (m/s).
    forces : tuple
        :func:`plant_forces` at this state.
    drive : float or ndarray
        ``r T / Jw`` (m/s^2), :meth:`PlantModel.drive_rate`.
    holding : bool, ndarray of bool or None
        Where the torque brakes (T < 0): there a track at rest is held instead of spun
        backwards. None or False when no run brakes (skips the test).
    model : PlantModel
    """
    # The accelerometer's specific force less the slope's pull, which it does not feel.
    dva = vehicle_acceleration(forces, model) - model.grade_acceleration
    dvt = drive - forces[2] - model.b2 * forces[0]
    if holding is not None and holding is not False:
        dvt = model.xp.where(holding & (vt <= 0.0) & (dvt < 0.0), 0.0, dvt)
    return dva, dvt


def rk4_step(
    va: Number, vt: Number, distance: Number, angle: Number, drive: Number, holding: Any,
    h: float, model: PlantModel, forces: Forces | None = None,
) -> tuple[Number, Number, Number, Number]:
    """One classical RK4 step of (va, vt, distance, sprocket angle) under a held torque.

    Parameters
    ----------
    va, vt, distance, angle : float or ndarray
        State: speeds (m/s), distance (m), sprocket angle (rad).
    drive, holding :
        As for :func:`plant_rates`.
    h : float
        Step (s).
    model : PlantModel
    forces : tuple, optional
        :func:`plant_forces` at the starting state, if already known.

    Returns
    -------
    tuple
        The state after the step; a braked track that would reverse stops at 0 instead.
    """
    half = 0.5 * h
    if forces is None:
        forces = plant_forces(va, vt, distance, model)
    # The stages' distances (distance' = va) matter only where the ground changes.
    changes = model.crossing is not None
    a1, b1 = plant_rates(vt, forces, drive, holding, model)
    va2 = va + half * a1
    vt2 = vt + half * b1
    d2 = distance + half * va if changes else distance
    a2, b2 = plant_rates(vt2, plant_forces(va2, vt2, d2, model), drive, holding, model)
    va3 = va + half * a2
    vt3 = vt + half * b2
    d3 = distance + half * va2 if changes else distance
    a3, b3 = plant_rates(vt3, plant_forces(va3, vt3, d3, model), drive, holding, model)
    va4 = va + h * a3
    vt4 = vt + h * b3
    d4 = distance + h * va3 if changes else distance
    a4, b4 = plant_rates(vt4, plant_forces(va4, vt4, d4, model), drive, holding, model)
    w = h / 6.0
    # y + h/6 (k1 + 2 k2 + 2 k3 + k4) for the speeds, and for distance' = va, angle' = vt / r
    # with the same stages, whose sum va + 2 va2 + 2 va3 + va4 is 6 va + h (a1 + a2 + a3):
    # the partial sums are shared.
    a23 = a2 + a3
    a123 = a1 + a23
    b23 = b2 + b3
    b123 = b1 + b23
    va_new = va + w * (a123 + a23 + a4)
    vt_new = vt + w * (b123 + b23 + b4)
    distance = distance + h * va + (h * w) * a123
    angle = angle + (h * vt + (h * w) * b123) / model.r
    if holding is not None and holding is not False:
        # the brake holds the track; it cannot drive it backwards
        vt_new = model.xp.where(holding & (vt_new < 0.0), 0.0, vt_new)
    return va_new, vt_new, distance, angle


#: Largest |lambda h| an RK4 step is given (-); RK4 is stable on the real axis up to 2.785.
RK4_STABLE_STEP = 2.0


def stable_substeps(va: Number, vt: Number, h: float, model: PlantModel,
                    distance: Number | None = None) -> Number:
    """How many equal RK4 substeps the step ``h`` needs to stay stable at (va, vt) (>= 1).

    Near rest the slip is referred to the 0.1 m/s floor and the traction is stiff: the relative
    speed of track and vehicle relaxes at ``lambda = (dH/di / D) (1/M + b2)``, D = max(|va|,
    |vt|, 0.1 m/s), with dH/di at most its value at zero slip. On frozen snow ``lambda`` is
    3 378 1/s at rest: beyond a 1 ms step's reach (|lambda h| = 3.38 > 2.785), where RK4 rings
    in a limit cycle that holds a vehicle at rest whatever the torque. Each substep is kept
    within |lambda h| <= :data:`RK4_STABLE_STEP`, so a 1 ms step takes two substeps below
    D = 0.169 m/s and one, the plain fixed-step RK4, from there on. The air drag's own
    rate ``2 (0.5 rho Cd A) |va| / M`` is added (an upper bound of the sum's): 5e-2 1/s for
    the M113 at 100 m/s, 1e4 1/s for a 10 kg vehicle with 100 m^2 of front, which it needs;
    and the steepest rate of the resistance's and the friction's fade-in at rest,
    :attr:`PlantModel.fade_stiffness`: 6 1/s for the M113, 1e5 1/s for 3e6 N m of friction.
    Where the ground changes, dH/di is that of the ground under the contact after
    ``distance`` (m; :meth:`PlantModel.slip_stiffness_at`; None: the stiffer of the two).
    """
    xp = model.xp
    abs_va, abs_vt = xp.abs(va), xp.abs(vt)
    denominator = _denominator(abs_va, abs_vt, xp)
    rate = (model.slip_stiffness_at(distance) / denominator * model.inverse_inertia
            + model.drag_stiffness * abs_va)
    # The fades are flat (tanh exactly 1) from FADE_SATURATED_SPEED on: their stiffness
    # counts below it only (3e6 N m of friction took 48 substeps a step at 10 m/s).
    slow = xp.minimum(abs_va, abs_vt) < FADE_SATURATED_SPEED
    if xp is np:
        rate = rate + np.where(slow, model.fade_stiffness, 0.0) if slow.any() else rate
    elif slow:
        rate = rate + model.fade_stiffness
    if xp is np:
        return np.maximum(np.ceil(rate * h / RK4_STABLE_STEP), 1.0)
    substeps = rate * h / RK4_STABLE_STEP
    if not substeps < math.inf:  # overflowed (NaN too): no count of substeps is enough
        return math.inf
    return max(math.ceil(substeps), 1)


def substeps_at_rest(vehicle: VehicleParams, terrain: TerrainParams, h: float) -> float:
    """:func:`stable_substeps` at rest, the most a step ``h`` (s) of this vehicle ever needs;
    ``inf`` where the stiffness overflows a float (a vehicle of 3e305 kg, say), for a check
    to refuse rather than a count to round."""
    return float(stable_substeps(0.0, 0.0, h, PlantModel(vehicle, terrain)))


def stable_rk4_step(
    va: Number, vt: Number, distance: Number, angle: Number, drive: Number, holding: Any,
    h: float, model: PlantModel, forces: Forces | None = None,
) -> tuple[Number, Number, Number, Number]:
    """:func:`rk4_step` over ``h``, cut into :func:`stable_substeps` equal substeps per run.

    On arrays every run takes its own number of substeps of its own length (the others keep
    their state meanwhile), so each run of a batch computes exactly what it computes alone.
    """
    n = stable_substeps(va, vt, h, model, distance)
    if model.xp is not np:
        if n == 1:
            return rk4_step(va, vt, distance, angle, drive, holding, h, model, forces)
        state = (va, vt, distance, angle)
        for k in range(n):
            state = rk4_step(*state, drive, holding, h / n, model, forces if k == 0 else None)
        return state
    most = int(np.max(n))
    if most == 1:
        return rk4_step(va, vt, distance, angle, drive, holding, h, model, forces)
    sub = h / n
    state = (va, vt, distance, angle)
    for k in range(most):
        new = rk4_step(*state, drive, holding, sub, model, forces if k == 0 else None)
        going = k < n
        state = tuple(np.where(going, x_new, x) for x_new, x in zip(new, state))
    return state


def integrate(
    va: Number, vt: Number, distance: Number, angle: Number, drive: Number, holding: Any,
    h: float, steps: int, model: PlantModel, forces: Forces | None = None,
) -> tuple[Number, Number, Number, Number]:
    """``steps`` :func:`stable_rk4_step` of ``h`` with the drive held: one control period.

    ``forces`` are those at the starting state, if known (the first stage reuses them).
    """
    state = (va, vt, distance, angle)
    for step in range(steps):
        state = stable_rk4_step(*state, drive, holding, h, model, forces if step == 0 else None)
    return state


def non_finite_state(time: float, va: float, vt: float) -> PlantDivergence:
    """The error a run ends with when its state is no longer finite (at ``time``, s)."""
    return PlantDivergence(time, f"non-finite state va={va}, vt={vt}")


def vehicle_acceleration(forces: Forces, model: PlantModel) -> Number:
    """``(H - R) / M`` (m/s^2): the specific force the accelerometer feels; on level ground
    eq. 2's acceleration, on a slope that plus ``g sin(grade)``."""
    return (forces[0] - forces[1]) / model.mass


class AnalyticPlant:
    """Eq. 2-3 of the paper with a brake that can lock a track but never spin it backwards.

    Parameters
    ----------
    scenario : Scenario
        Vehicle, terrain, initial speeds and the physics step ``scenario.run.dt``.
    """

    extra_units: ClassVar[dict[str, str]] = {}
    extra_descriptions: ClassVar[dict[str, str]] = {}
    #: The forces of a state are those at the state (eq. 2-3 evaluated there).
    forces_are_period_means = False

    def __init__(self, scenario: Scenario) -> None:
        self._scenario = scenario
        self.model = PlantModel(scenario.vehicle, scenario.terrain,
                                terrain_change=scenario.terrain_change)
        self._dt = scenario.run.dt
        self._state = (0.0, 0.0, 0.0, 0.0)  # va, vt, distance, sprocket angle
        self._forces: Forces | None = None  # at the current state
        self._time = 0.0
        self._steps = 0

    def reset(self) -> PlantState:
        """Start from the scenario's initial speeds; return that state."""
        init = self._scenario.initial
        self._state = (init.va, init.vt, 0.0, 0.0)
        self._forces = None
        self._time = 0.0
        self._steps = 0
        return self._report(init.torque)

    def advance(self, torque_left: float, torque_right: float, steps: int) -> PlantState:
        """Hold the mean of the two torques (N m) over ``steps`` RK4 steps of ``dt``."""
        torque = 0.5 * (torque_left + torque_right)
        m = self.model
        h = self._dt
        drive = m.drive_rate(torque)
        holding = torque < 0.0
        va, vt, dist, angle = self._state = integrate(*self._state, drive, holding, h, steps, m,
                                                      self._forces)
        self._steps += steps
        self._time = self._steps * h
        if not (math.isfinite(va) and math.isfinite(vt) and math.isfinite(dist)
                and math.isfinite(angle)):
            raise non_finite_state(self._time, va, vt)
        return self._report(torque)

    def _report(self, torque: float) -> PlantState:
        va, vt, dist, angle = self._state
        m = self.model
        forces = self._forces = plant_forces(va, vt, dist, m)
        return PlantState(
            t=self._time,
            va=va,
            vt_left=vt,
            vt_right=vt,
            theta_left=angle,
            theta_right=angle,
            accel=vehicle_acceleration(forces, m),
            traction=forces[0],
            resistance=forces[1],
            distance=dist,
        )

    def close(self) -> None:
        """Nothing to release."""
