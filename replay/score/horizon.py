"""Error vs. prediction horizon, from an augmented log's predictions and reference.

For every agent the log's metrics scored (``AgentMetrics``), the mode with
the lowest mean displacement (the minADE mode) is compared with the
reference future (:mod:`replay.view.reference`: ground truth when the log
has it, else the track's later positions), step by step, in the plane (L2,
metres). Step ``j`` is ``j * dt_s`` after the prediction time. Steps where
the reference is unknown are left out of that step's mean.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.score.jobs import HorizonStat
from replay.view.data import ViewData
from replay.view.reader import read_view_data

SCORING_ROLES = ("tracks", "predictions", "metrics", "ground_truth")


def horizon_errors(data: ViewData) -> list[HorizonStat]:
    """Per future step: scored agents and mean displacement of their minADE mode."""
    pred, metrics = data.predictions, data.metrics
    if pred is None or metrics is None or not len(pred.t_ns) or not data.reference:
        return []
    p_stamp = pred.stamp_ns if len(pred.stamp_ns) else pred.t_ns
    m_stamp = metrics.agent_stamp_ns if len(metrics.agent_stamp_ns) else metrics.agent_t_ns
    row_of = {
        (int(t), int(i)): k for k, (t, i) in enumerate(zip(p_stamp, pred.track_id, strict=True))
    }
    sums: dict[int, list[float]] = {}
    dt_of: dict[int, float] = {}
    for t, tid in zip(m_stamp, metrics.agent_track_id, strict=True):
        k = row_of.get((int(t), int(tid)))
        if k is None:
            continue
        paths = pred.paths_xyz_m[k][:, 1:, :2]  # [M, F, 2], step 0 is the current position
        ref = data.reference[k][1:, :2]  # [F, 2]
        d = np.linalg.norm(paths - ref[None], axis=-1)  # [M, F]
        known = np.isfinite(ref).all(axis=1)
        if not known.any():
            continue
        best = int(np.argmin(d[:, known].mean(axis=1)))
        for j in np.flatnonzero(known):
            acc = sums.setdefault(int(j) + 1, [0.0, 0.0])
            acc[0] += 1
            acc[1] += float(d[best, j])
            dt_of[int(j) + 1] = float(pred.dt_s[k])
    return [
        HorizonStat(horizon_s=round(j * dt_of[j], 6), scored=int(n), mean_de_m=s / n)
        for j, (n, s) in sorted(sums.items())
    ]


def horizon_errors_of_log(path: Path) -> list[HorizonStat]:
    """:func:`horizon_errors` of an augmented log on disk."""
    return horizon_errors(read_view_data(path, roles=SCORING_ROLES))
