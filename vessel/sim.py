"""Parallel 6-DOF vessel simulator: thousands of boats, one fused Taichi kernel per step.

``VesselSim.step()`` launches one kernel that runs, for every boat in parallel (one parallel iteration
per boat, its hull serially inside, so no atomics), ``SimConfig.substeps`` physics steps of
``SimConfig.dt_s``:

1. drives: command -> capability limits -> slew -> thrust at the drive positions (:mod:`vessel.drives`;
   with propulsion models the slewed command is the governor set-point, and engine, shaft and
   propellers give the thrust: :mod:`vessel.propulsion.kernel`),
2. wind gust process and Isherwood loads of :class:`vessel.wind.WindModel` (body force and yaw moment),
3. hull loads (:mod:`vessel.forces`): vertices to the world, water height at each from the ocean's
   device-side ``height_at``, Algorithm 1 waterline split, eqs. 3.5-3.12 per (sub)triangle,
4. gravity and a semi-implicit Euler step of the rigid body (:mod:`vessel.rigid_body`).

The ocean surface is re-evaluated (``water.update(t)``) once every ``ocean_every`` calls, at the middle
of the interval during which it is then held frozen: with the defaults it is at most 0.025 s off, in
which a 10 m wave moves 0.1 m (1 % of its length).

Time step: ``dt = 0.01 s``, 5 sub-steps per call (a 0.05 s control interval), well inside the
stability limit of semi-implicit Euler for the stiff hydrostatic modes, the damping of eq. 3.10 and
slamming (docs/physics.md gives the argument and the dt check). The added mass
(:mod:`vessel.added_mass`, strip theory, heave/roll/pitch, eq. 2.4) is scaled by the wetted fraction
``V_sub / V_eq`` so that a boat leaving the water does not keep it.

State lives in torch tensors on the simulation device, shared with the kernels without copies
(``ti.types.ndarray``): ``sim.state`` gives views of position (B, 3), quaternion (B, 4) (w, x, y, z),
world linear velocity (B, 3), body angular velocity (B, 3) and drive (rpm, angle) (B, n_drives, 2),
for propulsion boats followed by the governor set-points (B, n_drives) (rpm).
The controller writes ``sim.commands`` (B, n_drives, 2) (rpm, rad) and may lower ``sim.capability``
(B, n_drives, 2) (fractions of max rpm and max angle, thesis sec. 4.2).
"""

from dataclasses import dataclass

import numpy as np
import torch

from taichi_ocean.runtime import ensure_init, ti, torch_device
from vessel.added_mass import AddedMass, strip_added_mass
from vessel.config import BoatConfig, load_boat_config
from vessel.drives import Drives
from vessel.forces import HullCoefficients, HullForces, drift_amplitudes
from vessel.hull import HullMesh, load_hull
from vessel.hydrostatics import Equilibrium, rotation, settle
from vessel.propulsion.kernel import (
    OUTPUT_POWER,
    OUTPUT_RACK,
    OUTPUT_THRUST,
    OUTPUT_TORQUE,
    OUTPUT_WIDTH,
    RAD_S_PER_RPM,
    PropulsionKernel,
)
from vessel.rigid_body import (
    angular_acceleration,
    euler_from_quaternion,
    heading_from_quaternion,
    quat_integrate,
    quat_to_matrix,
    quaternion_from_euler,
    rotate_to_body,
    rotate_to_world,
)
from vessel.sim_config import SimConfig, load_sim_config

vec3 = ti.math.vec3
vec4 = ti.math.vec4

# Column layout of the packed state tensor (B, STATE_BASE + 2 n_drives), for propulsion boats
# followed by one governor set-point per drive (B, STATE_BASE + 3 n_drives).
POS, QUAT, VEL, OMEGA, STATE_BASE = slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13), 13
LOADS_WIDTH = 7
"""Columns of :meth:`VesselSim.hull_loads`: force (3, world, N), torque about the CG (3, world axes,
N m), displaced volume (m^3)."""


