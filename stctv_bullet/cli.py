"""The ``stctv-bullet`` command line.

Exit status: 0 done, 2 bad input (scenario, options, output folder), 3 the simulation diverged
or the vehicle rolled back, 4 done but a ``--check`` failed, 130 interrupted by Ctrl-C (SIGINT),
143 stopped by SIGTERM, 1 standard output closed early (the reader of ``| head`` gone). Every
error is one line on stderr.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import math
import os
import signal
import sys
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NoReturn, Sequence

from . import __version__
from .batch import WorkerProcessDied
from .checks import Check
from .loop import RunInterrupted, RunResult
from .params import TERRAIN_PRESETS, VEHICLE_PRESETS, Scenario, ground_name
from .results import (
    CUT_SHORT_STATUSES,
    FINISHED_STATUSES,
    METRIC_LABELS,
    METRIC_UNITS,
    Announcer,
    atomic_write_text,
    format_number,
    json_text,
    metrics_where,
    printable,
    settling_band,
)
from .scenario import ScenarioError

DEFAULT_SCENARIO = "accel_frozen_snow"
EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
#: The run or comparison is done and written, and a --check failed (a CI job's gate).
EXIT_CHECK_FAILED = 4
#: Standard output closed before all was written: what Python's documentation recommends (its
#: note on SIGPIPE in the signal module) and Python itself exits with on EPIPE.
EXIT_BROKEN_PIPE = 1
#: A file could not be written after the work was done (a folder removed, a full disk).
EXIT_CANNOT_WRITE = 1

#: The printed summary's label column (characters): its longest label, "torque rate rms".
SUMMARY_LABEL_WIDTH = 16

#: What a traction curve of ``terrain`` follows: these tables, and the keys that set the slip
#: target it draws (its value, whether there is one, and its sign).
CURVE_TABLES = ("terrain", "terrain_change", "vehicle")
CURVE_KEYS = ("controller.slip_target", "controller.enabled", "driver.torque")

#: The files of ``terrain``.
TERRAIN_FILES = ("terrain.csv", "terrain.json", "terrain.png")


class CliError(Exception):
    """A one-line error for the user, with its exit status."""

    def __init__(self, message: str, status: int = EXIT_BAD_INPUT) -> None:
        super().__init__(message)
        self.status = status


def parse_assignment(text: str) -> tuple[str, Any]:
    """``table.key=value`` -> (``"table.key"``, value), the value read as TOML (else a string)."""
    key, value = _split_assignment(text, "table.key=value, e.g. controller.eta=8000")
    return key, parse_value(value)


def _split_assignment(text: str, expected: str, need_value: bool = False) -> tuple[str, str]:
    """A ``--set`` argument as (key, value text), both stripped; ``expected`` ends the error."""
    key, sep, value = text.partition("=")
    table, _, name = key.strip().partition(".")
    if (not sep or not table or not name or "." in name
            or (need_value and not value.strip())):
        raise CliError(f"--set {text!r}: expected {expected}")
    return key.strip(), value.strip()


def parse_value(text: str) -> Any:
    """A TOML value (number, boolean, quoted string), or the bare text as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def find_scenario_file(name: str, note: bool = True) -> Path:
    """The file of a scenario given by name or path (``scenario.find_scenario``); with
    ``note``, a ``note:`` on stderr when a name finds a file of ``./scenarios/`` that hides
    the shipped scenario of that name (the shipped one is what the README's numbers are of).

    Raises
    ------
    CliError
        Nothing of that name, or the path of a folder (said as such: "no such file" would be
        wrong).
    """
    from .scenario import SCENARIO_DIR, ScenarioError, find_scenario

    if not name.strip():  # Path("") is the working folder
        raise CliError("the scenario is empty; give a scenario's .toml file or its name "
                       "(stctv-bullet list shows them)")
    try:
        path = find_scenario(name)
    except ScenarioError as err:
        # Only when the lookup fails: a folder in the working directory may share a
        # scenario's name.
        if Path(name).exists() and not Path(name).is_dir():  # a device, a pipe
            raise CliError(f"{name}: is not a regular file; give a scenario's .toml file or "
                           "its name (stctv-bullet list shows them)") from None
        if Path(name).is_dir():
            raise CliError(f"{name}: is a folder, not a scenario file; give a scenario's .toml "
                           "file or its name (stctv-bullet list shows them)") from None
        raise CliError(str(err)) from None
    shipped = SCENARIO_DIR / path.name
    # A copy of the shipped file (the checkout's scenarios beside an installed package) hides
    # nothing.
    if note and not Path(name).is_file() and shipped.is_file() \
            and path.resolve() != shipped.resolve() \
            and not filecmp.cmp(path, shipped, shallow=False):
        print(f"note: {name} is {path}, which hides the shipped scenario of that name (give "
              f"its path to run that one: {shipped})", file=sys.stderr)
    return path


def load(name: str, overrides: Sequence[str] = ()) -> Scenario:
    """Find, read, override and validate a scenario; errors become :class:`CliError`."""
    from .scenario import (
        apply_overrides,
        check_scenario,
        read_scenario_dict,
        scenario_from_dict,
    )

    path = find_scenario_file(name)
    assignments: dict[str, Any] = {}
    for text in overrides:
        key, value = parse_assignment(text)
        if key in assignments:  # one of the two would be dropped without a word
            raise CliError(f"--set {key} given twice; give it once")
        assignments[key] = value
    try:
        data = read_scenario_dict(path)
        if assignments:
            data = apply_overrides(data, assignments)
        scenario = scenario_from_dict(data, source=str(path))
        # What the run will check again, before any folder is made: a preset's own numbers
        # too, which the file's keys do not show.
        check_scenario(scenario)
        return scenario
    except ScenarioError as err:
        raise CliError(_blame_set(err, overrides)) from None


def _caution(runs: Sequence[Scenario], engines: Sequence[str]) -> None:
    """Print, on stderr, what the runs' settings are known to do on ``engines`` that their
    user may not expect (one line, prefixed ``note:``, counting the runs it concerns when
    there are several); the command goes on."""
    from .controller import per_side_caution
    from .estimators import estimator_caution, terrain_change_caution

    for caution in (estimator_caution, per_side_caution, terrain_change_caution):
        notes = [note for note in (caution(run, engines) for run in runs) if note is not None]
        if notes:
            count = f"{len(notes)} of {len(runs)} runs: " if len(runs) > 1 else ""
            print(f"note: {runs[0].source}: {count}{notes[0]}", file=sys.stderr)


def _note_unread(keys: Sequence[str], runs: Sequence[Scenario]) -> None:
    """A ``note:`` on stderr for each key given with ``--set`` that changes nothing the
    vehicle does in some of the runs (``scenario.unread_in_scenario``); the command goes on."""
    from .scenario import unread_in_scenario

    for key in dict.fromkeys(keys):
        reasons = [reason for reason in (unread_in_scenario(key, run) for run in runs) if reason]
        if reasons:
            count = f" in {len(reasons)} of {len(runs)} runs" if len(runs) > 1 else ""
            print(f"note: --set {key} changes nothing the vehicle does{count}: {reasons[0]}",
                  file=sys.stderr)


