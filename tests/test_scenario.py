"""Scenario files: the shipped ones load, and every kind of bad input gives one clear line."""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib
import typing
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from stctv_bullet import params
from stctv_bullet.params import Scenario
from stctv_bullet.scenario import (
    SCENARIO_DIR,
    ScenarioError,
    apply_overrides,
    check_scenario,
    check_scenarios,
    find_scenario,
    list_scenarios,
    load_scenario,
    read_scenario_dict,
    scenario_from_dict,
    scenario_tables,
    scenario_toml,
)

SHIPPED = [
    "accel_frozen_snow",
    "accel_frozen_snow_no_tc",
    "brake_frozen_snow",
    "brake_frozen_snow_no_tc",
]

#: Each table and the dataclass its keys come from (the test's own copy of the file layout).
TABLE_CLASSES = {
    "scenario": params.RunParams,
    "vehicle": params.VehicleParams,
    "terrain": params.TerrainParams,
    "initial": params.InitialState,
    "driver": params.DriverParams,
    "controller": params.ControllerParams,
    "sensors": params.SensorParams,
    "bullet": params.BulletParams,
    "terrain_change": params.TerrainParams,
}
EXTRA_KEYS = {"scenario": ["name", "description"], "vehicle": ["preset"], "terrain": ["preset"],
              "terrain_change": ["preset", "distance"]}
#: Fields of a table's dataclass that the table refuses: the second ground keeps the slope.
REFUSED_KEYS = {"terrain_change": ["grade_deg"]}


def table_keys(table: str) -> list[str]:
    return EXTRA_KEYS.get(table, []) + [f.name for f in dataclasses.fields(TABLE_CLASSES[table])
                                        if f.name not in REFUSED_KEYS.get(table, [])]


def parsed(name: str) -> dict:
    with open(SCENARIO_DIR / f"{name}.toml", "rb") as handle:
        return tomllib.load(handle)


def write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# Shipped scenarios and presets
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_loads(name):
    path = SCENARIO_DIR / f"{name}.toml"
    scenario = load_scenario(path)
    assert isinstance(scenario, Scenario)
    assert scenario.name == name
    assert scenario.source == str(path)
    assert scenario.vehicle_preset == "m113"
    assert scenario.terrain_preset == "frozen_snow"
    assert scenario.vehicle == params.VEHICLE_PRESETS["m113"]
    assert scenario.terrain == params.TERRAIN_PRESETS["frozen_snow"]
    assert scenario.description == parsed(name)["scenario"]["description"]
    assert scenario.run.steps_per_tick == 1
    assert scenario.sensors.ideal is False and scenario.sensors.seed == 1


def test_accel_values():
    s = load_scenario(SCENARIO_DIR / "accel_frozen_snow.toml")
    assert (s.run.duration, s.run.dt, s.run.control_rate) == (5.0, 0.001, 1000.0)
    assert (s.initial.va, s.initial.vt, s.initial.torque) == (0.0, 0.0, 5800.0)
    assert s.driver.torque == 10_000.0
    c = s.controller
    assert c.enabled is True and c.slip_target == 0.2 and c.eta == 16_000.0 and c.lam == 8.0
    assert c.estimator == "acceleration"
    assert not s.braking


def test_no_tc_values():
    s = load_scenario(SCENARIO_DIR / "accel_frozen_snow_no_tc.toml")
    assert s.controller.enabled is False
    assert s.driver.torque == 5800.0
    assert s.initial.torque == 5800.0


def test_brake_values():
    s = load_scenario(SCENARIO_DIR / "brake_frozen_snow.toml")
    assert s.run.duration == 8.0
    assert s.initial.va == 15.0 and s.initial.vt == 15.0
    assert s.driver.torque == -10_000.0 and s.braking
    assert s.controller.slip_target == -0.2


def test_empty_file_gives_defaults_and_stem_name(tmp_path):
    s = load_scenario(write(tmp_path, "# nothing\n", "my_run.toml"))
    assert s.name == "my_run"
    assert s.run == params.RunParams()
    assert s.controller == params.ControllerParams()
    assert s.vehicle_preset == "m113" and s.terrain_preset == "frozen_snow"


def test_terrain_preset_snow_literature(tmp_path):
    s = load_scenario(write(tmp_path, '[terrain]\npreset = "snow_literature"\n'))
    assert s.terrain_preset == "snow_literature"
    assert s.terrain.kw == 0.022
    assert s.terrain.c == params.TerrainParams().c


def test_vehicle_override_keeps_other_preset_values(tmp_path):
    s = load_scenario(write(tmp_path, '[vehicle]\npreset = "m113"\nmass = 12000\n'))
    assert s.vehicle.mass == 12_000.0 and isinstance(s.vehicle.mass, float)
    preset = params.VEHICLE_PRESETS["m113"]
    assert s.vehicle == dataclasses.replace(preset, mass=12_000.0)


def test_terrain_override_on_preset():
    s = scenario_from_dict({"terrain": {"preset": "snow_literature", "c": 900}})
    assert s.terrain == dataclasses.replace(params.TERRAIN_PRESETS["snow_literature"], c=900.0)


def test_every_dataclass_field_is_accepted():
    # The allowed keys come from the dataclasses: setting each field to its default must pass.
    data = {
        table: {f.name: getattr(cls(), f.name) for f in dataclasses.fields(cls)
                if f.name not in REFUSED_KEYS.get(table, [])}
        for table, cls in TABLE_CLASSES.items()
    }
    data["terrain_change"]["distance"] = 5.0
    scenario = scenario_from_dict(data)
    assert scenario.controller == params.ControllerParams()
    assert scenario.terrain_change == params.TerrainChange(5.0, params.TerrainParams())


def test_range_rules_name_existing_fields():
    # A renamed field must not silently lose its range check.
    from stctv_bullet.scenario import _RULES

    for dotted in _RULES:
        table, key = dotted.split(".")
        assert key in table_keys(table), dotted


def test_sizes_without_a_rule_entry_must_be_positive():
    # Running-gear masses and inertias are checked by their name even without a _RULES entry.
    from stctv_bullet.scenario import _RULES

    unlisted = [
        f.name
        for f in dataclasses.fields(params.VehicleParams)
        if f.name.endswith(("_mass", "_inertia")) and f"vehicle.{f.name}" not in _RULES
    ]
    for name in unlisted:
        with pytest.raises(ScenarioError, match=r"> 0"):
            scenario_from_dict({"vehicle": {name: 0.0}})


def test_position_array_becomes_a_tuple_of_floats(tmp_path):
    s = load_scenario(write(tmp_path, "[bullet]\nspeed_sensor_position = [2, 0, 0.5]\n"))
    assert s.bullet.speed_sensor_position == (2.0, 0.0, 0.5)
    assert all(type(v) is float for v in s.bullet.speed_sensor_position)


def test_integral_float_accepted_for_int_field():
    s = scenario_from_dict({"sensors": {"seed": 4.0}, "bullet": {"solver_iterations": 20}})
    assert s.sensors.seed == 4 and type(s.sensors.seed) is int
    assert s.bullet.solver_iterations == 20


def test_slip_target_peak_and_driver_zero():
    s = scenario_from_dict({"controller": {"slip_target": "peak"}})
    assert s.controller.slip_target == "peak"
    s = scenario_from_dict({"driver": {"torque": 0}, "controller": {"slip_target": -0.1}})
    assert s.controller.slip_target == -0.1


