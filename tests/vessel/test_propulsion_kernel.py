"""The propulsion model in the simulator's step kernel (vessel/propulsion/kernel.py) against the
NumPy model it implements (vessel/propulsion/drive.py `IpsDrive`, tested in test_propulsion.py):
held steady states and set-point steps at fixed boat speeds, the documented extensions beyond the
NumPy model's first quadrant (reversing, astern, standstill) over a simulated crash stop, the drive
output of a running simulator, and the config's refusals.

The table boat's step is not re-tested here: its code path is unchanged (``ti.static``), which
tests/rl/test_export.py (the shipped policy's digests) and the existing vessel tests hold.
"""

import dataclasses
import math
import re
import shutil

import numpy as np
import pytest
import torch

from taichi_ocean import runtime

runtime.init("cpu")

from bench.vessel import count_launches  # noqa: E402
from taichi_ocean.config import ConfigError  # noqa: E402
from taichi_ocean.runtime import ti  # noqa: E402
from vessel.config import BOATS_DIR, load_boat_config  # noqa: E402
from vessel.propulsion import wageningen  # noqa: E402
from vessel.propulsion.config import load_ips_drive_config  # noqa: E402
from vessel.propulsion.drive import IpsDrive  # noqa: E402
from vessel.propulsion.kernel import (  # noqa: E402
    OUTPUT_POWER,
    OUTPUT_RACK,
    OUTPUT_THRUST,
    OUTPUT_TORQUE,
    OUTPUT_WIDTH,
    RAD_S_PER_RPM,
    PropulsionKernel,
)

CONFIG = load_ips_drive_config(BOATS_DIR / "ips_d6.toml")
ORACLE = IpsDrive(CONFIG)
REVERSE = 0.6
"""Astern thrust factor of the kernel under test (the Test boat's ``reverse_thrust_factor``)."""
DT = 0.01
"""The simulator's physics step (vessel/boats/sim.toml dt_s), s."""
FLOAT32_REL = 5e-3
"""Float32 kernel against the float64 model along a trajectory: 0.5 %."""
STEADY_REL = 1e-4
"""... and at a steady state, where only float32 rounding separates them (they agree to ~1e-6)."""
BOLLARD = ORACLE.steady_state(2.0 * math.pi * 3500.0 / 60.0, 0.0)
"""Full set-point at zero boat speed: the largest thrust of the drive."""

SPEEDS_MS = (0.0, 4.0, 8.0, 12.0, 16.0)
SET_POINTS_RPM = (1000.0, 2000.0, 3000.0, 3500.0)


@pytest.fixture(scope="module")
def kernel():
    return PropulsionKernel([CONFIG], [REVERSE])


@ti.kernel
def _hold(
    model: ti.template(),
    w0: ti.types.ndarray(dtype=ti.f32, ndim=1),
    w_set: ti.types.ndarray(dtype=ti.f32, ndim=1),
    v_axis: ti.types.ndarray(dtype=ti.f32, ndim=1),
    dt: ti.f32,
    out: ti.types.ndarray(dtype=ti.f32, ndim=3),
):
    """Drive 0 of ``model`` held at the inflow v_axis: out[i, step] = (w, thrust, Q, P_D, rack)."""
    for i in range(w0.shape[0]):
        w = w0[i]
        for n in range(out.shape[1]):
            w, thrust, torque, power, rack = model.step(0, w, w_set[i], v_axis[i], dt)
            out[i, n, 0] = w
            out[i, n, 1] = thrust
            out[i, n, 2] = torque
            out[i, n, 3] = power
            out[i, n, 4] = rack


def hold(model, w0, w_set, v_axis, steps: int, dt: float = DT) -> np.ndarray:
    """(cases, steps, 5) trajectories of :func:`_hold` (float64 copies)."""
    w0, w_set, v_axis = (np.asarray(x, dtype=np.float32).reshape(-1) for x in (w0, w_set, v_axis))
    out = np.zeros((w0.size, steps, 5), dtype=np.float32)
    _hold(model, w0, w_set, v_axis, dt, out)
    return out.astype(np.float64)


