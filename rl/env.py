"""The rsl_rl 5.x VecEnv of ``ap train``: thousands of boats learning the control allocation.

One environment is one boat on its own random 40-waypoint track (sec. 3.4.5), steered by the CTE
PID regulator (sec. 3.3.1) whose output u the policy turns into per-drive commands (Fig. 3.2). The
plant is :class:`autopilot.sim.closed_loop.ClosedLoop`, the loop certification runs too, with the
commands supplied from outside: all environments step in the same fused simulator launch, and
observations, rewards and dones stay torch tensors on the simulation device.

Decision rate: one decision per closed-loop control period, ``VesselSim.step()`` = 5 physics steps
of 0.01 s = 0.05 s (``vessel/boats/sim.toml``): certification calls an allocator at exactly this
period, so the trained policy runs at the rate it learned. Per decision:

1. the actions move each drive's command (:mod:`autopilot.control.actions`, sec. 3.5.3), or, with
   ``[action] mode = "residual"``, correct the teacher allocator's command for the observation the
   policy decided on; capability-clamped;
2. the loop simulates one control period and checks the Table 3.1 end conditions;
3. the reward of the training TOML's ``reward_law``: eqs. 3.30-3.35 (:mod:`rl.reward`) plus the
   Table 3.1 end rewards (eq. 3.36), or the certification-aligned reward (:mod:`rl.aligned_reward`);
4. ended environments are reset (sec. 3.5.5); the PID gives the next u; observations are built.

Observations (:func:`autopilot.control.allocator.normalised_observation`, names in
:func:`autopilot.control.allocator.observation_names`): sec. 3.5.2's ``[u/30°, rpm_1/3500, angle_1/30°,
rpm_2/3500, angle_2/30°]``, the capability block ``[cap_rpm_1, cap_angle_1, cap_rpm_2, cap_angle_2]``
(sec. 3.3), and what sec. 3.5.2 leaves out: per drive the gap between the steering demand (the
``damped`` allocator's yaw-damped u with its path feed-forward, ``[observation] gap_*``) and its
angle in slew steps of one decision (clamped to +-1), the boat's own motion
``[yaw_rate / full-lock turn rate, sway / full-lock sway, speed / target speed]`` and the path
ahead ``[turn at the next waypoint, turn at the one after, distance to the next]`` (scales and
the reason for each input in ``[observation]`` of ``rl/env.toml``). Training targets the top speed
(certify drives at v_target = max speed), so the speed ratio is the fraction of top speed reached;
a lower target at drive time lies outside what the policy saw.

The critic may also see what the policy cannot (``[network] privileged_critic``, the ``critic``
group, :data:`PRIVILEGED_NAMES`): the time left and the episode's largest |CTE| (the aligned
failure penalty depends on both), the waypoints left, the PID integrator, the wind (speed, and its
direction relative to the heading), the sea state and the capability case.

Randomisation at every reset, per environment, from one seeded CPU generator: the track (turn span
of the angle curriculum), the spawn heading (uniform, so every relative wind and wave angle
occurs), V_w(0) and its cap (the wind curriculum, Appendix B), the sea state and the boat's offset
in it, and a capability case (healthy or L1-L5 on a random drive, ``[capability]`` of
``rl/train.toml``).

The reset (sec. 3.5.5, :meth:`ClosedLoop.reset`): the boat at the start of its new track moving
forward, drives at 2000 rpm and straight, PID integral and derivative memory cleared, new wind.

The regulator (:func:`training_regulator`) is the teacher's (the cloned or the corrected one,
:attr:`rl.config.TrainConfig.teacher`): the policy learns behind the teacher's PID, and the exported
policy records those gains, so that it runs behind them too
(:meth:`autopilot.control.allocators.learned.LearnedAllocator.regulator`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict import TensorDict

from autopilot.config import AutopilotConfig, load_autopilot_config
from autopilot.control.actions import ActionMapping, ResidualMapping
from autopilot.control.allocator import ObservationScales, make_allocator, normalised_observation
from autopilot.guidance.path_vectors import alignments, heading_vector
from autopilot.guidance.track import generate_tracks
from autopilot.sim import end_conditions as ends
from autopilot.sim.closed_loop import ClosedLoop
from autopilot.sim.losses import CAPABILITY_CASES, HEALTHY, random_capability
from rl import aligned_reward
from rl.config import CRITIC_GROUP, TrainConfig, load_train_config, training_progress
from rl.curriculum import Curriculum
from rl.reward import RewardState, VesselLimits, end_rewards, step_reward
from taichi_ocean.config import load_toml
from taichi_ocean.runtime import ensure_init
from taichi_ocean.units import deg_to_rad, knots_to_ms
from vessel.config import BoatConfig, load_boat_config
from vessel.panelling import simulation_hull
from vessel.sim_config import load_sim_config

try:
    from rsl_rl.env import VecEnv
except ImportError:  # pragma: no cover - only without the training dependencies
    VecEnv = object

DEFAULT_CONFIG_PATH = Path(__file__).with_name("env.toml")
"""The shipped environment configuration."""

OBS_GROUP = "policy"
"""The observation group name (``[runner] obs_group`` of ``rl/train.toml``)."""
PRIVILEGED_NAMES = (
    "time_left/max_episode",
    "max_abs_cte/cte_end",
    "waypoints_left/num_waypoints",
    "ki_integral/output_limit",
    "wind_speed/max_wind_lesson",
    "cos(wind_direction-heading)",
    "sin(wind_direction-heading)",
    "sea_state/last_sea_state",
    *(f"case_{name}" for name in CAPABILITY_CASES),
)
"""The columns of the ``critic`` group, each a fraction or a cosine in [-1, 1]."""


@dataclass(frozen=True)
class SeaConfig:
    """The FFT sea states the environments share."""

    size_m: float
    """Side of the periodic tile, m."""
    resolution: int
    """Grid points per side, a power of two."""
    wind_speeds_kn: tuple[float, ...]
    """Wind speed of each sea state, kn, increasing."""
    seed: int
    """Seed of the random wave phases."""

    def __post_init__(self) -> None:
        if not self.wind_speeds_kn or any(
            b <= a for a, b in zip(self.wind_speeds_kn, self.wind_speeds_kn[1:])
        ):
            raise ValueError(
                f"wind_speeds_kn must be a non-empty increasing list, got {self.wind_speeds_kn}"
            )


@dataclass(frozen=True)
class EnvConfig:
    """How the training environment runs (``rl/env.toml``)."""

    max_episode_s: float
    """Episode time limit, s (ML-Agents MaxStep is this over the decision period)."""
    reset_rpm: float
    """Drive shaft speed at the respawn, rpm (sec. 3.5.5: 2000)."""
    spawn_speed_kn: float
    """Forward speed at the respawn, kn."""
    initial_wind_fraction: tuple[float, float]
    """Range of V_w(0) as a fraction of the environment's max wind lesson, dimensionless."""
    regulator_phase: str
    """``train`` or ``run``: which derivative gain the PID uses (sec. 3.3.1, 6.2)."""
    sea: SeaConfig
    """The shared sea states."""
    observation: ObservationScales
    """Scales of the policy's boat-motion inputs (recorded in every exported policy)."""

    def __post_init__(self) -> None:
        if not self.max_episode_s > 0.0:
            raise ValueError(f"max_episode_s must be > 0, got {self.max_episode_s}")
        lo, hi = self.initial_wind_fraction
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(
                f"initial_wind_fraction must satisfy 0 <= lo <= hi <= 1, got "
                f"{self.initial_wind_fraction}"
            )
        if self.reset_rpm < 0.0 or self.spawn_speed_kn < 0.0:
            raise ValueError("reset_rpm and spawn_speed_kn must be >= 0")


