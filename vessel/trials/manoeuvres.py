"""Standard sea-trial manoeuvres of the simulated boat (ITTC 7.5-04-02-01; IMO MSC.137(76)).

Every trial runs its cases as boats of one :class:`vessel.sim.VesselSim` in calm water and still
air (the boat's own apparent wind still loads it), with both drives commanded alike. The records
stay on the device during a run; one copy at the end gives the figures.

* :func:`speed_power`: steady straight speed, trim and thrust per rpm (thrust = resistance then).
* :func:`turning`: turning circles from the approach speed at each drive angle, to port and to
  starboard: steady speed, yaw rate, drift, heel, radius; advance and tactical diameter.
* :func:`zigzag`: the delta/delta zig-zag (drive angle delta, execute at delta of heading change):
  first and second overshoot angles.
* :func:`crash_stop`: full astern from the approach speed: track reach, head reach and time.
* :func:`acceleration`: from rest at full rpm: time to a fraction of the top speed.

Signs: a positive drive angle turns the boat to starboard (vessel.config.DriveConfig); the rows say
``side`` instead. Drift is positive with the bow inside the turn, heel positive into the turn, trim
positive bow up.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from taichi_ocean.config import load_toml
from taichi_ocean.units import deg_to_rad, ms_to_knots, rad_to_deg
from vessel.calibrate import calm_air
from vessel.config import BoatConfig
from vessel.rigid_body import euler_from_quaternion, heading_from_quaternion
from vessel.trials.drag import resistance_parts

DEFAULT_TRIALS_TOML = Path(__file__).with_name("trials.toml")
"""The shipped trial settings."""

SIDES = ("starboard", "port")
"""Turn directions: a positive drive angle turns to starboard."""


@dataclass(frozen=True)
class TrialConfig:
    """Durations and thresholds of the manoeuvres (``vessel/trials/trials.toml``)."""

    approach_s: float
    """Straight run at the trial rpm before a manoeuvre, s."""
    steady_window_s: float
    """Steady values are means over this last part of a run, s."""
    turn_s: float
    """Duration of a turning circle after the execute, s."""
    zigzag_s: float
    """Longest zig-zag run after the execute, s."""
    stop_s: float
    """Longest crash stop, s."""
    stop_speed_ms: float
    """The crash stop ends below this speed over ground, m/s."""
    accel_s: float
    """Longest acceleration run, s."""
    accel_fraction: float
    """The acceleration trial times 0 to this fraction of the top speed, -."""
    speed_settle_s: float
    """A speed-power row is steady when its speed changes less than speed_tol_ms over this, s."""
    speed_tol_ms: float
    """Speed change that counts as steady, m/s."""
    speed_max_s: float
    """Longest run of a speed-power row, s."""
    speed_search_rows: int
    """Rows of the speed-power run that :func:`rpm_for_speed` interpolates in, count."""
    speed_search_tol: float
    """Relative speed error at which :func:`rpm_for_speed` stops refining, -."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"trial setting {f.name} must be > 0, got {value}")
        if self.accel_fraction >= 1.0:
            raise ValueError(f"accel_fraction must be < 1, got {self.accel_fraction}")
        if self.steady_window_s >= self.turn_s:
            raise ValueError("steady_window_s must be shorter than turn_s")


def load_trial_config(path: str | Path | None = None) -> TrialConfig:
    """Load :class:`TrialConfig` (default: the shipped ``trials.toml``)."""
    return load_toml(TrialConfig, DEFAULT_TRIALS_TOML if path is None else path)


def loaded(boat: BoatConfig, mass_kg: float) -> BoatConfig:
    """``boat`` at displacement ``mass_kg``: the moments of inertia scaled by the same ratio (the
    radii of gyration kept, as if the load were spread like the boat's own mass), the CG kept.

    Raises:
        ValueError: ``mass_kg`` is not a positive number.
    """
    if not (math.isfinite(mass_kg) and mass_kg > 0.0):
        raise ValueError(f"mass must be a positive number of kg, got {mass_kg}")
    ratio = mass_kg / boat.mass_kg
    return dataclasses.replace(
        boat, mass_kg=float(mass_kg), inertia_kgm2=tuple(i * ratio for i in boat.inertia_kgm2)
    )


