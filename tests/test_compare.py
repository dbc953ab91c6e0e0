"""The two plants agree: on uniform pressure to the issue's bounds, and with the multibody's load
transfer by the amount a quasi-static pitch model predicts."""

from __future__ import annotations

import json
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from conftest import (SHIPPED, analytic_run, bullet_run, estimate_error_rms, estimator_start,
                      shear_lag_rms, shipped)
from stctv_bullet.cli import main
from stctv_bullet.compare import compare_metrics, difference_breakdown
from stctv_bullet.runner import run_scenario

pytestmark = pytest.mark.bullet


@lru_cache(maxsize=None)
def pair(name: str, ideal: bool, pressure: str, track_shear: str = "relaxation") -> dict:
    analytic = analytic_run(name, ideal)
    settings = shipped(name).bullet
    if pressure == settings.contact_pressure and track_shear == settings.track_shear:
        bullet = bullet_run(name, ideal)  # shared with the balance tests of test_bullet_plant
    else:
        scenario = shipped(name, ideal)
        scenario = replace(scenario, bullet=replace(scenario.bullet, contact_pressure=pressure,
                                                    track_shear=track_shear))
        bullet = run_scenario(scenario, "bullet")
    assert analytic.status in ("completed", "stopped") and bullet.status == analytic.status
    return compare_metrics(analytic, bullet)


def headline(name: str) -> str:
    return "stop_distance" if name.startswith("brake") else "final_speed"


# Realistic sensors move each engine's result by at most 0.11 %: that half runs with the slow
# tests (CI runs both), to keep the default command's time.
@pytest.mark.parametrize("ideal", [True, pytest.param(False, marks=pytest.mark.slow)],
                         ids=["ideal", "realistic"])
@pytest.mark.parametrize("name", SHIPPED)
def test_engines_agree_on_uniform_pressure(name: str, ideal: bool) -> None:
    """With the paper's uniform pressure the multibody reproduces the two-state model.

    Measured: speeds and stopping distances within 0.55 %, slip within 0.0092 (mean after
    1 s). The engine issue asks for 3 % and 0.02; the bounds here are tighter, to see a
    regression long before it would break the issue's.
    """
    m = pair(name, ideal, "uniform")
    assert m["slip_mean_abs_diff_after_1s"] <= 0.012
    assert abs(m["metrics"][headline(name)]["relative_diff"]) <= 0.01


@pytest.mark.parametrize("ideal", [True, False], ids=["ideal", "realistic"])
@pytest.mark.parametrize("name", SHIPPED)
def test_load_transfer_explains_the_default_engines_difference(name: str, ideal: bool) -> None:
    """Each wheel's piece carrying its own load: the engines differ by 1.3-4.9 %, as the pitch
    load transfer predicts (rear-heavy when accelerating, front-heavy when braking).

    The quasi-static estimate holds the slip at the reference run's operating point and
    ignores the pitch dynamics; the largest residuals (0.9-1.0 percentage points, the braking
    runs, whose pitch rings as the brake torque ramps) set the 1.5-point bound.
    """
    m = pair(name, ideal, "wheel_loads")
    estimate = m["load_transfer_estimate"]
    measured = m["metrics"][estimate["metric"]]["relative_diff"]
    assert abs(estimate["expected_relative_diff"]) > 0.015  # the effect is there to measure
    assert measured == pytest.approx(estimate["expected_relative_diff"], abs=0.015)
    if shipped(name).controller.enabled:
        # The controller holds the same slip on both plants: the bound is 0.02;
        # measured 0.0013-0.0025 (README, "How the two engines compare").
        assert m["slip_mean_abs_diff_after_1s"] <= 0.005
    # Sensor placement: the radar's mount runs up to 0.06-0.1 m/s apart from the centre of mass
    # while the hull pitches, but after the first second it shifts the slip by 5e-5 to 5e-4.
    placement = m["sensor_placement"]
    assert placement["mount_speed_minus_va_max"] > 0.02
    assert placement["slip_at_mount_mean_abs_diff_after_1s"] < 0.002


#: Momentum the multibody carries outside its hull's centre-of-mass speed (N s): its running
#: gear's motion relative to the hull, measured at up to 128 N s (test_bullet_plant's
#: momentum balance, which allows twice it).
RUNNING_GEAR_MOMENTUM = 250.0


