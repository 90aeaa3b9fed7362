"""Read-only records the store returns, and the states of an evaluation."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

__all__ = [
    "BatchRecord",
    "EvaluationRecord",
    "EvaluationState",
    "RunRecord",
    "Window",
    "WindowRecord",
]


class EvaluationState(StrEnum):
    """Explicit states of one evaluation (one plant design of one batch).

    ``pending`` (asked for, not started) → ``running`` → ``complete`` or ``failed``.  An
    evaluation may go from ``pending`` straight to ``complete``/``failed`` (a result reported by
    hand), and ``running`` back to ``pending`` when a crashed run is resumed.  ``complete`` and
    ``failed`` are final.

    >>> EvaluationState("pending") is EvaluationState.PENDING, EvaluationState.FAILED.final
    (True, True)
    """

    PENDING = "pending"
    RUNNING = "running"
    COMPLETE = "complete"
    FAILED = "failed"

    @property
    def final(self) -> bool:
        return self in (EvaluationState.COMPLETE, EvaluationState.FAILED)


@dataclass(frozen=True)
class RunRecord:
    """One optimization run or lab campaign. Timestamps are UTC ISO 8601 strings."""

    id: int
    name: str
    created_at: str
    config: dict[str, Any]


@dataclass(frozen=True)
class BatchRecord:
    """One outer iteration: its index and the engine's diagnostics (for example L̂, R̂_M, radii)."""

    run_id: int
    iteration: int
    created_at: str
    diagnostics: dict[str, Any]


@dataclass(frozen=True)
class EvaluationRecord:
    """One plant design of one batch and everything known about its evaluation."""

    id: int
    run_id: int
    iteration: int
    index: int
    design: dict[str, Any]
    state: EvaluationState
    cost: float | None
    control_best: Any
    result: Any
    failure_reason: str | None
    created_at: str
    started_at: str | None
    finished_at: str | None
    wall_time_s: float | None

    @property
    def finished(self) -> bool:
        return self.state.final

    def summary(self, *extra: str) -> dict[str, Any]:
        """The row of a result's history: ids, design, state, cost, best control, failure
        reason, and any ``extra`` fields by name (for example ``"wall_time_s"``)."""
        out = {k: getattr(self, k) for k in ("id", "iteration", "index", "design")}
        out["state"] = self.state.value
        keys = ("cost", "control_best", "failure_reason", *extra)
        return out | {k: getattr(self, k) for k in keys}


@dataclass(frozen=True)
class Window:
    """One inner-loop window to record: index ``k``, the control setting held, its cost.

    ``cost`` may be non-finite (stored as NULL) only when ``success`` is False.
    """

    k: int
    control: dict[str, Any]
    cost: float | None
    success: bool = True
    message: str = ""
    info: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_result(cls, k: int, control: Mapping[str, Any], result: Any) -> Window:
        """From a plant's :class:`~codesign_bo.nested.protocols.WindowResult` (its time series
        are not stored, only ``cost``, ``success``, ``message`` and ``info``).

        >>> from codesign_bo.nested.protocols import WindowResult
        >>> Window.from_result(2, {"theta_sp": 0.1}, WindowResult(False, float("inf"), "unstable"))
        Window(k=2, control={'theta_sp': 0.1}, cost=inf, success=False, message='unstable', info={})
        """
        return cls(
            k=k,
            control=dict(control),
            cost=result.cost,
            success=bool(result.success),
            message=result.message,
            info=dict(result.info),
        )


@dataclass(frozen=True)
class WindowRecord:
    """A stored window of an evaluation (see :class:`Window`)."""

    evaluation_id: int
    k: int
    control: dict[str, Any]
    cost: float | None
    success: bool
    message: str
    info: dict[str, Any]
