"""The README's numbers are what the simulator gives, to the digits the README prints.

Each number is written once, in the README; a test computes it and looks for its printed form
in the README's text (whitespace folded). A change of the physics that moves one of them fails
here until the README says what the code now does.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import (
    ROOT,
    analytic_run,
    bullet_run,
    estimate_error_rms,
    estimator_run,
    estimator_start,
    shear_lag_rms,
    shipped,
)

from stctv_bullet.loop import run_closed_loop
from stctv_bullet.plants.analytic import AnalyticPlant
from stctv_bullet.results import IN_BAND_START

README = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())


def says(text: str) -> None:
    assert text in README, f"the README does not say {text!r}"


def test_the_analytic_reference_table() -> None:
    accel = analytic_run("accel_frozen_snow", True)
    says(f"slip {accel.trajectory.column('slip')[-1]:.4f}, "
         f"{accel.summary()['final_speed']:.2f} m/s |")
    spin = analytic_run("accel_frozen_snow_no_tc", True)
    says(f"slip {spin.trajectory.column('slip')[-1]:.3f}, "
         f"{spin.summary()['final_speed']:.2f} m/s |")
    for name in ("brake_frozen_snow", "brake_frozen_snow_no_tc"):
        summary = analytic_run(name, True).summary()
        says(f"| {summary['stop_time']:.2f} s, {summary['stop_distance']:.2f} m |")


def test_the_analytic_run_with_realistic_sensors() -> None:
    result = analytic_run("accel_frozen_snow", False)
    cols = result.trajectory.as_dict()
    late = result.controlled & (cols["t"] >= 1.5)
    deviation = float(np.max(np.abs(cols["slip"][late] - result.slip_target)))
    assert deviation <= 0.004
    says(f"the acceleration reaches {result.summary()['final_speed']:.2f} m/s and the slip "
         "stays within 0.004 of the target after 1.5 s")


@pytest.mark.bullet
def test_the_start_on_both_engines() -> None:
    ideal = analytic_run("accel_frozen_snow", True).trajectory.column("slip").max()
    realistic = analytic_run("accel_frozen_snow", False).trajectory.column("slip").max()
    says(f"the slip peaks at {ideal:.2f} (ideal sensors) or {realistic:.2f} (realistic)")
    result = bullet_run("accel_frozen_snow", False)
    cols = result.trajectory.as_dict()
    peak = int(np.argmax(cols["slip"]))
    back = cols["t"][(cols["t"] > cols["t"][peak]) & (cols["slip"] <= 0.2)][0]
    says(f"it peaks at {cols['slip'][peak]:.2f} within {cols['t'][peak] * 1e3:.0f} ms with the "
         f"realistic sensors, is back at 0.2 after {back:.2f} s and settles (within 0.02 for "
         f"good) at {result.summary()['settling_time']:.2f} s")


@pytest.mark.bullet
@pytest.mark.parametrize("name, metric, label, unit", [
    ("accel_frozen_snow", "final_speed", "final speed", "m/s"),
    ("accel_frozen_snow_no_tc", "final_speed", "final speed", "m/s"),
    ("brake_frozen_snow", "stop_distance", "stopping distance", "m"),
    ("brake_frozen_snow_no_tc", "stop_distance", "stopping distance", "m"),
])
def test_the_engines_comparison_table(name: str, metric: str, label: str, unit: str) -> None:
    analytic = analytic_run(name, True).summary()[metric]
    bullet = bullet_run(name, True).summary()[metric]
    says(f"| {name} | {label} | {analytic:.2f} {unit} | {bullet:.2f} {unit} | "
         f"{100.0 * (bullet / analytic - 1.0):+.1f} % |")


@pytest.mark.bullet
def test_the_multibody_with_and_without_traction_control() -> None:
    controlled = bullet_run("accel_frozen_snow", False).summary()["final_speed"]
    spinning = bullet_run("accel_frozen_snow_no_tc", False)
    says(f"reaches {controlled:.2f} m/s in 5 s; the fixed 5 800 N m spins the tracks to "
         f"{spinning.trajectory.column('slip')[-1]:.2f} and reaches "
         f"{spinning.summary()['final_speed']:.2f} m/s")


def test_the_estimator_near_rest() -> None:
    creeping, moving = estimator_run("model", False, 0.5), estimator_run("acceleration", False, 0.5)
    creeping_error, moving_error = (estimate_error_rms(run, since=2.0)
                                    for run in (creeping, moving))
    cols = creeping.trajectory.as_dict()
    late = cols["t"] > 2.0
    slip_noise = float(np.std((cols["slip_meas"] - cols["slip"])[late]))
    scenario = estimator_run("acceleration", True).scenario
    from stctv_bullet.terrain import TerrainModel, peak_slip

    peak_force = TerrainModel(scenario.vehicle, scenario.terrain).traction(
        peak_slip(scenario.vehicle, scenario.terrain))
    says(f"| 0.5 m/s | {creeping_error / 1e3:.1f} kN "
         f"({100 * creeping_error / peak_force:.0f} % of the {peak_force / 1e3:.0f} kN peak; slip "
         f"noise {slip_noise:.3f} at {cols['va'][late].mean():.2f} m/s) | "
         f"{moving_error / 1e3:.2f} kN | {creeping.summary()['final_speed']:.2f} / "
         f"{moving.summary()['final_speed']:.2f} m/s |")
    says(f"M sigma_a = {scenario.vehicle.mass * scenario.sensors.accel_noise:.0f} N")
    ideal = {f"{estimator_run(name, True).summary()['final_speed']:.1f}"
             for name in ("model", "acceleration")}
    assert len(ideal) == 1
    says(f"With ideal sensors both reach {ideal.pop()} m/s in 5 s")
    count = 2.0 * np.pi * scenario.vehicle.r / scenario.sensors.encoder_counts
    says(f"one encoder count is {count * 1e3:.2f} mm of track")
    from_rest = estimator_run("model", False)
    says(f"| rest | (the vehicle stops) | | {from_rest.summary()['final_speed']:.2f} / "
         f"{estimator_run('acceleration', False).summary()['final_speed']:.2f} m/s |")
    start = from_rest.trajectory.as_dict()
    silent = start["t"][start["vt_meas"] == 0.0]
    first_count = float(start["t"][np.flatnonzero(start["vt_meas"] > 0.0)[0]])
    assert silent[silent < first_count].size == round(first_count / 0.001)
    says(f"none comes in for the first {first_count * 1e3:.0f} ms")
    opening = start["t"] < first_count
    says(f"the model estimate brakes ({start['traction_est'][opening].min() / 1e3:.0f} kN "
         f"against a true +{start['traction'][opening].max() / 1e3:.0f} kN)")
    says(f"holds the slip at {float(np.mean(cols['slip'][late])):.3f} instead of 0.2")
    stalled = estimator_run("model", False, lam=64.0).summary()["final_speed"]
    crept = estimator_run("model", False, lam=128.0).summary()["final_speed"]
    assert stalled < 0.01
    says(f"at lam = 64/s the vehicle still stalls from rest, at 128/s it creeps to {crept:.1f} m/s")
    says(f"A start from 1 m/s or more reaches the target "
         f"({estimator_run('model', False, 1.0).summary()['final_speed']:.2f} m/s)")
    braking = shipped("brake_frozen_snow", False)
    braking = replace(braking, controller=replace(braking.controller, estimator="model"))
    model_stop = run_closed_loop(braking, AnalyticPlant(braking), "analytic").summary()
    accel = analytic_run("brake_frozen_snow", False)  # the shipped acceleration estimate
    assert accel.scenario.controller.estimator == "acceleration"
    stops = {f"{summary['stop_distance']:.2f}" for summary in (model_stop, accel.summary())}
    assert len(stops) == 1
    says(f"the anti-lock stop takes {stops.pop()} m with either estimate")


@pytest.mark.bullet
def test_the_model_estimate_on_the_multibody() -> None:
    for terrain in ("frozen_snow", "snow_literature"):
        for k, estimator in enumerate(("model", "acceleration")):
            paper = estimator_start(estimator, "analytic", terrain)
            multibody = estimator_start(estimator, "bullet", terrain)
            error, lag = estimate_error_rms(multibody), shear_lag_rms(multibody)
            first = f"`{terrain}` " if k == 0 else ""
            says(f"| {first}| {estimator} | {paper.summary()['final_speed']:.2f} / "
                 f"{multibody.summary()['final_speed']:.2f} m/s | {error / 1e3:.1f} kN | "
                 f"{lag:.3f} |")


@pytest.mark.bullet
def test_braking_with_the_model_estimate_on_the_multibody() -> None:
    from stctv_bullet.runner import run_scenario

    scenario = shipped("brake_frozen_snow", False)
    model = run_scenario(replace(scenario, controller=replace(scenario.controller,
                                                              estimator="model")), "bullet")
    accel = bullet_run("brake_frozen_snow", False)
    assert accel.scenario.controller.estimator == "acceleration"
    says(f"on the multibody {model.summary()['stop_distance']:.2f} m with the model estimate "
         f"against {accel.summary()['stop_distance']:.2f} m")


def test_the_terrain_table(tmp_path) -> None:
    from stctv_bullet.cli import main

    assert main(["terrain", "--out", str(tmp_path)]) == 0
    rows = (tmp_path / "terrain.csv").read_text().splitlines()[1:]
    assert rows[0].startswith("-1.0,") and rows[-1].startswith("1.0,")
    says(f"{len(rows)} rows of `slip` (-) from -1 to 1")


def test_what_the_slip_target_gets_of_each_grounds_peak() -> None:
    from stctv_bullet.params import TERRAIN_PRESETS, TerrainChange
    from stctv_bullet.traction_curve import ground_figures, scenario_grounds

    scenario = replace(shipped("accel_frozen_snow"), terrain_change=TerrainChange(
        3.0, TERRAIN_PRESETS["snow_literature"], "snow_literature"))
    first, second = (ground_figures(ground) for ground in scenario_grounds(scenario))
    says(f"the target 0.2 gets {100 * first['share_of_peak_at_target']:.1f} % of frozen snow's "
         f"peak and {100 * second['share_of_peak_at_target']:.1f} % of the literature snow's, "
         f"whose peak is at {second['peak_slip']:.3f}")


def test_the_lam_sweep_ranked_by_the_control_effort() -> None:
    from stctv_bullet.batch import run_batch

    base = shipped("accel_frozen_snow")
    lams = (2, 4, 8, 16, 32, 64)
    result = run_batch([replace(base, controller=replace(base.controller, lam=float(lam)))
                        for lam in (*lams, 0)])
    # lam = 0, the model's torque alone, still holds the band: the model is the plant's own
    no_feedback = result.summaries.pop()
    assert no_feedback["in_band_share"] == 1.0
    assert no_feedback["slip_error_rms"] > 1.9 * result.summaries[2]["slip_error_rms"]
    says(f"it still holds the band, at twice the error ({no_feedback['slip_error_rms']:.5f})")
    for lam, m in zip(lams, result.summaries):
        assert m["in_band_share"] == 1.0
        rate = f"{m['torque_rate_rms']:,.0f}".replace(",", " ")
        says(f"| {lam} | {m['slip_error_rms']:.5f} | {rate} | {m['rate_limited_share']:.3f} |")
    speeds = [m["final_speed"] for m in result.summaries]
    says(f"final speeds {min(speeds):.2f}-{max(speeds):.2f} m/s)")
    errors = {lam: m["slip_error_rms"] for lam, m in zip(lams, result.summaries)}
    assert min(errors, key=errors.get) == 8
    says(f"({errors[4]:.7f} at 4/s, {errors[8]:.7f} at the paper's 8/s)")
    rates = [m["torque_rate_rms"] / base.controller.torque_rate_max for m in result.summaries]
    says(f"torque's rms rate is {100 * min(rates):.0f}-{100 * max(rates):.0f} % of the rate limit")
    ideal = analytic_run("accel_frozen_snow", True).summary()
    says(f"With ideal sensors the same run's torque rate is {ideal['torque_rate_rms']:.1f} N m/s.")


@pytest.mark.slow
def test_no_feedback_loses_the_braking() -> None:
    """lam = 0, the model's torque alone, never gets the braking into the band, and 2/s is
    slow to: it is the braking that ranks the gains."""
    from stctv_bullet.batch import run_batch

    base = shipped("brake_frozen_snow")
    lams = (0.0, 2.0, 8.0)
    brake = dict(zip(lams, run_batch([replace(base, controller=replace(base.controller, lam=lam))
                                      for lam in lams]).summaries))
    assert brake[0.0]["stop_distance"] is None and brake[0.0]["in_band_share"] == 0.0
    says(f"lam = 0 never gets into the band (in band {brake[0.0]['in_band_share']:.3f}, "
         f"{brake[0.0]['final_speed']:.2f} m/s left after {base.run.duration:g} s)")
    assert brake[2.0]["settling_time"] > 3 * brake[8.0]["settling_time"]
    says(f"2/s settles in {brake[2.0]['settling_time']:.2f} s and stops in "
         f"{brake[2.0]['stop_distance']:.2f} m, 8/s settles in {brake[8.0]['settling_time']:.2f} s "
         f"and stops in {brake[8.0]['stop_distance']:.2f} m")


@pytest.mark.bullet
def test_the_control_effort_on_both_engines() -> None:
    bullet = bullet_run("accel_frozen_snow", False).summary()
    analytic = analytic_run("accel_frozen_snow", False).summary()
    says(f"the multibody's slip error is {bullet['slip_error_rms']:.4f} against "
         f"{analytic['slip_error_rms']:.4f}, its torque at the rate limit on "
         f"{100 * bullet['rate_limited_share']:.1f} % of the rows against "
         f"{100 * analytic['rate_limited_share']:.1f} %")


def test_the_substeps_at_rest() -> None:
    from stctv_bullet.params import TERRAIN_PRESETS, VEHICLE_PRESETS
    from stctv_bullet.plants.analytic import substeps_at_rest

    vehicle = VEHICLE_PRESETS["m113"]
    frozen, stiff = (substeps_at_rest(vehicle, TERRAIN_PRESETS[name], 0.001)
                     for name in ("frozen_snow", "snow_literature"))
    says(f"into substeps ({frozen:.0f} on frozen snow, {stiff:.0f} on `snow_literature`)")
    per_second = [f"{1000 * n:,.0f}".replace(",", " ") for n in (frozen, stiff)]
    says(f"the M113 needs {per_second[0]} on frozen snow, {per_second[1]} on `snow_literature`")


@pytest.mark.slow
@pytest.mark.bullet
@pytest.mark.parametrize("per_side", [False, True])
@pytest.mark.parametrize("lam", [8.0, 16.0])
def test_the_per_side_table(per_side: bool, lam: float) -> None:
    """Every row of "A sliding surface for each track", whole, each realistic row right under
    its controller's ideal one: both engines' final speeds, their difference, its split by
    force, and how far apart the tracks' shear slips are after 2 s."""
    from stctv_bullet.compare import difference_breakdown
    from stctv_bullet.params import TERRAIN_PRESETS
    from stctv_bullet.plants.bullet import BulletPlant

    cells = []
    for ideal in (True, False):
        scenario = shipped("accel_frozen_snow", ideal)
        scenario = replace(
            scenario, terrain=TERRAIN_PRESETS["snow_literature"],
            terrain_preset="snow_literature",
            controller=replace(scenario.controller, slip_target="peak", lam=lam,
                               per_side=per_side))
        analytic = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")
        plant = BulletPlant(scenario)
        try:
            bullet = run_closed_loop(scenario, plant, "bullet")
        finally:
            plant.close()
        cols = bullet.trajectory.as_dict()
        late = cols["t"] > 2.0
        apart = np.mean(np.abs(cols["slip_state_left"][late] - cols["slip_state_right"][late]))
        fast, slow = analytic.summary()["final_speed"], bullet.summary()["final_speed"]
        terms = difference_breakdown(analytic, bullet)["relative"]["terms"]
        cells.append(f"{fast:.2f} m/s | {slow:.2f} m/s | {100.0 * (slow / fast - 1.0):+.1f} % | "
                     f"{100.0 * terms['load_transfer']:+.1f} % | "
                     f"{100.0 * terms['slip_history']:+.1f} % | {apart:.4f} |")
    controller = (f"per side, lam {lam:.0f}/s" if per_side else
                  "one torque, lam 8/s (the paper)" if lam == 8.0 else "one torque, lam 16/s")
    says(f"| {controller} | ideal | {cells[0]} | | realistic | {cells[1]}")


