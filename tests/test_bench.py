"""The benchmark's pieces on a short run (the benchmark itself is not a test: no timings are
asserted, these machines are noisy)."""

from __future__ import annotations

from dataclasses import replace

import pybullet
import pytest

from stctv_bullet.bench import bench_scenario, engine_figures

pytestmark = pytest.mark.bullet


def test_engine_figures_are_consistent_and_bullet_is_restored() -> None:
    scenario = bench_scenario()
    scenario = replace(scenario, run=replace(scenario.run, duration=0.05))
    original = pybullet.stepSimulation
    figures = engine_figures(scenario, repeat=1)
    assert pybullet.stepSimulation is original
    assert figures["overhead"] == figures["bare_step_rtf"] / figures["engine_rtf"]
    # one pair: the loop's time is its Bullet part plus the rest, per step
    step_s = scenario.run.dt
    loop_us = 1e6 * step_s / figures["engine_rtf"]
    assert abs(figures["engine_step_us"] + figures["engine_python_us"] - loop_us) < 1e-6 * loop_us
    assert abs(figures["bare_step_us"] - 1e6 * step_s / figures["bare_step_rtf"]) < 1e-9
    assert figures["engine_step_us"] > 0.0 and figures["engine_python_us"] > 0.0