def _blame_set(err: Exception, texts: Sequence[str], sweep: bool = False) -> str:
    """A scenario error's line, naming the ``--set`` argument (one of ``texts``, already
    parsed once) when that is where the bad value came from: the message names the file,
    which does not hold it. Off a ``sweep``, a value with commas is pointed to the sweep."""
    # The key's own --set first; else one of a key the problem also depends on.
    for key in (getattr(err, "key", None), *getattr(err, "related", ())):
        for text in texts:
            given, value = _split_assignment(text, "")
            if given == key:
                # several values, as sweep takes them, are one string to run and compare
                # (a comma inside an array or a quoted string is the value's own)
                several = ("; several values are a sweep: stctv-bullet sweep ... --set "
                           f"{text}" if len(_top_level_items(value)) > 1
                           and "the string" in str(err) and not sweep else "")
                return f"{err} (from --set {text!r}){several}"  # !r: one line, whatever it holds
    return str(err)


def _check_buildable(scenario: Scenario, overrides: Sequence[str]) -> None:
    """Refuse, before anything runs, a vehicle the bullet engine cannot build (one line
    naming the file, the key and the ``--set`` it came from)."""
    from .plants.bullet.urdf import check_buildable
    from .scenario import ScenarioError

    try:
        check_buildable(scenario)
    except ScenarioError as err:
        raise CliError(_blame_set(err, overrides)) from None


def _print_summary(result: RunResult) -> None:
    m = result.summary()
    rows = [
        ("scenario", m["scenario"], ""),
        ("engine", m["engine"], ""),
        ("status", m["status"], ""),
        # The ground and the slope change every figure below: say so beside them.
        ("ground", ground_name(result.scenario.terrain, result.scenario.terrain_preset), ""),
    ]
    grade = result.scenario.terrain.grade_deg
    if grade != 0.0:
        rows.append(("grade", grade, "deg"))
    change = result.scenario.terrain_change
    if change is not None:  # and so does a second ground
        rows.append(("new ground", change.name(result.scenario.terrain), ""))
        rows.append(("new ground at", change.distance, "m"))
    # what the run gave (the stop only where there is one: a driving run has no stop keys)
    shown = [name for name in metrics_where(outcome=True) if name in m]
    rows += [
        (METRIC_LABELS["slip_target"], m["slip_target"], "-"),
        # settling_time and in_band_share are taken in this band, which follows the target
        ("band, +/-", settling_band(m["slip_target"]), "-"),
        *[(METRIC_LABELS[name], m[name], METRIC_UNITS[name]) for name in shown],
    ]
    for label, value, unit in rows:
        if isinstance(value, float):
            value = f"{value:.4g}"
        elif value is None:
            value = "-"
        print(f"  {label:<{SUMMARY_LABEL_WIDTH}} {value:>12} {unit}")


def _exit_status(result: RunResult) -> int:
    if result.status in CUT_SHORT_STATUSES:
        ended = "diverged" if result.status == "diverged" else "ended"  # the reason says how
        print(f"error: {result.scenario.name} [{result.engine}] {ended}: {result.reason}; "
              "trajectory so far kept", file=sys.stderr)
        return EXIT_DIVERGED
    if result.status == "interrupted":
        print(f"error: {result.scenario.name} [{result.engine}] {result.reason}; "
              "trajectory so far kept", file=sys.stderr)
        return 128 + (result.signal_number or signal.SIGINT)
    return 0


def _raise_interrupt(signum: int, frame: object) -> None:
    raise RunInterrupted(signum)


def _output_file(out: str, example: str) -> Path:
    """``--out`` of a command that writes one file; ``example`` is a file name for the hint.

    Raises
    ------
    CliError
        ``out`` is an existing folder (checked before anything runs: the write would fail only
        at the end).
    """
    path = Path(out)
    if path.is_dir():
        raise CliError(f"--out {path}: is a folder; give the file to write, "
                       f"e.g. {path / example}")
    if out.endswith(("/", os.sep)):  # Path() drops the slash: "swd/" would write a file swd
        raise CliError(f"--out {out}: ends with a slash, which names a folder; give the file "
                       f"to write, e.g. {path / example}")
    return path


def _require_at_least_one(option: str, value: int | None) -> None:
    """Refuse a count option below 1 (None: not given, the default applies)."""
    if value is not None and value < 1:
        raise CliError(f"{option} must be 1 or more, not {value}")


def _default_out(command: str, name: str, engine: str = "analytic") -> Path:
    """Where ``command`` writes for the scenario ``name`` when ``--out`` is not given; a sweep
    on another engine than the analytic one is named after it, so neither replaces the other."""
    sweep = f"{name}_sweep.csv" if engine == "analytic" else f"{name}_sweep_{engine}.csv"
    return Path("results") / {"run": name, "compare": f"{name}_compare", "sweep": sweep}[command]


def _note_replaced(folder: Path, scenario: Scenario, engine: str | None = None) -> None:
    """A ``note:`` when the default results ``folder`` holds a run of other settings (or of
    another engine) than ``scenario``'s, which this command's files replace: what differed
    (``terrain.grade_deg=0.0 -> 5.71``), and that ``--out`` keeps both. Nothing for a folder
    without a readable run, nor for a run of the same settings (a run again)."""
    from .batch import cell_text
    from .results import flat_settings
    from .scenario import scenario_toml

    try:
        old = tomllib.loads((folder / "scenario.toml").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return
    old_engine = None
    if engine is not None:
        try:
            summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
            old_engine = summary.get("engine") if isinstance(summary, dict) else None
        except (OSError, UnicodeDecodeError, ValueError):
            pass  # the settings are told all the same
    before, after = (
        {key: value for key, value in flat_settings(tables).items()
         if key != "scenario.description"}
        for tables in (old, tomllib.loads(scenario_toml(scenario))))

    def shown(values: Mapping[str, Any], key: str) -> str:
        return cell_text(values[key]) if key in values else "(none)"

    changed = [f"{key}={shown(before, key)} -> {shown(after, key)}"
               for key in dict.fromkeys([*after, *before]) if before.get(key) != after.get(key)]
    if engine is not None and old_engine not in (None, engine):
        changed.insert(0, f"engine {old_engine} -> {engine}")
    if changed:
        more = f", +{len(changed) - 3} more" if len(changed) > 3 else ""
        print(f"note: {folder} held a run of other settings ({', '.join(changed[:3])}{more}); "
              "this one replaces it (give --out DIR to keep both)", file=sys.stderr)


def _note_replaced_sweep(document: Path, source: str, grid: Mapping[str, Sequence[Any]]) -> None:
    """:func:`_note_replaced` for a sweep's default table: a ``note:`` when the JSON beside
    it is of another scenario file or another grid, which this sweep replaces."""
    from .batch import sweep_document
    from .results import json_text

    try:
        old = json.loads(document.read_text(encoding="utf-8"))
        old_source, old_grid = old["source"], old["grid"]
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError):
        return
    # the grid as this sweep's document will hold it, read back as the old one was
    new_grid = json.loads(json_text(sweep_document([], grid=grid)["grid"]))
    changed = []
    if old_source != source:
        changed.append(f"scenario file {old_source} -> {source}")
    if old_grid != new_grid:
        def keys(entries: Any) -> str:
            return ", ".join(str(entry.get("key")) for entry in entries
                             if isinstance(entry, dict)) or "(none)"

        changed.append(f"grid over {keys(old_grid)} -> {keys(new_grid)}"
                       if keys(old_grid) != keys(new_grid) else "the grid's values")
    if changed:
        print(f"note: {document.with_suffix('.csv')} held a sweep of other settings "
              f"({', '.join(changed)}); this one replaces it (give --out FILE.csv to keep both)",
              file=sys.stderr)


