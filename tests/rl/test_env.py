"""rl.env.AllocatorEnv: rsl_rl's VecEnv contract, the sec. 3.5.2 observation, the sec. 3.5.3 action
mapping, and resets (sec. 3.5.5) that touch only the environments that ended."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from tensordict import TensorDict

from autopilot.control.actions import ActionMapping
from autopilot.control.allocator import load_allocator_section
from autopilot.control.allocators.damped import DampedConfig
from autopilot.control.capability import DriveLimits
from autopilot.sim.losses import CAPABILITY_CASES, capability_case
from rl.config import load_train_config
from rl.env import AllocatorEnv, load_env_config, training_regulator
from rl.reward import RewardTerms
from vessel.config import load_boat_config
from vessel.sim_config import load_sim_config

N = 6


@pytest.fixture(scope="module")
def env():
    torch.manual_seed(0)
    return AllocatorEnv(N, seed=1, flat_water=True)


def test_vecenv_contract(env):
    from rsl_rl.env import VecEnv

    assert isinstance(env, VecEnv) and env.unwrapped is env
    assert env.num_actions == 4 and env.step_dt == pytest.approx(0.05)
    assert env.max_episode_length == round(load_env_config().max_episode_s / 0.05)
    assert env.episode_length_buf.shape == (N,) and env.episode_length_buf.dtype == torch.int64
    obs = env.get_observations()
    assert isinstance(obs, TensorDict) and obs.batch_size == torch.Size([N])
    assert obs["policy"].shape == (N, 17) and obs["policy"].device.type == env.device
    obs, rewards, dones, extras = env.step(torch.zeros(N, env.num_actions))
    assert obs["policy"].shape == (N, 17)
    assert rewards.shape == (N,) and rewards.dtype == torch.float32
    assert dones.shape == (N,) and dones.dtype == torch.bool
    assert extras["time_outs"].dtype == torch.bool and extras["time_outs"].shape == (N,)
    reward_keys = {f"/reward/{f.name}" for f in dataclasses.fields(RewardTerms)}
    assert reward_keys <= set(extras["log"])
    assert all(v.ndim == 0 for v in extras["log"].values())
    assert torch.isfinite(rewards).all()


def test_observation_is_the_normalised_thesis_vector_plus_capability_motion_and_preview(env):
    """{u/30°, rpm_i/3500, angle_i/30°}, the capability fractions, the demand - angle gaps, the boat's
    yaw rate, sway and speed, and the path's turns and distance ahead over their [observation]
    scales, all from the raw simulator state and the tracks (numpy)."""
    for _ in range(20):  # let the boats pick up some yaw and sway
        env.step(torch.ones(N, env.num_actions))
    obs = env.get_observations()["policy"].numpy()
    state = env.sim.state
    drives = state.drives.numpy()
    cap = env.sim.capability.numpy()
    thirty = math.radians(30.0)
    scales = load_env_config().observation
    # sway: the world velocity on the body y axis (port), the attitude rotated by scipy
    w, x, y, z = state.quaternion.double().numpy().T
    body_to_world = Rotation.from_quat(np.column_stack([x, y, z, w]))  # scipy: scalar last
    velocity = state.velocity.double().numpy()
    sway = body_to_world.inv().apply(velocity)[:, 1]
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    u = env.loop.u.numpy()
    # the path ahead: waypoints n-1 .. n+2 of each boat's track (no boat is near its end yet)
    tracks, n = env.loop.follower.tracks.double().numpy(), env.loop.follower.index.numpy()
    w = [tracks[np.arange(N), n + k] for k in (-1, 0, 1, 2)]
    seg = [w[k + 1] - w[k] for k in range(3)]
    turn = [
        np.arctan2(np.cross(seg[k], seg[k + 1]), np.sum(seg[k] * seg[k + 1], axis=-1))
        for k in range(2)
    ]
    length = np.linalg.norm(seg[0], axis=-1)
    pos = state.position[:, :2].double().numpy()
    left = np.maximum(length - np.sum((pos - w[0]) * seg[0], axis=-1) / length, 0.0)
    # the demand's path feed-forward: -U (a turn_1 + b w turn_2) / (L K), w = clamp(1 - d / R)
    ramp = (
        np.clip(1.0 - left / scales.gap_preview_after_ramp_m, 0.0, 1.0)
        if scales.gap_preview_after_ramp_m > 0.0
        else 1.0
    )
    feedforward = (
        -speed
        * (scales.gap_preview_next_gain * turn[0] + scales.gap_preview_after_gain * ramp * turn[1])
        / (scales.gap_preview_segment_m * scales.gap_turn_gain_per_s)
    )
    # the gap's demand: the yaw-damped u plus the feed-forward, shared among the drives that
    # can still steer, clamped
    r = state.omega[:, 2].double().numpy()
    k_r, k = scales.gap_yaw_damping_s, scales.gap_turn_gain_per_s
    demand = (1.0 + k_r * k) * (u + feedforward) + k_r * r
    if scales.gap_compensate_angle_loss:
        total = cap[:, :, 1].sum(axis=1)
        demand = np.where(total > 0.0, demand * cap.shape[1] / np.maximum(total, 1e-6), demand)
    demand = np.clip(demand, -thirty, thirty)
    gaps = np.clip((demand[:, None] - drives[:, :, 1]) / scales.angle_step_rad, -1.0, 1.0)
    expected = np.column_stack(
        [
            u / thirty,
            drives[:, 0, 0] / 3500.0,
            drives[:, 0, 1] / thirty,
            drives[:, 1, 0] / 3500.0,
            drives[:, 1, 1] / thirty,
            cap[:, 0, 0],
            cap[:, 0, 1],
            cap[:, 1, 0],
            cap[:, 1, 1],
            gaps,
            state.omega[:, 2].numpy() / scales.yaw_rate_rad_s,
            sway / scales.sway_ms,
            speed / env.boat.top_speed_ms,
            turn[0] / scales.turn_rad,
            turn[1] / scales.turn_rad,
            left / scales.distance_m,
        ]
    )
    np.testing.assert_allclose(obs, expected, rtol=1e-5, atol=1e-5)
    assert np.abs(obs[:, 11:13]).max() > 1e-3  # the motion columns are not all zero
    assert np.abs(obs[:, 14:16]).max() > 1e-3  # nor the turns ahead


def test_gap_scale_is_one_decision_of_angle_slew(env):
    """[observation] angle_step_rad: the angle each drive slews in one decision period."""
    scales = load_env_config().observation
    for drive in env.boat.drives:
        assert drive.angle_slew_rad_s * env.loop.dt == pytest.approx(
            scales.angle_step_rad, rel=1e-9
        )


def test_gap_demand_is_the_damped_teachers_steering():
    """[observation] gap_*: the constants of the `damped` allocator ([pretrain] teacher)."""
    scales = load_env_config().observation
    damped = load_allocator_section(DampedConfig, "damped")
    assert load_train_config().pretrain.teacher == "damped"
    assert scales.gap_yaw_damping_s == damped.yaw_rate_damping_s
    assert scales.gap_turn_gain_per_s == damped.steady_turn_gain_per_s
    assert scales.gap_compensate_angle_loss == damped.compensate_angle_loss
    assert scales.preview == damped.preview


def test_the_env_trains_behind_the_teachers_regulator(env):
    """The PID of training is the [pretrain] teacher's (damped: its Kd from allocators.toml, the
    other gains autopilot.toml's); with cloning off, the shipped one."""
    from autopilot.config import load_autopilot_config

    shipped = load_autopilot_config()
    damped = load_allocator_section(DampedConfig, "damped")
    assert load_train_config().pretrain.teacher == "damped"
    pid = env.loop.pid_config
    assert pid.kd_deg_s_per_m == damped.regulator_kd_deg_s_per_m != shipped.pid.kd_deg_s_per_m
    assert env.loop.pid.kd == pytest.approx(math.radians(damped.regulator_kd_deg_s_per_m))
    assert (pid.kp_deg_per_m, pid.ki_deg_per_m_s) == (
        shipped.pid.kp_deg_per_m,
        shipped.pid.ki_deg_per_m_s,
    )
    cfg = load_train_config()
    off = dataclasses.replace(cfg, pretrain=dataclasses.replace(cfg.pretrain, enabled=False))
    assert training_regulator(off, env.boat, shipped) is shipped


