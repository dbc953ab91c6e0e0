"""The public API is documented: every public module, class and function has a docstring."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import stctv_bullet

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
