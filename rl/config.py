"""Typed training configuration (``rl/train.toml``) and its mapping onto rsl_rl 5.5.1.

The thesis trained with ML-Agents (Appendix B); ``ap train`` trains with rsl_rl's ``OnPolicyRunner``
and PPO. Every value lives in ``rl/train.toml`` next to the Appendix B key it comes from; the
dataclasses here hold no defaults, so the TOML is the single source of the numbers.
:func:`runner_config` turns a :class:`TrainConfig` into the exact dict ``OnPolicyRunner`` expects
(5.x layout: ``algorithm`` / ``actor`` / ``critic`` with ``class_name`` entries, ``obs_groups``).

ML-Agents -> rsl_rl (what :func:`runner_config` does; details in the TOML comments):

=====================================  ==========================================================
Appendix B (ML-Agents)                 rsl_rl 5.5.1
=====================================  ==========================================================
trainer_type: ppo                      algorithm.class_name = rl.schedule:LinearDecayPPO (a PPO)
learning_rate 3e-4, schedule linear    algorithm.learning_rate; schedule "fixed" and the linear
                                       decay of lr, epsilon and beta done by LinearDecayPPO
epsilon 0.2                            algorithm.clip_param
beta 5e-4                              algorithm.entropy_coef
lambda 0.95                            algorithm.lam
num_epoch 5                            algorithm.num_learning_epochs
buffer_size / batch_size = 40          algorithm.num_mini_batches = [ppo] num_mini_batches (8: fewer,
                                       larger mini-batches, see the TOML)
time_horizon 64 (= sequence_length)    num_steps_per_env (rollout length, also the BPTT window)
gamma 0.995 (extrinsic and curiosity)  algorithm.gamma (rsl_rl has one value head, one gamma)
hidden_units 196, num_layers 3         actor/critic hidden_dims [196, 196, 196], activation swish
memory_size 128                        RNNModel, LSTM rnn_hidden_dim 64 (ML-Agents: h + c = 128)
normalize false                        obs_normalization false
curiosity strength 0.02, enc. 256      algorithm.rnd_cfg (RND: the intrinsic signal rsl_rl has)
max_steps 1e7                          learn(num_learning_iterations) via :func:`num_iterations`
summary_freq, threaded, torch device   no equivalent (rsl_rl logs every iteration; the device is
                                       the OnPolicyRunner argument)
=====================================  ==========================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.control.actions import ACTION_MODES, RESIDUAL
from autopilot.sim.losses import CapabilityRandomConfig
from taichi_ocean.config import load_toml, require

DEFAULT_CONFIG_PATH = Path(__file__).with_name("train.toml")
"""The shipped training configuration."""
CRITIC_GROUP = "critic"
"""The observation group of the privileged critic's extra inputs (:mod:`rl.env`)."""


