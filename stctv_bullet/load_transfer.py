"""Quasi-static load transfer: what a pitching hull does to the traction of a uniform-pressure
track, as a closed-form expectation for the difference between the two plants.

The paper's model spreads the weight evenly over the contact. On the multibody, the ground's
horizontal force ``F`` (traction less the ground resistances), acting at ground level below a
centre of mass at height ``h``, pitches the hull until the road wheels' load changes balance its
moment. With identical suspension stations at ``x_k`` (forward from the centre of mass) on a
rigid hull the changes are linear in ``x_k``::

    dN_k = -F h x_k / sum_j x_j^2        (sum over every road wheel)

Accelerating moves load to the rear, braking to the front. Each wheel's piece of the contact
then carries its own load (``terrain.piece_tractive_force``); the traction changes, which changes
``F``: the two are solved together by fixed-point iteration (a contraction: the traction's
sensitivity to the load moment, ``h dH/dN``, is far below one).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .params import TerrainParams, VehicleParams
from .plants.bullet.urdf import VehicleLayout
from .terrain import normal_load, piece_tractive_force, tractive_force


def wheel_load_changes(ground_force: float, cg_height: float,
                       station_x: Sequence[float]) -> np.ndarray:
    """Change of each road wheel's normal load (N) under a horizontal ground force.

    Parameters
    ----------
    ground_force : float
        Horizontal force of the ground on the vehicle, forward positive (N).
    cg_height : float
        Height of the centre of mass above the ground (m).
    station_x : sequence of float
        Longitudinal position of every road wheel, forward from the centre of mass (m).
    """
    x = np.asarray(station_x, dtype=float)
    return -ground_force * cg_height * x / np.sum(x * x)


def traction_with_load_transfer(
    slip: float,
    vehicle: VehicleParams,
    terrain: TerrainParams,
    cg_height: float,
    ground_resistance: float = 0.0,
    iterations: int = 60,
) -> float:
    """Total traction of both tracks (N) at a slip, with the quasi-static pitch load transfer.

    The stations and their pieces of the contact are the multibody's
    (:class:`~stctv_bullet.plants.bullet.urdf.VehicleLayout`): each side has
    ``road_wheels_per_side`` stations, ``road_wheel_spacing`` apart and centred on the centre of
    mass; station k (front first) carries the k-th equal piece of the contact length. Without
    load transfer (``cg_height = 0``) this is :func:`terrain.tractive_force`.

    Parameters
    ----------
    slip : float
        Unified slip ratio (-).
    vehicle, terrain :
        Parameters.
    cg_height : float
        Height of the centre of mass above the ground (m).
    ground_resistance : float
        Resistance acting at ground level (compaction and running gear, N, >= 0): it opposes
        the motion and so takes its share of the pitching moment.
    iterations : int
        Fixed-point iterations.
    """
    layout = VehicleLayout(vehicle)
    n = vehicle.road_wheels_per_side
    stations = np.array(layout.road_wheel_x * 2)  # both sides
    edges = np.array(layout.contact_piece_edges)
    load = normal_load(vehicle, terrain)  # M g cos(grade)
    static = load / (2 * n)
    traction = tractive_force(slip, load, vehicle, terrain)
    for _ in range(iterations):
        change = wheel_load_changes(traction - ground_resistance, cg_height, stations)
        loads = np.maximum(static + change[:n], 0.0)  # one side; the other is alike
        traction = 2.0 * float(np.sum(piece_tractive_force(
            slip, edges[:-1], edges[1:], loads, vehicle.track_width, terrain)))
    return traction
