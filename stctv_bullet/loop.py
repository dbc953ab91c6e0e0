"""The one closed loop: plant -> sensors -> controller -> actuator -> plant.

The loop does not know which plant it drives; :func:`run_closed_loop` takes any object with the
:class:`~stctv_bullet.plants.base.Plant` interface and returns the same trajectory table.
"""

from __future__ import annotations

import math
import signal
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .actuator import Actuator, torque_step_max
from .controller import StctvController, non_finite_command
from .params import Scenario
from .plants.base import Plant, PlantDivergence, PlantState
from .results import (
    COLUMN_UNITS,
    PER_SIDE_COLUMN_UNITS,
    ROLLBACK_SPEED,
    STOP_SPEED,
    Trajectory,
    summarize,
)
from .scenario import check_scenario
from .sensors import SensorSuite
from .terrain import slip_ratio


class RolledBack(PlantDivergence):
    """The vehicle rolled backwards: a physical outcome (a grade too steep for the traction, a
    start without holding torque), not a numerical failure, beyond which the sensors, the
    estimator and the law, which model forward motion only, cannot go. The run ends with
    status "rolled_back"."""


def rolled_back(time: float, va: float) -> RolledBack:
    """The error a run ends with when the vehicle rolls backwards faster than
    :data:`~stctv_bullet.results.ROLLBACK_SPEED`: beyond what the sensors, the estimator and
    the law model (forward motion only).

    Parameters
    ----------
    time : float
        Simulated time of the row (s).
    va : float
        The vehicle's speed there (m/s), below ``-ROLLBACK_SPEED``.
    """
    return RolledBack(time, f"the vehicle rolled backwards (va = {va:.4g} m/s, past "
                                 f"-{ROLLBACK_SPEED:g} m/s): the sensors and the controller "
                                 "model forward motion only")


class RunInterrupted(Exception):
    """Raised (by a signal handler) to stop a run cleanly; the rows so far are kept.

    Parameters
    ----------
    signal_number : int
        The signal that stopped the run (2 for SIGINT, 15 for SIGTERM).
    """

    def __init__(self, signal_number: int) -> None:
        super().__init__(f"interrupted by signal {signal_number}")
        self.signal_number = signal_number


@dataclass
class RunResult:
    """What a run produced: its table, how it ended, and its summary metrics."""

    scenario: Scenario
    engine: str
    trajectory: Trajectory
    slip_target: float
    #: "completed" (duration reached), "stopped" (a braking run came to rest),
    #: "rolled_back" (the vehicle rolled backwards, :class:`RolledBack`), "interrupted" (a
    #: signal) or "diverged" (the plant failed a health check).
    status: str = "completed"
    #: Why the run ended early, for "rolled_back", "interrupted" and "diverged".
    reason: str = ""
    #: Signal number for "interrupted".
    signal_number: int | None = None
    #: Whether the rows' traction and resistance are means over the period that led to each
    #: row (the plant's ``forces_are_period_means``) rather than values at the row.
    forces_are_period_means: bool = False
    #: What the plant's own columns mean (its ``extra_descriptions``).
    column_descriptions: dict[str, str] = field(default_factory=dict)

    @property
    def controlled(self) -> np.ndarray:
        """Per row: whether the traction controller (rather than the driver) set the torque."""
        return self.trajectory.column("tc_active") > 0.5

    def raise_if_interrupted(self) -> None:
        """Raise :class:`RunInterrupted` again where a signal stopped the run, for callers that
        have no rows to keep (a sweep, the benchmark): they stop with the signal too.

        Raises
        ------
        RunInterrupted
            With the signal that stopped the run (SIGINT where none is known).
        """
        if self.status == "interrupted":
            raise RunInterrupted(self.signal_number or signal.SIGINT)

    def summary(self) -> dict:
        """Metrics of the run (see :func:`stctv_bullet.results.summarize`)."""
        columns = self.trajectory.as_dict()
        controller, period = self.scenario.controller, self.scenario.run.control_period
        metrics = summarize(columns, self.slip_target, self.scenario.braking, self.controlled,
                            period=period,
                            torque_step_max=torque_step_max(controller.torque_rate_max, period))
        metrics.update(
            scenario=self.scenario.name,
            engine=self.engine,
            status=self.status,
            interrupted=self.status == "interrupted",
            reason=self.reason,
        )
        return metrics


