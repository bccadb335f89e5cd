"""Hull meshes: the closed triangle surface the simulator integrates pressure over (thesis sec. 3.4.1).

* :class:`HullMesh`: vertices (V, 3) float64 in metres, body frame (x forward, y port, z up),
  faces (F, 3) int64 wound counter-clockwise seen from outside (normals point out of the hull).
* :func:`load_hull`: any mesh trimesh reads (STL, OBJ, PLY, GLB, ...), checked for what the
  physics needs: closed (watertight), consistently wound, outward normals, sized in metres. Every
  failure is a :class:`HullError` naming the file and the problem.
* :func:`planing_hull`: the deterministic generator of the shipped deep-V planing hull
  (``vessel/boats/test_boat_hull.stl``, rewritten by :func:`write_default_hull`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

MIN_EXTENT_M = 1.0
"""Smallest plausible largest extent of a hull (m); below it the file is probably not in metres."""
MAX_EXTENT_M = 400.0
"""Largest plausible largest extent of a hull (m); above it the file is probably in mm or cm."""


class HullError(ValueError):
    """A hull mesh is unreadable or unusable for the physics (not closed, inside out, wrong units)."""


@dataclass(frozen=True, eq=False)
class HullMesh:
    """A closed, outward-wound triangle mesh of a hull, in metres, body frame."""

    vertices: np.ndarray
    """(V, 3) float64 vertex positions (m), body frame x forward, y port, z up."""
    faces: np.ndarray
    """(F, 3) int64 vertex indices, counter-clockwise seen from outside."""
    source: str = "<memory>"
    """Where the mesh came from (file path or generator name)."""
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) vertex positions of every face (m)."""
        return self.vertices[self.faces]

    @property
    def face_areas(self) -> np.ndarray:
        """(F,) triangle areas (m^2)."""
        return 0.5 * np.linalg.norm(self._cross(), axis=1)

    @property
    def face_normals(self) -> np.ndarray:
        """(F, 3) outward unit normals."""
        cross = self._cross()
        return cross / np.linalg.norm(cross, axis=1, keepdims=True)

    @property
    def volume_m3(self) -> float:
        """Enclosed volume (m^3) by the divergence theorem; positive for outward normals."""
        tri = self.triangles
        return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)

    @property
    def surface_area_m2(self) -> float:
        """Total surface area (m^2)."""
        return float(self.face_areas.sum())

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) minimum and maximum corner of the bounding box (m)."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def extents(self) -> np.ndarray:
        """(3,) bounding-box size along x, y, z (m)."""
        lo, hi = self.bounds
        return hi - lo

    def to_trimesh(self) -> trimesh.Trimesh:
        """The same surface as a :class:`trimesh.Trimesh` (for export and inspection)."""
        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)

    def _cross(self) -> np.ndarray:
        if "cross" not in self._cache:
            tri = self.triangles
            self._cache["cross"] = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        return self._cache["cross"]


def check_hull(mesh: trimesh.Trimesh, source: str) -> HullMesh:
    """Validate a trimesh surface as a hull and convert it to a :class:`HullMesh`.

    Raises:
        HullError: naming ``source`` when the mesh is empty, not watertight, inconsistently wound,
            inside out (non-positive volume) or implausibly sized (a unit mistake).
    """
    if len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise HullError(f"{source}: the mesh has no triangles (empty or corrupt file?)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise HullError(f"{source}: the mesh has non-finite vertex coordinates")
    if not mesh.is_watertight:
        open_edges = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))
        raise HullError(
            f"{source}: the mesh is not watertight ({open_edges} boundary edges): a hull "
            "must be a closed surface so its displaced volume is defined; close the deck "
            "and transom"
        )
    if not mesh.is_winding_consistent:
        raise HullError(
            f"{source}: the triangle winding is inconsistent (neighbouring faces point "
            "their normals to opposite sides); re-export with consistent normals"
        )
    hull = HullMesh(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64), source
    )
    if hull.volume_m3 <= 0.0:
        raise HullError(
            f"{source}: the mesh is inside out (enclosed volume {hull.volume_m3:.4g} m^3 "
            "is not positive, so its normals point inward); flip the faces"
        )
    size = float(hull.extents.max())
    if size > MAX_EXTENT_M:
        raise HullError(
            f"{source}: the hull is {size:.4g} units long; meshes must be in metres "
            f"(largest extent {MIN_EXTENT_M:g}-{MAX_EXTENT_M:g} m): it looks like "
            "millimetres or centimetres, scale it by 0.001 or 0.01"
        )
    if size < MIN_EXTENT_M:
        raise HullError(
            f"{source}: the hull is only {size:.4g} units long; meshes must be in metres "
            f"(largest extent {MIN_EXTENT_M:g}-{MAX_EXTENT_M:g} m): check the export units"
        )
    return hull


