"""The planing pressure law (``[hydro] pressure_law = "planing"``, :mod:`vessel.forces`): the NumPy
twin against the closed-form lift and centre of pressure of a flat planing bottom, and the law's
rest state against Archimedes (tests/vessel/test_sim_forces.py holds the kernel to the twin)."""

import dataclasses
import math

import numpy as np
import pytest
import trimesh

from taichi_ocean import runtime

runtime.init("cpu")

from taichi_ocean.runtime import ti  # noqa: E402
from vessel import forces, reference  # noqa: E402
from vessel.config import BOATS_DIR, HydroConfig, load_boat_config  # noqa: E402
from vessel.forces import HullCoefficients  # noqa: E402
from vessel.hull import HullMesh  # noqa: E402
from vessel.reference import quat_matrix  # noqa: E402
from vessel.sim_config import load_sim_config  # noqa: E402

PLANING = dict(
    pressure_law="planing", planing_lift_slope=0.55, planing_relief=0.8, planing_beam_m=4.14
)


def planing_boat():
    boat = load_boat_config()
    return dataclasses.replace(boat, hydro=dataclasses.replace(boat.hydro, **PLANING))


@pytest.fixture(scope="module")
def flat_plate():
    """A 20 x 4 x 2 m box, finely panelled (0.3 m), and its planing-law coefficients."""
    box = trimesh.creation.box(extents=(20.0, 4.0, 2.0))
    for _ in range(5):
        box = box.subdivide()
    hull = HullMesh(np.asarray(box.vertices, np.float64), np.asarray(box.faces, np.int64), "box")
    boat = planing_boat()
    coeffs = dataclasses.replace(
        HullCoefficients.from_configs(boat, load_sim_config()),
        C_PD1=0.0,
        slamming_scale=0.0,
        C_air=0.0,
    )
    return hull, coeffs


def trimmed_loads(hull, coeffs, trim, transom_depth, speed, pitch_rate=0.0):
    """Loads of the box planing at ``trim`` (rad, bow up) with its transom edge ``transom_depth``
    (m) deep, moving at ``speed`` (m/s) along world x and trimming up at ``pitch_rate`` (rad/s);
    the CG at the mesh origin."""
    half_l, half_h = 10.0, 1.0
    pitch = -trim  # about +y: bow up is negative
    quat = np.array([[math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]])
    rot = quat_matrix(quat)[0]
    corner = rot @ np.array([-half_l, 0.0, -half_h])  # the transom's bottom edge
    pos = np.array([[0.0, 0.0, -transom_depth - corner[2]]])
    return reference.hull_loads(
        hull.vertices,
        hull.faces,
        coeffs,
        pos,
        quat,
        np.array([[speed, 0.0, 0.0]]),
        np.array([[0.0, -pitch_rate, 0.0]]),  # body axes: bow up is about -y
        0.01,
    )


def test_flat_bottom_planing_lift_and_centre_of_pressure(flat_plate):
    """A flat bottom at incidence tau, wetted from the calm waterline to the transom over
    L = d / sin(tau): the law's dynamic normal force is 1/2 rho K U^2 sin(tau) B L (the shape
    2 (1 - xi) averages 1), centred L / 3 behind the waterline (a linearly falling pressure)."""
    hull, coeffs = flat_plate
    trim, depth, speed = math.radians(4.0), 0.35, 15.0
    law = trimmed_loads(hull, coeffs, trim, depth, speed)
    still = trimmed_loads(
        hull, dataclasses.replace(coeffs, planing_lift_slope=0.0), trim, depth, speed
    )
    dynamic = law.force[0] - still.force[0]
    length = depth / math.sin(trim)
    expected = 0.5 * coeffs.rho_water * coeffs.planing_lift_slope * speed**2 * math.sin(trim)
    expected *= 4.0 * length
    normal = np.array([math.sin(trim), 0.0, -math.cos(trim)])  # the bottom's, in the world
    assert -dynamic @ normal == pytest.approx(expected, rel=0.02)
    np.testing.assert_allclose(np.cross(dynamic, normal), 0.0, atol=1e-9 * expected)
    # Centre of pressure along the bottom from the moment about the CG (the mesh origin): a force
    # P z_b at s x_b - h z_b has the moment -s P y_b.
    normal_force = -dynamic @ normal
    s = -(law.torque[0] - still.torque[0])[1] / normal_force
    assert 10.0 + s == pytest.approx(2.0 * length / 3.0, rel=0.03)