class VesselState:
    """Named zero-copy views of the packed state tensor of a :class:`VesselSim`."""

    def __init__(self, buffer: torch.Tensor, num_drives: int) -> None:
        self.buffer = buffer
        """(B, 13 + 2 n_drives) float32 (+ n_drives set-points for propulsion boats): the tensor the
        kernels update in place."""
        self.position = buffer[:, POS]
        """(B, 3) CG position, world ENU (m)."""
        self.quaternion = buffer[:, QUAT]
        """(B, 4) attitude (w, x, y, z), body -> world."""
        self.velocity = buffer[:, VEL]
        """(B, 3) CG velocity, world (m/s)."""
        self.omega = buffer[:, OMEGA]
        """(B, 3) angular velocity (p, q, r), body frame (rad/s)."""
        self.drives = buffer[:, STATE_BASE : STATE_BASE + 2 * num_drives].unflatten(
            1, (num_drives, 2)
        )
        """(B, n_drives, 2) actual drive (rpm, angle rad) after capability and slew; with propulsion
        models the rpm is the engine's (signed), which follows the governor, not the command."""
        self.set_point = buffer[:, STATE_BASE + 2 * num_drives :]
        """(B, n_drives) governor set-points (rpm, signed: the slewed throttle lever) of a boat with
        propulsion models; (B, 0) for table drives."""

    @property
    def heading(self) -> torch.Tensor:
        """(B,) yaw (rad, counter-clockwise from world +x, ENU)."""
        return heading_from_quaternion(self.quaternion)

    @property
    def euler(self) -> torch.Tensor:
        """(B, 3) roll, pitch, yaw (rad); pitch positive bow down."""
        return euler_from_quaternion(self.quaternion)

    @property
    def velocity_body(self) -> torch.Tensor:
        """(B, 3) CG velocity in the body frame (u surge, v sway, w heave) (m/s)."""
        return rotate_to_body(self.quaternion, self.velocity)

    @property
    def surge(self) -> torch.Tensor:
        """(B,) forward speed u (m/s)."""
        return self.velocity_body[:, 0]

    @property
    def sway(self) -> torch.Tensor:
        """(B,) port-ward speed v (m/s)."""
        return self.velocity_body[:, 1]

    @property
    def speed_over_ground(self) -> torch.Tensor:
        """(B,) horizontal speed (m/s)."""
        return torch.linalg.vector_norm(self.velocity[:, :2], dim=1)


@dataclass(frozen=True)
class _Inertia:
    """Rigid-body constants baked into the step kernel (SI)."""

    mass: float  # kg
    g: float  # m/s^2
    inertia: tuple[float, float, float]  # kg m^2, principal, about the CG
    added: AddedMass
    volume_eq: float  # m^3, displaced volume at rest (m / rho)


