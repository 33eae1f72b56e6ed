"""The view reader's records → the columns of :class:`~replay.view.data.ViewData`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from replay.decode.objects import stamp_ns
from replay.view.data import AgentRows, EgoSeries, KeypointRows, MetricSeries, PredictionRows
from replay.view.records import uuid_bytes
from tracking.types import NUM_KEYPOINTS, AgentClass

ALL_CLASSES = 255


@dataclass
class TrackIds:
    """UUID bytes → track id."""

    named: dict[bytes, int] = field(default_factory=dict)
    extra: dict[bytes, int] = field(default_factory=dict)
    silm_ids: bool = True  # decode replay run's b"silm" + id UUIDs

    def of_key(self, key: bytes) -> int:
        """Track id of UUID bytes."""
        if key in self.named:
            return self.named[key]
        # replay run's UUID: b"silm" + the id (big-endian)
        if self.silm_ids and len(key) == 16 and key[:4] == b"silm":
            return int.from_bytes(key[4:], "big")
        if key not in self.extra:
            self.extra[key] = 10_000 + len(self.extra)
        return self.extra[key]


def agent_rows(msgs: list[tuple[int, Any]], ids: TrackIds) -> AgentRows:
    """Object records of the tracks (or the ground truth) → one row per object."""
    t, tid, cls, xyz, yaw, size = [], [], [], [], [], []
    for t_ns, rows in msgs:
        for uuid, c, x, y, z, h, ln, w, ht in rows:
            t.append(t_ns)
            tid.append(ids.of_key(uuid))
            cls.append(c)
            xyz.append((x, y, z))
            yaw.append(h)
            size.append((ln, w, ht))
    return AgentRows(
        t_ns=np.array(t, dtype=np.int64),
        track_id=np.array(tid, dtype=np.int64),
        agent_class=np.array(cls, dtype=np.int64),
        xyz_m=np.array(xyz, dtype=np.float64).reshape(-1, 3),
        yaw_rad=np.array(yaw, dtype=np.float64),
        size_m=np.array(size, dtype=np.float64).reshape(-1, 3),
        frame_t_ns=np.array(sorted({t_ns for t_ns, _ in msgs}), dtype=np.int64),
    )


def prediction_rows(msgs: list[tuple[int, Any]], ids: TrackIds) -> PredictionRows:
    """Prediction records → one row per predicted object."""
    t, tid, cls, paths, conf, dt, stamps = [], [], [], [], [], [], []
    for t_ns, (stamp, rows) in msgs:
        for uuid, c, p, cf, dt_s in rows:
            t.append(t_ns)
            stamps.append(stamp)
            tid.append(ids.of_key(uuid))
            cls.append(c)
            paths.append(p)
            conf.append(cf)
            dt.append(dt_s)
    return PredictionRows(
        t_ns=np.array(t, dtype=np.int64),
        track_id=np.array(tid, dtype=np.int64),
        agent_class=np.array(cls, dtype=np.int64),
        paths_xyz_m=paths,
        confidence=conf,
        dt_s=np.array(dt, dtype=np.float64),
        stamp_ns=np.array(stamps, dtype=np.int64),
    )


def metric_series(msgs: list[tuple[int, Any]], ids: TrackIds) -> MetricSeries:
    """PredictionMetrics messages → per-class series and per-agent rows; the agents' UUIDs
    are named in ``ids``."""
    keys = {ALL_CLASSES: "all", **{int(c): c.name.lower() for c in AgentClass}}
    n = len(msgs)
    per_class: dict[str, dict[str, np.ndarray]] = {}
    a_t, a_stamp, a_id, a_ade, a_fde, a_miss = [], [], [], [], [], []
    for i, (t_ns, msg) in enumerate(msgs):
        stamp = stamp_ns(msg.header.stamp)
        for cm in [msg.overall, *msg.per_class]:
            key = keys.get(int(cm.agent_class), "unknown")
            series = per_class.setdefault(
                key,
                {m: np.full(n, np.nan) for m in ("min_ade_m", "min_fde_m", "miss_rate", "scored")},
            )
            series["scored"][i] = cm.scored
            if cm.scored:
                series["min_ade_m"][i] = cm.min_ade_m
                series["min_fde_m"][i] = cm.min_fde_m
                series["miss_rate"][i] = cm.miss_rate
        for am in msg.agents:
            ids.named[uuid_bytes(am.object_id)] = int(am.track_id)
            a_t.append(t_ns)
            a_stamp.append(stamp)
            a_id.append(int(am.track_id))
            a_ade.append(am.min_ade_m)
            a_fde.append(am.min_fde_m)
            a_miss.append(bool(am.miss))
    return MetricSeries(
        t_ns=np.array([t for t, _ in msgs], dtype=np.int64),
        per_class=per_class,
        agent_t_ns=np.array(a_t, dtype=np.int64),
        agent_track_id=np.array(a_id, dtype=np.int64),
        agent_min_ade_m=np.array(a_ade, dtype=np.float64),
        agent_min_fde_m=np.array(a_fde, dtype=np.float64),
        agent_miss=np.array(a_miss, dtype=bool),
        agent_stamp_ns=np.array(a_stamp, dtype=np.int64),
    )


def ego_series(msgs: list[tuple[int, Any]]) -> EgoSeries:
    """Ego records (x, y, z, yaw) → the ego series."""
    t = np.array([t_ns for t_ns, _ in msgs], dtype=np.int64)
    rows = np.array([r for _, r in msgs], dtype=np.float64).reshape(-1, 4)
    return EgoSeries(t_ns=t, xyz_m=rows[:, :3].copy(), yaw_rad=rows[:, 3].copy())


def _ego_at(ego: EgoSeries | None, t_ns: int) -> tuple[float, float, float, float]:
    if ego is None or len(ego.t_ns) == 0:
        return 0.0, 0.0, 0.0, 0.0
    k = int(np.argmin(np.abs(ego.t_ns - t_ns)))
    return (*(float(v) for v in ego.xyz_m[k]), float(ego.yaw_rad[k]))  # type: ignore[return-value]


def _tracks_at(
    agents: AgentRows | None, times_ns: np.ndarray, tol_ns: int = 500_000_000
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Stamp → (track ids [C], positions [C, 2]) of the tracks alive at that stamp.

    Positions are linearly interpolated between a track's stamps (and held for
    ``tol_ns`` past its ends).
    """
    if agents is None or not len(agents.t_ns) or not len(times_ns):
        return {}
    order = np.lexsort((agents.t_ns, agents.track_id))
    ids = agents.track_id[order]
    parts_t, parts_id, parts_xy = [], [], []
    for chunk in np.split(order, np.flatnonzero(np.diff(ids)) + 1):
        ts, xy = agents.t_ns[chunk], agents.xyz_m[chunk, :2]
        lo = np.searchsorted(times_ns, ts[0] - tol_ns)
        hi = np.searchsorted(times_ns, ts[-1] + tol_ns, side="right")
        tt = times_ns[lo:hi]
        parts_t.append(tt)
        parts_id.append(np.full(len(tt), agents.track_id[chunk[0]]))
        parts_xy.append(np.column_stack([np.interp(tt, ts, xy[:, 0]), np.interp(tt, ts, xy[:, 1])]))
    t_all, id_all, xy_all = (
        np.concatenate(parts_t),
        np.concatenate(parts_id),
        np.concatenate(parts_xy),
    )
    by_t = np.argsort(t_all, kind="stable")
    t_all, id_all, xy_all = t_all[by_t], id_all[by_t], xy_all[by_t]
    cuts = np.flatnonzero(np.diff(t_all)) + 1
    return {
        int(t_all[c[0]]): (id_all[c], xy_all[c])
        for c in np.split(np.arange(len(t_all)), cuts)
        if len(c)
    }


