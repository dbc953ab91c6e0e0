"""The STCTV law: reaching and boundary-layer dynamics of S, driver bounds, the actuator."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import analytic_run, shipped
from stctv_bullet.actuator import Actuator
from stctv_bullet.controller import StctvController, saturation, sliding_surface
from stctv_bullet.estimators import Estimate
from stctv_bullet.loop import run_closed_loop
from stctv_bullet.params import DriverParams, InitialState, RunParams
from stctv_bullet.plants.analytic import AnalyticPlant
from stctv_bullet.results import settling_band


def unlimited(name: str, va: float, vt: float, **controller):
    """A shipped scenario with ideal sensors and no actuator or driver limit in the way."""
    s = shipped(name, ideal=True)
    sign = -1.0 if s.braking else 1.0
    return replace(
        s,
        run=replace(s.run, duration=0.6),
        initial=InitialState(va=va, vt=vt, torque=0.0),
        driver=DriverParams(torque=sign * 1e9),
        controller=replace(s.controller, torque_max=1e12, torque_rate_max=1e15, **controller),
    )


@pytest.mark.parametrize("name, va, vt", [("accel_frozen_snow", 5.0, 5.0),
                                          ("brake_frozen_snow", 10.0, 10.0)])
def test_switching_law_gives_constant_reaching_rate(name: str, va: float, vt: float) -> None:
    """Plain ``eta sgn(S)``: dS/dt = -eta sgn(S) until the surface is reached (appendix eq. 8)."""
    eta = 4.0
    scenario = unlimited(name, va, vt, eta=eta)
    result = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic", boundary_layer=False)
    cols = result.trajectory.as_dict()
    s0 = cols["s"][0]
    reach = abs(s0) / eta
    window = (cols["t"] > 0.01) & (cols["t"] < 0.9 * reach)
    assert window.sum() > 50
    slope = np.polyfit(cols["t"][window], cols["s"][window], 1)[0]
    assert slope == pytest.approx(-eta * np.sign(s0), rel=0.01)
    # once reached, S stays within one control period's worth of the reaching rate
    after = cols["t"] > reach + 0.01
    assert np.max(np.abs(cols["s"][after])) < 2 * eta * scenario.run.control_period


@pytest.mark.parametrize("name, va, vt", [("accel_frozen_snow", 5.0, 5.0),
                                          ("brake_frozen_snow", 10.0, 10.0)])
def test_boundary_layer_gives_first_order_decay(name: str, va: float, vt: float) -> None:
    """Inside the layer kbar sat(S/Phi) = lam S, so dS/dt = -lam S: S decays as exp(-lam t)."""
    lam, eta = 8.0, 16_000.0
    # Phi0 = eta/lam: the layer starts at its steady thickness, so S is inside from the start.
    scenario = unlimited(name, va, vt, lam=lam, eta=eta, phi0=eta / lam)
    result = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")
    cols = result.trajectory.as_dict()
    assert np.all(np.abs(cols["s"]) < cols["phi"])
    window = cols["t"] < 0.5
    rate = np.polyfit(cols["t"][window], np.log(np.abs(cols["s"][window])), 1)[0]
    # The torque is held over each 1 ms control period while the state moves on; that hold
    # alone would put the discrete rate at -ln(1 - lam Tc)/Tc, 0.4 % above lam. Measured: 0.3 %.
    assert -rate == pytest.approx(lam, rel=0.005)


@pytest.mark.parametrize("name, va, vt", [("accel_frozen_snow", 5.0, 5.0),
                                          ("brake_frozen_snow", 10.0, 10.0)])
def test_a_growing_layer_reaches_at_kbar_not_eta(name: str, va: float, vt: float) -> None:
    """From Phi0 = 0 the layer grows, Phi = (eta/lam)(1 - exp(-lam t)), and outside it the
    surface moves at kbar = eta - Phi' = eta (1 - exp(-lam t)), not at eta:
    S = S0 - sgn(S0) eta (t - (1 - exp(-lam t)) / lam) until |S| meets Phi; then -lam S."""
    eta, lam = 4.0, 8.0  # slow enough that S stays outside the layer for 0.25-0.5 s
    scenario = unlimited(name, va, vt, eta=eta, lam=lam, phi0=0.0)
    cols = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic").trajectory.as_dict()
    t, s, phi = cols["t"], cols["s"], cols["phi"]
    s0 = s[0]
    outside = np.abs(s) > phi
    entered = t[np.argmin(outside[1:]) + 1]  # the first tick inside the layer
    assert np.all(outside[1:][t[1:] < entered]) and entered > 0.2
    reaching = t < entered - 0.01
    closed_form = s0 - np.sign(s0) * eta * (t - (1.0 - np.exp(-lam * t)) / lam)
    # Measured 0.008 (drive) and 0.010 m/s (brake): the law sees each period's start only.
    # Switching at eta instead of kbar would be 0.43-0.49 m/s off by the end of the window.
    assert np.max(np.abs(s - closed_form)[reaching]) < 0.02
    inside = (t > entered + 0.01) & (t < 0.59)
    rate = np.polyfit(t[inside], np.log(np.abs(s[inside])), 1)[0]
    assert -rate == pytest.approx(lam, rel=0.01)  # measured 0.4 %


def test_boundary_layer_thickness_follows_its_ode() -> None:
    scenario = shipped("accel_frozen_snow", ideal=True)
    cols = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic").trajectory.as_dict()
    p = scenario.controller
    expected = p.eta / p.lam + (p.phi0 - p.eta / p.lam) * np.exp(-p.lam * cols["t"])
    np.testing.assert_allclose(cols["phi"], expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("lam", [1e-13, 1e-6, 0.0])
def test_boundary_layer_step_is_exact_for_a_vanishing_lam(lam: float) -> None:
    """Phi' = eta - lam Phi tends to Phi' = eta as lam -> 0: the exact step keeps that limit
    (steady + (Phi - steady) decay, with steady = eta/lam, lost it to cancellation: 32 000
    instead of 16 000 m/s after 1 s at lam = 1e-13)."""
    scenario = shipped("accel_frozen_snow", ideal=True)
    scenario = replace(scenario, run=replace(scenario.run, duration=1.0),
                       controller=replace(scenario.controller, lam=lam))
    cols = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic").trajectory.as_dict()
    p = scenario.controller
    t = cols["t"]
    # eta (1 - exp(-lam t)) / lam + phi0 exp(-lam t), to first order in lam t
    expected = p.phi0 * (1.0 - lam * t) + p.eta * t * (1.0 - 0.5 * lam * t)
    np.testing.assert_allclose(cols["phi"], expected, rtol=1e-12, atol=1e-9)


def test_sliding_surface_matches_the_papers_forms() -> None:
    # driving: (1 - i_d) vt - va; braking: vt - (1 + i_d) va (PHYSICS section 1)
    va, vt = 8.0, 11.0
    i = (vt - va) / vt
    assert sliding_surface(i, 0.2, va, vt) == pytest.approx(0.8 * vt - va)
    va, vt = 11.0, 8.0
    i = vt / va - 1
    assert sliding_surface(i, -0.2, va, vt) == pytest.approx(vt - 0.8 * va)
    assert saturation(3.0) == 1.0 and saturation(-3.0) == -1.0 and saturation(0.25) == 0.25


def test_law_is_the_equivalent_torque_on_the_surface() -> None:
    """On S = 0 the law is the torque that holds S' = 0 exactly (eq. 4 with sat(0) = 0)."""
    scenario = shipped("accel_frozen_snow", ideal=True)
    v = scenario.vehicle
    ctrl = StctvController(scenario)
    va, vt = 10.0, 12.5  # slip exactly 0.2
    accel, traction = 2.8, 35_000.0
    torque, s = ctrl.law(Estimate(va=va, vt=vt, slip=0.2, accel=accel, traction=traction))
    assert s == pytest.approx(0.0, abs=1e-12)
    b2, b3 = v.r**2 / (2 * v.jw), v.r / v.jw
    vt_rate = -v.tw0 * np.tanh(vt / 0.1) * b3 - b2 * traction + b3 * torque
    assert (1 - 0.2) * vt_rate - accel == pytest.approx(0.0, abs=1e-9)  # S' = 0


