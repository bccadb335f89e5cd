"""Per-triangle hull loads with waterline splitting (thesis sec. 3.4.1 Algorithm 1 and sec. 3.4.2).

For one boat (one parallel iteration of the step kernel) :meth:`HullForces.boat_loads` runs serially
over that boat's hull: it places every vertex in the world, samples the water height above it from the
ocean's device-side ``height_at``, classifies each triangle and, where the waterline cuts it, splits it
into the standard sub-triangles (one vertex below: one sub-triangle below; two below: two; cut points
interpolated along the edges by the vertex depths). Force and torque about the CG are summed in
registers, so no atomics are needed: a flat loop over all triangles would add into each boat's sums
atomically, and those adds serialise on the boat.
Only the vertex pass works in world coordinates (the depths need the world position); the face loop
runs in the body frame on precomputed normals, areas and centroids and the summed loads are rotated
back once (about 20 % less CPU time per step than rotating every normal and corner).

The vertex depths live in a local array of the boat's loop iteration, not in a field: LLVM can then
see that the vertex pass's stores do not alias the runtime's field pointers, and vectorises the
pass (4 lanes; it still gathers the vertex rows, whose field pointers it reloads in the loop). The
wetted length of eq. 3.9 is the x extent of the wet
vertices, which are stored in order of x so that it is an integer min/max reduction.

Most faces are never classified one by one. The vertices (in x order) form ``WATERLINE_SLICES``
groups, and every vertex has its rank in body z. The vertex pass also finds, per group, the
highest rank of a wet vertex and the lowest of a dry one. A face whose corners lie in groups h and
h + 1 has no wet corner if its lowest corner ranks above both groups' highest wet one, and no dry
corner if its highest ranks below both lowest dry ones. The faces are stored by group and, within
it, by falling lowest rank, so both kinds form runs at the two ends of the group, looked up in
tables per threshold (``_dry_until``, ``_wet_from``). Faces spanning more groups are always
classified. For the Test boat in a 10 m/s sea about 63 % of the faces fall in a dry run and 20 %
in a wet one; the dry runs are a branch-free air-load loop that the compiler vectorises.

The passes over the cut and the fully wet faces store to no field inside their loops, so that the
compiler vectorises them too (after a field store it reloads the field pointers in every
iteration, which keeps a loop scalar): the new slamming fluxes of a chunk of ``SWEPT_CHUNK`` faces
wait in a local buffer and are stored after it, and those passes read the corner depths from a
per-boat field copy. Reading them from the vertex pass's local array with vector gathers made LLVM
treat that array as escaping, which un-vectorised the vertex pass. The face lists stay in a field:
as a local array (2036 entries) they made the first compile of the step kernel 17 s instead of 7 s
(Taichi's passes grow faster than linearly with a local array's size).

Sums are regrouped where that is exact algebra, so that most faces cost little:

* the vertex pass also sums the hydrostatics of the fully wet faces, which are linear in the corner
  depths (per-vertex weights precomputed; ``max(d, 0)`` makes dry faces vanish); cut faces replace
  their share by the exact pieces;
* dry faces (two thirds of the Test boat's) only add ``s = k A max((V + w x c).n, 0)`` to the air
  moments ``S0 = sum s``, ``S1 = sum s c``, ``S2 = sum s c c^T``, turned into force and torque once
  per boat, in a first pass that also lists the cut and fully wet faces outside the runs; the cut
  faces (a tenth) then take the waterline split in a second pass, and the fully wet ones (listed
  and in runs) only their velocity-dependent loads in a third;
* the slamming history is stamped with the boat's evaluation count, so a dry face need not write
  its zero flux (an entry not written by the previous evaluation reads as 0).

Modelling decisions (each per (sub)triangle; ``n`` outward unit normal, depth ``d = eta - z``):

* Hydrostatics (eqs. 3.6-3.7): pressure force ``-rho g d A n`` with its full vector and the *exact*
  first moment of the linear pressure over each piece (``int d r dA = A/12 (sum d_i r_i + sum d_i
  sum r_i)``). In calm water the thesis's zeroed horizontal components would give the same force and
  moment (the horizontal pressure gradient vanishes, so ``int z p n_y dA = 0``); the full vector is
  kept because in waves it carries the Froude-Krylov surge/sway force and the wave yaw/roll moments.
  The sum over the wetted polyhedron is then exactly Archimedes (with the centre of buoyancy).
* Viscous resistance (eqs. 3.8-3.9): ``-1/2 rho C_f A |v_t| v_t`` with ``v_t`` the tangential part of
  the triangle's velocity; ``C_f`` from the ITTC-1957 line with ``Rn = |v_cg| L_sub / nu``, ``L_sub`` the
  body-x extent of the submerged vertices, ``Rn`` floored at ``SimConfig.reynolds_min``.
* Pressure/suction drag (eq. 3.10) with ``cos = n . v/|v|`` (Kerner's normalised form, so ``f_p``,
  ``f_s`` act on a cosine and ``C_PD*``/``C_SD*`` carry the units of the config). The suction
  pressure is capped at the local hydrostatic pressure ``rho g d``: a face that would be sucked
  below ambient pressure ventilates (a planing hull's transom runs dry), so at most it cancels its
  own buoyancy. Uncapped, the transom's suction alone was ~100 kN at 30 kn for the Test boat.
* Wave drift (eq. 3.11): applied on the waterline segment of each cut triangle as Faltinsen's
  short-wave mean drift ``1/2 rho g A^2 sin^2(...) dl`` on the weather side only (``n_h . k < 0``),
  along ``-n_h`` (horizontal only, as the thesis says). The thesis's per-triangle ``1/2 rho g A^2 N``
  has units of N/m and sums to zero over a closed hull; the waterline integral is what it abbreviates.
  That asymptote holds for waves shorter than the hull; longer ones pass it nearly unreflected. So
  ``A`` is the energy-equivalent amplitude ``sqrt(2 m0)`` of the components shorter than twice the
  hull length (:func:`drift_amplitudes`), not Hs/2: with Hs/2 of a 15 m/s sea (Hs ~ 4.8 m, peak
  wavelength ~190 m) the formula pushed a 15 m boat with ~400 kN, several times its thrust.
* Slamming (eq. 3.12): ``-(2 A cos / S_tot) m v / slam_time`` gated by Kerner's trigger
  ``clamp(G / G_ref, 0, 1)^p`` with ``G`` the rise of the triangle's swept-volume flux
  ``A_sub max(v.n, 0)`` per unit area and time, scaled by ``hydro.slamming_scale``. Eq. 3.12 as printed
  is a momentum; dividing by a time scale makes it a force, and the trigger keeps it to impacts (a
  bow ploughing at constant speed has no rising flux).
* Air resistance (eq. 3.5) on the part above water: ``-1/2 rho_air C_air A cos |v| v`` with the
  projected area ``A cos`` of the triangles facing the motion (their sum is the projected area A_p).
  Still air: the wind's share comes from the Isherwood loads of :mod:`vessel.wind`. A boat with
  ``C_air = 0`` (required by Isherwood's 1972 table model, whose C_X carries the hull's own air
  drag) has no panel air load.

Velocity-dependent terms of a cut triangle are evaluated once at the centroid of its submerged part
with its submerged area (velocity is linear over the plane, so this is exact for the linear terms).
Water particle (orbital) velocities are not modelled: the ocean provides elevations only.
"""

import math
from dataclasses import dataclass

import numpy as np

from taichi_ocean.runtime import ensure_init, ti
from vessel.field_tree import FieldTree

vec3 = ti.math.vec3
vec4 = ti.math.vec4