@dataclass(frozen=True)
class RewardConfig:
    """Constants of the reward function, eqs. 3.30-3.36."""

    step_penalty: float
    """Constant of R_0 punishing every step, reward per step (eq. 3.31: 1/2000)."""
    sway_penalty_s_per_m: float
    """Weight of the lateral speed |v| in R_0, reward per (m/s) (eq. 3.31: 1/200)."""
    cte_scale_m: float
    """CTE scale of the tanh term, m (eq. 3.30: 5)."""
    heading_weight: float
    """Weight of the heading term, dimensionless (eq. 3.30: 1.5)."""
    heading_min: float
    """a_headMin, the cosine below which the heading term turns negative (eq. 3.30; no value in
    the thesis), dimensionless in (-1, 1)."""
    rudder_c: float
    """Constant c of a_rudder, dimensionless (eq. 3.34; no value in the thesis)."""
    rpm_c: float
    """Constant c of a_rpm, dimensionless (eq. 3.34 "the exact same concept"; no value given)."""
    waypoint_weight: float
    """Weight of a waypoint pass, dimensionless (eq. 3.30: 10)."""
    reward_factor_k: float
    """K_RF, scale of the whole bracket, dimensionless (eq. 3.35: 1/700)."""
    rudder_factor_floor: float
    """Lower cap of a_rudder inside A_RF, dimensionless (eq. 3.35: 0.15)."""
    min_speed_for_direction_ms: float
    """Speed over ground below which the velocity has no direction, m/s: a_vel and a_velHead are 0
    there (not in the thesis; guards the cosine of a zero vector)."""

    def __post_init__(self) -> None:
        require(
            -1.0 < self.heading_min < 1.0,
            f"heading_min (a_headMin) must be in (-1, 1), got {self.heading_min}",
        )
        require(self.cte_scale_m > 0.0, f"cte_scale_m must be > 0, got {self.cte_scale_m}")
        require(
            self.rudder_c > -1.0 and self.rpm_c > -1.0,
            f"rudder_c and rpm_c must be > -1 (eq. 3.34 weights c + 1), got "
            f"{self.rudder_c}, {self.rpm_c}",
        )
        require(
            self.reward_factor_k > 0.0,
            f"reward_factor_k (K_RF) must be > 0, got {self.reward_factor_k}",
        )
        require(
            self.min_speed_for_direction_ms >= 0.0,
            f"min_speed_for_direction_ms must be >= 0, got {self.min_speed_for_direction_ms}",
        )


@dataclass(frozen=True)
class LessonsConfig:
    """One ML-Agents ``environment_parameters`` curriculum: lessons advanced by training progress.

    Lesson k (0-based) is active once progress exceeds ``thresholds[k - 1]`` (ML-Agents
    ``completion_criteria`` with ``measure: progress``: ``progress > threshold``); the last lesson
    has no threshold.
    """

    names: tuple[str, ...]
    """Lesson names (Appendix B)."""
    values: tuple[float, ...]
    """Parameter value of each lesson, in the unit the owning field names."""
    thresholds: tuple[float, ...]
    """Completion thresholds of all but the last lesson, training progress in [0, 1], increasing."""

    def __post_init__(self) -> None:
        require(len(self.values) >= 1, "a curriculum needs at least one lesson")
        require(
            len(self.names) == len(self.values),
            f"names and values must have the same length, got {len(self.names)} and "
            f"{len(self.values)}",
        )
        require(
            len(self.thresholds) == len(self.values) - 1,
            f"thresholds must number one less than the lessons ({len(self.values) - 1}), "
            f"got {len(self.thresholds)}",
        )
        require(
            all(0.0 <= t <= 1.0 for t in self.thresholds),
            f"thresholds are training progress and must lie in [0, 1], got {self.thresholds}",
        )
        require(
            all(a < b for a, b in zip(self.thresholds, self.thresholds[1:])),
            f"thresholds must increase strictly, got {self.thresholds}",
        )
        require(
            all(math.isfinite(v) and v >= 0.0 for v in self.values),
            f"lesson values must be finite and >= 0, got {self.values}",
        )


@dataclass(frozen=True)
class PromotionConfig:
    """Optional per-environment promotion by performance, on top of the progress schedule."""

    enabled: bool
    """Promote an environment ahead of the schedule when it keeps finishing its track."""
    finished_streak: int
    """Consecutive finished episodes that promote an environment by one lesson, count."""

    def __post_init__(self) -> None:
        require(
            self.finished_streak >= 1, f"finished_streak must be >= 1, got {self.finished_streak}"
        )


@dataclass(frozen=True)
class CurriculumConfig:
    """The two environment-parameter curricula of Appendix B."""

    max_wind_speed_kn: LessonsConfig
    """``max_wind_speed``: the upper bound of the wind speed V_w(t), knots per lesson."""
    spawn_angle_span_deg: LessonsConfig
    """``spawn_angle_max``: the full span of the waypoint turn q, degrees per lesson (q in ±span/2;
    the last lesson, 60, is eq. 3.29's ±30° and sec. 4.3's "angle span of 60°")."""
    promotion: PromotionConfig
    """Performance-based promotion per environment."""