def cmd_run(args: argparse.Namespace) -> int:
    """``run``: one scenario on one engine; writes the results folder."""
    from .checks import evaluate, run_names, run_values
    from .runner import (
        RUN_FILES,
        OutputError,
        prepare_output_dir,
        run_scenario,
        write_run,
    )
    from .scenario import unread_by_engine

    scenario = load(args.scenario, args.set)
    for text in args.set:  # as sweep refuses them: they would change nothing
        key = _split_assignment(text, "")[0]
        unread = unread_by_engine(key, args.engine)
        if unread:
            raise CliError(f"--set {key}: this run uses the {args.engine} engine, {unread}")
    if args.engine == "bullet":
        _check_buildable(scenario, args.set)
    if args.gui:
        if args.engine != "bullet":
            raise CliError("--gui opens the PyBullet window: it needs --engine bullet")
        if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            raise CliError("--gui needs a display (DISPLAY is not set); "
                           "without --gui the engine runs headless (DIRECT mode)")
    checks = _read_checks(args.check, run_names(), scenario)
    out = Path(args.out) if args.out else _default_out("run", scenario.name)
    try:
        prepare_output_dir(out, RUN_FILES)
    except OutputError as err:
        raise CliError(str(err)) from None
    if not args.out:  # a folder of one's own choosing is replaced knowingly
        _note_replaced(out, scenario, args.engine)
    _caution([scenario], [args.engine])
    _note_unread([_split_assignment(text, "")[0] for text in args.set], [scenario])
    result = run_scenario(scenario, args.engine, gui=args.gui, progress=True)
    outcome = evaluate(checks, run_values(result.summary()), run_names())
    try:
        write_run(result, out, on_written=_say_written, checks=outcome)
    except OSError:
        _print_summary(result)  # the numbers at least, when the files could not be written
        _print_checks(outcome)
        raise
    _print_summary(result)
    _print_checks(outcome)
    _explain_no_values(outcome, result)
    return _exit_status(result) or _checks_status(outcome)


def _explain_no_values(outcome: Sequence[Any], result: RunResult) -> None:
    """A ``note:`` for each check that got no value where the run's rows say why."""
    from .checks import why_no_value_in_run

    t = result.trajectory.column("t")
    for check in outcome:
        reason = why_no_value_in_run(check, result.controlled, t)
        if reason:
            print(f"note: {reason}", file=sys.stderr)


def _read_checks(texts: Sequence[str], units: dict[str, str],
                 scenario: Scenario | None) -> list[Check]:
    """The ``--check`` options, read before anything runs (a bad one is bad input)."""
    from .checks import CheckError, parse_checks

    try:
        return parse_checks(texts, units, scenario)
    except CheckError as err:
        raise CliError(str(err)) from None


def _refuse_checks_no_run_can_have(checks: Sequence[Check],
                                   scenarios: Sequence[Scenario]) -> None:
    """A sweep's check that none of its runs can have a value for is bad input, as on ``run``
    (a check that some can have fails on the others' rows)."""
    from .checks import why_no_value

    for check in checks:
        # all() stops at the first run that can have it (the first, as a rule): ~1 us a run
        if all(why_no_value(check, scenario) for scenario in scenarios):
            reason = why_no_value(check, scenarios[0])
            raise CliError(f"--check {check.text!r}: {reason}; so are all the sweep's runs")


def _print_checks(outcome: Sequence[Any]) -> None:
    from .checks import check_lines

    for line in check_lines(outcome):
        print(line)


def _checks_status(outcome: Sequence[Any]) -> int:
    """EXIT_CHECK_FAILED, with one line on standard error, when a check failed."""
    failed = [result.check.text for result in outcome if not result.passed]
    if not failed:
        return 0
    print(f"error: {len(failed)} of {len(outcome)} checks failed: {', '.join(failed)}",
          file=sys.stderr)
    return EXIT_CHECK_FAILED


def _say_written(path: Path) -> None:
    print(f"wrote {path}", flush=True)


def cmd_compare(args: argparse.Namespace) -> int:
    """``compare``: one scenario on every engine, then their comparison."""
    from .checks import comparison_names, comparison_values, evaluate
    from .compare import (
        COMPARISON_FILES,
        compare_runs,
        comparison_document,
        comparison_lines,
    )
    from .runner import (
        ENGINES,
        RUN_FILES,
        OutputError,
        prepare_output_dir,
        run_scenario,
        write_run,
    )

    scenario = load(args.scenario, args.set)
    _check_buildable(scenario, args.set)
    names = comparison_names(ENGINES)
    checks = _read_checks(args.check, names, scenario)
    out = Path(args.out) if args.out else _default_out("compare", scenario.name)
    files = [*COMPARISON_FILES, *(f"{engine}/{name}" for engine in ENGINES for name in RUN_FILES)]
    try:
        prepare_output_dir(out, files)
    except OutputError as err:
        raise CliError(str(err)) from None
    if not args.out:
        _note_replaced(out / ENGINES[0], scenario)
    _caution([scenario], ENGINES)
    _note_unread([_split_assignment(text, "")[0] for text in args.set], [scenario])
    # The folder never mixes two comparisons: one that stops early (a run diverged) must not
    # leave the last comparison's other run and figures beside its own.
    for name in files:
        (out / name).unlink(missing_ok=True)
    results = {}
    for engine in ENGINES:
        results[engine] = run_scenario(scenario, engine, gui=False, progress=True)
        write_run(results[engine], out / engine, on_written=_say_written)
        # A run that rolled back (a physical outcome) is compared over the rows both runs
        # have: whether the other engine rolls back too, and when, is what a user asks next.
        # A diverged run (a numerical failure) or an interrupted one stops the command.
        if results[engine].status not in (*FINISHED_STATUSES, "rolled_back"):
            for later in ENGINES[ENGINES.index(engine) + 1:]:  # made writable, never written
                try:
                    (out / later).rmdir()
                except OSError:  # not empty: another command's files stay
                    pass
            return _exit_status(results[engine])
    document = comparison_document(results)
    (comparison,) = document["comparisons"].values()
    outcome = evaluate(checks, comparison_values(comparison), names)
    if outcome:
        document["checks"] = [result.document() for result in outcome]
    compare_runs(results, out, document, on_written=_say_written)
    for line in comparison_lines(document):
        print(line)
    _print_checks(outcome)
    return max(_exit_status(r) for r in results.values()) or _checks_status(outcome)


