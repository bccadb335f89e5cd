"""The residual action mode: a bounded correction of a teacher allocator that, at zero action, is
the teacher (rl.env, rl.train.start_as_teacher, the learned allocator, the aligned reward). The
closed-loop comparison with the teacher is marked slow (~80 s beside another worker)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch
from rsl_rl.models import RNNModel
from tensordict import TensorDict

from autopilot.config import TrackConfig, load_autopilot_config
from autopilot.control.actions import RESIDUAL, ResidualMapping
from autopilot.control.allocator import AllocatorObservation, make_allocator, observation_names
from autopilot.control.allocators.learned import LearnedAllocator, PolicyFileError
from autopilot.control.capability import DriveLimits
from autopilot.guidance.track import generate_tracks
from autopilot.sim.closed_loop import ClosedLoop
from autopilot.sim.losses import capability_case
from rl.config import load_train_config, runner_config
from rl.env import AllocatorEnv, load_env_config, training_regulator
from rl.export import export_policy, policy_metadata
from rl.runtime import WEIGHTS_LOADER
from rl.train import start_as_teacher
from taichi_ocean.config import ConfigError, from_dict
from taichi_ocean.units import knots_to_ms
from vessel.config import load_boat_config

BOAT = load_boat_config()
PERIOD = 0.05
N_WAYPOINTS = 5
BOATS = 6


def residual_config(**action):
    """The shipped training configuration switched to the residual mode."""
    cfg = load_train_config()
    return dataclasses.replace(
        cfg,
        action=dataclasses.replace(cfg.action, mode=RESIDUAL, **action),
        pretrain=dataclasses.replace(cfg.pretrain, enabled=False),
    )


def actor_for(cfg, seed=3):
    """An rsl_rl actor of the configured shape with random, non-default weights."""
    torch.manual_seed(seed)
    actor_cfg = dict(runner_config(cfg, PERIOD)["actor"])
    actor_cfg.pop("class_name")
    num_obs = len(observation_names(len(BOAT.drives), load_env_config().observation))
    obs = TensorDict({"policy": torch.zeros(1, num_obs)}, batch_size=[1])
    actor = RNNModel(obs, {"actor": ["policy"]}, "actor", 2 * len(BOAT.drives), **actor_cfg)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return actor


def export_residual(actor, cfg, out):
    regulator = training_regulator(cfg, BOAT, load_autopilot_config()).pid
    meta = policy_metadata(
        cfg, len(BOAT.drives), PERIOD, BOAT.name, {"seed": 0}, regulator=regulator
    )
    export_policy(actor.state_dict(), meta, out)
    return out


def test_residual_mapping_is_the_teacher_at_zero_and_bounded_by_tanh():
    limits = DriveLimits.from_boat(BOAT)
    mapping = ResidualMapping(limits, 500.0, math.radians(5.0))
    gen = torch.Generator().manual_seed(0)
    teacher = torch.stack(
        (torch.rand(8, 2, generator=gen) * 3000.0, (torch.rand(8, 2, generator=gen) - 0.5) * 0.8),
        dim=-1,
    )
    healthy = torch.ones(8, 2, 2)
    assert torch.equal(mapping.apply(teacher, torch.zeros(8, 4), healthy), teacher)
    actions = torch.randn(8, 4, generator=gen) * 2.0
    got = mapping.apply(teacher, actions, healthy).double().numpy()
    a = np.tanh(actions.double().numpy()).reshape(8, 2, 2)
    want = teacher.double().numpy() + a * np.array([500.0, math.radians(5.0)])
    want[..., 0] = np.clip(want[..., 0], 0.0, 3500.0)
    want[..., 1] = np.clip(want[..., 1], -math.radians(30.0), math.radians(30.0))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-3)
    # the capability still clamps: a drive at 0 % angle stays straight whatever the residual
    lost = healthy.clone()
    lost[:, 0, 1] = 0.0
    assert (mapping.apply(teacher, actions, lost)[:, 0, 1] == 0.0).all()
    with pytest.raises(ValueError, match="shape"):
        mapping.apply(teacher, torch.zeros(8, 3), healthy)


def _run(loop, tracks, capability, steps):
    """Every boat's position after each of ``steps`` control steps (all boats reset together)."""
    loop.reset(
        torch.ones(BOATS, dtype=torch.bool),
        tracks,
        target_speed_ms=BOAT.top_speed_ms,
        max_time_s=60.0,
        capability=capability,
        initial_rpm=2000.0,
        wind_initial_ms=knots_to_ms(8.0),
        wind_max_ms=knots_to_ms(10.0),
    )
    xy = []
    for _ in range(steps):
        loop.step()
        xy.append(loop.sim.state.position.clone())
    return torch.stack(xy)