def trial_boat(boat: BoatConfig, mass_kg: float | None = None) -> BoatConfig:
    """``boat`` in still air, optionally :func:`loaded` to ``mass_kg``."""
    boat = calm_air(boat)
    return boat if mass_kg is None else loaded(boat, mass_kg)


class _Run:
    """B boats of one simulator with a per-step record of their motion, on the device."""

    def __init__(self, boat: BoatConfig, num_boats: int, sim_config=None, hull=None) -> None:
        from vessel.panelling import simulation_hull
        from vessel.sim import VesselSim
        from vessel.sim_config import load_sim_config

        sim_config = sim_config if sim_config is not None else load_sim_config()
        if hull is None:  # the hull certification and training simulate
            hull, _ = simulation_hull(boat, sim_config.panelling)
        self.sim = VesselSim(num_boats, boat=boat, sim=sim_config, hull=hull, wind=True)
        self.hull, self.sim_config = hull, sim_config
        self.boat = boat
        self.dt = self.sim.config.step_s
        self.max_rpm = torch.tensor([d.max_rpm for d in boat.drives], device=self.sim.device)

    def steps(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.dt)))

    def start(self, speed_ms: torch.Tensor | float, rpm: torch.Tensor | float) -> None:
        """Every boat at heading 0, straight drives at ``rpm`` (B,) and surge ``speed_ms`` (B,)."""
        sim, b = self.sim, self.sim.num_boats
        rpm_b = torch.as_tensor(rpm, dtype=torch.float32, device=sim.device).expand(b)
        speed_b = torch.as_tensor(speed_ms, dtype=torch.float32, device=sim.device).expand(b)
        drives = torch.zeros(b, len(self.boat.drives), 2, device=sim.device)
        drives[..., 0] = rpm_b[:, None]
        velocity = torch.zeros(b, 3, device=sim.device)
        velocity[:, 0] = speed_b
        sim.reset(
            torch.arange(b, device=sim.device),
            velocity_body=velocity,
            drives=drives,
            wind_speed_ms=0.0,
            wind_direction_rad=0.0,
        )

    def command(self, rpm: torch.Tensor | float, angle: torch.Tensor | float) -> None:
        """Both drives of every boat to (``rpm``, ``angle`` rad), scalars or (B,)."""
        cmd = self.sim.commands
        cmd[..., 0] = torch.as_tensor(rpm, dtype=cmd.dtype, device=cmd.device).reshape(-1, 1)
        cmd[..., 1] = torch.as_tensor(angle, dtype=cmd.dtype, device=cmd.device).reshape(-1, 1)

    def drag_breakdown(self) -> list[dict[str, float]]:
        """Per boat, the forces against its motion now, N, by part (:mod:`vessel.trials.drag`;
        slamming is left out, zero in steady calm-water running)."""
        return [
            {
                "hull_pressure": p.hydrostatic_n + p.pressure_drag_n,
                "friction": p.friction_n,
                "legs": p.legs_n,
                "air": p.hull_air_n,
                "wind": p.wind_n,
            }
            for p in resistance_parts(self.sim, self.hull, self.sim_config)
        ]

    def motion(self) -> torch.Tensor:
        """(B, 8): x, y, heading, speed over ground, surge, sway, roll, pitch (m, rad, m/s)."""
        st = self.sim.state
        euler = euler_from_quaternion(st.quaternion)
        v = st.velocity_body
        return torch.stack(
            (
                st.position[:, 0],
                st.position[:, 1],
                heading_from_quaternion(st.quaternion),
                st.speed_over_ground,
                v[:, 0],
                v[:, 1],
                euler[:, 0],
                euler[:, 1],
            ),
            dim=-1,
        )

    def record(self, seconds: float, each_step=None) -> np.ndarray:
        """Step ``seconds`` and return the record (steps, B, 8) (:meth:`motion` after each step);
        ``each_step(i, motion)`` may set the commands from the motion, on the device."""
        n = self.steps(seconds)
        out = torch.empty(n, self.sim.num_boats, 8, device=self.sim.device)
        for i in range(n):
            self.sim.step()
            out[i] = self.motion()
            if each_step is not None:
                each_step(i, out[i])
        return out.cpu().numpy().astype(np.float64)


