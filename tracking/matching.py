"""One frame's association: followed source ids, then gated Hungarian, then the fallback radius.

First (when following ids) a detection whose source id a live track owns
goes to that track. The free tracks and detections are then matched by
:func:`tracking.association.assign_pairs` on the gated Mahalanobis distance
(class-aware, the chi-square gate of ``gate_prob``), minimising the negative
log-likelihood. Last, a left-over confirmed track and a detection of its
class closer than the class's ``fallback_radius_m`` are matched even outside
the gate (so that the object gets no duplicate track).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from tracking.association import assign_pairs, gated_costs
from tracking.filters import Filters
from tracking.ingest import MapDetections
from tracking.lifecycle import LiveTrack
from tracking.stats import TrackerStats
from tracking.types import FloatArray, TrackStatus


def chi2_2dof_ppf(p: float) -> float:
    """The chi-square quantile of probability ``p`` with 2 degrees of freedom: its CDF is
    ``1 - exp(-x / 2)``, so ``-2 ln(1 - p)`` exactly (what ``scipy.stats.chi2.ppf(p, 2)``
    computes, to the last bit or so, without scipy.stats' 0.4 s import)."""
    return -2.0 * math.log1p(-p)


def associate(
    dets: MapDetections,
    live: Sequence[LiveTrack],
    bank: Filters,
    by_source: Mapping[int, LiveTrack],
    stats: TrackerStats,
    *,
    follow_ids: bool,
    gate: float,
    fallback_m: FloatArray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Matched (track rows, detection rows) and the unmatched detection rows.

    Args:
        dets: the frame's detections (in ``map``).
        live: the live tracks; row ``i`` of ``bank`` (predicted to the frame) is ``live[i]``.
        by_source: source id -> the live track that owns it.
        stats: where the odd detections are counted.
        follow_ids: associate by source id first.
        gate: the largest squared Mahalanobis distance of a gated match.
        fallback_m: [n_classes] fallback radius of each class value (m; 0: none).
    """
    m, n = len(dets), len(live)
    rows: list[int] = []
    cols: list[int] = []
    free = np.ones(m, dtype=bool)
    if follow_ids and m:
        _follow_ids(dets, live, by_source, stats, rows, cols, free)
    free_t = np.ones(n, dtype=bool)
    free_t[rows] = False
    if n > len(rows) and m > len(cols):  # free tracks and free detections
        tr, de = _gated(dets, bank, gate, free_t, free)
        rows.extend(tr.tolist())
        cols.extend(de.tolist())
        free[de] = False
        free_t[tr] = False
    if np.count_nonzero(free) and np.count_nonzero(free_t):
        _fallback(dets, live, bank, fallback_m, rows, cols, free, free_t)
    rows_a, cols_a = np.array(rows, dtype=np.intp), np.array(cols, dtype=np.intp)
    order = np.argsort(rows_a, kind="stable")  # track order: cheap bank updates
    return rows_a[order], cols_a[order], free.nonzero()[0]


def _gated(
    dets: MapDetections, bank: Filters, gate: float, free_t: np.ndarray, free: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Gated Hungarian matches (track rows, detection rows) of the free ones."""
    ti, di = free_t.nonzero()[0], free.nonzero()[0]
    # every row free (the common case): views instead of gathers, the same numbers
    st: np.ndarray | slice = slice(None) if len(ti) == len(free_t) else ti
    sd: np.ndarray | slice = slice(None) if len(di) == len(free) else di
    d2, nll = gated_costs(bank.x[st, :2], bank.P[st, :2, :2], bank.R_pos[st], dets.xy[sd])
    allowed = bank.cls[st][:, None] == dets.cls[sd][None, :]
    tr, de = assign_pairs(d2, allowed, gate, cost=nll)
    return ti[tr], di[de]


def _fallback(
    dets: MapDetections,
    live: Sequence[LiveTrack],
    bank: Filters,
    fallback_m: FloatArray,
    rows: list[int],
    cols: list[int],
    free: np.ndarray,
    free_t: np.ndarray,
) -> None:
    """A left-over confirmed track and detection of its class closer than the class
    radius are the same object even outside the gate (no duplicate track)."""
    radius = fallback_m[bank.cls].tolist()  # [N] per track
    ti = np.array(
        [
            i
            for i in free_t.nonzero()[0].tolist()
            if live[i].status is not TrackStatus.TENTATIVE and radius[i] > 0.0
        ],
        dtype=np.intp,
    )
    if not len(ti):
        return
    di = free.nonzero()[0]
    dist = np.hypot(*(dets.xy[di][None, :, :] - bank.x[ti, None, :2]).transpose(2, 0, 1))
    allowed = bank.cls[ti][:, None] == dets.cls[di][None, :]
    tr, de = assign_pairs(dist / fallback_m[bank.cls[ti]][:, None], allowed, 1.0)
    rows.extend(ti[tr].tolist())
    cols.extend(di[de].tolist())
    free[di[de]] = False


def _follow_ids(
    dets: MapDetections,
    live: Sequence[LiveTrack],
    by_source: Mapping[int, LiveTrack],
    stats: TrackerStats,
    rows: list[int],
    cols: list[int],
    free: np.ndarray,
) -> None:
    """Match each detection whose source id a live track owns to that track (the first
    of a repeated id; a changed class is counted, not refused)."""
    row_of = {id(lt): i for i, lt in enumerate(live)}
    seen: set[int] = set()
    for j, sid in enumerate(dets.source_ids):
        if sid is None:
            continue
        if sid in seen:
            stats.duplicate_id_detections += 1
            continue
        seen.add(sid)
        lt = by_source.get(sid)
        if lt is None:
            continue  # a new source id: left free, so it starts a track
        if int(lt.agent_class) != int(dets.cls[j]):
            stats.class_mismatch_detections += 1
        rows.append(row_of[id(lt)])
        cols.append(j)
        free[j] = False
