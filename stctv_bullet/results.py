"""The trajectory table of a run, its summary metrics, and writing them to disk atomically."""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
import tomllib
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson

#: The columns every engine writes, in order, with their units (SI).
COLUMN_UNITS: dict[str, str] = {
    "t": "s",
    "va": "m/s",
    "vt": "m/s",
    "omega": "rad/s",
    "slip": "-",
    "va_meas": "m/s",
    "vt_meas": "m/s",
    "slip_meas": "-",
    "s": "m/s",
    "phi": "m/s",
    "torque_cmd": "N m",
    "torque": "N m",
    "traction": "N",
    "traction_est": "N",
    "resistance": "N",
    "accel": "m/s^2",
    "accel_est": "m/s^2",
    "distance": "m",
    "tc_active": "-",
}

#: Column descriptions, for the README and ``summary.json``.
COLUMN_DESCRIPTIONS: dict[str, str] = {
    "t": "time",
    "va": "true vehicle (ground) speed",
    "vt": "true track speed r*omega, mean of both sides",
    "omega": "true sprocket speed, mean of both sides",
    "slip": "true unified slip ratio (vt - va)/max(|va|, |vt|, 0.1)",
    "va_meas": "ground speed as the controller estimates it",
    "vt_meas": "track speed as the controller measures it (encoders)",
    "slip_meas": "slip ratio as the controller computes it",
    "s": "sliding surface S = (slip_meas - i_d) max(|va_meas|, |vt_meas|, 0.1)",
    "phi": "boundary-layer thickness",
    "torque_cmd": "controller's torque command per sprocket (driver-bounded)",
    "torque": "torque applied per sprocket over the next control period (after the actuator)",
    "traction": "true total tractive force of both tracks (bullet: mean over the control "
                "period that led to the row)",
    "traction_est": "controller's estimate of the tractive force",
    "resistance": "true total motion resistance (bullet: mean over the control period that "
                  "led to the row)",
    "accel": "true longitudinal specific force at the accelerometer",
    "accel_est": "controller's estimate of the vehicle acceleration (x1dot)",
    "distance": "distance travelled",
    "tc_active": "1.0 when the traction controller set the torque, 0.0 when the driver's demand did",
    "torque_left": "torque applied to the left sprocket over the next control period "
                   "([controller] per_side)",
    "torque_right": "torque applied to the right sprocket, as torque_left",
    "s_left": "the left track's sliding surface, from its own encoder ([controller] per_side)",
    "s_right": "the right track's sliding surface, as s_left",
}

#: The loop's columns of a run with ``[controller] per_side``, after :data:`COLUMN_UNITS`
#: (``torque_cmd`` and ``torque`` then hold the means of the two sides, ``s`` the mean slip's).
PER_SIDE_COLUMN_UNITS: dict[str, str] = {
    "torque_left": "N m",
    "torque_right": "N m",
    "s_left": "m/s",
    "s_right": "m/s",
}

@dataclass(frozen=True)
class Metric:
    """What one summary metric of a run is, for every place that shows, checks or compares it.

    A new metric is an entry of :data:`METRICS` and its value in :func:`summarize` and in the
    batch's ``_Statistics`` (tests hold the three to the same names).
    """

    #: Its unit ("-" for a ratio or a share).
    unit: str
    #: Its name in the printed summary and in ``compare``'s table.
    label: str
    #: The rows it is taken over: "all" of the run's, "controlled" (those the law set),
    #: "late" (those the law set from :data:`IN_BAND_START` on), or "braking" (a braking run's
    #: stop: a driving run has none).
    rows: str = "all"
    #: A share of rows, from 0 to 1 (a check's bound above 1 is refused as a per cent).
    share: bool = False
    #: What the run gave (printed, compared side by side), not what the scenario set.
    outcome: bool = True
    #: ``compare``'s table gives its difference in its own unit, not in per cent: a settling
    #: time of 0.33 against 0.83 s reads as +0.51 s, not +155 %; slips are already ratios, and
    #: a final slip near zero would make its per cent meaningless.
    absolute_difference: bool = False


