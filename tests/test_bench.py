"""The benchmark's pieces on a short run (the benchmark itself is not a test: no timings are
asserted, these machines are noisy)."""

from __future__ import annotations

from dataclasses import replace

import pybullet
import pytest

from stctv_bullet.bench import bench_scenario, engine_step_breakdown

pytestmark = pytest.mark.bullet


def test_step_breakdown_splits_the_run_and_restores_bullet() -> None:
    scenario = bench_scenario()
    scenario = replace(scenario, run=replace(scenario.run, duration=0.05))
    original = pybullet.stepSimulation
    engine_us, rest_us = engine_step_breakdown(scenario, repeat=1)
    assert pybullet.stepSimulation is original
    assert engine_us > 0.0 and rest_us > 0.0
