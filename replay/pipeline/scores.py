"""Scores of predictions against the log's own future (Protocol A definitions, K modes).

Per agent and prediction time: ``minADE_K = min_k mean_t ‖p̂_k,t − p_t‖``,
``minFDE_K = min_k ‖p̂_k,T − p_T‖`` (each minimum on its own), miss when
``minFDE_K > miss_threshold_m`` (2 m). Only agents whose future is fully
observed are scored. Aggregates are means over scored agents, per class and
overall; :class:`ScoreTotals` accumulates them over a whole run.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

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
    """

    track_id: int
    object_key: bytes | None
    agent_class: AgentClass
    min_ade_m: float
    min_fde_m: float
    miss: bool


@dataclass(frozen=True, slots=True)
class ClassScore:
    """Aggregate of scored agents of one class (``agent_class == 255`` for all)."""

    agent_class: int
    scored: int
    min_ade_m: float
    min_fde_m: float
    miss_rate: float


def aggregate(scores: Iterable[AgentScore]) -> tuple[ClassScore, list[ClassScore]]:
    """Overall and per-class means of a set of agent scores (classes with none are left out)."""
    acc = ScoreTotals()
    acc.add(scores)
    return acc.overall(), acc.per_class()


@dataclass
class ScoreTotals:
    """Running sums of agent scores, per class."""

    sums: dict[int, list[float]] = field(default_factory=dict)  # class -> [n, ade, fde, misses]

    def add(self, scores: Iterable[AgentScore]) -> None:
        """Add scored agents."""
        for s in scores:
            row = self.sums.setdefault(int(s.agent_class), [0.0, 0.0, 0.0, 0.0])
            row[0] += 1
            row[1] += s.min_ade_m
            row[2] += s.min_fde_m
            row[3] += float(s.miss)

    @staticmethod
    def _score(cls: int, row: list[float]) -> ClassScore:
        n = row[0]
        if n == 0:
            return ClassScore(cls, 0, float("nan"), float("nan"), float("nan"))
        return ClassScore(cls, int(n), row[1] / n, row[2] / n, row[3] / n)

    def overall(self) -> ClassScore:
        """All-classes aggregate."""
        total = [sum(r[i] for r in self.sums.values()) for i in range(4)]
        return self._score(ALL_CLASSES, total)

    def per_class(self) -> list[ClassScore]:
        """Per-class aggregates, in class order."""
        return [self._score(c, self.sums[c]) for c in sorted(self.sums)]

    def as_dict(self) -> dict[str, object]:
        """JSON-ready totals: overall and per class name."""

        def d(s: ClassScore) -> dict[str, float | int]:
            return {"scored": s.scored, "min_ade_m": s.min_ade_m, "min_fde_m": s.min_fde_m,
                    "miss_rate": s.miss_rate}  # fmt: skip

        return {
            "overall": d(self.overall()),
            "per_class": {AgentClass(s.agent_class).name.lower(): d(s) for s in self.per_class()},
        }
