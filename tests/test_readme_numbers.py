"""The README's numbers are what the simulator gives, to the digits the README prints.

Each number is written once, in the README; a test computes it and looks for its printed form
in the README's text (whitespace folded). A change of the physics that moves one of them fails
here until the README says what the code now does.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT, analytic_run, bullet_run

README = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())


def says(text: str) -> None:
    assert text in README, f"the README does not say {text!r}"


def test_the_analytic_reference_table() -> None:
    accel = analytic_run("accel_frozen_snow", True)
    says(f"slip {accel.trajectory.column('slip')[-1]:.4f}, "
         f"{accel.summary()['final_speed']:.2f} m/s |")
    spin = analytic_run("accel_frozen_snow_no_tc", True)
    says(f"slip {spin.trajectory.column('slip')[-1]:.3f}, "
         f"{spin.summary()['final_speed']:.2f} m/s |")
    for name in ("brake_frozen_snow", "brake_frozen_snow_no_tc"):
        summary = analytic_run(name, True).summary()
        says(f"| {summary['stop_time']:.2f} s, {summary['stop_distance']:.2f} m |")


def test_the_analytic_run_with_realistic_sensors() -> None:
    result = analytic_run("accel_frozen_snow", False)
    cols = result.trajectory.as_dict()
    late = result.controlled & (cols["t"] >= 1.5)
    deviation = float(np.max(np.abs(cols["slip"][late] - result.slip_target)))
    assert deviation <= 0.004
    says(f"the acceleration reaches {result.summary()['final_speed']:.2f} m/s and the slip "
         "stays within 0.004 of the target after 1.5 s")


@pytest.mark.bullet
def test_the_start_on_both_engines() -> None:
    ideal = analytic_run("accel_frozen_snow", True).trajectory.column("slip").max()
    realistic = analytic_run("accel_frozen_snow", False).trajectory.column("slip").max()
    says(f"the slip peaks at {ideal:.2f} (ideal sensors) or {realistic:.2f} (realistic)")
    result = bullet_run("accel_frozen_snow", False)
    cols = result.trajectory.as_dict()
    peak = int(np.argmax(cols["slip"]))
    back = cols["t"][(cols["t"] > cols["t"][peak]) & (cols["slip"] <= 0.2)][0]
    says(f"it peaks at {cols['slip'][peak]:.2f} within {cols['t'][peak] * 1e3:.0f} ms with the "
         f"realistic sensors, is back at 0.2 after {back:.2f} s and settles (within 0.02 for "
         f"good) at {result.summary()['settling_time']:.2f} s")


@pytest.mark.bullet
@pytest.mark.parametrize("name, metric, label, unit", [
    ("accel_frozen_snow", "final_speed", "final speed", "m/s"),
    ("accel_frozen_snow_no_tc", "final_speed", "final speed", "m/s"),
    ("brake_frozen_snow", "stop_distance", "stopping distance", "m"),
    ("brake_frozen_snow_no_tc", "stop_distance", "stopping distance", "m"),
])
def test_the_engines_comparison_table(name: str, metric: str, label: str, unit: str) -> None:
    analytic = analytic_run(name, True).summary()[metric]
    bullet = bullet_run(name, True).summary()[metric]
    says(f"| {name} | {label} | {analytic:.2f} {unit} | {bullet:.2f} {unit} | "
         f"{100.0 * (bullet / analytic - 1.0):+.1f} % |")


@pytest.mark.bullet
def test_the_multibody_with_and_without_traction_control() -> None:
    controlled = bullet_run("accel_frozen_snow", False).summary()["final_speed"]
    spinning = bullet_run("accel_frozen_snow_no_tc", False)
    says(f"reaches {controlled:.2f} m/s in 5 s; the fixed 5 800 N m spins the tracks to "
         f"{spinning.trajectory.column('slip')[-1]:.2f} and reaches "
         f"{spinning.summary()['final_speed']:.2f} m/s")
