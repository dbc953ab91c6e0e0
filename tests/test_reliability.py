"""Failing well: signals, divergence, atomic outputs, numerics at the edges, long runs."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, shipped
from stctv_bullet import cli, runner
from stctv_bullet.loop import run_closed_loop
from stctv_bullet.params import TERRAIN_PRESETS, DriverParams, InitialState, RunParams
from stctv_bullet.plants.analytic import AnalyticPlant
from stctv_bullet.plants.base import PlantDivergence
from stctv_bullet.results import atomic_write_text, read_csv
from stctv_bullet.terrain import peak_slip
from test_analytic import energy_balance


def _start(out: Path, duration: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "stctv_bullet", "run", str(ROOT / "scenarios/accel_frozen_snow.toml"),
         "--engine", "analytic", "--out", str(out), "--set", f"scenario.duration={duration}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


# SIGINT arrives as KeyboardInterrupt, SIGTERM through the handler main() installs: the
# default command takes SIGTERM on a run and SIGINT on a sweep, the slow tests the other two.
@pytest.mark.parametrize("sig, status", [
    (signal.SIGTERM, 143), pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow)])
def test_signal_keeps_complete_rows_and_marks_the_summary(tmp_path: Path, sig: int,
                                                          status: int) -> None:
    out = tmp_path / "run"
    proc = _start(out, 600.0)
    # wait until the simulation runs (the output folder is prepared just before it starts)
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert out.exists(), "the run did not start within 60 s"
    time.sleep(1.5)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == (f"error: accel_frozen_snow [analytic] interrupted by "
                                            f"signal {int(sig)}; trajectory so far kept")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["status"] == "interrupted"
    lines = (out / "trajectory.csv").read_text().splitlines()
    width = len(lines[0].split(","))
    assert len(lines) > 100
    assert all(len(line.split(",")) == width for line in lines)
    cols = read_csv(out / "trajectory.csv")
    assert summary["rows"] == len(cols["t"])
    assert 0.0 < cols["t"][-1] < 600.0
    assert np.all(np.isfinite(cols["va"]))


def test_a_signal_while_the_files_are_written_names_what_was_written(
        tmp_path: Path, monkeypatch, capsys) -> None:
    """A signal after the run, while its figure is drawn: the data files are whole (the run
    completed, and its summary says so), the figure is not written, and the message says
    which files there are (those the ``wrote`` lines named)."""
    import stctv_bullet.plots

    def stopped(*args, **kwargs):
        raise cli.RunInterrupted(signal.SIGTERM)

    monkeypatch.setattr(stctv_bullet.plots, "plot_run", stopped)
    out = tmp_path / "run"
    status = cli.main(["run", "accel_frozen_snow", "--engine", "analytic", "--out", str(out),
                       "--set", "scenario.duration=0.2"])
    captured = capsys.readouterr()
    assert status == 128 + signal.SIGTERM
    assert captured.err.strip() == (
        f"error: interrupted by signal {int(signal.SIGTERM)}; the files written before it, if "
        "any, are listed above, each whole; no other was written")
    wrote = [line.removeprefix("wrote ") for line in captured.out.splitlines()
             if line.startswith("wrote ")]
    assert sorted(Path(name).name for name in wrote) == sorted(
        path.name for path in out.iterdir()) == ["scenario.toml", "summary.json",
                                                 "trajectory.csv"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["rows"] == len(
        read_csv(out / "trajectory.csv")["t"])


@pytest.mark.parametrize("command", [["terrain"], ["sweep", "--set", "controller.lam=4,8",
                                                  "--set", "scenario.duration=0.05"]])
def test_a_signal_between_two_files_leaves_the_wrote_lines_true(command: list[str],
                                                                tmp_path: Path, monkeypatch,
                                                                capsys) -> None:
    """terrain and sweep say each file as it lands: a stop before the JSON leaves the files
    the wrote lines name, and only those."""
    import stctv_bullet.batch

    real = cli.atomic_write_text

    def stop_at_json(path, text):
        if str(path).endswith(".json"):
            raise cli.RunInterrupted(signal.SIGTERM)
        return real(path, text)

    monkeypatch.setattr(cli, "atomic_write_text", stop_at_json)
    monkeypatch.setattr(stctv_bullet.batch, "atomic_write_text", stop_at_json)
    out = tmp_path / ("t" if command[0] == "terrain" else "s.csv")
    assert cli.main([*command, "--out", str(out)]) == 128 + signal.SIGTERM
    captured = capsys.readouterr()
    wrote = sorted(Path(line.removeprefix("wrote ").split(" (")[0]).name
                   for line in captured.out.splitlines() if line.startswith("wrote "))
    folder = out if command[0] == "terrain" else tmp_path
    assert wrote == sorted(path.name for path in folder.iterdir()) and wrote
    assert not any(name.endswith(".json") for name in wrote)


def _children(pid: int) -> list[int]:
    """Live child processes of ``pid`` (Linux /proc)."""
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(x) for x in path.read_text().split()] if path.exists() else []


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig, status", [
    (signal.SIGINT, 130), pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow)])
def test_a_signal_stops_a_sweep_and_its_worker_processes(tmp_path: Path, sig: int,
                                                         status: int) -> None:
    out = tmp_path / "sweep" / "s.csv"
    seeds = ",".join(str(k) for k in range(1, 2001))  # 2 000 sets: two workers where 2 CPUs
    proc = subprocess.Popen(
        [sys.executable, "-m", "stctv_bullet", "sweep", "accel_frozen_snow", "--workers", "2",
         "--set", f"sensors.seed={seeds}", "--set", "scenario.duration=60", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(_children(proc.pid)) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    workers = _children(proc.pid)
    assert len(workers) >= 2, "the sweep did not start its workers"
    time.sleep(0.5)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    for pid in workers:  # none left running
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()


class DivergingPlant(AnalyticPlant):
    """The paper's plant, made to fail its health check at t = 0.5 s."""

    def advance(self, torque_left: float, torque_right: float, steps: int):
        state = super().advance(torque_left, torque_right, steps)
        if state.t >= 0.5:
            raise PlantDivergence(state.t, "vt = nan (test)")
        return state


