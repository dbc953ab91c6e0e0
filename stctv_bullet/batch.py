"""Many runs of the analytic engine at once: parameter sweeps as numpy arrays.

:func:`run_batch` integrates N scenarios together, every state a numpy array of shape (N,), and
gives each run the summary that ``loop.run_closed_loop(s, AnalyticPlant(s), "analytic")`` gives
it alone (to rounding: see below). :func:`sweep` builds the Cartesian product of dotted-key
settings on a parsed scenario file and runs it: on the analytic engine as one batch, on the
PyBullet engine one run a combination; :func:`write_sweep_csv` writes one row per
combination. Both share their runs among processes through :func:`in_worker_processes`.

There is no second copy of the physics or of the controller here: the batch calls the very
functions the single run calls (``plants.analytic.integrate``, ``sensors.Encoder``,
``estimators.estimate_state``, ``controller.control_torque``, ``actuator.actuator_step``, ...),
which work on floats and on arrays alike. What differs from run to run is given to them as
"array dataclasses" (a :class:`~stctv_bullet.params.VehicleParams` whose ``mass`` is an array,
and so on): see :func:`stack_params`. Each run draws its noise from its own generator seeded
with its ``sensors.seed``, two standard normals per tick in the single run's order.

Agreement with single runs: bit for bit. The arithmetic is the same IEEE operations in the
same order on floats and on arrays; every transcendental function of a *parameter* is the same
scalar function (:func:`stctv_bullet.terrain.per_element`), and those of the *state* (``tanh``,
``expm1``) are numpy's on both paths (the math module's may differ from numpy's vectorised
kernels in the last bit, and in a chattering closed loop such a difference grows to the
percent). ``tests/test_batch.py`` checks the summaries and whole trajectories for equality,
on mixed runs.

Runs stop one by one: a braking run ends on the tick its vehicle comes to rest
(``va <= results.STOP_SPEED``), one that rolls backwards ends "rolled_back", and one whose
state goes non-finite ends "diverged", as alone; their state is frozen from then on while the
others go on.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
import multiprocessing
import os
import signal
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from . import __version__
from .actuator import Actuator, torque_step_max
from .controller import (
    ControlLaw,
    advance_layer,
    bound_torque,
    control_torque,
    law_sets_torque,
    non_finite_command,
    resolve_slip_target,
    traction_control_active,
)
from .estimators import (
    GroundSpeedFilter,
    believed_terrain,
    estimate_state,
    estimator_lanes,
)
from .loop import rolled_back
from .params import Scenario
from .plants.analytic import (
    PlantModel,
    integrate,
    non_finite_state,
    plant_forces,
    vehicle_acceleration,
)
from .results import (
    COLUMN_UNITS,
    IN_BAND_START,
    RATE_LIMIT_TOLERANCE,
    ROLLBACK_SPEED,
    STOP_SPEED,
    Announcer,
    atomic_write_text,
    format_number,
    json_text,
    settling_band,
    stopping_point,
)
from .results import METRIC_UNITS as RUN_METRIC_UNITS
from .scenario import (
    ScenarioError,
    apply_overrides,
    check_scenarios,
    scenario_from_dict,
    unread_by_engine,
)
from .sensors import (
    NOISE_BLOCK,
    Encoder,
    accelerometer_reading,
    noise_draws,
    noise_terms,
    radar_reading,
)
from .terrain import TerrainModel, _and_of, _any, _sum_of

__all__ = [
    "BATCH_COLUMNS",
    "MAX_SWEEP_RUNS",
    "METRIC_UNITS",
    "BatchResult",
    "available_cpus",
    "run_batch",
    "run_sweep",
    "stack_params",
    "sweep",
    "sweep_scenarios",
    "sweep_csv_text",
    "sweep_document",
    "sweep_document_path",
    "worker_count",
    "write_sweep_csv",
]

T = TypeVar("T")

#: The engine name the summaries carry (the batch runs the analytic plant only).
ENGINE = "analytic"

#: The columns of a sweep's CSV after the swept keys, in order, with their units: how a run
#: ended, its summary metrics (``results.METRIC_UNITS``) and why it ended early.
METRIC_UNITS: dict[str, str] = {"status": "", **RUN_METRIC_UNITS, "reason": ""}

#: The trajectory columns the batch produces: those of ``loop.run_closed_loop`` on the analytic
#: plant, which adds none (nor does the batch give ``[controller] per_side``'s four: on one
#: track they repeat ``torque`` and ``s``).
BATCH_COLUMNS = tuple(COLUMN_UNITS)


def _time_base(scenario: Scenario) -> tuple[float, float, float, bool, bool]:
    """What the runs of one integration share: ``scenario.duration``, ``scenario.dt``,
    ``scenario.control_rate``, ``sensors.ideal`` and whether the ground changes (runs are
    grouped by it)."""
    run = scenario.run
    return (run.duration, run.dt, run.control_rate, scenario.sensors.ideal,
            scenario.terrain_change is not None)


@dataclass
class BatchResult:
    """What a batch produced: one summary per scenario, in the order given.

    Attributes
    ----------
    scenarios : list of Scenario
        As given.
    summaries : list of dict
        Per run, the same keys and values as ``RunResult.summary()`` of the run alone.
    rows : ndarray of int
        Rows (control ticks) each run recorded.
    columns : dict of str to ndarray, optional
        With ``trajectories``: the kept columns of the trajectory table (names and units of
        ``results.COLUMN_UNITS``), each of shape (most rows, runs); NaN past a run's last row.
    units : dict of str to str
        Units of the kept columns.
    """

    scenarios: list[Scenario]
    summaries: list[dict[str, Any]]
    rows: np.ndarray
    columns: dict[str, np.ndarray] | None = None
    units: dict[str, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.scenarios)

    @property
    def status(self) -> list[str]:
        """How each run ended: "completed", "stopped", "rolled_back" or "diverged"."""
        return [s["status"] for s in self.summaries]

    def trajectory(self, index: int) -> dict[str, np.ndarray]:
        """The trajectory columns of one run (its own rows only).

        Raises
        ------
        ValueError
            When the batch was run without ``trajectories``.
        """
        if self.columns is None:
            raise ValueError("run_batch(..., trajectories=True) keeps the trajectories")
        rows = int(self.rows[index])
        return {name: data[:rows, index] for name, data in self.columns.items()}


def stack_params(instances: Sequence[T], skip: Sequence[str] = ()) -> T:
    """One "array dataclass" standing for several: fields that differ become arrays.

    A field equal in all instances keeps its value (a float stays a float, which numpy
    broadcasts); one that differs becomes an array of one value per instance (bool fields a
    bool array, numbers a float array). The physics functions only do arithmetic on the
    fields, so they then compute every run at once.

    Parameters
    ----------
    instances : sequence of dataclass instances
        All of one dataclass.
    skip : sequence of str
        Fields left as in the first instance (those the caller handles itself).

    Raises
    ------
    ValueError
        A field that differs and is neither a number nor a bool.
    """
    first = instances[0]
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(first):
        if f.name in skip:
            continue
        values = [getattr(x, f.name) for x in instances]
        if all(type(v) is type(values[0]) and v == values[0] for v in values):
            continue
        if all(isinstance(v, bool) for v in values):
            changes[f.name] = np.array(values, dtype=bool)
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            changes[f.name] = np.array(values, dtype=float)
        else:
            raise ValueError(f"{type(first).__name__}.{f.name} differs between runs and is "
                             f"not a number: {values[:3]!r}...")
    return dataclasses.replace(first, **changes)


def _as_lanes(value: Any, lanes: int) -> np.ndarray:
    """A float or an array of runs as a fresh float array of shape (lanes,)."""
    return np.array(np.broadcast_to(np.asarray(value, dtype=float), (lanes,)))


#: Fewest runs a worker process is given. A numpy call costs ~1 us whatever its length up to a
#: thousand lanes or so, so halving a batch's lanes saves little of a tick: on this project's
#: 2-core machine 1 000 runs of the 10 s benchmark took as long in two processes as in one,
#: and 4 000 ran at 760 runs/s in two against 515 in one.
MIN_RUNS_PER_WORKER = 1000


def available_cpus() -> int:
    """CPUs this process may run on (the default number of :func:`run_batch` workers)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def run_batch(
    scenarios: Sequence[Scenario],
    trajectories: bool | Sequence[str] = False,
    progress: Callable[[float], None] | None = None,
    workers: int | None = 1,
) -> BatchResult:
    """Run scenarios on the analytic engine together, as arrays; summarise each run.

    Scenarios of the same time base (``scenario.duration``, ``dt``, ``control_rate``),
    sensor kind (``sensors.ideal``) and with or without a ``[terrain_change]`` are integrated
    as one group; groups run one after the other. Everything else may differ from run to run:
    vehicle, terrain (and where a second ground begins and what it is), initial state, driver
    torque (driving and braking runs mixed), controller (on/off, gains, slip target or "peak",
    estimator), sensor parameters and seed.

    Parameters
    ----------
    scenarios : sequence of Scenario
        From files, dicts or Python: each is checked as a file is when it loads
        (:func:`~stctv_bullet.scenario.check_scenarios`) before any runs.
    trajectories : bool or sequence of str
        True keeps every column of every run's trajectory (:data:`BATCH_COLUMNS`; memory:
        8 bytes x 19 columns x ticks x runs, 1.5 GB for 1 000 runs of 10 s); a sequence of
        column names keeps those only; False none.
    progress : callable, optional
        Called with the simulated time (s) after each tick of each group (with workers: the
        slowest worker's, every 0.05 s).
    workers : int or None
        Processes to share the runs among, each integrating a contiguous slice of them (at
        least :data:`MIN_RUNS_PER_WORKER` runs each, so small batches stay in this process);
        None: :func:`available_cpus`. Forked, so only where the platform forks (Linux, macOS);
        elsewhere the runs stay in this process. A run computes the same bits whichever process
        or lanes it shares: every lane's arithmetic is its own.

    Returns
    -------
    BatchResult
        In the order of ``scenarios``.

    Raises
    ------
    ValueError
        No scenarios, an unknown column name, or fewer than one worker.
    ScenarioError
        A value a scenario file could not hold, in the first scenario that has one.
    """
    scenarios = list(scenarios)
    check_scenarios(scenarios)
    return _run_checked(scenarios, trajectories, progress, workers)


