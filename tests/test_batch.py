"""Batch runs of the analytic engine: the same results as single runs, sweeps and their CSV."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import ROOT, shipped
from stctv_bullet import batch
from stctv_bullet.batch import (
    METRIC_UNITS,
    run_batch,
    run_sweep,
    stack_params,
    sweep,
    write_sweep_csv,
)
from stctv_bullet.loop import run_closed_loop
from stctv_bullet.params import Scenario, SensorParams, TerrainParams, VehicleParams
from stctv_bullet.plants import analytic
from stctv_bullet.plants.analytic import AnalyticPlant
from stctv_bullet.scenario import ScenarioError, read_scenario_dict, scenario_from_dict
from stctv_bullet.sensors import Encoder
from stctv_bullet.terrain import (
    _ScalarOps,
    compaction_resistance,
    motion_resistance,
    per_element,
    tractive_force,
)

#: The bar for "identical to a single run": none, the batch is bit-identical (README).
REL = 0.0


def single(scenario: Scenario):
    return run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")


def changed(scenario: Scenario, **tables: dict) -> Scenario:
    """The scenario with some fields of some of its tables changed."""
    for table, fields in tables.items():
        scenario = replace(scenario, **{table: replace(getattr(scenario, table), **fields)})
    return scenario


def shortened(scenario: Scenario, duration: float) -> Scenario:
    """The scenario cut to ``duration`` (s), without its demand steps past the new end (which
    a scenario check refuses: they would change no torque the run applies)."""
    last = (math.floor(duration / scenario.run.control_period + 1e-9) - 1) \
        * scenario.run.control_period
    return changed(scenario, run=dict(duration=duration),
                   driver=dict(steps=tuple(step for step in scenario.driver.steps
                                           if step[0] <= last)))


def mixed_runs(ideal: bool) -> list[Scenario]:
    """Driving and braking, controller on and off, "peak" targets, both estimators, varied
    vehicle, terrain, gains, initial state and seeds: every lane differs in several ways."""
    accel = shipped("accel_frozen_snow", ideal)
    brake = shipped("brake_frozen_snow", ideal)
    return [
        accel,
        changed(accel, controller=dict(eta=8000.0, lam=5.0), sensors=dict(seed=7)),
        shipped("accel_frozen_snow_no_tc", ideal),
        brake,
        changed(shipped("brake_frozen_snow_no_tc", ideal), sensors=dict(seed=3)),
        # the literature snow's peak near 2 % slip with the model estimator: a chattering,
        # chaotic loop, where any difference in the last bit would grow to the percent. Ideal
        # sensors: on realistic ones the model estimate stalls the start (README, "The
        # estimator near rest"), and a lane held near rest makes every lane of the batch take
        # ~10 substeps a tick (35 s instead of 4; substeps have their own test below)
        changed(accel, controller=dict(slip_target="peak", estimator="model"),
                terrain=dict(kw=0.022), sensors=dict(ideal=True)),
        # the model estimate on the scenario's own sensors: with realistic ones it stalls the
        # start, near rest for the whole second (two substeps a tick on frozen snow)
        changed(accel, controller=dict(estimator="model"), run=dict(duration=1.0)),
        changed(brake, controller=dict(slip_target="peak"), vehicle=dict(mass=9000.0),
                initial=dict(va=12.0, vt=12.0), sensors=dict(seed=11)),
        changed(accel, terrain=dict(c=800.0, phi_deg=25.0, kr=0.5), driver=dict(torque=7000.0),
                controller=dict(lam=0.0, eta=3000.0, phi0=100.0), sensors=dict(seed=5)),
        # a stop from 4 m/s: the brake goes back to the driver near 1.2 s, within the default
        # test's 1.5 s, so the controlled rows' mask is tested by it, not by the slow runs only
        changed(brake, initial={"va": 4.0, "vt": 4.0}, sensors={"seed": 13}),
        # part throttle and a light brake: the driver's demand, not the law, sets most rows
        changed(accel, driver={"torque": 3000.0}, sensors={"seed": 17}),
        changed(brake, driver={"torque": -2000.0}, sensors={"seed": 19}),
        # later demands ([driver] steps): a tip-in and a tip-out, a brake pressed harder
        changed(accel, driver={"torque": 3000.0, "steps": ((0.4, 10000.0), (1.2, 4000.0))}),
        changed(brake, driver={"torque": -3000.0, "steps": ((0.5, -10000.0),)},
                sensors={"seed": 23}),
    ]


def assert_same_summary(got: dict, expected: dict) -> None:
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        if isinstance(value, float):
            assert isinstance(got[key], float), key
            assert got[key] == pytest.approx(value, rel=REL, abs=0.0), key
        else:
            assert got[key] == value, key


def assert_same_trajectory(got: dict, expected: dict) -> None:
    assert set(got) == set(expected)
    for name, column in expected.items():
        assert len(got[name]) == len(column), name
        np.testing.assert_allclose(got[name], column, rtol=REL, atol=0.0, err_msg=name)


# The full runs go with the slow tests (CI runs both; 13 s with realistic sensors in a slow
# spell); by default the same lanes run their first 1.5 s, and the stops of braking runs are
# checked against single runs below (test_a_run_that_stops_does_not_disturb_the_others).
@pytest.mark.parametrize("ideal, seconds", [pytest.param(True, None, marks=pytest.mark.slow),
                                            pytest.param(False, None, marks=pytest.mark.slow),
                                            (False, 1.5)])
def test_batch_equals_single_runs(ideal: bool, seconds: float | None) -> None:
    """Closed loops of mixed lanes (full, or their first ``seconds``): every summary metric,
    and whole trajectories of a few runs."""
    scenarios = mixed_runs(ideal)
    if seconds is not None:
        scenarios = [changed(s, run={"duration": min(s.run.duration, seconds)})
                     for s in scenarios]
    result = run_batch(scenarios, trajectories=True)
    for index, scenario in enumerate(scenarios):
        alone = single(scenario)
        assert_same_summary(result.summaries[index], alone.summary())
        assert result.rows[index] == len(alone.trajectory)
        if index in (0, 3, 5, 6, 9, 10, 12, 13):
            assert_same_trajectory(result.trajectory(index), alone.trajectory.as_dict())
    # both kinds of ending are in the mix, and runs the driver's demand sets for the most part
    assert set(result.status) == {"completed", "stopped"}
    assert result.status[9] == "stopped"
    for lane in (10, 11):
        assert 0.0 < np.mean(result.trajectory(lane)["tc_active"]) < 0.01


def test_a_run_that_stops_does_not_disturb_the_others() -> None:
    accel = changed(shipped("accel_frozen_snow", False), run=dict(duration=1.5))
    brake = changed(shipped("brake_frozen_snow", False), initial=dict(va=1.0, vt=1.0),
                    run=dict(duration=1.5))
    together = run_batch([accel, brake], trajectories=True)
    alone = run_batch([accel], trajectories=True)
    assert together.status == ["completed", "stopped"]
    assert together.rows[1] < together.rows[0] == alone.rows[0]
    assert together.summaries[0] == alone.summaries[0]
    for name, column in alone.trajectory(0).items():
        assert np.array_equal(together.trajectory(0)[name], column), name
    assert together.summaries[1]["stop_time"] is not None
    assert_same_summary(together.summaries[1], single(brake).summary())


def test_seeds_give_different_runs_each_its_own() -> None:
    base = changed(shipped("accel_frozen_snow", False), run=dict(duration=1.0))
    runs = [changed(base, sensors=dict(seed=seed)) for seed in (1, 2, 3)]
    result = run_batch(runs)
    speeds = [s["final_speed"] for s in result.summaries]
    assert len(set(speeds)) == 3
    assert_same_summary(result.summaries[1], single(runs[1]).summary())


def test_runs_of_different_time_bases_are_grouped() -> None:
    accel = shipped("accel_frozen_snow", True)
    runs = [changed(accel, run=dict(duration=0.4)),
            changed(shipped("brake_frozen_snow", False), run=dict(duration=0.3)),
            changed(accel, run=dict(duration=0.4, control_rate=500.0)),
            changed(accel, run=dict(duration=0.3), sensors=dict(ideal=False))]
    result = run_batch(runs, trajectories=["t", "slip"])
    for index, scenario in enumerate(runs):
        alone = single(scenario)
        assert_same_summary(result.summaries[index], alone.summary())
        np.testing.assert_array_equal(result.trajectory(index)["slip"],
                                      alone.trajectory.column("slip"))
    assert list(result.rows) == [401, 301, 201, 301]
    assert result.units == {"t": "s", "slip": "-"}


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="at least one"):
        run_batch([])
    with pytest.raises(ValueError, match="unknown trajectory column"):
        run_batch([shipped("accel_frozen_snow", True)], trajectories=["speed"])
    with pytest.raises(ValueError, match="without|trajectories"):
        run_batch([changed(shipped("accel_frozen_snow", True),
                           run=dict(duration=0.01))]).trajectory(0)


def test_a_run_that_diverges_ends_as_alone(monkeypatch) -> None:
    """A plant made to give NaN at t = 0.2 s in one run: that run ends "diverged" with the
    single run's message and rows, the other goes on untouched."""
    original = analytic.stable_rk4_step
    calls = [0]

    def failing(*args, **kwargs):
        va, vt, dist, angle = original(*args, **kwargs)
        calls[0] += 1
        model = args[7]
        if calls[0] >= 200:  # one step per tick: from the 200th step on
            va = va * np.where(np.asarray(model.mass) == 11_341.0, math.nan, 1.0)
            va = float(va) if np.ndim(va) == 0 else va
        return va, vt, dist, angle

    base = changed(shipped("accel_frozen_snow", False), run=dict(duration=0.5))
    doomed = changed(base, vehicle=dict(mass=11_341.0))
    monkeypatch.setattr(analytic, "stable_rk4_step", failing)
    alone = single(doomed)
    calls[0] = 0  # the batch integrates through the same analytic.integrate
    result = run_batch([doomed, base])
    assert alone.status == "diverged" and "non-finite state va=nan" in alone.reason
    assert_same_summary(result.summaries[0], alone.summary())
    assert result.rows[0] == len(alone.trajectory) == 200
    monkeypatch.setattr(analytic, "stable_rk4_step", original)
    assert_same_summary(result.summaries[1], single(base).summary())


