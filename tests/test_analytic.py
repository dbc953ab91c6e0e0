"""The closed loop on the paper's model: reference results, balances, the paper's phenomena."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import analytic_run, shipped
from stctv_bullet.loop import run_closed_loop
from stctv_bullet.params import TERRAIN_PRESETS, InitialState, VehicleParams
from stctv_bullet.plants.analytic import AnalyticPlant
from stctv_bullet.terrain import motion_resistance, peak_slip, sprocket_friction, tractive_force

#: Peak slip of frozen_snow (0.20 by its calibration, PHYSICS section 5; test_terrain checks it).
PEAK = peak_slip(VehicleParams(), TERRAIN_PRESETS["frozen_snow"])


# PHYSICS section 7 (ideal sensors, RK4 at 1 kHz): final speed or stopping distance and time.
@pytest.mark.parametrize(
    "name, key, expected",
    [
        ("accel_frozen_snow", "final_speed", 13.8),
        ("accel_frozen_snow_no_tc", "final_speed", 12.3),
        ("brake_frozen_snow", "stop_distance", 33.0),
        ("brake_frozen_snow", "stop_time", 4.4),
        ("brake_frozen_snow_no_tc", "stop_distance", 37.0),
        ("brake_frozen_snow_no_tc", "stop_time", 5.0),
    ],
)
def test_reference_results(name: str, key: str, expected: float) -> None:
    # The reference numbers are given to one decimal: the run rounds to them (within half a
    # unit of that decimal), and is within the 1 % (the tighter of the two).
    assert analytic_run(name, True).summary()[key] == pytest.approx(
        expected, abs=min(0.05, 0.01 * expected))


@pytest.mark.parametrize("name", ["accel_frozen_snow", "brake_frozen_snow"])
def test_slip_settles_on_target(name: str) -> None:
    result = analytic_run(name, True)
    cols = result.trajectory.as_dict()
    controlled = np.array(result.controlled)
    summary = result.summary()
    assert summary["settling_time"] is not None and summary["settling_time"] < 1.0
    late = controlled & (cols["t"] > summary["settling_time"] + 0.5)
    assert np.max(np.abs(cols["slip"][late] - result.slip_target)) < 0.005


def test_steady_state_at_the_peak() -> None:
    """PHYSICS section 7: on the peak, T ~ 5 550 N m per sprocket and va' ~ 2.8 m/s^2; "~"
    taken as 25 N m and half a unit of the 2.8 (measured over 1-2 s, at 3-5 m/s: 5 536 N m,
    14 below, and 2.807 m/s^2)."""
    cols = analytic_run("accel_frozen_snow", True).trajectory.as_dict()
    window = (cols["t"] >= 1.0) & (cols["t"] <= 2.0)
    assert np.mean(cols["torque"][window]) == pytest.approx(5_550.0, abs=25.0)
    assert np.mean(cols["accel"][window]) == pytest.approx(2.8, abs=0.05)
    # Exactly, from eq. 2-3 on the surface i = i_d (so vt' = va' / (1 - i_d)):
    # va' = (H(i_d) - R(va)) / M and T = (Jw / r) vt' + Tw(vt) + r H(i_d) / 2 (measured:
    # 0.014 N m and 5e-9 m/s^2 from the simulated means).
    scenario = shipped("accel_frozen_snow", True)
    v, snow = scenario.vehicle, scenario.terrain
    i_d = scenario.controller.slip_target
    traction = tractive_force(i_d, v.weight, v, snow)
    accel = (traction - motion_resistance(cols["va"][window], v, snow)) / v.mass
    torque = (v.jw / v.r) * accel / (1.0 - i_d) + sprocket_friction(cols["vt"][window], v) \
        + v.r * traction / 2.0
    assert np.mean(cols["accel"][window]) == pytest.approx(np.mean(accel), rel=1e-6)
    assert np.mean(cols["torque"][window]) == pytest.approx(np.mean(torque), rel=1e-5)


def test_uncontrolled_drive_spins_into_the_unstable_region() -> None:
    cols = analytic_run("accel_frozen_snow_no_tc", True).trajectory.as_dict()
    after = cols["t"] >= 1.0
    assert np.all(cols["slip"][after] > PEAK + 0.1)  # past the peak and staying there
    assert cols["slip"][-1] == pytest.approx(0.57, abs=0.01)  # PHYSICS section 7: ~0.57
    # Beyond the peak the traction falls as the slip grows, the unstable branch: on every
    # step after 1 s the two move in opposite directions, and the traction the run passed
    # through at its most is the peak's.
    slip_steps, traction_steps = np.diff(cols["slip"][after]), np.diff(cols["traction"][after])
    moving = np.abs(slip_steps) > 1e-12
    assert moving.sum() > 3_000
    assert np.all(np.sign(slip_steps[moving]) == -np.sign(traction_steps[moving]))
    scenario = shipped("accel_frozen_snow_no_tc", True)
    v, snow = scenario.vehicle, scenario.terrain
    assert np.max(cols["traction"]) == pytest.approx(tractive_force(PEAK, v.weight, v, snow),
                                                     rel=1e-4)
    assert cols["traction"][-1] < 0.92 * np.max(cols["traction"])  # measured 0.897


def test_uncontrolled_brake_locks_the_track() -> None:
    cols = analytic_run("brake_frozen_snow_no_tc", True).trajectory.as_dict()
    locked = cols["t"] > 1.0  # the brake torque ramps up for 0.1 s; the track stops at 0.81 s
    assert np.all(cols["vt"][locked] == 0.0)
    assert np.all(cols["slip"][locked & (cols["va"] > 0.1)] == -1.0)


def test_traction_control_wins_by_the_reference_margins() -> None:
    accel = analytic_run("accel_frozen_snow", True).summary()["final_speed"]
    accel_no = analytic_run("accel_frozen_snow_no_tc", True).summary()["final_speed"]
    brake = analytic_run("brake_frozen_snow", True).summary()["stop_distance"]
    brake_no = analytic_run("brake_frozen_snow_no_tc", True).summary()["stop_distance"]
    # PHYSICS section 7: 13.8 vs 12.3 m/s, 33.0 vs 37.0 m
    assert accel - accel_no == pytest.approx(1.5, abs=0.15)
    assert brake_no - brake == pytest.approx(4.0, abs=0.4)


# Measured 0.0036 (drive) and 0.019 (brake: the radar's dead band and the filter's lag weigh
# more at low speed, where a braking run ends).
@pytest.mark.parametrize("name, bound", [("accel_frozen_snow", 0.008),
                                         ("brake_frozen_snow", 0.03)])
def test_realistic_sensors_still_settle(name: str, bound: float) -> None:
    result = analytic_run(name, False)
    cols = result.trajectory.as_dict()
    window = np.array(result.controlled) & (cols["t"] >= 1.5)
    assert window.sum() > 1000
    assert np.max(np.abs(cols["slip"][window] - result.slip_target)) <= bound


# Bounds of eq. 2 (of the largest traction) and eq. 3 (of the largest torque), each about 3x
# what was measured (eq. 2: 4.2e-4, 8.2e-6, 9.5e-4, 1.6e-4; eq. 3: 3.1e-4, 4.9e-7, 2.8e-5,
# 2.6e-5): the trapezoid on 1 ms rows is the error, largest where the controller moves the
# traction fast, smallest under a constant torque.
@pytest.mark.parametrize("name, eq2_bound, eq3_bound", [
    ("accel_frozen_snow", 1.2e-3, 1e-3),
    ("accel_frozen_snow_no_tc", 3e-5, 2e-6),
    ("brake_frozen_snow", 2e-3, 1e-4),
    ("brake_frozen_snow_no_tc", 5e-4, 1e-4),
])
def test_force_balance_of_eq2_and_eq3_from_the_columns(name: str, eq2_bound: float,
                                                        eq3_bound: float) -> None:
    scenario = shipped(name, True)
    v = scenario.vehicle
    cols = analytic_run(name, True).trajectory.as_dict()
    t, va, vt, h, r, torque = (cols[k] for k in ("t", "va", "vt", "traction", "resistance",
                                                 "torque"))
    dt = np.diff(t)
    # The traction rises from 0 to 0.3 W within milliseconds of a start from rest: too fast for
    # a trapezoid on 1 ms samples, so the first 20 ms are left out of the check.
    after_start = t[:-1] > 0.02
    # eq. 2: M va' = H - R, trapezoid over each control period (second-order accurate)
    lhs = v.mass * np.diff(va) / dt
    rhs = 0.5 * ((h - r)[1:] + (h - r)[:-1])
    scale = np.max(np.abs(h))
    assert np.max(np.abs(lhs - rhs)[after_start]) < eq2_bound * scale
    # eq. 3 per side: (Jw / r) vt' = T - Tw - r H / 2, with T held over the period. A locked
    # track (the brake absorbs the torque) has no motion to balance; nor has a period in which
    # the track comes to rest (it moves at most ~0.03 m/s per period).
    moving = (vt[1:] > 0.05) & (vt[:-1] > 0.05) & after_start
    side = torque[:-1] - sprocket_friction(vt, v)[:-1] * 0.5 \
        - sprocket_friction(vt, v)[1:] * 0.5 - v.r * 0.25 * (h[1:] + h[:-1])
    lhs3 = v.jw / v.r * np.diff(vt) / dt
    assert np.max(np.abs((lhs3 - side)[moving])) < eq3_bound * np.max(np.abs(torque))


def energy_balance(cols: dict, vehicle) -> tuple[float, float]:
    """Work of the torques and (change of kinetic energy + losses) over a run (J).

    Losses: resistance R va, sprocket friction 2 Tw omega, slip H (vt - va); a locked track's
    brake does no work. Kinetic energy: M va^2 / 2 + 2 Jw omega^2 / 2. The torque is held over
    each control period, the speeds are integrated by the trapezoid rule.
    """
    v = vehicle
    t, va, vt, h, r, torque = (cols[k] for k in ("t", "va", "vt", "traction", "resistance",
                                                 "torque"))
    omega = vt / v.r
    trap = lambda y: float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))
    work = float(np.sum(2.0 * torque[:-1] * 0.5 * (omega[1:] + omega[:-1]) * np.diff(t)))
    kinetic = 0.5 * v.mass * va**2 + v.jw * omega**2
    losses = trap(r * va) + trap(2.0 * sprocket_friction(vt, v) * omega) + trap(h * (vt - va))
    return work, kinetic[-1] - kinetic[0] + losses


@pytest.mark.parametrize("name", ["accel_frozen_snow", "accel_frozen_snow_no_tc",
                                  "brake_frozen_snow", "brake_frozen_snow_no_tc"])
def test_energy_balance(name: str) -> None:
    """Work of the torques = change of kinetic energy + losses, within 1e-6.

    Measured 1e-8 to 3.6e-7: the trapezoid rule on 1 ms samples against RK4's own steps."""
    work, balance = energy_balance(analytic_run(name, True).trajectory.as_dict(),
                                   shipped(name).vehicle)
    assert work == pytest.approx(balance, rel=1e-6)
    assert abs(balance) > 1e4  # the terms are not trivially zero


