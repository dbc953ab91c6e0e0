"""Track-terrain physics on snow: slip, shear law, tractive force and motion resistances.

This module is the only place the terrain physics lives. Both plants (the paper's two-state
model and the PyBullet multibody) and the controller's model-based estimator call it.

Every function accepts Python floats (fast scalar path, for one run) or numpy arrays (batch runs
over many parameter sets) and returns the same kind.

References: PHYSICS sections 1-3 (``shared/spec/PHYSICS.md``); J. Y. Wong, *Theory of Ground
Vehicles*, ch. 2 (shear law, Bekker sinkage) and ch. 6 (internal resistance of tracks).
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import numpy as np

from .params import (
    AIR_DENSITY,
    REST_SMOOTHING_SPEED,
    SLIP_SPEED_FLOOR,
    TerrainParams,
    VehicleParams,
)

Number = TypeVar("Number", float, np.ndarray)

#: Below this dimensionless shear displacement u = j / Kw the closed forms lose digits to
#: cancellation; a four-term Taylor series (truncation error ~u^5) takes over.
_SERIES_LIMIT = 1e-3


class _ScalarOps:
    """The subset of numpy's namespace used here, on Python floats (20x faster than numpy)."""

    exp = staticmethod(math.exp)
    expm1 = staticmethod(math.expm1)
    tanh = staticmethod(math.tanh)
    abs = staticmethod(abs)
    minimum = staticmethod(min)
    maximum = staticmethod(max)

    @staticmethod
    def where(condition: bool, a: float, b: float) -> float:
        return a if condition else b

    @staticmethod
    def sign(x: float) -> float:
        return float((x > 0.0) - (x < 0.0))


def _ops(*values: Any) -> Any:
    """numpy for arrays, :class:`_ScalarOps` for plain numbers."""
    for v in values:  # a plain loop: this runs a million times a run
        if isinstance(v, np.ndarray):
            return np
    return _ScalarOps


def slip_ratio(va: Number, vt: Number) -> Number:
    """Unified slip ratio, positive when driving and negative when braking (PHYSICS section 1).

    ``i = (vt - va) / max(|va|, |vt|, v_floor)``: driving ``1 - va/vt`` in [0, 1], braking
    ``vt/va - 1`` in [-1, 0] (a locked track gives -1).

    Parameters
    ----------
    va : float or ndarray
        Vehicle (ground) speed (m/s).
    vt : float or ndarray
        Theoretical (track) speed r omega (m/s).
    """
    xp = _ops(va, vt)
    return (vt - va) / xp.maximum(xp.maximum(xp.abs(va), xp.abs(vt)), SLIP_SPEED_FLOOR)


def slip_denominator(va: Number, vt: Number) -> Number:
    """``max(|va|, |vt|, v_floor)`` (m/s): the speed the slip is referred to."""
    xp = _ops(va, vt)
    return xp.maximum(xp.maximum(xp.abs(va), xp.abs(vt)), SLIP_SPEED_FLOOR)


_ONE_MINUS_INV_E = 1.0 - math.exp(-1.0)


def hump_coefficient(kr: float) -> float:
    """``a = 1/(Kr (1 - 1/e)) - 1`` of Wong's hump shear law (-)."""
    return 1.0 / (kr * _ONE_MINUS_INV_E) - 1.0


def shear_stress(j: Number, tau_max: Number, terrain: TerrainParams) -> Number:
    """Wong's hump-shaped shear stress of snow at shear displacement ``j`` (Pa).

    ``tau = tau_max Kr {1 + [1/(Kr(1 - 1/e)) - 1] exp(1 - j/Kw)} (1 - exp(-j/Kw))``:
    zero at ``j = 0``, ``tau_max`` at ``j = Kw``, ``Kr tau_max`` as ``j`` grows.

    Parameters
    ----------
    j : float or ndarray
        Shear displacement (m), >= 0.
    tau_max : float or ndarray
        Peak shear strength ``c + p tan(phi)`` (Pa).
    terrain : TerrainParams
    """
    xp = _ops(j, tau_max)
    a = hump_coefficient(terrain.kr)
    decay = xp.exp(-j / terrain.kw)
    return tau_max * terrain.kr * (1.0 + a * math.e * decay) * (1.0 - decay)


def _shear_integral_closed(u: Number, a_e: float, expm1: Any) -> Number:
    """``u + expm1(-u) + a e (expm1(-2u)/2 - expm1(-u))``: exact, but cancels for small u."""
    return u + expm1(-u) + a_e * (expm1(-2.0 * u) / 2.0 - expm1(-u))


def _shear_integral_series(u: Number, a_e: float) -> Number:
    """Taylor series of :func:`_shear_integral_closed` to u^4 (truncation ~u^5)."""
    u2 = u * u
    return u2 * ((0.5 - u / 6.0 + u2 / 24.0) + a_e * (0.5 - u / 2.0 + 7.0 * u2 / 24.0))


