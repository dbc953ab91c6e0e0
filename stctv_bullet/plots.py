"""Figures: the paper's slip-vs-time plot with speeds, torques and S, the terrain curve, and the
overlay of runs (engines of one scenario, or any written runs). Rendered off-screen with
matplotlib's Agg canvas (no pyplot state)."""

from __future__ import annotations

import io
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text

from .results import atomic_write_bytes, time_reached

#: Metadata left out of the PNG so that the same run gives the same bytes.
_PNG_METADATA = {"Software": None}


class TerrainCurve(NamedTuple):
    """One curve of :func:`plot_terrain`."""

    label: str
    #: The curve (-).
    slip: np.ndarray
    traction_ratio: np.ndarray
    #: Slip and H/W of the driving peak (-).
    peak: float
    peak_ratio: float
    #: The slip a scenario's controller holds on this ground (-), or None.
    slip_target: float | None = None


#: Most runs an overlay names in each panel's legend; more share one legend under the panels.
SHARED_LEGEND_RUNS = 4


def _lay_out(fig: Figure, bottom: float = 0.0) -> None:
    """Take every text as written, then fit the panels (``tight_layout``) above ``bottom``
    (a fraction of the figure's height, kept for a legend under them).

    Names, titles and labels are the user's words: a "$" in them is a dollar sign, not
    matplotlib's mathematics, whose parser fails on "a$^$b" when the text is laid out.
    """
    for text in fig.findobj(Text):
        text.set_parse_math(False)
    fig.tight_layout(rect=(0.0, bottom, 1.0, 1.0))


def _save(fig: Figure, path: str | Path) -> None:
    FigureCanvasAgg(fig)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, metadata=_PNG_METADATA)
    atomic_write_bytes(path, buffer.getvalue())


def s_axis_limit(s: np.ndarray) -> float:
    """Half-height (m/s) of the S panel: 1.3 times the largest |S|, at least 1.3e-3."""
    span = max(float(np.max(np.abs(s))) if len(s) else 1.0, 1e-3)
    return 1.3 * span


def boundary_layer_label(t: np.ndarray, s: np.ndarray, phi: np.ndarray, limit: float,
                         active: np.ndarray | None = None) -> str:
    """Legend text of the +-Phi curves on an S panel of half-height ``limit`` (m/s).

    Phi grows towards eta/lam, often far beyond S: the axes follow S, and the label says
    when the layer left the panel and how far it went. Where the controller set the torque
    (``active``, the ``tc_active`` column; None: every row) with S inside the layer, the label
    adds what the law asks there, S' = -lam S (the plant's errors, the torque's bounds and its
    rate limit keep S from following it exactly); a run the controller never drove gets no
    such line.
    """
    label = "+-Phi (boundary layer)"
    beyond = np.flatnonzero(np.abs(phi) > limit)
    if len(beyond):
        label += (f"; off scale from {t[beyond[0]]:.4g} s,"
                  f" up to {float(np.max(np.abs(phi))):.4g} m/s")
        if active is not None:
            beyond = beyond[np.asarray(active)[beyond] > 0.5]
        if len(beyond) and np.all(np.abs(s[beyond]) < np.abs(phi[beyond])):
            label += ": S inside it, where the law asks S' = -lam S"
    return label


def crossing_span(columns: Mapping[str, np.ndarray],
                  crossing: tuple[float, float]) -> tuple[float, float] | None:
    """When the contact crossed onto a new ground (s): from the first row whose ``distance``
    reaches ``crossing[0]`` (m) to the first that reaches ``crossing[1]`` (the run's end if
    none does); None if the run never reached it."""
    reached = time_reached(columns, crossing[0])
    if reached is None:
        return None
    passed = time_reached(columns, crossing[1])
    return reached, float(columns["t"][-1]) if passed is None else passed


