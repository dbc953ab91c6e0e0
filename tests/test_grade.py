"""A slope along the heading (``terrain.grade_deg``): both plants, the estimator, the batch.

On a slope of angle theta the ground carries M g cos(theta) and the weight's share
M g sin(theta) pulls the vehicle downhill (eq. 2 gains ``- g sin(theta)``); the accelerometer
feels the specific force (H - R) / M, in which that pull does not appear.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import shipped
from test_analytic import energy_balance

from stctv_bullet.batch import run_batch
from stctv_bullet.estimators import GroundSpeedFilter, believed_terrain
from stctv_bullet.loop import RunResult, run_closed_loop
from stctv_bullet.params import GRAVITY, TERRAIN_PRESETS, Scenario, VehicleParams
from stctv_bullet.plants.analytic import AnalyticPlant, PlantModel
from stctv_bullet.results import ROLLBACK_SPEED
from stctv_bullet.terrain import (
    motion_resistance,
    normal_load,
    peak_slip,
    steepest_grade,
    tractive_force,
)

#: A 10 % grade (rise over run), the usual figure for a steep road: 5.71 deg.
TEN_PERCENT = math.degrees(math.atan(0.1))


def on_grade(scenario: Scenario, grade_deg: float, known: bool = True,
             **run_fields: float) -> Scenario:
    """The scenario on a slope, the controller knowing it or not, with other run fields."""
    return replace(scenario, terrain=replace(scenario.terrain, grade_deg=grade_deg),
                   controller=replace(scenario.controller, grade_known=known),
                   run=replace(scenario.run, **run_fields))


def analytic(scenario: Scenario) -> RunResult:
    return run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")


def test_level_ground_adds_exactly_nothing() -> None:
    """Grade 0 adds exactly nothing: a zero slope term, the weight itself as the normal load
    (the shipped runs' bytes are compared against the previous code by hand, README)."""
    v, snow = VehicleParams(), TERRAIN_PRESETS["frozen_snow"]
    assert snow.grade_deg == 0.0
    assert normal_load(v, snow) == v.weight
    assert PlantModel(v, snow).grade_acceleration == 0.0
    sloped = replace(snow, grade_deg=TEN_PERCENT)
    assert normal_load(v, sloped) == pytest.approx(v.weight / math.sqrt(1.01), rel=1e-15)
    assert PlantModel(v, sloped).grade_acceleration == pytest.approx(
        GRAVITY * 0.1 / math.sqrt(1.01), rel=1e-15)


@pytest.mark.parametrize("name", ["accel_frozen_snow", "brake_frozen_snow"])
@pytest.mark.parametrize("grade", [TEN_PERCENT, -TEN_PERCENT])
def test_eq2_on_a_slope_from_the_columns(name: str, grade: float) -> None:
    """M va' = H - R - M g sin(grade) over the rows, and the accelerometer's column is the
    specific force (H - R) / M, without the slope's pull."""
    scenario = on_grade(shipped(name, True), grade, duration=2.0)
    cols = analytic(scenario).trajectory.as_dict()
    mass = scenario.vehicle.mass
    t, va, h, r, accel = (cols[k] for k in ("t", "va", "traction", "resistance", "accel"))
    pull = mass * GRAVITY * math.sin(math.radians(grade))
    after_start = t[:-1] > 0.02  # as on level ground (test_analytic): the traction's rise
    lhs = mass * np.diff(va) / np.diff(t)
    rhs = 0.5 * ((h - r)[1:] + (h - r)[:-1]) - pull
    # measured 0.12-2.24 N (the trapezoid on 1 ms rows), against H's 35 kN and the 11 kN pull
    assert np.max(np.abs(lhs - rhs)[after_start]) < 1.5e-4 * np.max(np.abs(h))
    # The column stays the specific force (a guard: it is computed as that).
    np.testing.assert_allclose(accel, (h - r) / mass, rtol=1e-14, atol=1e-12)


@pytest.mark.parametrize("name", ["accel_frozen_snow", "brake_frozen_snow_no_tc"])
@pytest.mark.parametrize("grade", [TEN_PERCENT, -TEN_PERCENT])
def test_energy_balance_on_a_slope(name: str, grade: float) -> None:
    """Work of the torques = change of kinetic and potential energy + losses (the potential
    energy M g sin(grade) times the distance); within 1e-6, as on level ground (measured
    3e-8 to 3.3e-7, the trapezoid rule on 1 ms rows against RK4's own steps)."""
    scenario = on_grade(shipped(name, True), grade, duration=3.0)
    cols = analytic(scenario).trajectory.as_dict()
    work, balance = energy_balance(cols, scenario.vehicle)
    potential = (scenario.vehicle.mass * GRAVITY * math.sin(math.radians(grade))
                 * (cols["distance"][-1] - cols["distance"][0]))
    assert work == pytest.approx(balance + potential, rel=1e-6)
    assert abs(potential) > 1e-2 * abs(balance)  # the slope's share is not negligible


def test_the_climbing_limit_of_the_peak_slip() -> None:
    """Holding the traction peak, the vehicle climbs 1 deg below the closed form's limit at
    1 m/s and rolls back 1 deg beyond the limit with no resistance at all (at rest the
    resistance fades out, so between the two the vehicle crawls); its acceleration is the
    closed form's (H - R) / M - g sin(grade)."""
    base = shipped("accel_frozen_snow", True)
    base = replace(base, controller=replace(base.controller, slip_target="peak"),
                   initial=replace(base.initial, va=1.0, vt=1.25))
    moving = steepest_grade(base.vehicle, base.terrain, speed=1.0)
    at_rest = steepest_grade(base.vehicle, base.terrain, speed=0.0)
    for grade, speed in ((moving, 1.0), (at_rest, 0.0)):  # the balance it solves
        ground = replace(base.terrain, grade_deg=grade)
        v = base.vehicle
        pull = (tractive_force(peak_slip(v, ground), normal_load(v, ground), v, ground)
                - motion_resistance(speed, v, ground))
        assert pull == pytest.approx(v.weight * math.sin(math.radians(grade)), rel=1e-12)
    # peak traction 0.32 M g on the paper's snow; 3.1 kN of resistance at 1 m/s
    assert 16.0 < moving < at_rest < 18.0
    below = analytic(on_grade(base, moving - 1.0, duration=4.0))
    above = analytic(on_grade(base, at_rest + 1.0, duration=4.0))
    assert below.status == "completed"
    assert below.summary()["final_speed"] > 1.5
    assert above.status == "rolled_back" and "rolled backwards" in above.reason
    assert above.trajectory.column("va")[-1] < -ROLLBACK_SPEED
    for result, grade in ((below, moving - 1.0), (above, at_rest + 1.0)):
        cols = result.trajectory.as_dict()
        window = (cols["t"] > 0.3) & (cols["va"] > 0.5)  # held at the peak, rolling forward
        assert window.sum() > 100
        ground = replace(base.terrain, grade_deg=grade)
        v = base.vehicle
        expected = ((tractive_force(peak_slip(v, ground), normal_load(v, ground), v, ground)
                     - motion_resistance(cols["va"][window], v, ground)) / v.mass
                    - GRAVITY * math.sin(math.radians(grade)))
        measured = np.gradient(cols["va"], cols["t"])[window]
        # measured 5e-5 and 1.7e-4 m/s^2 (the slip a hair off the peak, the central
        # difference), against the 0.17 m/s^2 a degree of slope makes
        assert np.max(np.abs(measured - expected)) < 3e-4


def test_the_filter_takes_an_unknown_slope_for_accelerometer_offset() -> None:
    """Blind to a 10 % downhill, the estimator's filter takes g sin(grade) for offset and H
    falls short by M g sin(grade) (over by 11 kN downhill); knowing it, H is right."""
    base = shipped("accel_frozen_snow", False)
    pull = base.vehicle.mass * GRAVITY * math.sin(math.radians(-TEN_PERCENT))
    errors = {}
    for known in (True, False):
        cols = analytic(on_grade(base, -TEN_PERCENT, known)).trajectory.as_dict()
        late = cols["t"] > 1.0  # the filter's offset has settled (0.5 s)
        errors[known] = float(np.mean(cols["traction_est"][late] - cols["traction"][late]))
    # The filter removes the accelerometer's own bias (0.02 m/s^2, 227 N of H) either way;
    # what is left is the noise's mean, measured -6.6 N knowing the grade and -6.3 N beyond
    # the slope's share blind.
    assert abs(errors[True]) < 30.0
    assert errors[False] == pytest.approx(-pull, abs=30.0)


def test_the_filter_on_a_known_slope_reads_the_offset_alone() -> None:
    """Still on a slope, an accelerometer reads g sin(grade) plus its bias; the filter knowing
    the slope keeps its offset at the bias, one blind to it drifts to the whole reading."""
    period, grade_acc, bias = 1e-3, GRAVITY * 0.1, 0.02
    for known, offset in ((True, bias), (False, bias + grade_acc)):
        f = GroundSpeedFilter(0.1, period, 0.0, grade_acc if known else 0.0)
        for _ in range(5000):
            f.update(0.0, grade_acc + bias)
        assert f.offset == pytest.approx(offset, rel=1e-9)


def test_an_unknown_slope_stalls_the_climb_and_the_run_ends_rolling_back() -> None:
    """Blind to a 10 % uphill the law, short of 11 kN of H, cuts the torque and the vehicle
    rolls back; knowing it, the vehicle climbs with the slip on its target."""
    base = shipped("accel_frozen_snow", False)
    blind = analytic(on_grade(base, TEN_PERCENT, known=False))
    assert blind.status == "rolled_back"
    assert "rolled backwards" in blind.reason and "forward motion only" in blind.reason
    va = blind.trajectory.column("va")
    assert va[-1] < -ROLLBACK_SPEED <= va[-2]  # it ends at the first row past the speed
    assert f"(va = {va[-1]:.4g} m/s, past -0.1 m/s)" in blind.reason
    assert blind.trajectory.column("t")[-1] < 2.0
    known = analytic(on_grade(base, TEN_PERCENT))
    summary = known.summary()
    assert known.status == "completed"
    assert summary["final_slip"] == pytest.approx(0.2, abs=0.004)
    # Held at the target, the acceleration is eq. 2's closed form (H(i_d, M g cos) - R(va))
    # / M - g sin(grade): measured rms 5.3e-5 m/s^2 after 1.5 s (the target at the traction
    # peak, where the slip's ripple hardly moves H), against the 0.976 m/s^2 of the slope.
    cols = known.trajectory.as_dict()
    v, ground = known.scenario.vehicle, known.scenario.terrain
    late = cols["t"] > 1.5
    expected = ((tractive_force(0.2, normal_load(v, ground), v, ground)
                 - motion_resistance(cols["va"], v, ground)) / v.mass
                - GRAVITY * math.sin(math.radians(TEN_PERCENT)))
    error = (np.gradient(cols["va"], cols["t"]) - expected)[late]
    assert np.sqrt(np.mean(error ** 2)) < 1e-4


def test_a_hill_start_needs_the_torque_that_holds_the_vehicle() -> None:
    """From zero torque at rest on a 10 % grade, with ideal sensors, the law sees the vehicle
    falling back at g sin(grade), asks for a negative torque the drive cannot give, and the
    vehicle rolls back past 0.1 m/s (at 0.149 s); from 1 000 N m a sprocket (the hold is
    M g sin(grade) r / 2 = 1 356 N m) it climbs. Realistic sensors hide the roll-back in the
    radar's dead band: the same start climbs, 6 mm/s back at worst."""
    base = on_grade(shipped("accel_frozen_snow", True), TEN_PERCENT, duration=1.0)
    hold = (base.vehicle.mass * GRAVITY * math.sin(math.radians(TEN_PERCENT))
            * base.vehicle.r / 2)
    assert hold == pytest.approx(1356.0, abs=1.0)
    outcome = {}
    for ideal in (True, False):
        for torque in (0.0, 1000.0):
            scenario = replace(base, initial=replace(base.initial, torque=torque),
                               sensors=replace(base.sensors, ideal=ideal))
            outcome[ideal, torque] = analytic(scenario)
    rolled = outcome[True, 0.0]
    assert rolled.status == "rolled_back" and "rolled backwards" in rolled.reason
    assert rolled.trajectory.column("t")[-1] == pytest.approx(0.149, abs=0.005)
    for climbed, dip in ((outcome[True, 1000.0], 0.005), (outcome[False, 0.0], 0.01)):
        # measured 2.7 and 6.0 mm/s back at worst, then 1.78 m/s after 1 s
        va = climbed.trajectory.column("va")
        assert climbed.status == "completed"
        assert -dip < va.min() < 0.0 and va[-1] > 1.0


def test_an_unknown_downhill_makes_anti_lock_worse_than_locked_tracks() -> None:
    """On a 10 % downhill the anti-lock law that knows the slope stops first; blind to it, H
    is 11 kN too high, the law releases the brake and the vehicle does not stop in 8 s, where
    locked tracks would have."""
    brake, locked = shipped("brake_frozen_snow", False), shipped("brake_frozen_snow_no_tc", False)
    known = analytic(on_grade(brake, -TEN_PERCENT)).summary()
    blind = analytic(on_grade(brake, -TEN_PERCENT, known=False)).summary()
    lock = analytic(on_grade(locked, -TEN_PERCENT)).summary()
    assert known["status"] == lock["status"] == "stopped"
    assert blind["status"] == "completed" and blind["final_speed"] > 1.0
    assert known["stop_distance"] < 0.9 * lock["stop_distance"]


@pytest.mark.parametrize("grade", [TEN_PERCENT, 0.0, -TEN_PERCENT])
def test_a_held_braking_slip_stops_as_its_closed_form(grade: float) -> None:
    """Once the anti-lock law holds i_d (ideal sensors), the distance down to 0.5 m/s is the
    closed form's int v dv / a(v), a = (|H(i_d, M g cos)| + R(v)) / M + g sin(grade): 19.65,
    26.68 and 39.54 m up, level and down, run within 1.4e-5 to 1.5e-5 of it. The brake's ramp
    from 0 N m at its rate limit before it (0.43 s) and the lock below 0.5 m/s after are the
    rest of the stop."""
    scenario = on_grade(shipped("brake_frozen_snow", True), grade)
    cols = analytic(scenario).trajectory.as_dict()
    v, ground = scenario.vehicle, scenario.terrain
    held = int(np.argmax(cols["slip"] <= -0.19))
    released = int(np.argmax(cols["va"] <= scenario.controller.brake_release_speed))
    speeds = np.linspace(cols["va"][released], cols["va"][held], 20_001)
    deceleration = ((abs(tractive_force(-0.2, normal_load(v, ground), v, ground))
                     + motion_resistance(speeds, v, ground)) / v.mass
                    + GRAVITY * math.sin(math.radians(grade)))
    closed_form = float(np.trapezoid(speeds / deceleration, speeds))
    ran = cols["distance"][released] - cols["distance"][held]
    assert ran == pytest.approx(closed_form, rel=3e-5)  # measured 1.4e-5 to 1.5e-5


def test_the_model_estimate_blind_to_a_slope_misses_the_acceleration_not_h() -> None:
    """With estimator = "model" a blind estimator's H is the terrain law's, right but for
    cos(grade) (measured 162 N on a 10 % downhill), and its acceleration misses g sin(grade)
    (-0.962 m/s^2); knowing the grade, both are right (0.3 N, 2e-5 m/s^2)."""
    base = shipped("accel_frozen_snow", False)
    base = replace(base, controller=replace(base.controller, estimator="model"),
                   initial=replace(base.initial, va=2.0, vt=2.0))  # the model estimate's start
    pull = GRAVITY * math.sin(math.radians(-TEN_PERCENT))
    speeds = {}
    for known in (True, False):
        cols = analytic(on_grade(base, -TEN_PERCENT, known)).trajectory.as_dict()
        late = cols["t"] > 1.0
        traction_error = np.mean((cols["traction_est"] - cols["traction"])[late])
        accel_error = np.mean((cols["accel_est"] - np.gradient(cols["va"], cols["t"]))[late])
        speeds[known] = cols["va"][-1]
        if known:  # measured 0.28 N and 2.1e-5 m/s^2
            assert abs(traction_error) < 2.0
            assert abs(accel_error) < 1e-4
        else:
            # The friction part of H at the weight W instead of W cos: W (1 - cos) tan(phi)
            # = 198 N at most, times the mean shear fraction (below 1): measured 161.9 N.
            assert 100.0 < traction_error < 198.0
            # x1dot = (H_est - R) / M: the specific force, g sin(grade) off the acceleration
            # (measured within 3e-6 of this)
            assert accel_error == pytest.approx(pull + traction_error / base.vehicle.mass,
                                                rel=1e-4)
    # It costs the blind drive little: 20.18 against 20.20 m/s after 5 s (8e-4).
    assert abs(speeds[False] / speeds[True] - 1.0) < 2e-3


def test_believed_terrain() -> None:
    snow = replace(TERRAIN_PRESETS["frozen_snow"], grade_deg=3.0)
    knows = shipped("accel_frozen_snow").controller
    blind = replace(knows, grade_known=False)
    assert believed_terrain(knows, snow) is snow
    assert believed_terrain(blind, snow) == replace(snow, grade_deg=0.0)
    level = TERRAIN_PRESETS["frozen_snow"]
    assert believed_terrain(blind, level) is level


def test_a_batch_on_slopes_is_its_single_runs() -> None:
    """Lanes on both slopes, blind and not, one rolling back: each bit for bit its run alone."""
    accel, brake = shipped("accel_frozen_snow", False), shipped("brake_frozen_snow", False)
    runs = [on_grade(accel, TEN_PERCENT, duration=1.1),
            on_grade(accel, TEN_PERCENT, known=False, duration=1.1),  # rolls back at 1.0 s
            on_grade(accel, -TEN_PERCENT, known=False, duration=1.1),
            on_grade(brake, -TEN_PERCENT, duration=1.1),
            on_grade(shipped("accel_frozen_snow", True), -3.0, duration=1.1),
            replace(accel, run=replace(accel.run, duration=1.1)),
            # the model estimate blind to a downhill; the literature snow; 200 Hz control
            on_grade(replace(accel, controller=replace(accel.controller, estimator="model"),
                             initial=replace(accel.initial, va=2.0, vt=2.0)),
                     -TEN_PERCENT, known=False, duration=1.1),
            # (its own time base: the literature snow's start takes ~20 substeps a tick, and
            # every lane of a group would take them)
            on_grade(replace(accel, terrain=TERRAIN_PRESETS["snow_literature"],
                             terrain_preset="snow_literature"), TEN_PERCENT, duration=0.3),
            on_grade(brake, TEN_PERCENT, known=False, duration=1.1, control_rate=200.0)]
    result = run_batch(runs, trajectories=True)
    assert result.status[1] == "rolled_back"
    for lane, scenario in enumerate(runs):
        alone = analytic(scenario)
        assert result.summaries[lane] == alone.summary(), lane
        for name, column in alone.trajectory.as_dict().items():
            np.testing.assert_array_equal(result.trajectory(lane)[name], column, err_msg=name)


def test_a_grade_beyond_the_range_is_refused_in_one_line(tmp_path, capsys) -> None:
    from stctv_bullet.cli import main

    never = tmp_path / "never"
    assert main(["run", "--engine", "analytic", "--set", "terrain.grade_deg=35",
                 "--out", str(never)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "terrain.grade_deg" in lines[0] and "<= 30 deg" in lines[0]
    assert not never.exists()


# ---- the multibody on a slope ----------------------------------------------------------------


@pytest.mark.bullet
@pytest.mark.parametrize("grade", [TEN_PERCENT, -TEN_PERCENT, 15.0])
def test_the_multibody_settles_parked_on_a_slope(grade: float) -> None:
    """Gravity tilted along a 30-deg heading: the wheels carry M g cos(grade) (measured within
    4.2e-5 at 10 %, 2.8e-4 at 15 deg; the hull is held still along its heading while it settles)
    and the still accelerometer
    reads the specific force g sin(grade + pitch); then, free, the vehicle rolls downhill."""
    from stctv_bullet.plants.bullet import BulletPlant

    scenario = on_grade(shipped("accel_frozen_snow", True), grade)
    plant = BulletPlant(scenario, heading_deg=30.0)
    try:
        state = plant.reset()
        weight = scenario.vehicle.weight * math.cos(math.radians(grade))
        # measured 9.3e-6 and 4.2e-5 at 10 %, 2.8e-4 at 15 deg
        bound = 5e-5 if abs(grade) < 10.0 else 4e-4
        assert sum(plant.wheel_loads()) == pytest.approx(weight, rel=bound)
        pitch = state.extra["pitch"]
        assert abs(pitch) < 1e-4  # held at its centre of mass: no moment to pitch it
        assert state.accel == pytest.approx(GRAVITY * math.sin(math.radians(grade) + pitch),
                                            rel=1e-12)
        rolled = plant.advance(0.0, 0.0, 50)
        assert rolled.va * grade < 0.0 and abs(rolled.va) > 0.01
    finally:
        plant.close()


# The case of the largest load transfer (the smallest net force) runs by default, the other
# three with the slow tests (CI runs both), to keep the default command's time.
@pytest.mark.bullet
@pytest.mark.parametrize("name, grade", [
    ("accel_frozen_snow", TEN_PERCENT),
    pytest.param("accel_frozen_snow", -TEN_PERCENT, marks=pytest.mark.slow),
    pytest.param("brake_frozen_snow", TEN_PERCENT, marks=pytest.mark.slow),
    pytest.param("brake_frozen_snow", -TEN_PERCENT, marks=pytest.mark.slow),
], ids=["accel-uphill", "accel-downhill", "brake-uphill", "brake-downhill"])
def test_the_engines_agree_on_a_slope_but_for_the_load_transfer(name: str, grade: float) -> None:
    """Ideal sensors, each wheel's piece carrying its own load: the engines differ by what the
    quasi-static load transfer predicts (measured 6.6, 3.2, 4.0, 6.6 % against estimates of
    6.7, 3.2, 3.1, 5.5 %: uphill a drive's net force is smaller, so the same traction change
    is more of it); the slope's pull is the same on both, and the split closes as on level
    ground: everything but the load transfer within 1.02 %, the residual within the running
    gear's momentum, as on level ground (measured 0.0006-0.004 m/s or m, against bounds of
    0.022 m/s and 0.08-0.14 m)."""
    from test_compare import RUNNING_GEAR_MOMENTUM, headline

    from stctv_bullet.compare import compare_metrics, comparison_document
    from stctv_bullet.runner import run_scenario

    scenario = on_grade(shipped(name, True), grade)
    reference, bullet = analytic(scenario), run_scenario(scenario, "bullet")
    assert bullet.status == reference.status
    m = compare_metrics(reference, bullet)
    assert comparison_document({"analytic": reference, "bullet": bullet})["grade_deg"] == grade
    estimate = m["load_transfer_estimate"]["expected_relative_diff"]
    measured = m["metrics"][headline(name)]["relative_diff"]
    assert measured == pytest.approx(estimate, abs=0.015)
    assert m["slip_mean_abs_diff_after_1s"] <= 0.005  # measured 0.0009-0.0029
    breakdown = m["difference_breakdown"]
    relative = breakdown["relative"]
    assert abs(relative["measured"] - relative["terms"]["load_transfer"]) <= 0.0125
    bound = RUNNING_GEAR_MOMENTUM / scenario.vehicle.mass
    if headline(name) == "stop_distance":
        bound *= breakdown["common_time"]
    assert abs(breakdown["residual"]) <= bound


@pytest.mark.bullet
@pytest.mark.slow
@pytest.mark.parametrize("grade", [TEN_PERCENT, -TEN_PERCENT], ids=["uphill", "downhill"])
@pytest.mark.parametrize("name", ["accel_frozen_snow", "brake_frozen_snow"])
def test_the_engines_agree_on_a_slope_on_uniform_pressure(name: str, grade: float) -> None:
    """With the paper's uniform pressure the multibody on a slope is the two-state model:
    measured within 0.76 % (final speed, stopping distance) and 0.0036 of slip."""
    from test_compare import headline

    from stctv_bullet.compare import compare_metrics
    from stctv_bullet.runner import run_scenario

    scenario = on_grade(shipped(name, True), grade)
    scenario = replace(scenario, bullet=replace(scenario.bullet, contact_pressure="uniform"))
    m = compare_metrics(analytic(scenario), run_scenario(scenario, "bullet"))
    assert abs(m["metrics"][headline(name)]["relative_diff"]) <= 0.01
    assert m["slip_mean_abs_diff_after_1s"] <= 0.005


def test_the_outputs_name_the_slope(tmp_path, capsys) -> None:
    """A slope changes every figure of a run: summary.json records it, the printed summary
    shows it beside them, and the figures' titles name it; level ground keeps its titles."""
    import json

    from stctv_bullet.cli import SUMMARY_LABEL_WIDTH, main

    for grade, row in ((TEN_PERCENT, True), (0.0, False)):
        out = tmp_path / f"run_{grade:g}"
        assert main(["run", "--engine", "analytic", "--set", f"terrain.grade_deg={grade!r}",
                     "--set", "scenario.duration=0.2", "--out", str(out)]) == 0
        printed = capsys.readouterr().out
        assert json.loads((out / "summary.json").read_text())["grade_deg"] == grade
        grade_rows = [line for line in printed.splitlines() if line.split()[:1] == ["grade"]]
        assert grade_rows == ([f"  {'grade':<{SUMMARY_LABEL_WIDTH}} {grade:>12.4g} deg"]
                              if row else [])
    scenario = shipped("accel_frozen_snow")
    assert scenario.label == "accel_frozen_snow"
    assert on_grade(scenario, 5.71).label == "accel_frozen_snow, 5.71 deg uphill"
    assert on_grade(scenario, -3.0).label == "accel_frozen_snow, 3 deg downhill"
    # figure titles name the ground too, with what was changed of its preset
    assert on_grade(scenario, 5.71).title == "accel_frozen_snow on frozen_snow, 5.71 deg uphill"
    softer = replace(scenario, terrain=replace(scenario.terrain, kw=0.1))
    assert softer.title == "accel_frozen_snow on frozen_snow (kw 0.1)"


@pytest.mark.bullet
@pytest.mark.parametrize("grade", [TEN_PERCENT, -TEN_PERCENT])
def test_the_multibody_pulls_h_of_the_slopes_normal_load(grade: float) -> None:
    """On the dynamometer (hull and tracks held at a slip of 0.2) on a slope, the multibody's
    traction is the closed form at the normal load M g cos(grade), not at M g: the wheels
    carry what the slope leaves them. (On level ground: test_bullet_plant, within 1e-4.)"""
    from stctv_bullet.plants.bullet import BulletPlant

    scenario = on_grade(shipped("accel_frozen_snow", True), grade)
    v = scenario.vehicle
    plant = BulletPlant(scenario)
    try:
        plant.reset()
        va = 5.0
        vt = va / (1.0 - 0.2)
        plant.hold_speeds(va, vt, vt)
        plant.advance(0.0, 0.0, 499)
        state = plant.advance(0.0, 0.0, 1)
        load = normal_load(v, scenario.terrain)
        expected = tractive_force(0.2, load, v, scenario.terrain)
        # measured 4e-7 and 1.8e-5 (the shear's build-up not quite done, as on level ground)
        assert sum(plant.wheel_loads()) == pytest.approx(load, rel=1e-5)
        assert state.traction == pytest.approx(expected, rel=1e-4)
        # what M g would give is 0.5 % off: the test tells the two apart
        assert abs(tractive_force(0.2, v.weight, v, scenario.terrain) / expected - 1) > 1e-3
    finally:
        plant.close()
