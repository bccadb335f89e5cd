"""The batched closed loop: simulator + track follower + PID + allocator + end conditions + metrics.

One :class:`ClosedLoop` drives B boats of :class:`vessel.sim.VesselSim` along their own tracks, the
loop of thesis Fig. 3.2 for every boat at once::

    CTE (eqs. 3.1-3.4) -> PID (sec. 3.3.1) -> u -> control allocator -> drive commands -> physics

Certification (:mod:`certify.runner`), the RL environment and the simulated boat share it:

* commands come from an :class:`autopilot.control.allocator.Allocator` (``step()``) or from outside
  (``step(commands)``; the RL policy's actions). :meth:`observe` gives what an allocator sees
  (it advances the PID: call it once per control period, which ``step()`` does for you);
* :meth:`reset` restarts any subset of boats on new tracks, winds, sea states and capability blocks
  without touching the others (RL episodes, or refilling the slots of a certification batch);
* the end conditions of Table 3.1 (:mod:`autopilot.sim.end_conditions`) are checked after every
  control step; a boat whose run ends is frozen (its metrics stop, its drives are commanded to
  zero) until it is reset, and the step reports the reason once;
* per-run metrics accumulate on the device: time, distance driven, mean speed, mean and max |CTE|,
  waypoints passed, end reason (Table 4.1's columns).

Everything lives in tensors on the simulator's device; nothing in :meth:`step` copies to the host.

Control period: one ``VesselSim.step()`` (``sim.config.step_s``: ``substeps`` physics steps of
``dt_s`` fused in one kernel launch) per decision, so the controller runs at a fixed rate as the
thesis agent does, and the physics sub-steps inside the kernel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from autopilot.config import AutopilotConfig, EndConditionConfig, load_autopilot_config
from autopilot.control.allocator import Allocator, AllocatorObservation, make_allocator
from autopilot.control.pid import BatchedPid
from autopilot.guidance.cte import TrackFollower
from autopilot.guidance.path_vectors import alignments, heading_vector, track_frame_x
from autopilot.sim.end_conditions import EndReason, EndState, end_reasons
from vessel.config import BoatConfig, load_boat_config
from vessel.hull import HullMesh
from vessel.sim import VesselSim
from vessel.sim_config import SimConfig


class StepInfo(NamedTuple):
    """What :meth:`ClosedLoop.step` reports, each of shape (B,)."""

    cte: torch.Tensor
    """Signed CTE after the step, m (positive: boat to port of the path)."""
    passed: torch.Tensor
    """True where a waypoint was passed in this step (and the run was active)."""
    reason: torch.Tensor
    """int64 :class:`EndReason` of the runs that ended in this step, NONE elsewhere."""
    ended: torch.Tensor
    """True where a run ended in this step."""


@dataclass
class RunMetrics:
    """Per-run metrics of B boats (tensors on the device), frozen when a run ends (Table 4.1)."""

    time_s: torch.Tensor
    """(B,) simulated time of the run so far, s."""
    distance_m: torch.Tensor
    """(B,) distance driven over ground, m."""
    speed_mean_ms: torch.Tensor
    """(B,) mean speed over ground (distance / time), m/s."""
    cte_mean_m: torch.Tensor
    """(B,) mean |CTE| over the control steps, m."""
    cte_max_m: torch.Tensor
    """(B,) max |CTE|, m."""
    waypoints_passed: torch.Tensor
    """(B,) int64 waypoints passed."""
    reason: torch.Tensor
    """(B,) int64 :class:`EndReason` (NONE while the run goes on)."""
    active: torch.Tensor
    """(B,) bool, True while the run goes on."""


def _rows(
    value, k: int, shape: tuple[int, ...], device, dtype=torch.float32, name: str = "value"
) -> torch.Tensor:
    """A scalar or per-boat value as a (k, *shape) tensor on ``device``."""
    t = torch.as_tensor(value, dtype=dtype, device=device)
    if t.ndim == 0:
        return t.expand(k, *shape).clone()
    if tuple(t.shape) != (k, *shape):
        raise ValueError(
            f"{name} must be a scalar or have shape {(k, *shape)}, got {tuple(t.shape)}"
        )
    return t


class ClosedLoop:
    """B boats under autopilot control on their own tracks, stepped together.

    Args:
        num_boats: B (>= 1).
        end_config: the Table 3.1 thresholds (``autopilot.config.load_autopilot_config().end``).
        boat: the boat type (default: the shipped Test boat).
        sim_config: simulator settings; its ``step_s`` is the control period.
        hull: the hull mesh to simulate (default: the one ``boat`` names).
        water: the ocean (``SeaStates``; default calm water), as for :class:`VesselSim`.
        allocator: an :class:`Allocator` for B boats, a registry name or policy path for
            :func:`make_allocator`, or ``None`` when the commands always come from outside.
        autopilot_config: track follower and PID settings (default: the shipped TOML); the PID
            is the allocator's :meth:`~autopilot.control.allocator.Allocator.regulator` of them.
        pid_phase: ``"run"`` (Kd = 15, sec. 6.2: certification, drive loop) or ``"train"`` (Kd = 10).
        wind: simulate the wind (False: no wind loads).
        seed: seeds the simulator's wind processes and default ocean offsets.

    Every boat starts inactive: :meth:`reset` it onto a track first.
    """

    def __init__(
        self,
        num_boats: int,
        end_config: EndConditionConfig,
        *,
        boat: BoatConfig | None = None,
        sim_config: SimConfig | None = None,
        hull: HullMesh | None = None,
        water=None,
        allocator: Allocator | str | None = "pid",
        autopilot_config: AutopilotConfig | None = None,
        pid_phase: str = "run",
        wind: bool = True,
        seed: int = 0,
    ) -> None:
        self.boat = boat if boat is not None else load_boat_config()
        self.sim = VesselSim(
            num_boats, boat=self.boat, sim=sim_config, hull=hull, water=water, wind=wind, seed=seed
        )
        self.num_boats = self.sim.num_boats
        self.device = self.sim.device
        self.dt = self.sim.config.step_s
        """Control period, s: one simulator step per decision."""
        self.end_config = end_config
        self.config = autopilot_config or load_autopilot_config()
        if isinstance(allocator, (str, bytes)) or hasattr(allocator, "__fspath__"):
            allocator = make_allocator(
                allocator, self.boat, device=self.device, num_boats=self.num_boats
            )
        if allocator is not None and allocator.num_boats != self.num_boats:
            raise ValueError(
                f"the allocator is built for {allocator.num_boats} boats, the loop has "
                f"{self.num_boats}"
            )
        self.allocator = allocator
        self.pid_config = (
            allocator.regulator(self.config.pid) if allocator is not None else self.config.pid
        )
        """The PID gains the loop runs: the allocator's (:meth:`Allocator.regulator`)."""
        self.pid = BatchedPid(self.num_boats, self.pid_config, phase=pid_phase, device=self.device)
        self.follower = TrackFollower(self._placeholder_tracks(), self.config.cte.blend_fraction)
        self.sea_index = np.zeros(self.num_boats, dtype=np.int32)
        """(B,) sea state of each boat (host copy of what the simulator samples)."""
        self.sea_offset = np.zeros((self.num_boats, 2), dtype=np.float32)
        """(B, 2) offset of each boat in its sea state, m."""

        b, dev = self.num_boats, self.device
        self.target_speed = torch.zeros(b, device=dev)
        """(B,) speed to hold, m/s."""
        self.max_steps = torch.ones(b, dtype=torch.int64, device=dev)
        """(B,) control steps after which a run times out."""
        self.start_xy = torch.zeros(b, 2, device=dev)
        """(B, 2) spawn point: origin of the track frame of Table 3.1's boat_x, m."""
        self.start_dir = torch.zeros(b, 2, device=dev)
        """(B, 2) unit direction of the first track segment (x axis of the track frame)."""
        self.u = torch.zeros(b, device=dev)
        """(B,) last regulator output, rad (u > 0 turns to starboard)."""
        self.cte = torch.zeros(b, device=dev)
        """(B,) signed CTE after the last step, m."""
        self.step_count = torch.zeros(b, dtype=torch.int64, device=dev)
        self.active = torch.zeros(b, dtype=torch.bool, device=dev)
        self.reason = torch.zeros(b, dtype=torch.int64, device=dev)
        self._distance = torch.zeros(b, dtype=torch.float64, device=dev)
        self._cte_sum = torch.zeros(b, dtype=torch.float64, device=dev)
        self._cte_max = torch.zeros(b, device=dev)
        self._waypoints = torch.zeros(b, dtype=torch.int64, device=dev)
        self._last_xy = torch.zeros(b, 2, device=dev)

    def _placeholder_tracks(self) -> torch.Tensor:
        """Straight tracks along +x for the not yet reset boats (they are inactive)."""
        n = self.config.track.num_waypoints
        x = self.config.track.distance_min_m * torch.arange(1, n + 1, dtype=torch.float32)
        track = torch.stack((x, torch.zeros_like(x)), dim=-1)
        return track.expand(self.num_boats, n, 2).to(self.device).clone()

    # --- reset -------------------------------------------------------------------------------

    def reset(
        self,
        mask: torch.Tensor,
        tracks: torch.Tensor,
        *,
        target_speed_ms,
        max_time_s,
        capability: torch.Tensor | None = None,
        initial_speed_ms=None,
        initial_rpm=0.0,
        wind_initial_ms=None,
        wind_max_ms=float("inf"),
        wind_direction_rad=None,
        sea_index=None,
        sea_offset=None,
        run_keys=None,
    ) -> None:
        """Start new runs on the boats selected by ``mask`` (B,) bool; the others are untouched.

        Each selected boat is put on its track's first segment line, ``start_ahead_m[0]`` behind
        the first waypoint, heading along it (sec. 3.4.5: the first two waypoints lie straight
        ahead), at rest heave/trim, with the PID, allocator, follower and metrics cleared.

        Args:
            mask: (B,) bool.
            tracks: (K, N, 2) world ENU waypoints of the K = mask.sum() new runs, m.
            target_speed_ms: scalar or (K,), speed to hold, m/s.
            max_time_s: scalar or (K,), simulated time after which a run times out, s.
            capability: (K, n_drives, 2) capability blocks (fractions of max rpm and angle);
                default all healthy.
            initial_speed_ms: scalar or (K,) initial surge speed, m/s; default the target speed.
            initial_rpm: scalar or (K,) initial shaft speed of every drive, rpm (clamped to the
                capability; thesis sec. 3.5.5 respawns at 2000 rpm).
            wind_initial_ms: scalar or (K,) V_w(0) = x_1(0) + x_2(0), m/s (default the config's).
            wind_max_ms: scalar or (K,) cap on V_w(t), m/s (thesis ch. 4 disturbance levels).
            wind_direction_rad: scalar or (K,) direction the wind blows toward (rad, ENU);
                default drawn per boat from the simulator's seed.
            sea_index: (K,) sea state of each run (default 0); sea_offset: (K, 2) m (default 0).
            run_keys: (K,) integers in [0, 2^31), e.g. run indices: each run's wind and gust
                noise is keyed by (seed, key, draw counter), so it does not depend on the slot
                or on the runs before it there; default: keyed by slot, the counter running on.
        """
        if mask.shape != (self.num_boats,) or mask.dtype != torch.bool:
            raise ValueError(f"mask must be a bool tensor of shape ({self.num_boats},)")
        mask = mask.to(self.device)
        index = torch.nonzero(mask).flatten()
        k = int(index.numel())
        if k == 0:
            return
        tracks = torch.as_tensor(tracks, dtype=torch.float32).to(self.device)
        if tracks.ndim != 3 or tracks.shape[0] != k:
            raise ValueError(
                f"tracks must have shape ({k}, N, 2) for the {k} reset boats, got "
                f"{tuple(tracks.shape)}"
            )
        dev, nd = self.device, self.sim.num_drives
        first = tracks[:, 1] - tracks[:, 0]
        direction = first / torch.linalg.vector_norm(first, dim=-1, keepdim=True)
        start = tracks[:, 0] - self.config.track.start_ahead_m[0] * direction
        heading = torch.atan2(direction[:, 1], direction[:, 0])

        target = _rows(target_speed_ms, k, (), dev, name="target_speed_ms")
        v0 = (
            target
            if initial_speed_ms is None
            else _rows(initial_speed_ms, k, (), dev, name="initial_speed_ms")
        )
        cap = (
            torch.ones(k, nd, 2, device=dev)
            if capability is None
            else _rows(capability, k, (nd, 2), dev, name="capability")
        )
        max_rpm = torch.tensor([d.max_rpm for d in self.boat.drives], device=dev)
        rpm0 = torch.minimum(
            _rows(initial_rpm, k, (), dev, name="initial_rpm")[:, None], cap[..., 0] * max_rpm
        )
        drives = torch.stack((rpm0, torch.zeros_like(rpm0)), dim=-1)
        velocity = torch.zeros(k, 3, device=dev)
        velocity[:, 0] = v0
        direction_w = (
            None
            if wind_direction_rad is None
            else _rows(wind_direction_rad, k, (), dev, name="wind_direction_rad")
        )
        self.sim.reset(
            index,
            position=start,
            heading=heading,
            velocity_body=velocity,
            drives=drives,
            wind_direction_rad=direction_w,
            wind_keys=run_keys,
        )
        self.sim.capability[index] = cap
        if self.sim.wind is not None:
            self._reset_wind(mask, index, wind_initial_ms, wind_max_ms, direction_w)
        if sea_index is not None or sea_offset is not None:
            rows = index.cpu().numpy()
            if sea_index is not None:
                self.sea_index[rows] = np.asarray(sea_index, dtype=np.int32).reshape(k)
            if sea_offset is not None:
                self.sea_offset[rows] = np.asarray(sea_offset, dtype=np.float32).reshape(k, 2)
            self.sim.assign_seas(self.sea_index, self.sea_offset)

        self.follower.reset(mask, tracks)
        self.pid.reset(mask)
        if self.allocator is not None:
            self.allocator.reset(mask)
        self.target_speed[index] = target
        steps = torch.ceil(_rows(max_time_s, k, (), dev, torch.float64, "max_time_s") / self.dt)
        self.max_steps[index] = steps.to(torch.int64).clamp_min(1)
        self.start_xy[index] = start
        self.start_dir[index] = direction
        self.step_count[index] = 0
        self.active[index] = True
        self.reason[index] = int(EndReason.NONE)
        self._distance[index] = 0.0
        self._cte_sum[index] = 0.0
        self._cte_max[index] = 0.0
        self._waypoints[index] = 0
        self._last_xy[index] = start
        self.cte[index] = 0.0
        self.u[index] = 0.0

    def _reset_wind(self, mask, index, wind_initial_ms, wind_max_ms, direction) -> None:
        """Restart the wind of the reset boats with V_w(0) and the cap of the disturbance level.

        ``VesselSim.reset`` sets only the mean speed and direction; the cap on V_w(t) and V_w(0)
        split into x_1(0) + x_2(0) (thesis: gust x_2(0) = 0.5 kn) need the wind model itself.
        """
        k, dev, full = int(index.numel()), self.device, self.num_boats
        gust_cfg = self.boat.wind.initial_gust_ms
        v0 = _rows(
            self.boat.wind.mean_speed_ms + gust_cfg if wind_initial_ms is None else wind_initial_ms,
            k,
            (),
            dev,
            name="wind_initial_ms",
        )
        gust = torch.clamp(v0, max=gust_cfg)

        def per_boat(values: torch.Tensor) -> torch.Tensor:
            out = torch.zeros(full, device=dev)
            out[index] = values
            return out

        cap = _rows(wind_max_ms, k, (), dev, name="wind_max_ms")
        if direction is None:  # keep the direction the simulator's reset drew
            direction = torch.as_tensor(
                self.sim.wind.direction_rad(), dtype=torch.float32, device=dev
            )[index]
        self.sim.wind.reset(
            mask,
            per_boat(v0 - gust),
            per_boat(gust),
            max_speed_ms=per_boat(cap),
            direction_rad=per_boat(direction),
        )

    # --- stepping ----------------------------------------------------------------------------

    def observe(self) -> AllocatorObservation:
        """Advance the PID on the current CTE and return what an allocator sees (once per step)."""
        state = self.sim.state
        rate = self.follower.cross_track_rate(state.position[:, :2], state.velocity[:, :2])
        self.u = self.pid.update(self.cte, self.dt, rate, state.speed_over_ground)
        return self.observation()

    def observation(self) -> AllocatorObservation:
        """What an allocator sees now, with the regulator's last u (no PID step: repeatable)."""
        state = self.sim.state
        ahead = self.follower.preview(state.position[:, :2])
        return AllocatorObservation(
            u=self.u,
            drive_rpm=state.drives[..., 0],
            drive_angle=state.drives[..., 1],
            capability=self.sim.capability,
            speed=state.speed_over_ground,
            target_speed=self.target_speed,
            dt=self.dt,
            surge=state.surge,
            sway=state.sway,
            yaw_rate=state.omega[:, 2],
            turn_1=ahead.turn_1,
            turn_2=ahead.turn_2,
            distance_ahead=ahead.distance,
        )

    def step(self, commands: torch.Tensor | None = None) -> StepInfo:
        """One control period for every boat: decide (unless ``commands`` is given), simulate, check.

        Args:
            commands: (B, n_drives, 2) of (rpm, angle rad) from outside, e.g. the RL policy after an
                :meth:`observe`; ``None`` runs :meth:`observe` and the loop's allocator.
        """
        if commands is None:
            if self.allocator is None:
                raise ValueError("this loop has no allocator: pass commands to step()")
            commands = self.allocator(self.observe())
        # Ended runs coast: zero rpm, drives straight, until they are reset.
        self.sim.commands.copy_(commands * self.active[:, None, None])
        self.sim.step()

        state = self.sim.state
        xy = state.position[:, :2]
        follow = self.follower.update(xy)
        self.cte = follow.cte
        w_prev, w_cur, w_next = self.follower.waypoints()
        cos = alignments(
            xy,
            heading_vector(state.heading),
            state.velocity[:, :2],
            w_prev,
            w_cur,
            w_next,
            min_speed_ms=0.0,
        )
        active = self.active
        self.step_count += active
        reason = end_reasons(
            EndState(
                waypoint_n=self.follower.index + 1,
                track_x=track_frame_x(xy, self.start_xy, self.start_dir),
                boat_z=state.position[:, 2],
                cte=follow.cte,
                a_head=cos.a_head,
                a_path=cos.a_path,
                step_count=self.step_count,
            ),
            self.end_config,
            self.max_steps,
        )
        reason = torch.where(active, reason, torch.zeros_like(reason))
        ended = reason != int(EndReason.NONE)

        cte_abs = follow.cte.abs()
        self._distance += torch.where(
            active, torch.linalg.vector_norm(xy - self._last_xy, dim=-1), torch.zeros_like(cte_abs)
        ).double()
        self._cte_sum += torch.where(active, cte_abs, torch.zeros_like(cte_abs)).double()
        self._cte_max = torch.where(active, torch.maximum(self._cte_max, cte_abs), self._cte_max)
        # An ended run's boat coasts on and may cross more waypoints: count only the active ones.
        self._waypoints = torch.where(active, self.follower.waypoints_passed, self._waypoints)
        self._last_xy = xy.clone()
        self.reason = torch.where(ended, reason, self.reason)
        self.active = active & ~ended
        return StepInfo(cte=follow.cte, passed=follow.passed & active, reason=reason, ended=ended)

    # --- metrics -----------------------------------------------------------------------------

    def metrics(self) -> RunMetrics:
        """The per-run metrics of every boat (views or fresh tensors on the device)."""
        steps = self.step_count.clamp_min(1).double()
        time_s = self.step_count.double() * self.dt
        return RunMetrics(
            time_s=time_s,
            distance_m=self._distance,
            speed_mean_ms=self._distance / torch.clamp(time_s, min=self.dt),
            cte_mean_m=self._cte_sum / steps,
            cte_max_m=self._cte_max.double(),
            waypoints_passed=self._waypoints,
            reason=self.reason,
            active=self.active,
        )
