"""Exact calm-water hydrostatics of a closed hull mesh, and the free-floating equilibrium.

A NumPy (float64) reference, independent of the Taichi simulator: the hull is posed (heave, roll,
pitch), clipped by the still-water plane z = 0, and integrated.

* Displaced volume and centre of buoyancy: the divergence theorem over the closed submerged body,
  i.e. the wetted triangles plus the waterplane cap. With the origin of the tetrahedra on the plane
  z = 0 every cap tetrahedron is flat, so the cap adds nothing to the volume or its moments and only
  the wetted (sub-)triangles are summed: V = sum a.(b x c)/6 (Archimedes, thesis eq. 3.6).
* Waterplane area, centroid and second moments: Green's theorem along the waterline segments that
  the clipped triangles leave on z = 0 (oriented counter-clockwise seen from above), so the cap
  polygon never needs to be assembled.
* :func:`settle`: heave, roll and pitch at which buoyancy equals weight and the centre of buoyancy
  lies plumb below (or above) the centre of gravity.

Pose convention: world = R_y(pitch) R_x(roll) body + (0, 0, heave). Positive pitch puts the bow down
(trim by the head), positive roll lifts the port side (heel to starboard).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from vessel.hull import HullMesh


class HydrostaticsError(RuntimeError):
    """The hull cannot float with the requested mass, or the equilibrium solver did not converge."""


@dataclass(frozen=True)
class Hydrostatics:
    """Calm-water properties of a hull in one pose; positions in the world frame (m)."""

    displaced_volume_m3: float
    """Volume below z = 0 (m^3)."""
    centre_of_buoyancy_m: np.ndarray
    """(3,) centroid of the displaced volume (m); NaN when nothing is submerged."""
    waterplane_area_m2: float
    """Area of the hull's section by z = 0 (m^2)."""
    waterplane_centroid_m: np.ndarray
    """(2,) centre of flotation x, y (m); NaN without a waterplane."""
    waterplane_inertia_m4: np.ndarray
    """(3,) second moments of the waterplane about its centroid: Ixx = int (y-yf)^2, Iyy = int
    (x-xf)^2, Ixy = int (x-xf)(y-yf) (m^4)."""
    wetted_area_m2: float
    """Area of the submerged hull surface (m^2)."""
    draft_m: float
    """Depth of the lowest hull point below the water (m); 0 when clear of the water."""


@dataclass(frozen=True)
class Equilibrium:
    """The free-floating calm-water pose of a hull with a given mass and centre of gravity."""

    heave_m: float
    """Height of the body origin above the still water (m)."""
    roll_rad: float
    """Heel (rad), positive lifts the port side."""
    pitch_rad: float
    """Trim (rad), positive bow down."""
    hydrostatics: Hydrostatics
    """Hydrostatics in the equilibrium pose."""
    cg_world_m: np.ndarray
    """(3,) centre of gravity in the equilibrium pose (m)."""
    gm_transverse_m: float
    """Transverse metacentric height GM_T = BM_T - (z_G - z_B) (m); positive is stable in roll."""
    gm_longitudinal_m: float
    """Longitudinal metacentric height GM_L (m)."""