def test_controller_only_lowers_the_drivers_demand() -> None:
    for name in ("accel_frozen_snow", "brake_frozen_snow"):
        scenario = shipped(name, ideal=False)
        cols = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic").trajectory.as_dict()
        driver = scenario.driver.torque
        if driver > 0:
            assert np.all((cols["torque_cmd"] <= driver) & (cols["torque_cmd"] >= 0.0))
        else:
            assert np.all((cols["torque_cmd"] >= driver) & (cols["torque_cmd"] <= 0.0))


def test_disabled_controller_passes_the_driver_through_the_actuator() -> None:
    scenario = shipped("brake_frozen_snow_no_tc", ideal=True)
    cols = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic").trajectory.as_dict()
    assert np.all(cols["torque_cmd"] == scenario.driver.torque)
    # rate limit 100 kN m/s from 0: -100 N m per 1 ms tick, -10 000 reached at 0.1 s
    np.testing.assert_allclose(cols["torque"][:5], [-100.0, -200.0, -300.0, -400.0, -500.0])
    assert cols["torque"][cols["t"] >= 0.0995].max() == pytest.approx(-10_000.0)


def test_actuator_saturates_and_rate_limits() -> None:
    act = Actuator(torque_max=1000.0, rate_max=5000.0, period=0.01, initial_torque=0.0)
    out = [act.apply(1e6) for _ in range(25)]
    assert out[0] == pytest.approx(50.0)
    assert np.all(np.diff(out) <= 50.0 + 1e-9)
    assert max(out) == 1000.0
    assert act.apply(-1e6) == pytest.approx(950.0)
    # and down to the brake's limit, -torque_max, no further
    down = [act.apply(-1e6) for _ in range(45)]
    assert np.all(np.diff(down) >= -50.0 - 1e-9)
    assert min(down) == -1000.0 and down[-1] == -1000.0


