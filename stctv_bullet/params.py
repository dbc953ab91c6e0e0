"""Every physical number of the simulator: named, with its unit and its source.

The values are those of the project's reference model (``shared/spec/PHYSICS.md``, cited below as
"PHYSICS section N"). All units are SI; an angle is in degrees only where its name ends in
``_deg``. Parameters are frozen dataclasses: a scenario builds new ones with
:func:`dataclasses.replace` instead of mutating shared state.
"""

from __future__ import annotations

import fractions
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

#: Standard gravity (m/s^2), PHYSICS section 5 (W = M g, g = 9.81).
GRAVITY = 9.81

#: Air density (kg/m^3): ISA sea-level standard atmosphere.
AIR_DENSITY = 1.225

#: Speed floor of the slip denominator (m/s), PHYSICS section 1.
SLIP_SPEED_FLOOR = 0.1

#: Speed scale (m/s) over which resistances and sprocket friction fade to zero at rest
#: (the tanh(v / 0.1) of PHYSICS section 2).
REST_SMOOTHING_SPEED = 0.1


@dataclass(frozen=True)
class VehicleParams:
    """An M113-class tracked carrier (PHYSICS section 4).

    The first block is what the paper's two-state model needs; the second block is the
    running-gear geometry the multibody engine builds its vehicle from.
    """

    #: Total mass, track shoes included (kg). Chrono M113 model: sum of its bodies.
    mass: float = 11_340.0
    #: Sprocket pitch radius (m). Chrono ``M113_SprocketSinglePin``.
    r: float = 0.245
    #: Rotating inertia of ONE side referred to its sprocket (kg m^2): sprocket 0.88, axle 0.4,
    #: five road wheels 2.16 each referred, idler, track belt 68. Derived from Chrono's masses.
    jw: float = 77.0
    #: Track contact length (m). M113 spec sheet, T130 track.
    track_length: float = 2.67
    #: Track width (m). M113 spec sheet, T130 track.
    track_width: float = 0.38
    #: Sprocket friction torque per side at speed (N m). Estimate.
    tw0: float = 100.0
    #: Aerodynamic drag coefficient (-). Estimate for a box hull.
    cd: float = 0.9
    #: Frontal area (m^2). M113A3 dimensions.
    frontal_area: float = 5.6

    #: Road wheels per side (-). Chrono M113.
    road_wheels_per_side: int = 5
    #: Road-wheel radius (m). Chrono M113.
    road_wheel_radius: float = 0.305
    #: Road-wheel spacing along the hull (m). Chrono M113.
    road_wheel_spacing: float = 0.667
    #: Idler radius (m). Chrono M113.
    idler_radius: float = 0.255
    #: Track gauge, centre to centre (m). Chrono M113.
    gauge: float = 2.159
    #: Hull overall length, width, height (m). Spec sheet.
    hull_length: float = 4.86
    hull_width: float = 2.69
    hull_height: float = 2.50
    #: Hull body mass (kg). Chrono M113.
    hull_mass: float = 7_819.0
    #: Suspension trailing-arm length (m). Chrono M113.
    arm_length: float = 0.318
    #: Torsion-bar stiffness (N m/rad). Chrono M113.
    torsion_stiffness: float = 2.5e4
    #: Torsion-bar damping (N m s/rad). Chrono M113.
    torsion_damping: float = 500.0

    # Running-gear split for the multibody engine (PyBullet plant, assets/m113/README.md).
    # What is left of ``mass`` after the hull and these parts is the track belt.
    #: Suspension-arm design angle below the horizontal at ride height (deg). Chrono M113:
    #: arm from the wheel centre to the hull pivot (0.288, 0.134) m, atan(0.134/0.288).
    arm_ride_angle_deg: float = 24.95
    #: Suspension-arm mass (kg) and its inertia about its pivot axis (kg m^2). Chrono
    #: ``M113_Suspension`` (75.26 kg, 0.77).
    arm_mass: float = 75.26
    arm_inertia: float = 0.77
    #: Road-wheel mass (kg), spin and transverse inertias (kg m^2). Chrono ``M113_RoadWheel``.
    road_wheel_mass: float = 35.56
    road_wheel_spin_inertia: float = 2.16
    road_wheel_transverse_inertia: float = 1.14
    #: Idler-wheel mass (kg), spin and transverse inertias (kg m^2). Chrono ``M113_IdlerWheel``.
    idler_mass: float = 25.76
    idler_spin_inertia: float = 1.12
    idler_transverse_inertia: float = 0.618
    #: Sprocket gear mass (kg), spin and transverse inertias (kg m^2), and the axle's spin
    #: inertia (kg m^2). Chrono ``M113_SprocketSinglePin``.
    sprocket_mass: float = 27.68
    sprocket_spin_inertia: float = 0.883
    sprocket_transverse_inertia: float = 0.646
    sprocket_axle_inertia: float = 0.4
    #: Ground clearance of the hull's belly (m). M113 spec sheet (0.43 m).
    ground_clearance: float = 0.43
    #: Height of the hull's roof above the ground (m), without cupola and weapon (the 2.50 m
    #: ``hull_height`` includes them). Estimate from M113 drawings.
    hull_roof_height: float = 1.85

    @property
    def weight(self) -> float:
        """Vehicle weight W = M g (N)."""
        return self.mass * GRAVITY

    @property
    def b2(self) -> float:
        """``r^2 / (2 Jw)`` (1/kg): the track acceleration per newton of total traction (eq. 3)."""
        return self.r * self.r / (2.0 * self.jw)

    @property
    def b3(self) -> float:
        """``r / Jw`` (1/(kg m)): the track acceleration per newton metre of sprocket torque."""
        return self.r / self.jw

    @property
    def friction_rate(self) -> float:
        """``Tw0 r / Jw`` (m/s^2): the track deceleration of the sprocket friction at speed."""
        return self.b3 * self.tw0


