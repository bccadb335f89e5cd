"""The batched closed loop against independent recomputations from the recorded boat states.

Short tracks (5 waypoints) and a few boats keep every test at a few hundred control steps.
"""

import dataclasses
import math

import numpy as np
import pytest
import torch

from autopilot.config import TrackConfig, load_autopilot_config
from autopilot.guidance.track import generate_tracks
from autopilot.sim.closed_loop import ClosedLoop
from autopilot.sim.end_conditions import EndReason
from autopilot.sim.losses import capability_case
from taichi_ocean.units import knots_to_ms

N_WAYPOINTS = 5
TRACK = TrackConfig(num_waypoints=N_WAYPOINTS)
REGULATOR = dataclasses.replace(load_autopilot_config(), track=TRACK)
END = dataclasses.replace(load_autopilot_config().end, finished_n=N_WAYPOINTS)
LOW_WIND = knots_to_ms(1.0)  # thesis ch. 4, low disturbance: V_w(t) <= 1 kn, V_w(0) = 1 kn


def make_loop(num_boats, allocator="pid", wind=True, seed=0):
    return ClosedLoop(
        num_boats, END, allocator=allocator, autopilot_config=REGULATOR, wind=wind, seed=seed
    )


def all_boats(loop):
    return torch.ones(loop.num_boats, dtype=torch.bool)


def straight_tracks(num, heading_rad):
    return generate_tracks(num, 0, TRACK, start_heading_rad=heading_rad, angle_span_rad=0.0)


def run_recording(loop, max_steps, commands=None):
    """Step until every run ended; return per-step positions, CTEs, actives and infos."""
    xy, cte, active, infos = [loop.sim.state.position[:, :2].clone()], [], [], []
    for _ in range(max_steps):
        active.append(loop.active.clone())
        infos.append(loop.step(commands))
        xy.append(loop.sim.state.position[:, :2].clone())
        cte.append(loop.cte.clone())
        if not bool(loop.active.any()):
            break
    return (
        torch.stack(xy).double().numpy(),
        torch.stack(cte).double().numpy(),
        torch.stack(active).numpy(),
        infos,
    )


def test_pid_follows_a_straight_track_in_calm_water_and_the_metrics_match_numpy():
    heading = torch.tensor([0.0, 1.0, -2.5])
    loop = make_loop(3)
    tracks = straight_tracks(3, heading)
    loop.reset(
        all_boats(loop),
        tracks,
        target_speed_ms=8.0,
        max_time_s=60.0,
        initial_rpm=2000.0,
        wind_initial_ms=LOW_WIND,
        wind_max_ms=LOW_WIND,
    )
    xy, _, active, _ = run_recording(loop, 600)
    m = loop.metrics()
    assert (m.reason == EndReason.FINISHED).all()
    assert (m.waypoints_passed == N_WAYPOINTS - 1).all()

    # Independent reference: the distance of each recorded position to the straight line.
    origin = tracks[:, 0].double().numpy()
    direction = np.stack((np.cos(heading.double().numpy()), np.sin(heading.double().numpy())), -1)
    rel = xy[1:] - origin[None]
    cte = direction[None, :, 0] * rel[..., 1] - direction[None, :, 1] * rel[..., 0]
    steps = active.sum(axis=0)
    for b in range(3):
        own = np.abs(cte[: steps[b], b])
        assert own.max() < 0.5  # small CTE
        assert m.cte_mean_m[b].item() == pytest.approx(own.mean(), abs=2e-3)
        assert m.cte_max_m[b].item() == pytest.approx(own.max(), abs=2e-3)
        path = np.linalg.norm(np.diff(xy[: steps[b] + 1, b], axis=0), axis=1).sum()
        assert m.distance_m[b].item() == pytest.approx(path, rel=1e-4)
        assert m.time_s[b].item() == pytest.approx(steps[b] * loop.dt)
        assert m.speed_mean_ms[b].item() == pytest.approx(path / (steps[b] * loop.dt), rel=1e-4)
        # It finished where the progress along the last segment passed 1 (sec. 3.4.5).
        last = tracks[b, -1].double().numpy()
        along = (xy[steps[b], b] - last) @ direction[b]
        assert 0.0 < along < 8.0 * loop.dt + 1e-6
    # Started at the target speed, the speed PI keeps the mean near it (the hull settles first).
    assert ((m.speed_mean_ms > 0.85 * 8.0) & (m.speed_mean_ms < 1.05 * 8.0)).all()