def _heading_change(record: np.ndarray) -> np.ndarray:
    """(steps, B) heading change since the first sample, unwrapped, rad (positive to port)."""
    psi = np.unwrap(record[..., 2], axis=0)
    return psi - psi[0]


@dataclass(frozen=True)
class SpeedRow:
    """One steady straight run of :func:`speed_power`."""

    rpm: float
    speed_mps: float
    speed_kn: float
    trim_deg: float
    """Pitch, bow up positive, deg."""
    thrust_n: float
    """Both drives' thrust on the boat at this rpm, N: the drive table's, or with propulsion models
    their (1 - t) T at the end of the run (``VesselSim.drive_output``)."""
    resistance_n: float
    """Steady: equal to the thrust, N."""
    effective_power_w: float
    """Resistance x speed, W."""
    shaft_power_w: float | None
    """Both drives' delivered power 2 pi n Q at the end of the run, W; None for drive tables."""
    engine_rpm: float | None
    """The drives' mean engine speed at the end of the run (``rpm`` is the governor set-point), rpm;
    None for drive tables (their shaft turns at ``rpm``)."""
    steady: bool
    """The speed settled within the run."""
    drag_breakdown_n: dict[str, float]
    """The resistance by part at the end of the run, N (:meth:`_Run.drag_breakdown`)."""
    added_resistance_n: float | None = None
    """In head seas (``ap trials speed --hs``): the mean added resistance at this row's calm-water
    speed, N (:mod:`vessel.trials.head_seas`); None in calm water."""
    impact_accel_cg_g: float | None = None
    """In head seas: the average impact acceleration at the CG, g above the 1 g baseline; None in
    calm water (and NaN, JSON null, without impacts)."""
    impact_accel_bow_g: float | None = None
    """In head seas: the average impact acceleration at the bow point, g; None in calm water."""


def speed_power(
    boat: BoatConfig,
    rpms: Sequence[float],
    config: TrialConfig | None = None,
    sim_config=None,
    hull=None,
) -> list[SpeedRow]:
    """Steady straight-line speed, trim and resistance at each shaft speed in ``rpms``."""
    cfg = config or load_trial_config()
    rpm = np.asarray(rpms, dtype=np.float64)
    if rpm.ndim != 1 or rpm.size == 0 or np.any(rpm < 0) or np.any(rpm > min(_max_rpms(boat))):
        raise ValueError(f"rpms must lie in [0, {min(_max_rpms(boat))}], got {list(rpms)}")
    run = _Run(boat, rpm.size, sim_config, hull)
    guess = boat.top_speed_ms * rpm / max(_max_rpms(boat))
    run.start(torch.as_tensor(guess), torch.as_tensor(rpm))
    run.command(torch.as_tensor(rpm), 0.0)
    previous = guess
    window = cfg.speed_settle_s
    steady = np.zeros(rpm.size, dtype=bool)
    elapsed = 0.0
    rec = None
    while elapsed < cfg.speed_max_s and not steady.all():
        rec = run.record(window)
        elapsed += window
        speed = rec[-1, :, 4]
        steady = np.abs(speed - previous) < cfg.speed_tol_ms
        previous = speed
    assert rec is not None
    last = rec[-run.steps(min(cfg.steady_window_s, window)) :]
    breakdown = run.drag_breakdown()
    sim = run.sim
    shaft_power: list[float | None]
    engine_rpm: list[float | None]
    if sim.drive_output is None:
        thrust = [float(sum(d.thrust_n(r) for d in boat.drives)) for r in rpm]
        shaft_power = engine_rpm = [None] * rpm.size
    else:
        from vessel.propulsion.kernel import OUTPUT_POWER, OUTPUT_THRUST

        out = sim.drive_output.sum(dim=1).double().cpu().numpy()
        thrust = out[:, OUTPUT_THRUST].tolist()
        shaft_power = out[:, OUTPUT_POWER].tolist()
        engine_rpm = sim.state.drives[..., 0].mean(dim=1).double().cpu().tolist()
    rows = []
    for i, r in enumerate(rpm):
        speed = float(last[:, i, 4].mean())
        rows.append(
            SpeedRow(
                rpm=float(r),
                speed_mps=speed,
                speed_kn=ms_to_knots(speed),
                trim_deg=float(rad_to_deg(-last[:, i, 7].mean())),
                thrust_n=thrust[i],
                resistance_n=thrust[i],
                effective_power_w=thrust[i] * speed,
                shaft_power_w=shaft_power[i],
                engine_rpm=engine_rpm[i],
                steady=bool(steady[i]),
                drag_breakdown_n=breakdown[i],
            )
        )
    return rows