def test_a_light_vehicle_under_strong_drag_is_integrated_stably() -> None:
    """A 10 kg vehicle with 100 m^2 of front at 100 m/s: the drag's rate 2 (0.5 rho Cd A)
    |va| / M is 1.2e4 1/s, twelve times what a 1 ms RK4 step holds (the run diverged at
    3 ms before the substeps took it in). With them the 1 ms run follows a 10 us one
    (measured: 0.3 % after 1 ms, 0.1 % after 10 ms, 1e-10 after 100 ms), and its first
    millisecond the closed form of drag alone, v0 / (1 + k v0 t / M) (0.15 %)."""
    from stctv_bullet.params import ControllerParams, DriverParams, RunParams
    from stctv_bullet.terrain import TerrainModel

    base = shipped("accel_frozen_snow", True)
    scenario = replace(
        base, vehicle=replace(base.vehicle, mass=10.0, cd=10.0, frontal_area=100.0),
        initial=InitialState(va=100.0, vt=100.0, torque=0.0), driver=DriverParams(0.0),
        controller=ControllerParams(enabled=False),
        run=RunParams(duration=0.1, dt=0.001, control_rate=1000.0))
    fine = replace(scenario, run=RunParams(duration=0.1, dt=1e-5, control_rate=1000.0))
    coarse_va, fine_va = (run_closed_loop(s, AnalyticPlant(s), "analytic").trajectory.column("va")
                          for s in (scenario, fine))
    assert np.all(np.isfinite(coarse_va)) and coarse_va[-1] < 0.02 * coarse_va[0]
    # bounds about 2x the measured 0.28 %, 0.12 %, 1.2e-10 and 0.14 %
    assert coarse_va[1] == pytest.approx(fine_va[1], rel=0.006)
    assert coarse_va[10] == pytest.approx(fine_va[10], rel=0.0025)
    assert coarse_va[-1] == pytest.approx(fine_va[-1], rel=3e-10)
    k = TerrainModel(scenario.vehicle, scenario.terrain).drag_coefficient
    drag_alone = 100.0 / (1.0 + k * 100.0 * 0.001 / scenario.vehicle.mass)
    assert coarse_va[1] == pytest.approx(drag_alone, rel=0.003)