def test_collapsed_polynomials_reproduce_the_term_tables():
    p = CONFIG.propeller
    j = np.linspace(0.0, ORACLE.j_zero_thrust, 7)
    for rn, correct in ((None, False), (5.0e6, True), (2.0e9, True)):
        a_t, a_q = wageningen.polynomials_in_j(p.pitch_ratio, p.area_ratio, p.blades, correct)
        x = 0.0 if rn is None else math.log10(rn) - wageningen.REYNOLDS_OFFSET
        powers = j[:, None, None] ** np.arange(a_t.shape[0])[:, None] * x ** np.arange(a_t.shape[1])
        k_t, k_q = wageningen.open_water(j, p.pitch_ratio, p.area_ratio, p.blades, rn)
        np.testing.assert_allclose((powers * a_t).sum(axis=(1, 2)), k_t, atol=1e-12)
        np.testing.assert_allclose((powers * a_q).sum(axis=(1, 2)), k_q, atol=1e-12)


def test_held_steady_states_match_the_numpy_model(kernel):
    """Every boat speed x set-point: the kernel settles where IpsDrive.steady_state puts it, or, where
    the model has no first-quadrant steady state (the propellers would windmill), at ~no load."""
    cases = [(v, r) for v in SPEEDS_MS for r in SET_POINTS_RPM]
    v = np.array([c[0] for c in cases])
    w_set = np.array([c[1] for c in cases]) * RAD_S_PER_RPM
    end = hold(kernel, w_set, w_set, v, steps=400)[:, -1]  # 4 s: > 20 shaft time constants
    settled = 0
    for (speed, rpm), (w, thrust, torque, power, rack), ws in zip(cases, end, w_set):
        try:
            ref = ORACLE.steady_state(ws, speed)
        except (
            ValueError
        ):  # beyond J_0: the kernel's propellers give no thrust, the engine idles up
            assert abs(thrust) < 0.01 * BOLLARD.effective_thrust_n
            assert rack < 0.05 and w == pytest.approx(ws, rel=0.01)
            continue
        settled += 1
        label = f"{speed} m/s, {rpm} rpm"
        assert w == pytest.approx(ref.engine_speed_rad_s, rel=STEADY_REL), label
        assert thrust == pytest.approx(ref.effective_thrust_n, rel=STEADY_REL), label
        assert torque == pytest.approx(ref.propeller_torque_nm, rel=STEADY_REL), label
        assert power == pytest.approx(ref.delivered_power_w, rel=STEADY_REL), label
        assert rack == pytest.approx(ref.rack, abs=STEADY_REL), label
    assert settled >= 15  # the windmilling corner (fast boat, low set-point) is the exception


@pytest.mark.parametrize(
    ("speed", "rpm_from", "rpm_to"),
    [
        (8.0, 1500.0, 3500.0),  # full rack, then the torque curve
        (16.0, 3000.0, 3500.0),  # governed: rack < 1, the stiff governor loop (~10 ms)
        (4.0, 3500.0, 2000.0),  # rack 0: the propellers brake the engine down
    ],
)
def test_set_point_step_follows_the_numpy_shaft_dynamics(kernel, speed, rpm_from, rpm_to):
    """Engine speed after a step of the set-point (held, no slew): the kernel against
    IpsDrive.step at the same dt, and it settles without overshoot or ringing."""
    w0 = ORACLE.steady_state(rpm_from * RAD_S_PER_RPM, speed).engine_speed_rad_s
    w_set = rpm_to * RAD_S_PER_RPM
    steps = 200
    got = hold(kernel, w0, w_set, speed, steps)[0, :, 0]
    ref = np.empty(steps)
    w = w0
    for n in range(steps):
        w = ORACLE.step(w, w_set, speed, DT)
        ref[n] = w
    np.testing.assert_allclose(got, ref, rtol=FLOAT32_REL)
    final = ORACLE.steady_state(w_set, speed).engine_speed_rad_s
    assert got[-1] == pytest.approx(final, rel=1e-4)
    # monotone toward the new steady state: stable at dt = 0.01 s, no overshoot
    travel = np.diff(np.concatenate(([w0], got))) * np.sign(final - w0)
    assert np.all(travel >= -1e-4 * final)


