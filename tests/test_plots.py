"""The run plot: its S panel's axes follow S, the +-Phi legend says where the layer went, and
its traction panel draws H against the controller's estimate."""

from __future__ import annotations

import re

import numpy as np
import pytest

from conftest import analytic_run
from stctv_bullet.plots import boundary_layer_label, run_figure, s_axis_limit


def test_a_layer_within_the_panel_is_labelled_plainly() -> None:
    t = np.array([0.0, 0.1, 0.2])
    s = np.array([0.0, 0.5, -1.0])
    phi = np.array([0.0, 0.4, 0.9])
    limit = s_axis_limit(s)
    assert limit == 1.3
    assert boundary_layer_label(t, s, phi, limit) == "+-Phi (boundary layer)"


def test_a_layer_off_scale_names_when_and_how_far() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    s = np.array([0.0, 0.5, -1.0, 0.2])
    phi = np.array([0.0, 1.0, 1.5, 40.0])
    label = boundary_layer_label(t, s, phi, s_axis_limit(s))
    assert label == ("+-Phi (boundary layer); off scale from 0.2 s, up to 40 m/s:"
                     " S inside it, where the law asks S' = -lam S")
    # ... only where the controller set the torque: a run it never drove has no such law
    assert boundary_layer_label(t, s, phi, 1.3, active=np.zeros(4)) == \
        "+-Phi (boundary layer); off scale from 0.2 s, up to 40 m/s"
    assert boundary_layer_label(t, s, phi, 1.3, active=np.array([0, 0, 1, 0])).endswith(
        "S' = -lam S")
    # Where S is outside the layer the law is not S' = -lam S, and the label does not say so.
    s_outside = np.array([0.0, 0.5, -1.0, 41.0])
    label = boundary_layer_label(t, s_outside, phi, 1.3)
    assert label == "+-Phi (boundary layer); off scale from 0.2 s, up to 40 m/s"


@pytest.mark.parametrize("name, controlled", [("accel_frozen_snow", True),
                                              ("accel_frozen_snow_no_tc", False)])
def test_the_acceleration_run_layer_tends_to_eta_over_lam(name: str, controlled: bool) -> None:
    """Phi' = eta - lam Phi from phi0 = 0: the label's largest Phi is just under eta / lam; the
    law's line is there only when the controller drove the run."""
    result = analytic_run(name, False)
    columns = result.trajectory.as_dict()
    controller = result.scenario.controller
    label = boundary_layer_label(columns["t"], columns["s"], columns["phi"],
                                 s_axis_limit(columns["s"]), columns["tc_active"])
    match = re.search(r"up to ([0-9.e+]+) m/s", label)
    assert match is not None, label
    asymptote = controller.eta / controller.lam
    largest = float(match.group(1))
    assert 0.999 * asymptote <= largest <= asymptote
    assert label.endswith("S' = -lam S") == controlled


def test_the_run_figure_shows_the_traction_and_its_estimate() -> None:
    """The third panel draws H, the controller's estimate of it and R, in kN, from the
    trajectory's columns (realistic sensors: the estimate differs from H)."""
    result = analytic_run("accel_frozen_snow", False)
    columns = result.trajectory.as_dict()
    figure = run_figure(columns, "title", 0.2, 0.2)
    axes = figure.get_axes()
    assert [ax.get_ylabel() for ax in axes] == [
        "slip ratio (-)", "speed (m/s)", "force, both tracks (kN)", "torque per sprocket (N m)",
        "S (m/s)"]
    lines = {line.get_label(): line.get_ydata() for line in axes[2].get_lines()}
    np.testing.assert_array_equal(lines["H (traction)"], columns["traction"] / 1e3)
    np.testing.assert_array_equal(lines["H estimated"], columns["traction_est"] / 1e3)
    np.testing.assert_array_equal(lines["R (resistance)"], columns["resistance"] / 1e3)
    assert np.max(np.abs(columns["traction_est"] - columns["traction"])) > 100.0


def test_the_comparison_figure_overlays_the_traction_where_runs_have_it() -> None:
    """The overlay draws each run's traction (kN) in a panel of its own, the engines'
    difference by the load transfer; runs without the column (another tool's) get none."""
    from stctv_bullet.plots import comparison_figure

    columns = analytic_run("accel_frozen_snow", True).trajectory.as_dict()
    figure = comparison_figure({"a": columns, "b": columns}, "title", 0.2)
    axes = figure.get_axes()
    assert [ax.get_ylabel() for ax in axes] == [
        "slip ratio (-)", "speed (m/s)", "traction H, both tracks (kN)",
        "torque per sprocket (N m)"]
    for line in axes[2].get_lines():
        np.testing.assert_array_equal(line.get_ydata(), columns["traction"] / 1e3)
    bare = {name: columns[name] for name in ("t", "va", "vt", "slip", "torque")}
    assert len(comparison_figure({"a": bare}, "title", 0.2).get_axes()) == 3