def rotation(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """The body-to-world rotation R_y(pitch) R_x(roll) (3, 3)."""
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return ry @ rx


def _posed_vertices(
    hull: HullMesh, heave_m: float, roll_rad: float, pitch_rad: float
) -> np.ndarray:
    return hull.vertices @ rotation(roll_rad, pitch_rad).T + np.array([0.0, 0.0, heave_m])


def _clip(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clip world triangles (F, 3, 3) by z = 0.

    Returns the submerged (sub-)triangles, wound like their parents, and the waterline segments
    (S, 2, 3) oriented as the boundary of the waterplane cap (counter-clockwise seen from above).
    """
    below = tri[:, :, 2] < 0.0
    count = below.sum(axis=1)
    pieces = [tri[count == 3]]
    segments = []

    def cut(p, q):  # the point of edge p-q on z = 0 (p and q on opposite sides)
        t = p[:, 2] / (p[:, 2] - q[:, 2])
        point = p + t[:, None] * (q - p)
        point[:, 2] = 0.0
        return point

    for n_below, odd_is_below in ((1, True), (2, False)):
        sel = count == n_below
        if not np.any(sel):
            continue
        t = tri[sel]
        # Rotate each triangle (keeping its winding) so the vertex alone on its side comes first.
        odd = below[sel] if odd_is_below else ~below[sel]
        k = np.argmax(odd, axis=1)
        order = (k[:, None] + np.arange(3)) % 3
        t = np.take_along_axis(t, order[:, :, None], axis=1)
        o, a, b = t[:, 0], t[:, 1], t[:, 2]
        p_oa, p_ob = cut(o, a), cut(o, b)
        if odd_is_below:  # one vertex under water: triangle (o, p_oa, p_ob)
            pieces.append(np.stack([o, p_oa, p_ob], axis=1))
            segments.append(np.stack([p_ob, p_oa], axis=1))
        else:  # two under water: quadrilateral a, b, p_ob, p_oa
            pieces.append(np.stack([a, b, p_ob], axis=1))
            pieces.append(np.stack([a, p_ob, p_oa], axis=1))
            segments.append(np.stack([p_oa, p_ob], axis=1))
    wet = np.concatenate(pieces) if pieces else np.zeros((0, 3, 3))
    seg = np.concatenate(segments) if segments else np.zeros((0, 2, 3))
    return wet, seg


def hydrostatics(
    hull: HullMesh, heave_m: float = 0.0, roll_rad: float = 0.0, pitch_rad: float = 0.0
) -> Hydrostatics:
    """Calm-water hydrostatics of ``hull`` in the pose (heave, roll, pitch); see the module doc."""
    world = _posed_vertices(hull, heave_m, roll_rad, pitch_rad)
    wet, seg = _clip(world[hull.faces])
    a, b, c = wet[:, 0], wet[:, 1], wet[:, 2]
    six_vol = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = float(six_vol.sum() / 6.0)
    centre = (
        (six_vol[:, None] * (a + b + c)).sum(axis=0) / 24.0 / volume
        if volume > 0.0
        else np.full(3, np.nan)
    )
    wetted = float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())

    p, q = seg[:, 0, :2], seg[:, 1, :2]
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    area = float(cross.sum() / 2.0)
    if area > 0.0:
        mx = float(((p[:, 0] + q[:, 0]) * cross).sum() / 6.0)
        my = float(((p[:, 1] + q[:, 1]) * cross).sum() / 6.0)
        xf, yf = mx / area, my / area
        ixx = float(((p[:, 1] ** 2 + p[:, 1] * q[:, 1] + q[:, 1] ** 2) * cross).sum() / 12.0)
        iyy = float(((p[:, 0] ** 2 + p[:, 0] * q[:, 0] + q[:, 0] ** 2) * cross).sum() / 12.0)
        ixy = float(
            (
                (
                    p[:, 0] * q[:, 1]
                    + 2 * p[:, 0] * p[:, 1]
                    + 2 * q[:, 0] * q[:, 1]
                    + q[:, 0] * p[:, 1]
                )
                * cross
            ).sum()
            / 24.0
        )
        centroid = np.array([xf, yf])
        inertia = np.array([ixx - area * yf**2, iyy - area * xf**2, ixy - area * xf * yf])
    else:
        area, centroid, inertia = 0.0, np.full(2, np.nan), np.zeros(3)
    draft = float(max(0.0, -world[:, 2].min()))
    return Hydrostatics(volume, centre, area, centroid, inertia, wetted, draft)


def level_heave(hull: HullMesh, mass_kg: float, rho_water: float) -> float:
    """Heave (m) at which the hull, level (no roll or pitch), displaces mass / rho.

    Raises:
        HydrostaticsError: if the hull's whole volume cannot carry the mass.
    """
    if mass_kg <= 0 or rho_water <= 0:
        raise ValueError(f"mass_kg and rho_water must be positive, got {mass_kg}, {rho_water}")
    target = mass_kg / rho_water
    if target >= hull.volume_m3:
        raise HydrostaticsError(
            f"{hull.source}: the hull encloses {hull.volume_m3:.4g} m^3 but "
            f"{mass_kg:g} kg needs {target:.4g} m^3 of displacement: it sinks"
        )
    lo_z, hi_z = hull.bounds[:, 2]
    return float(
        optimize.brentq(
            lambda z: hydrostatics(hull, z).displaced_volume_m3 - target,
            -hi_z,
            -lo_z,
            xtol=1e-12 * float(hull.extents.max()),
        )
    )


def level_centre_of_buoyancy(hull: HullMesh, mass_kg: float, rho_water: float) -> np.ndarray:
    """(3,) body-frame centre of buoyancy of the level hull carrying ``mass_kg`` (m).

    A CG placed there floats the hull level, with GM = BM > 0.
    """
    heave = level_heave(hull, mass_kg, rho_water)
    return hydrostatics(hull, heave).centre_of_buoyancy_m - np.array([0.0, 0.0, heave])


def settle(
    hull: HullMesh,
    mass_kg: float,
    cg_m: tuple[float, float, float] | np.ndarray,
    rho_water: float,
    tol: float = 1e-9,
) -> Equilibrium:
    """Find the calm-water equilibrium pose of a free-floating hull.

    Solves for heave, roll and pitch so that rho V = m and the centre of buoyancy lies on the
    vertical through the centre of gravity (zero net force and moment). Starts from the level pose
    at the Archimedes heave, so it finds the upright equilibrium (stable or not: check the GMs).

    Args:
        hull: closed hull mesh (body frame).
        mass_kg: displacement mass (kg).
        cg_m: centre of gravity, body frame (m).
        rho_water: water density (kg/m^3).
        tol: largest accepted residual (-): relative volume error and CB-CG offset / length.

    Raises:
        HydrostaticsError: if the hull cannot carry the mass or the solver does not converge.
    """
    cg = np.asarray(cg_m, dtype=np.float64)
    heave0 = level_heave(hull, mass_kg, rho_water)
    target = mass_kg / rho_water
    length = float(hull.extents.max())

    def residual(x):
        heave, roll, pitch = x
        hs = hydrostatics(hull, heave, roll, pitch)
        if hs.displaced_volume_m3 <= 0.0:
            return np.array([-1.0, 0.0, 0.0])
        g_world = rotation(roll, pitch) @ cg + np.array([0.0, 0.0, heave])
        offset = (hs.centre_of_buoyancy_m - g_world) / length
        return np.array([hs.displaced_volume_m3 / target - 1.0, offset[0], offset[1]])

    sol = optimize.root(
        residual, np.array([heave0, 0.0, 0.0]), method="hybr", options={"xtol": 1e-3 * tol}
    )
    if np.max(np.abs(sol.fun)) > tol:  # judge the residual: hybr's flag is strict at round-off
        raise HydrostaticsError(
            f"{hull.source}: equilibrium solver did not converge "
            f"({sol.message.strip()}; residual {np.max(np.abs(sol.fun)):.3g})"
        )
    heave, roll, pitch = (float(v) for v in sol.x)
    hs = hydrostatics(hull, heave, roll, pitch)
    g_world = rotation(roll, pitch) @ cg + np.array([0.0, 0.0, heave])
    rise = hs.centre_of_buoyancy_m[2] - g_world[2]  # KB - KG
    volume = hs.displaced_volume_m3
    return Equilibrium(
        heave,
        roll,
        pitch,
        hs,
        g_world,
        gm_transverse_m=float(hs.waterplane_inertia_m4[0] / volume + rise),
        gm_longitudinal_m=float(hs.waterplane_inertia_m4[1] / volume + rise),
    )
