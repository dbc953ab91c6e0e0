"""The PyBullet multibody plant: an M113 whose gear-coupled wheels emulate its tracks."""

from __future__ import annotations

from typing import Any

__all__ = ["BulletPlant"]


def __getattr__(name: str) -> Any:
    # Lazy, so that ``python -m stctv_bullet.plants.bullet.urdf`` runs without importing the
    # plant (and pybullet) first.
    if name == "BulletPlant":
        from .plant import BulletPlant

        return BulletPlant
    raise AttributeError(name)
