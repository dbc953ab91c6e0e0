"""The traction-vs-slip curves of grounds, as the ``terrain`` command writes them.

A ground here is a terrain under a vehicle: a preset under the M113, or a scenario's ground
(its ``[terrain]``, and its ``[terrain_change]`` where it has one) under the scenario's own
vehicle, with the slip target its controller would hold. The curve is the terrain law's
uniform-pressure tractive force of both tracks, ``terrain.tractive_force`` at the ground's
normal load ``M g cos(grade)``, as the plants apply it; ``traction_ratio`` divides it by the
weight ``W = M g``. Nothing is simulated.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .controller import resolve_slip_target
from .params import (
    TERRAIN_PRESETS,
    VEHICLE_PRESETS,
    Scenario,
    TerrainParams,
    VehicleParams,
    ground_name,
)
from .terrain import normal_load, peak_slip, steepest_grade, tractive_force

#: Slips the curves are tabled at (-): -1 to 1 in steps of 0.005, each the float nearest its
#: decimal (k / 200, not linspace's -1 + k h, which gives 0.19999999999999996 for 0.2).
CURVE_SLIPS = np.arange(-200, 201) / 200.0

#: Units of the numbers of ``terrain.json``.
CURVE_UNITS = {
    "weight": "N",
    "normal_load": "N",
    "peak_slip": "-",
    "peak_traction_ratio": "-",
    "traction_ratio_at_full_slip": "-",
    "steepest_grade_deg": "deg",
    "steepest_grade_at_rest_deg": "deg",
    "slip_target": "-",
    "traction_ratio_at_target": "-",
    "share_of_peak_at_target": "-",
}


@dataclass(frozen=True)
class Ground:
    """One curve: a terrain under a vehicle.

    Attributes
    ----------
    label : str
        The curve's name in the figure, the table and the printout.
    vehicle, terrain :
        The parameters the curve is computed with (``terrain.grade_deg`` sets the normal load).
    preset : str
        The terrain preset it is, or was built from ("" for a ground built from another one).
    scenario : str
        The scenario it comes from ("" for a preset given by name).
    new_ground : bool
        True for a scenario's second ground (``[terrain_change]``).
    slip_target : float or None
        The slip (-) the scenario's controller holds (None: a preset, or no traction control).
        On a second ground it is the first ground's target: the controller knows only that one.
    """

    label: str
    vehicle: VehicleParams
    terrain: TerrainParams
    preset: str = ""
    scenario: str = ""
    new_ground: bool = False
    slip_target: float | None = None


def preset_ground(preset: str) -> Ground:
    """The terrain preset ``preset`` under the M113, on level ground."""
    return Ground(label=preset, vehicle=VEHICLE_PRESETS["m113"], terrain=TERRAIN_PRESETS[preset],
                  preset=preset)


def scenario_grounds(scenario: Scenario) -> list[Ground]:
    """The grounds of ``scenario`` under its vehicle: ``[terrain]``, then the second ground of
    its ``[terrain_change]`` where it has one, each with the controller's slip target."""
    target = None
    if scenario.controller.enabled:
        target = resolve_slip_target(scenario.controller, scenario.vehicle, scenario.terrain,
                                     scenario.driver.torque)
    first = Ground(label=f"{scenario.name}: {ground_name(scenario.terrain, scenario.terrain_preset)}",
                   vehicle=scenario.vehicle, terrain=scenario.terrain,
                   preset=scenario.terrain_preset, scenario=scenario.name, slip_target=target)
    change = scenario.terrain_change
    if change is None:
        return [first]
    second = Ground(label=f"{scenario.name}, new ground: {change.name(scenario.terrain)}",
                    vehicle=scenario.vehicle, terrain=change.terrain, preset=change.preset,
                    scenario=scenario.name, new_ground=True, slip_target=target)
    return [first, second]


def traction(ground: Ground, slip: Any = CURVE_SLIPS) -> Any:
    """Tractive force H (N) of both tracks of ``ground`` at ``slip`` (-), at its normal load."""
    return tractive_force(slip, normal_load(ground.vehicle, ground.terrain), ground.vehicle,
                          ground.terrain)


def ground_figures(ground: Ground) -> dict[str, Any]:
    """What a curve says in numbers (units in :data:`CURVE_UNITS`): the peak, the ratio at
    full slip, the steepest grade the peak climbs (``terrain.steepest_grade``, at 1 m/s and at
    rest), and at the scenario's slip target its ratio and share of the peak (None without one).
    """
    vehicle, terrain = ground.vehicle, ground.terrain
    weight = vehicle.weight
    peak = peak_slip(vehicle, terrain)
    peak_ratio = float(traction(ground, peak)) / weight
    figures: dict[str, Any] = {
        "weight": weight,
        "normal_load": float(normal_load(vehicle, terrain)),
        "peak_slip": peak,
        "peak_traction_ratio": peak_ratio,
        "traction_ratio_at_full_slip": float(traction(ground, 1.0)) / weight,
        "steepest_grade_deg": steepest_grade(vehicle, terrain, 1.0),
        "steepest_grade_at_rest_deg": steepest_grade(vehicle, terrain, 0.0),
        "slip_target": ground.slip_target,
        "traction_ratio_at_target": None,
        "share_of_peak_at_target": None,
    }
    if ground.slip_target is not None:
        # A braking target's traction is the mirror of the driving one's (H is odd in slip).
        at_target = float(traction(ground, ground.slip_target)) / weight
        figures["traction_ratio_at_target"] = at_target
        figures["share_of_peak_at_target"] = abs(at_target) / peak_ratio if peak_ratio else None
    return figures


def column_names(count: int) -> list[tuple[str, str]]:
    """The (traction ratio, traction) columns of each of ``count`` curves in ``terrain.csv``:
    ``traction_ratio`` and ``traction`` for one, numbered from 1 for several."""
    if count == 1:
        return [("traction_ratio", "traction")]
    return [(f"traction_ratio_{k}", f"traction_{k}") for k in range(1, count + 1)]


def curve_columns(grounds: Sequence[Ground]) -> dict[str, np.ndarray]:
    """``terrain.csv``'s columns, by name: ``slip`` (-), then each ground's H/W (-) and H (N)."""
    columns = {"slip": CURVE_SLIPS}
    for ground, (ratio_name, traction_name) in zip(grounds, column_names(len(grounds))):
        force = traction(ground)
        columns[ratio_name] = force / ground.vehicle.weight
        columns[traction_name] = force
    return columns


def curve_document(grounds: Sequence[Ground]) -> dict[str, Any]:
    """``terrain.json``: each ground's label, columns in ``terrain.csv``, source, parameters
    and :func:`ground_figures`, with the units."""
    entries = []
    for ground, columns in zip(grounds, column_names(len(grounds))):
        entries.append({
            "label": ground.label,
            "columns": list(columns),
            "preset": ground.preset or None,
            "scenario": ground.scenario or None,
            "new_ground": ground.new_ground,
            "terrain": dataclasses.asdict(ground.terrain),
            "vehicle": {"mass": ground.vehicle.mass, "track_length": ground.vehicle.track_length,
                        "track_width": ground.vehicle.track_width},
            **ground_figures(ground),
        })
    return {
        "traction_ratio": "H / W, W = M g; H at the ground's normal load M g cos(grade)",
        "grounds": entries,
        "units": CURVE_UNITS,
    }