def _on_grade(name: str, grade: float, known: bool = True):
    """A shipped scenario (its own sensors) on the analytic engine at ``grade`` deg, as
    "On a slope" runs it."""
    from test_grade import analytic, on_grade

    return analytic(on_grade(shipped(name), grade, known))


def test_the_slope_table() -> None:
    """"On a slope": the analytic table, at --set terrain.grade_deg=5.71, realistic sensors."""
    up = _on_grade("accel_frozen_snow", 5.71).summary()
    says(f"| `accel_frozen_snow` uphill | {up['final_speed']:.2f} m/s after 5 s, "
         f"slip {up['final_slip']:.3f} |")
    blind_up = _on_grade("accel_frozen_snow", 5.71, known=False)
    cols = blind_up.trajectory.as_dict()
    zero_from = cols["t"][np.argmax(cols["torque"] == 0.0)]
    assert np.all(cols["torque"][cols["t"] >= zero_from] == 0.0)
    says(f"the law cuts the torque to 0 at {zero_from:.2f} s, the vehicle "
         f"rolls back, the run ends at {cols['t'][-1]:.2f} s |")
    down = _on_grade("accel_frozen_snow", -5.71).summary()
    blind_down = _on_grade("accel_frozen_snow", -5.71, known=False).summary()
    says(f"| `accel_frozen_snow` downhill | {down['final_speed']:.2f} m/s, slip "
         f"{down['final_slip']:.3f} | {blind_down['final_speed']:.2f} m/s, slip "
         f"{blind_down['final_slip']:.3f} (settles only at {blind_down['settling_time']:.2f} s) |")
    brake = _on_grade("brake_frozen_snow", -5.71).summary()
    blind_brake = _on_grade("brake_frozen_snow", -5.71, known=False).summary()
    assert blind_brake["status"] == "completed"
    says(f"| `brake_frozen_snow` downhill | stops in {brake['stop_distance']:.1f} m, "
         f"{brake['stop_time']:.2f} s | H 11 kN too high: the law releases the brake, "
         f"{blind_brake['final_speed']:.2f} m/s after {blind_brake['duration']:.0f} s, "
         "not stopped |")
    locked = _on_grade("brake_frozen_snow_no_tc", -5.71).summary()
    says(f"| `brake_frozen_snow_no_tc` downhill (locked tracks) | stops in "
         f"{locked['stop_distance']:.1f} m, {locked['stop_time']:.2f} s |")
    brake_up = _on_grade("brake_frozen_snow", 5.71).summary()
    says(f"| `brake_frozen_snow` uphill | stops in {brake_up['stop_distance']:.1f} m, "
         f"{brake_up['stop_time']:.2f} s |")


