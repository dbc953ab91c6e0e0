"""The command line: outputs, units, errors, determinism across processes."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, analytic_run
from stctv_bullet import cli
from stctv_bullet.cli import main
from stctv_bullet.results import COLUMN_UNITS, read_csv

REQUIRED_COLUMNS = ["t", "va", "vt", "omega", "slip", "va_meas", "vt_meas", "slip_meas", "s",
                    "phi", "torque_cmd", "torque", "traction", "traction_est", "resistance"]


def run_cli(*args: str, cwd: Path | None = None,
            hash_seed: str = "0") -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONHASHSEED=hash_seed)
    return subprocess.run([sys.executable, "-m", "stctv_bullet", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=300)


def test_run_writes_trajectory_summary_and_plot(tmp_path: Path, capsys) -> None:
    out = tmp_path / "accel"
    assert main(["run", "accel_frozen_snow", "--engine", "analytic", "--out", str(out),
                 "--set", "scenario.duration=1.0"]) == 0
    printed = capsys.readouterr().out
    assert "final speed" in printed and "settling time" in printed
    cols = read_csv(out / "trajectory.csv")
    for name in REQUIRED_COLUMNS:
        assert name in cols
    assert len(cols["t"]) == 1001 and cols["t"][-1] == pytest.approx(1.0)
    # The times are the decimals they stand for: "0.009", not "0.009000000000000001".
    times = [line.split(",", 1)[0] for line in
             (out / "trajectory.csv").read_text().splitlines() if line[:1].isdigit()]
    assert times == [repr(k / 1000) for k in range(1001)]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == "analytic" and summary["scenario"] == "accel_frozen_snow"
    assert summary["version"] and summary["status"] == "completed"
    assert summary["interrupted"] is False
    for key in ("final_speed", "distance", "max_slip", "settling_time"):
        assert key in summary["metrics"] and key in summary["metric_units"]
    assert summary["columns"]["torque"]["unit"] == "N m"
    assert {k: v["unit"] for k, v in summary["columns"].items()} == COLUMN_UNITS
    assert summary["metrics"]["final_speed"] == pytest.approx(cols["va"][-1])
    png = (out / "plot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert not list(out.glob(".*tmp"))  # no temporary files left behind


def test_braking_summary_has_stopping_point(tmp_path: Path) -> None:
    out = tmp_path / "brake"
    assert main(["run", "brake_frozen_snow_no_tc", "--engine", "analytic", "--out", str(out),
                 "--set", "sensors.ideal=true"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "stopped"
    assert summary["metrics"]["stop_distance"] == pytest.approx(37.0, rel=0.01)
    assert summary["metric_units"]["stop_time"] == "s"


def test_terrain_curve(tmp_path: Path, capsys) -> None:
    assert main(["terrain", "frozen_snow", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "steepest grade at the peak slip: 16.2 deg at 1 m/s, 17.7 deg with no resistance" \
        in out  # terrain.steepest_grade, against its closed form in test_grade.py
    data = np.loadtxt(tmp_path / "terrain.csv", delimiter=",", skiprows=1)
    slip, ratio = data[:, 0], data[:, 1]
    assert slip[np.argmax(ratio)] == pytest.approx(0.2, abs=0.005)
    assert ratio.max() == pytest.approx(0.318, abs=1e-3)
    np.testing.assert_allclose(ratio, -ratio[::-1], atol=1e-15)
    assert (tmp_path / "terrain.png").stat().st_size > 10_000


def _terrain_output(folder: Path) -> tuple[dict[str, np.ndarray], dict]:
    table = np.genfromtxt(folder / "terrain.csv", delimiter=",", names=True)
    columns = {name: table[name] for name in table.dtype.names}
    return columns, json.loads((folder / "terrain.json").read_text())


def test_terrain_curves_of_several_grounds_are_each_ground_alone(tmp_path: Path,
                                                                monkeypatch) -> None:
    """Two presets in one table: each one's columns are its own curve's, bit for bit, and the
    JSON's figures are the curve's (the peak above every tabled point, its ratio at slip 1 the
    table's last row)."""
    assert main(["terrain", "snow_literature", "--out", str(tmp_path / "alone")]) == 0
    assert main(["terrain", "frozen_snow", "snow_literature", "--out", str(tmp_path / "both")]) == 0
    alone, _ = _terrain_output(tmp_path / "alone")
    both, document = _terrain_output(tmp_path / "both")
    # into the same folder with a closed stdout: every file is the new command's, none the last
    with monkeypatch.context() as patch:
        def closed(_: object) -> None:
            raise BrokenPipeError

        patch.setattr(cli, "_say_written", closed)
        assert main(["terrain", "frozen_snow", "--out", str(tmp_path / "both")]) != 0
    columns, again = _terrain_output(tmp_path / "both")
    assert [entry["label"] for entry in again["grounds"]] == ["frozen_snow"]
    assert list(columns) == ["slip", "traction_ratio", "traction"]
    assert list(both) == ["slip", "traction_ratio_1", "traction_1", "traction_ratio_2", "traction_2"]
    np.testing.assert_array_equal(both["traction_ratio_2"], alone["traction_ratio"])
    np.testing.assert_array_equal(both["traction_2"], alone["traction"])
    for k, entry in enumerate(document["grounds"], start=1):
        assert entry["columns"] == [f"traction_ratio_{k}", f"traction_{k}"]
        ratio = both[f"traction_ratio_{k}"]
        assert entry["peak_traction_ratio"] >= ratio.max()
        assert entry["traction_ratio_at_full_slip"] == ratio[-1]
        assert entry["slip_target"] is None and entry["share_of_peak_at_target"] is None
    # Wong's law peaks where i L / Kw takes one value set by Kr alone, so a stiffer snow of the
    # same strength peaks at a smaller slip with the same traction.
    frozen, literature = document["grounds"]
    assert literature["peak_slip"] < 0.1 * frozen["peak_slip"]
    assert literature["peak_traction_ratio"] == pytest.approx(frozen["peak_traction_ratio"],
                                                              rel=1e-9)


def test_terrain_curves_of_a_scenario_with_a_change_and_its_target(tmp_path: Path, capsys) -> None:
    """A scenario gives its ground under its own vehicle, its second ground, and its slip
    target's share of each peak; ``--set`` changes it as on run; on a slope the traction is
    the law's at M g cos(grade), over W = M g."""
    from stctv_bullet.params import TERRAIN_PRESETS, VEHICLE_PRESETS
    from stctv_bullet.terrain import tractive_force

    assert main(["terrain", "accel_frozen_snow", "--out", str(tmp_path), "--set",
                 "terrain_change.distance=3", "--set", 'terrain_change.preset="snow_literature"',
                 "--set", "vehicle.mass=12000", "--set", "terrain.grade_deg=10"]) == 0
    out = capsys.readouterr().out
    columns, document = _terrain_output(tmp_path)
    first, second = document["grounds"]
    assert (first["label"], second["label"]) == (
        "accel_frozen_snow: frozen_snow", "accel_frozen_snow, new ground: snow_literature")
    assert (first["new_ground"], second["new_ground"]) == (False, True)
    vehicle = dataclasses.replace(VEHICLE_PRESETS["m113"], mass=12000.0)
    for entry, preset, k in ((first, "frozen_snow", 1), (second, "snow_literature", 2)):
        ground = dataclasses.replace(TERRAIN_PRESETS[preset], grade_deg=10.0)
        load = vehicle.weight * math.cos(math.radians(10.0))
        assert entry["normal_load"] == pytest.approx(load, rel=1e-15)
        np.testing.assert_allclose(columns[f"traction_{k}"],
                                   tractive_force(columns["slip"], load, vehicle, ground),
                                   rtol=1e-15)
        np.testing.assert_allclose(columns[f"traction_ratio_{k}"] * vehicle.weight,
                                   columns[f"traction_{k}"], rtol=1e-15)
        at_target = tractive_force(0.2, load, vehicle, ground) / vehicle.weight
        assert entry["slip_target"] == 0.2  # the controller's, on both grounds
        assert entry["traction_ratio_at_target"] == pytest.approx(at_target, rel=1e-15)
        assert entry["share_of_peak_at_target"] == pytest.approx(
            at_target / entry["peak_traction_ratio"], rel=1e-15)
    # frozen snow's target is at its peak; the literature snow's peak is at 0.018
    assert first["share_of_peak_at_target"] == pytest.approx(1.0, abs=1e-5)
    assert second["share_of_peak_at_target"] < 0.85
    assert "at the slip target 0.2: H/W" in out and "% of the peak" in out
    assert "the ground's own grade, 10 deg, is within what the peak climbs at 1 m/s" in out
    assert main(["terrain", "accel_frozen_snow", "--set", "terrain.grade_deg=20",
                 "--out", str(tmp_path / "steep")]) == 0
    assert "own grade, 20 deg, is steeper than the peak climbs" in capsys.readouterr().out
    assert main(["terrain", "accel_frozen_snow", "--set", "controller.lam=4", "--set",
                 "controller.slip_target=0.1", "--out", str(tmp_path / "lam")]) == 0
    err = capsys.readouterr().err
    assert "note: --set controller.lam changes no traction curve" in err
    assert "slip_target" not in err


def test_terrain_of_a_braking_scenario_takes_its_negative_target(tmp_path: Path) -> None:
    assert main(["terrain", "brake_frozen_snow", "--out", str(tmp_path)]) == 0
    _, document = _terrain_output(tmp_path)
    (entry,) = document["grounds"]
    assert entry["slip_target"] == -0.2 and entry["traction_ratio_at_target"] < 0.0
    # H is odd in slip: braking at -0.2 gets the share driving at 0.2 gets
    assert entry["share_of_peak_at_target"] == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("args, words", [
    (["terrain", "mud"], ["mud is no terrain preset", "frozen_snow, snow_literature",
                          "accel_frozen_snow"]),
    (["terrain", "--set", "terrain.kw=0.1"], ["--set changes a scenario", "none is given"]),
    (["terrain", "accel_frozen_snow", "--set", "terrain.kw=-1"],
     ["[terrain] kw", "(from --set 'terrain.kw=-1')"]),
])
def test_terrain_bad_input_is_one_line(args: list[str], words: list[str], tmp_path: Path,
                                       capsys) -> None:
    assert main([*args, "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and all(word in err for word in words), err
    assert not (tmp_path / "t").exists()


def test_list(capsys) -> None:
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("accel_frozen_snow", "brake_frozen_snow_no_tc", "snow_literature", "m113"):
        assert name in out


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "no_such_scenario"], ["no_such_scenario"]),
        (["run", "accel_frozen_snow", "--set", "controller.etta=3"], ["etta", "eta"]),
        (["run", "accel_frozen_snow", "--set", "scenario.dt=0.0007"], ["dt"]),
        (["run", "accel_frozen_snow", "--set", "controller.slip_target=-0.2"], ["slip_target"]),
        (["run", "accel_frozen_snow", "--set", "nonsense"], ["table.key=value"]),
        (["run", "accel_frozen_snow", "--set", "eta=8000"], ["'eta=8000'", "table.key=value"]),
        (["run", "--gui", "--engine", "analytic"], ["--gui", "--engine bullet"]),
        (["terrain", "mud"], ["mud", "frozen_snow"]),
        # a key given twice: one of the two values would be dropped without a word
        (["run", "--set", "controller.lam=4", "--set", "controller.lam=16"],
         ["controller.lam given twice"]),
        # as sweep: no [bullet] setting changes the analytic engine
        (["run", "--engine", "analytic", "--set", "bullet.solver_iterations=20"],
         ["bullet.solver_iterations", "analytic engine", "--engine bullet"]),
        # argparse's own errors are one line too, naming the command's --help
        (["run", "--engine", "foo"], ["stctv-bullet run", "invalid choice: 'foo'",
                                      "stctv-bullet run --help"]),
        (["run", ""], ["the scenario is empty"]),
        (["run", os.devnull], [f"{os.devnull}: is not a regular file"]),
        # the target contradicts the demand the --set made: that --set is named
        (["run", "--set", "driver.torque=-5000"],
         ["slip_target", "braking demand", "(from --set 'driver.torque=-5000')"]),
        # a path with a line break in it: the break shown as \n, the message on one line
        (["plot", "no\nsuch"], ["no\\nsuch: no such file or folder"]),
        (["bench", "--out", "a\nb/"], ["--out a\\nb/: ends with a slash"]),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: list[str], words: list[str], tmp_path: Path,
                                          capsys) -> None:
    out = tmp_path / "never"
    assert main([*args, "--out", str(out)] if args[0] == "run" else args) == 2
    assert_one_error_line(capsys.readouterr().err, *words)
    assert not out.exists()  # nothing written