@pytest.mark.parametrize("ideal", [True, False], ids=["ideal", "realistic"])
@pytest.mark.parametrize("name", SHIPPED)
def test_difference_breakdown_closes_on_the_momentum_balance(name: str, ideal: bool) -> None:
    """The headline difference splits into load transfer, slip history and resistance with
    nothing left but the running gear's momentum: M dv = int (H - R) dt holds on both plants.

    Measured (realistic sensors): residuals of 0.002-0.005 % against bounds of 0.16-0.3 %;
    load transfer +4.9, -2.2, +4.5 and -1.4 %, everything else within 0.8 % (the engine issue's
    3 % bound holds on all but the load transfer).
    """
    analytic, bullet = analytic_run(name, ideal), bullet_run(name, ideal)
    breakdown = difference_breakdown(analytic, bullet)
    metric = breakdown["metric"]
    assert metric == headline(name)
    assert breakdown["measured"] == bullet.summary()[metric] - analytic.summary()[metric]
    assert breakdown["initial"] == 0.0  # both start at the scenario's speeds
    # The residual is the multibody's momentum outside its hull's speed (its running gear):
    # a speed of at most 250 N s / M, and over a braking run's time a distance of at most
    # that speed times the time.
    speed_bound = RUNNING_GEAR_MOMENTUM / analytic.scenario.vehicle.mass
    if metric == "final_speed":
        bound = speed_bound
    else:
        bound = speed_bound * breakdown["common_time"]
    assert abs(breakdown["residual"]) <= bound
    # The load transfer carries the difference; all the rest stays well within the issue's
    # 3 %: measured -0.65 to +0.35 % with realistic sensors, within 0.75 % with ideal ones.
    relative = breakdown["relative"]["terms"]
    assert abs(relative["load_transfer"]) > 0.01
    assert abs(breakdown["relative"]["measured"] - relative["load_transfer"]) <= 0.0125
    # ... with the quasi-static pitch model's sign. Below the peak the rear of the contact,
    # sheared furthest, does the most: loaded when driving (more traction), unloaded when
    # braking (less braking force, a longer stop); beyond the peak (the spinning drive, the
    # locked brake) the other way.
    expected = compare_metrics(analytic, bullet)["load_transfer_estimate"]
    assert relative["load_transfer"] * expected["expected_relative_diff"] > 0.0


def test_each_run_is_integrated_by_its_own_rule() -> None:
    """Rows holding the mean force of the period that led to them sum to the exact impulse of
    a piecewise-constant force; rows holding the force at the row, the trapezoid, exact for a
    linear one. Either rule on the other's rows would be off by half a period's impulse."""
    from types import SimpleNamespace

    from stctv_bullet.compare import _impulse

    t = np.arange(6) * 0.001
    period_means = SimpleNamespace(forces_are_period_means=True)
    at_rows = SimpleNamespace(forces_are_period_means=False)
    steps = np.array([0.0, 10.0, 10.0, 30.0, 30.0, 30.0])  # row k: the force over (t_k-1, t_k]
    exact = np.concatenate([[0.0], np.cumsum(steps[1:] * 0.001)])
    assert np.allclose(_impulse(period_means, t, steps), exact, rtol=1e-15, atol=0.0)
    assert not np.allclose(_impulse(at_rows, t, steps), exact)
    ramp = 5.0 + 2_000.0 * t  # force at the row's instant
    assert np.allclose(_impulse(at_rows, t, ramp), 5.0 * t + 1_000.0 * t**2, rtol=1e-12)
    assert not np.allclose(_impulse(period_means, t, ramp), 5.0 * t + 1_000.0 * t**2,
                           rtol=1e-6)


def test_breakdown_with_several_physics_steps_a_tick() -> None:
    """At 2 physics steps a control tick (dt = 0.5 ms, 1 kHz control) the multibody's rows
    carry the period's mean forces, and the breakdown closes as at one step a tick (measured
    residual -0.006 %; with each period's last step in place of the mean, -0.015 %)."""
    scenario = shipped("accel_frozen_snow", True)
    scenario = replace(scenario, run=replace(scenario.run, dt=0.0005, duration=3.0))
    assert scenario.run.steps_per_tick == 2
    analytic = run_scenario(scenario, "analytic")
    bullet = run_scenario(scenario, "bullet")
    assert bullet.forces_are_period_means and not analytic.forces_are_period_means
    breakdown = difference_breakdown(analytic, bullet)
    assert abs(breakdown["residual"]) <= RUNNING_GEAR_MOMENTUM / scenario.vehicle.mass


def test_no_breakdown_without_the_uniform_traction_column_or_a_finished_run() -> None:
    """Two analytic runs have no traction_uniform to split the traction by; a diverged or
    interrupted run has no headline metric to split."""
    analytic = analytic_run("accel_frozen_snow", True)
    assert difference_breakdown(analytic, analytic_run("accel_frozen_snow", False)) is None
    bullet = bullet_run("accel_frozen_snow", True)
    assert difference_breakdown(analytic, replace(bullet, status="interrupted")) is None