def test_dt_does_not_change_the_transient(kernel):
    """The linearly implicit step at 0.01 s against 0.001 s: the same response within 0.5 % (first
    order in dt: the largest error is where the rack comes off its stop), though dt equals the
    governor's time constant."""
    w0, w_set, v = 2000.0 * RAD_S_PER_RPM, 3500.0 * RAD_S_PER_RPM, 16.0
    coarse = hold(kernel, w0, w_set, v, 100)[0, :, 0]
    fine = hold(kernel, w0, w_set, v, 1000, dt=DT / 10)[0, 9::10, 0]
    np.testing.assert_allclose(coarse, fine, rtol=FLOAT32_REL)
    assert coarse[-1] == pytest.approx(fine[-1], rel=STEADY_REL)


def test_extensions_beyond_the_first_quadrant(kernel):
    """Standstill start (clutch slip), reversing (gear shift and braking), astern and a boat moving
    against the thrust: finite, with the sign the documented extensions give."""
    full = 3500.0 * RAD_S_PER_RPM
    # from rest at bollard: the clutch takes the propellers up to the model's bollard steady state
    start = hold(kernel, 0.0, full, 0.0, 300)[0]
    bollard = ORACLE.steady_state(full, 0.0)
    assert start[-1, 0] == pytest.approx(bollard.engine_speed_rad_s, rel=1e-4)
    # astern at bollard: the ahead curves at K(0), thrust reduced by the reverse factor
    astern = hold(kernel, 0.0, -full, 0.0, 300)[0, -1]
    assert astern[0] == pytest.approx(-bollard.engine_speed_rad_s, rel=1e-4)
    assert astern[1] == pytest.approx(-REVERSE * bollard.effective_thrust_n, rel=FLOAT32_REL)
    assert astern[2] == pytest.approx(-bollard.propeller_torque_nm, rel=FLOAT32_REL)
    assert astern[3] == pytest.approx(bollard.delivered_power_w, rel=FLOAT32_REL)
    # a full-ahead shaft at 15 m/s when the lever goes full astern: braked at full load to 0, then
    # astern; against the boat's motion the propellers see J_d < 0, so the bollard values
    w0 = ORACLE.steady_state(full, 15.0).engine_speed_rad_s
    rev = hold(kernel, w0, -full, 15.0, 300)[0]
    assert np.all(np.isfinite(rev))
    crossing = int(np.argmax(rev[:, 0] < 0.0))
    assert crossing > 0 and np.all(np.diff(rev[: crossing + 1, 0]) < 0.0)
    assert np.all(rev[:crossing, 4] == 1.0)  # braking at full load
    assert np.all(rev[:crossing, 1] >= 0.0) and np.all(rev[crossing:, 1] <= 0.0)
    # (K(0) at the Reynolds number of the 15 m/s inflow: 0.1 % off the bollard's)
    assert rev[-1, 0] == pytest.approx(-bollard.engine_speed_rad_s, rel=FLOAT32_REL)
    assert rev[-1, 1] == pytest.approx(-REVERSE * bollard.effective_thrust_n, rel=FLOAT32_REL)
    # lever at 0: no engine torque, the propellers stop the shaft; never a negative speed
    idle = hold(kernel, w0, 0.0, 0.0, 300)[0]
    assert np.all(idle[:, 0] >= 0.0) and np.all(np.diff(idle[:, 0]) <= 0.0)
    assert np.all(idle[:, 4] == 0.0) and idle[-1, 0] < 0.1 * w0


