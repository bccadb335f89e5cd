"""The learned allocator's action space (thesis sec. 3.5.3) mapped onto a Gaussian policy's actions.

The thesis agent has, per driveline, the discrete actions {0: hold, 1: increase, 2: decrease} for
the rpm and for the rotation. rsl_rl offers continuous distributions only, so each of those
branches becomes one continuous component (2 per drive, ordered like the observation:
``[rpm_1, angle_1, rpm_2, angle_2, ...]``), clipped to [-1, 1]:

    command_rpm   <- command_rpm   + a_rpm   * rpm_slew   * T        (a = 0: hold,
    command_angle <- command_angle + a_angle * angle_slew * T         +1: full increase, -1: decrease)

with T the decision period and the slew rates of the boat config (``DriveConfig.rpm_slew_rpm_s``,
``angle_slew_rad_s``). +/-1 is the largest change the drive can follow within one decision, so the
discrete thesis actions are the corners of this box; values in between are finer steps. The new
command then passes :func:`autopilot.control.capability.apply_capability`, the clamp every allocator
shares (rpm in [0, fraction * max], angle within +/- fraction * max).

The residual mode (:class:`ResidualMapping`, not in the thesis) reads the same actions as a bounded
correction of a classical allocator's command instead::

    command <- teacher_command + tanh(a) * residual_limit                (a = 0: the teacher)

so a policy whose mean action is zero drives exactly as its teacher, and learning only has to find
where the teacher can be improved on.

The same mappings run inside the training environment (:mod:`rl.env`) and in the learned
allocator (:mod:`autopilot.control.allocators.learned`), so a policy sees the same action semantics
in both. Any array backend (:mod:`autopilot.control.arrays`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from autopilot.control.arrays import Array, backend_of, namespace
from autopilot.control.capability import DriveLimits, apply_capability

if TYPE_CHECKING:
    from vessel.config import BoatConfig


class ActionMapping:
    """Turns policy actions (B, 2 n) into the next per-drive commands (B, n, 2) of (rpm, rad).

    Args:
        limits: healthy drive limits (their backend and device are the mapping's).
        rpm_slew_rpm_s: (n,) largest rpm change per second of each drive, rpm/s.
        angle_slew_rad_s: (n,) largest angle change per second of each drive, rad/s.
        period_s: decision period T, s.
    """

    def __init__(
        self,
        limits: DriveLimits,
        rpm_slew_rpm_s: Array,
        angle_slew_rad_s: Array,
        period_s: float,
    ) -> None:
        if not period_s > 0.0:
            raise ValueError(f"the decision period must be > 0 s, got {period_s}")
        n = limits.n_drives
        if rpm_slew_rpm_s.shape != (n,) or angle_slew_rad_s.shape != (n,):
            raise ValueError(f"slew rates need one value per drive ({n})")
        self.limits = limits
        self.period_s = float(period_s)
        arrays = backend_of(limits.max_rpm)
        xp = self.xp = arrays.xp
        slew = xp.stack((rpm_slew_rpm_s, angle_slew_rad_s), axis=-1)
        self.step = arrays.asarray(slew) * self.period_s
        """(n, 2) largest (rpm, rad) change per decision of each drive."""

    @classmethod
    def from_boat(cls, boat: BoatConfig, period_s: float, device: Any = "cpu") -> ActionMapping:
        """The mapping for ``boat``'s drives at decision period ``period_s`` (s), on the backend of
        ``device`` (:func:`autopilot.control.arrays.backend`)."""
        limits = DriveLimits.from_boat(boat, device)
        arrays = backend_of(limits.max_rpm)
        rpm = arrays.asarray([d.rpm_slew_rpm_s for d in boat.drives])
        angle = arrays.asarray([d.angle_slew_rad_s for d in boat.drives])
        return cls(limits, rpm, angle, period_s)

    @property
    def num_actions(self) -> int:
        """Policy outputs: rpm and angle per drive."""
        return 2 * self.limits.n_drives

    def apply(self, command: Array, actions: Array, capability: Array) -> Array:
        """The next command (B, n, 2): ``command`` moved by ``actions`` (B, 2 n), capability-clamped.

        Non-finite actions are a ValueError (a broken policy must not drive the boat).
        """
        batch = command.shape[0]
        if actions.shape != (batch, self.num_actions):
            raise ValueError(
                f"actions must have shape ({batch}, {self.num_actions}), got {tuple(actions.shape)}"
            )
        xp = namespace(command, actions)
        a = xp.reshape(
            xp.clip(xp.astype(actions, command.dtype), -1.0, 1.0), (batch, self.limits.n_drives, 2)
        )
        return apply_capability(command + a * self.step, capability, self.limits)

    def actions_toward(self, command: Array, target: Array) -> Array:
        """The actions (B, 2 n) in [-1, 1] that move ``command`` toward ``target`` (both (B, n, 2)).

        The inverse of :meth:`apply`: ``a = clamp((target - command) / step, -1, 1)``, so that
        ``apply(command, actions_toward(command, target), capability)`` is ``target`` wherever it
        lies within one decision's step (and within the capability), and otherwise the command moved
        by the full step toward it. Behaviour cloning (:mod:`rl.pretrain`) labels a teacher
        allocator's commands with it.
        """
        n = self.limits.n_drives
        shape = (command.shape[0], n, 2)
        if command.shape != shape or target.shape != shape:
            raise ValueError(
                f"command and target must have shape (B, {n}, 2), got "
                f"{tuple(command.shape)} and {tuple(target.shape)}"
            )
        xp = namespace(command, target)
        return xp.reshape(xp.clip((target - command) / self.step, -1.0, 1.0), (shape[0], -1))


INCREMENT = "increment"
"""Action mode of :class:`ActionMapping`: the thesis's per-decision steps (sec. 3.5.3)."""
RESIDUAL = "residual"
"""Action mode of :class:`ResidualMapping`: a bounded correction of a teacher allocator's command."""
ACTION_MODES = (INCREMENT, RESIDUAL)


class ResidualMapping:
    """Turns policy actions (B, 2 n) into corrections of a teacher's commands (B, n, 2) of (rpm, rad).

    Args:
        limits: healthy drive limits (their backend and device are the mapping's).
        max_rpm_residual: largest rpm correction, rpm (> 0).
        max_angle_residual_rad: largest angle correction, rad (> 0).
    """

    def __init__(
        self, limits: DriveLimits, max_rpm_residual: float, max_angle_residual_rad: float
    ) -> None:
        if not (max_rpm_residual > 0.0 and max_angle_residual_rad > 0.0):
            raise ValueError(
                "the residual limits must be > 0, got "
                f"{max_rpm_residual} rpm and {max_angle_residual_rad} rad"
            )
        self.limits = limits
        self.scale = backend_of(limits.max_rpm).asarray([max_rpm_residual, max_angle_residual_rad])
        """(2,) the (rpm, rad) correction at tanh(a) = +-1."""

    @property
    def num_actions(self) -> int:
        """Policy outputs: an rpm and an angle correction per drive."""
        return 2 * self.limits.n_drives

    def residual(self, actions: Array) -> Array:
        """(B, n, 2) tanh(actions) in (-1, 1): the correction as a fraction of its limit."""
        batch = actions.shape[0]
        if actions.shape != (batch, self.num_actions):
            raise ValueError(
                f"actions must have shape ({batch}, {self.num_actions}), got {tuple(actions.shape)}"
            )
        xp = namespace(actions)
        return xp.reshape(xp.tanh(xp.astype(actions, self.scale.dtype)), (batch, -1, 2))

    def apply(self, teacher_command: Array, actions: Array, capability: Array) -> Array:
        """The next command (B, n, 2): ``teacher_command`` plus the bounded correction of
        ``actions`` (B, 2 n), capability-clamped (zero actions give the clamped teacher command)."""
        return apply_capability(
            teacher_command + self.residual(actions) * self.scale, capability, self.limits
        )