def _shade_crossing(axes: Sequence[Axes], span: tuple[float, float] | None,
                    label: str) -> None:
    """Grey the time the contact crossed onto the new ground on every axes; the first one's
    legend names it."""
    if span is None:
        return
    for k, ax in enumerate(axes):
        ax.axvspan(*span, color="0.6", alpha=0.2, lw=0, label=label if k == 0 else None)


def _narrow_to_controlled(ax: Axes, runs: Mapping[str, Mapping[str, np.ndarray]],
                          marks: Sequence[float]) -> None:
    """The overlay's slip axis narrowed as the run figure's (:func:`slip_axis_limits`), over
    the runs that say which rows their controller set (``tc_active``), where every one of
    them would be squeezed; the legend then gives the slip's whole span."""
    spans = []
    for cols in runs.values():
        active = cols.get("tc_active")
        if active is None:
            return
        spans.append(slip_axis_limits(cols["slip"], active > 0.5, marks))
    if not spans or any(span is None for span in spans):
        return
    _narrow(ax, (min(lo for lo, _ in spans), max(hi for _, hi in spans)),
            np.concatenate([cols["slip"] for cols in runs.values()]))


def _narrow(ax: Axes, limits: tuple[float, float], slip: np.ndarray) -> None:
    """Narrow the slip axis to ``limits``, the legend giving the whole span of ``slip``."""
    ax.set_ylim(*limits)
    ax.plot([], [], " ", label=f"the axis narrowed; the slip spans {float(np.min(slip)):.3g} "
                               f"to {float(np.max(slip)):.3g}")