@pytest.mark.parametrize("tables", [{"vehicle": {"track_length": 0.5}},
                                    {"terrain": {"kw": 1.3}}])
def test_a_peak_target_on_a_ground_with_no_peak_is_refused(tables: dict, tmp_path: Path,
                                                           capsys) -> None:
    """A contact short against Kw (L / Kw below the hump's u* = 2.13) has its traction rise
    to slip 1: "peak" would resolve to 1, a target the number itself is refused as (it ran
    as traction control off, at 0.99999999999996). A number still runs there, and the
    terrain command says why "peak" cannot."""
    from stctv_bullet.cli import main
    from stctv_bullet.params import TERRAIN_PRESETS, VEHICLE_PRESETS
    from stctv_bullet.terrain import has_traction_peak, peak_slip

    flat = {**tables, "controller": {"slip_target": "peak"}}
    with pytest.raises(ScenarioError, match="rises all the way to slip 1, with no peak to hold"):
        scenario_from_dict(flat)
    short = scenario_from_dict({**tables, "controller": {"slip_target": 0.2}})
    assert not has_traction_peak(short.vehicle, short.terrain)
    assert peak_slip(short.vehicle, short.terrain) > 1.0 - 1e-9
    # off, the target is only shown: nothing to refuse
    scenario_from_dict({**flat, "controller": {"slip_target": "peak", "enabled": False}})
    # every preset ground under every preset vehicle has its peak inside
    assert all(has_traction_peak(vehicle, terrain) for vehicle in VEHICLE_PRESETS.values()
               for terrain in TERRAIN_PRESETS.values())
    (key, fields), = tables.items()
    (name, value), = fields.items()
    assert main(["terrain", "accel_frozen_snow", "--set", f"{key}.{name}={value}",
                 "--out", str(tmp_path / "t")]) == 0
    assert "no peak below slip 1" in capsys.readouterr().out


def test_scenario_is_frozen():
    s = load_scenario(SCENARIO_DIR / "accel_frozen_snow.toml")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.controller.eta = 1.0  # type: ignore[misc]


def test_control_rate_as_a_multiple_of_dt():
    s = scenario_from_dict({"scenario": {"dt": 0.0005, "control_rate": 500}})
    assert s.run.steps_per_tick == 4


# --------------------------------------------------------------------------------------------
# Errors: one per kind, each a single line naming the file, the key and what is allowed
# --------------------------------------------------------------------------------------------

