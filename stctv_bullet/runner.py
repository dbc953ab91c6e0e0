"""Running a scenario on an engine and writing its results folder.

A results folder holds ``trajectory.csv`` (one row per control tick), ``summary.json`` (metrics,
units, provenance) and ``plot.png``. Every file is written atomically, and nothing in it depends
on the clock, the working directory or the machine's paths, so the same scenario and seed give
the same bytes.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .checks import CheckResult
from .loop import RunResult, run_closed_loop
from .params import TERRAIN_PRESETS, VEHICLE_PRESETS, Scenario, ground_name
from .plants.base import Plant
from .results import (
    COLUMN_DESCRIPTIONS,
    METRIC_UNITS,
    Announcer,
    atomic_write_text,
    json_text,
    printable,
    settling_band,
    time_reached,
)
from .scenario import check_scenario, scenario_toml
from .terrain import peak_slip

#: Engines by name; the first is the default of ``run``.
ENGINES = ("bullet", "analytic")

#: The files :func:`write_run` writes into a results folder.
RUN_FILES = ("trajectory.csv", "summary.json", "scenario.toml", "plot.png")


class OutputError(OSError):
    """The results folder cannot be created or written."""


def make_plant(engine: str, scenario: Scenario, gui: bool = False) -> Plant:
    """Build a fresh plant of the named engine for a scenario.

    Parameters
    ----------
    engine : {"bullet", "analytic"}
    scenario : Scenario
    gui : bool
        Open PyBullet's window (bullet engine only; needs a display).
    """
    if engine == "analytic":
        from .plants.analytic import AnalyticPlant

        return AnalyticPlant(scenario)
    if engine == "bullet":
        from .plants.bullet import BulletPlant

        return BulletPlant(scenario, gui=gui)
    raise ValueError(f"unknown engine {engine!r}; allowed: {', '.join(ENGINES)}")


def run_scenario(scenario: Scenario, engine: str, gui: bool = False,
                 progress: bool = False) -> RunResult:
    """Run a scenario on an engine, with a progress bar on stderr if asked for.

    The bar appears only once a run has taken more than a second, and only on a terminal.

    Raises
    ------
    ScenarioError
        A value a scenario file could not hold (checked before the plant is built).
    """
    check_scenario(scenario)
    plant = make_plant(engine, scenario, gui=gui)
    bar = callback = None
    if progress:
        bar, callback = progress_bar(
            f"{scenario.name} [{engine}]", round(scenario.run.duration, 6),
            "{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s sim [{elapsed}<{remaining}]")
    try:
        return run_closed_loop(scenario, plant, engine, progress=callback, checked=True)
    finally:
        plant.close()
        if bar is not None:
            bar.close()


def progress_bar(desc: str, total: float | None,
                 bar_format: str) -> tuple[Any, Callable[[float], None]]:
    """A progress bar on stderr, and the callback that moves it.

    The bar appears once its run has taken a second, and only on a terminal; the callback takes
    the progress so far (simulated seconds; for a sweep on the engine, runs finished) and
    redraws at most every 0.05 of it. Progress that goes back (the next group of a sweep starts
    at 0) counts on from there. Close the bar when done.

    Parameters
    ----------
    desc : str
        Shown before the bar.
    total : float or None
        Progress to come (None: unknown, no percentage).
    bar_format : str
        tqdm's format.
    """
    from tqdm import tqdm

    class Bar(tqdm):
        # No monitor thread: a batch may fork worker processes, which a running thread makes
        # unsafe (a lock held at the fork stays held in the child).
        monitor_interval = 0

    bar = Bar(total=total, unit="s", delay=1.0, file=sys.stderr, desc=desc, disable=None,
              leave=False, bar_format=bar_format)
    last = [0.0]

    def advance(t: float) -> None:
        if t - last[0] >= 0.05 or t < last[0]:
            bar.update(max(t - last[0], 0.0))
            last[0] = t

    return bar, advance


def prepare_output_dir(path: str | Path, files: Sequence[str] = ()) -> Path:
    """Create the results folder and prove it is writable, before any simulation runs.

    Parameters
    ----------
    path : str or Path
        The folder.
    files : sequence of str
        The files that will be written, relative to ``path``; one in a subfolder
        (``"bullet/summary.json"``) has that subfolder created and proved writable too. A folder
        in the place of one of them is refused before anything is created: the write would
        otherwise fail only once the runs are done.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputError
        With a one-line message naming the folder, or the folder in a file's place.
    """
    path = Path(path)
    targets = [path / name for name in files]
    folders = list(dict.fromkeys([path, *(target.parent for target in targets)]))
    try:  # a path the system refuses to look at (a name too long) is one to write to neither
        for target in targets:
            if target.is_dir():
                raise OutputError(f"{target}: is a folder, where a results file of that name "
                                  "is to be written; remove it or write the results elsewhere")
        for folder in folders:  # all checked before any is made: a refusal leaves nothing
            blocker = next((up for up in (folder, *folder.parents)
                            if up.exists() and not up.is_dir()), None)
            if blocker is not None:
                needs = next((target for target in targets if target.parent == folder), folder)
                raise OutputError(f"{blocker}: is a file, where a folder is needed to write "
                                  f"{needs}")
    except OutputError:
        raise
    except OSError as err:
        raise OutputError(f"{path}: cannot write results there ({err.strerror or err})") from None
    for folder in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=folder)
            os.close(fd)
            os.unlink(probe)
        except OSError as err:
            raise OutputError(f"{folder}: cannot write results there "
                              f"({err.strerror or err})") from None
    return path


def crossing_distances(scenario: Scenario) -> tuple[float, float] | None:
    """The distances (m) at which the front of the contact reaches ``[terrain_change]``'s
    boundary and its rear passes it, for the figures; None without a change."""
    change = scenario.terrain_change
    if change is None:
        return None
    return change.distance, change.distance + scenario.vehicle.track_length


def terrain_change_document(scenario: Scenario, columns: Mapping[str, np.ndarray] | None = None,
                            ) -> dict[str, Any] | None:
    """``[terrain_change]`` as the results' JSON records it (None where the ground does not
    change): the distance to the new ground (m), the preset it was built from (None: from
    the ground at the start), the values in which it differs from the ground at the start,
    its name (:meth:`~stctv_bullet.params.TerrainChange.name`), and, given a run's trajectory
    ``columns``, when the front of the contact reached the boundary and when its rear passed
    it (s; None where the run did not get there)."""
    change = scenario.terrain_change
    if change is None:
        return None
    document: dict[str, Any] = {"distance": change.distance, "preset": change.preset or None,
                                "changed": change.changed(scenario.terrain),
                                "name": change.name(scenario.terrain)}
    if columns is not None:
        for key, reach in zip(("front_reached_s", "rear_passed_s"),
                              crossing_distances(scenario)):
            document[key] = time_reached(columns, reach)
    return document


def summary_document(result: RunResult, checks: Sequence[CheckResult] = ()) -> dict[str, Any]:
    """The content of ``summary.json`` for a run, with the outcome of its ``--check``s
    (:class:`~stctv_bullet.checks.CheckResult`; the key only where there are any)."""
    scenario = result.scenario
    units = result.trajectory.units
    metrics = result.summary()
    document = {
        "scenario": scenario.name,
        "description": scenario.description,
        "source": Path(scenario.source).name if scenario.source else "",
        "engine": result.engine,
        "version": __version__,
        "status": result.status,
        "interrupted": result.status == "interrupted",
        "reason": result.reason,
        "vehicle": scenario.vehicle_preset,
        "terrain": scenario.terrain_preset,
        # The preset with what --set or the file changed of it (the preset alone hides that).
        "ground": ground_name(scenario.terrain, scenario.terrain_preset),
        "grade_deg": scenario.terrain.grade_deg,
        "terrain_change": terrain_change_document(scenario, result.trajectory.as_dict()),
        "sensors": "ideal" if scenario.sensors.ideal else f"realistic, seed {scenario.sensors.seed}",
        "traction_control": scenario.controller.enabled,
        "metrics": {k: v for k, v in metrics.items() if k in METRIC_UNITS},
        "metric_units": {k: u for k, u in METRIC_UNITS.items() if k in metrics},
        "settling_band": settling_band(result.slip_target),
        "rows": len(result.trajectory),
        "columns": {
            name: {"unit": unit,
                   "description": COLUMN_DESCRIPTIONS.get(
                       name, result.column_descriptions.get(name, "engine quantity"))}
            for name, unit in units.items()
        },
    }
    if checks:
        document["checks"] = [check.document() for check in checks]
    return document


def scenario_header(result: RunResult) -> str:
    """The comment at the top of a run's ``scenario.toml``: what it is and how to run it again.

    Parameters
    ----------
    result : RunResult
        The run.

    Returns
    -------
    str
        Lines without their ``#`` (:func:`~stctv_bullet.scenario.scenario_toml` adds them).
        The scenario's file is named without its folder, so that the bytes do not depend on
        where it lies, and with any control character escaped.
    """
    scenario = result.scenario
    source = Path(scenario.source).name if scenario.source else "Python"
    # A comment holds no control character: a file name's would make the file no TOML.
    source = printable(source)
    lines = [f"The whole scenario of a run of stctv-bullet {__version__}: every key, defaults included.",
             f"From {source}, run on the {result.engine} engine; the same trajectory again:",
             f"  stctv-bullet run PATH/scenario.toml --engine {result.engine}"]
    presets = [(what, name) for what, name, known in (
        ("vehicle", scenario.vehicle_preset, VEHICLE_PRESETS),
        ("terrain", scenario.terrain_preset, TERRAIN_PRESETS),
        ("terrain_change", scenario.terrain_change.preset if scenario.terrain_change else "",
         TERRAIN_PRESETS)) if name and name not in known]
    for what, name in presets:
        lines.append(f"[{what}] was named {name!r} in Python, which is no preset: its values are "
                     f"all here")
    return "\n".join(lines)


def write_run(result: RunResult, out_dir: str | Path, plot: bool = True,
              on_written: Callable[[Path], None] | None = None,
              checks: Sequence[CheckResult] = ()) -> list[Path]:
    """Write ``trajectory.csv``, ``summary.json``, ``scenario.toml`` and ``plot.png`` of a run
    into a folder.

    ``scenario.toml`` is the whole scenario of the run, every key with the value it had
    (``--set`` overrides and defaults included), so that the folder says what was run and
    ``stctv-bullet run DIR/scenario.toml`` runs it again with the same trajectory, byte for
    byte.

    Each file is written whole or not at all, and the folder never mixes two runs: a previous
    run's files are removed first, so a write stopped half-way (a signal while plotting, a
    full disk) leaves this run's files so far and none of the last one's. ``on_written`` is
    called with each file once it is written, so that a command can say what exists before a
    later write fails; if it fails itself (a closed stdout), the remaining files are written
    first and its error raised then.
    """
    out_dir = Path(out_dir)
    scenario = result.scenario
    done = Announcer(on_written)
    csv_path, summary_path, scenario_path, plot_path = paths = [out_dir / name
                                                                for name in RUN_FILES]
    for path in paths:
        path.unlink(missing_ok=True)
    atomic_write_text(csv_path, result.trajectory.csv_text())
    done(csv_path)
    atomic_write_text(summary_path, json_text(summary_document(result, checks)))
    done(summary_path)
    atomic_write_text(scenario_path, scenario_toml(scenario, scenario_header(result)))
    done(scenario_path)
    if plot and len(result.trajectory):
        # matplotlib takes ~0.8 s to import here: only the commands that draw pay for it.
        from .plots import plot_run

        peak = peak_slip(scenario.vehicle, scenario.terrain)
        sign = -1.0 if scenario.braking else 1.0
        change = scenario.terrain_change
        crossing = new_peak = None
        if change is not None:
            crossing = crossing_distances(scenario)
            new_peak = sign * peak_slip(scenario.vehicle, change.terrain)
        plot_run(result.trajectory.as_dict(), plot_path,
                 f"{scenario.title} [{result.engine}]: slip ratio vs time",
                 result.slip_target, sign * peak, crossing, new_peak,
                 change.name(scenario.terrain) if change is not None else "",
                 ground_name(scenario.terrain, scenario.terrain_preset)
                 if change is not None else "")
        done(plot_path)
    return done.finish()
