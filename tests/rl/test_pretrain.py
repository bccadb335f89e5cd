"""rl.pretrain: the inverse action mapping, behaviour cloning of the pid allocator into rsl_rl's
recurrent actor (fed as rsl_rl feeds it), the critic's return target, the [pretrain] config checks,
and ``ap train`` with cloning enabled."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from autopilot.control.actions import ActionMapping
from autopilot.control.allocator import normalised_observation
from rl import checkpoint
from rl import pretrain as bc
from rl.config import DEFAULT_CONFIG_PATH, load_train_config, runner_config
from rl.env import AllocatorEnv
from taichi_ocean.config import ConfigError
from taichi_ocean.units import deg_to_rad
from vessel.config import load_boat_config

N = 8
TRAIN_CFG = load_train_config()
"""The shipped config with 2 PPO mini-batches, so that 8 environments split into groups of 4."""
TRAIN_CFG = dataclasses.replace(
    TRAIN_CFG, ppo=dataclasses.replace(TRAIN_CFG.ppo, num_mini_batches=2)
)


# --- ActionMapping.actions_toward -------------------------------------------------------------


def test_actions_toward_inverts_apply_within_one_step_and_clamps_beyond():
    mapping = ActionMapping.from_boat(load_boat_config(), 0.05)
    # Test boat: 1000 rpm/s and 20 deg/s -> 50 rpm and 1 deg per 0.05 s decision.
    one_deg = deg_to_rad(1.0)
    command = torch.tensor([[[1000.0, 0.0], [2000.0, deg_to_rad(2.0)]]])
    target = torch.tensor([[[1020.0, deg_to_rad(0.5)], [3000.0, deg_to_rad(-10.0)]]])
    capability = torch.ones(1, 2, 2)
    a = mapping.actions_toward(command, target)
    np.testing.assert_allclose(a.numpy(), [[0.4, 0.5, 1.0, -1.0]], atol=1e-5)
    moved = mapping.apply(command, a, capability)
    np.testing.assert_allclose(moved[0, 0].numpy(), target[0, 0].numpy(), atol=1e-4)  # reachable
    np.testing.assert_allclose(
        moved[0, 1].numpy(), [2050.0, deg_to_rad(2.0) - one_deg], atol=1e-4
    )  # a full step toward
    with pytest.raises(ValueError, match="shape"):
        mapping.actions_toward(command, target[:, :1])


# --- cloning ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cloned():
    """An rsl_rl actor/critic pair, untrained copies, cloned on 8 envs, and held-out teacher data."""
    import copy

    from rsl_rl.runners import OnPolicyRunner

    torch.manual_seed(0)
    env = AllocatorEnv(N, seed=3, train_config=TRAIN_CFG, flat_water=True)
    runner = OnPolicyRunner(
        env, runner_config(TRAIN_CFG, env.step_dt, N), log_dir=None, device="cpu"
    )
    actor, critic = runner.alg.actor, runner.alg.critic
    untrained = copy.deepcopy(actor)
    cfg = dataclasses.replace(TRAIN_CFG.pretrain, steps_per_env=64, epochs=2, mini_batches=4)
    steps_before = env.total_env_steps
    summary = bc.pretrain(env, actor, critic, cfg, TRAIN_CFG.ppo.gamma, seed=1)
    # Held out: other boats, tracks and capability draws, from the start of their episodes.
    held_env = AllocatorEnv(N, seed=11, train_config=TRAIN_CFG, flat_water=True)
    held = bc.collect(
        held_env,
        bc.make_teacher(held_env, TRAIN_CFG.pretrain.teacher),
        128,
        torch.Generator().manual_seed(2),
    )
    return env, actor, untrained, summary, held, held_env, steps_before


def test_teacher_sees_the_observation_the_env_built(cloned):
    env = cloned[0]
    obs = normalised_observation(env.loop.observation(), env.limits, env.env_config.observation)
    torch.testing.assert_close(obs, env.get_observations()["policy"])


@pytest.mark.slow
def test_cloned_mean_action_matches_the_teacher_on_held_out_rollouts(cloned):
    """The labels are the teacher allocator's commands on the held-out observations, mapped by
    actions_toward: the clone's mean must be far closer to them than the untrained actor's.
    Cloned on 64 envs (8 overfit: 32 sequences of 64 steps)."""
    from rsl_rl.runners import OnPolicyRunner

    _, _, untrained, _, held, _, _ = cloned
    torch.manual_seed(0)
    env = AllocatorEnv(64, seed=5, train_config=TRAIN_CFG, flat_water=True)
    actor = OnPolicyRunner(
        env, runner_config(TRAIN_CFG, env.step_dt, 64), log_dir=None, device="cpu"
    ).alg.actor
    actor.load_state_dict(untrained.state_dict())
    cfg = dataclasses.replace(
        TRAIN_CFG.pretrain, steps_per_env=256, epochs=20, mini_batches=8, critic_warmup=False
    )
    summary = bc.pretrain(env, actor, None, cfg, TRAIN_CFG.ppo.gamma, seed=1)
    untrained_mse = bc.action_mse(untrained, held)
    cloned_mse = bc.action_mse(actor, held)
    assert summary["actor_loss"] < summary["actor_loss_first_epoch"]
    assert cloned_mse < 0.5 * untrained_mse, (cloned_mse, untrained_mse)


def test_pretrain_sets_the_std_and_restores_the_schedule(cloned):
    env, actor, _, summary, _, _, steps_before = cloned
    torch.testing.assert_close(
        actor.distribution.std_param.data,
        torch.full((env.num_actions,), TRAIN_CFG.pretrain.std_after),
    )
    assert env.total_env_steps == steps_before
    assert int(env.curriculum.wind_lesson.max()) == 0
    assert summary["critic_loss"] is not None and math.isfinite(summary["critic_loss"])
    assert summary["env_steps"] == 64 * N * TRAIN_CFG.pretrain.rounds


def test_padded_sequences_reproduce_the_rollout_outputs(cloned):
    """Fed as rsl_rl's PPO update feeds it (padded trajectories, masks, per-trajectory hidden
    states), the actor gives the outputs it gives when stepped through the data in a rollout."""
    _, actor, _, _, held, _, _ = cloned
    data = dataclasses.replace(held, dones=held.dones.clone())
    data.dones[[17, 70, 100], [0, 3, 5]] = True  # episode boundaries inside sequences
    length = 64
    starts, rollout, _ = bc._run_through(actor, data, length)
    with torch.no_grad():
        padded = bc._sequence_loss(
            actor,
            bc._columns(data.observations, length),
            bc._columns(data.dones, length),
            starts,
            bc._columns(data.actions, length),
        )
    expected = torch.nn.functional.mse_loss(rollout, data.actions)
    torch.testing.assert_close(padded, expected, rtol=1e-5, atol=1e-7)


def test_discounted_returns_match_a_hand_recursion():
    g = 0.9
    rewards = torch.tensor([[1.0], [2.0], [3.0], [4.0]])
    dones = torch.tensor([[False], [True], [False], [False]])
    time_outs = torch.tensor([[False], [True], [False], [False]])
    values = torch.tensor([[0.5], [10.0], [0.0], [0.0]])
    data = bc.TeacherData(
        torch.zeros(4, 1, 3), torch.zeros(4, 1, 2), dones, rewards, time_outs, torch.zeros(1, 3)
    )
    returns = bc.discounted_returns(data, values, torch.tensor([7.0]), g)
    g3 = 4.0 + g * 7.0
    g2 = 3.0 + g * g3
    g1 = 2.0 + g * 10.0  # ended by a time-out: bootstrapped with V(s_1)
    g0 = 1.0 + g * g1
    np.testing.assert_allclose(returns[:, 0].numpy(), [g0, g1, g2, g3], rtol=1e-6)


# --- config -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "line, value, field",
    [
        ("student_fraction = 0.5 ", "student_fraction = 1.5 ", "student_fraction"),
        ("learning_rate = 2.0e-3 ", "learning_rate = 0.0 ", "learning_rate"),
        ("steps_per_env = 256 ", "steps_per_env = 1000 ", "steps_per_env"),
        ("std_after = 0.3 ", "std_after = -0.3 ", "std_after"),
        ("epochs = 30 ", "epochs = 0 ", "epochs"),
    ],
)
def test_config_rejects_bad_pretrain_values_by_name(tmp_path, line, value, field):
    text = DEFAULT_CONFIG_PATH.read_text()
    assert line in text
    path = tmp_path / "train.toml"
    path.write_text(text.replace(line, value))
    with pytest.raises(ConfigError, match=field):
        load_train_config(path)


# --- ap train ---------------------------------------------------------------------------------


def test_training_with_pretraining_writes_a_checkpoint_that_loads(tmp_path):
    from rl.train import TrainOptions, train

    text = DEFAULT_CONFIG_PATH.read_text()
    for old, new in (
        ("num_mini_batches = 8 ", "num_mini_batches = 2 "),
        ("steps_per_env = 256 ", "steps_per_env = 64 "),
        ("epochs = 30 ", "epochs = 2 "),
    ):
        assert old in text
        text = text.replace(old, new)
    config = tmp_path / "train.toml"
    config.write_text(text)
    threads = torch.get_num_threads()
    try:
        summary = train(
            TrainOptions(
                num_envs=N,
                iterations=1,
                seed=2,
                out_dir=tmp_path / "run",
                config_path=config,
                update_threads=1,
                progress=False,
            )
        )
    finally:
        torch.set_num_threads(threads)
    assert summary["pretrain"]["env_steps"] == 64 * N * TRAIN_CFG.pretrain.rounds
    assert summary["env_steps"] == N * TRAIN_CFG.ppo.num_steps_per_env  # BC is not PPO's
    # ... but the policy's cost counts both, and the time from the start of train()
    total = summary["env_steps"] + summary["pretrain"]["env_steps"]
    meta = json.loads((tmp_path / "run" / "policy" / "policy.json").read_text())
    for record in (summary, meta):
        assert record["env_steps_total"] == total
        assert record["cloning_env_steps"] == summary["pretrain"]["env_steps"]
    elapsed = (
        summary["pretrain"]["collect_s"] + summary["pretrain"]["fit_s"] + summary["wall_time_s"]
    )
    assert meta["wall_time_from_scratch_s"] >= elapsed
    saved = json.loads((tmp_path / "run" / "training_summary.json").read_text())
    assert math.isfinite(saved["pretrain"]["actor_loss"])
    data = checkpoint.read_checkpoint(tmp_path / "run" / "model_0.pt")
    std = data[checkpoint.ACTOR]["distribution.std_param"]
    # One PPO iteration (10 Adam steps of 3e-4) moves the cloned std of 0.3 only a little.
    np.testing.assert_allclose(std.numpy(), TRAIN_CFG.pretrain.std_after, atol=0.02)


def test_cloning_data_cover_every_lesson_when_asked():
    """all_lessons: each environment restarts on a random lesson; its new track's turns stay within
    that lesson's span (numpy on the waypoints), and some exceed the first lesson's +-3 deg."""
    env = AllocatorEnv(16, seed=7, train_config=TRAIN_CFG, flat_water=True)
    bc._restart_on_random_lessons(
        env, bc.make_teacher(env, "pid"), torch.Generator().manual_seed(0)
    )
    lessons = env.curriculum.angle_lesson.numpy()
    assert len(set(lessons.tolist())) > 1
    tracks = env.loop.follower.tracks.double().numpy()
    seg = np.diff(tracks, axis=1)
    heading = np.unwrap(np.arctan2(seg[..., 1], seg[..., 0]), axis=1)
    turns = np.abs(np.diff(heading, axis=1)).max(axis=1)
    spans = np.radians(np.asarray(TRAIN_CFG.curriculum.spawn_angle_span_deg.values))[lessons]
    assert np.all(turns <= spans / 2 + 1e-6)
    assert turns.max() > np.radians(3.0)
    obs = env.get_observations()["policy"]
    torch.testing.assert_close(
        obs, normalised_observation(env.loop.observation(), env.limits, env.env_config.observation)
    )
