"""Checks on a run's or a comparison's numbers, for a CI job: ``--check 'final_speed>=13.5'``.

A check is ``NAME OP BOUND`` or ``abs(NAME) OP BOUND``, with ``OP`` one of ``<=``, ``>=``,
``<``, ``>`` and ``BOUND`` a number in the quantity's unit. On ``run``, ``NAME`` is a metric of
``summary.json`` (:data:`~stctv_bullet.results.METRIC_UNITS`); on ``compare``, a number of
``comparison.json``'s ``bullet_vs_analytic`` as it is named there (:func:`comparison_names`):
``slip_mean_abs_diff_after_1s``, ``va_rms_diff``, ... and, for each metric compared side by side,
``final_speed.bullet``, ``final_speed.analytic``, ``final_speed.difference`` and
``final_speed.relative_diff`` (the ``metrics.`` of the file left out). The engine issue's
agreement criteria, for instance, read::

    stctv-bullet compare accel_frozen_snow --check 'slip_mean_abs_diff_after_1s<=0.02' \\
        --check 'abs(final_speed.relative_diff)<=0.03'

A quantity the run does not have (the settling time of a run that never settled, the relative
difference of two final speeds of zero) fails its check: a CI job must not pass on a number
that is not there. Names that the run cannot have at all (a stopping distance of a driving
run, a settling time without traction control) are refused before anything runs.
"""

from __future__ import annotations

import difflib
import math
import operator
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .params import Scenario
from .results import (
    FINISHED_STATUSES,
    IN_BAND_START,
    METRIC_UNITS,
    format_number,
    metrics_where,
)

#: The comparison operators a check may use, and what each means.
OPERATORS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt,
}

#: The suffix of a comparison's relative differences (fractions: 0.03 is 3 %).
RELATIVE = ".relative_diff"
#: The metrics that are shares of rows, from 0 to 1.
SHARES = metrics_where(share=True)

#: The metrics only a braking run has, and those only the rows under traction control give.
BRAKING_ONLY = metrics_where(rows="braking")
#: Of the latter, those taken from ``results.IN_BAND_START`` on, which a shorter run has not.
FROM_BAND_START = metrics_where(rows="late")
CONTROLLED_ONLY = (*metrics_where(rows="controlled"), *FROM_BAND_START)

_CHECK = re.compile(r"^\s*(?:(abs)\(\s*([A-Za-z0-9_.]+)\s*\)|([A-Za-z0-9_.]+))\s*"
                    r"(<=|>=|<|>)\s*([^\s<>=]\S*)\s*$")


class CheckError(ValueError):
    """A check that cannot be read or cannot apply, with a one-line message."""


@dataclass(frozen=True)
class Check:
    """One check, as read from its text."""

    #: The check in its own words, ``quantity op bound`` without spaces (the bound as given):
    #: what the reports and tables show, on one line whatever spacing it was given with.
    text: str
    #: The quantity's name.
    name: str
    #: True: the check is on the magnitude, ``abs(name)``.
    magnitude: bool
    #: One of :data:`OPERATORS`.
    op: str
    #: The bound, in the quantity's unit.
    bound: float

    def compared(self, value: float | None) -> float | None:
        """The number compared with the bound: ``value``, or its magnitude for ``abs()``."""
        return value if value is None or not self.magnitude else abs(value)

    def passes(self, value: float | None) -> bool:
        """Whether ``value`` meets the check (a missing or non-finite value does not)."""
        if value is None or not math.isfinite(value):
            return False
        return OPERATORS[self.op](self.compared(value), self.bound)

    @property
    def bound_text(self) -> str:
        """The bound as given (``3%``, ``0.03``)."""
        return self.text[len(self.quantity) + len(self.op):]

    @property
    def quantity(self) -> str:
        """The checked quantity as written: ``abs(name)`` or ``name``."""
        return f"abs({self.name})" if self.magnitude else self.name


@dataclass(frozen=True)
class CheckResult:
    """A check and what the run gave."""

    check: Check
    #: The quantity's value (None: the run has none).
    value: float | None
    #: Its unit.
    unit: str

    @property
    def passed(self) -> bool:
        """Whether the value meets the check."""
        return self.check.passes(self.value)

    def shown(self) -> str:
        """The number compared with the bound as the reports print it: every digit, as the
        tables write it (a value 6e-5 past its bound must not read as the bound), or
        "no value"."""
        compared = self.check.compared(self.value)
        return "no value" if compared is None else format_number(compared)

    def document(self) -> dict[str, Any]:
        """As ``summary.json`` / ``comparison.json`` record it (``value``: the quantity
        named, signed)."""
        return {"check": self.check.text, "value": self.value, "unit": self.unit,
                "passed": self.passed}


