"""The trajectory CSV: exact numbers, one notation, non-finite values kept."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stctv_bullet.results import (
    Trajectory,
    format_number,
    read_csv,
    settling_band,
    settling_time,
)


def _table(rows: np.ndarray) -> Trajectory:
    table = Trajectory({f"c{k}": "-" for k in range(rows.shape[1])}, capacity=len(rows))
    for row in rows:
        table.append(row)
    return table


def test_csv_reads_back_bit_for_bit(tmp_path) -> None:
    rng = np.random.default_rng(7)
    rows = rng.standard_normal((500, 6)) * 10.0 ** rng.integers(-30, 30, (500, 6))
    rows[0] = [0.0, -0.0, 5e-324, 1e300, 0.1, 1e16]
    path = tmp_path / "t.csv"
    path.write_text(_table(rows).csv_text())
    back = read_csv(path)
    got = np.column_stack([back[f"c{k}"] for k in range(6)])
    assert np.array_equal(got.view(np.uint64), rows.view(np.uint64))  # -0.0 kept too


def test_fast_table_text_equals_number_by_number_text() -> None:
    rng = np.random.default_rng(8)
    rows = rng.standard_normal((300, 4)) * 10.0 ** rng.integers(-12, 12, (300, 4))
    text = _table(rows).csv_text()
    expected = "c0,c1,c2,c3\n" + "".join(",".join(map(format_number, r)) + "\n" for r in rows.tolist())
    assert text == expected


def test_non_finite_values_are_written_as_python_reads_them(tmp_path) -> None:
    rows = np.array([[1.0, 2.5e-7], [math.nan, math.inf], [-math.inf, 3.0]])
    text = _table(rows).csv_text()
    assert text == "c0,c1\n1.0,2.5e-7\nnan,inf\n-inf,3.0\n"
    path = tmp_path / "t.csv"
    path.write_text(text)
    back = read_csv(path)
    assert np.array_equal(back["c0"], rows[:, 0], equal_nan=True)
    assert np.array_equal(back["c1"], rows[:, 1])
    assert [float(format_number(x)) for x in (0.1, 1e-5, 1e22)] == [0.1, 1e-5, 1e22]


def test_empty_table_is_its_header() -> None:
    assert Trajectory({"t": "s", "va": "m/s"}, capacity=3).csv_text() == "t,va\n"


def test_the_settling_band_is_a_tenth_of_a_small_target() -> None:
    """0.02 about the paper's 0.2 and above; a tenth of the target below, never narrower than
    the realistic sensors' ripple (0.005), so that a start at slip 0 is outside it on the
    stiff snow (peak 0.018), and never half the target or wider."""
    assert settling_band(0.2) == 0.02 and settling_band(-0.5) == 0.02
    assert settling_band(0.1) == 0.1 * 0.1 and settling_band(-0.07) == 0.1 * 0.07
    assert settling_band(0.0175) == 0.005
    # never half the target or more: a slip of 0 is not settled about a target of 0.004
    assert settling_band(0.004) == 0.002 and settling_band(-0.004) == 0.002
    assert settling_time(np.arange(3) * 0.1, np.zeros(3), 0.004) is None
    np.testing.assert_array_equal(settling_band(np.array([0.2, -0.07, 0.0175, 0.004])),
                                  [0.02, 0.1 * 0.07, 0.005, 0.002])
    t = np.arange(5) * 0.1
    # A stiff snow's start: 0 slip is 0.0175 from the target, far outside its band.
    assert settling_time(t, np.array([0.0, 0.01, 0.014, 0.0176, 0.0175]), 0.0175) == 0.2
    assert settling_time(t, np.array([0.0, 0.1, 0.19, 0.21, 0.2]), 0.2) == 0.2


def test_a_failed_atomic_write_names_its_target_not_the_temporary_file(tmp_path) -> None:
    from stctv_bullet.results import atomic_write_text

    target = tmp_path / "gone" / "trajectory.csv"
    with pytest.raises(FileNotFoundError) as err:
        atomic_write_text(target, "t\n0\n")
    assert err.value.filename == str(target)
    assert not target.parent.exists()


def test_every_metric_a_run_gives_is_in_the_metric_table_and_the_other_way_round() -> None:
    """A metric summarize() gives but the table does not name would be dropped from
    summary.json and the sweep without a word; the table's kinds of rows are what the checks
    refuse a metric by. The batch gives the same keys (tests/test_batch.py)."""
    from conftest import analytic_run

    from stctv_bullet.results import METRICS, metrics_where

    braking = analytic_run("brake_frozen_snow", True)
    driving = analytic_run("accel_frozen_snow", True)
    run_keys = {"scenario", "engine", "status", "reason", "interrupted", "rows"}
    assert set(braking.summary()) - run_keys == set(METRICS)
    assert set(driving.summary()) - run_keys == set(METRICS) - set(metrics_where(rows="braking"))
    assert {metric.rows for metric in METRICS.values()} <= {"all", "controlled", "late",
                                                             "braking"}
    labels = [metric.label for metric in METRICS.values()]
    assert len(set(labels)) == len(labels)
    # what a run without traction control has none of: exactly the controlled and late rows'
    uncontrolled = analytic_run("accel_frozen_snow_no_tc", True)
    no_tc = uncontrolled.summary()
    # ... but the slip it ends at, the last row's (README: 0.569)
    assert no_tc["end_slip"] == uncontrolled.trajectory.column("slip")[-1]
    assert round(no_tc["end_slip"], 3) == 0.569
    assert {name for name in METRICS if name in no_tc and no_tc[name] is None} == set(
        metrics_where(rows="controlled") + metrics_where(rows="late"))


def test_the_controlled_max_slip_leaves_out_the_drivers_rows() -> None:
    """An anti-lock stop: the controller holds the slip near -0.2 (deepest -0.22), then hands
    the brake back and the track locks (-1): max_slip is -1, controlled_max_slip -0.22."""
    from stctv_bullet.results import summarize

    t = np.arange(6) * 0.1
    slip = np.array([0.0, -0.22, -0.19, -0.21, -1.0, -1.0])
    columns = {"t": t, "va": np.linspace(5.0, 0.0, 6), "slip": slip, "distance": t}
    controlled = np.array([True, True, True, True, False, False])
    summary = summarize(columns, -0.2, False, controlled)
    assert summary["max_slip"] == -1.0 and summary["controlled_max_slip"] == -0.22
    assert summarize(columns, -0.2, False, np.zeros(6, bool))["controlled_max_slip"] is None


def test_the_share_in_band_counts_the_rows_from_1_s_on() -> None:
    """Rows before IN_BAND_START do not count, the band's edge is inside, and a run without
    rows from then on has no share."""
    from stctv_bullet.results import IN_BAND_START, in_band_share, settling_band

    band = settling_band(0.2)
    t = np.array([0.0, 0.5, IN_BAND_START, 1.5, 2.0, 2.5])
    slip = np.array([0.9, 0.9, 0.2 + band, 0.2 - band, 0.5, 0.2])
    assert in_band_share(t, slip, 0.2) == 3 / 4
    assert in_band_share(t[:2], slip[:2], 0.2) is None
    # braking: the band lies about the negative target
    assert in_band_share(t, -slip, -0.2) == 3 / 4


def test_the_control_effort_over_the_controlled_rows_from_one_second_on() -> None:
    """Closed forms on a hand-made table: rows at 0, 0.5, ..., 2 s, the one at 1.5 s not
    controlled. From 1 s on the controlled rows are those at 1 and 2 s: slip errors 0.03 and
    -0.04, torque changes +100 N m (the actuator's largest step) and -50 N m over 0.5 s."""
    from stctv_bullet.results import summarize

    t = np.arange(5) * 0.5
    columns = {"t": t, "va": np.full(5, 3.0), "slip": np.array([0.5, 0.1, 0.23, 0.9, 0.16]),
               "distance": 3.0 * t, "torque": np.array([0.0, 100.0, 200.0, 300.0, 250.0])}
    controlled = np.array([True, True, True, False, True])
    summary = summarize(columns, 0.2, False, controlled, period=0.5, torque_step_max=100.0)
    assert summary["slip_error_rms"] == pytest.approx(math.sqrt((0.03**2 + 0.04**2) / 2),
                                                      rel=1e-12)
    assert summary["torque_rate_rms"] == pytest.approx(math.sqrt((200.0**2 + 100.0**2) / 2),
                                                       rel=1e-15)
    assert summary["rate_limited_share"] == 0.5
    # without the control period or the actuator's step, the torque's two are not known
    partial = summarize(columns, 0.2, False, controlled)
    assert partial["slip_error_rms"] == summary["slip_error_rms"]
    assert partial["torque_rate_rms"] is None and partial["rate_limited_share"] is None
    # no controlled row from 1 s on: none of the three
    early = summarize(columns, 0.2, False, t < 1.0, period=0.5, torque_step_max=100.0)
    assert [early[k] for k in ("slip_error_rms", "torque_rate_rms", "rate_limited_share")] == \
        [None, None, None]


def test_a_run_at_the_rate_limit_counts_every_row_as_rate_limited() -> None:
    """The actuator's steps, T + step - T, round off the step: they still count (to 1e-9)."""
    from stctv_bullet.actuator import Actuator
    from stctv_bullet.results import summarize

    period, rate = 0.001, 100_000.0
    actuator = Actuator(10_000.0, rate, period, 1234.5678)
    torque = np.array([actuator.apply(c) for c in [1e9 * (-1) ** (k // 7) for k in range(3000)]])
    t = np.arange(3000) * period
    columns = {"t": t, "va": np.ones(3000), "slip": np.full(3000, 0.2), "distance": t,
               "torque": torque}
    summary = summarize(columns, 0.2, False, np.ones(3000, bool), period=period,
                        torque_step_max=rate * period)
    assert summary["rate_limited_share"] == 1.0
    assert summary["torque_rate_rms"] == pytest.approx(rate, rel=1e-9)
    assert summary["slip_error_rms"] == 0.0


def test_each_sprocket_its_own_actuator_counts_on_its_own() -> None:
    """With per_side, the torque column is the sides' mean, in which opposite moves cancel:
    the torque's metrics take each side's and report the worse."""
    from stctv_bullet.results import summarize

    t = np.arange(5) * 0.5
    left = np.array([0.0, 100.0, 200.0, 100.0, 200.0])  # +-100 N m each row
    right = np.array([0.0, -100.0, -200.0, -100.0, -150.0])
    columns = {"t": t, "va": np.ones(5), "slip": np.full(5, 0.2), "distance": t,
               "torque": 0.5 * (left + right), "torque_left": left, "torque_right": right}
    summary = summarize(columns, 0.2, False, np.ones(5, bool), period=0.5,
                        torque_step_max=100.0)
    # rows at 1, 1.5, 2 s: left changes +100, -100, +100; right -100, +100, -50
    assert summary["rate_limited_share"] == 1.0  # the left side's; the right's is 2/3
    assert summary["torque_rate_rms"] == pytest.approx(200.0, rel=1e-15)
    alone = summarize({k: v for k, v in columns.items() if not k.startswith("torque_")}, 0.2,
                      False, np.ones(5, bool), period=0.5, torque_step_max=100.0)
    assert alone["rate_limited_share"] < 0.5  # the mean's: 0, +-25 N m