def rpm_for_speed(
    boat: BoatConfig,
    speed_ms: float,
    config: TrialConfig | None = None,
    sim_config=None,
    hull=None,
) -> float:
    """The shaft speed (rpm) at which ``boat`` runs straight at ``speed_ms`` (m/s) in calm water.

    A speed-power run over ``config.speed_search_rows`` rpms from max / rows to max brackets the
    speed; then the rpm is interpolated between the two nearest measured rows and measured again
    until the steady speed is within ``config.speed_search_tol`` of the target (the curve is not
    straight: it has the planing hump). At most ``config.speed_search_rows`` refinements.

    Raises:
        ValueError: the speed is not positive or beyond what max rpm gives.
    """
    cfg = config or load_trial_config()
    if not (math.isfinite(speed_ms) and speed_ms > 0.0):
        raise ValueError(f"the approach speed must be a positive number, got {speed_ms} m/s")
    top = min(_max_rpms(boat))
    rpms = list(np.linspace(top / cfg.speed_search_rows, top, cfg.speed_search_rows))
    speeds = [r.speed_mps for r in speed_power(boat, rpms, cfg, sim_config, hull)]
    if speed_ms > speeds[-1]:
        raise ValueError(
            f"the boat makes at most {ms_to_knots(speeds[-1]):.1f} kn at {top:.0f} rpm; "
            f"{ms_to_knots(speed_ms):.1f} kn asked"
        )
    rpms, speeds = [0.0, *rpms], [0.0, *speeds]
    rpm = float(np.interp(speed_ms, speeds, rpms))
    for _ in range(cfg.speed_search_rows):
        (row,) = speed_power(boat, [rpm], cfg, sim_config, hull)
        if abs(row.speed_mps - speed_ms) <= cfg.speed_search_tol * speed_ms:
            break
        order = np.argsort([*speeds, row.speed_mps])
        rpms, speeds = (
            list(np.asarray([*rpms, rpm])[order]),
            list(np.asarray([*speeds, row.speed_mps])[order]),
        )
        rpm = float(np.interp(speed_ms, speeds, rpms))
    return rpm


def _approach_start(boat: BoatConfig, rpm: float, approach_speed_ms: float | None) -> float:
    """The speed (m/s) a manoeuvre's approach starts at: ``approach_speed_ms`` (the steady speed at
    ``rpm``, where known: :func:`rpm_for_speed`), else the top speed scaled by rpm (a guess the
    approach run corrects)."""
    if approach_speed_ms is not None:
        return approach_speed_ms
    return boat.top_speed_ms * rpm / max(_max_rpms(boat))


def _max_rpms(boat: BoatConfig) -> list[float]:
    return [d.max_rpm for d in boat.drives]