def test_a_commands_own_usage_errors_are_one_line(capsys) -> None:
    assert main(["frob"]) == 2
    assert_one_error_line(capsys.readouterr().err, "invalid choice: 'frob'", "stctv-bullet --help")


def test_sweep_values_split_at_top_level_commas_only() -> None:
    """An array (a sensor position) or a quoted string with a comma is one swept value."""
    from stctv_bullet.cli import parse_sweep_assignment

    assert parse_sweep_assignment("bullet.speed_sensor_position=[0, 0, 1],[1,0,1]") == (
        "bullet.speed_sensor_position", [[0, 0, 1], [1, 0, 1]])
    assert parse_sweep_assignment('scenario.description="a, b", "c"') == (
        "scenario.description", ["a, b", "c"])
    assert parse_sweep_assignment("controller.lam=4,8,16") == ("controller.lam", [4, 8, 16])


def test_plot_names_the_file_it_could_not_write(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    assert main(["run", "--engine", "analytic", "--set", "scenario.duration=0.1",
                 "--out", str(run)]) == 0
    capsys.readouterr()
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["plot", str(run), "--out", str(blocker / "x.png")]) == 2
    assert_one_error_line(capsys.readouterr().err,
                          f"{blocker}: is a file, where a folder is needed to write "
                          f"{blocker / 'x.png'}")


def test_unwritable_output_folder_fails_before_running(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["run", "accel_frozen_snow", "--engine", "analytic",
                 "--out", str(blocker / "sub")]) == 2
    assert_one_error_line(capsys.readouterr().err, str(blocker), "is a file, where a folder is needed")


