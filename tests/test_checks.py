"""Checks of a run's or a comparison's numbers (``--check``): reading, meaning, exit status."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import analytic_run, shipped

from stctv_bullet.checks import (
    CheckError,
    CheckResult,
    check_lines,
    comparison_names,
    comparison_values,
    evaluate,
    parse_check,
    parse_checks,
    run_names,
    run_values,
)
from stctv_bullet.cli import EXIT_CHECK_FAILED, main
from stctv_bullet.compare import comparison_document
from stctv_bullet.runner import ENGINES


@pytest.mark.parametrize("text, name, magnitude, op, bound", [
    ("final_speed>=13.5", "final_speed", False, ">=", 13.5),
    ("  final_speed  <=  1e2 ", "final_speed", False, "<=", 100.0),
    ("abs(final_slip)<0.21", "final_slip", True, "<", 0.21),
    ("abs( final_slip ) > -5", "final_slip", True, ">", -5.0),
])
def test_a_check_is_read_with_its_quantity_operator_and_bound(text, name, magnitude, op,
                                                              bound) -> None:
    check = parse_check(text, run_names())
    assert (check.name, check.magnitude, check.op, check.bound) == (name, magnitude, op, bound)


@pytest.mark.parametrize("text, says", [
    ("final_speed=>5", "expected NAME OP NUMBER"),
    ("final_speed==5", "expected NAME OP NUMBER"),
    ("final_speed>=", "expected NAME OP NUMBER"),
    ("final_sped>=5", "unknown quantity 'final_sped' (did you mean 'final_speed'?)"),
    ("final_speed>=nan", "no finite number; allowed: a number in m/s"),
    ("final_speed>=inf", "no finite number"),
    ("final_speed>=fast", "no finite number"),
    ("abs(final_speed>=5", "expected NAME OP NUMBER"),
])
def test_a_check_that_cannot_be_read_is_one_line_naming_it(text, says) -> None:
    with pytest.raises(CheckError) as caught:
        parse_check(text, run_names())
    message = str(caught.value)
    assert message.startswith(f"--check {text!r}: ") and says in message
    assert "\n" not in message


def test_each_operator_means_what_it_says_at_its_bound() -> None:
    units = run_names()
    at = {op: parse_check(f"final_speed{op}2", units) for op in ("<=", ">=", "<", ">")}
    assert [at[op].passes(2.0) for op in ("<=", ">=", "<", ">")] == [True, True, False, False]
    assert [at[op].passes(1.0) for op in ("<=", ">=", "<", ">")] == [True, False, True, False]
    magnitude = parse_check("abs(final_slip)<=0.2", units)
    assert magnitude.passes(-0.2) and not magnitude.passes(-0.2000001)
    # a quantity the run does not have, or not a number, never passes
    for check in at.values():
        assert not check.passes(None) and not check.passes(math.nan)


def test_a_check_the_run_cannot_have_a_value_for_is_refused_before_it_runs() -> None:
    driving, braking = shipped("accel_frozen_snow"), shipped("brake_frozen_snow")
    with pytest.raises(CheckError, match="a driving run, which has no stop_distance"):
        parse_checks(["stop_distance<=40"], run_names(), driving)
    assert parse_checks(["stop_distance<=40"], run_names(), braking)[0].bound == 40.0
    no_tc = shipped("accel_frozen_snow_no_tc")
    with pytest.raises(CheckError, match="without traction control, which gives no settling"):
        parse_checks(["settling_time<=1"], run_names(), no_tc)
    with pytest.raises(CheckError, match="no stop_time"):  # the comparison's names too
        parse_checks(["stop_time.relative_diff<=0.03"], comparison_names(ENGINES), driving)
    # the metrics taken from 1 s on, on a shorter run
    short = replace(driving, run=replace(driving.run, duration=0.8))
    for name in ("in_band_share", "slip_error_rms", "torque_rate_rms", "rate_limited_share"):
        with pytest.raises(CheckError, match=f"last row is at 0.8 s, which gives no {name} .it "
                                             "is taken from 1 s on"):
            parse_checks([f"{name}>=0"], run_names(), short)
    # a second long, but its rows a seventh of a second apart: the last is at 0.994 s
    coarse = replace(driving, run=replace(driving.run, duration=1.0,
                                          control_rate=142.85714285714286))
    with pytest.raises(CheckError, match="last row is at 0.994 s"):
        parse_checks(["in_band_share>=0.5"], run_names(), coarse)
    assert parse_checks(["torque_rate_rms<=1e5"], run_names(), driving)[0].bound == 1e5


def test_a_run_is_checked_on_its_summary_numbers() -> None:
    result = analytic_run("accel_frozen_snow", True)
    summary = result.summary()
    checks = parse_checks(["final_speed>=13.5", "settling_time<=0.05",
                           "abs(final_slip)<=0.21"], run_names())
    outcome = evaluate(checks, run_values(summary), run_names())
    assert [r.value for r in outcome] == [summary["final_speed"], summary["settling_time"],
                                          summary["final_slip"]]
    # ideal sensors: 13.83 m/s, settled at 0.078 s (README), final slip 0.2
    assert summary["settling_time"] == pytest.approx(0.078, abs=5e-4)
    assert [r.passed for r in outcome] == [True, False, True]
    assert outcome[0].unit == "m/s" and outcome[1].unit == "s"


def test_every_name_of_a_comparison_has_its_number_in_the_document() -> None:
    """The names are listed ahead of a run (to refuse a wrong one before it starts): each must
    be a number of the comparison that the run then writes (both engines' names stand for the
    runs; a braking scenario has all the metrics)."""
    analytic = analytic_run("brake_frozen_snow", True)
    other = dataclasses.replace(analytic_run("brake_frozen_snow", False), engine="bullet")
    document = comparison_document({"bullet": other, "analytic": analytic})
    (comparison,) = document["comparisons"].values()
    values = comparison_values(comparison)
    names = comparison_names(ENGINES)
    assert set(names) <= set(values)
    metrics = comparison["metrics"]
    assert values["stop_distance.relative_diff"] == metrics["stop_distance"]["relative_diff"]
    assert values["slip_mean_abs_diff_after_1s"] == comparison["slip_mean_abs_diff_after_1s"]
    assert values["final_speed.relative_diff"] is None  # two stopped runs: none to speak of
    # ... and the other way round: every whole-trajectory number the comparison gives can be
    # checked (the row count and the time compared describe the comparison, not the runs).
    series = {key for key, value in comparison.items() if isinstance(value, (int, float))
              or value is None} - {"rows_compared", "time_compared"}
    assert series and series <= set(names)


def test_a_check_of_rows_the_driver_set_fails_with_its_reason(tmp_path: Path, capsys) -> None:
    """Under a light brake the demand passes on every row from 1 s on: the in-band share has
    no value, its check fails (exit 4), and a note says why; a demand of 0, which the law can
    never trim, is refused before the run."""
    out = tmp_path / "light"
    assert main(["run", "brake_frozen_snow", "--engine", "analytic", "--out", str(out),
                 "--set", "driver.torque=-2000.0", "--set", "scenario.duration=2.0",
                 "--check", "in_band_share>=0.9", "--check", "final_speed>=0"]) == \
        EXIT_CHECK_FAILED
    err = capsys.readouterr().err.splitlines()
    assert ("note: in_band_share has no value: the controller set none of the rows from 1 s "
            "on (where the law asks for at least the driver's torque, the demand passes as it "
            "is)") in err
    assert err[-1] == "error: 1 of 2 checks failed: in_band_share>=0.9"
    assert main(["run", "accel_frozen_snow", "--engine", "analytic", "--out",
                 str(tmp_path / "zero"), "--set", "driver.torque=0.0",
                 "--check", "settling_time<=1"]) == 2
    assert "asks for no torque, which the controller cannot trim" in capsys.readouterr().err
    assert not (tmp_path / "zero").exists()
    # the demands the rows have: a step to 0 at t = 0 is none; one after the last row is
    # refused for itself (it would change no torque the run applies)
    for steps, words in (("[[0.0, 0.0]]", "asks for no torque"),
                         ("[[9.0, 5000.0]]", "after the last torque the run applies")):
        start = "10000.0" if steps == "[[0.0, 0.0]]" else "0.0"
        assert main(["run", "accel_frozen_snow", "--engine", "analytic", "--out",
                     str(tmp_path / "zero"), "--set", f"driver.torque={start}",
                     "--set", f"driver.steps={steps}", "--set", "scenario.duration=2.0",
                     "--check", "in_band_share>=0.5"]) == 2, steps
        assert words in capsys.readouterr().err
    # a step to a demand within the run has rows to judge
    assert main(["run", "accel_frozen_snow", "--engine", "analytic", "--out",
                 str(tmp_path / "later"), "--set", "driver.torque=0.0",
                 "--set", "driver.steps=[[0.5, 10000.0]]", "--set", "scenario.duration=2.0",
                 "--check", "in_band_share>=0.5"]) == 0


def test_run_exits_4_on_a_failed_check_with_every_file_written(tmp_path: Path, capsys) -> None:
    out = tmp_path / "r"
    status = main(["run", "--engine", "analytic", "--out", str(out), "--set",
                   "scenario.duration=0.3", "--check", "final_speed>=0.5", "--check",
                   "final_speed>=100"])
    assert status == EXIT_CHECK_FAILED == 4
    captured = capsys.readouterr()
    assert captured.err.strip() == "error: 1 of 2 checks failed: final_speed>=100"
    assert "checks: 1 of 2 passed" in captured.out
    assert sorted(p.name for p in out.iterdir()) == ["plot.png", "scenario.toml", "summary.json",
                                                    "trajectory.csv"]
    recorded = json.loads((out / "summary.json").read_text())["checks"]
    speed = json.loads((out / "summary.json").read_text())["metrics"]["final_speed"]
    assert recorded == [
        {"check": "final_speed>=0.5", "value": speed, "unit": "m/s", "passed": True},
        {"check": "final_speed>=100", "value": speed, "unit": "m/s", "passed": False}]
    # all passed: 0, and a run without checks records none
    assert main(["run", "--engine", "analytic", "--out", str(out), "--set",
                 "scenario.duration=0.3", "--check", "final_speed>=0.5"]) == 0
    assert main(["run", "--engine", "analytic", "--out", str(out), "--set",
                 "scenario.duration=0.3"]) == 0
    assert "checks" not in json.loads((out / "summary.json").read_text())


def test_a_bad_check_stops_the_command_before_it_runs_or_writes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "r"
    assert main(["run", "--engine", "analytic", "--out", str(out),
                 "--check", "stop_time<=5"]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: --check 'stop_time<=5': accel_frozen_snow is a driving run, which has no "
        "stop_time (only braking runs stop)")
    assert not out.exists()


# Slow (4 s): the check logic is tested above, and the README's gate example on the default
# comparison by tests/test_readme_numbers.py, from the cached runs.
@pytest.mark.slow
@pytest.mark.bullet
def test_compare_checks_the_agreement_of_the_engines(tmp_path: Path, capsys) -> None:
    """The engine issue's slip criterion and a bound on the speeds' difference, checked on
    the comparison (1 s: the mean slip difference after 1 s is then that of one row)."""
    out = tmp_path / "cmp"
    status = main(["compare", "--out", str(out), "--set", "scenario.duration=1.2",
                   "--check", "slip_mean_abs_diff_after_1s<=0.02",
                   "--check", "abs(final_speed.relative_diff)<=1e-9"])
    assert status == EXIT_CHECK_FAILED
    document = json.loads((out / "comparison.json").read_text())
    (comparison,) = document["comparisons"].values()
    assert [c["passed"] for c in document["checks"]] == [True, False]
    assert document["checks"][1]["value"] == comparison["metrics"]["final_speed"]["relative_diff"]
    assert document["checks"][0]["value"] == comparison["slip_mean_abs_diff_after_1s"] <= 0.02
    assert capsys.readouterr().err.strip().endswith(
        "1 of 2 checks failed: abs(final_speed.relative_diff)<=1e-9")


def sweep_rows(path: Path) -> list[dict[str, str]]:
    import csv

    return list(csv.DictReader(path.read_text().splitlines()))


def test_a_sweep_checks_every_run_and_names_those_that_fail(tmp_path: Path, capsys) -> None:
    """Every row is checked: a layer far too slow (lam = 0.5/s) lets the braking slip out of
    its band, and the table says per row what failed, with the value; exit 4. A run that did
    not complete fails every check, for its numbers are a cut-short run's (a climb of 25 deg,
    past what the snow holds, rolls back)."""
    out = tmp_path / "sweep.csv"
    assert main(["sweep", "brake_frozen_snow", "--set", "controller.lam=0.5,8",
                 "--set", "scenario.duration=1.5", "--check", "in_band_share>=0.95",
                 "--out", str(out)]) == EXIT_CHECK_FAILED
    captured = capsys.readouterr()
    slow, held = sweep_rows(out)
    # the value with every digit, as its own cell (a value just past the bound must not read
    # as the bound)
    assert float(slow["in_band_share"]) < 0.95 and slow["checks_failed"] == (
        f"in_band_share>=0.95 ({slow['in_band_share']})")
    assert float(held["in_band_share"]) >= 0.95 and held["checks_failed"] == ""
    assert "checks: 1 of 2 runs passed every check" in captured.out
    assert "  run 1 (controller.lam=0.5, scenario.duration=1.5): in_band_share>=0.95" in \
        captured.out
    assert captured.err.strip() == (f"error: 1 of 2 runs failed a check; see the checks_failed "
                                    f"column of {out}")
    assert main(["sweep", "accel_frozen_snow", "--set", "terrain.grade_deg=0,25",
                 "--set", "scenario.duration=2", "--check", "final_speed>=1", "--check",
                 "distance>=0", "--out", str(out)]) == EXIT_CHECK_FAILED
    level, steep = sweep_rows(out)
    assert level["checks_failed"] == "" and steep["status"] == "rolled_back"
    assert steep["checks_failed"] == "final_speed>=1 (rolled_back); distance>=0 (rolled_back)"
    capsys.readouterr()
    # without --check the table is as it was: no such column
    assert main(["sweep", "brake_frozen_snow", "--set", "controller.lam=8",
                 "--set", "scenario.duration=0.2", "--out", str(out)]) == 0
    assert "checks_failed" not in out.read_text()
    # a check that cannot be read, or that no run of the sweep can have a value for, stops the
    # sweep before it runs; one that some runs can have fails on the others' rows
    out.unlink()
    capsys.readouterr()
    assert main(["sweep", "--set", "controller.lam=8", "--check", "speed>=1",
                 "--out", str(out)]) == 2
    assert main(["sweep", "accel_frozen_snow", "--set", "controller.lam=8,12", "--check",
                 "stop_distance<=30", "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip().endswith(
        "a driving run, which has no stop_distance (only braking runs stop); so are all the "
        "sweep's runs")
    assert not out.exists()
    assert main(["sweep", "accel_frozen_snow", "--set", "driver.torque=10000,-10000",
                 "--set", "controller.slip_target='peak'", "--set", "initial.va=5",
                 "--set", "initial.vt=5", "--set", "scenario.duration=2",
                 "--check", "stop_distance<=30", "--out", str(out)]) == EXIT_CHECK_FAILED
    driving, braking = sweep_rows(out)
    assert driving["checks_failed"] == "stop_distance<=30 (no value)"
    assert braking["checks_failed"] == ""
    # the same for a metric from 1 s on, whatever the order of the runs (a 2 s run after a
    # 0.5 s one was refused: the runs were told apart by braking and control alone)
    for durations in ("2,0.5", "0.5,2"):
        assert main(["sweep", "accel_frozen_snow", "--set", f"scenario.duration={durations}",
                     "--check", "slip_error_rms<=0.01", "--out", str(out)]) == EXIT_CHECK_FAILED
        short = next(row for row in sweep_rows(out) if row["scenario.duration"] == "0.5")
        assert short["checks_failed"] == "slip_error_rms<=0.01 (no value)"


def test_a_check_is_reported_on_one_line_in_its_own_words_with_every_digit(capsys,
                                                                          tmp_path) -> None:
    """Spacing and line breaks inside a check are not kept (a cell or a report line must not
    break); the value shown is the number compared, the magnitude for abs(), with every digit:
    32.97951109 is no pass of <= 32.9795, though six digits print both alike."""
    check = parse_check(" abs( final_slip )\n<  1e-3 ", run_names())
    assert check.text == "abs(final_slip)<1e-3"
    out = tmp_path / "r"
    assert main(["run", "brake_frozen_snow", "--engine", "analytic", "--out", str(out),
                 "--check", "stop_distance<=32.9795", "--check", "abs(final_slip) < 1e-3"]) == 4
    summary = json.loads((out / "summary.json").read_text())
    stop, slip = summary["metrics"]["stop_distance"], summary["metrics"]["final_slip"]
    lines = capsys.readouterr().out.splitlines()
    report = lines[lines.index("checks: 0 of 2 passed") + 1:]
    assert report[0].split()[3:] == [repr(stop), "m", "FAILED"]
    assert report[1].split()[3:] == [repr(abs(slip)), "FAILED"] and slip < 0
    assert [c["check"] for c in summary["checks"]] == ["stop_distance<=32.9795",
                                                        "abs(final_slip)<1e-3"]


def test_a_bound_in_per_cent_and_the_relative_differences_trap() -> None:
    """compare prints relative differences in per cent and the checks read fractions: a bound
    copied from the table (3 for +3.68 %) would be 300 % and never fail, so it is refused with
    the two ways to write it; a bound in % is a fraction of a quantity without a unit."""
    names = comparison_names(ENGINES)
    by_percent = parse_check("abs(final_speed.relative_diff)<=3%", names)
    assert by_percent.bound == 0.03 and by_percent.text == "abs(final_speed.relative_diff)<=3%"
    assert parse_check("abs(final_speed.relative_diff)<=0.03", names).bound == 0.03
    with pytest.raises(CheckError, match=r"is a fraction \(0.03 is 3 %\), so 3 would be 300 %; "
                                         r"write 0.03 or 3%"):
        parse_check("abs(final_speed.relative_diff)<=3", names)
    with pytest.raises(CheckError, match="a bound in % is for a quantity without a unit"):
        parse_check("final_speed.bullet>=13%", names)
    assert parse_check("in_band_share>=95%", run_names()).bound == 0.95
    lines = check_lines([CheckResult(by_percent, -0.0368, "-")])
    assert "0.0368 (+3.68 %)" in lines[1] and lines[1].endswith("FAILED")
    # the bound as given, not as a fraction beside a per cent (300% printed as 3 read as 3 %)
    wide = parse_check("abs(final_speed.relative_diff)<=300%", names)
    assert check_lines([CheckResult(wide, 0.0291, "-")])[1].split() == [
        "abs(final_speed.relative_diff)", "<=", "300%", "0.0291", "(+2.91", "%)", "passed"]
    # a share lies in [0, 1]: 95 would never pass
    for text in ("in_band_share>=95", "rate_limited_share.bullet<=50"):
        with pytest.raises(CheckError, match=r"is a share from 0 to 1, so \d+ would be"):
            parse_check(text, {**run_names(), **names})
    # and in per cent from 0 % to 100 %, never below 0 (950% or -5% could never fail or pass)
    for text in ("in_band_share>=950%", "in_band_share<=-5%", "in_band_share>=-0.5",
                 "rate_limited_share.bullet<=101%"):
        with pytest.raises(CheckError, match=r"is a share from 0 to 1.*which \S+ is outside"):
            parse_check(text, {**run_names(), **names})
    assert parse_check("in_band_share>=100%", run_names()).bound == 1.0
    # a share's difference and relative difference between the engines are signed
    for text, bound in (("in_band_share.difference>=-0.05", -0.05),
                        ("in_band_share.difference>=-5%", -0.05),
                        ("in_band_share.relative_diff>=-10%", -0.1),
                        ("rate_limited_share.relative_diff<=150%", 1.5)):
        assert parse_check(text, names).bound == pytest.approx(bound, rel=1e-15)
