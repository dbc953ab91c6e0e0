"""The paper's two-state longitudinal model (eq. 2-3), integrated by fixed-step RK4.

    d(va)/dt = (H - R(va)) / M
    d(vt)/dt = -Tw(vt) r / Jw - r^2 / (2 Jw) H + r / Jw T

``H`` is the total traction of both tracks, ``T`` the net torque on ONE sprocket and ``Jw`` one
side's inertia referred to its sprocket (PHYSICS section 2). Both sides are alike in this model:
the plant drives them with the mean of the two torques it is given.
"""

from __future__ import annotations

import math

from ..params import Scenario
from ..terrain import motion_resistance, slip_ratio, sprocket_friction, tractive_force
from .base import PlantDivergence, PlantState


class AnalyticPlant:
    """Eq. 2-3 of the paper with a brake that can lock a track but never spin it backwards.

    Parameters
    ----------
    scenario : Scenario
        Vehicle, terrain, initial speeds and the physics step ``scenario.run.dt``.
    """

    extra_units: dict[str, str] = {}

    def __init__(self, scenario: Scenario) -> None:
        self._scenario = scenario
        self._vehicle = scenario.vehicle
        self._terrain = scenario.terrain
        self._dt = scenario.run.dt
        self._weight = scenario.vehicle.weight
        self._state = (0.0, 0.0, 0.0, 0.0)  # va, vt, distance, sprocket angle
        self._time = 0.0
        self._steps = 0

    def derivatives(
        self, va: float, vt: float, torque: float
    ) -> tuple[float, float, float, float]:
        """Right-hand side of eq. 2-3 and the kinematics: (va', vt', distance', angle').

        A negative (braking) torque on a track at rest holds it there instead of reversing it.
        """
        v = self._vehicle
        traction = tractive_force(slip_ratio(va, vt), self._weight, v, self._terrain)
        resistance = motion_resistance(va, v, self._terrain, self._weight)
        dva = (traction - resistance) / v.mass
        dvt = (
            -sprocket_friction(vt, v) * v.r / v.jw
            - v.r * v.r / (2.0 * v.jw) * traction
            + v.r / v.jw * torque
        )
        if torque < 0.0 and vt <= 0.0 and dvt < 0.0:
            dvt = 0.0
        return dva, dvt, va, vt / v.r

    def reset(self) -> PlantState:
        """Start from the scenario's initial speeds; return that state."""
        init = self._scenario.initial
        self._state = (init.va, init.vt, 0.0, 0.0)
        self._time = 0.0
        self._steps = 0
        return self._report(init.torque)

    def advance(self, torque_left: float, torque_right: float, steps: int) -> PlantState:
        """Hold the mean of the two torques (N m) over ``steps`` RK4 steps of ``dt``."""
        torque = 0.5 * (torque_left + torque_right)
        h = self._dt
        f = self.derivatives
        va, vt, dist, angle = self._state
        for _ in range(steps):
            k1 = f(va, vt, torque)
            k2 = f(va + 0.5 * h * k1[0], vt + 0.5 * h * k1[1], torque)
            k3 = f(va + 0.5 * h * k2[0], vt + 0.5 * h * k2[1], torque)
            k4 = f(va + h * k3[0], vt + h * k3[1], torque)
            w = h / 6.0
            va += w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            vt += w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            dist += w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            angle += w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            if torque < 0.0 and vt < 0.0:
                vt = 0.0  # the brake holds the track; it cannot drive it backwards
            self._steps += 1
        self._time = self._steps * h
        self._state = (va, vt, dist, angle)
        if not all(math.isfinite(x) for x in self._state):
            raise PlantDivergence(self._time, f"non-finite state va={va}, vt={vt}")
        return self._report(torque)

    def _report(self, torque: float) -> PlantState:
        va, vt, dist, angle = self._state
        v = self._vehicle
        traction = tractive_force(slip_ratio(va, vt), self._weight, v, self._terrain)
        resistance = motion_resistance(va, v, self._terrain, self._weight)
        return PlantState(
            t=self._time,
            va=va,
            vt_left=vt,
            vt_right=vt,
            theta_left=angle,
            theta_right=angle,
            accel=(traction - resistance) / v.mass,
            traction=traction,
            resistance=resistance,
            distance=dist,
        )

    def close(self) -> None:
        """Nothing to release."""
