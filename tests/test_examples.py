"""The examples run as a user would run them, and print what their docstrings promise."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from conftest import ROOT


def run_example(name: str) -> str:
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / name), "--quick"],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_tune_braking_finds_the_peak_slip_the_shortest_stop() -> None:
    """On frozen snow the traction peaks at 20 % slip: holding i_d = -0.2 stops shorter than
    -0.3, past the peak (measured 32.98 m against 33.58 m at lam = 8/s)."""
    out = run_example("tune_braking.py")
    table = {}
    for line in out.splitlines()[1:]:
        if line.startswith("shortest"):
            break
        target, lam, stop = (float(x) for x in line.split())
        table[target, lam] = stop
    assert len(table) == 4
    assert table[-0.2, 8.0] < table[-0.3, 8.0]
    # The scenario's own setting is the best of this grid, at the reference's 33.0 m
    # (PHYSICS section 6) within 1 %.
    assert "shortest: i_d = -0.2, lam = 8/s:" in out
    assert table[-0.2, 8.0] == pytest.approx(33.0, rel=0.01)


@pytest.mark.bullet
def test_what_if_terrain_compares_both_engines() -> None:
    """Half the cohesion lowers the traction peak by the cohesion's share of it, A c / 2 (A
    the contact area: c adds to the shear strength independently of the load), at the same
    slip (the peak's slip depends on Kw, Kr and L only); the comparison splits the engines'
    difference by force."""
    from dataclasses import replace

    from stctv_bullet.scenario import find_scenario, load_scenario
    from stctv_bullet.terrain import peak_slip, tractive_force

    out = run_example("what_if_terrain.py")
    scenario = load_scenario(find_scenario("accel_frozen_snow"))  # the example's base
    vehicle, frozen = scenario.vehicle, scenario.terrain
    half = replace(frozen, c=0.5 * frozen.c)
    peak = peak_slip(vehicle, frozen)
    assert peak_slip(vehicle, half) == pytest.approx(peak, abs=1e-6)
    drop = tractive_force(peak, vehicle.weight, vehicle, frozen) - tractive_force(
        peak, vehicle.weight, vehicle, half)
    # H = Kr (A c + W tan phi) x the mean shear fraction, at the peak the same for both
    fraction = tractive_force(peak, vehicle.weight, vehicle, frozen) / (
        frozen.kr * (2 * vehicle.track_width * vehicle.track_length * frozen.c
                     + vehicle.weight * frozen.tan_phi))
    area = 2 * vehicle.track_width * vehicle.track_length
    assert drop == pytest.approx(frozen.kr * area * 0.5 * frozen.c * fraction, rel=1e-12)
    for label, terrain in (("frozen snow", frozen), ("half cohesion", half)):
        ratio = tractive_force(peak, vehicle.weight, vehicle, terrain) / vehicle.weight
        assert (f"{label}: c = {terrain.c:.0f} Pa, traction peak H/W = {ratio:.3f} "
                f"at slip {peak:.3f}") in out
    assert ("accel_half_cohesion on frozen_snow, half cohesion: analytic (completed) and bullet "
            "(completed); difference: bullet against analytic") in out
    assert "final speed difference by the force it comes from (measured): load transfer" in out


def test_climb_grades_knows_the_slope_or_rolls_back() -> None:
    """Knowing the grade, the vehicle climbs every grade of the quick grid up to 12 deg, ever
    slower; at 16 deg, just under the closed form's 16.2 deg at 1 m/s, the realistic sensors'
    noise near rest costs it its little speed and it rolls back (with ideal sensors it climbs,
    0.31 m/s after 5 s), as at 20 deg. Blind to the grade it rolls back from 4 to 12 deg
    (measured 1.43, 0.80 and 1.28 s), its H short by M g sin(grade); at 16 deg its tracks spin
    and it slides back at 0.07 m/s, below the 0.1 m/s at which a run ends."""
    out = run_example("climb_grades.py")
    lines = out.splitlines()
    assert lines[0].split()[0] == "grade"
    known, blind = {}, {}
    for line in lines[1:7]:
        # right-aligned columns: at least two spaces between them, one within a cell
        grade, known_cell, blind_cell = re.split(r"\s{2,}", line.strip())
        known[float(grade)], blind[float(grade)] = known_cell, blind_cell
    assert list(known) == [0.0, 4.0, 8.0, 12.0, 16.0, 20.0]
    climbed = [float(known[g]) for g in (0.0, 4.0, 8.0, 12.0)]
    assert climbed == sorted(climbed, reverse=True) and climbed[-1] > 1.0
    assert known[0.0] == blind[0.0]  # on level ground the two are one run
    for grade in (4.0, 8.0, 12.0, 20.0):
        assert blind[grade].startswith("rolls back"), grade
    assert -0.1 < float(blind[16.0]) < 0.0
    assert known[16.0].startswith("rolls back") and known[20.0].startswith("rolls back")
    assert "climbs up to 16.2 deg at 1 m/s" in lines[7]


def test_slip_target_across_a_change_shows_no_target_suits_both_grounds() -> None:
    """Frozen snow's H/W at the targets are the reference's (PHYSICS section 5: 0.106, 0.286,
    0.318 at 0.02, 0.1, 0.2); the literature snow's peak lies near 0.02. On frozen snow alone
    the drive is fastest at 0.2; onto the literature snow from 3 m, 0.2 loses speed to the
    weaker shear past its peak (measured 6.68 against 7.03 m/s after 2.5 s) and 0.02 gains
    (3.01 against 2.81); traction control beats the fixed torque on both grounds."""
    out = run_example("slip_target_across_a_change.py")
    lines = out.splitlines()
    assert lines[0].split()[:2] == ["slip", "target"]
    rows = {}
    for line in lines[1:4]:
        target, frozen, literature, alone, onto = (float(x) for x in line.split())
        rows[target] = frozen, literature, alone, onto
    assert list(rows) == [0.02, 0.1, 0.2]
    assert [round(rows[t][0], 3) for t in rows] == [0.106, 0.286, 0.318]
    assert rows[0.02][1] > rows[0.1][1] > rows[0.2][1]  # past the literature snow's peak
    alone = [rows[t][2] for t in rows]
    assert alone == sorted(alone)  # frozen snow alone: the faster the nearer its peak
    assert rows[0.2][3] < rows[0.2][2] - 0.2
    assert rows[0.02][3] > rows[0.02][2] + 0.1
    no_tc = lines[4].split()
    assert no_tc[:2] == ["no", "TC"]
    assert float(no_tc[2]) < rows[0.2][2] and float(no_tc[3]) < rows[0.2][3]
    assert "the literature snow from 3 m on" in lines[5]


@pytest.mark.slow
@pytest.mark.bullet
def test_the_acceptance_tests_pass_on_the_shipped_tuning_and_fail_on_a_bad_one(tmp_path) -> None:
    """The example is a pytest file a team runs in CI: its ten tests pass on both engines with
    lam = 12/s (the slip in the band on 99-100 % of the rows from 1 s on, the engines' slips
    within 0.0024 of each other); a layer far too slow, lam = 0.5/s, fails them (braking: in
    the band on 0-0.3 % of the rows, 43-44 m to stop against the locked tracks' 37)."""
    import os

    env = dict(os.environ, STCTV_QUICK="1")
    example = ROOT / "examples" / "acceptance_test.py"
    # in one process: inside the parallel suite, and its runs shared by its tests' cache
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-n", "0", str(example)], capture_output=True, text=True, timeout=600,
                          check=False, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-2000:]
    assert "10 passed" in proc.stdout
    bad = tmp_path / "acceptance_test.py"
    bad.write_text(example.read_text().replace('TUNING = {"controller.lam": 12.0}',
                                               'TUNING = {"controller.lam": 0.5}'))
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(bad)], capture_output=True, text=True, timeout=600,
                          check=False, env=env, cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout[-2000:]