def load_hull(path: str | Path) -> HullMesh:
    """Read and check a hull mesh file (any format trimesh reads; scenes are merged into one mesh).

    Raises:
        HullError: naming the file for a missing, empty or corrupt file, or a mesh that fails
            :func:`check_hull`.
    """
    path = Path(path)
    if not path.is_file():
        raise HullError(f"{path}: hull mesh file not found")
    if path.stat().st_size == 0:
        raise HullError(f"{path}: the hull mesh file is empty")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for corrupt input
        raise HullError(
            f"{path}: cannot read the hull mesh ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise HullError(f"{path}: the file holds no triangle mesh")
    return check_hull(mesh, str(path))


def default_hull() -> HullMesh:
    """The hull of the shipped Test boat (the mesh its TOML names)."""
    from vessel.config import load_boat_config

    return load_hull(load_boat_config().hull_mesh_path)


@dataclass(frozen=True)
class PlaningHullShape:
    """Shape of the generated hard-chine deep-V planing hull, as fractions of the main dimensions.

    Positions along the hull are s = 0 at the transom to s = 1 at the stem; half-beams are fractions
    of beam / 2, heights fractions of the depth.
    """

    n_stations: int = 40
    """Cross sections from transom to stem (-)."""
    n_bottom: int = 6
    """Panels between keel and chine on each side (-)."""
    n_side: int = 4
    """Panels between chine and sheer on each side (-)."""
    n_deck: int = 6
    """Panels across the deck (-)."""
    chine_half_beam_transom: float = 0.80
    """Chine half-beam at the transom (fraction of beam/2)."""
    chine_half_beam_max: float = 0.86
    """Largest chine half-beam (fraction of beam/2)."""
    sheer_half_beam_transom: float = 0.94
    """Sheer (deck edge) half-beam at the transom (fraction of beam/2)."""
    s_max_beam: float = 0.45
    """Where the hull is widest (fraction of LOA from the transom)."""
    entrance_exponent: float = 2.0
    """Half-beam falls as 1 - ((s - s_max)/(1 - s_max))^exponent toward the stem (-)."""
    deadrise_transom_deg: float = 18.0
    """Bottom deadrise at the transom (deg); deep-V planing hulls have 16-22."""
    deadrise_bow_deg: float = 50.0
    """Bottom deadrise at the stem (deg)."""
    s_forefoot: float = 0.55
    """Where the keel starts to rise toward the stem (fraction of LOA from the transom)."""
    keel_rise_bow: float = 0.50
    """Keel height at the stem (fraction of depth)."""
    sheer_height_transom: float = 0.88
    """Deck-edge height at the transom (fraction of depth; 1 at the stem)."""


def _planform(s: np.ndarray, at_transom: float, peak: float, shape: PlaningHullShape) -> np.ndarray:
    """Half-beam fraction along s: linear from the transom to the widest point, then a fine entry."""
    aft = at_transom + (peak - at_transom) * s / shape.s_max_beam
    fwd = peak * (
        1.0 - ((s - shape.s_max_beam) / (1.0 - shape.s_max_beam)) ** shape.entrance_exponent
    )
    return np.where(s <= shape.s_max_beam, aft, np.clip(fwd, 0.0, None))


def _sections(loa: float, beam: float, depth: float, shape: PlaningHullShape) -> np.ndarray:
    """(stations, ring, 3) closed cross-section rings: keel, starboard bottom and side, deck, port."""
    s = np.linspace(0.0, 1.0, shape.n_stations)
    x = -0.5 * loa + s * loa
    half = 0.5 * beam
    y_chine = half * _planform(s, shape.chine_half_beam_transom, shape.chine_half_beam_max, shape)
    y_sheer = half * _planform(s, shape.sheer_half_beam_transom, 1.0, shape)
    rise = np.clip((s - shape.s_forefoot) / (1.0 - shape.s_forefoot), 0.0, None) ** 2
    z_keel = depth * shape.keel_rise_bow * rise
    deadrise = np.radians(
        shape.deadrise_transom_deg + (shape.deadrise_bow_deg - shape.deadrise_transom_deg) * s**2
    )
    z_sheer = depth * (shape.sheer_height_transom + (1.0 - shape.sheer_height_transom) * s)
    z_chine = np.minimum(z_keel + y_chine * np.tan(deadrise), 0.5 * (z_keel + z_sheer))

    def segment(ya, za, yb, zb, n, include_end):
        t = np.linspace(0.0, 1.0, n + 1)[: n + 1 if include_end else n]
        return ya[:, None] + (yb - ya)[:, None] * t, za[:, None] + (zb - za)[:, None] * t

    zero = np.zeros_like(s)
    parts = [  # starboard is -y; the ring runs keel -> starboard -> deck -> port -> (keel)
        segment(zero, z_keel, -y_chine, z_chine, shape.n_bottom, False),
        segment(-y_chine, z_chine, -y_sheer, z_sheer, shape.n_side, False),
        segment(-y_sheer, z_sheer, y_sheer, z_sheer, shape.n_deck, False),
        segment(y_sheer, z_sheer, y_chine, z_chine, shape.n_side, False),
        segment(y_chine, z_chine, zero, z_keel, shape.n_bottom, False),
    ]
    ys = np.concatenate([p[0] for p in parts], axis=1)
    zs = np.concatenate([p[1] for p in parts], axis=1)
    xs = np.broadcast_to(x[:, None], ys.shape)
    return np.stack([xs, ys, zs], axis=-1)


def planing_hull(
    loa_m: float, beam_m: float, depth_m: float, shape: PlaningHullShape = PlaningHullShape()
) -> HullMesh:
    """Generate a closed hard-chine deep-V planing hull with a transom stern and a flat deck.

    The origin is midships (x = 0 at LOA/2), on the centreline, at the baseline (z = 0 at the
    lowest point of the keel). Deterministic: the same arguments give the same mesh.
    """
    if min(loa_m, beam_m, depth_m) <= 0:
        raise ValueError(f"hull dimensions must be positive, got {loa_m}, {beam_m}, {depth_m}")
    rings = _sections(loa_m, beam_m, depth_m, shape)
    n_st, n_ring, _ = rings.shape
    vertices = rings.reshape(-1, 3)
    idx = np.arange(n_st * n_ring).reshape(n_st, n_ring)
    i, j = np.meshgrid(np.arange(n_st - 1), np.arange(n_ring), indexing="ij")
    a, b = idx[i, j], idx[i + 1, j]
    c, d = idx[i + 1, (j + 1) % n_ring], idx[i, (j + 1) % n_ring]
    quads = np.stack([a, b, c, d], axis=-1)
    # Split starboard quads along a-c and port quads along the mirrored diagonal b-d, so the
    # (slightly non-planar) quads give a mirror-symmetric surface and the hull floats upright.
    starboard = (j < n_ring // 2)[..., None]
    first = np.where(starboard, quads[..., [0, 1, 2]], quads[..., [0, 1, 3]])
    second = np.where(starboard, quads[..., [0, 2, 3]], quads[..., [1, 2, 3]])
    sides = np.concatenate([first.reshape(-1, 3), second.reshape(-1, 3)])
    centre = len(vertices)  # transom cap: a fan around the centroid of the (convex) transom ring
    vertices = np.vstack([vertices, rings[0].mean(axis=0)])
    ring0 = idx[0]
    cap = np.stack([np.full(n_ring, centre), ring0, np.roll(ring0, -1)], axis=1)
    mesh = trimesh.Trimesh(vertices, np.concatenate([sides, cap]), process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    hull = HullMesh(
        np.asarray(mesh.vertices, np.float64),
        np.asarray(mesh.faces, np.int64),
        "vessel.hull.planing_hull",
    )
    if hull.volume_m3 < 0.0:  # the ring order fixes the winding; flip it once if it is inward
        hull = HullMesh(hull.vertices, hull.faces[:, ::-1].copy(), hull.source)
    return check_hull(hull.to_trimesh(), hull.source)


def write_default_hull(path: str | Path | None = None) -> Path:
    """Regenerate the shipped hull STL from the Test boat's main dimensions; return its path."""
    from vessel.config import load_boat_config

    config = load_boat_config()
    target = Path(path) if path is not None else config.hull_mesh_path
    hull = planing_hull(config.loa_m, config.beam_m, config.depth_m)
    hull.to_trimesh().export(target, file_type="stl")
    return target