def test_a_run_whose_command_goes_non_finite_ends_as_alone(monkeypatch) -> None:
    """A law made to command NaN from t = 0.2 s in one run: alone and in a batch that run ends
    "diverged" after its row of that tick, naming the estimates, with no torque applied, and
    the other run goes on untouched."""
    from stctv_bullet import controller

    original = controller.control_torque
    calls = [0]

    def failing(est, phi, law):
        torque, s = original(est, phi, law)
        calls[0] += 1
        if calls[0] > 200:
            torque = torque * np.where(np.asarray(law.driver) == 9_999.0, math.nan, 1.0)
            torque = float(torque) if np.ndim(torque) == 0 else torque
        return torque, s

    base = changed(shipped("accel_frozen_snow", False), run=dict(duration=0.5))
    doomed = changed(base, driver=dict(torque=9_999.0))
    monkeypatch.setattr(controller, "control_torque", failing)
    monkeypatch.setattr(batch, "control_torque", failing)
    alone = single(doomed)
    calls[0] = 0
    result = run_batch([doomed, base])
    assert alone.status == "diverged" and "non-finite torque command" in alone.reason
    assert result.rows[0] == len(alone.trajectory) == 201
    assert np.isnan(alone.trajectory.as_dict()["torque"][-1])  # none was applied
    assert_same_summary(result.summaries[0], alone.summary())
    monkeypatch.setattr(controller, "control_torque", original)
    monkeypatch.setattr(batch, "control_torque", original)
    assert_same_summary(result.summaries[1], single(base).summary())