@ti.data_oriented
class VesselSim:
    """Many boats of one type on one set of sea states, stepped in parallel on the Taichi device.

    Args:
        num_boats: boats simulated together (>= 1).
        boat: the boat type (default: the shipped Test boat).
        sim: simulator settings (default: ``vessel/boats/sim.toml``).
        hull: hull mesh (default: the one ``boat`` names).
        water: an ocean with the device-side sampling of :mod:`taichi_ocean.ocean` (``height_at``,
            ``grid_point``, ``height_near``, ``grid_per_metre``) and ``update(t)``, e.g.
            :class:`taichi_ocean.ocean.SeaStates`; default calm water (:class:`taichi_ocean.ocean.FlatWater`).
        wind: simulate the wind of :class:`vessel.wind.WindModel` (False: no wind loads at all).
        seed: seeds the wind processes and the default ocean offsets.
    """

    def __init__(
        self,
        num_boats: int,
        boat: BoatConfig | None = None,
        sim: SimConfig | None = None,
        hull: HullMesh | None = None,
        water=None,
        wind: bool = True,
        seed: int = 0,
    ) -> None:
        if int(num_boats) < 1:
            raise ValueError(f"num_boats must be >= 1, got {num_boats}")
        ensure_init()
        self.num_boats = int(num_boats)
        self.boat = boat if boat is not None else load_boat_config()
        self.config = sim if sim is not None else load_sim_config()
        self.mesh = hull if hull is not None else load_hull(self.boat.hull_mesh_path)
        if water is None:
            from taichi_ocean.ocean import FlatWater

            water = FlatWater()
        self.water = water
        self.seed = int(seed)
        rho = self.boat.hydro.rho_water
        cg = np.asarray(self.boat.cg_m, dtype=np.float64)

        self.equilibrium: Equilibrium = settle(self.mesh, self.boat.mass_kg, cg, rho)
        """Calm-water rest pose (heave, roll, pitch of the mesh origin) used by :meth:`reset`."""
        eq = self.equilibrium
        posed = self.mesh.vertices @ rotation(eq.roll_rad, eq.pitch_rad).T + np.array(
            [0.0, 0.0, eq.heave_m]
        )
        cfg = self.config
        self.added_mass = strip_added_mass(
            posed,
            self.mesh.faces,
            eq.cg_world_m,
            rho,
            cfg.strips,
            (cfg.added_mass_heave, cfg.added_mass_roll, cfg.added_mass_pitch),
        )
        self.rigid = _Inertia(
            self.boat.mass_kg,
            self.boat.g,
            tuple(self.boat.inertia_kgm2),
            self.added_mass,
            self.boat.mass_kg / rho,
        )

        coeffs = HullCoefficients.from_configs(self.boat, cfg)
        self.hull = HullForces(
            self.num_boats, self.mesh.vertices - cg, self.mesh.faces, coeffs, self.water
        )
        self.drive_model = Drives(
            self.boat.drives,
            cg,
            rho,
            cfg.drive_leg_area_m2,
            cfg.drive_leg_lift_slope,
            cfg.drive_leg_lift_max,
            self.boat.legs,
        )
        self.num_drives = self.drive_model.num_drives
        propulsion = self.boat.propulsion_configs()
        self._propelled = bool(propulsion)
        self.propulsion = (
            PropulsionKernel(propulsion, [d.reverse_thrust_factor for d in self.boat.drives])
            if propulsion
            else None
        )
        """The drives' engine-and-propeller model (:mod:`vessel.propulsion.kernel`), or None for
        thrust tables."""
        self.wind = None
        if wind:
            from vessel.wind import WindModel

            self.wind = WindModel(self.num_boats, self.boat, seed=self.seed)
        self._has_wind = self.wind is not None
        # Isherwood loads act at the hull-frame origin: its offset from the CG (body, m).
        self.wind_point = tuple(float(v) for v in -cg)

        self.device = torch_device()
        nd = self.num_drives
        self._drive_columns = (3 if self._propelled else 2) * nd
        self._buffer = torch.zeros(
            self.num_boats,
            STATE_BASE + self._drive_columns,
            dtype=torch.float32,
            device=self.device,
        )
        self.state = VesselState(self._buffer, nd)
        """Zero-copy views of the boats' state (see :class:`VesselState`)."""
        self.commands = torch.zeros(self.num_boats, nd, 2, dtype=torch.float32, device=self.device)
        """(B, n_drives, 2) commanded (rpm, angle rad), written by the controller."""
        self.capability = torch.ones(self.num_boats, nd, 2, dtype=torch.float32, device=self.device)
        """(B, n_drives, 2) available fraction of (max rpm, max angle) per drive, in [0, 1]."""
        self._loads = torch.zeros(
            self.num_boats, LOADS_WIDTH, dtype=torch.float32, device=self.device
        )
        self.drive_output = (
            torch.zeros(self.num_boats, nd, OUTPUT_WIDTH, dtype=torch.float32, device=self.device)
            if self._propelled
            else None
        )
        """(B, n_drives, 4) per drive at the last physics sub-step of ``step()``, for propulsion
        boats (None for thrust tables): thrust on the boat (N), propeller torque (N m), delivered
        power (W), governor rack (-); columns :data:`vessel.propulsion.kernel.OUTPUT_THRUST` ...
        ``OUTPUT_RACK``. Written by the step kernel on the device; read it without a copy."""
        # The kernel takes an output array either way; a table boat's kernel never touches it.
        self._drive_out = (
            self.drive_output
            if self.drive_output is not None
            else torch.zeros(1, nd, OUTPUT_WIDTH, dtype=torch.float32, device=self.device)
        )

        self.sea_index = ti.field(ti.i32, shape=self.num_boats)
        self.offset = ti.Vector.field(2, ti.f32, shape=self.num_boats)
        self.num_seas = int(getattr(self.water, "num_seas", 1))
        self.wave_direction = ti.Vector.field(2, ti.f32, shape=self.num_seas)
        self.wave_amplitude = ti.field(ti.f32, shape=self.num_seas)
        self._load_wave_directions()
        self.wave_amplitude.from_numpy(
            drift_amplitudes(self.water, self.boat.loa_m).astype(np.float32)
        )
        self.assign_seas(np.zeros(self.num_boats, dtype=np.int32))

        self.time = 0.0
        """Simulated time (s)."""
        self.steps = 0
        """``step()`` calls so far."""
        self.launches = 0
        """Kernel launches issued by ``step()`` in this object (the ocean counts its own)."""
        self.reset(torch.arange(self.num_boats, device=self.device))

    # --- set-up ------------------------------------------------------------------------------

    def _load_wave_directions(self) -> None:
        """Mean wave propagation direction per sea state (its wind's, toward which it blows), for
        the wave drift of eq. 3.11; a sea without a known direction (NaN, e.g. built from raw
        amplitudes) gets a zero vector, which switches its drift off."""
        direction = np.zeros((self.num_seas, 2), dtype=np.float32)
        angles = np.asarray(
            getattr(self.water, "wind_directions", np.full(self.num_seas, np.nan)), dtype=np.float64
        ).reshape(-1)
        known = np.isfinite(angles)
        direction[known, 0] = np.cos(angles[known])
        direction[known, 1] = np.sin(angles[known])
        self.wave_direction.from_numpy(direction)

    def assign_seas(self, sea_index, offsets=None) -> None:
        """Put boat b in sea state ``sea_index[b]`` and sample it shifted by ``offsets[b]`` (m).

        Boats sharing a sea state should get different offsets so they do not ride identical waves;
        default: the ocean's seeded per-boat offsets if it provides them, else zero.
        """
        sea_index = np.asarray(sea_index, dtype=np.int32).reshape(-1)
        if sea_index.shape != (self.num_boats,):
            raise ValueError(
                f"sea_index must hold one entry per boat ({self.num_boats}), "
                f"got shape {sea_index.shape}"
            )
        if sea_index.min() < 0 or sea_index.max() >= self.num_seas:
            raise ValueError(
                f"sea_index must lie in [0, {self.num_seas}), got "
                f"[{sea_index.min()}, {sea_index.max()}]"
            )
        if offsets is None:
            if hasattr(self.water, "random_offsets"):
                offsets = self.water.random_offsets(self.num_boats, self.seed)
            else:
                offsets = np.zeros((self.num_boats, 2))
        offsets = np.asarray(offsets, dtype=np.float32)
        if offsets.shape != (self.num_boats, 2):
            raise ValueError(f"offsets must have shape ({self.num_boats}, 2), got {offsets.shape}")
        self.sea_index.from_numpy(sea_index)
        self.offset.from_numpy(offsets)

    # --- reset -------------------------------------------------------------------------------

    def _index(self, boats) -> torch.Tensor:
        boats = torch.as_tensor(boats, device=self.device)
        if boats.dtype == torch.bool:
            if boats.shape != (self.num_boats,):
                raise ValueError(
                    f"a boolean reset mask needs shape ({self.num_boats},), "
                    f"got {tuple(boats.shape)}"
                )
            return torch.nonzero(boats).flatten()
        index = boats.long().flatten()
        if index.numel() and (index.min() < 0 or index.max() >= self.num_boats):
            raise ValueError(
                f"reset indices must lie in [0, {self.num_boats}), got "
                f"[{int(index.min())}, {int(index.max())}]"
            )
        return index

    def reset(
        self,
        boats,
        position=None,
        heading=None,
        velocity_body=None,
        omega_body=None,
        drives=None,
        wind_speed_ms=None,
        wind_direction_rad=None,
        wind_keys=None,
    ) -> None:
        """Put the boats selected by ``boats`` (bool mask (B,) or indices) back to a rest state.

        Unselected boats are not touched. Defaults: the calm-water rest pose (equilibrium heave,
        trim and heel) at the world origin, heading 0, at rest, drives and commands at zero, full
        capability, a fresh wind (mean speed ``wind_speed_ms``, default the config's; direction
        ``wind_direction_rad`` toward which it blows, default drawn uniformly per boat from the seed).

        Args:
            position: (K, 2) world x, y of the CG, the rest height kept; or (K, 3) full CG position (m).
            heading: (K,) or scalar yaw (rad, counter-clockwise from +x).
            velocity_body: (K, 3) or (3,) initial CG velocity in the body frame (m/s).
            omega_body: (K, 3) or (3,) initial angular velocity, body frame (rad/s).
            drives: (K, n_drives, 2) initial drive (rpm, angle rad); commands (and the governor
                set-points of propulsion models) are set to the same.
            wind_speed_ms, wind_direction_rad: scalars or (K,) per selected boat.
            wind_keys: (K,) integers in [0, 2^31): the selected boats' wind draws are keyed by
                (seed, key, draw counter) from here on (:meth:`vessel.wind.WindModel.reset`);
                default: each boat keeps drawing from its own index.
        """
        index = self._index(boats)
        k = index.numel()
        if k == 0:
            return
        dev, f32 = self.device, torch.float32
        eq = self.equilibrium

        def rows(value, width, default):
            if value is None:
                value = default
            t = torch.as_tensor(value, dtype=f32, device=dev)
            return t.expand(k, *width).clone() if t.dim() <= len(width) else t.reshape(k, *width)

        yaw = rows(heading, (), 0.0)
        quat = quaternion_from_euler(
            torch.full((k,), eq.roll_rad, device=dev),
            torch.full((k,), eq.pitch_rad, device=dev),
            yaw,
        )
        pos = torch.zeros(k, 3, dtype=f32, device=dev)
        pos[:, 2] = float(eq.cg_world_m[2])
        if position is not None:
            p = torch.as_tensor(position, dtype=f32, device=dev).reshape(k, -1)
            if p.shape[1] not in (2, 3):
                raise ValueError(f"position must be (K, 2) or (K, 3), got {tuple(p.shape)}")
            pos[:, : p.shape[1]] = p
        vel_b = rows(velocity_body, (3,), 0.0)
        vel_w = rotate_to_world(quat, vel_b)
        drv = rows(drives, (self.num_drives, 2), 0.0)

        buf = self._buffer
        buf[index, POS] = pos
        buf[index, QUAT] = quat
        buf[index, VEL] = vel_w
        buf[index, OMEGA] = rows(omega_body, (3,), 0.0)
        buf[index, STATE_BASE : STATE_BASE + 2 * self.num_drives] = drv.flatten(1)
        if self._propelled:
            buf[index, STATE_BASE + 2 * self.num_drives :] = drv[..., 0]
        self.commands[index] = drv
        self.capability[index] = 1.0
        mask = torch.zeros(self.num_boats, dtype=torch.int32, device=dev)
        mask[index] = 1
        self.hull.clear_history(mask)
        if self.wind is not None:

            def full(value, default):  # the wind model takes scalars or one value per boat
                t = torch.full((self.num_boats,), float(default), dtype=f32, device=dev)
                t[index] = torch.as_tensor(value, dtype=f32, device=dev)
                return t

            speed = full(
                self.boat.wind.mean_speed_ms if wind_speed_ms is None else wind_speed_ms, 0.0
            )
            direction = None if wind_direction_rad is None else full(wind_direction_rad, 0.0)
            keys = None
            if wind_keys is not None:
                keys = torch.zeros(self.num_boats, dtype=torch.int64, device=dev)
                keys[index] = torch.as_tensor(wind_keys, dtype=torch.int64, device=dev).reshape(k)
            self.wind.reset(mask.bool(), speed, direction_rad=direction, keys=keys)

    # --- stepping ----------------------------------------------------------------------------

    def step(self) -> None:
        """Advance every boat by ``substeps`` physics steps (``config.step_s`` seconds)."""
        cfg = self.config
        if self.steps % cfg.ocean_every == 0 and hasattr(self.water, "update"):
            self.water.update(self.time + 0.5 * cfg.ocean_every * cfg.step_s)
        self._step_kernel(
            self._buffer,
            self.commands,
            self.capability,
            self._loads,
            self._drive_out,
            cfg.substeps,
            cfg.dt_s,
        )
        self.launches += 1
        self.time += cfg.step_s
        self.steps += 1

    def restart_clock(self) -> None:
        """Set the simulated time (and so the sea's) back to 0, the boats untouched: a batch that
        starts a new set of runs gives them the same waves whenever and wherever it runs."""
        self.time = 0.0
        self.steps = 0

    @property
    def last_loads(self) -> torch.Tensor:
        """(B, 7) hull loads of the last physics sub-step of ``step()`` (see :data:`LOADS_WIDTH`)."""
        return self._loads

    def hull_loads(self) -> torch.Tensor:
        """Hull loads of every boat in its current state, (B, 7): see :data:`LOADS_WIDTH`.

        The same code path as a physics step (one ``dt_s`` of slamming history), without moving the
        boats; for validation against :mod:`vessel.reference`.
        """
        self._loads_kernel(self._buffer, self._loads, self.config.dt_s)
        return self._loads

    @property
    def bytes_per_boat(self) -> int:
        """Device memory per boat: state, commands, capability, loads, drive output and hull
        scratch (B)."""
        per_boat_tensors = 4 * (
            self._buffer.shape[1]
            + self.commands[0].numel()
            + self.capability[0].numel()
            + LOADS_WIDTH
            + (self.drive_output[0].numel() if self.drive_output is not None else 0)
        )
        wind = getattr(self.wind, "bytes_per_boat", 0) if self.wind is not None else 0
        return per_boat_tensors + self.hull.bytes_per_boat + 12 + wind

    @ti.func
    def _load_state(self, st: ti.template(), b: ti.i32):
        pos = vec3(st[b, 0], st[b, 1], st[b, 2])
        quat = vec4(st[b, 3], st[b, 4], st[b, 5], st[b, 6])
        vel = vec3(st[b, 7], st[b, 8], st[b, 9])
        omega = vec3(st[b, 10], st[b, 11], st[b, 12])
        return pos, quat, vel, omega

    @ti.kernel
    def _loads_kernel(
        self,
        st: ti.types.ndarray(dtype=ti.f32, ndim=2),
        out: ti.types.ndarray(dtype=ti.f32, ndim=2),
        dt: ti.f32,
    ):
        for b in range(st.shape[0]):  # a run-time bound: see _step_kernel
            pos, quat, vel, omega = self._load_state(st, b)
            rot = quat_to_matrix(quat)
            sea = self.sea_index[b]
            force, torque, volume = self.hull.boat_loads(
                b,
                pos,
                rot,
                vel,
                omega,
                sea,
                self.offset[b],
                self.wave_amplitude[sea],
                self.wave_direction[sea],
                dt,
            )
            for j in ti.static(range(3)):
                out[b, j] = force[j]
                out[b, 3 + j] = torque[j]
            out[b, 6] = volume

    @ti.func
    def _propel(
        self,
        b: ti.i32,
        k: ti.i32,
        rpm: ti.f32,
        set_rpm: ti.f32,
        angle: ti.f32,
        v_body: vec3,
        omega: vec3,
        drive_out: ti.template(),
        dt: ti.f32,
    ):
        """One sub-step of boat b's drive k with a propulsion model: (new engine rpm, thrust on the
        boat (N)); writes the drive's row of ``drive_out``."""
        v_axis = self.drive_model.axial_inflow(k, angle, v_body, omega)
        w, thrust, torque, power, rack = self.propulsion.step(
            k, rpm * RAD_S_PER_RPM, set_rpm * RAD_S_PER_RPM, v_axis, dt
        )
        thrust *= self.drive_model.thrust_scale[k]
        drive_out[b, k, OUTPUT_THRUST] = thrust
        drive_out[b, k, OUTPUT_TORQUE] = torque
        drive_out[b, k, OUTPUT_POWER] = power
        drive_out[b, k, OUTPUT_RACK] = rack
        return w / RAD_S_PER_RPM, thrust

    @ti.kernel
    def _step_kernel(
        self,
        st: ti.types.ndarray(dtype=ti.f32, ndim=2),
        cmd: ti.types.ndarray(dtype=ti.f32, ndim=3),
        cap: ti.types.ndarray(dtype=ti.f32, ndim=3),
        out: ti.types.ndarray(dtype=ti.f32, ndim=2),
        drive_out: ti.types.ndarray(dtype=ti.f32, ndim=3),
        substeps: ti.i32,
        dt: ti.f32,
    ):
        nd = ti.static(self.num_drives)
        # One parallel iteration per boat; taichi_ocean.runtime sets the CPU backend to cut it
        # into tasks of 32 boats, so 64 boats run on two cores.
        for b in range(st.shape[0]):
            pos, quat, vel, omega = self._load_state(st, b)
            # (rpm, angle) per drive, then the governor set-points of propulsion models.
            drive = ti.Vector(
                [st[b, STATE_BASE + j] for j in ti.static(range(self._drive_columns))]
            )
            sea = self.sea_index[b]
            offset = self.offset[b]
            amp = self.wave_amplitude[sea]
            wave_dir = self.wave_direction[sea]
            force = vec3(0.0)
            torque = vec3(0.0)
            volume = 0.0
            for _ in range(substeps):
                rot = quat_to_matrix(quat)
                v_body = rot.transpose() @ vel
                f_body = vec3(0.0)
                t_body = vec3(0.0)
                for k in ti.static(range(nd)):
                    # The slew moves the shaft speed of a table, the set-point of an engine.
                    lever = drive[2 * k]
                    if ti.static(self._propelled):
                        lever = drive[2 * nd + k]
                    lever, ang = self.drive_model.advance(
                        k,
                        lever,
                        drive[2 * k + 1],
                        cmd[b, k, 0],
                        cmd[b, k, 1],
                        cap[b, k, 0],
                        cap[b, k, 1],
                        dt,
                    )
                    drive[2 * k + 1] = ang
                    thrust = 0.0
                    if ti.static(self._propelled):
                        drive[2 * nd + k] = lever
                        engine_rpm, thrust = self._propel(
                            b, k, drive[2 * k], lever, ang, v_body, omega, drive_out, dt
                        )
                        drive[2 * k] = engine_rpm
                    else:
                        drive[2 * k] = lever
                        thrust = self.drive_model.thrust(k, lever)
                    f_k, t_k = self.drive_model.body_load(k, thrust, ang, v_body, omega)
                    f_body += f_k
                    t_body += t_k
                if ti.static(self._has_wind):
                    self.wind.step_boat(b, dt)
                    heading = ti.atan2(rot[1, 0], rot[0, 0])
                    w = self.wind.body_loads(b, heading, v_body[0], v_body[1])
                    f_wind = vec3(w[0], w[1], 0.0)  # acts at the hull-frame origin
                    f_body += f_wind
                    arm = vec3(self.wind_point[0], self.wind_point[1], self.wind_point[2])
                    t_body += arm.cross(f_wind) + vec3(0.0, 0.0, w[2])
                force, torque, volume = self.hull.boat_loads(
                    b, pos, rot, vel, omega, sea, offset, amp, wave_dir, dt
                )
                total = force + rot @ f_body
                total[2] -= self.rigid.mass * self.rigid.g
                wet = ti.math.clamp(volume / self.rigid.volume_eq, 0.0, 1.0)
                acc = vec3(
                    total[0] / self.rigid.mass,
                    total[1] / self.rigid.mass,
                    total[2] / (self.rigid.mass + wet * self.rigid.added.heave_kg),
                )
                rigid_inertia = vec3(
                    self.rigid.inertia[0], self.rigid.inertia[1], self.rigid.inertia[2]
                )
                inertia = rigid_inertia + vec3(
                    wet * self.rigid.added.roll_kgm2, wet * self.rigid.added.pitch_kgm2, 0.0
                )
                t_all = rot.transpose() @ torque + t_body
                vel += dt * acc  # semi-implicit Euler: velocities first ...
                omega += dt * angular_acceleration(omega, t_all, rigid_inertia, inertia)
                pos += dt * vel  # ... then the pose with the new velocities
                quat = quat_integrate(quat, omega, dt)
            for j in ti.static(range(3)):
                st[b, j] = pos[j]
                st[b, 7 + j] = vel[j]
                st[b, 10 + j] = omega[j]
                out[b, j] = force[j]
                out[b, 3 + j] = torque[j]
            for j in ti.static(range(4)):
                st[b, 3 + j] = quat[j]
            for j in ti.static(range(self._drive_columns)):
                st[b, STATE_BASE + j] = drive[j]
            out[b, 6] = volume