THESIS_BOAT = BOATS_DIR / "test_boat_thesis.toml"
"""The shipped boat in the thesis's model: an rpm table with a thrust scale, no propulsion model."""


def _propulsion_boat(**drive_fields):
    boat = load_boat_config(THESIS_BOAT)
    fields = {"propulsion": "ips_d6.toml", "thrust_scale": 1.0} | drive_fields
    return dataclasses.replace(
        boat, drives=tuple(dataclasses.replace(d, **fields) for d in boat.drives)
    )


@pytest.fixture(scope="module")
def coarse_hull():
    from vessel.panelling import simulation_hull
    from vessel.sim_config import load_sim_config

    return simulation_hull(load_boat_config(), load_sim_config().panelling)[0]


@pytest.mark.slow  # a 17 s kernel compile; the held steady states above check the same code
def test_simulator_drive_output_at_a_set_state(coarse_hull):
    """A propulsion boat reset to the NumPy model's steady state at each speed: after one step the
    engine rpm holds and the drive output is the model's thrust, torque and power there."""
    from vessel.sim import VesselSim

    boat = _propulsion_boat()
    speeds = np.array([0.0, 5.0, 10.0, 15.0])
    rpm = 3000.0
    refs = [ORACLE.steady_state(rpm * RAD_S_PER_RPM, v) for v in speeds]
    sim = VesselSim(speeds.size, boat=boat, hull=coarse_hull, wind=False)
    assert sim.state.buffer.shape[1] == 13 + 3 * 2 and sim.state.drives.shape == (4, 2, 2)
    engine = torch.tensor([r.engine_speed_rad_s / RAD_S_PER_RPM for r in refs])
    drives = torch.zeros(speeds.size, 2, 2)
    drives[..., 0] = engine[:, None]
    velocity = torch.zeros(speeds.size, 3)
    velocity[:, 0] = torch.as_tensor(speeds)
    sim.reset(torch.arange(speeds.size), velocity_body=velocity, drives=drives)
    # reset puts the governor set-point at the engine speed; the command asks for more
    torch.testing.assert_close(sim.state.set_point, drives[..., 0])
    sim.state.set_point[:] = rpm
    sim.commands[..., 0] = rpm
    with count_launches() as launches:
        sim.step()
    assert launches[0] == 1  # still one fused kernel per step (calm water launches none)
    out = sim.drive_output.double().numpy()
    assert out.shape == (speeds.size, 2, OUTPUT_WIDTH)
    np.testing.assert_allclose(
        sim.state.drives[..., 0].double().numpy(), drives[..., 0].double().numpy(), rtol=0.01
    )
    for i, ref in enumerate(refs):
        for col, value in (
            (OUTPUT_THRUST, ref.effective_thrust_n),
            (OUTPUT_TORQUE, ref.propeller_torque_nm),
            (OUTPUT_POWER, ref.delivered_power_w),
        ):
            np.testing.assert_allclose(out[i, :, col], value, rtol=0.01, err_msg=f"{speeds[i]}")
        np.testing.assert_allclose(out[i, :, OUTPUT_RACK], ref.rack, atol=0.1)


