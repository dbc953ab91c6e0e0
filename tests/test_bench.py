"""The benchmark's pieces on a short run (the benchmark itself is not a test: no timings are
asserted, these machines are noisy)."""

from __future__ import annotations

from dataclasses import replace

import pybullet
import pytest

from stctv_bullet.bench import bench_scenario, engine_figures

pytestmark = pytest.mark.bullet


def test_engine_figures_split_the_loop_and_restore_bullet() -> None:
    scenario = bench_scenario()
    scenario = replace(scenario, run=replace(scenario.run, duration=0.05))
    original = pybullet.stepSimulation
    figures = engine_figures(scenario, repeat=3)
    assert pybullet.stepSimulation is original
    # The wrapper saw Bullet's steps: the loop splits into two parts that both took time.
    assert figures["engine_step_us"] > 0.0 and figures["engine_python_us"] > 0.0