def test_a_file_in_the_place_of_a_run_folder_of_compare_is_named_with_what_goes_in_it(
        tmp_path: Path, capsys) -> None:
    out = tmp_path / "c"
    out.mkdir()
    (out / "analytic").write_text("not a folder")
    assert main(["compare", "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: {out / 'analytic'}: is a file, where a folder is needed to write "
        f"{out / 'analytic' / 'trajectory.csv'}")
    assert sorted(p.name for p in out.iterdir()) == ["analytic"]


# The engine's run by default (the engine issue's criterion); the analytic one with the slow
# tests, its bytes also compared within a process by the batch and sweep tests.
@pytest.mark.parametrize("engine", [pytest.param("analytic", marks=pytest.mark.slow),
                                    pytest.param("bullet", marks=pytest.mark.bullet)])
def test_same_input_same_bytes_in_separate_processes(tmp_path: Path, engine: str) -> None:
    """Two processes with different string-hash seeds: nothing written may depend on the order
    of a set or on an address."""
    scenario = str(ROOT / "scenarios" / "accel_frozen_snow.toml")
    outputs = []
    for k in range(2):
        cwd = tmp_path / f"cwd{k}"
        cwd.mkdir()
        proc = run_cli("run", scenario, "--engine", engine, "--out", "res",
                       "--set", "scenario.duration=1.0", cwd=cwd, hash_seed=str(k + 1))
        assert proc.returncode == 0, proc.stderr
        outputs.append({name: (cwd / "res" / name).read_bytes()
                        for name in ("trajectory.csv", "summary.json", "scenario.toml",
                                     "plot.png")})
    assert outputs[0] == outputs[1]


@pytest.mark.parametrize("engine, setting", [
    ("analytic", "terrain.kw=0.1"),
    pytest.param("bullet", "bullet.contact_pressure='uniform'",
                 marks=[pytest.mark.bullet, pytest.mark.slow])])
def test_a_results_folder_says_what_was_run_and_runs_it_again(tmp_path: Path, capsys,
                                                               engine: str, setting: str) -> None:
    """The overrides of --set are in the folder's scenario.toml, and a run of that file gives
    the same trajectory, byte for byte, and the same numbers."""
    first, again = tmp_path / "first", tmp_path / "again"
    assert main(["run", "accel_frozen_snow", "--engine", engine, "--out", str(first),
                 "--set", "scenario.duration=0.3", "--set", "controller.eta=8000",
                 "--set", setting]) == 0
    written = tomllib.loads((first / "scenario.toml").read_text())
    key, _, value = setting.partition("=")
    table, name = key.split(".")
    assert written[table][name] == tomllib.loads(f"v = {value}")["v"]
    assert written["controller"]["eta"] == 8000.0 and written["scenario"]["duration"] == 0.3
    assert written["scenario"]["name"] == "accel_frozen_snow"
    assert main(["run", str(first / "scenario.toml"), "--engine", engine,
                 "--out", str(again)]) == 0
    assert (again / "trajectory.csv").read_bytes() == (first / "trajectory.csv").read_bytes()
    summaries = [json.loads((out / "summary.json").read_text()) for out in (first, again)]
    assert summaries[0]["metrics"] == summaries[1]["metrics"]
    assert [s["source"] for s in summaries] == ["accel_frozen_snow.toml", "scenario.toml"]
    # the ground is named with what --set changed of its preset, printed and in the summary
    ground = "frozen_snow (kw 0.1)" if engine == "analytic" else "frozen_snow"
    assert [s["ground"] for s in summaries] == [ground, ground]
    printed = capsys.readouterr().out
    assert re.search(rf"^  ground +{re.escape(ground)} *$", printed, re.MULTILINE), printed
    # the file says where it came from and how to run it
    header = (first / "scenario.toml").read_text().split("\n[", 1)[0]
    assert "From accel_frozen_snow.toml" in header and f"--engine {engine}" in header
    capsys.readouterr()


@pytest.mark.bullet
def test_an_engine_run_keeps_standard_error_for_its_own_messages(tmp_path: Path) -> None:
    """pybullet's import-time line ("pybullet build time: ...") is dropped: a clean run
    writes nothing there, and a run the health check stops writes its one line."""
    proc = run_cli("run", "--engine", "bullet", "--out", "res", "--set", "scenario.duration=0.05",
                   cwd=tmp_path)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    proc = run_cli("run", "--engine", "bullet", "--out", "res", "--set", "scenario.duration=0.05",
                   "--set", "bullet.gear_error_max=1e-12", cwd=tmp_path)
    assert proc.returncode == 3
    assert_one_error_line(proc.stderr, "diverged", "gear-constraint error", "> 1e-12 rad")


def test_gui_without_a_display_is_a_clear_error(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    out = tmp_path / "gui"
    assert main(["run", "--gui", "--out", str(out)]) == 2
    assert "display" in capsys.readouterr().err
    assert not out.exists()


def test_sweep_writes_one_row_per_combination_equal_to_single_runs(tmp_path: Path) -> None:
    out = tmp_path / "sweep.csv"
    assert main(["sweep", "accel_frozen_snow", "--set", "controller.lam=4,16",
                 "--set", "sensors.seed=1,2,3", "--set", "scenario.duration=1.0",
                 "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    header = lines[0].split(",")
    assert header[:3] == ["controller.lam", "sensors.seed", "scenario.duration"]
    rows = [dict(zip(header, line.split(","))) for line in lines[1:]]
    assert len(rows) == 6
    assert [(r["controller.lam"], r["sensors.seed"]) for r in rows] == [
        ("4", "1"), ("4", "2"), ("4", "3"), ("16", "1"), ("16", "2"), ("16", "3")]
    # the same combination as a single run
    single = tmp_path / "single"
    assert main(["run", "accel_frozen_snow", "--engine", "analytic", "--out", str(single),
                 "--set", "controller.lam=16", "--set", "sensors.seed=2",
                 "--set", "scenario.duration=1.0"]) == 0
    summary = json.loads((single / "summary.json").read_text())["metrics"]
    assert float(rows[4]["final_speed"]) == summary["final_speed"]
    assert float(rows[4]["distance"]) == summary["distance"]


@pytest.mark.parametrize("args, words", [
    (["--set", "controller.lam=4,-1"], ["lam", ">= 0"]),
    (["--set", "controller.lam"], ["table.key=v1,v2"]),
    (["--set", "lam=4,8"], ["'lam=4,8'", "table.key=v1,v2"]),
    (["--set", "controller.lam= "], ["table.key=v1,v2"]),
    ([], ["--set"]),
    (["--set", "controller.lam=4,8", "--workers", "0"], ["--workers", "1 or more"]),
])
def test_sweep_bad_input(args: list[str], words: list[str], tmp_path: Path, capsys) -> None:
    out = tmp_path / "sweep.csv"
    assert main(["sweep", "accel_frozen_snow", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    for word in words:
        assert word in err
    assert not out.exists()


def test_several_values_on_run_point_to_sweep(capsys) -> None:
    assert main(["run", "--engine", "analytic", "--set", "controller.lam=4,8"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.endswith(
        "(from --set 'controller.lam=4,8'); several values are a sweep: stctv-bullet sweep "
        "... --set controller.lam=4,8")
    # a comma inside an array is the array's own: no sweep to point to
    assert main(["run", "--engine", "analytic", "--set", 'driver.steps=[[1,"a"]]']) == 2
    err = capsys.readouterr().err.strip()
    assert "expected a number, got the string 'a'" in err and "sweep" not in err


def test_an_empty_value_of_a_sweep_is_not_pointed_to_the_sweep(tmp_path: Path,
                                                                capsys) -> None:
    """Already on sweep, an empty value among several is named, not sent to sweep again."""
    assert main(["sweep", "--set", "controller.lam=4,,8", "--out",
                 str(tmp_path / "s.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.endswith(
        "got the string '' (from --set 'controller.lam=4,,8')")
    assert not (tmp_path / "s.csv").exists()


def test_a_local_scenario_that_hides_a_shipped_one_gets_a_note(tmp_path: Path, monkeypatch,
                                                               capsys) -> None:
    """./scenarios/accel_frozen_snow.toml holding a braking stop: the name runs it, as the
    lookup says, with a note naming both files; its path, or a name nothing hides, gets none."""
    from stctv_bullet.scenario import SCENARIO_DIR

    (tmp_path / "scenarios").mkdir()
    local = tmp_path / "scenarios" / "accel_frozen_snow.toml"
    local.write_text((SCENARIO_DIR / "brake_frozen_snow.toml").read_text())
    monkeypatch.chdir(tmp_path)
    for given, noted in (("accel_frozen_snow", True), (str(local), False),
                         ("brake_frozen_snow", False)):
        # a sweep draws no figure: the note is the lookup's, whichever command looks
        assert main(["sweep", given, "--set", "scenario.duration=0.05,0.1",
                     "--out", str(tmp_path / "s.csv")]) == 0
        notes = [line for line in capsys.readouterr().err.splitlines() if "hides" in line]
        expected = (f"note: accel_frozen_snow is {local}, which hides the shipped scenario of "
                    f"that name (give its path to run that one: {SCENARIO_DIR / local.name})")
        assert notes == ([expected] if noted else [])
    assert main(["run", "accel_frozen_snow", "--engine", "analytic", "--set",
                 "scenario.duration=0.05", "--out", str(tmp_path / "r")]) == 0
    assert "hides" in capsys.readouterr().err
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["scenario"] == \
        "brake_frozen_snow"
    # a name given twice is looked up (and noted) once
    assert main(["terrain", "accel_frozen_snow", "accel_frozen_snow",
                 "--out", str(tmp_path / "t")]) == 0
    assert capsys.readouterr().err.count("hides") == 1
    # a copy of the shipped file (a checkout beside an installed package) hides nothing
    local.write_bytes((SCENARIO_DIR / local.name).read_bytes())
    assert main(["sweep", "accel_frozen_snow", "--set", "scenario.duration=0.05,0.1",
                 "--out", str(tmp_path / "s.csv")]) == 0
    assert "hides" not in capsys.readouterr().err


def test_a_file_out_with_a_trailing_slash_is_refused(tmp_path: Path, capsys) -> None:
    """``--out swd/`` names a folder: it wrote a file ``swd`` (and ``swd.json``)."""
    out = f"{tmp_path / 'swd'}/"
    assert main(["sweep", "--set", "controller.lam=4,8", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"error: --out {out}: ends with a slash, which names a folder; give the "
                   f"file to write, e.g. {tmp_path / 'swd' / 'accel_frozen_snow_sweep.csv'}")
    assert list(tmp_path.iterdir()) == []


def test_a_setting_that_changes_nothing_gets_a_note(tmp_path: Path, capsys) -> None:
    """A sweep of a sensor's noise over ideal and realistic sensors: the ideal half of the
    rows cannot differ, and the note says so with the count; a run's law gains without
    traction control the same."""
    assert main(["sweep", "brake_frozen_snow", "--set", "sensors.ideal=true,false",
                 "--set", "sensors.accel_noise=0.05,0.2", "--set", "scenario.duration=0.05",
                 "--out", str(tmp_path / "s.csv")]) == 0
    assert ("note: --set sensors.accel_noise changes nothing the vehicle does in 2 of 4 runs: "
            "the sensors are ideal") in capsys.readouterr().err
    assert main(["run", "accel_frozen_snow_no_tc", "--engine", "analytic", "--set",
                 "controller.lam=3", "--set", "scenario.duration=0.05",
                 "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err
    assert "note: --set controller.lam changes nothing the vehicle does: traction control is "\
           "off" in err and "--set scenario.duration" not in err


def test_a_run_that_rolls_back_ends_rolled_back_not_diverged(tmp_path: Path, capsys) -> None:
    """Up 25 deg the shipped start rolls back: a physical outcome, not a numerical failure.
    The run ends with status rolled_back (exit 3, the rows so far kept), and says so."""
    out = tmp_path / "steep"
    assert main(["run", "--engine", "analytic", "--set", "terrain.grade_deg=25", "--set",
                 "sensors.ideal=true", "--set", "scenario.duration=1", "--out", str(out)]) == 3
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("error: accel_frozen_snow [analytic] ended: t = ")
    assert "the vehicle rolled backwards" in err and err.endswith("trajectory so far kept")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "rolled_back" and summary["rows"] > 1


def test_a_preset_out_of_range_stops_the_run_on_one_line(tmp_path: Path, monkeypatch,
                                                         capsys) -> None:
    """A preset's numbers are checked by the run's own check, not as the file loads: one out
    of range (a new preset's mistake) is bad input on one line, not a traceback."""
    from dataclasses import replace

    from stctv_bullet import params

    monkeypatch.setitem(params.TERRAIN_PRESETS, "wet_snow",
                        replace(params.TERRAIN_PRESETS["frozen_snow"], c=-5.0))
    assert main(["run", "--engine", "analytic", "--set", 'terrain.preset="wet_snow"',
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("error: ") and "[terrain] c: -5.0" in err
    assert not (tmp_path / "r").exists()  # refused before the folder is made


@pytest.mark.slow
@pytest.mark.bullet
def test_compare_runs_both_engines_when_one_rolls_back(tmp_path: Path, capsys) -> None:
    """Rolling back is a physical outcome: compare goes on to the other engine and compares
    the two over the rows both have (exit 3, each run's end said). 1 000 N m up 20 deg: both
    roll back, the analytic run first (measured 0.14 / 0.24 s)."""
    out = tmp_path / "cmp"
    assert main(["compare", "--set", "terrain.grade_deg=20", "--set", "scenario.duration=0.6",
                 "--set", "driver.torque=1000.0", "--set", "initial.torque=1000.0",
                 "--out", str(out)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("rolled backwards" in line for line in err)
    document = json.loads((out / "comparison.json").read_text())
    assert document["status"] == {"bullet": "rolled_back", "analytic": "rolled_back"}
    (comparison,) = document["comparisons"].values()
    rows = {engine: json.loads((out / engine / "summary.json").read_text())["rows"]
            for engine in ("analytic", "bullet")}
    assert comparison["rows_compared"] == min(rows.values()) > 1
    # each run's metrics are over its own span: side by side, no difference, no estimate
    assert all(side["difference"] is None and side["relative_diff"] is None
               for side in comparison["metrics"].values())
    assert "load_transfer_estimate" not in comparison and "difference_breakdown" not in comparison
    assert (out / "comparison.png").is_file()


def test_a_plain_sweep_says_which_runs_did_not_complete(tmp_path: Path, capsys) -> None:
    """Up a 20 deg grade the shipped start rolls back (16.2 deg is the steepest its peak
    climbs): the row is written with status rolled_back, and a note names it, its settings as
    the table writes them, its status and its reason; the sweep still exits 0."""
    out = tmp_path / "grades.csv"
    assert main(["sweep", "accel_frozen_snow", "--set", "terrain.grade_deg=0,20",
                 "--set", "sensors.ideal=true", "--set", "scenario.duration=0.3",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("note: 1 of 2 runs did not complete: run 2 "
                              "(terrain.grade_deg=20, sensors.ideal=true, "
                              "scenario.duration=0.3), rolled_back: t = ")
    assert "rolled backwards" in err[-1]
    document = json.loads(out.with_suffix(".json").read_text())
    assert document["status"] == {"completed": 1, "rolled_back": 1}


def test_a_sweep_table_named_json_is_refused(tmp_path: Path, capsys) -> None:
    assert main(["sweep", "--set", "controller.lam=4,8", "--out", str(tmp_path / "s.json")]) == 2
    assert "the table is a CSV" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_sweep_keeps_each_runs_folder_on_request(tmp_path: Path, capsys) -> None:
    """--keep-runs writes DIR/1, DIR/2, ...: each the run's own results folder, whose metrics
    are its table row's (the same bits: the batch is single runs') and whose scenario.toml
    runs it again, byte for byte; a folder in use or a grid past 50 runs is refused first."""
    import csv

    from stctv_bullet.cli import MAX_KEPT_RUNS

    kept = tmp_path / "runs"
    assert main(["sweep", "--set", "controller.lam=4,16", "--set", "scenario.duration=0.3",
                 "--out", str(tmp_path / "s.csv"), "--keep-runs", str(kept)]) == 0
    out = capsys.readouterr().out
    assert f"run 1 (controller.lam=4, scenario.duration=0.3):\nwrote {kept / '1'}" in out
    assert sorted(path.name for path in kept.iterdir()) == ["1", "2"]
    with (tmp_path / "s.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    for row, folder in zip(rows, ("1", "2")):
        summary = json.loads((kept / folder / "summary.json").read_text())
        for name in ("final_speed", "distance", "end_slip", "controlled_max_slip"):
            assert float(row[name]) == summary["metrics"][name], name
    assert main(["run", str(kept / "2" / "scenario.toml"), "--engine", "analytic",
                 "--out", str(tmp_path / "again")]) == 0
    assert (tmp_path / "again" / "trajectory.csv").read_bytes() == (
        kept / "2" / "trajectory.csv").read_bytes()
    capsys.readouterr()
    assert main(["sweep", "--set", "controller.lam=4,16", "--out", str(tmp_path / "t.csv"),
                 "--keep-runs", str(kept)]) == 2
    assert "holds files already" in capsys.readouterr().err
    seeds = ",".join(str(seed) for seed in range(MAX_KEPT_RUNS + 1))
    assert main(["sweep", "--set", f"sensors.seed={seeds}", "--out", str(tmp_path / "u.csv"),
                 "--keep-runs", str(tmp_path / "many")]) == 2
    assert f"at most {MAX_KEPT_RUNS} are kept" in capsys.readouterr().err
    assert not (tmp_path / "t.csv").exists() and not (tmp_path / "many").exists()


def test_kept_runs_stop_with_an_interrupted_one_and_a_refused_sweep_makes_none(
        tmp_path: Path, monkeypatch, capsys) -> None:
    """A signal during a kept run: its folder holds its rows so far (status interrupted),
    the sweep stops there with the signal's status. A sweep refused for its checks makes no
    kept folder, so that it can be given again as it should be."""
    from stctv_bullet import runner

    real = runner.run_scenario
    calls = []

    def second_interrupted(scenario, engine, **kwargs):
        calls.append(scenario)
        result = real(scenario, engine, **kwargs)
        if len(calls) == 2:
            result.status, result.signal_number = "interrupted", 15
            result.reason = "interrupted by signal 15"
        return result

    monkeypatch.setattr(runner, "run_scenario", second_interrupted)
    kept = tmp_path / "runs"
    assert main(["sweep", "--set", "controller.lam=4,8,16", "--set", "scenario.duration=0.1",
                 "--out", str(tmp_path / "s.csv"), "--keep-runs", str(kept)]) == 143
    assert len(calls) == 2  # the third is not run
    summary = json.loads((kept / "2" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["interrupted"] is True
    assert not (kept / "3").exists()  # made as its run is written, and it never ran
    assert "interrupted" in capsys.readouterr().err
    monkeypatch.undo()
    refused = tmp_path / "refused"
    assert main(["sweep", "--set", "controller.lam=4,8", "--check", "stop_distance<=10",
                 "--out", str(tmp_path / "t.csv"), "--keep-runs", str(refused)]) == 2
    assert not refused.exists() and not (tmp_path / "t.csv").exists()


def test_sweep_default_out_is_named_after_the_scenario(tmp_path: Path, monkeypatch,
                                                        capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", "accel_frozen_snow", "--set", "controller.lam=4,8",
                 "--set", "scenario.duration=0.2", "--workers", "1"]) == 0
    out = Path("results") / "accel_frozen_snow_sweep.csv"
    assert capsys.readouterr().out.startswith(f"wrote {out} (2 runs on the analytic engine)\n"
                                              f"wrote {out.with_suffix('.json')}\n")
    assert (tmp_path / out).is_file()


def test_a_sweep_prints_its_runs_as_the_csv_has_them(tmp_path: Path, capsys) -> None:
    """The terminal table: the swept settings and the metrics some run has, to 4 digits of
    the CSV's numbers, units under the labels; the first 20 runs of a longer sweep."""
    import csv

    from stctv_bullet.cli import SWEEP_PRINTED_RUNS

    out = tmp_path / "s.csv"
    seeds = ",".join(str(seed) for seed in range(1, 12))  # 22 runs
    assert main(["sweep", "brake_frozen_snow", "--set", "controller.enabled=true,false",
                 "--set", f"sensors.seed={seeds}", "--set", "scenario.duration=1.2",
                 "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()[2:]
    header, units, *table = lines
    assert header.split()[:4] == ["controller.enabled", "sensors.seed", "scenario.duration",
                                  "final"]
    # a 1.2 s stop from 15 m/s has no stopping distance: the column is left out
    assert "stop distance" not in header and "rate-limited" in header
    assert units.split()[:2] == ["m/s", "s"]
    assert len(table) == SWEEP_PRINTED_RUNS + 1 and table[-1] == (
        f"  ... and {22 - SWEEP_PRINTED_RUNS} more runs (the CSV has them all)")
    with out.open(newline="") as f:
        written = list(csv.DictReader(f))
    assert len(written) == 22
    for line, row in zip(table[:-1], written):
        cells = line.split()
        assert cells[:3] == [row["controller.enabled"], row["sensors.seed"], "1.2"]
        assert cells[3] == f"{float(row['final_speed']):.4g}"
        if row["controller.enabled"] == "false":
            assert cells[-1] == "-"  # no rows the controller set: no rate-limited share
        else:
            assert cells[-1] == f"{float(row['rate_limited_share']):.4g}"


@pytest.mark.parametrize("scenario, out, words", [
    ("no_such_scenario", "sweep.csv", ["no_such_scenario", "available"]),
    ("accel_frozen_snow", "file/sub/sweep.csv", ["file: is a file, where a folder is needed"]),
])
def test_sweep_missing_scenario_or_unwritable_output(scenario: str, out: str, words: list[str],
                                                     tmp_path: Path, capsys) -> None:
    (tmp_path / "file").write_text("not a folder")
    assert main(["sweep", scenario, "--set", "controller.lam=4,8",
                 "--out", str(tmp_path / out)]) == 2
    assert_one_error_line(capsys.readouterr().err, *words)
    assert not (tmp_path / out).exists()


def test_bench_output_under_a_file_fails_before_running(tmp_path: Path, capsys) -> None:
    (tmp_path / "afile.txt").write_text("not a folder")
    out = tmp_path / "afile.txt" / "bench.json"
    assert main(["bench", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip() == (f"error: {tmp_path / 'afile.txt'}: is a file, where a folder "
                                    f"is needed to write {out}")
    assert captured.out == ""


def test_bench_makes_its_output_folder_as_the_other_commands_do(tmp_path: Path, monkeypatch,
                                                                capsys) -> None:
    from stctv_bullet import bench

    figures = {"analytic_s": 0.5, "batch_workers": 1}  # the benchmark itself takes a minute
    monkeypatch.setattr(bench, "run_benchmark", lambda **kwargs: figures)
    out = tmp_path / "new" / "deeper" / "bench.json"
    assert main(["bench", "--out", str(out)]) == 0
    assert json.loads(out.read_text()) == figures


def test_progress_bar_follows_simulated_time_and_restarts_with_a_new_group(monkeypatch) -> None:
    """The bar moves in steps of at least 0.05 s of simulated time, and a time that goes back
    (a sweep's next group starts at 0) counts on from there instead of moving it backwards."""
    from stctv_bullet.runner import progress_bar

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Terminal())
    bar, advance = progress_bar("test", None, "{n:.2f}")
    try:
        advance(0.01)
        assert bar.n == 0.0  # below the 0.05 s step: not redrawn
        advance(0.06)
        assert bar.n == pytest.approx(0.06)
        advance(0.0)  # the next group
        assert bar.n == pytest.approx(0.06)
        advance(0.05)
        assert bar.n == pytest.approx(0.11)
    finally:
        bar.close()


def _fail_if_called(what: str):
    """A stand-in for a function that must not run: it fails the test when called."""
    def called(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"{what} ran, although the input was bad")
    return called


def assert_one_error_line(err: str, *words: str) -> None:
    """The project's promise for bad input: one ``error:`` line naming what is wrong."""
    err = err.strip()
    assert "\n" not in err and err.startswith("error:"), err
    for word in words:
        assert word in err, err


@pytest.mark.parametrize("args, example", [
    (["sweep", "accel_frozen_snow", "--set", "controller.lam=4,8"], "accel_frozen_snow_sweep.csv"),
    (["bench"], "bench.json"),
])
def test_a_folder_as_the_out_file_is_refused_before_running(args: list[str], example: str,
                                                            tmp_path: Path, monkeypatch,
                                                            capsys) -> None:
    from stctv_bullet import batch, bench

    monkeypatch.setattr(batch, "run_batch", _fail_if_called("the sweep"))
    monkeypatch.setattr(bench, "run_benchmark", _fail_if_called("the benchmark"))
    assert main([*args, "--out", f"{tmp_path}/"]) == 2
    assert_one_error_line(capsys.readouterr().err, f"--out {tmp_path}", "folder",
                          str(tmp_path / example))
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("args, words", [
    (["--repeat", "0"], ["--repeat", "1 or more", "not 0"]),
    (["--repeat", "-1"], ["--repeat", "1 or more", "not -1"]),
    (["--batch-sets", "0"], ["--batch-sets", "1 or more", "not 0"]),
])
def test_bench_counts_below_one_are_refused_before_running(args: list[str], words: list[str],
                                                           monkeypatch, capsys) -> None:
    from stctv_bullet import bench

    monkeypatch.setattr(bench, "run_benchmark", _fail_if_called("the benchmark"))
    assert main(["bench", *args]) == 2
    captured = capsys.readouterr()
    assert_one_error_line(captured.err, *words)
    assert captured.out == ""


@pytest.mark.parametrize("command, blocker", [
    *(("run", name) for name in ("trajectory.csv", "summary.json", "plot.png")),
    *(("compare", name) for name in ("bullet/trajectory.csv", "analytic/summary.json",
                                     "analytic/plot.png", "comparison.json", "comparison.png")),
])
def test_a_folder_in_place_of_a_results_file_is_refused_before_running(
        command: str, blocker: str, tmp_path: Path, monkeypatch, capsys) -> None:
    from stctv_bullet import runner

    monkeypatch.setattr(runner, "run_scenario", _fail_if_called("the run"))
    out = tmp_path / "out"
    (out / blocker).mkdir(parents=True)
    before = sorted(out.rglob("*"))
    assert main([command, "accel_frozen_snow", "--out", str(out)]) == 2
    assert_one_error_line(capsys.readouterr().err, str(out / blocker), "is a folder")
    assert sorted(out.rglob("*")) == before  # nothing written, no folder made


def test_the_run_files_are_those_write_run_writes(tmp_path: Path) -> None:
    """The names ``prepare_output_dir`` is given to check are the ones written."""
    from stctv_bullet.runner import RUN_FILES

    assert main(["run", "accel_frozen_snow", "--engine", "analytic", "--out", str(tmp_path),
                 "--set", "scenario.duration=0.2"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(RUN_FILES)


def test_a_sweep_grid_over_the_limit_is_refused_before_building_it(tmp_path: Path, monkeypatch,
                                                                   capsys) -> None:
    from stctv_bullet import batch

    # One combination over the limit, whose settings alone the code before the limit built
    # (it then validated each: the stand-in fails on the first).
    monkeypatch.setattr(batch, "scenario_from_dict", _fail_if_called("building the scenarios"))
    lams = ",".join(str(k) for k in range(1, 1001))
    etas = ",".join(str(k) for k in range(1, 102))
    out = tmp_path / "sweep.csv"
    assert main(["sweep", "--set", f"controller.lam={lams}", "--set", f"controller.eta={etas}",
                 "--out", str(out)]) == 2
    assert_one_error_line(capsys.readouterr().err, "101000 combinations", "1000 x 101",
                          str(batch.MAX_SWEEP_RUNS))
    assert not out.exists()


def test_a_huge_sweep_grid_is_refused_at_once(tmp_path: Path, capsys) -> None:
    """1e9 combinations: counted, not built (building them ran out of memory)."""
    values = ",".join(str(k) for k in range(1, 1001))
    out = tmp_path / "sweep.csv"
    assert main(["sweep", "--set", f"controller.lam={values}",
                 "--set", f"controller.eta={values}", "--set", f"sensors.seed={values}",
                 "--out", str(out)]) == 2
    assert_one_error_line(capsys.readouterr().err, "1000000000 combinations")
    assert not out.exists()


def test_a_sweep_key_given_twice_is_refused(tmp_path: Path, monkeypatch, capsys) -> None:
    from stctv_bullet import batch

    monkeypatch.setattr(batch, "run_batch", _fail_if_called("the sweep"))
    out = tmp_path / "sweep.csv"
    assert main(["sweep", "--set", "controller.lam=1,2", "--set", "controller.lam=3,4",
                 "--out", str(out)]) == 2
    assert_one_error_line(capsys.readouterr().err, "controller.lam", "twice")
    assert not out.exists()


def test_a_sweep_that_fails_validation_makes_no_folder(tmp_path: Path, capsys) -> None:
    out = tmp_path / "new" / "deep" / "x.csv"
    assert main(["sweep", "--set", "controller.lam=-1,2", "--out", str(out)]) == 2
    assert_one_error_line(capsys.readouterr().err, "lam", ">= 0")
    assert not (tmp_path / "new").exists()


def test_a_closed_stdout_ends_quietly() -> None:
    """``stctv-bullet list | head -1``: no traceback when the reader goes away early."""
    from stctv_bullet.cli import EXIT_BROKEN_PIPE

    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first line: every write fails
    try:
        proc = subprocess.run([sys.executable, "-m", "stctv_bullet", "list"], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=300)
    finally:
        os.close(write_end)
    assert proc.stderr == ""
    assert proc.returncode == EXIT_BROKEN_PIPE


def test_a_ctrl_c_while_the_command_loads_is_one_line(monkeypatch, capsys) -> None:
    """Loading the command takes ~0.3 s (numpy, the plants) before its own handling of a
    Ctrl-C: one then printed the import's traceback. The entry point says it in one line and
    returns 128 + 2. (In-process, the load made to be interrupted: a real signal's timing
    depends on the machine, and one during the interpreter's own start, before any code of
    the package runs, is Python's to report.)"""
    import types

    from stctv_bullet import __main__ as entry

    class Interrupted(types.ModuleType):
        def __getattr__(self, name: str) -> object:
            raise KeyboardInterrupt

    monkeypatch.setitem(sys.modules, "stctv_bullet.cli", Interrupted("stctv_bullet.cli"))
    assert entry.main() == 130
    assert capsys.readouterr().err == (
        "error: interrupted by signal 2 while starting; no file was written\n")


def test_list_shows_the_working_folders_scenarios_once(tmp_path: Path, monkeypatch,
                                                       capsys) -> None:
    local = tmp_path / "scenarios"
    local.mkdir()
    shipped_text = (ROOT / "scenarios" / "accel_frozen_snow.toml").read_text()
    (local / "mine.toml").write_text('[scenario]\ndescription = "my own case"\n')
    (local / "typo.toml").write_text('[scenario]\ndescription = "a typo"\n[controller]\netta = 1\n')
    (local / "light.toml").write_text('[scenario]\ndescription = "too light"\n[vehicle]\nmass = 1000.0\n')
    (local / "two_lines.toml").write_text('[scenario]\ndescription = "one\\ntwo\\u202e"\n')
    (local / "red\x1b[31m.toml").write_text('[scenario]\ndescription = "escaped name"\n')
    (local / "accel_frozen_snow.toml").write_text(shipped_text)  # takes the shipped one's place
    monkeypatch.chdir(tmp_path)
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line for line in lines if line.startswith("  ")}
    assert "my own case" in rows["mine"] and "does not load" not in rows["mine"]
    # what a run of it would refuse, said where it is listed
    assert rows["typo"].split(None, 1)[1] == (
        "a typo (does not load: [controller] etta: unknown key (did you mean 'eta'?); allowed "
        "keys: enabled, slip_target, eta, lam, phi0, torque_max, torque_rate_max, estimator, "
        "brake_release_speed, per_side, grade_known)")
    # loads, but only the analytic engine can run it: run's default engine would refuse it
    assert rows["light"].split(None, 1)[1].startswith(
        "too light (not on bullet: [vehicle] mass: 1000 kg is less than the multibody's hull")
    assert "not on" not in rows["mine"] and "not on" not in rows["typo"]
    assert rows["two_lines"].split(None, 1)[1] == "one\\ntwo\\u202e"  # a line each, escaped
    assert "red\\x1b[31m" in rows and "\x1b" not in "".join(lines)  # its name too
    assert "shipped" in rows["accel_frozen_snow"]  # says it hides the shipped one
    assert sum(line.split()[:1] == ["accel_frozen_snow"] for line in lines) == 1
    assert "brake_frozen_snow" in rows
    assert any(str(local) in line for line in lines)  # where the local ones come from
    # and run finds the local one by that name (a bad value, so that it stops there)
    assert main(["run", "mine", "--set", "scenario.duration=-1",
                 "--out", str(tmp_path / "res")]) == 2
    assert "mine.toml" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_a_folder_given_as_the_scenario_is_named_a_folder(command: str, tmp_path: Path,
                                                          capsys) -> None:
    folder = tmp_path / "cases"
    folder.mkdir()
    out = tmp_path / "out"
    assert main([command, str(folder), "--set", "controller.lam=4", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert_one_error_line(err, str(folder), "is a folder, not a scenario file")
    assert "no such file" not in err
    assert not out.exists()


def test_a_bad_value_given_by_set_is_blamed_on_its_set(capsys) -> None:
    """The message names the file and key, and the --set argument the value came from."""
    assert main(["run", "accel_frozen_snow", "--engine", "analytic",
                 "--set", "controller.eta=abc"]) == 2
    err = capsys.readouterr().err.strip()
    assert_one_error_line(err, "[controller] eta")
    assert err.endswith("(from --set 'controller.eta=abc')")
    assert main(["sweep", "accel_frozen_snow", "--set", "controller.lam=-1,8"]) == 2
    err = capsys.readouterr().err.strip()
    assert_one_error_line(err, "[controller] lam")
    assert err.endswith("(from --set 'controller.lam=-1,8')")
    # Of two --set arguments, the one the bad value came from is named.
    assert main(["run", "accel_frozen_snow", "--engine", "analytic",
                 "--set", "controller.eta=8000", "--set", "controller.lam=-1"]) == 2
    assert capsys.readouterr().err.strip().endswith("(from --set 'controller.lam=-1')")


def test_a_value_that_conflicts_with_another_key_is_blamed_on_its_set(capsys) -> None:
    """A physics step that 1 kHz control cannot divide is refused under control_rate, whose
    message states dt too: the --set of dt is named."""
    assert main(["run", "accel_frozen_snow", "--engine", "analytic",
                 "--set", "scenario.dt=0.003"]) == 2
    err = capsys.readouterr().err.strip()
    assert_one_error_line(err, "[scenario] control_rate", "dt = 0.003 s")
    assert err.endswith("(from --set 'scenario.dt=0.003')")
    # Where both are given, the key the message is about is named.
    assert main(["run", "accel_frozen_snow", "--engine", "analytic", "--set", "scenario.dt=0.01",
                 "--set", "scenario.duration=0.005", "--set", "scenario.control_rate=100"]) == 2
    assert capsys.readouterr().err.strip().endswith("(from --set 'scenario.duration=0.005')")


@pytest.mark.parametrize("text", ["controller.lam.x=5", ".lam=5", "controller.=5", "lam=5",
                                  "controller.lam"])
def test_a_set_that_is_not_table_key_value_is_named(text: str, capsys) -> None:
    assert main(["run", "accel_frozen_snow", "--engine", "analytic", "--set", text]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: --set {text!r}: expected table.key=value, e.g. controller.eta=8000")


def test_a_sweep_of_a_file_with_a_path_for_a_name_writes_nothing(tmp_path: Path, capsys,
                                                                 monkeypatch) -> None:
    """The default output file is named after the base file's scenario name, which the
    combinations may override: the base name must be a plain name itself."""
    scenario = tmp_path / "odd.toml"
    scenario.write_text('[scenario]\nname = "../../escaped"\n')
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(scenario), "--set", 'scenario.name="fine","also_fine"']) == 2
    assert_one_error_line(capsys.readouterr().err, "cannot name the default output file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["odd.toml"]


@pytest.fixture(scope="module")
def written_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two short analytic runs written by ``run``: with and without traction control."""
    root = tmp_path_factory.mktemp("runs")
    for name in ("accel_frozen_snow", "accel_frozen_snow_no_tc"):
        assert main(["run", name, "--engine", "analytic", "--out", str(root / name),
                     "--set", "scenario.duration=1.0"]) == 0
    return root / "accel_frozen_snow", root / "accel_frozen_snow_no_tc"


def test_plot_overlays_written_runs_the_same_bytes_each_time(written_runs, tmp_path: Path,
                                                             capsys) -> None:
    """Folders and trajectory files alike; the figure is the same bytes for the same runs."""
    tc, no_tc = written_runs
    first, second = tmp_path / "a" / "overlay.png", tmp_path / "b.png"
    assert main(["plot", str(tc), str(no_tc), "--out", str(first)]) == 0
    assert main(["plot", str(tc / "trajectory.csv"), str(no_tc / "trajectory.csv"),
                 "--out", str(second)]) == 0
    assert f"wrote {first}" in capsys.readouterr().out
    assert first.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and first.stat().st_size > 20_000
    # The same runs, labelled from their summaries either way: the same figure.
    assert first.read_bytes() == second.read_bytes()


def test_plot_draws_the_time_window_only(written_runs, tmp_path: Path, monkeypatch) -> None:
    """``--time 0.2:0.5``: every run's rows from 0.2 to 0.5 s, every column cut alike, so
    that the axes fit the window; an open end is the run's own."""
    import stctv_bullet.plots

    drawn = []
    monkeypatch.setattr(stctv_bullet.plots, "plot_comparison",
                        lambda runs, *args, **kwargs: drawn.append(runs))
    tc, no_tc = written_runs
    for window in ("0.2:0.5", ":0.5", "0.2:"):
        assert main(["plot", str(tc), str(no_tc), "--time", window,
                     "--out", str(tmp_path / "w.png")]) == 0
    whole = read_csv(tc / "trajectory.csv")
    for runs, (start, end) in zip(drawn, ((0.2, 0.5), (0.0, 0.5), (0.2, 1.0))):
        for columns in runs.values():
            inside = (whole["t"] >= start) & (whole["t"] <= end)
            assert columns["t"][0] == pytest.approx(start)
            assert columns["t"][-1] == pytest.approx(end)
            assert all(len(values) == inside.sum() for values in columns.values())
    np.testing.assert_array_equal(next(iter(drawn[0].values()))["va"],
                                  whole["va"][(whole["t"] >= 0.2) & (whole["t"] <= 0.5)])


def test_read_run_gives_the_written_columns_and_summary(written_runs) -> None:
    from stctv_bullet.results import read_run

    tc, _ = written_runs
    run = read_run(tc)
    assert run.path == tc / "trajectory.csv"
    assert set(REQUIRED_COLUMNS) <= set(run.columns)
    assert np.array_equal(run.columns["t"], read_csv(tc / "trajectory.csv")["t"])
    assert run.summary["metrics"]["final_speed"] == run.columns["va"][-1]
    assert run.label == "accel_frozen_snow [analytic]" and run.slip_target == 0.2


@pytest.mark.parametrize("summary, label, target, problem", [
    ('{"scenario": "x", "engine": "analytic", "metrics": {"slip_target": -0.2}}',
     "x [analytic]", -0.2, ""),
    ('{"metrics": [1], "scenario": 3}', "my_run", None, ""),
    ('{"metrics": {"slip_target": "abc"}}', "my_run", None, ""),
    ('{"metrics": {"slip_target": true}}', "my_run", None, ""),
    ('[1, 2]', "my_run", None, "not a run's summary (not a JSON object)"),
    ('{"x": 1}', "my_run", None, "not a run's summary (none of its keys)"),
    ("not json", "my_run", None, "not JSON"),
    (b"\xff\xfe", "my_run", None, "not JSON"),
])
def test_a_summary_of_another_shape_is_left_out_of_the_label(summary: str | bytes, label: str,
                                                              target: float | None, problem: str,
                                                              written_runs, tmp_path: Path,
                                                              capsys) -> None:
    """A hand-edited or foreign summary.json cannot break a plot: what is not a string or a
    number of the expected place is ignored, and a file that is no summary at all is named in
    a note, for the label and the target it would have given are missing."""
    from stctv_bullet.results import read_run

    tc, _ = written_runs
    run_dir = tmp_path / "my_run"
    run_dir.mkdir()
    (run_dir / "trajectory.csv").write_bytes((tc / "trajectory.csv").read_bytes())
    write = (run_dir / "summary.json").write_bytes if isinstance(summary, bytes) else \
        (run_dir / "summary.json").write_text
    write(summary)
    run = read_run(run_dir)
    assert (run.label, run.slip_target) == (label, target)
    assert run.summary_problem == (f"{run_dir / 'summary.json'}: {problem}" if problem else "")
    assert main(["plot", str(run_dir), "--out", str(tmp_path / "o.png")]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    expected = (f"note: {run.summary_problem}; the run is labelled 'my_run', without its slip "
                "target")
    assert notes == ([expected] if problem else [])


def test_a_dangling_summary_link_is_named(written_runs, tmp_path: Path, capsys) -> None:
    from stctv_bullet.results import read_run

    tc, _ = written_runs
    run_dir = tmp_path / "linked"
    run_dir.mkdir()
    (run_dir / "trajectory.csv").write_bytes((tc / "trajectory.csv").read_bytes())
    (run_dir / "summary.json").symlink_to(tmp_path / "gone.json")
    run = read_run(run_dir)
    assert run.summary is None and run.summary_problem.startswith(
        f"{run_dir / 'summary.json'}: cannot read it (")


def test_plot_reads_a_table_with_a_byte_order_mark(written_runs, tmp_path: Path) -> None:
    from stctv_bullet.results import read_run

    tc, _ = written_runs
    marked = tmp_path / "marked.csv"
    marked.write_bytes(b"\xef\xbb\xbf" + (tc / "trajectory.csv").read_bytes())
    assert np.array_equal(read_run(marked).columns["va"], read_run(tc).columns["va"])
    assert read_run(marked).label == "marked.csv"  # no summary beside it: the file's name


def test_plot_names_the_runs_of_a_compare_folder(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "cmp"
    for engine in ("analytic", "bullet"):
        (folder / engine).mkdir(parents=True)
        (folder / engine / "trajectory.csv").write_text("t,va,vt,slip,torque\n0,0,0,0,0\n")
    assert main(["plot", str(folder), "--out", str(tmp_path / "o.png")]) == 2
    assert_one_error_line(capsys.readouterr().err, "no trajectory.csv in this folder",
                          str(folder / "analytic"), str(folder / "bullet"))


def test_plot_labels_runs_of_one_scenario_by_the_settings_they_differ_in(
        tmp_path: Path, monkeypatch, capsys) -> None:
    """Tuning runs of one scenario and engine: each label gets the keys of scenario.toml whose
    values differ (as TOML writes them), and the title names the scenario once; --label gives
    the labels instead, one a run; a compare folder stands for its runs."""
    from stctv_bullet import plots

    drawn: list[tuple[list[str], str]] = []
    monkeypatch.setattr(plots, "plot_comparison",
                        lambda runs, path, title, targets: drawn.append((list(runs), title)))
    from stctv_bullet.cli import load
    from stctv_bullet.runner import prepare_output_dir, run_scenario, write_run

    for name, sets in (("lam4", ["controller.lam=4"]),
                       ("lam16", ["controller.lam=16", "sensors.seed=3"]),
                       ("no_tc", []), ("lit", ['terrain.preset="snow_literature"'])):
        scenario = "accel_frozen_snow_no_tc" if name == "no_tc" else "accel_frozen_snow"
        # as run writes them, less the figure
        write_run(run_scenario(load(scenario, ["scenario.duration=0.05", *sets]), "analytic"),
                  prepare_output_dir(tmp_path / name), plot=False)
    runs = [str(tmp_path / name) for name in ("lam4", "lam16", "no_tc")]
    out = ["--out", str(tmp_path / "o.png")]
    assert main(["plot", *runs, *out]) == 0
    labels, title = drawn[-1]
    assert labels == [
        "accel_frozen_snow [analytic]: controller.lam=4.0, sensors.seed=1",
        "accel_frozen_snow [analytic]: controller.lam=16.0, sensors.seed=3",
        "accel_frozen_snow_no_tc [analytic]"]
    # another preset: its values follow from its name, which alone is shown
    assert main(["plot", str(tmp_path / "lam4"), str(tmp_path / "lit"), *out]) == 0
    base = "accel_frozen_snow [analytic]: terrain.preset="
    assert drawn[-1][0] == [f"{base}frozen_snow, controller.lam=4.0",
                            f"{base}snow_literature, controller.lam=8.0"]
    assert title == "accel_frozen_snow [analytic] vs accel_frozen_snow_no_tc [analytic]"
    assert main(["plot", *runs, *out, "--label", "slow", "--label", "fast",
                 "--label", "open"]) == 0
    assert drawn[-1] == (["slow", "fast", "open"], "slow vs fast vs open")
    assert main(["plot", *runs, *out, "--label", "slow"]) == 2
    assert "--label given 1 times for 3 runs" in capsys.readouterr().err
    # a compare folder: its comparison.json and a run a subfolder
    folder = tmp_path / "cmp"
    for engine, run in (("analytic", "lam4"), ("bullet", "lam16")):
        (folder / engine).mkdir(parents=True)
        for file in ("trajectory.csv", "summary.json"):
            (folder / engine / file).write_bytes((tmp_path / run / file).read_bytes())
    (folder / "comparison.json").write_text("{}")
    assert main(["plot", str(folder), *out]) == 0
    assert len(drawn[-1][0]) == 2  # labelled by folder: no scenario.toml in them


def test_a_dollar_in_a_name_is_a_dollar_sign_not_mathematics(tmp_path: Path, capsys) -> None:
    """matplotlib reads "a$^$b" as mathematics and fails when it lays the figure out: the
    names are drawn as written, so run, terrain and plot write their figures (they stopped
    on a traceback, after writing the other files)."""
    scenario = tmp_path / "dollar.toml"
    scenario.write_text('[scenario]\nname = "a$^$b"\nduration = 0.05\n')
    assert main(["run", str(scenario), "--engine", "analytic", "--out", str(tmp_path / "r")]) == 0
    assert main(["terrain", str(scenario), "--out", str(tmp_path / "t")]) == 0
    assert main(["plot", str(tmp_path / "r"), "--label", "x$^$y", "--title", "$",
                 "--out", str(tmp_path / "p.png")]) == 0
    for figure in (tmp_path / "r" / "plot.png", tmp_path / "t" / "terrain.png", tmp_path / "p.png"):
        assert figure.stat().st_size > 10_000
    assert main(["plot", str(tmp_path / "r"), "--label", "_hidden",
                 "--out", str(tmp_path / "q.png")]) == 2
    assert "not begin with '_'" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "r"), "--label", " ",
                 "--out", str(tmp_path / "q.png")]) == 2
    assert "a label must have a word" in capsys.readouterr().err


def test_terrain_of_a_ground_without_traction_says_so(tmp_path: Path, capsys) -> None:
    assert main(["terrain", "accel_frozen_snow", "--set", "terrain.c=0", "--set",
                 "terrain.phi_deg=0", "--out", str(tmp_path)]) == 0
    assert "at the slip target 0.2: H/W 0.0000, no peak to share" in capsys.readouterr().out
    _, document = _terrain_output(tmp_path)
    assert document["grounds"][0]["share_of_peak_at_target"] is None


def test_plot_an_unreadable_table_is_one_line(written_runs, tmp_path: Path, monkeypatch,
                                              capsys) -> None:
    from stctv_bullet import results

    tc, _ = written_runs

    def refused(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(results, "open", refused, raising=False)
    assert main(["plot", str(tc), "--out", str(tmp_path / "o.png")]) == 2
    assert_one_error_line(capsys.readouterr().err, "cannot read it (Permission denied)")


@pytest.mark.parametrize("make, words", [
    (lambda d: d / "missing", ["missing", "no such file or folder"]),
    (lambda d: d, ["no trajectory.csv in this folder"]),
    (lambda d: _write(d / "other.csv", "a,b\n1,2\n"), ["other.csv", "no column t, va, vt"]),
    (lambda d: _write(d / "empty.csv", "t,va,vt,slip,torque\n"), ["empty.csv", "no rows"]),
    (lambda d: _write(d / "text.csv", "t,va,vt,slip,torque\n0,1,x,0,0\n"),
     ["text.csv", "not a trajectory", "'x'"]),
    (lambda d: _write(d / "ragged.csv", "t,va,vt,slip,torque\n0,1,1,0,0\n1,2\n"),
     ["ragged.csv", "not a trajectory"]),
    (lambda d: _write(d / "wide.csv", "t,va,vt,slip,torque\n0,1,1,0,0,7\n"),
     ["wide.csv", "5 column names, 6 values a row"]),
    (lambda d: _write_bytes(d / "binary.csv", bytes(range(256))), ["binary.csv", "not text"]),
])
def test_plot_bad_input_is_one_line_and_writes_nothing(make, words: list[str], tmp_path: Path,
                                                       capsys) -> None:
    given = make(tmp_path)
    out = tmp_path / "out" / "overlay.png"
    assert main(["plot", str(given), "--out", str(out)]) == 2
    assert_one_error_line(capsys.readouterr().err, *words)
    assert not out.parent.exists()


def test_plot_of_a_sweep_table_says_what_it_is(tmp_path: Path, capsys) -> None:
    table = tmp_path / "s.csv"
    assert main(["sweep", "--set", "controller.lam=4,8", "--set", "scenario.duration=0.2",
                 "--out", str(table)]) == 0
    capsys.readouterr()
    assert main(["plot", str(table), "--out", str(tmp_path / "o.png")]) == 2
    assert_one_error_line(capsys.readouterr().err, "s.csv", "a sweep's summary table",
                          "trajectory.csv")
    assert not (tmp_path / "o.png").exists()


@pytest.mark.parametrize("extra, words", [
    (["--out", "{tmp}"], ["is a folder"]),
    (["--out", "{tmp}/figure.pdf"], ["PNG", ".png"]),
    (["{run}"], ["again", "give each run once"]),
    (["{run}/"], ["again"]),
    (["{run}/trajectory.csv"], ["again"]),
    (["--time", "0.5"], ["--time '0.5'", "START:END", "START < END"]),
    (["--time", "0.5:0.2"], ["START < END"]),
    (["--time", "a:"], ["START:END"]),
    (["--time", "nan:1"], ["START:END"]),
    (["--time", "7:9"], ["no run has two rows in it", "the runs end by 1 s"]),
    (["--time", "0.5:0.5005"], ["no run has two rows in it"]),
])
def test_plot_bad_options_are_one_line(extra: list[str], words: list[str], written_runs,
                                       tmp_path: Path, capsys) -> None:
    tc, _ = written_runs
    args = [a.format(tmp=tmp_path, run=tc) for a in extra]
    assert main(["plot", str(tc), *args]) == 2
    assert_one_error_line(capsys.readouterr().err, *words)
    assert list(tmp_path.iterdir()) == []


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _write_bytes(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


@pytest.mark.bullet
def test_sweep_on_the_bullet_engine_writes_its_rows(tmp_path: Path, capsys) -> None:
    out = tmp_path / "engine_sweep.csv"
    assert main(["sweep", "accel_frozen_snow", "--engine", "bullet", "--workers", "1",
                 "--set", "bullet.solver_iterations=10,20", "--set", "scenario.duration=0.5",
                 "--out", str(out)]) == 0
    assert f"wrote {out} (2 runs on the bullet engine)" in capsys.readouterr().out
    assert json.loads(out.with_suffix(".json").read_text())["engine"] == "bullet"
    rows = list(csv.DictReader(out.read_text().splitlines()))
    assert [r["bullet.solver_iterations"] for r in rows] == ["10", "20"]
    assert all(r["status"] == "completed" for r in rows)


def _killed_on_seed_2(scenario, engine: str) -> dict:
    """A sweep job whose process is killed on the run of seed 2 (module level: pickled)."""
    import signal

    if scenario.sensors.seed == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    raise AssertionError("the sweep should stop on the dead worker first")


def test_a_sweep_whose_worker_dies_ends_in_one_line(tmp_path: Path, monkeypatch,
                                                    capsys) -> None:
    from stctv_bullet import batch

    monkeypatch.setattr(batch, "_engine_run_summary", _killed_on_seed_2)
    out = tmp_path / "s.csv"
    status = main(["sweep", "accel_frozen_snow", "--engine", "bullet", "--workers", "2",
                   "--set", "sensors.seed=2,2,2", "--out", str(out)])
    assert status == 3
    assert_one_error_line(capsys.readouterr().err, "worker process ended without its results")
    assert not out.exists()


def test_the_overlay_draws_each_distinct_slip_target_once(written_runs) -> None:
    """A drive (i_d = 0.2) and a brake (-0.2) overlaid: two target lines; a run whose target
    is unknown adds none; every run is in the slip axis's legend under its label."""
    from stctv_bullet.plots import comparison_figure
    from stctv_bullet.results import read_run

    tc, no_tc = written_runs
    runs = {"drive": read_run(tc).columns, "drive again": read_run(no_tc).columns,
            "brake": read_run(tc).columns}
    fig = comparison_figure(runs, "overlay", [0.2, 0.2, -0.2])
    slip_axis = fig.axes[0]
    flat = sorted(line.get_ydata()[0] for line in slip_axis.get_lines()
                  if line.get_linestyle() == ":")
    assert flat == [-0.2, 0.2]
    legend = [text.get_text() for text in slip_axis.get_legend().get_texts()]
    assert legend == ["drive", "drive again", "brake", "i_d = 0.2", "i_d = -0.2"]
    unknown = comparison_figure({"drive": runs["drive"]}, "overlay", [None])
    assert [line.get_linestyle() for line in unknown.axes[0].get_lines()] == ["-"]


@pytest.mark.parametrize("engine, settings, reasons", [
    ("analytic", ['controller.estimator="model"'], ["realistic sensors"]),
    # a start whose demand comes with a step at 0 (the same run, byte for byte)
    ("analytic", ['controller.estimator="model"', "driver.torque=0.0",
                  "driver.steps=[[0.0, 10000.0]]"], ["realistic sensors"]),
    ("analytic", [], []),  # the shipped acceleration estimate
    ("analytic", ['controller.estimator="model"', "sensors.ideal=true"], []),
    ("analytic", ['controller.estimator="model"', "controller.enabled=false"], []),
    # from 1 m/s the model estimate reaches its target (README, "The estimator near rest")
    ("analytic", ['controller.estimator="model"', "initial.va=1.0", "initial.vt=1.0"], []),
    ("bullet", ['controller.estimator="model"', "sensors.ideal=true"], ["bullet engine"]),
    ("bullet", ['controller.estimator="model"'], ["realistic sensors", "bullet engine"]),
])
def test_run_notes_the_model_estimate_where_it_goes_wrong_and_goes_on(
        engine: str, settings: list[str], reasons: list[str], tmp_path: Path, capsys) -> None:
    words = [word for text in settings for word in ("--set", text)]
    assert main(["run", "--engine", engine, "--out", str(tmp_path / "run"),
                 "--set", "scenario.duration=0.02", *words]) == 0
    err = capsys.readouterr().err.splitlines()
    # the estimator's caution (a key that changes nothing has its own note)
    notes = [line for line in err if line.startswith("note:") and "--set" not in line]
    assert len(notes) == (1 if reasons else 0)
    if "controller.enabled=false" in settings:
        assert any(line.startswith("note: --set controller.estimator changes nothing")
                   for line in err)
    if reasons:
        assert "accel_frozen_snow.toml" in notes[0] and '"The estimator near rest"' in notes[0]
        named = [reason for reason in ("realistic sensors", "bullet engine") if reason in notes[0]]
        assert named == reasons
    assert (tmp_path / "run" / "summary.json").is_file()


def test_compare_notes_the_model_estimate_on_the_multibody(tmp_path: Path, capsys) -> None:
    assert main(["compare", "--out", str(tmp_path / "cmp"), "--set", "scenario.duration=0.02",
                 "--set", 'controller.estimator="model"', "--set", "sensors.ideal=true"]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "bullet engine" in notes[0]


def test_braking_with_the_model_estimate_is_not_noted(tmp_path: Path, capsys) -> None:
    """From speed the model estimate brakes as the acceleration one does (README)."""
    assert main(["run", "brake_frozen_snow", "--engine", "analytic", "--out", str(tmp_path),
                 "--set", "scenario.duration=0.05", "--set", 'controller.estimator="model"']) == 0
    assert "note:" not in capsys.readouterr().err


def test_sweep_notes_how_many_runs_the_model_estimate_concerns(tmp_path: Path, capsys) -> None:
    assert main(["sweep", "--set", 'controller.estimator="model","acceleration"',
                 "--set", "scenario.duration=0.05", "--out", str(tmp_path / "s.csv")]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and ": 1 of 2 runs: " in notes[0]


@pytest.mark.parametrize("command, engine_args, noted", [
    ("run", ["--engine", "analytic"], True),
    ("sweep", [], True),  # the analytic engine
    ("run", ["--engine", "bullet"], False),
])
def test_per_side_is_noted_where_the_tracks_are_one(command: str, engine_args: list[str],
                                                    noted: bool, tmp_path: Path, capsys) -> None:
    """The analytic engine has one track: ``per_side`` changes nothing there, and says so."""
    out = ["--out", str(tmp_path / ("s.csv" if command == "sweep" else "run"))]
    per_side = "controller.per_side=true" + (",false" if command == "sweep" else "")
    assert main([command, *engine_args, *out, "--set", "scenario.duration=0.02",
                 "--set", per_side]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    if noted:
        assert len(notes) == 1 and "per_side = true" in notes[0] and "tracks are one" in notes[0]
        assert (": 1 of 2 runs: " in notes[0]) == (command == "sweep")
    else:
        assert notes == []


@pytest.mark.parametrize("command", [
    ["run", "--engine", "bullet", "--set", "vehicle.jw=1"],
    ["compare", "--set", "vehicle.jw=1"],
    ["sweep", "--engine", "bullet", "--set", "vehicle.jw=77,1"],
])
def test_a_vehicle_the_multibody_cannot_be_is_refused_before_anything_runs(
        command: list[str], tmp_path: Path, capsys) -> None:
    out = tmp_path / ("s.csv" if command[0] == "sweep" else "out")
    assert main([*command, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "[vehicle] jw: 1 kg m^2" in err[0]
    assert "the bullet engine cannot build this vehicle" in err[0] and "from --set" in err[0]
    assert not out.exists()


@pytest.mark.parametrize("setting, key", [
    ("vehicle.hull_mass=12000", "mass"),
    ("vehicle.sprocket_spin_inertia=100", "jw"),
    ("vehicle.hull_roof_height=0.3", "ground_clearance"),
])
def test_the_refusal_names_the_set_that_made_the_vehicle_unbuildable(
        setting: str, key: str, tmp_path: Path, capsys) -> None:
    """The key the problem is about keeps its file's value; the --set of another key made it."""
    assert main(["run", "--engine", "bullet", "--out", str(tmp_path / "r"),
                 "--set", setting]) == 2
    err = capsys.readouterr().err.strip()
    assert f"[vehicle] {key}: " in err and err.endswith(f"(from --set {setting!r})")


def test_a_results_file_that_cannot_be_written_after_the_run_is_one_line(
        tmp_path: Path, capsys, monkeypatch) -> None:
    """The folder was proved writable before the run; a disk that fills up while the plot is
    written ends the command with one line naming that file, exit 1, the files written before
    it listed and the run's numbers printed."""
    from stctv_bullet import plots

    def full_disk(columns, path, *args, **kwargs):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(plots, "plot_run", full_disk)
    out = tmp_path / "r"
    assert main(["run", "--engine", "analytic", "--out", str(out),
                 "--set", "scenario.duration=0.05"]) == 1
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    expected = (f"error: {out / 'plot.png'}: cannot write it (No space left on device); the "
                "files written before it, if any, are listed above")
    assert err == [expected]
    written = [line for line in captured.out.splitlines() if line.startswith("wrote ")]
    assert written == [f"wrote {out / name}" for name in
                       ("trajectory.csv", "summary.json", "scenario.toml")]
    assert sorted(path.name for path in out.iterdir()) == ["scenario.toml", "summary.json",
                                                          "trajectory.csv"]
    assert "final speed" in captured.out


def test_an_output_that_cannot_be_said_does_not_stop_the_files(tmp_path: Path) -> None:
    """stdout on a full device: every results file is still written, then one line, exit 1."""
    out = tmp_path / "r"
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "stctv_bullet", "run", "--engine",
                               "analytic", "--out", str(out), "--set", "scenario.duration=0.05"],
                              stdout=full, stderr=subprocess.PIPE, text=True, timeout=120,
                              check=False)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1] == (
        "error: cannot write the command's output (No space left on device)")
    assert sorted(path.name for path in out.iterdir()) == ["plot.png", "scenario.toml",
                                                           "summary.json", "trajectory.csv"]


def test_a_comparison_that_stops_early_leaves_nothing_of_the_last_one(tmp_path: Path) -> None:
    """A bullet run that diverges ends compare after its own files: the last comparison's
    analytic run and figures must not stay beside them."""
    out = tmp_path / "cmp"
    assert main(["compare", "--out", str(out), "--set", "scenario.duration=0.02"]) == 0
    assert (out / "comparison.json").is_file() and (out / "analytic" / "plot.png").is_file()
    first = {path: path.stat().st_mtime_ns for path in out.rglob("*") if path.is_file()}
    assert main(["compare", "--out", str(out), "--set", "scenario.duration=0.02",
                 "--set", "bullet.gear_error_max=1e-15"]) == 3
    left = [path for path in out.rglob("*") if path.is_file()]
    assert left and not any(path.name.startswith("comparison.") for path in left)
    # every file that is left was written by the second comparison
    assert all(path.stat().st_mtime_ns != first.get(path) for path in left)
    # and the analytic run's folder, made writable before the runs, is not left empty
    assert sorted(path.name for path in out.iterdir()) == ["bullet"]


def test_a_slope_too_stiff_to_integrate_names_the_terrain_set_that_made_it(
        tmp_path: Path, capsys) -> None:
    """The file's jw is the reference one; the --set of the snow made the slope steep."""
    assert main(["run", "--engine", "analytic", "--out", str(tmp_path / "r"),
                 "--set", "terrain.kw=1e-9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "RK4 substeps per simulated second" in err[0]
    assert err[0].endswith("(from --set 'terrain.kw=1e-9')") and "terrain.kw" in err[0]
    assert not (tmp_path / "r").exists()


def test_a_results_folder_never_mixes_two_runs(tmp_path: Path) -> None:
    """A run written without its plot (stopped while plotting, or with no rows to plot) must
    not leave the previous run's plot beside its own table."""
    from stctv_bullet.runner import write_run

    out = tmp_path / "r"
    assert main(["run", "--engine", "analytic", "--out", str(out),
                 "--set", "scenario.duration=0.05"]) == 0
    assert (out / "plot.png").is_file()
    written = write_run(analytic_run("accel_frozen_snow", True), out, plot=False)
    assert sorted(path.name for path in written) == ["scenario.toml", "summary.json",
                                                     "trajectory.csv"]
    assert sorted(path.name for path in out.iterdir()) == ["scenario.toml", "summary.json",
                                                           "trajectory.csv"]


def test_commands_that_draw_nothing_do_not_import_matplotlib() -> None:
    """matplotlib's import is ~0.8 s of a process here: list, sweep and bench start without it,
    as a sweep's summary or a list needs no figure."""
    code = ("import sys, stctv_bullet.cli, stctv_bullet.runner, stctv_bullet.compare, "
            "stctv_bullet.batch; print('matplotlib' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=120)
    assert proc.stdout.strip() == "False"


@pytest.mark.parametrize("command", [["run"], ["compare"], ["plot", "x"], ["terrain"],
                                     ["sweep", "--set", "controller.lam=4,8"], ["bench"]])
def test_an_empty_out_is_bad_input(command: list[str], tmp_path: Path, capsys,
                                   monkeypatch) -> None:
    """--out '' fell back to the default folder without a word."""
    monkeypatch.chdir(tmp_path)
    assert main([*command, "--out", ""]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: --out is empty; give a path, or leave --out out for the default")
    assert list(tmp_path.iterdir()) == []


def test_the_version(capsys) -> None:
    from stctv_bullet import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"stctv-bullet {__version__}"


def test_a_results_folder_whose_name_is_too_long_is_bad_input(tmp_path: Path, capsys) -> None:
    """A name the file system refuses to look at fails before the run, as an unwritable
    folder does (it failed after the run, on its first file, with exit 1)."""
    out = tmp_path / ("b" * 300)
    assert main(["run", "--engine", "analytic", "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: {out}: cannot write results there (File name too long)")
    assert main(["run", "--engine", "analytic", "--set", f"scenario.name={'a' * 201!r}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "[scenario] name: " in err and "at most 200 bytes" in err


def test_a_scenario_file_of_any_name_gives_a_scenario_toml_that_reads_back(tmp_path: Path) -> None:
    """The file's name goes into the written scenario's header comment, where TOML allows no
    control character: a name with one (DEL here) is written escaped."""
    odd = tmp_path / "odd\x7fname.toml"
    odd.write_text('[scenario]\nname = "odd"\nduration = 0.05\n')
    assert main(["run", str(odd), "--engine", "analytic", "--out", str(tmp_path / "a")]) == 0
    written = (tmp_path / "a" / "scenario.toml").read_text()
    assert "From odd\\x7fname.toml" in written
    assert main(["run", str(tmp_path / "a" / "scenario.toml"), "--engine", "analytic",
                 "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a" / "trajectory.csv").read_bytes() == \
        (tmp_path / "b" / "trajectory.csv").read_bytes()


def test_a_default_folder_of_other_settings_is_replaced_with_a_note(tmp_path: Path, monkeypatch,
                                                                   capsys) -> None:
    """The default results/<scenario>/ of a level run, run again on a slope, is replaced: a
    note says what differed and that --out keeps both (the slope's compare replaced the level
    one without a word); the same settings again, or a folder of one's own choosing, get none."""
    monkeypatch.chdir(tmp_path)
    short = ["--engine", "analytic", "--set", "scenario.duration=0.05"]
    assert main(["run", *short]) == 0
    assert "note:" not in capsys.readouterr().err
    assert main(["run", *short]) == 0  # a run again
    assert "held a run" not in capsys.readouterr().err
    assert main(["run", *short, "--set", "terrain.grade_deg=5.71"]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if "held a run" in line]
    expected = (f"note: {Path('results', 'accel_frozen_snow')} held a run of other settings "
                "(terrain.grade_deg=0.0 -> 5.71); this one replaces it (give --out DIR to keep "
                "both)")
    assert notes == [expected]
    assert main(["run", *short, "--out", str(Path("results", "accel_frozen_snow"))]) == 0
    assert "held a run" not in capsys.readouterr().err
    # another engine's run of the same settings is named by its engine; a key on one side
    # only reads "(none)"; an unreadable summary still lets the settings be told
    scenario = cli.load("accel_frozen_snow", ["scenario.duration=0.05"])
    folder = Path("results", "accel_frozen_snow")
    cli._note_replaced(folder, scenario, "bullet")
    assert "(engine analytic -> bullet)" in capsys.readouterr().err
    (folder / "summary.json").write_text("[1, 2]")
    crossing = cli.load("accel_frozen_snow", ["scenario.duration=0.05",
                                              "terrain_change.distance=3.0"])
    cli._note_replaced(folder, crossing, "bullet")
    assert "terrain_change.distance=(none) -> 3.0" in capsys.readouterr().err


def test_a_default_sweep_table_of_another_grid_is_replaced_with_a_note(tmp_path: Path,
                                                                      monkeypatch,
                                                                      capsys) -> None:
    """results/<name>_sweep.csv is a sweep's default table: one of another grid is replaced
    with a note, the same sweep again gets none."""
    monkeypatch.chdir(tmp_path)
    short = ["--set", "scenario.duration=0.05"]
    other_keys = ("grid over controller.lam, scenario.duration -> controller.eta, "
                  "scenario.duration")
    table = Path("results", "accel_frozen_snow_sweep.csv")
    for grid, noted in (("controller.lam=4,8", None), ("controller.lam=4,8", None),
                        ("controller.lam=2,3", "the grid's values"),
                        ("controller.eta=100,200", other_keys)):
        assert main(["sweep", "--set", grid, *short]) == 0
        notes = [line for line in capsys.readouterr().err.splitlines() if "held a sweep" in line]
        expected = (f"note: {table} held a sweep of other settings ({noted}); this one "
                    "replaces it (give --out FILE.csv to keep both)")
        assert notes == ([] if noted is None else [expected])


def test_a_braking_sweeps_table_shows_the_stop_time() -> None:
    """A braking sweep's terminal table has the stopping time beside the distance (its final
    speed is only where the last row fell below the stop speed)."""
    from stctv_bullet.cli import sweep_table_lines

    rows = [({"controller.lam": lam}, {"status": "stopped", "final_speed": 0.0487,
                                       "stop_distance": distance, "stop_time": time})
            for lam, distance, time in ((4.0, 33.25, 4.41), (8.0, 32.98, 4.38))]
    header, units, _, second = sweep_table_lines(rows)
    assert "stop distance" in header and "stop time" in header
    assert units.split()[-2:] == ["m", "s"]
    assert second.split() == ["8.0", "0.0487", "32.98", "4.38"]  # a setting as TOML writes it
