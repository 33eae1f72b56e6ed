"""The score values the ``/silm/metrics`` message carries: one scored agent, one class's aggregate.

The scores are computed in :mod:`replay.pipeline.scores` (Protocol A
definitions); the encoders (:mod:`replay.encode.messages`, :mod:`replay.encode.cdr_writers`)
only read these values.
"""

from __future__ import annotations

from dataclasses import dataclass

from tracking.types import AgentClass

ALL_CLASSES = 255
"""``ClassMetrics.agent_class`` value of the all-classes aggregate."""


@dataclass(frozen=True, slots=True)
class AgentScore:
    """One scored agent at one prediction time.

    Attributes:
        track_id: tracker id of the agent.
        object_key: ground-truth identity (UUID bytes) when scored against a GT channel.
        agent_class: class of the track.
        min_ade_m: minADE over the K modes (m).
        min_fde_m: minFDE over the K modes (m).
        miss: ``min_fde_m > miss_threshold_m``.
        moving: its future moves at least
            :data:`~replay.pipeline.scores.MOVING_M` over the horizon.
    """

    track_id: int
    object_key: bytes | None
    agent_class: AgentClass
    min_ade_m: float
    min_fde_m: float
    miss: bool
    moving: bool = False


@dataclass(frozen=True, slots=True)
class ClassScore:
    """Aggregate of scored agents of one class (``agent_class == 255`` for all)."""

    agent_class: int
    scored: int
    min_ade_m: float
    min_fde_m: float
    miss_rate: float
