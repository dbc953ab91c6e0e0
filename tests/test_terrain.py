"""The snow physics against closed forms, quadrature and the reference table (PHYSICS 3, 5)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import numpy as np
import pytest

from stctv_bullet.params import TERRAIN_PRESETS, VehicleParams
from stctv_bullet.plants.bullet.urdf import VehicleLayout
from stctv_bullet.terrain import (
    ShearHistory,
    compaction_resistance,
    elastoplastic_shear,
    hump_coefficient,
    internal_resistance,
    motion_resistance,
    peak_slip,
    piece_tractive_force,
    shear_stress,
    slip_ratio,
    sprocket_friction,
    tractive_force,
)

VEHICLE = VehicleParams()
SNOW = TERRAIN_PRESETS["frozen_snow"]
W = VEHICLE.weight


def quadrature_force(slip: float, x0: float, x1: float, load: float, width: float,
                     terrain=SNOW, points: int = 200_001) -> float:
    """int tau(|i| x) b dx over a piece by composite Simpson, independent of the closed form."""
    x = np.linspace(x0, x1, points)
    pressure = load / (width * (x1 - x0))
    tau = shear_stress(abs(slip) * x, terrain.c + pressure * terrain.tan_phi, terrain)
    h = (x1 - x0) / (points - 1)
    simpson = h / 3.0 * (tau[0] + tau[-1] + 4.0 * tau[1:-1:2].sum() + 2.0 * tau[2:-1:2].sum())
    return math.copysign(simpson * width, slip)


@pytest.mark.parametrize("slip", [0.005, 0.05, 0.2, 0.5, 1.0, -0.3])
@pytest.mark.parametrize("preset", sorted(TERRAIN_PRESETS))
def test_closed_form_matches_quadrature(slip: float, preset: str) -> None:
    terrain = TERRAIN_PRESETS[preset]
    per_track = quadrature_force(slip, 0.0, VEHICLE.track_length, W / 2, VEHICLE.track_width,
                                 terrain)
    assert tractive_force(slip, W, VEHICLE, terrain) == pytest.approx(2 * per_track, rel=1e-9)


@pytest.mark.parametrize(
    "slip, ratio", [(0.02, 0.106), (0.05, 0.207), (0.10, 0.286), (0.20, 0.318),
                    (0.30, 0.310), (0.50, 0.290), (1.00, 0.270)])
def test_reference_traction_table(slip: float, ratio: float) -> None:
    # PHYSICS section 5 gives H/W to three decimals: half a unit of the last digit.
    assert tractive_force(slip, W, VEHICLE, SNOW) / W == pytest.approx(ratio, abs=5e-4)


def bekker_compaction(weight: float, vehicle: VehicleParams = VEHICLE, terrain=SNOW) -> float:
    """PHYSICS section 3, written out here: ``Rc = 2 b k z^(n+1) / (n+1)`` of both tracks, with
    ``k = kc/b + kphi``, the sinkage ``z = min((p/k)^(1/n), h)`` and ``p = W / (2 b L)``."""
    b, n = vehicle.track_width, terrain.n
    k = terrain.kc / b + terrain.kphi
    pressure = weight / (2.0 * b * vehicle.track_length)
    sinkage = min((pressure / k) ** (1.0 / n), terrain.depth)
    return 2.0 * b * k * sinkage ** (n + 1.0) / (n + 1.0)


def test_reference_resistances() -> None:
    assert compaction_resistance(W, VEHICLE, SNOW) == pytest.approx(439.0, abs=0.5)
    assert compaction_resistance(W, VEHICLE, SNOW) == pytest.approx(bekker_compaction(W),
                                                                     rel=1e-12)
    assert internal_resistance(0.0, VEHICLE.mass) == pytest.approx(2517.0, abs=0.5)


@pytest.mark.parametrize("speed", [-3.0, 0.0, 0.05, 1.0, 13.8])
def test_motion_resistance_is_its_parts(speed: float) -> None:
    """PHYSICS section 2: R = (Rc + Rr(v)) tanh(v / 0.1) + Rd(v), each part by its own
    function; the drag written out, 0.5 rho Cd A v |v| (13.8 m/s: 588 N)."""
    from stctv_bullet.params import AIR_DENSITY
    from stctv_bullet.terrain import aerodynamic_resistance

    drag = 0.5 * AIR_DENSITY * VEHICLE.cd * VEHICLE.frontal_area * speed * abs(speed)
    assert aerodynamic_resistance(speed, VEHICLE) == pytest.approx(drag, rel=1e-12, abs=0.0)
    parts = ((compaction_resistance(W, VEHICLE, SNOW) + internal_resistance(speed, VEHICLE.mass))
             * math.tanh(speed / 0.1) + aerodynamic_resistance(speed, VEHICLE))
    assert motion_resistance(speed, VEHICLE, SNOW) == pytest.approx(parts, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("pieces", [1, 2, 5, 37])
@pytest.mark.parametrize("slip", [1e-7, 0.01, 0.2, 0.9, -0.2, -1.0])
def test_equal_pieces_reproduce_closed_form(pieces: int, slip: float) -> None:
    x = np.linspace(0.0, VEHICLE.track_length, pieces + 1)
    load = W / 2 / pieces
    one_track = piece_tractive_force(slip, x[:-1], x[1:], np.full(pieces, load),
                                     VEHICLE.track_width, SNOW).sum()
    assert 2 * one_track == pytest.approx(tractive_force(slip, W, VEHICLE, SNOW), rel=1e-10)


def test_piece_matches_quadrature_with_its_own_pressure() -> None:
    # A rear piece carrying a heavy load: the shear there starts from |i| x0, not from zero.
    got = piece_tractive_force(0.15, 1.6, 2.1, 30_000.0, VEHICLE.track_width, SNOW)
    assert got == pytest.approx(quadrature_force(0.15, 1.6, 2.1, 30_000.0, VEHICLE.track_width),
                                rel=1e-9)


def test_load_transfer_to_the_rear_changes_traction() -> None:
    # Same total load, shifted rearward where the shear displacement is larger: for slip below
    # the peak the rear pieces are further up the shear curve, so traction rises.
    x = np.linspace(0.0, VEHICLE.track_length, 6)
    uniform = np.full(5, W / 10)
    rearward = uniform * np.array([0.6, 0.8, 1.0, 1.2, 1.4])
    f = lambda loads: piece_tractive_force(0.05, x[:-1], x[1:], loads, VEHICLE.track_width,
                                           SNOW).sum()
    assert rearward.sum() == pytest.approx(uniform.sum())
    assert f(rearward) > f(uniform)


def test_shear_law_shape() -> None:
    tau_max = 10_000.0
    assert shear_stress(0.0, tau_max, SNOW) == 0.0
    assert shear_stress(SNOW.kw, tau_max, SNOW) == pytest.approx(tau_max, rel=1e-12)
    assert shear_stress(60 * SNOW.kw, tau_max, SNOW) == pytest.approx(SNOW.kr * tau_max, rel=1e-12)
    j = np.linspace(0.0, 5 * SNOW.kw, 2001)
    assert np.max(shear_stress(j, tau_max, SNOW)) == pytest.approx(tau_max, rel=1e-5)


def test_peak_slip() -> None:
    peak = peak_slip(VEHICLE, SNOW)
    assert peak == pytest.approx(0.20, abs=5e-4)  # the premise of the frozen_snow calibration
    # u* = i* L / Kw = 2.13 for Kr = 0.66 (PHYSICS section 3)
    assert peak * VEHICLE.track_length / SNOW.kw == pytest.approx(2.13, abs=0.005)
    h = lambda i: tractive_force(i, W, VEHICLE, SNOW)
    assert h(peak) / W == pytest.approx(0.844 * (2 * VEHICLE.track_width * VEHICLE.track_length
                                                 * SNOW.c + W * SNOW.tan_phi) / W, rel=1e-3)
    assert h(peak) > h(peak - 1e-3) and h(peak) > h(peak + 1e-3)
    assert h(1.0) / h(peak) == pytest.approx(0.85, abs=0.005)
    literature_snow = TERRAIN_PRESETS["snow_literature"]
    literature = peak_slip(VEHICLE, literature_snow)
    assert 0.015 < literature < 0.025  # "near 2 % slip"
    # The same snow but for Kw: the peak's u* = i* L / Kw depends on Kr alone, so the peak
    # slip scales with Kw exactly (measured to 2e-9).
    assert dataclasses.replace(literature_snow, kw=SNOW.kw) == SNOW
    assert literature / peak == pytest.approx(literature_snow.kw / SNOW.kw, rel=1e-6)


def test_traction_is_odd_and_linear_at_small_slip() -> None:
    for i in (1e-9, 1e-4, 0.07, 0.6):
        assert tractive_force(-i, W, VEHICLE, SNOW) == -tractive_force(i, W, VEHICLE, SNOW)
    assert tractive_force(0.0, W, VEHICLE, SNOW) == 0.0
    stiffness = [tractive_force(i, W, VEHICLE, SNOW) / i for i in (1e-9, 1e-7, 1e-6)]
    assert stiffness[0] == pytest.approx(stiffness[2], rel=1e-5)


def test_scalar_and_array_paths_agree() -> None:
    slips = np.array([-1.0, -0.2, -1e-6, 0.0, 1e-6, 2e-4, 0.2, 1.0])
    array = tractive_force(slips, W, VEHICLE, SNOW)
    scalar = [tractive_force(float(i), W, VEHICLE, SNOW) for i in slips]
    np.testing.assert_allclose(array, scalar, rtol=1e-14, atol=0)
    speeds = np.array([0.0, 0.05, 3.0, 20.0])
    np.testing.assert_allclose(motion_resistance(speeds, VEHICLE, SNOW),
                               [motion_resistance(float(v), VEHICLE, SNOW) for v in speeds],
                               rtol=1e-14)


def test_slip_ratio_signs_and_limits() -> None:
    assert slip_ratio(8.0, 10.0) == pytest.approx(0.2)      # driving: 1 - va/vt
    assert slip_ratio(10.0, 8.0) == pytest.approx(-0.2)     # braking: vt/va - 1
    assert slip_ratio(10.0, 0.0) == -1.0                    # locked track
    assert slip_ratio(0.0, 10.0) == 1.0                     # spinning on the spot
    assert slip_ratio(0.0, 0.0) == 0.0
    assert slip_ratio(0.0, 0.05) == pytest.approx(0.5)      # the 0.1 m/s floor


def test_sinkage_is_capped_by_snow_depth() -> None:
    deep = replace(SNOW, depth=10.0)
    shallow = replace(SNOW, depth=0.05)
    rc = compaction_resistance(W, VEHICLE, SNOW)
    assert compaction_resistance(W, VEHICLE, deep) > rc > compaction_resistance(W, VEHICLE, shallow)
    # uncapped: the full Bekker sinkage (p/k)^(1/n)
    k = SNOW.kc / VEHICLE.track_width + SNOW.kphi
    z = (W / (2 * VEHICLE.track_width * VEHICLE.track_length) / k) ** (1 / SNOW.n)
    expected = 2 * VEHICLE.track_width * k * z ** (SNOW.n + 1) / (SNOW.n + 1)
    assert compaction_resistance(W, VEHICLE, deep) == pytest.approx(expected, rel=1e-12)


def test_resistance_vanishes_at_rest_and_opposes_motion() -> None:
    assert motion_resistance(0.0, VEHICLE, SNOW) == 0.0
    assert motion_resistance(5.0, VEHICLE, SNOW) > 0.0
    assert motion_resistance(-5.0, VEHICLE, SNOW) == -motion_resistance(5.0, VEHICLE, SNOW)
    # At speed, Rc + Rr(V) + Rd(V); near rest the ground's part fades as tanh(va / 0.1 m/s)
    # (PHYSICS section 2) and air drag needs no fading. Wong's Rr = m_t (222 + 3 V[km/h]).
    for v in (10.0, 0.05, 0.01):
        rolling = bekker_compaction(W) + 11.34 * (222.0 + 3.0 * 3.6 * v)
        expected = rolling * math.tanh(v / 0.1) + 0.5 * 1.225 * 0.9 * 5.6 * v * v
        assert motion_resistance(v, VEHICLE, SNOW) == pytest.approx(expected, rel=1e-12)


def test_sprocket_friction_fades_at_rest() -> None:
    """``Tw(vt) = Tw0 tanh(vt / 0.1 m/s)`` per side (PHYSICS section 2), odd in vt."""
    for vt in (5.0, 0.05, 0.01, -0.05):
        assert sprocket_friction(vt, VEHICLE) == pytest.approx(100.0 * math.tanh(vt / 0.1),
                                                               rel=1e-12)
    assert sprocket_friction(0.0, VEHICLE) == 0.0


@pytest.mark.parametrize("slip", [0.0, 1e-7, 0.0176, 0.2, -0.5, 1.0])
def test_contiguous_pieces_equal_the_general_piece_law(slip: float) -> None:
    """The engine's per-edge fast path (TrackShear) gives the same forces as
    piece_tractive_force, and no force (not even cohesion) on a piece without load."""
    from stctv_bullet.terrain import TrackShear

    edges = list(np.linspace(0.0, VEHICLE.track_length, 6))
    loads = [10_000.0, 12_000.0, 0.0, 9_000.0, 15_000.0]
    fast = TrackShear(edges, VEHICLE.track_width, SNOW).forces(slip, loads)
    general = piece_tractive_force(slip, np.array(edges[:-1]), np.array(edges[1:]),
                                   np.array(loads), VEHICLE.track_width, SNOW)
    general = np.where(np.array(loads) > 0.0, general, 0.0)
    np.testing.assert_allclose(fast, general, rtol=1e-13, atol=1e-9)
    assert fast[2] == 0.0


def shear_build_up_length(slip: float, vehicle: VehicleParams, terrain) -> float:
    """Brush model of a rigid track: after a small step in slip, the distance s the belt
    travels through its contact until the traction has settled, as the travel of a first-order
    lag with the same area between response and final value (m).

    An element that entered the contact before the step keeps its shear displacement and adds
    the new slip's share from then on: the step changes j at x (behind the front) by
    d_slip * min(x, s). So the traction's change is int tau'(slip x) min(x, s) dx over the
    contact, which settles at s = L.
    """
    length = vehicle.track_length
    x = np.linspace(0.0, length, 4001)
    h = 1e-7
    slope = (shear_stress(slip * x + h, 1.0, terrain) - shear_stress(slip * x, 1.0, terrain)) / h
    final = np.trapezoid(slope * x, x)
    s = np.linspace(0.0, length, 801)
    response = np.array([np.trapezoid(slope * np.minimum(x, si), x) for si in s]) / final
    return float(np.trapezoid(1.0 - response, s))


def test_a_tracks_shear_builds_up_over_a_third_of_its_contact_at_small_slip() -> None:
    """The basis of the engine's relaxation length (README, "How long the relaxation length
    should be"): at small slip the shear law is linear, the response to a slip step is
    1 - (1 - s/L)^2, and its first-order equivalent is L/3 (0.89 m for the M113); below the
    peak it shortens from there as the slip grows (rear elements near the peak respond less)."""
    vehicle = VehicleParams()
    snow = TERRAIN_PRESETS["frozen_snow"]
    assert shear_build_up_length(1e-4, vehicle, snow) == pytest.approx(
        vehicle.track_length / 3.0, rel=2e-3)
    lengths = [shear_build_up_length(i, vehicle, snow) for i in (0.01, 0.05, 0.1)]
    assert vehicle.track_length / 3.0 > lengths[0] > lengths[1] > lengths[2] > 0.0


def test_the_float_namespace_takes_minima_and_maxima_as_numpy_does() -> None:
    """A run alone and in a batch must compute the same: numpy's minimum and maximum pass a NaN
    on from either argument, and so must the float namespace (the builtin min and max drop a
    second-argument NaN, which let a NaN torque command through the actuator as full torque)."""
    from stctv_bullet.terrain import _ScalarOps

    values = [-1.0, 0.0, 2.5, math.inf, -math.inf, math.nan]
    for a in values:
        for b in values:
            for name in ("minimum", "maximum"):
                got = getattr(_ScalarOps, name)(a, b)
                expected = float(getattr(np, name)(a, b))
                assert got == expected or (math.isnan(got) and math.isnan(expected)), (name, a, b)


def test_track_shear_uniform_traction_telescopes_into_the_closed_form() -> None:
    """The engine's uniform-pressure reference: every piece under the same share is one piece
    over the whole contact, i.e. the closed form for one track; a wheel off the ground drops
    its piece from the sum."""
    from stctv_bullet.plants.bullet.urdf import VehicleLayout
    from stctv_bullet.terrain import TrackShear

    edges = VehicleLayout(VEHICLE).contact_piece_edges
    n = len(edges) - 1
    shear = TrackShear(edges, VEHICLE.track_width, SNOW)
    share = W / (2 * n)
    uneven = [share * (0.6 + 0.2 * k) for k in range(n)]  # same total, rear-heavy
    for slip in (-1.0, -0.2, -1e-3, 0.0, 0.02, 0.2, 0.57, 1.0):
        forces, uniform = shear.forces_and_uniform(slip, uneven, share)
        assert forces == shear.forces(slip, uneven)
        assert uniform == pytest.approx(0.5 * tractive_force(slip, W, VEHICLE, SNOW),
                                        rel=1e-12, abs=1e-9)
        even = shear.forces(slip, [share] * n)
        assert uniform == pytest.approx(sum(even), rel=1e-12, abs=1e-9)
        lifted = [0.0] + uneven[1:]
        _, uniform_lifted = shear.forces_and_uniform(slip, lifted, share)
        assert uniform_lifted == pytest.approx(sum(even[1:]), rel=1e-12, abs=1e-9)


def test_track_shear_uniform_traction_on_unequal_pieces_gives_each_piece_the_share() -> None:
    """On unequal pieces equal loads are not equal pressure: the uniform reference is then
    the sum of the pieces under the same load each, as the engine's uniform mode applies."""
    from stctv_bullet.terrain import TrackShear

    shear = TrackShear((0.0, 1.0, 3.0, 4.0), VEHICLE.track_width, SNOW)
    share = 20_000.0
    for slip in (-0.5, 0.05, 0.3):
        _, uniform = shear.forces_and_uniform(slip, [10_000.0, 30_000.0, 20_000.0], share)
        assert uniform == sum(shear.forces(slip, [share] * 3))



