"""A training reward aligned with the certification (``reward_law = "aligned"`` in the training TOML).

The certification scores a run by its cross-track error and its speed against v_target (eq. 5.1)
and counts a failed run as lost. This reward pays for the same things, each per control period dt
so that its sum over an episode does not depend on the decision rate:

    r = dt (w_p clip(VMG, +-c_p v_target) / v_target - w_c |CTE| / s
            - w_v min(|1 - v / v_target|, 1) - w_a mean((a - a_prev)^2) / 4
            - w_r mean(rho^2))
        - w_m max(0, |CTE| - max|CTE|_before) / s

VMG is the velocity made good along the current path segment, s the CTE scale, and the last term
charges every metre by which the episode's largest |CTE| grows (it sums to at most
w_m CTE_end / s over an episode: the run ends at CTE_end). Actions lie in [-1, 1], so the action
rate term lies in [0, 1]. rho is a residual policy's correction over its limit, tanh(a) in (-1, 1)
(:class:`autopilot.control.actions.ResidualMapping`; zero for the thesis's increments): what it
costs to depart from the teacher.

A failure (Table 3.1's reversed, CTE, not aiming, off direction, and sinking) costs

    P(t) = P_0 + w_m (CTE_end - max|CTE|) / s + (T - t) (E + B),

with E and B the largest gain and the largest loss one step can make (:func:`step_bounds`),
T - t the steps left before the time limit and max|CTE| the episode's so far: the growth the run
has not yet been charged for. So a failure costs more than the rest of the episode could earn,
and for any discount in (0, 1] continuing (to the time limit, or to a later failure) returns at
least as much as failing now (``tests/rl/test_aligned_reward.py``; docs/training.md gives the
argument). Finishing and the
time limit cost nothing: progress has paid for the track already.

That penalty grows with the steps left (933 at the start of a 3000-step episode, against per-step
rewards of ~0.05), so its variance buries the shaping in PPO's value targets. For the discount
gamma < 1 that training uses, ``failure_bound = "discounted"`` replaces T - t by 1 / (1 - gamma)
(the effective horizon, 200 steps at 0.995):

    P = P_0 + w_m (CTE_end - max|CTE|) / s + (E + B) / (1 - gamma),

which no longer depends on t. With it, for that gamma, continuing returns at least -P (a step loses
at most B + w_m g_i / s, and sum_i gamma^i B <= B / (1 - gamma)) and the discounted rest of an
episode earns at most E / (1 - gamma) < P: the same two guarantees for the return PPO maximises,
not for every discount.

The thesis reward (eqs. 3.30-3.36, :mod:`rl.reward`) stays the other named law.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from autopilot.sim.end_conditions import EndReason
from rl.config import AlignedRewardConfig
from rl.reward import RewardTerms

FAILURES = (
    EndReason.REVERSED,
    EndReason.CTE,
    EndReason.NOT_AIMING,
    EndReason.OFF_DIRECTION,
    EndReason.SUNK,
)
"""The ends that are failures of the run."""
EPISODE = "episode"
"""``failure_bound``: the penalty covers the rest of the episode, for any discount."""
DISCOUNTED = "discounted"
"""``failure_bound``: the penalty covers the effective horizon of the training discount."""
FAILURE_BOUNDS = (EPISODE, DISCOUNTED)
ACTION_RANGE = 2.0
"""Width of the action interval [-1, 1]: the largest change of one action in one step."""


@dataclass
class AlignedRewardState:
    """What the aligned reward sees of B environments in one step; (B,) or (B, n) tensors, SI."""

    progress_ms: torch.Tensor
    """(B,) velocity made good along the current path segment, m/s."""
    speed_ms: torch.Tensor
    """(B,) speed over ground, m/s."""
    target_speed_ms: torch.Tensor
    """(B,) v_target, m/s (> 0)."""
    cte_m: torch.Tensor
    """(B,) cross-track error after the step, m."""
    max_cte_before_m: torch.Tensor
    """(B,) largest |CTE| of the episode before this step, m."""
    action: torch.Tensor
    """(B, n) the policy's action of this step, in [-1, 1]."""
    previous_action: torch.Tensor
    """(B, n) its action of the step before (zeros at the episode's start)."""
    residual: torch.Tensor | None = None
    """(B, n) a residual policy's correction over its limit, in (-1, 1); None: no residual."""


@dataclass
class AlignedRewardTerms:
    """Every term of the aligned reward for B environments, each (B,), and their total."""

    progress: torch.Tensor
    cte: torch.Tensor
    speed: torch.Tensor
    action_rate: torch.Tensor
    residual: torch.Tensor
    max_cte_growth: torch.Tensor
    total: torch.Tensor

    means = RewardTerms.means  # batch means of every field, keyed for rsl_rl's log


