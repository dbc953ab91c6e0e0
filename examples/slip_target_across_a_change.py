"""Which slip target suits a drive that runs onto another snow: a sweep of
``controller.slip_target`` on frozen snow alone and with the literature snow from 3 m on
(``[terrain_change]``), all runs integrated at once on the paper's model, beside each
ground's traction at the target and the drive without traction control.

    python examples/slip_target_across_a_change.py            # six targets, 5 s each
    python examples/slip_target_across_a_change.py --quick    # three targets, 2.5 s

The STCTV holds whatever slip it is given, on either ground (the final slip is the target's).
Which slip is best is the ground's: frozen snow's traction peaks at 0.2, the literature snow's
(the same snow with its measured shear modulus) at 0.018, where frozen snow gives a third of
its peak. So no one target is best on both: past the change frozen snow's 0.2 pulls a fifth
less than the new snow's peak, and the new snow's peak target crawls on the frozen snow
before it. Over this drive the best fixed target lies between the two grounds' peaks, and
traction control still beats the fixed torque of ``accel_frozen_snow_no_tc``.
"""

from __future__ import annotations

import argparse

from stctv_bullet.batch import run_batch
from stctv_bullet.params import TERRAIN_PRESETS
from stctv_bullet.scenario import find_scenario, read_scenario_dict, scenario_from_dict
from stctv_bullet.terrain import normal_load, tractive_force

#: Where the literature snow begins (m ahead of the front of the track contact at t = 0).
CHANGE_DISTANCE = 3.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="three targets, 2.5 s")
    args = parser.parse_args()
    duration = 2.5 if args.quick else 5.0  # s
    targets = [0.02, 0.1, 0.2] if args.quick else [0.02, 0.05, 0.1, 0.15, 0.2, 0.3]
    # Every run of the table in one batch: each target on each ground, and the drive
    # without traction control (None) on each.
    runs, keys = [], []
    for target in [*targets, None]:
        name = "accel_frozen_snow" if target is not None else "accel_frozen_snow_no_tc"
        path = find_scenario(name)
        for course in ("alone", "onto"):
            data = read_scenario_dict(path)
            data["scenario"]["duration"] = duration
            if target is not None:
                data["controller"]["slip_target"] = target
            if course == "onto":
                data["terrain_change"] = {"distance": CHANGE_DISTANCE,
                                          "preset": "snow_literature"}
            runs.append(scenario_from_dict(data, str(path)))
            keys.append((target, course))
    speeds = {}
    for key, summary in zip(keys, run_batch(runs).summaries):
        if summary["status"] != "completed":  # an end this table does not expect: say which
            raise SystemExit(f"{key}: {summary['status']} at {summary['duration']:.2f} s: "
                             f"{summary['reason']}")
        speeds[key] = summary["final_speed"]
    scenario = runs[0]
    vehicle, weight = scenario.vehicle, normal_load(scenario.vehicle, scenario.terrain)
    frozen, literature = scenario.terrain, TERRAIN_PRESETS["snow_literature"]
    print(f"{'slip target':>11} {'H/W frozen':>10} {'H/W literature':>14} "
          f"{'speed, frozen (m/s)':>19} {'speed, onto literature (m/s)':>28}")
    for target in targets:
        ratios = [tractive_force(target, weight, vehicle, ground) / weight
                  for ground in (frozen, literature)]
        print(f"{target:>11g} {ratios[0]:>10.3f} {ratios[1]:>14.3f} "
              f"{speeds[target, 'alone']:>19.2f} {speeds[target, 'onto']:>28.2f}")
    print(f"{'no TC':>11} {'':>10} {'':>14} {speeds[None, 'alone']:>19.2f} "
          f"{speeds[None, 'onto']:>28.2f}")
    print(f"speeds after {duration:g} s from rest; the literature snow from "
          f"{CHANGE_DISTANCE:g} m on; H/W at the target (closed form)")


if __name__ == "__main__":
    main()
