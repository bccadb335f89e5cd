"""End conditions of a training episode (Table 3.1), batched, with a reason code per environment.

=================================  ==========================  ==============================
Table 3.1 condition                :class:`EndReason`           reward
=================================  ==========================  ==============================
n > 40                             FINISHED                     MaxStep / StepCount (eq. 3.36)
boat_x < -40                       REVERSED                     -0.005
boat_y < -10 (Unity y is up)       SUNK                         0
|CTE| > 10                         CTE                          -0.005
Dot(heading, d) < 0.7              NOT_AIMING                   -0.005
|Dot(heading, a)| < 0.56           OFF_DIRECTION                -0.005
(step limit, ML-Agents MaxStep)    TIMEOUT                      0 (bootstrapped, not terminal)
=================================  ==========================  ==============================

The thesis's symbols, as read here:

* n is the 1-based number of the waypoint the boat is heading for; with
  :class:`autopilot.guidance.cte.TrackFollower` it is ``index + 1``, so n > 40 is ``index >= 40``, the
  follower's ``finished`` on a 40-waypoint track.
* boat_x is the along-track coordinate in the track frame (origin at the spawn point, x along the
  first two waypoints, :func:`autopilot.guidance.path_vectors.track_frame_x`): boat_x < -40 is 40 m behind the
  start. Table 3.1's comment, "reversed in the beginning", says when it applies: while the boat
  heads for one of the first ``reversed_max_n`` waypoints (2: the two that lie straight ahead of the
  spawn point, sec. 3.4.5). Checked all the time, it also ends runs that follow the path well: a
  40-waypoint track with turns of up to +-30 deg curls back more than 40 m behind its start in
  ~10 % of the draws (128 random tracks, certify's rules), which alone would cap the reliability
  of sec. 4.3 near 90 %.
* boat_y is Unity's vertical axis: here the world height z (ENU, z up) of the boat.
* d (Fig. 3.12) is the unit vector from the boat to the heading point and a the path direction, as
  defined in :mod:`autopilot.guidance.path_vectors`: Dot(heading, d) is a_head and Dot(heading, a) is a_path.

Each condition fires exactly when its strict inequality holds. When several hold in the same step,
the first in the table order above is reported (FINISHED before any failure, every real end before
TIMEOUT). :func:`reason_counts` gives the failure breakdown the certification reports.

:class:`autopilot.sim.closed_loop.ClosedLoop` checks these conditions for both training (``rl.env``)
and certification; the thresholds are the ``[end]`` table of ``autopilot/autopilot.toml``
(:class:`autopilot.config.EndConditionConfig`). The rewards of each ending are the learner's
(:func:`rl.reward.end_rewards`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import torch

from autopilot.config import EndConditionConfig


class EndReason(IntEnum):
    """Why an episode ended; NONE (0) while it runs. Values are stable (stored in logs)."""

    NONE = 0
    FINISHED = 1
    REVERSED = 2
    SUNK = 3
    CTE = 4
    NOT_AIMING = 5
    OFF_DIRECTION = 6
    TIMEOUT = 7


@dataclass
class EndState:
    """What the end conditions see of B environments; every field is a (B,) tensor."""

    waypoint_n: torch.Tensor
    """Thesis n: 1-based number of the waypoint being headed for (TrackFollower.index + 1), int."""
    track_x: torch.Tensor
    """Along-track coordinate of the boat in the track frame, m
    (autopilot.guidance.path_vectors.track_frame_x)."""
    boat_z: torch.Tensor
    """Height of the boat, world z up, m."""
    cte: torch.Tensor
    """Cross-track error, m (signed; its magnitude is compared)."""
    a_head: torch.Tensor
    """Dot(heading, d), cosine (autopilot.guidance.path_vectors.Alignments.a_head)."""
    a_path: torch.Tensor
    """Dot(heading, a), cosine (autopilot.guidance.path_vectors.Alignments.a_path)."""
    step_count: torch.Tensor
    """Steps taken in the episode so far, including this one, int."""


def end_reasons(
    state: EndState, cfg: EndConditionConfig, max_steps: int | torch.Tensor
) -> torch.Tensor:
    """The :class:`EndReason` of every environment, an int64 tensor (B,), NONE where it runs on.

    Args:
        state: the environments after this step.
        cfg: Table 3.1's thresholds.
        max_steps: the episode step limit (the VecEnv's ``max_episode_length``); TIMEOUT fires when
            ``step_count >= max_steps``.
    """
    conditions = (
        (EndReason.FINISHED, state.waypoint_n > cfg.finished_n),
        (
            EndReason.REVERSED,
            (state.track_x < cfg.reversed_x_m) & (state.waypoint_n <= cfg.reversed_max_n),
        ),
        (EndReason.SUNK, state.boat_z < cfg.sunk_z_m),
        (EndReason.CTE, state.cte.abs() > cfg.max_cte_m),
        (EndReason.NOT_AIMING, state.a_head < cfg.aiming_min),
        (EndReason.OFF_DIRECTION, state.a_path.abs() < cfg.direction_min),
        (EndReason.TIMEOUT, state.step_count >= max_steps),
    )
    reason = torch.full(
        state.waypoint_n.shape,
        int(EndReason.NONE),
        dtype=torch.int64,
        device=state.waypoint_n.device,
    )
    # Lowest priority first, so the earlier rows of Table 3.1 overwrite the later ones.
    for code, fired in reversed(conditions):
        reason = torch.where(fired, int(code), reason)
    return reason


def dones(reason: torch.Tensor) -> torch.Tensor:
    """rsl_rl's ``dones``: every ended episode, TIMEOUT included (B,) bool."""
    return reason != EndReason.NONE


def time_outs(reason: torch.Tensor) -> torch.Tensor:
    """rsl_rl's ``extras["time_outs"]``: episodes cut by the step limit, to be bootstrapped."""
    return reason == EndReason.TIMEOUT


def reason_counts(reason: torch.Tensor) -> dict[str, int]:
    """How many environments ended for each reason (NONE excluded), keyed by the reason's name."""
    counts = torch.bincount(reason.reshape(-1).to(torch.int64), minlength=len(EndReason)).tolist()
    return {r.name: int(counts[r]) for r in EndReason if r is not EndReason.NONE}