#: The summary metrics of a run, in the sweep CSV's and the printed summary's order.
METRICS: dict[str, Metric] = {
    "final_speed": Metric("m/s", "final speed"),
    "distance": Metric("m", "distance"),
    "max_slip": Metric("-", "max slip", absolute_difference=True),
    "end_slip": Metric("-", "slip at the end", absolute_difference=True),
    "controlled_max_slip": Metric("-", "max slip, TC", rows="controlled",
                                  absolute_difference=True),
    "final_slip": Metric("-", "final slip, TC", rows="controlled", absolute_difference=True),
    "slip_target": Metric("-", "slip target", outcome=False),
    "settling_time": Metric("s", "settling time", rows="controlled", absolute_difference=True),
    "in_band_share": Metric("-", "in band, 1 s on", rows="late", share=True,
                            absolute_difference=True),
    "slip_error_rms": Metric("-", "slip error rms", rows="late", absolute_difference=True),
    "torque_rate_rms": Metric("N m/s", "torque rate rms", rows="late"),
    "rate_limited_share": Metric("-", "rate-limited", rows="late", share=True,
                                 absolute_difference=True),
    "stop_time": Metric("s", "stop time", rows="braking"),
    "stop_distance": Metric("m", "stop distance", rows="braking"),
    "duration": Metric("s", "duration", outcome=False),
}

#: The metrics with their units, in the sweep CSV's column order.
METRIC_UNITS: dict[str, str] = {name: metric.unit for name, metric in METRICS.items()}

#: How the printed summary and compare's table name the metrics (units: METRIC_UNITS).
METRIC_LABELS: dict[str, str] = {name: metric.label for name, metric in METRICS.items()}


def metrics_where(**fields: Any) -> tuple[str, ...]:
    """The names of the metrics whose :class:`Metric` fields have the values given, in
    :data:`METRICS`' order (``metrics_where(rows="braking")``)."""
    return tuple(name for name, metric in METRICS.items()
                 if all(getattr(metric, field) == value for field, value in fields.items()))


#: Band around the slip target that counts as settled (-): the paper's target 0.2 with a
#: tenth of it, 0.02, and never wider. A tenth of the target below that (:func:`settling_band`),
#: so that on stiff snow (peak 0.018) the band does not take in a slip of 0: an absolute 0.02
#: there counted a braking run that started at slip 0 as settled at t = 0.
SETTLING_BAND = 0.02
#: The band's share of the target (-), below a target of 0.2.
SETTLING_FRACTION = 0.1
#: Where the share of rows in the band starts (s): after the start-up transient, as the
#: engines' slip comparison (``compare.SLIP_COMPARISON_START``).
IN_BAND_START = 1.0

#: A torque change counts as rate-limited from this share of the actuator's largest step on:
#: the applied change (T + step) - T rounds off the step by ~1e-12 of T.
RATE_LIMIT_TOLERANCE = 1.0 - 1e-9

#: The narrowest band (-): what the realistic sensors let the loop hold. On stiff snow
#: (target 0.018) their slip ripples by 0.0015 (median) and 0.0046 (95 %) about the target,
#: so a tenth of it (0.0018) would time the last ripple, not the settling.
SETTLING_BAND_MIN = 0.005


def settling_band(slip_target: Any) -> Any:
    """Band around ``slip_target`` (-) that counts as settled: a tenth of the target, within
    [SETTLING_BAND_MIN, SETTLING_BAND] (0.005 on stiff snow's 0.018, 0.02 on frozen snow's
    0.2), and never more than half the target, so that a slip of 0 (a stalled track) is
    outside it; a float for a float, an array for an array."""
    size = np.abs(slip_target)
    band = np.minimum(np.clip(SETTLING_FRACTION * size, SETTLING_BAND_MIN, SETTLING_BAND),
                      0.5 * size)
    return band if isinstance(slip_target, np.ndarray) else float(band)


#: A braking run has stopped once the true ground speed falls below this (m/s).
STOP_SPEED = 0.05

