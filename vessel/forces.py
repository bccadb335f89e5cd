"""Per-triangle hull loads with waterline splitting (thesis sec. 3.4.1 Algorithm 1 and sec. 3.4.2).

For one boat (one parallel iteration of the step kernel) :meth:`HullForces.boat_loads` runs serially
over that boat's hull: it places every vertex in the world, samples the water height above it from the
ocean's device-side ``height_at``, classifies each triangle and, where the waterline cuts it, splits it
into the standard sub-triangles (one vertex below: one sub-triangle below; two below: two; cut points
interpolated along the edges by the vertex depths). Force and torque about the CG are summed in
registers, so no atomics are needed (FIELD_NOTES: ~4x faster than a flat loop with atomic adds).
Only the vertex pass works in world coordinates (the depths need the world position); the face loop
runs in the body frame on precomputed normals, areas and centroids and the summed loads are rotated
back once (about 20 % less CPU time per step than rotating every normal and corner).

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
  Still air: the wind's share comes from the Isherwood loads of :mod:`vessel.wind`.

Velocity-dependent terms of a cut triangle are evaluated once at the centroid of its submerged part
with its submerged area (velocity is linear over the plane, so this is exact for the linear terms).
Water particle (orbital) velocities are not modelled: the ocean provides elevations only.
"""

import math
from dataclasses import dataclass

import numpy as np

from taichi_ocean.runtime import ensure_init, ti

vec3 = ti.math.vec3
vec4 = ti.math.vec4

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

    @classmethod
    def from_configs(cls, boat, sim) -> "HullCoefficients":
        """Collect the constants from a :class:`vessel.config.BoatConfig` and a SimConfig."""
        h, a = boat.hydro, boat.air
        return cls(rho_water=h.rho_water, g=boat.g, nu_water=h.nu_water, C_PD1=h.C_PD1,
                   C_PD2=h.C_PD2, C_SD1=h.C_SD1, C_SD2=h.C_SD2, f_p=h.f_p, f_s=h.f_s,
                   slamming_scale=h.slamming_scale, rho_air=a.rho_air, C_air=a.C_air,
                   mass_kg=boat.mass_kg, reynolds_min=sim.reynolds_min,
                   slam_accel_ref_ms2=sim.slam_accel_ref_ms2, slam_exponent=sim.slam_exponent,
                   slam_time_s=sim.slam_time_s)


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
        raise ValueError(f"hull mesh has {bad.size} degenerate triangle(s) (zero area), first: "
                         f"face {int(bad[0])}")
    return cross / norm[:, None], 0.5 * norm


def ittc_cf(reynolds: float) -> float:
    """ITTC-1957 friction line (eq. 3.9): C_f = 0.075 / (log10 Rn - 2)^2 (NumPy/Python reference)."""
    return 0.075 / (math.log10(reynolds) - 2.0) ** 2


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


