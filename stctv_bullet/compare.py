"""Comparison of two engines' runs of one scenario: a join on time, not a second code path."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .loop import RunResult
from .plots import plot_comparison
from .results import atomic_write_text, json_text, rms_and_max

#: The comparison of slip skips the start-up transient (s), as the engine issue's criterion does.
SLIP_COMPARISON_START = 1.0

#: Metrics compared side by side.
SIDE_BY_SIDE = ("final_speed", "distance", "stop_time", "stop_distance", "settling_time",
                "max_slip", "final_slip")


def compare_metrics(reference: RunResult, other: RunResult) -> dict[str, Any]:
    """Differences between two runs of one scenario (``other`` minus ``reference``).

    Both tables share the control ticks, so rows are joined on their index over the time both
    runs cover (a braking run may stop earlier on one engine).

    Returns
    -------
    dict
        ``rms``/``max`` differences of ``va, vt, slip`` (m/s, -), the mean absolute slip
        difference after :data:`SLIP_COMPARISON_START`, and the summary metrics side by side with
        their relative difference.
    """
    a = reference.trajectory.as_dict()
    b = other.trajectory.as_dict()
    n = min(len(a["t"]), len(b["t"]))
    out: dict[str, Any] = {"rows_compared": n, "time_compared": float(a["t"][n - 1]) if n else 0.0}
    for name in ("va", "vt", "slip"):
        rms, largest = rms_and_max(b[name][:n], a[name][:n])
        out[f"{name}_rms_diff"] = rms
        out[f"{name}_max_diff"] = largest
    late = a["t"][:n] >= SLIP_COMPARISON_START
    out["slip_mean_abs_diff_after_1s"] = (
        float(np.mean(np.abs(b["slip"][:n][late] - a["slip"][:n][late]))) if late.any() else None
    )
    ma, mb = reference.summary(), other.summary()
    side: dict[str, Any] = {}
    for key in SIDE_BY_SIDE:
        if key not in ma and key not in mb:
            continue
        va, vb = ma.get(key), mb.get(key)
        rel = None
        if isinstance(va, float) and isinstance(vb, float) and va != 0.0 and math.isfinite(va):
            rel = (vb - va) / abs(va)
        side[key] = {reference.engine: va, other.engine: vb, "relative_diff": rel}
    out["metrics"] = side
    return out


def compare_runs(results: Mapping[str, RunResult], out_dir: str | Path) -> list[Path]:
    """Write ``comparison.json`` and ``comparison.png`` for runs of one scenario.

    Parameters
    ----------
    results : mapping of engine name to RunResult
        Two or more runs; the ``analytic`` run (else the first) is the reference.
    out_dir : str or Path
        Folder to write into (it exists).
    """
    out_dir = Path(out_dir)
    engines = list(results)
    reference = results.get("analytic", results[engines[0]])
    scenario = reference.scenario
    document: dict[str, Any] = {
        "scenario": scenario.name,
        "reference": reference.engine,
        "units": {"va": "m/s", "vt": "m/s", "slip": "-", "final_speed": "m/s", "distance": "m",
                  "stop_time": "s", "stop_distance": "m", "settling_time": "s"},
        "status": {engine: r.status for engine, r in results.items()},
        "comparisons": {
            f"{r.engine}_vs_{reference.engine}": compare_metrics(reference, r)
            for r in results.values() if r is not reference
        },
    }
    json_path = out_dir / "comparison.json"
    atomic_write_text(json_path, json_text(document))
    png_path = out_dir / "comparison.png"
    plot_comparison({e: r.trajectory.as_dict() for e, r in results.items()}, png_path,
                    f"{scenario.name}: {' vs '.join(engines)}", reference.slip_target)
    return [json_path, png_path]