def run_figure(
    columns: Mapping[str, np.ndarray],
    title: str,
    slip_target: float,
    peak_slip: float,
    crossing: tuple[float, float] | None = None,
    new_peak_slip: float | None = None,
    new_ground: str = "",
    start_ground: str = "",
) -> Figure:
    """The run figure: slip vs time (the paper's figure), speeds, the traction and the
    controller's estimate of it with the resistance, torques, S with +-Phi.

    Parameters
    ----------
    columns : mapping of str to ndarray
        Trajectory columns (``t, slip, slip_meas, va, vt, va_meas, vt_meas, traction,
        traction_est, resistance, torque_cmd, torque, s, phi``; ``distance`` for a crossing).
    title : str
        Figure title.
    slip_target : float
        i_d, drawn as a line (-).
    peak_slip : float
        Slip of the (first) ground's traction peak, with the run's sign (-).
    crossing : tuple of float, optional
        Where the contact crossed onto a second ground (``[terrain_change]``): the distances
        (m) its front reached the boundary and its rear passed it; the time between is
        greyed. None: one ground.
    new_peak_slip : float, optional
        The second ground's traction peak (-), drawn beside the first.
    new_ground, start_ground : str
        The second ground's and the first one's names, for the legend.
    """
    t = columns["t"]
    fig = Figure(figsize=(8.0, 12.0))
    ax_slip, ax_speed, ax_force, ax_torque, ax_s = fig.subplots(5, 1, sharex=True)

    ax_slip.plot(t, columns["slip_meas"], color="0.7", lw=0.8, label="measured")
    ax_slip.plot(t, columns["slip"], color="C0", lw=1.5, label="true")
    # Target and peaks to the same digits: a target "peak" reads as the peak.
    ax_slip.axhline(slip_target, color="C3", ls="--", lw=1.0,
                    label=f"target i_d = {slip_target:.4g}")
    first_peak = (f"{start_ground or 'first ground'}'s peak" if new_peak_slip is not None
                  else "traction peak")
    ax_slip.axhline(peak_slip, color="C2", ls=":", lw=1.0, label=f"{first_peak} {peak_slip:.4g}")
    if new_peak_slip is not None:
        ax_slip.axhline(new_peak_slip, color="C2", ls="-.", lw=1.0,
                        label=f"{new_ground or 'new ground'}'s peak {new_peak_slip:.4g}")
    active = columns.get("tc_active")
    if active is not None:
        _mark_drivers_rows(ax_slip, t, columns["slip"], active > 0.5,
                           [slip_target, peak_slip] + ([new_peak_slip] if new_peak_slip else []))
    ax_slip.set_ylabel("slip ratio (-)")
    ax_slip.set_title(_wrapped(title))
    ax_slip.legend(loc="best", fontsize=8)

    ax_speed.plot(t, columns["va"], color="C0", label="va (vehicle)")
    ax_speed.plot(t, columns["vt"], color="C1", label="vt = r omega (track)")
    ax_speed.plot(t, columns["va_meas"], color="C0", ls=":", lw=0.8, label="va estimated")
    ax_speed.plot(t, columns["vt_meas"], color="C1", ls=":", lw=0.8, label="vt measured")
    ax_speed.set_ylabel("speed (m/s)")
    ax_speed.legend(loc="best", fontsize=8)

    # What the law works from: H against its estimate (the acceleration's or the model's).
    ax_force.plot(t, columns["traction_est"] / 1e3, color="0.6", lw=0.8, label="H estimated")
    ax_force.plot(t, columns["traction"] / 1e3, color="C0", label="H (traction)")
    ax_force.plot(t, columns["resistance"] / 1e3, color="C2", ls="--", lw=1.0,
                  label="R (resistance)")
    ax_force.set_ylabel("force, both tracks (kN)")
    ax_force.legend(loc="best", fontsize=8)

    ax_torque.plot(t, columns["torque_cmd"], color="0.6", lw=0.8, label="command")
    if "torque_left" in columns:  # [controller] per_side: each sprocket its own torque
        ax_torque.plot(t, columns["torque_left"], color="C4", lw=1.0, label="applied, left")
        ax_torque.plot(t, columns["torque_right"], color="C5", lw=1.0, ls="--",
                       label="applied, right")
    else:
        ax_torque.plot(t, columns["torque"], color="C4", label="applied")
    ax_torque.set_ylabel("torque per sprocket (N m)")
    ax_torque.legend(loc="best", fontsize=8)

    s, phi = columns["s"], columns["phi"]
    limit = s_axis_limit(s)
    ax_s.plot(t, s, color="C0", label="S")
    layer = boundary_layer_label(t, s, phi, limit, columns.get("tc_active"))
    ax_s.plot(t, phi, color="C3", ls="--", lw=0.8, label=layer)
    ax_s.plot(t, -phi, color="C3", ls="--", lw=0.8)
    ax_s.set_ylim(-limit, limit)
    ax_s.set_ylabel("S (m/s)")
    ax_s.set_xlabel("time (s)")
    ax_s.legend(loc="best", fontsize=8)
    if crossing is not None:
        _shade_crossing((ax_slip, ax_speed, ax_force, ax_torque, ax_s),
                        crossing_span(columns, crossing),
                        f"contact crossing onto {new_ground or 'the new ground'}")
        ax_slip.legend(loc="best", fontsize=8)
    for ax in (ax_slip, ax_speed, ax_force, ax_torque, ax_s):
        ax.grid(True, alpha=0.3)
    _lay_out(fig)
    return fig


def slip_axis_limits(slip: np.ndarray, controlled: np.ndarray,
                     marks: Sequence[float]) -> tuple[float, float] | None:
    """The slip panel's range when the rows the driver's demand set would squeeze the
    controlled ones into a sliver (an anti-lock stop's locked track at -1 beside a target of
    -0.018): the controlled rows' range with the marked slips, padded; None to keep the full
    range (it is less than four times that)."""
    held = slip[controlled]
    if len(held) == 0 or len(held) == len(slip):
        return None
    lo = min(float(np.min(held)), *marks)
    hi = max(float(np.max(held)), *marks)
    pad = max(0.3 * (hi - lo), 0.01)
    if float(np.max(slip) - np.min(slip)) <= 4.0 * (hi - lo + 2.0 * pad):
        return None
    return lo - pad, hi + pad


