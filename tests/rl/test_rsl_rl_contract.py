"""De-risking rsl_rl 5.5.1: OnPolicyRunner with our runner_config (LSTM + RND) on a toy VecEnv.

The toy is a 1-D point steered to zero (torch only). The test runs two learning iterations, writes
checkpoints, reloads them through the safe loader, exports the policy to TorchScript and ONNX and
checks that both exports reproduce the live policy's actions step by step, recurrent state included.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
import torch
from rsl_rl.algorithms import PPO
from rsl_rl.env import VecEnv
from rsl_rl.models import RNNModel
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from rl import checkpoint
from rl.config import load_train_config, num_iterations, runner_config, training_progress
from rl.schedule import LinearDecayPPO, linear_decay

NUM_ENVS = 8
STEPS = 2 * 64 * NUM_ENVS  # two iterations of num_steps_per_env = 64


class PointEnv(VecEnv):
    """x' = x + dt a; reward -x^2; an episode lasts ``max_episode_length`` steps (a time-out)."""

    def __init__(self, num_envs: int, seed: int, device: str = "cpu"):
        self.num_envs = num_envs
        self.num_actions = 1
        self.max_episode_length = 32
        self.step_dt = 0.1
        """Control period in s; rsl_rl's resolve_rnd_config reads it as ``unwrapped.step_dt``."""
        self.device = device
        self.cfg = {"toy": "point"}
        self.generator = torch.Generator(device=device).manual_seed(seed)
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.x = self._draw(num_envs)

    @property
    def unwrapped(self) -> PointEnv:
        return self

    def _draw(self, n: int) -> torch.Tensor:
        return torch.rand(n, generator=self.generator, device=self.device) * 2.0 - 1.0

    def get_observations(self) -> TensorDict:
        return TensorDict(
            {"policy": self.x.unsqueeze(-1)}, batch_size=[self.num_envs], device=self.device
        )

    def step(self, actions: torch.Tensor):
        self.x = self.x + self.step_dt * actions[:, 0].clamp(-1.0, 1.0)
        rewards = -(self.x**2)
        self.episode_length_buf += 1
        timeout = self.episode_length_buf >= self.max_episode_length
        if timeout.any():
            self.x = torch.where(timeout, self._draw(self.num_envs), self.x)
            self.episode_length_buf = torch.where(timeout, 0, self.episode_length_buf)
        extras = {"time_outs": timeout, "log": {"/toy/mean_abs_x": self.x.abs().mean()}}
        return self.get_observations(), rewards, timeout, extras


def _train_cfg():
    cfg = load_train_config()
    # 8 environments in two mini-batches of 4 (the shipped 8 would leave one environment each).
    return dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, num_mini_batches=2))


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    # Networks this small gain nothing from threads; on a shared 2-core machine two torch threads
    # made the two iterations ~20x slower than one.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def trained(tmp_path_factory, one_thread):
    torch.manual_seed(0)
    log_dir = tmp_path_factory.mktemp("run")
    env = PointEnv(NUM_ENVS, seed=1)
    cfg = _train_cfg()
    runner = OnPolicyRunner(
        env, runner_config(cfg, env.step_dt, NUM_ENVS), log_dir=str(log_dir), device="cpu"
    )
    runner.learn(num_learning_iterations=2)
    return runner, env, cfg, log_dir


def test_runner_builds_our_networks(trained):
    runner, env, cfg, _ = trained
    alg = runner.alg
    assert isinstance(alg, LinearDecayPPO)
    actor = alg.get_policy()
    assert isinstance(actor, RNNModel) and isinstance(actor.rnn.rnn, torch.nn.LSTM)
    assert actor.rnn.rnn.hidden_size == cfg.network.rnn_hidden_dim == 64
    widths = [m.out_features for m in actor.mlp if isinstance(m, torch.nn.Linear)]
    assert widths == [196, 196, 196, env.num_actions]
    assert isinstance(actor.mlp[1], torch.nn.SiLU)  # ML-Agents' Swish
    assert alg.rnd is not None
    # rsl_rl multiplies the weight by step_dt; runner_config divided it out: 0.02 per step
    assert alg.rnd.initial_weight == pytest.approx(cfg.rnd.weight)
    assert (alg.gamma, alg.lam, alg.num_learning_epochs, alg.num_mini_batches) == (
        0.995,
        0.95,
        5,
        2,
    )


