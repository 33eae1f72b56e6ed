"""The future each prediction is scored against, rebuilt from the augmented log.

With ground truth in the log, a predicted track is paired with the ground-truth
object nearest to it at the prediction time (within ``match_radius_m``) and
that object's later positions are the reference. Without ground truth, the
track's own later positions are. Steps with no position within half a step of
their time are NaN.
"""

from __future__ import annotations

import numpy as np

from replay.view.data import AgentRows, FloatArray, IntArray, PredictionRows


class _Index:
    """Per-id sorted stamps and positions of some :class:`AgentRows`."""

    def __init__(self, rows: AgentRows) -> None:
        self.rows = rows
        order = np.lexsort((rows.t_ns, rows.track_id))
        ids = rows.track_id[order]
        cuts = np.flatnonzero(np.diff(ids)) + 1
        self.by_id: dict[int, tuple[IntArray, FloatArray]] = {}
        for chunk in np.split(order, cuts):
            if len(chunk):
                self.by_id[int(rows.track_id[chunk[0]])] = (rows.t_ns[chunk], rows.xyz_m[chunk])
        by_t = np.argsort(rows.t_ns, kind="stable")
        self._t_sorted = rows.t_ns[by_t]
        self._by_t = by_t
        self.frames = np.unique(rows.t_ns)

    def lookup(self, track_id: int, t_ns: IntArray, tol_ns: int) -> FloatArray:
        """[len(t_ns), 3] positions of ``track_id`` at ``t_ns`` (NaN where none within tol)."""
        out = np.full((len(t_ns), 3), np.nan)
        hit = self.by_id.get(track_id)
        if hit is None:
            return out
        ts, xyz = hit
        j = np.clip(np.searchsorted(ts, t_ns), 1, max(len(ts) - 1, 1))
        if len(ts) == 1:
            j = np.zeros(len(t_ns), dtype=np.int64)
        else:
            left_closer = np.abs(ts[j - 1] - t_ns) <= np.abs(ts[j] - t_ns)
            j = np.where(left_closer, j - 1, j)
        ok = np.abs(ts[j] - t_ns) <= tol_ns
        out[ok] = xyz[j[ok]]
        return out

    def nearest_at(self, t_ns: int, xy_m: FloatArray, tol_ns: int, radius_m: float) -> int | None:
        """Id of the row nearest to ``xy_m`` in the frame closest to ``t_ns``."""
        if len(self.frames) == 0:
            return None
        k = int(np.argmin(np.abs(self.frames - t_ns)))
        if abs(int(self.frames[k]) - t_ns) > tol_ns:
            return None
        lo, hi = (
            np.searchsorted(self._t_sorted, self.frames[k], side="left"),
            np.searchsorted(self._t_sorted, self.frames[k], side="right"),
        )
        sel = self._by_t[lo:hi]  # rows of that frame
        d = np.hypot(*(self.rows.xyz_m[sel, :2] - xy_m[:2]).T)
        best = int(np.argmin(d))
        return int(self.rows.track_id[sel[best]]) if d[best] <= radius_m else None


def reference_futures(
    predictions: PredictionRows,
    tracks: AgentRows,
    ground_truth: AgentRows | None = None,
    match_radius_m: float = 2.0,
) -> list[FloatArray]:
    """For each prediction row, the [F + 1, 3] reference (NaN where unknown).

    Args:
        predictions: Predicted futures; path point ``j`` is at ``t + j * dt_s``
            (point 0 is the agent at the prediction time, as ``replay run`` writes it).
        tracks: The log's tracks (positions at the prediction time and later).
        ground_truth: Ground-truth objects, when the log has them.
        match_radius_m: Largest track ↔ ground-truth distance for a pairing.
    """
    track_index = _Index(tracks)
    gt_index = _Index(ground_truth) if ground_truth is not None and len(ground_truth.t_ns) else None
    out: list[FloatArray] = []
    for i in range(len(predictions.t_ns)):
        t0 = int(predictions.t_ns[i])
        steps = predictions.paths_xyz_m[i].shape[1]
        dt_ns = round(float(predictions.dt_s[i]) * 1e9)
        tol = max(dt_ns // 2, 1)
        times = t0 + dt_ns * np.arange(steps, dtype=np.int64)  # step 0 = the prediction time
        tid = int(predictions.track_id[i])
        if gt_index is None:
            out.append(track_index.lookup(tid, times, tol))
            continue
        here = track_index.lookup(tid, np.array([t0]), tol)[0]
        gid = None if np.isnan(here).any() else gt_index.nearest_at(t0, here, tol, match_radius_m)
        out.append(
            gt_index.lookup(gid, times, tol) if gid is not None else np.full((steps, 3), np.nan)
        )
    return out
