"""Random waypoint tracks (thesis section 3.4.5, eqs. 3.26-3.29), batched over boats in torch.

A track is a ``(B, N, 2)`` tensor of waypoints in world ENU x, y metres (N = 40 by default). The first
two waypoints lie straight ahead of the boat; every later one continues from the last segment,
turned by a random angle q in ±span/2 and placed a random distance d in [d_min, d_max] further on.

Eq. 3.26 writes the direction as V = w_{n-1} - w_n, which points backwards along the last segment,
and eq. 3.28 then adds d·V̂ to w_n; taken literally the track would fold back on itself. The intended
forward continuation is implemented: V = w_n - w_{n-1}. Rotating V by q (eq. 3.27, about the vertical
axis, counter-clockwise seen from above, i.e. towards port) and normalising it turns the segment
direction by exactly q, so the direction of segment k is the boat heading plus the cumulative sum of
the turns, and the waypoints are cumulative sums of d·(cos, sin) of those directions: the whole batch
is built in a few vectorised operations, with no loop over waypoints.

Random draws come from a CPU ``torch.Generator`` (in float64) and are moved to the target device
afterwards, so a seed gives the same track on every device; :func:`tracks_from_draws` builds the
tracks from uniform draws made elsewhere (certify keys them by run).
"""

from __future__ import annotations

import torch

from autopilot.config import TrackConfig


def _as_generator(seed: int | torch.Generator) -> torch.Generator:
    if isinstance(seed, torch.Generator):
        if seed.device.type != "cpu":
            raise ValueError(
                f"the track generator must be a CPU torch.Generator (tracks are drawn on "
                f"the CPU for device-independent results), got one on {seed.device}"
            )
        return seed
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise TypeError(f"seed must be an int or a torch.Generator, got {type(seed).__name__}")
    return torch.Generator(device="cpu").manual_seed(seed)


def _per_boat(
    value: float | torch.Tensor | None, default: float, num: int, name: str
) -> torch.Tensor:
    """A float64 CPU tensor of shape (num,) from a scalar, a (num,) tensor or ``None`` (default)."""
    out = torch.as_tensor(default if value is None else value, dtype=torch.float64).cpu()
    if out.ndim == 0:
        out = out.expand(num)
    if out.shape != (num,):
        raise ValueError(f"{name} must be a scalar or have shape ({num},), got {tuple(out.shape)}")
    if not torch.isfinite(out).all():
        raise ValueError(f"{name} must be finite")
    return out


def generate_tracks(
    num_tracks: int,
    seed: int | torch.Generator,
    config: TrackConfig | None = None,
    *,
    start_xy: torch.Tensor | None = None,
    start_heading_rad: float | torch.Tensor | None = None,
    angle_span_rad: float | torch.Tensor | None = None,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Draw ``num_tracks`` random tracks of ``config.num_waypoints`` waypoints.

    Args:
        num_tracks: B, the number of tracks (one per boat).
        seed: an int or a seeded CPU ``torch.Generator`` (advanced by the call).
        config: track limits; default :class:`TrackConfig` (the thesis values).
        start_xy: (B, 2) boat positions, world ENU m; default the origin.
        start_heading_rad: boat headings, scalar or (B,), rad from world +x (east) towards +y
            (north), counter-clockwise; default 0 (the boat faces east).
        angle_span_rad: full span of q, scalar or (B,) (per-boat difficulty); default
            ``config.angle_span_rad``.
        device, dtype: of the returned tensor.

    Returns:
        (B, N, 2) waypoints, world ENU x, y in metres.
    """
    cfg = config or TrackConfig()
    if num_tracks < 1:
        raise ValueError(f"num_tracks must be >= 1, got {num_tracks}")
    gen = _as_generator(seed)
    num, n_random = num_tracks, cfg.num_waypoints - 2
    unit = torch.rand(num, n_random, generator=gen, dtype=torch.float64)
    dist = torch.rand(num, n_random, generator=gen, dtype=torch.float64)
    return tracks_from_draws(
        unit,
        dist,
        cfg,
        start_xy=start_xy,
        start_heading_rad=start_heading_rad,
        angle_span_rad=angle_span_rad,
        device=device,
        dtype=dtype,
    )


def tracks_from_draws(
    turn_draws: torch.Tensor,
    distance_draws: torch.Tensor,
    config: TrackConfig | None = None,
    *,
    start_xy: torch.Tensor | None = None,
    start_heading_rad: float | torch.Tensor | None = None,
    angle_span_rad: float | torch.Tensor | None = None,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """The tracks of :func:`generate_tracks` from given uniform draws in [0, 1).

    Args:
        turn_draws, distance_draws: (B, N - 2) uniforms of the turn q and the distance d of each
            random waypoint (eq. 3.29).
        the rest: as :func:`generate_tracks`.
    """
    cfg = config or TrackConfig()
    unit = torch.as_tensor(turn_draws, dtype=torch.float64).cpu()
    dist = torch.as_tensor(distance_draws, dtype=torch.float64).cpu()
    num, n_random = unit.shape[0], cfg.num_waypoints - 2
    if unit.shape != (num, n_random) or dist.shape != (num, n_random):
        raise ValueError(
            f"turn and distance draws must have shape (B, {n_random}), got "
            f"{tuple(unit.shape)} and {tuple(dist.shape)}"
        )
    heading = _per_boat(start_heading_rad, 0.0, num, "start_heading_rad")
    span = _per_boat(angle_span_rad, cfg.angle_span_rad, num, "angle_span_rad")
    if (span < 0).any():
        raise ValueError("angle_span_rad must be >= 0")
    if start_xy is None:
        origin = torch.zeros(num, 2, dtype=torch.float64)
    else:
        origin = torch.as_tensor(start_xy, dtype=torch.float64).cpu()
        if origin.shape != (num, 2):
            raise ValueError(f"start_xy must have shape ({num}, 2), got {tuple(origin.shape)}")

    q = (unit - 0.5) * span[:, None]  # eq. 3.29: |q| <= span/2
    d = cfg.distance_min_m + (cfg.distance_max_m - cfg.distance_min_m) * dist  # eq. 3.29
    direction = heading[:, None] + torch.cumsum(q, dim=1)  # eq. 3.27: V rotated by q
    steps = d[..., None] * torch.stack((torch.cos(direction), torch.sin(direction)), dim=-1)

    forward = torch.stack((torch.cos(heading), torch.sin(heading)), dim=-1)
    ahead = torch.tensor(cfg.start_ahead_m, dtype=torch.float64)
    first_two = origin[:, None, :] + ahead[None, :, None] * forward[:, None, :]
    rest = first_two[:, 1:2, :] + torch.cumsum(steps, dim=1)  # eq. 3.28
    return torch.cat((first_two, rest), dim=1).to(device=device, dtype=dtype)