def _shear_integral(u: Number, kr: float) -> Number:
    """``int_0^u tau(Kw s)/tau_max ds`` (dimensionless), accurate down to u = 0.

    Closed form ``Kr [u + expm1(-u) + a e (-expm1(-u) + expm1(-2u)/2)]``; its two brackets
    cancel to ``u^2/2`` for small u, where the Taylor series is used instead.
    """
    a_e = hump_coefficient(kr) * math.e
    if not isinstance(u, np.ndarray):  # the scalar path runs a million times a run
        if u < _SERIES_LIMIT:
            return kr * _shear_integral_series(u, a_e)
        return kr * _shear_integral_closed(u, a_e, math.expm1)
    closed = _shear_integral_closed(np.maximum(u, _SERIES_LIMIT), a_e, np.expm1)
    return kr * np.where(u < _SERIES_LIMIT, _shear_integral_series(u, a_e), closed)


def tractive_force(
    slip: Number, weight: Number, vehicle: VehicleParams, terrain: TerrainParams
) -> Number:
    """Total tractive force H of both tracks under uniform pressure (N), closed form.

    ``H = sign(i) (A c + W tan phi) * (1/u) int_0^u tau/tau_max``, ``u = |i| L / Kw``,
    ``A = 2 b L`` (PHYSICS section 3). Positive (driving) for positive slip.

    Parameters
    ----------
    slip : float or ndarray
        Unified slip ratio (-), in [-1, 1].
    weight : float or ndarray
        Normal load on both tracks (N).
    vehicle : VehicleParams
        Supplies the contact length L and track width b.
    terrain : TerrainParams
    """
    xp = _ops(slip, weight)
    length = vehicle.track_length
    area = 2.0 * vehicle.track_width * length
    strength = area * terrain.c + weight * terrain.tan_phi
    u = xp.abs(slip) * length / terrain.kw
    # integral / u, with the integral ~ u^2 so the ratio is 0 at u = 0, not 0/0.
    mean_fraction = _shear_integral(u, terrain.kr) / xp.maximum(u, 1e-300)
    return xp.sign(slip) * strength * mean_fraction


def piece_tractive_force(
    slip: Number,
    x_start: Number,
    x_end: Number,
    normal_load: Number,
    track_width: float,
    terrain: TerrainParams,
) -> Number:
    """Tractive force of one piece of a track's contact (N), exact for uniform pressure on it.

    The piece spans ``x_start..x_end`` (m) behind the front of the contact, where the shear
    displacement is ``j = |i| x``; it carries ``normal_load`` (N) on a width ``track_width``.
    Summing pieces with equal pressure reproduces :func:`tractive_force` to rounding.

    Parameters
    ----------
    slip : float or ndarray
        Unified slip ratio (-).
    x_start, x_end : float or ndarray
        Piece bounds behind the front of the contact (m), ``0 <= x_start < x_end``.
    normal_load : float or ndarray
        Normal force on the piece (N), >= 0.
    track_width : float
        Track width b (m).
    terrain : TerrainParams
    """
    xp = _ops(slip, x_start, x_end, normal_load)
    piece_length = x_end - x_start
    pressure = normal_load / (track_width * piece_length)
    tau_max = terrain.c + pressure * terrain.tan_phi
    abs_slip = xp.abs(slip)
    u_start = abs_slip * x_start / terrain.kw
    u_end = abs_slip * x_end / terrain.kw
    # int_{x0}^{x1} tau dx = tau_max Kw [I(u1) - I(u0)] / |i|; as |i| -> 0 both I ~ u^2 so the
    # ratio is finite: compute it as a mean over the piece, guarded against 0/0.
    du = xp.maximum(u_end - u_start, 1e-300)
    mean_fraction = (_shear_integral(u_end, terrain.kr) - _shear_integral(u_start, terrain.kr)) / du
    return xp.sign(slip) * tau_max * track_width * piece_length * mean_fraction


def peak_slip(vehicle: VehicleParams, terrain: TerrainParams) -> float:
    """Slip ratio in (0, 1] at which the uniform-pressure tractive force peaks (-).

    The peak sits at ``u* = i* L / Kw`` where d/du of the mean shear fraction vanishes; u*
    depends on Kr alone (2.13 for Kr = 0.66). Found by golden-section search; a shear law with
    no hump within i <= 1 gives 1.
    """
    u_max = vehicle.track_length / terrain.kw

    def mean_fraction(u: float) -> float:
        return _shear_integral(u, terrain.kr) / u

    lo, hi = 1e-6, u_max
    golden = (math.sqrt(5.0) - 1.0) / 2.0
    a = hi - golden * (hi - lo)
    b = lo + golden * (hi - lo)
    fa, fb = mean_fraction(a), mean_fraction(b)
    for _ in range(200):
        if fa < fb:
            lo, a, fa = a, b, fb
            b = lo + golden * (hi - lo)
            fb = mean_fraction(b)
        else:
            hi, b, fb = b, a, fa
            a = hi - golden * (hi - lo)
            fa = mean_fraction(a)
        if hi - lo < 1e-12 * u_max:
            break
    return min(0.5 * (lo + hi) * terrain.kw / vehicle.track_length, 1.0)