def test_the_slope_closed_forms() -> None:
    """"On a slope": the climbing limits and the hill start's holding torque."""
    import math

    from stctv_bullet.params import GRAVITY, TERRAIN_PRESETS, VEHICLE_PRESETS
    from stctv_bullet.terrain import steepest_grade

    vehicle, snow = VEHICLE_PRESETS["m113"], TERRAIN_PRESETS["frozen_snow"]
    moving, at_rest = (steepest_grade(vehicle, snow, speed) for speed in (1.0, 0.0))
    says(f"`H(i_peak, M g cos) - R(1 m/s) = M g sin` ({moving:.1f} deg on frozen snow,")
    says(f"rolls back 1 deg beyond the one with no resistance ({at_rest:.1f} deg)")
    says(f"closed form's limit ({moving:.1f} deg at 1 m/s)")
    hold = vehicle.mass * GRAVITY * math.sin(math.atan(0.1)) * vehicle.r / 2
    says(f"(1 {hold - 1000:.0f} N m on 10 %)")


@pytest.mark.slow
@pytest.mark.bullet
def test_the_two_engines_on_a_slope_table() -> None:
    """"On a slope": every cell of the two-engine table (ideal sensors, a 10 % grade)."""
    import math

    from stctv_bullet.compare import compare_metrics
    from stctv_bullet.runner import run_scenario

    first_cell = {("accel_frozen_snow", 1): "`accel_frozen_snow` (final speed)",
                  ("accel_frozen_snow", -1): "`accel_frozen_snow`",
                  ("brake_frozen_snow", 1): "`brake_frozen_snow` (stopping distance)",
                  ("brake_frozen_snow", -1): "`brake_frozen_snow`"}
    grade = math.degrees(math.atan(0.1))
    for (name, sign), label in first_cell.items():
        scenario = shipped(name, True)
        scenario = replace(scenario, terrain=replace(scenario.terrain, grade_deg=sign * grade))
        metric = "stop_distance" if scenario.braking else "final_speed"
        reference = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")
        m = compare_metrics(reference, run_scenario(scenario, "bullet"))
        uniform = replace(scenario, bullet=replace(scenario.bullet, contact_pressure="uniform"))
        mu = compare_metrics(reference, run_scenario(uniform, "bullet"))
        measured = 100 * m["metrics"][metric]["relative_diff"]
        share = 100 * m["difference_breakdown"]["relative"]["terms"]["load_transfer"]
        estimate = 100 * m["load_transfer_estimate"]["expected_relative_diff"]
        flat = 100 * mu["metrics"][metric]["relative_diff"]
        says(f"| {label} | {'uphill' if sign > 0 else 'downhill'} | {measured:+.1f} % | "
             f"{share:+.1f} % | {estimate:+.1f} % | {measured - share:+.1f} % | {flat:+.2f} % |")


