"""Shared helpers: the shipped scenarios as dataclasses, and caches of runs on both engines."""

from __future__ import annotations

import os
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
from hypothesis import settings

from stctv_bullet.loop import RunResult, run_closed_loop
from stctv_bullet.params import Scenario
from stctv_bullet.plants.analytic import AnalyticPlant

# Property-based tests draw the same cases on every run ("default"), so that CI cannot fail
# by the luck of a draw and a failure reproduces; HYPOTHESIS_PROFILE=fuzz explores new cases
# (with --hypothesis-seed=N for each new set), twenty times as many.
settings.register_profile("default", max_examples=300, derandomize=True)
settings.register_profile("fuzz", max_examples=6000, derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ("accel_frozen_snow", "accel_frozen_snow_no_tc", "brake_frozen_snow",
           "brake_frozen_snow_no_tc")


def shipped(name: str, ideal: bool | None = None) -> Scenario:
    """A shipped scenario, optionally with ideal (or realistic) sensors."""
    from stctv_bullet.scenario import load_scenario

    scenario = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    if ideal is not None:
        scenario = replace(scenario, sensors=replace(scenario.sensors, ideal=ideal))
    return scenario


@lru_cache(maxsize=None)
def analytic_run(name: str, ideal: bool) -> RunResult:
    """A shipped scenario run once on the analytic plant (cached: runs are deterministic)."""
    scenario = shipped(name, ideal)
    return run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")


@lru_cache(maxsize=None)
def estimator_run(estimator: str, ideal: bool, start_speed: float = 0.0,
                  lam: float | None = None) -> RunResult:
    """``accel_frozen_snow`` on the analytic plant with the given estimate of H, started at
    ``start_speed`` (m/s), optionally with another boundary-layer rate ``lam`` (1/s)."""
    scenario = shipped("accel_frozen_snow", ideal)
    controller = replace(scenario.controller, estimator=estimator)
    if lam is not None:
        controller = replace(controller, lam=lam)
    scenario = replace(scenario, controller=controller,
                       initial=replace(scenario.initial, va=start_speed, vt=start_speed))
    return run_closed_loop(scenario, AnalyticPlant(scenario), "analytic")


@lru_cache(maxsize=None)
def estimator_start(estimator: str, engine: str, terrain: str) -> RunResult:
    """The first 1.5 s of ``accel_frozen_snow`` on ``terrain`` with ideal sensors, the target at
    the terrain's peak and the given estimate of H, on either engine."""
    from stctv_bullet.params import TERRAIN_PRESETS
    from stctv_bullet.runner import run_scenario

    scenario = shipped("accel_frozen_snow", True)
    scenario = replace(
        scenario, terrain=TERRAIN_PRESETS[terrain], terrain_preset=terrain,
        run=replace(scenario.run, duration=1.5),
        controller=replace(scenario.controller, estimator=estimator, slip_target="peak"))
    return run_scenario(scenario, engine)


def estimate_error_rms(result: RunResult, since: float = -1.0) -> float:
    """RMS of the controller's traction estimate less the true traction (N), over the rows
    after ``since`` (s; all rows by default)."""
    cols = result.trajectory.as_dict()
    error = (cols["traction_est"] - cols["traction"])[cols["t"] > since]
    return float(np.sqrt(np.mean(error ** 2)))


def shear_lag_rms(result: RunResult) -> float:
    """RMS of the kinematic slip less the mean of the multibody's two shear slips (-): what the
    track's relaxation length holds back."""
    cols = result.trajectory.as_dict()
    shear = 0.5 * (cols["slip_state_left"] + cols["slip_state_right"])
    return float(np.sqrt(np.mean((cols["slip"] - shear) ** 2)))


@lru_cache(maxsize=None)
def bullet_run(name: str, ideal: bool) -> RunResult:
    """A shipped scenario run once on the PyBullet plant (cached: runs are deterministic)."""
    from stctv_bullet.plants.bullet import BulletPlant

    scenario = shipped(name, ideal)
    plant = BulletPlant(scenario)
    try:
        return run_closed_loop(scenario, plant, "bullet")
    finally:
        plant.close()
