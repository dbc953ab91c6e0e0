"""What every plant gives the closed loop, whatever integrates it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol


class PlantDivergence(RuntimeError):
    """The plant's state became non-finite, failed a health check or left what the model
    covers (a vehicle rolling backwards, :func:`stctv_bullet.loop.rolled_back`); the run
    must stop.

    Parameters
    ----------
    time : float
        Simulated time (s) at which the problem was found.
    reason : str
        What went wrong, for the user.
    """

    def __init__(self, time: float, reason: str) -> None:
        super().__init__(f"t = {time:.4f} s: {reason}")
        self.time = time
        self.reason = reason


@dataclass
class PlantState:
    """The true state of a tracked vehicle, as a plant reports it after a step.

    Speeds are along the hull's heading; torques and speeds per side are left and right.
    """

    #: Simulated time (s).
    t: float
    #: Vehicle (ground) speed along the heading (m/s): of the hull's centre of mass in the
    #: engine, whose distance it integrates.
    va: float
    #: Track speeds r omega of the left and right sides (m/s).
    vt_left: float
    vt_right: float
    #: Sprocket angles (rad), unwrapped.
    theta_left: float
    theta_right: float
    #: Specific force along the hull's longitudinal axis at the accelerometer (m/s^2).
    accel: float
    #: Total tractive force of both tracks along the heading (N).
    traction: float
    #: Total motion resistance (N).
    resistance: float
    #: Distance travelled along the path (m).
    distance: float
    #: Engine-specific quantities, written as extra trajectory columns.
    extra: dict[str, float] = field(default_factory=dict)
    #: Speed along the heading of the ground-speed sensor's mount (m/s), what the radar sees;
    #: None where every point of the vehicle moves at ``va`` (the paper's rigid plant). On a
    #: pitching hull the mount, ahead of and below the centre of mass, moves at ``va`` plus
    #: the pitch rate times its height above the centre of mass.
    va_at_sensor: float | None = None

    @property
    def vt(self) -> float:
        """Mean track speed of both sides (m/s)."""
        return 0.5 * (self.vt_left + self.vt_right)

    @property
    def sensor_speed(self) -> float:
        """What the ground-speed sensor sees before its own errors (m/s)."""
        return self.va if self.va_at_sensor is None else self.va_at_sensor


class Plant(Protocol):
    """A tracked vehicle the closed loop can drive.

    The loop calls :meth:`reset` once, then :meth:`advance` once per control period with the
    torques to hold over it, then :meth:`close`.
    """

    #: Names and units of the engine-specific columns in :attr:`PlantState.extra`.
    extra_units: dict[str, str]
    #: What each of those columns means, for ``summary.json`` (optional: a plant without it
    #: gets "engine quantity").
    extra_descriptions: dict[str, str]
    #: How a state's ``traction`` and ``resistance`` are sampled: the means over the control
    #: period that led to it (True: a row's force times the period is the period's impulse)
    #: or the values at the state itself (False). Integrals over a run depend on it.
    forces_are_period_means: bool

    def reset(self) -> PlantState:
        """Build the initial state of the scenario and return it."""
        ...

    def advance(self, torque_left: float, torque_right: float, steps: int) -> PlantState:
        """Hold the sprocket torques (N m) over ``steps`` physics steps; return the new state.

        Raises
        ------
        PlantDivergence
            When the state becomes non-finite or fails a health check.
        """
        ...

    def close(self) -> None:
        """Release the plant's resources."""
        ...
