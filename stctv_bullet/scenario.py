"""Scenario files: TOML in, a validated, frozen :class:`~stctv_bullet.params.Scenario` out
(and back: :func:`scenario_toml` writes any scenario as a file that reads back equal, and
:func:`check_scenario` gives a scenario made in Python the checks a file gets).

A scenario file has up to nine tables, each optional::

    [scenario]   name, description, duration (s), dt (s), control_rate (Hz)
    [vehicle]    preset = "m113", then any VehicleParams field
    [terrain]    preset = a name of params.TERRAIN_PRESETS, then any TerrainParams field
    [initial]    InitialState fields
    [driver]     DriverParams fields
    [controller] ControllerParams fields
    [sensors]    SensorParams fields
    [bullet]     BulletParams fields
    [terrain_change] distance (m), then preset and any TerrainParams field but grade_deg

The keys a table accepts are the fields of its dataclass (read with :func:`dataclasses.fields`),
so a field added to a dataclass is accepted here without touching this module. Missing keys keep
the dataclass default (the preset's value for vehicle and terrain).

Bad input is refused with one :class:`ScenarioError` whose message is a single line naming the
file, the key, what is wrong and what is allowed, e.g.::

    runs/fast.toml: [controller] eta: -5.0 is out of range; allowed: >= 0
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import math
import re
import tomllib
import types
import typing
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stctv_bullet.params import (
    CONTACT_PRESSURES,
    ESTIMATORS,
    REST_SMOOTHING_SPEED,
    SLIP_SPEED_FLOOR,
    TERRAIN_PRESETS,
    TRACK_SHEARS,
    VEHICLE_PRESETS,
    BulletParams,
    ControllerParams,
    DriverParams,
    InitialState,
    RunParams,
    Scenario,
    SensorParams,
    TerrainChange,
    TerrainParams,
    VehicleParams,
)
from stctv_bullet.plants.analytic import PlantModel, substeps_at_rest
from stctv_bullet.terrain import has_traction_peak

__all__ = [
    "SCENARIO_DIR",
    "ScenarioError",
    "MAX_NAME_BYTES",
    "apply_overrides",
    "check_scenario",
    "check_scenarios",
    "find_scenario",
    "list_scenarios",
    "plain_name",
    "scenario_entry",
    "scenario_folders",
    "load_scenario",
    "read_scenario_dict",
    "scenario_from_dict",
    "scenario_tables",
    "scenario_toml",
]

#: The scenarios shipped with the simulator: ``scenarios/`` at the top of a checkout (an
#: editable install reads them there), copied into the package by a non-editable install
#: (pyproject.toml maps the folder to ``stctv_bullet/scenarios``).
_PACKAGED_SCENARIOS = Path(__file__).resolve().parent / "scenarios"
SCENARIO_DIR: Path = (_PACKAGED_SCENARIOS if _PACKAGED_SCENARIOS.is_dir()
                      else Path(__file__).resolve().parents[1] / "scenarios")

#: Largest physics step (s): coarser steps integrate the stiff track-slip dynamics poorly.
MAX_DT = 0.01
#: Smallest physics step (s): ten microseconds is already a hundred times finer than the
#: dynamics need, and catches unit slips (s vs us) that would make a run last for ever.
MIN_DT = 1e-5
#: Longest run (s): an hour is far beyond any manoeuvre here and catches unit slips (ms vs s).
MAX_DURATION = 3600.0
#: Most physics steps a run may take: an hour at 10 kHz (hours of wall time on either engine).
MAX_PHYSICS_STEPS = 36_000_000
#: Most control ticks, i.e. trajectory rows, a run may record: an hour at 1 kHz, whose table
#: takes ~1 GB in memory and more as CSV.
MAX_TICKS = 3_600_000
#: Most RK4 substeps the analytic plant may need per simulated second at rest, where the
#: traction is stiffest (plants.analytic.substeps_at_rest; the count per second hardly depends
#: on dt): ~2 000 for the M113 on frozen snow, ~20 000 on snow_literature. A million (~15 s of
#: wall time per simulated second at rest) is far beyond any real vehicle: beyond it the track
#: or the hull weighs next to nothing (Jw = 1e-4 kg m^2 needs ~1e9), and the run never ends.
MAX_SUBSTEPS_PER_SECOND = 1_000_000
#: Most road wheels a side: tracked vehicles have 3 to 8; each is a body and a contact.
MAX_ROAD_WHEELS = 20
#: Longest settling before a PyBullet run (s): the suspension is at rest within a second.
MAX_SETTLE_TIME = 10.0
#: Relative tolerance of "the control period is a whole number of physics steps".
STEP_TOLERANCE = 1e-9

#: Source name of errors raised by :func:`apply_overrides`, which has no file.
_OVERRIDES_SOURCE = "<overrides>"

#: Keys shown bare in messages; anything else is quoted, so odd keys stay on one line.
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


class ScenarioError(ValueError):
    """A scenario file or dict that cannot be run, with a one-line message.

    Parameters
    ----------
    path : str
        The file as the user named it (or ``"<dict>"`` and the like for data without a file).
    problem : str
        What is wrong and what is allowed.
    table : str or None
        Table the problem is in, or None for a problem of the whole file.
    name : str or None
        Key inside ``table`` the problem is about, or None for a problem of the whole table.

    Attributes
    ----------
    path : str
        As given.
    key : str or None
        Dotted key such as ``"controller.eta"``, the table alone (``"controller"``) for a
        problem of the whole table, or None for a problem of the whole file.
    related : tuple of str
        Dotted keys whose values the problem also depends on (``dt`` for a control rate that
        is no whole number of physics steps), given as ``related=``: a key of the same table
        by its name, one of another table as ``table.key``.
    """

    def __init__(
        self,
        path: str,
        problem: str,
        table: str | None = None,
        name: str | None = None,
        related: tuple[str, ...] = (),
    ) -> None:
        self.path = path
        # A key of the same table by its name, one of another table dotted.
        self.related = tuple(other if "." in other else f"{table}.{other}" for other in related)
        if table is None:
            self.key: str | None = None
            where = ""
        elif name is None:
            self.key = table
            where = f" [{_show_key(table)}]:"
        else:
            self.key = f"{table}.{name}"
            where = f" [{_show_key(table)}] {_show_key(name)}:"
        # A file name or a TOML parser message could hold a line break; the promise is one line.
        message = f"{path}:{where} {problem}"
        super().__init__(" ".join(message.split("\n")))


class _Invalid(Exception):
    """A value is wrong; carries only the problem, the caller adds file and key."""


@dataclass(frozen=True)
class _Rule:
    """An allowed range or set of one key's (already type-converted) value.

    Parameters
    ----------
    test : callable
        True when the value is allowed.
    allowed : str
        What is allowed, for the message; derived from ``choices`` when empty.
    choices : collection of str
        For a key that takes one of a few names: the names (for "did you mean").
    """

    test: Callable[[Any], bool]
    allowed: str = ""
    choices: Collection[str] = ()

    def describe(self) -> str:
        """What is allowed, in words."""
        return self.allowed or "one of " + ", ".join(repr(c) for c in self.choices)


def _greater(bound: float) -> _Rule:
    return _Rule(lambda v: v > bound, f"> {bound:g}")


def _at_least(bound: float) -> _Rule:
    return _Rule(lambda v: v >= bound, f">= {bound:g}")


def _above_and_at_most(low: float, high: float) -> _Rule:
    return _Rule(lambda v: low < v <= high, f"> {low:g} and <= {high:g}")


def _one_of(choices: Collection[str]) -> _Rule:
    # ``choices`` is kept by reference, so a preset added to a preset dict is accepted too.
    return _Rule(lambda v: v in choices, choices=choices)


#: Longest scenario name (bytes of UTF-8): a results folder's name is at most 255 bytes on
#: the usual file systems, and the commands add to it (``_compare``, ``_sweep_bullet.csv``).
MAX_NAME_BYTES = 200


def plain_name(value: str) -> bool:
    """Whether ``value`` can name a results folder: not empty, not ``.`` or ``..``, no path
    separator and no control character, at most :data:`MAX_NAME_BYTES` bytes."""
    return (value.strip() != "" and value not in (".", "..")
            and len(value.encode("utf-8", "surrogatepass")) <= MAX_NAME_BYTES
            and not any(c in "/\\" or not c.isprintable() for c in value))


def _slip_target_ok(value: float | str) -> bool:
    if isinstance(value, str):
        return value == "peak"
    return -1.0 < value < 1.0


_POSITIVE = _greater(0)
_NON_NEGATIVE = _at_least(0)
_AT_LEAST_ONE = _at_least(1)

#: Longest encoder measuring window accepted (s). An encoder's speed window lasts milliseconds
#: to a tenth of a second; the encoder keeps one count per control period over its longest
#: window, so a window of, say, 1e6 s would take gigabytes before the run starts.
ENCODER_WINDOW_MAX = 10.0
_ENCODER_WINDOW = _above_and_at_most(0, ENCODER_WINDOW_MAX)

#: Most counts per revolution (and counts a window must span) accepted: a 30-bit encoder. The
#: counts of an hour at full speed then stay exact integers in a float, and larger integers
#: do not even convert to one (a count of 1e300 stopped a run with an OverflowError).
ENCODER_COUNTS_MAX = 10**9
_ENCODER_COUNTS = _Rule(lambda v: 1 <= v <= ENCODER_COUNTS_MAX,
                        f">= 1 and <= {ENCODER_COUNTS_MAX:.0e}")

#: Fastest initial speed accepted (m/s): 360 km/h, five times an M113's top speed (the shear
#: and resistance laws are those of ground vehicles). A track speed of 9e307 m/s made the
#: sprocket's speed overflow to infinity on the first row.
MAX_INITIAL_SPEED = 100.0  # also the largest radar noise (m/s): beyond, it measures nothing
MAX_DRAG_COEFFICIENT = 10.0  # (-): a flat plate's is 1.2, the M113's 0.9 (params)
MAX_FRONTAL_AREA = 100.0  # (m^2): the M113's is 5.6 (params)
MAX_TRACK_LENGTH = 50.0  # (m): the M113's contact is 2.67 m
MAX_TRACK_WIDTH = 10.0  # (m): the M113's track is 0.38 m wide
_INITIAL_SPEED = _Rule(lambda v: 0 <= v <= MAX_INITIAL_SPEED,
                       f">= 0 and <= {MAX_INITIAL_SPEED:g} m/s")

#: Largest accelerometer noise or bias accepted (m/s^2): 100 g, past the range of a vehicle's
#: accelerometer (the vehicle's own accelerations stay below 1 g). An error of 4e156 m/s^2
#: made the traction estimate overflow to infinity.
ACCEL_ERROR_MAX = 1000.0

#: The allowed range of each key that has one, as "table.key" -> rule. A key without a rule
#: only has to be of its field's type (and finite, for numbers). Rules that relate two keys are
#: in :func:`_check_consistency`.
_RULES: dict[str, _Rule] = {
    # The name is the results folder's (results/<name>/): a plain file name.
    "scenario.name": _Rule(plain_name, "a plain name for the results folder: not empty, "
                                        "no '/', '\\' or control characters, not '.' or '..', "
                                        f"at most {MAX_NAME_BYTES} bytes"),
    "scenario.duration": _Rule(lambda v: 0 < v <= MAX_DURATION, f"> 0 and <= {MAX_DURATION:g} s"),
    "scenario.dt": _Rule(lambda v: MIN_DT <= v <= MAX_DT, f">= {MIN_DT:g} and <= {MAX_DT:g} s"),
    "scenario.control_rate": _POSITIVE,
    "vehicle.preset": _one_of(VEHICLE_PRESETS),
    "vehicle.mass": _POSITIVE,
    "vehicle.r": _POSITIVE,
    "vehicle.jw": _POSITIVE,
    # A track's contact is a few metres long and under a metre wide (the M113's 2.67 and
    # 0.38 m); far beyond, the traction's terms overflow (track_width = 1e307).
    "vehicle.track_length": _Rule(lambda v: 0 < v <= MAX_TRACK_LENGTH,
                                  f"> 0 and <= {MAX_TRACK_LENGTH:g} m"),
    "vehicle.track_width": _Rule(lambda v: 0 < v <= MAX_TRACK_WIDTH,
                                 f"> 0 and <= {MAX_TRACK_WIDTH:g} m"),
    "vehicle.tw0": _NON_NEGATIVE,
    # A bluff body's drag coefficient is 1-2 and a vehicle's front a few m^2: beyond these the
    # drag is so stiff that the run diverges at its first step (cd = 1e300).
    "vehicle.cd": _Rule(lambda v: 0 <= v <= MAX_DRAG_COEFFICIENT,
                        f">= 0 and <= {MAX_DRAG_COEFFICIENT:g}"),
    "vehicle.frontal_area": _Rule(lambda v: 0 <= v <= MAX_FRONTAL_AREA,
                                  f">= 0 and <= {MAX_FRONTAL_AREA:g} m^2"),
    "vehicle.road_wheels_per_side": _Rule(lambda v: 1 <= v <= MAX_ROAD_WHEELS,
                                          f">= 1 and <= {MAX_ROAD_WHEELS}"),
    "vehicle.road_wheel_radius": _POSITIVE,
    "vehicle.road_wheel_spacing": _POSITIVE,
    "vehicle.idler_radius": _POSITIVE,
    "vehicle.gauge": _POSITIVE,
    "vehicle.hull_length": _POSITIVE,
    "vehicle.hull_width": _POSITIVE,
    "vehicle.hull_height": _POSITIVE,
    "vehicle.hull_mass": _POSITIVE,
    "vehicle.arm_length": _POSITIVE,
    "vehicle.torsion_stiffness": _NON_NEGATIVE,
    "vehicle.torsion_damping": _NON_NEGATIVE,
    "vehicle.ground_clearance": _POSITIVE,
    "vehicle.hull_roof_height": _POSITIVE,
    # A design angle below the horizontal; +-90 deg would fold the arm onto the vertical.
    "vehicle.arm_ride_angle_deg": _Rule(lambda v: -90 < v < 90, "> -90 and < 90 deg"),
    "terrain.preset": _one_of(TERRAIN_PRESETS),
    "terrain.c": _NON_NEGATIVE,
    # tan(phi) must stay finite and non-negative.
    "terrain.phi_deg": _Rule(lambda v: 0 <= v < 90, ">= 0 and < 90 deg"),
    # Residual stress is a fraction of the peak; Kr = 0 would make Wong's hump infinite.
    "terrain.kr": _Rule(lambda v: 0 < v <= 1, "> 0 and <= 1"),
    "terrain.kw": _POSITIVE,
    "terrain.n": _POSITIVE,
    "terrain.kc": _NON_NEGATIVE,
    "terrain.kphi": _NON_NEGATIVE,
    "terrain.depth": _POSITIVE,
    # A carrier's rated gradient: 60 % (31 deg) for the M113; frozen snow holds it on far less
    # (tan(grade) below its peak traction over M g, 0.32 at the paper's snow).
    "terrain.grade_deg": _Rule(lambda v: -30 <= v <= 30, ">= -30 and <= 30 deg"),
    # Ahead of the vehicle (0: the front of the contact is at the boundary at t = 0, and the
    # whole contact still on the first ground).
    "terrain_change.distance": _NON_NEGATIVE,
    # The plants model forward motion only (PHYSICS section 1: a brake never spins a track back).
    "initial.va": _INITIAL_SPEED,
    "initial.vt": _INITIAL_SPEED,
    "controller.slip_target": _Rule(
        _slip_target_ok, 'a number strictly inside (-1, 1), or the string "peak"'
    ),
    "controller.eta": _NON_NEGATIVE,
    "controller.lam": _NON_NEGATIVE,
    "controller.phi0": _NON_NEGATIVE,
    "controller.torque_max": _POSITIVE,
    "controller.torque_rate_max": _POSITIVE,
    "controller.estimator": _one_of(ESTIMATORS),
    "bullet.contact_pressure": _one_of(CONTACT_PRESSURES),
    "bullet.track_shear": _one_of(TRACK_SHEARS),
    "controller.brake_release_speed": _NON_NEGATIVE,
    "sensors.seed": _NON_NEGATIVE,
    "sensors.encoder_counts": _ENCODER_COUNTS,
    "sensors.encoder_min_counts": _ENCODER_COUNTS,
    "sensors.encoder_min_window": _ENCODER_WINDOW,
    "sensors.encoder_max_window": _ENCODER_WINDOW,
    "sensors.radar_noise": _Rule(lambda v: 0 <= v <= MAX_INITIAL_SPEED,
                                 f">= 0 and <= {MAX_INITIAL_SPEED:g} m/s"),
    "sensors.radar_min_speed": _NON_NEGATIVE,
    "sensors.accel_noise": _Rule(lambda v: 0 <= v <= ACCEL_ERROR_MAX,
                                 f">= 0 and <= {ACCEL_ERROR_MAX:g} m/s^2"),
    "sensors.accel_bias": _Rule(lambda v: abs(v) <= ACCEL_ERROR_MAX,
                                f">= {-ACCEL_ERROR_MAX:g} and <= {ACCEL_ERROR_MAX:g} m/s^2"),
    "sensors.speed_filter_time": _POSITIVE,
    "bullet.solver_iterations": _AT_LEAST_ONE,
    "bullet.gear_error_max": _POSITIVE,
    "bullet.relaxation_length": _POSITIVE,
    "bullet.lateral_friction": _NON_NEGATIVE,
    # Zero skips the settling; the run then starts with the suspension not yet at rest.
    "bullet.settle_time": _Rule(lambda v: 0 <= v <= MAX_SETTLE_TIME,
                                f">= 0 and <= {MAX_SETTLE_TIME:g} s"),
    # The low-speed damping fades out over v / this: zero would divide by zero.
    "bullet.low_speed_damping_speed": _POSITIVE,
}

#: Fields whose name ends so are masses, inertias or sizes and must be > 0 even without an
#: entry in :data:`_RULES`: the vehicle's running-gear split grows field by field, and a new
#: ``*_mass`` or ``*_inertia`` of zero would give the multibody engine a singular body.
_POSITIVE_SUFFIXES = ("_mass", "_inertia", "_radius", "_length", "_width", "_height")


def _rule_for(table: str, key: str) -> _Rule | None:
    """The range rule of ``table.key``: its entry in :data:`_RULES` (under the table whose
    rules it takes, :data:`_RULES_OF`), else by name suffix."""
    rule = _RULES.get(f"{table}.{key}")
    if rule is None and table in _RULES_OF:
        rule = _RULES.get(f"{_RULES_OF[table]}.{key}")
    if rule is None and key.endswith(_POSITIVE_SUFFIXES):
        return _POSITIVE
    return rule

#: Each table, the dataclass its keys are the fields of, and the keys it has besides.
_TABLES: dict[str, tuple[type, dict[str, type]]] = {
    # name and description are fields of Scenario itself; the rest goes to RunParams.
    "scenario": (RunParams, {"name": str, "description": str}),
    "vehicle": (VehicleParams, {"preset": str}),
    "terrain": (TerrainParams, {"preset": str}),
    "initial": (InitialState, {}),
    "driver": (DriverParams, {}),
    "controller": (ControllerParams, {}),
    "sensors": (SensorParams, {}),
    "bullet": (BulletParams, {}),
    # A second ground: the keys of [terrain] but its slope, and where it begins.
    "terrain_change": (TerrainParams, {"preset": str, "distance": float}),
}

#: Tables whose keys take the range rules of another table's.
_RULES_OF: dict[str, str] = {"terrain_change": "terrain"}

#: Keys of a table's dataclass that the table refuses, with the reason.
_NOT_IN_TABLE: dict[tuple[str, str], str] = {
    ("terrain_change", "grade_deg"): "the ground is one plane, so both grounds have the slope "
                                     "of [terrain] grade_deg; allowed: set it there",
}


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario file and validate it.

    Parameters
    ----------
    path : str or Path
        The TOML file. Messages name it as given.

    Returns
    -------
    Scenario
        Frozen; ``source`` is ``str(path)``, ``name`` defaults to the file's stem.

    Raises
    ------
    ScenarioError
        The file is missing, unreadable or not TOML, or a value is not allowed.
    """
    return scenario_from_dict(read_scenario_dict(path), str(path))