def step_reward(
    state: AlignedRewardState, dt: float, cfg: AlignedRewardConfig, max_cte_m: float
) -> AlignedRewardTerms:
    """The aligned reward of one control period of ``dt`` s (module doc), with its terms.

    ``max_cte_m`` is the end condition's |CTE| (the run ends beyond it): the CTE terms count at
    most that much, and the actions count inside [-1, 1], so :func:`step_bounds` holds.
    """
    v_target = state.target_speed_ms
    cap = cfg.progress_cap * v_target
    made_good = torch.maximum(torch.minimum(state.progress_ms, cap), -cap)
    progress = dt * cfg.progress_weight * made_good / v_target
    off_path = state.cte_m.abs().clamp_max(max_cte_m)
    cte = -dt * cfg.cte_weight * off_path / cfg.cte_scale_m
    speed_error = (1.0 - state.speed_ms / v_target).abs().clamp_max(1.0)
    speed = -dt * cfg.speed_weight * speed_error
    change = (state.action.clamp(-1.0, 1.0) - state.previous_action.clamp(-1.0, 1.0)) / ACTION_RANGE
    action_rate = -dt * cfg.action_rate_weight * (change * change).mean(dim=-1)
    if state.residual is None:
        residual = torch.zeros_like(action_rate)
    else:
        rho = state.residual.clamp(-1.0, 1.0)
        residual = -dt * cfg.residual_weight * (rho * rho).mean(dim=-1)
    growth = (off_path - state.max_cte_before_m).clamp_min(0.0)
    max_cte_growth = -cfg.max_cte_weight * growth / cfg.cte_scale_m
    total = progress + cte + speed + action_rate + residual + max_cte_growth
    return AlignedRewardTerms(progress, cte, speed, action_rate, residual, max_cte_growth, total)


def step_bounds(dt: float, cfg: AlignedRewardConfig, max_cte_m: float) -> tuple[float, float]:
    """(E, B): the most one step can gain (progress at its cap) and lose (every per-dt penalty
    at its worst, |CTE| at the end condition ``max_cte_m``), both >= 0; the max-|CTE| growth is
    bounded per episode instead (module doc)."""
    gain = dt * cfg.progress_weight * cfg.progress_cap
    loss = dt * (
        cfg.progress_weight * cfg.progress_cap  # progress is capped both ways: |VMG| <= cap
        + cfg.cte_weight * max_cte_m / cfg.cte_scale_m
        + cfg.speed_weight
        + cfg.action_rate_weight
        + cfg.residual_weight
    )
    return gain, loss


def failure_penalty(
    steps_left: torch.Tensor,
    episode_max_cte_m: torch.Tensor,
    dt: float,
    cfg: AlignedRewardConfig,
    max_cte_m: float,
    gamma: float | None = None,
) -> torch.Tensor:
    """P(t) = P_0 + w_m (CTE_end - max|CTE|) / s + (T - t) (E + B) for ``steps_left`` = T - t
    and the episode's largest |CTE| so far ``episode_max_cte_m`` (module doc); with
    ``failure_bound = "discounted"``, 1 / (1 - ``gamma``) in place of T - t.

    Raises:
        ValueError: the discounted bound without a discount in (0, 1).
    """
    gain, loss = step_bounds(dt, cfg, max_cte_m)
    uncharged = max_cte_m - episode_max_cte_m.to(torch.float64).clamp(0.0, max_cte_m)
    left = steps_left.to(torch.float64).clamp_min(0.0)
    if cfg.failure_bound == DISCOUNTED:
        if gamma is None or not 0.0 < gamma < 1.0:
            raise ValueError(
                f"the discounted failure bound needs a discount in (0, 1), got {gamma}"
            )
        left = torch.full_like(left, 1.0 / (1.0 - gamma))
    penalty = cfg.failure_margin + cfg.max_cte_weight * uncharged / cfg.cte_scale_m
    return penalty + left * (gain + loss)


def end_rewards(
    reason: torch.Tensor,
    step_count: torch.Tensor,
    episode_max_cte_m: torch.Tensor,
    max_steps: int,
    dt: float,
    cfg: AlignedRewardConfig,
    max_cte_m: float,
    gamma: float | None = None,
) -> torch.Tensor:
    """(B,) the reward of each ending, in the dtype of ``episode_max_cte_m``: -P(t) for a
    failure, 0 otherwise (and where NONE); ``gamma`` is the training discount (the discounted
    bound's)."""
    failed = torch.zeros_like(reason, dtype=torch.bool)
    for end in FAILURES:
        failed |= reason == end
    penalty = failure_penalty(max_steps - step_count, episode_max_cte_m, dt, cfg, max_cte_m, gamma)
    reward = torch.where(failed, -penalty, torch.zeros_like(penalty))
    return reward.to(episode_max_cte_m.dtype)