#: A run ends once the vehicle rolls backwards faster than this (m/s): the sensors, the
#: estimator and the law model forward motion only. A slope too steep for the snow or for
#: the torque does it. The shipped start (5 800 N m at t = 0) dips 2.7 mm/s back on a 10 %
#: grade, 27 mm/s at 15 deg (the multibody, whose shear builds over its relaxation length;
#: the analytic plant less); from zero torque the multibody dips 31 mm/s at 10 % and passes
#: this at 15 deg (README, "On a slope").
ROLLBACK_SPEED = 0.1

#: How a run that ran to its end ended (``RunResult.status``): its numbers are whole.
FINISHED_STATUSES = ("completed", "stopped")
#: How a run cut short by the physics ended: its numbers are those of a run cut short
#: (``"interrupted"`` is the user's signal, the third way to end early).
CUT_SHORT_STATUSES = ("diverged", "rolled_back")


def format_number(x: float) -> str:
    """Shortest text that reads back as the same float: exact and deterministic.

    The digits are ``repr``'s; the notation is JSON's (``0.00001``, ``1e+16``); non-finite
    numbers are written ``nan``, ``inf`` and ``-inf``, as Python and numpy read them.
    """
    x = float(x)
    if math.isfinite(x):
        return orjson.dumps(x).decode()
    return "nan" if x != x else "inf" if x > 0.0 else "-inf"


def time_reached(columns: Mapping[str, np.ndarray], distance: float) -> float | None:
    """The time (s) of the first row whose ``distance`` column reaches ``distance`` (m); None
    where no row does (a run that stopped, ended or was stopped before)."""
    reached = np.flatnonzero(columns["distance"] >= distance)
    return float(columns["t"][reached[0]]) if len(reached) else None


class Trajectory:
    """A run's table: one row per control tick, columns in :attr:`units` order.

    Rows go into a block of memory allocated once for the whole run, so memory does not grow
    as a run goes on (a 300 s run at 1 kHz with 25 columns takes 60 MB, all at the start).

    Parameters
    ----------
    units : dict of str to str
        Column names, in order, and their units.
    capacity : int
        Most rows the run can produce.
    """

    def __init__(self, units: dict[str, str], capacity: int) -> None:
        self.units = dict(units)
        self._index = {name: k for k, name in enumerate(self.units)}
        self._data = np.empty((max(capacity, 1), len(self.units)), dtype=float)
        self._rows = 0

    def __len__(self) -> int:
        return self._rows

    def append(self, row: Sequence[float]) -> None:
        """Add one complete row (it is stored whole or not at all)."""
        if self._rows == len(self._data):
            raise IndexError(f"trajectory is full ({self._rows} rows)")
        self._data[self._rows] = row
        self._rows += 1

    @property
    def names(self) -> list[str]:
        """Column names in order."""
        return list(self.units)

    @property
    def data(self) -> np.ndarray:
        """The rows so far, shape (rows, columns); a view, not a copy."""
        return self._data[: self._rows]

    def column(self, name: str) -> np.ndarray:
        """One column of the rows so far."""
        return self.data[:, self._index[name]]

    def as_dict(self) -> dict[str, np.ndarray]:
        """All columns of the rows so far."""
        data = self.data
        return {name: data[:, k] for name, k in self._index.items()}

    def csv_text(self) -> str:
        """The table as CSV text: a header row, then one line per tick, each number written as
        :func:`format_number` writes it (the shortest text that reads back as the same float)."""
        header = ",".join(self.names) + "\n"
        data = np.ascontiguousarray(self.data)
        if len(data) == 0:
            return header
        if not np.isfinite(data).all():  # rare (a diverged run): number by number
            return header + "".join(",".join(map(format_number, row)) + "\n"
                                    for row in data.tolist())
        # One C call formats the whole table as JSON rows "[[a,b],[c,d]]", the same text per
        # number as format_number; brackets and separators become CSV lines.
        rows = orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY)[2:-2].replace(b"],[", b"\n")
        return header + rows.decode() + "\n"


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a ``trajectory.csv`` back into named columns, as written (no checks: for tables
    this package wrote; :func:`read_run` checks a file it is given)."""
    header, data = _read_table(path)
    return {name: data[:, k] for k, name in enumerate(header)}


def _read_table(path: str | Path) -> tuple[list[str], np.ndarray]:
    """A CSV's header and its rows as a 2-D array (no rows: shape (0, 1))."""
    # utf-8-sig: a table saved by a spreadsheet may start with a byte-order mark
    with open(path, encoding="utf-8-sig") as f:
        header = f.readline().strip().split(",")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # numpy's "input contained no data"
            return header, np.loadtxt(f, delimiter=",", ndmin=2)