def test_a_pitching_bottom_sheds_its_momentum_at_the_transom(flat_plate):
    """2D+t strip theory (Zarnick 1978): the normal force per width is -D/Dt (m_a V) integrated
    over the chord, rho U l(L) V(L) with l the added mass per area, so the whole dynamic force
    depends on the normal velocity at the trailing edge only. The law's lift K implies
    l(L) = K L / 2; a bow-up rate q adds 10 q (the transom is 10 m aft of the CG) there, where a
    quasi-steady pressure alone would see it at the lift's centre (L / 3 behind the waterline)."""
    hull, coeffs = flat_plate
    trim, depth, speed, q = math.radians(4.0), 0.35, 15.0, 0.05
    still = dataclasses.replace(coeffs, planing_lift_slope=0.0)
    normal = np.array([math.sin(trim), 0.0, -math.cos(trim)])  # the bottom's, in the world
    length = depth / math.sin(trim)
    per_width = coeffs.rho_water * speed * 0.5 * coeffs.planing_lift_slope * length  # rho U l(L)

    def dynamic(rate):
        law = trimmed_loads(hull, coeffs, trim, depth, speed, rate)
        return -(law.force[0] - trimmed_loads(hull, still, trim, depth, speed, rate).force[0])

    steady, pitching = dynamic(0.0) @ normal, dynamic(q) @ normal
    width = 4.0
    assert pitching == pytest.approx(per_width * width * (speed * math.sin(trim) + 10.0 * q), 0.02)
    assert pitching - steady == pytest.approx(per_width * width * 10.0 * q, rel=0.03)


def test_the_relief_lowers_the_bottom_pressure_toward_the_transom_only_under_way(flat_plate):
    """At rest the hydrostatics are whole (Archimedes); under way the bottom's hydrostatic lift
    falls by the mean of 1 - tanh(x / (k B C_V)) over the wetted length (here computed by
    quadrature), the transom's push is cancelled by its capped suction."""
    hull, coeffs = flat_plate
    trim, depth = math.radians(4.0), 0.35
    rest = trimmed_loads(
        hull, dataclasses.replace(coeffs, planing_lift_slope=0.0), trim, depth, 0.0
    )
    plain = dataclasses.replace(coeffs, planing=False, C_PD1=0.0, C_PD2=0.0)
    archimedes = trimmed_loads(hull, plain, trim, depth, 0.0)
    np.testing.assert_allclose(rest.force, archimedes.force, rtol=1e-9, atol=1e-6)
    speed = 12.0
    no_k = dataclasses.replace(coeffs, planing_lift_slope=0.0)
    moving = trimmed_loads(hull, no_k, trim, depth, speed)
    length = depth / math.sin(trim)
    ell = coeffs.planing_relief * math.sqrt(coeffs.planing_beam_m / coeffs.g) * speed
    s = np.linspace(0.0, length, 20001)  # along the bottom from the transom
    d = depth * (1.0 - s / length)  # depth of the bottom below the calm water
    kept = np.trapezoid(np.tanh(s / ell) * d, s) / np.trapezoid(d, s)  # x_T = s on the bottom
    # Friction and the transom's suction are those of eq. 3.10 without its pressure at this speed.
    unrelieved = trimmed_loads(hull, plain, trim, depth, speed)
    lift_ratio = 1.0 + (moving.force[0, 2] - unrelieved.force[0, 2]) / archimedes.force[0, 2]
    assert lift_ratio == pytest.approx(kept, rel=0.02)


def test_the_kernels_vectorisable_tanh_is_numpys_within_float32_rounding():
    """The relief's tanh in the step kernel (a rational function, which LLVM vectorises) against
    NumPy's float64 tanh, over both signs, the clamp and far beyond it, and at 0 (odd, 0 there)."""
    x = np.concatenate([np.linspace(-12.0, 12.0, 48001), [0.0, 1e-8, -1e-8, 9.0, 50.0, -50.0]])
    out = np.zeros_like(x, dtype=np.float32)

    @ti.kernel
    def evaluate(x: ti.types.ndarray(dtype=ti.f32), out: ti.types.ndarray(dtype=ti.f32)):
        for i in x:
            out[i] = forces._tanh(x[i])

    evaluate(x.astype(np.float32), out)
    exact = np.tanh(x.astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(out, exact, rtol=0.0, atol=4e-7)
    assert out[-6] == 0.0 and np.abs(out).max() <= 1.0


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"pressure_law": "newtonian"}, "pressure_law"),
        (
            {"pressure_law": "planing", "planing_lift_slope": 0.5, "planing_relief": 0.8},
            "planing_beam_m",
        ),
        ({**PLANING, "f_p": 2.0}, "f_p must be 1"),
    ],
)
def test_bad_pressure_law_config_names_the_field(changes, match):
    hydro = load_boat_config(
        BOATS_DIR / "test_boat_thesis.toml"
    ).hydro  # eq. 3.10, no planing fields
    with pytest.raises(ValueError, match=match):
        HydroConfig(**{**dataclasses.asdict(hydro), **changes})