def test_a_brake_demand_past_the_limit_is_cut_to_it() -> None:
    """The driver at -15 000 N m without the anti-lock: the torque the plant gets stops at
    -torque_max (10 000 N m), so the stop is the shipped locked one's (37.03 m)."""
    scenario = shipped("brake_frozen_snow_no_tc", ideal=True)
    harder = replace(scenario, driver=replace(scenario.driver, torque=-15_000.0))
    columns = run_closed_loop(harder, AnalyticPlant(harder), "analytic").trajectory.as_dict()
    assert columns["torque"].min() == -scenario.controller.torque_max
    assert columns["torque_cmd"].min() == -15_000.0  # what was asked, beside what was applied
    shipped_run = analytic_run("brake_frozen_snow_no_tc", True)
    assert columns["distance"][-1] == shipped_run.trajectory.as_dict()["distance"][-1]


def test_control_period_holds_the_torque() -> None:
    """At 100 Hz control on a 1 kHz plant the torque changes once every 10 steps."""
    scenario = shipped("accel_frozen_snow", ideal=True)
    scenario = replace(scenario, run=RunParams(duration=1.0, dt=0.001, control_rate=100.0))

    class Recording(AnalyticPlant):
        def advance(self, torque_left, torque_right, steps):
            calls.append((torque_left, torque_right, steps))
            return super().advance(torque_left, torque_right, steps)

    calls: list[tuple[float, float, int]] = []
    cols = run_closed_loop(scenario, Recording(scenario), "analytic").trajectory.as_dict()
    assert len(cols["t"]) == 101
    np.testing.assert_allclose(np.diff(cols["t"]), 0.01, rtol=1e-9)
    # One advance a tick, of ten physics steps, holding the row's torque on both sides.
    assert len(calls) == 100 and all(steps == 10 for _, _, steps in calls)
    np.testing.assert_array_equal([left for left, _, _ in calls], cols["torque"][:-1])
    np.testing.assert_array_equal([right for _, right, _ in calls], cols["torque"][:-1])
    # The same torques held step by step give the same speeds, bit for bit.
    replay = AnalyticPlant(scenario)
    replay.reset()
    for k, (torque, _, _) in enumerate(calls):
        for _ in range(10):
            state = replay.advance(torque, torque, 1)
        assert state.va == cols["va"][k + 1]


