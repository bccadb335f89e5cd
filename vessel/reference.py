"""Vectorised NumPy (float64) reference of the vessel simulator's physics, written independently.

Same equations as :mod:`vessel.forces`, :mod:`vessel.drives` and :mod:`vessel.sim`, different code:
every (boat, triangle) pair is processed at once with array masks instead of a per-boat loop; the
waterline split reorders each triangle's corners like a clipper (keeping the winding) and takes
the sub-triangles' areas and normals from cross products of their corners; the pressure moments
use the edge-midpoint quadrature (exact for the quadratic ``d r``) instead of the vertex formula.
It is the yardstick of the tests and of ``ap bench vessel`` (speed ratio), not a simulator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vessel.config import LegFoilConfig
from vessel.forces import BOTTOM_NORMAL_Z, UNKNOWN_FLUX, HullCoefficients

HeightFn = Callable[[np.ndarray], np.ndarray]
"""Water elevation (P,) in m above world points (P, 2); None means still water at z = 0."""


def quat_matrix(quat: np.ndarray) -> np.ndarray:
    """(B, 3, 3) body->world rotations of (B, 4) unit quaternions (w, x, y, z)."""
    w, x, y, z = np.moveaxis(quat, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


@dataclass
class HullLoads:
    """Per-boat hull loads of :func:`hull_loads` (world frame, torques about the CG)."""

    force: np.ndarray  # (B, 3) N
    torque: np.ndarray  # (B, 3) N m
    volume: np.ndarray  # (B,) m^3, vertical pressure force / (rho g)
    swept: np.ndarray  # (B, F) m^3/s, slamming history after this evaluation


def _cut(p: np.ndarray, q: np.ndarray, dp: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Point where depth crosses zero on edge p-q (dp > 0 >= dq)."""
    t = dp / (dp - dq)
    return p + t[..., None] * (q - p)


def _piece_integrals(tri: np.ndarray, depth: np.ndarray):
    """Area, int d dA and int d r dA of triangles (..., 3, 3) with linear depth (..., 3)."""
    area = 0.5 * np.linalg.norm(
        np.cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :]), axis=-1
    )
    mids = 0.5 * (tri + np.roll(tri, -1, axis=-2))  # edge midpoints
    d_mid = 0.5 * (depth + np.roll(depth, -1, axis=-1))
    w_int = area * depth.mean(axis=-1)
    m_int = area[..., None] / 3.0 * np.einsum("...k,...kj->...j", d_mid, mids)
    return area, w_int, m_int