def read_scenario_dict(path: str | Path) -> dict:
    """Read a scenario file as TOML, without validating its tables.

    For callers that change the data before validation (the command line's ``--set``):
    ``scenario_from_dict(apply_overrides(read_scenario_dict(p), ...), str(p))``.

    Parameters
    ----------
    path : str or Path
        The TOML file. Messages name it as given.

    Returns
    -------
    dict
        The parsed tables.

    Raises
    ------
    ScenarioError
        The file is missing, unreadable, not UTF-8 or not TOML.
    """
    source = str(path)
    try:
        with open(path, "rb") as handle:
            raw = handle.read()
    except FileNotFoundError:
        raise ScenarioError(source, "file not found") from None
    except IsADirectoryError:
        raise ScenarioError(source, "cannot read: is a directory, not a scenario file") from None
    except OSError as exc:
        raise ScenarioError(source, f"cannot read: {exc.strerror or exc}") from exc
    except ValueError as exc:  # a path open() refuses, such as one with a NUL byte
        raise ScenarioError(source, f"cannot read: {exc}") from None
    try:
        # TOML files are UTF-8 by definition; decode here to report the bad byte.
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, f"not valid UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, f"not valid TOML: {exc}") from None


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    """Validate an already-parsed scenario and build it.

    Parameters
    ----------
    data : dict
        Tables as :func:`tomllib.load` gives them (possibly changed by :func:`apply_overrides`).
    source : str
        Named in messages and kept as ``Scenario.source``. A file name also gives the default
        ``name`` (its stem); a placeholder in angle brackets such as ``"<dict>"`` does not.

    Returns
    -------
    Scenario
        Frozen and validated.

    Raises
    ------
    ScenarioError
        On the first value that is not allowed.
    """
    source = str(source)  # a Path is welcome too
    if not isinstance(data, Mapping):
        raise ScenarioError(source, f"expected tables of keys, got {_describe(data)}")
    for table, entry in data.items():
        if table not in _TABLES and isinstance(table, str) and not isinstance(entry, Mapping):
            # a key above the first [table] header: say which table has a key of that name
            homes = [name for name in _TABLES if table in _table_keys(name)]
            raise ScenarioError(
                source,
                f"{_show_key(table)}: a key outside any table (above the first [table] "
                "header); keys go in a table" + (
                    f": {' or '.join(f'[{name}]' for name in homes)} has {table}" if homes
                    else f" ({', '.join(_TABLES)})"),
            )
        if table not in _TABLES:
            raise ScenarioError(
                source,
                _unknown(table, "table", _TABLES),
                table if isinstance(table, str) else _describe(table),
            )
    values = {table: _table_values(data, table, source) for table in _TABLES}

    defaults = {f.name: f.default for f in dataclasses.fields(Scenario)}
    vehicle_preset = values["vehicle"].pop("preset", defaults["vehicle_preset"])
    terrain_preset = values["terrain"].pop("preset", defaults["terrain_preset"])
    name = values["scenario"].pop("name", _default_name(source, defaults["name"]))
    description = values["scenario"].pop("description", defaults["description"])

    terrain = dataclasses.replace(TERRAIN_PRESETS[terrain_preset], **values["terrain"])
    scenario = Scenario(
        name=name,
        description=description,
        run=dataclasses.replace(RunParams(), **values["scenario"]),
        vehicle=dataclasses.replace(VEHICLE_PRESETS[vehicle_preset], **values["vehicle"]),
        terrain=terrain,
        initial=dataclasses.replace(InitialState(), **values["initial"]),
        driver=dataclasses.replace(DriverParams(), **values["driver"]),
        controller=dataclasses.replace(ControllerParams(), **values["controller"]),
        sensors=dataclasses.replace(SensorParams(), **values["sensors"]),
        bullet=dataclasses.replace(BulletParams(), **values["bullet"]),
        vehicle_preset=vehicle_preset,
        terrain_change=_terrain_change(data, values["terrain_change"], terrain, source),
        terrain_preset=terrain_preset,
        source=source,
    )
    _check_consistency(scenario, source)
    return scenario