def test_a_long_title_is_broken_into_lines_that_fit() -> None:
    """An overlay of several runs is titled by all their labels: broken at the spaces into
    lines of at most TITLE_WIDTH characters, nothing lost (three runs ran off both sides)."""
    from stctv_bullet.plots import TITLE_WIDTH, comparison_figure

    columns = analytic_run("accel_frozen_snow", True).trajectory.as_dict()
    labels = [f"accel_frozen_snow [analytic] results/run_{k}" for k in range(4)]
    title = " vs ".join(labels)
    figure = comparison_figure({label: columns for label in labels}, title, 0.2)
    shown = figure.axes[0].get_title()
    assert len(shown.splitlines()) >= 2
    assert all(len(line) <= TITLE_WIDTH for line in shown.splitlines())
    assert " ".join(shown.split()) == " ".join(title.split())


def test_the_slip_axis_narrows_to_the_controlled_rows_where_a_lock_would_squeeze_them() -> None:
    """An anti-lock stop on stiff snow: the controller holds -0.018 and the driver's brake
    locks the track at -1 at the end. The panel's range is then the controlled rows' (with the
    target and the peak) padded, and the driver's rows are greyed; on frozen snow (target
    -0.2, lock at -1: within four times the controlled range) the range stays whole."""
    from stctv_bullet.plots import slip_axis_limits

    t = np.arange(100) * 0.01
    controlled = t < 0.9
    rise = 1.0 - np.exp(-20.0 * t)  # from slip 0 at the start, as a stop does
    slip = np.where(controlled, -0.018 * rise + 0.004 * np.sin(t * 40), -1.0)
    lo, hi = slip_axis_limits(slip, controlled, [-0.01756, -0.01756])
    assert lo < -0.022 and hi > 0.0 and hi - lo < 0.06
    assert slip_axis_limits(slip, np.ones(100, bool), [-0.018]) is None  # no driver's rows
    frozen = np.where(controlled, -0.2 * rise + 0.004 * np.sin(t * 40), -1.0)
    assert slip_axis_limits(frozen, controlled, [-0.2, -0.2002]) is None
    columns = analytic_run("brake_frozen_snow", True).trajectory.as_dict()
    locked = columns["tc_active"] < 0.5
    assert 0 < np.count_nonzero(locked) < len(locked)
    fig = run_figure(columns, "t", -0.2, -0.2002)
    ax_slip = fig.axes[0]
    labels = ax_slip.get_legend_handles_labels()[1]
    assert "the driver's demand (TC not acting)" in labels
    assert "target i_d = -0.2" in labels and "traction peak -0.2002" in labels


def test_the_overlay_narrows_its_slip_axis_as_the_run_figure_does() -> None:
    from stctv_bullet.plots import comparison_figure

    t = np.arange(100) * 0.01
    controlled = t < 0.9
    runs = {}
    for name, depth in (("a", -0.018), ("b", -0.02)):
        slip = np.where(controlled, depth * (1.0 - np.exp(-20.0 * t)), -1.0)
        runs[name] = {"t": t, "slip": slip, "va": 3.0 - t, "vt": 3.0 - t, "torque": -t,
                      "tc_active": controlled * 1.0}
    lo, hi = comparison_figure(runs, "x", [-0.01756, -0.01756]).axes[0].get_ylim()
    assert -0.05 < lo < -0.02 and 0.0 < hi < 0.02
    without = {name: {k: v for k, v in cols.items() if k != "tc_active"}
               for name, cols in runs.items()}  # runs that do not say: the whole range
    assert comparison_figure(without, "x", [-0.01756]).axes[0].get_ylim()[0] < -0.9


def test_an_overlay_of_many_runs_names_them_in_one_legend_under_the_panels() -> None:
    """Up to SHARED_LEGEND_RUNS runs, each panel's legend names them; beyond, one legend
    under the panels does (ten runs of a kept sweep filled every panel with 10-20 entries),
    the speed panel's telling va from vt by the line."""
    from stctv_bullet.plots import SHARED_LEGEND_RUNS, comparison_figure

    columns = analytic_run("accel_frozen_snow", True).trajectory.as_dict()
    few = {f"lam={k}": columns for k in range(SHARED_LEGEND_RUNS)}
    figure = comparison_figure(few, "few", 0.2)
    assert not figure.legends
    speed_entries = [text.get_text() for text in figure.axes[1].get_legend().get_texts()]
    assert speed_entries == [f"{label} {v}" for label in few for v in ("va", "vt")]
    many = {f"lam={k}": columns for k in range(10)}
    figure = comparison_figure(many, "many", 0.2)
    (shared,) = figure.legends
    assert [text.get_text() for text in shared.get_texts()] == list(many)
    assert [line.get_color() for line in shared.get_lines()] == [f"C{k}" for k in range(10)]
    assert [text.get_text() for text in figure.axes[1].get_legend().get_texts()] == [
        "va (solid)", "vt (dashed)"]
    for ax in (figure.axes[0], *figure.axes[2:]):
        legend = ax.get_legend()
        assert legend is None or not {t.get_text() for t in legend.get_texts()} & set(many)