def _run_checked(scenarios: list[Scenario], trajectories: bool | Sequence[str],
                 progress: Callable[[float], None] | None, workers: int | None) -> BatchResult:
    """:func:`run_batch` of scenarios already checked (a sweep's, which
    :func:`sweep_scenarios` built through the file's checks)."""
    if not scenarios:
        raise ValueError("run_batch needs at least one scenario")
    if trajectories is True:
        names = list(BATCH_COLUMNS)
    elif trajectories is False:
        names = []
    else:
        names = list(trajectories)
        unknown = [n for n in names if n not in BATCH_COLUMNS]
        if unknown:
            raise ValueError(f"unknown trajectory column(s) {unknown}; allowed: "
                             + ", ".join(BATCH_COLUMNS))
    workers = worker_count(len(scenarios), workers)
    if workers > 1:
        return _run_in_workers(scenarios, names, progress, workers)
    return _run_here(scenarios, names, progress)


def worker_count(runs: int, workers: int | None = None,
                 runs_per_worker: int | None = None) -> int:
    """Processes :func:`run_batch` uses for ``runs`` runs when asked for ``workers`` (None: the
    CPUs): at least ``runs_per_worker`` runs each (None: a batch's
    :data:`MIN_RUNS_PER_WORKER`; 1 for runs on the engine, each a process's worth of work),
    and one where the platform cannot fork (Windows).

    Raises
    ------
    ValueError
        ``workers`` not a whole number >= 1 or None.
    """
    if workers is None:
        workers = available_cpus()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a whole number >= 1 or None, not {workers!r}")
    if "fork" not in multiprocessing.get_all_start_methods():
        return 1
    if runs_per_worker is None:
        runs_per_worker = MIN_RUNS_PER_WORKER  # read here: a test may lower it
    return max(1, min(workers, runs // runs_per_worker))


def _run_here(scenarios: list[Scenario], names: list[str],
              progress: Callable[[float], None] | None) -> BatchResult:
    """:func:`run_batch` in this process: the groups one after the other."""
    groups: dict[tuple, list[int]] = {}
    for index, scenario in enumerate(scenarios):
        groups.setdefault(_time_base(scenario), []).append(index)
    summaries: list[dict[str, Any]] = [{} for _ in scenarios]
    rows = np.zeros(len(scenarios), dtype=int)
    parts = []
    for indices in groups.values():
        group = _Group([scenarios[i] for i in indices], names)
        group.run(progress)
        for lane, index in enumerate(indices):
            summaries[index] = group.summary(lane)
            rows[index] = group.rows[lane]
        parts.append((indices, group.columns))
    return _batch_result(scenarios, summaries, rows, parts, names)


def _batch_result(scenarios: list[Scenario], summaries: list[dict[str, Any]], rows: np.ndarray,
                  parts: list[tuple[list[int], dict[str, np.ndarray] | None]],
                  names: list[str]) -> BatchResult:
    """The :class:`BatchResult` of runs whose tables came in ``parts`` (runs ``indices`` each)."""
    return BatchResult(scenarios, summaries, rows, _merge_columns(parts, rows, names),
                       {n: COLUMN_UNITS[n] for n in names})


def _merge_columns(parts: list[tuple[list[int], dict[str, np.ndarray] | None]], rows: np.ndarray,
                   names: list[str]) -> dict[str, np.ndarray] | None:
    """One table per column from the parts' tables (runs ``indices`` of each), NaN-padded."""
    if not names:
        return None
    if len(parts) == 1 and parts[0][0] == list(range(len(rows))):  # in order: no copy
        return parts[0][1]
    length = int(rows.max())
    columns = {n: np.full((length, len(rows)), np.nan) for n in names}
    for indices, data in parts:
        for n in names:
            columns[n][:len(data[n]), indices] = data[n]
    return columns


#: Each worker's simulated time (s), for the parent's progress: set by _worker_start.
_worker_clock: Any = None


class WorkerProcessDied(RuntimeError):
    """A worker process of a batch or a sweep ended without its results (killed, or crashed
    in the physics engine's C code); the others have been stopped."""


def in_worker_processes(calls: Sequence[tuple[Callable[..., Any], tuple]], workers: int,
                        clock: Any = None, waiting: Callable[[], None] | None = None,
                        finished: Callable[[int], None] | None = None) -> list[Any]:
    """Call each ``(function, args)`` in one of ``workers`` forked processes; results in order.

    fork: the workers need nothing re-imported or re-run (spawn would re-run the caller's
    script). The workers ignore Ctrl-C, which the caller handles; when anything goes wrong
    (an interrupt, an exception, a worker that dies) every worker is stopped before this
    returns or raises.

    Parameters
    ----------
    calls : sequence of (callable, tuple)
        Module-level functions and their arguments.
    workers : int
        Processes (>= 1).
    clock : shared array, optional
        Handed to every worker (:func:`_worker_start`), for progress reports.
    waiting : callable, optional
        Called about every 0.05 s while a result is awaited.
    finished : callable, optional
        Called with the number of results in hand after each one.

    Raises
    ------
    WorkerProcessDied
        A worker ended without its results.
    """
    context = multiprocessing.get_context("fork")
    executor = ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_start,
                                   initargs=(clock,))
    results: list[Any] = []
    try:
        futures = [executor.submit(function, *args) for function, args in calls]
        for future in futures:
            while True:
                try:
                    results.append(future.result(timeout=0.05))
                    break
                except TimeoutError:
                    if waiting is not None:
                        waiting()
            if finished is not None:
                finished(len(results))
    except BrokenProcessPool:
        _stop_workers(executor)
        raise WorkerProcessDied(
            f"a worker process ended without its results after {len(results)} of "
            f"{len(calls)} jobs (killed, or crashed in the engine); the others were stopped"
        ) from None
    except BaseException:
        _stop_workers(executor)
        raise
    executor.shutdown(wait=True)
    return results


def _stop_workers(executor: ProcessPoolExecutor) -> None:
    """End an executor's workers at once, then release it."""
    terminate = getattr(executor, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
    else:  # before 3.14 no public way: the executor's own table of its processes
        for process in list((getattr(executor, "_processes", None) or {}).values()):
            process.terminate()
    executor.shutdown(wait=True, cancel_futures=True)


def _worker_start(clock: Any) -> None:
    """Initialise a worker process: the parent alone handles Ctrl-C and termination."""
    global _worker_clock
    _worker_clock = clock
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not a handler inherited from the parent


def _worker_run(slot: int, scenarios: list[Scenario], names: list[str]) -> tuple:
    """One worker's slice of a batch: its summaries, rows and columns."""
    clock = _worker_clock

    def tick(t: float) -> None:
        clock[slot] = t

    result = _run_here(scenarios, names, tick)
    return result.summaries, result.rows, result.columns


def _run_in_workers(scenarios: list[Scenario], names: list[str],
                    progress: Callable[[float], None] | None, workers: int) -> BatchResult:
    """:func:`run_batch` over ``workers`` processes, a contiguous slice of the runs each."""
    bounds = [round(k * len(scenarios) / workers) for k in range(workers + 1)]
    slices = [list(range(a, b)) for a, b in zip(bounds[:-1], bounds[1:])]
    context = multiprocessing.get_context("fork")
    clock = context.RawArray("d", workers)

    def waiting() -> None:
        if progress is not None:
            progress(min(clock))

    outputs = in_worker_processes(
        [(_worker_run, (k, [scenarios[i] for i in indices], names))
         for k, indices in enumerate(slices)],
        workers, clock, waiting=waiting)
    summaries: list[dict[str, Any]] = []
    rows = np.concatenate([np.asarray(out[1], dtype=int) for out in outputs])
    for out in outputs:
        summaries.extend(out[0])
    parts = [(indices, out[2]) for indices, out in zip(slices, outputs)]
    return _batch_result(scenarios, summaries, rows, parts, names)


class _Group:
    """Runs of one time base integrated together (the batch's closed loop)."""

    def __init__(self, scenarios: list[Scenario], columns: list[str]) -> None:
        self.scenarios = scenarios
        self.names = columns
        n = self.lanes = len(scenarios)
        first = scenarios[0]
        run = first.run
        self.steps = run.steps_per_tick
        self.dt = run.dt
        self.period = run.control_period
        self.tick_time = run.tick_time
        self.ticks = run.ticks
        self.ideal = first.sensors.ideal
        self.vehicle = stack_params([s.vehicle for s in scenarios])
        self.terrain = stack_params([s.terrain for s in scenarios])
        changes = [s.terrain_change for s in scenarios]
        # The new ground stacked as the first is; its preset, a label that may differ from
        # run to run, is not physics (stack_params would refuse a string that differs).
        self.terrain_change = None if changes[0] is None else dataclasses.replace(
            stack_params(changes, skip=("terrain", "preset")),
            terrain=stack_params([change.terrain for change in changes]))
        # The controller's model of the ground: the plant's, or level for a run blind to its
        # slope.
        self.believed_terrain = stack_params([believed_terrain(s.controller, s.terrain)
                                              for s in scenarios])
        self.sensor_params = stack_params([s.sensors for s in scenarios], skip=("seed",))
        self.controller = stack_params([s.controller for s in scenarios],
                                       skip=("slip_target", "estimator"))
        self.initial = stack_params([s.initial for s in scenarios])
        self.driver_torque = stack_params([s.driver for s in scenarios], skip=("steps",)).torque
        # The runs' later demands ([driver] steps), in time order: (time, run, torque).
        self.demand_steps = sorted((time, lane, torque) for lane, s in enumerate(scenarios)
                                   for time, torque in s.driver.steps)
        # Run by run with the scalar function: "peak" is a golden-section search.
        self.slip_target = np.array([
            resolve_slip_target(s.controller, s.vehicle, s.terrain, s.driver.torque)
            for s in scenarios])
        self.estimator = estimator_lanes([s.controller.estimator for s in scenarios])
        self.braking = np.array([s.braking for s in scenarios])
        self.any_braking = bool(self.braking.any())
        # Results, filled by run().
        self.rows = np.zeros(n, dtype=int)
        self.status = ["completed"] * n
        self.reason = [""] * n
        self.columns: dict[str, np.ndarray] = {}

    # -- the loop ------------------------------------------------------------------------

    def run(self, progress: Callable[[float], None] | None) -> None:
        """Integrate all runs of the group to the end (or each to its stop)."""
        n = self.lanes
        period = self.period
        ticks = self.ticks
        vehicle = self.vehicle
        plant = PlantModel(vehicle, self.terrain, xp=np, terrain_change=self.terrain_change)
        terrain = TerrainModel(vehicle, self.believed_terrain, xp=np)
        law = ControlLaw(self.controller, vehicle, terrain, self.driver_torque, self.slip_target,
                         period, boundary_layer=True, xp=np)
        actuator = Actuator(self.controller.torque_max, self.controller.torque_rate_max, period,
                            _as_lanes(self.initial.torque, n))
        radius = vehicle.r
        mass = vehicle.mass
        phi = self.controller.phi0
        sensors = self.sensor_params
        noise = None
        # The estimator's filter runs with ideal sensors too (it estimates the offset).
        speed_filter = GroundSpeedFilter(sensors.speed_filter_time, period,
                                         _as_lanes(self.initial.va, n),
                                         terrain.grade_acceleration)
        if not self.ideal:
            encoder = Encoder(sensors.encoder_counts, sensors.encoder_min_window,
                              sensors.encoder_max_window, sensors.encoder_min_counts, period,
                              self.initial.vt / radius)
            block = min(NOISE_BLOCK, ticks + 1)  # memory: 16 bytes x runs x block
            noise = _NoiseBlocks([s.sensors.seed for s in self.scenarios], sensors, block,
                                 blocks=-(-(ticks + 1) // block))

        va = _as_lanes(self.initial.va, n)
        vt = _as_lanes(self.initial.vt, n)
        dist = np.zeros(n)
        angle = np.zeros(n)
        forces = plant_forces(va, vt, dist, plant)
        accel = vehicle_acceleration(forces, plant)

        stats = _Statistics(n, self.slip_target, self.tick_time, period,
                            torque_step_max(self.controller.torque_rate_max, period))
        store = {name: np.full((ticks + 1, n), np.nan) for name in self.names}
        active = np.ones(n, dtype=bool)
        all_active = True
        steps_done = 0
        demand_steps, next_step = self.demand_steps, 0
        demand = _as_lanes(self.driver_torque, n) if demand_steps else None
        try:
            with np.errstate(all="ignore"):  # frozen lanes may hold anything; results are checked
                for tick in range(ticks + 1):
                    t = self.tick_time(tick)
                    # Sensors, in the single run's order: draws, encoders, radar, accelerometer.
                    if self.ideal:
                        omega = vt / radius
                        ground_speed = va
                        accel_meas = accel
                        speed_filter.update(ground_speed, accel_meas)
                        va_est = ground_speed
                    else:
                        j = tick % block
                        if j == 0:
                            radar_noise, accel_error = noise.take()
                        omega = encoder.read(steps_done * self.dt, angle)
                        ground_speed = radar_reading(va, radar_noise[j],
                                                     sensors.radar_min_speed, np)
                        accel_meas = accelerometer_reading(accel, accel_error[j])
                        va_est = speed_filter.update(ground_speed, accel_meas)
                    # Controller and actuator, at this tick's demand (as the single run's
                    # DriverParams.torque_at: the last step at or before t).
                    if demand is not None:
                        reached = next_step
                        while next_step < len(demand_steps) and demand_steps[next_step][0] <= t:
                            _, lane, torque_now = demand_steps[next_step]
                            demand[lane] = torque_now
                            next_step += 1
                        if next_step != reached:
                            law.set_demand(demand.copy())
                    est = estimate_state(va_est, omega, omega, accel_meas - speed_filter.offset,
                                         radius, mass, terrain, self.estimator)
                    torque_law, s = control_torque(est, phi, law)
                    phi_row = phi
                    phi = advance_layer(phi, law)
                    law_on = traction_control_active(est.va, law)
                    command = bound_torque(torque_law, est.va, law, law_on)
                    controlled = law_sets_torque(command, law, law_on)
                    command_ok = math.isfinite(_sum_of(command, axis=None))
                    torque = actuator.apply(command)
                    # The row of this tick.
                    slip = forces[3]
                    record = None if all_active else active
                    stats.add(t, va, slip, dist, controlled, record, torque)
                    if store:
                        # The loop's row (loop.run_closed_loop), column by column.
                        row = {"t": t, "va": va, "vt": vt, "omega": vt / radius, "slip": slip,
                               "va_meas": est.va, "vt_meas": est.vt, "slip_meas": est.slip, "s": s,
                               "phi": phi_row, "torque_cmd": command, "torque": torque,
                               "traction": forces[0], "traction_est": est.traction,
                               "resistance": forces[1], "accel": accel, "accel_est": est.accel,
                               "distance": dist, "tc_active": controlled * 1.0}
                        for name, data in store.items():
                            data[tick] = row[name] if record is None else \
                                np.where(active, row[name], np.nan)
                    if not command_ok:  # a run whose command is NaN ends after its row
                        self._end_non_finite_commands(command, est, active, t)
                        all_active = False
                    if progress is not None:
                        progress(t)
                    if self.any_braking:
                        stopped = active & self.braking & (va <= STOP_SPEED)
                        if _any(stopped):
                            for lane in np.flatnonzero(stopped):
                                self.status[lane] = "stopped"
                            stats.stop(stopped)
                            active &= ~stopped
                            all_active = False
                    backwards = active & (va < -ROLLBACK_SPEED)
                    if _any(backwards):
                        self._end_rolled_back(backwards, active, t, va)
                        all_active = False
                    if tick == ticks or not _any(active):
                        break
                    # The plant over one control period.
                    drive = plant.drive_rate(torque)
                    holding = torque < 0.0
                    if not _any(holding):
                        holding = None  # no run brakes: skip the brake-lock test
                    new = integrate(va, vt, dist, angle, drive, holding, self.dt, self.steps,
                                    plant, forces)
                    steps_done += self.steps
                    # One sum screens all runs; a non-finite one is looked at run by run.
                    if not math.isfinite(_sum_of(new[0] + new[1] + new[2] + new[3], axis=None)):
                        self._diverge(new, active, steps_done)
                        all_active = False
                    if not all_active:
                        # Ended runs keep their last state.
                        new = tuple(np.where(active, x_new, x)
                                    for x_new, x in zip(new, (va, vt, dist, angle)))
                    va, vt, dist, angle = new
                    forces = plant_forces(va, vt, dist, plant)
                    accel = vehicle_acceleration(forces, plant)
        finally:
            if noise is not None:
                noise.close()  # the worker thread, even when interrupted
        self.rows = stats.rows
        self.stats = stats
        self.columns = {name: data[:int(stats.rows.max())] for name, data in store.items()}

    def _diverge(self, state: tuple[np.ndarray, ...], active: np.ndarray, steps: int) -> None:
        """End the runs whose state went non-finite, with the single run's message."""
        va, vt = state[0], state[1]
        finite = np.ones(self.lanes, dtype=bool)
        for x in state:
            finite &= np.isfinite(x)
        time = steps * self.dt
        self._end_runs(active & ~finite, active,
                       lambda lane: non_finite_state(time, float(va[lane]), float(vt[lane])))

    def _end_non_finite_commands(self, command: np.ndarray, est: Any, active: np.ndarray,
                                 time: float) -> None:
        """End the runs whose torque command is not finite (after their row), as alone."""
        va, accel, traction = (np.broadcast_to(x, command.shape)
                               for x in (est.va, est.accel, est.traction))
        self._end_runs(active & ~np.isfinite(command), active,
                       lambda lane: non_finite_command(time, float(va[lane]), float(accel[lane]),
                                                       float(traction[lane])))

    def _end_rolled_back(self, backwards: np.ndarray, active: np.ndarray, time: float,
                         va: np.ndarray) -> None:
        """End the runs rolling backwards (after their row), with the single run's status and
        message."""
        self._end_runs(backwards, active, lambda lane: rolled_back(time, float(va[lane])),
                       status="rolled_back")

    def _end_runs(self, bad: np.ndarray, active: np.ndarray,
                  error_of: Callable[[int], Exception], status: str = "diverged") -> None:
        """Mark the runs ``bad`` with ``status`` and the single run's error, and no longer
        active."""
        for lane in np.flatnonzero(bad):
            self.status[lane] = status
            self.reason[lane] = str(error_of(lane))
        active &= ~bad

    # -- the summaries ---------------------------------------------------------------------

    def summary(self, lane: int) -> dict[str, Any]:
        """The metrics of one run, as ``RunResult.summary()`` (``results.summarize``)."""
        scenario = self.scenarios[lane]
        summary = self.stats.summary(lane, scenario.braking)
        summary.update(
            scenario=scenario.name,
            engine=ENGINE,
            status=self.status[lane],
            interrupted=False,
            reason=self.reason[lane],
        )
        return summary


#: Draw the next block of noise in a worker thread (False: in the loop; the same numbers,
#: tested). Measured on this project's 2-core machine with 1 000 runs of the 10 s benchmark:
#: 250 runs/s threaded against 252 in the loop (medians of 4), so neither way pays.
_THREADED_NOISE = True


class _NoiseBlocks:
    """Each run's sensor noise, drawn block by block from its own generator, in its order.

    A block is ``block`` ticks of the two standard normals per tick of every run (filling a
    (block, 2) array draws the same sequence as ``block`` draws of two), turned into the
    radar's and the accelerometer's noise by :func:`sensors.noise_terms`. The next block is
    drawn in a worker thread while the loop uses the current one: numpy's generators release
    the GIL while they fill, and the draws (~20 ns a normal here) would otherwise take a tenth
    of the loop's time.

    Parameters
    ----------
    seeds : list of int
        One per run (``sensors.seed``).
    params : SensorParams
        Noise parameters (floats or per-run arrays).
    block : int
        Ticks per block.
    blocks : int
        Blocks the run needs (no block is drawn beyond them).
    """

    def __init__(self, seeds: list[int], params: Any, block: int, blocks: int) -> None:
        self._rngs = [np.random.default_rng(seed) for seed in seeds]
        self._params = params
        self._block = block
        self._left = blocks
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="stctv-noise")
        self._next: Future | None = self._submit()

    def _submit(self) -> Future | None:
        if self._left == 0:
            return None
        self._left -= 1
        if not _THREADED_NOISE:
            done: Future = Future()
            done.set_result(self._draw())
            return done
        return self._pool.submit(self._draw)

    def _draw(self) -> tuple[np.ndarray, np.ndarray]:
        draws = np.empty((len(self._rngs), self._block, 2))
        for lane, rng in enumerate(self._rngs):
            noise_draws(rng, self._block, out=draws[lane])
        # Rows of shape (runs,), contiguous: the loop reads one row per tick.
        return noise_terms(np.ascontiguousarray(draws[:, :, 0].T),
                           np.ascontiguousarray(draws[:, :, 1].T), self._params)

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        """The next block: radar noise (m/s) and accelerometer error (m/s^2), (block, runs)."""
        if self._next is None:
            raise RuntimeError("no noise block left")
        current = self._next.result()
        self._next = self._submit()
        return current

    def close(self) -> None:
        """Stop the worker (after the block it may be drawing)."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class _Statistics:
    """The metrics of ``results.summarize``, gathered tick by tick for all runs.

    They pick values out of the rows (first, last, largest, first after a last excursion) and
    so equal what ``summarize`` finds in the whole table; the stopping point is interpolated
    by ``results.stopping_point`` itself, from the two rows around the stop. A run that has
    ended keeps its last state (the loop freezes it), so its final speed and distance are
    simply the current ones, and its row time is ``tick_time(rows - 1)`` as in the loop.
    """

    def __init__(self, lanes: int, slip_target: np.ndarray,
                 tick_time: Callable[[int], float], period: float,
                 torque_step_max: np.ndarray) -> None:
        self.target = slip_target
        self.period = period
        self.limit = torque_step_max * RATE_LIMIT_TOLERANCE
        self.band = settling_band(slip_target)
        self.tick_time = tick_time
        self.rows = np.zeros(lanes, dtype=int)
        nan = np.full(lanes, np.nan)
        self.va, self.dist = nan.copy(), nan.copy()
        self.prev_va, self.prev_dist = nan.copy(), nan.copy()
        self.best_abs = np.full(lanes, -1.0)
        self.best_slip = nan.copy()
        self.end_slip = nan.copy()  # the last row's (an ended run's frozen state repeats it)
        # The same over the controlled rows only (controlled_max_slip).
        self.held_best_abs = np.full(lanes, -1.0)
        self.held_best_slip = nan.copy()
        # Settling over the controlled rows (results.settling_time):
        self.any_controlled = np.zeros(lanes, dtype=bool)
        self.first_controlled_t = nan.copy()
        self.final_slip = nan.copy()
        self.any_outside = np.zeros(lanes, dtype=bool)
        self.pending = np.zeros(lanes, dtype=bool)  # outside the band at the last controlled row
        self.settled_t = nan.copy()
        # Controlled rows from IN_BAND_START on, and those of them in the band (in_band_share).
        self.late_rows = np.zeros(lanes, dtype=np.int64)
        self.late_inside = np.zeros(lanes, dtype=np.int64)
        # Over the same rows, row by row as results.control_effort sums them: the squares of
        # the slip error and of the torque rate, and the rate-limited rows.
        self.error_squares = np.zeros(lanes)
        self.rate_squares = np.zeros(lanes)
        self.late_limited = np.zeros(lanes, dtype=np.int64)
        self.prev_torque = np.full(lanes, np.nan)
        self.all_controlled_once = False
        self.stop_time: dict[int, tuple[float | None, float | None]] = {}

    def _add_effort(self, slip: np.ndarray, torque: np.ndarray, rows: Any) -> None:
        """Fold one late row into the control-effort sums (``rows``: the lanes it counts for,
        None = all; the others add nothing, 0.0, which leaves a sum as it was)."""
        error = slip - self.target
        change = torque - self.prev_torque
        rate = change / self.period
        limited = np.abs(change) >= self.limit
        if rows is None:
            self.error_squares = self.error_squares + error * error
            self.rate_squares = self.rate_squares + rate * rate
            self.late_limited += limited
        else:
            self.error_squares = self.error_squares + np.where(rows, error * error, 0.0)
            self.rate_squares = self.rate_squares + np.where(rows, rate * rate, 0.0)
            self.late_limited += limited & rows

    def add(self, t: float, va: np.ndarray, slip: np.ndarray, dist: np.ndarray,
            controlled: Any, active: np.ndarray | None, torque: np.ndarray) -> None:
        """Fold in one row of every run (``active``: the runs still going, None = all;
        ``torque``: the row's, N m)."""
        # The state arrays are never changed in place, and an ended run's state is frozen:
        # keeping references is enough for the last and the previous row.
        self.prev_va, self.prev_dist = self.va, self.dist
        self.va, self.dist = va, dist
        self.end_slip = slip
        # Largest |slip|, its first row (np.argmax in summarize). An ended run's frozen slip
        # repeats its last row's and cannot be larger: no mask needed.
        size = np.abs(slip)
        larger = size > self.best_abs
        self.best_abs = np.maximum(size, self.best_abs)  # = where(larger, ...), cheaper
        self.best_slip = np.where(larger, slip, self.best_slip)
        outside = np.abs(slip - self.target) > self.band
        if active is None:
            self.rows += 1
            if controlled is True or (isinstance(controlled, np.ndarray)
                                      and _and_of(controlled, axis=None)):
                # Every run controlled on this row (the usual case): fewer operations.
                self.settled_t = np.where(self.pending & ~outside, t, self.settled_t)
                self.pending = outside
                self.any_outside |= outside
                if t >= IN_BAND_START:
                    self.late_rows += 1
                    self.late_inside += ~outside
                    self._add_effort(slip, torque, None)
                self.prev_torque = torque
                if not self.all_controlled_once:
                    self.first_controlled_t = np.where(self.any_controlled,
                                                       self.first_controlled_t, t)
                    self.any_controlled[:] = True
                    self.all_controlled_once = True
                self.final_slip = slip
                held_larger = size > self.held_best_abs
                self.held_best_abs = np.maximum(size, self.held_best_abs)
                self.held_best_slip = np.where(held_larger, slip, self.held_best_slip)
                return
        else:
            self.rows += active
            controlled = controlled & active
        inside = controlled & ~outside
        outside &= controlled
        if t >= IN_BAND_START:
            self.late_rows += controlled
            self.late_inside += inside
            self._add_effort(slip, torque, controlled)
        self.prev_torque = torque
        self.settled_t = np.where(inside & self.pending, t, self.settled_t)
        self.pending = (self.pending & ~inside) | outside
        self.any_outside |= outside
        self.first_controlled_t = np.where(controlled & ~self.any_controlled, t,
                                           self.first_controlled_t)
        self.any_controlled |= controlled
        self.final_slip = np.where(controlled, slip, self.final_slip)
        held_larger = controlled & (size > self.held_best_abs)
        self.held_best_abs = np.where(held_larger, size, self.held_best_abs)
        self.held_best_slip = np.where(held_larger, slip, self.held_best_slip)

    def stop(self, stopped: np.ndarray) -> None:
        """Record where the runs that stopped on this row came to rest."""
        for lane in np.flatnonzero(stopped):
            tick = int(self.rows[lane]) - 1
            if tick == 0:
                t = np.array([self.tick_time(tick)])
                va = np.array([self.va[lane]])
                dist = np.array([self.dist[lane]])
            else:
                t = np.array([self.tick_time(tick - 1), self.tick_time(tick)])
                va = np.array([self.prev_va[lane], self.va[lane]])
                dist = np.array([self.prev_dist[lane], self.dist[lane]])
            self.stop_time[int(lane)] = stopping_point(t, va, dist)

    def summary(self, lane: int, braking: bool) -> dict[str, Any]:
        """One run's metrics, keys and order as ``results.summarize``."""
        target = float(self.target[lane])
        late = int(self.late_rows[lane])
        if not self.any_controlled[lane]:
            settling = None
        elif not self.any_outside[lane]:
            settling = float(self.first_controlled_t[lane])
        elif self.pending[lane]:
            settling = None
        else:
            settling = float(self.settled_t[lane])
        summary: dict[str, Any] = {
            "duration": float(self.tick_time(int(self.rows[lane]) - 1)),
            "final_speed": float(self.va[lane]),
            "distance": float(self.dist[lane]),
            "max_slip": float(self.best_slip[lane]),
            "end_slip": float(self.end_slip[lane]),
            "slip_target": target,
            "settling_time": settling,
            "in_band_share": (int(self.late_inside[lane]) / late if late else None),
            "slip_error_rms": (math.sqrt(float(self.error_squares[lane]) / late)
                               if late else None),
            "torque_rate_rms": (math.sqrt(float(self.rate_squares[lane]) / late)
                                if late else None),
            "rate_limited_share": int(self.late_limited[lane]) / late if late else None,
            "final_slip": float(self.final_slip[lane]) if self.any_controlled[lane] else None,
            "controlled_max_slip": (float(self.held_best_slip[lane])
                                    if self.any_controlled[lane] else None),
        }
        if braking:
            stop_time, stop_distance = self.stop_time.get(lane, (None, None))
            summary["stop_time"] = stop_time
            summary["stop_distance"] = stop_distance
        return summary


# ------------------------------------------------------------------------------------------
# Sweeps
# ------------------------------------------------------------------------------------------


#: Most combinations one sweep may have. Every combination is built as a validated Scenario
#: before any run starts (~3.5 kB and ~1 ms each), and the batch then goes at ~300 runs/s on
#: this project's 2-core machine: 100 000 take ~350 MB and ~5 minutes of runs (after ~2 of
#: building). A grid beyond that is a typo far more often than a plan, and one of 1e9 would
#: fill the memory before the first run.
MAX_SWEEP_RUNS = 100_000


def sweep(
    base: Mapping[str, Any],
    grid: Mapping[str, Sequence[object]],
    source: str = "<sweep>",
    progress: Callable[[float], None] | None = None,
    workers: int | None = 1,
    engine: str = ENGINE,
) -> list[tuple[dict[str, object], dict[str, Any]]]:
    """Run the Cartesian product of dotted-key settings on a parsed scenario.

    Every combination is built as ``scenario_from_dict(apply_overrides(base, settings))`` and
    validated before any run starts, so a bad value stops the sweep with the same one-line
    :class:`~stctv_bullet.scenario.ScenarioError` as ``--set`` on a single run. Then they run
    (:func:`run_sweep`: on the analytic engine all in one :func:`run_batch`). The two steps
    are :func:`sweep_scenarios` and :func:`run_sweep`, for a caller with work to do between
    them (the command line makes its output folder only once every combination is valid).

    Order: the keys in the order of ``grid``, the last varying fastest (nested loops with the
    first key outermost), each key's values in the order given. So
    ``{"controller.eta": [8000, 16000], "sensors.seed": [1, 2, 3]}`` runs
    (8000, 1), (8000, 2), (8000, 3), (16000, 1), ...

    Parameters
    ----------
    base : mapping
        The parsed scenario file (``scenario.read_scenario_dict(path)``), not modified.
    grid : mapping of str to sequence
        ``"table.key"`` to the values to try, e.g. ``{"terrain.kw": [0.02, 0.25]}``.
    source : str
        Named in error messages and kept as each scenario's ``source`` (the file's path).
    progress, workers, engine :
        As for :func:`run_sweep`.

    Returns
    -------
    list of (dict, dict)
        Per combination: its settings (key to value) and its run's summary.

    Raises
    ------
    ScenarioError
        A key that is not ``table.key``, a key without values, more than
        :data:`MAX_SWEEP_RUNS` combinations, or a value not allowed.
    """
    settings, scenarios = sweep_scenarios(base, grid, source, engine)
    return run_sweep(settings, scenarios, progress=progress, workers=workers, engine=engine)


def sweep_scenarios(
    base: Mapping[str, Any],
    grid: Mapping[str, Sequence[object]],
    source: str = "<sweep>",
    engine: str = ENGINE,
) -> tuple[list[dict[str, object]], list[Scenario]]:
    """The combinations of a sweep and their validated scenarios, none of them run yet.

    Parameters
    ----------
    base, grid, source :
        As for :func:`sweep`, whose order the combinations have.
    engine : str
        The engine the sweep will run on, "analytic" or "bullet": ``[bullet]`` keys may be
        swept on "bullet" only.

    Returns
    -------
    settings : list of dict
        Per combination, its settings (key to value).
    scenarios : list of Scenario
        Per combination, ``scenario_from_dict(apply_overrides(base, settings))``.

    Raises
    ------
    ScenarioError
        As :func:`sweep`. The number of combinations is checked before any is built.
    """
    _check_engine(engine)
    keys = list(grid)
    value_lists = []
    for key in keys:
        values = grid[key]
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
            raise ScenarioError(source, f"sweep values of {key!r} must be a list, "
                                        f"not {type(values).__name__}")
        if len(values) == 0:
            raise ScenarioError(source, f"sweep key {key!r} has no values")
        unread = unread_by_engine(key, engine)
        if unread:  # the rows would be identical and say nothing
            raise ScenarioError(source, f"sweep key {key!r}: this sweep runs the {engine} "
                                        f"engine, {unread}")
        value_lists.append(list(values))
    combinations = math.prod(len(values) for values in value_lists)
    if combinations > MAX_SWEEP_RUNS:
        counts = " x ".join(str(len(values)) for values in value_lists)
        raise ScenarioError(source, f"the sweep grid has {combinations} combinations ({counts} "
                                    f"values); allowed: at most {MAX_SWEEP_RUNS} in one sweep")
    settings = [dict(zip(keys, combo)) for combo in itertools.product(*value_lists)]
    scenarios = [scenario_from_dict(apply_overrides(dict(base), combo), source)
                 for combo in settings]
    if engine == "bullet":
        from .plants.bullet.urdf import check_buildable

        for scenario in scenarios:
            check_buildable(scenario)
    return settings, scenarios


def run_sweep(
    settings: Sequence[dict[str, object]],
    scenarios: Sequence[Scenario],
    progress: Callable[[float], None] | None = None,
    workers: int | None = 1,
    engine: str = ENGINE,
) -> list[tuple[dict[str, object], dict[str, Any]]]:
    """Run the scenarios of :func:`sweep_scenarios`: on the analytic engine all in one
    :func:`run_batch`, on the PyBullet engine one run each.

    Parameters
    ----------
    settings, scenarios : sequence
        What :func:`sweep_scenarios` returns, one entry per combination.
    progress : callable, optional
        Analytic engine: as for :func:`run_batch` (the simulated time of the batch). Bullet:
        called with the number of runs finished.
    workers : int or None
        Processes to share the runs among (None: :func:`available_cpus`). Analytic: as for
        :func:`run_batch`. Bullet: up to one a run, each process running whole runs (forked,
        where the platform forks); a run gives the same result in any process.
    engine : str
        "analytic" or "bullet".

    Returns
    -------
    list of (dict, dict)
        As :func:`sweep`; the summaries are each run's ``RunResult.summary()``.

    Raises
    ------
    ValueError
        An unknown engine, or fewer than one worker.
    """
    _check_engine(engine)
    if engine == ENGINE:
        # Built by sweep_scenarios through the file's checks: not checked again (0.27 ms a set)
        result = _run_checked(list(scenarios), False, progress, workers)
        return list(zip(settings, result.summaries))
    return list(zip(settings, _engine_summaries(list(scenarios), engine, workers, progress)))


def _check_engine(engine: str) -> None:
    """Refuse an engine a sweep cannot run on (any of ``runner.ENGINES``)."""
    # Imported here: the runner pulls in the plots, which a batch does not need.
    from .runner import ENGINES

    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; allowed: {', '.join(ENGINES)}")


def _engine_run_summary(scenario: Scenario, engine: str) -> dict[str, Any]:
    """One scenario run alone on ``engine``: its summary (a worker's unit of work).

    Raises
    ------
    RunInterrupted
        The run was stopped by a signal: the sweep stops with it (a run catches the
        interrupt to keep its rows; a sweep has no row to keep).
    """
    from .runner import run_scenario  # here, as in _check_engine

    result = run_scenario(scenario, engine)
    result.raise_if_interrupted()
    return result.summary()


def _engine_summaries(scenarios: list[Scenario], engine: str, workers: int | None,
                      progress: Callable[[float], None] | None) -> list[dict[str, Any]]:
    """Each scenario run alone on ``engine``, shared among processes; summaries in order."""
    workers = worker_count(len(scenarios), workers, runs_per_worker=1)
    if workers <= 1:
        summaries: list[dict[str, Any]] = []
        for scenario in scenarios:
            summaries.append(_engine_run_summary(scenario, engine))
            if progress is not None:
                progress(len(summaries))
        return summaries
    return in_worker_processes([(_engine_run_summary, (scenario, engine))
                                for scenario in scenarios], workers, finished=progress)


def cell_text(value: object) -> str:
    """A setting or metric as a sweep writes it: empty for None, floats exact (``repr``),
    booleans as TOML writes them."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return format_number(value)
    return str(value)


def sweep_csv_text(rows: Sequence[tuple[Mapping[str, object], Mapping[str, Any]]],
                   checks_failed: Sequence[str] | None = None) -> str:
    """The CSV of a sweep: a header, one line per combination (nothing else, so that any CSV
    reader takes it; the units are in :func:`sweep_document`).

    Columns: the swept keys (in the order of the first combination), then :data:`METRIC_UNITS`
    (``stop_time`` and ``stop_distance`` are empty for driving runs, ``settling_time`` and
    ``final_slip`` when never settled or not controlled), then, given ``checks_failed`` (one
    text a row, "" for a row that passed every check), a ``checks_failed`` column.
    """
    keys = list(rows[0][0]) if rows else []
    metrics = list(METRIC_UNITS)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    extra = [] if checks_failed is None else ["checks_failed"]
    writer.writerow(keys + metrics + extra)
    for k, (settings, summary) in enumerate(rows):
        writer.writerow([cell_text(settings.get(key)) for key in keys]
                        + [cell_text(summary.get(m)) for m in metrics]
                        + ([] if checks_failed is None else [checks_failed[k]]))
    return out.getvalue()


def sweep_document(rows: Sequence[tuple[Mapping[str, object], Mapping[str, Any]]],
                   engine: str = ENGINE, scenario: str = "", source: str = "",
                   checks: Sequence[str] = (),
                   grid: Mapping[str, Sequence[object]] | None = None) -> dict[str, Any]:
    """What the sweep's table is (the JSON beside it, :func:`sweep_document_path`): the
    engine, the scenario and its file, the grid (each swept key with its values as given, in
    the table's order; by default the values the rows hold), the number of runs by status,
    the metrics' units, and the checks the ``checks_failed`` column holds."""
    if grid is None:
        keys = list(rows[0][0]) if rows else []
        grid = {key: list(dict.fromkeys(settings.get(key) for settings, _ in rows))
                for key in keys}
    statuses = Counter(summary["status"] for _, summary in rows)
    return {"table": "stctv-bullet sweep", "version": __version__, "engine": engine,
            "scenario": scenario, "source": source, "runs": len(rows),
            # a list: the file's keys are sorted, the grid's order is the table's
            "grid": [{"key": key, "values": list(values)} for key, values in grid.items()],
            "status": dict(sorted(statuses.items())), "units": dict(METRIC_UNITS),
            "checks": list(checks)}


def sweep_document_path(csv_path: str | Path) -> Path:
    """The JSON beside a sweep's CSV: ``.csv`` replaced by ``.json``, or ``.json`` added to
    a name without that suffix (``eta0.5`` -> ``eta0.5.json``, not ``eta0.json``)."""
    path = Path(csv_path)
    if path.suffix.lower() == ".csv":
        return path.with_suffix(".json")
    return path.with_name(path.name + ".json")


def write_sweep_csv(rows: Sequence[tuple[Mapping[str, object], Mapping[str, Any]]],
                    path: str | Path, engine: str = ENGINE,
                    checks_failed: Sequence[str] | None = None, *, scenario: str = "",
                    source: str = "", checks: Sequence[str] = (),
                    grid: Mapping[str, Sequence[object]] | None = None,
                    on_written: Callable[[Path], None] | None = None) -> Path:
    """Write :func:`sweep_csv_text` to ``path`` and :func:`sweep_document` beside it
    (:func:`sweep_document_path`), each atomically; return the CSV's path. A previous
    sweep's two files are removed first, so that a stop between the two never leaves one
    sweep's table beside another's document. ``on_written`` is called with each file once it
    is written (so that a stop between the two is told); if it fails itself (a closed
    stdout), the document is written first and its error raised then.

    Parameters
    ----------
    rows : sequence of (dict, dict)
        What :func:`sweep` returns.
    path : str or Path
        The CSV file; its folder must exist, and its suffix must not be ``.json``.
    engine : str
        The engine the rows were run on.
    checks_failed : sequence of str, optional
        Per row, the checks it failed (:func:`sweep_csv_text`).
    scenario, source, checks, grid :
        The swept scenario's name and file, the checks' texts and the grid as given, for the
        JSON (:func:`sweep_document`).
    """
    path = Path(path)
    if path.suffix.lower() == ".json":
        raise ValueError(f"{path}: a sweep's table is a CSV, beside which a .json says what it "
                         "is; give another suffix")
    document = sweep_document_path(path)
    done = Announcer(on_written)
    for stale in (path, document):
        stale.unlink(missing_ok=True)
    atomic_write_text(path, sweep_csv_text(rows, checks_failed))
    done(path)
    atomic_write_text(document,
                      json_text(sweep_document(rows, engine, scenario, source, checks, grid)))
    done(document)
    done.finish()
    return path