def _terrain_change(data: Mapping, values: dict[str, Any], terrain: TerrainParams,
                    source: str) -> TerrainChange | None:
    """The ``[terrain_change]`` table's second ground, None without the table.

    Its keys change the ground of ``[terrain]`` (all of it: its preset's values and its
    overrides); with a ``preset`` they change that preset's ground instead. The slope stays.
    """
    if "terrain_change" not in data:
        return None
    if "distance" not in values:
        raise ScenarioError(source, "missing: where the new ground begins, in m ahead of the "
                                    "front of the track contact at t = 0 (in the file, or "
                                    "--set terrain_change.distance=D); allowed: >= 0",
                            "terrain_change", "distance")
    distance = values.pop("distance")
    preset = values.pop("preset", None)
    base = terrain if preset is None else TERRAIN_PRESETS[preset]
    ground = dataclasses.replace(base, **values, grade_deg=terrain.grade_deg)
    return TerrainChange(distance=distance, terrain=ground, preset=preset or "")


def scenario_tables(scenario: Scenario, *only: str) -> dict[str, dict[str, Any]]:
    """The tables of a scenario file that :func:`scenario_from_dict` builds ``scenario`` from.

    Every key of every table is given, defaults included, so the tables do not depend on
    this version's defaults. A vehicle or terrain preset is named where it is one of
    :data:`~stctv_bullet.params.VEHICLE_PRESETS` or :data:`~stctv_bullet.params.TERRAIN_PRESETS`
    (a name given in Python to a ground of one's own is left out; its values are all there).

    Parameters
    ----------
    scenario : Scenario
        Any scenario, from a file or built in Python.
    *only : str
        Tables to give (default: all; ``terrain_change`` only where the ground changes).

    Returns
    -------
    dict
        ``{table: {key: value}}`` of plain Python values (numpy scalars become floats and
        ints, tuples become lists), as :func:`tomllib.loads` would give them.
    """
    tables: dict[str, dict[str, Any]] = {}
    for table in only or _TABLES:
        if table == "terrain_change":
            continue
        values: dict[str, Any] = {}
        if table == "scenario":
            values = {"name": scenario.name, "description": scenario.description}
        elif table == "vehicle" and scenario.vehicle_preset in VEHICLE_PRESETS:
            values["preset"] = scenario.vehicle_preset
        elif table == "terrain" and scenario.terrain_preset in TERRAIN_PRESETS:
            values["preset"] = scenario.terrain_preset
        values.update(_field_values(_TABLE_OF_SCENARIO[table](scenario), table))
        tables[table] = values
    change = scenario.terrain_change
    if change is not None and (not only or "terrain_change" in only):
        values = {"distance": _plain(change.distance)}
        if change.preset in TERRAIN_PRESETS:
            values["preset"] = change.preset
        values.update(_field_values(change.terrain, "terrain_change"))
        tables["terrain_change"] = values
    return tables