def _mark_drivers_rows(ax: Axes, t: np.ndarray, slip: np.ndarray, controlled: np.ndarray,
                       marks: Sequence[float]) -> None:
    """Grey the rows in which the driver's demand, not the controller, set the torque (where
    some rows are the controller's), and narrow the slip axis to the controlled rows where
    the others would squeeze them (:func:`slip_axis_limits`), saying how far the slip went."""
    if not np.any(controlled) or np.all(controlled):
        return
    edges = np.flatnonzero(np.diff(np.concatenate(([0], (~controlled).astype(int), [0]))))
    step = float(t[1] - t[0]) if len(t) > 1 else 0.0
    for k, (start, end) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(t[start], t[end - 1] + step, color="C1", alpha=0.12, lw=0,
                   label="the driver's demand (TC not acting)" if k == 0 else None)
    limits = slip_axis_limits(slip, controlled, marks)
    if limits is not None:
        _narrow(ax, limits, slip)


#: Longest title line (characters): what an 8-inch figure holds at the title's font size
#: (an overlay of three runs ran off both sides).
TITLE_WIDTH = 80


#: The same for the 7-inch traction curve.
TERRAIN_TITLE_WIDTH = 70


def _wrapped(title: str, width: int = TITLE_WIDTH) -> str:
    """A title broken into lines that fit the figure (``width`` characters)."""
    return textwrap.fill(title, width, break_long_words=False, break_on_hyphens=False)


def plot_run(columns: Mapping[str, np.ndarray], path: str | Path, title: str,
             slip_target: float, peak_slip: float,
             crossing: tuple[float, float] | None = None, new_peak_slip: float | None = None,
             new_ground: str = "", start_ground: str = "") -> None:
    """:func:`run_figure` written as a PNG to ``path`` (atomically); the other arguments are
    :func:`run_figure`'s."""
    _save(run_figure(columns, title, slip_target, peak_slip, crossing, new_peak_slip,
                     new_ground, start_ground), path)


def plot_terrain(curves: Sequence[TerrainCurve], path: str | Path, title: str) -> None:
    """H/W against slip, each curve with its peak (and its slip target, where it has one).

    Parameters
    ----------
    curves : sequence of TerrainCurve
        The curves, drawn in order; one curve is drawn unlabelled, its peak in the legend.
    path : str or Path
        PNG file to write.
    title : str
        Figure title.
    """
    fig = Figure(figsize=(7.0, 4.5))
    ax = fig.subplots()
    several = len(curves) > 1
    targets_drawn: set[float] = set()
    for k, curve in enumerate(curves):
        color = f"C{k % 10}"
        peak, peak_ratio = curve.peak, curve.peak_ratio
        ax.plot(curve.slip, curve.traction_ratio, color=color,
                label=curve.label if several else None)
        ax.plot([peak, -peak], [peak_ratio, -peak_ratio], "o", color=color if several else "C3",
                label=f"peak: i = {peak:.4g}, H/W = {peak_ratio:.3f}")
        target = curve.slip_target
        if target is not None and target not in targets_drawn:  # a scenario's two grounds
            targets_drawn.add(target)
            ax.axvline(target, color=color, ls="--", lw=1.0,
                       label=f"slip target {target:.4g}")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.axvline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel("slip ratio i (-)")
    ax.set_ylabel("traction / weight H/W (-)")
    ax.set_title(_wrapped(title, TERRAIN_TITLE_WIDTH))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small" if several else None)
    _lay_out(fig)
    _save(fig, path)


def plot_comparison(runs: Mapping[str, Mapping[str, np.ndarray]], path: str | Path, title: str,
                    slip_target: float | Sequence[float | None],
                    crossing: tuple[float, float] | None = None, new_ground: str = "") -> None:
    """Overlay of several runs (engines of one scenario, or any written runs): slip, speeds
    and torque, written as a PNG (:func:`comparison_figure`).

    Parameters
    ----------
    runs : mapping of label to trajectory columns
    path : str or Path
        PNG file to write.
    title : str
        Figure title.
    slip_target : float or sequence of float or None
        i_d (-), or the runs' targets (None: unknown); each distinct one is drawn once.
    crossing : tuple of float, optional
        As for :func:`run_figure`: greyed over the first run's crossing.
    new_ground : str
        The second ground's name, for the legend.
    """
    _save(comparison_figure(runs, title, slip_target, crossing, new_ground), path)


