"""A controller's acceptance tests, as a team runs them in CI: pytest, PyBullet in DIRECT mode.

    pytest -n 0 examples/acceptance_test.py                # the shipped durations (~1 min)
    STCTV_QUICK=1 pytest -n 0 examples/acceptance_test.py  # drives of 2 s (~30 s)

(``-n 0``: in one process, where the tests share their runs; this repository's pytest
settings start parallel workers, and a copy in another project needs no ``-n``.)

The tuning under test is :data:`TUNING`, set on the shipped scenarios as ``--set`` would set it
(and checked as a scenario file is). Each test states a requirement of the controller on both
engines, the paper's model and the multibody: traction control gets the carrier faster than
the fixed torque, holds its slip in the settling band, stops it shorter than locked tracks, and
the two engines agree on the slip. Copy the file, change the tuning and the bounds, and run it
in the project's CI; for a gate on one command's numbers, ``stctv-bullet run --check`` does
the same without Python.
"""

from __future__ import annotations

import os
from functools import cache

import pytest

from stctv_bullet.compare import compare_metrics
from stctv_bullet.loop import RunResult
from stctv_bullet.runner import ENGINES, run_scenario
from stctv_bullet.scenario import (
    apply_overrides,
    find_scenario,
    read_scenario_dict,
    scenario_from_dict,
)

#: The controller's settings under test, as ``--set`` keys.
TUNING = {"controller.lam": 12.0}
#: The short version: drives of 2 s (a braking run ends when it stops, 4.4 s from 15 m/s).
QUICK_DRIVE = {"scenario.duration": 2.0} if os.environ.get("STCTV_QUICK") else {}
#: The requirements (-): the share of the controlled rows from 1 s on within the settling
#: band of the target, and the engines' mean slip difference after 1 s (the engine issue's).
MIN_IN_BAND = 0.9
MAX_SLIP_DIFFERENCE = 0.02


@cache
def run(name: str, engine: str, tuned: bool = True) -> RunResult:
    """A shipped scenario with the tuning (its controller's keys only where it has traction
    control), on one engine; each run once."""
    data = read_scenario_dict(find_scenario(name))
    overrides = dict(TUNING) if tuned else {}
    if not name.startswith("brake"):
        overrides.update(QUICK_DRIVE)
    scenario = scenario_from_dict(apply_overrides(data, overrides), name)
    result = run_scenario(scenario, engine)
    assert result.status in ("completed", "stopped"), (name, engine, result.reason)
    return result


@pytest.mark.parametrize("engine", ENGINES)
def test_traction_control_gets_the_carrier_faster_than_the_fixed_torque(engine: str) -> None:
    controlled = run("accel_frozen_snow", engine).summary()["final_speed"]
    fixed = run("accel_frozen_snow_no_tc", engine, tuned=False).summary()["final_speed"]
    assert controlled > fixed


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", ["accel_frozen_snow", "brake_frozen_snow"])
def test_the_slip_is_held_at_its_target(name: str, engine: str) -> None:
    summary = run(name, engine).summary()
    assert summary["in_band_share"] >= MIN_IN_BAND


@pytest.mark.parametrize("engine", ENGINES)
def test_anti_lock_stops_shorter_than_locked_tracks(engine: str) -> None:
    anti_lock = run("brake_frozen_snow", engine).summary()
    locked = run("brake_frozen_snow_no_tc", engine, tuned=False).summary()
    assert anti_lock["stop_distance"] < locked["stop_distance"]


@pytest.mark.parametrize("name", ["accel_frozen_snow", "brake_frozen_snow"])
def test_the_engines_agree_on_the_slip(name: str) -> None:
    metrics = compare_metrics(run(name, "analytic"), run(name, "bullet"))
    assert metrics["slip_mean_abs_diff_after_1s"] <= MAX_SLIP_DIFFERENCE