#: Where each table's dataclass sits in a :class:`Scenario`.
_TABLE_OF_SCENARIO: dict[str, Callable[[Scenario], Any]] = {
    "scenario": lambda s: s.run,
    "vehicle": lambda s: s.vehicle,
    "terrain": lambda s: s.terrain,
    "initial": lambda s: s.initial,
    "driver": lambda s: s.driver,
    "controller": lambda s: s.controller,
    "sensors": lambda s: s.sensors,
    "bullet": lambda s: s.bullet,
}


def _field_values(params: Any, table: str) -> dict[str, Any]:
    """The fields of a table's dataclass instance that the table takes, as plain values."""
    return {f.name: _plain(getattr(params, f.name)) for f in dataclasses.fields(params)
            if f.init and (table, f.name) not in _NOT_IN_TABLE}


def _plain(value: Any) -> Any:
    """A field's value as TOML reads it back: numpy scalars as Python numbers, tuples as
    lists (a value of a type no file can hold is passed on, for the checks to refuse)."""
    if isinstance(value, (tuple, list)):
        return [_plain(item) for item in value]
    shape = getattr(value, "shape", None)  # numpy: a sweep's np.arange, a position's array
    if shape == ():
        return value.item()
    if shape is not None and hasattr(value, "tolist"):
        return [_plain(item) for item in value.tolist()]
    return value