def cmd_plot(args: argparse.Namespace) -> int:
    """``plot``: written runs (results folders or trajectory files) overlaid in one figure."""
    from .plots import plot_comparison
    from .results import read_run
    from .runner import OutputError, prepare_output_dir

    out = _output_file(args.out, "overlay.png")
    if out.suffix.lower() != ".png":
        raise CliError(f"--out {out}: the figure is a PNG; give a file ending in .png")
    given_runs = _expand_comparisons(args.runs, bool(args.label))
    if args.label and len(args.label) != len(given_runs):
        raise CliError(f"--label given {len(args.label)} times for {len(given_runs)} runs; "
                       "give one a run, in the runs' order, or none")
    for label in args.label:
        if not label.strip() or label.startswith("_"):  # the legend leaves these out
            raise CliError(f"--label {label!r}: a label must have a word and not begin with "
                           "'_', which the figure's legend leaves out")
    tables = []
    seen: dict[Path, str] = {}  # the file read, to what named it first
    for given in given_runs:
        try:
            run = read_run(given)
        except ValueError as err:
            raise CliError(str(err)) from None
        file = run.path.resolve()
        if file in seen:
            raise CliError(f"{given}: the run {seen[file]} again; give each run once")
        seen[file] = given
        if run.summary_problem:
            print(f"note: {run.summary_problem}; the run is labelled {run.label!r}, "
                  "without its slip target", file=sys.stderr)
        tables.append((given, run))
    labels = [run.label for _, run in tables]
    differences = _setting_differences([run for _, run in tables], labels)
    runs = {}
    for k, ((given, run), label) in enumerate(zip(tables, labels)):
        # Runs of one scenario on one engine (a sweep of --set values, say) are told apart by
        # the settings in which their scenario.toml differ, else by where they were read
        # from, and that by their place in the list if need be.
        if args.label:
            label = args.label[k]
        elif differences[k]:
            label = f"{label}: {differences[k]}"
        elif labels.count(label) > 1:
            label = f"{label} {given}"
        if label in runs:
            label = f"{label} ({k + 1})"
        runs[label] = run.columns
    if args.time is not None:
        runs = _time_window(runs, args.time)
    try:
        prepare_output_dir(out.parent, [out.name])
    except OutputError as err:
        raise CliError(str(err)) from None
    # The legend tells the settings apart: the title names each scenario and engine once.
    title = args.title or " vs ".join(runs if args.label else dict.fromkeys(labels))
    plot_comparison(runs, out, title, [run.slip_target for _, run in tables])
    print(f"wrote {out}")
    return 0


def _time_window(runs: dict[str, dict[str, Any]], text: str) -> dict[str, dict[str, Any]]:
    """The rows of each run within ``--time START:END`` (s; either end may be left out), so
    that the axes fit the window: a start-up transient of 0.5 s is a tenth of a 5 s run."""
    import numpy as np

    start_text, colon, end_text = text.partition(":")
    try:
        start = float(start_text) if start_text.strip() else -math.inf
        end = float(end_text) if end_text.strip() else math.inf
    except ValueError:
        start = end = math.nan
    if not colon or math.isnan(start) or math.isnan(end) or not start < end:
        raise CliError(f"--time {text!r}: expected START:END in s with START < END, either "
                       "left out for the run's own (e.g. 0:0.5, 1:, :2)")
    window = {}
    for label, columns in runs.items():
        inside = (columns["t"] >= start) & (columns["t"] <= end)
        window[label] = {name: np.asarray(values)[inside] for name, values in columns.items()}
    if not any(len(columns["t"]) >= 2 for columns in window.values()):  # a line to draw
        last = max(float(columns["t"][-1]) for columns in runs.values() if len(columns["t"]))
        raise CliError(f"--time {text!r}: no run has two rows in it (the runs end by "
                       f"{last:g} s)")
    return window


def _expand_comparisons(runs: Sequence[str], labelled: bool) -> list[str]:
    """The runs to read: a ``compare`` folder (its ``comparison.json`` and a run a
    subfolder) stands for its runs, one per engine (not with ``--label``, one a run given)."""
    from .compare import COMPARISON_FILES

    expanded = []
    for given in runs:
        folder = Path(given)
        inside = (sorted(str(sub) for sub in folder.iterdir()
                         if (sub / "trajectory.csv").is_file())
                  if (folder / COMPARISON_FILES[0]).is_file()
                  and not (folder / "trajectory.csv").is_file() else [])
        if inside and labelled:
            raise CliError(f"{given}: a comparison holds {len(inside)} runs; with --label, "
                           f"give them one by one ({', '.join(inside)})")
        expanded += inside or [given]
    return expanded


#: The settings a plot label names at most (the legend must fit its panel).
LABEL_SETTINGS = 3


def _setting_differences(runs: Sequence[Any], labels: Sequence[str]) -> list[str]:
    """For each run whose label another run shares, the settings of its ``scenario.toml``
    in which the runs of that label differ (``controller.lam=4``, TOML's spelling); "" for
    the others, and for runs without a readable ``scenario.toml``."""
    from .batch import cell_text

    shown = [""] * len(runs)
    for label in set(labels):
        group = [k for k, other in enumerate(labels) if other == label]
        settings = [runs[k].settings() for k in group]
        if len(group) < 2 or any(s is None for s in settings):
            continue
        keys = [key for key in settings[0] if key != "scenario.description"
                and len({repr(s.get(key)) for s in settings}) > 1]
        keys += [key for s in settings[1:] for key in s if key not in settings[0]
                 and key not in keys]  # a table only some have ([terrain_change])
        # A table whose preset differs: its other values follow from the preset.
        presets = {key.partition(".")[0] for key in keys if key.endswith(".preset")}
        keys = [key for key in keys
                if key.endswith(".preset") or key.partition(".")[0] not in presets]
        more = f", +{len(keys) - LABEL_SETTINGS} more" if len(keys) > LABEL_SETTINGS else ""
        for k, values in zip(group, settings):
            shown[k] = ", ".join(f"{key}={cell_text(values.get(key))}"
                                 for key in keys[:LABEL_SETTINGS]) + more
    return shown


