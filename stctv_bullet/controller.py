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

The law is a set of plain functions of a :class:`ControlLaw` (the run's constants): on floats
for one run, on arrays for a batch of runs (:mod:`stctv_bullet.batch`), where drive and brake,
controller on and off, and the slip target may differ from run to run. :class:`StctvController`
holds one run's boundary layer and estimator and calls them.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

import numpy as np

from .estimators import Estimate, StateEstimator, believed_terrain
from .params import ControllerParams, Scenario, TerrainParams, VehicleParams
from .plants.base import PlantDivergence
from .sensors import Measurements
from .terrain import Number, TerrainModel, _min_of, _ops, ops_for, peak_slip, per_element, \
    slip_denominator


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


def sliding_surface(slip: Number, slip_target: Number, va: Number, vt: Number) -> Number:
    """``S = (i - i_d) max(|va|, |vt|, v_floor)`` (m/s), the paper's eq. 1."""
    return (slip - slip_target) * slip_denominator(va, vt)


def saturation(x: Number) -> Number:
    """``sat(x)``: x inside [-1, 1], its sign outside."""
    xp = _ops(x)
    return xp.maximum(-1.0, xp.minimum(1.0, x))


class ControlLaw:
    """The constants of the STCTV law for one run, or arrays of them for a batch of runs.

    Parameters
    ----------
    params : ControllerParams
        Scalar, or an "array dataclass" with one value per run in numeric fields (``enabled``
        may be an array of bool; ``slip_target`` and ``estimator`` are not read here).
    vehicle : VehicleParams
        The controller's model of the vehicle (scalar or array dataclass).
    terrain : TerrainModel
        The controller's model of the snow (for the sprocket friction g2).
    driver_torque : float or ndarray
        The driver's demand (N m): negative brakes, per run.
    slip_target : float or ndarray
        i_d (-), resolved (:func:`resolve_slip_target`).
    period : float
        Control period (s).
    boundary_layer : bool
        True: the switching term is smoothed in the boundary layer; False: plain ``eta sgn(S)``.
    xp : module, optional
        ``numpy`` to work on arrays even when every parameter is a float (a batch of runs that
        differ in their initial state or seed only); chosen from the parameters by default.
    """

    def __init__(self, params: ControllerParams, vehicle: VehicleParams, terrain: TerrainModel,
                 driver_torque: Number, slip_target: Number, period: float,
                 boundary_layer: bool = True, xp: Any = None) -> None:
        if xp is None:
            xp = terrain.xp if terrain.xp is np else ops_for(params, vehicle, driver_torque,
                                                              slip_target)
        self.xp = xp
        self.terrain = terrain
        self.slip_target = i_d = slip_target
        self.boundary_layer = boundary_layer
        braking = driver_torque < 0.0
        self._braking = braking
        self.enabled = params.enabled
        b3 = vehicle.b3
        self.b2 = vehicle.b2
        self.inv_b3 = 1.0 / b3
        # g2 = Tw r / Jw = b3 Tw0 tanh(vt / 0.1)
        self.friction_rate = vehicle.friction_rate
        # Eq. 4 and 5 share one form, T = (c_a x1dot + g2 + b2 H) / b3 - c_s kbar sat(S/Phi):
        # drive c_a = 1/(1 - i_d), c_s = 1/((1 - i_d) b3); brake c_a = 1 + i_d, c_s = 1/b3.
        self.accel_gain = _plain(xp.where(braking, 1.0 + i_d, 1.0 / (1.0 - i_d)))
        self.switch_gain = _plain(xp.where(braking, 1.0 / b3, 1.0 / ((1.0 - i_d) * b3)))
        self.lam = params.lam
        self.eta = params.eta
        # Exact step of Phi' = eta - lam Phi over one period: Phi <- Phi decay + inflow, with
        # decay = exp(-lam T) and inflow = eta (1 - decay) / lam, which is eta T at lam = 0
        # (Phi' = eta). 1 - decay as -expm1(-lam T): exact however small lam T is.
        lam = params.lam
        layered = lam > 0.0
        self.layer_decay = _plain(xp.where(layered, per_element(math.exp, -lam * period), 1.0))
        self.layer_inflow = _plain(xp.where(
            layered,
            params.eta * -per_element(math.expm1, -lam * period) / xp.where(layered, lam, 1.0),
            params.eta * period))
        self.set_demand(driver_torque)
        self.release_speed = release_speed(params.brake_release_speed, braking, xp)
        # Every run driving with the controller on: the driver never takes over.
        self.always_active = (self.enabled is True
                              and not isinstance(self.release_speed, np.ndarray)
                              and self.release_speed == -math.inf)

    def set_demand(self, driver_torque: Number) -> None:
        """The driver's demand from now on (N m, per run), on the same side of zero as the
        first (``[driver] steps``): the bounds the law's command is held within."""
        xp = self.xp
        self.driver = driver_torque
        # Driver bounds: drive 0 <= T <= T_driver, brake T_driver <= T <= 0.
        self.lower = _plain(xp.where(self._braking, driver_torque, 0.0))
        self.upper = _plain(xp.where(self._braking, 0.0, driver_torque))


def release_speed(brake_release_speed: Number, braking: Any, xp: Any) -> Number:
    """The estimated ground speed (m/s) below which a braking driver's demand passes through
    (the anti-lock's hand-back); -inf, never, for a driving run. Per run, as ``braking``."""
    return _plain(xp.where(braking, brake_release_speed, -math.inf))


def _plain(x: Any) -> Any:
    """A 0-d array (what numpy's where gives for equal runs) as a Python number: cheaper."""
    if isinstance(x, np.ndarray) and x.ndim == 0:
        return x.item()
    return x


def advance_layer(phi: Number, law: ControlLaw) -> Number:
    """The boundary-layer thickness one control period later (m/s)."""
    return phi * law.layer_decay + law.layer_inflow


def control_torque(est: Estimate, phi: Number, law: ControlLaw) -> tuple[Number, Number]:
    """The unlimited STCTV torque (N m) and the sliding surface S (m/s) for an estimate.

    Parameters
    ----------
    est : Estimate
    phi : float or ndarray
        Boundary-layer thickness (m/s).
    law : ControlLaw
    """
    if est.denominator is None:
        s = sliding_surface(est.slip, law.slip_target, est.va, est.vt)
    else:  # eq. 1 with the estimator's max(|va|, |vt|, v_floor)
        s = (est.slip - law.slip_target) * est.denominator
    g2 = law.friction_rate * law.terrain.rest_fade(est.vt)
    if law.boundary_layer:
        kbar = law.lam * phi  # = eta - Phi'
        # A layer of zero thickness switches nothing (kbar = 0 there).
        if isinstance(phi, np.ndarray):  # a batch whose runs differ in eta, lam or phi0
            gain = law.switch_gain * kbar
            if _min_of(phi, axis=None) > 0.0:
                switching = gain * saturation(s / phi)
            else:
                inside = phi > 0.0
                switching = np.where(inside, gain * saturation(s / np.where(inside, phi, 1.0)),
                                     0.0)
        elif phi > 0.0:
            switching = (law.switch_gain * kbar) * saturation(s / phi)
        else:
            switching = 0.0
    else:
        switching = (law.switch_gain * law.eta) * law.xp.sign(s)
    equivalent = (law.accel_gain * est.accel + g2 + law.b2 * est.traction) * law.inv_b3
    # switching is already in torque units: c_s kbar sat(S/Phi) (or c_s eta sgn S).
    return equivalent - switching, s


def traction_control_active(va: Number, law: ControlLaw) -> Any:
    """Whether the law is on (bool, per run): it may then trim the driver's demand, and
    whether it did is :func:`law_sets_torque`.

    Off when disabled, and in braking below ``brake_release_speed`` of estimated ground speed
    (:func:`law_on_rows` says the same of a written run's rows).
    """
    if law.always_active:
        return True
    return law.enabled & (va >= law.release_speed)


def law_on_rows(scenario: Scenario, va_meas: np.ndarray) -> np.ndarray:
    """The rows of a run in which the law was on (:func:`traction_control_active`), from its
    estimated ground speed (the ``va_meas`` column): all of them in drive with the controller
    on, in braking those above ``brake_release_speed``, none with the controller off."""
    controller = scenario.controller
    if not controller.enabled:
        return np.zeros(len(va_meas), dtype=bool)
    return np.asarray(va_meas) >= release_speed(controller.brake_release_speed,
                                                scenario.braking, np)


def law_sets_torque(command: Number, law: ControlLaw, active: Any) -> Any:
    """Whether the law, not the driver's demand, set the bounded ``command`` (bool, per run).

    ``active`` is :func:`traction_control_active`. The law sets the torque only where it trims
    the demand: a law asking for at least the driver's torque (the slip below its target at
    part throttle or under a light brake) leaves the demand as it is, and such a row is the
    driver's. The metrics of the controlled rows (settling, the band, the slip error) leave it
    out: they judge how the controller held the slip, not a slip the driver never asked for.
    """
    if active is False:
        return False
    return active & (command != law.driver)


def bound_torque(torque: Number, va: Number, law: ControlLaw, active: Any = None) -> Number:
    """The command after the driver's bounds, the brake release and the on/off switch (N m).

    ``active`` is :func:`traction_control_active` if already known.
    """
    xp = law.xp
    torque = xp.maximum(xp.minimum(torque, law.upper), law.lower)
    if active is None:
        active = traction_control_active(va, law)
    if active is True:
        return torque
    return xp.where(active, torque, law.driver)


def per_side_caution(scenario: Scenario, engines: Collection[str]) -> str | None:
    """A one-line note when ``[controller] per_side`` can change nothing on ``engines``: the
    analytic plant has one track for both sides, so both sprockets get the same command (its
    run is the common command's, bit for bit, with four more columns). None otherwise."""
    if not (scenario.controller.per_side and scenario.controller.enabled):
        return None
    if "bullet" in engines:
        return None
    return ("[controller] per_side = true: the analytic engine's two tracks are one, so both "
            "sprockets get the same command (the bullet engine's tracks can differ)")


def non_finite_command(time: float, va: float, accel: float,
                       traction: float) -> PlantDivergence:
    """The error a run ends with when the law's torque command is not finite (at ``time``, s):
    an estimate gone wrong, named by its speed (m/s), acceleration (m/s^2) and traction (N)."""
    return PlantDivergence(time, f"non-finite torque command from the estimates va={va}, "
                                 f"accel={accel}, traction={traction}")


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
    #: Whether the law, rather than the driver's demand, set the command
    #: (:func:`law_sets_torque`; with ``per_side``, either sprocket's).
    active: bool = True
    #: With ``[controller] per_side``: each sprocket's command (left, right; N m), of which
    #: ``torque_cmd`` is the mean, and each track's own surface S (m/s). None otherwise.
    side_commands: tuple[float, float] | None = None
    side_surfaces: tuple[float, float] | None = None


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
        period = scenario.run.control_period
        self.slip_target = resolve_slip_target(p, v, scenario.terrain, scenario.driver.torque)
        self.estimator = StateEstimator(
            p.estimator, scenario.sensors, v, believed_terrain(p, scenario.terrain), period,
            scenario.initial.va,
        )
        self._law = ControlLaw(p, v, self.estimator.terrain, scenario.driver.torque,
                               self.slip_target, period, boundary_layer)
        self._phi = p.phi0
        #: Whether each sprocket gets its own command (``[controller] per_side``).
        self.per_side = p.per_side

    def set_demand(self, driver_torque: float) -> None:
        """The driver's demand from this tick on (N m): :meth:`ControlLaw.set_demand`."""
        self._law.set_demand(driver_torque)

    def law(self, est: Estimate) -> tuple[float, float]:
        """The unlimited STCTV torque (N m) and the surface S (m/s) for an estimate."""
        return control_torque(est, self._phi, self._law)

    def update(self, meas: Measurements) -> ControlOutput:
        """One control tick: estimate, apply the law, bound it by the driver's demand."""
        est = self.estimator.update(meas)
        phi = self._phi
        torque, s = control_torque(est, phi, self._law)
        self._phi = advance_layer(phi, self._law)
        active = traction_control_active(est.va, self._law)
        torque = bound_torque(torque, est.va, self._law, active)
        if not self.per_side:
            return ControlOutput(torque_cmd=torque, s=s, phi=phi, estimate=est,
                                 active=bool(law_sets_torque(torque, self._law, active)))
        # The same law on each track's own estimate, in the same boundary layer: the layer's
        # thickness does not depend on S, so one layer serves both surfaces.
        commands, surfaces = [], []
        for side in self.estimator.side_estimates(meas):
            side_torque, side_s = control_torque(side, phi, self._law)
            commands.append(bound_torque(side_torque, est.va, self._law, active))
            surfaces.append(side_s)
        trims = any(law_sets_torque(command, self._law, active) for command in commands)
        return ControlOutput(torque_cmd=0.5 * (commands[0] + commands[1]), s=s, phi=phi,
                             estimate=est, active=trims,
                             side_commands=(commands[0], commands[1]),
                             side_surfaces=(surfaces[0], surfaces[1]))
