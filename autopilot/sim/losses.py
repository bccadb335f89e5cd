"""The drive losses of thesis section 4.2 (L1-L5), drawn per boat with a seed.

A loss takes a fraction of the rpm and/or of the steering angle of one drive; which drive is a
uniform seeded draw per boat (sec. 4.2: "added randomly to one of the two drivelines with a 50 %
probability"). :func:`capability_case` builds one case for a batch of boats and
:func:`random_capability` mixes healthy boats and L1-L5 for training randomisation. The result is a
capability block (:mod:`autopilot.control.capability`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from autopilot.control.capability import check_sizes

HEALTHY = "healthy"
"""Name of the no-loss case (both fractions 1 on every drive)."""

CAPABILITY_CASES: dict[str, tuple[float, float]] = {
    # thesis sec. 4.2: (rpm fraction, angle fraction) of the one affected driveline
    HEALTHY: (1.0, 1.0),
    "L1": (0.5, 1.0),  # 50 % max velocity (rpm)
    "L2": (0.0, 1.0),  # 0 % max velocity (rpm)
    "L3": (1.0, 0.5),  # 50 % max rudder angle
    "L4": (1.0, 0.0),  # 0 % max rudder angle
    "L5": (0.5, 0.5),  # 50 % max velocity and rudder angle
}
"""The loss cases of thesis section 4.2, as the fractions applied to one drive of each boat."""


def _check_case(name: str) -> tuple[float, float]:
    try:
        return CAPABILITY_CASES[name]
    except KeyError:
        raise ValueError(
            f"unknown capability case {name!r}; valid options: {', '.join(CAPABILITY_CASES)}"
        ) from None


def _affected_drives(num_boats: int, n_drives: int, generator: torch.Generator) -> torch.Tensor:
    # thesis sec. 4.2: the loss is "added randomly to one of the two drivelines with a 50 %
    # probability", i.e. a uniform draw of the drive, independent per boat.
    return torch.randint(n_drives, (num_boats,), generator=generator, device=generator.device)


def _block_from_cases(fractions: torch.Tensor, drive: torch.Tensor, n_drives: int) -> torch.Tensor:
    """(B, 2) fractions applied to drive ``drive[b]`` of boat b; all other drives healthy."""
    hit = torch.nn.functional.one_hot(drive, n_drives).to(fractions.dtype).unsqueeze(-1)  # B,n,1
    return 1.0 + hit * (fractions.unsqueeze(1) - 1.0)


def capability_case(
    name: str,
    num_boats: int,
    n_drives: int,
    generator: torch.Generator,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """The capability block of thesis case ``name`` ("healthy", "L1" ... "L5") for every boat.

    Args:
        name: a key of :data:`CAPABILITY_CASES`.
        num_boats: B.
        n_drives: drives per boat.
        generator: seeded ``torch.Generator`` that draws, per boat, which drive carries the loss.
        device: where the result lives (default: the generator's device).

    Returns:
        float32 tensor (B, n_drives, 2) of (rpm fraction, angle fraction).
    """
    rpm_frac, angle_frac = _check_case(name)
    check_sizes(num_boats, n_drives)
    drive = _affected_drives(num_boats, n_drives, generator)
    fractions = torch.tensor([rpm_frac, angle_frac], device=drive.device).expand(num_boats, 2)
    block = _block_from_cases(fractions, drive, n_drives)
    return block.to(device) if device is not None else block


def capability_block(name: str, drive: torch.Tensor, n_drives: int) -> torch.Tensor:
    """The capability block (B, n_drives, 2) of case ``name`` on drive ``drive[b]`` of each boat
    (the drive drawn elsewhere: certify keys that draw by run)."""
    rpm_frac, angle_frac = _check_case(name)
    drive = torch.as_tensor(drive, dtype=torch.int64)
    check_sizes(int(drive.shape[0]), n_drives)
    if drive.numel() and (drive.min() < 0 or drive.max() >= n_drives):
        raise ValueError(f"drive indices must lie in [0, {n_drives})")
    fractions = torch.tensor([rpm_frac, angle_frac], device=drive.device).expand(drive.shape[0], 2)
    return _block_from_cases(fractions, drive, n_drives)


@dataclass(frozen=True)
class CapabilityRandomConfig:
    """How often each capability case is drawn when randomising capabilities for training.

    The weights are relative (they need not sum to 1) and must not all be zero.
    """

    weight_healthy: float
    """Relative frequency of boats with no loss (dimensionless, >= 0)."""
    weight_l1: float
    """Relative frequency of L1, 50 % rpm on one drive (dimensionless, >= 0)."""
    weight_l2: float
    """Relative frequency of L2, 0 % rpm on one drive (dimensionless, >= 0)."""
    weight_l3: float
    """Relative frequency of L3, 50 % angle on one drive (dimensionless, >= 0)."""
    weight_l4: float
    """Relative frequency of L4, 0 % angle on one drive (dimensionless, >= 0)."""
    weight_l5: float
    """Relative frequency of L5, 50 % rpm and angle on one drive (dimensionless, >= 0)."""

    def __post_init__(self) -> None:
        for name, value in self.weights().items():
            if not value >= 0.0:
                raise ValueError(f"weight_{name.lower()} must be >= 0, got {value}")
        if sum(self.weights().values()) <= 0.0:
            raise ValueError("at least one weight_* must be positive")

    def weights(self) -> dict[str, float]:
        """Case name -> relative weight, in the order of :data:`CAPABILITY_CASES`."""
        return {
            HEALTHY: self.weight_healthy,
            "L1": self.weight_l1,
            "L2": self.weight_l2,
            "L3": self.weight_l3,
            "L4": self.weight_l4,
            "L5": self.weight_l5,
        }


def random_capability(
    num_boats: int,
    n_drives: int,
    generator: torch.Generator,
    config: CapabilityRandomConfig,
    device: torch.device | str | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Draw a capability case per boat (healthy or L1-L5, by ``config``'s weights) and its drive.

    Returns:
        ``(block, case)``: the float32 capability block (B, n_drives, 2) and the int64 index (B,)
        of each boat's case in :data:`CAPABILITY_CASES` order (0 = healthy), for logging.
    """
    check_sizes(num_boats, n_drives)
    gen_device = generator.device
    weights = torch.tensor(list(config.weights().values()), dtype=torch.float64, device=gen_device)
    case = torch.multinomial(weights, num_boats, replacement=True, generator=generator)
    drive = _affected_drives(num_boats, n_drives, generator)
    table = torch.tensor(list(CAPABILITY_CASES.values()), device=gen_device)  # (cases, 2)
    block = _block_from_cases(table[case], drive, n_drives)
    if device is not None:
        return block.to(device), case.to(device)
    return block, case