def cmd_terrain(args: argparse.Namespace) -> int:
    """``terrain``: the traction-vs-slip curves of presets or scenarios' grounds: CSV, JSON, PNG."""
    from .plots import TerrainCurve, plot_terrain
    from .runner import OutputError, prepare_output_dir
    from .terrain import has_traction_peak
    from .traction_curve import (
        curve_columns,
        curve_document,
        preset_ground,
        scenario_grounds,
    )

    names = args.grounds or ["frozen_snow"]
    for name in names:
        if name not in TERRAIN_PRESETS:
            try:
                find_scenario_file(name, note=False)  # load() below says what it hides
            except CliError as err:
                raise CliError(f"{name} is no terrain preset (allowed: "
                               f"{', '.join(TERRAIN_PRESETS)}), nor a scenario: {err}") from None
    # each once: a name given twice draws twice, and is read (and noted) once
    scenarios = {name: load(name, args.set) for name in dict.fromkeys(names)
                 if name not in TERRAIN_PRESETS}
    if args.set and not scenarios:
        raise CliError("--set changes a scenario, and none is given: name one among the "
                       f"grounds (e.g. stctv-bullet terrain {names[0]} {DEFAULT_SCENARIO} "
                       f"--set {args.set[0]})")
    for text in args.set:  # a curve is the ground's, the vehicle's and the target's alone
        key = _split_assignment(text, "")[0]
        if key.partition(".")[0] not in CURVE_TABLES and key not in CURVE_KEYS:
            print(f"note: --set {key} changes no traction curve (they follow [terrain], "
                  "[terrain_change], [vehicle] and the slip target); it is left unused",
                  file=sys.stderr)
    grounds = []
    for name in names:
        grounds += (scenario_grounds(scenarios[name]) if name in scenarios
                    else [preset_ground(name)])
    stem = "_vs_".join(scenarios[name].name if name in scenarios else name for name in names)
    out = Path(args.out) if args.out else Path("results") / "terrain" / stem
    try:
        prepare_output_dir(out, TERRAIN_FILES)
    except OutputError as err:
        raise CliError(str(err)) from None
    columns = curve_columns(grounds)
    document = curve_document(grounds)
    csv_path, json_path, png_path = (out / name for name in TERRAIN_FILES)
    entries = document["grounds"]
    curves = [TerrainCurve(entry["label"], columns["slip"], columns[entry["columns"][0]],
                           entry["peak_slip"], entry["peak_traction_ratio"], entry["slip_target"])
              for entry in entries]
    # The last command's files go first: a stop half-way never leaves them beside these (as
    # run's folder: a figure that fails leaves none of either).
    for stale in (csv_path, json_path, png_path):
        stale.unlink(missing_ok=True)
    done = Announcer(_say_written)
    # The figure first: what can fail on the user's words fails before this command's files.
    plot_terrain(curves, png_path, _terrain_title(grounds))
    lines = [",".join(columns)]
    lines += [",".join(format_number(value) for value in row) for row in zip(*columns.values())]
    done(png_path)
    atomic_write_text(csv_path, "\n".join(lines) + "\n")
    done(csv_path)
    atomic_write_text(json_path, json_text(document))
    done(json_path)
    done.finish()
    for entry, ground in zip(entries, grounds):
        if len(entries) > 1:
            print(f"{entry['label']}: columns {', '.join(entry['columns'])}")
        print(f"  peak slip {entry['peak_slip']:.4f}, H/W at peak {entry['peak_traction_ratio']:.4f}, "
              f"H/W at slip 1: {entry['traction_ratio_at_full_slip']:.4f}")
        if not has_traction_peak(ground.vehicle, ground.terrain):
            print("  no peak below slip 1: the traction rises all the way, so "
                  "slip_target = \"peak\" is refused")
        # What the peak means on a slope: the steepest grade it climbs (terrain.steepest_grade).
        print(f"  steepest grade at the peak slip: {entry['steepest_grade_deg']:.1f} deg "
              f"at 1 m/s, {entry['steepest_grade_at_rest_deg']:.1f} deg with no resistance")
        grade = entry["terrain"]["grade_deg"]
        if grade > 0.0:  # a scenario's own slope, against what the peak climbs
            steeper = grade > entry["steepest_grade_deg"]
            print(f"  the ground's own grade, {grade:g} deg, is "
                  + ("steeper than the peak climbs at 1 m/s" if steeper
                     else "within what the peak climbs at 1 m/s"))
        if entry["slip_target"] is not None:
            share = entry["share_of_peak_at_target"]  # None on a ground with no traction
            print(f"  at the slip target {entry['slip_target']:g}: H/W "
                  f"{entry['traction_ratio_at_target']:.4f}, "
                  + ("no peak to share" if share is None else f"{100.0 * share:.1f} % of the peak"))
    return 0


def _terrain_title(grounds: Sequence[Any]) -> str:
    """The figure's title: the grounds and, where all have one vehicle, its weight."""
    vehicles = {ground.vehicle for ground in grounds}
    what = " vs ".join(ground.label for ground in grounds)
    if len(vehicles) > 1:
        return f"{what}: traction of both tracks (W = M g of each vehicle)"
    vehicle = grounds[0].vehicle
    name = "m113" if vehicle == VEHICLE_PRESETS["m113"] else "the scenario's vehicle"
    return f"{what}: traction of both tracks ({name}, W = {vehicle.weight / 1000:.1f} kN)"


def cmd_list(args: argparse.Namespace) -> int:
    """``list``: scenarios (those of ``./scenarios`` first), presets and engines."""
    from .plants.bullet.urdf import check_buildable
    from .runner import ENGINES
    from .scenario import SCENARIO_DIR, list_scenarios
    from .terrain import peak_slip

    for folder, scenarios in list_scenarios({"bullet": check_buildable}).items():
        if not scenarios:
            continue
        print("shipped scenarios:" if folder.resolve() == SCENARIO_DIR
              else f"scenarios in {folder} (looked up first):")
        for name, description in scenarios:  # a line each, whatever a file's name or text
            print(f"  {printable(name):<28} {printable(description)}")
    print("terrain presets:")
    vehicle = VEHICLE_PRESETS["m113"]
    for name, terrain in TERRAIN_PRESETS.items():
        print(f"  {name:<28} Kw = {terrain.kw:g} m, peak slip {peak_slip(vehicle, terrain):.3f}")
    print("vehicle presets:")
    for name, v in VEHICLE_PRESETS.items():
        print(f"  {name:<28} M = {v.mass:g} kg, r = {v.r:g} m, Jw = {v.jw:g} kg m^2 per side")
    print(f"engines: {', '.join(ENGINES)}")
    return 0


def parse_sweep_assignment(text: str) -> tuple[str, list[Any]]:
    """``table.key=v1,v2,...`` -> (``"table.key"``, [v1, v2, ...]), each value read as TOML.

    The values are split at the commas outside brackets and quotes, so that an array (a
    sensor position ``[x, y, z]``) or a quoted string with a comma is one value.
    """
    key, values = _split_assignment(text, "table.key=v1,v2,..., e.g. controller.lam=4,8,16",
                                   need_value=True)
    return key, [parse_value(v.strip()) for v in _top_level_items(values)]