def test_brake_never_spins_a_track_backwards() -> None:
    for name in ("brake_frozen_snow", "brake_frozen_snow_no_tc"):
        assert np.min(analytic_run(name, True).trajectory.column("vt")) >= 0.0
    # a full brake on a slow vehicle, held well after it stops
    scenario = shipped("brake_frozen_snow_no_tc", True)
    scenario = replace(scenario, initial=InitialState(va=0.3, vt=0.3, torque=-10_000.0))
    plant = AnalyticPlant(scenario)
    plant.reset()
    for _ in range(2000):
        state = plant.advance(-10_000.0, -10_000.0, 1)
        assert state.vt_left >= 0.0


def test_same_scenario_same_trajectory() -> None:
    scenario = shipped("accel_frozen_snow", False)
    a = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")
    b = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")
    assert a.trajectory.csv_text() == b.trajectory.csv_text()
    other_seed = replace(scenario, sensors=replace(scenario.sensors, seed=2))
    c = run_closed_loop(other_seed, AnalyticPlant(other_seed), "analytic")
    assert c.trajectory.csv_text() != a.trajectory.csv_text()


def test_peak_target_uses_the_terrains_peak() -> None:
    scenario = shipped("accel_frozen_snow", True)
    scenario = replace(scenario, controller=replace(scenario.controller, slip_target="peak"))
    result = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")
    assert result.slip_target == pytest.approx(peak_slip(scenario.vehicle, scenario.terrain))
    assert result.trajectory.column("slip")[-1] == pytest.approx(result.slip_target, abs=0.005)