# (id, TOML text, dotted key, words the message must contain)
ERROR_CASES = [
    # unknown table / key
    ("unknown-table", "[contoller]\neta = 1\n",
     "contoller", ["unknown table", "did you mean 'controller'", "allowed tables"]),
    ("unknown-key", "[controller]\netta = 1\n",
     "controller.etta", ["unknown key", "did you mean 'eta'", "allowed keys"]),
    ("unknown-key-far", "[vehicle]\nzzz = 1\n",
     "vehicle.zzz", ["unknown key", "allowed keys", "mass"]),
    ("not-a-table", "controller = 5\n", "controller", ["expected a table"]),
    # types
    ("string-for-number", "[controller]\neta = \"fast\"\n",
     "controller.eta", ["expected a number", "'fast'"]),
    ("bool-for-number", "[vehicle]\nmass = true\n",
     "vehicle.mass", ["expected a number", "boolean"]),
    ("number-for-bool", "[controller]\nenabled = 1\n",
     "controller.enabled", ["expected true or false"]),
    ("number-for-string", "[controller]\nestimator = 3\n",
     "controller.estimator", ["expected a string"]),
    ("number-for-name", "[scenario]\nname = 3\n", "scenario.name", ["expected a string"]),
    ("array-for-number", "[driver]\ntorque = [1, 2]\n",
     "driver.torque", ["expected a number", "array"]),
    ("table-for-number", "[initial]\nva = {x = 1}\n", "initial.va", ["expected a number", "table"]),
    ("fraction-for-int", "[sensors]\nseed = 1.5\n",
     "sensors.seed", ["whole number", "4.0 is accepted"]),
    ("bool-for-int", "[sensors]\nencoder_counts = true\n",
     "sensors.encoder_counts", ["whole number"]),
    ("bool-for-slip", "[controller]\nslip_target = false\n",
     "controller.slip_target", ["a number or a string"]),
    # non-finite
    ("nan", "[controller]\neta = nan\n", "controller.eta", ["nan", "finite"]),
    ("inf", "[vehicle]\nmass = inf\n", "vehicle.mass", ["inf", "finite"]),
    ("minus-inf", "[terrain]\nc = -inf\n", "terrain.c", ["-inf", "finite"]),
    ("nan-slip", "[controller]\nslip_target = nan\n", "controller.slip_target", ["finite"]),
    ("nan-int", "[sensors]\nseed = nan\n", "sensors.seed", ["finite"]),
    # ranges: scenario
    ("dt-zero", "[scenario]\ndt = 0.0\n", "scenario.dt", [">= 1e-05", "<= 0.01"]),
    ("dt-large", "[scenario]\ndt = 0.02\ncontrol_rate = 50\n", "scenario.dt", ["<= 0.01"]),
    ("duration-zero", "[scenario]\nduration = 0\n", "scenario.duration", ["> 0"]),
    ("duration-huge", "[scenario]\nduration = 4000\n", "scenario.duration", ["<= 3600"]),
    ("duration-below-dt", "[scenario]\nduration = 0.0001\n",
     "scenario.duration", ["duration >= dt"]),
    ("rate-zero", "[scenario]\ncontrol_rate = 0\n", "scenario.control_rate", ["> 0"]),
    ("rate-not-whole", "[scenario]\ncontrol_rate = 300\n",
     "scenario.control_rate", ["whole number of steps", "333.333333333 Hz or 250 Hz"]),
    ("rate-below-step", "[scenario]\ncontrol_rate = 2000\n",
     "scenario.control_rate", ["at least one", "1000 Hz"]),
    ("rate-period-long", "[scenario]\nduration = 0.5\ncontrol_rate = 1\n",
     "scenario.control_rate", ["1/duration"]),
    ("empty-name", "[scenario]\nname = \" \"\n", "scenario.name", ["not empty"]),
    # ranges: vehicle
    ("mass", "[vehicle]\nmass = 0\n", "vehicle.mass", ["out of range", "> 0"]),
    ("r", "[vehicle]\nr = -0.2\n", "vehicle.r", ["> 0"]),
    ("jw", "[vehicle]\njw = 0\n", "vehicle.jw", ["> 0"]),
    ("track-width", "[vehicle]\ntrack_width = 0\n", "vehicle.track_width", ["> 0"]),
    ("tw0", "[vehicle]\ntw0 = -1\n", "vehicle.tw0", [">= 0"]),
    ("tw0-stiff", "[vehicle]\ntw0 = 1e8\n", "vehicle.tw0",
     ["1e+08 N m of sprocket friction", "1.59e+06 RK4 substeps per simulated second",
      "a smaller tw0"]),
    ("cd", "[vehicle]\ncd = -0.1\n", "vehicle.cd", [">= 0"]),
    ("road-wheels", "[vehicle]\nroad_wheels_per_side = 0\n",
     "vehicle.road_wheels_per_side", [">= 1"]),
    ("idler-radius", "[vehicle]\nidler_radius = 0\n", "vehicle.idler_radius", ["> 0"]),
    ("hull-mass", "[vehicle]\nhull_mass = -5\n", "vehicle.hull_mass", ["> 0"]),
    ("arm-angle", "[vehicle]\narm_ride_angle_deg = 90\n", "vehicle.arm_ride_angle_deg", ["< 90"]),
    ("torsion-damping", "[vehicle]\ntorsion_damping = -1\n", "vehicle.torsion_damping", [">= 0"]),
    # ranges: terrain
    ("c", "[terrain]\nc = -1\n", "terrain.c", [">= 0"]),
    ("phi-90", "[terrain]\nphi_deg = 90\n", "terrain.phi_deg", ["< 90"]),
    ("phi-negative", "[terrain]\nphi_deg = -1\n", "terrain.phi_deg", [">= 0"]),
    ("kr-zero", "[terrain]\nkr = 0\n", "terrain.kr", ["> 0 and <= 1"]),
    ("kr-above-one", "[terrain]\nkr = 1.5\n", "terrain.kr", ["<= 1"]),
    ("kw", "[terrain]\nkw = 0\n", "terrain.kw", ["> 0"]),
    ("n", "[terrain]\nn = 0\n", "terrain.n", ["> 0"]),
    ("kc", "[terrain]\nkc = -1\n", "terrain.kc", [">= 0"]),
    ("kphi", "[terrain]\nkphi = -1\n", "terrain.kphi", [">= 0"]),
    ("bekker-k", "[terrain]\nkc = 0\nkphi = 0\n", "terrain.kphi", ["kc/b + kphi > 0"]),
    ("depth", "[terrain]\ndepth = 0\n", "terrain.depth", ["> 0"]),
    # ranges: initial
    ("va", "[initial]\nva = -1\n", "initial.va", [">= 0"]),
    ("vt", "[initial]\nvt = -0.5\n", "initial.vt", [">= 0"]),
    ("torque-max", "[initial]\ntorque = -12000\n", "initial.torque", ["torque_max"]),
    # ranges: controller
    ("slip-one", "[controller]\nslip_target = 1.0\n",
     "controller.slip_target", ["(-1, 1)", "\"peak\""]),
    ("slip-minus-one", "[driver]\ntorque = -1\n[controller]\nslip_target = -1\n",
     "controller.slip_target", ["(-1, 1)"]),
    ("slip-word", "[controller]\nslip_target = \"max\"\n", "controller.slip_target", ["\"peak\""]),
    ("eta", "[controller]\neta = -1\n", "controller.eta", [">= 0"]),
    ("lam", "[controller]\nlam = -8\n", "controller.lam", [">= 0"]),
    ("phi0", "[controller]\nphi0 = -0.1\n", "controller.phi0", [">= 0"]),
    ("torque-max-zero", "[controller]\ntorque_max = 0\n", "controller.torque_max", ["> 0"]),
    ("torque-rate", "[controller]\ntorque_rate_max = 0\n", "controller.torque_rate_max", ["> 0"]),
    ("estimator", "[controller]\nestimator = \"modle\"\n",
     "controller.estimator", ["did you mean 'model'", "'acceleration'"]),
    # ranges: sensors
    ("encoder-counts", "[sensors]\nencoder_counts = 0\n", "sensors.encoder_counts", [">= 1"]),
    ("encoder-min-counts", "[sensors]\nencoder_min_counts = 0\n",
     "sensors.encoder_min_counts", [">= 1"]),
    ("encoder-window", "[sensors]\nencoder_max_window = 0\n",
     "sensors.encoder_max_window", ["> 0"]),
    ("radar-noise", "[sensors]\nradar_noise = -0.1\n", "sensors.radar_noise", [">= 0"]),
    ("radar-min-speed", "[sensors]\nradar_min_speed = -1\n", "sensors.radar_min_speed", [">= 0"]),
    ("accel-noise", "[sensors]\naccel_noise = -1\n", "sensors.accel_noise", [">= 0"]),
    # found by the mutation test: these overflowed a float (OverflowError, an infinite estimate)
    ("encoder-counts-huge", "[sensors]\nencoder_counts = 10_000_000_000\n",
     "sensors.encoder_counts", ["<= 1e+09"]),
    ("encoder-min-counts-huge", "[sensors]\nencoder_min_counts = 10_000_000_000\n",
     "sensors.encoder_min_counts", ["<= 1e+09"]),
    ("accel-noise-huge", "[sensors]\naccel_noise = 4e156\n", "sensors.accel_noise",
     ["<= 1000 m/s^2"]),
    ("accel-bias-huge", "[sensors]\naccel_bias = -1e4\n", "sensors.accel_bias",
     [">= -1000", "<= 1000 m/s^2"]),
    ("radar-noise-huge", "[sensors]\nradar_noise = 1.5e155\n", "sensors.radar_noise",
     ["<= 100 m/s"]),
    ("initial-speed-huge", "[initial]\nvt = 9e307\n", "initial.vt", ["<= 100 m/s"]),
    # the weight itself overflows (before, the stiffness it makes was blamed on jw)
    ("mass-huge", "[vehicle]\nmass = 1.7e308\n", "vehicle.mass",
     ["makes the weight M g non-finite"]),
    # finite keys whose products are not: the plants would divide inf by inf at rest
    ("drag-huge", "[vehicle]\ncd = 1e300\n", "vehicle.cd", ["<= 10"]),
    ("front-huge", "[vehicle]\nfrontal_area = 1e308\n", "vehicle.frontal_area", ["<= 100 m^2"]),
    ("width-huge", "[vehicle]\ntrack_width = 1e307\n", "vehicle.track_width", ["<= 10 m"]),
    ("length-huge", "[vehicle]\ntrack_length = 1e308\n", "vehicle.track_length", ["<= 50 m"]),
    ("cohesion-huge", "[terrain]\nc = 1e308\n", "terrain.c",
     ["the cohesion's share of the traction A c non-finite"]),
    ("shear-tiny", "[terrain]\nkw = 1e-320\n", "terrain.kw",
     ["the traction's slope L / Kw non-finite"]),
    ("bekker-huge", "[terrain]\nkc = 1e308\n", "terrain.kc",
     ["the compaction resistance (of Bekker's kc, kphi and n) non-finite"]),
    ("radius-tiny", "[vehicle]\nr = 5e-324\n", "vehicle.r",
     ["r / Jw = 0", "positive and finite"]),
    ("seed", "[sensors]\nseed = -1\n", "sensors.seed", [">= 0"]),
    ("encoder-min-window", "[sensors]\nencoder_min_window = 0\n",
     "sensors.encoder_min_window", ["> 0"]),
    ("encoder-windows", "[sensors]\nencoder_min_window = 0.2\nencoder_max_window = 0.1\n",
     "sensors.encoder_min_window", ["encoder_min_window <= encoder_max_window"]),
    ("speed-filter", "[sensors]\nspeed_filter_time = 0\n", "sensors.speed_filter_time", ["> 0"]),
    # ranges: bullet
    ("solver-iterations", "[bullet]\nsolver_iterations = 0\n",
     "bullet.solver_iterations", [">= 1"]),
    ("gear-error", "[bullet]\ngear_error_max = 0\n", "bullet.gear_error_max", ["> 0"]),
    ("relaxation", "[bullet]\nrelaxation_length = -1\n", "bullet.relaxation_length", ["> 0"]),
    ("track-shear", "[bullet]\ntrack_shear = \"histroy\"\n",
     "bullet.track_shear", ["did you mean 'history'", "'relaxation'"]),
    ("lateral-friction", "[bullet]\nlateral_friction = -0.1\n",
     "bullet.lateral_friction", [">= 0"]),
    ("settle-time", "[bullet]\nsettle_time = -1\n", "bullet.settle_time", [">= 0"]),
    ("settle-time-long", "[bullet]\nsettle_time = 3e6\n", "bullet.settle_time", ["<= 10 s"]),
    ("low-speed-damping", "[bullet]\nlow_speed_damping_speed = -5\n",
     "bullet.low_speed_damping_speed", ["> 0"]),
    # runs that would never end, or never fit in memory
    ("dt-tiny", "[scenario]\ndt = 1e-300\n", "scenario.dt", [">= 1e-05"]),
    ("physics-steps", "[scenario]\nduration = 3600\ndt = 1e-5\ncontrol_rate = 1e5\n",
     "scenario.duration", ["3.6e+08 physics steps", "at most 3.6e+07"]),
    ("ticks", "[scenario]\nduration = 3600\ndt = 1e-4\ncontrol_rate = 1e4\n",
     "scenario.control_rate", ["3.6e+07 control ticks", "at most 3.6e+06"]),
    ("stiff-track", "[vehicle]\njw = 1e-4\n", "vehicle.jw",
     ["1.06e+09 RK4 substeps per simulated second", "at most 1e+06", "a larger jw"]),
    ("stiff-hull", "[vehicle]\nmass = 1e-3\n", "vehicle.mass",
     ["RK4 substeps per simulated second", "a larger mass"]),
    ("road-wheels", "[vehicle]\nroad_wheels_per_side = 100000\n",
     "vehicle.road_wheels_per_side", ["<= 20"]),
    # the name becomes the results folder
    ("name-path", "[scenario]\nname = \"../../elsewhere\"\n", "scenario.name",
     ["a plain name", "no '/'"]),
    ("name-dots", "[scenario]\nname = \"..\"\n", "scenario.name", ["not '.' or '..'"]),
    ("name-control", "[scenario]\nname = \"a\\nb\"\n", "scenario.name", ["control characters"]),
    ("position-length", "[bullet]\nspeed_sensor_position = [1, 2]\n",
     "bullet.speed_sensor_position", ["expected an array of 3 numbers", "array of 2 items"]),
    ("position-item", "[bullet]\naccelerometer_position = [0, \"a\", 0]\n",
     "bullet.accelerometer_position", ["item 2", "expected a number"]),
    ("position-nan", "[bullet]\naccelerometer_position = [0, 0, nan]\n",
     "bullet.accelerometer_position", ["item 3", "finite"]),
    ("position-scalar", "[bullet]\naccelerometer_position = 1.0\n",
     "bullet.accelerometer_position", ["expected an array of 3 numbers"]),
    # consistency
    ("slip-sign-drive", "[driver]\ntorque = 10000\n[controller]\nslip_target = -0.2\n",
     "controller.slip_target", ["slip_target > 0"]),
    ("slip-sign-drive-zero", "[controller]\nslip_target = 0\n",
     "controller.slip_target", ["slip_target > 0"]),
    ("slip-sign-brake", "[driver]\ntorque = -10000\n[controller]\nslip_target = 0.2\n",
     "controller.slip_target", ["slip_target < 0"]),
    # presets
    ("vehicle-preset", "[vehicle]\npreset = \"m114\"\n",
     "vehicle.preset", ["did you mean 'm113'", "one of 'm113'"]),
    ("terrain-preset", "[terrain]\npreset = \"ice\"\n",
     "terrain.preset", ["'frozen_snow'", "'snow_literature'"]),
    ("preset-not-string", "[terrain]\npreset = 1\n", "terrain.preset", ["expected a string"]),
    # later demands
    ("steps-other-side", "[driver]\nsteps = [[1.0, -100.0]]\n", "driver.steps",
     ["step 1 (at 1 s): -100 N m", ">= 0 (the run drives)"]),
    ("steps-brake-other-side", "[driver]\ntorque = -5000\nsteps = [[1.0, 200.0]]\n",
     "driver.steps", ["<= 0 (the run brakes)", "driver.torque = -5000"]),
    ("steps-backwards", "[driver]\nsteps = [[2.0, 1.0], [1.0, 2.0]]\n", "driver.steps",
     ["step 2 is at 1 s, not after step 1's 2 s", "times >= 0 s, each after the one before"]),
    ("steps-negative-time", "[driver]\nsteps = [[-1.0, 1.0]]\n", "driver.steps",
     ["step 1 is at -1 s; allowed: times >= 0 s"]),
    ("steps-not-pairs", "[driver]\nsteps = [1.0, 2.0]\n", "driver.steps",
     ["expected an array of 2 numbers"]),
    # the last row's command is never applied: a step there changes that row's metrics alone
    ("steps-at-the-end", "[scenario]\nduration = 2\n[driver]\nsteps = [[2.0, 1.0]]\n",
     "driver.steps", ["step 1 is at 2 s, after the last torque the run applies (at 1.999 s",
                      "allowed: times up to 1.999 s"]),
    ("steps-after-the-end", "[scenario]\nduration = 2\n[driver]\nsteps = [[9.0, 1.0]]\n",
     "driver.steps", ["step 1 is at 9 s"]),
    # a start at 0 that steps up drives: the target's sign is checked against the step
    ("slip-sign-drive-by-step", ("[driver]\ntorque = 0\nsteps = [[0.5, 10000.0]]\n"
                                 "[controller]\nslip_target = -0.2\n"), "controller.slip_target",
     ["contradicts the driving demand driver.steps step 1 = 10000 > 0"]),
]


