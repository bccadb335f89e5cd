"""ML-Agents' linear hyperparameter decay on top of rsl_rl's PPO.

With ``learning_rate_schedule: linear`` (Appendix B) ML-Agents decays the learning rate, the clip
range epsilon and the entropy weight beta linearly in the number of environment steps, from their
configured values to fixed floors (1e-10, 0.1, 1e-5) at ``max_steps``
(``mlagents/trainers/ppo/optimizer_torch.py``, ``ModelUtils.polynomial_decay`` with power 1).
rsl_rl 5.5.1 knows only a fixed or a KL-adaptive learning rate, so :class:`LinearDecayPPO` sets the
three values before every update. It is named in the runner config's ``algorithm.class_name``
(``rl.schedule:LinearDecayPPO``) and otherwise is rsl_rl's PPO unchanged, except that it may run
its update on more torch threads than the rollout: during the update Taichi's pool is idle, while
during the rollout a second torch (OpenMP) thread would compete with it. Beside other busy jobs
the extra update threads stall (each small op waits for a descheduled thread), so ``ap train
--update-threads 1`` there; docs/training.md and docs/results.md give the timings.

It can also hold the actor still for the first ``critic_warmup_iterations`` updates (``[ppo]`` of
the training TOML): the critic of a fresh run is random, so the first advantages are mostly its
error; those updates fit the critic only, and the actor's weights are put back after each.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from rsl_rl.algorithms import PPO

SCHEDULE_STEPS_KEY = "schedule_env_steps"
"""Checkpoint key holding the environment steps the decay has counted (restored on resume)."""


def linear_decay(initial: float, final: float, step: int, max_steps: int) -> float:
    """``initial`` at step 0 falling linearly to ``final`` at ``max_steps``, constant after."""
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    fraction = min(max(step, 0), max_steps) / max_steps
    return (initial - final) * (1.0 - fraction) + final


class LinearDecayPPO(PPO):
    """rsl_rl PPO whose learning rate, clip range and entropy weight decay as in ML-Agents."""

    def __init__(
        self,
        *args: Any,
        linear_decay: bool,
        max_env_steps: int,
        min_learning_rate: float,
        min_clip_param: float,
        min_entropy_coef: float,
        update_threads: int | None = None,
        critic_warmup_iterations: int = 0,
        **kwargs: Any,
    ) -> None:
        """Build rsl_rl's PPO (``*args``, ``**kwargs``) and remember the decay's end points.

        Args:
            linear_decay: decay the three values; ``False`` keeps them constant.
            max_env_steps: environment steps at which the decay reaches its floors.
            min_learning_rate, min_clip_param, min_entropy_coef: the floors.
            update_threads: torch CPU threads for :meth:`update` (restored afterwards, so the
                rollout keeps its own count); ``None``: the current count throughout.
            critic_warmup_iterations: updates, counted from the run's first environment step
                (so a resume continues the count), that leave the actor as it was.
        """
        super().__init__(*args, **kwargs)
        self.linear_decay = linear_decay
        self.max_env_steps = int(max_env_steps)
        self._start = (self.learning_rate, self.clip_param, self.entropy_coef)
        self._floor = (min_learning_rate, min_clip_param, min_entropy_coef)
        if update_threads is not None and update_threads < 1:
            raise ValueError(f"update_threads must be >= 1, got {update_threads}")
        self.update_threads = update_threads
        if critic_warmup_iterations < 0:
            raise ValueError(
                f"critic_warmup_iterations must be >= 0, got {critic_warmup_iterations}"
            )
        self.critic_warmup_iterations = int(critic_warmup_iterations)
        self.env_steps = 0
        """Environment steps collected so far (all environments), as ML-Agents counts them."""

    def set_env_steps(self, env_steps: int) -> None:
        """Set the step count and the learning rate, clip range and entropy weight it implies."""
        self.env_steps = int(env_steps)
        if not self.linear_decay:
            return
        lr, clip, entropy = (
            linear_decay(a, b, self.env_steps, self.max_env_steps)
            for a, b in zip(self._start, self._floor)
        )
        self.learning_rate, self.clip_param, self.entropy_coef = lr, clip, entropy
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def update(self) -> dict[str, float]:
        """Count the rollout just stored, apply the decay, then run rsl_rl's PPO update.

        The update runs on ``update_threads`` torch threads; the caller's count is restored after.
        """
        rollout = self.storage.num_envs * self.storage.num_transitions_per_env * self.gpu_world_size
        warming = self.env_steps < self.critic_warmup_iterations * rollout
        self.set_env_steps(self.env_steps + rollout)
        actor = copy.deepcopy(self.actor.state_dict()) if warming else None
        rollout_threads = torch.get_num_threads()
        if self.update_threads is not None:
            torch.set_num_threads(self.update_threads)
        try:
            return super().update()
        finally:
            torch.set_num_threads(rollout_threads)
            if actor is not None:
                self.actor.load_state_dict(actor)

    def save(self) -> dict:
        """rsl_rl's saved dict plus the decay's step count."""
        saved = super().save()
        saved[SCHEDULE_STEPS_KEY] = self.env_steps
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """rsl_rl's load, then restore the step count (and with it the decayed values)."""
        resumed = super().load(loaded_dict, load_cfg, strict)
        if resumed and SCHEDULE_STEPS_KEY in loaded_dict:
            self.set_env_steps(int(loaded_dict[SCHEDULE_STEPS_KEY]))
        return resumed
