"""How steep a slope of frozen snow the carrier climbs, with the estimator knowing the grade
and blind to it: a sweep of ``terrain.grade_deg`` and ``controller.grade_known`` from rest,
all runs integrated at once on the paper's model, beside the closed form's limit.

    python examples/climb_grades.py            # 0 to 20 deg by 2 deg, 5 s each
    python examples/climb_grades.py --quick    # 0, 4, 8, 12, 16, 20 deg, 3 s

The controller holds the traction peak (``slip_target = "peak"``). The closed form is the
steepest grade whose weight's share the peak traction outpulls at 1 m/s,
``H(i_peak, M g cos) - R = M g sin``. A run that rolls backwards ends (status ``rolled_back``).
Blind to the slope, the estimator's filter takes ``g sin(grade)`` for accelerometer offset,
its H falls short by ``M g sin(grade)`` and the law cuts the torque: the vehicle rolls back
from 4 deg on; on the steepest grades its tracks spin instead and it crawls or slides back
below the 0.1 m/s at which a run ends. Near the limit the realistic sensors' noise near rest
costs a start from rest the little speed it has (at 16 deg it rolls back; with
``sensors.ideal = true`` it climbs).
"""

from __future__ import annotations

import argparse

from stctv_bullet.batch import sweep
from stctv_bullet.scenario import find_scenario, read_scenario_dict, scenario_from_dict
from stctv_bullet.terrain import steepest_grade


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="six grades, 3 s")
    args = parser.parse_args()
    path = find_scenario("accel_frozen_snow")
    base = read_scenario_dict(path)
    base["controller"]["slip_target"] = "peak"
    base["scenario"]["duration"] = 3.0 if args.quick else 5.0  # s
    grades = list(range(0, 21, 4 if args.quick else 2))  # deg
    rows = sweep(base, {"terrain.grade_deg": grades, "controller.grade_known": [True, False]},
                 source=str(path))
    scenario = scenario_from_dict(base)
    limit = steepest_grade(scenario.vehicle, scenario.terrain, speed=1.0)  # m/s
    duration = base["scenario"]["duration"]
    print(f"{'grade (deg)':>11} {'known: speed (m/s)':>19} {'blind: speed (m/s)':>19}")
    table: dict[float, dict[bool, str]] = {}
    for settings, summary in rows:
        if summary["status"] == "completed":
            cell = f"{summary['final_speed']:.2f}"
        elif summary["status"] == "rolled_back":
            cell = f"rolls back {summary['duration']:.2f} s"
        else:  # an end this table does not expect: say which
            cell = f"{summary['status']} {summary['duration']:.2f} s"
        grade, known = settings["terrain.grade_deg"], settings["controller.grade_known"]
        table.setdefault(grade, {})[known] = cell
    for grade, cells in table.items():
        print(f"{grade:>11g} {cells[True]:>19} {cells[False]:>19}")
    print(f"closed form: the peak traction climbs up to {limit:.1f} deg at 1 m/s "
          f"(speeds after {duration:g} s)")


if __name__ == "__main__":
    main()