# ---- the shear's history (the engine's track_shear = "history") ------------------------------
def shear_history(terrain=SNOW) -> ShearHistory:
    return ShearHistory(VehicleLayout(VEHICLE).contact_piece_edges, VEHICLE.track_width, terrain)


@pytest.mark.parametrize("preset", sorted(TERRAIN_PRESETS))
def test_the_shear_historys_steady_profile_gives_the_piece_law(preset: str) -> None:
    """In steady state j = i x, so each piece's force is piece_tractive_force's closed form;
    the trapezoidal rule between the markers (Kw / 16 or a piece / 40 apart) misses it by
    4.4e-4 at most on frozen snow (the front piece of the locked track) and 6.2e-5 on
    snow_literature."""
    terrain = TERRAIN_PRESETS[preset]
    history = shear_history(terrain)
    edges = np.array(history.edges)
    loads = [10_000.0, 12_000.0, 0.0, 9_000.0, 15_000.0]
    share = W / 10
    worst = 0.0
    for slip in (-1.0, -0.2, -1e-4, 1e-4, 0.0176, 0.2, 1.0):
        history.set_steady(slip)
        forces, uniform = history.forces_and_uniform(loads, share)
        exact = piece_tractive_force(slip, edges[:-1], edges[1:], np.array(loads),
                                     VEHICLE.track_width, terrain)
        assert forces[2] == 0.0  # a piece without load has no force, not even cohesion
        for k in (0, 1, 3, 4):
            worst = max(worst, abs(forces[k] / exact[k] - 1.0))
        exact_uniform = sum(piece_tractive_force(slip, edges[k], edges[k + 1], share,
                                                 VEHICLE.track_width, terrain)
                            for k in (0, 1, 3, 4))
        assert uniform == pytest.approx(exact_uniform, rel=5e-4)
    print(f"{preset}: worst relative error of a piece's force {worst:.1e}")
    assert worst < {"snow_literature": 1e-4}.get(preset, 5e-4)  # Kw / 16 apart: finer