def _of_degrees(function: Callable[[float], float], angle: Any) -> Any:
    """``function(radians(angle))`` of an angle in degrees, or of each element of an array of
    them with the same ``math`` function (:func:`~stctv_bullet.terrain.per_element`): each run
    of a batch gets the very value it gets alone (numpy's vectorised ``tan``, ``sin`` or
    ``cos`` may differ in the last bit)."""
    from .terrain import per_element  # (terrain imports this module)

    return per_element(lambda degrees: function(math.radians(degrees)), angle)


@dataclass(frozen=True)
class TerrainParams:
    """The ground: snow for Wong's shear law and Bekker's pressure-sinkage law (PHYSICS
    sections 3 and 5), and its slope."""

    #: Cohesion (Pa). Wong, Theory of Ground Vehicles, table 2.3, "snow (U.S.)".
    c: float = 1_030.0
    #: Angle of internal shearing resistance (deg). Wong, TGV table 2.3.
    phi_deg: float = 19.7
    #: Residual-to-peak shear stress ratio (-), used for snow.
    kr: float = 0.66
    #: Shear displacement at the stress peak (m). Paper-calibrated: puts the peak of H(i) at
    #: i = 0.20 for a 2.67 m track (PHYSICS section 5).
    kw: float = 0.2507
    #: Exponent of sinkage (-). Wong, TGV table 2.3.
    n: float = 1.6
    #: Cohesive modulus of deformation (N/m^(n+1)). Wong, TGV table 2.3.
    kc: float = 4_370.0
    #: Frictional modulus of deformation (N/m^(n+2)). Wong, TGV table 2.3.
    kphi: float = 196_720.0
    #: Snow depth capping the sinkage (m). CRREL report 95-1, M113 runs on 15 cm of snow.
    depth: float = 0.15
    #: Slope of the ground along the vehicle's heading (deg), uphill positive. 0 is the paper's
    #: level ground. On a slope the ground carries M g cos(grade) and the weight's share
    #: M g sin(grade) pulls the vehicle downhill; an accelerometer feels the specific force,
    #: which does not contain it.
    grade_deg: float = 0.0

    @property
    def tan_phi(self) -> float:
        """tan of the shearing angle (-); also for a batch's "array dataclass" (``phi_deg`` an
        array of one angle per run), element by element (:func:`_of_degrees`)."""
        return _of_degrees(math.tan, self.phi_deg)

    @property
    def grade_sin(self) -> float:
        """sin of the grade (-), per element on a batch's arrays as :attr:`tan_phi`."""
        return _of_degrees(math.sin, self.grade_deg)

    @property
    def grade_cos(self) -> float:
        """cos of the grade (-), per element on a batch's arrays as :attr:`tan_phi`."""
        return _of_degrees(math.cos, self.grade_deg)