def load_env_config(path: str | Path | None = None) -> EnvConfig:
    """Load the environment configuration (default: the shipped ``rl/env.toml``)."""
    return load_toml(EnvConfig, DEFAULT_CONFIG_PATH if path is None else path)


def training_regulator(
    train_config: TrainConfig, boat: BoatConfig, shipped: AutopilotConfig
) -> AutopilotConfig:
    """``shipped`` with the PID the policy trains behind: its teacher's
    (:attr:`rl.config.TrainConfig.teacher`, :meth:`autopilot.control.allocator.Allocator.regulator`),
    else (a policy from scratch) unchanged.

    A clone learns the teacher's actions behind the teacher's PID, and a residual corrects the
    teacher's commands; behind other gains the same actions would steer another loop.
    """
    if train_config.teacher is None:
        return shipped
    teacher = make_allocator(train_config.teacher, boat)
    return dataclasses.replace(shipped, pid=teacher.regulator(shipped.pid))


class AllocatorEnv(VecEnv):
    """rsl_rl VecEnv: ``num_envs`` boats, each a control-allocation episode on a random track.

    Args:
        num_envs: environments (boats) stepped together.
        seed: seeds the tracks, spawn headings, winds, capability draws and the simulator.
        train_config: reward, end conditions, curricula, capability mix (default ``rl/train.toml``).
        env_config: episode limit, reset, seas (default ``rl/env.toml``).
        boat: the boat (default: the shipped Test boat).
        autopilot_config: track generator, CTE blend, PID (default ``autopilot/autopilot.toml``);
            the PID's gains become the teacher's (:func:`training_regulator`).
        sim_config: simulator settings (default ``vessel/boats/sim.toml``).
        flat_water: calm water instead of the FFT seas (tests).
    """

    def __init__(
        self,
        num_envs: int,
        seed: int = 0,
        train_config: TrainConfig | None = None,
        env_config: EnvConfig | None = None,
        boat: BoatConfig | None = None,
        autopilot_config: AutopilotConfig | None = None,
        sim_config=None,
        flat_water: bool = False,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        ensure_init()
        self.num_envs = int(num_envs)
        self.train_config = train_config or load_train_config()
        self.env_config = env_config or load_env_config()
        self.boat = boat or load_boat_config()
        self.autopilot_config = training_regulator(
            self.train_config, self.boat, autopilot_config or load_autopilot_config()
        )
        """Track generator, CTE blend and the PID of :func:`training_regulator`."""
        self.generator = torch.Generator(device="cpu").manual_seed(int(seed))

        ecfg = self.env_config
        water, self._sea_winds_ms = self._make_water(flat_water)
        sim_config = sim_config or load_sim_config()
        hull, self.hull_note = simulation_hull(self.boat, sim_config.panelling)
        """Which hull mesh runs and why (``vessel.panelling.simulation_hull``), or None."""
        self.loop = ClosedLoop(
            self.num_envs,
            self.autopilot_config.end,
            boat=self.boat,
            sim_config=sim_config,
            hull=hull,
            water=water,
            allocator=None,
            autopilot_config=self.autopilot_config,
            pid_phase=ecfg.regulator_phase,
            seed=int(seed),
        )
        self.sim = self.loop.sim
        self.device = self.loop.device
        self.step_dt = self.loop.dt
        """Decision period, s (rsl_rl reads ``unwrapped.step_dt`` for the RND weight)."""
        self.max_episode_length = int(round(ecfg.max_episode_s / self.step_dt))
        self.actions: ActionMapping | ResidualMapping = ActionMapping.from_boat(
            self.boat, self.step_dt, self.device
        )
        self.teacher = None
        """The allocator a residual policy corrects (``[action] mode = "residual"``), else None."""
        action = self.train_config.action
        if action.residual:
            self.actions = ResidualMapping(
                self.actions.limits,
                action.max_rpm_residual,
                deg_to_rad(action.max_angle_residual_deg),
            )
            self.teacher = make_allocator(
                action.teacher, self.boat, device=self.device, num_boats=self.num_envs
            )
        self.num_actions = self.actions.num_actions
        self.limits = self.actions.limits
        self.reward_limits = VesselLimits.from_boat(self.boat)
        self.curriculum = Curriculum(self.train_config.curriculum, self.num_envs, self.device)
        self.cfg = {
            "env": asdict(ecfg),
            "train": asdict(self.train_config),
            "decision_period_s": self.step_dt,
            "boat": self.boat.name,
            "hull": self.hull_note or str(self.boat.hull_mesh_path),
        }
        """Plain-dict configuration, stored by rsl_rl's logger."""

        n, dev = self.num_envs, self.device
        self.total_env_steps = 0
        """Environment steps of all environments so far: training progress (set on resume)."""
        self.world_size = 1
        """Processes training together (rl.distributed): each steps as many environments as this
        one, so the curricula advance on ``world_size`` times this process's steps."""
        self.command = torch.zeros(n, self.limits.n_drives, 2, device=dev)
        """(num_envs, n_drives, 2) the commands the actions move, (rpm, rad)."""
        self.case = torch.zeros(n, dtype=torch.long, device=dev)
        """(num_envs,) capability case index (CAPABILITY_CASES order) of each episode."""
        self.previous_action = torch.zeros(n, self.num_actions, device=dev)
        """(num_envs, num_actions) the last action of each episode (the aligned reward's rate)."""
        self.max_cte = torch.zeros(n, device=dev)
        """(num_envs,) the largest |CTE| of each episode so far, m (the aligned reward)."""
        self.teacher_command = torch.zeros_like(self.command)
        """(num_envs, n_drives, 2) the residual teacher's command for the last observation."""
        self.sea = torch.zeros(n, dtype=torch.long, device=dev)
        """(num_envs,) the sea state each episode rides (index into ``[sea] wind_speeds_kn``)."""
        self._max_wind_ms = knots_to_ms(max(self.train_config.curriculum.max_wind_speed_kn.values))
        self.reset_envs(torch.ones(n, dtype=torch.bool, device=dev))
        self._obs = self._observe()

    # --- rsl_rl contract ---------------------------------------------------------------------

    @property
    def unwrapped(self) -> AllocatorEnv:
        """This environment (rsl_rl reads ``env.unwrapped.step_dt``)."""
        return self

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """(num_envs,) int64 decisions taken in the running episodes (the loop's step count)."""
        return self.loop.step_count

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.loop.step_count.copy_(value)

    def get_observations(self) -> TensorDict:
        """TensorDict {"policy": (num_envs, 7 + 5 n_drives)}, with ``"critic"`` (num_envs,
        len(PRIVILEGED_NAMES)) for a privileged critic: the observation of the last step."""
        return self._obs

    def step(self, actions: torch.Tensor):
        """Apply ``actions`` (num_envs, 2 n_drives) for one decision period.

        Returns:
            ``(obs, rewards, dones, extras)``: rewards (num_envs,) float, dones (num_envs,) bool
            (every ending, time limits included), extras ``time_outs`` (bool, the step limit:
            bootstrapped by PPO) and ``log`` (batch means of every reward term, lessons, endings).
        """
        base = self.teacher_command if self.teacher is not None else self.command
        self.command = self.actions.apply(base, actions.to(self.device), self.sim.capability)
        info = self.loop.step(self.command)
        if self.train_config.reward_law == "aligned":
            rewards, log = self._aligned_rewards(info, actions.to(self.device))
        else:
            rewards, log = self._thesis_rewards(info)
        dones = info.ended
        reason = info.reason
        log.update(self._end_log(reason, dones))

        self.total_env_steps += self.num_envs * self.world_size
        progress = training_progress(self.total_env_steps, self.train_config)
        self.curriculum.update(progress, dones, reason == ends.EndReason.FINISHED)
        log["/curriculum/wind_lesson"] = self.curriculum.wind_lesson.float().mean()
        log["/curriculum/angle_lesson"] = self.curriculum.angle_lesson.float().mean()
        self.reset_envs(dones)
        self._obs = self._observe()
        extras = {"time_outs": ends.time_outs(reason), "log": log}
        return self._obs, rewards, dones, extras

    def _thesis_rewards(self, info) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Eq. 3.30's step reward plus the Table 3.1 end rewards (eq. 3.36), and their log."""
        state = self.sim.state
        pos = state.position[:, :2]
        align = alignments(
            pos,
            heading_vector(state.heading),
            state.velocity[:, :2],
            *self.loop.follower.waypoints(),
            self.train_config.reward.min_speed_for_direction_ms,
        )
        terms = step_reward(
            RewardState(
                cte=info.cte,
                sway_speed=state.sway,
                speed=state.speed_over_ground,
                a_head=align.a_head,
                a_vel=align.a_vel,
                a_path=align.a_path,
                a_vel_head=align.a_vel_head,
                drive_angle=state.drives[..., 1],
                drive_rpm=state.drives[..., 0],
                waypoint_passed=info.passed,
            ),
            self.reward_limits,
            self.train_config.reward,
        )
        rewards = terms.total + end_rewards(
            info.reason,
            self.loop.step_count,
            self.max_episode_length,
            self.train_config.end_rewards,
        )
        self._track_max_cte(info)
        return rewards, terms.means()

    def _track_max_cte(self, info) -> None:
        """Fold this step's |CTE| (up to the CTE end condition) into each episode's largest."""
        limit = self.autopilot_config.end.max_cte_m
        self.max_cte = torch.maximum(self.max_cte, info.cte.abs().clamp_max(limit))

    def _aligned_rewards(
        self, info, actions: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The certification-aligned step and end rewards (:mod:`rl.aligned_reward`), and their
        log; updates each episode's largest |CTE| and last action."""
        state, cfg = self.sim.state, self.train_config.aligned_reward
        max_cte = self.autopilot_config.end.max_cte_m
        behind, ahead, _ = self.loop.follower.waypoints()
        segment = ahead - behind
        tangent = segment / segment.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        terms = aligned_reward.step_reward(
            aligned_reward.AlignedRewardState(
                progress_ms=(state.velocity[:, :2] * tangent).sum(dim=-1),
                speed_ms=state.speed_over_ground,
                target_speed_ms=self.loop.target_speed,
                cte_m=info.cte,
                max_cte_before_m=self.max_cte,
                action=actions,
                previous_action=self.previous_action,
                residual=self.actions.residual(actions).flatten(1)
                if self.teacher is not None
                else None,
            ),
            self.step_dt,
            cfg,
            max_cte,
        )
        self._track_max_cte(info)
        self.previous_action = actions.detach().clone()
        rewards = terms.total + aligned_reward.end_rewards(
            info.reason,
            self.loop.step_count,
            self.max_cte,
            self.max_episode_length,
            self.step_dt,
            cfg,
            max_cte,
            self.train_config.ppo.gamma,
        )
        return rewards, terms.means()

    # --- resets ------------------------------------------------------------------------------

    def restart(self) -> None:
        """Reset every environment on its curriculum lessons and rebuild the observation, as
        :meth:`step` does after its resets (behaviour cloning restarts the episodes with it)."""
        self.reset_envs(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        self._obs = self._observe()

    def reset_envs(self, mask: torch.Tensor) -> None:
        """Reset the environments where ``mask`` (num_envs,) is true (sec. 3.5.5); others untouched."""
        index = torch.nonzero(mask).flatten()
        k = int(index.numel())
        if k == 0:
            return
        gen, dev, ecfg = self.generator, self.device, self.env_config
        heading = torch.rand(k, generator=gen, dtype=torch.float64) * 2.0 * math.pi
        span = self.curriculum.angle_span_rad()[index].cpu().double()
        tracks = generate_tracks(
            k,
            gen,
            self.autopilot_config.track,
            start_heading_rad=heading,
            angle_span_rad=span,
            device=dev,
        )
        max_wind = self.curriculum.max_wind_speed_ms()[index].cpu()
        lo, hi = ecfg.initial_wind_fraction
        wind0 = max_wind * (lo + (hi - lo) * torch.rand(k, generator=gen))
        capability, case = random_capability(
            k, self.limits.n_drives, gen, self.train_config.capability
        )
        # The sea state: the largest wind not above V_w(0), the lowest one below it.
        sea = (torch.bucketize(wind0, self._sea_winds_ms, right=True) - 1).clamp(min=0)
        # Every boat spawns at the origin: a random offset in the tile gives each its own waves.
        offset = torch.rand(k, 2, generator=gen) * self._sea_size_m
        self.loop.reset(
            mask,
            tracks,
            target_speed_ms=self.boat.top_speed_ms,
            max_time_s=ecfg.max_episode_s,
            capability=capability.to(dev),
            initial_speed_ms=knots_to_ms(ecfg.spawn_speed_kn),
            initial_rpm=ecfg.reset_rpm,
            wind_initial_ms=wind0.to(dev),
            wind_max_ms=max_wind.to(dev),
            wind_direction_rad=self._sea_directions[sea].to(dev),
            sea_index=sea.numpy(),
            sea_offset=offset.numpy(),
        )
        self.command[index] = self.sim.state.drives[index]
        if self.teacher is not None:
            self.teacher.reset(mask)
        self.case[index] = case.to(dev)
        self.sea[index] = sea.to(dev)
        self.previous_action[index] = 0.0
        self.max_cte[index] = 0.0

    # --- helpers -----------------------------------------------------------------------------

    def _observe(self) -> TensorDict:
        """Advance the PID (the next u), build the normalised observation and, for a residual
        policy, the teacher's command on the same observation."""
        seen = self.loop.observe()
        if self.teacher is not None:
            self.teacher_command = self.teacher(seen)
        groups = {OBS_GROUP: normalised_observation(seen, self.limits, self.env_config.observation)}
        if self.train_config.network.privileged_critic:  # its wind read is a copy: only if read
            groups[CRITIC_GROUP] = self._privileged()
        return TensorDict(groups, batch_size=[self.num_envs], device=self.device)

    def _privileged(self) -> torch.Tensor:
        """(num_envs, len(PRIVILEGED_NAMES)) the critic's extra inputs, in PRIVILEGED_NAMES order."""
        loop, dev = self.loop, self.device
        steps = loop.step_count.float()
        time_left = (1.0 - steps / self.max_episode_length).clamp(0.0, 1.0)
        max_cte = self.max_cte / self.autopilot_config.end.max_cte_m
        follower = loop.follower
        waypoints_left = (follower.num_waypoints - follower.index).float() / follower.num_waypoints
        pid = loop.pid
        integral = (pid.ki * pid.integral / pid.limit).float()
        columns = [time_left, max_cte, waypoints_left, integral]
        if self.sim.wind is not None:
            x = self.sim.wind.state.to_torch(device=dev)  # (B, 4): eq. 3.13's x_1..x_4
            cap = self.sim.wind.max_speed.to_torch(device=dev)
            speed = torch.minimum((x[:, 0] + x[:, 1]).clamp_min(0.0), cap)
            relative = x[:, 2] + x[:, 3] - self.sim.state.heading
            columns += [speed / self._max_wind_ms, torch.cos(relative), torch.sin(relative)]
        else:
            columns += [torch.zeros(self.num_envs, device=dev)] * 3
        last_sea = max(len(self._sea_winds_ms) - 1, 1)
        columns.append(self.sea.float() / last_sea)
        cases = torch.nn.functional.one_hot(self.case, len(CAPABILITY_CASES)).float()
        return torch.cat([torch.stack(columns, dim=-1), cases], dim=-1)

    def _make_water(self, flat: bool):
        """The shared FFT seas of ``[sea]`` (or calm water) and their wind speeds (m/s, CPU).

        Every sea's waves run toward +x and its environments' wind blows the same way; the random
        spawn heading provides all relative angles.
        """
        if flat:
            from taichi_ocean.ocean import FlatWater

            self._sea_directions = torch.zeros(1)
            self._sea_size_m = 0.0
            return FlatWater(), torch.zeros(1)
        from taichi_ocean.ocean import SeaStates

        sea = self.env_config.sea
        winds = [knots_to_ms(v) for v in sea.wind_speeds_kn]
        self._sea_directions = torch.zeros(len(winds))
        self._sea_size_m = sea.size_m
        water = SeaStates(
            sea.size_m, sea.resolution, winds, self._sea_directions.numpy(), seed=sea.seed
        )
        return water, torch.tensor(winds, dtype=torch.float32)

    def _end_log(self, reason: torch.Tensor, dones: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-step fractions of environments ending for each reason, and the capability mix."""
        counts = torch.bincount(reason, minlength=len(ends.EndReason)).float() / self.num_envs
        log = {
            f"/end/{r.name.lower()}": counts[r]
            for r in ends.EndReason
            if r is not ends.EndReason.NONE
        }
        log["/end/episodes"] = dones.float().mean()
        log["/capability/healthy_fraction"] = (
            (self.case == list(CAPABILITY_CASES).index(HEALTHY)).float().mean()
        )
        return log
