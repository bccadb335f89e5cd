"""The IPS drive model of :mod:`vessel.propulsion` as Taichi functions for the simulator's step kernel.

Per drive and physics sub-step (float32; all SI, engine speeds w in rad/s, signed: > 0 ahead):

- Governor: rack = clamp((|w_set| - |w|) / (delta w_rated), 0, 1), Q_e = sign(w_set) rack
  Q_max(max(|w|, w_idle)), as :class:`vessel.propulsion.engine.Engine` in its first quadrant, with
  these extensions (the NumPy model raises outside it, a simulation must go on):

  * clutch slip: below idle speed Q_max is taken at idle, Q_max(w_idle), so the engine can take up
    a propeller from standstill; the set-point is not raised to idle (a lever at 0 gives no torque,
    one between 0 and idle a slipping clutch), only clipped to the top of the torque table.
  * reversing: a set-point of the sign opposite to the rotation shifts the gear at once, and the
    engine brakes the shaft with -sign(w) Q_max(max(|w|, w_idle)) (rack 1) until it crosses 0.

- Propellers, four quadrants from the ahead curves: n = w / (2 pi i), J_d = sign(w) V_a / (|n| D),
  J = clamp(J_d, 0, J_0) (J_d < 0, a boat moving against the thrust, takes the bollard values K(0),
  at the R_n of the actual inflow; J_d > J_0 the zero-thrust values: no windmilling drag is
  modelled, and K_T >= 0), K from
  :func:`vessel.propulsion.wageningen.polynomials_in_j` (Reynolds correction at R_n(0.75 R) clipped
  to its range, as :class:`vessel.propulsion.drive.IpsDrive`), T = sign(w) N rho n^2 D^4 K_T (times
  the drive's ``reverse_thrust_factor`` astern), Q = sign(w) N rho n^2 D^5 K_Q.
  V_a = (1 - w_f) v_axis with v_axis the water's inflow along the drive's thrust axis.

- Shaft: I dw/dt = Q_e - Q / (i eta_g), one linearly implicit Euler step per sub-step as
  :meth:`vessel.propulsion.drive.IpsDrive.step`, w+ = w + dt f / (1 - dt min(f', 0)), f' by central
  differences: stable at any dt although the governor's loop (I / (dQ_e/dw) ~10 ms) is as fast as
  the kernel's dt.

The drive pushes the boat with (1 - t) T along its axis (thrust deduction t).
"""

import math
from collections.abc import Sequence

import numpy as np

from taichi_ocean import units
from taichi_ocean.runtime import ensure_init, ti
from vessel.field_tree import FieldTree
from vessel.propulsion import wageningen
from vessel.propulsion.config import IpsDriveConfig
from vessel.propulsion.drive import IpsDrive

RAD_S_PER_RPM = 2.0 * math.pi * units.rpm_to_rev_s(1.0)
"""Engine speed (rad/s) of 1 rpm: the state stores rpm, the model works in rad/s."""

DERIVATIVE_STEP = 1e-3
"""Relative step (-) of the central difference f'(w): 10 x the NumPy model's, since float32 keeps
~7 digits and the difference of two net torques must keep ~3."""

SPEED_FLOOR_MS = 1e-6
"""|n| D (m/s) below which J is taken at its bound: T and Q vanish with n^2 there anyway."""

_LN_10 = math.log(10.0)  # log10 x = ln x / ln 10: Taichi has no log10

OUTPUT_THRUST, OUTPUT_TORQUE, OUTPUT_POWER, OUTPUT_RACK, OUTPUT_WIDTH = 0, 1, 2, 3, 4
"""Columns of the per-drive output (:attr:`vessel.sim.VesselSim.drive_output`): thrust on the boat
(1 - t) T (N, signed, + ahead), propeller torque Q of the drive's N propellers (N m, signed with the
rotation), delivered power P_D = 2 pi n Q (W), governor rack (-)."""


def _per_drive(tree: FieldTree, values) -> ti.Field:
    """A float32 field of ``tree`` holding one value per drive."""
    return tree.field(ti.f32, np.fromiter((float(v) for v in values), dtype=np.float32))


