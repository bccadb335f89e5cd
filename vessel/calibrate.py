"""Thrust calibration: the drives' ``thrust_scale`` that makes the calm-water top speed the configured one.

The thrust table (thesis Fig. 3.7) has no published numbers and the hull coefficients of eq. 3.10 are
estimates, so the simulated top speed at max rpm is whatever they give. :func:`calibrate_thrust_scale`
scales the thrust of every drive by one factor until the simulated steady straight-line speed at max
rpm, on calm water in still air (the Isherwood loads of the boat's own apparent wind remain), equals
``BoatConfig.top_speed_ms``. The steady speed follows thrust = resistance(U), so the factor is found
by a secant iteration on ``log(scale)`` vs ``log(U)`` (resistance grows roughly as U^2 there).

It is the thesis model's calibration (``vessel/boats/test_boat_thesis.toml``, the default here): a
boat whose drives have a propulsion model (engine, governor and propellers, the shipped boat) has no
free thrust scale and is refused. Run ``python -m vessel.calibrate`` to print the factor (and
``--write`` to store it in the boat TOML).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path

import torch

from vessel.config import THESIS_BOAT_TOML, BoatConfig, load_boat_config


@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate_thrust_scale`."""

    thrust_scale: float
    """Factor on every drive's thrust table (-)."""
    top_speed_ms: float
    """Simulated calm-water top speed with it (m/s)."""
    target_ms: float
    """The configured top speed (m/s)."""
    iterations: int
    """Simulations run (-)."""


def calm_air(boat: BoatConfig) -> BoatConfig:
    """The boat in still air: no mean wind, no gusts (its own apparent wind still loads it)."""
    wind = dataclasses.replace(
        boat.wind,
        mean_speed_kn=0.0,
        initial_gust_kn=0.0,
        speed_noise_std_kn=0.0,
        direction_noise_std_deg=0.0,
    )
    return dataclasses.replace(boat, wind=wind)


def with_thrust_scale(boat: BoatConfig, scale: float) -> BoatConfig:
    """The boat with every drive's ``thrust_scale`` set to ``scale``."""
    return dataclasses.replace(
        boat, drives=tuple(dataclasses.replace(d, thrust_scale=float(scale)) for d in boat.drives)
    )


def steady_speed(
    sim, start_speed_ms: float, settle_s: float = 20.0, max_s: float = 400.0, tol_ms: float = 2e-3
) -> float:
    """Straight-line steady surge speed (m/s) of boat 0 of ``sim`` at max rpm, straight drives.

    Starts at ``start_speed_ms`` with the drives already at max rpm and steps until the speed changes
    by less than ``tol_ms`` over ``settle_s`` seconds (or ``max_s`` pass).
    """
    max_rpm = torch.tensor([d.max_rpm for d in sim.boat.drives], device=sim.device)
    drives = torch.stack([max_rpm, torch.zeros_like(max_rpm)], dim=-1)[None]
    sim.reset(
        torch.tensor([0], device=sim.device),
        velocity_body=torch.tensor([start_speed_ms, 0.0, 0.0], device=sim.device),
        drives=drives,
        wind_speed_ms=0.0,
        wind_direction_rad=0.0,
    )
    window = max(1, int(round(settle_s / sim.config.step_s)))
    previous = start_speed_ms
    for _ in range(int(max_s / settle_s)):
        for _ in range(window):
            sim.step()
        speed = float(sim.state.surge[0])
        if not math.isfinite(speed):
            raise RuntimeError(f"calibration run diverged (speed {speed})")
        if abs(speed - previous) < tol_ms:
            return speed
        previous = speed
    return speed


def calibrate_thrust_scale(
    boat: BoatConfig | None = None,
    sim_config=None,
    hull=None,
    rtol: float = 1e-3,
    max_iter: int = 8,
) -> Calibration:
    """Find the thrust scale giving the configured calm-water top speed (see the module doc).

    Raises:
        RuntimeError: when the iteration does not reach ``rtol`` within ``max_iter`` simulations.
        ValueError: for a boat whose drives have a propulsion model (no free thrust scale).
    """
    from vessel.sim import VesselSim

    boat = calm_air(boat if boat is not None else load_boat_config(THESIS_BOAT_TOML))
    if any(d.propulsion for d in boat.drives):
        raise ValueError(
            f"{boat.name}: its drives have a propulsion model, so thrust follows engine, governor "
            "and propellers and there is no thrust scale to calibrate"
        )
    target = boat.top_speed_ms
    scale = boat.drives[0].thrust_scale
    sim = VesselSim(1, boat=boat, sim=sim_config, hull=hull, wind=True)
    points: list[tuple[float, float]] = []  # (log scale, log speed)
    speed = target
    for it in range(1, max_iter + 1):
        sim.drive_model.set_thrust_scale(scale)
        speed = steady_speed(sim, start_speed_ms=speed)
        if abs(speed / target - 1.0) < rtol:
            return Calibration(scale, speed, target, it)
        points.append((math.log(scale), math.log(speed)))
        if len(points) == 1:
            log_scale = points[0][0] + 2.0 * (math.log(target) - points[0][1])  # R ~ U^2
        else:
            (s0, u0), (s1, u1) = points[-2], points[-1]
            slope = (u1 - u0) / (s1 - s0) if s1 != s0 else 0.5
            log_scale = s1 + (math.log(target) - u1) / max(slope, 1e-3)
        scale = math.exp(log_scale)
    raise RuntimeError(
        f"thrust calibration did not converge in {max_iter} runs: scale {scale:.4g} "
        f"gives {speed:.4g} m/s, target {target:.4g} m/s"
    )


_SCALE_LINE = re.compile(r"^(thrust_scale\s*=\s*)([-+0-9.eE]+)", re.MULTILINE)


def write_thrust_scale(path: str | Path, scale: float) -> int:
    """Set every ``thrust_scale = ...`` line of a boat TOML to ``scale``, keeping comments.

    Returns the number of lines changed. Raises ValueError if the file has none.
    """
    path = Path(path)
    text = path.read_text()
    new, count = _SCALE_LINE.subn(lambda m: f"{m.group(1)}{scale:.4f}", text)
    if count == 0:
        raise ValueError(f"{path}: no 'thrust_scale = ...' line to set")
    path.write_text(new)
    return count


def main(argv: list[str] | None = None) -> None:
    """Print (and with ``--write`` store) the calibrated thrust scale of a boat TOML."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "toml", nargs="?", default=THESIS_BOAT_TOML, help="boat TOML (default: the thesis model)"
    )
    parser.add_argument("--write", action="store_true", help="write the factor into the TOML")
    args = parser.parse_args(argv)
    from taichi_ocean import runtime

    runtime.init()
    boat = load_boat_config(args.toml)
    try:
        result = calibrate_thrust_scale(boat)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    print(
        f"thrust_scale = {result.thrust_scale:.4f}: top speed {result.top_speed_ms:.3f} m/s "
        f"(target {result.target_ms:.3f} m/s) after {result.iterations} runs"
    )
    if args.write:
        write_thrust_scale(boat.source, result.thrust_scale)


if __name__ == "__main__":
    main()
