"""A second ground ahead (``[terrain_change]``): the contact crossing it, on both plants and in
the batch.

Once the vehicle has travelled ``distance``, the front ``s`` of each track's contact lies on the
new ground: the shear displacement stays ``j = |i| x`` along the contact and each part shears by
its own ground's law (``terrain.TerrainCrossing``), so H moves from one ground's H(i) to the
other's over one contact length of travel. The compaction is the new ground's from the moment
the front reaches it.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest
from conftest import shipped
from test_analytic import energy_balance
from test_grade import TEN_PERCENT, analytic, on_grade

from stctv_bullet.batch import run_batch
from stctv_bullet.params import TERRAIN_PRESETS, Scenario, TerrainChange, VehicleParams
from stctv_bullet.scenario import ScenarioError, apply_overrides, scenario_from_dict
from stctv_bullet.terrain import (
    CrossingShear,
    TerrainCrossing,
    motion_resistance,
    normal_load,
    piece_tractive_force,
    tractive_force,
)

FROZEN, LITERATURE = TERRAIN_PRESETS["frozen_snow"], TERRAIN_PRESETS["snow_literature"]
#: A second ground of frozen snow's shear law, weaker, and shallower: it compacts less.
WEAKER = replace(FROZEN, c=600.0, phi_deg=15.0, depth=0.05)
VEHICLE = VehicleParams()
LENGTH = VEHICLE.track_length


def onto(scenario: Scenario, ground, distance: float, preset: str = "", **run_fields) -> Scenario:
    """The scenario with a second ground from ``distance`` (m) on, and other run fields."""
    ground = replace(ground, grade_deg=scenario.terrain.grade_deg)
    return replace(scenario, terrain_change=TerrainChange(distance, ground, preset),
                   run=replace(scenario.run, **run_fields))


# ---- the law across the boundary -------------------------------------------------------------
def test_the_crossing_is_two_pieces_of_the_reference_law() -> None:
    """Across the boundary H is the new ground's piece in front and the old one's behind, each
    under its share of the uniform load (``piece_tractive_force``, the reference's pieces);
    before and past it, each ground's closed form; continuous where the contact meets and
    leaves the boundary."""
    start = 10.0
    crossing = TerrainCrossing(VEHICLE, FROZEN, LITERATURE, start)
    weight, width = normal_load(VEHICLE, FROZEN), 2.0 * VEHICLE.track_width
    for slip in (1e-7, 0.01, 0.2, -0.3, 1.0):
        for on_new in (1e-9, 0.3, 1.3, LENGTH - 1e-9):
            expected = (piece_tractive_force(slip, 0.0, on_new, weight * on_new / LENGTH, width,
                                             LITERATURE)
                        + piece_tractive_force(slip, on_new, LENGTH,
                                               weight * (LENGTH - on_new) / LENGTH, width, FROZEN))
            assert crossing.traction(slip, start + on_new) == pytest.approx(expected, rel=1e-13)
        old = tractive_force(slip, weight, VEHICLE, FROZEN)
        new = tractive_force(slip, weight, VEHICLE, LITERATURE)
        assert crossing.traction(slip, start - 5.0) == old
        assert crossing.traction(slip, start) == old
        assert crossing.traction(slip, start + LENGTH + 1.0) == new
        # the ends meet the closed forms (measured within 3e-16)
        assert crossing.traction(slip, start + 1e-12) == pytest.approx(old, rel=1e-11)
        assert crossing.traction(slip, start + LENGTH - 1e-12) == pytest.approx(new, rel=1e-11)
    assert crossing.traction(0.0, start + 1.0) == 0.0
    # No jump on the way: at the paper's slip, 1 mm of travel moves H by at most 0.04 % (the
    # stiff literature snow's shear peak sweeping in; measured 7 N of 36 kN).
    distances = start + np.linspace(-0.1, LENGTH + 0.1, 2871)
    h = np.array([crossing.traction(0.2, d) for d in distances])
    assert np.max(np.abs(np.diff(h))) < 4e-4 * np.max(h)


def test_the_crossing_on_arrays_is_each_runs_crossing() -> None:
    """A batch's arrays (runs before, on and past the boundary, at rest too) give each run's
    float result bit for bit."""
    starts = np.array([10.0, 10.0, 10.0, 10.0, 3.0])
    distances = np.array([5.0, 11.0, 20.0, 11.0, 4.0])
    slips = np.array([0.2, 0.2, 0.2, 0.0, -0.5])
    arrays = TerrainCrossing(VEHICLE, FROZEN, LITERATURE, starts, xp=np)
    traction = arrays.traction(slips, distances)
    resistance = arrays.resistance(slips * 5.0, np.abs(slips * 5.0), distances)
    for k in range(len(starts)):
        alone = TerrainCrossing(VEHICLE, FROZEN, LITERATURE, float(starts[k]))
        assert traction[k] == alone.traction(float(slips[k]), float(distances[k]))
        speed = float(slips[k] * 5.0)
        assert resistance[k] == alone.resistance(speed, abs(speed), float(distances[k]))


def test_the_compaction_is_the_grounds_under_the_front() -> None:
    """R is the old ground's until the front of the contact reaches the new one, then the new
    one's: the rut is made at the front (a shallower snow, 5 cm, compacts less)."""
    shallow = replace(FROZEN, depth=0.05)
    crossing = TerrainCrossing(VEHICLE, FROZEN, shallow, 10.0)
    old, new = motion_resistance(4.0, VEHICLE, FROZEN), motion_resistance(4.0, VEHICLE, shallow)
    assert new < old - 100.0  # the two differ
    assert crossing.resistance(4.0, 4.0, 10.0) == old
    assert crossing.resistance(4.0, 4.0, 10.0 + 1e-9) == new
    assert crossing.resistance_parts(4.0, 10.5)[0] + crossing.resistance_parts(4.0, 10.5)[1] \
        == pytest.approx(new, rel=1e-15)


def test_the_multibody_pieces_add_up_to_the_crossing() -> None:
    """The engine's road-wheel pieces (``CrossingShear``): under equal loads their sum is the
    analytic contact's crossing; under unequal ones, the cut piece carries its wheel's load
    in proportion to its parts' lengths."""
    edges = tuple(k * LENGTH / 5 for k in range(6))
    weight = normal_load(VEHICLE, FROZEN)
    shear = CrossingShear(edges, VEHICLE.track_width, FROZEN, LITERATURE)
    crossing = TerrainCrossing(VEHICLE, FROZEN, LITERATURE, 0.0)
    equal = [weight / 10.0] * 5
    for slip in (0.02, 0.2, -0.4):
        for on_new in (0.0, 0.2, edges[2], 1.9, LENGTH):
            forces, uniform = shear.forces_and_uniform(slip, equal, weight / 10.0, on_new)
            assert 2.0 * sum(forces) == pytest.approx(crossing.traction(slip, on_new),
                                                      rel=1e-13)
            assert uniform == pytest.approx(sum(forces), rel=1e-13)
    loads = [9000.0, 10000.0, 11000.0, 12000.0, 13000.0]
    forces = shear.forces_and_uniform(0.2, loads, 0.0, 1.9)[0]
    cut = 3  # 1.9 m lies between edges 3 and 4 (1.60 and 2.14 m)
    into = (1.9 - edges[cut]) / (edges[cut + 1] - edges[cut])
    width = VEHICLE.track_width
    assert forces[cut] == pytest.approx(
        piece_tractive_force(0.2, edges[cut], 1.9, loads[cut] * into, width, LITERATURE)
        + piece_tractive_force(0.2, 1.9, edges[cut + 1], loads[cut] * (1 - into), width,
                               FROZEN), rel=1e-13)
    assert forces[1] == pytest.approx(
        piece_tractive_force(0.2, edges[1], edges[2], loads[1], width, LITERATURE), rel=1e-13)
    assert forces[4] == pytest.approx(
        piece_tractive_force(0.2, edges[4], edges[5], loads[4], width, FROZEN), rel=1e-13)


def test_the_shear_history_across_the_boundary_settles_on_the_crossing() -> None:
    """The engine's shear history with a second ground ahead: held at 5 m/s and a slip of 0.2
    with the boundary at a fixed place in the contact, its pieces settle on the
    instantaneous crossing's (``CrossingShear``) within its markers' resolution (5e-4 of a
    piece's shear, test_terrain; measured up to 1.9e-4 on frozen snow's coarser markers,
    1.7e-5 on the literature snow's; their sum within 2.5e-6 to 1.8e-5), the boundary on a
    marker or between two; onto the same snow it is the one-ground history to rounding."""
    from stctv_bullet.terrain import ShearHistory

    edges = tuple(k * LENGTH / 5 for k in range(6))
    weight = normal_load(VEHICLE, FROZEN)
    loads = [weight / 10.0] * 5
    for ahead in (FROZEN, LITERATURE, WEAKER, replace(LITERATURE, kr=0.3)):
        for on_new in (0.3, 1.30031, 2.0, LENGTH):
            history = ShearHistory(edges, VEHICLE.track_width, FROZEN, ahead)
            alone = ShearHistory(edges, VEHICLE.track_width, FROZEN)
            instant = CrossingShear(edges, VEHICLE.track_width, FROZEN, ahead)
            for _ in range(700):  # a passage and a half through the contact at 6.25 m/s
                history.advance(5.0, 6.25, 0.001, on_new)
                if ahead is FROZEN:
                    alone.advance(5.0, 6.25, 0.001)
            forces, uniform = history.forces_and_uniform(loads, weight / 10.0, on_new)
            expected = instant.forces_and_uniform(0.2, loads, weight / 10.0, on_new)[0]
            assert sum(forces) == pytest.approx(sum(expected), rel=5e-5)
            for force, reference in zip(forces, expected):
                assert force == pytest.approx(reference, rel=5e-4)
            assert uniform == pytest.approx(sum(forces), rel=1e-12)
            if ahead is FROZEN:
                one = alone.forces_and_uniform(loads, weight / 10.0)[0]
                np.testing.assert_allclose(forces, one, rtol=1e-12)


def test_the_shear_history_wholly_on_the_new_ground_is_its_one_ground_history() -> None:
    """Once the contact is wholly on the new ground, the history with a ground ahead is the
    new ground's own history (same markers): its shear law, its elastic unloading and its
    strength, through a drop of slip, braking to rest, rocking and reversing; the markers'
    state bit for bit, the forces to rounding."""
    from stctv_bullet.terrain import ShearHistory

    edges = tuple(k * LENGTH / 5 for k in range(6))
    weight = normal_load(VEHICLE, FROZEN)
    loads = [9000.0, 10000.0, 11000.0, 12000.0, 13000.0]
    for ahead in (LITERATURE, replace(LITERATURE, c=600.0, phi_deg=15.0)):
        crossing = ShearHistory(edges, VEHICLE.track_width, FROZEN, ahead)
        new = ShearHistory(edges, VEHICLE.track_width, ahead)
        assert crossing.spacing == new.spacing  # the literature snow's finer markers
        distance, start = 0.0, 0.2
        # drive onto it: the boundary enters at the front and passes the rear, then one more
        # passage carries out the markers that slid back over it
        while distance < start + 2.0 * LENGTH:
            on_new = min(max(distance - start, 0.0), LENGTH)
            crossing.advance(5.0, 6.25, 0.002, on_new)
            new.advance(5.0, 6.25, 0.002)
            distance += 0.01
        speeds = ([(5.0, 5.5)] * 100 + [(5.0, 4.0)] * 100  # the slip drops: unloading
                  + [(max(5.0 - 0.03 * k, 0.0), 0.0) for k in range(200)]  # braked to rest
                  + [(0.0, 0.02 * (-1) ** (k // 25)) for k in range(200)]  # rocking
                  + [(-0.5, -0.6)] * 100 + [(1.0, 1.3)] * 100)  # reversing, then on
        for step, (va, vt) in enumerate(speeds):
            crossing.advance(va, vt, 0.002, LENGTH)
            new.advance(va, vt, 0.002)
            np.testing.assert_array_equal(crossing._state, new._state)
            if step % 20 == 0:
                forces, uniform = crossing.forces_and_uniform(loads, weight / 10.0, LENGTH)
                one, one_uniform = new.forces_and_uniform(loads, weight / 10.0)
                np.testing.assert_allclose(forces, one, rtol=1e-12, atol=1e-9)
                assert uniform == pytest.approx(one_uniform, rel=1e-12, abs=1e-9)


# ---- the analytic plant ------------------------------------------------------------------------
def test_a_change_onto_the_same_ground_changes_nothing() -> None:
    """The crossing's pieces add up to the closed form: onto the same snow the run is the same
    to rounding (measured 0 m/s)."""
    base = shipped("accel_frozen_snow", True)
    base = replace(base, run=replace(base.run, duration=2.5))
    same = analytic(onto(base, FROZEN, 2.0))
    alone = analytic(base)
    for name in ("va", "vt", "traction", "torque"):
        np.testing.assert_allclose(same.trajectory.column(name), alone.trajectory.column(name),
                                   rtol=1e-9, atol=1e-9, err_msg=name)


def test_a_change_never_reached_is_the_one_ground_run_bit_for_bit() -> None:
    """A boundary beyond the run's reach (a sweep's baseline) gives the one-ground run's bits,
    alone and in a batch."""
    base = shipped("accel_frozen_snow", False)
    base = replace(base, run=replace(base.run, duration=1.0))
    far = onto(base, LITERATURE, 1e6)
    alone = analytic(base).trajectory.as_dict()
    for name, column in analytic(far).trajectory.as_dict().items():
        np.testing.assert_array_equal(column, alone[name], err_msg=name)
    lane = run_batch([far], trajectories=["va", "traction"])
    np.testing.assert_array_equal(lane.trajectory(0)["va"], alone["va"])
    np.testing.assert_array_equal(lane.trajectory(0)["traction"], alone["traction"])


@pytest.mark.parametrize("name, ground", [("accel_frozen_snow", LITERATURE),
                                          ("brake_frozen_snow_no_tc", LITERATURE),
                                          ("accel_frozen_snow", WEAKER)],
                         ids=["accel-literature", "brake-literature", "accel-weaker"])
def test_eq2_and_energy_across_the_boundary(name: str, ground) -> None:
    """Across a change from frozen snow onto another, M va' = H - R over the rows and the
    work of the torques balances the kinetic energy and the losses, as on one ground. Where
    the compaction steps (onto the weaker, shallower snow: 413 N less), the tick across the
    step closes within half the step: the rows' trapezoid takes the mean of R before and after
    it, the step falls somewhere inside the tick."""
    base = shipped(name, True)
    scenario = onto(base, ground, 2.0, duration=2.5)
    result = analytic(scenario)
    cols = result.trajectory.as_dict()
    distance = cols["distance"]
    assert distance[0] < 2.0 and distance[-1] > 2.0 + LENGTH  # the run crosses the boundary
    mass = scenario.vehicle.mass
    t, va, h, r = (cols[k] for k in ("t", "va", "traction", "resistance"))
    lhs = mass * np.diff(va) / np.diff(t)
    rhs = 0.5 * ((h - r)[1:] + (h - r)[:-1])
    # after the start's transient (the traction's rise, 15 N of closure at 24 ms on one
    # ground as on two), and in the rows of the crossing
    after_start = t[:-1] > 0.1
    crossing = (distance[:-1] >= 2.0) & (distance[1:] <= 2.0 + LENGTH)
    closure = np.abs(lhs - rhs)
    step = (distance[:-1] <= 2.0) & (distance[1:] > 2.0)  # the tick the front reaches it
    assert step.sum() == 1
    jump = abs(motion_resistance(va[1:][step][0], VEHICLE, FROZEN)
               - motion_resistance(va[1:][step][0], VEHICLE, ground))
    # measured 138 N onto the weaker snow (of a 413 N step), 0.0 N onto the literature snow
    assert closure[step][0] <= 0.5 * jump + 1.5e-4 * np.max(np.abs(h))
    after_start &= ~step
    print(f"{name}: eq. 2 closure {np.max(closure[after_start]):.3g} N, "
          f"{np.max(closure[crossing]):.3g} N crossing")
    # the bound of one ground (test_grade), rows of the crossing included; measured 0.68, 3.0
    # and 2.0 N overall, 0.36, 3.0 and 0.01 N crossing (the braked tracks lock as it crosses)
    assert crossing.sum() > 100
    assert np.max(closure[after_start]) < 1.5e-4 * np.max(np.abs(h))
    work, balance = energy_balance(cols, scenario.vehicle)
    print(f"{name}: energy {work / balance - 1:.3g}")
    assert work == pytest.approx(balance, rel=1e-5)


def test_the_rows_have_each_grounds_traction() -> None:
    """Before the boundary each row's H is the old ground's H at the row's slip, past it the
    new one's; between, the controller holds the slip while H moves from one to the other."""
    scenario = onto(shipped("accel_frozen_snow", True), LITERATURE, 2.0, duration=2.5)
    cols = analytic(scenario).trajectory.as_dict()
    distance, slip, h = cols["distance"], cols["slip"], cols["traction"]
    weight = normal_load(VEHICLE, FROZEN)
    before, past = distance <= 2.0, distance >= 2.0 + LENGTH
    across = ~before & ~past
    assert before.sum() > 100 and past.sum() > 100 and across.sum() > 100
    np.testing.assert_array_equal(h[before], tractive_force(slip[before], weight, VEHICLE, FROZEN))
    np.testing.assert_allclose(h[past], tractive_force(slip[past], weight, VEHICLE, LITERATURE),
                               rtol=1e-15)
    # the law holds its target across (ideal sensors; measured within 2e-4)
    assert np.max(np.abs(slip[across] - 0.2)) < 1e-3
    # literature snow's peak lies at 2 % slip: at 0.2 the new ground pulls 19 % less
    assert np.mean(h[past]) / np.mean(h[before & (distance > 1.0)]) == pytest.approx(0.81,
                                                                                   abs=0.01)


def test_a_batch_across_a_change_is_its_single_runs() -> None:
    """Lanes crossing at different distances, driving and braking, ideal and realistic, with a
    lane on one ground beside them: each bit for bit its run alone."""
    accel, brake = shipped("accel_frozen_snow", False), shipped("brake_frozen_snow", True)
    # A weaker, shallower snow of frozen snow's stiffness: the literature snow's stiff slope
    # needs ~10 substeps a step below 16 m/s, which every lane of a group takes, in numpy.
    weaker = replace(FROZEN, c=600.0, phi_deg=15.0, depth=0.05)
    runs = [onto(accel, weaker, 0.3, duration=0.8),
            onto(accel, weaker, 0.0, duration=0.8),
            onto(replace(accel, sensors=replace(accel.sensors, seed=7)), FROZEN, 0.5,
                 duration=0.8),
            replace(accel, run=replace(accel.run, duration=0.8)),  # one ground: its own group
            onto(brake, weaker, 6.0, duration=0.8),
            # at braking speed the literature snow needs a substep or two
            onto(on_grade(brake, TEN_PERCENT), LITERATURE, 3.0, duration=0.3)]
    result = run_batch(runs, trajectories=True)
    for lane, scenario in enumerate(runs):
        alone = analytic(scenario)
        distance = alone.trajectory.column("distance")
        if scenario.terrain_change is not None:  # each crosses the boundary in its run
            assert distance[0] <= scenario.terrain_change.distance < distance[-1], lane
        assert result.summaries[lane] == alone.summary(), lane
        for name, column in alone.trajectory.as_dict().items():
            np.testing.assert_array_equal(result.trajectory(lane)[name], column, err_msg=name)


def test_the_model_estimate_keeps_the_old_grounds_law_and_the_law_its_slip_near() -> None:
    """The "model" estimate computes H from the law of the ground the run starts on: past the
    change it is the frozen snow's H at the slip, 6.7 kN more than the literature snow's. The
    sliding law, robust to a bounded estimation error (the paper's section 2), keeps the slip
    near its target all the same: measured 0.237 just past the change, 0.219 at 5 s (0.227 on
    average), where the acceleration estimate holds 0.2 to 1.8e-5."""
    base = shipped("accel_frozen_snow", True)
    base = replace(base, initial=replace(base.initial, va=2.0, vt=2.5))
    for estimator in ("acceleration", "model"):
        scenario = onto(replace(base, controller=replace(base.controller, estimator=estimator)),
                        LITERATURE, 3.0)
        cols = analytic(scenario).trajectory.as_dict()
        past = cols["distance"] > 3.0 + LENGTH + 1.0
        assert past.sum() > 1000
        error = cols["traction_est"][past] - cols["traction"][past]
        slip = cols["slip"][past]
        if estimator == "acceleration":
            assert np.max(np.abs(error)) < 0.01  # N: H = M a + R holds on any ground
            assert np.max(np.abs(slip - 0.2)) < 1e-4  # measured 1.8e-5, after the crossing
        else:
            believed = tractive_force(slip, normal_load(VEHICLE, FROZEN), VEHICLE, FROZEN)
            np.testing.assert_allclose(cols["traction_est"][past], believed, rtol=1e-12)
            assert 6000.0 < np.mean(error) < 7500.0
            assert 0.2 < np.mean(slip) < 0.24 and np.max(np.abs(slip - 0.2)) < 0.045


def test_the_acceleration_estimate_keeps_the_old_grounds_compaction() -> None:
    """``H = M a + R`` needs no shear law, but its R is the controller's model of the ground
    at the start: past a change of compaction (onto a deeper snow: 2.2 kN more) the estimate
    is off by the change of R, row by row, and the slip settles off its target (measured
    1.1e-2 at worst; onto the literature snow, whose compaction is frozen snow's, 1.8e-5)."""
    deeper = replace(FROZEN, depth=0.3)
    base = shipped("accel_frozen_snow", True)
    scenario = onto(replace(base, initial=replace(base.initial, va=2.0, vt=2.5)), deeper, 3.0)
    cols = analytic(scenario).trajectory.as_dict()
    past = cols["distance"] > 3.0 + LENGTH + 1.0
    va = cols["va"][past]
    change = motion_resistance(va, VEHICLE, FROZEN) - motion_resistance(va, VEHICLE, deeper)
    assert np.all(change < -2000.0)
    error = cols["traction_est"][past] - cols["traction"][past]
    np.testing.assert_allclose(error, change, rtol=1e-6, atol=0.5)
    assert 1e-3 < np.max(np.abs(cols["slip"][past] - 0.2)) < 0.02


# ---- scenario files and outputs ----------------------------------------------------------------
def test_the_table_changes_the_ground_of_terrain() -> None:
    """Keys not given keep [terrain]'s values (its preset's and its overrides), a preset
    replaces them, and the slope is [terrain]'s."""
    base = {"terrain": {"preset": "snow_literature", "c": 900.0, "grade_deg": 3.0}}
    change = scenario_from_dict({**base, "terrain_change": {"distance": 4.0, "kr": 0.5}})
    assert change.terrain_change == TerrainChange(
        4.0, replace(LITERATURE, c=900.0, grade_deg=3.0, kr=0.5), "")
    preset = scenario_from_dict({**base, "terrain_change": {"distance": 4.0,
                                                            "preset": "frozen_snow"}})
    assert preset.terrain_change == TerrainChange(4.0, replace(FROZEN, grade_deg=3.0),
                                                  "frozen_snow")
    assert scenario_from_dict(base).terrain_change is None
    swept = scenario_from_dict(apply_overrides(base, {"terrain_change.distance": 7}))
    assert swept.terrain_change.distance == 7.0


@pytest.mark.parametrize("table, message", [
    ({}, "[terrain_change] distance: missing"),
    ({"distance": -1.0}, "[terrain_change] distance: -1.0 is out of range; allowed: >= 0"),
    ({"distance": 1.0, "grade_deg": 2.0}, "[terrain_change] grade_deg: the ground is one plane"),
    ({"distance": 1.0, "kr": 0.0}, "[terrain_change] kr: 0.0 is out of range"),
    ({"distance": 1.0, "preset": "ice"}, "[terrain_change] preset: the string 'ice' is not"),
    ({"distance": 1.0, "c": 1e308}, "[terrain_change] c: 1e+308 makes the cohesion's share"),
    # far too stiff to integrate: the message names the new ground's keys
    ({"distance": 1.0, "kw": 1e-7}, ("[vehicle] jw: 77 kg m^2 makes the track slip at rest "
                                     "so stiff (with [terrain_change]'s traction slope)")),
])
def test_a_bad_terrain_change_is_refused_in_one_line(table: dict, message: str) -> None:
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({"terrain_change": table}, "run.toml")
    assert str(err.value).startswith(f"run.toml: {message}")
    assert "\n" not in str(err.value)


def test_the_outputs_name_the_change(tmp_path, capsys) -> None:
    """summary.json records the change (what differs from the first ground, and when the
    contact reached and passed the boundary), the printed summary shows it, the titles and
    the overlay's labels name it; a new ground made of overrides is named by them."""
    from stctv_bullet.cli import main
    from stctv_bullet.results import read_run

    out = tmp_path / "run"
    assert main(["run", "--engine", "analytic", "--set", "terrain_change.distance=1.5",
                 "--set", 'terrain_change.preset="snow_literature"',
                 "--set", "scenario.duration=2.2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    cols = read_run(out).columns
    reached = float(cols["t"][np.argmax(cols["distance"] >= 1.5)])
    passed = float(cols["t"][np.argmax(cols["distance"] >= 1.5 + LENGTH)])
    assert 0.5 < reached < passed < 2.2
    assert summary["terrain_change"] == {"distance": 1.5, "preset": "snow_literature",
                                         "changed": {"kw": 0.022}, "name": "snow_literature",
                                         "front_reached_s": reached, "rear_passed_s": passed}
    assert re.search(r"^  new ground +snow_literature $", printed, re.MULTILINE)
    assert re.search(r"^  new ground at +1.5 m$", printed, re.MULTILINE)
    assert read_run(out).label == "accel_frozen_snow [analytic], onto snow_literature from 1.5 m"
    # never reached: no times
    short = tmp_path / "short"
    assert main(["run", "--engine", "analytic", "--set", "terrain_change.distance=50",
                 "--set", "terrain_change.c=600", "--set", "scenario.duration=0.2",
                 "--out", str(short)]) == 0
    change = json.loads((short / "summary.json").read_text())["terrain_change"]
    assert change["front_reached_s"] is None and change["rear_passed_s"] is None
    assert change["changed"] == {"c": 600.0} and change["preset"] is None
    level = shipped("accel_frozen_snow")
    assert onto(level, LITERATURE, 12.0, "snow_literature").label == \
        "accel_frozen_snow, onto snow_literature from 12 m"
    made = scenario_from_dict({"terrain_change": {"distance": 4.0, "c": 600.0, "depth": 0.05}})
    assert made.label == "unnamed, onto c 600, depth 0.05 from 4 m"
    assert scenario_from_dict({"terrain_change": {"distance": 4.0, "preset": "snow_literature",
                                                  "kr": 0.6}}).label == \
        "unnamed, onto snow_literature (kr 0.6) from 4 m"
    assert analytic(replace(level, run=replace(level.run, duration=0.01))).scenario \
        .terrain_change is None


@pytest.mark.parametrize("table, note", [
    ({"distance": 3.0}, "[terrain_change]: the new ground is the same as [terrain]"),
    ({"distance": 3.0, "preset": "frozen_snow"}, "[terrain_change]: the new ground is the same"),
    ({"distance": 3.0, "preset": "snow_literature"}, None),
])
def test_a_change_that_changes_nothing_is_noted(table: dict, note: str | None) -> None:
    from stctv_bullet.estimators import terrain_change_caution

    caution = terrain_change_caution(scenario_from_dict({"terrain_change": table}))
    if note is None:
        assert caution is None
    else:
        assert caution.startswith(note)


@pytest.mark.parametrize("table, controller, wrong", [
    ({"preset": "snow_literature"}, {}, None),
    ({"preset": "snow_literature"}, {"slip_target": "peak"}, 'the slip of slip_target = "peak" is'),
    ({"preset": "snow_literature"}, {"estimator": "model"},
     'the shear law of estimator = "model" is'),
    ({"preset": "snow_literature"}, {"estimator": "model", "slip_target": "peak"},
     'the shear law of estimator = "model" and the slip of slip_target = "peak" are'),
    ({"c": 600.0}, {"slip_target": "peak"}, None),  # the peak's slip does not move
    ({"depth": 0.3}, {}, "the resistance in its estimate of H is"),
    ({"depth": 0.3, "preset": "snow_literature"}, {"estimator": "model", "enabled": False}, None),
])
def test_the_controllers_model_of_the_first_ground_is_noted(table: dict, controller: dict,
                                                            wrong: str | None) -> None:
    """Where the change makes the controller's model of the first ground wrong, a note says
    which part; not where it does not, nor without traction control."""
    from stctv_bullet.estimators import terrain_change_caution

    scenario = scenario_from_dict({"terrain_change": {"distance": 3.0, **table},
                                   "controller": controller})
    note = terrain_change_caution(scenario)
    if wrong is None:
        assert note is None
    else:
        assert note == ("[terrain_change]: the controller's model is the ground at the start "
                        f"throughout; past the change {wrong} the first ground's (README, "
                        '"Onto another ground")')


def test_the_notes_reach_the_command_line(tmp_path, capsys) -> None:
    """The note is one line on standard error and the run goes on."""
    from stctv_bullet.cli import main

    out = tmp_path / "run"
    assert main(["run", "--engine", "analytic", "--set", "terrain_change.distance=3",
                 "--set", 'terrain_change.preset="snow_literature"',
                 "--set", 'controller.slip_target="peak"', "--set", "scenario.duration=0.05",
                 "--out", str(out)]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and 'the slip of slip_target = "peak" is the first' in notes[0]
    assert (out / "summary.json").is_file()


def test_the_figures_grey_the_crossing() -> None:
    """The time greyed in the figures: from the row whose distance reaches the boundary to
    the one whose distance passes it by a contact length; to the end of a run still
    crossing; none for a run that never reaches it."""
    from stctv_bullet.plots import crossing_span
    from stctv_bullet.runner import crossing_distances

    scenario = onto(shipped("accel_frozen_snow", True), LITERATURE, 2.0, duration=2.5)
    assert crossing_distances(scenario) == (2.0, 2.0 + LENGTH)
    assert crossing_distances(shipped("accel_frozen_snow")) is None
    columns = {"t": np.array([0.0, 1.0, 2.0, 3.0]), "distance": np.array([0.0, 1.9, 2.1, 4.7])}
    assert crossing_span(columns, (2.0, 2.0 + LENGTH)) == (2.0, 3.0)
    assert crossing_span(columns, (1.0, 10.0)) == (1.0, 3.0)
    assert crossing_span(columns, (5.0, 7.67)) is None


# ---- the multibody -----------------------------------------------------------------------------
@pytest.mark.bullet
@pytest.mark.parametrize("track_shear", ["relaxation", "history"])
def test_the_multibody_on_the_dynamometer_crosses_as_the_analytic_contact(
        track_shear: str) -> None:
    """Hull and tracks held at 5 m/s and a slip of 0.2: as the hull travels over the boundary,
    the multibody's traction, step by step, is the analytic contact's crossing at the hull's
    distance (its road wheels' pieces cut where the analytic contact is cut), with either
    model of the shear."""
    from stctv_bullet.plants.bullet import BulletPlant

    start = 0.5
    scenario = onto(shipped("accel_frozen_snow", True), LITERATURE, start)
    scenario = replace(scenario, bullet=replace(scenario.bullet, track_shear=track_shear))
    crossing = TerrainCrossing(VEHICLE, FROZEN, LITERATURE, start)
    plant = BulletPlant(scenario)
    worst, samples = 0.0, 0
    try:
        plant.reset()
        va, vt = 5.0, 5.0 / 0.8
        plant.hold_speeds(va, vt, vt)
        state = plant.advance(0.0, 0.0, 1)
        # the hull's travel places the pieces; the shear of a step is from its start
        while state.distance < start + LENGTH + 0.3:
            distance = state.distance
            state = plant.advance(0.0, 0.0, 1)
            if distance > 0.3:  # the shear has built up (within 1e-4 at 500 steps on one ground)
                expected = crossing.traction(0.2, distance)
                worst = max(worst, abs(state.traction / expected - 1.0))
                samples += 1
    finally:
        plant.close()
    print(f"multibody crossing ({track_shear}): worst {worst:.3g} over {samples} steps")
    assert samples > 500
    # as on one ground (test_bullet_plant); measured 4.5e-6 (relaxation), 7.6e-6 (history)
    assert worst < 5e-5


@pytest.mark.bullet
@pytest.mark.parametrize("name, ground, pressure", [
    ("accel_frozen_snow", LITERATURE, "wheel_loads"),
    pytest.param("accel_frozen_snow", WEAKER, "wheel_loads", marks=pytest.mark.slow),
    pytest.param("brake_frozen_snow", LITERATURE, "wheel_loads", marks=pytest.mark.slow),
    pytest.param("brake_frozen_snow", WEAKER, "wheel_loads", marks=pytest.mark.slow),
    pytest.param("accel_frozen_snow", LITERATURE, "uniform", marks=pytest.mark.slow),
    pytest.param("brake_frozen_snow", WEAKER, "uniform", marks=pytest.mark.slow),
], ids=["accel-literature", "accel-weaker", "brake-literature", "brake-weaker",
        "accel-literature-uniform", "brake-weaker-uniform"])
def test_the_engines_agree_across_a_change_but_for_the_load_transfer(
        name: str, ground, pressure: str) -> None:
    """Ideal sensors, the ground changing 10 m on: the engines' headline metric differs by the
    load transfer's measured share and within 1.25 % besides, as on one ground (measured:
    +1.70 / +3.62 % final speed onto the literature / weaker snow, of which the load transfer
    +2.67 / +4.73 %; +1.20 / +4.82 % stopping distance, of which +0.89 / +4.45 %). On uniform
    pressure the engines agree within 0.47 %, the slip within 0.0023."""
    from test_compare import headline

    from stctv_bullet.compare import compare_metrics
    from stctv_bullet.runner import run_scenario

    scenario = onto(shipped(name, True), ground, 10.0)
    scenario = replace(scenario, bullet=replace(scenario.bullet, contact_pressure=pressure))
    reference, bullet = analytic(scenario), run_scenario(scenario, "bullet")
    assert bullet.status == reference.status
    for run in (reference, bullet):  # both cross within the run
        assert run.trajectory.column("distance")[-1] > 10.0 + LENGTH
    m = compare_metrics(reference, bullet)
    assert m["load_transfer_estimate"]["applies"] is False  # one ground's estimate
    assert m["slip_mean_abs_diff_after_1s"] <= 0.005
    relative = m["difference_breakdown"]["relative"]
    measured = m["metrics"][headline(name)]["relative_diff"]
    assert relative["measured"] == pytest.approx(measured, rel=1e-9)
    if pressure == "uniform":
        assert abs(measured) <= 0.01
        assert relative["terms"]["load_transfer"] == 0.0
    else:
        assert abs(measured - relative["terms"]["load_transfer"]) <= 0.0125
        assert relative["terms"]["load_transfer"] > 0.005  # it is there, and measured


@pytest.mark.bullet
@pytest.mark.parametrize("first, second", [(FROZEN, LITERATURE), (LITERATURE, FROZEN)],
                         ids=["onto-stiffer", "onto-softer"])
def test_a_start_from_rest_onto_another_ground_does_not_chatter(first, second) -> None:
    """The paper's start at 240 Hz with the contact's front at the boundary: the slip crosses
    onto a ground 11 times stiffer or softer at walking pace, free of chatter (the measure of
    test_bullet_plant, below twice the stiffer ground's track mode; measured 3 and 4 sign
    changes a second). The low-speed damping follows the blend of the two grounds'
    stiffness; tuned to the first ground alone it measured the same here, for the vehicle is
    past 2 m/s before most of the contact is across (the creep below tells them apart)."""
    from test_bullet_plant import chatter_per_second, track_mode_frequency

    from stctv_bullet.params import RunParams
    from stctv_bullet.runner import run_scenario

    base = shipped("accel_frozen_snow", True)
    base = replace(base, terrain=first, run=RunParams(duration=1.0, dt=1.0 / 240.0,
                                                      control_rate=240.0))
    scenario = onto(base, second, 0.0)
    result = run_scenario(scenario, "bullet")
    assert result.status == "completed"
    slip, distance = result.trajectory.column("slip"), result.trajectory.column("distance")
    assert distance[-1] > 0.5  # the crossing is under way at low speed
    stiffer = max(track_mode_frequency(replace(base, terrain=ground)) for ground in (first, second))
    measure = chatter_per_second(slip, scenario.run.control_period)
    print(f"{first.kw} onto {second.kw}: {measure:.0f} sign changes/s (limit {4 * stiffer:.0f})")
    assert measure < 4.0 * stiffer


@pytest.mark.bullet
def test_a_creep_onto_a_stiffer_ground_does_not_chatter_at_240_hz() -> None:
    """At 1 m/s and 240 Hz, without traction control, onto a ground 11 times stiffer: the
    low-speed damping is applied explicitly, as a viscous damper, and tuned to the first
    ground alone its gain 2 omega dt (1 + (l_new/L)^2 (ratio - 1)) w(v) passes 2 once about
    0.7 of the contact is across below ~1.9 m/s: the slip then chatters at the step rate (202
    sign changes a second over the rows with 0.8 L or more across, the slip's range 0.053).
    The blend of the two grounds' stiffness keeps it critical: measured 4.6 (range 1.9e-4),
    against the limit of 4 times the stiffer ground's track mode (88)."""
    from test_bullet_plant import chatter_per_second, track_mode_frequency

    from stctv_bullet.params import DriverParams, InitialState, RunParams
    from stctv_bullet.runner import run_scenario

    base = shipped("accel_frozen_snow", True)
    base = replace(base, run=RunParams(duration=3.0, dt=1.0 / 240.0, control_rate=240.0),
                   controller=replace(base.controller, enabled=False),
                   initial=InitialState(va=1.0, vt=1.0, torque=478.0),
                   driver=DriverParams(torque=478.0))  # about the resistance: a creep
    scenario = onto(base, LITERATURE, 0.0)
    result = run_scenario(scenario, "bullet")
    assert result.status == "completed"
    slip, distance = result.trajectory.column("slip"), result.trajectory.column("distance")
    across = distance >= 0.8 * LENGTH
    assert np.count_nonzero(across) > 100  # well across, and still creeping
    assert result.trajectory.column("va")[-1] < 2.0
    limit = 4.0 * track_mode_frequency(replace(base, terrain=LITERATURE))
    measure = chatter_per_second(slip[across], scenario.run.control_period)
    print(f"creep onto the stiffer ground: {measure:.1f} sign changes/s (limit {limit:.0f}), "
          f"slip range {np.ptp(slip[across]):.2g}")
    assert measure < limit


def test_a_ground_named_in_python_is_named_as_given(tmp_path) -> None:
    """A scenario built in Python may name its ground as it likes: the run is written, the
    figures and the summary name it as given (a preset's name gets what differs from it)."""
    from stctv_bullet.params import ground_name
    from stctv_bullet.runner import prepare_output_dir, run_scenario, write_run

    level = shipped("accel_frozen_snow", True)
    for scenario in (replace(level, terrain_preset="my_snow", run=replace(level.run,
                                                                          duration=0.05)),
                     onto(replace(level, terrain_preset="my_snow"), LITERATURE, 0.0,
                          duration=0.05)):
        out = prepare_output_dir(tmp_path / f"run{scenario.terrain_change is not None}")
        write_run(run_scenario(scenario, "analytic"), out)
        assert (out / "plot.png").is_file()
    assert ground_name(FROZEN, "my_snow") == "my_snow"
    assert ground_name(replace(FROZEN, kw=0.022), "frozen_snow") == "frozen_snow (kw 0.022)"
    assert ground_name(replace(FROZEN, grade_deg=5.0), "frozen_snow") == "frozen_snow"
