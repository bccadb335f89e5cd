"""Strip-theory added mass of a floating hull from its calm-water waterline (set-up time, NumPy).

The simulator needs added mass in the stiff hydrostatic degrees of freedom (heave, roll, pitch): without
it the boat oscillates at the dry-mass frequency, several times too fast (thesis sec. 2.3, eq. 2.4
``M = M_RB + M_A``). Each strip of waterline beam ``b(x)`` is taken as a flat plate at the free surface
in its high-frequency limit, half the deep-water plate value:

* heave: ``a33 = rho pi/8 int b^2 dx`` (plate ``rho pi (b/2)^2`` per metre, halved),
* pitch: ``a55 = rho pi/8 int b^2 (x - x_g)^2 dx``,
* roll: ``a44 = rho pi/256 int b^4 dx`` (rotating plate ``rho pi (b/2)^4 / 8`` per metre, halved).

Surge, sway and yaw added masses are left out, as in the thesis's Unity rigid body; their Coriolis
(Munk) terms would otherwise have to come with them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh


@dataclass(frozen=True)
class AddedMass:
    """Added mass (kg) and added inertias (kg m^2) of the hydrostatic degrees of freedom."""

    heave_kg: float
    """a33 (kg)."""
    roll_kgm2: float
    """a44 about the CG's longitudinal axis (kg m^2)."""
    pitch_kgm2: float
    """a55 about the CG's transverse axis (kg m^2)."""


def waterline_beam(
    world_vertices: np.ndarray, faces: np.ndarray, stations: np.ndarray
) -> np.ndarray:
    """Width of the hull's section by the plane z = 0 at each x station (m; 0 where dry).

    ``world_vertices`` is the posed hull (m); the section is found with trimesh's mesh/plane
    intersection, and the beam at a station is the span in y of the section's crossings of x = station.
    """
    mesh = trimesh.Trimesh(world_vertices, faces, process=False)
    segments = trimesh.intersections.mesh_plane(
        mesh, plane_normal=[0.0, 0.0, 1.0], plane_origin=[0.0, 0.0, 0.0]
    )
    beams = np.zeros(len(stations))
    if len(segments) == 0:
        return beams
    x0, x1 = segments[:, 0, 0], segments[:, 1, 0]
    y0, y1 = segments[:, 0, 1], segments[:, 1, 1]
    for j, xs in enumerate(stations):
        hit = (np.minimum(x0, x1) <= xs) & (np.maximum(x0, x1) > xs)
        if not np.any(hit):
            continue
        t = (xs - x0[hit]) / (x1[hit] - x0[hit])
        y = y0[hit] + t * (y1[hit] - y0[hit])
        beams[j] = y.max() - y.min()
    return beams


def strip_added_mass(
    world_vertices: np.ndarray,
    faces: np.ndarray,
    cg_world: np.ndarray,
    rho_water: float,
    strips: int,
    factors: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> AddedMass:
    """Flat-plate strip-theory added mass of a hull posed in calm water (see the module doc).

    Args:
        world_vertices: (V, 3) hull vertices in the floating pose, still water at z = 0 (m).
        faces: (F, 3) triangles.
        cg_world: (3,) centre of gravity in that pose (m): the pitch axis.
        rho_water: water density (kg/m^3).
        strips: number of equal strips over the waterline length (-).
        factors: multipliers on (heave, roll, pitch).
    """
    if strips < 1:
        raise ValueError(f"strips must be >= 1, got {strips}")
    wet = world_vertices[:, 2] < 0.0
    if not np.any(wet):
        return AddedMass(0.0, 0.0, 0.0)
    x_lo = world_vertices[wet, 0].min()
    x_hi = world_vertices[wet, 0].max()
    dx = (x_hi - x_lo) / strips
    stations = x_lo + dx * (np.arange(strips) + 0.5)  # midpoint rule
    b = waterline_beam(world_vertices, faces, stations)
    arm = stations - cg_world[0]
    heave = rho_water * math.pi / 8.0 * float(np.sum(b**2) * dx)
    pitch = rho_water * math.pi / 8.0 * float(np.sum(b**2 * arm**2) * dx)
    roll = rho_water * math.pi / 256.0 * float(np.sum(b**4) * dx)
    return AddedMass(
        heave_kg=factors[0] * heave, roll_kgm2=factors[1] * roll, pitch_kgm2=factors[2] * pitch
    )