def test_closed_loop_is_stable_on_the_stiff_literature_snow() -> None:
    """snow_literature (peak at 1.8 % slip) with the terrain's own peak as target: the
    multibody's closed loop at the paper's lam = 8/s holds the slip like the paper's model.
    With a 0.05 m relaxation length it oscillated (8.7 m/s against 13.75 m/s); measured with
    0.2 m: 13.55 m/s (-1.5 %), slip within 0.001."""
    from stctv_bullet.params import TERRAIN_PRESETS

    scenario = shipped("accel_frozen_snow", True)
    scenario = replace(scenario, terrain=TERRAIN_PRESETS["snow_literature"],
                       terrain_preset="snow_literature",
                       controller=replace(scenario.controller, slip_target="peak"))
    bullet = run_scenario(scenario, "bullet")
    m = compare_metrics(run_scenario(scenario, "analytic"), bullet)
    # The bound is 0.02, which is larger than this target (0.0176): measured 0.00044.
    assert m["slip_mean_abs_diff_after_1s"] <= 0.002
    assert abs(m["metrics"]["final_speed"]["relative_diff"]) <= 0.025  # measured -1.50 %
    # Stable, not only on average: the slip holds its target with little spread, and the
    # torque does not swing down to nothing as in the oscillation (measured after 2 s: mean
    # 0.017540 against 0.017564, std 1.5e-4, torque at least 5 201 N m).
    cols = bullet.trajectory.as_dict()
    late = cols["t"] > 2.0
    assert float(np.mean(cols["slip"][late])) == pytest.approx(bullet.slip_target, abs=5e-4)
    assert float(np.std(cols["slip"][late])) < 1e-3
    assert float(np.min(cols["torque"][late])) > 4_000.0


def test_compare_command_writes_both_runs_and_the_comparison(tmp_path: Path, capsys) -> None:
    out = tmp_path / "cmp"
    assert main(["compare", "accel_frozen_snow", "--out", str(out),
                 "--set", "scenario.duration=1.5"]) == 0
    printed = capsys.readouterr().out
    for engine in ("bullet", "analytic"):
        for name in ("trajectory.csv", "summary.json", "scenario.toml", "plot.png"):
            assert (out / engine / name).stat().st_size > 0
        # Every column has a plain unit and says what it is, the engine's own ones too.
        columns = json.loads((out / engine / "summary.json").read_text())["columns"]
        for name, column in columns.items():
            assert column["unit"] in {"s", "m", "m/s", "m/s^2", "rad", "rad/s", "N", "N m", "-"}, name
            assert column["description"] != "engine quantity", name
    doc = json.loads((out / "comparison.json").read_text())
    m = doc["comparisons"]["bullet_vs_analytic"]
    for key in ("va_rms_diff", "va_max_diff", "vt_rms_diff", "slip_rms_diff",
                "slip_mean_abs_diff_after_1s", "load_transfer_estimate"):
        assert key in m
    assert set(m["metrics"]["final_speed"]) == {"bullet", "analytic", "difference",
                                                "relative_diff"}
    # The terminal shows the same numbers side by side, with the load-transfer estimate.
    speed = m["metrics"]["final_speed"]
    row = next(line for line in printed.splitlines() if "final speed (m/s)" in line).split()
    assert [float(row[3]), float(row[4])] == pytest.approx([speed["analytic"], speed["bullet"]],
                                                           rel=1e-3)
    assert f"{100 * speed['relative_diff']:+.2f} %" in " ".join(row)
    assert "quasi-static load-transfer estimate" in " ".join(row)
    # A settling time's difference is in seconds, a slip's in slip: not in per cent of them.
    settling = m["metrics"]["settling_time"]
    assert settling["difference"] == settling["bullet"] - settling["analytic"]
    row = next(line for line in printed.splitlines() if "settling time (s)" in line)
    assert row.rstrip().endswith(f"{settling['difference']:+.3g} s") and "%" not in row
    for key, label in (("max_slip", "max slip (-)"), ("end_slip", "slip at the end (-)"),
                       ("controlled_max_slip", "max slip, TC (-)"),
                       ("final_slip", "final slip, TC (-)")):
        row = next(line for line in printed.splitlines() if label in line)
        assert row.split()[-1] == f"{m['metrics'][key]['difference']:+.4f}"
    # ... and the difference split by the force it comes from, as in comparison.json.
    parts = m["difference_breakdown"]["relative"]
    line = next(line for line in printed.splitlines() if "by the force it comes from" in line)
    for name, value in parts["terms"].items():
        assert f"{name.replace('_', ' ')} {100 * value:+.2f} %" in line
    assert f"residual {100 * parts['residual']:+.2f} %" in line
    assert (out / "comparison.png").stat().st_size > 20_000
    header = (out / "bullet" / "trajectory.csv").read_text().splitlines()[0].split(",")
    for column in ("vt_left", "vt_right", "pitch", "load_front", "load_rear", "gear_error_max",
                   "traction_uniform"):
        assert column in header