def test_the_change_of_ground_closed_forms() -> None:
    """"Onto another ground": H/W at 0.2 on each ground and its most across the boundary."""
    from stctv_bullet.params import TERRAIN_PRESETS, VEHICLE_PRESETS
    from stctv_bullet.terrain import TerrainCrossing, normal_load, peak_slip

    vehicle = VEHICLE_PRESETS["m113"]
    frozen, literature = TERRAIN_PRESETS["frozen_snow"], TERRAIN_PRESETS["snow_literature"]
    weight = normal_load(vehicle, frozen)
    crossing = TerrainCrossing(vehicle, frozen, literature, 0.0)
    across = np.linspace(0.0, vehicle.track_length, 26701)  # 0.1 mm apart
    ratio = np.array([crossing.traction(0.2, s) for s in across]) / weight
    says(f"whose traction peaks at {peak_slip(vehicle, literature):.3f} slip")
    says(f"it rises from {ratio[0]:.3f} W to a peak of {ratio.max():.3f} W when "
         f"{across[np.argmax(ratio)]:.2f} m of the contact is across")
    says(f"then falls to {ratio[-1]:.3f} W")


@pytest.mark.slow
def test_the_slip_target_table_across_a_change() -> None:
    """"Onto another ground": every row of the table, from the example at its full length."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, str(ROOT / "examples" /
                                               "slip_target_across_a_change.py")],
                          capture_output=True, text=True, timeout=300, check=True)
    lines = proc.stdout.splitlines()
    for line in lines[1:-2]:
        target, frozen, literature, alone, onto = line.split()
        says(f"| {target} | {frozen} | {literature} | {alone} m/s | {onto} m/s |")
    _, _, alone, onto = lines[-2].split()
    says(f"| no traction control (`accel_frozen_snow_no_tc`) | | | {alone} m/s | {onto} m/s |")
    assert "after 5 s from rest; the literature snow from 3 m on" in lines[-1]
    # the Examples list: the best target on each ground
    rows = {float(line.split()[0]): line.split() for line in lines[1:-2]}
    best_alone = max(rows, key=lambda target: float(rows[target][3]))
    best_onto = max(rows, key=lambda target: float(rows[target][4]))
    says(f"on frozen snow alone {best_alone:g} is best ({rows[best_alone][3]} m/s after 5 s), "
         f"across the change {best_onto:g} ({rows[best_onto][4]} m/s, against "
         f"{rows[0.2][4]} at 0.2;")


@pytest.mark.slow
@pytest.mark.bullet
def test_the_two_engines_across_a_change() -> None:
    """"Onto another ground": the engines' differences and their load transfer's shares."""
    from test_compare import headline
    from test_terrain_change import LITERATURE, WEAKER, onto

    from stctv_bullet.compare import compare_metrics
    from stctv_bullet.runner import run_scenario

    for name in ("accel_frozen_snow", "brake_frozen_snow"):
        cells = []
        for ground in (LITERATURE, WEAKER):
            scenario = onto(shipped(name, True), ground, 10.0)
            m = compare_metrics(run_closed_loop(scenario, AnalyticPlant(scenario), "analytic"),
                                run_scenario(scenario, "bullet"))
            relative = m["difference_breakdown"]["relative"]
            cells.append((100 * m["metrics"][headline(name)]["relative_diff"],
                          100 * relative["terms"]["load_transfer"]))
        (lit, lit_share), (weak, weak_share) = cells
        metric = "final speed" if name == "accel_frozen_snow" else "stopping distance"
        says(f"| `{name}` {metric} | {lit:+.2f} % | {weak:+.2f} % |")
        says(f"| of it, the load transfer alone | {lit_share:+.2f} % | {weak_share:+.2f} % |")


@pytest.mark.bullet
def test_the_check_example_of_the_commands() -> None:
    """The engine issue's criteria as `--check`s on the default comparison (realistic
    sensors): the slip passes, the final speeds' difference fails."""
    from stctv_bullet.checks import (
        comparison_names,
        comparison_values,
        evaluate,
        parse_checks,
    )
    from stctv_bullet.compare import comparison_document
    from stctv_bullet.runner import ENGINES

    document = comparison_document({"bullet": bullet_run("accel_frozen_snow", False),
                                    "analytic": analytic_run("accel_frozen_snow", False)})
    (comparison,) = document["comparisons"].values()
    names = comparison_names(ENGINES)
    slip, speed = evaluate(parse_checks(["slip_mean_abs_diff_after_1s<=0.02",
                                         "abs(final_speed.relative_diff)<=0.03"], names),
                           comparison_values(comparison), names)
    assert slip.passed and not speed.passed
    says(f"exits 4 on `accel_frozen_snow`: the slip passes ({slip.value:.5f}), the final speeds "
         f"differ by {100 * speed.value:.2f} %")