@pytest.mark.parametrize("va, vt", [(5.0, 6.25), (5.0, 4.0), (5.0, 0.0), (0.3, 7.0),
                                    (0.03, 0.05), (-5.0, -6.25), (-5.0, -4.0)])
def test_the_shear_history_settles_on_j_equals_i_x_after_one_passage(va: float, vt: float) -> None:
    """Whatever the profile was, once every point has passed through the contact at the
    transport speed (the larger of |va|, |vt|), j = i x with the unified slip (no speed floor
    limits the history: at 0.03 and 0.05 m/s its steady slip is 0.4, not 0.2): behind the front
    driving or braking forward, and in from the rear (i (L - x)) reversing. The interpolation is
    exact on a linear profile, so only rounding is left."""
    history = shear_history()
    length = history.contact_length
    dt = 0.001
    history.set_steady(0.5)
    for step in range(600):  # any profile: driven, braked, then reversing, at changing speeds
        if step < 400:
            history.advance(4.0 + 0.01 * step, 8.0 if step < 150 else 2.0, dt)
        else:
            history.advance(-2.0, -3.0 + 0.01 * (step - 400), dt)
    assert np.ptp(np.diff(history.j)) > 1e-3  # not a straight line
    # Every marker the cells interpolate from, the one past the exit too, has entered since.
    passage = (length + 2.0 * history.spacing) / max(abs(va), abs(vt))
    for _ in range(math.ceil(passage / dt)):
        history.advance(va, vt, dt)
    slip = (vt - va) / max(abs(va), abs(vt))  # the unified slip without its speed floor
    if max(abs(va), abs(vt)) >= 0.1:  # where the floor (0.1 m/s) does not act
        assert slip == slip_ratio(va, vt)
    x = history.cell_centres()
    behind_entry = x if max(va, vt, key=abs) > 0.0 else length - x
    np.testing.assert_allclose(history.j, slip * behind_entry, rtol=1e-9, atol=1e-12)
    assert history.equivalent_slip() == pytest.approx(slip, rel=1e-9)
    steady = shear_history()  # what a plant starts from at these speeds: the same profile
    steady.set_steady_speeds(va, vt)
    np.testing.assert_allclose(steady.j, history.j, rtol=1e-9, atol=1e-12)