def test_runs_on_different_control_ticks_are_not_joined() -> None:
    """Rows are joined by index, so two runs must share their ticks: a 500 Hz run against a
    1 kHz one is refused (joined, 5 s of one against 2.5 s of the other read as 4 m/s rms)."""
    fast = analytic_run("accel_frozen_snow", True)
    scenario = shipped("accel_frozen_snow", True)
    slow = run_scenario(replace(scenario, run=replace(scenario.run, dt=0.002, control_rate=500.0)),
                        "analytic")
    with pytest.raises(ValueError, match="control ticks"):
        compare_metrics(fast, slow)


def test_part_throttle_slip_is_compared_over_the_rows_the_law_is_on() -> None:
    """At 3 000 N m the demand passes on almost every row (the driver's rows, tc_active 0),
    but the law is on: both engines answer the same torque, and their slip is compared over
    those rows; a braking run's hand-back below 0.5 m/s stays out."""
    from stctv_bullet.controller import law_on_rows

    scenario = replace(shipped("accel_frozen_snow", True),
                       driver=replace(shipped("accel_frozen_snow", True).driver, torque=3000.0),
                       run=replace(shipped("accel_frozen_snow", True).run, duration=2.0))
    reference = run_scenario(scenario, "analytic")
    other = replace(run_scenario(replace(scenario, sensors=replace(scenario.sensors,
                                                                    ideal=False)), "analytic"),
                    engine="bullet")
    assert reference.controlled.mean() < 0.01
    comparison = compare_metrics(reference, other)
    late = reference.trajectory.column("t") >= 1.0
    expected = np.mean(np.abs(other.trajectory.column("slip") - reference.trajectory.column(
        "slip"))[late])
    assert comparison["slip_mean_abs_diff_after_1s"] == pytest.approx(expected, rel=1e-12)
    # each metric side by side: the difference is other minus reference, relative to |reference|
    ours, theirs = reference.summary(), other.summary()
    compared = 0
    for key, entry in comparison["metrics"].items():
        a, b = ours[key], theirs[key]
        assert (entry["analytic"], entry["bullet"]) == (a, b)
        if isinstance(a, float) and isinstance(b, float):
            assert entry["difference"] == b - a
            assert entry["relative_diff"] == ((b - a) / abs(a) if a != 0.0 else None)
            compared += entry["relative_diff"] is not None
    assert compared >= 4  # final speed, distance, slips: the part throttle has few controlled rows
    brake = analytic_run("brake_frozen_snow", True)
    on = law_on_rows(brake.scenario, brake.trajectory.column("va_meas"))
    assert np.array_equal(on, brake.controlled)  # the shipped stop: the law sets every row on
    assert not on[-1] and on[0]


def test_the_printed_comparison_names_the_slope() -> None:
    """On a slope the heading says so, as run's summary and the figures' titles do."""
    from stctv_bullet.compare import comparison_document, comparison_lines

    base = shipped("accel_frozen_snow", True)
    for grade, words in ((5.71, "accel_frozen_snow on frozen_snow, 5.71 deg uphill: analytic"),
                         (-3.0, "accel_frozen_snow on frozen_snow, 3 deg downhill: analytic"),
                         (0.0, "accel_frozen_snow on frozen_snow: analytic")):
        scenario = replace(base, terrain=replace(base.terrain, grade_deg=grade),
                           run=replace(base.run, duration=0.1))
        reference = run_scenario(scenario, "analytic")
        other = replace(reference, engine="bullet")
        lines = comparison_lines(comparison_document({"analytic": reference, "bullet": other}))
        assert lines[0].startswith(words)


def test_a_stopped_runs_final_speed_has_no_relative_difference() -> None:
    """Below the stop speed a braking run's last speed is only where the row fell: its stopping
    distance and time carry the comparison."""
    metrics = pair("brake_frozen_snow", True, "wheel_loads")["metrics"]
    assert metrics["final_speed"]["relative_diff"] is None
    assert metrics["stop_distance"]["relative_diff"] is not None