@pytest.mark.slow
def test_motion_scales_are_the_full_lock_steady_turn():
    """[observation]'s yaw-rate and sway scales: both drives at 30° and 3500 rpm in calm water
    (the trained hull panelling, from 15 kn) settle within 2 % of them after 60 s."""
    from vessel.panelling import simulation_hull
    from vessel.sim import VesselSim

    boat, cfg = load_boat_config(), load_env_config()
    hull, _ = simulation_hull(boat, load_sim_config().panelling)
    sim = VesselSim(1, boat=boat, hull=hull, wind=False, seed=0)
    sim.reset(torch.arange(1), velocity_body=torch.tensor([[15.0 * 1852.0 / 3600.0, 0.0, 0.0]]))
    full = torch.tensor([[[d.max_rpm, math.radians(d.max_angle_deg)] for d in boat.drives]])
    sim.commands.copy_(full)
    for _ in range(round(60.0 / sim.config.step_s)):
        sim.step()
    assert abs(float(sim.state.omega[0, 2])) == pytest.approx(
        cfg.observation.yaw_rate_rad_s, rel=0.02
    )
    assert abs(float(sim.state.sway[0])) == pytest.approx(cfg.observation.sway_ms, rel=0.02)


def test_action_mapping_steps_at_the_slew_limits():
    """+1 raises by slew x period (1000 rpm/s, 20°/s over 0.05 s), 0 holds, capability clamps."""
    boat = load_boat_config()
    mapping = ActionMapping.from_boat(boat, 0.05)
    command = torch.tensor([[[2000.0, 0.0], [2000.0, math.radians(10.0)]]])
    full = torch.ones(1, 2, 2)
    up = mapping.apply(command, torch.tensor([[1.0, 1.0, 0.0, -1.0]]), full)
    torch.testing.assert_close(
        up, torch.tensor([[[2050.0, math.radians(1.0)], [2000.0, math.radians(9.0)]]])
    )
    # clipped to [-1, 1]: a huge action is one full step
    big = mapping.apply(command, torch.tensor([[40.0, -7.0, 0.5, 0.0]]), full)
    torch.testing.assert_close(
        big, torch.tensor([[[2050.0, -math.radians(1.0)], [2025.0, math.radians(10.0)]]])
    )
    l4 = capability_case("L4", 1, 2, torch.Generator().manual_seed(0))
    hit = int(torch.nonzero(l4[0, :, 1] == 0)[0])
    clamped = mapping.apply(command, torch.ones(1, 4), l4)
    assert clamped[0, hit, 1] == 0.0  # L4: no angle on the hit drive
    limits = DriveLimits.from_boat(boat)
    at_max = mapping.apply(
        torch.tensor([[[3490.0, 0.515], [0.0, -0.515]]]),
        torch.tensor([[1.0, 1.0, -1.0, -1.0]]),
        full,
    )
    torch.testing.assert_close(
        at_max,
        torch.tensor(
            [[[3500.0, float(limits.max_angle_rad[0])], [0.0, -float(limits.max_angle_rad[1])]]]
        ),
    )
    with pytest.raises(ValueError, match="actions must have shape"):
        mapping.apply(command, torch.zeros(1, 3), full)