def parse_check(text: str, units: Mapping[str, str]) -> Check:
    """Read one check.

    Parameters
    ----------
    text : str
        ``NAME OP BOUND`` or ``abs(NAME) OP BOUND``.
    units : mapping of str to str
        The names that may be checked, with their units (:func:`run_names`,
        :func:`comparison_names`).

    Raises
    ------
    CheckError
        Not of that form, an unknown name, or a bound that is no finite number.
    """
    match = _CHECK.match(text)
    if match is None:
        raise CheckError(f"--check {text!r}: expected NAME OP NUMBER or abs(NAME) OP NUMBER, "
                         f"OP one of {', '.join(OPERATORS)} (e.g. 'final_speed>=13.5')")
    magnitude, inner, plain, op, bound_text = match.groups()
    name = inner or plain
    if name not in units:
        close = difflib.get_close_matches(name, list(units), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise CheckError(f"--check {text!r}: unknown quantity {name!r}{hint}; allowed: "
                         + ", ".join(units))
    percent = bound_text.endswith("%")
    if percent and units[name] != "-":
        raise CheckError(f"--check {text!r}: a bound in % is for a quantity without a unit "
                         f"(a fraction); {name} is in {units[name]}")
    try:
        bound = float(bound_text.removesuffix("%"))
    except ValueError:
        bound = math.nan
    if not math.isfinite(bound):
        raise CheckError(f"--check {text!r}: the bound {bound_text!r} is no finite number; "
                         f"allowed: a number in {units[name]}" + (", or in %" if units[name] == "-"
                                                                  else ""))
    # A fraction's bound above 1 is a per cent written without its sign: compare prints
    # relative differences in per cent, and a share lies in [0, 1], so the check would never
    # fail (or never pass).
    # A share itself, or one engine's of it, lies in [0, 1]; the engines' difference of it is
    # signed, in [-1, 1].
    metric, _, part = name.partition(".")
    share = metric in SHARES and part not in ("difference", RELATIVE.lstrip("."))
    if name.endswith(RELATIVE):
        fraction = "a fraction (0.03 is 3 %)"
    elif share:
        fraction = "a share from 0 to 1"
    elif metric in SHARES:
        fraction = "a difference of shares, from -1 to 1"
    else:
        fraction = ""
    if percent:
        bound /= 100.0
    if share and percent and not 0.0 <= bound <= 1.0:
        raise CheckError(f"--check {text!r}: {name} is a share from 0 to 1 (0 % to 100 %), "
                         f"which {bound_text} is outside of")
    if share and not percent and bound < 0.0:
        raise CheckError(f"--check {text!r}: {name} is a share from 0 to 1, which "
                         f"{bound_text} is outside of")
    if not percent and fraction and abs(bound) > 1.0:
        raise CheckError(f"--check {text!r}: {name} is {fraction}, so {bound_text} would be "
                         f"{100 * bound:g} %; write {format_number(bound / 100)} or "
                         f"{bound_text}%")
    quantity = f"abs({name})" if magnitude else name
    return Check(text=f"{quantity}{op}{bound_text}", name=name, magnitude=magnitude is not None,
                 op=op, bound=bound)


def parse_checks(texts: Sequence[str], units: Mapping[str, str],
                 scenario: Scenario | None = None) -> list[Check]:
    """Read checks, refusing those the scenario's runs cannot have a value for.

    Parameters
    ----------
    texts : sequence of str
        The checks as given (``--check``).
    units : mapping of str to str
        The names that may be checked, with their units.
    scenario : Scenario, optional
        The scenario the checks are for; None: no check of what its runs can have.

    Returns
    -------
    list of Check
        In the order given.

    Raises
    ------
    CheckError
        As :func:`parse_check`; also a stopping metric of a driving run and a metric of the
        controlled rows of a run without traction control.
    """
    checks = [parse_check(text, units) for text in texts]
    if scenario is not None:
        for check in checks:
            reason = why_no_value(check, scenario)
            if reason:
                raise CheckError(f"--check {check.text!r}: {reason}")
    return checks


def why_no_value(check: Check, scenario: Scenario) -> str:
    """Why no run of ``scenario`` can have the quantity ``check`` names ("" where it can):
    only a braking run stops, only rows under traction control are controlled rows."""
    metric = check.name.partition(".")[0]
    if metric in BRAKING_ONLY and not scenario.braking:
        return (f"{scenario.name} is a driving run, which has no {metric} (only braking runs "
                "stop)")
    if metric in CONTROLLED_ONLY and not scenario.controller.enabled:
        return (f"{scenario.name} runs without traction control, which gives no {metric} (it "
                "is taken over the rows in which the controller set the torque)")
    last_row = scenario.run.tick_time(scenario.run.ticks)  # a row a control period
    if metric in CONTROLLED_ONLY and not any(scenario.driver.demands(last_row)):
        return (f"{scenario.name}'s driver asks for no torque, which the controller cannot "
                f"trim, so it sets no row and gives no {metric}")
    if metric in FROM_BAND_START and last_row < IN_BAND_START:
        return (f"{scenario.name}'s last row is at {last_row:.4g} s, which gives no {metric} "
                f"(it is taken from {IN_BAND_START:g} s on)")
    return ""


def why_no_value_in_run(result: CheckResult, controlled: np.ndarray, t: np.ndarray) -> str:
    """Why a run's check got no value, where its rows say ("" otherwise): a metric of the
    controlled rows (``controlled``, per row at times ``t``, s) of a run in which the law set
    none of them, the driver's demand passing as it was."""
    metric = result.check.name
    if result.value is not None or metric not in CONTROLLED_ONLY:
        return ""
    rows = controlled & (t >= IN_BAND_START) if metric in FROM_BAND_START else controlled
    if rows.any():
        return ""
    span = f" from {IN_BAND_START:g} s on" if metric in FROM_BAND_START else ""
    return (f"{metric} has no value: the controller set none of the rows{span} (where the law "
            "asks for at least the driver's torque, the demand passes as it is)")


def run_names() -> dict[str, str]:
    """The quantities a check on ``run`` may name (a run's metrics), with their units."""
    return dict(METRIC_UNITS)


def comparison_names(engines: Sequence[str]) -> dict[str, str]:
    """The quantities a check on ``compare`` may name, with their units."""
    from .compare import SERIES_DIFFERENCES, SIDE_BY_SIDE

    names = dict(SERIES_DIFFERENCES)
    for metric in SIDE_BY_SIDE:
        unit = METRIC_UNITS[metric]
        for part in (*engines, "difference"):
            names[f"{metric}.{part}"] = unit
        names[f"{metric}.relative_diff"] = "-"
    return names


def run_values(summary: Mapping[str, Any]) -> dict[str, float | None]:
    """The checkable quantities of a run, from its ``summary()``."""
    return {name: _number(summary.get(name)) for name in METRIC_UNITS}


def comparison_values(comparison: Mapping[str, Any]) -> dict[str, float | None]:
    """The checkable quantities of one comparison (``comparison.json``'s
    ``bullet_vs_analytic``)."""
    from .compare import SERIES_DIFFERENCES

    values = {name: _number(comparison.get(name)) for name in SERIES_DIFFERENCES}
    for metric, side in comparison.get("metrics", {}).items():
        for part, value in side.items():
            values[f"{metric}.{part}"] = _number(value)
    return values


def evaluate(checks: Sequence[Check], values: Mapping[str, float | None],
             units: Mapping[str, str]) -> list[CheckResult]:
    """Each check against the quantities of a run or comparison.

    Parameters
    ----------
    checks : sequence of Check
        As :func:`parse_checks` gives them.
    values : mapping of str to float or None
        :func:`run_values` or :func:`comparison_values`; a name without a value (a stopping
        time of a run that did not stop) gets None, and its check fails.
    units : mapping of str to str
        The units of the names.

    Returns
    -------
    list of CheckResult
        In the order of ``checks``.
    """
    return [CheckResult(check, values.get(check.name), units[check.name]) for check in checks]


def failed_checks(summary: Mapping[str, Any], checks: Sequence[Check]) -> str:
    """What a sweep's row failed, as its ``checks_failed`` cell: the failed checks' texts with
    the value each got, ``"; "`` between them; a run that did not complete fails them all, as
    its numbers are those of a run cut short. "" when it passed every check.

    Parameters
    ----------
    summary : mapping
        The row's summary (``RunResult.summary()`` keys, ``status`` among them).
    checks : sequence of Check
    """
    status = summary.get("status")
    if status not in FINISHED_STATUSES:
        return "; ".join(f"{check.text} ({status})" for check in checks)
    outcome = evaluate(checks, run_values(summary), run_names())
    return "; ".join(f"{r.check.text} ({r.shown()})" for r in outcome if not r.passed)


def check_lines(results: Sequence[CheckResult]) -> list[str]:
    """The printed report: a heading with the count that passed, one line a check (none
    without checks).

    Parameters
    ----------
    results : sequence of CheckResult

    Returns
    -------
    list of str
        The lines, without line ends.
    """
    if not results:
        return []
    passed = sum(result.passed for result in results)
    lines = [f"checks: {passed} of {len(results)} passed"]
    texts = [f"{r.check.quantity} {r.check.op} {r.check.bound_text}" for r in results]
    got = [r.shown() if r.value is None or r.unit == "-" else f"{r.shown()} {r.unit}"
           for r in results]
    # A relative difference also in per cent, as compare's table prints it.
    got = [f"{shown} ({100 * r.check.compared(r.value):+.2f} %)"
           if r.check.name.endswith(RELATIVE) and r.value is not None and math.isfinite(r.value)
           else shown for shown, r in zip(got, results)]
    width, got_width = max(map(len, texts)), max(map(len, got))
    for text, value, result in zip(texts, got, results):
        lines.append(f"  {text:<{width}}  {value:<{got_width}}  "
                     f"{'passed' if result.passed else 'FAILED'}")
    return lines


def _number(value: Any) -> float | None:
    """A metric as a float, None where there is none."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)
