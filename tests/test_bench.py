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


@pytest.mark.parametrize("status, exit_status", [("interrupted", 143), ("diverged", 3)])
def test_a_benchmark_run_that_does_not_complete_stops_it_and_writes_nothing(
        tmp_path, monkeypatch, capsys, status: str, exit_status: int) -> None:
    """Ctrl-C or SIGTERM during a run stops the benchmark with its status (the run's
    interrupted time is no figure); a run that did not complete makes none either."""
    from stctv_bullet import runner
    from stctv_bullet.cli import main

    real = runner.run_scenario

    def cut_short(scenario, engine, **kwargs):
        short = replace(scenario, run=replace(scenario.run, duration=0.01))
        result = real(short, engine, **kwargs)
        result.status, result.reason = status, "stopped here"
        result.signal_number = 15 if status == "interrupted" else None
        return result

    monkeypatch.setattr(runner, "run_scenario", cut_short)
    out = tmp_path / "bench.json"
    assert main(["bench", "--repeat", "1", "--batch-sets", "2", "--out", str(out)]) == exit_status
    assert not out.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("error: interrupted by signal 15; the files written before it, if any, "
                       "are listed above, each whole; no other was written"
                       if status == "interrupted" else
                       "error: the benchmark's analytic run did not complete: diverged, stopped "
                       "here; nothing written")


@pytest.mark.parametrize("option, value, most", [("--batch-sets", "100001", "100000"),
                                                 ("--repeat", "101", "100")])
def test_the_benchmark_refuses_a_size_that_would_not_end(option, value, most, capsys) -> None:
    from stctv_bullet.cli import main

    assert main(["bench", option, value]) == 2
    assert capsys.readouterr().err.strip() == f"error: {option} must be at most {most}, not {value}"