def test_reset_touches_only_the_environments_that_ended(env):
    """Push env 0 15 m off its path: it ends (|CTE| > 10), respawns at 2000 rpm, straight, PID
    cleared (sec. 3.5.5); every other environment steps on unchanged."""
    for _ in range(3):
        env.step(torch.zeros(N, env.num_actions))
    before_len = env.episode_length_buf.clone()
    before_tracks = env.loop.follower.tracks.clone()
    w_prev, w_cur, _ = env.loop.follower.waypoints()
    seg = (w_cur[0] - w_prev[0]) / torch.linalg.vector_norm(w_cur[0] - w_prev[0])
    normal = torch.stack((-seg[1], seg[0]))
    env.sim.state.position[0, :2] += 15.0 * normal
    _, _, dones, extras = env.step(torch.zeros(N, env.num_actions))
    assert bool(dones[0]) and not bool(dones[1:].any())
    assert float(extras["log"]["/end/cte"]) == pytest.approx(1.0 / N)  # Table 3.1 |CTE| > 10
    assert not bool(extras["time_outs"][0])  # a failure, not a time limit
    assert int(env.episode_length_buf[0]) == 0
    torch.testing.assert_close(env.episode_length_buf[1:], before_len[1:] + 1)
    torch.testing.assert_close(env.loop.follower.tracks[1:], before_tracks[1:])
    assert not torch.equal(env.loop.follower.tracks[0], before_tracks[0])  # a new path
    assert int(env.loop.follower.index[0]) == 1
    cap = env.sim.capability[0]
    torch.testing.assert_close(
        env.sim.state.drives[0, :, 0], torch.minimum(torch.full((2,), 2000.0), cap[:, 0] * 3500.0)
    )
    torch.testing.assert_close(env.sim.state.drives[0, :, 1], torch.zeros(2))
    assert float(env.loop.pid.integral[0]) == 0.0


def test_time_limit_is_a_time_out():
    cfg = dataclasses.replace(load_env_config(), max_episode_s=0.2)  # 4 decisions
    env = AllocatorEnv(2, seed=0, env_config=cfg, flat_water=True)
    assert env.max_episode_length == 4
    for _ in range(4):
        _, _, dones, extras = env.step(torch.zeros(2, env.num_actions))
    assert dones.all() and extras["time_outs"].all()
    assert (env.episode_length_buf == 0).all()
    # rsl_rl's random episode start (learn(init_at_random_ep_len=True)) sets the clocks: a boat
    # set one decision short of the limit times out after one step, the other runs on.
    env.episode_length_buf = torch.tensor([3, 0])
    _, _, dones, extras = env.step(torch.zeros(2, env.num_actions))
    assert dones.tolist() == [True, False] and extras["time_outs"].tolist() == [True, False]