@pytest.mark.slow  # a 16 s run; the quadrant tests above are fast
def test_simulated_crash_stop_is_finite_and_sign_correct(coarse_hull):
    """Full ahead to full astern through the slewed lever: the engine brakes, reverses, the thrust
    always points with the rotation, the boat stops and backs; nothing is NaN."""
    from vessel.sim import VesselSim

    boat = _propulsion_boat()
    sim = VesselSim(1, boat=boat, hull=coarse_hull, wind=False)
    full = boat.drives[0].max_rpm
    start = ORACLE.steady_state(full * RAD_S_PER_RPM, 15.0).engine_speed_rad_s / RAD_S_PER_RPM
    sim.reset(
        [0], velocity_body=torch.tensor([15.0, 0.0, 0.0]), drives=torch.tensor([[start, 0.0]] * 2)
    )
    sim.state.set_point[:] = full
    sim.commands[..., 0] = -full
    rows = []
    for _ in range(600):  # 30 s
        sim.step()
        rows.append(
            torch.cat(
                (
                    sim.state.drives[0, :, 0],
                    sim.state.set_point[0],
                    sim.drive_output[0, :, 0],
                    sim.state.surge,
                )
            )  # fmt: skip
        )
    rec = torch.stack(rows).double().numpy()
    engine, lever, thrust, surge = rec[:, :2], rec[:, 2:4], rec[:, 4:6], rec[:, 6]
    assert np.all(np.isfinite(rec))
    assert np.all(thrust * engine >= 0.0)  # no windmilling drag: thrust with the rotation
    braking = (lever < 0.0) & (engine > 0.0)
    assert braking.any()
    # while braking the engine slows at least as fast as the propellers alone would slow it
    assert np.all(np.diff(engine[:, 0])[braking[1:, 0]] < 0.0)
    assert engine[-1, 0] < 0.0 and thrust[-1, 0] < 0.0
    assert surge.min() < 0.0 < surge[0]


def test_table_boat_has_no_propulsion_columns():
    from vessel.sim import VesselSim

    sim = VesselSim(2, load_boat_config(THESIS_BOAT), wind=False)
    assert sim.propulsion is None and sim.drive_output is None
    assert sim.state.buffer.shape == (2, 13 + 2 * 2) and sim.state.set_point.shape == (2, 0)


def test_config_refuses_a_thrust_scale_and_a_missing_or_bad_file(tmp_path):
    with pytest.raises(ValueError, match=r"thrust_scale must lie in \[0.9, 1.1\].*0.53"):
        _propulsion_boat(thrust_scale=0.53)
    assert _propulsion_boat(thrust_scale=1.05).drives[0].thrust_scale == 1.05
    boat = load_boat_config(THESIS_BOAT)
    with pytest.raises(ValueError, match="either every drive names a propulsion model or none"):
        dataclasses.replace(
            boat,
            drives=(
                dataclasses.replace(boat.drives[0], propulsion="ips_d6.toml", thrust_scale=1.0),
                boat.drives[1],
            ),  # fmt: skip
        )
    missing = _propulsion_boat(propulsion="no_such_drive.toml")
    with pytest.raises(
        ConfigError, match=r"drives\[0\] \(port\)\.propulsion.*no_such_drive.toml.*not found"
    ):
        missing.propulsion_configs()
    # a boat TOML naming its propulsion file next to it, thrust_scale absent -> 1.0
    text = THESIS_BOAT.read_text()
    text = text.replace(
        'hull_mesh = "test_boat_hull.stl"', f'hull_mesh = "{BOATS_DIR / "test_boat_hull.stl"}"'
    )
    text, scales = re.subn(r"^thrust_scale = .*$", 'propulsion = "drive.toml"', text, flags=re.M)
    assert scales == 2
    (tmp_path / "boat.toml").write_text(text)
    with pytest.raises(
        ConfigError, match=r"boat.toml: drives\[0\] \(port\)\.propulsion = 'drive.toml'"
    ):
        load_boat_config(tmp_path / "boat.toml")
    shutil.copy(BOATS_DIR / "ips_d6.toml", tmp_path / "drive.toml")
    loaded = load_boat_config(tmp_path / "boat.toml")
    assert [d.thrust_scale for d in loaded.drives] == [1.0, 1.0]
    assert loaded.propulsion_configs() == (CONFIG, CONFIG)
    (tmp_path / "drive.toml").write_text(
        (BOATS_DIR / "ips_d6.toml").read_text().replace("droop = 0.03", "droop = 3.0")
    )
    with pytest.raises(ConfigError, match=r"drive.toml.*droop"):
        load_boat_config(tmp_path / "boat.toml")