def test_linear_decay_follows_the_env_steps(trained):
    runner, _, cfg, _ = trained
    alg = runner.alg
    assert alg.env_steps == STEPS
    frac = STEPS / cfg.ppo.max_env_steps  # ML-Agents' polynomial_decay, power 1
    # rl/train.toml fine-tunes the clone at 1e-5 (Appendix B: 3e-4, from scratch)
    assert alg.learning_rate == pytest.approx((1e-5 - 1e-10) * (1 - frac) + 1e-10, rel=1e-12)
    assert alg.clip_param == pytest.approx((0.2 - 0.1) * (1 - frac) + 0.1, rel=1e-12)
    assert alg.entropy_coef == pytest.approx((5e-4 - 1e-5) * (1 - frac) + 1e-5, rel=1e-12)
    assert all(g["lr"] == alg.learning_rate for g in alg.optimizer.param_groups)
    assert linear_decay(1.0, 0.5, 3 * cfg.ppo.max_env_steps, cfg.ppo.max_env_steps) == 0.5


def test_checkpoints_reload_through_the_safe_loader(trained):
    runner, _, cfg, log_dir = trained
    saved = sorted(p.name for p in log_dir.glob("model_*.pt"))
    assert saved == ["model_0.pt", "model_1.pt"]
    env = PointEnv(NUM_ENVS, seed=2)
    fresh = OnPolicyRunner(
        env, runner_config(cfg, env.step_dt, NUM_ENVS), log_dir=None, device="cpu"
    )
    # Whatever plain entries this rsl_rl release writes beyond the keys checkpoint knows (5.5.2:
    # rnd_update_counter) are kept, with a warning naming them, and restored by PPO.load.
    written = torch.load(log_dir / "model_1.pt", weights_only=True)
    extra = sorted(set(written) - checkpoint.KNOWN_KEYS)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        checkpoint.load_runner(fresh, log_dir / "model_1.pt")
    said = [str(w.message) for w in caught if issubclass(w.category, checkpoint.CheckpointWarning)]
    assert bool(said) == bool(extra) and all(name in said[0] for name in extra)
    assert fresh.current_learning_iteration == 1
    if "rnd_update_counter" in written:
        assert fresh.alg.rnd.update_counter == runner.alg.rnd.update_counter > 0
    assert fresh.alg.env_steps == STEPS and fresh.alg.learning_rate == runner.alg.learning_rate
    for ours, theirs in (
        (fresh.alg.get_policy(), runner.alg.get_policy()),
        (fresh.alg._raw_critic, runner.alg._raw_critic),
        (fresh.alg.rnd, runner.alg.rnd),
    ):
        for (name, a), (_, b) in zip(ours.state_dict().items(), theirs.state_dict().items()):
            torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)


def _live_actions(runner: OnPolicyRunner, obs: torch.Tensor) -> np.ndarray:
    policy = runner.get_inference_policy(device="cpu")
    policy.reset()  # zero recurrent state, batch of one boat
    out = []
    with torch.inference_mode():
        for o in obs:
            out.append(policy(TensorDict({"policy": o[None]}, batch_size=[1])).numpy()[0])
    return np.array(out)


def test_exports_reproduce_the_live_recurrent_policy(trained, tmp_path):
    import onnxruntime as ort

    runner, _, cfg, _ = trained
    runner.export_policy_to_jit(str(tmp_path), "policy.pt")
    runner.export_policy_to_onnx(str(tmp_path), "policy.onnx")
    obs = torch.linspace(-1.0, 1.0, 12).reshape(12, 1)
    live = _live_actions(runner, obs)

    jit = torch.jit.load(str(tmp_path / "policy.pt"))
    jit.reset()
    jit_actions = np.array([jit(o[None]).detach().numpy()[0] for o in obs])
    np.testing.assert_allclose(jit_actions, live, rtol=1e-5, atol=1e-6)

    session = ort.InferenceSession(str(tmp_path / "policy.onnx"))
    assert [i.name for i in session.get_inputs()] == ["obs", "h_in", "c_in"]
    h = np.zeros((cfg.network.rnn_num_layers, 1, cfg.network.rnn_hidden_dim), np.float32)
    c = np.zeros_like(h)
    onnx_actions, stateless = [], []
    for o in obs.numpy():
        action, h, c = session.run(None, {"obs": o[None], "h_in": h, "c_in": c})
        onnx_actions.append(action[0])
        zeros = np.zeros_like(h)
        stateless.append(session.run(None, {"obs": o[None], "h_in": zeros, "c_in": zeros})[0][0])
    np.testing.assert_allclose(np.array(onnx_actions), live, rtol=1e-5, atol=1e-6)
    # The state matters: dropping it changes the actions after the first step.
    assert not np.allclose(np.array(stateless)[1:], live[1:], rtol=1e-5, atol=1e-6)


