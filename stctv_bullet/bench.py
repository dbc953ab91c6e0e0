"""``stctv-bullet bench``: how fast both engines run, against the physics engine's own limit.

A benchmark, not a test (these machines are noisy): each figure is the median of several runs
in one process. The scenario is ``accel_frozen_snow`` lengthened to 10 s.

- ``analytic_s``: wall time (s) of the analytic run, writing its CSV included;
- ``engine_rtf``: simulated seconds per wall second of the PyBullet run at its default settings
  (building the world and settling on the suspension included);
- ``bare_step_rtf``: the same multibody, contacts and constraints stepped with only the
  sprocket torques (and the torsion bars' static preload) applied, nothing read back;
- ``overhead``: ``bare_step_rtf / engine_rtf`` (1.0 = the co-simulation costs nothing more);
- ``bare_step_us``, ``engine_step_us`` and ``engine_python_us``: microseconds a physics step,
  bare, and in the closed loop split into Bullet's ``stepSimulation`` and everything else (the
  co-simulation, sensors, controller and table). Bullet's step may cost more in the loop than
  bare: its solver works on a vehicle moving under the shear rather than one spinning its
  tracks in place (the engine runs and the bare runs are interleaved: :func:`engine_figures`);
- ``peak_rss_mb``: peak resident memory of a process that makes one engine run (MB);
- ``batch_runs_per_s``: analytic runs per second when many parameter sets run at once, as a
  sweep runs them (``batch_workers`` processes: ``batch.MIN_RUNS_PER_WORKER`` sets each at least).
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

from .batch import MAX_SWEEP_RUNS
from .params import Scenario
from .results import atomic_write_text

#: Scenario and simulated time of the benchmark.
BENCH_SCENARIO = "accel_frozen_snow"
BENCH_DURATION = 10.0

#: Sprocket torque of the bare stepping (N m): the paper's initial torque.
BARE_TORQUE = 5_800.0

#: Most runs a figure may be the median of, and most parameter sets of the batch figure (a
#: sweep's own bound: 10 million sets asked for 8 GB and did not end).
MAX_REPEAT = 100
MAX_BATCH_SETS = MAX_SWEEP_RUNS


def bench_scenario() -> Scenario:
    """``accel_frozen_snow`` with a 10 s duration."""
    from .scenario import load_scenario, find_scenario

    scenario = load_scenario(find_scenario(BENCH_SCENARIO))
    return replace(scenario, run=replace(scenario.run, duration=BENCH_DURATION))


class BenchmarkError(RuntimeError):
    """A run of the benchmark did not complete, so it makes no figure."""


def _timed_run(scenario: Scenario, engine: str) -> Any:
    """One run for a figure; a run stopped by a signal stops the benchmark (its time is no
    run's), and one that did not complete makes no figure."""
    from .runner import run_scenario

    result = run_scenario(scenario, engine)
    result.raise_if_interrupted()
    if result.status != "completed":
        raise BenchmarkError(f"the benchmark's {engine} run did not complete: {result.status}, "
                           f"{result.reason}")
    return result


def _median_time(action: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        action()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def analytic_seconds(scenario: Scenario, repeat: int) -> float:
    """Median wall time (s) of an analytic run with its CSV written."""
    with tempfile.TemporaryDirectory() as folder:
        target = Path(folder) / "trajectory.csv"

        def one() -> None:
            result = _timed_run(scenario, "analytic")
            atomic_write_text(target, result.trajectory.csv_text())

        return _median_time(one, repeat)


def engine_figures(scenario: Scenario, repeat: int) -> dict[str, float]:
    """``engine_rtf``, ``bare_step_rtf``, ``overhead`` and the step breakdown, from ``repeat``
    pairs of a closed-loop run and a bare run made one after the other.

    Interleaved, so that a slow spell of the machine (these shared machines have some: the bare
    step has been seen at 150 us and at 250 us on the same day) weighs on both sides of the
    ratio alike. Bullet's ``stepSimulation`` is timed inside the closed-loop runs (a wrapper
    costing ~0.2 us a step, 0.05 %); what is not in it is ``engine_python_us``, the build and
    settling of the world included, as in ``engine_rtf``.
    """
    from .plants.bullet import BulletPlant
    from .plants.bullet.engine_import import import_pybullet

    pybullet = import_pybullet()

    steps = round(scenario.run.duration / scenario.run.dt)
    engine_seconds = [0.0]
    step_simulation = pybullet.stepSimulation

    def timed_step(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return step_simulation(*args, **kwargs)
        finally:
            engine_seconds[0] += time.perf_counter() - start

    def bare_seconds() -> float:
        plant = BulletPlant(scenario)
        try:
            plant.reset()
            start = time.perf_counter()
            plant.step_bare(BARE_TORQUE, BARE_TORQUE, steps)
            return time.perf_counter() - start
        finally:
            plant.close()

    loop, in_bullet, bare = [], [], []
    for _ in range(repeat):
        pybullet.stepSimulation = timed_step  # the plant looks it up on the module every step
        try:
            engine_seconds[0] = 0.0
            start = time.perf_counter()
            _timed_run(scenario, "bullet")
            loop.append(time.perf_counter() - start)
            in_bullet.append(engine_seconds[0])
        finally:
            pybullet.stepSimulation = step_simulation
        bare.append(bare_seconds())
    duration = scenario.run.duration
    engine_rtf = duration / statistics.median(loop)
    bare_rtf = duration / statistics.median(bare)
    # The split of the median loop: the two parts add up to it.
    loop_s, bullet_s = statistics.median(loop), statistics.median(in_bullet)
    return {
        "engine_rtf": engine_rtf,
        "bare_step_rtf": bare_rtf,
        "overhead": bare_rtf / engine_rtf,
        "bare_step_us": statistics.median(bare) / steps * 1e6,
        "engine_step_us": bullet_s / steps * 1e6,
        "engine_python_us": (loop_s - bullet_s) / steps * 1e6,
    }


def engine_peak_rss_mb() -> float:
    """Peak resident memory (MB) of a fresh process that makes one 10 s engine run."""
    code = (
        "import resource\n"
        "from stctv_bullet.bench import bench_scenario\n"
        "from stctv_bullet.runner import run_scenario\n"
        "run_scenario(bench_scenario(), 'bullet')\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=600)
    return int(out.stdout.strip().splitlines()[-1]) / 1024.0  # Linux reports kB


def batch_runs_per_second(scenario: Scenario, sets: int, repeat: int,
                          workers: int | None = 1) -> float:
    """Analytic runs per second with ``sets`` parameter sets integrated at once (shared among
    ``workers`` processes: ``batch.run_batch``)."""
    from .batch import run_batch

    etas = [8_000.0 + 16_000.0 * k / max(sets - 1, 1) for k in range(sets)]
    scenarios = [replace(scenario, controller=replace(scenario.controller, eta=eta),
                         sensors=replace(scenario.sensors, seed=k + 1))
                 for k, eta in enumerate(etas)]
    return sets / _median_time(lambda: run_batch(scenarios, workers=workers), repeat)


def machine() -> dict[str, Any]:
    """What the numbers were measured on: two machines of one kind differ by 2x here (an
    Intel Xeon and an AMD EPYC, both with 2 cores), so the processor's name goes with them."""
    return {
        "platform": platform.platform(),
        "processor": platform.machine(),
        "cpu_model": cpu_model(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }


def cpu_model(cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """The processor's name as the system gives it (Linux: ``model name`` of
    ``/proc/cpuinfo``; elsewhere :func:`platform.processor`), ``""`` when unknown."""
    try:
        text = Path(cpuinfo).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return platform.processor()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name":
            return value.strip()
    return platform.processor()


def run_benchmark(repeat: int = 5, batch_sets: int = 1000,
                  report: Callable[[str], None] | None = None) -> dict[str, Any]:
    """All the figures of the module docstring, as a dict.

    Parameters
    ----------
    repeat : int
        Runs per figure (the engine figures use ``max(3, repeat // 2)``).
    batch_sets : int
        Parameter sets of the batch figure.
    report : callable, optional
        Called with a line of progress after each figure.
    """
    say = report or (lambda line: None)
    scenario = bench_scenario()
    engine_repeat = max(3, repeat // 2)
    out: dict[str, Any] = {"scenario": BENCH_SCENARIO, "duration_s": BENCH_DURATION,
                           "repeat": repeat, "machine": machine()}
    out["analytic_s"] = analytic_seconds(scenario, repeat)
    say(f"analytic_s {out['analytic_s']:.3f}")
    out.update(engine_figures(scenario, engine_repeat))
    say(f"engine_rtf {out['engine_rtf']:.2f}, bare_step_rtf {out['bare_step_rtf']:.2f}, "
        f"engine_step_us {out['engine_step_us']:.0f}, engine_python_us {out['engine_python_us']:.0f}")
    out["peak_rss_mb"] = engine_peak_rss_mb()
    say(f"peak_rss_mb {out['peak_rss_mb']:.0f}")
    out["batch_sets"] = batch_sets
    from .batch import worker_count

    # As a sweep runs them: shared among the CPUs when there are enough sets for it.
    out["batch_workers"] = worker_count(batch_sets)
    out["batch_runs_per_s"] = batch_runs_per_second(scenario, batch_sets, 3, workers=None)
    say(f"batch_runs_per_s {out['batch_runs_per_s']:.0f} ({out['batch_workers']} process(es))")
    return out