#: Columns every trajectory has and an overlay of runs draws.
OVERLAY_COLUMNS = ("t", "va", "vt", "slip", "torque")


@dataclass(frozen=True)
class WrittenRun:
    """A run read back from its files (:func:`read_run`)."""

    #: The trajectory file read.
    path: Path
    #: The trajectory's columns by name.
    columns: dict[str, np.ndarray]
    #: The summary document beside it, None where there is none or it is not one.
    summary: dict[str, Any] | None
    #: Why a ``summary.json`` that lies beside the trajectory was not used ("" when there is
    #: none or it was read): the run is then labelled from its folder, without its target.
    summary_problem: str = ""

    @property
    def label(self) -> str:
        """``scenario [engine]`` from the summary (with the new ground of a
        ``[terrain_change]``), else the run's folder or file name."""
        summary = self.summary or {}
        scenario, engine = summary.get("scenario"), summary.get("engine")
        if isinstance(scenario, str) and scenario and isinstance(engine, str):
            label = f"{scenario} [{engine}]"
            change = summary.get("terrain_change")
            if isinstance(change, dict):
                name, distance = change.get("name"), change.get("distance")
                if isinstance(name, str) and isinstance(distance, (int, float)) \
                        and not isinstance(distance, bool):
                    label += f", onto {name} from {distance:g} m"
            return label
        resolved = self.path.resolve()
        name = resolved.parent.name if resolved.name == "trajectory.csv" else resolved.name
        # matplotlib leaves a label starting with "_" out of the legend
        return name if name and not name.startswith("_") else str(resolved)

    def settings(self) -> dict[str, Any] | None:
        """The run's scenario, ``table.key`` to value, from the ``scenario.toml`` beside its
        trajectory (``run`` writes one); None where there is none or it cannot be read."""
        try:
            tables = tomllib.loads((self.path.parent / "scenario.toml").read_text(
                encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            return None
        return flat_settings(tables)

    @property
    def slip_target(self) -> float | None:
        """The run's slip target i_d (-) from its summary; None if it has none."""
        metrics = (self.summary or {}).get("metrics")
        target = metrics.get("slip_target") if isinstance(metrics, dict) else None
        if isinstance(target, bool) or not isinstance(target, (int, float)) \
                or not math.isfinite(target):
            return None
        return float(target)


#: Columns a sweep's summary table has and a trajectory has not (``batch.sweep_csv_text``).
SWEEP_TABLE_COLUMNS = ("status", "final_speed")


def _is_sweep_table(path: Path) -> bool:
    """Whether the file's header is that of a sweep's summary table."""
    try:
        with open(path, encoding="utf-8", errors="replace") as handle:
            header = next(csv.reader([handle.readline()]), [])
    except OSError:
        return False
    return all(name in header for name in SWEEP_TABLE_COLUMNS) and "t" not in header


def read_run(path: str | Path) -> WrittenRun:
    """A written run's trajectory, and its ``summary.json`` where one lies beside it.

    Parameters
    ----------
    path : str or Path
        A results folder (``run`` writes one; ``compare`` one per engine, in its subfolders)
        or its ``trajectory.csv``.

    Raises
    ------
    ValueError
        With a one-line message naming the file: missing or unreadable, not a trajectory (a
        column of :data:`OVERLAY_COLUMNS` missing, text that is not numbers, rows of unequal
        length) or without rows.
    """
    path = Path(path)
    csv_path = path / "trajectory.csv" if path.is_dir() else path
    if not csv_path.is_file():
        if not path.is_dir():
            raise ValueError(f"{path}: no such file or folder (give a results folder or its "
                             "trajectory.csv)")
        runs = sorted(str(folder) for folder in path.iterdir()
                      if (folder / "trajectory.csv").is_file())
        inside = f"; the runs in it: {', '.join(runs)}" if runs else ""
        raise ValueError(f"{path}: no trajectory.csv in this folder{inside}")
    try:
        header, data = _read_table(csv_path)
    except UnicodeDecodeError:
        raise ValueError(f"{csv_path}: not a trajectory (not text)") from None
    except OSError as err:
        raise ValueError(f"{csv_path}: cannot read it ({err.strerror or err})") from None
    except ValueError as err:
        if _is_sweep_table(csv_path):
            raise ValueError(f"{csv_path}: a sweep's summary table, not a trajectory (a run's "
                             "folder or its trajectory.csv is needed)") from None
        # numpy's reason, up to its advice on loadtxt's options
        reason = str(err).splitlines()[0].split(";")[0].rstrip(".")
        raise ValueError(f"{csv_path}: not a trajectory ({reason})") from None
    missing = [name for name in OVERLAY_COLUMNS if name not in header]
    if missing:
        raise ValueError(f"{csv_path}: not a trajectory (no column {', '.join(missing)})")
    if data.shape[0] == 0:
        raise ValueError(f"{csv_path}: the trajectory has no rows")
    if data.shape[1] != len(header):
        raise ValueError(f"{csv_path}: not a trajectory ({len(header)} column names, "
                         f"{data.shape[1]} values a row)")
    summary, problem = None, ""
    summary_path = csv_path.with_name("summary.json")
    if summary_path.exists() or summary_path.is_symlink():  # a dangling link is named too
        try:
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
        except OSError as err:
            problem = f"cannot read it ({err.strerror or err})"
        except ValueError:  # not JSON (UnicodeDecodeError too)
            problem = "not JSON"
        if not problem and not isinstance(summary, dict):
            problem, summary = "not a run's summary (not a JSON object)", None
        elif not problem and not {"scenario", "engine", "metrics"} & set(summary):
            problem, summary = "not a run's summary (none of its keys)", None
    return WrittenRun(csv_path, {name: data[:, k] for k, name in enumerate(header)}, summary,
                      f"{summary_path}: {problem}" if problem else "")


def settling_time(t: np.ndarray, slip: np.ndarray, target: float,
                  band: float | None = None) -> float | None:
    """First time after which ``|slip - target| <= band`` holds to the end (s), or None.

    ``band`` is :func:`settling_band` of the target by default.
    """
    if band is None:
        band = settling_band(target)
    outside = np.flatnonzero(np.abs(slip - target) > band)
    if len(outside) == 0:
        return float(t[0]) if len(t) else None
    last = outside[-1]
    if last == len(t) - 1:
        return None
    return float(t[last + 1])


def _finite_or_none(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def summarize(
    columns: dict[str, np.ndarray],
    slip_target: float,
    braking: bool,
    controlled: np.ndarray | None = None,
    *,
    period: float | None = None,
    torque_step_max: float | None = None,
) -> dict[str, Any]:
    """Metrics of a run from its columns.

    Parameters
    ----------
    columns : dict of ndarray
        The trajectory (at least ``t, va, slip, distance``; ``torque`` for the torque's
        metrics).
    slip_target : float
        i_d (-).
    braking : bool
        Whether the run brakes (adds the stopping time and distance).
    controlled : ndarray of bool, optional
        Rows in which the traction controller set the torque (the law trimmed the driver's
        demand: not a braking run's hand-back near standstill, nor a row where the demand
        passed as it was); the settling time and the metrics of the controlled rows are taken
        over them.
    period : float, optional
        Control period (s), for ``torque_rate_rms`` (None without it).
    torque_step_max : float, optional
        The actuator's largest torque change in one period (N m), for ``rate_limited_share``
        (None without it).
    """
    t, va, slip, dist = columns["t"], columns["va"], columns["slip"], columns["distance"]
    summary: dict[str, Any] = {
        "duration": float(t[-1]) if len(t) else 0.0,
        "final_speed": float(va[-1]) if len(t) else None,
        "distance": float(dist[-1]) if len(t) else None,
        "max_slip": float(slip[np.argmax(np.abs(slip))]) if len(t) else None,
        # The last row's, whoever set it: without traction control the slip the demand ends
        # at (0.57 on the paper's uncontrolled start); final_slip is the last row the
        # controller set. A stop's last row is below 0.05 m/s, where the slip is referred to
        # 0.1 m/s: a locked track reads -va / 0.1 there (-0.49), not -1.
        "end_slip": float(slip[-1]) if len(t) else None,
        "slip_target": slip_target,
    }
    mask = np.ones(len(t), dtype=bool) if controlled is None else controlled
    held = slip[mask]  # the rows the controller set
    summary["settling_time"] = settling_time(t[mask], held, slip_target) if len(held) else None
    summary["in_band_share"] = in_band_share(t[mask], held, slip_target)
    # With [controller] per_side each sprocket has its own actuator: each side's torque (the
    # two sides' mean, the torque column, can hide opposite moves).
    sides = [columns[name] for name in ("torque_left", "torque_right") if name in columns]
    torques = sides or ([columns["torque"]] if "torque" in columns else [])
    summary.update(control_effort(t, slip, torques, mask, slip_target, period, torque_step_max))
    summary["final_slip"] = float(held[-1]) if len(held) else None
    # The deepest slip while the controller held it: what an anti-lock run is judged by, as
    # max_slip takes in the driver's locked brake at the end.
    summary["controlled_max_slip"] = float(held[np.argmax(np.abs(held))]) if len(held) else None
    if braking:
        stop_time, stop_distance = stopping_point(t, va, dist)
        summary["stop_time"] = stop_time
        summary["stop_distance"] = stop_distance
    return summary


def in_band_share(t: np.ndarray, slip: np.ndarray, target: float) -> float | None:
    """Share of the rows from :data:`IN_BAND_START` on whose slip lies within the settling
    band of ``target`` (-): how well the slip was held, where the settling time says only
    when it was held for good (one excursion at the end, as a braking run's last metres
    before the brake is handed back, makes it None).

    Parameters
    ----------
    t, slip : ndarray
        Time (s) and slip (-) of the rows to count (a run's controlled rows).
    target : float
        The slip target i_d (-); the band is :func:`settling_band`'s.

    Returns
    -------
    float or None
        The share (-), None without rows from :data:`IN_BAND_START` on.
    """
    late = t >= IN_BAND_START
    rows = int(np.count_nonzero(late))
    if rows == 0:
        return None
    inside = int(np.count_nonzero(np.abs(slip[late] - target) <= settling_band(target)))
    return inside / rows


def control_effort(t: np.ndarray, slip: np.ndarray, torques: Sequence[np.ndarray],
                   controlled: np.ndarray, target: float, period: float | None,
                   torque_step_max: float | None) -> dict[str, float | None]:
    """How closely and at what cost the controller held the slip, over the controlled rows
    from :data:`IN_BAND_START` on (the rows ``in_band_share`` counts): what ranks two gains
    that both stay in the band.

    - ``slip_error_rms`` (-): the root mean square of ``slip - target``;
    - ``torque_rate_rms`` (N m/s): that of the torque's change from the row before, over the
      control period: the chatter a gain too high for the actuator puts into the drive line;
    - ``rate_limited_share`` (-): the share of those rows whose change is the actuator's
      largest (``torque_rate_max`` times the period, to 1e-9): the law asking for more than
      the actuator gives.

    ``torques`` holds the torque column, or with ``[controller] per_side`` each sprocket's,
    whose own actuator it is: the torque's two are then the larger of the sides'.

    Each is None without such rows (or without a torque, ``period`` or ``torque_step_max`` for
    the torque's). The sums run row by row (``np.cumsum``), as the batch gathers them.
    """
    late = np.flatnonzero(controlled & (t >= IN_BAND_START))
    late = late[late > 0]  # a change needs the row before (always there from 1 s on)
    effort: dict[str, float | None] = dict.fromkeys(
        ("slip_error_rms", "torque_rate_rms", "rate_limited_share"))
    if len(late) == 0:
        return effort
    error = slip[late] - target
    effort["slip_error_rms"] = math.sqrt(float(np.cumsum(error * error)[-1]) / len(late))
    changes = [torque[late] - torque[late - 1] for torque in torques]
    if changes and period is not None:
        rates = [change / period for change in changes]
        effort["torque_rate_rms"] = max(
            math.sqrt(float(np.cumsum(rate * rate)[-1]) / len(late)) for rate in rates)
    if changes and torque_step_max is not None:
        limit = torque_step_max * RATE_LIMIT_TOLERANCE
        effort["rate_limited_share"] = max(
            int(np.count_nonzero(np.abs(change) >= limit)) for change in changes) / len(late)
    return effort


def stopping_point(t: np.ndarray, va: np.ndarray, distance: np.ndarray,
                   stop_speed: float = STOP_SPEED) -> tuple[float | None, float | None]:
    """Time (s) and distance (m) at which the speed first falls to ``stop_speed``, interpolated."""
    below = np.flatnonzero(va <= stop_speed)
    if len(below) == 0:
        return None, None
    k = below[0]
    if k == 0:
        return float(t[0]), float(distance[0])
    w = (va[k - 1] - stop_speed) / (va[k - 1] - va[k])
    return (float(t[k - 1] + w * (t[k] - t[k - 1])),
            float(distance[k - 1] + w * (distance[k] - distance[k - 1])))


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a file so that it is either the old one or the whole new one, never half.

    The text goes to a temporary file in the same folder, is flushed to disk, then renamed over
    the target (a rename within one file system is atomic).
    """
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Bytes version of :func:`atomic_write_text`.

    Raises
    ------
    OSError
        Naming ``path`` (not the temporary file that failed first).
    """
    path = Path(path)
    try:
        _write_replacing(path, data)
    except OSError as err:
        if err.filename == str(path):
            raise
        raise OSError(err.errno, err.strerror or str(err), str(path)) from err


def _write_replacing(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file private (0600); a result should get the usual permissions.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


class Announcer:
    """Says each written file through ``on_written`` (None: nothing to say) as it lands, and
    keeps an announcement that fails (a closed or full stdout) until :meth:`finish`: what
    cannot be said must not stop the files after it from being written.

    Parameters
    ----------
    on_written : callable or None
        Called with each written file.
    """

    def __init__(self, on_written: Callable[[Path], None] | None) -> None:
        self._on_written = on_written
        self._failure: Exception | None = None
        #: The files written so far, in order.
        self.written: list[Path] = []

    def __call__(self, path: Path) -> None:
        """Record ``path`` as written and say so (unless saying has failed before)."""
        self.written.append(path)
        if self._on_written is None or self._failure is not None:
            return
        try:
            self._on_written(path)
        except Exception as err:  # noqa: BLE001 - raised again by finish()
            self._failure = err

    def finish(self) -> list[Path]:
        """The files written; raises the announcement's failure, if one failed."""
        if self._failure is not None:
            raise self._failure
        return self.written


def printable(text: object) -> str:
    """``text`` with each character that is not printable (a line break, a tab, an escape, a
    right-to-left mark) written as its escape, ``\\n``, ``\\x1b``: a message, a listing or
    a comment stays one line, and shows what a file's name or text holds."""
    return "".join(char if char.isprintable() else char.encode("unicode_escape").decode()
                   for char in str(text))


def flat_settings(tables: Mapping[str, Any]) -> dict[str, Any]:
    """A scenario file's tables (``tomllib``'s) as ``table.key`` to value, in the file's order;
    anything but a table is left out."""
    return {f"{table}.{key}": value for table, values in tables.items()
            if isinstance(values, dict) for key, value in values.items()}


def json_text(data: Any) -> str:
    """Deterministic JSON: sorted keys, NaN and infinities written as null."""

    def clean(x: Any) -> Any:
        if isinstance(x, float):
            return _finite_or_none(x)
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, np.generic):
            return clean(x.item())
        return x

    return json.dumps(clean(data), indent=2, sort_keys=True, allow_nan=False) + "\n"


def rms_and_max(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """RMS and largest absolute difference of two equally sampled series."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if len(d) == 0:
        return math.nan, math.nan
    return float(np.sqrt(np.mean(d * d))), float(np.max(np.abs(d)))