def _top_level_items(text: str) -> list[str]:
    """``text`` split at its commas outside ``[...]`` and quotes."""
    items, depth, quote, start = [], 0, "", 0
    for at, char in enumerate(text):
        if quote:
            if char == quote:
                quote = ""
        elif char in "\"'":
            quote = char
        elif char == "[":
            depth += 1
        elif char == "]":
            depth -= 1
        elif char == "," and depth == 0:
            items.append(text[start:at])
            start = at + 1
    items.append(text[start:])
    return items


def parse_sweep_grid(texts: Sequence[str]) -> dict[str, list[Any]]:
    """The ``--set`` arguments of ``sweep`` as the grid of ``batch.sweep``.

    Raises
    ------
    CliError
        An argument not ``table.key=v1,v2,...``, or a key given twice (a grid has each key
        once: one of the two would be dropped without a word).
    """
    grid: dict[str, list[Any]] = {}
    for text in texts:
        key, values = parse_sweep_assignment(text)
        if key in grid:
            raise CliError(f"--set {key} given twice; give all its values in one "
                           f"--set {key}=v1,v2,...")
        grid[key] = values
    return grid


def cmd_sweep(args: argparse.Namespace) -> int:
    """``sweep``: a grid of parameter sets on one engine, one summary row each."""
    from .batch import (
        cell_text,
        run_sweep,
        sweep_document_path,
        sweep_scenarios,
        write_sweep_csv,
    )
    from .checks import failed_checks, run_names
    from .runner import (
        RUN_FILES,
        OutputError,
        prepare_output_dir,
        progress_bar,
        run_scenario,
        write_run,
    )
    from .scenario import ScenarioError, plain_name, read_scenario_dict, scenario_entry

    if not args.set:
        raise CliError("sweep needs at least one --set table.key=v1,v2,...")
    _require_at_least_one("--workers", args.workers)
    # Combinations may differ in kind (a swept driver torque): a quantity a row cannot have
    # fails on that row rather than being refused for all.
    checks = _read_checks(args.check, run_names(), None)
    grid = parse_sweep_grid(args.set)
    path = find_scenario_file(args.scenario)
    try:
        base = read_scenario_dict(path)
        # The name scenario_from_dict would give the base, without validating it: the base
        # alone need not be valid (the swept values may fix it), and sweep_scenarios() reports
        # errors per combination.
        name = scenario_entry(base, "name", path.stem)
        if not args.out and not plain_name(str(name)):  # combinations may sweep the name
            raise CliError(f"{path}: [scenario] name: {name!r} cannot name the default output "
                           "file results/<name>_sweep.csv; give a plain name or --out")
        default = _default_out("sweep", name, args.engine)
        out = _output_file(args.out, default.name) if args.out else default
        document = sweep_document_path(out)
        if out.suffix.lower() == ".json":
            raise CliError(f"--out {out}: the table is a CSV, beside which a .json says what "
                           f"it is; give e.g. {out.with_suffix('.csv')}")
        # Every combination is validated before the folder is made: bad input writes nothing.
        settings, scenarios = sweep_scenarios(base, grid, source=str(path), engine=args.engine)
        _refuse_checks_no_run_can_have(checks, scenarios)  # before any folder is made
        kept = _kept_run_folders(args.keep_runs, len(scenarios)) if args.keep_runs else []
        prepare_output_dir(out.parent, [out.name, document.name])
        if kept:  # proved writable now; each run's folder is made as its run is written
            prepare_output_dir(Path(args.keep_runs))
    except (ScenarioError, OutputError) as err:
        raise CliError(_blame_set(err, args.set, sweep=True)) from None
    if not args.out:
        _note_replaced_sweep(document, path.name, grid)
    _caution(scenarios, [args.engine])
    _note_unread(list(grid), scenarios)
    if args.engine == "analytic":
        # Simulated seconds of the batch (all parameter sets advance together).
        bar, progress = progress_bar(f"sweep {name}", None,
                                     "{desc}: {n:.2f} s simulated [{elapsed}]")
    else:
        bar, progress = progress_bar(f"sweep {name} [{args.engine}]", len(scenarios),
                                     "{desc}: {n:.0f}/{total:.0f} runs [{elapsed}]")
    try:
        rows = run_sweep(settings, scenarios, progress=progress, workers=args.workers,
                         engine=args.engine)
    finally:
        bar.close()
    failed = [failed_checks(summary, checks) for _, summary in rows] if checks else None

    def say_written(written: Path) -> None:
        count = f"{len(rows)} run" + ("s" if len(rows) != 1 else "")
        runs = f" ({count} on the {args.engine} engine)" if written == out else ""
        print(f"wrote {written}{runs}", flush=True)

    write_sweep_csv(rows, out, args.engine, failed, scenario=str(name), source=path.name,
                    checks=[check.text for check in checks], grid=grid, on_written=say_written)
    for line in sweep_table_lines(rows):
        print(line)

    def settings_of(k: int) -> str:  # as the table writes them (TOML's true, exact floats)
        return ", ".join(f"{key}={cell_text(value)}" for key, value in rows[k][0].items())

    for k, folder in enumerate(kept):  # each run again alone: the same bits as its row
        print(f"run {k + 1} ({settings_of(k)}):", flush=True)
        again = run_scenario(scenarios[k], args.engine)
        try:
            prepare_output_dir(folder, RUN_FILES)
        except OutputError as err:
            raise CliError(str(err), EXIT_CANNOT_WRITE) from None
        write_run(again, folder, on_written=_say_written)
        if again.status == "interrupted":  # its rows so far are kept; the sweep stops
            return _exit_status(again)

    unfinished = [k for k, (_, summary) in enumerate(rows)
                  if summary["status"] in CUT_SHORT_STATUSES]
    if unfinished:  # their rows are numbers of runs cut short: say so where it is seen
        shown = "; ".join(f"run {k + 1} ({settings_of(k)}), {rows[k][1]['status']}: "
                          f"{rows[k][1]['reason']}" for k in unfinished[:3])
        more = f"; and {len(unfinished) - 3} more" if len(unfinished) > 3 else ""
        print(f"note: {len(unfinished)} of {len(rows)} runs did not complete: {shown}{more}",
              file=sys.stderr)
    if not checks:
        return 0
    failing = [(k, text) for k, text in enumerate(failed) if text]
    print(f"checks: {len(rows) - len(failing)} of {len(rows)} runs passed every check")
    for k, text in failing[:10]:
        print(f"  run {k + 1} ({settings_of(k)}): {text}")
    if len(failing) > 10:
        print(f"  ... and {len(failing) - 10} more (the checks_failed column)")
    if failing:
        print(f"error: {len(failing)} of {len(rows)} runs failed a check; see the checks_failed "
              f"column of {out}", file=sys.stderr)
        return EXIT_CHECK_FAILED
    return 0


