"""The public API is documented: every public module, class and function has a docstring."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import stctv_bullet
from conftest import ROOT
from stctv_bullet.batch import METRIC_UNITS
from stctv_bullet.scenario import _TABLES, _table_keys

MODULES = sorted(
    info.name for info in pkgutil.walk_packages(stctv_bullet.__path__, "stctv_bullet.")
    if not info.name.endswith("__main__")
)


@pytest.mark.parametrize("name", MODULES)
def test_public_api_has_docstrings(name: str) -> None:
    module = importlib.import_module(name)
    assert inspect.getdoc(module), f"{name} has no module docstring"
    missing = []
    for attr, obj in vars(module).items():
        if attr.startswith("_") or getattr(obj, "__module__", None) != name:
            continue
        if inspect.isfunction(obj) or inspect.isclass(obj):
            if not inspect.getdoc(obj):
                missing.append(attr)
        if inspect.isclass(obj):
            for method_name, method in vars(obj).items():
                if method_name.startswith("_") or not inspect.isfunction(method):
                    continue
                if not inspect.getdoc(getattr(obj, method_name)):
                    missing.append(f"{attr}.{method_name}")
    assert not missing, f"{name}: no docstring on {', '.join(missing)}"


@pytest.mark.parametrize("table", list(_TABLES))
def test_readme_names_every_key_of_every_scenario_table(table: str) -> None:
    """The README's scenario table is where users look a key up: none is left out of its row."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    rows = [line for line in readme.splitlines() if line.startswith(f"| `[{table}]` |")]
    assert len(rows) == 1, f"the README's scenario table has no single row for [{table}]"
    named = set(re.findall(r"`([a-z_0-9]+)(?: = [^`]*)?`", rows[0]))
    missing = sorted(set(_table_keys(table)) - named)
    assert not missing, f"the README's [{table}] row leaves out {', '.join(missing)}"
    # ... and names no key the table does not have (a renamed or removed one)
    unknown = sorted(named - set(_table_keys(table)))
    assert not unknown, f"the README's [{table}] row names {', '.join(unknown)}, not keys"


def test_readme_names_every_column_of_the_sweep_table() -> None:
    readme = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    start = readme.index("writes one CSV row per combination")
    sentence = readme[start:readme.index("The CSV is a plain table", start)]
    missing = [name for name in METRIC_UNITS if f"`{name}`" not in sentence]
    assert not missing, f"the README's sweep section leaves out {', '.join(missing)}"
    # in the table's order
    assert sorted(METRIC_UNITS, key=lambda name: sentence.index(f"`{name}`")) == \
        list(METRIC_UNITS)


def test_every_loop_column_has_its_description_and_its_readme_row() -> None:
    """summary.json describes each column from COLUMN_DESCRIPTIONS (a loop column missing
    there read "engine quantity"), and the README's column table gives each with its unit."""
    from stctv_bullet.results import (
        COLUMN_DESCRIPTIONS,
        COLUMN_UNITS,
        PER_SIDE_COLUMN_UNITS,
    )

    units = {**COLUMN_UNITS, **PER_SIDE_COLUMN_UNITS}
    assert set(COLUMN_DESCRIPTIONS) == set(units)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    table = readme[readme.index("## Trajectory columns"):]
    table = table[:table.index("\n\n", table.index("| column |"))]
    rows = {}
    for line in table.splitlines()[4:]:
        names, unit = line.split(" | ")[:2]
        for name in re.findall(r"`(\w+)`", names):
            rows[name] = unit
    assert rows == units


def test_the_readme_contents_link_every_section() -> None:
    """Each `## ` heading is in the contents line, each link there finds its heading (GitHub's
    anchors: lower case, punctuation dropped, spaces as hyphens)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    start = readme.index("Contents: ")
    links = re.findall(r"\]\(#([^)]+)\)", readme[start:readme.index("\n\n", start)])
    headings = [line[3:] for line in readme.splitlines() if line.startswith("## ")]
    anchors = [re.sub(r"[^\w\- ]", "", h.lower()).replace(" ", "-") for h in headings]
    assert links == anchors


def test_every_cited_physics_section_is_in_the_shipped_reference_model() -> None:
    """README, code and tests cite the reference model as "PHYSICS section N": docs/PHYSICS.md
    has each such section, so a reader can follow every citation."""
    headings = re.findall(r"^## (\d+)\. ", (ROOT / "docs" / "PHYSICS.md").read_text(),
                          re.MULTILINE)
    sections = {int(number) for number in headings}
    assert sections == set(range(1, 9))
    files = [ROOT / "README.md", *ROOT.glob("stctv_bullet/**/*.py"), *ROOT.glob("tests/*.py"),
             *ROOT.glob("examples/*.py"), *ROOT.glob("assets/**/*.md")]
    cited: set[int] = set()
    for path in files:
        for first, last in re.findall(r"PHYSICS(?: sections?)? (\d+)(?:-(\d+))?", path.read_text()):
            cited.update(range(int(first), int(last or first) + 1))
    assert cited and cited <= sections, cited - sections