def run_closed_loop(
    scenario: Scenario,
    plant: Plant,
    engine: str,
    progress: Callable[[float], None] | None = None,
    boundary_layer: bool = True,
    *,
    checked: bool = False,
) -> RunResult:
    """Run a scenario on a plant through the sensors, the STCTV controller and the actuator.

    One row is recorded per control tick, at t = 0, T, 2T, ... up to the duration (or until a
    braking vehicle stops). A row is appended whole, after the tick's computations, so a run
    stopped at any point holds complete rows only.

    Parameters
    ----------
    scenario : Scenario
    plant : Plant
        A fresh plant built for this scenario.
    engine : str
        Name of the plant, for the summary.
    progress : callable, optional
        Called with the simulated time (s) after each tick.
    boundary_layer : bool
        False switches the controller to the plain ``eta sgn(S)`` law.
    checked : bool
        True: the caller has checked the scenario already (``runner.run_scenario`` does,
        before it builds the plant, which a value out of range could break).

    Returns
    -------
    RunResult
        With ``status`` "diverged", "rolled_back" or "interrupted" when the run could not
        finish; the trajectory then holds the rows up to that point.

    Raises
    ------
    ScenarioError
        A value a scenario file could not hold (:func:`~stctv_bullet.scenario.check_scenario`:
        a scenario changed in Python is checked here as a file is when it loads).
    """
    if not checked:
        check_scenario(scenario)
    run = scenario.run
    steps = run.steps_per_tick
    period = run.control_period
    ticks = run.ticks
    sensors = SensorSuite(scenario.sensors, scenario.vehicle, period, scenario.initial.vt)
    controller = StctvController(scenario, boundary_layer=boundary_layer)
    # One actuator a sprocket when each gets its own command, one for both otherwise.
    per_side = controller.per_side
    actuators = [Actuator(scenario.controller.torque_max, scenario.controller.torque_rate_max,
                          period, scenario.initial.torque) for _ in range(2 if per_side else 1)]
    actuator = actuators[0]
    units = dict(COLUMN_UNITS)
    if per_side:
        units.update(PER_SIDE_COLUMN_UNITS)
    units.update(plant.extra_units)
    extra_names = list(plant.extra_units)
    trajectory = Trajectory(units, capacity=ticks + 1)
    result = RunResult(scenario, engine, trajectory, controller.slip_target,
                       forces_are_period_means=plant.forces_are_period_means,
                       column_descriptions=dict(getattr(plant, "extra_descriptions", {})))
    radius = scenario.vehicle.r
    braking = scenario.braking
    driver = scenario.driver
    demand = driver.torque  # the law's, until a step changes it

    try:
        state: PlantState = plant.reset()
        for tick in range(ticks + 1):
            t = run.tick_time(tick)
            meas = sensors.read(state)
            if driver.steps:  # the demand of this tick, set where a step changes it
                now = driver.torque_at(t)
                if now != demand:
                    demand = now
                    controller.set_demand(demand)
            out = controller.update(meas)
            sides: tuple[float, ...] = ()
            if out.side_commands is None:
                # NaN for a NaN command: none is applied.
                torque = torque_left = torque_right = actuator.apply(out.torque_cmd)
            else:
                torque_left, torque_right = (side.apply(command) for side, command
                                             in zip(actuators, out.side_commands))
                torque = 0.5 * (torque_left + torque_right)
                sides = (torque_left, torque_right, *out.side_surfaces)
            est = out.estimate
            vt = state.vt
            va = state.va
            row = (
                t, va, vt, vt / radius, slip_ratio(va, vt),
                est.va, est.vt, est.slip, out.s, out.phi,
                out.torque_cmd, torque, state.traction, est.traction, state.resistance,
                state.accel, est.accel, state.distance,
                float(out.active),
                *sides,
                *map(state.extra.__getitem__, extra_names),
            )
            # The first five columns are finite when the true speeds are.
            if not (math.isfinite(va) and math.isfinite(vt)):
                raise PlantDivergence(t, "non-finite speeds")
            trajectory.append(row)
            if not math.isfinite(out.torque_cmd):  # the run ends after the row that shows it
                raise non_finite_command(t, est.va, est.accel, est.traction)
            if progress is not None:
                progress(t)
            if braking and va <= STOP_SPEED:
                result.status = "stopped"
                break
            if va < -ROLLBACK_SPEED:
                raise rolled_back(t, va)
            if tick == ticks:
                break
            state = plant.advance(torque_left, torque_right, steps)
    except PlantDivergence as err:
        result.status = "rolled_back" if isinstance(err, RolledBack) else "diverged"
        result.reason = str(err)
    except RunInterrupted as err:
        result.status = "interrupted"
        result.reason = str(err)
        result.signal_number = err.signal_number
    except KeyboardInterrupt:
        result.status = "interrupted"
        result.reason = "interrupted by signal 2"
        result.signal_number = 2
    return result