def test_sweep_runs_the_cartesian_product_in_order() -> None:
    base = read_scenario_dict(ROOT / "scenarios" / "accel_frozen_snow.toml")
    grid = {"scenario.duration": [0.3], "initial.torque": [4000.0, 5800.0],
            "sensors.seed": [1, 2, 3]}
    rows = sweep(base, grid, source="accel_frozen_snow.toml")
    # documented order: the last key varies fastest
    assert [settings for settings, _ in rows] == [
        {"scenario.duration": 0.3, "initial.torque": torque, "sensors.seed": seed}
        for torque in (4000.0, 5800.0) for seed in (1, 2, 3)]
    expected = scenario_from_dict({**base, "scenario": {**base["scenario"], "duration": 0.3},
                                   "initial": {**base["initial"], "torque": 5800.0},
                                   "sensors": {**base["sensors"], "seed": 2}},
                                  "accel_frozen_snow.toml")
    assert_same_summary(rows[4][1], single(expected).summary())
    assert len({summary["final_speed"] for _, summary in rows}) == 6


def test_sweep_refuses_a_bad_value_before_running() -> None:
    base = read_scenario_dict(ROOT / "scenarios" / "accel_frozen_snow.toml")
    with pytest.raises(ScenarioError) as err:
        sweep(base, {"scenario.duration": [0.1], "controller.eta": [8000.0, -5.0]},
              source="runs/base.toml")
    message = str(err.value)
    assert "\n" not in message and "[controller] eta" in message and "-5.0" in message
    assert err.value.key == "controller.eta"
    for grid in ({"eta": [1.0]}, {"controller.eta": []}, {"controller.eta": 8000.0},
                 {"controller.eta": "8000"}):
        with pytest.raises(ScenarioError):
            sweep(base, grid)