#: Named terrain presets. ``snow_literature`` keeps the snow of ``frozen_snow`` but with the
#: measured shear-deformation modulus, whose traction peak lies near 2 % slip (PHYSICS section 5).
TERRAIN_PRESETS: dict[str, TerrainParams] = {
    "frozen_snow": TerrainParams(),
    "snow_literature": TerrainParams(kw=0.022),
}

#: Named vehicle presets.
VEHICLE_PRESETS: dict[str, VehicleParams] = {"m113": VehicleParams()}


@dataclass(frozen=True)
class TerrainChange:
    """A second ground ahead of the vehicle (``[terrain_change]``): the classic test of a
    traction control, the ground changing under a track that is held at its slip.

    The boundary is straight and square to the heading. The front of each track's contact
    reaches it when the trajectory's ``distance`` (the hull's travel) equals :attr:`distance`;
    the contact then lies on both grounds, the front part on the new one, until the whole
    contact length has passed it. The slope stays the same (the ground is one plane).
    """

    #: How far the front of the track contact is from the new ground at t = 0 (m).
    distance: float
    #: The new ground (its ``grade_deg`` is that of ``[terrain]``).
    terrain: TerrainParams
    #: Name of the preset it was built from; "" for one built from the ground at the start.
    preset: str = ""

    def changed(self, start: TerrainParams) -> dict[str, float]:
        """The new ground's values that differ from the ground ``start`` (by field name)."""
        return _changed_values(self.terrain, start)

    def name(self, start: TerrainParams) -> str:
        """The new ground in a few words, for titles and the printed summary: its preset's
        name, with the values in which it differs from that preset (or, built from the ground
        at the start ``start``, those in which it differs from it); "the same ground" for one
        that does not differ at all."""
        if self.preset in TERRAIN_PRESETS:
            return ground_name(self.terrain, self.preset)
        return _differences(self.terrain, start) or "the same ground"


def _changed_values(ground: TerrainParams, base: TerrainParams) -> dict[str, float]:
    """The values of ``ground`` that differ from ``base``, by field name."""
    return {f.name: getattr(ground, f.name) for f in fields(TerrainParams)
            if getattr(ground, f.name) != getattr(base, f.name)}


def _differences(ground: TerrainParams, base: TerrainParams) -> str:
    """``"key value, ..."`` of the fields in which ``ground`` differs from ``base``, the slope
    aside, each value in its shortest exact form; "" where none does."""
    return ", ".join(f"{key} {repr(float(value)).removesuffix('.0')}"
                     for key, value in _changed_values(ground, base).items()
                     if key != "grade_deg")


def ground_name(ground: TerrainParams, preset: str) -> str:
    """A ground built from a preset in a few words: the preset's name, with the values in
    which it differs from it (``snow_literature (kr 0.6)``); the slope is left out. A name
    that is no preset's (a scenario built in Python) is given as it is."""
    if preset not in TERRAIN_PRESETS:
        return preset
    values = _differences(ground, TERRAIN_PRESETS[preset])
    return f"{preset} ({values})" if values else preset


