"""The M113's multibody, generated from :class:`~stctv_bullet.params.VehicleParams`.

One source of truth: every mass, inertia and position of the URDF is computed here from the
vehicle parameters, and ``assets/m113/m113.urdf`` is this module's output for the default
parameters (a test regenerates it and compares). Run ``python -m stctv_bullet.plants.bullet.urdf``
to rewrite the file after changing the parameters.

Frames
------
The *vehicle frame* has x forward from the middle of the track contact, y to the left and z up
from the ground, with the vehicle at its design ride height. The URDF's base link (the hull) has
its frame at the hull link's centre of mass (PyBullet reports a base's pose at its centre of
mass; putting the link frame there removes one offset from every reading).

Mass split (see ``assets/m113/README.md``)
------------------------------------------
- Running gear per side from Chrono's M113: sprocket, idler, five road wheels, five arms.
- Track belt per side = (mass - hull_mass)/2 - running gear. Its *translation* is lumped into
  the hull link (the belt is carried along with the hull; its ground run is at rest on the
  ground and its top run moves at twice the speed, so on average it moves with the hull). Its
  *rotation* (the belt runs round the hull at the track speed) is lumped into the sprocket's
  spin inertia, sized so that the side's inertia referred to the sprocket equals ``jw``.
- The hull link's centre of mass is placed so that the whole vehicle's centre of mass lies
  over the middle of the track contact: at rest all ten road wheels carry equal loads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ...params import GRAVITY, Scenario, VehicleParams
from ...scenario import ScenarioError

#: The committed URDF of the default vehicle.
ASSET_PATH = Path(__file__).resolve().parents[3] / "assets" / "m113" / "m113.urdf"

#: Sides of the vehicle and the sign of their y coordinate (left is +y).
SIDES: tuple[tuple[str, float], ...] = (("left", 1.0), ("right", -1.0))

# Layout of the parts that never touch the ground. Estimates from M113 drawings: only the
# visuals and the hull's (compensated) centre-of-mass offset depend on them.
#: Sprocket centre ahead of the front road-wheel centre (m).
SPROCKET_AHEAD_OF_FRONT_WHEEL = 0.62
#: Sprocket centre height above the ground (m): its rim clears the ground by 0.45 m.
SPROCKET_CENTRE_HEIGHT = 0.70
#: Idler centre behind the rear road-wheel centre (m).
IDLER_BEHIND_REAR_WHEEL = 0.62
#: Idler centre height above the ground (m).
IDLER_CENTRE_HEIGHT = 0.60
#: Road-wheel and idler visual width (m). Chrono ``M113_RoadWheel``: 2 x 0.181 + 0.051 gap.
WHEEL_VISUAL_WIDTH = 0.413
#: Suspension-arm visual radius (m). Chrono ``M113_Suspension``.
ARM_VISUAL_RADIUS = 0.03
#: Suspension-arm inertia about its own long axis (kg m^2). Chrono ``M113_Suspension``.
ARM_AXIAL_INERTIA = 0.37
#: Suspension travel from the ride position to each bump stop (rad): the arm joints' limits.
#: The M113 road wheel moves about 0.15 m up and down, i.e. +-0.5 rad on a 0.3 m arm.
ARM_TRAVEL = 0.5

Vector = tuple[float, float, float]


@dataclass(frozen=True)
class WheelStation:
    """One road wheel and its trailing arm, in the vehicle frame at ride height."""

    side: str
    #: 0 is the front wheel of the side, 4 the rear one.
    index: int
    #: Arm pivot on the hull (m).
    pivot: Vector
    #: Road-wheel centre (m).
    centre: Vector

    @property
    def arm_joint(self) -> str:
        return f"{self.side}_arm_{self.index}_pivot"

    @property
    def wheel_joint(self) -> str:
        return f"{self.side}_road_wheel_{self.index}_spin"


@dataclass(frozen=True)
class VehicleLayout:
    """Masses, inertias and positions of every link, derived from :class:`VehicleParams`.

    Parameters
    ----------
    vehicle : VehicleParams
    """

    vehicle: VehicleParams

    # ---- geometry -------------------------------------------------------------------------
    @property
    def arm_ride_angle(self) -> float:
        """Arm angle below the horizontal at ride height (rad)."""
        return math.radians(self.vehicle.arm_ride_angle_deg)

    @property
    def arm_horizontal_lever(self) -> float:
        """Horizontal distance from an arm's pivot to its wheel centre at ride height (m)."""
        return self.vehicle.arm_length * math.cos(self.arm_ride_angle)

    @property
    def road_wheel_x(self) -> tuple[float, ...]:
        """Road-wheel centres of one side ahead of the middle of the contact (m), front first.

        Evenly spaced and centred on the middle of the contact, so on the vehicle's centre of
        mass too (see :attr:`hull_origin`); both sides alike.
        """
        v = self.vehicle
        n = v.road_wheels_per_side
        return tuple((0.5 * (n - 1) - k) * v.road_wheel_spacing for k in range(n))

    @property
    def contact_piece_edges(self) -> tuple[float, ...]:
        """Edges of the road wheels' pieces of a track's contact, behind its front (m).

        The contact length is split into ``road_wheels_per_side`` equal pieces; wheel k (front
        first) carries the piece between edges k and k + 1.
        """
        v = self.vehicle
        n = v.road_wheels_per_side
        piece = v.track_length / n
        # The rear edge too is n * piece, which can differ from track_length in the last bit:
        # the plant's shear and the load-transfer estimate must use the very same pieces.
        return tuple(k * piece for k in range(n + 1))

    def stations(self) -> list[WheelStation]:
        """The ten road-wheel stations, left side first, each side front to back."""
        v = self.vehicle
        lever_x = self.arm_horizontal_lever
        lever_z = v.arm_length * math.sin(self.arm_ride_angle)
        wheel_x = self.road_wheel_x
        result = []
        for side, sign in SIDES:
            for k, x in enumerate(wheel_x):
                y = sign * 0.5 * v.gauge
                z = v.road_wheel_radius
                # Trailing arm: the pivot is ahead of and above the wheel it carries.
                result.append(WheelStation(side, k, (x + lever_x, y, z + lever_z), (x, y, z)))
        return result

    def sprocket_centre(self, sign: float) -> Vector:
        """Sprocket centre (m): at the front, above the ground."""
        v = self.vehicle
        x_front = self.road_wheel_x[0]
        return (x_front + SPROCKET_AHEAD_OF_FRONT_WHEEL, sign * 0.5 * v.gauge, SPROCKET_CENTRE_HEIGHT)

    def idler_centre(self, sign: float) -> Vector:
        """Idler centre (m): at the rear, above the ground."""
        v = self.vehicle
        x_rear = self.road_wheel_x[-1]
        return (x_rear - IDLER_BEHIND_REAR_WHEEL, sign * 0.5 * v.gauge, IDLER_CENTRE_HEIGHT)

    @property
    def hull_box_height(self) -> float:
        """Height of the hull box, belly to roof (m)."""
        return self.vehicle.hull_roof_height - self.vehicle.ground_clearance

    # ---- masses ---------------------------------------------------------------------------
    @property
    def running_gear_mass_per_side(self) -> float:
        """Sprocket, idler, road wheels and arms of one side (kg)."""
        v = self.vehicle
        return v.sprocket_mass + v.idler_mass + v.road_wheels_per_side * (v.road_wheel_mass + v.arm_mass)

    @property
    def belt_mass_per_side(self) -> float:
        """One track belt (kg): whatever ``mass`` leaves after the hull and the running gear."""
        belt = self._belt_mass_left()
        if belt < 0.0:
            raise ValueError(f"hull and running gear weigh more than the vehicle ({belt:.1f} kg belt)")
        return belt

    def _belt_mass_left(self) -> float:
        """What ``mass`` leaves a belt (kg), negative where the bodies outweigh it."""
        v = self.vehicle
        return 0.5 * (v.mass - v.hull_mass) - self.running_gear_mass_per_side

    @property
    def hull_link_mass(self) -> float:
        """Hull body plus the translating mass of both belts (kg)."""
        return self.vehicle.mass - 2.0 * self.running_gear_mass_per_side

    @property
    def sprocket_link_spin_inertia(self) -> float:
        """Sprocket link's spin inertia (kg m^2): gear, axle and the belt's rotation.

        The belt's share closes the side's referred inertia to ``jw`` exactly.
        """
        v = self.vehicle
        return v.jw - self.referred_inertia_without_sprocket_link()

    def referred_inertia_without_sprocket_link(self) -> float:
        """Road wheels and idler of one side referred to the sprocket (kg m^2)."""
        v = self.vehicle
        wheel_ratio = v.r / v.road_wheel_radius
        idler_ratio = v.r / v.idler_radius
        return (
            v.road_wheels_per_side * v.road_wheel_spin_inertia * wheel_ratio**2
            + v.idler_spin_inertia * idler_ratio**2
        )

    @property
    def belt_spin_inertia(self) -> float:
        """The belt's rotational share of the sprocket link's spin inertia (kg m^2)."""
        share = self._belt_spin_left()
        if share < 0.0:
            raise ValueError(f"running gear alone exceeds jw = {self.vehicle.jw} kg m^2")
        return share

    def _belt_spin_left(self) -> float:
        """What ``jw`` leaves the belt's spin (kg m^2), negative where the gear exceeds it."""
        v = self.vehicle
        return self.sprocket_link_spin_inertia - v.sprocket_spin_inertia - v.sprocket_axle_inertia

    def problems(self) -> list[tuple[str, str, tuple[str, ...]]]:
        """What keeps this vehicle from being built as a multibody: (``[vehicle]`` key, what
        is wrong, the other ``[vehicle]`` keys it depends on), none for a vehicle the engine
        can build.

        The multibody's bodies must add up to ``mass`` and ``jw`` with a belt of positive
        mass and spin inertia, and its hull must have a height: otherwise the URDF would hold
        a negative mass or inertia, and Bullet runs it without a word (a sprocket of
        -7 kg m^2 at ``jw = 1`` holds the vehicle still under full torque).
        """
        v = self.vehicle
        found = []
        belt = self._belt_mass_left()
        if belt < 0.0:
            heavy = v.mass - 2.0 * belt
            problem = (f"{v.mass:g} kg is less than the multibody's hull and running gear "
                       f"weigh ({heavy:.6g} kg, without track belts)")
            found.append(("mass", problem, ("hull_mass", "sprocket_mass", "idler_mass",
                                            "road_wheel_mass", "arm_mass",
                                            "road_wheels_per_side")))
        spin = self._belt_spin_left()
        if spin < 0.0:
            gear = v.jw - spin
            problem = (f"{v.jw:g} kg m^2 is less than the multibody's running gear alone gives "
                       f"its sprocket ({gear:.6g} kg m^2, without the belt)")
            found.append(("jw", problem, ("sprocket_spin_inertia", "sprocket_axle_inertia",
                                          "road_wheel_spin_inertia", "idler_spin_inertia",
                                          "r", "road_wheel_radius", "idler_radius",
                                          "road_wheels_per_side")))
        if self.hull_box_height <= 0.0:
            problem = (f"{v.ground_clearance:g} m is not below the hull's roof "
                       f"(hull_roof_height {v.hull_roof_height:g} m)")
            found.append(("ground_clearance", problem, ("hull_roof_height",)))
        return found

    def arm_centre_of_mass(self, station: WheelStation) -> Vector:
        """Arm's centre of mass (m): midway between pivot and wheel centre."""
        return tuple(0.5 * (a + b) for a, b in zip(station.pivot, station.centre))  # type: ignore[return-value]

    def _parts(self) -> list[tuple[float, Vector]]:
        """(mass, centre of mass) of every link but the hull."""
        v = self.vehicle
        parts: list[tuple[float, Vector]] = []
        for _, sign in SIDES:
            parts.append((v.sprocket_mass, self.sprocket_centre(sign)))
            parts.append((v.idler_mass, self.idler_centre(sign)))
        for station in self.stations():
            parts.append((v.arm_mass, self.arm_centre_of_mass(station)))
            parts.append((v.road_wheel_mass, station.centre))
        return parts

    @property
    def belt_centroid_height(self) -> float:
        """Height of a track belt's centre of mass above the ground (m).

        The belt as a closed polyline: the ground run under the road wheels, the front run up
        to the top of the sprocket, the top run back to the top of the idler, the rear run down
        to the ground; uniform mass per length (single-pin shoes). 0.51 m for the M113.
        """
        v = self.vehicle
        x_front, x_rear = self.road_wheel_x[0], self.road_wheel_x[-1]
        sprocket, idler = self.sprocket_centre(1.0), self.idler_centre(1.0)
        path = [
            (x_rear, 0.0),
            (x_front, 0.0),
            (sprocket[0], sprocket[2] + v.r),
            (idler[0], idler[2] + v.idler_radius),
            (x_rear, 0.0),
        ]
        length = moment = 0.0
        for (xa, za), (xb, zb) in zip(path[:-1], path[1:]):
            piece = math.hypot(xb - xa, zb - za)
            length += piece
            moment += piece * 0.5 * (za + zb)
        return moment / length

    @property
    def hull_box_centre_height(self) -> float:
        """Height of the hull box's centre above the ground (m)."""
        return 0.5 * (self.vehicle.ground_clearance + self.vehicle.hull_roof_height)

    @property
    def hull_origin(self) -> Vector:
        """Hull link's centre of mass = base-link frame origin, in the vehicle frame (m).

        Its x puts the vehicle's centre of mass over the middle of the contact. Its z is that of
        the hull body (the middle of the hull box) and both belts' translating mass (at the
        belt's own centroid, far lower): lumping the belts at hull height would put the
        vehicle's centre of mass 0.13 m too high and overstate the load transfer by 14 %.
        """
        v = self.vehicle
        moment_x = sum(m * c[0] for m, c in self._parts())
        belts = self.hull_link_mass - v.hull_mass
        z = (v.hull_mass * self.hull_box_centre_height + belts * self.belt_centroid_height) \
            / self.hull_link_mass
        return (-moment_x / self.hull_link_mass, 0.0, z)

    @property
    def centre_of_mass(self) -> Vector:
        """Whole vehicle's centre of mass in the vehicle frame (m)."""
        parts = self._parts() + [(self.hull_link_mass, self.hull_origin)]
        total = sum(m for m, _ in parts)
        return tuple(sum(m * c[i] for m, c in parts) / total for i in range(3))  # type: ignore[return-value]

    # ---- suspension preload ---------------------------------------------------------------
    @property
    def static_wheel_load(self) -> float:
        """Ground normal load of one road wheel at rest (N): equal for all by construction."""
        v = self.vehicle
        return v.mass * GRAVITY / (len(SIDES) * v.road_wheels_per_side)

    @property
    def torsion_neutral_angle(self) -> float:
        """Arm angle (rad, URDF joint coordinate, + raises the wheel) of an unloaded torsion bar.

        At ride height (joint angle 0) the bar's preload ``k (0 - neutral)`` balances the moment
        about the pivot of the wheel's ground load less the weights of the wheel and of the arm.
        """
        v = self.vehicle
        lever = self.arm_horizontal_lever
        moment = lever * (self.static_wheel_load - v.road_wheel_mass * GRAVITY) - 0.5 * lever * v.arm_mass * GRAVITY
        return -moment / v.torsion_stiffness

    @property
    def torsion_critical_damping(self) -> float:
        """Torsion-bar damping (N m s/rad) that critically damps one corner's bounce.

        Corner: a quarter-tenth of the mass on the bar's vertical stiffness k / lever^2;
        c_vertical = 2 sqrt(k_v m), referred to the bar by lever^2.
        """
        v = self.vehicle
        lever = self.arm_horizontal_lever
        corner_mass = v.mass / (len(SIDES) * v.road_wheels_per_side)
        return 2.0 * lever * math.sqrt(v.torsion_stiffness * corner_mass)


