"""Sensor models and estimators: quantisation, dead bands, seeded noise, filters."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import estimator_run
from stctv_bullet.estimators import (
    ESTIMATE_FUNCTIONS,
    GroundSpeedFilter,
    StateEstimator,
    estimator_lanes,
)
from stctv_bullet.params import ESTIMATORS, SensorParams, TerrainParams, VehicleParams
from stctv_bullet.plants.base import PlantState
from stctv_bullet.sensors import Encoder, SensorSuite

PERIOD = 0.001


def state(t: float, va: float = 5.0, theta: float = 0.0, vt: float = 5.0,
          accel: float = 1.0) -> PlantState:
    return PlantState(t=t, va=va, vt_left=vt, vt_right=vt, theta_left=theta, theta_right=theta,
                      accel=accel, traction=0.0, resistance=0.0, distance=0.0)


def encoder_speeds(omega: float, seconds: float = 0.5, **kw) -> np.ndarray:
    params = SensorParams(**kw)
    enc = Encoder(params.encoder_counts, params.encoder_min_window, params.encoder_max_window,
                  params.encoder_min_counts, PERIOD)
    ticks = np.arange(int(seconds / PERIOD) + 1)
    return np.array([enc.read(k * PERIOD, omega * k * PERIOD + 0.1234) for k in ticks])


def test_encoder_angle_is_quantised() -> None:
    enc = Encoder(2048, 0.01, 0.1, 4, PERIOD)
    step = 2 * math.pi / 2048
    assert enc.count(0.0) == 0
    assert enc.count(step * 0.999) == 0
    assert enc.count(step * 1.001) == 1
    assert enc.count(-step * 0.5) == -1


@pytest.mark.parametrize("omega", [0.2, 2.0, 40.0, 60.0])
def test_encoder_speed_is_accurate_from_crawl_to_full_speed(omega: float) -> None:
    speeds = encoder_speeds(omega)
    settled = speeds[200:]  # after the longest window has filled
    # error bound: one count over the window in use (>= 10 ms, and spanning 4 counts)
    counts_per_rad = 2048 / (2 * math.pi)
    window = min(max(0.01, 4 / (omega * counts_per_rad)), 0.1)
    bound = 1.0 / (counts_per_rad * window) + 1e-9
    assert np.max(np.abs(settled - omega)) <= bound
    assert abs(np.mean(settled) - omega) < 0.2 * bound + 0.01 * omega


def test_encoder_reads_zero_when_still_and_never_bursts_at_crawl() -> None:
    assert np.all(encoder_speeds(0.0) == 0.0)
    crawl = encoder_speeds(0.2)[150:]
    # a naive count difference per 1 ms tick would read 0 or 65 rad/s; the window does not
    assert np.max(crawl) < 0.3


def test_radar_has_a_dead_band_and_seeded_noise() -> None:
    params = SensorParams(radar_noise=0.05, radar_min_speed=0.3, seed=7)
    suite = SensorSuite(params, VehicleParams(), PERIOD)
    assert math.isnan(suite.read(state(0.0, va=0.2)).ground_speed)
    readings = np.array([suite.read(state(k * PERIOD, va=5.0)).ground_speed
                         for k in range(1, 4001)])
    assert np.mean(readings) == pytest.approx(5.0, abs=4 * 0.05 / np.sqrt(4000))
    assert np.std(readings) == pytest.approx(0.05, rel=0.05)
    again = SensorSuite(params, VehicleParams(), PERIOD)
    again.read(state(0.0, va=0.2))
    assert again.read(state(PERIOD)).ground_speed == pytest.approx(readings[0], abs=0)


def test_accelerometer_noise_and_bias() -> None:
    params = SensorParams(accel_noise=0.1, accel_bias=0.05, seed=3)
    suite = SensorSuite(params, VehicleParams(), PERIOD)
    readings = np.array([suite.read(state(k * PERIOD, accel=2.0)).accel for k in range(4000)])
    assert np.mean(readings) == pytest.approx(2.05, abs=4 * 0.1 / np.sqrt(4000))
    assert np.std(readings) == pytest.approx(0.1, rel=0.05)


def test_ideal_sensors_pass_the_truth_through() -> None:
    v = VehicleParams()
    suite = SensorSuite(SensorParams(ideal=True), v, PERIOD)
    m = suite.read(state(0.3, va=0.01, vt=3.0, accel=1.5, theta=1.0))
    assert (m.ground_speed, m.omega_left, m.accel) == (0.01, 3.0 / v.r, 1.5)


def test_ground_speed_filter_tracks_the_radar_and_bridges_its_dead_band() -> None:
    f = GroundSpeedFilter(time_constant=0.05, period=PERIOD, initial_speed=0.0)
    accel = 2.0
    estimates = []
    for k in range(1, 2001):
        v = accel * k * PERIOD
        radar = v if v >= 0.3 else math.nan
        estimates.append(f.update(radar, accel))
    t = np.arange(1, 2001) * PERIOD
    truth = accel * t
    # inside the dead band the integrated accelerometer alone is exact here (no bias)
    assert np.max(np.abs(np.array(estimates) - truth)[truth < 0.3]) < accel * PERIOD + 1e-12
    assert np.max(np.abs(np.array(estimates) - truth)) < accel * PERIOD + 1e-9


def test_model_estimator_uses_the_terrain_law() -> None:
    from stctv_bullet.sensors import Measurements
    from stctv_bullet.terrain import motion_resistance, tractive_force

    v, snow = VehicleParams(), TerrainParams()
    est = StateEstimator("model", SensorParams(ideal=True), v, snow, PERIOD, 0.0)
    m = Measurements(t=0.0, omega_left=12.5 / v.r, omega_right=12.5 / v.r, ground_speed=10.0,
                     accel=99.0)
    e = est.update(m)
    assert e.slip == pytest.approx(0.2)
    assert e.traction == pytest.approx(tractive_force(0.2, v.weight, v, snow))
    assert e.accel == pytest.approx((e.traction - motion_resistance(10.0, v, snow)) / v.mass)
    with pytest.raises(ValueError):
        StateEstimator("kalman", SensorParams(), v, snow, PERIOD, 0.0)
    acc = StateEstimator("acceleration", SensorParams(ideal=True), v, snow, PERIOD, 10.0).update(m)
    assert acc.traction == pytest.approx(v.mass * 99.0 + motion_resistance(10.0, v, snow))
    assert e.va == 10.0  # ideal sensors: the radar passes through the filter


def test_every_estimator_a_scenario_may_name_has_its_function() -> None:
    """A name added to the scenario's list without its function (or the other way round)
    would otherwise run as some other estimator, or be refused by the scenario check."""
    assert tuple(ESTIMATE_FUNCTIONS) == ESTIMATORS
    with pytest.raises(ValueError, match="estimator must be one of"):
        estimator_lanes(["acceleration", "blend"])


def test_ground_speed_filter_learns_the_accelerometer_offset() -> None:
    """A constant offset (bias, or g sin(pitch) on a pitched hull) is learnt from the radar."""
    offset = 0.3
    f = GroundSpeedFilter(time_constant=0.1, period=PERIOD, initial_speed=5.0)
    for k in range(1, 3001):
        v = 5.0 + 1.5 * k * PERIOD
        f.update(v, 1.5 + offset)
    assert f.offset == pytest.approx(offset, rel=1e-3)
    assert f.speed == pytest.approx(5.0 + 1.5 * 3.0, abs=1e-6)


@pytest.mark.parametrize("periods_per_tau", [0.01, 0.5, 1.5, 3.0, 20.0])
def test_ground_speed_filter_is_critically_damped_at_any_control_period(
        periods_per_tau: float) -> None:
    """Both poles of the filter's error at exp(-T/tau), whatever T/tau: the error of a start
    off the truth dies as (a + b k) p^k, never growing, and the one-tick error map measured on
    the filter has trace 2p and determinant p^2 (the first-order gains 2T/tau and (T/tau)^2
    put a pole at 1 - (T/tau)^2, unstable beyond T/tau = sqrt(2), and off p at any T/tau)."""
    tau = 0.1
    period = periods_per_tau * tau
    f = GroundSpeedFilter(time_constant=tau, period=period, initial_speed=0.0)
    offset = 0.3
    errors = []
    for k in range(1, 4001):
        f.update(5.0, offset)  # at a steady 5 m/s the accelerometer reads its offset alone
        errors.append(abs(f.speed - 5.0) + abs(f.offset - offset) * period)
    pole = math.exp(-periods_per_tau)
    # From the first tick's error e_1 on (the first tick has nothing to integrate), a double
    # pole gives e_k = (a + b k) p^k with |a|, |b p| of e_1's size: bounded by e_1 (1 + k)
    # p^(k - 1), up to a constant.
    after = np.arange(1, 4000)
    errors = np.array(errors)
    assert np.all(errors[1:] <= 4 * errors[0] * (1 + after) * pole ** (after - 1) + 1e-9)
    assert f.speed == pytest.approx(5.0, abs=1e-9)
    assert f.offset == pytest.approx(offset, abs=1e-6)
    # The error's one-tick map, measured on the filter itself (it is linear in the error):
    # a double eigenvalue at p exactly, not merely a decay.
    columns = []
    for d_speed, d_offset in ((1e-3, 0.0), (0.0, 1e-3)):
        probe = copy.copy(f)
        probe.speed, probe.offset = 5.0 + d_speed, offset + d_offset
        probe.update(5.0, offset)
        columns.append([(probe.speed - f.speed) / 1e-3, (probe.offset - f.offset) / 1e-3])
    transition = np.array(columns).T
    np.testing.assert_allclose(np.trace(transition), 2.0 * pole, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(transition), pole**2, rtol=1e-6, atol=1e-9)


def test_radar_reads_the_speed_at_its_mount_when_the_plant_gives_one() -> None:
    suite = SensorSuite(SensorParams(ideal=True), VehicleParams(), PERIOD)
    rigid = state(0.0, va=5.0)
    assert suite.read(rigid).ground_speed == 5.0
    pitching = replace(rigid, va_at_sensor=5.25)
    assert suite.read(pitching).ground_speed == 5.25
    assert pitching.sensor_speed == 5.25 and rigid.sensor_speed == 5.0


def test_a_run_that_starts_moving_reads_its_speed_from_the_first_tick() -> None:
    """Braking from 15 m/s with realistic sensors: the encoders have been counting before
    t = 0, so the first row reads the track's speed, not 0 (which made the first measured
    slip -1 and S = -12 m/s)."""
    from conftest import analytic_run

    cols = analytic_run("brake_frozen_snow", False).trajectory.as_dict()
    assert cols["vt_meas"][0] == pytest.approx(cols["vt"][0], rel=1e-12)
    assert abs(cols["slip_meas"][0]) < 0.01


def test_the_encoder_window_near_rest_is_the_longest_whatever_the_counts_asked() -> None:
    """Found by the mutation test: with many counts asked of a window (58 595 687), the window
    for a speed near rest overflowed to infinity before it was clipped, and rounding it
    raised. It is the longest window, as for any speed too slow to give the counts."""
    from stctv_bullet.scenario import ENCODER_COUNTS_MAX

    for min_counts in (4, 58_595_687, ENCODER_COUNTS_MAX):
        encoder = Encoder(2048, 0.01, 0.1, min_counts, 0.001)
        encoder.read(0.0, 0.0)  # the first read fixes the namespace and the window bounds
        for speed in (0.0, 1e-300, 1e-3):
            assert encoder.window_ticks(speed, 10_000) == 100  # 0.1 s of 1 ms periods


def test_the_model_estimator_amplifies_speed_noise_near_rest_and_stalls_a_start() -> None:
    """H(i_meas) turns the measured slip's noise into traction noise ~ (dH/di) sigma_v / D,
    large at low speed; H = M a_meas + R(va) has the accelerometer's M sigma_a whatever the
    speed. With realistic sensors the noise of the model estimate, fed forward into the
    torque, holds the drive back: the vehicle creeps or stalls (README, "The estimator near
    rest"). With ideal sensors both estimators start alike."""
    sensors = SensorParams()
    mass = VehicleParams().mass
    creeping = estimator_run("model", False, 0.5).trajectory.as_dict()
    accelerating = estimator_run("acceleration", False, 0.5).trajectory.as_dict()
    late = creeping["t"] > 2.0
    model_noise = np.std((creeping["traction_est"] - creeping["traction"])[late])
    accel_noise = np.std((accelerating["traction_est"] - accelerating["traction"])[late])
    # a standard deviation over 3 000 draws is within ~1.3 % of sigma (1 / sqrt(2 n)); the
    # offset estimate and R(va) add less (measured 575 N against 567 N)
    assert accel_noise == pytest.approx(mass * sensors.accel_noise, rel=0.04)
    assert model_noise > 10.0 * accel_noise
    assert np.max(creeping["va"]) < 1.0
    assert accelerating["va"][-1] > 13.0
    from_rest = estimator_run("model", False).trajectory.as_dict()
    assert np.max(from_rest["va"]) < 0.2 and from_rest["va"][-1] < 0.01
    # the start: one encoder count is 0.75 mm of track, none has come in for the first ticks,
    # so the measured slip is negative and the estimate brakes while the truth drives
    first = from_rest["t"] <= 0.01
    assert np.all(from_rest["vt_meas"][first] == 0.0)
    assert np.all(from_rest["traction_est"][first][1:] < 0.0)
    assert np.all(from_rest["traction"][first][1:] > 0.0)
    for estimator in ("model", "acceleration"):
        assert estimator_run(estimator, True).summary()["final_speed"] > 13.0


@pytest.mark.parametrize("ideal", [True, False])
def test_each_encoder_reads_its_own_sprocket(ideal: bool) -> None:
    """The left encoder reads the left sprocket, the right one the right: sprockets turning
    at 10 and 20 rad/s read 10 and 20 (the realistic encoders within their quantisation,
    a count in the 10 ms window: measured 9.817 and 19.942), never the other way round."""
    v = VehicleParams()
    suite = SensorSuite(SensorParams(ideal=ideal), v, PERIOD)
    for k in range(301):
        t = k * PERIOD
        m = suite.read(PlantState(t=t, va=5.0, vt_left=10.0 * v.r, vt_right=20.0 * v.r,
                                  theta_left=10.0 * t, theta_right=20.0 * t, accel=0.0,
                                  traction=0.0, resistance=0.0, distance=0.0))
    count = 2.0 * math.pi / SensorParams().encoder_counts / 0.01  # a count over 10 ms, rad/s
    assert m.omega_left == pytest.approx(10.0, abs=count)
    assert m.omega_right == pytest.approx(20.0, abs=count)


@pytest.mark.parametrize(("omega", "ticks"), [(60.0, 10), (1.0, 13), (0.5, 25), (0.01, 100)])
def test_the_encoder_window_is_the_shortest_that_spans_its_counts(omega: float,
                                                                 ticks: int) -> None:
    """n = ceil(min_counts / (|omega| counts_per_rad) / period), clipped to 10-100 periods:
    4 counts of 2048 a turn take 12.3 ms at 1 rad/s, 24.5 ms at 0.5 (derived by hand)."""
    encoder = Encoder(2048, 0.01, 0.1, 4, 0.001)
    encoder.read(0.0, 0.0)
    assert encoder.window_ticks(omega, 10_000) == ticks
    assert encoder.window_ticks(omega, 7) == min(ticks, 7)  # no more periods than have passed


def test_on_a_speed_ramp_the_encoder_lags_by_half_its_window() -> None:
    """Counts over a window of n periods give the mean speed over it: on a ramp of alpha, the
    speed of half a window before, omega - alpha n T / 2 (10 ms at speed: 0.1 rad/s behind at
    20 rad/s^2). So fine a resolution (2^40 a turn) that the count's quantisation (6e-10
    rad/s) is far below a period's lag (0.01 rad/s)."""
    alpha, period = 20.0, 0.001
    encoder = Encoder(2**40, 0.01, 0.1, 4, period, initial_speed=0.0)
    for k in range(1001):
        t = k * period
        speed = encoder.read(t, 0.5 * alpha * t * t)
    assert speed == pytest.approx(alpha * (1.0 - 0.5 * 10 * period), abs=1e-6)