def test_the_creep_below_breakaway() -> None:
    """No static resistance in the reference model: a torque below what the resistance at
    rest would hold still moves the vehicle (the tanh fade of PHYSICS section 2)."""
    import math

    from stctv_bullet.terrain import TerrainModel

    base = shipped("accel_frozen_snow_no_tc", True)
    vehicle = base.vehicle
    model = TerrainModel(vehicle, base.terrain)
    tiny = 1e-7  # m/s: the resistance over its fade is the resistance at rest
    at_rest = float(model.resistance(tiny)) / math.tanh(tiny / 0.1)
    hold = at_rest * vehicle.r / 2.0 + vehicle.tw0
    creep = {}
    for torque in (300.0, 20.0):
        scenario = replace(base, run=replace(base.run, duration=10.0),
                           driver=replace(base.driver, torque=torque),
                           initial=replace(base.initial, torque=torque))
        creep[torque] = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic").summary()
    assert 300.0 < hold and creep[300.0]["distance"] > 0.5
    resistance = f"{round(at_rest):,}".replace(",", " ")
    says(f"300 N m a sprocket, below the {hold:.0f} N m that the {resistance} N of "
         f"resistance at rest and the {vehicle.tw0:.0f} N m of sprocket friction would hold, "
         f"creeps it {creep[300.0]['distance']:.2f} m in 10 s "
         f"({creep[300.0]['final_speed']:.3f} m/s at the end); 20 N m, "
         f"{creep[20.0]['distance']:.3f} m.")


