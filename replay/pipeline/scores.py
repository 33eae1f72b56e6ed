"""Scores of predictions against the log's own future (Protocol A definitions, K modes).

Per agent and prediction time: ``minADE_K = min_k mean_t ‖p̂_k,t − p_t‖``,
``minFDE_K = min_k ‖p̂_k,T − p_T‖`` (each minimum on its own), miss when
``minFDE_K > miss_threshold_m`` (2 m). Only agents whose future is fully
observed are scored. Aggregates are means over scored agents, per class and
overall; :class:`ScoreTotals` accumulates them over a whole run.

"Overall" leaves ``UNKNOWN`` agents out (they have a per-class row of their
own): an unknown object is often a false positive or clutter, and folding it
in would blur the figures of the agents a user asks about. Beside all scored
agents, the **moving** ones — whose future (ground truth or smoothed track)
moves at least :data:`MOVING_M` over the horizon — are aggregated apart: in a
real city log more than half of the agents are parked or waiting, and their
near-zero errors would hide how well motion is predicted.

The score values themselves (:class:`~replay.encode.score_values.AgentScore`,
:class:`~replay.encode.score_values.ClassScore`) live below the pipeline, in the
encoders' room: the encoders write them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from replay.encode.score_values import ALL_CLASSES, AgentScore, ClassScore
from tracking.types import AgentClass

MOVING_M = 1.0
"""An agent whose future moves at least this far over the horizon is moving (m)."""


def aggregate(
    scores: Iterable[AgentScore], moving: bool = False
) -> tuple[ClassScore, list[ClassScore]]:
    """Overall (``UNKNOWN`` left out) and per-class means of agent scores (only classes
    with some); ``moving``: of the moving agents only."""
    acc = ScoreTotals()
    acc.add(s for s in scores if s.moving or not moving)
    return acc.overall(), acc.per_class()


@dataclass
class ScoreTotals:
    """Running sums of agent scores, per class."""

    sums: dict[int, list[float]] = field(default_factory=dict)  # class -> [n, ade, fde, misses]
    moving: dict[int, list[float]] = field(default_factory=dict)  # the same, moving agents

    def add(self, scores: Iterable[AgentScore]) -> None:
        """Add scored agents."""
        for s in scores:
            for sums in (self.sums, self.moving) if s.moving else (self.sums,):
                row = sums.setdefault(int(s.agent_class), [0.0, 0.0, 0.0, 0.0])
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

    def overall(self, moving: bool = False) -> ClassScore:
        """All-classes aggregate, ``UNKNOWN`` left out (``moving``: moving agents only)."""
        sums = self.moving if moving else self.sums
        rows = [r for c, r in sums.items() if c != int(AgentClass.UNKNOWN)]
        total = [sum(r[i] for r in rows) for i in range(4)]
        return self._score(ALL_CLASSES, total)

    def per_class(self, moving: bool = False) -> list[ClassScore]:
        """Per-class aggregates, in class order (``moving``: moving agents only)."""
        sums = self.moving if moving else self.sums
        return [self._score(c, sums[c]) for c in sorted(sums)]

    def as_dict(self) -> dict[str, object]:
        """JSON-ready totals: overall and per class name."""

        def d(s: ClassScore) -> dict[str, float | int]:
            return {
                "scored": s.scored,
                "min_ade_m": s.min_ade_m,
                "min_fde_m": s.min_fde_m,
                "miss_rate": s.miss_rate,
            }

        def per(moving: bool) -> dict[str, object]:
            return {AgentClass(s.agent_class).name.lower(): d(s) for s in self.per_class(moving)}

        return {
            "overall": d(self.overall()),
            "per_class": per(False),
            "moving": {"overall": d(self.overall(True)), "per_class": per(True)},
        }