@dataclass(frozen=True)
class ControllerParams:
    """The STCTV sliding-mode controller and its actuator (PHYSICS section 6)."""

    #: False gives the uncontrolled baseline: the driver's torque through the same actuator.
    enabled: bool = True
    #: Desired slip (-): a number in (-1, 1), or "peak" for the terrain's own peak slip.
    slip_target: float | str = 0.2
    #: Reaching rate of the sliding surface (m/s^2). Paper: 16 000.
    eta: float = 16_000.0
    #: Boundary-layer bandwidth (1/s). Paper: 8. Inside the layer S' = -lam S; 0 leaves the
    #: law its model's torque alone (kbar = lam Phi = 0: no feedback on S).
    lam: float = 8.0
    #: Initial boundary-layer thickness (m/s). 0: the layer grows from nothing as the run
    #: starts (PHYSICS section 6 gives Phi' + lam Phi = eta and no initial value).
    phi0: float = 0.0
    #: Torque limit per sprocket (N m). Paper; Chrono's M113 brake is also 10 000 N m.
    torque_max: float = 10_000.0
    #: Torque rate limit (N m/s). Paper.
    torque_rate_max: float = 100_000.0
    #: How the traction H and the acceleration are estimated: "acceleration" or "model".
    estimator: str = "acceleration"
    #: Below this measured ground speed (m/s) a braking driver's demand passes through,
    #: as in anti-lock systems, which cannot tell a locked track from a stopped vehicle.
    #: Assumed (the paper and PHYSICS give none): 1.8 km/h, where anti-lock systems hand the
    #: brake back, at a few km/h.
    brake_release_speed: float = 0.5
    #: True gives each sprocket its own sliding surface, from its own encoder (the paper's
    #: law per track, with the shared ground speed and acceleration; H the accelerometer's
    #: total, or the "model" estimate at the side's slip): a track that slips more than the
    #: other gets less torque. False (the paper): one torque for both, from
    #: their mean speed. Only a plant whose tracks can differ (bullet) tells the two apart.
    per_side: bool = False
    #: True: the estimator knows the ground's slope (``terrain.grade_deg``), as it knows the
    #: snow, and takes g sin(grade) out of the accelerometer's reading for the acceleration.
    #: False: it models level ground, as the paper does. On a slope the "acceleration"
    #: estimate's filter then takes g sin(grade) for accelerometer offset and its H falls short
    #: by M g sin(grade); the "model" estimate's H stays right (but for cos(grade)) and its
    #: acceleration misses g sin(grade).
    grade_known: bool = True


@dataclass(frozen=True)
class SensorParams:
    """The measurement chain the controller reads (encoders, ground-speed radar, accelerometer).

    With ``ideal = True`` the truth passes through and the other fields are unused. The paper
    and PHYSICS give no sensor figures: the values here are assumed, each of the order of a
    common sensor of its kind (its comment says which), and the tests that depend on them
    (ripple, settling band, the estimator near rest) state the values they were measured with.
    """

    ideal: bool = False
    #: Seed of the one random generator of a run.
    seed: int = 1
    #: Sprocket encoder resolution (counts per revolution). Assumed: 2^11, a common
    #: incremental encoder's.
    encoder_counts: int = 2048
    #: Encoder speed estimate: shortest measuring window (s); one count in it is the
    #: quantisation step of the speed at high speed.
    encoder_min_window: float = 0.01
    #: Encoder speed estimate: the window is made long enough to span this many counts at the
    #: last estimated speed (counts)...
    encoder_min_counts: int = 4
    #: ...but no longer than this (s); below about one count in this window the estimate reads 0.
    encoder_max_window: float = 0.1
    #: Ground-speed radar noise, standard deviation (m/s) of each reading, one a control
    #: period, independent of the others. Assumed: 0.1 % of a 20 m/s full scale, the order of
    #: a Doppler ground-speed sensor's. Per reading, not a density: at a lower control_rate
    #: each reading is as noisy, and fewer of them are averaged (a study of the rate alone
    #: scales this, and accel_noise, by sqrt(rate / 1000 Hz) for the same sensor).
    radar_noise: float = 0.02
    #: Ground-speed radar: no reading below this speed (m/s), as Doppler radars have.
    #: Assumed: about 1 km/h; such sensors are specified down to 0.1-0.4 m/s.
    radar_min_speed: float = 0.3
    #: Accelerometer noise, standard deviation (m/s^2) of each reading, one a control period.
    #: Assumed: 5 mg over the 500 Hz band of a 1 kHz sample (230 ug/sqrt(Hz)), a MEMS
    #: accelerometer's order; per reading as radar_noise is.
    accel_noise: float = 0.05
    #: Accelerometer bias (m/s^2). Assumed: 2 mg, what stays of a MEMS accelerometer's offset
    #: after calibration (the estimator's filter estimates it).
    accel_bias: float = 0.02
    #: Ground-speed estimator: response time (s) of the filter that blends the integrated
    #: accelerometer (fast) with the radar (no drift) and estimates the accelerometer's offset;
    #: it carries the speed through the radar's dead band at low speed. 0.1 s: the offset
    #: settles in ~0.5 s with ~0.02 m/s^2 of noise from the radar's 0.02 m/s.
    speed_filter_time: float = 0.1