def comparison_figure(runs: Mapping[str, Mapping[str, np.ndarray]], title: str,
                      slip_target: float | Sequence[float | None],
                      crossing: tuple[float, float] | None = None,
                      new_ground: str = "") -> Figure:
    """The figure of :func:`plot_comparison`: axes sharing time for the slip, the speeds, the
    traction (where a run has its column: the engines differ in it by the load transfer) and
    the torque.

    Parameters
    ----------
    runs, title, slip_target, crossing, new_ground :
        As for :func:`plot_comparison`.
    """
    with_traction = any("traction" in cols for cols in runs.values())
    # Beyond a few runs a legend in each panel would fill it: one legend of the runs under
    # the panels instead, and the speed panel's telling va from vt by the line alone.
    shared_legend = len(runs) > SHARED_LEGEND_RUNS
    # two columns where the labels fit in half the width
    legend_columns = 2 if max((len(label) for label in runs), default=0) <= 48 else 1
    legend_rows = -(-len(runs) // legend_columns) if shared_legend else 0
    legend_height = 0.2 * legend_rows + 0.3 if shared_legend else 0.0
    fig = Figure(figsize=(8.0, (10.0 if with_traction else 8.0) + legend_height))
    if with_traction:
        ax_slip, ax_speed, ax_force, ax_torque = fig.subplots(4, 1, sharex=True)
        axes = (ax_slip, ax_speed, ax_force, ax_torque)
    else:
        ax_slip, ax_speed, ax_torque = fig.subplots(3, 1, sharex=True)
        axes = (ax_slip, ax_speed, ax_torque)
    run_lines = []
    for k, (label, cols) in enumerate(runs.items()):
        color = f"C{k % 10}"
        # a label starting with "_" is one matplotlib's legends leave out
        hidden = "_" if shared_legend else ""
        run_lines += ax_slip.plot(cols["t"], cols["slip"], color=color, label=hidden + label)
        ax_speed.plot(cols["t"], cols["va"], color=color, label=f"{hidden}{label} va")
        ax_speed.plot(cols["t"], cols["vt"], color=color, ls="--", label=f"{hidden}{label} vt")
        if with_traction and "traction" in cols:
            ax_force.plot(cols["t"], cols["traction"] / 1e3, color=color, label=hidden + label)
        ax_torque.plot(cols["t"], cols["torque"], color=color, label=hidden + label)
    if shared_legend:
        ax_speed.plot([], [], color="0.3", label="va (solid)")
        ax_speed.plot([], [], color="0.3", ls="--", label="vt (dashed)")
    if with_traction:
        ax_force.set_ylabel("traction H, both tracks (kN)")
    targets = [slip_target] if isinstance(slip_target, (int, float)) else slip_target
    for target in dict.fromkeys(t for t in targets if t is not None):
        ax_slip.axhline(target, color="0.3", ls=":", label=f"i_d = {target:.4g}")
    _narrow_to_controlled(ax_slip, runs, [t for t in targets if t is not None])
    ax_slip.set_ylabel("slip ratio (-)")
    ax_slip.set_title(_wrapped(title))
    ax_speed.set_ylabel("speed (m/s)")
    ax_torque.set_ylabel("torque per sprocket (N m)")
    ax_torque.set_xlabel("time (s)")
    if crossing is not None and runs:
        _shade_crossing(axes, crossing_span(next(iter(runs.values())), crossing),
                        f"contact crossing onto {new_ground or 'the new ground'}")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
    if shared_legend:
        fig.legend(run_lines, list(runs), loc="lower center", ncol=legend_columns, fontsize=8,
                   frameon=False)
        _lay_out(fig, bottom=legend_height / fig.get_figheight())
    else:
        _lay_out(fig)
    return fig