def test_the_shear_history_holds_still_at_rest_and_empties_without_slip() -> None:
    """At rest nothing moves through the contact and nothing slides: the profile stays as it
    is. Rolling without slip carries it out, and after one passage nothing is left."""
    history = shear_history()
    history.set_steady(-0.4)
    kept = history.j.copy()
    for _ in range(100):
        history.advance(0.0, 0.0, 0.001)
    assert np.array_equal(history.j, kept)
    steps = math.ceil(history.contact_length / 3.0 / 0.001) + 2
    for _ in range(steps):
        history.advance(3.0, 3.0, 0.001)
    assert np.max(np.abs(history.j)) < 1e-12


def brush_step_response(slip: float, step: float, travel: np.ndarray) -> np.ndarray:
    """The brush model's traction change after a step ``slip -> slip + step``, over the belt's
    travel s through the contact, as a fraction of the final change (uniform pressure, by
    quadrature): the profile is then j = slip x + step min(x, s)."""
    x = np.linspace(0.0, VEHICLE.track_length, 20_001)

    def force(profile: np.ndarray) -> float:
        return float(np.trapezoid(shear_stress(profile, 1.0, SNOW), x))

    start, final = force(slip * x), force((slip + step) * x)
    return np.array([(force(slip * x + step * np.minimum(x, s)) - start) / (final - start)
                     for s in travel])


