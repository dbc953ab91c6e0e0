"""Transient (relaxation-length) slip of a track: the low-speed cure for force chatter.

A track's shear force follows its slip only after the track has moved over a relaxation length
``sigma``, as a tyre's force follows its slip in tyre models (Pacejka, *Tire and Vehicle
Dynamics*, 3rd ed., ch. 7-8). Per side the slip state ``kappa`` obeys

    sigma * d(kappa)/dt + max(|va|, |vt|, v_floor) * kappa = vt - va

whose steady state is exactly the unified slip ``terrain.slip_ratio(va, vt)`` (PHYSICS section 1).
Near rest the kinematic slip ``(vt - va) / v_floor`` is ten times as sensitive to the speeds as at
1 m/s; applied step by step from the last step's speeds it makes the force alternate between 0
and twice its value (ENGINE_NOTES). The state caps that sensitivity at ``dt / sigma``.

At rest the state is a spring: the track (inertia Jw / r^2) on the ground's shear stiffness
C / sigma (C = dH/dkappa of one side) rings at ``omega = sqrt(C / (sigma m))`` ~ 80 rad/s, with a
damping ratio that only grows with speed as ``v / (2 sigma omega)``. As in Pacejka's low-speed
treatment, the force uses a damped slip ``kappa + tau_d w(v) d(kappa)/dt`` with ``tau_d = 2 /
omega`` (critical damping at rest) faded out by ``w(v) = (1 + cos(pi v / v_low)) / 2`` below
``v_low``; the term vanishes in steady state, so the steady force is still ``H(slip_ratio)``.
"""

from __future__ import annotations

import math

from ...params import Scenario
from ...terrain import slip_denominator
from ..analytic import PlantModel


def relaxed_slip_step(kappa: float, va: float, vt: float, dt: float, sigma: float) -> float:
    """One backward-Euler step of the transient-slip equation (-).

    ``kappa_new = (sigma kappa + dt (vt - va)) / (sigma + dt D)``, ``D = max(|va|, |vt|, v_floor)``:
    unconditionally stable (any ``dt``), it returns the steady-state slip when ``sigma = 0`` and
    keeps a constant-speed slip fixed.

    Parameters
    ----------
    kappa : float
        Slip state before the step (-).
    va : float
        Ground speed of the track's side along the heading (m/s).
    vt : float
        Track speed r omega (m/s).
    dt : float
        Step (s).
    sigma : float
        Relaxation length (m), >= 0.
    """
    return (sigma * kappa + dt * (vt - va)) / (sigma + dt * slip_denominator(va, vt))


def low_speed_weight(va: float, vt: float, fade_speed: float) -> float:
    """Weight (-) of the low-speed damping: 1 at rest, 0 from ``fade_speed`` (m/s) on."""
    speed = max(abs(va), abs(vt))
    if speed >= fade_speed:
        return 0.0
    return 0.5 * (1.0 + math.cos(math.pi * speed / fade_speed))


def critical_slip_damping_time(scenario: Scenario) -> float:
    """Time constant ``tau_d = 2 / omega`` (s) that critically damps the track mode at rest.

    ``omega^2 = C / (sigma m)``: C is one side's traction slope dH/dkappa at zero slip under
    half the normal load, M g cos(grade) (``PlantModel.slip_stiffness``), m the reduced mass
    of one side's track (Jw / r^2) against half the vehicle (M / 2). Zero when ``sigma`` is
    zero.
    """
    v = scenario.vehicle
    sigma = scenario.bullet.relaxation_length
    if sigma <= 0.0:
        return 0.0
    slope = 0.5 * PlantModel(v, scenario.terrain).slip_stiffness  # one side's share
    track_mass = v.jw / v.r**2
    half_vehicle = 0.5 * v.mass
    reduced_mass = track_mass * half_vehicle / (track_mass + half_vehicle)
    omega = math.sqrt(slope / (sigma * reduced_mass))
    return 2.0 / omega