WATERLINE_SLICES = 8
"""Groups of consecutive hull vertices (in body x order) of :class:`WaterlineRuns` (count). For
the Test boat in a 10 m/s sea 8 groups put ~63 % of the faces in dry runs and ~20 % in wet ones;
16 or 32 found ~1 % more but ran 5 % slower (more, shorter loops). A setting of the kernel's
speed, not of the physics: every number of groups gives the same loads (up to the float
summation order)."""
SWEPT_CHUNK = 32
"""Faces per chunk of the cut and fully wet passes, whose new slamming fluxes wait in a local buffer
of this size (count): a multiple of the 8 float lanes times the compiler's unroll of 4."""
BOTTOM_NORMAL_Z = -0.5
"""A face whose outward unit normal has a body-z component below this faces down (less than 60 deg
from level): the bottom, whose hydrostatic pressure the planing law relieves toward the transom and
whose pressure side it sets (eq. 3.10 on every other face)."""
MIN_RELIEF_LENGTH_M = 1e-6
"""Floor on the planing law's hydrostatic relief length (m): at rest it is 0."""
TANH_CLAMP = 9.0
"""Where :func:`_tanh` clamps its argument: tanh(9) = 1 - 3e-8 is 1 in float32 (-)."""
TANH_NUMERATOR = (
    1.0,
    0.12918573653407425,
    0.0029200646127909395,
    9.2614017482290444e-06,
    -1.2764032609713881e-08,
    1.8217878160892154e-11,
)
"""P of :func:`_tanh`'s tanh(x) ~ x P(x^2) / Q(x^2), constant term first (-): a least-squares fit
to tanh on [0, TANH_CLAMP] with Lawson's weights (docs/physics.md, "Vectorised tanh")."""
TANH_DENOMINATOR = (1.0, 0.46251862917073211, 0.023760285905805176, 0.00022800591172513773)
"""Q of :func:`_tanh`, constant term first (-)."""
UNKNOWN_FLUX = -1.0
"""Slamming history value meaning "no previous step" (m^3/s; real fluxes are >= 0)."""


@dataclass(frozen=True)
class HullCoefficients:
    """The scalar constants of the hull loads, in SI (built from BoatConfig + SimConfig)."""

    rho_water: float  # kg/m^3
    g: float  # m/s^2
    nu_water: float  # m^2/s
    C_PD1: float  # kg/(m^2 s)
    C_PD2: float  # kg/m^3
    C_SD1: float  # kg/(m^2 s)
    C_SD2: float  # kg/m^3
    f_p: float  # -
    f_s: float  # -
    slamming_scale: float  # -
    rho_air: float  # kg/m^3
    C_air: float  # -
    mass_kg: float  # kg
    reynolds_min: float  # -
    slam_accel_ref_ms2: float  # m/s^2
    slam_exponent: float  # -
    slam_time_s: float  # s
    planing: bool = False  # the planing pressure law on the bottom instead of eq. 3.10
    planing_lift_slope: float = 0.0  # 1/rad
    planing_relief: float = 0.0  # -
    planing_beam_m: float = 0.0  # m

    @classmethod
    def from_configs(cls, boat, sim) -> "HullCoefficients":
        """Collect the constants from a :class:`vessel.config.BoatConfig` and a SimConfig."""
        h, a = boat.hydro, boat.air
        return cls(
            rho_water=h.rho_water,
            g=boat.g,
            nu_water=h.nu_water,
            C_PD1=h.C_PD1,
            C_PD2=h.C_PD2,
            C_SD1=h.C_SD1,
            C_SD2=h.C_SD2,
            f_p=h.f_p,
            f_s=h.f_s,
            slamming_scale=h.slamming_scale,
            rho_air=a.rho_air,
            C_air=a.C_air,
            mass_kg=boat.mass_kg,
            reynolds_min=sim.reynolds_min,
            slam_accel_ref_ms2=sim.slam_accel_ref_ms2,
            slam_exponent=sim.slam_exponent,
            slam_time_s=sim.slam_time_s,
            planing=h.pressure_law == "planing",
            planing_lift_slope=h.planing_lift_slope,
            planing_relief=h.planing_relief,
            planing_beam_m=h.planing_beam_m,
        )