# ---- URDF text --------------------------------------------------------------------------------
def _num(x: float) -> str:
    """A float as the shortest text that reads back to the same double."""
    return repr(float(x)) if x != 0.0 else "0"


def _vec(v: Vector) -> str:
    return " ".join(_num(c) for c in v)


def _sub(a: Vector, b: Vector) -> Vector:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _inertial(mass: float, ixx: float, iyy: float, izz: float, origin: Vector = (0.0, 0.0, 0.0), rpy: Vector = (0.0, 0.0, 0.0)) -> str:
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_vec(origin)}" rpy="{_vec(rpy)}"/>\n'
        f'      <mass value="{_num(mass)}"/>\n'
        f'      <inertia ixx="{_num(ixx)}" ixy="0" ixz="0" iyy="{_num(iyy)}" iyz="0" izz="{_num(izz)}"/>\n'
        "    </inertial>\n"
    )


def _wheel_visual(radius: float, width: float, material: str) -> str:
    # URDF cylinders lie along z: roll them by 90 deg onto the spin axis y.
    return (
        "    <visual>\n"
        f'      <origin xyz="0 0 0" rpy="{_num(math.pi / 2)} 0 0"/>\n'
        f'      <geometry><cylinder radius="{_num(radius)}" length="{_num(width)}"/></geometry>\n'
        f'      <material name="{material}"/>\n'
        "    </visual>\n"
    )


