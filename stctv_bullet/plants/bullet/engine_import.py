"""pybullet, imported without the line its C module prints on every import.

pybullet writes "pybullet build time: ..." to the process's standard error when it is first
imported. In a run's output that line stands before the one-line messages the command line
promises, and a sweep on the engine prints it once per worker process. It says nothing a user
needs (``pybullet.__version__`` is not even set), so the first import silences it.
"""

from __future__ import annotations

import importlib
import os
import sys
import threading
from types import ModuleType

# Descriptor 2 is the process's: two threads redirecting it at once could leave it on
# /dev/null for good.
_REDIRECT = threading.Lock()


def import_pybullet() -> ModuleType:
    """The ``pybullet`` module, its import-time line on file descriptor 2 dropped.

    Only that descriptor is redirected, and only while the module loads; where it cannot be
    (no descriptor 2, no ``/dev/null``), the import is a plain one.
    """
    with _REDIRECT:
        if "pybullet" in sys.modules:
            return sys.modules["pybullet"]
        if sys.stderr is not None:  # None when the process has no descriptor 2
            try:
                sys.stderr.flush()  # what Python holds for it goes out before the redirect
            except (OSError, ValueError):
                pass
        try:
            saved = os.dup(2)
        except OSError:
            return importlib.import_module("pybullet")
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
        except OSError:
            os.close(saved)
            return importlib.import_module("pybullet")
        try:
            os.dup2(devnull, 2)
            return importlib.import_module("pybullet")
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            os.close(devnull)
