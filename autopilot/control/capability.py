"""The capabilities block of the control allocator (thesis sec. 3.3, Fig. 3.2) and the L1-L5 losses.

A capability block says how much of each drive is still available: per boat and per drive, the
fraction of its maximum rpm and the fraction of its maximum steering angle, both in [0, 1]. It is a
torch tensor of shape ``(B, n_drives, 2)``: ``[..., RPM]`` is the rpm fraction, ``[..., ANGLE]`` the
angle fraction. Every allocator's commands pass through :func:`apply_capability` (the one place the
block is enforced on the allocator side; the simulator enforces it again on the plant side).

The loss scenarios of thesis section 4.2 are :data:`CAPABILITY_CASES`; :func:`capability_case`
builds one of them for a batch of boats (which drive is hit is a seeded draw per boat) and
:func:`random_capability` mixes healthy boats and L1-L5 for training randomisation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from vessel.config import BoatConfig

RPM = 0
"""Index of the rpm fraction in the last axis of a capability block."""
ANGLE = 1
"""Index of the steering-angle fraction in the last axis of a capability block."""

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


def _check_sizes(num_boats: int, n_drives: int) -> None:
    if num_boats < 1:
        raise ValueError(f"num_boats must be >= 1, got {num_boats}")
    if n_drives < 1:
        raise ValueError(f"n_drives must be >= 1, got {n_drives}")


def healthy_capability(
    num_boats: int, n_drives: int, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """A capability block with every drive fully available: ones of shape (B, n_drives, 2)."""
    _check_sizes(num_boats, n_drives)
    return torch.ones(num_boats, n_drives, 2, device=device)


def validate_capability(capability: torch.Tensor, num_boats: int, n_drives: int) -> None:
    """Raise ValueError unless ``capability`` is a (num_boats, n_drives, 2) block in [0, 1]."""
    if not isinstance(capability, torch.Tensor):
        raise ValueError(f"capability must be a torch tensor, got {type(capability).__name__}")
    expected = (num_boats, n_drives, 2)
    if tuple(capability.shape) != expected:
        raise ValueError(
            f"capability must have shape (boats, drives, 2) = {expected} "
            f"(rpm fraction, angle fraction), got {tuple(capability.shape)}"
        )
    if not bool(((capability >= 0) & (capability <= 1)).all()):
        raise ValueError(
            "capability fractions must lie in [0, 1] (NaN is not allowed); got values "
            f"from {capability.min().item()} to {capability.max().item()}"
        )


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
    _check_sizes(num_boats, n_drives)
    drive = _affected_drives(num_boats, n_drives, generator)
    fractions = torch.tensor([rpm_frac, angle_frac], device=drive.device).expand(num_boats, 2)
    block = _block_from_cases(fractions, drive, n_drives)
    return block.to(device) if device is not None else block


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
    _check_sizes(num_boats, n_drives)
    gen_device = generator.device
    weights = torch.tensor(list(config.weights().values()), dtype=torch.float64, device=gen_device)
    case = torch.multinomial(weights, num_boats, replacement=True, generator=generator)
    drive = _affected_drives(num_boats, n_drives, generator)
    table = torch.tensor(list(CAPABILITY_CASES.values()), device=gen_device)  # (cases, 2)
    block = _block_from_cases(table[case], drive, n_drives)
    if device is not None:
        return block.to(device), case.to(device)
    return block, case


@dataclass(frozen=True)
class DriveLimits:
    """Per-drive command limits of the healthy boat, as tensors on the allocator's device."""

    max_rpm: torch.Tensor
    """(n_drives,) largest shaft speed, rpm (commands are in rpm, the drives' own unit)."""
    max_angle_rad: torch.Tensor
    """(n_drives,) largest steering angle either side of straight ahead, rad."""

    @property
    def n_drives(self) -> int:
        """Number of drives."""
        return int(self.max_rpm.shape[0])

    @classmethod
    def from_boat(cls, boat: BoatConfig, device: torch.device | str = "cpu") -> DriveLimits:
        """The limits of ``boat.drives`` (vessel.config.DriveConfig: max_rpm, max_angle_rad)."""
        if not boat.drives:
            raise ValueError("the boat config has no drives")
        return cls(
            max_rpm=torch.tensor(
                [d.max_rpm for d in boat.drives], dtype=torch.float32, device=device
            ),
            max_angle_rad=torch.tensor(
                [d.max_angle_rad for d in boat.drives], dtype=torch.float32, device=device
            ),
        )


def apply_capability(
    commands: torch.Tensor, capability: torch.Tensor, drive_limits: DriveLimits
) -> torch.Tensor:
    """Clamp per-drive commands to what the capability block leaves of each drive.

    rpm is clamped to [0, rpm_fraction * max_rpm] (the allocators command ahead thrust only) and
    the angle to +-angle_fraction * max_angle (thesis sec. 3.3: requested values "are verified
    within the capabilities block").

    Args:
        commands: (B, n_drives, 2) of (rpm, angle rad).
        capability: (B, n_drives, 2) of (rpm fraction, angle fraction) in [0, 1].
        drive_limits: the healthy limits.

    Returns:
        A new (B, n_drives, 2) tensor; ``commands`` is not modified.
    """
    if commands.ndim != 3 or commands.shape[-1] != 2 or commands.shape[1] != drive_limits.n_drives:
        raise ValueError(
            f"commands must have shape (boats, {drive_limits.n_drives}, 2) "
            f"(rpm, angle), got {tuple(commands.shape)}"
        )
    validate_capability(capability, commands.shape[0], drive_limits.n_drives)
    rpm_high = capability[..., RPM] * drive_limits.max_rpm
    angle_high = capability[..., ANGLE] * drive_limits.max_angle_rad
    rpm = torch.minimum(commands[..., RPM].clamp(min=0.0), rpm_high)
    angle = torch.maximum(torch.minimum(commands[..., ANGLE], angle_high), -angle_high)
    return torch.stack((rpm, angle), dim=-1)