def test_sweep_csv_has_one_row_per_combination(tmp_path) -> None:
    base = read_scenario_dict(ROOT / "scenarios" / "brake_frozen_snow.toml")
    grid = {"scenario.duration": [0.2], "controller.enabled": [True, False],
            "controller.slip_target": [-0.2, "peak"]}
    rows = sweep(base, grid)
    path = write_sweep_csv(rows, tmp_path / "sweep.csv", scenario="brake_frozen_snow",
                           source="brake_frozen_snow.toml", checks=["final_speed<=20"])
    lines = path.read_text().splitlines()
    # a plain CSV (any reader takes it, csv.DictReader and pandas alike); what it is, beside it
    document = json.loads((tmp_path / "sweep.json").read_text())
    assert document["units"]["final_speed"] == "m/s" and document["engine"] == "analytic"
    assert document["grid"] == [{"key": key, "values": values} for key, values in grid.items()]
    # the grid as given, in the table's order, where the sweep passes it (values may repeat)
    again = batch.sweep_document(rows, grid={"scenario.duration": [0.2, 0.2]})
    assert again["grid"] == [{"key": "scenario.duration", "values": [0.2, 0.2]}]
    assert batch.sweep_document_path(tmp_path / "eta0.5") == tmp_path / "eta0.5.json"
    with pytest.raises(ValueError, match="a sweep's table is a CSV"):
        write_sweep_csv(rows, tmp_path / "s.JSON")
    # a closed stdout (the announcement fails): both files are this sweep's, then the error
    (tmp_path / "again.json").write_text('{"runs": 99}')

    def closed(_: object) -> None:
        raise BrokenPipeError

    with pytest.raises(BrokenPipeError):
        write_sweep_csv(rows[:1], tmp_path / "again.csv", on_written=closed)
    assert json.loads((tmp_path / "again.json").read_text())["runs"] == 1
    assert (document["runs"], document["status"]) == (4, {"completed": 4})
    assert (document["scenario"], document["checks"]) == ("brake_frozen_snow", ["final_speed<=20"])
    assert next(iter(csv.DictReader(lines)))["status"] == "completed"
    table = list(csv.reader(lines))
    assert table[0] == list(grid) + list(METRIC_UNITS)
    assert len(table) - 1 == len(rows) == 4
    header = table[0]
    for (settings, summary), line in zip(rows, table[1:]):
        cell = dict(zip(header, line))
        assert cell["controller.enabled"] == ("true" if settings["controller.enabled"] else "false")
        assert float(cell["final_speed"]) == summary["final_speed"]
        assert cell["stop_time"] == ""  # not stopped within 0.2 s
        assert cell["status"] == "completed"