def test_external_commands_drive_the_boats_and_a_loop_without_allocator_needs_them():
    loop = make_loop(2, allocator=None, wind=False)
    loop.reset(
        all_boats(loop),
        straight_tracks(2, 0.0),
        target_speed_ms=5.0,
        max_time_s=30.0,
        initial_speed_ms=0.0,
    )
    with pytest.raises(ValueError, match="no allocator"):
        loop.step()
    obs = loop.observe()
    assert obs.u.shape == (2,) and obs.capability.shape == (2, 2, 2)
    commands = torch.zeros(2, 2, 2)
    commands[0, :, 0] = 2500.0  # boat 0 drives ahead, boat 1 stays at rest
    for _ in range(50):
        loop.step(commands)
    moved = loop.sim.state.position[:, 0] - loop.start_xy[:, 0]
    assert moved[0] > 0.2 and abs(moved[1]) < 0.01
    assert loop.sim.state.drives[0, :, 0].min() > 2000.0


# 45 s on the calibrated boat; VesselSim's own subset reset is checked in the default suite
# (tests/vessel/test_sim_dynamics.py).
@pytest.mark.slow
def test_reset_of_a_subset_leaves_the_other_boats_untouched():
    tracks = generate_tracks(3, 1, TRACK, angle_span_rad=math.radians(38.0))
    loops = [make_loop(3, seed=4) for _ in range(2)]
    for loop in loops:
        loop.reset(
            all_boats(loop),
            tracks,
            target_speed_ms=10.0,
            max_time_s=60.0,
            initial_rpm=2000.0,
            wind_initial_ms=LOW_WIND,
            wind_max_ms=LOW_WIND,
        )
        for _ in range(15):
            loop.step()
    mask = torch.tensor([True, False, False])
    loops[1].reset(mask, generate_tracks(1, 2, TRACK), target_speed_ms=6.0, max_time_s=60.0)
    assert loops[1].metrics().time_s[0] == 0.0 and loops[1].follower.index[0] == 1
    for _ in range(15):
        for loop in loops:
            loop.step()
    a, b = (loop.sim.state.buffer[1:] for loop in loops)
    assert torch.equal(a, b)
    ma, mb = loops[0].metrics(), loops[1].metrics()
    assert torch.equal(ma.cte_mean_m[1:], mb.cte_mean_m[1:])
    assert not torch.equal(loops[0].sim.state.buffer[0], loops[1].sim.state.buffer[0])


def test_full_lock_ends_the_run_when_table_3_1_says_so():
    """Commanded hard to port, the boat stops aiming at the heading point (Dot(heading, d) < 0.7)."""
    loop = make_loop(1, allocator=None, wind=False)
    tracks = straight_tracks(1, 0.0)
    loop.reset(all_boats(loop), tracks, target_speed_ms=8.0, max_time_s=60.0)
    commands = torch.tensor([[[3000.0, -0.5], [3000.0, -0.5]]])  # angle < 0: bow swings to port
    yaws, xy = [], []
    for _ in range(200):
        info = loop.step(commands)
        yaws.append(loop.sim.state.heading.item())
        xy.append(loop.sim.state.position[0, :2].double().numpy())
        if info.ended.item():
            break
    assert info.reason.item() == EndReason.NOT_AIMING == loop.metrics().reason.item()
    assert not loop.active.item()
    # numpy: waypoint n passed when prog_b > 1 (one per step), heading point
    # p = w_n + clamp(prog_b, 0, 1) (w_{n+1} - w_n), d = unit(p - pos), a_head = h . d.
    w = tracks[0].double().numpy()
    n, cosines = 1, []
    for pos, yaw in zip(xy, yaws):
        prog = (pos - w[n - 1]) @ (w[n] - w[n - 1]) / np.sum((w[n] - w[n - 1]) ** 2)
        if prog > 1.0:
            n += 1
            prog = (pos - w[n - 1]) @ (w[n] - w[n - 1]) / np.sum((w[n] - w[n - 1]) ** 2)
        p = w[n] + np.clip(prog, 0.0, 1.0) * (w[n + 1] - w[n])
        d = (p - pos) / np.linalg.norm(p - pos)
        cosines.append(np.cos(yaw) * d[0] + np.sin(yaw) * d[1])
    assert cosines[-1] < END.aiming_min <= min(cosines[:-1])
    # Frozen after the end: metrics stop, the drives are commanded to zero.
    before = loop.metrics().time_s.clone()
    loop.step(commands)
    assert torch.equal(loop.metrics().time_s, before) and loop.sim.commands.abs().sum() == 0