def test_a_late_excursion_and_the_share_in_band() -> None:
    """The trajectory columns' paragraph: braking with the realistic sensors of seed 2 holds the
    slip in the band from 1 s on but for one excursion at the end, which leaves the settling
    time null; the share in the band says how well it was held."""
    from stctv_bullet.results import settling_band

    base = shipped("brake_frozen_snow", False)
    scenario = replace(base, sensors=replace(base.sensors, seed=2))
    result = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")
    summary = result.summary()
    cols = result.trajectory.as_dict()
    held = np.array(result.controlled)
    t, slip, va = cols["t"][held], cols["slip"][held], cols["va"][held]
    outside = np.abs(slip - result.slip_target) > settling_band(result.slip_target)
    last_in = np.flatnonzero(~outside)[-1]
    assert not np.any(outside[(t >= IN_BAND_START) & (t <= t[last_in])])  # one, at the end
    assert summary["settling_time"] is None
    assert summary["in_band_share"] == np.mean(~outside[t >= IN_BAND_START])
    release = scenario.controller.brake_release_speed
    assert va[-1] > release > cols["va"][~held & (cols["t"] > t[-1])][0]  # handed back next
    says(f"the slip leaves the band only in the last {t[-1] - t[last_in]:.2f} s before the brake "
         f"is handed back at {release:g} m/s (from {va[last_in + 1]:.2f} m/s on), and the run "
         f"reads settling time null, in band {summary['in_band_share']:.4f}.")