# ---- a sliding surface for each track ([controller] per_side) --------------------------------
def test_per_side_law_gives_each_track_its_own_surface_and_command() -> None:
    """Each side's S is eq. 1 on its own encoder; inside the layer the commands differ by
    c_s kbar (sat(S_left/Phi) - sat(S_right/Phi)), c_s = Jw / ((1 - i_d) r), kbar = lam Phi:
    the track that slips more gets less torque, and the command is their mean."""
    from stctv_bullet.sensors import Measurements

    lam, eta = 8.0, 16_000.0
    scenario = unlimited("accel_frozen_snow", 10.0, 12.5, per_side=True, lam=lam, eta=eta,
                         phi0=0.5)
    v = scenario.vehicle
    ctrl = StctvController(scenario)
    va, omega_left, omega_right = 10.0, 12.6 / v.r, 12.4 / v.r  # left slips more
    out = ctrl.update(Measurements(t=0.0, omega_left=omega_left, omega_right=omega_right,
                                   ground_speed=va, accel=2.0))
    i_d = 0.2
    s_left, s_right = ((1.0 - i_d) * omega * v.r - va for omega in (omega_left, omega_right))
    assert out.side_surfaces == pytest.approx((s_left, s_right), rel=1e-12)
    # both inside the layer (|S| < Phi = 0.5)
    assert abs(s_left) < 0.5 and abs(s_right) < 0.5
    left, right = out.side_commands
    gain = v.jw / ((1.0 - i_d) * v.r) * lam * 0.5
    assert left - right == pytest.approx(-gain * (s_left - s_right) / 0.5, rel=1e-9)
    assert left < right
    assert out.torque_cmd == 0.5 * (left + right)
    # the mean surface: S is linear in vt here, so the mean slip's S is the sides' mean
    assert out.s == pytest.approx(0.5 * (s_left + s_right), rel=1e-12)


def test_per_side_braking_gives_the_track_nearer_to_locking_less_brake() -> None:
    """Eq. 5 per track: S = vt - (1 + i_d) va on each encoder, and inside the layer the
    commands differ by c_s kbar (S_left - S_right) / Phi with c_s = Jw / r: the track that
    slips more (nearer to locking, the lower speed) gets the smaller brake torque."""
    from stctv_bullet.sensors import Measurements

    lam = 8.0
    scenario = unlimited("brake_frozen_snow", 10.0, 8.0, per_side=True, lam=lam, phi0=0.5)
    v = scenario.vehicle
    i_d = scenario.controller.slip_target  # -0.2
    ctrl = StctvController(scenario)
    va, omega_left, omega_right = 10.0, 7.9 / v.r, 8.1 / v.r  # left nearer to locking
    out = ctrl.update(Measurements(t=0.0, omega_left=omega_left, omega_right=omega_right,
                                   ground_speed=va, accel=-3.0))
    s_left, s_right = (omega * v.r - (1.0 + i_d) * va for omega in (omega_left, omega_right))
    assert out.side_surfaces == pytest.approx((s_left, s_right), rel=1e-12)
    assert abs(s_left) < 0.5 and abs(s_right) < 0.5
    left, right = out.side_commands
    assert left - right == pytest.approx(-(v.jw / v.r) * lam * (s_left - s_right), rel=1e-9)
    assert right < left < 0.0  # both brake; the left, nearer to locking, less