def test_iteration_and_progress_helpers():
    cfg = load_train_config()
    assert num_iterations(cfg, 160) == -(-10_000_000 // (160 * 64))
    assert training_progress(2_500_000, cfg) == 0.25
    assert training_progress(20_000_000, cfg) == 1.0


def test_runner_config_rejects_bad_env_counts_and_periods():
    cfg = load_train_config()
    with pytest.raises(ValueError, match="multiple of num_mini_batches"):
        runner_config(cfg, 0.1, num_envs=100)
    with pytest.raises(ValueError, match="step_dt"):
        runner_config(cfg, 0.0)
    with pytest.raises(ValueError, match="update_threads"):
        runner_config(cfg, 0.1, update_threads=0)
    assert runner_config(cfg, 0.1, num_envs=160)["algorithm"]["num_mini_batches"] == 8


def test_the_update_runs_on_its_own_threads_and_restores_the_rollouts(trained):
    """LinearDecayPPO.update switches torch to update_threads and back, also if the update fails."""
    runner, _, _, _ = trained
    alg = runner.alg
    seen = []
    original = PPO.update

    def spy(self):
        seen.append(torch.get_num_threads())
        raise RuntimeError("stop here")

    steps = alg.env_steps
    alg.update_threads = 2
    try:
        PPO.update = spy
        with pytest.raises(RuntimeError, match="stop here"):
            alg.update()
    finally:
        PPO.update = original
        alg.update_threads = None
        alg.set_env_steps(steps)  # leave the shared fixture as it was
    assert seen == [2] and torch.get_num_threads() == 1  # the one_thread fixture's count


def _weights(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def test_critic_warmup_holds_the_actor_and_the_adaptive_schedule_follows_the_kl(tmp_path):
    """critic_warmup_iterations = 1: the first update changes only the critic, the second both.
    The "adaptive" schedule is rsl_rl's KL rule (lr x 1.5 below desired_kl / 2, / 1.5 above 2
    desired_kl), and an RND weight of 0 builds no RND."""
    cfg = _train_cfg()
    cfg = dataclasses.replace(
        cfg,
        ppo=dataclasses.replace(
            cfg.ppo,
            critic_warmup_iterations=1,
            learning_rate=1e-4,
            learning_rate_schedule="adaptive",
            desired_kl=0.01,
        ),
        rnd=dataclasses.replace(cfg.rnd, weight=0.0),
    )
    torch.manual_seed(0)
    env = PointEnv(NUM_ENVS, seed=1)
    runner = OnPolicyRunner(
        env, runner_config(cfg, env.step_dt, NUM_ENVS), log_dir=str(tmp_path), device="cpu"
    )
    alg = runner.alg
    assert alg.rnd is None and alg.schedule == "adaptive" and alg.desired_kl == 0.01
    actor, critic = _weights(alg.actor), _weights(alg.critic)

    def changed(before, module):
        return {k for k, v in _weights(module).items() if not torch.equal(v, before[k])}

    runner.learn(num_learning_iterations=1)
    assert changed(actor, alg.actor) == set()
    assert changed(critic, alg.critic)
    # The KL rule moved the rate by factors of 1.5 only (10 mini-batch steps).
    steps = np.log(alg.learning_rate / 1e-4) / np.log(1.5)
    assert abs(steps - round(steps)) < 1e-9 and alg.learning_rate != 1e-4
    runner.learn(num_learning_iterations=1)
    assert changed(actor, alg.actor)


class PrivilegedPointEnv(PointEnv):
    """PointEnv whose critic group also holds the time left in the episode."""

    def get_observations(self) -> TensorDict:
        obs = super().get_observations()
        left = 1.0 - self.episode_length_buf.float() / self.max_episode_length
        obs["critic"] = left.unsqueeze(-1)
        return obs


def test_the_privileged_critic_reads_the_critic_group_and_the_actor_does_not(tmp_path):
    from rl.config import TrainConfig
    from taichi_ocean.config import ConfigError, from_dict

    cfg = _train_cfg()
    cfg = dataclasses.replace(
        cfg,
        network=dataclasses.replace(cfg.network, privileged_critic=True),
        pretrain=dataclasses.replace(cfg.pretrain, critic_warmup=False),
    )
    groups = runner_config(cfg, 0.1, NUM_ENVS)["obs_groups"]
    assert groups["actor"] == ["policy"] and groups["critic"] == ["policy", "critic"]
    env = PrivilegedPointEnv(NUM_ENVS, seed=1)
    runner = OnPolicyRunner(
        env, runner_config(cfg, env.step_dt, NUM_ENVS), log_dir=str(tmp_path), device="cpu"
    )
    assert runner.alg.critic.rnn.rnn.input_size == 2 and runner.alg.actor.rnn.rnn.input_size == 1
    runner.learn(num_learning_iterations=1)
    table = dataclasses.asdict(cfg)
    table["pretrain"]["critic_warmup"] = True
    with pytest.raises(ConfigError, match="privileged_critic"):
        from_dict(TrainConfig, table)
