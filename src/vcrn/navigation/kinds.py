"""The kinds of runs, points and navigation events, as string enums: they are stored and written
as their plain string values (``"PR1"``, ``"start-link"``)."""

from __future__ import annotations

from enum import StrEnum

from vcrn.network.points import LinkMethod, PointKind, RunKind


class EventKind(StrEnum):
    """One line of a run's ``events.jsonl``: a referencing or recognition attempt."""

    START_LINK = "start-link"  # registering the start pair to the survey's (paper eq. 1)
    PR1 = "PR1"  # registering to a stored type-1 point
    PR2 = "PR2"  # registering to a stored type-2 point: also the object's frame
    RECOGNITION = "recognition"  # recognising an SPS object from its 3D model


REFERENCE_KINDS: tuple[EventKind, ...] = (EventKind.PR1, EventKind.PR2, EventKind.START_LINK)
"""Events that register to a stored point (their cost is a reference attempt's)."""
OBJECT_KINDS: tuple[EventKind, ...] = (EventKind.PR2, EventKind.RECOGNITION)
"""Events that put the estimate into an object's (and so the SPS) frame."""

__all__ = ["OBJECT_KINDS", "REFERENCE_KINDS", "EventKind", "LinkMethod", "PointKind", "RunKind"]