def _drive_angles(boat: BoatConfig, angles_deg: Sequence[float]) -> list[float]:
    """``angles_deg`` as floats, each in (0, the smallest max drive angle] deg, else ValueError."""
    angles = [float(a) for a in angles_deg]
    limit = min(d.max_angle_deg for d in boat.drives)
    if not angles or any(not 0.0 < a <= limit for a in angles):
        raise ValueError(f"drive angles must lie in (0, {limit:g}] deg, got {angles}")
    return angles


@dataclass(frozen=True)
class TurnRow:
    """One turning circle of :func:`turning`."""

    drive_angle_deg: float
    side: str
    """``port`` or ``starboard``."""
    approach_speed_mps: float
    speed_mps: float
    """Steady speed over ground in the turn."""
    speed_fraction: float
    """Steady speed over the approach speed."""
    yaw_rate_deg_s: float
    """Steady rate of turn, deg/s (its magnitude)."""
    drift_deg: float
    """Steady drift angle, bow inside the turn positive, deg."""
    heel_deg: float
    """Steady heel, into the turn positive, deg."""
    radius_m: float
    """Steady turning radius U / r, m."""
    advance_m: float
    """Along the approach course from the execute to 90 deg of heading change, m."""
    transfer_m: float
    """Across the approach course at 90 deg of heading change, m."""
    tactical_diameter_m: float
    """Across the approach course at 180 deg of heading change, m."""
    lateral_accel_g: float
    """U r / g in the steady turn."""
    drag_breakdown_n: dict[str, float]
    """The resistance by part at the end of the turn, N (:meth:`_Run.drag_breakdown`)."""


def turning(
    boat: BoatConfig,
    angles_deg: Sequence[float],
    config: TrialConfig | None = None,
    rpm: float | None = None,
    sim_config=None,
    hull=None,
    approach_speed_ms: float | None = None,
) -> list[TurnRow]:
    """Turning circles at each drive angle in ``angles_deg`` (> 0), to starboard and to port, from a
    steady straight approach at ``rpm`` (default every drive's max), started at
    ``approach_speed_ms`` (default a guess, :func:`_approach_start`)."""
    cfg = config or load_trial_config()
    angles = _drive_angles(boat, angles_deg)
    rpm = min(_max_rpms(boat)) if rpm is None else float(rpm)
    cases = [(a, side) for a in angles for side in SIDES]
    run = _Run(boat, len(cases), sim_config, hull)
    run.start(_approach_start(boat, rpm, approach_speed_ms), rpm)
    run.command(rpm, 0.0)
    approach = run.record(cfg.approach_s)
    sign = torch.tensor([1.0 if side == "starboard" else -1.0 for _, side in cases])
    run.command(rpm, sign * torch.tensor([deg_to_rad(a) for a, _ in cases]))
    rec = run.record(cfg.turn_s)
    breakdown = run.drag_breakdown()
    return [
        _turn_row(a, side, approach[-1, i], rec[:, i], run, cfg, boat.g, breakdown[i])
        for i, (a, side) in enumerate(cases)
    ]


def _turn_row(
    angle, side, at_execute, rec, run: _Run, cfg: TrialConfig, g: float, breakdown
) -> TurnRow:
    """Figures of one boat's turn from its record (steps, 8) after the execute."""
    x0, y0, psi0, u0 = at_execute[0], at_execute[1], at_execute[2], at_execute[3]
    dpsi = _heading_change(np.concatenate(([at_execute], rec))[:, None])[1:, 0]
    turn = np.abs(dpsi)
    along = (rec[:, 0] - x0) * math.cos(psi0) + (rec[:, 1] - y0) * math.sin(psi0)
    across = np.abs(-(rec[:, 0] - x0) * math.sin(psi0) + (rec[:, 1] - y0) * math.cos(psi0))
    steady = slice(-run.steps(cfg.steady_window_s), None)
    speed = float(rec[steady, 3].mean())
    rate = float(np.abs(np.gradient(dpsi, run.dt)[steady]).mean())
    into = 1.0 if side == "starboard" else -1.0  # starboard turn: roll > 0 heels into it
    drift = float(np.arctan2(rec[steady, 5], rec[steady, 4]).mean()) * into
    heel = float(rec[steady, 6].mean()) * into

    def at(threshold_rad, values):
        hit = np.nonzero(turn >= threshold_rad)[0]
        return float(values[hit[0]]) if hit.size else math.nan

    return TurnRow(
        drive_angle_deg=angle,
        side=side,
        approach_speed_mps=float(u0),
        speed_mps=speed,
        speed_fraction=speed / float(u0),
        yaw_rate_deg_s=float(rad_to_deg(rate)),
        drift_deg=float(rad_to_deg(drift)),
        heel_deg=float(rad_to_deg(heel)),
        radius_m=speed / rate if rate > 0 else math.inf,
        advance_m=at(math.pi / 2, along),
        transfer_m=at(math.pi / 2, across),
        tactical_diameter_m=at(math.pi, across),
        lateral_accel_g=speed * rate / g,
        drag_breakdown_n=breakdown,
    )