def scenario_toml(scenario: Scenario, header: str = "") -> str:
    """A scenario file that gives ``scenario`` again: every table, every key.

    ``load_scenario`` of the text builds a scenario equal to ``scenario`` but for ``source``
    (and a preset name of one's own, see :func:`scenario_tables`), so a run from it gives
    the same trajectory, byte for byte.

    Parameters
    ----------
    scenario : Scenario
        Validated or not: the text holds what it holds (:func:`check_scenario` validates).
    header : str
        Comment lines for the top of the file, without their ``#``.

    Returns
    -------
    str
        TOML text, the same for the same scenario.
    """
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    for table, values in scenario_tables(scenario).items():
        if lines:
            lines.append("")
        lines.append(f"[{table}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in values.items())
    return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    """One value in TOML: shortest round-trip floats, escaped basic strings, arrays."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # "1e-05", "0.2": valid TOML floats, read back bit for bit
    if isinstance(value, str):
        return '"' + "".join(_toml_char(ch) for ch in value) + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(item) for item in value) + "]"
    raise TypeError(f"a scenario file cannot hold {value!r}")


def _toml_char(ch: str) -> str:
    """A character inside a TOML basic string (which must escape '"', '\\' and control
    characters other than tab)."""
    if ch in '"\\':
        return "\\" + ch
    code = ord(ch)
    if (code < 0x20 and ch != "\t") or code == 0x7F:
        return f"\\u{code:04X}"
    return ch


def check_scenario(scenario: Scenario) -> None:
    """Run every check a scenario file gets on a scenario built or changed in Python.

    A scenario changed with :func:`dataclasses.replace` skips the checks of
    :func:`scenario_from_dict`; the runners call this first, so that a shearing angle of
    95 deg or a control period that is no whole number of physics steps is refused with one
    line rather than run.

    Parameters
    ----------
    scenario : Scenario
        The scenario to run.

    Raises
    ------
    ScenarioError
        On the first value that is not allowed; the message names the scenario (and its file,
        where it came from one), the table and the key.
    """
    check_scenarios([scenario])


def check_scenarios(scenarios: Sequence[Scenario]) -> None:
    """:func:`check_scenario` on each of many scenarios, each distinct table checked once (a
    sweep's scenarios share all their tables but the swept ones).

    A value from Python must be of its field's type as a file's value is, and more strictly
    in one place: a whole float such as ``2.0`` in an int field (which a file may give, and
    :func:`scenario_from_dict` converts) is refused, for the run would use it as it is.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The scenarios to run.

    Raises
    ------
    ScenarioError
        On the first value that is not allowed, in the first scenario that has one.
    """
    # Tables are told apart by their repr, which carries every value with its type (True,
    # 1 and 1.0 differ; a list where a tuple belongs is no hash key but has a repr).
    checked: set[tuple[str, str]] = set()
    for scenario in scenarios:
        where = f"scenario {scenario.name!r}"
        if scenario.source:
            where += f" (from {scenario.source})"
        for table in _TABLES:
            if table == "terrain_change":
                params: Any = scenario.terrain_change
                if params is None:
                    continue
            else:
                params = _TABLE_OF_SCENARIO[table](scenario)
            if table in ("scenario", "vehicle", "terrain"):  # with their keys of the scenario
                params = (params, scenario.name, scenario.description, scenario.vehicle_preset,
                          scenario.terrain_preset)
            key = (table, repr(params))
            if key not in checked:
                _table_values({table: scenario_tables(scenario, table)[table]}, table, where,
                              from_python=True)
                checked.add(key)
        _check_consistency(scenario, where)


def find_scenario(name_or_path: str) -> Path:
    """Resolve a scenario given by path or by name.

    Parameters
    ----------
    name_or_path : str
        An existing file (used as given), or a name such as ``"accel_frozen_snow"`` (with or
        without ``.toml``), looked up in ``./scenarios/`` of the working directory, then in
        :data:`SCENARIO_DIR`.

    Returns
    -------
    Path
        The file.

    Raises
    ------
    ScenarioError
        Nothing of that name; the message lists the available names.
    """
    given = Path(name_or_path)
    if given.is_file():
        return given
    stem = str(name_or_path).removesuffix(".toml")
    folders = scenario_folders()
    for folder in folders:
        candidate = folder / f"{stem}.toml"
        if candidate.is_file():
            return candidate
    names = sorted({p.stem for folder in folders for p in folder.glob("*.toml")})
    looked = " or ".join(str(folder) for folder in folders)
    problem = f"no such file, and no {stem}.toml in {looked}"
    close = difflib.get_close_matches(stem, names, n=1)
    if close:
        problem += f" (did you mean {close[0]!r}?)"
    problem += "; available: " + (", ".join(names) if names else "none")
    raise ScenarioError(name_or_path, problem)


def list_scenarios(engine_checks: Mapping[str, Callable[[Scenario], None]] | None = None,
                   ) -> dict[Path, list[tuple[str, str]]]:
    """The scenarios :func:`find_scenario` finds by name, by the folder they are found in.

    The folders come in the order the lookup tries them (:func:`scenario_folders`); a name in
    two of them is listed in the first only, as the lookup takes it from there, with "(hides
    the shipped one)" after its description.

    Parameters
    ----------
    engine_checks : mapping of str to callable, optional
        Engine name to a check that raises :class:`ScenarioError` for a scenario that engine
        cannot run though the scenario loads (the bullet engine's vehicle that adds up to no
        multibody); a scenario one refuses is listed with "(not on ENGINE: problem)".

    Returns
    -------
    dict of Path to list of (str, str)
        Folder to ``(file stem, [scenario] description)`` sorted by name; a file that cannot
        be read, or whose scenario a run would refuse, is listed with a description saying
        so (its first problem), rather than hiding the others.
    """
    folders = [(folder, sorted(path for path in folder.glob("*.toml") if path.is_file()))
               for folder in scenario_folders()]
    listing: dict[Path, list[tuple[str, str]]] = {}
    seen: set[str] = set()
    for position, (folder, paths) in enumerate(folders):
        later = {path.stem for _, after in folders[position + 1:] for path in after}
        listing[folder] = []
        for path in paths:
            if path.stem in seen:
                continue
            seen.add(path.stem)
            try:
                data = read_scenario_dict(path)
                description = str(scenario_entry(data, "description", ""))
            except ScenarioError as err:
                description = f"(unreadable: {err})"
            else:
                try:  # what a run of it would refuse, said before the run
                    scenario = scenario_from_dict(data, source=str(path))
                    check_scenario(scenario)
                except ScenarioError as err:
                    problem = str(err).removeprefix(f"{path}: ")
                    description = f"{description} (does not load: {problem})".lstrip()
                else:
                    for engine, check in (engine_checks or {}).items():
                        try:
                            check(scenario)
                        except ScenarioError as err:
                            problem = str(err).removeprefix(f"{path}: ")
                            description = f"{description} (not on {engine}: {problem})".lstrip()
            if path.stem in later:
                description += " (hides the shipped one)"
            listing[folder].append((path.stem, description))
    return listing


def unread_by_engine(key: str, engine: str) -> str:
    """Why the ``table.key`` setting changes nothing on ``engine``, as the end of a message
    after the engine's name ("" when it may): the analytic engine reads no ``[bullet]``
    setting, so runs that differ only there are the same."""
    if key.partition(".")[0] == "bullet" and engine != "bullet":
        return ("which no [bullet] setting changes; allowed: keys of the other tables "
                "(or --engine bullet)")
    return ""


#: The ``[sensors]`` keys that ideal sensors do not read: the truth passes through (the
#: ground-speed filter, ``speed_filter_time``, still runs on it).
IDEAL_SENSORS_UNREAD = ("seed", "encoder_counts", "encoder_min_window", "encoder_min_counts",
                        "encoder_max_window", "radar_noise", "radar_min_speed", "accel_noise",
                        "accel_bias")
#: The ``[controller]`` keys of the law and its estimator, which change nothing the vehicle
#: does when the controller is off (its ``s`` and ``phi`` columns still follow them); the
#: actuator's limits still apply to the driver's torque.
LAW_KEYS = ("slip_target", "eta", "lam", "phi0", "estimator", "brake_release_speed",
            "per_side", "grade_known")


def unread_in_scenario(key: str, scenario: Scenario) -> str:
    """Why the ``table.key`` setting changes nothing the vehicle does in ``scenario`` ("" when
    it may): a sensor's noise with ideal sensors, the law's gains without traction control."""
    table, _, name = key.partition(".")
    if table == "sensors" and name in IDEAL_SENSORS_UNREAD and scenario.sensors.ideal:
        return "the sensors are ideal (sensors.ideal = true: the truth passes through)"
    if table == "controller" and name in LAW_KEYS and not scenario.controller.enabled:
        return ("traction control is off (controller.enabled = false: the driver's torque "
                "goes to the sprockets; only the s and phi columns follow the law's keys)")
    return ""


def apply_overrides(data: dict, overrides: dict[str, object]) -> dict:
    """Set dotted keys in a copy of a parsed scenario.

    Parameters
    ----------
    data : dict
        Parsed scenario; not modified.
    overrides : dict of str to object
        ``{"controller.eta": 8000.0, ...}``: exactly ``table.key``. A missing table is
        created. The values are not checked here: :func:`scenario_from_dict` does that.

    Returns
    -------
    dict
        A deep copy of ``data`` with the overrides set.

    Raises
    ------
    ScenarioError
        A key that is not ``table.key``, or a table that is not a table.
    """
    result = copy.deepcopy(data)
    for dotted, value in overrides.items():
        parts = dotted.split(".") if isinstance(dotted, str) else []
        if len(parts) != 2 or not all(parts):
            raise ScenarioError(
                _OVERRIDES_SOURCE,
                f"{_describe(dotted)}: an override key must be 'table.key', e.g. 'controller.eta'",
            )
        table, key = parts
        node = result.setdefault(table, {})
        if not isinstance(node, dict):
            raise ScenarioError(
                _OVERRIDES_SOURCE, f"cannot set {key!r}: it is {_describe(node)}", table
            )
        node[key] = copy.deepcopy(value)
    return result


# --------------------------------------------------------------------------------------------
# Keys and types
# --------------------------------------------------------------------------------------------


@functools.cache
def _table_keys(table: str) -> dict[str, Any]:
    """Allowed keys of a table and the type of each (read-only: the dict is cached)."""
    cls, extra = _TABLES[table]
    # The params module uses postponed annotations: resolve the strings to types.
    hints = typing.get_type_hints(cls)
    keys = dict(extra)
    keys.update({f.name: hints[f.name] for f in dataclasses.fields(cls)
                 if f.init and (table, f.name) not in _NOT_IN_TABLE})
    return keys


def _table_values(data: Mapping, table: str, source: str,
                  from_python: bool = False) -> dict[str, object]:
    """Type-converted, range-checked values of one table (empty when the table is absent);
    ``from_python``: the values of a scenario made in Python (:func:`check_scenarios`)."""
    raw = data.get(table, {})
    if not isinstance(raw, Mapping):
        raise ScenarioError(source, f"expected a table, got {_describe(raw)}", table)
    keys = _table_keys(table)
    values: dict[str, object] = {}
    for key, value in raw.items():
        if (table, key) in _NOT_IN_TABLE:
            raise ScenarioError(source, _NOT_IN_TABLE[table, key], table, key)
        if key not in keys:
            shown = key if isinstance(key, str) else _describe(key)
            raise ScenarioError(source, _unknown(key, "key", keys), table, shown)
        try:
            values[key] = _checked(value, keys[key], _rule_for(table, key), from_python)
        except _Invalid as exc:
            raise ScenarioError(source, str(exc), table, key) from None
    return values


def _checked(value: object, hint: Any, rule: _Rule | None, from_python: bool = False) -> object:
    """Convert ``value`` to the field type ``hint`` and apply its rule."""
    converted = _convert(value, hint, from_python)
    if rule is not None and not rule.test(converted):
        verb = "is not allowed" if isinstance(converted, str) else "is out of range"
        problem = f"{_describe(value)} {verb}"
        if rule.choices and isinstance(converted, str):
            close = difflib.get_close_matches(converted, list(rule.choices), n=1)
            if close:
                problem += f" (did you mean {close[0]!r}?)"
        raise _Invalid(f"{problem}; allowed: {rule.describe()}")
    return converted


#: How each supported field type is named in messages.
_KIND: dict[type, str] = {
    bool: "true or false",
    int: "a whole number",
    float: "a number",
    str: "a string",
}


def _convert(value: object, hint: Any, from_python: bool = False) -> object:
    """The value as the field type ``hint``; :class:`_Invalid` when it is not of that type
    (``from_python``: a whole float is no int, as the run would keep it a float)."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        members = typing.get_args(hint)
        # Pick the member by the kind of the value, so that e.g. nan for ``float | str``
        # reports "not finite" rather than a vague "wrong type".
        for member in members:
            if _accepts(member, value):
                return _convert(value, member, from_python)
        kinds = " or ".join(_kind(m) for m in members)
        raise _Invalid(f"expected {kinds}, got {_describe(value)}")
    if typing.get_origin(hint) is tuple:
        return _convert_tuple(value, hint, from_python)
    if hint not in _KIND:
        # A dataclass field of a type scenario files cannot express: a programming error.
        raise TypeError(f"scenario files cannot set a field of type {hint!r}")
    if not _accepts(hint, value):
        raise _Invalid(f"expected {_kind(hint)}, got {_describe(value)}")
    if hint is str:
        try:
            value.encode("utf-8")  # type: ignore[union-attr]
        except UnicodeEncodeError as exc:  # made in Python: TOML and UTF-8 hold no such text
            raise _Invalid(f"not text a file can hold: an unpaired surrogate at character "
                           f"{exc.start}") from None
        return value
    if hint is bool:
        return value
    if isinstance(value, float) and not math.isfinite(value):
        raise _Invalid(f"{_describe(value)} is not allowed; allowed: a finite number")
    if hint is int:
        if isinstance(value, float):
            if from_python:
                raise _Invalid(f"expected a whole number, got the float {_describe(value)} "
                               "(in Python, an int)")
            if not value.is_integer():
                raise _Invalid(
                    f"expected a whole number, got {_describe(value)} "
                    "(an integral float like 4.0 is accepted)"
                )
            return int(value)
        return value
    try:
        return float(value)  # an int for a float field
    except OverflowError:
        raise _Invalid(f"{_describe(value)} is too large; allowed: a finite number") from None


def _accepts(hint: Any, value: object) -> bool:
    """Whether ``value`` is of a kind the type ``hint`` takes (before range checks)."""
    if isinstance(value, bool):
        # bool is a subclass of int; only a bool field takes true/false.
        return hint is bool
    if hint is int or hint is float:
        return isinstance(value, (int, float))
    if typing.get_origin(hint) is tuple:
        return isinstance(value, (list, tuple))
    return hint in (str, bool) and isinstance(value, hint)


def _convert_tuple(value: object, hint: Any, from_python: bool = False) -> tuple:
    """A TOML array as a ``tuple[X, Y, ...]`` or ``tuple[X, ...]`` field, item by item."""
    if not isinstance(value, (list, tuple)):
        raise _Invalid(f"expected {_kind(hint)}, got {_describe(value)}")
    args = typing.get_args(hint)
    if len(args) == 2 and args[1] is Ellipsis:
        item_hints = [args[0]] * len(value)
    elif len(value) != len(args):
        raise _Invalid(f"expected {_kind(hint)}, got {_describe(value)}")
    else:
        item_hints = list(args)
    items = []
    for number, (item, item_hint) in enumerate(zip(value, item_hints), start=1):
        try:
            items.append(_convert(item, item_hint, from_python))
        except _Invalid as exc:
            raise _Invalid(f"item {number} of the array: {exc}") from None
    return tuple(items)


def _kind(hint: Any) -> str:
    """How a field type is named in messages ("a number", "an array of 3 numbers", ...)."""
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"an array of {_plural(args[0])}"
        if len(set(args)) == 1:
            return f"an array of {len(args)} {_plural(args[0])}"
        return "an array of " + ", ".join(_kind(a) for a in args)
    return _KIND[hint]


def _plural(hint: Any) -> str:
    if typing.get_origin(hint) is tuple:  # "arrays of 2 numbers"
        return _kind(hint).replace("an array", "arrays", 1)
    return {bool: "booleans", int: "whole numbers", float: "numbers", str: "strings"}.get(
        hint, f"values of type {hint!r}"
    )


# --------------------------------------------------------------------------------------------
# Rules between keys
# --------------------------------------------------------------------------------------------


def _check_consistency(scenario: Scenario, source: str) -> None:
    """Checks that involve more than one key; each raises on the first failure."""
    _check_time_base(scenario.run, source)
    change = scenario.terrain_change
    # A file's second ground takes [terrain]'s slope; one set in Python may not.
    if change is not None and change.terrain.grade_deg != scenario.terrain.grade_deg:
        raise ScenarioError(
            source, f"the new ground's grade_deg = {change.terrain.grade_deg!r} differs from "
                    f"[terrain]'s {scenario.terrain.grade_deg!r}: "
                    + _NOT_IN_TABLE["terrain_change", "grade_deg"],
            "terrain_change", "grade_deg")

    terrain, vehicle = scenario.terrain, scenario.vehicle
    # Eq. 3's coefficients, which the plant and the controller divide by: a radius or an
    # inertia at the ends of the float range can each be finite and positive while their
    # ratio underflows to 0 or overflows (r = 5e-324 m divided by zero in the controller).
    for name, value in (("r / Jw", vehicle.b3), ("r^2 / (2 Jw)", vehicle.b2)):
        if not 0.0 < value < math.inf:
            raise ScenarioError(
                source,
                f"{vehicle.r:g} m with jw = {vehicle.jw:g} kg m^2 gives {name} = {value:g}; "
                f"allowed: r and jw whose ratios r / Jw and r^2 / (2 Jw) are positive and finite",
                "vehicle",
                "r",
            )
    grounds = [("terrain", terrain)]
    if scenario.terrain_change is not None:
        grounds.append(("terrain_change", scenario.terrain_change.terrain))
    for table, ground in grounds:
        # Bekker's k = kc/b + kphi divides the pressure in the sinkage (PHYSICS section 3).
        if not ground.kc / vehicle.track_width + ground.kphi > 0:
            raise ScenarioError(
                source,
                f"kc = {ground.kc:g} and kphi = {ground.kphi:g} give kc/b + kphi = 0 "
                "(b = vehicle.track_width); allowed: kc/b + kphi > 0",
                table,
                "kphi",
            )

    sensors = scenario.sensors
    # The encoder's window grows from the shortest to the longest; reversed, it is undefined.
    if not sensors.encoder_min_window <= sensors.encoder_max_window:
        raise ScenarioError(
            source,
            f"{sensors.encoder_min_window:g} s is longer than encoder_max_window = "
            f"{sensors.encoder_max_window:g} s; allowed: encoder_min_window <= encoder_max_window",
            "sensors",
            "encoder_min_window",
        )

    for table, ground in grounds:
        _check_force_terms(vehicle, ground, source, table)

    dt = scenario.run.dt
    per_second, stiffest = 0.0, "terrain"
    for table, ground in grounds:  # the first of equals: [terrain]
        rate = substeps_at_rest(vehicle, ground, dt) / dt
        if not rate <= per_second:  # a NaN too
            per_second, stiffest = rate, table
    # The sprocket friction's fade-in at rest (Tw0 tanh(vt / 0.1)) is the stiffer, where the
    # friction outweighs the traction's slope at rest (over the slip's floor speed, as the
    # plant's substeps take it): a smaller tw0 is what helps.
    model = PlantModel(vehicle, dict(grounds)[stiffest]) \
        if per_second > MAX_SUBSTEPS_PER_SECOND else None
    if model is not None and not model.friction_stiffness < (
            model.slip_stiffness / SLIP_SPEED_FLOOR * model.inverse_inertia):
        raise ScenarioError(
            source,
            f"{vehicle.tw0:g} N m of sprocket friction, fading in over "
            f"{REST_SMOOTHING_SPEED:g} m/s of track speed, makes the track at rest so stiff "
            f"that it needs {per_second:.3g} RK4 substeps per simulated second; allowed: at "
            f"most {MAX_SUBSTEPS_PER_SECOND:.3g} (a smaller tw0, or a larger jw)",
            "vehicle",
            "tw0",
            related=("jw", "r"),
        )
    if per_second > MAX_SUBSTEPS_PER_SECOND:
        # The stiffness is the traction's slope over the inertias 1/M + r^2 / (2 Jw): name the
        # one that dominates, as making it heavier is what helps.
        key = "jw" if vehicle.b2 > 1.0 / vehicle.mass else "mass"
        raise ScenarioError(
            source,
            f"{getattr(vehicle, key):g} {'kg m^2' if key == 'jw' else 'kg'} makes the track "
            f"slip at rest so stiff (with [{stiffest}]'s traction slope) that it needs "
            f"{per_second:.3g} RK4 substeps per simulated second; allowed: at most "
            f"{MAX_SUBSTEPS_PER_SECOND:.3g} (a larger {key}, or a gentler slope: the slope "
            f"grows with {stiffest}.c, {stiffest}.phi_deg and track_length / {stiffest}.kw)",
            "vehicle",
            key,
            # The slope's own keys too, so that the --set that made it is named.
            related=("mass", "jw", "r", "track_length", "track_width", f"{stiffest}.kw",
                     f"{stiffest}.c", f"{stiffest}.phi_deg", f"{stiffest}.kr",
                     f"{stiffest}.preset"),
        )

    controller = scenario.controller
    torque = scenario.initial.torque
    if abs(torque) > controller.torque_max:
        raise ScenarioError(
            source,
            f"|{torque:g}| N m exceeds controller.torque_max = {controller.torque_max:g} N m; "
            "allowed: |torque| <= torque_max",
            "initial",
            "torque",
        )

    # A later demand stays on the first one's side of zero: the run drives or brakes
    # throughout (its slip target's sign, its stop, the law's form follow from that).
    # (Beyond torque_max a demand is the actuator's to cut, as the first one's is.)
    first = scenario.driver.torque
    side = "<= 0 (the run brakes)" if first < 0 else ">= 0 (the run drives)"
    earlier = -math.inf
    # The last row's command is never applied (the run ends there): a step after the row
    # before it would change that row alone, and its metrics with it. The rows' own times.
    run = scenario.run
    last_applied, end = run.tick_time(run.ticks - 1), run.tick_time(run.ticks)
    for number, (time, later) in enumerate(scenario.driver.steps, start=1):
        if (first < 0 and later > 0) or (first >= 0 and later < 0):
            raise ScenarioError(
                source,
                f"step {number} (at {time:g} s): {later:g} N m; allowed: {side}, as "
                f"driver.torque = {first:g}",
                "driver",
                "steps",
                related=("torque",),
            )
        if time < 0.0 or time <= earlier:
            raise ScenarioError(
                source,
                f"step {number} is at {time:g} s" + (f", not after step {number - 1}'s "
                                                     f"{earlier:g} s" if time >= 0.0 else "")
                + "; allowed: times >= 0 s, each after the one before",
                "driver",
                "steps",
            )
        earlier = time
        if time > last_applied:
            raise ScenarioError(
                source,
                f"step {number} is at {time:.10g} s, after the last torque the run applies (at "
                f"{last_applied:.10g} s; its last row is at {end:.10g} s of scenario.duration "
                f"= {run.duration:.10g} s); allowed: times up to {last_applied:.10g} s",
                "driver",
                "steps",
                related=("scenario.duration", "scenario.control_rate"),
            )

    # Unified slip is positive when driving and negative when braking (PHYSICS section 1),
    # so a target of the other sign can never be reached.
    # The demand the target must agree with is the first off zero: a start at 0 that steps
    # up (a run from 0 drives, its steps >= 0 by the check above).
    target = controller.slip_target
    demands = [(f"driver.torque = {scenario.driver.torque:g}", scenario.driver.torque)] + [
        (f"driver.steps step {number} = {torque:g}", torque)
        for number, (_, torque) in enumerate(scenario.driver.steps, start=1)]
    named, demand = next(((n, d) for n, d in demands if d != 0.0), ("", 0.0))
    # "peak" on a ground whose traction rises all the way would be a target of 1 (a locked
    # brake, a spinning track), which the number itself is refused as.
    if target == "peak" and controller.enabled and not has_traction_peak(scenario.vehicle,
                                                                          scenario.terrain):
        raise ScenarioError(
            source,
            f"'peak': with track_length = {scenario.vehicle.track_length:g} m and kw = "
            f"{scenario.terrain.kw:g} m the traction rises all the way to slip 1, with no peak "
            "to hold; allowed: a number strictly inside (-1, 1)",
            "controller",
            "slip_target",
        )
    if not isinstance(target, str):
        if demand > 0 and not target > 0:
            raise ScenarioError(
                source,
                f"{target:g} contradicts the driving demand {named} > 0; "
                "allowed: slip_target > 0 when driving (or \"peak\")",
                "controller",
                "slip_target",
                related=("driver.torque", "driver.steps"),
            )
        if demand < 0 and not target < 0:
            raise ScenarioError(
                source,
                f"{target:g} contradicts the braking demand {named} < 0; "
                "allowed: slip_target < 0 when braking (or \"peak\")",
                "controller",
                "slip_target",
                related=("driver.torque", "driver.steps"),
            )


def _check_force_terms(vehicle: VehicleParams, terrain: TerrainParams, source: str,
                       terrain_table: str = "terrain") -> None:
    """The constants both plants multiply by must be finite numbers: each key may be within
    its range while their product overflows (c = 1e308 gives an infinite traction, and
    inf * 0 a NaN at rest, which would end the run as if it diverged). ``terrain_table`` is
    the table the ground's keys are in, for the message."""
    from stctv_bullet.terrain import (
        _strength_parts,
        _traction_terms,
        compaction_resistance,
    )

    def finite(compute: Callable[[], Any]) -> bool:
        try:
            return all(math.isfinite(x) for x in compute())
        except (OverflowError, ZeroDivisionError):
            return False

    weight = vehicle.weight
    checks = (
        ("vehicle", "mass", "the weight M g", (), lambda: (weight,)),
        (terrain_table, "c", "the cohesion's share of the traction A c",
         ("vehicle.track_width", "vehicle.track_length"),
         lambda: _strength_parts(weight, vehicle, terrain)[:1]),
        (terrain_table, "phi_deg", "the friction's share of the traction W tan(phi)",
         ("vehicle.mass",), lambda: _strength_parts(weight, vehicle, terrain)[1:]),
        (terrain_table, "c", "the traction's peak Kr (A c + W tan phi)",
         (f"{terrain_table}.phi_deg", f"{terrain_table}.kr", "vehicle.track_width",
          "vehicle.track_length", "vehicle.mass"),
         lambda: _traction_terms(weight, vehicle, terrain)[:1]),
        (terrain_table, "kw", "the traction's slope L / Kw", ("vehicle.track_length",),
         lambda: _traction_terms(weight, vehicle, terrain)[1:2]),
        (terrain_table, "kc", "the compaction resistance (of Bekker's kc, kphi and n)",
         (f"{terrain_table}.kphi", f"{terrain_table}.n", f"{terrain_table}.depth",
          "vehicle.track_width", "vehicle.track_length", "vehicle.mass"),
         lambda: (compaction_resistance(weight, vehicle, terrain),)),
    )
    for table, key, what, related, compute in checks:
        if not finite(compute):
            raise ScenarioError(
                source, f"{getattr(vehicle if table == 'vehicle' else terrain, key):g} makes "
                        f"{what} non-finite, with the scenario's other values; allowed: values "
                        "whose products stay finite", table, key, related)


def _check_time_base(run: RunParams, source: str) -> None:
    """The run lasts at least one step and its control period is a whole number of steps."""
    if run.duration < run.dt:
        raise ScenarioError(
            source,
            f"{run.duration:g} s is shorter than one physics step dt = {run.dt:g} s; "
            "allowed: duration >= dt",
            "scenario",
            "duration",
            related=("dt",),
        )
    period = 1.0 / run.control_rate  # inf for a subnormal rate; the test below catches it
    if not period <= run.duration:
        raise ScenarioError(
            source,
            f"{run.control_rate:g} Hz gives a control period of {period:g} s, longer than the "
            f"duration {run.duration:g} s; allowed: control_rate >= 1/duration",
            "scenario",
            "control_rate",
            related=("duration",),
        )
    steps = period / run.dt  # inf when dt is subnormal: refused below, not an exception
    whole = round(steps) if math.isfinite(steps) else 0
    if whole < 1 or abs(steps - whole) > STEP_TOLERANCE * whole:
        raise ScenarioError(
            source,
            f"{run.control_rate:.12g} Hz gives a control period 1/control_rate of {steps:.9g} "
            f"physics steps of dt = {run.dt:g} s; allowed: a whole number of steps, at least "
            f"one{_nearby_rates(steps, run.dt)}",
            "scenario",
            "control_rate",
            related=("dt",),
        )
    physics_steps = run.duration / run.dt
    if physics_steps > MAX_PHYSICS_STEPS:
        raise ScenarioError(
            source,
            f"{run.duration:g} s at dt = {run.dt:g} s is {physics_steps:.3g} physics steps; "
            f"allowed: at most {MAX_PHYSICS_STEPS:.3g} (an hour at 10 kHz)",
            "scenario",
            "duration",
        )
    if run.ticks > MAX_TICKS:
        raise ScenarioError(
            source,
            f"{run.duration:g} s at {run.control_rate:g} Hz is {run.ticks:.3g} control ticks, "
            f"one trajectory row each; allowed: at most {MAX_TICKS:.3g} (an hour at 1 kHz)",
            "scenario",
            "control_rate",
        )


def _nearby_rates(steps: float, dt: float) -> str:
    """The control rates next to a bad one that give a whole number of steps, for the message."""
    if not math.isfinite(steps):
        return ""
    counts = sorted({max(1, math.floor(steps)), max(1, math.ceil(steps))})
    # Twelve digits: a rate quoted to :g's six would itself miss a whole number of steps.
    return ", e.g. " + " or ".join(f"{1.0 / (n * dt):.12g} Hz" for n in counts)


# --------------------------------------------------------------------------------------------
# Message helpers
# --------------------------------------------------------------------------------------------


def _unknown(key: object, what: str, allowed: Collection[str]) -> str:
    """'unknown key (did you mean ...?); allowed keys: ...' for a key or table not allowed."""
    if not isinstance(key, str):
        return f"{what} {_describe(key)} is not a string; allowed: " + ", ".join(allowed)
    problem = f"unknown {what}"
    close = difflib.get_close_matches(key, list(allowed), n=1)
    if close:
        problem += f" (did you mean {close[0]!r}?)"
    return f"{problem}; allowed {what}s: " + ", ".join(allowed)


def _describe(value: object) -> str:
    """A value as a message shows it, with its TOML kind when the kind is the problem."""
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"the string {shown!r}"
    if isinstance(value, float):
        return repr(value)  # nan, inf and -inf, as TOML spells them
    if isinstance(value, int):
        # str() of a huge int is slow and, past 4300 digits, refused by Python itself.
        return str(value) if abs(value) < 10**30 else f"an integer of {value.bit_length()} bits"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (list, tuple)):
        return f"an array of {len(value)} item{'' if len(value) == 1 else 's'}"
    return f"a value of type {type(value).__name__}"


def _show_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else repr(key)


def _default_name(source: str, fallback: str) -> str:
    """The file stem of ``source``, or ``fallback`` for a placeholder like ``"<dict>"``."""
    if source.startswith("<") and source.endswith(">"):
        return fallback
    return Path(source).stem or fallback


def scenario_entry(data: Mapping[str, Any], key: str, default: Any) -> Any:
    """``[scenario] key`` of a parsed, not yet validated scenario file (``default`` when the
    table or the key is missing, or the table is not one)."""
    table = data.get("scenario")
    return table.get(key, default) if isinstance(table, dict) else default


def scenario_folders() -> list[Path]:
    """Where names are looked up: ./scenarios first, then the shipped folder (once)."""
    folders = [Path.cwd() / "scenarios"]
    if folders[0].resolve() != SCENARIO_DIR:
        folders.append(SCENARIO_DIR)
    return folders