def test_divergence_keeps_the_trajectory_and_exits_3(tmp_path: Path, monkeypatch,
                                                     capsys) -> None:
    monkeypatch.setattr(runner, "make_plant", lambda engine, scenario, gui=False:
                        DivergingPlant(scenario))
    out = tmp_path / "div"
    assert cli.main(["run", "accel_frozen_snow", "--engine", "analytic", "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "diverged" in err and "t = 0.5" in err and "\n" not in err.strip()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "diverged" and "vt = nan" in summary["reason"]
    cols = read_csv(out / "trajectory.csv")
    assert cols["t"][-1] == pytest.approx(0.499, abs=1e-9)


def test_an_existing_result_is_never_half_overwritten(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "trajectory.csv"
    atomic_write_text(target, "old complete content\n")

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError):
        atomic_write_text(target, "new content that never lands\n" * 1000)
    assert target.read_text() == "old complete content\n"
    assert [p.name for p in tmp_path.iterdir()] == ["trajectory.csv"]


def _run(scenario):
    return run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")


def _finite(result) -> bool:
    return bool(np.all(np.isfinite(result.trajectory.data)))


def test_zero_driver_torque_stays_at_rest() -> None:
    scenario = shipped("accel_frozen_snow", ideal=False)
    scenario = replace(scenario, driver=DriverParams(torque=0.0),
                       initial=InitialState(torque=0.0), run=replace(scenario.run, duration=1.0))
    result = _run(scenario)
    assert _finite(result)
    assert np.all(result.trajectory.column("va") == 0.0)
    assert np.all(result.trajectory.column("torque") == 0.0)


def test_braking_from_rest_stops_at_once() -> None:
    scenario = shipped("brake_frozen_snow", ideal=False)
    scenario = replace(scenario, initial=InitialState(va=0.0, vt=0.0, torque=0.0))
    result = _run(scenario)
    assert result.status == "stopped" and len(result.trajectory) == 1
    summary = result.summary()
    assert summary["stop_time"] == 0.0 and summary["stop_distance"] == 0.0


def test_braking_run_ends_exactly_at_rest() -> None:
    result = _run(shipped("brake_frozen_snow", ideal=True))
    va = result.trajectory.column("va")
    assert result.status == "stopped"
    assert 0.0 <= va[-1] <= 0.05 and np.all(va[:-1] > 0.05)
    assert np.all(result.trajectory.column("vt") >= 0.0)


@pytest.mark.parametrize("preset", sorted(TERRAIN_PRESETS))
@pytest.mark.parametrize("name", ["accel_frozen_snow", "brake_frozen_snow"])
def test_peak_target_on_each_preset(preset: str, name: str) -> None:
    scenario = shipped(name, ideal=True)
    terrain = TERRAIN_PRESETS[preset]
    scenario = replace(scenario, terrain=terrain, terrain_preset=preset,
                       controller=replace(scenario.controller, slip_target="peak"))
    result = _run(scenario)
    assert _finite(result)
    peak = peak_slip(scenario.vehicle, terrain)
    assert abs(result.slip_target) == pytest.approx(peak)
    summary = result.summary()
    # Every run starts at slip 0, outside the band (a tenth of the stiff snow's 0.018): it
    # settles later, not at t = 0.
    assert summary["settling_time"] is not None and summary["settling_time"] > 0.0
    # Measured: the final slip within 5e-6 of the target, and after 1 s within 2.2 % of it.
    assert summary["final_slip"] == pytest.approx(result.slip_target, abs=1e-4)
    cols = result.trajectory.as_dict()
    late = result.controlled & (cols["t"] > 1.0)
    deviation = np.max(np.abs(cols["slip"][late] - result.slip_target))
    assert deviation <= 0.05 * abs(result.slip_target)


def test_terrain_too_weak_to_move_the_vehicle() -> None:
    """Snow with no cohesion and almost no friction: the tracks spin, the hull barely creeps."""
    scenario = shipped("accel_frozen_snow", ideal=False)
    weak = replace(scenario.terrain, c=0.0, phi_deg=0.01)
    for enabled in (True, False):
        s = replace(scenario, terrain=weak, run=replace(scenario.run, duration=2.0),
                    controller=replace(scenario.controller, enabled=enabled))
        result = _run(s)
        assert _finite(result)
        va = result.trajectory.column("va")
        assert np.max(va) < 0.01
        # the most the snow can give: W tan(0.01 deg) ~ 19 N
        assert np.max(np.abs(result.trajectory.column("traction"))) <= \
            s.vehicle.weight * math.tan(math.radians(0.01)) * 1.0001


@pytest.mark.slow
def test_long_analytic_run_memory_flat_and_energy_conserved() -> None:
    """300 s at 1 kHz: the memory in use does not grow with the run, the energy balance holds."""
    scenario = shipped("accel_frozen_snow", ideal=False)
    scenario = replace(scenario, run=RunParams(duration=300.0, dt=0.001, control_rate=1000.0))
    page = os.sysconf("SC_PAGE_SIZE")
    samples = []

    def resident_bytes() -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * page

    def progress(t: float) -> None:
        if round(t * 1000) % 30_000 == 0:
            samples.append(resident_bytes())

    result = run_closed_loop(scenario, AnalyticPlant(scenario), "analytic", progress=progress)
    assert result.status == "completed" and len(result.trajectory) == 300_001
    # The table is reserved at the start (300 001 rows x 19 columns x 8 B = 46 MB) and the OS
    # maps its pages as rows fill them; beyond that the resident memory must not grow: no
    # per-tick allocation is kept. Samples every 30 s, from 30 s to 300 s.
    assert len(samples) == 11
    row_bytes = result.trajectory.data.shape[1] * 8
    table_growth = (300_000 - 30_000) * row_bytes
    growth = samples[-1] - samples[1]
    assert growth < table_growth + 2_000_000, [s // 1000 for s in samples]
    work, balance = energy_balance(result.trajectory.as_dict(), scenario.vehicle)
    # Measured 3.6e-11 over 300 s (1.7e-8 over 5 s): a loss term left out of the balance,
    # the sprocket friction's ~1 % of the work, say, would be 1e4 times the bound.
    assert work == pytest.approx(balance, rel=1e-6)


@pytest.mark.slow
@pytest.mark.bullet
def test_long_engine_run_memory_flat_and_gears_hold() -> None:
    """120 s on the multibody (the acceleration held at its slip target, then cruising at the
    torque limit's speed): resident memory beyond the table does not grow, the gear
    constraints stay far inside their bound, all numbers finite."""
    from stctv_bullet.plants.bullet import BulletPlant

    scenario = shipped("accel_frozen_snow", ideal=False)
    scenario = replace(scenario, run=RunParams(duration=120.0, dt=0.001, control_rate=1000.0))
    page = os.sysconf("SC_PAGE_SIZE")
    samples = []

    def progress(t: float) -> None:
        if round(t * 1000) % 20_000 == 0:
            with open("/proc/self/statm") as f:
                samples.append(int(f.read().split()[1]) * page)

    plant = BulletPlant(scenario)
    try:
        result = run_closed_loop(scenario, plant, "bullet", progress=progress)
    finally:
        plant.close()
    assert result.status == "completed", result.reason
    assert np.all(np.isfinite(result.trajectory.data))
    assert len(samples) == 7
    row_bytes = result.trajectory.data.shape[1] * 8
    growth = samples[-1] - samples[1]
    assert growth < (120_000 - 20_000) * row_bytes + 2_000_000, [s // 1000 for s in samples]
    gear_error = result.trajectory.column("gear_error_max")
    t = result.trajectory.column("t")
    # Measured: 4.6e-7 rad at worst, in the first row (the bound that stops a run is 0.05
    # rad), below 5e-8 rad after 5 s.
    assert np.max(gear_error) < 1e-6
    # No drift: the worst error of the last 20 s is no larger than twice that of 20-40 s,
    # both long after the start (measured 3.9e-8 rad in the last 20 s).
    early = (t > 20.0) & (t <= 40.0)
    assert np.max(gear_error[t > 100.0]) <= 2.0 * np.max(gear_error[early])