def test_a_run_times_out_after_max_time():
    loop = make_loop(1, allocator=None, wind=False)
    loop.reset(
        all_boats(loop),
        straight_tracks(1, 0.0),
        target_speed_ms=5.0,
        max_time_s=1.05,
        initial_speed_ms=0.0,
    )
    _, _, active, infos = run_recording(loop, 50, commands=torch.zeros(1, 2, 2))
    assert len(infos) == math.ceil(1.05 / loop.dt)
    assert infos[-1].reason.item() == EndReason.TIMEOUT


def test_pseudoinverse_never_gives_thrust_to_a_drive_with_no_rpm_left():
    """L2 (sec. 4.2): one drive at 0 % rpm; the pseudo-inverse allocator steers with the other."""
    loop = make_loop(4, allocator="pseudoinverse")
    block = capability_case("L2", 4, 2, torch.Generator().manual_seed(3))
    tracks = generate_tracks(4, 5, TRACK, angle_span_rad=math.radians(12.0))
    loop.reset(
        all_boats(loop),
        tracks,
        target_speed_ms=6.0,
        max_time_s=60.0,
        capability=block,
        initial_rpm=2000.0,
        wind_initial_ms=LOW_WIND,
        wind_max_ms=LOW_WIND,
    )
    dead = block[..., 0] == 0.0
    assert dead.sum() == 4
    commanded, actual = [], []
    for _ in range(120):
        loop.step()
        commanded.append(loop.sim.commands[..., 0][dead].clone())
        actual.append(loop.sim.state.drives[..., 0][dead].clone())
    assert torch.stack(commanded).abs().max() == 0.0
    assert torch.stack(actual).abs().max() == 0.0
    alive_rpm = loop.sim.state.drives[..., 0][~dead]
    assert (alive_rpm > 500.0).all()
    assert (loop.metrics().distance_m > 30.0).all()


def test_bad_reset_input_is_named():
    loop = make_loop(2, wind=False)
    with pytest.raises(ValueError, match="mask"):
        loop.reset(
            torch.ones(3, dtype=torch.bool),
            straight_tracks(3, 0.0),
            target_speed_ms=5.0,
            max_time_s=10.0,
        )
    with pytest.raises(ValueError, match="tracks"):
        loop.reset(all_boats(loop), straight_tracks(1, 0.0), target_speed_ms=5.0, max_time_s=10.0)
    with pytest.raises(ValueError, match="target_speed_ms"):
        loop.reset(
            all_boats(loop),
            straight_tracks(2, 0.0),
            target_speed_ms=[5.0, 6.0, 7.0],
            max_time_s=10.0,
        )


def test_the_loop_runs_the_pid_its_allocator_names():
    """ClosedLoop builds its PID from Allocator.regulator: damped's Kd (allocators.toml, read with
    tomllib) in place of the shipped one, the shipped gains for pid and for outside commands."""
    import tomllib

    from autopilot.control.allocator import DEFAULT_CONFIG_PATH as ALLOCATORS_TOML

    kd = tomllib.loads(ALLOCATORS_TOML.read_text())["damped"]["regulator_kd_deg_s_per_m"]
    damped = make_loop(1, allocator="damped")
    assert damped.pid_config.kd_run_deg_s_per_m == kd
    assert damped.pid.kd == pytest.approx(math.radians(kd))
    assert damped.pid.kp == pytest.approx(REGULATOR.pid.kp_rad_per_m)
    for allocator in ("pid", None):
        loop = make_loop(1, allocator=allocator)
        assert loop.pid_config == REGULATOR.pid
        assert loop.pid.kd == pytest.approx(math.radians(REGULATOR.pid.kd_run_deg_s_per_m))