def test_batch_produces_every_column_of_the_loop() -> None:
    run = changed(shipped("accel_frozen_snow", True), run=dict(duration=0.01))
    assert list(run_batch([run], trajectories=True).columns) == single(run).trajectory.names


def test_noise_drawn_in_the_loop_gives_the_threaded_numbers(monkeypatch) -> None:
    runs = [changed(shipped("accel_frozen_snow", False), run=dict(duration=0.8),
                    sensors=dict(seed=seed)) for seed in (1, 2)]
    threaded = run_batch(runs, trajectories=["va_meas"])
    monkeypatch.setattr(batch, "_THREADED_NOISE", False)
    in_loop = run_batch(runs, trajectories=["va_meas"])
    assert in_loop.summaries == threaded.summaries
    assert np.array_equal(in_loop.columns["va_meas"], threaded.columns["va_meas"])


def test_transcendentals_of_the_state_are_numpys_on_both_paths() -> None:
    """The scalar path's tanh and expm1 are numpy's (bit for bit what arrays get), and the
    saturation shortcuts return exactly what numpy would."""
    rng = np.random.default_rng(4)
    for fn, values in ((_ScalarOps.tanh, rng.uniform(-25.0, 25.0, 2000)),
                       (_ScalarOps.expm1, rng.uniform(-60.0, 1.0, 2000))):
        name = "tanh" if fn is _ScalarOps.tanh else "expm1"
        vectorised = getattr(np, name)(values)
        assert [fn(x) for x in values.tolist()] == vectorised.tolist(), name
    saturated = np.concatenate([np.linspace(19.1, 40.0, 10_001), [1e3, 1e300, np.inf]])
    assert np.all(np.tanh(saturated) == 1.0) and np.all(np.tanh(-saturated) == -1.0)
    assert np.all(np.expm1(-np.linspace(37.5, 800.0, 10_001)) == -1.0)


def test_array_dataclasses_give_each_run_its_scalar_result() -> None:
    vehicles = [VehicleParams(mass=m, track_width=b) for m, b in ((11_340.0, 0.38),
                                                                  (9_000.0, 0.40),
                                                                  (13_000.0, 0.36))]
    terrains = [TerrainParams(), TerrainParams(kw=0.022, phi_deg=25.0),
                TerrainParams(c=800.0, kr=0.5, n=1.2)]
    vehicle, terrain = stack_params(vehicles), stack_params(terrains)
    assert isinstance(vehicle.mass, np.ndarray) and vehicle.r == 0.245
    slips = np.array([0.2, -0.05, 1e-5])
    speeds = np.array([3.0, 0.05, 12.0])
    assert tractive_force(slips, vehicle.weight, vehicle, terrain).tolist() == [
        tractive_force(float(i), v.weight, v, t) for i, v, t in zip(slips, vehicles, terrains)]
    assert motion_resistance(speeds, vehicle, terrain).tolist() == [
        motion_resistance(float(x), v, t) for x, v, t in zip(speeds, vehicles, terrains)]
    assert compaction_resistance(vehicle.weight, vehicle, terrain).tolist() == [
        compaction_resistance(v.weight, v, t) for v, t in zip(vehicles, terrains)]
    assert terrain.tan_phi.tolist() == [t.tan_phi for t in terrains]
    assert per_element(pow, np.array([2.0, 3.0]), 0.7).tolist() == [2.0 ** 0.7, 3.0 ** 0.7]


def test_encoder_on_arrays_is_each_runs_encoder() -> None:
    """One array encoder (per-run resolution and windows) reads as the scalar encoders do."""
    params = [SensorParams(), SensorParams(encoder_counts=500, encoder_min_counts=2),
              SensorParams(encoder_min_window=0.005, encoder_max_window=0.05)]
    stacked = stack_params(params)
    fields = ("encoder_counts", "encoder_min_window", "encoder_max_window", "encoder_min_counts")
    array = Encoder(*(getattr(stacked, f) for f in fields), period=0.001)
    scalars = [Encoder(*(getattr(p, f) for f in fields), period=0.001) for p in params]
    rng = np.random.default_rng(9)
    omega = np.array([0.3, 8.0, 45.0])
    theta = np.zeros(3)
    for k in range(400):
        theta = theta + omega * 0.001 * rng.uniform(0.5, 1.5, 3)
        got = array.read(k * 0.001, theta)
        assert got.tolist() == [e.read(k * 0.001, float(x)) for e, x in zip(scalars, theta)]
    with pytest.raises(ValueError, match="once per control period"):
        scalars[0].read(0.5, 1.0)


