"""A live track's bookkeeping and life cycle: hits, existence log-odds, label votes, status.

A track starts tentative, is confirmed at ``confirm_hits`` detection-updates
and ``confirm_min_logit`` existence log-odds, coasts while it is missed and is
deleted after ``max_coast_s`` without an update (``tentative_max_age_s`` while
tentative). Each detection adds the log-odds of its score to the track's
existence, each miss takes ``miss_logit`` off (clipped to
+-``existence_max_logit``; :class:`~tracking.config.TrackerConfig`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tracking.association import score_logit
from tracking.config import TrackerConfig
from tracking.stats import TrackerStats
from tracking.store import TrackBuffer
from tracking.types import AgentClass, Track, TrackStatus

CLASS_OF = {int(c): c for c in AgentClass}
LABEL_CLASS = [0, 1, 1, 1, 1, 3, 3, 2]  # ObjectLabel value -> its AgentClass value


@dataclass(slots=True)
class LiveTrack:
    """Bookkeeping of one track (its filter state is a row of the bank while it lives)."""

    track_id: int
    agent_class: AgentClass
    status: TrackStatus
    hits: int
    last_update_ns: int
    source_id: int | None
    key: int  # its key in the frame store while it lives
    label: int  # ObjectLabel value: most votes, a tie to the latest (see record_hits)
    votes: list[int]  # [8] detections of each ObjectLabel value (of the track's class)
    logit: float = 0.0  # existence log-odds (TrackerConfig.miss_logit)
    buf: TrackBuffer | None = None  # its states once finished


def record_hits(
    live: Sequence[LiveTrack],
    rows: np.ndarray,
    t: int,
    labels: np.ndarray,
    scores: np.ndarray,
    config: TrackerConfig,
    stats: TrackerStats,
) -> None:
    """Count a detection-update at ``t`` of the tracks of ``rows``; confirm them.

    Each detection's score (``scores``) adds its log-odds to its track's existence;
    a track is confirmed at ``confirm_hits`` updates and ``confirm_min_logit``.

    Each detection's fine label (``labels``, [len(rows)]) is a vote for its track's
    label when it is one of the track's class; the label with most votes wins, a
    tie going to the latest.
    """
    cfg = config
    confirm_hits, confirm_logit = cfg.confirm_hits, cfg.confirm_min_logit
    cap = cfg.existence_max_logit
    gain = score_logit(scores, cap).tolist()
    for r, lab, g in zip(rows.tolist(), labels.tolist(), gain, strict=True):
        lt = live[r]
        lt.hits += 1
        lt.logit = min(lt.logit + g, cap)
        lt.last_update_ns = t
        if LABEL_CLASS[lab] == lt.agent_class:
            votes = lt.votes
            votes[lab] += 1
            if lab != lt.label and votes[lab] >= votes[lt.label]:
                lt.label = lab
        if (
            lt.status is not TrackStatus.CONFIRMED
            and lt.hits >= confirm_hits
            and (lt.status is not TrackStatus.TENTATIVE or lt.logit >= confirm_logit)
        ):
            if lt.status is TrackStatus.TENTATIVE:
                stats.tracks_confirmed += 1
            lt.status = TrackStatus.CONFIRMED


def coast_unmatched(
    live: Sequence[LiveTrack], t: int, updated: np.ndarray, config: TrackerConfig
) -> list[int]:
    """Miss the tracks not ``updated`` at ``t`` and coast them; the rows of those to delete.

    A miss takes ``miss_logit`` off the existence log-odds. A tentative track is
    deleted once ``tentative_max_age_s`` passed since its last update, any other
    once ``max_coast_s`` passed; the others coast.
    """
    cfg = config
    drop = []
    miss, floor = cfg.miss_logit, -cfg.existence_max_logit
    for i in (~updated).nonzero()[0].tolist():
        lt = live[i]
        lt.logit = max(lt.logit - miss, floor)
        age_s = (t - lt.last_update_ns) * 1e-9
        if lt.status is TrackStatus.TENTATIVE:
            if age_s > cfg.tentative_max_age_s:
                drop.append(i)
        elif age_s > cfg.max_coast_s:
            drop.append(i)
        else:
            lt.status = TrackStatus.COASTING
    return drop


def as_track(lt: LiveTrack, buf: TrackBuffer) -> Track:
    """The :class:`~tracking.types.Track` of ``lt`` with the states of ``buf``."""
    return Track(
        track_id=lt.track_id,
        agent_class=lt.agent_class,
        status=lt.status,
        states=buf.to_states(),
        label=lt.label,
    )
