"""What a non-editable install gets: every package, and the shipped scenarios inside it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy
import pytest

from conftest import ROOT

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]


def test_every_package_and_the_scenarios_are_listed_for_the_wheel() -> None:
    """pyproject.toml lists the packages by hand (the scenarios' folder is mapped into the
    package, which setuptools' discovery cannot do): a new subpackage must be added there."""
    on_disk = {".".join(init.parent.relative_to(ROOT).parts)
               for init in (ROOT / "stctv_bullet").rglob("__init__.py")}
    listed = set(SETUPTOOLS["packages"])
    assert listed == on_disk | {"stctv_bullet.scenarios"}
    assert SETUPTOOLS["package-dir"]["stctv_bullet.scenarios"] == "scenarios"
    assert SETUPTOOLS["package-data"]["stctv_bullet.scenarios"] == ["*.toml"]
    assert list((ROOT / "scenarios").glob("*.toml"))


@pytest.mark.slow
def test_a_wheel_install_runs_the_shipped_scenarios(tmp_path: Path) -> None:
    """Built and installed like ``pip install .``, then run with the site folders of this
    environment for the dependencies only (``-S``: the editable install's path hook is left
    out, so the wheel's copy is what runs)."""
    # From a copy of what the build reads: setuptools builds in the source tree, and a
    # build/ folder left there by an earlier build would hide what this one leaves out.
    source, wheels, target = tmp_path / "source", tmp_path / "wheels", tmp_path / "site"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    for name in ("stctv_bullet", "scenarios"):
        shutil.copytree(ROOT / name, source / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    pip = [sys.executable, "-m", "pip", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(wheels), str(source)], check=True,
                   capture_output=True, timeout=600)
    wheel = next(wheels.glob("stctv_bullet-*.whl"))
    subprocess.run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=600)
    dependencies = Path(numpy.__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(target), str(dependencies)]))
    work = tmp_path / "elsewhere"  # no scenarios/ folder in the working folder
    work.mkdir()

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-S", "-m", "stctv_bullet", *args], cwd=work,
                              env=env, capture_output=True, text=True, timeout=600,
                              check=False)  # the exit status is asserted with the output

    where = subprocess.run([sys.executable, "-S", "-c",
                            "import stctv_bullet.scenario as s; print(s.SCENARIO_DIR)"],
                           cwd=work, env=env, capture_output=True, text=True, check=True)
    assert Path(where.stdout.strip()) == target / "stctv_bullet" / "scenarios"
    listed = cli("list")
    assert listed.returncode == 0, listed.stderr
    for toml in (ROOT / "scenarios").glob("*.toml"):
        assert toml.stem in listed.stdout
    ran = cli("run", "--engine", "analytic", "--out", "res", "--set", "scenario.duration=0.2")
    assert ran.returncode == 0, ran.stderr
    assert (work / "res" / "trajectory.csv").is_file()