def test_a_key_above_every_table_is_said_as_such(tmp_path) -> None:
    """``duration = 2`` before ``[scenario]``: TOML reads it as a top-level key; it was called
    an unknown table ``[duration]``."""
    for text, words in (("duration = 2\n[scenario]\n",
                         "keys go in a table: [scenario] has duration"),
                        ("x = 1\n", "keys go in a table (scenario, vehicle,")):
        path = write(tmp_path, text)
        with pytest.raises(ScenarioError) as info:
            load_scenario(path)
        message = str(info.value)
        assert message.startswith(f"{path}: {text.split()[0]}: a key outside any table")
        assert words in message and "unknown table" not in message


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [case[1:] for case in ERROR_CASES],
    ids=[case[0] for case in ERROR_CASES],
)
def test_error_message(tmp_path, text, key, words):
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    message = str(err)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert err.path == str(path)
    assert err.key == key
    table, _, name = key.partition(".")
    assert (f"[{table}] {name}:" if name else f"[{table}]:") in message
    for word in words:
        assert word in message, (word, message)


def test_the_control_rates_a_message_suggests_are_accepted(tmp_path):
    """The suggested rates are quoted to enough digits to be whole numbers of steps."""
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, "[scenario]\ncontrol_rate = 333.333\n"))
    message = str(info.value)
    assert "333.333 Hz gives" in message
    suggested = re.findall(r"([0-9.]+) Hz", message.split("e.g.")[1])
    assert suggested == ["333.333333333", "250"]
    for rate in suggested:
        scenario = load_scenario(write(tmp_path, f"[scenario]\ncontrol_rate = {rate}\n"))
        assert scenario.run.steps_per_tick in (3, 4)


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (None, ["file not found"]),
        ("dir", ["cannot read", "directory"]),
        (b"[controller]\neta = \n", ["not valid TOML", "line 2"]),
        (b"[scenario]\nname = 'x'\nname = 'y'\n", ["not valid TOML", "line 3"]),
        (b"[scenario]\ndescription = '\xff'\n", ["UTF-8"]),
    ],
    ids=["missing", "directory", "bad-toml", "duplicate-key", "not-utf8"],
)
def test_file_level_error(tmp_path, content, words):
    path = tmp_path / "broken.toml"
    if content == "dir":
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert info.value.key is None
    for word in words:
        assert word in message, (word, message)