def test_per_side_with_the_model_estimate_shares_the_acceleration_not_h() -> None:
    """With ``estimator = "model"`` each side's H is the terrain law at its own slip; the
    vehicle's acceleration x1dot stays the common estimate's."""
    from stctv_bullet.sensors import Measurements

    scenario = unlimited("accel_frozen_snow", 10.0, 12.5, per_side=True, estimator="model")
    ctrl = StctvController(scenario)
    v = scenario.vehicle
    meas = Measurements(t=0.0, omega_left=12.6 / v.r, omega_right=12.0 / v.r,
                        ground_speed=10.0, accel=2.0)
    common = ctrl.estimator.update(meas)
    sides = ctrl.estimator.side_estimates(meas)
    terrain = ctrl.estimator.terrain
    for side, omega in zip(sides, (meas.omega_left, meas.omega_right)):
        assert side.vt == omega * v.r and side.va == common.va
        assert side.accel == common.accel
        assert side.traction == terrain.traction(side.slip)
    assert sides[0].traction != sides[1].traction


@pytest.mark.parametrize("name", ["accel_frozen_snow", "brake_frozen_snow"])
def test_per_side_on_the_one_track_analytic_plant_is_the_common_command_bit_for_bit(
        name: str) -> None:
    """Both encoders of the analytic plant read one track: each side's command is the common
    one exactly, and the run's table is the paper's, with the four per-side columns added."""
    scenario = shipped(name, ideal=False)
    common = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic").trajectory.as_dict()
    sided = replace(scenario, controller=replace(scenario.controller, per_side=True))
    per_side = run_closed_loop(sided, AnalyticPlant(sided), "analytic").trajectory.as_dict()
    assert list(per_side) == [*common, "torque_left", "torque_right", "s_left", "s_right"]
    for column, values in common.items():
        np.testing.assert_array_equal(per_side[column], values, err_msg=column)
    for side in ("left", "right"):
        np.testing.assert_array_equal(per_side[f"torque_{side}"], common["torque"])
        np.testing.assert_array_equal(per_side[f"s_{side}"], common["s"])


@pytest.mark.parametrize("name, demand", [("accel_frozen_snow", 3000.0),
                                          ("brake_frozen_snow", -2000.0)])
def test_a_demand_the_law_does_not_trim_is_the_drivers_row(name: str, demand: float) -> None:
    """At part throttle or under a light brake the law asks for at least the driver's torque
    (the slip stays short of its target: 0.04 against 0.2, -0.023 against -0.2), so the demand
    passes: those rows are the driver's (``tc_active`` 0), and the metrics of the controlled
    rows do not score the controller on a slip nobody asked it to hold."""
    scenario = replace(shipped(name, ideal=False), driver=DriverParams(torque=demand))
    result = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")
    cols = result.trajectory.as_dict()
    drivers = cols["torque_cmd"] == demand
    late = cols["t"] >= 1.0
    # every row the metrics would score is the driver's (before, the first row at rest and
    # one of the sensors' noise were the law's: 2 of 5 001, 1 of 8 001)
    assert np.all(drivers[late])
    np.testing.assert_array_equal(cols["tc_active"], np.where(drivers, 0.0, 1.0))
    # short of the target: below its settling band, which a row the law set would reach; and
    # at the slip the docstring gives, to its last digit
    target = result.slip_target
    assert np.all(np.abs(cols["slip"][late]) < abs(target) - settling_band(target))
    stated, digit = {3000.0: (0.04, 0.01), -2000.0: (-0.023, 0.001)}[demand]
    assert np.mean(cols["slip"][late]) == pytest.approx(stated, abs=digit / 2)
    summary = result.summary()
    assert summary["in_band_share"] is None and summary["slip_error_rms"] is None
    # the full demand where the law would trim it: the shipped runs are the law's throughout
    full = analytic_run(name, False).trajectory.as_dict()
    assert np.all(full["tc_active"][full["va_meas"] >= 0.5] == 1.0)


