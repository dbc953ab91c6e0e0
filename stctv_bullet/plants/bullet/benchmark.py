"""Real-time factor of the PyBullet plant: ``python -m stctv_bullet.plants.bullet.benchmark``.

A benchmark, not a test: it drives the default scenario from rest with 5 800 N m per sprocket
for ``--duration`` simulated seconds and prints the real-time factor (simulated / wall time) and
the CPU-time factor, best of ``--repeat`` runs (the machine is shared: the best run is the one
least disturbed by other processes).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from ...params import BulletParams, RunParams, Scenario
from .plant import BulletPlant

#: Drive torque per sprocket (N m): the paper's initial torque.
BENCH_TORQUE = 5_800.0


def real_time_factor(rate_hz: float, duration: float, iterations: int, repeat: int) -> tuple[float, float]:
    """Best (wall, CPU) real-time factors of ``repeat`` drives of ``duration`` s at ``rate_hz``."""
    dt = 1.0 / rate_hz
    scenario = dataclasses.replace(
        Scenario(),
        run=RunParams(duration=duration, dt=dt, control_rate=rate_hz),
        bullet=BulletParams(solver_iterations=iterations),
    )
    best_wall = best_cpu = 0.0
    steps = round(duration / dt)
    for _ in range(repeat):
        plant = BulletPlant(scenario)
        plant.reset()
        wall, cpu = time.perf_counter(), time.process_time()
        for _ in range(steps):
            plant.advance(BENCH_TORQUE, BENCH_TORQUE, 1)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        plant.close()
        best_wall = max(best_wall, duration / wall)
        best_cpu = max(best_cpu, duration / cpu)
    return best_wall, best_cpu


def main() -> None:  # pragma: no cover - a command
    """Print the real-time factors for the rates and solver iterations asked for."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated time (s)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--rates", type=float, nargs="+", default=[1000.0, 240.0], help="Hz")
    parser.add_argument("--iterations", type=int, nargs="+", default=[BulletParams().solver_iterations])
    args = parser.parse_args()
    for iterations in args.iterations:
        for rate in args.rates:
            wall, cpu = real_time_factor(rate, args.duration, iterations, args.repeat)
            print(f"{rate:6.0f} Hz, {iterations:3d} solver iterations: real-time factor {wall:.2f} (CPU {cpu:.2f})")


if __name__ == "__main__":  # pragma: no cover
    main()
