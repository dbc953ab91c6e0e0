"""The benchmark's pieces on a short run (the benchmark itself is not a test: no timings are
asserted, these machines are noisy)."""

from __future__ import annotations

import platform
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


def test_the_machine_names_its_processor(tmp_path, monkeypatch) -> None:
    from stctv_bullet.bench import cpu_model, machine

    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\n"
                       "processor\t: 1\nmodel name\t: AMD EPYC\n")
    assert cpu_model(cpuinfo) == "AMD EPYC"
    # No /proc, or no model name in it: the platform's word.
    monkeypatch.setattr(platform, "processor", lambda: "the platform's word")
    assert cpu_model(tmp_path / "missing") == "the platform's word"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\n")
    assert cpu_model(cpuinfo) == "the platform's word"
    assert set(machine()) == {"platform", "processor", "cpu_model", "cpus", "python"}