def test_a_tip_in_hands_the_torque_to_the_law_and_a_tip_out_back() -> None:
    """[driver] steps: 3 000 N m, 10 000 from 1 s, 4 000 from 2 s. At part throttle the
    demand passes (slip 0.04); from the tip-in the law trims it and holds the target (0.2);
    after the tip-out the demand passes again (slip 0.064 at 3 s). The command never exceeds
    the demand of its tick."""
    base = shipped("accel_frozen_snow", ideal=False)
    scenario = replace(base, run=replace(base.run, duration=3.0),
                       driver=DriverParams(torque=3000.0, steps=((1.0, 10_000.0),
                                                                 (2.0, 4000.0))))
    cols = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic").trajectory.as_dict()
    t = cols["t"]
    demand = np.array([scenario.driver.torque_at(time) for time in t])
    assert list(np.unique(demand)) == [3000.0, 4000.0, 10_000.0]
    assert np.all((cols["torque_cmd"] <= demand) & (cols["torque_cmd"] >= 0.0))
    part, full, eased = (t > 0.5) & (t < 1.0), (t > 1.5) & (t < 2.0), t > 2.5
    assert np.all(cols["tc_active"][part] == 0.0) and np.all(cols["tc_active"][eased] == 0.0)
    assert np.all(cols["tc_active"][full] == 1.0)
    assert np.all(np.abs(cols["slip"][part] - 0.04) < 0.005)  # 0.04 to its last digit
    assert np.all(np.abs(cols["slip"][full] - 0.2) <= 0.02)  # the settling band
    assert np.all(cols["torque_cmd"][eased] == 4000.0)
    assert round(float(cols["slip"][-1]), 3) == 0.064
    # without steps the demand is the torque at every time
    assert DriverParams(torque=-5.0).torque_at(1e9) == -5.0


def test_below_the_release_speed_the_braking_driver_takes_over() -> None:
    """Anti-lock below ``brake_release_speed`` (0.5 m/s of estimated ground speed) hands the
    driver's brake back, as anti-lock systems do: every row below it is the driver's, every
    row above the controller's, and the track then locks."""
    from conftest import analytic_run

    result = analytic_run("brake_frozen_snow", True)
    cols = result.trajectory.as_dict()
    release = result.scenario.controller.brake_release_speed
    below = cols["va_meas"] < release
    assert below.sum() > 50  # the last part of the stop (measured 152 rows)
    assert np.all(cols["tc_active"][below] == 0.0) and np.all(cols["tc_active"][~below] == 1.0)
    np.testing.assert_array_equal(cols["torque_cmd"][below], result.scenario.driver.torque)
    assert cols["slip"][below].min() == -1.0