@pytest.mark.parametrize("driver, initial", [(10_000.0, 0.0), (3_000.0, 0.0), (3_000.0, 500.0)])
def test_start_from_rest_with_little_torque_is_not_held_by_the_integrator(
        driver: float, initial: float) -> None:
    """At rest the slip refers to the 0.1 m/s floor and the traction is stiff (3 100 1/s on
    frozen snow): a plain 1 ms RK4 step rings in a limit cycle that holds the vehicle at rest.
    The stable substeps reach what a 4x finer step gives."""
    from stctv_bullet.params import DriverParams
    from stctv_bullet.plants.analytic import PlantModel, stable_substeps

    scenario = replace(shipped("accel_frozen_snow", True), driver=DriverParams(driver),
                       initial=InitialState(torque=initial))
    model = PlantModel(scenario.vehicle, scenario.terrain)
    assert stable_substeps(0.0, 0.0, 0.001, model) == 2
    assert stable_substeps(5.0, 6.0, 0.001, model) == 1
    coarse = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")
    fine_scenario = replace(scenario, run=replace(scenario.run, dt=0.00025))
    fine = run_closed_loop(fine_scenario, AnalyticPlant(fine_scenario), "analytic")
    assert coarse.summary()["final_speed"] > 5.0
    # Measured 5.4e-5 to 6.8e-5 apart; a start held at rest for a while would be percents.
    assert coarse.summary()["final_speed"] == pytest.approx(fine.summary()["final_speed"],
                                                            rel=2e-4)