def test_runs_with_different_numbers_of_stable_substeps_match_their_single_runs() -> None:
    """Near rest each run cuts its step into its own number of RK4 substeps (2 on frozen snow,
    ~20 on the literature's stiffer snow); in a batch the others wait, so nothing changes."""
    from stctv_bullet.params import TERRAIN_PRESETS

    base = changed(shipped("accel_frozen_snow", False), run=dict(duration=1.0))
    lanes = [
        base,
        changed(base, initial=dict(torque=0.0)),
        replace(changed(base, initial=dict(torque=0.0)), terrain=TERRAIN_PRESETS["snow_literature"]),
        changed(base, initial=dict(va=3.0, vt=3.5)),
    ]
    result = run_batch(lanes)
    for k, lane in enumerate(lanes):
        assert_same_summary(result.summaries[k], single(lane).summary())


def test_worker_processes_compute_the_same_bits_as_one_process(monkeypatch) -> None:
    """Runs of two time bases and both sensor kinds, shared among three processes (each
    slice cutting across the groups), give the very summaries and trajectories of one process."""
    monkeypatch.setattr(batch, "MIN_RUNS_PER_WORKER", 2)
    realistic = [shortened(s, 0.6) for s in mixed_runs(False)]
    ideal = [shortened(s, 0.4) for s in mixed_runs(True)[:4]]
    runs = realistic[:5] + ideal + realistic[5:]  # slices of 4: the second and third mix groups
    here = run_batch(runs, trajectories=True, workers=1)
    seen: list[float] = []
    calls = []
    in_workers = batch.in_worker_processes
    monkeypatch.setattr(batch, "in_worker_processes",
                        lambda jobs, workers, *a, **k: calls.append(workers)
                        or in_workers(jobs, workers, *a, **k))
    shared = run_batch(runs, trajectories=True, workers=3, progress=seen.append)
    assert calls == [3]  # really shared among three processes
    assert shared.summaries == here.summaries
    assert list(shared.rows) == list(here.rows)
    for name, column in here.columns.items():
        assert np.array_equal(shared.columns[name], column, equal_nan=True), name
    assert seen and max(seen) <= 0.6


def test_small_batches_stay_in_this_process_and_bad_worker_counts_are_refused(monkeypatch) -> None:
    started = []
    monkeypatch.setattr(batch, "_run_in_workers", lambda *a: started.append(a))
    run = changed(shipped("accel_frozen_snow", True), run=dict(duration=0.01))
    result = run_batch([run] * 3, workers=None)  # fewer than MIN_RUNS_PER_WORKER a process
    assert not started and len(result) == 3
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="workers"):
            run_batch([run], workers=bad)


def test_runs_with_other_filter_times_are_bit_identical_to_their_single_runs() -> None:
    """The ground-speed filter's gains are transcendental functions of a parameter: the batch
    computes them run by run with the scalar function and squares by a product, so a sweep over
    speed_filter_time gives each run its own bits (with numpy's vectorised expm1, or a float's
    ** 2 against numpy's square, tau = 0.12 s differed in the last bit, and the closed loop
    carried that into 12 trajectory columns)."""
    base = changed(shipped("accel_frozen_snow", False), run=dict(duration=1.0))
    runs = [changed(base, sensors=dict(speed_filter_time=tau)) for tau in (0.12, 0.05, 0.3)]
    result = run_batch(runs, trajectories=True)
    for index, scenario in enumerate(runs):
        alone = single(scenario)
        assert result.summaries[index] == alone.summary()
        for name, column in alone.trajectory.as_dict().items():
            assert np.array_equal(result.trajectory(index)[name], column, equal_nan=True), name