def test_eta_acts_only_where_the_surface_leaves_the_layer() -> None:
    """With the boundary layer, kbar = eta - Phi' = lam Phi, so inside the layer the switching
    term is kbar S / Phi = lam S: eta drops out. At the paper's eta = 16 000 m/s^2 the layer
    grows to eta / lam = 2 000 m/s (16 m/s after the first tick) and S (0.012 m/s at most
    after it) never leaves it, so any eta from 100 m/s^2 up gives the same run (the law is
    S' = -lam S); only an eta
    so small that the layer is thinner than S reaches at kbar instead (0.01 m/s^2: Phi = 1.25
    mm/s at most, settling 0.121 s against 0.078 s)."""
    from stctv_bullet.batch import run_batch

    base = shipped("accel_frozen_snow", ideal=True)
    base = replace(base, run=replace(base.run, duration=1.0))
    etas = (100.0, 16_000.0, 160_000.0, 0.01)
    batch = run_batch([replace(base, controller=replace(base.controller, eta=eta))
                       for eta in etas], trajectories=["va", "slip", "s", "phi", "torque"])
    runs = [batch.trajectory(k) for k in range(len(etas))]
    for run in runs[:3]:
        # S inside the layer on every row after the first (Phi0 = 0 at t = 0)
        assert np.all(np.abs(run["s"][1:]) <= run["phi"][1:])
        # the same bits of speed (README; here the first second, the whole 5 s run measured so
        # too); the torque to its last bit, where lam Phi S / Phi rounds unlike lam S
        assert np.array_equal(run["va"], runs[1]["va"])
        assert np.array_equal(run["slip"], runs[1]["slip"])
        off = run["torque"] != runs[1]["torque"]
        assert np.count_nonzero(off) <= 3
        assert np.all(np.abs(run["torque"] - runs[1]["torque"])
                      <= np.spacing(np.abs(runs[1]["torque"])))
    thin = runs[3]
    assert np.any(np.abs(thin["s"][1:]) > thin["phi"][1:])
    assert np.max(np.abs(thin["slip"] - runs[1]["slip"])) > 1e-3
    # the README's figures
    assert round(float(np.max(thin["phi"])) * 1e3, 2) == 1.25
    assert [batch.summaries[k]["settling_time"] for k in (1, 3)] == pytest.approx(
        [0.078, 0.121], abs=5e-4)
    assert round(float(np.max(np.abs(runs[1]["s"][1:]))), 3) == 0.012
    # with the realistic sensors S ripples further, still far inside the layer
    realistic = analytic_run("accel_frozen_snow", False).trajectory
    s, phi = realistic.column("s")[1:], realistic.column("phi")[1:]
    assert round(float(np.max(np.abs(s))), 3) == 0.069 and np.all(np.abs(s) <= phi)
    # the whole shipped run with the realistic sensors: the same speeds and slips, and the
    # torque off by its last bit on a few rows (README)
    shipped_run = shipped("accel_frozen_snow", ideal=False)
    whole = run_batch([replace(shipped_run, controller=replace(shipped_run.controller, eta=eta))
                       for eta in (100.0, 16_000.0, 160_000.0)],
                      trajectories=["va", "slip", "torque"])
    paper = whole.trajectory(1)
    for k in (0, 2):
        run = whole.trajectory(k)
        assert np.array_equal(run["va"], paper["va"])
        assert np.array_equal(run["slip"], paper["slip"])
        differ = run["torque"] != paper["torque"]
        assert 0 < differ.sum() <= 15  # measured 15, 10
        # by its last bit: one spacing of the float at that torque (9e-13 N m at 5 kN m)
        assert np.all(np.abs(run["torque"] - paper["torque"]) <= np.spacing(
            np.abs(paper["torque"])))



def _start_decay_rate(lam: float, speed_filter_time: float) -> float:
    """-d ln S / dt (1/s) over 0.03-0.25 s of the shipped acceleration with ideal sensors."""
    from stctv_bullet.runner import run_scenario

    base = shipped("accel_frozen_snow")
    scenario = replace(base, sensors=replace(base.sensors, ideal=True,
                                             speed_filter_time=speed_filter_time),
                       controller=replace(base.controller, lam=lam),
                       run=replace(base.run, duration=0.3))
    columns = run_scenario(scenario, "analytic").trajectory.as_dict()
    t, s = columns["t"], columns["s"]
    window = (t > 0.03) & (t < 0.25)
    assert np.all(s[window] > 0.0)  # past the overshoot, on one side of the surface
    return -float(np.polyfit(t[window], np.log(s[window]), 1)[0])