def keypoint_rows(
    msgs: list[tuple[int, Any]],
    ego: EgoSeries | None,
    agents: AgentRows | None,
    radius_m: float = 2.5,
) -> KeypointRows:
    """Keypoints in map, each set given to the track nearest to its centroid."""
    t, tid, cls, xyz, conf = [], [], [], [], []
    alive = _tracks_at(agents, np.unique(np.array([t_ns for t_ns, _ in msgs], dtype=np.int64)))
    none = (np.zeros(0, dtype=np.int64), np.zeros((0, 2)))
    for t_ns, (kps, cat) in msgs:
        if not kps.by_index:
            continue
        x0, y0, z0, yaw0 = (0.0, 0.0, 0.0, 0.0) if kps.frame_id == "map" else _ego_at(ego, t_ns)
        c, s = math.cos(yaw0), math.sin(yaw0)
        p = np.stack([kp.xyz_m for kp in kps.by_index.values()])  # [n, 9, 3]
        # base_link -> map: rotate by the ego yaw, then translate by the ego position
        pm = np.stack(
            [
                x0 + c * p[..., 0] - s * p[..., 1],
                y0 + s * p[..., 0] + c * p[..., 1],
                z0 + p[..., 2],
            ],
            axis=-1,
        )
        cand_id, cand_xy = alive.get(t_ns, none)
        owner = np.full(len(pm), -1, dtype=np.int64)
        if len(cand_id):
            d = np.linalg.norm(pm.mean(axis=1)[:, None, :2] - cand_xy[None], axis=-1)  # [n, C]
            best = np.argmin(d, axis=1)
            near = d[np.arange(len(pm)), best] <= radius_m
            owner[near] = cand_id[best[near]]
        for k, (index, kp) in enumerate(kps.by_index.items()):
            t.append(t_ns)
            tid.append(int(owner[k]))
            cls.append(cat.get(index, 0))
            xyz.append(pm[k])
            conf.append(kp.confidence)
    return KeypointRows(
        t_ns=np.array(t, dtype=np.int64),
        track_id=np.array(tid, dtype=np.int64),
        agent_class=np.array(cls, dtype=np.int64),
        xyz_m=np.array(xyz, dtype=np.float64).reshape(-1, NUM_KEYPOINTS, 3),
        confidence=np.array(conf, dtype=np.float64).reshape(-1, NUM_KEYPOINTS),
    )
