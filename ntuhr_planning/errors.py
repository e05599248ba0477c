"""The planning exception family.

Every error a planner, loader or footstep generator raises derives from
:class:`PlanningError`, so a node can catch one type and report ``str(exc)`` as its
diagnostics message. Messages name the offending value (a pose, a cell, a step index).
"""

from __future__ import annotations

from typing import Any


class PlanningError(Exception):
    """Base of every planning error. ``stats`` carries what the planner did before failing."""

    def __init__(self, message: str, *, stats: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.stats: dict[str, Any] = dict(stats or {})


class StartOutsideMap(PlanningError, ValueError):
    """The start pose lies outside the map."""


class StartOccupied(PlanningError, ValueError):
    """The start pose lies in an obstacle of the configuration space."""


class GoalOutsideMap(PlanningError, ValueError):
    """The goal pose lies outside the map."""


class GoalOccupied(PlanningError, ValueError):
    """The goal pose lies in an obstacle of the configuration space."""


class NoPathFound(PlanningError):
    """The search ended without a path; the message says why (unreachable, exhausted, ...)."""


class PlanningTimeout(NoPathFound):
    """The time budget ran out before a path was found."""


class FootstepError(PlanningError):
    """A footstep cannot be placed (in an obstacle, or outside the step bounds); names the step."""
