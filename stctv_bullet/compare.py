"""Comparison of two engines' runs of one scenario: a join on time, not a second code path."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .controller import law_on_rows
from .load_transfer import traction_with_load_transfer
from .loop import RunResult
from .params import Scenario, ground_name
from .results import (
    FINISHED_STATUSES,
    IN_BAND_START,
    METRIC_LABELS,
    METRIC_UNITS,
    Announcer,
    atomic_write_text,
    json_text,
    metrics_where,
    rms_and_max,
    settling_band,
)
from .runner import crossing_distances, terrain_change_document
from .terrain import TerrainModel, normal_load, peak_slip, slip_ratio, tractive_force

#: The comparison of slip skips the start-up transient (s), as the engine issue's criterion does.
SLIP_COMPARISON_START = IN_BAND_START  # the metrics' late rows start there too

#: The series :func:`compare_metrics` compares row by row, with their units.
COMPARED_SERIES: dict[str, str] = {"va": "m/s", "vt": "m/s", "slip": "-"}
#: The numbers of a comparison that compare whole trajectories, with their units: what
#: :func:`compare_metrics` returns beside the metrics, and what a check on ``compare`` may name.
SERIES_DIFFERENCES: dict[str, str] = {
    **{f"{name}_{kind}_diff": unit for name, unit in COMPARED_SERIES.items()
       for kind in ("rms", "max")},
    "slip_mean_abs_diff_after_1s": "-", "slip_mean_abs_diff_after_1s_all_rows": "-",
}

#: The files :func:`compare_runs` writes.
COMPARISON_FILES = ("comparison.json", "comparison.png")

#: Metrics compared side by side: what the runs gave (``results.Metric.outcome``).
SIDE_BY_SIDE = metrics_where(outcome=True)
#: Metrics whose difference the terminal table gives in their own unit rather than in per cent
#: (``results.Metric.absolute_difference``).
ABSOLUTE_DIFFERENCE = metrics_where(absolute_difference=True)


def compare_metrics(reference: RunResult, other: RunResult) -> dict[str, Any]:
    """Differences between two runs of one scenario (``other`` minus ``reference``).

    Both tables share the control ticks, so rows are joined on their index over the time both
    runs cover (a braking run may stop earlier on one engine).

    Returns
    -------
    dict
        ``rms``/``max`` differences of ``va, vt, slip`` (m/s, -), the mean absolute slip
        difference after :data:`SLIP_COMPARISON_START`, and the summary metrics side by side with
        their ``difference`` (other minus reference, in the metric's unit) and
        ``relative_diff`` (that over ``|reference|``; None at a zero reference and for the final
        speed of two stopped runs); a run that did not finish (rolled back) has its metrics
        beside the other's with no difference.
    """
    a = reference.trajectory.as_dict()
    b = other.trajectory.as_dict()
    n = _common_rows(reference, other)
    out: dict[str, Any] = {"rows_compared": n, "time_compared": float(a["t"][n - 1]) if n else 0.0}
    for name in COMPARED_SERIES:
        rms, largest = rms_and_max(b[name][:n], a[name][:n])
        out[f"{name}_rms_diff"] = rms
        out[f"{name}_max_diff"] = largest
    late = a["t"][:n] >= SLIP_COMPARISON_START
    slip_diff = np.abs(b["slip"][:n] - a["slip"][:n])
    out["slip_mean_abs_diff_after_1s_all_rows"] = float(np.mean(slip_diff[late])) if late.any() \
        else None
    # Where traction control runs on both engines, its slip is compared over the rows where
    # the law is on in both: near standstill a braking driver's demand passes through and
    # locks the track, at a time that follows the stopping distance, not the control. (Rows
    # where the law was on and left the demand as it was, at part throttle, stay: both
    # engines had the same torque to answer.)
    if reference.scenario.controller.enabled:
        late &= law_on_rows(reference.scenario, a["va_meas"][:n]) & law_on_rows(
            other.scenario, b["va_meas"][:n])
    out["slip_mean_abs_diff_after_1s"] = float(np.mean(slip_diff[late])) if late.any() else None
    ma, mb = reference.summary(), other.summary()
    # A stopped run's final speed is whatever it was on the row below the stop speed: no
    # relative difference to speak of (the stopping distance and time carry the result).
    stopped = reference.status == other.status == "stopped"
    # A run cut short has its metrics over its own span: side by side, but no difference to
    # the other's (the series above are compared over the rows both have).
    finished = reference.status in FINISHED_STATUSES and other.status in FINISHED_STATUSES
    side: dict[str, Any] = {}
    for key in SIDE_BY_SIDE:
        if key not in ma and key not in mb:
            continue
        va, vb = ma.get(key), mb.get(key)
        rel = difference = None
        if finished and isinstance(va, float) and isinstance(vb, float) and math.isfinite(va) \
                and math.isfinite(vb):
            difference = vb - va
            if va != 0.0 and not (stopped and key == "final_speed"):
                rel = difference / abs(va)
        side[key] = {reference.engine: va, other.engine: vb, "difference": difference,
                     "relative_diff": rel}
    out["metrics"] = side
    if "bullet" in (reference.engine, other.engine) and finished:
        out["load_transfer_estimate"] = load_transfer_estimate(reference)
    breakdown = difference_breakdown(reference, other, (ma, mb))
    if breakdown is not None:
        out["difference_breakdown"] = breakdown
    if "va_sensor_mount" in b:
        out["sensor_placement"] = sensor_placement_effect(b, SLIP_COMPARISON_START)
    return out


def sensor_placement_effect(columns: Mapping[str, np.ndarray], start: float) -> dict[str, Any]:
    """How far the radar's mount moves apart from the vehicle on a pitching hull.

    From an engine trajectory with ``va_sensor_mount``: the RMS and largest difference of the
    mount's speed from ``va`` (m/s), and the mean absolute difference, after ``start`` (s), of
    the slip the mount's speed gives from the true slip (-): what placement alone puts into
    the controller's input, before any sensor error.
    """
    lead = columns["va_sensor_mount"] - columns["va"]
    rms, largest = rms_and_max(columns["va_sensor_mount"], columns["va"])
    late = columns["t"] >= start
    seen = slip_ratio(columns["va_sensor_mount"], columns["vt"])
    slip_effect = float(np.mean(np.abs(seen - columns["slip"])[late])) if late.any() else None
    return {"mount_speed_minus_va_rms": rms, "mount_speed_minus_va_max": largest,
            "mount_speed_minus_va_mean": float(np.mean(lead)) if len(lead) else None,
            "slip_at_mount_mean_abs_diff_after_1s": slip_effect}


def load_transfer_estimate(reference: RunResult) -> dict[str, Any]:
    """What the multibody's pitch load transfer alone should change (quasi-static estimate).

    At the reference run's operating point (its mean slip and speed after the first second,
    where its traction controller holds the slip),
    :func:`stctv_bullet.load_transfer.traction_with_load_transfer` gives the traction with the
    wheel loads of a pitched hull. Its change of the net force ``H - R - M g sin(grade)``
    changes the acceleration, and so the final speed of a drive in proportion, and the
    stopping distance of a braking run in inverse proportion.

    Returns
    -------
    dict
        ``operating_slip``, ``operating_speed`` (m/s), ``cg_height`` (m),
        ``traction_relative_change``, ``metric`` (the headline metric), ``applies`` (whether
        the slip is held and the engine's traction follows the wheel loads, see the code) and
        ``expected_relative_diff`` of the metric (bullet against analytic; None where it does
        not apply).
    """
    from .plants.bullet.urdf import VehicleLayout

    scenario = reference.scenario
    v, terrain = scenario.vehicle, scenario.terrain
    cols = reference.trajectory.as_dict()
    late = cols["t"] >= SLIP_COMPARISON_START
    if scenario.controller.enabled:
        late &= reference.controlled  # where the slip is held, not the final lock
    if not late.any():
        late = np.ones(len(cols["t"]), dtype=bool)
    slip = float(np.mean(cols["slip"][late]))
    speed = float(np.mean(cols["va"][late]))
    cg_height = VehicleLayout(v).centre_of_mass[2]
    # The ground part of the resistance acts at ground level and pitches the hull as the
    # traction does; the engine applies the same two parts (TerrainModel.resistance_parts).
    ground_model = TerrainModel(v, terrain)
    ground, drag = ground_model.resistance_parts(speed)
    uniform = tractive_force(slip, normal_load(v, terrain), v, terrain)
    shifted = traction_with_load_transfer(slip, v, terrain, cg_height, ground)
    net = uniform - ground - drag - v.mass * ground_model.grade_acceleration  # M va', sloped
    accel_change = (shifted - uniform) / net
    braking = scenario.braking
    # The estimate holds the slip fixed: true where the controller holds it on its target,
    # or where the track spins or locks beyond the peak. Below the peak with the torque at the
    # driver's limit, the torque sets the traction and load transfer only moves the slip.
    peak = peak_slip(v, terrain)
    held = (scenario.controller.enabled
            and abs(slip - reference.slip_target) <= settling_band(reference.slip_target)
            ) or abs(slip) > peak
    # With uniform contact pressure the engine's traction does not see the wheel loads at all;
    # and the estimate is of one ground's traction, whose change over a run it cannot follow.
    held = (held and scenario.bullet.contact_pressure == "wheel_loads"
            and scenario.terrain_change is None)
    return {
        "operating_slip": slip,
        "operating_speed": speed,
        "cg_height": cg_height,
        # of the traction's magnitude
        "traction_relative_change": (abs(shifted) - abs(uniform)) / abs(uniform),
        "metric": headline_metric(scenario),
        "applies": bool(held),
        # d = v0^2 / (2 |a|): a relative change of |a| changes d by its opposite; v(t) = a t.
        "expected_relative_diff": (-accel_change if braking else accel_change) if held else None,
    }


def comparison_document(results: Mapping[str, RunResult]) -> dict[str, Any]:
    """The content of ``comparison.json`` for runs of one scenario.

    Parameters
    ----------
    results : mapping of engine name to RunResult
        Two or more runs; the ``analytic`` run (else the first) is the reference.
    """
    reference = _reference(results)
    scenario = reference.scenario
    return {
        "scenario": scenario.name,
        # the preset with what the file or --set changed (a compare of one scenario on
        # another ground reads as that scenario otherwise)
        "ground": ground_name(scenario.terrain, scenario.terrain_preset),
        "grade_deg": scenario.terrain.grade_deg,
        "terrain_change": terrain_change_document(scenario),
        "reference": reference.engine,
        "units": {**COMPARED_SERIES, **{key: METRIC_UNITS[key] for key in SIDE_BY_SIDE}},
        "status": {engine: r.status for engine, r in results.items()},
        "comparisons": {
            f"{r.engine}_vs_{reference.engine}": compare_metrics(reference, r)
            for r in results.values() if r is not reference
        },
    }


def _reference(results: Mapping[str, RunResult]) -> RunResult:
    return results.get("analytic", next(iter(results.values())))


def compare_runs(results: Mapping[str, RunResult], out_dir: str | Path,
                 document: dict[str, Any] | None = None,
                 on_written: Callable[[Path], None] | None = None) -> list[Path]:
    """Write ``comparison.json`` and ``comparison.png`` for runs of one scenario.

    Parameters
    ----------
    results : mapping of engine name to RunResult
        Two or more runs; the ``analytic`` run (else the first) is the reference.
    out_dir : str or Path
        Folder to write into (it exists).
    document : dict, optional
        :func:`comparison_document` of ``results``, if already made.
    on_written : callable, optional
        Called with each file once it is written (as in ``runner.write_run``).
    """
    out_dir = Path(out_dir)
    engines = list(results)
    reference = _reference(results)
    scenario = reference.scenario
    if document is None:
        document = comparison_document(results)
    json_path, png_path = (out_dir / name for name in COMPARISON_FILES)
    done = Announcer(on_written)
    atomic_write_text(json_path, json_text(document))
    done(json_path)
    from .plots import plot_comparison  # matplotlib: imported by the commands that draw

    plot_comparison({e: r.trajectory.as_dict() for e, r in results.items()}, png_path,
                    f"{scenario.title}: {' vs '.join(engines)}", reference.slip_target,
                    crossing_distances(scenario),
                    "" if scenario.terrain_change is None
                    else scenario.terrain_change.name(scenario.terrain))
    done(png_path)
    return done.finish()


def _cell(value: Any) -> str:
    return "-" if value is None else f"{value:.4g}" if isinstance(value, float) else str(value)


def comparison_lines(document: Mapping[str, Any]) -> list[str]:
    """A :func:`comparison_document` as text for the terminal: per comparison, the metrics side
    by side with their difference (relative, or in the metric's unit for
    :data:`ABSOLUTE_DIFFERENCE`), the load-transfer estimate of the headline metric
    and the slip agreement after the first second."""
    reference = document["reference"]
    lines = []
    for name, m in document["comparisons"].items():
        other = name.removesuffix(f"_vs_{reference}")
        status = document["status"]
        grade = document.get("grade_deg") or 0.0
        slope = (f", {abs(grade):g} deg {'uphill' if grade > 0.0 else 'downhill'}" if grade
                 else "")
        lines.append(f"{document['scenario']} on {document['ground']}{slope}: {reference} "
                     f"({status[reference]}) and {other} ({status[other]}); difference: {other} "
                     f"against {reference}")
        change = document.get("terrain_change")
        if change is not None:
            lines.append(f"  onto {change['name']} from {change['distance']:g} m (the "
                         "quasi-static load-transfer estimate, of one ground, is not given)")
        lines.append(f"  {'metric':<24} {reference:>10} {other:>10} {'difference':>10}")
        estimate = m.get("load_transfer_estimate") or {}
        for key, values in m["metrics"].items():
            label, unit = METRIC_LABELS[key], METRIC_UNITS[key]
            rel, difference = values["relative_diff"], values["difference"]
            if key in ABSOLUTE_DIFFERENCE:
                # a slip to four decimals, a time to three significant digits with its unit
                shown = "" if difference is None else (
                    f"{difference:+.4f}" if unit == "-" else f"{difference:+.3g} {unit}")
            else:
                shown = "" if rel is None else f"{100 * rel:+.2f} %"
            row = (f"  {label + ' (' + unit + ')':<24} {_cell(values[reference]):>10} "
                   f"{_cell(values[other]):>10} {shown:>10}")
            if key == estimate.get("metric") and estimate.get("expected_relative_diff") is not None:
                row += ("   quasi-static load-transfer estimate "
                        f"{100 * estimate['expected_relative_diff']:+.2f} %")
            lines.append(row)
        breakdown = m.get("difference_breakdown")
        if breakdown is not None:
            rel = breakdown["relative"]
            parts = [f"{term.replace('_', ' ')} {100 * value:+.2f} %"
                     for term, value in rel["terms"].items()]
            if "after_common_time" in rel:
                parts.append(f"after the first stop {100 * rel['after_common_time']:+.2f} %")
            parts.append(f"residual {100 * rel['residual']:+.2f} %")
            label = METRIC_LABELS[breakdown["metric"]]
            lines.append(f"  {label} difference by the force it comes from (measured): "
                         f"{', '.join(parts)}")
        slip = m["slip_mean_abs_diff_after_1s"]
        lines.append(f"  slip: mean |difference| after {SLIP_COMPARISON_START:g} s "
                     f"{_cell(slip)}, rms {_cell(m['slip_rms_diff'])}; "
                     f"va: rms difference {_cell(m['va_rms_diff'])} m/s")
    return lines


def headline_metric(scenario: Scenario) -> str:
    """The metric a scenario is judged by: the stopping distance when it brakes, else the
    final speed."""
    return "stop_distance" if scenario.braking else "final_speed"


def _common_rows(reference: RunResult, other: RunResult) -> int:
    """Rows both runs cover; they must share their control ticks (rows join on the index)."""
    a, b = reference.trajectory.column("t"), other.trajectory.column("t")
    n = min(len(a), len(b))
    if not np.array_equal(a[:n], b[:n]):
        raise ValueError(f"runs of {reference.scenario.name!r} on {reference.engine} and "
                         f"{other.engine} do not share their control ticks (control periods "
                         f"{reference.scenario.run.control_period} and "
                         f"{other.scenario.run.control_period} s): compare runs of one scenario")
    return n


def _impulse(run: RunResult, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Running time integral over the rows of a run's column (a force gives N s, a speed m),
    0 on the first row, by the run's own rule.

    A plant that reports the mean forces of the period that led to each row gets their sum,
    exact for its impulse; the same sum of its speeds is its distance (it adds each step's end
    speed) exactly at one physics step a tick, and to O(period) at several. One that reports
    the values at each row gets the trapezoidal rule.
    """
    out = np.zeros(len(t))
    if len(t) > 1:
        steps = np.diff(t)
        if run.forces_are_period_means:
            out[1:] = np.cumsum(values[1:] * steps)
        else:
            out[1:] = np.cumsum(0.5 * (values[1:] + values[:-1]) * steps)
    return out


def difference_breakdown(reference: RunResult, other: RunResult,
                         summaries: tuple[Mapping[str, Any], Mapping[str, Any]] | None = None,
                         ) -> dict[str, Any] | None:
    """The headline metric's difference between two runs, split by the force it comes from.

    Both vehicles obey ``M dv/dt = H - R - M g sin(grade)`` (the multibody's hull up to its
    running gear's own momentum; the slope's pull is the same on both), so over the rows both
    runs cover the speed difference is the initial one plus the impulse of the force
    difference over M, and the distance difference the time integral of that. The force
    difference splits exactly, through the other run's
    ``traction_uniform`` column (what its own slips would give on the paper's uniform
    pressure), into:

    ``load_transfer``
        the other run's traction against ``traction_uniform``: its wheel loads;
    ``slip_history``
        ``traction_uniform`` against the reference's traction: the slips' own difference
        (start-up lag, control);
    ``resistance``
        the motion resistances' difference, with the sign it acts with.

    ``initial`` is the difference the runs start with; ``residual`` what no term carries: the
    multibody's momentum outside its hull's centre of mass (wheels, arms and sprockets moving
    against the hull). The quadrature adds little to it, each run's columns being integrated
    by its own rule (:func:`_impulse`). When one braking run stops later,
    ``after_common_time`` holds the distance it ran after the other's last row and the two
    stopping points' interpolation.

    Parameters
    ----------
    reference, other : RunResult
        Runs of one scenario sharing their control ticks, each "completed" or "stopped";
        ``other`` has the ``traction_uniform`` column (the PyBullet engine's).
    summaries : pair of mappings, optional
        ``reference.summary()`` and ``other.summary()``, if already made.

    Returns
    -------
    dict or None
        ``metric``, ``unit``, ``measured`` (other minus reference), ``terms`` (its parts, in
        the metric's unit), ``initial``, ``after_common_time`` (stop distance only),
        ``residual``, each of these as ``relative`` to the reference's metric, and
        ``common_time`` (s). None where ``other`` has no ``traction_uniform``, a run did not
        finish, or the metric is missing or zero.
    """
    a = reference.trajectory.as_dict()
    b = other.trajectory.as_dict()
    if "traction_uniform" not in b or reference.status not in FINISHED_STATUSES \
            or other.status not in FINISHED_STATUSES:
        return None
    scenario = reference.scenario
    metric = headline_metric(scenario)
    ma, mb = summaries or (reference.summary(), other.summary())
    value_a, value_b = ma.get(metric), mb.get(metric)
    n = _common_rows(reference, other)
    if value_a is None or value_b is None or value_a == 0.0 or n < 2:
        return None
    if metric == "final_speed" and len(a["t"]) != len(b["t"]):
        return None  # one run stopped early: its last speed is not the scenario's final speed
    t = a["t"][:n]
    mass = scenario.vehicle.mass
    # The speed change (m/s) each part of each run's force makes, as a running integral over
    # the rows by that run's own rule; a distance integrates it by the same rule again, as the
    # run integrated its own distance (see _impulse).
    parts = {
        "load_transfer": [(other, b["traction"][:n] - b["traction_uniform"][:n])],
        "slip_history": [(other, b["traction_uniform"][:n]), (reference, -a["traction"][:n])],
        "resistance": [(other, -b["resistance"][:n]), (reference, a["resistance"][:n])],
    }
    final_speed = metric == "final_speed"
    terms = {}
    for name, pieces in parts.items():
        total = 0.0
        for run, force in pieces:
            speed_change = _impulse(run, t, force) / mass
            total += float(speed_change[-1] if final_speed else _impulse(run, t, speed_change)[-1])
        terms[name] = total
    initial_speed = float(b["va"][0] - a["va"][0])
    common_time = float(t[-1] - t[0])
    measured = value_b - value_a
    if final_speed:
        initial = initial_speed
        explained = measured
    else:
        initial = initial_speed * common_time
        explained = float((b["distance"][n - 1] - b["distance"][0])
                          - (a["distance"][n - 1] - a["distance"][0]))
    out: dict[str, Any] = {"metric": metric, "unit": METRIC_UNITS[metric],
                           "measured": measured, "terms": terms, "initial": initial,
                           "common_time": common_time}
    if not final_speed:
        out["after_common_time"] = measured - explained
    out["residual"] = explained - initial - sum(terms.values())
    scale = abs(value_a)
    out["relative"] = {key: out[key] / scale for key in
                       ("measured", "initial", "after_common_time", "residual") if key in out}
    out["relative"]["terms"] = {name: value / scale for name, value in terms.items()}
    return out