@dataclass(frozen=True)
class ZigzagRow:
    """One delta/delta zig-zag of :func:`zigzag`."""

    drive_angle_deg: float
    """delta: the drive angle, and the heading change at which it is reversed, deg."""
    first_overshoot_deg: float
    """Heading beyond delta after the first reversal, deg."""
    second_overshoot_deg: float
    """Heading beyond delta after the second reversal, deg."""
    initial_turning_time_s: float
    """Execute to the first reversal, s."""
    period_s: float
    """Execute to the third reversal (one full zig-zag), s (NaN if not reached)."""


def zigzag(
    boat: BoatConfig,
    angles_deg: Sequence[float],
    config: TrialConfig | None = None,
    rpm: float | None = None,
    sim_config=None,
    hull=None,
    approach_speed_ms: float | None = None,
) -> list[ZigzagRow]:
    """delta/delta zig-zags (starboard first) at each ``angles_deg``, from a steady approach at
    ``rpm`` started at ``approach_speed_ms`` (defaults as :func:`turning`)."""
    cfg = config or load_trial_config()
    angles = _drive_angles(boat, angles_deg)
    rpm = min(_max_rpms(boat)) if rpm is None else float(rpm)
    run = _Run(boat, len(angles), sim_config, hull)
    dev = run.sim.device
    run.start(_approach_start(boat, rpm, approach_speed_ms), rpm)
    run.command(rpm, 0.0)
    approach = run.record(cfg.approach_s)
    delta = torch.tensor([deg_to_rad(a) for a in angles], device=dev)
    # Heading change to port is positive; the first leg turns to starboard (drive angle +delta).
    state = {
        "psi": torch.as_tensor(approach[-1, :, 2], dtype=torch.float32, device=dev),
        "change": torch.zeros(len(angles), device=dev),
        "reversals": torch.zeros(len(angles), dtype=torch.long, device=dev),
        "times": torch.full((len(angles), 3), math.nan, device=dev),
    }
    run.command(rpm, delta)

    def each_step(i: int, motion: torch.Tensor) -> None:
        step = torch.remainder(motion[:, 2] - state["psi"] + math.pi, 2 * math.pi) - math.pi
        state["psi"] = motion[:, 2]
        change = state["change"] = state["change"] + step
        n = state["reversals"]
        to_starboard = n % 2 == 0  # legs 0 and 2 steer to starboard (change falls)
        reverse = torch.where(to_starboard, change <= -delta, change >= delta) & (n < 3)
        state["times"][reverse, n[reverse]] = (i + 1) * run.dt
        n = state["reversals"] = n + reverse.long()
        angle = torch.where(n % 2 == 0, delta, -delta)
        run.command(rpm, angle)

    rec = run.record(cfg.zigzag_s, each_step)
    change = _heading_change(np.concatenate((approach[-1:], rec)))[1:]
    times = state["times"].cpu().numpy()
    rows = []
    for k, a in enumerate(angles):
        t1, t2, t3 = times[k]
        steps = np.arange(1, rec.shape[0] + 1) * run.dt
        leg1 = (steps >= t1) & (steps < (t2 if math.isfinite(t2) else math.inf))
        leg2 = (steps >= t2) & (steps < (t3 if math.isfinite(t3) else math.inf))
        first = rad_to_deg(-change[leg1, k].min()) - a if leg1.any() else math.nan
        second = rad_to_deg(change[leg2, k].max()) - a if leg2.any() else math.nan
        rows.append(
            ZigzagRow(
                drive_angle_deg=a,
                first_overshoot_deg=float(first),
                second_overshoot_deg=float(second),
                initial_turning_time_s=float(t1),
                period_s=float(t3),
            )
        )
    return rows