def _loops(allocators):
    track = TrackConfig(num_waypoints=N_WAYPOINTS)
    config = dataclasses.replace(load_autopilot_config(), track=track)
    end = dataclasses.replace(config.end, finished_n=N_WAYPOINTS)
    tracks = generate_tracks(
        BOATS, 7, track, start_heading_rad=torch.linspace(0.0, 5.0, BOATS), angle_span_rad=1.0
    )
    gen = torch.Generator().manual_seed(2)
    capability = torch.cat(
        (
            capability_case("healthy", 2, 2, gen),
            capability_case("L3", 2, 2, gen),
            capability_case("L5", 2, 2, gen),
        )
    )
    runs = []
    for allocator in allocators:
        loop = ClosedLoop(BOATS, end, allocator=allocator, autopilot_config=config, seed=5)
        runs.append((loop, _run(loop, tracks, capability, 120)))
    return runs


@pytest.mark.slow
def test_a_fresh_residual_policy_drives_exactly_as_its_teacher(tmp_path):
    """The closed loop of certification: a residual policy straight from start_as_teacher gives
    the teacher's trajectories bit for bit (windy, bending tracks, angle losses); the same weights
    before the zeroing do not."""
    cfg = residual_config()
    actor = actor_for(cfg)
    random_dir = export_residual(actor, cfg, tmp_path / "random")
    start_as_teacher(actor)
    zero_dir = export_residual(actor, cfg, tmp_path / "zero")

    def learned(path):
        return LearnedAllocator(
            BOAT, num_boats=BOATS, policy_path=path, weights_loader=WEIGHTS_LOADER
        )

    teacher = make_allocator("damped", BOAT, num_boats=BOATS)
    (t_loop, t_xy), (z_loop, z_xy), (_, r_xy) = _loops(
        [teacher, learned(zero_dir), learned(random_dir)]
    )
    assert z_loop.pid_config == t_loop.pid_config
    assert torch.equal(z_xy, t_xy)
    assert (r_xy - t_xy).abs().max() > 0.05  # a non-zero residual steers another path


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_a_fresh_residual_allocator_gives_its_teachers_commands(tmp_path, backend):
    """On both backends (NumPy: ONNX Runtime, the drive loop's; torch: the weights, certify's) the
    same commands as `damped`, with the teacher's speed-PI state reset with the policy's; the
    weights before the zeroing give others."""
    cfg = residual_config()
    actor = actor_for(cfg)
    random_dir = export_residual(actor, cfg, tmp_path / "random")
    start_as_teacher(actor)
    out = export_residual(actor, cfg, tmp_path / "zero")
    device = "numpy" if backend == "numpy" else "cpu"

    def learned(path):
        return LearnedAllocator(
            BOAT, device=device, num_boats=3, policy_path=path, weights_loader=WEIGHTS_LOADER
        )

    zero, random_weights = learned(out), learned(random_dir)
    teacher = make_allocator("damped", BOAT, device=device, num_boats=3)
    rng = np.random.default_rng(4)
    capability = capability_case("L5", 3, 2, torch.Generator().manual_seed(0)).numpy()
    differs = False
    for t in range(30):
        if t == 12:
            mask = np.array([False, True, False])
            for allocator in (zero, random_weights, teacher):
                allocator.reset(mask if backend == "numpy" else torch.from_numpy(mask))

        def f32(*shape, scale=1.0):
            x = (scale * rng.standard_normal(shape)).astype(np.float32)
            return x if backend == "numpy" else torch.from_numpy(x)

        obs = AllocatorObservation(
            u=f32(3, scale=0.3),
            drive_rpm=(2000.0 + f32(3, 2, scale=300.0)),
            drive_angle=f32(3, 2, scale=0.1),
            capability=capability if backend == "numpy" else torch.from_numpy(capability),
            speed=(12.0 + f32(3, scale=2.0)),
            target_speed=15.0 + 0.0 * f32(3),
            dt=0.1,
            yaw_rate=f32(3, scale=0.2),
            sway=f32(3),
            turn_1=f32(3, scale=0.3),
            turn_2=f32(3, scale=0.3),
            distance_ahead=np.abs(f32(3, scale=20.0)),
        )
        want = np.asarray(teacher(obs))
        np.testing.assert_array_equal(np.asarray(zero(obs)), want)
        differs |= not np.array_equal(np.asarray(random_weights(obs)), want)
    assert differs