@ti.data_oriented
class HullForces:
    """Hull mesh on the device plus per-boat scratch; a @ti.func computes one boat's hull loads.

    Args:
        num_boats: boats simulated in parallel.
        vertices_cg: (V, 3) hull vertices in the body frame relative to the CG (m).
        faces: (F, 3) vertex indices, counter-clockwise seen from outside.
        coeffs: the scalar constants.
        water: an ocean with ``@ti.func height_at(sea, x, y) -> f32`` (world elevation, m).
    """

    def __init__(self, num_boats: int, vertices_cg: np.ndarray, faces: np.ndarray,
                 coeffs: HullCoefficients, water) -> None:
        ensure_init()
        vertices_cg = np.asarray(vertices_cg, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        normals, areas = triangle_geometry(vertices_cg, faces)
        self.num_boats = int(num_boats)
        self.num_vertices = int(vertices_cg.shape[0])
        self.num_faces = int(faces.shape[0])
        self.total_area = float(areas.sum())
        self.c = coeffs
        self.water = water
        self.vertices = ti.Vector.field(3, ti.f32, shape=self.num_vertices)
        self.faces = ti.Vector.field(3, ti.i32, shape=self.num_faces)
        self.normals = ti.Vector.field(3, ti.f32, shape=self.num_faces)
        self.areas = ti.field(ti.f32, shape=self.num_faces)
        self.centroids = ti.Vector.field(3, ti.f32, shape=self.num_faces)
        self.vertices.from_numpy(vertices_cg.astype(np.float32))
        self.faces.from_numpy(faces.astype(np.int32))
        self.normals.from_numpy(normals.astype(np.float32))
        self.areas.from_numpy(areas.astype(np.float32))
        self.centroids.from_numpy(vertices_cg[faces].mean(axis=1).astype(np.float32))
        # Per boat: depth of each vertex below the surface (m); (boat, vertex) order keeps a boat's
        # depths contiguous for its serial face loop. Corners come from the shared body-frame mesh.
        self.depth = ti.field(ti.f32, shape=(self.num_boats, self.num_vertices))
        # Per boat and triangle: swept-volume flux of the previous step (m^3/s; slamming trigger).
        self.swept = ti.field(ti.f32, shape=(self.num_boats, self.num_faces))

    @property
    def bytes_per_boat(self) -> int:
        """Device memory of the per-boat scratch (B)."""
        return 4 * self.num_vertices + 4 * self.num_faces

    @ti.kernel
    def clear_history(self, mask: ti.types.ndarray(dtype=ti.i32, ndim=1)):
        """Forget the slamming history of the boats with ``mask[b] != 0`` (after a reset).

        The history becomes "unknown" (-1): the first step after a reset only records the swept
        flux, so a boat reset at speed does not see its bow hit the water as an impact.
        """
        for b, f in self.swept:
            if mask[b] != 0:
                self.swept[b, f] = UNKNOWN_FLUX

    @ti.func
    def boat_loads(self, b: ti.i32, pos: vec3, rot: ti.math.mat3, vel: vec3, omega: vec3,
                   sea: ti.i32, offset: ti.math.vec2, wave_amp: ti.f32, wave_dir: ti.math.vec2,
                   dt: ti.f32):
        """Hull force (world, N), torque about the CG (world axes, N m) and displaced volume (m^3).

        ``pos`` is the CG in the world, ``rot`` the body->world rotation, ``vel`` the CG velocity
        (world), ``omega`` the angular velocity in BODY axes. The ocean is sampled at the vertex's
        world (x, y) plus the boat's ``offset`` in sea state ``sea``; ``wave_amp`` (m) and the unit
        propagation direction ``wave_dir`` feed the wave drift.

        Only the vertex pass works in the world (it needs the water height above each vertex); the
        face loop runs in the body frame on the precomputed normals, areas and centroids, with the
        velocity, the vertical and the wave direction rotated into it once per boat, and the summed
        loads rotated back once (dot and cross products are invariant under the rotation).
        """
        # Vertex pass: depths (eta - z); body-x extent of the wetted vertices.
        x_lo = 1e30
        x_hi = -1e30
        for i in range(self.num_vertices):
            v = self.vertices[i]
            wx = pos + rot @ v
            depth = self.water.height_at(sea, wx[0] + offset[0], wx[1] + offset[1]) - wx[2]
            self.depth[b, i] = depth
            if depth > 0.0:
                x_lo = ti.min(x_lo, v[0])
                x_hi = ti.max(x_hi, v[0])
        speed_cg = vel.norm()
        reynolds = ti.max(speed_cg * ti.max(x_hi - x_lo, 0.0) / self.c.nu_water, self.c.reynolds_min)
        log_rn = ti.log(reynolds) / ti.log(10.0)
        cf = 0.075 / ((log_rn - 2.0) * (log_rn - 2.0))  # eq. 3.9

        rot_t = rot.transpose()
        vel_b = rot_t @ vel
        up_b = vec3(rot[2, 0], rot[2, 1], rot[2, 2])  # world z in body axes
        wave_b = rot_t @ vec3(wave_dir[0], wave_dir[1], 0.0)
        rho_g = self.c.rho_water * self.c.g
        force = vec3(0.0)
        torque = vec3(0.0)
        w_n = vec3(0.0)  # sum of W n: hydrostatic force / (-rho g)
        m_n = vec3(0.0)  # sum of M x n: hydrostatic torque / (-rho g)
        for f in range(self.num_faces):
            idx = self.faces[f]
            d0 = self.depth[b, idx[0]]
            d1 = self.depth[b, idx[1]]
            d2 = self.depth[b, idx[2]]
            wet = ti.cast(d0 > 0.0, ti.i32) + ti.cast(d1 > 0.0, ti.i32) + ti.cast(d2 > 0.0, ti.i32)
            n = self.normals[f]
            area = self.areas[f]
            if wet == 0:  # fast path (most faces): dry, air resistance only
                f_air, t_air = self._air_load(area, self.centroids[f], n, vel_b, omega)
                force += f_air
                torque += t_air
                if ti.static(self.c.slamming_scale > 0.0):
                    self.swept[b, f] = 0.0
            else:
                p0 = self.vertices[idx[0]]
                p1 = self.vertices[idx[1]]
                p2 = self.vertices[idx[2]]
                centroid = self.centroids[f]
                # Submerged pieces: pressure integral W = int d dA, its first moment M = int d r dA,
                # wetted area and area-weighted centroid; cut triangles also give a waterline segment.
                w_int = 0.0
                m_int = vec3(0.0)
                a_wet = area
                c_wet = centroid
                if wet == 3:  # fast path: fully wet
                    w_int, m_int = _pressure_piece(p0, p1, p2, d0, d1, d2, area)
                else:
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
                        w_int, m_int = _pressure_piece(pa, cut_a, cut_b, da, 0.0, 0.0, a_wet)
                        c_wet = (pa + cut_a + cut_b) / 3.0
                    else:  # a dry, b and c wet: quad (b, I_ba, I_ca, c) split into two sub-triangles
                        tb = db / (db - da)
                        tc = dc / (dc - da)
                        cut_a = pb + tb * (pa - pb)
                        cut_b = pc + tc * (pa - pc)
                        area1 = tb * (1.0 - tc) * area  # (b, I_ba, I_ca)
                        area2 = tc * area  # (b, I_ca, c)
                        w1, m1 = _pressure_piece(pb, cut_a, cut_b, db, 0.0, 0.0, area1)
                        w2, m2 = _pressure_piece(pb, cut_b, pc, db, 0.0, dc, area2)
                        w_int = w1 + w2
                        m_int = m1 + m2
                        a_wet = area1 + area2
                        c_wet = (area1 * (pb + cut_a + cut_b) + area2 * (pb + cut_b + pc)) / (3.0 * a_wet)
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
                    # eq. 3.5 on the part above water
                    a_dry = area - a_wet
                    c_dry = (area * centroid - a_wet * c_wet) / ti.max(a_dry, 1e-12)
                    f_air, t_air = self._air_load(a_dry, c_dry, n, vel_b, omega)
                    force += f_air
                    torque += t_air

                # Hydrostatic pressure (eqs. 3.6-3.7), full vector, exact centre of pressure.
                w_n += w_int * n
                m_n += m_int.cross(n)
                v_tri = vel_b + omega.cross(c_wet)
                v_n = v_tri.dot(n)
                v_t = v_tri - v_n * n
                speed2 = v_tri.dot(v_tri)
                v_t_len = ti.sqrt(ti.max(speed2 - v_n * v_n, 0.0))
                f_wet = -0.5 * self.c.rho_water * cf * a_wet * v_t_len * v_t  # eq. 3.8
                speed = ti.sqrt(speed2)
                if speed > 1e-6:
                    cos_i = v_n / speed
                    if cos_i > 0.0:  # eq. 3.10, pressure side
                        f_wet -= ((self.c.C_PD1 * speed + self.c.C_PD2 * speed2) * a_wet
                                  * _pow(cos_i, self.c.f_p)) * n
                    else:  # eq. 3.10, suction side, capped where the face would ventilate
                        suction = ((self.c.C_SD1 * speed + self.c.C_SD2 * speed2)
                                   * _pow(-cos_i, self.c.f_s))
                        f_wet += ti.min(suction * a_wet, rho_g * w_int) * n
                    if ti.static(self.c.slamming_scale > 0.0):
                        flux = a_wet * ti.max(v_n, 0.0)
                        prev = self.swept[b, f]
                        rise = (flux - prev) / (area * dt)
                        self.swept[b, f] = flux
                        if prev >= 0.0 and cos_i > 0.0 and rise > 0.0:  # eq. 3.12, Kerner's trigger
                            trigger = _pow(ti.min(rise / self.c.slam_accel_ref_ms2, 1.0),
                                           self.c.slam_exponent)
                            f_wet -= (self.c.slamming_scale * trigger * 2.0 * a_wet * cos_i
                                      / self.total_area * self.c.mass_kg / self.c.slam_time_s) * v_tri
                force += f_wet
                torque += c_wet.cross(f_wet)
        force -= rho_g * w_n
        torque -= rho_g * m_n
        volume = -up_b.dot(w_n)  # vertical pressure force / (rho g)
        return rot @ force, rot @ torque, volume

    @ti.func
    def _air_load(self, a_dry: ti.f32, c_dry: vec3, n: vec3, vel_b: vec3, omega: vec3):
        """Air resistance (eq. 3.5) of a dry (part of a) face and its moment, body frame."""
        v_dry = vel_b + omega.cross(c_dry)
        v_dn = v_dry.dot(n)
        f_air = vec3(0.0)
        if v_dn > 0.0:  # projected area a_dry cos = a_dry v.n / |v|
            f_air = (-0.5 * self.c.rho_air * self.c.C_air * a_dry * v_dn) * v_dry
        return f_air, c_dry.cross(f_air)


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
def _pressure_piece(p0: vec3, p1: vec3, p2: vec3, d0: ti.f32, d1: ti.f32, d2: ti.f32,
                    area: ti.f32):
    """int d dA and int d r dA over a planar triangle with linearly varying depth d (exact)."""
    d_sum = d0 + d1 + d2
    w_int = area * d_sum / 3.0
    m_int = (area / 12.0) * (d0 * p0 + d1 * p1 + d2 * p2 + d_sum * (p0 + p1 + p2))
    return w_int, m_int