@pytest.mark.parametrize("lam", [4.0, 8.0, 16.0, 32.0])
def test_in_the_closed_loop_the_sliding_variable_decays_at_lam(lam: float) -> None:
    """Inside the boundary layer the law makes S' = -lam S: on the paper's plant with ideal
    sensors and the offset filter held still (a filter time of 1e9 s), ln S falls at lam
    within 2 % over the start (the torque is off its rate limit there)."""
    assert _start_decay_rate(lam, 1e9) == pytest.approx(lam, rel=0.02)


def test_the_offset_filter_reads_the_start_as_an_offset() -> None:
    """With the default filter (0.1 s) the start's quadrature error (the slip builds within
    milliseconds, faster than a trapezoid of two readings follows) is read as an offset of
    ~2e-3 m/s^2, and S falls more slowly than lam: the estimator's transient, as documented."""
    assert 0.6 * 8.0 < _start_decay_rate(8.0, 0.1) < 0.8 * 8.0


@pytest.mark.parametrize("name", ["accel_frozen_snow", "brake_frozen_snow"])
def test_every_rows_command_is_eq_4_or_5_of_its_own_estimates(name: str) -> None:
    """Each row's command, recomputed by hand from the row's logged estimates (PHYSICS
    section 6) and its layer thickness, which follows Phi' + lam Phi = eta from Phi0 = 0 in
    closed form, Phi_k = eta / lam (1 - exp(-lam k T)); bounded by the driver (0..T_driver
    driving, T_driver..0 braking) where the law is on. So the law takes this tick's Phi (0 at
    the first: no switching), and the estimate the row shows."""
    run = analytic_run(name, True)
    c, scenario = run.trajectory.as_dict(), run.scenario
    vehicle, law = scenario.vehicle, scenario.controller
    i_d, period = law.slip_target, scenario.run.control_period
    b2, b3 = vehicle.r ** 2 / (2.0 * vehicle.jw), vehicle.r / vehicle.jw
    phi = law.eta / law.lam * -np.expm1(-law.lam * period * np.arange(len(c["t"])))
    np.testing.assert_allclose(c["phi"], phi, rtol=1e-12, atol=1e-12)
    s = (c["slip_meas"] - i_d) * np.maximum(np.maximum(np.abs(c["va_meas"]),
                                                        np.abs(c["vt_meas"])), 0.1)
    np.testing.assert_allclose(c["s"], s, rtol=1e-12, atol=1e-15)
    g2 = b3 * vehicle.tw0 * np.tanh(c["vt_meas"] / 0.1)
    braking = scenario.driver.torque < 0.0
    accel_gain, switch_gain = ((1.0 + i_d), 1.0 / b3) if braking else (
        1.0 / (1.0 - i_d), 1.0 / ((1.0 - i_d) * b3))
    with np.errstate(divide="ignore", invalid="ignore"):
        switching = np.where(phi > 0.0, switch_gain * law.lam * phi
                             * np.clip(s / phi, -1.0, 1.0), 0.0)
    torque = (accel_gain * c["accel_est"] + g2 + b2 * c["traction_est"]) / b3 - switching
    demand = scenario.driver.torque
    bounded = np.clip(torque, demand, 0.0) if braking else np.clip(torque, 0.0, demand)
    on = c["tc_active"] > 0
    assert on.sum() > 0.8 * len(on)
    np.testing.assert_allclose(c["torque_cmd"][on], bounded[on], rtol=1e-12, atol=1e-9)
    # the first row's layer is Phi0 = 0, so its command is the equivalent torque alone (the
    # law on the next tick's Phi would switch there)
    assert c["phi"][0] == 0.0 and on[0]
    equivalent = (accel_gain * c["accel_est"][0] + g2[0] + b2 * c["traction_est"][0]) / b3
    low, high = sorted((0.0, demand))
    assert c["torque_cmd"][0] == pytest.approx(min(max(equivalent, low), high), abs=1e-9)