def test_the_shear_historys_build_up_is_the_brush_models() -> None:
    """After a step in slip the traction's change rises with the belt's travel s through the
    contact as the brush model's (the history's profile is slip x + step min(x, s)) and
    settles at s = L: at small slip as 1 - (1 - s/L)^2 (the linear law's response), about 5 %
    slip with a first-order equivalent length (0.76 m) shorter than L/3."""
    length = VEHICLE.track_length
    loads = [W / 10] * 5
    # A step small enough for the linear law at rest; at 5 % one that moves the force well
    # clear of the markers' quadrature, which varies by ~1e-5 of it with where they sit.
    for slip, step in ((0.0, 1e-5), (0.05, 1e-3)):
        history = shear_history()
        va, dt = 5.0, 0.0005
        vt = va / (1.0 - slip - step)
        history.set_steady(slip + step)
        final = sum(history.forces_and_uniform(loads, 0.0)[0])
        history.set_steady(slip)
        start = sum(history.forces_and_uniform(loads, 0.0)[0])
        travel, response = [0.0], [0.0]
        while travel[-1] < length + 3.0 * history.spacing:
            history.advance(va, vt, dt)
            travel.append(travel[-1] + vt * dt)
            force = sum(history.forces_and_uniform(loads, 0.0)[0])
            response.append((force - start) / (final - start))
        s, r = np.array(travel), np.array(response)
        assert r[-1] == pytest.approx(1.0, abs=1e-4)
        inside = s <= length
        brush = brush_step_response(slip, step, s[inside][::10])
        miss = np.max(np.abs(r[inside][::10] - brush))
        equivalent = float(np.trapezoid(1.0 - r, s))
        print(f"slip {slip}: worst miss of the brush response {miss:.1e}, "
              f"equivalent length {equivalent:.4f} m")
        assert miss < 1e-5  # measured 9e-10 and 4.3e-6
        if slip == 0.0:
            closed = 1.0 - (1.0 - s[inside] / length) ** 2
            assert np.max(np.abs(r[inside] - closed)) < 2e-4
        else:
            # the brush model's own equivalent for this step (0.7560; 0.7606 as the step -> 0)
            grid = np.linspace(0.0, length, 201)  # the integral to 2e-5 m
            brush_length = float(np.trapezoid(1.0 - brush_step_response(slip, step, grid), grid))
            assert equivalent == pytest.approx(brush_length, abs=1e-4)
            assert round(equivalent, 2) == 0.76  # the README's (test_readme_numbers)
            assert equivalent < length / 3.0