def test_path_open_refuses():
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario("bad\x00name.toml")


def test_message_names_the_file_as_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write(tmp_path, "[controller]\neta = -1\n", "rel.toml")
    with pytest.raises(ScenarioError, match=r"^rel\.toml: \[controller\] eta: "):
        load_scenario("rel.toml")


def test_did_you_mean_eta():
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict({"controller": {"etta": 1}}, "sweep.toml")
    assert "did you mean 'eta'?" in str(info.value)
    assert info.value.key == "controller.etta"


def test_odd_keys_stay_on_one_line():
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict({"controller": {"a\nb": 1}})
    assert "\n" not in str(info.value)
    with pytest.raises(ScenarioError, match="not a string"):
        scenario_from_dict({"controller": {5: 1}})
    with pytest.raises(ScenarioError, match="expected tables"):
        scenario_from_dict([1, 2])  # type: ignore[arg-type]


def test_huge_integers():
    with pytest.raises(ScenarioError, match="too large"):
        scenario_from_dict({"vehicle": {"mass": 10**400}})
    # Beyond Python's int-to-str limit (4300 digits): the message must still be built.
    with pytest.raises(ScenarioError, match="bits"):
        scenario_from_dict({"vehicle": {"mass": 10**5000}})
    with pytest.raises(ScenarioError, match="not a string"):
        scenario_from_dict({10**5000: {}})


# --------------------------------------------------------------------------------------------
# Finding and listing
# --------------------------------------------------------------------------------------------


def test_find_scenario_by_name():
    assert find_scenario("accel_frozen_snow").resolve() == SCENARIO_DIR / "accel_frozen_snow.toml"
    with_suffix = find_scenario("brake_frozen_snow.toml")
    assert with_suffix.resolve() == SCENARIO_DIR / "brake_frozen_snow.toml"


def test_find_scenario_by_path(tmp_path):
    path = write(tmp_path, "", "elsewhere.toml")
    assert find_scenario(str(path)) == path


def test_find_scenario_prefers_working_directory(tmp_path, monkeypatch):
    (tmp_path / "scenarios").mkdir()
    local = write(tmp_path / "scenarios", "", "accel_frozen_snow.toml")
    monkeypatch.chdir(tmp_path)
    assert find_scenario("accel_frozen_snow").resolve() == local.resolve()
    # A name only shipped is still found.
    assert find_scenario("brake_frozen_snow").resolve() == SCENARIO_DIR / "brake_frozen_snow.toml"


def test_find_scenario_unknown(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError) as info:
        find_scenario("accel_frozen_snw")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("accel_frozen_snw: ")
    assert "did you mean 'accel_frozen_snow'?" in message
    for name in SHIPPED:
        assert name in message
    with pytest.raises(ScenarioError, match="available: accel_frozen_snow"):
        find_scenario("xyzzy")


def test_list_scenarios():
    listing = list_scenarios()[SCENARIO_DIR]
    assert listing == sorted(listing)
    names = [name for name, _ in listing]
    assert set(SHIPPED) <= set(names)
    descriptions = dict(listing)
    expected = parsed("brake_frozen_snow")["scenario"]["description"]
    assert descriptions["brake_frozen_snow"] == expected


# --------------------------------------------------------------------------------------------
# Overrides
# --------------------------------------------------------------------------------------------


def test_apply_overrides_sets_nested_values_without_touching_input():
    data = parsed("accel_frozen_snow")
    before = copy.deepcopy(data)
    out = apply_overrides(data, {"controller.eta": 8000.0, "bullet.solver_iterations": 20})
    assert data == before
    assert out["controller"]["eta"] == 8000.0
    assert out["bullet"] == {"solver_iterations": 20}
    assert out["controller"]["lam"] == data["controller"]["lam"]
    out["scenario"]["name"] = "changed"
    assert data["scenario"]["name"] == "accel_frozen_snow"  # a deep copy
    s = scenario_from_dict(out, "accel_frozen_snow.toml")
    assert s.controller.eta == 8000.0 and s.bullet.solver_iterations == 20


def test_read_override_validate_like_the_command_line(tmp_path):
    path = find_scenario("brake_frozen_snow")
    data = apply_overrides(read_scenario_dict(path), {"controller.eta": 8000.0})
    s = scenario_from_dict(data, str(path))
    assert s.name == "brake_frozen_snow" and s.source == str(path)
    assert s.controller.eta == 8000.0 and s.controller.slip_target == -0.2
    with pytest.raises(ScenarioError, match=r"broken\.toml: not valid TOML"):
        read_scenario_dict(write(tmp_path, "[a\n", "broken.toml"))


def test_overrides_are_validated_afterwards():
    out = apply_overrides(parsed("accel_frozen_snow"), {"controller.eta": -1.0})
    with pytest.raises(ScenarioError, match=r"\[controller\] eta: .*>= 0"):
        scenario_from_dict(out, "sweep")


@pytest.mark.parametrize("key", ["eta", "controller.", ".eta", "a.b.c"])
def test_apply_overrides_bad_key(key):
    with pytest.raises(ScenarioError, match="table.key"):
        apply_overrides({}, {key: 1})


def test_apply_overrides_through_a_non_table():
    with pytest.raises(ScenarioError, match="cannot set"):
        apply_overrides({"controller": 5}, {"controller.eta": 1})


# --------------------------------------------------------------------------------------------
# Property: random damage gives a Scenario or a ScenarioError, never another exception
# --------------------------------------------------------------------------------------------

SHIPPED_DATA = {name: parsed(name) for name in SHIPPED}

# Values that are often valid, so that accepted mutations are common too.
PLAUSIBLE = st.sampled_from(
    [0, 1, 2, 0.001, 0.0005, 0.2, -0.2, 0.5, 500.0, 1000.0, 1e4, 15.0, "peak", "model",
     "acceleration", "m113", "snow_literature", "frozen_snow", True, False]
)
RANDOM_VALUE = st.one_of(
    PLAUSIBLE,
    st.text(max_size=8),
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 1e308, -1e308, 5e-324, 0.0, -0.0]),
    st.none(),
    st.lists(st.integers(), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)