def test_a_sweep_of_an_engine_setting_is_refused_on_the_analytic_engine() -> None:
    """[bullet] settings do not change the analytic engine: its rows would all be the same,
    so the sweep says so instead of running."""
    from stctv_bullet.scenario import ScenarioError, read_scenario_dict

    base = read_scenario_dict(ROOT / "scenarios" / "accel_frozen_snow.toml")
    with pytest.raises(ScenarioError, match=r"this sweep runs the analytic engine.*--engine bullet"):
        sweep(base, {"bullet.solver_iterations": [5, 10]})


@pytest.mark.bullet
def test_a_sweep_on_the_bullet_engine_gives_each_single_runs_summary() -> None:
    """One PyBullet run a combination, in any number of processes: each row is the summary
    of that scenario run alone, [bullet] keys included (the relaxation length changes the
    start: 2.917 against 2.850 m/s after 1 s at 0.2 and 0.45 m)."""
    from stctv_bullet.runner import run_scenario

    base = read_scenario_dict(ROOT / "scenarios" / "accel_frozen_snow.toml")
    grid = {"bullet.relaxation_length": [0.2, 0.45], "scenario.duration": [1.0]}
    settings, scenarios = batch.sweep_scenarios(base, grid, engine="bullet")
    finished = []
    alone = run_sweep(settings, scenarios, workers=1, engine="bullet",
                      progress=finished.append)
    assert finished == [1, 2]
    shared = run_sweep(settings, scenarios, workers=2, engine="bullet")
    assert alone == shared
    for (setting, summary), scenario in zip(alone, scenarios):
        assert scenario.bullet.relaxation_length == setting["bullet.relaxation_length"]
        assert summary == run_scenario(scenario, "bullet").summary()
        assert summary["engine"] == "bullet" and summary["status"] == "completed"
    assert alone[0][1]["final_speed"] != alone[1][1]["final_speed"]
    assert batch.sweep_document(alone, "bullet")["engine"] == "bullet"
    with pytest.raises(ValueError, match="unknown engine 'chrono'"):
        run_sweep(settings, scenarios, engine="chrono")


def _dies_on_seed_2(scenario: Scenario, engine: str) -> dict:
    """A worker's job that kills its process on the run of seed 2 (module level: pickled)."""
    import os
    import signal as signals

    if scenario.sensors.seed == 2:
        os.kill(os.getpid(), signals.SIGKILL)
    return {"seed": scenario.sensors.seed}


def test_a_worker_that_dies_stops_the_sweep_with_one_error(monkeypatch) -> None:
    """A worker killed (or crashed in the engine's C code) must not leave the sweep waiting
    for its results forever: the other workers are stopped and the sweep says so."""
    monkeypatch.setattr(batch, "_engine_run_summary", _dies_on_seed_2)
    scenarios = [replace(shipped("accel_frozen_snow"), sensors=replace(
        shipped("accel_frozen_snow").sensors, seed=seed)) for seed in (1, 2, 3)]
    with pytest.raises(batch.WorkerProcessDied, match="ended without its results"):
        batch.run_sweep([{}] * 3, scenarios, workers=2, engine="bullet")


def test_an_interrupted_engine_run_stops_the_sweep(monkeypatch) -> None:
    """A run catches Ctrl-C to keep its rows; a sweep in one process must stop with it, not
    go on to the next run and exit as if done."""
    from stctv_bullet import runner
    from stctv_bullet.loop import RunInterrupted

    calls = []
    run_scenario = runner.run_scenario

    def interrupted(scenario: Scenario, engine: str):
        calls.append(scenario)
        result = run_scenario(replace(scenario, run=replace(scenario.run, duration=0.01)),
                              "analytic")
        return replace(result, status="interrupted", signal_number=15)

    monkeypatch.setattr(runner, "run_scenario", interrupted)
    scenarios = [shipped("accel_frozen_snow")] * 3
    with pytest.raises(RunInterrupted) as caught:
        batch.run_sweep([{}] * 3, scenarios, workers=1, engine="bullet")
    assert caught.value.signal_number == 15 and len(calls) == 1