def test_capability_losses_are_drawn_per_episode():
    """Over many resets the healthy share follows [capability] of train.toml (0.5) and L1-L5 occur."""
    env = AllocatorEnv(4, seed=3, flat_water=True)
    seen = []
    for _ in range(100):
        env.reset_envs(torch.ones(4, dtype=torch.bool))
        seen.append(env.case.clone())
    cases = torch.cat(seen)
    assert set(cases.tolist()) == set(range(len(CAPABILITY_CASES)))
    healthy = float((cases == 0).float().mean())
    assert abs(healthy - 0.5) < 4 * math.sqrt(0.25 / cases.numel())


def test_training_simulates_the_coarse_hull_panelling(env):
    from vessel.hull import load_hull

    own = load_hull(load_boat_config().hull_mesh_path)
    assert env.hull_note is not None and "coarse panelling" in env.hull_note
    assert env.sim.hull.num_faces < own.faces.shape[0] / 3


@pytest.mark.slow  # its own environment (~13 s); make test-slow
def test_the_aligned_reward_pays_progress_at_the_spawn_speed():
    """reward_law = "aligned": leaving the spawn straight along the first segment at the spawn
    speed, the progress term of the first decision is dt w_p v_spawn / v_target (the boat keeps
    its speed within a decision), and every term is logged."""
    from rl.aligned_reward import AlignedRewardTerms
    from taichi_ocean.units import knots_to_ms

    train = dataclasses.replace(load_train_config(), reward_law="aligned")
    env = AllocatorEnv(2, seed=0, train_config=train, flat_water=True)
    _, rewards, _, extras = env.step(torch.zeros(2, env.num_actions))
    assert torch.isfinite(rewards).all()
    for name in vars(AlignedRewardTerms(*[torch.zeros(1)] * 6)):
        assert f"/reward/{name}" in extras["log"]
    spawn = knots_to_ms(load_env_config().spawn_speed_kn)
    expected = env.step_dt * train.aligned_reward.progress_weight * spawn / env.boat.top_speed_ms
    assert float(extras["log"]["/reward/progress"]) == pytest.approx(expected, rel=0.05)


def test_the_critic_group_holds_the_privileged_state(env):
    """The critic's inputs against the simulator's own host-side reads and the env's draws; an
    env without a privileged critic builds no critic group."""
    from rl.env import PRIVILEGED_NAMES

    assert set(env.get_observations().keys()) == {"policy"}
    cfg = load_train_config()
    cfg = dataclasses.replace(
        cfg,
        network=dataclasses.replace(cfg.network, privileged_critic=True),
        pretrain=dataclasses.replace(cfg.pretrain, critic_warmup=False),
    )
    env = AllocatorEnv(N, seed=2, train_config=cfg, flat_water=True)
    for _ in range(3):
        env.step(torch.zeros(N, env.num_actions))
    critic = env.get_observations()["critic"].double().numpy()
    assert critic.shape == (N, len(PRIVILEGED_NAMES))
    col = {name: critic[:, i] for i, name in enumerate(PRIVILEGED_NAMES)}
    steps = env.episode_length_buf.numpy()
    np.testing.assert_allclose(col["time_left/max_episode"], 1 - steps / env.max_episode_length)
    np.testing.assert_allclose(
        col["max_abs_cte/cte_end"],
        env.max_cte.numpy() / env.autopilot_config.end.max_cte_m,
        rtol=1e-6,
    )
    wind = env.sim.wind
    max_wind = max(load_train_config().curriculum.max_wind_speed_kn.values) * 1852.0 / 3600.0  # kn
    np.testing.assert_allclose(
        col["wind_speed/max_wind_lesson"], wind.speed_ms() / max_wind, atol=1e-5
    )
    relative = wind.direction_rad() - env.sim.state.heading.double().numpy()
    np.testing.assert_allclose(col["cos(wind_direction-heading)"], np.cos(relative), atol=1e-5)
    np.testing.assert_allclose(col["sin(wind_direction-heading)"], np.sin(relative), atol=1e-5)
    cases = critic[:, -len(CAPABILITY_CASES) :]
    assert (cases.sum(axis=1) == 1).all()
    assert (cases.argmax(axis=1) == env.case.numpy()).all()
    left = env.loop.follower.num_waypoints - env.loop.follower.index.numpy()
    np.testing.assert_allclose(
        col["waypoints_left/num_waypoints"], left / env.loop.follower.num_waypoints
    )
    pid = env.loop.pid
    np.testing.assert_allclose(
        col["ki_integral/output_limit"],
        pid.ki * pid.integral.double().numpy() / pid.limit,
        rtol=1e-5,
        atol=1e-7,
    )
    assert ((critic >= -1.0 - 1e-6) & (critic <= 1.0 + 1e-6)).all()