TABLE_NAME = st.one_of(st.sampled_from(list(TABLE_CLASSES)), st.text(max_size=8))


def mutate(data: dict, draw) -> None:
    """One random change of ``data``, in place."""
    tables = sorted(data)
    kinds = ["delete-key", "delete-table", "add-key", "replace", "set-known", "rename-table",
             "replace-table"]
    kind = draw(st.sampled_from(kinds))
    if not tables:
        kind = "set-known"
    if kind == "set-known":
        table = draw(st.sampled_from(list(TABLE_CLASSES)))
        node = data.setdefault(table, {})
        if isinstance(node, dict):
            node[draw(st.sampled_from(table_keys(table)))] = draw(RANDOM_VALUE)
        return
    table = draw(st.sampled_from(tables))
    node = data[table]
    if kind == "delete-table":
        del data[table]
    elif kind == "rename-table":
        data[draw(TABLE_NAME)] = data.pop(table)
    elif kind == "replace-table":
        data[table] = draw(RANDOM_VALUE)
    elif not isinstance(node, dict):
        return
    elif kind == "add-key":
        node[draw(st.text(max_size=10))] = draw(RANDOM_VALUE)
    elif node:
        key = draw(st.sampled_from(sorted(node)))
        if kind == "delete-key":
            del node[key]
        else:
            node[key] = draw(RANDOM_VALUE)


def all_fields_typed_and_finite(obj) -> None:
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:  # an optional table left out (terrain_change)
            assert type(None) in typing.get_args(hints[f.name]), f.name
            continue
        if dataclasses.is_dataclass(value):
            all_fields_typed_and_finite(value)
            continue
        hint = hints[f.name]
        if hint is float:
            assert type(value) is float and math.isfinite(value), (f.name, value)
        elif hint is int:
            assert type(value) is int, (f.name, value)
        elif hint is bool:
            assert type(value) is bool, (f.name, value)
        elif hint is str:
            assert type(value) is str, (f.name, value)
        elif typing.get_origin(hint) is tuple:  # a position: finite floats
            assert type(value) is tuple, (f.name, value)
            assert all(type(v) is float and math.isfinite(v) for v in value), (f.name, value)
        else:  # slip_target: float | str
            assert value == "peak" or (type(value) is float and -1 < value < 1), (f.name, value)


# Cases per run: the profile of conftest.py (300 the same each run, or 6 000 new ones).
@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(SHIPPED), n_mutations=st.integers(1, 4), data=st.data())
def test_random_mutations_never_crash(name, n_mutations, data):
    scenario_dict = copy.deepcopy(SHIPPED_DATA[name])
    for _ in range(n_mutations):
        mutate(scenario_dict, data.draw)
    try:
        scenario = scenario_from_dict(scenario_dict, f"{name}.toml")
    except ScenarioError as err:
        event("refused")  # shown by --hypothesis-show-statistics: both outcomes must be common
        assert "\n" not in str(err)
        assert str(err).startswith(f"{name}.toml: ")
        return
    event("accepted")
    run = scenario.run
    assert 0 < run.dt <= 0.01 and 0 < run.duration <= 3600
    steps = 1.0 / (run.control_rate * run.dt)
    assert run.steps_per_tick >= 1
    assert abs(steps - run.steps_per_tick) <= 1e-9 * steps
    assert abs(scenario.initial.torque) <= scenario.controller.torque_max
    all_fields_typed_and_finite(scenario)
    # what a run writes as its scenario.toml gives the same scenario back
    assert reloaded(scenario) == scenario
    # ...and an accepted scenario runs: a few control periods on the paper's model end as
    # completed, stopped, rolled back or (cleanly) diverged, never with another exception.
    from stctv_bullet.loop import run_closed_loop
    from stctv_bullet.plants.analytic import AnalyticPlant

    short = dataclasses.replace(scenario, run=dataclasses.replace(
        run, duration=min(run.duration, 20 * run.control_period)))
    result = run_closed_loop(short, AnalyticPlant(short), "analytic")
    assert result.status in ("completed", "stopped", "rolled_back", "diverged"), result.status
    assert len(result.trajectory) >= 1
    if result.status != "diverged":
        # the loop guards the true speeds; the estimates, commands and forces must follow
        assert np.all(np.isfinite(result.trajectory.data))


def test_an_encoder_window_too_long_to_hold_is_refused(tmp_path) -> None:
    """Found by the mutation test: encoder_max_window = 1.2e107 s was accepted, and the
    encoder's ring of one count per control period could not be allocated."""
    with pytest.raises(ScenarioError, match=r"sensors\] encoder_max_window.*<= 10"):
        load_scenario(write(tmp_path, "[sensors]\nencoder_max_window = 1.2e107\n"))
    assert load_scenario(write(tmp_path, "[sensors]\nencoder_max_window = 10\n"))


@pytest.mark.parametrize("table, preset",
                         [("terrain", name) for name in sorted(params.TERRAIN_PRESETS)]
                         + [("vehicle", name) for name in sorted(params.VEHICLE_PRESETS)])
def test_every_preset_passes_the_checks_a_run_makes(table: str, preset: str) -> None:
    """A scenario's file keys are checked as it loads; a preset's own numbers only by the
    check every run makes. A preset out of range (a new one with c < 0) would stop every run
    of it: it must pass here first."""
    check_scenario(scenario_from_dict({table: {"preset": preset}}, "<test>"))


@pytest.mark.parametrize("preset", sorted(params.TERRAIN_PRESETS))
@pytest.mark.parametrize("dt", [0.01, 0.005, 0.001, 1e-5])
def test_the_stiffness_limit_refuses_no_preset_at_any_allowed_step(preset: str, dt: float) -> None:
    """The limit is on substeps per simulated second, which hardly depends on dt: a shipped
    terrain must run at every allowed step (a limit per step refused snow_literature above
    5 ms)."""
    from stctv_bullet.plants.analytic import substeps_at_rest
    from stctv_bullet.scenario import MAX_SUBSTEPS_PER_SECOND

    scenario = scenario_from_dict({"terrain": {"preset": preset},
                                   "scenario": {"dt": dt, "control_rate": 1.0 / dt}}, "<test>")
    assert scenario.terrain == params.TERRAIN_PRESETS[preset] and scenario.run.dt == dt
    # scenario_from_dict refuses past the limit; what is left to show is the margin: the
    # M113 needs 2 000 a second on frozen snow and 20 000 on snow_literature (README) at any
    # step, 2 % of the limit at most, and the count of a step rounds up by one substep at most
    per_second = substeps_at_rest(scenario.vehicle, scenario.terrain, dt) / dt
    assert per_second <= 0.02 * MAX_SUBSTEPS_PER_SECOND + 1.0 / dt


@pytest.mark.parametrize("dt, rate, tick, expected", [
    (0.001, 1000.0, 9, 0.009),
    (0.0005, 1000.0, 9, 0.009),
    (0.003, 1000.0 / 3.0, 7, 0.021),
    (1e-05, 1000.0, 4379, 4.379),
    (0.001, 500.0, 3, 0.006),
])
def test_tick_times_are_the_decimals_they_stand_for(dt: float, rate: float, tick: int,
                                                    expected: float) -> None:
    """``tick steps dt`` rounded once from dt's decimal text (9 * 0.001 is
    0.009000000000000001), and never more than a rounding from ``tick * control_period``."""
    run = params.RunParams(duration=10.0, dt=dt, control_rate=rate)
    assert run.tick_time(tick) == expected
    for k in range(run.ticks + 1):
        assert abs(run.tick_time(k) - k * run.control_period) <= math.ulp(k * run.control_period)


