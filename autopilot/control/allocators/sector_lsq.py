"""Batched weighted least squares over a product of 2-D circular sectors (the allocation problem).

For every boat b, with the drive thrusts stacked as f = (Tx_1, Ty_1, ..., Tx_n, Ty_n):

    minimise   1/2 (A f - tau_b)^T W (A f - tau_b) + 1/2 eps |f|^2
    subject to (Tx_i, Ty_i) in S_bi = { |T| <= R_bi, |atan2(Ty, Tx)| <= alpha_bi }

with 0 <= alpha <= pi/2. A (m, 2n) maps thrusts to the wanted quantities (the allocator's wrench
matrix), W is a diagonal of weights, eps >= 0 a small thrust penalty that picks the least-thrust
solution among equal wrenches. Each S is convex (a disc cut by a cone of half-angle <= 90 deg), so
the problem is convex (a small second-order cone program) with a cheap exact projection; it is
solved by accelerated projected gradient (FISTA, Beck &
Teboulle 2009) with gradient-based momentum restart (O'Donoghue & Candes 2015), a fixed number of
iterations so the cost is the same for every boat and no host synchronisation is needed, started
from the projection of the unconstrained (Tikhonov-regularised pseudo-inverse) solution. When that
solution is feasible it is already optimal and the iterations leave it in place.
"""

from __future__ import annotations

import math

import torch


class Sectors:
    """Circular sectors centred on +x, one per (boat, drive), with their trigonometry precomputed.

    Args:
        radius: (...) sector radii, >= 0.
        half_angle: (...) half-angles in [0, pi/2], rad.
    """

    def __init__(self, radius: torch.Tensor, half_angle: torch.Tensor) -> None:
        if half_angle.numel() and bool(((half_angle < 0) | (half_angle > math.pi / 2)).any()):
            raise ValueError("half_angle must lie in [0, pi/2] rad (the sectors must be convex)")
        self.radius = radius
        self.tan = torch.tan(half_angle)
        self.cos = torch.cos(half_angle)
        self.sin = torch.sin(half_angle)

    def project(self, points: torch.Tensor) -> torch.Tensor:
        """Euclidean projection of (..., 2) points (x, y) onto the sectors.

        A point inside the cone is pulled in to the radius; a point outside goes to the nearest
        edge ray, clipped to [0, radius], which for half-angles up to 90 deg is the nearest point of
        the sector (the nearest arc point is then the ray's end).
        """
        x, y = points[..., 0], points[..., 1]
        r = torch.hypot(x, y)
        in_cone = y.abs() <= x * self.tan
        scale = (self.radius / r.clamp(min=torch.finfo(r.dtype).tiny)).clamp(max=1.0)
        edge_y = torch.copysign(self.sin, y)
        t = torch.minimum((x * self.cos + y * edge_y).clamp(min=0.0), self.radius)
        inside = points * scale.unsqueeze(-1)
        on_edge = torch.stack((t * self.cos, t * edge_y), dim=-1)
        return torch.where(in_cone.unsqueeze(-1), inside, on_edge)


class SectorLeastSquares:
    """Solver for one allocation matrix and weighting, batched over boats.

    Args:
        matrix: (m, 2n) A.
        weights: (m,) diagonal of W, >= 0.
        thrust_penalty: eps >= 0.
        iterations: projected-gradient iterations per call (>= 0).
    """

    def __init__(
        self, matrix: torch.Tensor, weights: torch.Tensor, thrust_penalty: float, iterations: int
    ) -> None:
        if matrix.ndim != 2 or matrix.shape[1] % 2:
            raise ValueError(f"matrix must be (m, 2 * drives), got {tuple(matrix.shape)}")
        if weights.shape != (matrix.shape[0],) or bool((weights < 0).any()):
            raise ValueError(f"weights must be ({matrix.shape[0]},) and >= 0")
        if not thrust_penalty >= 0.0:
            raise ValueError(f"thrust_penalty must be >= 0, got {thrust_penalty}")
        if iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {iterations}")
        self.n_drives = matrix.shape[1] // 2
        self.iterations = iterations
        self.thrust_penalty = float(thrust_penalty)
        # Linear algebra of the fixed part in float64, used in the working dtype.
        a = matrix.to(torch.float64)
        w = weights.to(torch.float64)
        sqrt_w = torch.sqrt(w)
        hessian = a.T @ (w[:, None] * a) + thrust_penalty * torch.eye(
            a.shape[1], dtype=a.dtype, device=a.device
        )
        # Regularised pseudo-inverse through the SVD of W^1/2 A: (A^T W A + eps I)^+ A^T W.
        u, s, vh = torch.linalg.svd(sqrt_w[:, None] * a, full_matrices=False)
        if thrust_penalty > 0.0:
            gain = s / (s * s + thrust_penalty)
        else:  # plain pseudo-inverse: drop singular values at rounding level
            cutoff = s.max() * max(a.shape) * torch.finfo(torch.float64).eps
            gain = torch.where(s > cutoff, 1.0 / s.clamp(min=cutoff), torch.zeros_like(s))
        dtype = matrix.dtype
        self.matrix = matrix
        self.weights = weights.to(dtype)
        self.unconstrained = ((vh.T * gain) @ u.T * sqrt_w).to(dtype)
        """(2n, m): f_unc = unconstrained @ tau."""
        self.hessian = hessian.to(dtype)
        self.linear = (a.T * w).to(dtype)
        """(2n, m): the gradient's constant part is -linear @ tau."""
        lipschitz = float(torch.linalg.eigvalsh(hessian).max())
        self.step = 1.0 / lipschitz if lipschitz > 0.0 else 0.0

    def solve(
        self, tau: torch.Tensor, radius: torch.Tensor, half_angle: torch.Tensor
    ) -> torch.Tensor:
        """Solve for every boat.

        Args:
            tau: (B, m) wanted quantities.
            radius: (B, n) largest thrust of each drive (units of f).
            half_angle: (B, n) largest angle of each drive, rad in [0, pi/2].

        Returns:
            (B, n, 2) thrust vectors (Tx, Ty) per drive.
        """
        batch = tau.shape[0]
        sectors = Sectors(radius, half_angle)

        def project(f: torch.Tensor) -> torch.Tensor:
            return sectors.project(f.view(batch, self.n_drives, 2)).view(batch, -1)

        linear = tau @ self.linear.T  # (B, 2n)
        x = project(tau @ self.unconstrained.T)
        y = x
        t = torch.ones(batch, 1, dtype=tau.dtype, device=tau.device)
        for _ in range(self.iterations):
            gradient = y @ self.hessian - linear
            x_next = project(y - self.step * gradient)
            restart = ((y - x_next) * (x_next - x)).sum(-1, keepdim=True) > 0
            t_next = torch.where(restart, torch.ones_like(t), 0.5 * (1 + torch.sqrt(1 + 4 * t * t)))
            momentum = torch.where(restart, torch.zeros_like(t), (t - 1) / t_next)
            y = x_next + momentum * (x_next - x)
            x, t = x_next, t_next
        return x.view(batch, self.n_drives, 2)