#: Most runs ``sweep --keep-runs`` writes a folder of (each is run again alone, ~1 s on the
#: analytic engine with its CSV and figure): a grid to look at run by run, not a batch.
MAX_KEPT_RUNS = 50


def _kept_run_folders(folder: str, count: int) -> list[Path]:
    """The folders ``sweep --keep-runs`` writes the runs into, one a run in the table's
    order, numbered from 1 to the width of the count (``01`` to ``10`` for ten runs).

    Raises
    ------
    CliError
        More than :data:`MAX_KEPT_RUNS` runs, or a folder that holds something already (its
        runs would mix with another sweep's).
    """
    path = Path(folder)
    if count > MAX_KEPT_RUNS:
        raise CliError(f"--keep-runs: the sweep has {count} runs, and at most {MAX_KEPT_RUNS} "
                       "are kept (each is run again alone); the CSV has them all")
    if path.is_dir() and any(path.iterdir()):
        raise CliError(f"--keep-runs {folder}: the folder holds files already, with which the "
                       "runs would mix; give a new or an empty folder")
    width = len(str(count))
    return [path / f"{k:0{width}d}" for k in range(1, count + 1)]


#: The metrics a sweep prints of each run (those some run has), and how many runs it prints:
#: the CSV has every metric of every run.
SWEEP_PRINTED = ("final_speed", "stop_distance", "stop_time", "settling_time", "in_band_share",
                 "slip_error_rms", "torque_rate_rms", "rate_limited_share")
SWEEP_PRINTED_RUNS = 20


def sweep_table_lines(rows: Sequence[tuple[dict[str, Any], dict[str, Any]]]) -> list[str]:
    """A sweep's runs as the terminal shows them: the swept settings, the status where a run
    did not complete, and :data:`SWEEP_PRINTED` (4 significant digits, ``-`` for none), for
    the first :data:`SWEEP_PRINTED_RUNS` runs; the metrics' labels and units head them."""
    from .batch import cell_text

    keys = list(rows[0][0]) if rows else []
    metrics = [name for name in SWEEP_PRINTED if any(summary.get(name) is not None
                                                      for _, summary in rows)]
    show_status = any(summary["status"] not in FINISHED_STATUSES for _, summary in rows)
    header = [*keys, *(["status"] if show_status else []),
              *(METRIC_LABELS[name] for name in metrics)]
    units = [""] * (len(header) - len(metrics)) + [METRIC_UNITS[name] for name in metrics]
    table = [header, units]
    for settings, summary in rows[:SWEEP_PRINTED_RUNS]:
        values = [summary.get(name) for name in metrics]
        table.append([*(cell_text(settings[key]) for key in keys),
                      *([summary["status"]] if show_status else []),
                      *("-" if value is None else f"{value:.4g}" for value in values)])
    widths = [max(len(row[k]) for row in table) for k in range(len(header))]
    lines = ["  " + "  ".join(cell.rjust(width) for cell, width in zip(row, widths))
             for row in table]
    if len(rows) > SWEEP_PRINTED_RUNS:
        lines.append(f"  ... and {len(rows) - SWEEP_PRINTED_RUNS} more runs (the CSV has them all)")
    return lines


def cmd_bench(args: argparse.Namespace) -> int:
    """``bench``: the speed of both engines against the physics engine's own limit."""
    from .bench import MAX_BATCH_SETS, MAX_REPEAT, BenchmarkError, run_benchmark
    from .results import json_text

    _require_at_least_one("--repeat", args.repeat)
    _require_at_least_one("--batch-sets", args.batch_sets)
    for option, value, most in (("--repeat", args.repeat, MAX_REPEAT),
                                ("--batch-sets", args.batch_sets, MAX_BATCH_SETS)):
        if value > most:
            raise CliError(f"{option} must be at most {most}, not {value}")
    if args.out:
        from .runner import OutputError, prepare_output_dir

        out = _output_file(args.out, "bench.json")
        try:  # before the minute of benchmarking, not after it
            prepare_output_dir(out.parent, [out.name])
        except OutputError as err:
            raise CliError(str(err)) from None
    try:
        results = run_benchmark(repeat=args.repeat, batch_sets=args.batch_sets,
                                report=lambda line: print(f"  {line}", file=sys.stderr))
    except BenchmarkError as err:
        raise CliError(f"{err}; nothing written", EXIT_DIVERGED) from None
    rows = [("analytic_s", "s", "10 s analytic run, CSV included"),
            ("engine_rtf", "-", "simulated s per wall s, PyBullet closed loop"),
            ("bare_step_rtf", "-", "same multibody stepped bare"),
            ("overhead", "-", "bare_step_rtf / engine_rtf"),
            ("bare_step_us", "us", "a bare step"),
            ("engine_step_us", "us", "Bullet's step in the closed loop"),
            ("engine_python_us", "us", "the rest of a closed-loop step"),
            ("peak_rss_mb", "MB", "peak memory of an engine run"),
            ("batch_runs_per_s", "1/s", f"analytic runs per s, {args.batch_sets} sets at once "
                                        f"({results.get('batch_workers')} process(es))")]
    for key, unit, meaning in rows:
        value = results.get(key)
        text = "-" if value is None else f"{value:.3f}" if value < 10 else f"{value:.1f}"
        print(f"  {key:<18} {text:>10} {unit:<4} {meaning}")
    if args.out:
        atomic_write_text(args.out, json_text(results))
        print(f"wrote {args.out}")
    return 0