# --------------------------------------------------------------------------------------------
# A scenario written out (a run's scenario.toml) and a scenario changed in Python
# --------------------------------------------------------------------------------------------


def reloaded(scenario: Scenario, header: str = "") -> Scenario:
    """``scenario`` written as a file and read back, with its own source (the one field a file
    cannot carry: it is the file)."""
    back = scenario_from_dict(tomllib.loads(scenario_toml(scenario, header)), scenario.source)
    return back


def test_later_demands_are_written_and_read_back() -> None:
    scenario = scenario_from_dict({"driver": {"torque": 3000.0,
                                              "steps": [[1.0, 10000], [2.5, 4000.0]]}})
    assert scenario.driver.steps == ((1.0, 10000.0), (2.5, 4000.0))
    assert reloaded(scenario) == scenario
    assert [scenario.driver.torque_at(t) for t in (0.0, 0.999, 1.0, 2.4, 2.5, 9.0)] == [
        3000.0, 3000.0, 10000.0, 10000.0, 4000.0, 4000.0]


def test_a_step_at_the_last_applied_torque_and_a_coast_load() -> None:
    """The step bound is the last row whose command is applied, not one period short of it;
    a run with no demand off zero (a coast) has no side for its target to contradict."""
    from stctv_bullet.scenario import check_scenario

    check_scenario(scenario_from_dict({"scenario": {"duration": 2.0},
                                       "driver": {"steps": [[1.999, 1.0]]}}))
    check_scenario(scenario_from_dict({"driver": {"torque": 0.0, "steps": [[1.0, 0.0]]},
                                       "controller": {"slip_target": -0.2}}))


@pytest.mark.parametrize("name", SHIPPED)
def test_a_written_scenario_reads_back_equal_with_every_key(name: str) -> None:
    scenario = load_scenario(find_scenario(name))
    assert reloaded(scenario, "a header\nof two lines") == scenario
    # every key of every table is written, so that the file does not lean on the defaults
    tables = scenario_tables(scenario)
    for table, cls in TABLE_CLASSES.items():
        if table in tables:
            assert {f.name for f in dataclasses.fields(cls)} <= set(tables[table]), table
    assert tables["terrain"]["preset"] == "frozen_snow" and tables["vehicle"]["preset"] == "m113"
    assert "terrain_change" not in tables


def test_a_written_scenario_keeps_a_second_ground_a_slope_and_every_kind_of_value() -> None:
    base = load_scenario(find_scenario("accel_frozen_snow"))
    data = apply_overrides(read_scenario_dict(find_scenario("accel_frozen_snow")), {
        "terrain.grade_deg": 4.0, "terrain_change.distance": 3.0,
        "terrain_change.preset": "snow_literature", "terrain_change.depth": 0.3,
        "controller.slip_target": "peak", "controller.per_side": True, "sensors.seed": 7,
        "bullet.speed_sensor_position": [2.0, -0.1, 0.5], "scenario.dt": 1e-5,
        "scenario.control_rate": 500.0, "initial.va": 1 / 3})
    scenario = scenario_from_dict(data, base.source)
    back = reloaded(scenario)
    assert back == scenario
    assert back.terrain_change.terrain.depth == 0.3 and back.terrain_change.preset == \
        "snow_literature" and back.terrain_change.terrain.grade_deg == 4.0
    assert back.initial.va == 1 / 3  # the shortest repr reads back to the same bits


@settings(deadline=None, max_examples=100)
@given(text=st.text(max_size=40))
def test_any_description_reads_back(text: str) -> None:
    """Quotes, backslashes, control characters, tabs, line breaks and characters outside the
    basic plane in the free text are escaped as TOML's basic strings need."""
    scenario = dataclasses.replace(load_scenario(find_scenario("accel_frozen_snow")),
                                   description=text)
    assert reloaded(scenario).description == text


def test_a_ground_named_in_python_is_written_by_its_values() -> None:
    """A preset name of one's own is no preset a file can name: the values are all there."""
    scenario = load_scenario(find_scenario("accel_frozen_snow"))
    own = dataclasses.replace(scenario.terrain, kw=0.1)
    scenario = dataclasses.replace(scenario, terrain=own, terrain_preset="my_snow")
    assert "preset" not in scenario_tables(scenario)["terrain"]
    back = reloaded(scenario)
    assert back.terrain == own and back.terrain_preset == "frozen_snow"
    check_scenario(scenario)  # a name of one's own is not refused


@pytest.mark.parametrize("change, key, allowed", [
    ({"terrain": {"phi_deg": 95.0}}, "[terrain] phi_deg", ">= 0 and < 90 deg"),
    ({"terrain": {"kr": 0.0}}, "[terrain] kr", "> 0 and <= 1"),
    ({"terrain": {"c": math.nan}}, "[terrain] c", "a finite number"),
    ({"run": {"control_rate": 333.0}}, "[scenario] control_rate", "a whole number of steps"),
    ({"controller": {"slip_target": 1.5}}, "[controller] slip_target", "(-1, 1)"),
    ({"sensors": {"seed": 2.5}}, "[sensors] seed", "a whole number"),
    ({"controller": {"estimator": "mdoel"}}, "[controller] estimator", "did you mean 'model'"),
])
def test_a_scenario_changed_in_python_is_checked_as_a_file_is(change, key, allowed) -> None:
    """``dataclasses.replace`` skips the file's checks; before this check a shearing angle of
    95 deg ran to the end and a kr of 0 stopped on a ZeroDivisionError."""
    scenario = load_scenario(find_scenario("accel_frozen_snow"))
    (field, values), = change.items()
    bad = dataclasses.replace(scenario, **{field: dataclasses.replace(
        getattr(scenario, field), **values)})
    with pytest.raises(ScenarioError) as caught:
        check_scenario(bad)
    message = str(caught.value)
    assert message.startswith("scenario 'accel_frozen_snow' (from ") and f"{key}: " in message
    assert allowed in message and "\n" not in message


def test_numpy_numbers_in_python_are_numbers() -> None:
    """A sweep made with np.linspace or np.arange hands numpy scalars to the fields."""
    scenario = load_scenario(find_scenario("accel_frozen_snow"))
    scenario = dataclasses.replace(
        scenario, controller=dataclasses.replace(scenario.controller, eta=np.float64(8000.0)),
        sensors=dataclasses.replace(scenario.sensors, seed=np.int64(3)))
    check_scenario(scenario)
    back = reloaded(scenario)
    assert back.controller.eta == 8000.0 and type(back.sensors.seed) is int and \
        back.sensors.seed == 3