@pytest.mark.parametrize("duration", [0.0015, 0.0025, 0.043, 0.0035, 1.0])
def test_a_run_ends_within_its_duration(duration: float) -> None:
    """As many control periods as fit in the duration: never a row past it, and none missing
    to rounding (0.043 s is 43 periods of 1 ms, though 0.043 / 0.001 = 42.99999999999999)."""
    scenario = shipped("accel_frozen_snow", True)
    scenario = replace(scenario, run=replace(scenario.run, duration=duration))
    t = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic").trajectory.as_dict()["t"]
    period = scenario.run.control_period
    assert t[-1] <= duration + 1e-12
    assert t[-1] > duration - period + 1e-12


def test_the_sprocket_angle_is_the_integral_of_its_speed() -> None:
    """The encoders read the angle, so it must be the track speed's integral, theta = int vt / r
    dt (the trapezoid of the 1 ms rows against RK4's own steps: measured 4.2e-6 rad over a
    5 s spin-up with the tracks slipping at 0.57; a first-order angle is 0.2 rad off, 65
    counts of the encoder)."""
    scenario = shipped("accel_frozen_snow_no_tc", True)
    plant = AnalyticPlant(scenario)
    state = plant.reset()
    torque, steps = scenario.driver.torque, scenario.run.steps_per_tick
    t, theta, vt = [state.t], [state.theta_left], [state.vt_left]
    for _ in range(scenario.run.ticks):
        state = plant.advance(torque, torque, steps)
        t.append(state.t)
        theta.append(state.theta_left)
        vt.append(state.vt_left)
    t, theta, omega = np.array(t), np.array(theta), np.array(vt) / scenario.vehicle.r
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * np.diff(t))])
    assert theta[-1] > 100.0  # 291 rad, 46 revolutions: an angle to speak of
    assert np.max(np.abs(theta - theta[0] - integral)) < 1e-5  # 2.4x the measured
    assert state.theta_right == state.theta_left


def test_the_integration_is_fourth_order() -> None:
    """RK4: halving the step divides the error by 16. From va = 5, vt = 6 m/s with 10 kN m
    held for 1 s, against a 62.5 us step: 1 ms is 4.8e-12 m/s off and 0.5 ms 3.1e-13 (a
    ratio of 15.4); a second-order scheme with the same stages is 6.3e-9 and 1.6e-9 off (4).
    The balances of eq. 2-3 and of energy are trapezoids on the rows: they cannot see this."""
    base = shipped("accel_frozen_snow_no_tc", True)

    def speed_after_1s(dt: float) -> float:
        scenario = replace(base, run=replace(base.run, dt=dt, duration=1.0),
                           initial=InitialState(va=5.0, vt=6.0, torque=10_000.0))
        plant = AnalyticPlant(scenario)
        plant.reset()
        steps = scenario.run.steps_per_tick
        for _ in range(scenario.run.ticks):
            state = plant.advance(10_000.0, 10_000.0, steps)
        return state.va

    reference = speed_after_1s(6.25e-5)
    coarse, fine = (abs(speed_after_1s(dt) - reference) for dt in (1e-3, 5e-4))
    assert coarse < 1e-10
    assert coarse / fine > 10.0