@dataclass(frozen=True)
class StopResult:
    """The crash stop of :func:`crash_stop`."""

    approach_speed_mps: float
    track_reach_m: float
    """Distance run along the track from the execute to the stop, m."""
    head_reach_m: float
    """Along the approach course from the execute to the stop, m."""
    lateral_deviation_m: float
    """Across the approach course at the stop, m."""
    time_s: float
    """Execute to the stop (speed below stop_speed_ms), s (NaN if not within stop_s)."""


def crash_stop(
    boat: BoatConfig,
    config: TrialConfig | None = None,
    rpm: float | None = None,
    sim_config=None,
    hull=None,
    approach_speed_ms: float | None = None,
) -> StopResult:
    """Full astern (every drive at -max rpm, straight) from the steady approach at ``rpm``
    started at ``approach_speed_ms`` (defaults as :func:`turning`)."""
    cfg = config or load_trial_config()
    top = min(_max_rpms(boat))
    rpm = top if rpm is None else float(rpm)
    run = _Run(boat, 1, sim_config, hull)
    run.start(_approach_start(boat, rpm, approach_speed_ms), rpm)
    run.command(rpm, 0.0)
    approach = run.record(cfg.approach_s)
    run.command(-top, 0.0)
    rec = run.record(cfg.stop_s)[:, 0]
    x0, y0, psi0, u0 = approach[-1, 0, :4]
    stopped = np.nonzero(rec[:, 3] < cfg.stop_speed_ms)[0]
    end = int(stopped[0]) if stopped.size else rec.shape[0] - 1
    path = np.concatenate(([[x0, y0]], rec[: end + 1, :2]))
    dx, dy = rec[end, 0] - x0, rec[end, 1] - y0
    return StopResult(
        approach_speed_mps=float(u0),
        track_reach_m=float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()),
        head_reach_m=float(dx * math.cos(psi0) + dy * math.sin(psi0)),
        lateral_deviation_m=float(abs(-dx * math.sin(psi0) + dy * math.cos(psi0))),
        time_s=float((end + 1) * run.dt) if stopped.size else math.nan,
    )


@dataclass(frozen=True)
class AccelResult:
    """The acceleration run of :func:`acceleration`."""

    target_speed_mps: float
    """The fraction of the boat's top speed timed to, m/s."""
    time_s: float
    """From rest to the target speed, s (NaN if not within accel_s)."""
    final_speed_mps: float
    """Speed at the end of the run, m/s."""


def acceleration(
    boat: BoatConfig, config: TrialConfig | None = None, sim_config=None, hull=None
) -> AccelResult:
    """From rest, drives commanded to max rpm at t = 0 (they spool up at their slew rate)."""
    cfg = config or load_trial_config()
    run = _Run(boat, 1, sim_config, hull)
    run.start(0.0, 0.0)
    run.command(min(_max_rpms(boat)), 0.0)
    rec = run.record(cfg.accel_s)[:, 0]
    target = cfg.accel_fraction * boat.top_speed_ms
    reached = np.nonzero(rec[:, 3] >= target)[0]
    return AccelResult(
        target_speed_mps=target,
        time_s=float((reached[0] + 1) * run.dt) if reached.size else math.nan,
        final_speed_mps=float(rec[-1, 3]),
    )