def test_every_runner_checks_a_scenario_changed_in_python() -> None:
    from stctv_bullet.batch import run_batch
    from stctv_bullet.loop import run_closed_loop
    from stctv_bullet.plants.analytic import AnalyticPlant
    from stctv_bullet.runner import run_scenario

    scenario = load_scenario(find_scenario("accel_frozen_snow"))
    bad = dataclasses.replace(scenario, terrain=dataclasses.replace(scenario.terrain,
                                                                    phi_deg=95.0))
    with pytest.raises(ScenarioError, match=r"\[terrain\] phi_deg"):
        run_scenario(bad, "analytic")
    with pytest.raises(ScenarioError, match=r"\[terrain\] phi_deg"):
        run_closed_loop(bad, AnalyticPlant(scenario), "analytic")
    # in a batch, the first scenario with a bad value is named, before anything runs
    fine = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration=0.01))
    with pytest.raises(ScenarioError, match=r"^scenario 'second' .*\[terrain\] phi_deg"):
        run_batch([fine, dataclasses.replace(bad, name="second")])


def test_the_checks_of_a_batch_tell_values_apart_by_their_type() -> None:
    """Each distinct table is checked once, and distinct means by value and type: an eta of
    True after one of 1.0 (which compare equal) is still refused, and a list or an array for
    a position (no hash key) is checked, read back and run like the tuple a file gives."""
    from stctv_bullet.runner import run_scenario

    scenario = load_scenario(find_scenario("accel_frozen_snow"))
    one = dataclasses.replace(scenario, controller=dataclasses.replace(scenario.controller,
                                                                       eta=1.0))
    true = dataclasses.replace(scenario, controller=dataclasses.replace(scenario.controller,
                                                                        eta=True))
    with pytest.raises(ScenarioError, match=r"\[controller\] eta: expected a number"):
        check_scenarios([one, true])
    short = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration=0.05))
    for position in ([2.0, -0.1, 0.5], np.array([2.0, -0.1, 0.5])):
        moved = dataclasses.replace(short, bullet=dataclasses.replace(
            scenario.bullet, speed_sensor_position=position))
        check_scenarios([moved, moved])
        assert reloaded(moved).bullet.speed_sensor_position == (2.0, -0.1, 0.5)
        assert run_scenario(moved, "analytic").status == "completed"


@pytest.mark.parametrize("table, values, says", [
    ("sensors", {"seed": 2.0}, "[sensors] seed: expected a whole number, got the float 2.0"),
    ("scenario", {"description": "bad \ud800"}, "an unpaired surrogate at character 4"),
])
def test_a_value_from_python_the_run_could_not_use_is_refused(table, values, says) -> None:
    """A whole float for an int field passes a file's check (the loader converts it) but
    would reach the run as a float (the seed's generator stopped on a TypeError); text with
    an unpaired surrogate no file can hold (the run stopped half-written on its summary)."""
    scenario = load_scenario(find_scenario("accel_frozen_snow"))
    if table == "scenario":
        bad = dataclasses.replace(scenario, **values)
    else:
        bad = dataclasses.replace(scenario, sensors=dataclasses.replace(scenario.sensors,
                                                                        **values))
    with pytest.raises(ScenarioError) as caught:
        check_scenario(bad)
    assert says in str(caught.value)
    if table == "sensors":  # in a file, 2.0 is a seed of 2
        data = apply_overrides(read_scenario_dict(find_scenario("accel_frozen_snow")),
                               {"sensors.seed": 2.0})
        assert scenario_from_dict(data).sensors.seed == 2


def test_a_second_ground_of_another_slope_is_refused_from_python() -> None:
    """A file cannot give one (the key is refused); from Python it would read back on
    [terrain]'s slope, which is the slope the plants use."""
    scenario = load_scenario(find_scenario("accel_frozen_snow"))
    tilted = dataclasses.replace(scenario.terrain, grade_deg=5.0)
    bad = dataclasses.replace(scenario, terrain_change=params.TerrainChange(3.0, tilted))
    with pytest.raises(ScenarioError, match=r"\[terrain_change\] grade_deg: the new ground's "
                                            r"grade_deg = 5.0 differs from \[terrain\]'s 0.0"):
        check_scenario(bad)


def test_the_keys_said_to_change_nothing_change_nothing_the_vehicle_does() -> None:
    """What the note on an unread --set says is true: with ideal sensors each noise key, and
    without traction control each of the law's keys, leaves the speeds, the torque and the
    distance the same bits (a batch of 0.5 s runs, each lane as its single run), while the
    same key changes them with realistic sensors or with the controller on, on a run where
    it acts (brake_release_speed on a stop from 3 m/s, grade_known on a 10 % grade, phi0 with a
    layer thin enough to matter, eta = 0.01 m/s^2); and the
    two keys the note leaves out (the filter's time with ideal sensors, the actuator's rate
    without traction control) change them there. per_side is the exception that cannot be
    shown here: on the analytic plant both tracks are one, on or off."""
    from conftest import shipped

    from stctv_bullet.batch import run_batch
    from stctv_bullet.scenario import IDEAL_SENSORS_UNREAD, LAW_KEYS, unread_in_scenario

    replace = dataclasses.replace
    other = {"seed": 7, "encoder_counts": 512, "encoder_min_window": 0.002,
             "encoder_min_counts": 3, "encoder_max_window": 0.011, "radar_noise": 0.3,
             "radar_min_speed": 0.5, "accel_noise": 0.3, "accel_bias": 0.2,
             "speed_filter_time": 0.3,
             "slip_target": 0.1, "eta": 0.01, "lam": 2.0, "phi0": 1.0, "estimator": "model",
             "brake_release_speed": 2.0, "per_side": True, "grade_known": False,
             "torque_rate_max": 1000.0}

    def short(scenario: Scenario) -> Scenario:
        return replace(scenario, run=replace(scenario.run, duration=0.5))

    drive = short(shipped("accel_frozen_snow"))
    brake = short(shipped("brake_frozen_snow"))
    brake = replace(brake, initial=replace(brake.initial, va=3.0, vt=3.0))
    graded = replace(drive, terrain=replace(drive.terrain, grade_deg=5.71))
    thin = replace(drive, controller=replace(drive.controller, eta=0.01))  # phi0 then acts
    cases = []  # (scenario, table, key, whether the key should change the run)
    for name in (*IDEAL_SENSORS_UNREAD, "speed_filter_time"):
        ideal = replace(drive, sensors=replace(drive.sensors, ideal=True))
        cases += [(drive, "sensors", name, True), (ideal, "sensors", name, None)]
    for name in (*LAW_KEYS, "torque_rate_max"):
        on = {"brake_release_speed": brake, "grade_known": graded, "phi0": thin}.get(name, drive)
        off = replace(on, controller=replace(on.controller, enabled=False))
        cases += [(on, "controller", name, name != "per_side"), (off, "controller", name, None)]
    runs = []
    for base, table, name, _ in cases:
        runs += [base, replace(base, **{table: replace(getattr(base, table),
                                                       **{name: other[name]})})]
    result = run_batch(runs, trajectories=["va", "vt", "torque", "distance"])
    for k, (base, table, name, changes) in enumerate(cases):
        first, second = result.trajectory(2 * k), result.trajectory(2 * k + 1)
        same = all(np.array_equal(first[c], second[c]) for c in first)
        said = bool(unread_in_scenario(f"{table}.{name}", base))
        if changes is None:  # the note's case: the same run exactly where it says so
            assert same == said, f"{table}.{name}: the same run {same}, said unread {said}"
        else:  # where the key acts
            assert not said and same != changes, f"{table}.{name} where it acts: same {same}"