def test_the_defaults_are_the_reference_model_s() -> None:
    """The parameters' defaults are PHYSICS's numbers (sections 4-6), written out here: the
    shipped scenarios set some of them again, so a default changed by accident would slip
    past every run of a shipped file (the default lam moved by 1 % did)."""
    from stctv_bullet.params import ControllerParams, TerrainParams

    v = VehicleParams()
    assert (v.mass, v.r, v.jw, v.track_length, v.track_width) == (11_340.0, 0.245, 77.0, 2.67,
                                                                   0.38)
    assert (v.tw0, v.cd, v.frontal_area) == (100.0, 0.9, 5.6)
    assert (v.road_wheels_per_side, v.road_wheel_radius, v.road_wheel_spacing,
            v.idler_radius, v.gauge) == (5, 0.305, 0.667, 0.255, 2.159)
    assert (v.arm_length, v.torsion_stiffness, v.torsion_damping, v.hull_mass) == (
        0.318, 2.5e4, 500.0, 7_819.0)
    t = TerrainParams()
    assert (t.c, t.phi_deg, t.kr, t.kw, t.n, t.kc, t.kphi, t.depth, t.grade_deg) == (
        1_030.0, 19.7, 0.66, 0.2507, 1.6, 4_370.0, 196_720.0, 0.15, 0.0)
    assert TERRAIN_PRESETS["frozen_snow"] == t
    c = ControllerParams()
    assert (c.lam, c.eta, c.slip_target, c.torque_max, c.torque_rate_max) == (
        8.0, 16_000.0, 0.2, 10_000.0, 100_000.0)
    initial = shipped("accel_frozen_snow").initial
    assert (initial.va, initial.vt, initial.torque) == (0.0, 0.0, 5_800.0)


def test_a_friction_above_the_drive_holds_the_track_at_its_creep_speed() -> None:
    """3e6 N m of sprocket friction against 5 800 N m: the track creeps at the speed where
    the fading friction Tw0 tanh(vt / 0.1) meets the drive, 0.1 atanh(T / Tw0) = 1.93e-4 m/s
    (less the traction's small share), and no faster. The friction's fade-in is 30 times
    stiffer than the traction's slope at rest; with substeps for the traction alone RK4 rang
    and spun the track up to 4.5 m/s in 5 s (25 m/s at 1e8 N m)."""
    from stctv_bullet.runner import run_scenario

    base = shipped("accel_frozen_snow_no_tc", ideal=True)
    tw0 = 3e6
    scenario = replace(base, vehicle=replace(base.vehicle, tw0=tw0),
                       run=replace(base.run, duration=0.3))
    columns = run_scenario(scenario, "analytic").trajectory.as_dict()
    creep = 0.1 * np.arctanh(base.initial.torque / tw0)
    assert np.all(columns["vt"] <= creep)
    assert columns["vt"][-1] == pytest.approx(creep, rel=1e-3)
    assert np.all(np.diff(columns["vt"]) >= 0.0)  # no ringing
    # the fade's stiffness counts where the fade is not yet flat: at speed a step is one RK4
    from stctv_bullet.plants.analytic import PlantModel, stable_substeps

    model = PlantModel(scenario.vehicle, scenario.terrain)
    assert stable_substeps(0.0, 0.0, 1e-3, model) == 50  # 9.5e4 1/s of it, over 2.0 a substep
    assert stable_substeps(10.0, 10.0, 1e-3, model) == 1
