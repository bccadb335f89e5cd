"""Boats in a high sea: the fused step stays finite and bounded, and idle boats drift downwind.

Sea: a fully developed Pierson-Moskowitz sea of a 15 m/s wind (Hs = 0.21 U^2/g ~ 4.8 m, peak
wavelength ~190 m) on a 256 m tile, with the same wind in the air, toward 0.4 rad.
"""

import math

import numpy as np
import pytest
import torch

from taichi_ocean import runtime

runtime.init("cpu")

from taichi_ocean.ocean import SeaStates  # noqa: E402
from vessel.sim import VesselSim  # noqa: E402

WIND_MS = 15.0
WIND_DIR = 0.4


def run_high_sea(num_boats: int, seconds: float) -> None:
    sea = SeaStates(256.0, 256, [WIND_MS], [WIND_DIR], seed=2)
    assert sea.significant_wave_height(0) > 3.5
    sim = VesselSim(num_boats, water=sea, seed=3)
    rng = np.random.default_rng(4)
    sim.reset(
        torch.arange(num_boats),
        heading=torch.tensor(rng.uniform(-math.pi, math.pi, num_boats)),
        position=torch.tensor(rng.uniform(-500.0, 500.0, (num_boats, 2))),
        wind_speed_ms=WIND_MS,
        wind_direction_rad=WIND_DIR,
    )
    driven = torch.arange(num_boats) % 2 == 0  # half under way with random helm, half adrift
    max_rpm = sim.boat.drives[0].max_rpm
    max_angle = sim.boat.drives[0].max_angle_rad
    sim.commands[driven, :, 0] = max_rpm
    sim.commands[driven, :, 1] = torch.tensor(
        rng.uniform(-max_angle, max_angle, (int(driven.sum()), 1)), dtype=torch.float32
    )
    start = sim.state.position.clone()
    s = sim.state
    for i in range(int(seconds / sim.config.step_s)):
        sim.step()
        if i % 20 == 0 or i == int(seconds / sim.config.step_s) - 1:
            assert torch.all(torch.isfinite(s.buffer)), f"non-finite state at t = {sim.time:.2f} s"
            assert torch.all(torch.isfinite(sim.last_loads))
            assert s.velocity.norm(dim=1).max() < 40.0
            assert s.omega.norm(dim=1).max() < 5.0
            assert s.position[:, 2].abs().max() < 15.0
    # Boats adrift are pushed downwind/downwave (wind, wave drift, Froude-Krylov surge).
    drift = (s.position[~driven, :2] - start[~driven, :2]) @ torch.tensor(
        [math.cos(WIND_DIR), math.sin(WIND_DIR)]
    )
    assert drift.mean() > 0.0


@pytest.mark.slow  # 28 s on the calibrated boat
def test_a_few_boats_in_a_high_sea_for_20_s():
    run_high_sea(8, 20.0)


@pytest.mark.slow
def test_1024_boats_in_a_high_sea_for_60_s():
    run_high_sea(1024, 60.0)