@pytest.mark.parametrize("terrain", ["frozen_snow", "snow_literature"])
def test_the_model_estimate_ignores_the_multibodys_shear_lag(terrain: str) -> None:
    """H(i_meas) assumes the traction follows the slip at once, as on the paper's model. On the
    multibody the track's shear builds up over its relaxation length, so during the start the
    shear slip trails the kinematic slip the sensors give, and the model estimate misses the
    traction by 8-13 times what the acceleration estimate does: the start falls behind (README,
    "The estimator near rest"). With ideal sensors, over the first 1.5 s."""
    model = estimator_start("model", "bullet", terrain)
    accel = estimator_start("acceleration", "bullet", terrain)
    paper = estimator_start("model", "analytic", terrain)
    assert estimate_error_rms(paper) < 1.0  # H(i) is the paper's plant's own law: exact
    assert estimate_error_rms(model) > 5.0 * estimate_error_rms(accel)
    assert shear_lag_rms(model) > 0.1  # the lag the estimate ignores
    speed = {name: run.summary()["final_speed"] for name, run in
             (("model", model), ("accel", accel), ("paper", paper))}
    assert speed["accel"] == pytest.approx(speed["paper"], rel=0.05)
    assert speed["model"] < 0.8 * speed["paper"]


@pytest.mark.parametrize("name", [
    name if name == "accel_frozen_snow" else pytest.param(name, marks=pytest.mark.slow)
    for name in SHIPPED])
def test_the_shear_history_changes_the_start_not_the_load_transfer(name: str) -> None:
    """With the shear's history carried through the contact (track_shear = "history") the
    load transfer's share of the engines' difference is what it is with the slip state (within
    0.5 point: measured 0.04-0.37), and the controller holds the same slip on both plants. What
    changes is the slips' history: from rest the shear builds up over the belt's passage
    through the whole contact, not over a 0.2 m relaxation length, which costs the paper's
    start 3.6 % of its final speed against 0.5 % (README, "The shear's history")."""
    history = pair(name, False, "wheel_loads", "history")
    relaxed = pair(name, False, "wheel_loads")
    terms = {run: m["difference_breakdown"]["relative"]["terms"]
             for run, m in (("history", history), ("relaxation", relaxed))}
    print({run: {k: f"{100 * v:+.2f} %" for k, v in t.items()} for run, t in terms.items()})
    assert terms["history"]["load_transfer"] == pytest.approx(
        terms["relaxation"]["load_transfer"], abs=0.005)
    if shipped(name).controller.enabled:
        assert history["slip_mean_abs_diff_after_1s"] <= 0.005  # the bound: 0.02
    if name == "accel_frozen_snow":
        assert terms["history"]["slip_history"] < -0.03
        assert terms["relaxation"]["slip_history"] > -0.01
        measured = history["metrics"]["final_speed"]["relative_diff"]
        assert 0.0 < measured < 0.02  # +1.16 %, within the engine issue's 3 %
        # The paper's torque spins the tracks up while the shear builds (max slip 1.00 against
        # 0.35), and the controller settles later (0.83 s against 0.33 s).
        slip, settling = history["metrics"]["max_slip"], history["metrics"]["settling_time"]
        assert slip["bullet"] > 0.99 and slip["analytic"] < 0.5
        assert settling["bullet"] > 2.0 * settling["analytic"]


@pytest.mark.bullet
def test_the_multibody_start_jumps_past_the_peak_and_is_pulled_back() -> None:
    """The paper's figure: the slip jumps far past the traction peak at the start, then the
    controller pulls it back to its target. On the multibody the shear builds up over the
    relaxation length, so the tracks spin up first (measured with realistic sensors: 0.96
    within 7 ms, back at 0.2 after 0.32 s, settled at 0.83 s); on the paper's model the
    controller holds it from the first millisecond (0.35)."""
    from stctv_bullet.terrain import peak_slip

    result = bullet_run("accel_frozen_snow", False)
    cols = result.trajectory.as_dict()
    slip, t = cols["slip"], cols["t"]
    peak = int(np.argmax(slip))
    v = result.scenario.vehicle
    assert slip[peak] > 2.5 * peak_slip(v, result.scenario.terrain)  # far into the unstable side
    assert t[peak] < 0.02
    back = t[(t > t[peak]) & (slip <= result.slip_target)][0]
    assert back < 0.5
    settling = result.summary()["settling_time"]
    assert settling is not None and back < settling < 1.2
    assert analytic_run("accel_frozen_snow", False).trajectory.column("slip").max() < 0.5