def test_the_snow_unloads_elastically_and_yields_back_on_the_law() -> None:
    """elastoplastic_shear on one point: loading follows the law; sliding back sheds the shear
    along the law's initial slope; reloading climbs the same line back to where it left the
    law and goes on along it; unloaded past zero it loads the other way on the law from the
    line's zero, continuously."""
    def law(j):
        j = np.asarray(j, dtype=float)
        return np.copysign(shear_stress(np.abs(j), 1.0, SNOW), j)

    stiffness = SNOW.kr * (1.0 + hump_coefficient(SNOW.kr) * math.e) / SNOW.kw
    slope = (law([1e-7]) - law([0.0]))[0] / 1e-7
    assert slope == pytest.approx(stiffness, rel=1e-5)  # the law's initial slope
    assert shear_history().stiffness == stiffness
    origin, excursion, at_excursion = np.zeros(1), np.zeros(1), np.zeros(1)

    def shear(j: float) -> float:
        return float(elastoplastic_shear(np.array([j]), origin, excursion, at_excursion,
                                         stiffness, law)[0])

    peak = 0.6  # past the hump's peak at Kw = 0.25 m
    for j in np.linspace(0.0, peak, 50):
        assert shear(j) == pytest.approx(law([j])[0], rel=1e-14, abs=1e-15)
    top = law([peak])[0]
    back = 0.02
    assert shear(peak - back) == pytest.approx(top - stiffness * back, rel=1e-12)  # elastic
    assert shear(peak) == pytest.approx(top, rel=1e-12)  # back up the same line
    assert shear(peak + 0.1) == pytest.approx(law([peak + 0.1])[0], rel=1e-12)  # on the law
    # Unloading past zero: the line's zero is the new origin; beyond it the law, reversed.
    top = law([peak + 0.1])[0]
    zero = peak + 0.1 - top / stiffness
    assert abs(shear(zero)) < 1e-12
    assert shear(zero - 0.05) == pytest.approx(law([-0.05])[0], rel=1e-12)
    assert origin[0] == pytest.approx(zero, rel=1e-12)


def test_a_small_bekker_exponent_sinks_to_the_depth_without_overflow() -> None:
    """n = 0.01 makes (p/k)^(1/n) overflow a float; the sinkage is capped at the snow's depth
    first, so Rc is the capped closed form 2 b k h^(n+1) / (n+1)."""
    snow = dataclasses.replace(SNOW, n=0.01, kc=1.0, kphi=1.0)
    b = VEHICLE.track_width
    k = snow.kc / b + snow.kphi
    expected = 2.0 * b * k * snow.depth ** (snow.n + 1.0) / (snow.n + 1.0)
    assert compaction_resistance(W, VEHICLE, snow) == pytest.approx(expected, rel=1e-12)
    batch = compaction_resistance(np.array([W, W]), VEHICLE, snow)
    np.testing.assert_array_equal(batch, [compaction_resistance(W, VEHICLE, snow)] * 2)
