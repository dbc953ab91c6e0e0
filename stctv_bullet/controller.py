"""STCTV: the paper's sliding-mode traction controller (eq. 1, 4, 5 and the boundary layer).

Sliding surface (eq. 1, unified slip of PHYSICS section 1)::

    S = (i - i_d) max(|va|, |vt|, v_floor)      driving: (1 - i_d) vt - va;  braking: vt - (1 + i_d) va

Control laws with b2 = r^2/(2 Jw), b3 = r/Jw, g2 = Tw r/Jw::

    acceleration (eq. 4):  T = [x1dot/(1 - i_d) + g2 + b2 H]/b3 - kbar/((1 - i_d) b3) sat(S/Phi)
    braking      (eq. 5):  T = [(1 + i_d) x1dot + g2 + b2 H]/b3 - kbar/b3 sat(S/Phi)

Boundary layer (Slotine's time-varying thickness, in the units of S; PHYSICS section 8 errata):
``Phi' + lam Phi = eta``, ``kbar = eta - Phi' = lam Phi``. Inside the layer this gives
``S' = -lam S``; with the plain switching term ``eta sgn(S)`` it gives ``S' = -eta sgn(S)``.

The controller only lowers what the driver asks for: in drive ``0 <= T <= T_driver`` (it trims
the engine torque), in braking ``T_driver <= T <= 0`` (it releases the brake).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .estimators import Estimate, StateEstimator
from .params import ControllerParams, Scenario, TerrainParams, VehicleParams
from .sensors import Measurements
from .terrain import peak_slip, slip_denominator, sprocket_friction


def resolve_slip_target(params: ControllerParams, vehicle: VehicleParams,
                        terrain: TerrainParams, driver_torque: float) -> float:
    """The desired slip i_d (-): the number given, or the terrain's peak with the driver's sign.

    Parameters
    ----------
    params : ControllerParams
        ``slip_target`` is a number in (-1, 1) or ``"peak"``.
    vehicle, terrain :
        For the peak slip of the tractive force.
    driver_torque : float
        Sign of the driver's demand (N m): negative means braking.
    """
    if params.slip_target == "peak":
        peak = peak_slip(vehicle, terrain)
        return -peak if driver_torque < 0.0 else peak
    return float(params.slip_target)


def sliding_surface(slip: float, slip_target: float, va: float, vt: float) -> float:
    """``S = (i - i_d) max(|va|, |vt|, v_floor)`` (m/s), the paper's eq. 1."""
    return (slip - slip_target) * slip_denominator(va, vt)


def saturation(x: float) -> float:
    """``sat(x)``: x inside [-1, 1], its sign outside."""
    return max(-1.0, min(1.0, x))


@dataclass(frozen=True)
class ControlOutput:
    """One tick of the controller: its command and what it based it on."""

    #: Torque command per sprocket before the actuator (N m).
    torque_cmd: float
    #: Sliding surface S (m/s).
    s: float
    #: Boundary-layer thickness Phi (m/s).
    phi: float
    #: The estimate the law used.
    estimate: Estimate


class StctvController:
    """The STCTV law with its boundary layer, driver limits and estimator.

    Parameters
    ----------
    scenario : Scenario
        Controller, vehicle, terrain, sensor and driver parameters, and the control period.
    boundary_layer : bool
        True (default) smooths the switching term in the time-varying layer; False uses the
        plain ``eta sgn(S)`` switching of eq. 4-5 (for tests of the reaching law).
    """

    def __init__(self, scenario: Scenario, boundary_layer: bool = True) -> None:
        p = scenario.controller
        v = scenario.vehicle
        self._params = p
        self._vehicle = v
        self._driver = scenario.driver.torque
        self._braking = scenario.driver.torque < 0.0
        self._period = scenario.run.control_period
        self._boundary_layer = boundary_layer
        self.slip_target = resolve_slip_target(p, v, scenario.terrain, scenario.driver.torque)
        self._b2 = v.r * v.r / (2.0 * v.jw)
        self._b3 = v.r / v.jw
        self._phi = p.phi0
        # Exact step of Phi' = eta - lam Phi over one control period.
        self._phi_decay = math.exp(-p.lam * self._period)
        self.estimator = StateEstimator(
            p.estimator, scenario.sensors, v, scenario.terrain, self._period, scenario.initial.va
        )

    def _advance_layer(self) -> None:
        p = self._params
        if p.lam > 0.0:
            steady = p.eta / p.lam
            self._phi = steady + (self._phi - steady) * self._phi_decay
        else:
            self._phi += p.eta * self._period

    def law(self, est: Estimate) -> tuple[float, float]:
        """The unlimited STCTV torque (N m) and the surface S (m/s) for an estimate."""
        p = self._params
        i_d = self.slip_target
        s = sliding_surface(est.slip, i_d, est.va, est.vt)
        g2 = sprocket_friction(est.vt, self._vehicle) * self._b3
        if self._boundary_layer:
            kbar = p.lam * self._phi  # = eta - Phi'
            switching = kbar * (saturation(s / self._phi) if self._phi > 0.0 else 0.0)
        else:
            switching = p.eta * (1.0 if s > 0.0 else -1.0 if s < 0.0 else 0.0)
        b3 = self._b3
        if self._braking:
            equivalent = ((1.0 + i_d) * est.accel + g2 + self._b2 * est.traction) / b3
            return equivalent - switching / b3, s
        equivalent = (est.accel / (1.0 - i_d) + g2 + self._b2 * est.traction) / b3
        return equivalent - switching / ((1.0 - i_d) * b3), s

    def update(self, meas: Measurements) -> ControlOutput:
        """One control tick: estimate, apply the law, bound it by the driver's demand."""
        p = self._params
        est = self.estimator.update(meas)
        torque, s = self.law(est)
        phi = self._phi
        self._advance_layer()
        driver = self._driver
        if not p.enabled:
            torque = driver
        elif self._braking:
            if est.va < p.brake_release_speed:
                torque = driver
            else:
                torque = min(max(torque, driver), 0.0)
        else:
            torque = max(min(torque, driver), 0.0)
        return ControlOutput(torque_cmd=torque, s=s, phi=phi, estimate=est)
