"""Track-terrain physics on snow: slip, shear law, tractive force and motion resistances.

This module is the only place the terrain physics lives. Both plants (the paper's two-state
model and the PyBullet multibody) and the controller's model-based estimator call it.

Every function accepts Python floats (fast scalar path, for one run) or numpy arrays (batch runs
over many parameter sets, :mod:`stctv_bullet.batch`) and returns the same kind. Parameters may be
"array dataclasses" too: a :class:`~stctv_bullet.params.TerrainParams` or
:class:`~stctv_bullet.params.VehicleParams` whose fields hold one value per run, built with
``dataclasses.replace(VehicleParams(), mass=np.array([...]))``. The functions then do the same
arithmetic on the arrays as on floats; the few transcendental functions of *parameters*
(``pow`` in the Bekker sinkage, ``tan`` of the shearing angle) are applied element by element
with the scalar function (:func:`per_element`), so that each run of a batch starts from the very
same constants as the run on its own.

:class:`TerrainModel` holds what does not depend on the state (traction strength, compaction
resistance, ...) for one vehicle on one snow; the plants and the estimator evaluate the forces
through it once per step without recomputing those terms. The public functions below compute
the same terms on the fly and call the same kernels, so there is one copy of each formula.

References: PHYSICS sections 1-3 (``shared/spec/PHYSICS.md``); J. Y. Wong, *Theory of Ground
Vehicles*, ch. 2 (shear law, Bekker sinkage) and ch. 6 (internal resistance of tracks).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any, Callable, TypeVar

import numpy as np

from .params import (
    AIR_DENSITY,
    GRAVITY,
    REST_SMOOTHING_SPEED,
    SLIP_SPEED_FLOOR,
    TerrainParams,
    VehicleParams,
)

Number = TypeVar("Number", float, np.ndarray)

#: Below this dimensionless shear displacement u = j / Kw the closed forms lose digits to
#: cancellation; a four-term Taylor series (truncation error ~u^5) takes over.
_SERIES_LIMIT = 1e-3


def _max2(a: float, b: float) -> float:
    # numpy.maximum on two floats: the larger, or NaN if either is NaN (b != b: b is NaN; a NaN
    # a fails b > a and is returned). The builtin max() takes ~250 ns for two floats and
    # ignores a NaN second argument; this takes ~80 ns.
    return b if b > a or b != b else a


def _min2(a: float, b: float) -> float:
    # numpy.minimum on two floats, NaN as in _max2.
    return b if b < a or b != b else a


#: |x| from which tanh(x) is exactly +-1 in double precision, in numpy and in the math library
#: alike (both already from 19.1: checked in tests/test_batch.py).
_TANH_SATURATED = 20.0

#: x below which expm1(x) is exactly -1 in double precision (both from -37.5).
_EXPM1_SATURATED = -40.0

_np_tanh = np.tanh
_np_expm1 = np.expm1
_np_exp = np.exp


def _tanh(x: float) -> float:
    # numpy's tanh, not math.tanh: on arrays numpy uses its vectorised (SIMD) kernel, which may
    # differ from the math library in the last bit, and a batch run must reproduce the single
    # run bit for bit (a 1-ulp difference can grow without bound in a chattering closed loop).
    # numpy's scalar call runs the same kernel (~0.25 us); where tanh is saturated, skip it.
    if x >= _TANH_SATURATED:
        return 1.0
    if x <= -_TANH_SATURATED:
        return -1.0
    return float(_np_tanh(x))


def _expm1(x: float) -> float:
    # numpy's, for the reason given in _tanh.
    if x <= _EXPM1_SATURATED:
        return -1.0
    return float(_np_expm1(x))


def _exp(x: float) -> float:
    # numpy's, for the reason given in _tanh.
    return float(_np_exp(x))


class _ScalarOps:
    """The subset of numpy's namespace used here, on Python floats (20x faster than numpy).

    Arithmetic, comparisons, floor and ceil give the same results on floats as numpy on
    arrays. The transcendental functions of the state (tanh, expm1, exp) are numpy's own, so
    that they do too (the math module's may differ from numpy's vectorised ones in the last
    bit); those of parameters, evaluated once per run, use the math module through
    :func:`per_element` on both paths.
    """

    exp = staticmethod(_exp)
    expm1 = staticmethod(_expm1)
    copysign = staticmethod(math.copysign)
    tanh = staticmethod(_tanh)
    abs = staticmethod(abs)
    minimum = staticmethod(_min2)
    maximum = staticmethod(_max2)
    floor = staticmethod(math.floor)
    ceil = staticmethod(math.ceil)
    isnan = staticmethod(math.isnan)
    nan = math.nan

    @staticmethod
    def where(condition: bool, a: float, b: float) -> float:
        return a if condition else b

    @staticmethod
    def sign(x: float) -> float:
        return float((x > 0.0) - (x < 0.0))


# Reductions called as ufunc methods: ndarray.min() and friends go through Python wrappers
# (numpy/_core/_methods.py), np.any even through two; in a batch's loop those add up.
_min_of = np.minimum.reduce
_max_of = np.maximum.reduce
_or_of = np.logical_or.reduce
_and_of = np.logical_and.reduce
_sum_of = np.add.reduce


def _any(condition: Any) -> bool:
    """Whether a bool, or any element of a bool array, is true."""
    if isinstance(condition, np.ndarray):
        return bool(_or_of(condition, axis=None))
    return bool(condition)


def _ops(*values: Any) -> Any:
    """numpy for arrays, :class:`_ScalarOps` for plain numbers."""
    for v in values:  # a plain loop: a generator in any() costs twice as much per call
        if isinstance(v, np.ndarray):
            return np
    return _ScalarOps


def ops_for(*values: Any) -> Any:
    """The namespace of operations for some values: numpy if one is an array, else floats.

    Parameters
    ----------
    *values
        Numbers, arrays, or dataclass instances (their fields are looked at: an "array
        dataclass" of per-run parameters makes the computation an array one).

    Returns
    -------
    module or class
        ``numpy``, or :class:`_ScalarOps` (math-module functions with numpy's names).
    """
    for v in values:
        if isinstance(v, np.ndarray):
            return np
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            if any(isinstance(x, np.ndarray) for x in vars(v).values()):
                return np
    return _ScalarOps


def per_element(fn: Callable[..., float], *args: Any) -> Any:
    """``fn(*args)`` on floats, or the same scalar ``fn`` on each element of broadcast arrays.

    For transcendental functions of parameters, evaluated once per run: numpy's vectorised
    ``power``/``tan`` may differ from the math library's in the last bit, and a batch run must
    start from exactly the constants of the single run it stands for.
    """
    if not any(isinstance(a, np.ndarray) for a in args):
        return fn(*args)
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in args))
    flat = [a.ravel().tolist() for a in arrays]
    return np.array([fn(*xs) for xs in zip(*flat)], dtype=float).reshape(arrays[0].shape)


# ------------------------------------------------------------------------------------------
# Kernels: the formulas, on floats or arrays, with the namespace ``xp`` given by the caller.
# ------------------------------------------------------------------------------------------


def _denominator(abs_va: Number, abs_vt: Number, xp: Any) -> Number:
    # max(|va|, |vt|, v_floor), from the magnitudes (the resistance needs |va| too).
    return xp.maximum(xp.maximum(abs_va, abs_vt), SLIP_SPEED_FLOOR)


def _slip(va: Number, vt: Number, xp: Any) -> Number:
    return (vt - va) / _denominator(xp.abs(va), xp.abs(vt), xp)


#: 1 / REST_SMOOTHING_SPEED (1/(m/s)); a product is cheaper than a quotient on arrays.
_REST_FADE_GAIN = 1.0 / REST_SMOOTHING_SPEED


#: From this speed (m/s) on, tanh(v / 0.1) is exactly 1 (v / 0.1 >= 20 > 19.1).
FADE_SATURATED_SPEED = _TANH_SATURATED / _REST_FADE_GAIN


def _rest_fade(v: Number, xp: Any) -> Number:
    """``tanh(v / 0.1)``: the factor that makes resistances and friction vanish at rest."""
    if isinstance(v, np.ndarray) and _min_of(v, axis=None) >= FADE_SATURATED_SPEED:
        # Every run at speed: the factor is exactly 1 (a float, which numpy broadcasts); the
        # same value as np.tanh gives, for two fewer array operations.
        return 1.0
    return xp.tanh(v * _REST_FADE_GAIN)


def _hump_half(kr: Number) -> Number:
    """``a e / 2`` (-), the factor of the second term of the shear integral."""
    return 0.5 * math.e * hump_coefficient(kr)


def _series_over_u(u: Number, hump_half: Number) -> Number:
    # Taylor series of [u + expm1(-u)] / u^2 (= 1/2 - u/6 + u^2/24) and of
    # (1 - e^-u)^2 / u^2 (= 1 - u + 7 u^2/12), the two terms of the shear integral over u^2.
    u2 = u * u
    return (0.5 - u / 6.0 + u2 / 24.0) + hump_half * (1.0 - u + 7.0 * u2 / 12.0)


def _closed_integral(u: Number, hump_half: Number, xp: Any) -> Number:
    # int_0^u (1 + a e exp(-s)) (1 - exp(-s)) ds = u - (1 - e^-u) + a e (1 - e^-u)^2 / 2:
    # one expm1 instead of two, and the second term has no cancellation.
    e1 = xp.expm1(-u)
    return u + e1 + hump_half * e1 * e1


def _shear_integral(u: Number, kr: Number, hump_half: Number, xp: Any) -> Number:
    """``int_0^u tau(Kw s)/tau_max ds`` (dimensionless), accurate down to u = 0.

    ``Kr [u + expm1(-u) + a e expm1(-u)^2 / 2]``; the first bracket cancels to ``u^2/2`` for
    small u, where the Taylor series is used instead.
    """
    if xp is not np:  # _ScalarOps, or the math module (TrackShear)
        if u < _SERIES_LIMIT:
            return kr * (u * u * _series_over_u(u, hump_half))
        return kr * _closed_integral(u, hump_half, xp)
    small = np.less(u, _SERIES_LIMIT)
    if not _or_of(small, axis=None):
        # The usual case away from rest: skip the series (same values as the where below).
        return kr * _closed_integral(u, hump_half, xp)
    return kr * np.where(small, u * u * _series_over_u(u, hump_half),
                         _closed_integral(np.maximum(u, _SERIES_LIMIT), hump_half, xp))


def _mean_shear(minus_u: Number, hump_half: Number, xp: Any) -> Number:
    """``(1/u) int_0^u tau(Kw s)/(Kr tau_max) ds`` (-): the mean shear fraction, 0 at u = 0.

    Takes ``-u`` (what expm1 needs; one negation less per call on arrays). The closed form
    divided by u is ``1 - [expm1(-u) + (a e / 2) expm1(-u)^2] / (-u)``; the series is used
    below :data:`_SERIES_LIMIT`.
    """
    if xp is _ScalarOps:
        if minus_u > -_SERIES_LIMIT:
            return -minus_u * _series_over_u(-minus_u, hump_half)
        return _closed_mean(minus_u, hump_half, xp)
    if not _max_of(minus_u, axis=None) > -_SERIES_LIMIT:
        # The usual case away from rest: skip the series (same values as the where below).
        return _closed_mean(minus_u, hump_half, xp)
    u = -minus_u
    return np.where(minus_u > -_SERIES_LIMIT, u * _series_over_u(u, hump_half),
                    _closed_mean(np.minimum(minus_u, -_SERIES_LIMIT), hump_half, xp))


def _closed_mean(minus_u: Number, hump_half: Number, xp: Any) -> Number:
    # [u + e1 + h e1^2] / u with e1 = expm1(-u), as 1 - (e1 + h e1^2) / (-u).
    e1 = xp.expm1(minus_u)
    return 1.0 - (e1 + hump_half * e1 * e1) / minus_u


def _traction(slip: Number, peak_force: Number, minus_u_per_slip: Number, hump_half: Number,
              xp: Any) -> Number:
    # H = sign(i) Kr (A c + W tan phi) * mean shear fraction at u = |i| L / Kw.
    return xp.copysign(peak_force * _mean_shear(xp.abs(slip) * minus_u_per_slip, hump_half, xp),
                       slip)


def _internal_coefficients(tonnes: Number) -> tuple[Number, Number]:
    """Wong's running-gear resistance ``m_t (222 + 3 V[km/h])`` as ``c0 + c1 |va|`` (N, N s/m)."""
    return tonnes * 222.0, tonnes * (3.0 * 3.6)


def _rolling(abs_va: Number, at_rest: Number, per_speed: Number) -> Number:
    return at_rest + per_speed * abs_va


def _aerodynamic(va: Number, abs_va: Number, drag_coefficient: Number) -> Number:
    return drag_coefficient * va * abs_va


def _ground_resistance(va: Number, abs_va: Number, at_rest: Number, per_speed: Number,
                       xp: Any) -> Number:
    # (Rc + Rr(va)) tanh(va / 0.1), with Rc + Rr = at_rest + per_speed |va|.
    rolling = _rolling(abs_va, at_rest, per_speed)
    fade = _rest_fade(va, xp)
    if type(fade) is not float or fade != 1.0:  # x * 1.0 is x: skip it where it is all 1
        rolling = rolling * fade
    return rolling


def _resistance(va: Number, abs_va: Number, at_rest: Number, per_speed: Number,
                drag_coefficient: Number, xp: Any) -> Number:
    # R = (Rc + Rr(va)) tanh(va / 0.1) + Rd(va)
    return (_ground_resistance(va, abs_va, at_rest, per_speed, xp)
            + _aerodynamic(va, abs_va, drag_coefficient))


def _resistance_terms(weight: Any, vehicle: VehicleParams,
                      terrain: TerrainParams) -> tuple[Any, Any, Any]:
    """State-independent terms of R(va): ``(Rc + 222 m_t, 3 * 3.6 m_t, 0.5 rho Cd A)``."""
    c0, c1 = _internal_coefficients(vehicle.mass / 1000.0)
    return compaction_resistance(weight, vehicle, terrain) + c0, c1, _drag_coefficient(vehicle)


def _strength_parts(weight: Any, vehicle: VehicleParams,
                    terrain: TerrainParams) -> tuple[Any, Any]:
    """The two parts of both tracks' shear strength (N): cohesion ``A c`` over the contact
    area ``A = 2 b L``, and friction ``W tan phi``."""
    area = 2.0 * vehicle.track_width * vehicle.track_length
    return area * terrain.c, weight * terrain.tan_phi


def _traction_terms(weight: Any, vehicle: VehicleParams,
                    terrain: TerrainParams) -> tuple[Any, Any, Any]:
    """State-independent terms of H(i): ``(Kr (A c + W tan phi), -L/Kw, a e / 2)``."""
    cohesion, friction = _strength_parts(weight, vehicle, terrain)
    return (terrain.kr * (cohesion + friction), -(vehicle.track_length / terrain.kw),
            _hump_half(terrain.kr))


def _drag_coefficient(vehicle: VehicleParams) -> Any:
    """``0.5 rho Cd A`` (kg/m)."""
    return 0.5 * AIR_DENSITY * vehicle.cd * vehicle.frontal_area


# ------------------------------------------------------------------------------------------
# Public functions
# ------------------------------------------------------------------------------------------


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
    return _slip(va, vt, _ops(va, vt))


def slip_denominator(va: Number, vt: Number) -> Number:
    """``max(|va|, |vt|, v_floor)`` (m/s): the speed the slip is referred to."""
    xp = _ops(va, vt)
    return _denominator(xp.abs(va), xp.abs(vt), xp)


_ONE_MINUS_INV_E = 1.0 - math.exp(-1.0)


def hump_coefficient(kr: Number) -> Number:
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
    xp = _ops(j, tau_max, terrain.kw, terrain.kr)
    a = hump_coefficient(terrain.kr)
    decay = xp.exp(-j / terrain.kw)
    return tau_max * terrain.kr * (1.0 + a * math.e * decay) * (1.0 - decay)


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
    terms = _traction_terms(weight, vehicle, terrain)
    return _traction(slip, *terms, _ops(slip, *terms))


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
    piece_length = x_end - x_start
    hump_half = _hump_half(terrain.kr)
    xp = _ops(slip, x_start, x_end, normal_load, terrain.kw, hump_half)
    scale = xp.abs(slip) / terrain.kw
    # int_{x0}^{x1} tau dx = tau_max Kw [I(u1) - I(u0)] / |i|; as |i| -> 0 both I ~ u^2 so the
    # ratio is finite: computed as a mean over the piece.
    integral_change = (_shear_integral(scale * x_end, terrain.kr, hump_half, xp)
                       - _shear_integral(scale * x_start, terrain.kr, hump_half, xp))
    return _piece_force(xp.sign(slip), scale, piece_length, normal_load, track_width, terrain.c,
                        terrain.tan_phi, integral_change, xp)


def _piece_force(sign: Number, scale: Number, piece_length: Number, normal_load: Number,
                 track_width: float, cohesion: Number, tan_phi: Number, integral_change: Number,
                 xp: Any) -> Number:
    """``sign tau_max b l [I(u1) - I(u0)] / (u1 - u0)``: a piece's force from its shear integrals.

    ``tau_max = c + p tan(phi)`` with the piece's pressure ``p = W_piece / (b l)``;
    ``u1 - u0 = scale l`` (``scale = |i| / Kw``), guarded against 0/0 at zero slip.
    """
    tau_max = cohesion + normal_load / (track_width * piece_length) * tan_phi
    du = xp.maximum(scale * piece_length, 1e-300)
    return sign * tau_max * track_width * piece_length * integral_change / du


def _pieces(edges: list[float] | tuple[float, ...],
            from_front: bool) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Piece bounds behind the front of the contact (m) as floats, and the pieces' lengths (m).

    Raises
    ------
    ValueError
        The bounds do not increase, or (``from_front``) do not start at the front, 0.
    """
    bounds = tuple(float(x) for x in edges)
    if any(b <= a for a, b in itertools.pairwise(bounds)) or (from_front and bounds[0] != 0.0):
        start = "start at 0 and " if from_front else ""
        raise ValueError(f"piece edges must {start}increase, got {bounds}")
    return bounds, tuple(b - a for a, b in itertools.pairwise(bounds))


class TrackShear:
    """The shear law of :func:`piece_tractive_force` over a track's contact cut into pieces that
    follow one another, for one vehicle on one snow: the per-step fast path of the engine.

    The shear integral is evaluated once per piece edge instead of twice per piece, on plain
    floats with the math library's ``expm1`` (the engine has no batch path to match bit for bit).

    Parameters
    ----------
    edges : sequence of float
        Piece bounds behind the front of the contact, increasing (m); one more than pieces.
    track_width : float
        Track width b (m).
    terrain : TerrainParams
    """

    def __init__(self, edges: list[float] | tuple[float, ...], track_width: float,
                 terrain: TerrainParams) -> None:
        self.edges, self.lengths = _pieces(edges, from_front=False)
        # Equal pieces under equal loads have equal pressure: their forces telescope into one
        # piece over the whole contact (forces_and_uniform).
        self._equal_pieces = (max(self.lengths) - min(self.lengths)
                              <= 1e-12 * (self.edges[-1] - self.edges[0]))
        self.track_width = track_width
        self._cohesion = terrain.c
        self._tan_phi = terrain.tan_phi
        self._kr = terrain.kr
        self._hump_half = _hump_half(terrain.kr)
        self._inv_kw = 1.0 / terrain.kw

    def forces(self, slip: float, loads: list[float] | tuple[float, ...]) -> list[float]:
        """Tractive force of each piece (N) at track slip ``slip`` (-) under ``loads`` (N each).

        A piece with no load (its road wheel off the ground) has no force, not even cohesion.
        """
        return self.forces_and_uniform(slip, loads, 0.0)[0]

    def forces_and_uniform(self, slip: float, loads: list[float] | tuple[float, ...],
                           share: float) -> tuple[list[float], float]:
        """Each piece's force under its load, and the track's force had every loaded piece
        carried the same load instead: the same slip on the paper's uniform pressure.

        Parameters
        ----------
        slip : float
            Track slip (-).
        loads : sequence of float
            Normal load of each piece, front first (N); <= 0 for a wheel off the ground.
        share : float
            Load each loaded piece carries in the uniform reference (N); <= 0 for none.

        Returns
        -------
        forces : list of float
            Tractive force of each piece under ``loads`` (N), as :meth:`forces`.
        uniform : float
            Sum of the loaded pieces' forces under ``share`` each (N); 0 when ``share <= 0``.
            With equal pieces all loaded it costs one piece evaluation: equal pressure
            telescopes into one piece over the whole contact.
        """
        sign, scale = self._sign_and_scale(slip)
        kr, hump_half = self._kr, self._hump_half
        integrals = [_shear_integral(scale * x, kr, hump_half, math) for x in self.edges]
        width, cohesion, tan_phi = self.track_width, self._cohesion, self._tan_phi
        out = []
        for k, (load, length) in enumerate(zip(loads, self.lengths)):
            if load <= 0.0:
                out.append(0.0)
            else:
                out.append(_piece_force(sign, scale, length, load, width, cohesion, tan_phi,
                                        integrals[k + 1] - integrals[k], _ScalarOps))
        if share <= 0.0:
            return out, 0.0
        if self._equal_pieces and min(loads) > 0.0:
            edges = self.edges
            uniform = _piece_force(sign, scale, edges[-1] - edges[0], share * len(loads), width,
                                   cohesion, tan_phi, integrals[-1] - integrals[0], _ScalarOps)
        else:
            uniform = sum(
                _piece_force(sign, scale, length, share, width, cohesion, tan_phi,
                             integrals[k + 1] - integrals[k], _ScalarOps)
                for k, (load, length) in enumerate(zip(loads, self.lengths)) if load > 0.0)
        return out, uniform

    def _sign_and_scale(self, slip: float) -> tuple[float, float]:
        """``sign(i)`` and ``|i| / Kw`` (1/m) of a slip (-), on plain floats."""
        sign = 1.0 if slip > 0.0 else -1.0 if slip < 0.0 else 0.0
        return sign, (slip if slip >= 0.0 else -slip) * self._inv_kw

    def part_force(self, slip: float, x_start: float, x_end: float, load: float) -> float:
        """Tractive force (N) of the contact between ``x_start`` and ``x_end`` behind its
        front (m) under ``load`` (N), as :func:`piece_tractive_force` on this snow."""
        sign, scale = self._sign_and_scale(slip)
        kr, hump_half = self._kr, self._hump_half
        change = (_shear_integral(scale * x_end, kr, hump_half, math)
                  - _shear_integral(scale * x_start, kr, hump_half, math))
        return _piece_force(sign, scale, x_end - x_start, load, self.track_width,
                            self._cohesion, self._tan_phi, change, _ScalarOps)


#: Markers of the shear history per shear modulus Kw of contact length (-): a numerical
#: resolution, not physics. The trapezoidal rule over markers Kw / 16 apart misses the exact
#: piece integral by 5e-4 of the shear at most (tests/test_terrain.py measures it).
SHEAR_MARKERS_PER_KW = 16
#: Fewest markers a piece of the contact is cut into (-), however soft the snow.
SHEAR_MARKERS_MIN = 40


def elastoplastic_shear(j: np.ndarray, origin: np.ndarray, excursion: np.ndarray,
                        at_excursion: np.ndarray, stiffness: float,
                        law: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """The shear fraction ``tau / tau_max`` (-) of points of snow at displacements ``j`` (m),
    with the hump law as the yield curve and elastic unloading; updates the points' state.

    Each point remembers the ``origin`` (m) its present loading started from, how far it has
    gone from there (``excursion``, m, signed) and the law's fraction there (``at_excursion``).
    Past its excursion a point loads on the law, ``law(j - origin)``; back inside it, it
    unloads and reloads along a line of the law's initial slope ``stiffness`` (1/m) through
    the excursion's point. Unloaded past zero shear it yields the other way: the line's zero
    is the new origin, and it loads on the law from there (the line and the law leave zero
    with the same slope, so the shear is continuous). On monotonic loading this is the law
    itself; a sheared point that slides back a little sheds its shear within
    ``law(excursion) / stiffness`` instead of following the hump back.

    Parameters
    ----------
    j : ndarray
        Shear displacement of each point (m).
    origin, excursion, at_excursion : ndarray
        Each point's state, updated in place.
    stiffness : float
        The law's slope at zero, d(tau/tau_max)/dj (1/m).
    law : callable
        ``tau / tau_max`` (-) of a displacement array (m) from the origin, odd in it.
    """
    from_origin = j - origin
    loading = excursion * (from_origin - excursion) >= 0.0  # at or past the excursion
    if _and_of(loading, axis=None):  # the usual case: every point loading on the law
        fraction = law(from_origin)
        excursion[:] = from_origin
        at_excursion[:] = fraction
        return fraction
    fraction = at_excursion - stiffness * (excursion - from_origin)  # the elastic line
    on_law = law(from_origin[loading])
    fraction[loading] = on_law
    excursion[loading] = from_origin[loading]
    at_excursion[loading] = on_law
    reversed_ = fraction * excursion < 0.0
    if _or_of(reversed_, axis=None):
        origin[reversed_] += excursion[reversed_] - at_excursion[reversed_] / stiffness
        excursion[reversed_] = j[reversed_] - origin[reversed_]
        at_excursion[reversed_] = law(excursion[reversed_])
        fraction[reversed_] = at_excursion[reversed_]
    return fraction


def _shear_fraction(j: np.ndarray, terrain: TerrainParams) -> np.ndarray:
    """``tau / tau_max`` (-) of :func:`shear_stress`, odd in the displacement ``j`` (m)."""
    return np.copysign(shear_stress(np.abs(j), 1.0, terrain), j)


def _elastic_stiffness(terrain: TerrainParams) -> float:
    """The hump law's slope at zero, ``d(tau/tau_max)/dj = Kr (1 + a e) / Kw`` (1/m)."""
    return terrain.kr * (1.0 + hump_coefficient(terrain.kr) * math.e) / terrain.kw


def _transport_speed(va: float, vt: float) -> float:
    """The speed c (m/s) at which points pass through the contact: whichever of ``va`` and
    ``vt`` is larger in magnitude, with its sign (:class:`ShearHistory`)."""
    return va if abs(va) >= abs(vt) else vt


class ShearHistory:
    """The shear displacement along one track's contact, carried through it as the belt moves:
    the brush model of how the shear builds up (the engine's ``[bullet] track_shear =
    "history"``).

    A point of the contact at ``x`` behind its front has been sheared by ``j(x, t)``. Points
    enter the contact unsheared and pass through it at the transport speed ``c``; meanwhile the
    track slides over the ground at ``vt - va``::

        dj/dt + c dj/dx = vt - va,    j = 0 where points enter

    ``c`` is whichever of ``va`` and ``vt`` is larger in magnitude, with its sign: a driving
    track's belt (``c = vt``), and for a braking one the ground passing under it (``c = va``),
    so that the steady profile is ``j = i x`` with the unified slip i in both directions, the
    reference's shear displacement (PHYSICS section 3), and the steady force is
    :func:`piece_tractive_force`'s. Nothing is divided by a speed, so a start from rest is no
    singular case and needs no speed floor. A first-order slip lag with a relaxation length
    approximates this equation; here the profile itself is carried, so after a change of slip
    the shear re-forms over the belt's whole passage through the contact (at small slip the
    traction follows ``1 - (1 - s/L)^2`` of the travel s). When ``c < 0`` (reversing) points
    move forward and enter at the rear.

    The equation is solved along its characteristics: markers :attr:`spacing` apart move with
    the points of the contact and each gains the step's slide, so the profile is carried
    without numerical diffusion; new markers enter unsheared (but for the slide since they
    entered) and leave at the other end. Between the end of the contact and the marker nearest
    to it the profile is taken linear to zero; after a change of direction the jump from the
    sheared points inside to the unsheared ones entering is spread over one spacing until it
    has been carried out (measured against a point-by-point solution: up to 2e-3 to 5e-3 of
    a piece's mean shear fraction after braking to rest and rocking, or reversing and driving
    on). Each marker's shear follows the hump law on loading and unloads elastically
    (:func:`elastoplastic_shear`), so that a vehicle braked to rest does not roll back along
    the hump. Each piece's force is ``(c b l + W tan(phi))`` times
    the mean of ``tau / tau_max`` over it, by the trapezoidal rule between the markers.

    With a second ground ahead (``ahead``; ``[terrain_change]``) the front ``on_new`` metres of
    the contact lie on it (:meth:`TerrainCrossing.on_new_ground`, given to :meth:`advance` and
    :meth:`forces_and_uniform`): the markers there shear by its law, and each piece's force
    takes each ground's strength over the part of the piece on it. The profile ``j`` is the
    belt's slide whatever lies under it; a marker keeps its elastoplastic state when it slides
    over the boundary (which only the markers within a slide of it do).

    Parameters
    ----------
    edges : sequence of float
        Piece bounds behind the front of the contact, increasing, from 0 (m).
    track_width : float
        Track width b (m).
    terrain : TerrainParams
        The ground at the start.
    ahead : TerrainParams, optional
        A second ground ahead; None: one ground.
    """

    def __init__(self, edges: list[float] | tuple[float, ...], track_width: float,
                 terrain: TerrainParams, ahead: TerrainParams | None = None) -> None:
        self.edges, self.lengths = _pieces(edges, from_front=True)
        self.contact_length = self.edges[-1]
        #: Distance between the markers that carry the profile (m): fine enough for the
        #: stiffer of the grounds.
        kw = terrain.kw if ahead is None else min(terrain.kw, ahead.kw)
        self.spacing = min(kw / SHEAR_MARKERS_PER_KW, min(self.lengths) / SHEAR_MARKERS_MIN)
        # Markers from one spacing before the front to one past the rear cover the contact.
        self._marker_count = math.ceil(self.contact_length / self.spacing) + 3
        self._offsets = np.arange(self._marker_count + 4) * self.spacing  # a margin reversing
        self.track_width = track_width
        self._cohesion_force = [terrain.c * track_width * length for length in self.lengths]
        self._tan_phi = terrain.tan_phi
        self._terrain = terrain
        #: The law's slope at zero, d(tau/tau_max)/dj = Kr (1 + a e) / Kw (1/m): the snow's
        #: elastic stiffness on unloading.
        self.stiffness = _elastic_stiffness(terrain)
        self._ahead = ahead
        if ahead is not None:
            self._ahead_stiffness = _elastic_stiffness(ahead)
            self._ahead_law = lambda j: _shear_fraction(j, ahead)
            self._ahead_cohesion_force = [ahead.c * track_width * length
                                          for length in self.lengths]
            self._laws_differ = (ahead.kw, ahead.kr) != (terrain.kw, terrain.kr)
        self.set_steady(0.0)

    # Rows of the markers' state (one column a marker): displacement, and the elastoplastic
    # state of elastoplastic_shear, and the shear fraction.
    _J, _ORIGIN, _EXCURSION, _AT_EXCURSION, _FRACTION = range(5)

    def set_steady(self, slip: float, forward: bool = True) -> None:
        """Put the profile at its steady state for a slip ``i`` (-), each point loaded on the
        law: ``j = i x`` moving forward (points entering at the front), ``j = i (L - x)``
        reversing (entering at the rear). The fractions are the first ground's law, also
        past a boundary ahead, until the next :meth:`advance` puts each marker on its own."""
        #: Position of the first marker behind the front (m); the markers follow it
        #: :attr:`spacing` apart, from the front (or from a spacing before it, reversing) to a
        #: spacing past the rear.
        self.first_marker = 0.0 if forward else -self.spacing
        x = self.first_marker + self._offsets[:self._marker_count - 1]
        j = slip * (x if forward else np.maximum(self.contact_length - x, 0.0))
        self._state = self._fresh(j)
        self._state[self._AT_EXCURSION] = self._state[self._FRACTION] = self._law(j)

    def set_steady_speeds(self, va: float, vt: float) -> None:
        """Put the profile at the steady state of a ground speed ``va`` and a track speed
        ``vt`` (m/s) held for long: the slip ``(vt - va) / max(|va|, |vt|)`` with no speed floor
        (none limits the history), entering at the front unless the larger speed is negative;
        no shear at rest."""
        speed = _transport_speed(va, vt)
        self.set_steady((vt - va) / abs(speed) if speed != 0.0 else 0.0, forward=speed >= 0.0)

    def _law(self, j: np.ndarray) -> np.ndarray:
        """``tau / tau_max`` (-) of the first ground at the displacements ``j`` (m)."""
        return _shear_fraction(j, self._terrain)

    def _fresh(self, j: np.ndarray) -> np.ndarray:
        """The state of markers just loaded from rest to ``j`` (m); their fraction is the
        law's at ``j``, which the next :func:`elastoplastic_shear` fills in (they load)."""
        state = np.zeros((5, len(j)))
        state[self._J] = j
        state[self._EXCURSION] = j
        return state

    @property
    def marker_x(self) -> np.ndarray:
        """Marker positions behind the front (m)."""
        return self.first_marker + self._offsets[:self._state.shape[1]]

    @property
    def j(self) -> np.ndarray:
        """Shear displacement along the contact at the pieces' cell centres (m), linear
        between the markers and from 0 at the entry (for reading and tests)."""
        return self._between_markers(self._state[self._J], self.cell_centres())

    def cell_centres(self, per_piece: int = 20) -> np.ndarray:
        """``per_piece`` equally spaced points in each piece, at the centres of its cells (m)."""
        return np.concatenate([a + (np.arange(per_piece) + 0.5) * (length / per_piece)
                               for a, length in zip(self.edges, self.lengths)])

    def _between_markers(self, values: np.ndarray, x: np.ndarray) -> np.ndarray:
        first, count = self.first_marker, len(values)
        last = first + (count - 1) * self.spacing
        xp, fp = self.marker_x, values
        if first > 0.0:
            xp, fp = np.concatenate(((0.0,), xp)), np.concatenate(((0.0,), fp))
        if last < self.contact_length:
            xp = np.concatenate((xp, (self.contact_length,)))
            fp = np.concatenate((fp, (0.0,)))
        return np.interp(x, xp, fp)

    def advance(self, va: float, vt: float, dt: float, on_new: float = 0.0) -> None:
        """Carry the profile over a step ``dt`` (s) at ground speed ``va`` and track speed
        ``vt`` (m/s), both held over the step, and update each marker's shear (by the second
        ground's law in the front ``on_new`` metres of the contact)."""
        slide = (vt - va) * dt
        speed = _transport_speed(va, vt)
        travel = speed * dt
        spacing = self.spacing
        length = self.contact_length
        before = self.first_marker
        first = before + travel
        state = self._state
        state[self._J] += slide
        if speed > 0.0:
            if before < 0.0:
                # Markers in front of the contact (left there by reversing) enter it now: each
                # unsheared but for the slide since it entered.
                outside = math.ceil(-before / spacing)
                inside = first + self._offsets[:outside]
                state[:, :outside] = self._fresh(slide * np.clip(inside / travel, 0.0, 1.0))
            if first >= spacing:
                # Markers that entered this step, one spacing apart, each with the slide of the
                # part of the step since it entered; those past the rear are dropped.
                entered = np.arange(math.floor(first / spacing), 0, -1) * spacing
                positions = first - entered
                state = np.concatenate((self._fresh(slide * positions / travel), state),
                                       axis=1)[:, :self._marker_count]
                first -= entered[0]
        elif speed < 0.0:  # reversing: the same at the rear
            count = state.shape[1]
            last_before = before + (count - 1) * spacing
            if last_before > length:
                outside = math.ceil((last_before - length) / spacing)
                inside = length - (first + self._offsets[count - outside:count])
                state[:, count - outside:] = self._fresh(slide * np.clip(inside / -travel, 0.0, 1.0))
            last = first + (count - 1) * spacing
            if length - last >= spacing:
                positions = last + np.arange(1, math.floor((length - last) / spacing) + 1) * spacing
                state = np.concatenate((state, self._fresh(slide * (length - positions) / -travel)),
                                       axis=1)
            if first < -spacing:  # past the front: dropped
                dropped = math.floor(-first / spacing)
                state = state[:, dropped:]
                first += dropped * spacing
        self.first_marker = first
        if self._ahead is None or on_new <= 0.0 or on_new >= length:
            # One ground under the whole contact: the first, or (all markers, those past the
            # rear too) the new one.
            stiffness, law = ((self.stiffness, self._law) if on_new < length
                              else (self._ahead_stiffness, self._ahead_law))
            state[self._FRACTION] = elastoplastic_shear(
                state[self._J], state[self._ORIGIN], state[self._EXCURSION],
                state[self._AT_EXCURSION], stiffness, law)
        else:
            # Markers ahead of the boundary (the front ones: they are in order) shear on the
            # new ground; each group's columns of the state are updated in place (views).
            count = state.shape[1]
            split = int(np.searchsorted(first + self._offsets[:count], on_new))
            groups = ((slice(0, split), self._ahead_stiffness, self._ahead_law),
                      (slice(split, count), self.stiffness, self._law))
            state[self._FRACTION] = np.concatenate([
                elastoplastic_shear(state[self._J, markers], state[self._ORIGIN, markers],
                                    state[self._EXCURSION, markers],
                                    state[self._AT_EXCURSION, markers], stiffness, law)
                for markers, stiffness, law in groups if markers.stop > markers.start])
        self._state = state

    def equivalent_slip(self) -> float:
        """The slip whose steady profile has this mean displacement (-): ``2 mean(j) / L``."""
        ends = (0.0, self.contact_length)
        return 2.0 * self._integrals(self._state[self._J], ends)[1] / self.contact_length ** 2

    def piece_fractions(self) -> list[float]:
        """Mean of ``tau / tau_max`` over each piece (-), signed as the shear."""
        integrals = self._integrals(self._state[self._FRACTION])
        return [(b - a) / length
                for (a, b), length in zip(itertools.pairwise(integrals), self.lengths)]

    def _integrals(self, values: np.ndarray, edges: tuple[float, ...] | None = None) -> list[float]:
        """The integral from the front of the contact to each piece edge (or to each of
        ``edges``, m) of the markers' values (in their unit times m), linear between the
        markers and from 0 at an end of the contact where no marker lies beyond it."""
        spacing, first = self.spacing, self.first_marker
        half = 0.5 * spacing
        count = len(values)
        # Per-call cost rules at these sizes: two array operations, then floats.
        segments = values[:-1] + values[1:]
        cumulative = segments.cumsum()  # [k]: twice the mean of the segments up to marker k+1
        item, total = values.item, cumulative.item
        last = first + (count - 1) * spacing
        out = []
        for x in (self.edges if edges is None else edges):
            if x < first:  # ahead of the first marker: the ramp from 0 at the front
                ramp = first * item(0)
                out.append(-0.5 * ramp * (1.0 - (x / first) ** 2) if first > 0.0 else 0.0)
                continue
            if x > last:  # past the last marker: the ramp to 0 at the rear
                end = self.contact_length - last
                up_to_last = half * total(count - 2)
                beyond = x - last
                out.append(up_to_last + item(count - 1) * beyond * (1.0 - 0.5 * beyond / end))
                continue
            at = (x - first) / spacing
            index = min(int(at), count - 2)
            part = at - index
            left = item(index)
            inside = spacing * part * (left + 0.5 * part * (item(index + 1) - left))
            out.append((half * total(index - 1) if index > 0 else 0.0) + inside)
        front = out[0]
        return [value - front for value in out]

    def forces_and_uniform(self, loads: list[float] | tuple[float, ...], share: float,
                           on_new: float = 0.0) -> tuple[list[float], float]:
        """Each piece's force under its load and the uniform reference (N), from the current
        profile: the same sequences as :meth:`TrackShear.forces_and_uniform` gives for a slip.
        With a second ground, its strength acts on the front ``on_new`` metres."""
        cohesion_force, tan_phi = self._cohesion_force, self._tan_phi
        if self._ahead is not None and on_new > 0.0:
            if on_new < self.contact_length:
                return self._crossing_forces(loads, share, on_new)
            # wholly on the new ground: its strength over every piece
            cohesion_force, tan_phi = self._ahead_cohesion_force, self._ahead.tan_phi
        fractions = self.piece_fractions()
        out = [0.0 if load <= 0.0 else (cohesion + load * tan_phi) * fraction
               for load, cohesion, fraction in zip(loads, cohesion_force, fractions)]
        if share <= 0.0:
            return out, 0.0
        uniform = sum((cohesion + share * tan_phi) * fraction
                      for load, cohesion, fraction in zip(loads, cohesion_force, fractions)
                      if load > 0.0)
        return out, uniform

    def _crossing_forces(self, loads: list[float] | tuple[float, ...], share: float,
                         on_new: float) -> tuple[list[float], float]:
        """:meth:`forces_and_uniform` with the front ``on_new`` metres on the second ground:
        ``sum over parts of (c b + W_k tan(phi) / l_k) int_part tau / tau_max dx``, for
        ``0 < on_new < L``."""
        boundary = on_new
        cuts = sorted({*self.edges, boundary})
        values = self._state[self._FRACTION]
        at = dict(zip(cuts, self._integrals(values, tuple(cuts))))
        # The shear fraction jumps between two laws at the boundary; the trapezoid would
        # spread the jump over the markers' segment across it. There each side keeps its own
        # marker's value instead, up to the boundary (where the laws are one, no jump).
        positions = self.marker_x
        split = int(np.searchsorted(positions, boundary))
        if self._laws_differ and 0 < split < len(values):
            x0, x1 = positions[split - 1], positions[split]
            f0, f1 = values.item(split - 1), values.item(split)

            def linear(x: float) -> float:  # the trapezoid's integral from x0 to x <= x1
                return (x - x0) * (f0 + 0.5 * (f1 - f0) * (x - x0) / (x1 - x0))

            def held(x: float) -> float:
                return f0 * (min(x, boundary) - x0) + f1 * max(x - boundary, 0.0)

            for cut in cuts:
                if cut > x0:
                    end = min(cut, x1)
                    at[cut] += held(end) - linear(end)
        grounds = ((self._ahead.c, self._ahead.tan_phi), (self._terrain.c, self._tan_phi))
        width = self.track_width

        def piece_force(k: int, load: float) -> float:
            start, end = self.edges[k], self.edges[k + 1]
            parts = ((start, min(end, boundary), grounds[0]), (max(start, boundary), end,
                                                               grounds[1]))
            return sum((cohesion * width + load * tan_phi / self.lengths[k]) * (at[b] - at[a])
                       for a, b, (cohesion, tan_phi) in parts if b > a)

        out = [0.0 if load <= 0.0 else piece_force(k, load) for k, load in enumerate(loads)]
        if share <= 0.0:
            return out, 0.0
        return out, sum(piece_force(k, share) for k, load in enumerate(loads) if load > 0.0)


def peak_slip(vehicle: VehicleParams, terrain: TerrainParams) -> float:
    """Slip ratio in (0, 1] at which the uniform-pressure tractive force peaks (-).

    The peak sits at ``u* = i* L / Kw`` where d/du of the mean shear fraction vanishes; u*
    depends on Kr alone (2.13 for Kr = 0.66). Found by golden-section search; a shear law with
    no hump within i <= 1 gives 1. Scalar parameters only (a batch resolves it run by run).
    """
    u_max = vehicle.track_length / terrain.kw
    hump_half = _hump_half(terrain.kr)

    def mean_fraction(u: float) -> float:
        return _mean_shear(-u, hump_half, _ScalarOps)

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


def has_traction_peak(vehicle: VehicleParams, terrain: TerrainParams) -> bool:
    """Whether the uniform-pressure traction peaks at a slip below 1.

    The peak's ``u* = i* L / Kw`` depends on Kr alone; a contact short against Kw
    (``L / Kw`` below u*, as a 0.5 m track on frozen snow) has its traction rise all the way
    to slip 1, and :func:`peak_slip` then gives 1: no slip for the controller to hold at the
    peak. Scalars only.
    """
    return peak_slip(vehicle, terrain) < 1.0 - 1e-9


def steepest_grade(vehicle: VehicleParams, terrain: TerrainParams, speed: float,
                   slip: float | None = None) -> float:
    """The steepest slope (deg) on which the traction at ``slip`` still outpulls the weight's
    share along it and the resistance at ``speed``.

    Solves ``H(i, M g cos) - R(speed) = M g sin`` by bisection: the left side falls and the
    right rises with the grade. At rest the resistance fades out (``tanh(v / 0.1)``), so
    ``speed = 0`` gives the steepest slope a vehicle can hold, crawling. Scalars only.

    Parameters
    ----------
    vehicle, terrain :
        Parameters; ``terrain.grade_deg`` is ignored.
    speed : float
        Vehicle speed the resistance is taken at (m/s).
    slip : float, optional
        Slip ratio held (-); the terrain's peak (:func:`peak_slip`) by default.

    Returns
    -------
    float
        The grade (deg), in [0, 90); 0 where even level ground is too much.
    """
    if slip is None:
        slip = peak_slip(vehicle, terrain)

    def surplus(grade: float) -> float:
        ground = TerrainModel(vehicle, dataclasses.replace(terrain, grade_deg=grade))
        return (ground.traction(slip) - ground.resistance(speed)
                - vehicle.mass * ground.grade_acceleration)

    low, high = 0.0, 90.0
    if surplus(low) <= 0.0:
        return 0.0
    for _ in range(60):  # 90 deg / 2^60: below a float's resolution of the result
        middle = 0.5 * (low + high)
        if surplus(middle) > 0.0:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


def normal_load(vehicle: VehicleParams, terrain: TerrainParams) -> Number:
    """Load the ground carries under both tracks (N): ``M g cos(grade)``.

    On level ground (``terrain.grade_deg = 0``, the paper's case) the weight itself.

    Parameters
    ----------
    vehicle, terrain :
        Parameters, or "array dataclasses" of one value per run (then an array).
    """
    return vehicle.weight * terrain.grade_cos


def compaction_resistance(weight: Number, vehicle: VehicleParams, terrain: TerrainParams) -> Number:
    """Bekker compaction resistance of both tracks (N), sinkage capped at the snow depth.

    ``k = kc/b + kphi``, ``z = min((p/k)^(1/n), h)``, ``Rc = 2 b k z^(n+1)/(n+1)`` with the
    mean pressure ``p = W / (2 b L)``. On arrays the powers are taken element by element with
    the scalar ``pow`` (:func:`per_element`).
    """
    b = vehicle.track_width
    pressure = weight / (2.0 * b * vehicle.track_length)
    modulus = terrain.kc / b + terrain.kphi
    sinkage = per_element(_capped_sinkage, pressure / modulus, 1.0 / terrain.n, terrain.depth)
    return 2.0 * b * modulus * per_element(pow, sinkage, terrain.n + 1.0) / (terrain.n + 1.0)


def _capped_sinkage(ratio: float, exponent: float, depth: float) -> float:
    """``min(ratio^exponent, depth)`` (m): Bekker's sinkage ``(p/k)^(1/n)`` capped at the
    snow's depth, which a small n would otherwise overflow on the way (n = 0.01)."""
    try:
        return min(pow(ratio, exponent), depth)
    except OverflowError:
        return depth


def internal_resistance(va: Number, mass: Number) -> Number:
    """Running-gear resistance of a tracked vehicle (N): ``m_t (222 + 3 V)``, Wong.

    ``m_t`` is the mass in tonnes and ``V`` the speed in km/h (its magnitude).
    """
    at_rest, per_speed = _internal_coefficients(mass / 1000.0)
    return _rolling(_ops(va, at_rest).abs(va), at_rest, per_speed)


def aerodynamic_resistance(va: Number, vehicle: VehicleParams) -> Number:
    """Aerodynamic drag ``0.5 rho Cd A va |va|`` (N), signed with the speed."""
    drag = _drag_coefficient(vehicle)
    return _aerodynamic(va, _ops(va, drag).abs(va), drag)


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
        Normal load (N); :func:`normal_load` by default.
    """
    if weight is None:
        weight = normal_load(vehicle, terrain)
    terms = _resistance_terms(weight, vehicle, terrain)
    xp = _ops(va, *terms)
    return _resistance(va, xp.abs(va), *terms, xp)


def sprocket_friction(vt: Number, vehicle: VehicleParams) -> Number:
    """Friction torque of one side's running gear referred to its sprocket (N m).

    ``Tw = Tw0 tanh(vt / 0.1)``: opposes the track's motion and fades out at rest.
    """
    return vehicle.tw0 * _rest_fade(vt, _ops(vt, vehicle.tw0))


class TerrainModel:
    """The terrain physics of one vehicle on one snow, state-independent terms precomputed.

    What the plants and the estimator evaluate every step: slip, traction, resistance and
    sprocket friction, through the same kernels as the functions of this module. Built once
    per run (or once per batch, from array dataclasses: then every attribute is an array of one
    value per run and the methods take and return arrays).

    Parameters
    ----------
    vehicle : VehicleParams
    terrain : TerrainParams
    weight : float or ndarray, optional
        Normal load on both tracks (N); :func:`normal_load` by default (the weight M g on
        level ground).
    xp : module, optional
        ``numpy`` to work on arrays even when every parameter is a float (a batch of runs that
        differ elsewhere); chosen from the parameters by default.

    Attributes
    ----------
    xp : module or class
        numpy, or the float namespace (:func:`ops_for`).
    weight : float or ndarray
        Normal load (N).
    grade_acceleration : float or ndarray
        ``g sin(grade)`` (m/s^2): how the slope pulls the vehicle back (0 on level ground).
    """

    __slots__ = ("xp", "weight", "grade_acceleration", "_traction_terms", "_resistance_terms",
                 "_tw0")

    def __init__(self, vehicle: VehicleParams, terrain: TerrainParams,
                 weight: Number | None = None, xp: Any = None) -> None:
        if weight is None:
            weight = normal_load(vehicle, terrain)
        self.xp = ops_for(vehicle, terrain, weight) if xp is None else xp
        self.weight = weight
        self.grade_acceleration = GRAVITY * terrain.grade_sin
        self._traction_terms = _traction_terms(weight, vehicle, terrain)
        self._resistance_terms = _resistance_terms(weight, vehicle, terrain)
        self._tw0 = vehicle.tw0

    @property
    def drag_coefficient(self) -> Number:
        """``0.5 rho Cd A`` (kg/m): the air drag is this times ``va |va|``."""
        return self._resistance_terms[2]

    @property
    def resistance_at_rest(self) -> Number:
        """``Rc + 222 m_t`` (N): the ground and running-gear resistance that fades in as
        ``tanh(va / 0.1)`` off rest, its steepest slope there this over 0.1 m/s."""
        return self._resistance_terms[0]

    def slip_and_denominator(self, va: Number, vt: Number,
                             abs_va: Number | None = None) -> tuple[Number, Number]:
        """Slip ratio (-) and the speed it is referred to, ``max(|va|, |vt|, v_floor)`` (m/s).

        ``abs_va`` is ``|va|`` if already known (the resistance needs it too).
        """
        xp = self.xp
        if abs_va is None:
            abs_va = xp.abs(va)
        denominator = _denominator(abs_va, xp.abs(vt), xp)
        return (vt - va) / denominator, denominator

    def traction(self, slip: Number) -> Number:
        """Tractive force H of both tracks (N), as :func:`tractive_force`."""
        peak_force, minus_u_per_slip, hump_half = self._traction_terms
        return _traction(slip, peak_force, minus_u_per_slip, hump_half, self.xp)

    def resistance(self, va: Number, abs_va: Number | None = None) -> Number:
        """Motion resistance R(va) (N), as :func:`motion_resistance`; ``abs_va`` = ``|va|``."""
        at_rest, per_speed, drag = self._resistance_terms
        xp = self.xp
        return _resistance(va, xp.abs(va) if abs_va is None else abs_va, at_rest, per_speed,
                           drag, xp)

    def resistance_parts(self, va: Number) -> tuple[Number, Number]:
        """The two parts of :meth:`resistance` (N): ground (compaction and running gear, faded
        out at rest) and air drag; the engine applies them at different points."""
        at_rest, per_speed, drag = self._resistance_terms
        xp = self.xp
        abs_va = xp.abs(va)
        return (_ground_resistance(va, abs_va, at_rest, per_speed, xp),
                _aerodynamic(va, abs_va, drag))

    def rest_fade(self, v: Number) -> Number:
        """``tanh(v / 0.1)`` (-), the fade-out of friction and resistance at rest."""
        return _rest_fade(v, self.xp)

    def friction(self, vt: Number) -> Number:
        """Sprocket friction torque of one side (N m), as :func:`sprocket_friction`."""
        return self._tw0 * _rest_fade(vt, self.xp)


def _uniform_piece_terms(weight: Any, vehicle: VehicleParams,
                         terrain: TerrainParams) -> tuple[Any, Any, Any, Any]:
    """State-independent terms of a piece of both tracks' contact under uniform pressure:
    ``((A c + W tan phi) / L, 1 / Kw, Kr, a e / 2)``: the shear strength per metre of contact
    (N/m), and the shear law's constants."""
    cohesion, friction = _strength_parts(weight, vehicle, terrain)
    return ((cohesion + friction) / vehicle.track_length, 1.0 / terrain.kw, terrain.kr,
            _hump_half(terrain.kr))


def _uniform_piece(slip: Number, x_start: Number, x_end: Number,
                   terms: tuple[Any, Any, Any, Any], xp: Any) -> Number:
    """Traction of the contact between ``x_start`` and ``x_end`` behind its front (m) under
    uniform pressure (N): ``sign(i) (strength per metre) [I(u1) - I(u0)] Kw / |i|``.

    Over the whole contact it is :meth:`TerrainModel.traction` (to rounding); at zero slip and
    on a piece of no length it is 0. It is :func:`_piece_force`'s last step written with the
    strength per metre of contact instead of a piece's load and length, whose pressure, load
    over length, a piece of no length (a boundary at the contact's end) would make 0/0.
    """
    per_length, inv_kw, kr, hump_half = terms
    abs_slip = xp.abs(slip)
    scale = abs_slip * inv_kw
    change = (_shear_integral(scale * x_end, kr, hump_half, xp)
              - _shear_integral(scale * x_start, kr, hump_half, xp))
    return xp.sign(slip) * per_length * change / xp.maximum(scale, 1e-300)


class TerrainCrossing:
    """The contact of both tracks crossing from one ground onto another (``[terrain_change]``).

    The boundary is square to the heading, ``start`` metres ahead of the front of the contact
    at t = 0. While ``0 < distance - start < L`` (``distance`` travelled, L the contact
    length), the front ``s = distance - start`` of each contact is on the new ground and the
    rest on the old one. The shear displacement along the contact stays ``j = |i| x``, for it
    is the belt's slide over whatever lies under it; each part shears by its own ground's law
    under the uniform pressure of eq. 2, so the traction is the sum of two
    :func:`piece_tractive_force` pieces and moves from one ground's H(i) to the other's as the
    contact passes the boundary (the multibody cuts its road wheels' pieces the same way,
    :class:`CrossingShear`). The compaction resistance is the work of making the rut, done at the
    front of the contact: it is the new ground's from the moment the front reaches it. The
    running gear and the air do not change.

    Parameters
    ----------
    vehicle : VehicleParams
    before, after : TerrainParams
        The ground at the start and the new ground (scalar or "array dataclasses").
    start : float or ndarray
        Distance from the front of the contact to the new ground at t = 0 (m).
    weight : float or ndarray, optional
        Normal load on both tracks (N); :func:`normal_load` of ``before`` by default.
    xp : module, optional
        As for :class:`TerrainModel`.

    Attributes
    ----------
    before, after : TerrainModel
        The two grounds' models.
    """

    __slots__ = ("_after_piece", "_before_piece", "after", "before", "length", "start", "xp")

    def __init__(self, vehicle: VehicleParams, before: TerrainParams, after: TerrainParams,
                 start: Number, weight: Number | None = None, xp: Any = None) -> None:
        if weight is None:
            weight = normal_load(vehicle, before)
        if xp is None:
            xp = ops_for(vehicle, before, after, start, weight)
        self.xp = xp
        self.before = TerrainModel(vehicle, before, weight, xp)
        self.after = TerrainModel(vehicle, after, weight, xp)
        self.start = start
        self.length = vehicle.track_length
        self._before_piece = _uniform_piece_terms(weight, vehicle, before)
        self._after_piece = _uniform_piece_terms(weight, vehicle, after)

    def on_new_ground(self, distance: Number) -> Number:
        """Length of each track's contact on the new ground (m), from 0 to L, after the
        vehicle has travelled ``distance`` (m)."""
        xp = self.xp
        return xp.minimum(xp.maximum(distance - self.start, 0.0), self.length)

    def traction(self, slip: Number, distance: Number) -> Number:
        """Tractive force H of both tracks (N) at ``slip`` after travelling ``distance`` (m):
        the old ground's H(i) before the boundary, the new one's past it, and between the two
        pieces' sum."""
        xp = self.xp
        on_new = self.on_new_ground(distance)
        if xp is not np:
            if on_new <= 0.0:
                return self.before.traction(slip)
            if on_new >= self.length:
                return self.after.traction(slip)
        else:
            # Most ticks of a batch have every run on one side of the boundary: skip the rest.
            if _max_of(on_new, axis=None) <= 0.0:
                return self.before.traction(slip)
            if _min_of(on_new, axis=None) >= self.length:
                return self.after.traction(slip)
        across = (_uniform_piece(slip, 0.0, on_new, self._after_piece, xp)
                  + _uniform_piece(slip, on_new, self.length, self._before_piece, xp))
        if xp is not np:
            return across
        return np.where(on_new <= 0.0, self.before.traction(slip),
                        np.where(on_new >= self.length, self.after.traction(slip), across))

    def _ground(self, distance: Number) -> Any:
        """Where the front of the contact is on the new ground (bool, or bool array)."""
        return distance - self.start > 0.0

    def resistance(self, va: Number, abs_va: Number, distance: Number) -> Number:
        """Motion resistance R (N), as :meth:`TerrainModel.resistance`, with the compaction
        of the ground under the front of the contact."""
        on_new = self._ground(distance)
        if self.xp is not np:
            return (self.after if on_new else self.before).resistance(va, abs_va)
        if not _or_of(on_new, axis=None):
            return self.before.resistance(va, abs_va)
        if _and_of(on_new, axis=None):
            return self.after.resistance(va, abs_va)
        return np.where(on_new, self.after.resistance(va, abs_va),
                        self.before.resistance(va, abs_va))

    def resistance_parts(self, va: Number, distance: Number) -> tuple[Number, Number]:
        """:meth:`TerrainModel.resistance_parts` of the ground under the front of the contact
        (the multibody's, on floats)."""
        return (self.after if self._ground(distance) else self.before).resistance_parts(va)


class CrossingShear:
    """:class:`TrackShear` of a track whose contact crosses from one ground onto another:
    the engine's road-wheel pieces under :class:`TerrainCrossing`'s split.

    A piece wholly on one ground has that ground's force; the piece the boundary cuts is two
    pieces, each with the share of the wheel's load its length carries (the pressure is
    uniform along a wheel's piece) and its own ground's law.

    Parameters
    ----------
    edges : sequence of float
        Piece bounds behind the front of the contact, increasing (m).
    track_width : float
        Track width b (m).
    before, after : TerrainParams
        The ground at the start and the new ground.
    """

    def __init__(self, edges: list[float] | tuple[float, ...], track_width: float,
                 before: TerrainParams, after: TerrainParams) -> None:
        self.before = TrackShear(edges, track_width, before)
        self.after = TrackShear(edges, track_width, after)
        self.edges = self.before.edges

    def forces_and_uniform(self, slip: float, loads: list[float] | tuple[float, ...],
                           share: float, on_new: float) -> tuple[list[float], float]:
        """:meth:`TrackShear.forces_and_uniform` with the front ``on_new`` metres of the
        contact on the new ground (:meth:`TerrainCrossing.on_new_ground`)."""
        edges = self.edges
        if on_new <= edges[0]:
            return self.before.forces_and_uniform(slip, loads, share)
        if on_new >= edges[-1]:
            return self.after.forces_and_uniform(slip, loads, share)
        forces = self._forces(slip, loads, on_new)
        if share <= 0.0:
            return forces, 0.0
        uniform = sum(self._forces(slip, [share if load > 0.0 else 0.0 for load in loads],
                                   on_new))
        return forces, uniform

    def _forces(self, slip: float, loads: list[float] | tuple[float, ...],
                on_new: float) -> list[float]:
        """Each piece's force (N): the sum of its parts on each ground, each part carrying
        the wheel's load in proportion to its length (a wheel off the ground: none)."""
        out = []
        for load, start, end in zip(loads, self.edges, self.edges[1:]):
            if load <= 0.0:
                out.append(0.0)
                continue
            parts = ((self.after, start, min(end, on_new)), (self.before, max(start, on_new), end))
            out.append(sum(ground.part_force(slip, a, b, load * ((b - a) / (end - start)))
                           for ground, a, b in parts if b > a))
        return out
