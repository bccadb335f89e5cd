"""The drives' ahead thrust curves in torch, forward (rpm -> N) and inverse (N -> rpm).

The torch twin of :meth:`vessel.config.DriveConfig.thrust_n` (the NumPy reference) for the
allocators, which work batched on the controller's device: the same scaled table
(``thrust_scale * thrust_curve_n`` against ``thrust_curve_rpm``), linear between rows, clipped to
the table (thesis sec. 3.4.1: "given a certain RPM, a certain propulsion force is produced").
Only ahead thrust: the allocators command rpm >= 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from vessel.config import DriveConfig


def interp(x: torch.Tensor, xp: torch.Tensor, fp: torch.Tensor) -> torch.Tensor:
    """numpy.interp for torch: piecewise-linear through (xp, fp), clipped at both ends.

    ``xp`` must be non-decreasing; on a flat stretch of ``xp`` the lowest matching ``fp`` wins, so
    inverting a table with a dead band returns the smallest input that produces the output.
    """
    idx = torch.searchsorted(xp, x.contiguous()).clamp(1, xp.numel() - 1)
    x0, x1 = xp[idx - 1], xp[idx]
    f0, f1 = fp[idx - 1], fp[idx]
    span = x1 - x0
    frac = torch.where(
        span > 0, (x - x0) / torch.where(span > 0, span, torch.ones_like(span)), torch.zeros_like(x)
    ).clamp(0.0, 1.0)
    return f0 + frac * (f1 - f0)


class ThrustCurves:
    """The ahead thrust tables of a boat's drives, one per drive, on ``device``.

    Args:
        drives: the boat's ``DriveConfig`` entries.
        device: torch device of the tables.
    """

    def __init__(self, drives: Sequence[DriveConfig], device: torch.device | str = "cpu") -> None:
        if not drives:
            raise ValueError("no drives given")
        self.rpm_tables = [
            torch.tensor(d.thrust_curve_rpm, dtype=torch.float32, device=device) for d in drives
        ]
        """Per drive: shaft speeds of the table (rpm)."""
        self.thrust_tables = [
            d.thrust_scale * torch.tensor(d.thrust_curve_n, dtype=torch.float32, device=device)
            for d in drives
        ]
        """Per drive: scaled ahead thrust at those speeds (N)."""

    @property
    def n_drives(self) -> int:
        """Number of drives."""
        return len(self.rpm_tables)

    def _per_drive(
        self, values: torch.Tensor, tables_in: list[torch.Tensor], tables_out: list[torch.Tensor]
    ) -> torch.Tensor:
        if values.shape[-1] != self.n_drives:
            raise ValueError(
                f"last axis must be the {self.n_drives} drives, got shape {tuple(values.shape)}"
            )
        return torch.stack(
            [interp(values[..., i], tables_in[i], tables_out[i]) for i in range(self.n_drives)],
            dim=-1,
        )

    def thrust(self, rpm: torch.Tensor) -> torch.Tensor:
        """Ahead thrust (N) at shaft speeds ``rpm`` (..., n_drives)."""
        return self._per_drive(rpm, self.rpm_tables, self.thrust_tables)

    def rpm_for(self, thrust: torch.Tensor) -> torch.Tensor:
        """Smallest shaft speed (rpm) giving ahead thrust ``thrust`` (..., n_drives) in N."""
        return self._per_drive(thrust, self.thrust_tables, self.rpm_tables)