def _joint(name: str, kind: str, parent: str, child: str, origin: Vector, limits: tuple[float, float] | None = None) -> str:
    limit = ""
    if limits is not None:
        limit = f'    <limit lower="{_num(limits[0])}" upper="{_num(limits[1])}" effort="0" velocity="0"/>\n'
    return (
        f'  <joint name="{name}" type="{kind}">\n'
        f'    <parent link="{parent}"/>\n'
        f'    <child link="{child}"/>\n'
        f'    <origin xyz="{_vec(origin)}" rpy="0 0 0"/>\n'
        '    <axis xyz="0 1 0"/>\n'
        f"{limit}"
        '    <dynamics damping="0" friction="0"/>\n'
        "  </joint>\n"
    )


def urdf_text(vehicle: VehicleParams) -> str:
    """The URDF of the vehicle (text).

    Only the road wheels have collision shapes, spheres of the road-wheel radius at the wheel
    centres, carried by the (non-spinning) trailing arms: the sprocket,
    idler, arms and hull never touch the ground, and spheres are the shape on which Bullet's
    anisotropic friction works (ENGINE_NOTES).
    """
    v = vehicle
    layout = VehicleLayout(v)
    hull = layout.hull_origin
    box = (v.hull_length, v.hull_width, layout.hull_box_height)
    m_hull = layout.hull_link_mass
    out = [
        '<?xml version="1.0"?>\n',
        "<!-- Generated by stctv_bullet/plants/bullet/urdf.py from VehicleParams: do not edit.\n",
        "     Sources and the mass/inertia split: assets/m113/README.md. -->\n",
        '<robot name="m113">\n',
        '  <material name="hull_green"><color rgba="0.33 0.38 0.25 1"/></material>\n',
        '  <material name="rubber"><color rgba="0.12 0.12 0.12 1"/></material>\n',
        '  <material name="steel"><color rgba="0.55 0.55 0.55 1"/></material>\n',
        '  <link name="hull">\n',
        # Box inertia of the hull link (hull body and both belts' translation).
        _inertial(
            m_hull,
            m_hull / 12.0 * (box[1] ** 2 + box[2] ** 2),
            m_hull / 12.0 * (box[0] ** 2 + box[2] ** 2),
            m_hull / 12.0 * (box[0] ** 2 + box[1] ** 2),
        ),
        "    <visual>\n",
        f'      <origin xyz="{_vec(_sub((0.0, 0.0, layout.hull_box_centre_height), hull))}" rpy="0 0 0"/>\n',
        f'      <geometry><box size="{_vec(box)}"/></geometry>\n',
        '      <material name="hull_green"/>\n',
        "    </visual>\n",
        "  </link>\n",
    ]
    sprocket_iyy = layout.sprocket_link_spin_inertia
    # The belt's rotation is lumped as a thin disc: transverse = spin / 2 keeps the tensor
    # physical (triangle inequality) where the gear's own transverse inertia is too small.
    sprocket_ixx = max(v.sprocket_transverse_inertia, 0.5 * sprocket_iyy)
    for side, sign in SIDES:
        name = f"{side}_sprocket"
        out.append(f'  <link name="{name}">\n')
        out.append(_inertial(v.sprocket_mass, sprocket_ixx, sprocket_iyy, sprocket_ixx))
        out.append(_wheel_visual(v.r, v.track_width, "steel"))
        out.append("  </link>\n")
        out.append(_joint(f"{name}_spin", "continuous", "hull", name, _sub(layout.sprocket_centre(sign), hull)))
        name = f"{side}_idler"
        out.append(f'  <link name="{name}">\n')
        out.append(_inertial(v.idler_mass, v.idler_transverse_inertia, v.idler_spin_inertia, v.idler_transverse_inertia))
        out.append(_wheel_visual(v.idler_radius, WHEEL_VISUAL_WIDTH, "rubber"))
        out.append("  </link>\n")
        out.append(_joint(f"{name}_spin", "continuous", "hull", name, _sub(layout.idler_centre(sign), hull)))
    angle = layout.arm_ride_angle
    for st in layout.stations():
        arm = f"{st.side}_arm_{st.index}"
        wheel = f"{st.side}_road_wheel_{st.index}"
        arm_vector = _sub(st.centre, st.pivot)
        arm_com = (0.5 * arm_vector[0], 0.5 * arm_vector[1], 0.5 * arm_vector[2])
        # The arm's inertial frame has x along the arm (Chrono's convention for its inertia).
        out.append(f'  <link name="{arm}">\n')
        out.append(_inertial(v.arm_mass, ARM_AXIAL_INERTIA, v.arm_inertia, v.arm_inertia, arm_com, (0.0, -angle, 0.0)))
        out.append("    <visual>\n")
        out.append(f'      <origin xyz="{_vec(arm_com)}" rpy="0 {_num(math.pi / 2 - angle)} 0"/>\n')
        out.append(f'      <geometry><cylinder radius="{_num(ARM_VISUAL_RADIUS)}" length="{_num(v.arm_length)}"/></geometry>\n')
        out.append('      <material name="steel"/>\n')
        out.append("    </visual>\n")
        # The road wheel's ground contact: a sphere at the wheel centre, carried by the arm,
        # which does not spin. On the spinning wheel link Bullet kept a stale second manifold
        # point per wheel above ~12 m/s (20 contact points instead of 10, 25 % dearer steps).
        out.append("    <collision>\n")
        out.append(f'      <origin xyz="{_vec(arm_vector)}" rpy="0 0 0"/>\n')
        out.append(f'      <geometry><sphere radius="{_num(v.road_wheel_radius)}"/></geometry>\n')
        out.append("    </collision>\n")
        out.append("  </link>\n")
        out.append(_joint(st.arm_joint, "revolute", "hull", arm, _sub(st.pivot, hull), (-ARM_TRAVEL, ARM_TRAVEL)))
        out.append(f'  <link name="{wheel}">\n')
        out.append(_inertial(v.road_wheel_mass, v.road_wheel_transverse_inertia, v.road_wheel_spin_inertia, v.road_wheel_transverse_inertia))
        out.append(_wheel_visual(v.road_wheel_radius, WHEEL_VISUAL_WIDTH, "rubber"))
        out.append("  </link>\n")
        out.append(_joint(st.wheel_joint, "continuous", arm, wheel, arm_vector))
    out.append("</robot>\n")
    return "".join(out)


def write_urdf(path: Path = ASSET_PATH, vehicle: VehicleParams | None = None) -> Path:
    """Write the URDF of ``vehicle`` (the default M113 if None) to ``path``; return the path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(urdf_text(vehicle or VehicleParams()))
    return path


def check_buildable(scenario: Scenario) -> None:
    """Raise :class:`~stctv_bullet.scenario.ScenarioError` for a scenario whose vehicle the
    bullet engine cannot build (:meth:`VehicleLayout.problems`, the first one), naming its
    file and ``[vehicle]`` key; the analytic engine, which has no running gear, can run it."""
    problems = VehicleLayout(scenario.vehicle).problems()
    if problems:
        key, problem, related = problems[0]
        raise ScenarioError(scenario.source or "<scenario>",
                            f"{problem}: the bullet engine cannot build this vehicle (the "
                            "analytic engine can run it)",
                            "vehicle", key, related)


if __name__ == "__main__":  # pragma: no cover - a maintenance command
    print(write_urdf())