def compaction_resistance(weight: Number, vehicle: VehicleParams, terrain: TerrainParams) -> Number:
    """Bekker compaction resistance of both tracks (N), sinkage capped at the snow depth.

    ``k = kc/b + kphi``, ``z = min((p/k)^(1/n), h)``, ``Rc = 2 b k z^(n+1)/(n+1)`` with the
    mean pressure ``p = W / (2 b L)``.
    """
    xp = _ops(weight)
    b = vehicle.track_width
    pressure = weight / (2.0 * b * vehicle.track_length)
    modulus = terrain.kc / b + terrain.kphi
    sinkage = xp.minimum((pressure / modulus) ** (1.0 / terrain.n), terrain.depth)
    return 2.0 * b * modulus * sinkage ** (terrain.n + 1.0) / (terrain.n + 1.0)


def internal_resistance(va: Number, mass: float) -> Number:
    """Running-gear resistance of a tracked vehicle (N): ``m_t (222 + 3 V)``, Wong.

    ``m_t`` is the mass in tonnes and ``V`` the speed in km/h (its magnitude).
    """
    xp = _ops(va)
    return (mass / 1000.0) * (222.0 + 3.0 * 3.6 * xp.abs(va))


def aerodynamic_resistance(va: Number, vehicle: VehicleParams) -> Number:
    """Aerodynamic drag ``0.5 rho Cd A va |va|`` (N), signed with the speed."""
    xp = _ops(va)
    return 0.5 * AIR_DENSITY * vehicle.cd * vehicle.frontal_area * va * xp.abs(va)


def motion_resistance(
    va: Number, vehicle: VehicleParams, terrain: TerrainParams, weight: Number | None = None
) -> Number:
    """Total resistance R(va) opposing motion (N), zero at rest (PHYSICS section 2).

    ``R = (Rc + Rr(va)) tanh(va / 0.1) + Rd(va)``.

    Parameters
    ----------
    va : float or ndarray
        Vehicle speed (m/s).
    vehicle, terrain :
        Parameters.
    weight : float or ndarray, optional
        Normal load (N); the vehicle's weight M g by default.
    """
    xp = _ops(va)
    if weight is None:
        weight = vehicle.weight
    rolling = compaction_resistance(weight, vehicle, terrain) + internal_resistance(va, vehicle.mass)
    return rolling * xp.tanh(va / REST_SMOOTHING_SPEED) + aerodynamic_resistance(va, vehicle)


def sprocket_friction(vt: Number, vehicle: VehicleParams) -> Number:
    """Friction torque of one side's running gear referred to its sprocket (N m).

    ``Tw = Tw0 tanh(vt / 0.1)``: opposes the track's motion and fades out at rest.
    """
    xp = _ops(vt)
    return vehicle.tw0 * xp.tanh(vt / REST_SMOOTHING_SPEED)


def contiguous_piece_forces(
    slip: float,
    edges: list[float],
    loads: list[float],
    track_width: float,
    terrain: TerrainParams,
) -> list[float]:
    """Tractive forces of a track's contact cut into pieces that follow one another (N).

    The same law as :func:`piece_tractive_force`, for pieces ``edges[k]..edges[k+1]`` (m behind
    the front of the contact) carrying ``loads[k]`` (N): the shear integral is evaluated once
    per edge instead of twice per piece, on plain floats. A piece with no load has no force.

    Parameters
    ----------
    slip : float
        Unified slip ratio of the track (-).
    edges : list of float
        Piece bounds, increasing (m); one more than ``loads``.
    loads : list of float
        Normal force on each piece (N).
    track_width : float
        Track width b (m).
    terrain : TerrainParams
    """
    abs_slip = abs(slip)
    sign = 1.0 if slip > 0.0 else -1.0 if slip < 0.0 else 0.0
    scale = abs_slip / terrain.kw
    kr = terrain.kr
    integrals = [_shear_integral(scale * x, kr) for x in edges]
    tan_phi = terrain.tan_phi
    forces = []
    for k, load in enumerate(loads):
        if load <= 0.0:
            forces.append(0.0)
            continue
        length = edges[k + 1] - edges[k]
        du = max(scale * length, 1e-300)
        tau_max = terrain.c + load / (track_width * length) * tan_phi
        forces.append(sign * tau_max * track_width * length * (integrals[k + 1] - integrals[k]) / du)
    return forces