def triangle_geometry(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (F, 3) and areas (F,) of a mesh's triangles (float64).

    Raises:
        ValueError: for degenerate (zero-area) triangles, whose normal is undefined.
    """
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    if np.any(norm <= 0.0):
        bad = np.flatnonzero(norm <= 0.0)
        raise ValueError(
            f"hull mesh has {bad.size} degenerate triangle(s) (zero area), first: "
            f"face {int(bad[0])}"
        )
    return cross / norm[:, None], 0.5 * norm


def drift_amplitudes(water, hull_length_m: float) -> np.ndarray:
    """Per sea state, the amplitude A (m) of eq. 3.11: sqrt(2 m0_short), with m0_short the variance
    of the surface's components shorter than twice the hull length (wavenumber >= pi / L).

    Computed once from the ocean's current grid of elevations (``surface_grid()``: NumPy FFT of
    each sea's (N, N) field); water without one (calm) gives 0.
    """
    num_seas = int(getattr(water, "num_seas", 1))
    if not hasattr(water, "surface_grid"):
        return np.zeros(num_seas)
    eta = np.asarray(water.surface_grid(), dtype=np.float64)[..., 0]
    n = eta.shape[-1]
    power = np.abs(np.fft.fft2(eta, axes=(-2, -1)) / (n * n)) ** 2  # variance per mode
    k = 2.0 * math.pi * np.fft.fftfreq(n, d=float(water.size) / n)
    short = np.hypot(k[:, None], k[None, :]) >= math.pi / hull_length_m
    return np.sqrt(2.0 * (power * short).sum(axis=(-2, -1)))


@dataclass(frozen=True)
class WaterlineRuns:
    """The face order and tables that let most faces skip classification (see the module notes).

    The vertices are taken in the order given (the hull kernel sorts them by body x first) and cut
    into ``slices`` groups of consecutive ones; faces are grouped by the lowest group among their
    corners (``slices``: corners in more than two adjacent groups) and, within a group, stored by
    falling lowest corner rank.
    """

    slices: int
    """Vertex groups (count)."""
    z_rank: np.ndarray
    """(V,) int32: each vertex's rank in body z (0 the lowest)."""
    vertex_start: np.ndarray
    """(slices + 1,) int64: the first vertex of each group, floor(h V / slices), then V."""
    face_order: np.ndarray
    """(F,) int64: the given face index of each stored face."""
    group_start: np.ndarray
    """(slices + 2,) int32: the first stored face of each face group, then F."""
    dry_until: np.ndarray
    """(slices, V + 1) int32: ``dry_until[h, t + 1]`` ends the run of group h's faces, from its
    start, whose lowest corner ranks above t: none of them has a corner at or below rank t."""
    wet_from: np.ndarray
    """(slices, V + 1) int32: ``wet_from[h, t]`` starts the run of group h's faces, to its end,
    whose highest corner ranks below t: none of them has a corner at or above rank t."""

    @classmethod
    def of(cls, vertices: np.ndarray, faces: np.ndarray, slices: int) -> "WaterlineRuns":
        """The runs of a mesh: (V, 3) vertices in body axes, (F, 3) faces, ``slices`` groups.

        Raises:
            ValueError: for fewer than 1 or more than V groups.
        """
        num_vertices = vertices.shape[0]
        slices = int(slices)
        if not 1 <= slices <= num_vertices:
            raise ValueError(
                f"waterline slices must be between 1 and the hull's {num_vertices} "
                f"vertices, got {slices}"
            )
        z_rank = np.argsort(np.argsort(vertices[:, 2], kind="stable"), kind="stable")
        vertex_start = (np.arange(slices + 1) * num_vertices) // slices
        slice_of = np.repeat(np.arange(slices), np.diff(vertex_start))[faces]
        home = slice_of.min(axis=1)
        home = np.where(slice_of.max(axis=1) - home <= 1, home, slices)
        lowest = z_rank[faces].min(axis=1)
        order = np.lexsort((-lowest, home))
        home, lowest = home[order], lowest[order]
        highest = z_rank[faces[order]].max(axis=1)
        group_start = np.searchsorted(home, np.arange(slices + 2))
        thresholds = np.arange(num_vertices + 1)
        dry_until = np.zeros((slices, num_vertices + 1), dtype=np.int32)
        wet_from = np.zeros((slices, num_vertices + 1), dtype=np.int32)
        for h in range(slices):
            start, end = group_start[h], group_start[h + 1]
            dry_until[h] = start + (lowest[None, start:end] >= thresholds[:, None]).sum(axis=1)
            run_max = np.maximum.accumulate(highest[start:end][::-1])[::-1]
            wet_from[h] = end - (run_max[None, :] < thresholds[:, None]).sum(axis=1)
        return cls(
            slices,
            z_rank.astype(np.int32),
            vertex_start,
            order,
            group_start.astype(np.int32),
            dry_until,
            wet_from,
        )


@ti.data_oriented
class HullForces:
    """Hull mesh on the device plus per-boat scratch; a @ti.func computes one boat's hull loads.

    Args:
        num_boats: boats simulated in parallel.
        vertices_cg: (V, 3) hull vertices in the body frame relative to the CG (m).
        faces: (F, 3) vertex indices, counter-clockwise seen from outside.
        coeffs: the scalar constants.
        slices: groups of consecutive vertices (in x order) whose highest wet and lowest dry
            corner decide which faces need no classification (:data:`WATERLINE_SLICES`).
        water: an ocean with the device-side ``grid_point(x, y)``, ``height_near(sea, u, v)`` and
            ``grid_per_metre`` of :mod:`taichi_ocean.ocean` (a hull wraps its origin once).
    """

    def __init__(
        self,
        num_boats: int,
        vertices_cg: np.ndarray,
        faces: np.ndarray,
        coeffs: HullCoefficients,
        water,
        slices: int = WATERLINE_SLICES,
    ) -> None:
        ensure_init()
        vertices_cg = np.asarray(vertices_cg, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        # Vertices in order of body x, so that the wetted extent is the first and the last wet
        # index: integer min/max reductions, which the compiler vectorises (float ones it does not).
        order = np.argsort(vertices_cg[:, 0], kind="stable")
        vertices_cg = vertices_cg[order]
        faces = np.argsort(order)[faces]
        runs = WaterlineRuns.of(vertices_cg, faces, slices)
        self._face_order = runs.face_order
        faces = faces[runs.face_order]
        normals, areas = triangle_geometry(vertices_cg, faces)
        self.num_boats = int(num_boats)
        self.num_vertices = int(vertices_cg.shape[0])
        self.num_faces = int(faces.shape[0])
        self.total_area = float(areas.sum())
        self.aft_x = float(vertices_cg[0, 0])
        """Body x of the hull's aftmost point (m, from the CG): the planing law's trailing edge."""
        self.c = coeffs
        self.water = water
        # Per vertex (SOA): its position p and its weights in the hydrostatic sums of the
        # fully wet faces around it, which are linear in the corner depths d_i (eqs. 3.6-3.7):
        # W n = sum_i d_i (A/3) n and M x n = sum_i d_i (A/12) (p_i + 3 c) x n. The vertex pass
        # sums max(d, 0) times them, exact for fully wet faces and 0 for dry ones; the face loop
        # corrects only the cut faces.
        centroids = vertices_cg[faces].mean(axis=1)
        weight_w = np.zeros_like(vertices_cg)
        weight_m = np.zeros_like(vertices_cg)
        for corner in range(3):
            np.add.at(weight_w, faces[:, corner], (areas / 3.0)[:, None] * normals)
            np.add.at(
                weight_m,
                faces[:, corner],
                (areas / 12.0)[:, None]
                * np.cross(vertices_cg[faces[:, corner]] + 3.0 * centroids, normals),
            )
        # Every field of the hull in one SNode tree: Taichi allows a few hundred trees per
        # process, and a field created after the first kernel launch would take a tree of its own.
        tree = FieldTree()
        # One row per coordinate (p x, y, z, then w, then m), each read with unit stride.
        self.vertex_rows = tree.field(
            ti.f32, np.concatenate([vertices_cg, weight_w, weight_m], axis=1).T.astype(np.float32)
        )
        self.num_slices = runs.slices
        self._z_rank = tree.field(ti.i32, runs.z_rank)
        self._group_start = tree.field(ti.i32, runs.group_start)
        self._dry_until = tree.field(ti.i32, runs.dry_until)
        self._wet_from = tree.field(ti.i32, runs.wet_from)
        # The face constants, one array per member and coordinate (each pass loads only what it
        # uses, and a run of faces as plain vector loads, not strided ones that need shuffles):
        # corner indices, outward normal n, centroid c, area A and 1/A, and the air-load
        # coefficients k A n and k A (c x n) of a dry face (k = rho_air C_air / 2, eq. 3.5).
        k_air = 0.5 * coeffs.rho_air * coeffs.C_air
        members = {
            "idx": faces.astype(np.int32),
            "n": normals,
            "c": centroids,
            "air_n": k_air * areas[:, None] * normals,
            "air_cn": k_air * areas[:, None] * np.cross(centroids, normals),
        }
        for name, values in members.items():
            integer = name == "idx"
            setattr(
                self,
                f"_face_{name}",
                tree.vectors(
                    ti.i32 if integer else ti.f32,
                    values.astype(np.int32 if integer else np.float32),
                ),
            )
        self._face_area = tree.field(ti.f32, areas.astype(np.float32))
        self._face_inv_area = tree.field(ti.f32, (1.0 / areas).astype(np.float32))
        # Slamming history per boat and triangle: the swept-volume flux (m^3/s) and the boat's
        # evaluation count when it was written. Only wet faces write; an entry not written by the
        # previous evaluation reads as 0 (the face was dry), so the dry-face pass stores nothing.
        self._history = tree.records(
            {"flux": ti.f32, "at": ti.i32}, (self.num_boats, self.num_faces)
        )
        self._evaluations = tree.field(ti.i32, shape=(self.num_boats,))
        """Hull-load evaluations of each boat since its last reset (count)."""
        self.swept = SweptHistory(self)
        """The previous evaluation's swept flux per (boat, triangle): ``swept.to_numpy()``."""
        # Per boat: the faces of this step with a wet corner, the fully wet ones from the front,
        # the cut ones from the back (listed by the face loop's first pass).
        self._listed = tree.field(ti.i32, shape=(self.num_boats, self.num_faces))
        # Per boat: the vertex depths of this evaluation, read by the vectorised face passes.
        self._corner_depths = tree.field(ti.f32, shape=(self.num_boats, self.num_vertices))
        # The mesh's own index of each stored face (the history is reported in mesh order).
        self._original_face = tree.field(ti.i32, self._face_order.astype(np.int32))
        self._tree = tree.finalize()

    @property
    def bytes_per_boat(self) -> int:
        """Device memory of the per-boat scratch (B): slamming history and face list per face,
        corner depths per vertex, the evaluation count."""
        return 12 * self.num_faces + 4 * self.num_vertices + 4

    @ti.kernel
    def clear_history(self, mask: ti.types.ndarray(dtype=ti.i32, ndim=1)):
        """Forget the slamming history of the boats with ``mask[b] != 0`` (after a reset).

        The history becomes "unknown" (-1): the first step after a reset only records the swept
        flux, so a boat reset at speed does not see its bow hit the water as an impact.
        """
        for b, f in self._history:
            if mask[b] != 0:
                self._history[b, f].flux = UNKNOWN_FLUX
                self._history[b, f].at = 0
        for b in self._evaluations:
            if mask[b] != 0:
                self._evaluations[b] = 0

    @ti.kernel
    def _swept_now(self, out: ti.types.ndarray(dtype=ti.f32, ndim=2)):
        for b, f in self._history:
            entry = self._history[b, f]
            out[b, self._original_face[f]] = entry.flux if entry.at == self._evaluations[b] else 0.0

    @ti.func
    def boat_loads(
        self,
        b: ti.i32,
        pos: vec3,
        rot: ti.math.mat3,
        vel: vec3,
        omega: vec3,
        sea: ti.i32,
        offset: ti.math.vec2,
        wave_amp: ti.f32,
        wave_dir: ti.math.vec2,
        dt: ti.f32,
    ):
        """Hull force (world, N), torque about the CG (world axes, N m) and displaced volume (m^3)
        of boat ``b`` (its rows of the per-boat scratch and slamming history).

        ``pos`` is the CG in the world, ``rot`` the body->world rotation, ``vel`` the CG velocity
        (world), ``omega`` the angular velocity in BODY axes. The ocean is sampled at the vertex's
        world (x, y) plus the boat's ``offset`` in sea state ``sea``; ``wave_amp`` (m) and the unit
        propagation direction ``wave_dir`` feed the wave drift; ``dt`` (s) is the time since the
        previous evaluation, over which the slamming trigger takes the rise of the swept flux.

        Only the vertex pass works in the world (it needs the water height above each vertex); the
        face passes run in the body frame on the precomputed normals, areas and centroids, with the
        velocity, the vertical and the wave direction rotated into it once per boat, and the summed
        loads rotated back once (dot and cross products are invariant under the rotation). The
        passes, in order: :meth:`_vertex_pass`, :meth:`_classify_faces`, :meth:`_cut_faces` and
        :meth:`_wet_faces`; then :func:`_air_loads` and the hydrostatic sums give the totals.
        """
        depths = ti.Vector.zero(ti.f32, self.num_vertices)
        top_wet = ti.Vector.zero(ti.i32, self.num_slices)  # per slice, the highest wet z rank
        bottom_dry = ti.Vector.zero(ti.i32, self.num_slices)  # and the lowest dry one
        w_n, m_n, wet_back, wet_front = self._vertex_pass(
            b, pos, rot, sea, offset, depths, top_wet, bottom_dry
        )
        speed = vel.norm()
        cf = self._friction_coefficient(speed, wet_front - wet_back)
        up_b, vel_b, wave_b = _body_axes(rot, vel, wave_dir)
        chord = self._planing_chord(speed, wet_back, wet_front)
        inv_dt = 1.0 / dt
        evaluation = self._next_evaluation(b)
        # Three face passes: short loops keep the accumulators of each pass in registers and the
        # classification out of the heavy code.
        wet_runs = ti.Vector.zero(ti.i32, self.num_slices)  # per group, its fully wet run's start
        air, num_full, num_cut = self._classify_faces(
            b, depths, top_wet, bottom_dry, vel_b, omega, wet_runs
        )
        force, torque, w_n, m_n, air = self._cut_faces(
            b, num_cut, evaluation, vel_b, omega, cf, inv_dt, up_b, chord, wave_b, wave_amp, w_n,
            m_n, air,
        )  # fmt: skip
        force, torque = self._wet_faces(
            b, num_full, wet_runs, evaluation, vel_b, omega, cf, inv_dt, up_b, chord, force, torque
        )
        f_air, t_air = _air_loads(air, vel_b, omega)
        force += f_air
        torque += t_air
        rho_g = self.c.rho_water * self.c.g
        force -= rho_g * w_n  # hydrostatic pressure (eqs. 3.6-3.7), full vector
        torque -= rho_g * m_n
        volume = -up_b.dot(w_n)  # vertical pressure force / (rho g)
        return rot @ force, rot @ torque, volume

    @ti.func
    def _vertex_pass(
        self,
        b: ti.i32,
        pos: vec3,
        rot: ti.math.mat3,
        sea: ti.i32,
        offset: ti.math.vec2,
        depths: ti.template(),
        top_wet: ti.template(),
        bottom_dry: ti.template(),
    ):
        """The vertex pass: each vertex's depth below the water, and the sums the face passes take
        from the vertices.

        Places each vertex in the world (CG ``pos`` in m, body->world rotation ``rot``) and
        samples the water height eta above its world (x, y) plus ``offset`` (m) in sea state
        ``sea``. Fills ``depths`` ((V,) f32, m: eta - z, > 0 under water; vertices in x order) and
        its copy in ``_corner_depths[b]``, and, per vertex group s of :class:`WaterlineRuns`,
        ``top_wet[s]``, the highest z rank of a wet vertex (-1: none), and ``bottom_dry[s]``, the
        lowest z rank of a dry one (V: none), (slices,) i32 each.

        Returns ``w_n`` = sum W n (m^3) and ``m_n`` = sum M x n (m^4) over all faces with their
        corner depths taken as max(d, 0) (body axes): the hydrostatics of eqs. 3.6-3.7 over
        -rho g, exact for the fully wet faces and 0 for the dry ones; then the body x of the
        aftmost and of the foremost wet vertex (m; both 0 when none is wet), whose distance is
        the wetted length of eq. 3.9.
        """
        # The boat's origin is wrapped onto the ocean grid once; a vertex adds its rotated offset in
        # grid units.
        origin = self.water.grid_point(pos[0] + offset[0], pos[1] + offset[1])
        scale = ti.static(self.water.grid_per_metre)
        row_u = scale * vec3(rot[0, 0], rot[0, 1], rot[0, 2])
        row_v = scale * vec3(rot[1, 0], rot[1, 1], rot[1, 2])
        up_b = vec3(rot[2, 0], rot[2, 1], rot[2, 2])  # world z in body axes
        first_wet = self.num_vertices
        last_wet = -1
        w_n = vec3(0.0)  # sum of W n: hydrostatic force / (-rho g)
        m_n = vec3(0.0)  # sum of M x n: hydrostatic torque / (-rho g)
        for s in range(self.num_slices):  # the groups of WaterlineRuns.vertex_start
            top = -1
            bottom = self.num_vertices
            for i in range(
                s * self.num_vertices // self.num_slices,
                (s + 1) * self.num_vertices // self.num_slices,
            ):
                v = self._vertex_row(0, i)
                eta = self.water.height_near(
                    sea, origin[0] + row_u.dot(v), origin[1] + row_v.dot(v)
                )
                depth = eta - (pos[2] + up_b.dot(v))
                depths[i] = depth
                wet_depth = ti.max(depth, 0.0)
                w_n += wet_depth * self._vertex_row(3, i)
                m_n += wet_depth * self._vertex_row(6, i)
                first_wet = ti.min(first_wet, ti.select(depth > 0.0, i, self.num_vertices))
                last_wet = ti.max(last_wet, ti.select(depth > 0.0, i, -1))
                rank = self._z_rank[i]
                top = ti.max(top, ti.select(depth > 0.0, rank, -1))
                bottom = ti.min(bottom, ti.select(depth > 0.0, self.num_vertices, rank))
            top_wet[s] = top
            bottom_dry[s] = bottom
        # The vectorised face passes read the depths from a field copy: read from the local array
        # with vector gathers, it would escape for LLVM, whose vertex pass above would then no
        # longer be vectorised (it could not hoist the field pointers past its stores).
        for i in range(self.num_vertices):
            self._corner_depths[b, i] = depths[i]
        wet_back = 0.0
        wet_front = 0.0
        if last_wet >= 0:
            wet_back = self.vertex_rows[0, first_wet]
            wet_front = self.vertex_rows[0, last_wet]
        return w_n, m_n, wet_back, wet_front

    @ti.func
    def _friction_coefficient(self, speed: ti.f32, wet_length: ti.f32) -> ti.f32:
        """ITTC-1957 friction coefficient C_f (-) of eq. 3.9 at the CG speed ``speed`` (m/s) over
        the wetted length ``wet_length`` (m), the Reynolds number floored at
        ``SimConfig.reynolds_min``."""
        reynolds = ti.max(speed * wet_length / self.c.nu_water, self.c.reynolds_min)
        log_rn = ti.log(reynolds) / ti.log(10.0)
        return 0.075 / ((log_rn - 2.0) * (log_rn - 2.0))  # eq. 3.9

    @ti.func
    def _classify_faces(
        self,
        b: ti.i32,
        depths: ti.template(),
        top_wet: ti.template(),
        bottom_dry: ti.template(),
        vel_b: vec3,
        omega: vec3,
        wet_runs: ti.template(),
    ):
        """Pass 1: the air loads of the dry faces, and the lists of the fully wet and the cut ones.

        Per face group of :class:`WaterlineRuns`, the run of faces that cannot have a wet corner
        (by ``top_wet``, as the vertex pass fills it) takes its air loads unclassified; the faces
        between it and the run that cannot have a dry corner (by ``bottom_dry``) are classified by
        their corner ``depths`` ((V,), m): the dry ones take their air load, the fully wet ones
        are listed from the front of ``_listed[b]``, the cut ones from its back. Fills
        ``wet_runs`` ((slices,) i32) with the first face of each group's fully wet run.

        Returns the air moments of the dry faces at the CG velocity ``vel_b`` (m/s) and angular
        velocity ``omega`` (rad/s), body axes, as the 10 accumulators of :func:`_air_moments`
        (eq. 3.5; S0 in kg/s, S1 in kg m/s, S2 in kg m^2/s); then the numbers of listed fully wet
        and of cut faces.
        """
        # Air load (eq. 3.5) of the dry (parts of) faces, f = -s (V + w x c) with
        # s = k A max((V + w x c).n, 0): summed as the moments S0 = sum s, S1 = sum s c and
        # S2 = sum s c c^T (diagonal and off-diagonal), turned into force and torque once per boat.
        air = ti.Vector.zero(ti.f32, 10)  # S0, S1 (x, y, z), S2 diagonal, S2 (xy, xz, yz)
        num_full = 0
        num_cut = 0
        for h in range(self.num_slices + 1):
            start = self._group_start[h]
            dry_end = start
            wet_start = self._group_start[h + 1]
            if h < self.num_slices:  # the last group (faces spanning three slices) is classified
                h2 = ti.min(h + 1, self.num_slices - 1)
                dry_end = self._dry_until[h, ti.max(top_wet[h], top_wet[h2]) + 1]
                wet_start = self._wet_from[h, ti.min(bottom_dry[h], bottom_dry[h2])]
                wet_runs[h] = wet_start
            for f in range(start, dry_end):  # no corner can be wet: air resistance only
                air += _dry_face_air(self._face(f), vel_b, omega)
            for f in range(dry_end, wet_start):
                face = self._face(f)
                idx = face.idx
                d0 = depths[idx[0]]
                d1 = depths[idx[1]]
                d2 = depths[idx[2]]
                if d0 <= 0.0 and d1 <= 0.0 and d2 <= 0.0:  # dry: air resistance only
                    air += _dry_face_air(face, vel_b, omega)
                elif d0 > 0.0 and d1 > 0.0 and d2 > 0.0:
                    self._listed[b, num_full] = f
                    num_full += 1
                else:
                    num_cut += 1
                    self._listed[b, self.num_faces - num_cut] = f
        return air, num_full, num_cut

    @ti.func
    def _cut_faces(
        self,
        b: ti.i32,
        num_cut: ti.i32,
        evaluation: ti.i32,
        vel_b: vec3,
        omega: vec3,
        cf: ti.f32,
        inv_dt: ti.f32,
        up_b: vec3,
        chord: vec3,
        wave_b: vec3,
        wave_amp: ti.f32,
        w_n: vec3,
        m_n: vec3,
        air: ti.types.vector(10, ti.f32),
    ):
        """Pass 2: the loads of the ``num_cut`` cut faces, listed from the back of ``_listed[b]``.

        Each face is split at the waterline (:func:`_waterline_split`). Its submerged part takes
        the water load of :meth:`_water_load` (``vel_b``, ``omega``, ``cf``, ``inv_dt`` as there)
        and its waterline segment the wave drift of eq. 3.11 (amplitude ``wave_amp`` in m, unit
        propagation direction ``wave_b`` and vertical ``up_b``, body axes); the exact hydrostatic
        pieces replace the face's share of the vertex pass's sums ``w_n`` (m^3) and ``m_n`` (m^4,
        eqs. 3.6-3.7), and the part above water adds to the air moments ``air`` (eq. 3.5). Each
        face's swept flux goes to the slamming history of evaluation ``evaluation``.

        Returns the force (N) and the torque about the CG (N m) of these water and drift loads,
        body axes, then ``w_n``, ``m_n`` and ``air`` with the cut faces' shares.
        """
        rho_g = self.c.rho_water * self.c.g
        k_air = ti.static(0.5 * self.c.rho_air * self.c.C_air)
        force = vec3(0.0)
        torque = vec3(0.0)
        # The pass goes in chunks: the new slamming fluxes of a chunk are kept in a local buffer and
        # stored afterwards, so that the chunk's loop stores to no field and the compiler
        # vectorises it (after a field store it reloads the field pointers every iteration, which
        # leaves the loop scalar).
        swept = ti.Vector.zero(ti.f32, SWEPT_CHUNK)
        for chunk in range((num_cut + SWEPT_CHUNK - 1) // SWEPT_CHUNK):
            first = chunk * SWEPT_CHUNK
            last = ti.min(first + SWEPT_CHUNK, num_cut)
            for j in range(first, last):
                f = self._listed[b, self.num_faces - 1 - j]
                face = self._face(f)
                idx = face.idx
                d0 = self._corner_depths[b, idx[0]]
                d1 = self._corner_depths[b, idx[1]]
                d2 = self._corner_depths[b, idx[2]]
                n = face.n
                area = face.area
                centroid = face.c
                p0 = self._vertex_row(0, idx[0])
                p1 = self._vertex_row(0, idx[1])
                p2 = self._vertex_row(0, idx[2])
                w_int, m_int, a_wet, c_wet, cut_a, cut_b = _waterline_split(
                    p0, p1, p2, d0, d1, d2, area
                )
                # Wave drift on the waterline segment, weather side only (eq. 3.11, Faltinsen):
                # the normal's horizontal part is n minus its component along the vertical.
                n_h = n - n.dot(up_b) * up_b
                n_h_len = n_h.norm()
                if n_h_len > 1e-6 and wave_amp > 0.0:
                    n_h = n_h / n_h_len
                    facing = n_h.dot(wave_b)
                    if facing < 0.0:
                        seg = (cut_b - cut_a).norm()
                        mag = 0.5 * rho_g * wave_amp * wave_amp * seg * facing * facing
                        f_drift = -mag * n_h
                        force += f_drift
                        torque += (0.5 * (cut_a + cut_b)).cross(f_drift)
                # The exact pieces replace what the vertex pass summed for this face.
                w_lin, m_lin = _pressure_piece(
                    p0,
                    p1,
                    p2,
                    ti.max(d0, 0.0),
                    ti.max(d1, 0.0),
                    ti.max(d2, 0.0),
                    area,
                    3.0 * centroid,
                )
                w_n += (w_int - w_lin) * n
                m_n += (m_int - m_lin).cross(n)
                # eq. 3.5 on the part above water
                a_dry = area - a_wet
                c_dry = (area * centroid - a_wet * c_wet) / ti.max(a_dry, 1e-12)
                s_air = k_air * a_dry * ti.max((vel_b + omega.cross(c_dry)).dot(n), 0.0)
                air += _air_moments(s_air, c_dry)
                f_wet, flux = self._water_load(
                    n,
                    a_wet,
                    c_wet,
                    w_int,
                    face.inv_area,
                    self._previous_flux(b, f, evaluation),
                    vel_b,
                    omega,
                    cf,
                    inv_dt,
                    up_b,
                    chord,
                )
                swept[j - first] = flux
                force += f_wet
                torque += c_wet.cross(f_wet)
            for j in range(first, last):
                self._record_flux(
                    b, self._listed[b, self.num_faces - 1 - j], swept[j - first], evaluation
                )
        return force, torque, w_n, m_n, air

    @ti.func
    def _wet_faces(
        self,
        b: ti.i32,
        num_full: ti.i32,
        wet_runs: ti.template(),
        evaluation: ti.i32,
        vel_b: vec3,
        omega: vec3,
        cf: ti.f32,
        inv_dt: ti.f32,
        up_b: vec3,
        chord: vec3,
        force: vec3,
        torque: vec3,
    ):
        """Pass 3: the velocity-dependent water loads (:meth:`_water_load`, ``vel_b``, ``omega``,
        ``cf``, ``inv_dt`` as there) of the fully wet faces; their hydrostatics are in the vertex
        pass's sums. The faces are the ``num_full`` listed from the front of ``_listed[b]`` and,
        per face group h, the run from ``wet_runs[h]`` ((slices,) i32) to the group's end. Each
        face's swept flux goes to the slamming history of evaluation ``evaluation``.

        Returns ``force`` (N) and ``torque`` (about the CG, N m), body axes, with these loads added.
        """
        # In chunks, for the reason given in _cut_faces.
        swept = ti.Vector.zero(ti.f32, SWEPT_CHUNK)
        # Group 0 is the listed ones, group h > 0 the run of slice group h - 1 that no corner can
        # be dry in.
        for h in range(self.num_slices + 1):
            run_start = 0
            count = num_full
            if h > 0:
                run_start = wet_runs[h - 1]
                count = self._group_start[h] - run_start
            for chunk in range((count + SWEPT_CHUNK - 1) // SWEPT_CHUNK):
                first = chunk * SWEPT_CHUNK
                last = ti.min(first + SWEPT_CHUNK, count)
                for j in range(first, last):
                    f = ti.select(h == 0, self._listed[b, j], run_start + j)
                    face = self._face(f)
                    idx = face.idx
                    depth_sum = (
                        self._corner_depths[b, idx[0]]
                        + self._corner_depths[b, idx[1]]
                        + self._corner_depths[b, idx[2]]
                    )
                    w_int = face.area * depth_sum / 3.0
                    f_wet, flux = self._water_load(
                        face.n,
                        face.area,
                        face.c,
                        w_int,
                        face.inv_area,
                        self._previous_flux(b, f, evaluation),
                        vel_b,
                        omega,
                        cf,
                        inv_dt,
                        up_b,
                        chord,
                    )
                    swept[j - first] = flux
                    force += f_wet
                    torque += face.c.cross(f_wet)
                for j in range(first, last):
                    self._record_flux(
                        b,
                        ti.select(h == 0, self._listed[b, j], run_start + j),
                        swept[j - first],
                        evaluation,
                    )
        return force, torque

    @ti.func
    def _vertex_row(self, row: ti.template(), i: ti.i32) -> vec3:
        """Vertex ``i``'s position (row 0), force weight (row 3) or moment weight (row 6)."""
        return vec3(
            self.vertex_rows[row, i], self.vertex_rows[row + 1, i], self.vertex_rows[row + 2, i]
        )

    @ti.func
    def _face(self, f: ti.i32):
        """Face ``f``'s constants (members idx, n, c, area, inv_area, air_n, air_cn); the loads
        of members a caller does not use are dropped by the compiler."""
        return ti.Struct(
            idx=self._face_idx[f],
            n=self._face_n[f],
            c=self._face_c[f],
            area=self._face_area[f],
            inv_area=self._face_inv_area[f],
            air_n=self._face_air_n[f],
            air_cn=self._face_air_cn[f],
        )

    @ti.func
    def _next_evaluation(self, b: ti.i32) -> ti.i32:
        """Count a hull-load evaluation of boat ``b``; returns its number since the boat's reset
        (1 for the first), which stamps the slamming history it writes."""
        evaluation = self._evaluations[b] + 1
        self._evaluations[b] = evaluation
        return evaluation

    @ti.func
    def _previous_flux(self, b: ti.i32, f: ti.i32, evaluation: ti.i32) -> ti.f32:
        """Face ``f``'s swept flux of the previous evaluation: 0 unless that one wrote it."""
        prev = 0.0
        if ti.static(self.c.slamming_scale > 0.0):
            entry = self._history[b, f]
            prev = ti.select(entry.at == evaluation - 1, entry.flux, 0.0)
        return prev

    @ti.func
    def _record_flux(self, b: ti.i32, f: ti.i32, flux: ti.f32, evaluation: ti.i32):
        """Store face ``f``'s swept flux of this evaluation for the next one's slamming trigger."""
        if ti.static(self.c.slamming_scale > 0.0):
            self._history[b, f] = ti.Struct(flux=flux, at=evaluation)

    @ti.func
    def _planing_chord(self, speed: ti.f32, wet_back: ti.f32, wet_front: ti.f32) -> vec3:
        """The planing law's per-boat constants: the body x of the wetted length's front and back
        (m) and 1 / the hydrostatic relief length k B C_V = k sqrt(B / g) U (1/m) at the boat's
        speed ``speed`` (m/s): at rest the relief length is 0 and the hydrostatics are whole."""
        chord = vec3(0.0)
        if ti.static(self.c.planing):
            length_per_speed = ti.static(
                self.c.planing_relief * math.sqrt(self.c.planing_beam_m / self.c.g)
            )
            chord = vec3(
                wet_front, wet_back, 1.0 / ti.max(length_per_speed * speed, MIN_RELIEF_LENGTH_M)
            )
        return chord

    @ti.func
    def _planing_shape(
        self, v_x: ti.f32, n: vec3, depth: ti.f32, x: ti.f32, up_b: vec3, chord: vec3
    ) -> ti.math.vec2:
        """(2 (1 - xi), l): the planing pressure's chordwise shape (1 on average over a chord) at a
        piece of mean depth ``depth`` (m) and body x ``x`` (m) on a face of normal ``n``, moving
        at ``v_x`` along body x (m/s; body axes). xi in [0, 1] is the piece's place along its
        local wetted chord, which runs along the face's body-x line: from where that line meets
        the calm waterline (``depth`` / its slope below the surface upstream) or the upstream end
        of the wetted length, to the downstream end (``chord`` of :meth:`_planing_chord`); the
        water runs aft past a piece moving forward. Geometry only: the chord does not move with
        the velocity's direction, so heave and pitch rates do not shift the pressure.

        l (m) is the added mass per wetted area that this lift distribution implies in 2D+t
        strip theory (the steady lift per area is rho U^2 sin(i) dl/ds, s along the chord), so
        dl/ds = K shape / 2 and l = K/2 run (2 - xi); 0 where the face has no chord line."""
        shape = 2.0
        per_area = 0.0
        line_len = ti.sqrt(ti.max(1.0 - n[0] * n[0], 0.0))  # |x - (x.n) n| for x = (1, 0, 0)
        if line_len > 1e-6:
            aft = v_x > 0.0
            # Per m along the face's x line, downstream: depth gained and body x covered.
            line_up = (up_b[0] - n[0] * up_b.dot(n)) / line_len  # up . (x - (x.n) n) / |.|
            descent = ti.select(aft, line_up, -line_up)
            lead = ti.select(aft, chord[0] - x, x - chord[1]) / line_len
            trail = ti.max(ti.select(aft, x - chord[1], chord[0] - x) / line_len, 0.0)
            run = lead
            if descent > 1e-6:
                run = ti.min(depth / descent, lead)
            run = ti.max(run, 1e-6)
            shape = 2.0 * trail / (run + trail)
            per_area = 0.5 * self.c.planing_lift_slope * run * (1.0 + trail / (run + trail))
        return ti.math.vec2(shape, per_area)

    @ti.func
    def _water_load(
        self,
        n: vec3,
        a_wet: ti.f32,
        c_wet: vec3,
        w_int: ti.f32,
        inv_area: ti.f32,
        prev: ti.f32,
        vel_b: vec3,
        omega: vec3,
        cf: ti.f32,
        inv_dt: ti.f32,
        up_b: vec3,
        chord: vec3,
    ):
        """Velocity-dependent water load (body axes, N) on a submerged piece: area ``a_wet``,
        centroid ``c_wet``, pressure integral ``w_int``, on a face of normal ``n`` and area
        1 / ``inv_area`` whose swept flux was ``prev`` (m^3/s); also returns the piece's swept
        flux now (``prev`` where it is too slow to sweep). ``up_b`` is the world vertical and
        ``chord`` the planing law's (wetted front x, wetted back x, 1 / relief length) of
        :meth:`_planing_chord` (body axes, m and 1/m; unused by eq. 3.10)."""
        rho_g = self.c.rho_water * self.c.g
        v_tri = vel_b + omega.cross(c_wet)
        v_n = v_tri.dot(n)
        v_t = v_tri - v_n * n
        speed2 = v_tri.dot(v_tri)
        v_t_len = ti.sqrt(ti.max(speed2 - v_n * v_n, 0.0))
        f_wet = -0.5 * self.c.rho_water * cf * a_wet * v_t_len * v_t  # eq. 3.8
        speed = ti.sqrt(speed2)
        swept = prev
        relief = 1.0  # the share of the hydrostatic pressure that acts (planing law)
        planes = False  # a bottom face under the planing law; every other face keeps eq. 3.10
        if ti.static(self.c.planing):
            planes = n[2] < BOTTOM_NORMAL_Z
            if planes:  # its hydrostatic pressure falls off toward the dry transom
                relief = _tanh(ti.max(c_wet[0] - self.aft_x, 0.0) * chord[2])
                f_wet += (1.0 - relief) * rho_g * w_int * n  # cancels that much of -rho g W n
        if speed > 1e-6:
            if v_n > 0.0:  # pressure side
                if planes:
                    planing_q = ti.static(0.5 * self.c.rho_water * self.c.planing_lift_slope)
                    shape = self._planing_shape(v_tri[0], n, w_int / a_wet, c_wet[0], up_b, chord)
                    # 2D+t momentum of the pitch rate: the normal velocity the water meets changes
                    # along the chord by dv_n/dx = -omega_y n_z, convected at v_x: a pressure
                    # -rho l v_x dv_n/dx (Zarnick 1978's d(m_a V)/dt, its U m_a dV/dx part).
                    momentum = self.c.rho_water * shape[1] * v_tri[0] * omega[1] * n[2]
                    f_wet -= (
                        (self.c.C_PD1 + planing_q * shape[0] * speed) * a_wet * v_n
                        + momentum * a_wet
                    ) * n
                else:
                    # eq. 3.10: (C1 |v| + C2 |v|^2) cos^f = (C1 + C2 |v|) |v| cos^f
                    f_wet -= (
                        (self.c.C_PD1 + self.c.C_PD2 * speed)
                        * a_wet
                        * _speed_cos_pow(v_n, speed, self.c.f_p)
                    ) * n
            else:  # suction side, capped where the face would ventilate
                suction = (self.c.C_SD1 + self.c.C_SD2 * speed) * _speed_cos_pow(
                    -v_n, speed, self.c.f_s
                )
                f_wet += ti.min(suction * a_wet, relief * rho_g * w_int) * n
            if ti.static(self.c.slamming_scale > 0.0):
                flux = a_wet * ti.max(v_n, 0.0)
                rise = (flux - prev) * inv_area * inv_dt
                swept = flux
                if prev >= 0.0 and v_n > 0.0 and rise > 0.0:  # eq. 3.12, Kerner's trigger
                    trigger = _pow(
                        ti.min(rise / self.c.slam_accel_ref_ms2, 1.0), self.c.slam_exponent
                    )
                    f_wet -= (
                        self.c.slamming_scale
                        * trigger
                        * 2.0
                        * a_wet
                        * (v_n / speed)
                        / self.total_area
                        * self.c.mass_kg
                        / self.c.slam_time_s
                    ) * v_tri
        return f_wet, swept


class SweptHistory:
    """Read access to the slamming history of a :class:`HullForces`: ``to_numpy()`` gives the
    (B, F) swept flux (m^3/s) that the next evaluation compares against (0 for faces dry in the
    last one, ``UNKNOWN_FLUX`` after a reset)."""

    def __init__(self, hull: "HullForces") -> None:
        self._hull = hull

    def to_numpy(self) -> np.ndarray:
        """(B, F) float32 copy of the history."""
        out = np.zeros((self._hull.num_boats, self._hull.num_faces), dtype=np.float32)
        self._hull._swept_now(out)
        return out


@ti.func
def _body_axes(rot: ti.math.mat3, vel: vec3, wave_dir: ti.math.vec2):
    """The world vertical (unit), the CG velocity ``vel`` (m/s) and the horizontal wave
    propagation direction ``wave_dir`` (unit) in the body axes of the body->world rotation
    ``rot``."""
    rot_t = rot.transpose()
    up_b = vec3(rot[2, 0], rot[2, 1], rot[2, 2])  # world z in body axes
    vel_b = rot_t @ vel
    wave_b = rot_t @ vec3(wave_dir[0], wave_dir[1], 0.0)
    return up_b, vel_b, wave_b


@ti.func
def _air_moments(s: ti.f32, c: vec3):
    """A dry piece's increments of (S0, S1, S2) = sum (s, s c, s c c^T), as the 10 accumulators
    (S0; S1 x, y, z; S2 xx, yy, zz; S2 xy, xz, yz)."""
    sc = s * c
    return ti.Vector(
        [
            s,
            sc[0],
            sc[1],
            sc[2],
            sc[0] * c[0],
            sc[1] * c[1],
            sc[2] * c[2],
            sc[0] * c[1],
            sc[0] * c[2],
            sc[1] * c[2],
        ]
    )


@ti.func
def _dry_face_air(face, vel_b: vec3, omega: vec3):
    """The air-load accumulators (:func:`_air_moments`) of a whole dry face: s = k A max((V + w x
    c).n, 0), with (V + w x c).n = V.n + w.(c x n) two dot products on precomputed vectors."""
    return _air_moments(ti.max(face.air_n.dot(vel_b) + face.air_cn.dot(omega), 0.0), face.c)


@ti.func
def _air_loads(air: ti.types.vector(10, ti.f32), vel_b: vec3, omega: vec3):
    """Force (N) and torque about the CG (N m) of the air moments ``air`` (the accumulators of
    :func:`_air_moments`, eq. 3.5) at the CG velocity ``vel_b`` (m/s) and angular velocity
    ``omega`` (rad/s), body axes: -(S0 V + w x S1) and -(S1 x V + tr(S2) w - S2 w)."""
    # Air: sum -s (V + w x c) = -(S0 V + w x S1); sum c x f = -(S1 x V + tr(S2) w - S2 w)
    # (c x (w x c) = w |c|^2 - c (c.w)).
    air_s1 = vec3(air[1], air[2], air[3])
    s2_w = vec3(
        air[4] * omega[0] + air[7] * omega[1] + air[8] * omega[2],
        air[7] * omega[0] + air[5] * omega[1] + air[9] * omega[2],
        air[8] * omega[0] + air[9] * omega[1] + air[6] * omega[2],
    )
    force = -(air[0] * vel_b + omega.cross(air_s1))
    torque = -(air_s1.cross(vel_b) + (air[4] + air[5] + air[6]) * omega - s2_w)
    return force, torque


@ti.func
def _speed_cos_pow(v_n: ti.f32, speed: ti.f32, exponent: ti.template()) -> ti.f32:
    """|v| cos^exponent with cos = v_n / |v| (v_n >= 0, |v| > 0): v_n itself for exponent 1
    (flat-plate faces, f_p = f_s = 1), which saves the division in the hot loop."""
    result = v_n
    if ti.static(float(exponent) != 1.0):
        result = speed * _pow(v_n / speed, exponent)
    return result


@ti.func
def _pow(x: ti.f32, exponent: ti.template()) -> ti.f32:
    """x ** exponent for x >= 0 and a compile-time exponent: repeated products when it is a small
    whole number (the usual f_p = f_s = 2), so the hot loop avoids the exp/log of a general power."""
    result = 1.0
    if ti.static(float(exponent) == int(exponent) and 0 <= exponent <= 4):
        for _ in ti.static(range(int(exponent))):
            result *= x
    else:
        result = ti.pow(x, exponent)
    return result


@ti.func
def _tanh(x: ti.f32) -> ti.f32:
    """tanh(x) as a rational function, within 4e-7 of it in float32 (its test holds it to NumPy).
    ``ti.tanh`` compiles to a call of libm's tanhf, which LLVM cannot vectorise: in the face
    passes it kept the whole loop scalar, at ~3x the cost per face of the planing law."""
    xc = ti.min(ti.max(x, -TANH_CLAMP), TANH_CLAMP)
    t = xc * xc
    p = 0.0
    for c in ti.static(TANH_NUMERATOR[::-1]):
        p = p * t + c
    q = 0.0
    for c in ti.static(TANH_DENOMINATOR[::-1]):
        q = q * t + c
    return ti.min(ti.max(xc * p / q, -1.0), 1.0)


@ti.func
def _waterline_split(
    p0: vec3, p1: vec3, p2: vec3, d0: ti.f32, d1: ti.f32, d2: ti.f32, area: ti.f32
):
    """Algorithm 1: the submerged part of a triangle that the waterline cuts.

    Corners ``p0, p1, p2`` (m), their depths ``d0, d1, d2`` (m, > 0 under water; one or two of
    them), the triangle's area ``area`` (m^2). One corner wet: the sub-triangle (a, I_ab, I_ac) is
    below; two: the quad (b, I_ba, I_ca, c), as two sub-triangles, with ``a`` the odd corner and
    the cut points I interpolated along the edges by the depths.

    Returns the pressure integral W = int d dA (m^3) and its first moment M = int d r dA (m^4) over
    the submerged part, its area (m^2) and centroid (m), and the two ends of the waterline segment
    (m).
    """
    wet = ti.cast(d0 > 0.0, ti.i32) + ti.cast(d1 > 0.0, ti.i32) + ti.cast(d2 > 0.0, ti.i32)
    w_int = 0.0  # set by either branch of the split below
    m_int = vec3(0.0)
    a_wet = 0.0
    c_wet = vec3(0.0)
    # Rotate the corners so that 'a' is the odd one (the lone wet or the lone dry one).
    pa, pb, pc = p0, p1, p2
    da, db, dc = d0, d1, d2
    odd_is_wet = wet == 1
    if (d1 > 0.0) == odd_is_wet:
        pa, pb, pc = p1, p2, p0
        da, db, dc = d1, d2, d0
    elif (d2 > 0.0) == odd_is_wet:
        pa, pb, pc = p2, p0, p1
        da, db, dc = d2, d0, d1
    cut_a = vec3(0.0)
    cut_b = vec3(0.0)
    if wet == 1:  # a wet, b and c dry: one sub-triangle (a, I_ab, I_ac) below
        tb = da / (da - db)
        tc = da / (da - dc)
        cut_a = pa + tb * (pb - pa)
        cut_b = pa + tc * (pc - pa)
        a_wet = tb * tc * area
        p_sum = pa + cut_a + cut_b
        w_int, m_int = _pressure_piece(pa, cut_a, cut_b, da, 0.0, 0.0, a_wet, p_sum)
        c_wet = p_sum / 3.0
    else:  # a dry, b and c wet: quad (b, I_ba, I_ca, c) split into two sub-triangles
        tb = db / (db - da)
        tc = dc / (dc - da)
        cut_a = pb + tb * (pa - pb)
        cut_b = pc + tc * (pa - pc)
        area1 = tb * (1.0 - tc) * area  # (b, I_ba, I_ca)
        area2 = tc * area  # (b, I_ca, c)
        sum1 = pb + cut_a + cut_b
        sum2 = pb + cut_b + pc
        w1, m1 = _pressure_piece(pb, cut_a, cut_b, db, 0.0, 0.0, area1, sum1)
        w2, m2 = _pressure_piece(pb, cut_b, pc, db, 0.0, dc, area2, sum2)
        w_int = w1 + w2
        m_int = m1 + m2
        a_wet = area1 + area2
        c_wet = (area1 * sum1 + area2 * sum2) / (3.0 * a_wet)
    return w_int, m_int, a_wet, c_wet, cut_a, cut_b


@ti.func
def _pressure_piece(
    p0: vec3, p1: vec3, p2: vec3, d0: ti.f32, d1: ti.f32, d2: ti.f32, area: ti.f32, p_sum: vec3
):
    """int d dA and int d r dA over a planar triangle with linearly varying depth d (exact);
    ``p_sum`` = p0 + p1 + p2 (3x the centroid), which the caller has at hand."""
    d_sum = d0 + d1 + d2
    w_int = area * d_sum / 3.0
    m_int = (area / 12.0) * (d0 * p0 + d1 * p1 + d2 * p2 + d_sum * p_sum)
    return w_int, m_int
