"""The L1-L5 drive losses of thesis sec. 4.2: one drive hit per boat, seeded, and their mix."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats

from autopilot.control.capability import healthy_capability
from autopilot.sim.losses import (
    CAPABILITY_CASES,
    CapabilityRandomConfig,
    capability_block,
    capability_case,
    random_capability,
)
from taichi_ocean.config import ConfigError, from_dict

THESIS_CASES = {
    "L1": (0.5, 1.0),
    "L2": (0.0, 1.0),
    "L3": (1.0, 0.5),
    "L4": (1.0, 0.0),
    "L5": (0.5, 0.5),
}


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("name", sorted(THESIS_CASES))
def test_case_hits_exactly_one_drive_with_the_thesis_fractions(name):
    num_boats = 4000
    block = capability_case(name, num_boats, 2, _gen(1))
    assert block.shape == (num_boats, 2, 2)
    expected = np.array(THESIS_CASES[name])
    hit = np.abs(block.numpy() - 1.0).sum(-1) > 0  # (B, 2): drive differs from healthy
    assert np.all(hit.sum(-1) == 1)
    assert np.allclose(block.numpy()[hit], expected)
    assert np.allclose(block.numpy()[~hit], 1.0)
    # "added randomly to one of the two drivelines with a 50 % probability": a fair coin per boat.
    first = int(hit[:, 0].sum())
    assert stats.binomtest(first, num_boats, 0.5).pvalue > 1e-3


def test_case_draws_are_seeded():
    a = capability_case("L2", 64, 2, _gen(7))
    b = capability_case("L2", 64, 2, _gen(7))
    c = capability_case("L2", 64, 2, _gen(8))
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


@pytest.mark.parametrize("name", sorted(THESIS_CASES))
def test_a_block_on_given_drives_carries_the_thesis_fractions_there(name):
    drive = torch.tensor([0, 1, 2, 1])
    block = capability_block(name, drive, 3).numpy()
    expected = np.ones((4, 3, 2))
    expected[np.arange(4), drive.numpy()] = THESIS_CASES[name]
    np.testing.assert_array_equal(block, expected)
    with pytest.raises(ValueError, match="drive"):
        capability_block(name, torch.tensor([3]), 3)


def test_healthy_case_and_block():
    assert torch.equal(capability_case("healthy", 5, 3, _gen(0)), torch.ones(5, 3, 2))
    assert torch.equal(healthy_capability(5, 3), torch.ones(5, 3, 2))


def test_unknown_case_lists_the_valid_options():
    with pytest.raises(ValueError, match=r"L6.*valid options: healthy, L1, L2, L3, L4, L5"):
        capability_case("L6", 4, 2, _gen(0))
    with pytest.raises(ValueError, match="num_boats"):
        capability_case("L1", 0, 2, _gen(0))


def test_random_capability_frequencies_follow_the_weights():
    config = CapabilityRandomConfig(
        weight_healthy=4.0,
        weight_l1=1.0,
        weight_l2=1.0,
        weight_l3=2.0,
        weight_l4=0.0,
        weight_l5=2.0,
    )
    num_boats = 20000
    block, case = random_capability(num_boats, 2, _gen(3), config)
    weights = np.array([4.0, 1.0, 1.0, 2.0, 0.0, 2.0])
    counts = np.bincount(case.numpy(), minlength=6)
    assert counts[4] == 0
    keep = weights > 0
    expected = weights[keep] / weights.sum() * num_boats
    assert stats.chisquare(counts[keep], expected).pvalue > 1e-3
    # Every boat's block is its case on one drive, healthy elsewhere.
    names = ["healthy", "L1", "L2", "L3", "L4", "L5"]
    table = np.array([(1.0, 1.0)] + [THESIS_CASES[n] for n in names[1:]])
    fractions = table[case.numpy()]  # (B, 2)
    arr = block.numpy()
    affected = np.abs(arr - 1.0).sum(-1) > 0
    assert np.all(affected.sum(-1) == (case.numpy() != 0).astype(int))
    assert np.allclose(arr.min(axis=1), fractions)  # the lossy drive carries the fractions
    assert np.allclose(arr.max(axis=1), 1.0)
    again, _ = random_capability(num_boats, 2, _gen(3), config)
    assert torch.equal(block, again)


def test_random_config_validation():
    good = dict(
        weight_healthy=1.0,
        weight_l1=0.0,
        weight_l2=0.0,
        weight_l3=0.0,
        weight_l4=0.0,
        weight_l5=0.0,
    )
    assert set(from_dict(CapabilityRandomConfig, good).weights()) == set(CAPABILITY_CASES)
    with pytest.raises(ConfigError, match=r"test\.toml.*weight_l3"):
        from_dict(CapabilityRandomConfig, {**good, "weight_l3": -1.0}, "test.toml")
    with pytest.raises(ConfigError, match="at least one"):
        from_dict(CapabilityRandomConfig, {**good, "weight_healthy": 0.0}, "test.toml")
