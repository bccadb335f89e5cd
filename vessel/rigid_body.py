"""6-DOF rigid-body kinematics and integration for the vessel simulator (Taichi side + torch helpers).

Conventions: world ENU z-up; body x forward, y port, z up. Attitude is a unit quaternion
``q = (w, x, y, z)`` rotating body vectors into the world (``r_world = R(q) r_body``). Linear velocity
is kept in the world frame, angular velocity in the body frame (``omega_body = (p, q, r)``, thesis
sec. 2.3, SNAME naming).

The integrator is semi-implicit (symplectic) Euler: velocities are advanced with the forces of the
current pose, then the pose with the new velocities. For the undamped hydrostatic oscillator
``x'' = -w0^2 x`` it is stable for ``w0 dt < 2`` and does not pump energy in, which is what the stiff
buoyancy (heave/pitch/roll natural periods of ~1-3 s) needs; docs/physics.md gives the time step.
"""

import torch

from taichi_ocean.runtime import ti

vec3 = ti.math.vec3
vec4 = ti.math.vec4
mat3 = ti.math.mat3


@ti.func
def quat_to_matrix(q: vec4) -> mat3:
    """Rotation matrix of the unit quaternion ``q = (w, x, y, z)`` (body -> world)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return mat3(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


@ti.func
def quat_integrate(q: vec4, omega_body: vec3, dt: ti.f32) -> vec4:
    """Advance attitude by ``dq/dt = 1/2 q (0, omega_body)`` over ``dt`` and renormalise."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    p, qq, r = omega_body[0], omega_body[1], omega_body[2]
    dq = 0.5 * vec4(
        -x * p - y * qq - z * r,
        w * p + y * r - z * qq,
        w * qq + z * p - x * r,
        w * r + x * qq - y * p,
    )
    q_new = q + dt * dq
    return q_new / q_new.norm()


@ti.func
def angular_acceleration(omega: vec3, torque_body: vec3, rigid: vec3, total: vec3) -> vec3:
    """Euler's equations about principal axes with added inertia: ``(I + A) w' = tau - w x (I w)``
    (body frame, eqs. 2.2 and 2.4).

    ``rigid`` is the rigid body's I, ``total`` I + A with the added inertia A of
    :mod:`vessel.added_mass`. A enters the inertia only: its Coriolis part C_A (eq. 2.5) is left out
    with the surge, sway and yaw added masses, because the pressure laws on the faces
    (:mod:`vessel.forces`, the planing law's 2D+t momentum term) already give the velocity-dependent
    loads that C_A stands for. Half of C_A, ``w x (A w)`` with A_roll and A_pitch but no A_yaw, puts
    (I_z - I_y - A_pitch) w_y w_z of roll on a boat heeled in a turn that no consistent model has
    (docs/physics.md, "Added mass").
    """
    return (torque_body - omega.cross(rigid * omega)) / total


# --- torch helpers on the state tensors (no copies; all on the simulation device) ---------------


def heading_from_quaternion(quat: torch.Tensor) -> torch.Tensor:
    """Yaw angle (rad, counter-clockwise from world +x, in (-pi, pi]) of (B, 4) quaternions (w,x,y,z)."""
    w, x, y, z = quat.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_euler(
    roll: torch.Tensor, pitch: torch.Tensor, yaw: torch.Tensor
) -> torch.Tensor:
    """(w, x, y, z) quaternions of intrinsic z-y'-x'' (yaw, pitch, roll) angles in rad; shape (..., 4)."""
    cr, sr = torch.cos(roll * 0.5), torch.sin(roll * 0.5)
    cp, sp = torch.cos(pitch * 0.5), torch.sin(pitch * 0.5)
    cy, sy = torch.cos(yaw * 0.5), torch.sin(yaw * 0.5)
    return torch.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        dim=-1,
    )


def euler_from_quaternion(quat: torch.Tensor) -> torch.Tensor:
    """(roll, pitch, yaw) in rad of (..., 4) quaternions (w, x, y, z); inverse of quaternion_from_euler."""
    w, x, y, z = quat.unbind(-1)
    roll = torch.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = torch.asin(torch.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return torch.stack([roll, pitch, yaw], dim=-1)


def _rotate(w: torch.Tensor, u: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
    """Rotate ``vec`` by the unit quaternion (w, u): v + 2w (u x v) + 2 u x (u x v)."""
    t = 2.0 * torch.linalg.cross(u, vec, dim=-1)
    return vec + w * t + torch.linalg.cross(u, t, dim=-1)


def rotate_to_world(quat: torch.Tensor, vec_body: torch.Tensor) -> torch.Tensor:
    """Rotate (..., 3) body vectors into the world by (..., 4) quaternions: ``R(q) v``."""
    return _rotate(quat[..., :1], quat[..., 1:], vec_body)


def rotate_to_body(quat: torch.Tensor, vec_world: torch.Tensor) -> torch.Tensor:
    """Rotate (..., 3) world vectors into the body frame of (..., 4) quaternions: ``R(q)^T v``."""
    return _rotate(quat[..., :1], -quat[..., 1:], vec_world)