class _OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, as every other error of the command.

    argparse prints the usage before the message; the line names the command's ``--help``
    instead. Subcommands' parsers are of this class too (``add_subparsers`` takes the class of
    its parser).
    """

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the command line."""
    from .bench import MAX_BATCH_SETS, MAX_REPEAT
    from .runner import ENGINES

    parser = _OneLineParser(
        prog="stctv-bullet",
        description="STCTV traction control of a tracked vehicle on frozen snow: "
                    "the paper's model and a PyBullet multibody.")
    parser.add_argument("--version", action="version", version=f"stctv-bullet {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def scenario_args(p: argparse.ArgumentParser, default_folder: str) -> None:
        p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                       help=f"scenario name or .toml path (default {DEFAULT_SCENARIO})")
        p.add_argument("--out", help=f"results folder (default {default_folder})")
        p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                       help="override a scenario key, e.g. --set controller.eta=8000")

    def check_arg(p: argparse.ArgumentParser, example: str) -> None:
        p.add_argument("--check", action="append", default=[], metavar="NAME<=NUMBER",
                       help=f"exit 4 unless the result meets it, e.g. --check {example}; "
                            "<=, >=, <, >, and abs(NAME); the number in the quantity's unit "
                            "(the summary's), a share or fraction also in %%")

    p_run = sub.add_parser("run", help="run a scenario on one engine")
    scenario_args(p_run, "results/<scenario>/")
    p_run.add_argument("--engine", choices=ENGINES, default=ENGINES[0],
                       help=f"plant to drive (default {ENGINES[0]})")
    p_run.add_argument("--gui", action="store_true", help="open the PyBullet window")
    check_arg(p_run, "'final_speed>=13.5' (a metric of summary.json)")
    p_run.set_defaults(func=cmd_run)

    p_cmp = sub.add_parser("compare", help="run a scenario on both engines and compare them")
    scenario_args(p_cmp, "results/<scenario>_compare/")
    check_arg(p_cmp, "'abs(final_speed.relative_diff)<=0.03' (a number of comparison.json)")
    p_cmp.set_defaults(func=cmd_compare)

    p_plot = sub.add_parser("plot", help="overlay written runs (slip, speeds, torque) in one "
                                         "figure")
    p_plot.add_argument("runs", nargs="+", metavar="RUN",
                        help="results folder of a run (or its trajectory.csv)")
    p_plot.add_argument("--out", default="results/overlay.png",
                        help="PNG file (default results/overlay.png)")
    p_plot.add_argument("--title", help="figure title (default: the runs' labels)")
    p_plot.add_argument("--time", metavar="START:END",
                        help="draw the rows from START to END s only, the axes fitted to them "
                             "(e.g. 0:0.5 for the start-up; either end may be left out)")
    p_plot.add_argument("--label", action="append", default=[], metavar="TEXT",
                        help="a run's label, once a run in their order (default: scenario "
                             "[engine], with the settings in which runs of one scenario and "
                             "engine differ)")
    p_plot.set_defaults(func=cmd_plot)

    p_ter = sub.add_parser(
        "terrain", help="write the traction-vs-slip curves of terrain presets or scenarios' grounds")
    p_ter.add_argument(
        "grounds", nargs="*", metavar="GROUND",
        help=f"a terrain preset ({', '.join(TERRAIN_PRESETS)}; frozen_snow the default) or a "
             "scenario (name or .toml path: its ground(s) under its vehicle, with its slip "
             "target); several are drawn together")
    p_ter.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                       help="override a key of the scenarios given, as on run "
                            "(e.g. terrain.kw=0.05)")
    p_ter.add_argument("--out", help="folder (default results/terrain/<ground>/, "
                                     "<a>_vs_<b>/ for several)")
    p_ter.set_defaults(func=cmd_terrain)

    p_sweep = sub.add_parser(
        "sweep", help="run a grid of parameter sets (analytic engine: all at once), one CSV")
    p_sweep.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                         help=f"scenario name or .toml path (default {DEFAULT_SCENARIO})")
    p_sweep.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=V1,V2,...",
                         help="values of a key to sweep; several --set make a Cartesian grid")
    p_sweep.add_argument("--out", help="CSV file (default results/<scenario>_sweep.csv; "
                                        "with --engine bullet, <scenario>_sweep_bullet.csv), "
                                        "and beside it the same name in .json: what it is")
    p_sweep.add_argument("--engine", choices=ENGINES, default="analytic",
                         help="analytic (default): all parameter sets integrated together; "
                              "bullet: one PyBullet run each, [bullet] keys sweepable")
    p_sweep.add_argument("--keep-runs", metavar="DIR",
                         help="also write each run's results folder (trajectory.csv, "
                              "summary.json, scenario.toml, plot.png) into DIR/1, DIR/2, ... "
                              "(numbered to one width: 01 to 10 for ten runs; at most "
                              f"{MAX_KEPT_RUNS} runs; each is run again alone, the same bits "
                              "as its row), for plot DIR/*")
    p_sweep.add_argument("--workers", type=int, default=None,
                         help="processes to share the runs among (default: the CPUs this "
                              "process may use; analytic: 1000 runs a process at least)")
    check_arg(p_sweep, "'in_band_share>=0.95' (on every run: a metric of the table)")
    p_sweep.set_defaults(func=cmd_sweep)

    p_bench = sub.add_parser("bench", help="benchmark both engines (not a test)")
    p_bench.add_argument("--out", help="JSON file to write the figures to")
    p_bench.add_argument("--repeat", type=int, default=5,
                         help="runs per figure, of which the median is taken (default 5, "
                              f"at most {MAX_REPEAT}; the engine figures take max(3, "
                              "repeat // 2))")
    p_bench.add_argument("--batch-sets", type=int, default=1000,
                         help="parameter sets of the batch figure (default 1000, at most "
                              f"{MAX_BATCH_SETS})")
    p_bench.set_defaults(func=cmd_bench)

    p_list = sub.add_parser("list", help="list scenarios, presets and engines")
    p_list.set_defaults(func=cmd_list)
    return parser


def _send_stdout_to_devnull() -> None:
    """After stdout was closed by its reader: Python flushes stdout at exit, which would fail
    again with a traceback (the note on SIGPIPE in Python's ``signal`` documentation)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # not a file (a test's capture): no flush
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # --help (0) or a usage error (2): a status like any other
        return done.code if isinstance(done.code, int) else EXIT_BAD_INPUT
    out = getattr(args, "out", None)
    if out is not None and not out.strip():  # "" would fall back to the default silently
        print("error: --out is empty; give a path, or leave --out out for the default",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        status = args.func(args)
        # Flushed here, so that a reader gone early is seen in this try and not at exit.
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        _send_stdout_to_devnull()
        return EXIT_BROKEN_PIPE
    except CliError as err:
        print(f"error: {printable(err)}", file=sys.stderr)
        return err.status
    except ScenarioError as err:  # a check the commands do not make ahead of the run's own
        print(f"error: {printable(err)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except WorkerProcessDied as err:
        print(f"error: {printable(err)}", file=sys.stderr)
        return EXIT_DIVERGED
    except OSError as err:  # the output checked writable before the run, and then not
        reason = err.strerror or str(err)
        if err.filename:  # a results file; those before it were said as they landed
            message = (f"{err.filename}: cannot write it ({reason}); the files written "
                       "before it, if any, are listed above")
        else:  # standard output (a full device): the files were written all the same
            message = f"cannot write the command's output ({reason})"
        try:
            print(f"error: {printable(message)}", file=sys.stderr)
        except OSError:
            pass
        return EXIT_CANNOT_WRITE
    except (KeyboardInterrupt, RunInterrupted) as err:
        # Outside a run (whose own stop says so and keeps its rows): while loading, or while
        # the files of a finished run are written, each whole or not at all.
        number = int(getattr(err, "signal_number", signal.SIGINT))
        try:
            print(f"error: interrupted by signal {number}; the files written before it, if "
                  "any, are listed above, each whole; no other was written", file=sys.stderr)
        except OSError:
            pass
        return 128 + number
    finally:
        signal.signal(signal.SIGTERM, previous)