LEARNING_RATE_SCHEDULES = ("linear", "constant", "adaptive")
"""Values of :attr:`PPOConfig.learning_rate_schedule`."""


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters of Appendix B (ML-Agents ``hyperparameters`` and ``reward_signals``)."""

    learning_rate: float
    """Adam step size at the start, dimensionless (``learning_rate``)."""
    learning_rate_schedule: str
    """``linear``, ``constant`` (``learning_rate_schedule``; linear also decays clip and beta) or
    ``adaptive``: rsl_rl's KL schedule, the learning rate halved or grown by 1.5 each mini-batch to
    keep the policy's KL change near ``desired_kl`` (clip and beta constant)."""
    desired_kl: float
    """Target KL divergence of one update of the ``adaptive`` schedule, nats (rsl_rl's default 0.01)."""
    min_learning_rate: float
    """End value of the linear learning-rate decay (ML-Agents' fixed 1e-10)."""
    clip_param: float
    """PPO clip range epsilon at the start, dimensionless (``epsilon``)."""
    min_clip_param: float
    """End value of the linear epsilon decay (ML-Agents' fixed 0.1)."""
    entropy_coef: float
    """Entropy regularisation beta at the start, dimensionless (``beta``)."""
    min_entropy_coef: float
    """End value of the linear beta decay (ML-Agents' fixed 1e-5)."""
    gamma: float
    """Discount per step, dimensionless (``reward_signals.extrinsic.gamma``)."""
    lam: float
    """GAE lambda, dimensionless (``lambda``)."""
    num_learning_epochs: int
    """Passes over each rollout, count (``num_epoch``)."""
    num_mini_batches: int
    """Optimiser steps per epoch, count (ML-Agents: ``buffer_size / batch_size``; rsl_rl splits the
    environments into this many equal groups)."""
    num_steps_per_env: int
    """Rollout length per environment, steps (``time_horizon``; also ``sequence_length``)."""
    value_loss_coef: float
    """Weight of the value loss, dimensionless (ML-Agents' fixed 0.5)."""
    use_clipped_value_loss: bool
    """Clip the value update by epsilon as ML-Agents does (its trust-region value loss)."""
    max_grad_norm: float
    """Gradient-norm clip, dimensionless (no ML-Agents equivalent; rsl_rl's default)."""
    max_env_steps: int
    """Environment steps of the whole run, count (``max_steps``)."""
    critic_warmup_iterations: int
    """First PPO updates of a run that fit the critic only, the actor held as it was, count (not
    in Appendix B; 0: none)."""

    def __post_init__(self) -> None:
        require(
            self.learning_rate_schedule in LEARNING_RATE_SCHEDULES,
            f"learning_rate_schedule must be one of {', '.join(LEARNING_RATE_SCHEDULES)}, got "
            f"{self.learning_rate_schedule!r}",
        )
        require(
            math.isfinite(self.desired_kl) and self.desired_kl > 0.0,
            f"desired_kl must be > 0, got {self.desired_kl}",
        )
        require(
            0.0 < self.gamma <= 1.0 and 0.0 <= self.lam <= 1.0,
            f"gamma must be in (0, 1] and lam in [0, 1], got {self.gamma}, {self.lam}",
        )
        for name in (
            "num_learning_epochs",
            "num_steps_per_env",
            "max_env_steps",
            "num_mini_batches",
        ):
            require(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        require(
            self.critic_warmup_iterations >= 0,
            f"critic_warmup_iterations must be >= 0, got {self.critic_warmup_iterations}",
        )
        for start, end in (
            ("learning_rate", "min_learning_rate"),
            ("clip_param", "min_clip_param"),
            ("entropy_coef", "min_entropy_coef"),
        ):
            require(
                0.0 <= getattr(self, end) <= getattr(self, start),
                f"need 0 <= {end} <= {start}, got {getattr(self, end)} and {getattr(self, start)}",
            )


OBS_NORMALIZER_EPS = 1e-2
"""eps of rsl_rl's ``EmpiricalNormalization`` as its models build it (the constructor's default,
which no config sets): obs -> (obs - mean) / (std + eps) (-). The export bakes it in."""


@dataclass(frozen=True)
class NetworkConfig:
    """Actor and critic networks (ML-Agents ``network_settings``; both use the same settings)."""

    hidden_dims: tuple[int, ...]
    """MLP widths, units per layer (``hidden_units`` x ``num_layers``)."""
    activation: str
    """rsl_rl activation name; ``swish`` is ML-Agents' Swish (SiLU)."""
    obs_normalization: bool
    """Running-mean observation normalisation (``normalize``)."""
    rnn_type: str
    """``lstm`` (ML-Agents' memory is an LSTM)."""
    rnn_hidden_dim: int
    """LSTM hidden size, units (``memory_size`` / 2: ML-Agents splits its memory into h and c)."""
    rnn_num_layers: int
    """Stacked LSTM layers, count (ML-Agents: 1)."""
    init_std: float
    """Initial action standard deviation of the Gaussian policy, in action units."""
    privileged_critic: bool
    """The critic also sees the environment's ``critic`` group (:data:`rl.env.PRIVILEGED_NAMES`:
    time and waypoints left, largest |CTE|, PID integrator, wind, sea state, capability case),
    which the actor does not (an asymmetric actor-critic)."""

    def __post_init__(self) -> None:
        require(
            len(self.hidden_dims) >= 1 and all(h >= 1 for h in self.hidden_dims),
            f"hidden_dims must list positive widths, got {self.hidden_dims}",
        )
        require(
            self.rnn_type in ("lstm", "gru"),
            f"rnn_type must be 'lstm' or 'gru', got {self.rnn_type!r}",
        )
        require(
            self.rnn_hidden_dim >= 1 and self.rnn_num_layers >= 1,
            "rnn_hidden_dim and rnn_num_layers must be >= 1",
        )
        require(self.init_std > 0.0, f"init_std must be > 0, got {self.init_std}")


@dataclass(frozen=True)
class RndConfig:
    """The intrinsic reward: ML-Agents ``curiosity`` mapped to rsl_rl's random network distillation."""

    weight: float
    """Intrinsic reward weight per environment step, dimensionless (``curiosity.strength``)."""
    num_outputs: int
    """Embedding size of predictor and target, units (``curiosity.encoding_size``)."""
    hidden_dims: tuple[int, ...]
    """Hidden widths of predictor and target, units (ML-Agents: 2 layers of encoding_size, the
    second of which is the embedding layer)."""
    activation: str
    """rsl_rl activation name (``swish``, as ML-Agents' encoders)."""
    learning_rate: float
    """Predictor step size, dimensionless (ML-Agents' curiosity default 3e-4)."""
    state_normalization: bool
    """Normalise the RND input (ML-Agents' curiosity does not)."""
    reward_normalization: bool
    """Normalise the intrinsic reward (ML-Agents' curiosity does not)."""

    def __post_init__(self) -> None:
        require(self.weight >= 0.0, f"weight must be >= 0, got {self.weight}")
        require(self.num_outputs >= 1, f"num_outputs must be >= 1, got {self.num_outputs}")


@dataclass(frozen=True)
class RunnerConfig:
    """OnPolicyRunner settings without an Appendix B counterpart."""

    obs_group: str
    """Name of the observation group the VecEnv returns for actor, critic and RND."""
    save_interval: int
    """Checkpoint every this many iterations, count."""
    logger: str
    """rsl_rl log writer (``tensorboard``)."""
    check_for_nan: bool
    """Let rsl_rl stop on NaN observations or rewards."""
    random_episode_start: bool
    """Start PPO with every environment's episode clock at a random step of its time limit
    (rsl_rl's ``learn(init_at_random_ep_len=True)``), so that the episodes do not all end and
    restart together on the first lessons."""

    def __post_init__(self) -> None:
        require(self.save_interval >= 1, f"save_interval must be >= 1, got {self.save_interval}")
        require(bool(self.obs_group), "obs_group must not be empty")


@dataclass(frozen=True)
class PretrainConfig:
    """Behaviour cloning of a teacher allocator into the actor before PPO (:mod:`rl.pretrain`).

    Not in the thesis (it trains from scratch): PPO starts from a policy that already does what the
    teacher does instead of from a random one (docs/training.md says why).
    """

    enabled: bool
    """Clone the teacher at the start of a fresh ``ap train`` run (never on ``--resume``)."""
    teacher: str
    """Teacher allocator, a name of :func:`autopilot.control.allocator.make_allocator` (``pid``,
    ``pseudoinverse`` or ``damped``)."""
    steps_per_env: int
    """Decisions recorded per environment in each round, count (the teacher data are this times the
    number of environments env-steps; a multiple of ``sequence_length``)."""
    sequence_length: int
    """Length of the sequences the LSTM is fitted on, steps (truncated BPTT window; hidden states
    reset at episode boundaries inside them, as rsl_rl's recurrent mini-batches do)."""
    rounds: int
    """Collect-then-fit rounds, count: round 1 executes the teacher only, later rounds execute the
    student with probability ``student_fraction`` (DAgger); the fit uses all data so far."""
    epochs: int
    """Passes over the data after each round, count."""
    learning_rate: float
    """Adam step size of the actor and critic fit, dimensionless."""
    mini_batches: int
    """Optimiser steps per epoch, count (the sequences are split into this many groups)."""
    action_noise_std: float
    """Std of the Gaussian noise added to the executed teacher action, action units (1 = the full
    step of one decision); the label stays the teacher's clean action."""
    student_fraction: float
    """DAgger beta: probability per decision that the student's action is executed (rounds >= 2),
    in [0, 1]."""
    critic_warmup: bool
    """Also fit the critic's value to the discounted return ([ppo] gamma) of the same rollouts."""
    std_after: float
    """Action std the Gaussian policy gets after cloning, action units (rsl_rl's init_std 1 would
    bury the cloned mean in noise in PPO's first rollouts)."""
    all_lessons: bool
    """Collect on every lesson: each environment restarts on a lesson of both curricula drawn
    uniformly (the curricula's first lessons alone leave the 60 deg tracks and 12 kn winds that
    certification drives outside the data); the schedule is restored after cloning."""

    def __post_init__(self) -> None:
        for name in ("steps_per_env", "sequence_length", "rounds", "epochs", "mini_batches"):
            require(
                getattr(self, name) >= 1,
                f"[pretrain] {name} must be >= 1, got {getattr(self, name)}",
            )
        require(
            self.steps_per_env % self.sequence_length == 0,
            f"[pretrain] steps_per_env ({self.steps_per_env}) must be a multiple of "
            f"sequence_length ({self.sequence_length})",
        )
        require(bool(self.teacher), "[pretrain] teacher must name an allocator")
        require(
            math.isfinite(self.learning_rate) and self.learning_rate > 0.0,
            f"[pretrain] learning_rate must be > 0, got {self.learning_rate}",
        )
        require(
            math.isfinite(self.action_noise_std) and self.action_noise_std >= 0.0,
            f"[pretrain] action_noise_std must be >= 0, got {self.action_noise_std}",
        )
        require(
            0.0 <= self.student_fraction <= 1.0,
            f"[pretrain] student_fraction must be in [0, 1], got {self.student_fraction}",
        )
        require(
            math.isfinite(self.std_after) and self.std_after > 0.0,
            f"[pretrain] std_after must be > 0, got {self.std_after}",
        )


@dataclass(frozen=True)
class EndRewardConfig:
    """The rewards of the episode ends of Table 3.1 (the thresholds are the autopilot's:
    :class:`autopilot.config.EndConditionConfig`)."""

    fail_reward: float
    """Reward of the reversed, CTE, not-aiming and off-direction ends, per episode (-0.005)."""
    sunk_reward: float
    """Reward of sinking, per episode (0)."""
    timeout_reward: float
    """Reward when the step limit ends the episode, per episode (not in Table 3.1)."""

    def __post_init__(self) -> None:
        for name in ("fail_reward", "sunk_reward", "timeout_reward"):
            require(
                math.isfinite(getattr(self, name)),
                f"[end_rewards] {name} must be finite, got {getattr(self, name)}",
            )


@dataclass(frozen=True)
class AlignedRewardConfig:
    """Constants of the certification-aligned reward (:mod:`rl.aligned_reward`)."""

    progress_weight: float
    """w_p: reward per second of progress at v_target along the path, per s."""
    progress_cap: float
    """c_p: velocity made good counted up to this multiple of v_target, both ways (-)."""
    cte_weight: float
    """w_c: reward lost per second at |CTE| = cte_scale_m, per s."""
    cte_scale_m: float
    """s: the CTE scale, m."""
    max_cte_weight: float
    """w_m: reward lost per cte_scale_m by which the episode's largest |CTE| grows (-)."""
    speed_weight: float
    """w_v: reward lost per second at |1 - v / v_target| = 1 (its cap), per s."""
    action_rate_weight: float
    """w_a: reward lost per second when every action swings across its whole range, per s."""
    failure_margin: float
    """P_0: what a failure costs beyond the most the rest of the episode could earn (-)."""
    residual_weight: float
    """w_r: reward lost per second when a residual policy corrects at its full limits, per s
    (``[action] mode = "residual"`` only)."""
    failure_bound: str
    """What the failure penalty is sized to outweigh: ``episode`` (the steps left, for any
    discount) or ``discounted`` (the effective horizon 1 / (1 - gamma) of ``[ppo] gamma``)."""

    def __post_init__(self) -> None:
        for name in (
            "progress_weight",
            "cte_weight",
            "max_cte_weight",
            "speed_weight",
            "action_rate_weight",
            "residual_weight",
        ):
            value = getattr(self, name)
            require(
                math.isfinite(value) and value >= 0.0,
                f"[aligned_reward] {name} must be >= 0, got {value}",
            )
        require(
            self.failure_bound in ("episode", "discounted"),
            f"[aligned_reward] failure_bound must be 'episode' or 'discounted', got "
            f"{self.failure_bound!r}",
        )
        for name in ("progress_cap", "cte_scale_m", "failure_margin"):
            value = getattr(self, name)
            require(
                math.isfinite(value) and value > 0.0,
                f"[aligned_reward] {name} must be > 0, got {value}",
            )


@dataclass(frozen=True)
class ActionConfig:
    """What the policy's actions mean (:mod:`autopilot.control.actions`)."""

    mode: str
    """``increment``: the thesis's per-decision steps of each drive's command (sec. 3.5.3), learnt
    from a clone of ``[pretrain] teacher`` or from scratch; ``residual``: a bounded correction of
    ``teacher``'s command, the teacher itself at zero action (no cloning: ``[pretrain]`` off)."""
    teacher: str
    """The allocator a residual policy corrects, a name of
    :func:`autopilot.control.allocator.make_allocator` (``pid``, ``pseudoinverse``, ``damped``);
    the policy also runs behind its regulator."""
    max_rpm_residual: float
    """Largest rpm correction, rpm (> 0)."""
    max_angle_residual_deg: float
    """Largest angle correction, degrees (> 0)."""
    residual_init_std: float
    """Initial std of the Gaussian residual action, action units (before the tanh)."""

    def __post_init__(self) -> None:
        require(
            self.mode in ACTION_MODES,
            f"[action] mode must be one of {', '.join(ACTION_MODES)}, got {self.mode!r}",
        )
        require(bool(self.teacher), "[action] teacher must name an allocator")
        for name in ("max_rpm_residual", "max_angle_residual_deg", "residual_init_std"):
            value = getattr(self, name)
            require(
                math.isfinite(value) and value > 0.0,
                f"[action] {name} must be > 0, got {value}",
            )

    @property
    def residual(self) -> bool:
        """The policy corrects ``teacher``."""
        return self.mode == RESIDUAL


REWARD_LAWS = ("thesis", "aligned")
"""Values of :attr:`TrainConfig.reward_law`."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything ``ap train`` reads from ``rl/train.toml``."""

    reward_law: str
    """The step and end rewards trained on: ``"thesis"`` (eqs. 3.30-3.36, ``[reward]`` and
    ``[end_rewards]``) or ``"aligned"`` (:mod:`rl.aligned_reward`, ``[aligned_reward]``)."""
    reward: RewardConfig
    aligned_reward: AlignedRewardConfig
    end_rewards: EndRewardConfig
    curriculum: CurriculumConfig
    capability: CapabilityRandomConfig
    action: ActionConfig
    ppo: PPOConfig
    network: NetworkConfig
    rnd: RndConfig
    runner: RunnerConfig
    pretrain: PretrainConfig

    def __post_init__(self) -> None:
        require(
            not (self.aligned_reward.failure_bound == "discounted" and not self.ppo.gamma < 1.0),
            "[aligned_reward] failure_bound = 'discounted' needs [ppo] gamma < 1",
        )
        require(
            self.reward_law in REWARD_LAWS,
            f"reward_law must be one of {', '.join(REWARD_LAWS)}, got {self.reward_law!r}",
        )
        require(
            not (
                self.network.privileged_critic
                and self.pretrain.enabled
                and self.pretrain.critic_warmup
            ),
            "[network] privileged_critic: the cloning's critic warm-up records only the policy's "
            "inputs; set [pretrain] critic_warmup = false (or use [ppo] critic_warmup_iterations)",
        )
        require(
            not (self.action.residual and self.pretrain.enabled),
            "[action] mode 'residual' starts as its teacher and clones nothing: set [pretrain] "
            "enabled = false",
        )

    @property
    def teacher(self) -> str | None:
        """The allocator the policy learns from and runs behind: the residual's, else the cloning
        teacher when cloning is on, else None (a policy from scratch)."""
        if self.action.residual:
            return self.action.teacher
        return self.pretrain.teacher if self.pretrain.enabled else None


def load_train_config(path: str | Path | None = None) -> TrainConfig:
    """Load the training configuration (default: the shipped ``rl/train.toml``)."""
    return load_toml(TrainConfig, DEFAULT_CONFIG_PATH if path is None else path)


def runner_config(
    train_cfg: TrainConfig,
    step_dt: float,
    num_envs: int | None = None,
    update_threads: int | None = None,
) -> dict[str, Any]:
    """The ``train_cfg`` dict for ``rsl_rl.runners.OnPolicyRunner`` (rsl_rl 5.5.1).

    Args:
        train_cfg: the loaded :class:`TrainConfig`.
        step_dt: the environment's control period in s; it must equal the VecEnv's
            ``unwrapped.step_dt``, which rsl_rl multiplies into the RND weight
            (``resolve_rnd_config``). The weight is divided by it here, so the intrinsic reward per
            step carries ML-Agents' curiosity strength.
        num_envs: if given, checked against the recurrent mini-batching: rsl_rl splits the
            environments into ``num_mini_batches`` equal groups and would silently drop a remainder.
        update_threads: torch CPU threads during the PPO update only
            (:class:`rl.schedule.LinearDecayPPO`); ``None`` leaves the caller's thread count.

    Returns:
        A fresh dict (OnPolicyRunner mutates it) with the keys ``num_steps_per_env``,
        ``save_interval``, ``obs_groups``, ``algorithm``, ``actor``, ``critic``, ``logger``,
        ``check_for_nan`` and ``torch_compile_mode``.
    """
    if not (math.isfinite(step_dt) and step_dt > 0.0):
        raise ValueError(f"step_dt must be a positive number of seconds, got {step_dt}")
    ppo, net, rnd, run = train_cfg.ppo, train_cfg.network, train_cfg.rnd, train_cfg.runner
    if num_envs is not None:
        if num_envs < ppo.num_mini_batches or num_envs % ppo.num_mini_batches:
            raise ValueError(
                f"num_envs ({num_envs}) must be a positive multiple of num_mini_batches "
                f"({ppo.num_mini_batches}, [ppo] of the training TOML): rsl_rl's recurrent "
                f"mini-batches split the environments into equal groups"
            )
    if update_threads is not None and update_threads < 1:
        raise ValueError(f"update_threads must be >= 1, got {update_threads}")

    def model(distribution: dict[str, Any] | None) -> dict[str, Any]:
        cfg: dict[str, Any] = {
            "class_name": "RNNModel",
            "hidden_dims": list(net.hidden_dims),
            "activation": net.activation,
            "obs_normalization": net.obs_normalization,
            "rnn_type": net.rnn_type,
            "rnn_hidden_dim": net.rnn_hidden_dim,
            "rnn_num_layers": net.rnn_num_layers,
        }
        if distribution is not None:
            cfg["distribution_cfg"] = distribution
        return cfg

    group = [run.obs_group]
    critic_group = group + ([CRITIC_GROUP] if net.privileged_critic else [])
    init_std = train_cfg.action.residual_init_std if train_cfg.action.residual else net.init_std
    return {
        "num_steps_per_env": ppo.num_steps_per_env,
        "save_interval": run.save_interval,
        "obs_groups": {"actor": list(group), "critic": critic_group, "rnd_state": list(group)},
        "logger": run.logger,
        "check_for_nan": run.check_for_nan,
        "torch_compile_mode": None,
        "algorithm": {
            "class_name": "rl.schedule:LinearDecayPPO",
            "learning_rate": ppo.learning_rate,
            # rsl_rl's own schedules are "adaptive" (KL) or fixed; the linear decay is the class's.
            "schedule": "adaptive" if ppo.learning_rate_schedule == "adaptive" else "fixed",
            "desired_kl": ppo.desired_kl if ppo.learning_rate_schedule == "adaptive" else None,
            "linear_decay": ppo.learning_rate_schedule == "linear",
            "max_env_steps": ppo.max_env_steps,
            "min_learning_rate": ppo.min_learning_rate,
            "min_clip_param": ppo.min_clip_param,
            "min_entropy_coef": ppo.min_entropy_coef,
            "update_threads": update_threads,
            "critic_warmup_iterations": ppo.critic_warmup_iterations,
            "clip_param": ppo.clip_param,
            "entropy_coef": ppo.entropy_coef,
            "gamma": ppo.gamma,
            "lam": ppo.lam,
            "num_learning_epochs": ppo.num_learning_epochs,
            "num_mini_batches": ppo.num_mini_batches,
            "value_loss_coef": ppo.value_loss_coef,
            "use_clipped_value_loss": ppo.use_clipped_value_loss,
            "max_grad_norm": ppo.max_grad_norm,
            "optimizer": "adam",
            # weight 0: no RND networks at all (rsl_rl builds and trains them for any weight)
            "rnd_cfg": None
            if rnd.weight == 0.0
            else {
                "weight": rnd.weight / step_dt,
                "num_outputs": rnd.num_outputs,
                "predictor_hidden_dims": list(rnd.hidden_dims),
                "target_hidden_dims": list(rnd.hidden_dims),
                "activation": rnd.activation,
                "learning_rate": rnd.learning_rate,
                "state_normalization": rnd.state_normalization,
                "reward_normalization": rnd.reward_normalization,
            },
        },
        "actor": model(
            {"class_name": "GaussianDistribution", "init_std": init_std, "std_type": "scalar"}
        ),
        "critic": model(None),
    }


def num_iterations(train_cfg: TrainConfig, num_envs: int) -> int:
    """Learning iterations that cover ``max_env_steps`` (ML-Agents ``max_steps``) with ``num_envs``."""
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    per_iteration = num_envs * train_cfg.ppo.num_steps_per_env
    return -(-train_cfg.ppo.max_env_steps // per_iteration)


def training_progress(env_steps: int, train_cfg: TrainConfig) -> float:
    """ML-Agents' ``progress`` measure: environment steps so far over ``max_steps``, capped at 1."""
    if env_steps < 0:
        raise ValueError(f"env_steps must be >= 0, got {env_steps}")
    return min(1.0, env_steps / train_cfg.ppo.max_env_steps)