@ti.data_oriented
class PropulsionKernel:
    """Per-drive constants on the device and the @ti.func drive model (see the module docstring).

    Args:
        configs: each drive's propulsion train.
        reverse_thrust_factors: each drive's astern thrust over ahead thrust at the same |n| (-).
    """

    def __init__(
        self, configs: Sequence[IpsDriveConfig], reverse_thrust_factors: Sequence[float]
    ) -> None:
        ensure_init()
        if len(configs) != len(reverse_thrust_factors) or not configs:
            raise ValueError(
                f"one reverse thrust factor per propulsion config, got {len(configs)} configs and "
                f"{len(reverse_thrust_factors)} factors"
            )
        nd = len(configs)
        self.num_drives = nd
        drives = [IpsDrive(c) for c in configs]
        table = max(len(c.engine.torque_curve_speed_fraction) for c in configs)
        self.table_len = table
        # One SNode tree for all of them (vessel.field_tree): a process has a fixed number.
        tree = FieldTree()
        speed_tab = np.empty((nd, table), dtype=np.float32)
        torque_tab = np.empty((nd, table), dtype=np.float32)
        # [k, 0: K_T / 1: K_Q, s, w]
        coeff = np.empty(
            (nd, 2, wageningen.J_POWERS, wageningen.LOG_REYNOLDS_POWERS), dtype=np.float32
        )
        for k, c in enumerate(configs):
            e, p = c.engine, c.propeller
            speed = np.asarray(e.torque_curve_speed_fraction) * e.rated_speed_rad_s
            torque = np.asarray(e.torque_curve_torque_fraction) * e.rated_torque_nm
            m = speed.size
            # Pad by repeating the last row: zero-length segments that the interpolation skips.
            speed_tab[k, :m], speed_tab[k, m:] = speed, speed[-1]
            torque_tab[k, :m], torque_tab[k, m:] = torque, torque[-1]
            coeff[k, 0], coeff[k, 1] = wageningen.polynomials_in_j(
                p.pitch_ratio, p.area_ratio, p.blades, p.reynolds_correction
            )
        self.curve_speed = tree.field(ti.f32, speed_tab)  # rad/s
        self.curve_torque = tree.field(ti.f32, torque_tab)  # N m
        self.coeff = tree.field(ti.f32, coeff)
        engines = [c.engine for c in configs]
        props = [c.propeller for c in configs]
        rho = [c.water.rho_water for c in configs]
        self.idle = _per_drive(tree, [e.idle_speed_rad_s for e in engines])
        """Idle speed (rad/s), below which the clutch slips."""
        self.top = _per_drive(tree, [d.engine.max_speed_rad_s for d in drives])
        """Top of the torque table (rad/s): the highest set-point."""
        self.band = _per_drive(
            tree, [c.governor.droop * c.engine.rated_speed_rad_s for c in configs]
        )
        """Governor band delta w_rated (rad/s)."""
        self.inertia = _per_drive(tree, [d.inertia_kgm2 for d in drives])
        """Rotating inertia referred to the engine (kg m^2)."""
        self.ratio = _per_drive(tree, [c.gear.ratio for c in configs])
        """Gear ratio i (-)."""
        self.gear_loss = _per_drive(
            tree, [1.0 / (c.gear.ratio * c.gear.efficiency) for c in configs]
        )
        """1 / (i eta_g) (-): propeller torque -> torque at the engine."""
        self.diameter = _per_drive(tree, [p.diameter_m for p in props])
        """Propeller diameter D (m)."""
        self.thrust_per_kt = _per_drive(
            tree, [p.count * r * p.diameter_m**4 for p, r in zip(props, rho)]
        )
        """N rho D^4 (kg m): T = this n^2 K_T."""
        self.torque_per_kq = _per_drive(
            tree, [p.count * r * p.diameter_m**5 for p, r in zip(props, rho)]
        )
        """N rho D^5 (kg m^2): Q = this n^2 K_Q."""
        self.wake = _per_drive(tree, [1.0 - c.interaction.wake_fraction for c in configs])
        """1 - w_f (-)."""
        self.deduction = _per_drive(tree, [1.0 - c.interaction.thrust_deduction for c in configs])
        """1 - t (-)."""
        self.j_zero = _per_drive(tree, [d.j_zero_thrust for d in drives])
        """Zero-thrust advance ratio J_0 (-)."""
        self.rn_per_speed = _per_drive(
            tree,
            [
                wageningen.CHORD_075R_COEFF
                * p.area_ratio
                * p.diameter_m
                / p.blades
                / c.water.nu_water
                for p, c in zip(props, configs)
            ],
        )
        """c_0.75R / nu (s/m): R_n = this x the blade section's speed."""
        self.reverse = _per_drive(tree, reverse_thrust_factors)
        """Astern thrust factor (-)."""
        self._tree = tree.finalize()
        self.log_rn_min = float(math.log10(wageningen.REYNOLDS_RANGE[0]))
        self.log_rn_max = float(math.log10(wageningen.REYNOLDS_RANGE[1]))

    @ti.func
    def max_torque(self, k: ti.i32, s: ti.f32) -> ti.f32:
        """Full-load torque Q_max (N m) of drive k's engine at speed s >= 0 (rad/s); 0 off the table."""
        q = 0.0
        found = False
        for j in range(self.table_len - 1):
            if not found and s <= self.curve_speed[k, j + 1]:
                s0 = self.curve_speed[k, j]
                s1 = self.curve_speed[k, j + 1]
                # s1 > s0: the speeds increase strictly, and s never gets past the last real row
                # into the padding before it is found
                t = (s - s0) / (s1 - s0)
                q = self.curve_torque[k, j] + t * (
                    self.curve_torque[k, j + 1] - self.curve_torque[k, j]
                )
                found = True
        return q

    @ti.func
    def engine_torque(self, k: ti.i32, w: ti.f32, w_set: ti.f32):
        """(Q_e (N m, signed), rack (-)) of drive k at engine speed w and set-point w_set (rad/s)."""
        s = ti.abs(w)
        q_max = self.max_torque(k, ti.max(s, self.idle[k]))  # clutch slip below idle
        q = 0.0
        rack = 1.0
        if w_set * w >= 0.0:  # governing (or starting from rest)
            rack = ti.math.clamp((ti.min(ti.abs(w_set), self.top[k]) - s) / self.band[k], 0.0, 1.0)
            q = rack * q_max if w_set >= 0.0 else -rack * q_max
        else:  # gear shifted against the rotation: brake the shaft at full load
            q = -q_max if w > 0.0 else q_max
        return q, rack

    @ti.func
    def open_water(self, k: ti.i32, w: ti.f32, v_axis: ti.f32):
        """(T, Q) of drive k's propellers (N, N m; signed with the rotation) at engine speed w
        (rad/s) with the water flowing at v_axis (m/s) along the thrust axis toward the drive."""
        n = w / (2.0 * math.pi * self.ratio[k])
        a = ti.abs(n)
        d = self.diameter[k]
        ahead = w >= 0.0
        va = self.wake[k] * v_axis
        j_d = (va if ahead else -va) / ti.max(a * d, SPEED_FLOOR_MS)
        j = ti.math.clamp(j_d, 0.0, self.j_zero[k])
        rn = self.rn_per_speed[k] * ti.sqrt(va * va + (0.75 * math.pi * a * d) ** 2)
        # R_n >= 1 keeps the log finite at rest; the clamp lifts it into the correction's range
        log_rn = ti.math.clamp(ti.log(ti.max(rn, 1.0)) / _LN_10, self.log_rn_min, self.log_rn_max)
        x = log_rn - wageningen.REYNOLDS_OFFSET
        k_t = 0.0
        k_q = 0.0
        j_s = 1.0
        for s in ti.static(range(wageningen.J_POWERS)):
            x_w = 1.0
            for v in ti.static(range(wageningen.LOG_REYNOLDS_POWERS)):
                k_t += self.coeff[k, 0, s, v] * j_s * x_w
                k_q += self.coeff[k, 1, s, v] * j_s * x_w
                x_w *= x
            j_s *= j
        n2 = n * n
        thrust = self.thrust_per_kt[k] * n2 * ti.max(k_t, 0.0)
        torque = self.torque_per_kq[k] * n2 * k_q
        if not ahead:
            thrust = -self.reverse[k] * thrust
            torque = -torque
        return thrust, torque

    @ti.func
    def acceleration(self, k: ti.i32, w: ti.f32, w_set: ti.f32, v_axis: ti.f32) -> ti.f32:
        """dw/dt (rad/s^2) of drive k's shaft: (Q_e - Q / (i eta_g)) / I."""
        q_e, _ = self.engine_torque(k, w, w_set)
        _, q = self.open_water(k, w, v_axis)
        return (q_e - self.gear_loss[k] * q) / self.inertia[k]

    @ti.func
    def step(self, k: ti.i32, w: ti.f32, w_set: ti.f32, v_axis: ti.f32, dt: ti.f32):
        """Drive k after one sub-step of dt (s) from engine speed w at set-point w_set (rad/s) with
        the axial inflow v_axis (m/s): (w+ (rad/s), thrust on the boat (1 - t) T (N), Q (N m),
        P_D (W), rack (-)), the loads at w+."""
        h = DERIVATIVE_STEP * ti.max(ti.abs(w), self.idle[k])
        slope = (
            self.acceleration(k, w + h, w_set, v_axis) - self.acceleration(k, w - h, w_set, v_axis)
        ) / (2.0 * h)
        f = self.acceleration(k, w, w_set, v_axis)
        w_new = w + dt * f / (1.0 - dt * ti.min(slope, 0.0))
        thrust, torque = self.open_water(k, w_new, v_axis)
        _, rack = self.engine_torque(k, w_new, w_set)
        power = w_new / self.ratio[k] * torque  # 2 pi n Q
        return w_new, self.deduction[k] * thrust, torque, power, rack