def hull_loads(
    vertices_cg: np.ndarray,
    faces: np.ndarray,
    c: HullCoefficients,
    pos: np.ndarray,
    quat: np.ndarray,
    vel: np.ndarray,
    omega_body: np.ndarray,
    dt: float,
    height: HeightFn | None = None,
    wave_amp: np.ndarray | None = None,
    wave_dir: np.ndarray | None = None,
    swept: np.ndarray | None = None,
) -> HullLoads:
    """Hull loads of B boats (see :mod:`vessel.forces` for the model).

    Args:
        vertices_cg: (V, 3) hull vertices relative to the CG, body frame (m).
        faces: (F, 3) outward-wound triangles.
        c: the constants.
        pos, quat, vel, omega_body: (B, 3), (B, 4), (B, 3) world, (B, 3) body.
        dt: time step of the slamming history (s).
        height: water elevation at world points (already including any per-boat offset).
        wave_amp: (B,) eq. 3.11 amplitude (m); wave_dir: (B, 2) unit propagation directions.
        swept: (B, F) previous swept flux (m^3/s), default "unknown" (first step after a reset).
    """
    nb, nf = pos.shape[0], faces.shape[0]
    rot = quat_matrix(quat)
    r = np.einsum("bij,vj->bvi", rot, vertices_cg)  # (B, V, 3) offsets from the CG, world axes
    world = r + pos[:, None, :]
    if height is None:
        eta = np.zeros(world.shape[:2])
    else:
        eta = height(world[..., :2].reshape(-1, 2)).reshape(world.shape[:2])
    depth = eta - world[..., 2]
    omega_w = np.einsum("bij,bj->bi", rot, omega_body)
    wave_amp = np.zeros(nb) if wave_amp is None else np.asarray(wave_amp, dtype=np.float64)
    wave_dir = np.zeros((nb, 2)) if wave_dir is None else np.asarray(wave_dir, dtype=np.float64)
    swept = np.full((nb, nf), UNKNOWN_FLUX) if swept is None else np.asarray(swept, np.float64)

    # Reynolds number from the speed and the body-x extent of the wetted vertices (eq. 3.9).
    wet_v = depth > 0.0
    bx = np.broadcast_to(vertices_cg[:, 0], depth.shape)
    length = np.where(
        wet_v.any(axis=1),
        np.where(wet_v, bx, -np.inf).max(axis=1) - np.where(wet_v, bx, np.inf).min(axis=1),
        0.0,
    )
    rn = np.maximum(np.linalg.norm(vel, axis=1) * length / c.nu_water, c.reynolds_min)
    cf = 0.075 / (np.log10(rn) - 2.0) ** 2

    tri = r[:, faces]  # (B, F, 3, 3)
    dep = depth[:, faces]  # (B, F, 3)
    cross = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    area = 0.5 * np.linalg.norm(cross, axis=-1)
    normal = cross / (2.0 * area[..., None])
    below = dep > 0.0
    count = below.sum(axis=-1)

    # Reorder corners (cyclically, keeping the winding) so the lone corner comes first.
    odd = np.where((count == 1)[..., None], below, ~below)
    first = np.argmax(odd, axis=-1)
    order = (first[..., None] + np.arange(3)) % 3
    t = np.take_along_axis(tri, order[..., None], axis=2)
    d = np.take_along_axis(dep, order, axis=2)
    o, a, b2 = t[..., 0, :], t[..., 1, :], t[..., 2, :]
    do, da, db = d[..., 0], d[..., 1], d[..., 2]
    one = count == 1  # o wet; pieces: (o, p_oa, p_ob)
    two = count == 2  # o dry; pieces: (a, b, p_bo), (a, p_bo, p_ao)
    with np.errstate(divide="ignore", invalid="ignore"):
        p_oa = np.where(one[..., None], _cut(o, a, do, da), _cut(a, o, da, do))
        p_ob = np.where(one[..., None], _cut(o, b2, do, db), _cut(b2, o, db, do))
    zero = np.zeros_like(do)
    piece1 = np.where(
        one[..., None, None], np.stack([o, p_oa, p_ob], -2), np.stack([a, b2, p_ob], -2)
    )
    depth1 = np.where(one[..., None], np.stack([do, zero, zero], -1), np.stack([da, db, zero], -1))
    piece2 = np.stack([a, p_ob, p_oa], -2)
    depth2 = np.stack([da, zero, zero], -1)
    full = count == 3
    piece1 = np.where(full[..., None, None], tri, piece1)
    depth1 = np.where(full[..., None], dep, depth1)
    use1 = count > 0
    use2 = two
    a1, w1, m1 = _piece_integrals(np.nan_to_num(piece1), np.nan_to_num(depth1))
    a2, w2, m2 = _piece_integrals(np.nan_to_num(piece2), np.nan_to_num(depth2))
    # Selected, not multiplied by the masks: the unused pieces of an edge whose two corners lie at
    # the same depth (a level pose) have infinite cut points, and inf * 0 is NaN.
    a1, w1, m1 = (
        np.where(use1, a1, 0.0),
        np.where(use1, w1, 0.0),
        np.where(use1[..., None], m1, 0.0),
    )
    a2, w2, m2 = (
        np.where(use2, a2, 0.0),
        np.where(use2, w2, 0.0),
        np.where(use2[..., None], m2, 0.0),
    )
    a_wet = a1 + a2
    w_int = w1 + w2
    m_int = m1 + m2
    wet = a_wet > 0.0
    c1 = np.nan_to_num(piece1).mean(axis=-2)
    c2 = np.nan_to_num(piece2).mean(axis=-2)
    with np.errstate(divide="ignore", invalid="ignore"):
        c_wet = np.where(
            wet[..., None], (a1[..., None] * c1 + a2[..., None] * c2) / a_wet[..., None], 0.0
        )

    rho_g = c.rho_water * c.g
    force = -rho_g * (w_int[..., None] * normal)  # eqs. 3.6-3.7, full vector
    torque = -rho_g * np.cross(m_int, normal)
    volume = -(w_int * normal[..., 2]).sum(axis=1)

    v_tri = vel[:, None, :] + np.cross(omega_w[:, None, :], c_wet)
    v_n = np.einsum("bfi,bfi->bf", v_tri, normal)
    v_t = v_tri - v_n[..., None] * normal
    f_wet = (
        -0.5
        * c.rho_water
        * cf[:, None, None]
        * a_wet[..., None]
        * np.linalg.norm(v_t, axis=-1, keepdims=True)
        * v_t
    )  # eq. 3.8
    speed = np.linalg.norm(v_tri, axis=-1)
    moving = wet & (speed > 1e-6)
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_i = np.where(moving, v_n / speed, 0.0)
    press = (c.C_PD1 * speed + c.C_PD2 * speed**2) * np.clip(cos_i, 0.0, None) ** c.f_p
    with np.errstate(divide="ignore", invalid="ignore"):
        ventilation = np.where(wet, rho_g * w_int / a_wet, 0.0)
    if c.planing:
        front = np.where(wet_v, bx, -np.inf).max(axis=1)
        back = np.where(wet_v, bx, np.inf).min(axis=1)
        planing_press, relief, planes = _planing_pressure(
            c, rot, vertices_cg[:, 0].min(), front, back, vel, omega_w, c_wet, normal, v_tri, w_int,
            a_wet, speed, cos_i, wet,
        )  # fmt: skip
        press = np.where(planes, planing_press, press)  # eq. 3.10 off the bottom
        ventilation = ventilation * relief
        # The relieved share of the hydrostatic pressure, taken off at the piece's centroid.
        f_relief = ((1.0 - relief) * rho_g * w_int)[..., None] * normal
        force = force + f_relief
        torque = torque + np.cross(c_wet, f_relief)
    suction = np.minimum(
        (c.C_SD1 * speed + c.C_SD2 * speed**2) * np.clip(-cos_i, 0.0, None) ** c.f_s, ventilation
    )
    drag = np.where(moving & (cos_i > 0.0), -press, np.where(moving, suction, 0.0))  # eq. 3.10
    f_wet += (drag * a_wet)[..., None] * normal

    new_swept = swept
    if c.slamming_scale > 0.0:  # eq. 3.12 with Kerner's trigger
        flux = np.where(moving, a_wet * np.clip(v_n, 0.0, None), 0.0)
        rise = (flux - swept) / (area * dt)
        trigger = np.clip(rise / c.slam_accel_ref_ms2, 0.0, 1.0) ** c.slam_exponent
        hit = moving & (swept >= 0.0) & (cos_i > 0.0) & (rise > 0.0)
        slam = np.where(
            hit,
            c.slamming_scale
            * trigger
            * 2.0
            * a_wet
            * cos_i
            / area.sum(axis=1, keepdims=True)
            * c.mass_kg
            / c.slam_time_s,
            0.0,
        )
        f_wet -= slam[..., None] * v_tri
        new_swept = np.where(wet & (speed > 1e-6), flux, np.where(wet, swept, 0.0))
    f_wet = np.where(wet[..., None], f_wet, 0.0)
    force = force + f_wet
    torque = torque + np.cross(c_wet, f_wet)

    # Air (eq. 3.5) on the dry part of every triangle.
    centroid = tri.mean(axis=2)
    a_dry = area - a_wet
    with np.errstate(divide="ignore", invalid="ignore"):
        c_dry = np.where(
            (a_dry > 1e-12)[..., None],
            (area[..., None] * centroid - a_wet[..., None] * c_wet) / a_dry[..., None],
            centroid,
        )
    v_dry = vel[:, None, :] + np.cross(omega_w[:, None, :], c_dry)
    v_dn = np.einsum("bfi,bfi->bf", v_dry, normal)
    facing = (count < 3) & (v_dn > 0.0)
    f_air = np.where(
        facing[..., None], -0.5 * c.rho_air * c.C_air * (a_dry * v_dn)[..., None] * v_dry, 0.0
    )
    force = force + f_air
    torque = torque + np.cross(c_dry, f_air)

    # Wave drift (eq. 3.11) on the weather-side waterline segments of cut triangles.
    cut = one | two
    seg = np.linalg.norm(np.nan_to_num(p_ob - p_oa), axis=-1)
    n_h = normal[..., :2]
    n_h_len = np.linalg.norm(n_h, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        n_h = np.where((n_h_len > 1e-6)[..., None], n_h / n_h_len[..., None], 0.0)
    face_k = np.einsum("bfi,bi->bf", n_h, wave_dir)
    weather = cut & (n_h_len > 1e-6) & (face_k < 0.0) & (wave_amp[:, None] > 0.0)
    mag = np.where(weather, 0.5 * rho_g * wave_amp[:, None] ** 2 * seg * face_k**2, 0.0)
    f_drift = np.concatenate([-mag[..., None] * n_h, np.zeros_like(mag)[..., None]], axis=-1)
    mid = np.nan_to_num(0.5 * (p_oa + p_ob))
    force = force + f_drift
    torque = torque + np.cross(mid, f_drift)

    return HullLoads(force.sum(axis=1), torque.sum(axis=1), volume, new_swept)


def _planing_pressure(
    c, rot, aft_x, front, back, vel, omega_w, c_wet, normal, v_tri, w_int, a_wet, speed, cos_i, wet
):
    """The planing law of :mod:`vessel.forces` in world axes: (B, F) pressure on the pressure
    side (Pa, acting against the normal), (B, F) share of the hydrostatic pressure that acts and
    (B, F) the wet bottom pieces the law applies to (eq. 3.10 elsewhere)."""
    x_axis, z_axis = rot[..., 0], rot[..., 2]  # body x and z in world axes, (B, 3)
    x = np.einsum("bfi,bi->bf", c_wet, x_axis)  # the pieces' body x (m)
    bottom = np.einsum("bfi,bi->bf", normal, z_axis) < BOTTOM_NORMAL_Z
    u = np.linalg.norm(vel, axis=-1)[:, None]
    relief_length = c.planing_relief * np.sqrt(c.planing_beam_m / c.g) * u  # k B C_V
    with np.errstate(divide="ignore", invalid="ignore"):
        relief = np.tanh(np.maximum(x - aft_x, 0.0) / np.maximum(relief_length, 1e-6))
    planes = bottom & wet
    relief = np.where(planes, relief, 1.0)
    # Where along its wetted chord a piece lies. The chord runs along the face's line in the body
    # x direction (t = x - (x.n) n), downstream past a piece moving forward; it starts where that
    # line meets the calm waterline (depth / the line's slope below the surface) or at the
    # upstream end of the wetted length, and ends at the downstream end.
    line = x_axis[:, None, :] - np.einsum("bfi,bi->bf", normal, x_axis)[..., None] * normal
    line_len = np.linalg.norm(line, axis=-1)
    aft_flow = np.einsum("bfi,bi->bf", v_tri, x_axis) > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = line[..., 2] / line_len  # depth gained per m along the line, going aft
        x_per_m = np.einsum("bfi,bi->bf", line, x_axis) / line_len  # body x per m along it
        depth = w_int / a_wet
        descent = np.where(aft_flow, slope, -slope)
        lead = np.where(aft_flow, front[:, None] - x, x - back[:, None]) / x_per_m
        trail = np.maximum(np.where(aft_flow, x - back[:, None], front[:, None] - x) / x_per_m, 0)
        run = np.where(descent > 1e-6, np.minimum(depth / descent, lead), lead)
        run = np.maximum(run, 1e-6)
        shape = np.where(line_len > 1e-6, 2.0 * trail / (run + trail), 2.0)
        # The added mass per area that this lift distribution implies (m): dl/ds = K shape / 2
        # along the chord, so l = K/2 run (2 - xi) = K/2 run (1 + trail / chord).
        per_area = 0.5 * c.planing_lift_slope * run * (1.0 + trail / (run + trail))
    dynamic = 0.5 * c.rho_water * c.planing_lift_slope * shape * speed**2
    press = (c.C_PD1 * speed + dynamic) * np.clip(cos_i, 0.0, None)
    # 2D+t momentum: the convected change of the normal velocity along the chord from the pitch
    # rate, -rho l u_x dv_n/dx with dv_n/dx = -(omega . y)(n . z).
    y_axis = rot[..., 1]
    pitch = np.einsum("bi,bi->b", omega_w, y_axis)[:, None]
    dvn_dx = -pitch * np.einsum("bfi,bi->bf", normal, z_axis)
    u_x = np.einsum("bfi,bi->bf", v_tri, x_axis)
    momentum = np.where(cos_i > 0.0, -c.rho_water * per_area * u_x * dvn_dx, 0.0)
    return np.nan_to_num(press + momentum), relief, planes


def drive_loads(
    drives,
    cg_m,
    rho_water: float,
    leg_area: float,
    leg_slope: float,
    leg_max: float,
    rpm: np.ndarray,
    angle: np.ndarray,
    vel_body: np.ndarray,
    omega_body: np.ndarray,
    foil: LegFoilConfig | None = None,
):
    """Body-frame force (B, 3) and moment about the CG (B, 3) of all drives (see :mod:`vessel.drives`).

    ``rpm``/``angle``: (B, n_drives) actual drive states; thrust from ``DriveConfig.thrust_n``.
    The legs are fins of ``leg_area``, ``leg_slope`` and ``leg_max``, or the boat's ``foil``.
    """
    force = np.zeros((rpm.shape[0], 3))
    moment = np.zeros((rpm.shape[0], 3))
    for k, drive in enumerate(drives):
        arm = np.asarray(drive.position_m, dtype=np.float64) - np.asarray(cg_m, dtype=np.float64)
        thrust = drive.thrust_n(rpm[:, k])
        chord = np.stack([np.cos(angle[:, k]), np.sin(angle[:, k]), np.zeros(len(rpm))], -1)
        side = np.stack([-np.sin(angle[:, k]), np.cos(angle[:, k]), np.zeros(len(rpm))], -1)
        v = vel_body + np.cross(omega_body, arm)
        v_c = np.einsum("bi,bi->b", v, chord)
        v_s = np.einsum("bi,bi->b", v, side)
        alpha = np.arctan2(v_s, np.abs(v_c))
        if foil is None:
            c_l = np.clip(leg_slope * alpha, -leg_max, leg_max)
            f = (
                thrust[:, None] * chord
                - (0.5 * rho_water * leg_area * (v_c**2 + v_s**2) * c_l)[:, None] * side
            )
        else:
            f = thrust[:, None] * chord + _foil_force(foil, rho_water, alpha, v, chord, side)
        force += f
        moment += np.cross(arm, f)
    return force, moment


def _foil_force(foil, rho_water, alpha, v, chord, side):
    """(B, 3) force of the legs as foils: lift normal to the horizontal inflow, drag along it."""
    blend = np.clip((np.abs(alpha) - foil.stall_angle_rad) / foil.stall_blend_rad, 0.0, 1.0)
    w = blend * blend * (3.0 - 2.0 * blend)
    c_l_attached = foil.lift_slope * alpha
    c_d_attached = foil.profile_drag + c_l_attached**2 / (
        np.pi * foil.oswald_efficiency * foil.aspect_ratio
    )
    c_n = foil.normal_force * np.sin(alpha)
    c_l = (1.0 - w) * c_l_attached + w * c_n * np.cos(alpha)
    c_d = (1.0 - w) * c_d_attached + w * (foil.profile_drag + c_n * np.sin(alpha))
    # The inflow in the horizontal plane of the leg's axes, and its normal turned toward the
    # side that the lift pushes to (away from the side the leg moves to).
    v_c = np.einsum("bi,bi->b", v, chord)
    flow = -(v_c[:, None] * chord + np.einsum("bi,bi->b", v, side)[:, None] * side)
    speed = np.linalg.norm(flow, axis=-1)
    turned = np.cross(np.array([0.0, 0.0, 1.0]), flow)
    lift_dir = np.where((v_c >= 0.0)[:, None], turned, -turned)
    q = 0.5 * rho_water * foil.area_m2 * speed
    return q[:, None] * (c_l[:, None] * lift_dir + c_d[:, None] * flow)


def slew_drives(drives, rpm, angle, cmd, cap, dt):
    """Next (rpm, angle) (B, n_drives) after capability clipping and slew limits."""
    new_rpm = np.empty_like(rpm)
    new_angle = np.empty_like(angle)
    for k, drive in enumerate(drives):
        lim_r = np.clip(cap[:, k, 0], 0.0, 1.0) * drive.max_rpm
        lim_a = np.clip(cap[:, k, 1], 0.0, 1.0) * drive.max_angle_rad
        target_r = np.clip(cmd[:, k, 0], -lim_r, lim_r)
        target_a = np.clip(cmd[:, k, 1], -lim_a, lim_a)
        new_rpm[:, k] = rpm[:, k] + np.clip(
            target_r - rpm[:, k], -drive.rpm_slew_rpm_s * dt, drive.rpm_slew_rpm_s * dt
        )
        new_angle[:, k] = angle[:, k] + np.clip(
            target_a - angle[:, k], -drive.angle_slew_rad_s * dt, drive.angle_slew_rad_s * dt
        )
    return new_rpm, new_angle


@dataclass
class ReferenceBoats:
    """Everything the NumPy reference step needs about one boat type (from a VesselSim)."""

    boat: object  # vessel.config.BoatConfig
    sim: object  # vessel.sim_config.SimConfig
    vertices_cg: np.ndarray
    faces: np.ndarray
    coeffs: HullCoefficients
    added_heave: float  # kg
    added_roll: float  # kg m^2
    added_pitch: float  # kg m^2


def reference_step(
    ref: ReferenceBoats,
    state: dict,
    cmd: np.ndarray,
    cap: np.ndarray,
    wind: tuple[np.ndarray, np.ndarray] | None = None,
    height: HeightFn | None = None,
    wave_amp=None,
    wave_dir=None,
) -> dict:
    """One physics step of ``sim.dt_s`` for B boats; ``state`` holds pos, quat, vel, omega (body),
    rpm, angle (B, n_drives), swept (B, F). ``wind``: per-boat (speed m/s, direction rad) held
    constant over the step (the gust process itself is the Taichi WindModel's). Returns a new dict."""
    from vessel.wind import wind_loads

    boat, dt = ref.boat, ref.sim.dt_s
    pos, quat, vel, omega = (
        np.asarray(state[k], dtype=np.float64) for k in ("pos", "quat", "vel", "omega")
    )
    rpm, angle = slew_drives(boat.drives, state["rpm"], state["angle"], cmd, cap, dt)
    rot = quat_matrix(quat)
    v_body = np.einsum("bji,bj->bi", rot, vel)
    f_body, t_body = drive_loads(
        boat.drives,
        boat.cg_m,
        boat.hydro.rho_water,
        ref.sim.drive_leg_area_m2,
        ref.sim.drive_leg_lift_slope,
        ref.sim.drive_leg_lift_max,
        rpm,
        angle,
        v_body,
        omega,
        boat.legs,
    )
    if wind is not None:
        heading = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
        fx, fy, mz = wind_loads(boat, wind[0], wind[1], heading, v_body[:, 0], v_body[:, 1])
        f_w = np.stack([fx, fy, np.zeros_like(fx)], -1)
        f_body = f_body + f_w
        t_body = t_body + np.cross(-np.asarray(boat.cg_m, dtype=np.float64), f_w)
        t_body[:, 2] += mz
    loads = hull_loads(
        ref.vertices_cg,
        ref.faces,
        ref.coeffs,
        pos,
        quat,
        vel,
        omega,
        dt,
        height,
        wave_amp,
        wave_dir,
        state["swept"],
    )
    m = boat.mass_kg
    total = loads.force + np.einsum("bij,bj->bi", rot, f_body)
    total[:, 2] -= m * boat.g
    wet = np.clip(loads.volume / (m / boat.hydro.rho_water), 0.0, 1.0)
    acc = total / np.stack(
        [np.full_like(wet, m), np.full_like(wet, m), m + wet * ref.added_heave], -1
    )
    ixx, iyy, izz = boat.inertia_kgm2
    inertia = np.stack(
        [ixx + wet * ref.added_roll, iyy + wet * ref.added_pitch, np.full_like(wet, izz)], -1
    )
    tau = np.einsum("bji,bj->bi", rot, loads.torque) + t_body
    vel = vel + dt * acc
    rigid = np.asarray(boat.inertia_kgm2, dtype=np.float64)
    omega = omega + dt * (tau - np.cross(omega, rigid * omega)) / inertia  # eqs. 2.2, 2.4
    pos = pos + dt * vel
    w, x, y, z = quat.T
    p, q, r = omega.T
    dq = 0.5 * np.stack(
        [
            -x * p - y * q - z * r,
            w * p + y * r - z * q,
            w * q + z * p - x * r,
            w * r + x * q - y * p,
        ],
        -1,
    )
    quat = quat + dt * dq
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return {
        "pos": pos,
        "quat": quat,
        "vel": vel,
        "omega": omega,
        "rpm": rpm,
        "angle": angle,
        "swept": loads.swept,
        "loads": loads,
    }


def reference_from_sim(sim) -> ReferenceBoats:
    """The reference description of the boats of a :class:`vessel.sim.VesselSim`."""
    cg = np.asarray(sim.boat.cg_m, dtype=np.float64)
    return ReferenceBoats(
        sim.boat,
        sim.config,
        sim.mesh.vertices - cg,
        sim.mesh.faces,
        sim.hull.c,
        sim.added_mass.heave_kg,
        sim.added_mass.roll_kgm2,
        sim.added_mass.pitch_kgm2,
    )


def state_from_sim(sim) -> dict:
    """The sim's current state as the reference's float64 dict (host copies)."""
    s = sim.state
    drv = s.drives.detach().cpu().numpy().astype(np.float64)
    return {
        "pos": s.position.cpu().numpy().astype(np.float64),
        "quat": s.quaternion.cpu().numpy().astype(np.float64),
        "vel": s.velocity.cpu().numpy().astype(np.float64),
        "omega": s.omega.cpu().numpy().astype(np.float64),
        "rpm": drv[..., 0],
        "angle": drv[..., 1],
        "swept": sim.hull.swept.to_numpy().astype(np.float64),
    }


__all__ = [
    "HullLoads",
    "ReferenceBoats",
    "drive_loads",
    "hull_loads",
    "quat_matrix",
    "reference_from_sim",
    "reference_step",
    "slew_drives",
    "state_from_sim",
]
