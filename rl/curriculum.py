"""The curricula of Appendix B: maximum wind speed (2-12 kn) and waypoint angle span (6-60°).

ML-Agents advances a curriculum lesson when its ``completion_criteria`` holds; Appendix B uses
``measure: progress`` (environment steps over ``max_steps``) and moves on when progress exceeds the
lesson's threshold (``CompletionCriteriaSettings.need_increment``: ``progress > threshold``).
``signal_smoothing`` only smooths the reward measure and ``require_reset: false`` applies a new
lesson without resetting the environments; the values are read by each environment when it next
draws a wind or a track. :meth:`LessonSchedule.lesson_for` reproduces that rule exactly.

:class:`Curriculum` keeps a lesson per environment: the schedule's lesson, or a later one that an
environment has earned by finishing its track ``finished_streak`` times in a row (optional,
``[curriculum.promotion]``; off in the thesis set-up). Values come out in SI: wind speeds in m/s
(converted from the knots of the config by :mod:`taichi_ocean.units`) and angle spans in rad.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from typing import NamedTuple

import torch

from rl.config import CurriculumConfig, LessonsConfig
from taichi_ocean.units import deg_to_rad, knots_to_ms


class LessonSchedule:
    """One environment parameter's lessons and their progress thresholds."""

    def __init__(self, lessons: LessonsConfig, to_si: Callable[[float], float]):
        """Lessons of ``lessons``, their values converted to SI by ``to_si``."""
        self.names = lessons.names
        self.thresholds = lessons.thresholds
        self.values_si = tuple(to_si(v) for v in lessons.values)

    @property
    def num_lessons(self) -> int:
        """Number of lessons."""
        return len(self.values_si)

    def lesson_for(self, progress: float) -> int:
        """The 0-based lesson at training ``progress`` in [0, 1]: how many thresholds it exceeds."""
        if not 0.0 <= progress <= 1.0:
            raise ValueError(f"training progress must be in [0, 1], got {progress}")
        return bisect.bisect_left(self.thresholds, progress)

    def value(self, lesson: int) -> float:
        """The SI value of ``lesson``."""
        return self.values_si[lesson]


class Lessons(NamedTuple):
    """The 0-based lesson of each curriculum."""

    wind: int
    """Lesson of ``max_wind_speed``."""
    angle: int
    """Lesson of ``spawn_angle_max``."""


class Curriculum:
    """Per-environment lessons of both Appendix B curricula, as tensors on ``device``."""

    def __init__(self, cfg: CurriculumConfig, num_envs: int, device: torch.device | str = "cpu"):
        """Every environment starts at the first lesson of both curricula."""
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.cfg = cfg
        self.num_envs = num_envs
        self.wind = LessonSchedule(cfg.max_wind_speed_kn, knots_to_ms)
        self.angle = LessonSchedule(cfg.spawn_angle_span_deg, deg_to_rad)
        self._wind_values = torch.tensor(self.wind.values_si, device=device)
        self._angle_values = torch.tensor(self.angle.values_si, device=device)
        self.scheduled = Lessons(wind=0, angle=0)
        """The progress schedule's lessons, common to all environments."""
        self.earned = torch.zeros(num_envs, dtype=torch.int64, device=device)
        """(num_envs,) lessons each environment earned beyond the schedule by performance."""
        self.streak = torch.zeros(num_envs, dtype=torch.int64, device=device)
        """(num_envs,) consecutive finished episodes since the last promotion or failure."""

    def lesson_for(self, progress: float) -> Lessons:
        """The schedule's lessons at training ``progress`` in [0, 1] (Appendix B thresholds)."""
        return Lessons(wind=self.wind.lesson_for(progress), angle=self.angle.lesson_for(progress))

    def update(
        self,
        progress: float,
        ended: torch.Tensor | None = None,
        finished: torch.Tensor | None = None,
    ) -> None:
        """Follow the schedule to ``progress`` and, with promotion enabled, count finished tracks.

        Args:
            progress: training progress in [0, 1] (:func:`rl.config.training_progress`).
            ended: (num_envs,) bool, episodes that ended in this step.
            finished: (num_envs,) bool, those of them that finished the track.
        """
        self.scheduled = self.lesson_for(progress)
        promotion = self.cfg.promotion
        if not promotion.enabled or ended is None:
            return
        if finished is None:
            raise ValueError("finished is required with ended when promotion is enabled")
        won = ended & finished
        streak = torch.where(won, self.streak + 1, torch.where(ended, 0, self.streak))
        promote = streak >= promotion.finished_streak
        self.earned = self.earned + promote.to(torch.int64)
        self.streak = torch.where(promote, 0, streak)

    @property
    def wind_lesson(self) -> torch.Tensor:
        """(num_envs,) current lesson of the wind curriculum, 0-based."""
        return (self.scheduled.wind + self.earned).clamp(max=self.wind.num_lessons - 1)

    @property
    def angle_lesson(self) -> torch.Tensor:
        """(num_envs,) current lesson of the angle-span curriculum, 0-based."""
        return (self.scheduled.angle + self.earned).clamp(max=self.angle.num_lessons - 1)

    def max_wind_speed_ms(self) -> torch.Tensor:
        """(num_envs,) upper bound of the wind speed V_w(t) per environment, m/s."""
        return self._wind_values[self.wind_lesson]

    def angle_span_rad(self) -> torch.Tensor:
        """(num_envs,) full span of the waypoint turn q per environment (q in ±span/2), rad."""
        return self._angle_values[self.angle_lesson]