@dataclass(frozen=True)
class RunParams:
    """Time base of a run."""

    #: Simulated time (s).
    duration: float = 5.0
    #: Physics step (s).
    dt: float = 0.001
    #: Control rate (Hz); the control period must be a whole number of physics steps.
    control_rate: float = 1000.0

    @property
    def steps_per_tick(self) -> int:
        """Physics steps per control period."""
        return round(1.0 / (self.control_rate * self.dt))

    @property
    def control_period(self) -> float:
        """Control period (s)."""
        return self.steps_per_tick * self.dt

    def tick_time(self, tick: int) -> float:
        """Time of control tick ``tick`` (s): ``tick steps_per_tick dt`` rounded once.

        dt is taken as the decimal it is written as (0.001, not the binary double next to
        it), so the times are the nearest doubles to the decimals they are: the tables read
        0.009 s rather than the 0.009000000000000001 of ``9 * 0.001``. They differ from
        ``tick * control_period`` by a rounding at most.
        """
        numerator, denominator = self._period_ratio
        return tick * numerator / denominator  # int / int: one rounding

    @functools.cached_property
    def _period_ratio(self) -> tuple[int, int]:
        # steps_per_tick times dt's shortest decimal text, as integers (0.001 -> 1/1000).
        numerator, denominator = fractions.Fraction(repr(self.dt)).as_integer_ratio()
        return self.steps_per_tick * numerator, denominator

    @property
    def ticks(self) -> int:
        """Control periods in the run: as many as fit in ``duration`` (a rounding error's
        worth short of a whole one counts as whole), so a run never ends past its duration."""
        return math.floor(self.duration / self.control_period + 1e-9)


@dataclass(frozen=True)
class InitialState:
    """Initial speeds and actuator torque."""

    #: Vehicle (ground) speed (m/s).
    va: float = 0.0
    #: Theoretical (track) speed r omega (m/s).
    vt: float = 0.0
    #: Actuator torque per sprocket at t = 0 (N m).
    torque: float = 0.0


@dataclass(frozen=True)
class DriverParams:
    """The driver's torque demand."""

    #: Torque demand per sprocket (N m): > 0 accelerate, < 0 brake.
    torque: float = 10_000.0
    #: Later demands, as (time s, torque N m) pairs: from each time on, the demand is that
    #: torque (a tip-in, a tip-out, a brake eased), on the same side of zero as ``torque``;
    #: times increasing. Empty: the demand stays ``torque``.
    steps: tuple[tuple[float, float], ...] = ()

    def torque_at(self, t: float) -> float:
        """The demand at time ``t`` (s), in N m: the torque of the last step at or before
        ``t``, else :attr:`torque`."""
        torque = self.torque
        for time, later in self.steps:
            if time > t:
                break
            torque = later
        return torque

    def demands(self, until: float = math.inf) -> tuple[float, ...]:
        """The demands (N m) a run's rows from 0 to ``until`` (s) have: the one at 0 and each
        later step's."""
        return (self.torque_at(0.0), *(torque for time, torque in self.steps
                                       if 0.0 < time <= until))


#: Estimates of the tractive force H the controller can use (:attr:`ControllerParams.estimator`;
#: each has its function in ``estimators.ESTIMATE_FUNCTIONS``, which single runs and the batch
#: share).
ESTIMATORS = ("acceleration", "model")
#: Pressure models of the PyBullet plant's track contact (:attr:`BulletParams.contact_pressure`).
CONTACT_PRESSURES = ("wheel_loads", "uniform")
#: Models of how the PyBullet plant's track shear follows the slip (:attr:`BulletParams.track_shear`).
TRACK_SHEARS = ("relaxation", "history")


