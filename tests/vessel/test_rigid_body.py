"""Euler's equations of the rigid body with added inertia (vessel.rigid_body.angular_acceleration)
against NumPy: the dry body's ``I w' = tau - w x (I w)``, and added inertia that enters the inertia
only, never the gyroscopic term (a sphere spins on without a moment however anisotropic the water's
added inertia is)."""

import numpy as np
import pytest

from taichi_ocean import runtime

runtime.init("cpu")

from taichi_ocean.runtime import ti  # noqa: E402
from vessel.rigid_body import angular_acceleration  # noqa: E402

rng = np.random.default_rng(7)


@ti.kernel
def _accelerations(
    omega: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
    torque: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
    rigid: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
    total: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
    out: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
):
    for i in range(omega.shape[0]):
        out[i] = angular_acceleration(omega[i], torque[i], rigid[i], total[i])


def _run(omega, torque, rigid, total):
    arrays = [np.ascontiguousarray(a, dtype=np.float32) for a in (omega, torque, rigid, total)]
    out = np.zeros_like(arrays[0])
    _accelerations(*arrays, out)
    return out.astype(np.float64)


def test_a_dry_body_follows_eulers_equations():
    n = 64
    omega = rng.normal(0.0, 0.5, (n, 3))
    torque = rng.normal(0.0, 1e5, (n, 3))
    inertia = rng.uniform(5e4, 3e5, (n, 3))
    expected = (torque - np.cross(omega, inertia * omega)) / inertia
    np.testing.assert_allclose(
        _run(omega, torque, inertia, inertia), expected, rtol=1e-5, atol=1e-6
    )


@pytest.mark.parametrize("added", [(0.0, 0.0, 0.0), (4e4, 2e5, 0.0), (1e5, 0.0, 3e4)])
def test_added_inertia_divides_the_moment_and_adds_no_gyroscopic_term(added):
    """A sphere's w x (I w) is 0: with any added inertia A, (I + A) w' = tau exactly."""
    n = 32
    omega = rng.normal(0.0, 1.0, (n, 3))
    torque = rng.normal(0.0, 1e5, (n, 3))
    rigid = np.full((n, 3), 1.5e5)
    total = rigid + np.asarray(added)
    np.testing.assert_allclose(
        _run(omega, torque, rigid, total), torque / total, rtol=1e-5, atol=1e-6
    )