@pytest.mark.slow
@pytest.mark.bullet
def test_the_acceptance_example_s_measurements() -> None:
    """The Examples list's figures of `acceptance_test.py`, at the shipped durations."""
    import importlib.util

    from stctv_bullet.compare import compare_metrics

    spec = importlib.util.spec_from_file_location("acceptance", ROOT / "examples" /
                                                  "acceptance_test.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    assert example.QUICK_DRIVE == {}  # run without STCTV_QUICK
    shares = [example.run(name, engine).summary()["in_band_share"]
              for name in ("accel_frozen_snow", "brake_frozen_snow")
              for engine in ("analytic", "bullet")]
    stops = [example.run(name, engine, tuned).summary()["stop_distance"]
             for name, tuned in (("brake_frozen_snow", True), ("brake_frozen_snow_no_tc", False))
             for engine in ("analytic", "bullet")]
    slips = [compare_metrics(example.run(name, "analytic"), example.run(name, "bullet"))[
        "slip_mean_abs_diff_after_1s"] for name in ("accel_frozen_snow", "brake_frozen_snow")]
    says(f"(measured {100 * min(shares):.0f}-{100 * max(shares):.0f} %)")
    says(f"({stops[0]:.1f} and {stops[1]:.1f} m against {stops[2]:.1f} and {stops[3]:.1f} m)")
    says(f"({min(slips):.4f}-{max(slips):.4f})")


def test_the_sweep_check_example() -> None:
    """The sweeps section's robustness gate over eight sensor seeds."""
    from stctv_bullet.batch import sweep
    from stctv_bullet.scenario import find_scenario, read_scenario_dict

    rows = sweep(read_scenario_dict(find_scenario("brake_frozen_snow")),
                 {"sensors.seed": list(range(1, 9))})
    share, seed = min((summary["in_band_share"], settings["sensors.seed"])
                      for settings, summary in rows)
    assert share >= 0.95
    says(f"passes on all eight seeds, the lowest share {share:.4f} (seed {seed}).")
    limited, seed = max((summary["rate_limited_share"], settings["sensors.seed"])
                        for settings, summary in rows)
    assert limited <= 0.6
    says(f"passes on all eight (the highest rate-limited share {limited:.3f}, seed {seed})")


def test_the_brush_models_equivalent_lengths_below_the_peak() -> None:
    """The first-order equivalent of the brush model's response to a small slip step
    (test_terrain's own, against which the engine's shear history is tested)."""
    from test_terrain import shear_build_up_length

    scenario = shipped("accel_frozen_snow")
    metres = [shear_build_up_length(slip, scenario.vehicle, scenario.terrain)
              for slip in (0.02, 0.05, 0.10)]
    says("equivalent shortens ({:.2f} m at 2 % slip on `frozen_snow`, {:.2f} m at 5 %, "
         "{:.2f} m at 10 %)".format(*metres))


def test_an_initial_torque_above_a_lowered_demand_comes_down_at_the_rate_limit() -> None:
    """The command is bounded by the demand from the first tick; the applied torque comes
    down to it from [initial] torque at torque_rate_max."""
    from stctv_bullet.runner import run_scenario

    base = shipped("accel_frozen_snow", True)
    scenario = replace(base, driver=replace(base.driver, torque=3000.0),
                       run=replace(base.run, duration=0.1))
    columns = run_scenario(scenario, "analytic").trajectory.as_dict()
    assert np.all(columns["torque_cmd"] <= 3000.0)
    above = columns["t"][columns["torque"] > 3000.0]
    step = base.controller.torque_rate_max * base.run.control_period
    # from 5 800 by 100 N m a tick: 5 700 at t = 0, 3 100 at 26 ms, 3 000 from 27 ms on
    assert len(above) == round((base.initial.torque - 3000.0) / step) - 1
    says(f"an initial torque above a lowered demand ({base.initial.torque:,.0f} N m against "
         f"3 000) is above it for its first {1e3 * (above[-1] + base.run.control_period):.0f} ms"
         .replace(",", " "))