@dataclass(frozen=True)
class BulletParams:
    """Settings of the PyBullet engine that change its physics or its cost."""

    #: Constraint-solver iterations per step. 10: the M113 multibody (30 joints, 12 gears, 10
    #: contacts) gives the same speeds, loads and traction to 5 digits as with 50 (gear error
    #: 7e-8 rad instead of 3e-14) at half the cost; 5 breaks the brake and the symmetry
    #: (tests/test_bullet_plant.py). 50 costs ~520 us a step, too slow for 2x real time at 1 kHz.
    solver_iterations: int = 10
    #: Largest gear-constraint angle error before the run is stopped (rad).
    gear_error_max: float = 0.05
    #: Normal pressure of each road wheel's piece of the contact: "wheel_loads" (each piece
    #: carries its own wheel's load, so load transfer and pitch change the traction) or
    #: "uniform" (the total load spread evenly, as the paper's model assumes; for telling the
    #: load transfer's share of an engine difference from the rest).
    contact_pressure: str = "wheel_loads"
    #: Relaxation length of the track shear (m): the slip state lags the kinematic slip over
    #: this travel, which keeps a start from rest free of chatter (tyre-model practice). A
    #: track's shear profile j = i x re-forms only as the belt travels through its contact: a
    #: brush model gives L/3 = 0.89 m at small slip, shorter towards the peak and no
    #: first-order equivalent at it (README, "How long the relaxation length should be";
    #: no measured value for tracks found). 0.2 m: with 0.05 m the closed loop at the paper's
    #: lam = 8/s oscillated on the stiff snow_literature (8.7 m/s after 5 s against 13.75 on
    #: the paper's model; now 13.55).
    relaxation_length: float = 0.2
    #: How the shear follows the slip: "relaxation" (a first-order slip state per side with
    #: the relaxation length above and low-speed damping, :mod:`~stctv_bullet.plants.bullet.slip`)
    #: or "history" (the shear displacement along the contact carried with the belt,
    #: ``terrain.ShearHistory``: the brush model, no relaxation length; README, "The shear's
    #: history").
    track_shear: str = "relaxation"
    #: Speed (m/s) below which the transient slip gets extra damping, faded out as
    #: 0.5 (1 + cos(pi v / this)). The relaxation's own damping ratio grows as v / (2 sigma
    #: omega) ~ v / 8 m/s for the track mode (omega ~ 80 rad/s): about 0.5 at this speed.
    low_speed_damping_speed: float = 4.0
    #: Coulomb coefficient of the sideways grip Bullet's contact gives the road wheels (-):
    #: tan(phi) of frozen snow's 19.7 deg shearing angle (PHYSICS section 5), an estimate.
    lateral_friction: float = 0.36
    #: Settling on the suspension before t = 0 (s), with critically damped torsion bars.
    settle_time: float = 0.4
    #: Ground-speed sensor mount (m) in the vehicle frame (x forward from the middle of the
    #: track contact, y left, z up from the ground at ride height): hull front, belly height.
    speed_sensor_position: tuple[float, float, float] = (2.43, 0.0, 0.43)
    #: Accelerometer mount (m), same frame: on the hull floor above the middle of the contact.
    accelerometer_position: tuple[float, float, float] = (0.0, 0.0, 0.5)


@dataclass(frozen=True)
class Scenario:
    """One run: what is simulated, for how long, and how it is measured and controlled."""

    name: str = "unnamed"
    description: str = ""
    run: RunParams = field(default_factory=RunParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    terrain: TerrainParams = field(default_factory=TerrainParams)
    initial: InitialState = field(default_factory=InitialState)
    driver: DriverParams = field(default_factory=DriverParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    bullet: BulletParams = field(default_factory=BulletParams)
    #: A second ground the vehicle drives onto, or None: the same ground throughout.
    terrain_change: TerrainChange | None = None
    #: Names of the presets the vehicle and terrain were built from.
    vehicle_preset: str = "m113"
    terrain_preset: str = "frozen_snow"
    #: Source file, for messages.
    source: str = ""

    @property
    def braking(self) -> bool:
        """True when the driver brakes (negative torque demand)."""
        return self.driver.torque < 0.0

    @property
    def label(self) -> str:
        """The name for figure legends: with the slope and the change of ground, where there
        are."""
        return self._label(self.name)

    @property
    def title(self) -> str:
        """The name for figure titles: the label with the ground it starts on
        (``accel_frozen_snow on frozen_snow (kw 0.1), 5.71 deg uphill``)."""
        return self._label(f"{self.name} on {ground_name(self.terrain, self.terrain_preset)}")

    def _label(self, label: str) -> str:
        """``label`` with the slope and the change of ground, where there are."""
        grade = self.terrain.grade_deg
        if grade != 0.0:
            label += f", {abs(grade):g} deg {'uphill' if grade > 0.0 else 'downhill'}"
        change = self.terrain_change
        if change is not None:
            label += f", onto {change.name(self.terrain)} from {change.distance:g} m"
        return label
