"""The training reward of the thesis, eqs. 3.30-3.36, batched over environments in torch.

    R(t) = R_0 + (1 - tanh(CTE / 5) + 1.5 (a_head - a_headMin) / (1 - a_headMin)
                  + A_a + 10 wp_pass) A_RF                                          (eq. 3.30)

Each term is a named function below with its equation number; :func:`step_reward` adds them up and
returns every term for logging. The cosines (a_head, a_vel, a_path, a_velHead) come from
:func:`autopilot.guidance.path_vectors.alignments`, which defines the vectors they compare. The rewards of the
episode ends of Table 3.1, R_clear (eq. 3.36) among them, are :func:`end_rewards`; the ends
themselves are found by :mod:`autopilot.sim.end_conditions`.

Constants are in :class:`rl.config.RewardConfig`; the thesis gives no a_headMin and no c, so
``rl/train.toml`` chooses and explains them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from autopilot.sim.end_conditions import EndReason
from rl.config import EndRewardConfig, RewardConfig

if TYPE_CHECKING:
    from vessel.config import BoatConfig


@dataclass(frozen=True)
class VesselLimits:
    """The nominal limits of the boat that the reward normalises by."""

    max_angle_rad: float
    """maxRudderAngle of eq. 3.34: the largest angle of one drive either side, rad."""
    max_rpm: float
    """Largest shaft speed of one drive, rpm (the unit of the drive commands)."""
    max_speed_ms: float
    """v_boatMax of eq. 3.35: the calm-water top speed, m/s."""

    @classmethod
    def from_boat(cls, boat: BoatConfig) -> VesselLimits:
        """The limits of ``boat`` (largest over its drives; the Test boat's two are equal)."""
        return cls(
            max_angle_rad=max(d.max_angle_rad for d in boat.drives),
            max_rpm=max(d.max_rpm for d in boat.drives),
            max_speed_ms=boat.top_speed_ms,
        )


@dataclass
class RewardState:
    """What the reward sees of B environments in one step; every field is a (B,) or (B, n) tensor."""

    cte: torch.Tensor
    """(B,) cross-track error, m (signed or not: only |CTE| enters)."""
    sway_speed: torch.Tensor
    """(B,) lateral speed v of the boat, body y, m/s (eq. 3.31)."""
    speed: torch.Tensor
    """(B,) horizontal speed over ground |v_boat|, m/s (eq. 3.35)."""
    a_head: torch.Tensor
    """(B,) cosine heading vs. direction to the heading point (autopilot.guidance.path_vectors)."""
    a_vel: torch.Tensor
    """(B,) cosine velocity vs. direction to the heading point."""
    a_path: torch.Tensor
    """(B,) cosine heading vs. path direction."""
    a_vel_head: torch.Tensor
    """(B,) cosine heading vs. velocity."""
    drive_angle: torch.Tensor
    """(B, n_drives) drive angles, rad."""
    drive_rpm: torch.Tensor
    """(B, n_drives) drive shaft speeds, rpm."""
    waypoint_passed: torch.Tensor
    """(B,) bool, a waypoint was passed in this step (wp_pass)."""


@dataclass
class RewardTerms:
    """Every term of eq. 3.30 for B environments, each (B,), and their total."""

    r0: torch.Tensor
    cte: torch.Tensor
    heading: torch.Tensor
    a_vel: torch.Tensor
    a_path: torch.Tensor
    a_vel_head: torch.Tensor
    a_rudder: torch.Tensor
    a_rpm: torch.Tensor
    a_sum: torch.Tensor
    waypoint: torch.Tensor
    factor: torch.Tensor
    total: torch.Tensor

    def means(self, prefix: str = "/reward/") -> dict[str, torch.Tensor]:
        """Batch means keyed for rsl_rl's ``extras["log"]`` (keys start with ``/``)."""
        return {f"{prefix}{name}": value.float().mean() for name, value in vars(self).items()}


def r0_penalty(sway_speed: torch.Tensor, cfg: RewardConfig) -> torch.Tensor:
    """R_0 = -1/2000 - |v| / 200: punishes every step and sideways motion (eq. 3.31)."""
    return -cfg.step_penalty - cfg.sway_penalty_s_per_m * sway_speed.abs()


def cte_term(cte: torch.Tensor, cfg: RewardConfig) -> torch.Tensor:
    """1 - tanh(|CTE| / 5): 1 on the path, falling to 0 far from it (eq. 3.30)."""
    return 1.0 - torch.tanh(cte.abs() / cfg.cte_scale_m)


def heading_term(a_head: torch.Tensor, cfg: RewardConfig) -> torch.Tensor:
    """1.5 (a_head - a_headMin) / (1 - a_headMin): negative once a_head < a_headMin (eq. 3.30)."""
    return cfg.heading_weight * heading_factor(a_head, cfg)


def heading_factor(a_head: torch.Tensor, cfg: RewardConfig) -> torch.Tensor:
    """(a_head - a_headMin) / (1 - a_headMin), the normalised heading shared by eqs. 3.30, 3.35."""
    return (a_head - cfg.heading_min) / (1.0 - cfg.heading_min)


def parallel_term(difference: torch.Tensor, max_difference: float, c: float) -> torch.Tensor:
    """min(1, c - (c + 1) (difference / max_difference)^3) (eq. 3.34).

    ``max_difference`` is the largest possible difference, where the term is -1; for c > 1 the term
    stays at its maximum 1 while difference / max_difference <= ((c - 1) / (c + 1))^(1/3).
    """
    return torch.clamp_max(c - (c + 1.0) * (difference / max_difference) ** 3, 1.0)


def rudder_term(drive_angle: torch.Tensor, limits: VesselLimits, cfg: RewardConfig) -> torch.Tensor:
    """a_rudder: eq. 3.34 on rudderDiff, the spread of the drive angles (|δ1 - δ2| for two drives),
    over 2 maxRudderAngle, the spread of one drive at +max and the other at -max."""
    spread = drive_angle.amax(dim=-1) - drive_angle.amin(dim=-1)
    return parallel_term(spread, 2.0 * limits.max_angle_rad, cfg.rudder_c)


def rpm_term(drive_rpm: torch.Tensor, limits: VesselLimits, cfg: RewardConfig) -> torch.Tensor:
    """a_rpm: eq. 3.34's concept on the spread of the shaft speeds (|n1 - n2| for two drives).

    The largest spread is max_rpm: drives run ahead only, from 0 to max_rpm
    (:func:`autopilot.control.capability.apply_capability`), just as 2 maxRudderAngle is the angles' range.
    """
    spread = drive_rpm.amax(dim=-1) - drive_rpm.amin(dim=-1)
    return parallel_term(spread, limits.max_rpm, cfg.rpm_c)


def a_sum(
    a_vel: torch.Tensor,
    a_path: torch.Tensor,
    a_vel_head: torch.Tensor,
    a_rudder: torch.Tensor,
    a_rpm: torch.Tensor,
) -> torch.Tensor:
    """A_a = a_vel + a_path + a_velHead + a_rudder + a_rpm (eq. 3.33)."""
    return a_vel + a_path + a_vel_head + a_rudder + a_rpm


def waypoint_term(waypoint_passed: torch.Tensor, cfg: RewardConfig) -> torch.Tensor:
    """10 wp_pass: a bonus in the step a waypoint is passed (eq. 3.30)."""
    return cfg.waypoint_weight * waypoint_passed.to(torch.get_default_dtype())


def reward_factor(
    speed: torch.Tensor,
    a_head: torch.Tensor,
    a_path: torch.Tensor,
    a_rudder: torch.Tensor,
    limits: VesselLimits,
    cfg: RewardConfig,
) -> torch.Tensor:
    """A_RF = min(1, |v_boat| / v_boatMax (a_head - a_headMin) / (1 - a_headMin) a_path
    max(0.15, a_rudder)) K_RF (eq. 3.35).

    As in the thesis, only the speed and a_rudder are made non-negative here; the end conditions keep
    a_head above a_headMin and |a_path| above 0.56 (Table 3.1), so a_path < 0 (heading against
    the path) is the one state in which A_RF can turn negative.
    """
    product = (
        speed.abs()
        / limits.max_speed_ms
        * heading_factor(a_head, cfg)
        * a_path
        * torch.clamp_min(a_rudder, cfg.rudder_factor_floor)
    )
    return torch.clamp_max(product, 1.0) * cfg.reward_factor_k


def step_reward(state: RewardState, limits: VesselLimits, cfg: RewardConfig) -> RewardTerms:
    """R(t) of eq. 3.30 for every environment, with all its terms."""
    a_rudder = rudder_term(state.drive_angle, limits, cfg)
    a_rpm = rpm_term(state.drive_rpm, limits, cfg)
    terms_a = a_sum(state.a_vel, state.a_path, state.a_vel_head, a_rudder, a_rpm)
    r0 = r0_penalty(state.sway_speed, cfg)
    cte = cte_term(state.cte, cfg)
    heading = heading_term(state.a_head, cfg)
    waypoint = waypoint_term(state.waypoint_passed, cfg)
    factor = reward_factor(state.speed, state.a_head, state.a_path, a_rudder, limits, cfg)
    total = r0 + (cte + heading + terms_a + waypoint) * factor  # eq. 3.30
    return RewardTerms(
        r0=r0,
        cte=cte,
        heading=heading,
        a_vel=state.a_vel,
        a_path=state.a_path,
        a_vel_head=state.a_vel_head,
        a_rudder=a_rudder,
        a_rpm=a_rpm,
        a_sum=terms_a,
        waypoint=waypoint,
        factor=factor,
        total=total,
    )


def clear_reward(
    finished: torch.Tensor, step_count: torch.Tensor, max_steps: int | torch.Tensor
) -> torch.Tensor:
    """R_clear = MaxStep / StepCount where the end of the path is reached, else 0 (eq. 3.36)."""
    steps = step_count.to(torch.get_default_dtype()).clamp_min(1.0)
    return torch.where(finished, max_steps / steps, torch.zeros_like(steps))


def end_rewards(
    reason: torch.Tensor,
    step_count: torch.Tensor,
    max_steps: int | torch.Tensor,
    cfg: EndRewardConfig,
) -> torch.Tensor:
    """The Table 3.1 reward of each ending (B,), added to the step reward; 0 where NONE.

    FINISHED earns R_clear = MaxStep / StepCount (eq. 3.36).
    """
    fail = (
        (reason == EndReason.REVERSED)
        | (reason == EndReason.CTE)
        | (reason == EndReason.NOT_AIMING)
        | (reason == EndReason.OFF_DIRECTION)
    )
    reward = clear_reward(reason == EndReason.FINISHED, step_count, max_steps)
    reward = torch.where(fail, torch.full_like(reward, cfg.fail_reward), reward)
    reward = torch.where(reason == EndReason.SUNK, torch.full_like(reward, cfg.sunk_reward), reward)
    return torch.where(
        reason == EndReason.TIMEOUT, torch.full_like(reward, cfg.timeout_reward), reward
    )