def test_the_environment_corrects_the_teachers_command_and_charges_the_residual():
    cfg = dataclasses.replace(residual_config(), reward_law="aligned")
    env = AllocatorEnv(4, seed=1, train_config=cfg, flat_water=True)
    assert env.teacher is not None and env.num_actions == 4
    assert env.autopilot_config.pid == make_allocator("damped", BOAT).regulator(
        load_autopilot_config().pid
    )
    for _ in range(5):
        teacher = env.teacher_command.clone()
        _, _, _, extras = env.step(torch.zeros(4, 4))
        assert torch.equal(env.command, teacher)
        assert extras["log"]["/reward/residual"] == 0.0
    actions = torch.tensor([[-0.5, 0.5, -0.5, 0.5]]).repeat(4, 1)
    teacher = env.teacher_command.double().numpy()
    capability = env.sim.capability.double().numpy()
    _, _, _, extras = env.step(actions)
    want = teacher + np.array([-500.0, math.radians(5.0)]) * math.tanh(0.5)
    want[..., 0] = np.clip(want[..., 0], 0.0, 3500.0 * capability[..., 0])
    max_angle = math.radians(30.0) * capability[..., 1]
    want[..., 1] = np.clip(want[..., 1], -max_angle, max_angle)
    np.testing.assert_allclose(env.command.double().numpy(), want, rtol=1e-6, atol=1e-3)
    weight = cfg.aligned_reward.residual_weight
    want = -env.step_dt * weight * math.tanh(0.5) ** 2
    assert float(extras["log"]["/reward/residual"]) == pytest.approx(want, rel=1e-5)


def test_residual_and_cloning_exclude_each_other():
    cfg = load_train_config()
    table = dataclasses.asdict(cfg)
    table["action"]["mode"] = RESIDUAL
    from rl.config import TrainConfig

    with pytest.raises(ConfigError, match=r"\[pretrain\] enabled = false"):
        from_dict(TrainConfig, table)
    table["action"]["mode"] = "steer"
    with pytest.raises(ConfigError, match="mode must be one of"):
        from_dict(TrainConfig, table)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda m: m.update(action_mode="direct"), "unknown action_mode"),
        (lambda m: m.pop("residual"), "must record residual"),
        (lambda m: m["residual"].update(max_rpm=-1.0), "invalid residual record"),
        (lambda m: m["residual"].update(teacher="nn"), "not 'nn'"),
        (lambda m: m["residual"].update(teacher="steady"), "the residual's teacher"),
    ],
)
def test_a_bad_residual_record_is_refused(tmp_path, edit, message):
    cfg = residual_config()
    out = export_residual(actor_for(cfg), cfg, tmp_path / "policy")
    meta = json.loads((out / "policy.json").read_text())
    assert meta["action_mode"] == RESIDUAL and meta["residual"]["teacher"] == "damped"
    edit(meta)
    weights = torch.load(out / "policy_weights.pt", weights_only=True)
    weights["metadata"] = json.dumps(meta, sort_keys=True)
    torch.save(weights, out / "policy_weights.pt")
    with pytest.raises(PolicyFileError, match=message):
        LearnedAllocator(BOAT, policy_path=out / "policy_weights.pt", weights_loader=WEIGHTS_LOADER)
