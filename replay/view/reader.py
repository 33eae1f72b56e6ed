"""An augmented log (``LOG.silm.mcap``) → :class:`~replay.view.data.ViewData`.

Channels are found by type, with the ``/silm/*`` topic names ``replay run``
writes preferred where a type appears more than once:

* tracks: ``/silm/tracks`` (autoware ``TrackedObjects`` in ``map``);
* predictions: ``/silm/predictions`` (autoware ``PredictedObjects``);
* metrics: ``silm_msgs/msg/PredictionMetrics``;
* ego: ``nav_msgs/msg/Odometry`` (a log with the ego only in TF shows no ego,
  and its ``base_link`` keypoints stay unplaced);
* keypoints: ``silm_msgs/msg/KeypointsArray`` (moved into ``map`` with the
  ego pose when they are in ``base_link``);
* ground truth: ``/ground_truth/objects`` (autoware ``TrackedObjects`` or
  vision_msgs ``Detection3DArray``, as ``replay run`` accepts it), when present.

Track ids come from the UUIDs ``replay run`` writes (``b"silm"`` + the id,
big-endian) or from the metrics (``AgentMetrics`` pairs UUID and track id);
other UUIDs get ids from 10000 up, in order of first sight.
"""

from __future__ import annotations

import gc
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from replay import ReplayError
from replay.decode.ground_truth import GT_DECODERS
from replay.decode.keypoints import keypoints_array
from replay.decode.objects import DecodeContext, stamp_ns, yaw_of
from replay.decode.typestore import DecodeError, MessageDecoder
from replay.sources import open_log
from replay.sources.base import ChannelInfo, LogSource, RawMessage
from replay.view.data import (
    AgentRows,
    EgoSeries,
    KeypointRows,
    MetricSeries,
    PredictionRows,
    ViewData,
)
from replay.view.reference import reference_futures
from replay.view.tf_ego import ego_rows_from_tf
from tracking.types import AUTOWARE_TO_CLASS, NUM_KEYPOINTS, AgentClass

TRACKS_TYPE = "autoware_perception_msgs/msg/TrackedObjects"
PREDICTIONS_TYPE = "autoware_perception_msgs/msg/PredictedObjects"
METRICS_TYPE = "silm_msgs/msg/PredictionMetrics"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
KEYPOINTS_TYPE = "silm_msgs/msg/KeypointsArray"
ALL_CLASSES = 255


class ViewReadError(ReplayError):
    """The log holds nothing ``replay view`` can show, or cannot be read."""


@dataclass(frozen=True, slots=True)
class ViewTopics:
    """Preferred topic of each role (a role falls back to the first channel of its type)."""

    tracks: str = "/silm/tracks"
    predictions: str = "/silm/predictions"
    metrics: str = "/silm/metrics"
    ground_truth: str = "/ground_truth/objects"


@dataclass
class _Ids:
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


def _pick(channels: list[ChannelInfo], msgtype: str, topic: str | None) -> ChannelInfo | None:
    typed = [c for c in channels if c.msgtype == msgtype]
    for c in typed:
        if c.topic == topic:
            return c
    if topic is not None and topic.startswith("/silm/"):
        return next((c for c in typed if c.topic.startswith("/silm/")), None)
    return typed[0] if typed else None


def _uuid_bytes(object_id: Any) -> bytes:
    """A ``unique_identifier_msgs/UUID`` or (ROS 1 silm_msgs) a bare ``uint8[16]`` → bytes."""
    return bytes(bytearray(getattr(object_id, "uuid", object_id)))


def _object_rows(msg: Any) -> list[tuple[bytes, int, float, float, float, float, float, float,
                                          float]]:
    """TrackedObjects → (uuid, class, x, y, z, yaw, length, width, height) per object."""
    out = []
    for o in msg.objects:
        pose = o.kinematics.pose_with_covariance.pose
        d = o.shape.dimensions
        p = pose.position
        out.append((_uuid_bytes(o.object_id), _class_of(o.classification), p.x, p.y,
                    p.z, yaw_of(pose.orientation), d.x, d.y, d.z))
    return out


def _prediction_rows(msg: Any) -> list[tuple[bytes, int, np.ndarray, np.ndarray, float]]:
    """PredictedObjects → (uuid, class, paths [M, F+1, 3], confidences [M], dt_s) per object."""
    out = []
    for o in msg.objects:
        modes = [p for p in o.kinematics.predicted_paths if len(p.path)]
        if not modes:
            continue
        steps = min(len(p.path) for p in modes)
        paths = np.array([[(q.position.x, q.position.y, q.position.z) for q in p.path[:steps]]
                          for p in modes], dtype=np.float64)
        out.append((_uuid_bytes(o.object_id), _class_of(o.classification), paths,
                    np.array([p.confidence for p in modes], dtype=np.float64),
                    stamp_ns(modes[0].time_step) / 1e9))
    return out


class _AnyClass(dict[int, AgentClass]):
    """Class map that takes every integer id (ground truth is used for positions only)."""

    def __contains__(self, key: object) -> bool:
        return True

    def __missing__(self, key: int) -> AgentClass:
        return AgentClass.UNKNOWN


_GT_CONTEXT = DecodeContext(topic="ground truth", class_map=_AnyClass())


def _gt_rows(msgtype: str, msg: Any) -> list[tuple[bytes, int, float, float, float, float,
                                                   float, float, float]]:
    """Ground truth (autoware TrackedObjects or vision_msgs Detection3DArray) → object rows."""
    frame = GT_DECODERS[msgtype](msg, _GT_CONTEXT)
    return [(o.key, int(o.agent_class), o.x_m, o.y_m, 0.0, 0.0, 0.0, 0.0, 0.0)
            for o in frame.objects]


def _extract(role: str, msgtype: str, msg: Any) -> Any:
    """The compact record a role keeps of one message (the message itself is dropped)."""
    if role == "ground_truth":
        return _gt_rows(msgtype, msg)
    if role == "tracks":
        return _object_rows(msg)
    if role == "predictions":
        return stamp_ns(msg.header.stamp), _prediction_rows(msg)
    if role == "ego_static" or (role == "ego" and msgtype == TF_TYPE):
        return msg  # resolved once all are read (replay.view.tf_ego)
    if role == "ego":
        p = msg.pose.pose
        return p.position.x, p.position.y, p.position.z, yaw_of(p.orientation)
    if role == "keypoints":
        return keypoints_array(msg), {int(a.detection_index): int(a.category) for a in msg.agents}
    _metrics([(0, msg)], _Ids())  # metrics: small, kept whole (read here once: fields ok?)
    return msg


def _by_channel(src: LogSource, dec: MessageDecoder, wanted: dict[int, str],
                failures: dict[str, list[str]]) -> dict[str, list[tuple[int, Any]]]:
    """One pass over the log: role → [(log time ns, compact record of the message)].

    A message that does not decode is left out and its error added to
    ``failures[role]``.

    The garbage collector is paused for the pass: the records are many small
    objects that all survive, and repeated collections over them made decoding
    a long log several times slower.
    """
    out: dict[str, list[tuple[int, Any]]] = {role: [] for role in wanted.values()}
    raw: RawMessage
    topics = {raw_ch.topic for raw_ch in src.channels() if raw_ch.id in wanted}
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for raw in src.raw_messages(topics=topics):
            role = wanted.get(raw.channel.id)
            if role is None:
                continue
            try:
                out[role].append((raw.log_time_ns,
                                  _extract(role, raw.channel.msgtype, dec.decode(raw))))
            except DecodeError as err:
                failures.setdefault(role, []).append(str(err))
            except (AttributeError, TypeError, ValueError, IndexError, KeyError) as err:
                # decoded with a definition of other fields (a damaged schema that parses)
                failures.setdefault(role, []).append(
                    f"{raw.channel.topic} at {raw.log_time_ns} ns: {type(err).__name__}: {err}")
    finally:
        if was_enabled:
            gc.enable()
    return out


def _class_of(classification: Any) -> int:
    if not len(classification):
        return int(AgentClass.UNKNOWN)
    best = max(classification, key=lambda c: c.probability)
    return int(AUTOWARE_TO_CLASS.get(int(best.label), AgentClass.UNKNOWN))


def _agents(msgs: list[tuple[int, Any]], ids: _Ids) -> AgentRows:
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
        t_ns=np.array(t, dtype=np.int64), track_id=np.array(tid, dtype=np.int64),
        agent_class=np.array(cls, dtype=np.int64),
        xyz_m=np.array(xyz, dtype=np.float64).reshape(-1, 3),
        yaw_rad=np.array(yaw, dtype=np.float64),
        size_m=np.array(size, dtype=np.float64).reshape(-1, 3),
        frame_t_ns=np.array(sorted({t_ns for t_ns, _ in msgs}), dtype=np.int64))


def _predictions(msgs: list[tuple[int, Any]], ids: _Ids) -> PredictionRows:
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
        t_ns=np.array(t, dtype=np.int64), track_id=np.array(tid, dtype=np.int64),
        agent_class=np.array(cls, dtype=np.int64), paths_xyz_m=paths, confidence=conf,
        dt_s=np.array(dt, dtype=np.float64), stamp_ns=np.array(stamps, dtype=np.int64))


def _metrics(msgs: list[tuple[int, Any]], ids: _Ids) -> MetricSeries:
    keys = {ALL_CLASSES: "all", **{int(c): c.name.lower() for c in AgentClass}}
    n = len(msgs)
    per_class: dict[str, dict[str, np.ndarray]] = {}
    a_t, a_stamp, a_id, a_ade, a_fde, a_miss = [], [], [], [], [], []
    for i, (t_ns, msg) in enumerate(msgs):
        stamp = stamp_ns(msg.header.stamp)
        for cm in [msg.overall, *msg.per_class]:
            key = keys.get(int(cm.agent_class), "unknown")
            series = per_class.setdefault(key, {m: np.full(n, np.nan) for m in (
                "min_ade_m", "min_fde_m", "miss_rate", "scored")})
            series["scored"][i] = cm.scored
            if cm.scored:
                series["min_ade_m"][i] = cm.min_ade_m
                series["min_fde_m"][i] = cm.min_fde_m
                series["miss_rate"][i] = cm.miss_rate
        for am in msg.agents:
            ids.named[_uuid_bytes(am.object_id)] = int(am.track_id)
            a_t.append(t_ns)
            a_stamp.append(stamp)
            a_id.append(int(am.track_id))
            a_ade.append(am.min_ade_m)
            a_fde.append(am.min_fde_m)
            a_miss.append(bool(am.miss))
    return MetricSeries(
        t_ns=np.array([t for t, _ in msgs], dtype=np.int64), per_class=per_class,
        agent_t_ns=np.array(a_t, dtype=np.int64), agent_track_id=np.array(a_id, dtype=np.int64),
        agent_min_ade_m=np.array(a_ade, dtype=np.float64),
        agent_min_fde_m=np.array(a_fde, dtype=np.float64), agent_miss=np.array(a_miss, dtype=bool),
        agent_stamp_ns=np.array(a_stamp, dtype=np.int64))


def _ego(msgs: list[tuple[int, Any]]) -> EgoSeries:
    t = np.array([t_ns for t_ns, _ in msgs], dtype=np.int64)
    rows = np.array([r for _, r in msgs], dtype=np.float64).reshape(-1, 4)
    return EgoSeries(t_ns=t, xyz_m=rows[:, :3].copy(), yaw_rad=rows[:, 3].copy())


def _ego_at(ego: EgoSeries | None, t_ns: int) -> tuple[float, float, float, float]:
    if ego is None or len(ego.t_ns) == 0:
        return 0.0, 0.0, 0.0, 0.0
    k = int(np.argmin(np.abs(ego.t_ns - t_ns)))
    return (*(float(v) for v in ego.xyz_m[k]), float(ego.yaw_rad[k]))  # type: ignore[return-value]


def _tracks_at(agents: AgentRows | None, times_ns: np.ndarray, tol_ns: int = 500_000_000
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
    t_all, id_all, xy_all = np.concatenate(parts_t), np.concatenate(parts_id), np.concatenate(
        parts_xy)
    by_t = np.argsort(t_all, kind="stable")
    t_all, id_all, xy_all = t_all[by_t], id_all[by_t], xy_all[by_t]
    cuts = np.flatnonzero(np.diff(t_all)) + 1
    return {int(t_all[c[0]]): (id_all[c], xy_all[c])
            for c in np.split(np.arange(len(t_all)), cuts) if len(c)}


def _keypoints(msgs: list[tuple[int, Any]], ego: EgoSeries | None, agents: AgentRows | None,
               radius_m: float = 2.5) -> KeypointRows:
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
        pm = np.stack([x0 + c * p[..., 0] - s * p[..., 1], y0 + s * p[..., 0] + c * p[..., 1],
                       z0 + p[..., 2]], axis=-1)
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
        t_ns=np.array(t, dtype=np.int64), track_id=np.array(tid, dtype=np.int64),
        agent_class=np.array(cls, dtype=np.int64),
        xyz_m=np.array(xyz, dtype=np.float64).reshape(-1, NUM_KEYPOINTS, 3),
        confidence=np.array(conf, dtype=np.float64).reshape(-1, NUM_KEYPOINTS))


ROLES = ("tracks", "predictions", "metrics", "ego", "keypoints", "ground_truth")


def read_view_data(
    path: Path, topics: ViewTopics | None = None, roles: tuple[str, ...] = ROLES
) -> ViewData:
    """Decode everything ``replay view`` shows from one augmented (or plain) log.

    Args:
        path: ``LOG.silm.mcap`` (any log format :func:`replay.sources.open_log` reads).
        topics: Preferred topics of the roles.
        roles: The roles to decode (others are left out, e.g. for scoring only).

    Raises:
        ViewReadError: unreadable log, or neither tracks nor predictions nor ego in it.
    """
    tp = topics or ViewTopics()
    try:
        src = open_log(path)
    except ReplayError as err:
        raise ViewReadError(str(err)) from None
    try:
        chans = src.channels()
        found = {
            "tracks": _pick(chans, TRACKS_TYPE, tp.tracks),
            "predictions": _pick(chans, PREDICTIONS_TYPE, tp.predictions),
            "metrics": _pick(chans, METRICS_TYPE, tp.metrics),
            "ego": _pick(chans, ODOMETRY_TYPE, None) or next(
                (c for c in chans if c.msgtype == TF_TYPE and "static" not in c.topic), None),
            "ego_static": next(
                (c for c in chans if c.msgtype == TF_TYPE and "static" in c.topic), None),
            "keypoints": _pick(chans, KEYPOINTS_TYPE, None),
            "ground_truth": next((c for c in chans if c.topic == tp.ground_truth
                                  and c.msgtype in GT_DECODERS), None),
        }
        if found["ego"] is None or found["ego"].msgtype != TF_TYPE:
            found["ego_static"] = None  # static TF is read only for an ego from TF
        picked = {role: (ch if role in roles or (role == "ego_static" and "ego" in roles)
                         else None) for role, ch in found.items()}  # fmt: skip
        dec = MessageDecoder.for_channels(chans)
        wanted = {ch.id: role for role, ch in picked.items() if ch is not None}
        failures: dict[str, list[str]] = {}
        msgs = _by_channel(src, dec, wanted, failures)
        damage = list(src.warnings)  # e.g. a truncated file, read up to the cut
    except ReplayError as err:
        raise ViewReadError(f"{path}: {err}") from None
    finally:
        src.close()
    data = _assemble(path, picked, msgs)
    data.warnings.extend(damage)
    for role, errors in failures.items():
        ch = picked[role]
        data.decode_failures[role] = len(errors)
        data.warnings.append(f"{len(errors)} {role} message(s) of {ch.topic if ch else role} "
                             f"did not decode and are left out (first: {errors[0]})")
    return data


def _assemble(path: Path, roles: dict[str, ChannelInfo | None],
              msgs: dict[str, list[tuple[int, Any]]]) -> ViewData:
    if roles["tracks"] is None and roles["predictions"] is None and roles["ego"] is None:
        raise ViewReadError(f"{path}: no tracks, predictions or odometry to show "
                            "(is this an augmented log? try --predict)")
    ids = _Ids()
    metrics = _metrics(msgs["metrics"], ids) if roles["metrics"] is not None else None
    agents = _agents(msgs["tracks"], ids) if roles["tracks"] is not None else None
    ego_ch = roles["ego"]
    if ego_ch is not None and ego_ch.msgtype == TF_TYPE:
        statics = [m for _, m in msgs.get("ego_static", [])]
        rows = ego_rows_from_tf(statics, [m for _, m in msgs["ego"]])
        ego = _ego(rows) if rows else None
    else:
        ego = _ego(msgs["ego"]) if ego_ch is not None else None
    preds = _predictions(msgs["predictions"], ids) if roles["predictions"] is not None else None
    gt = (_agents(msgs["ground_truth"], _Ids(silm_ids=False))
          if roles["ground_truth"] is not None else None)
    kps = _keypoints(msgs["keypoints"], ego, agents) if roles["keypoints"] is not None else None
    reference = (reference_futures(preds, agents, gt) if preds is not None and agents is not None
                 else [])
    return ViewData(ego=ego, agents=agents, keypoints=kps, predictions=preds, reference=reference,
                    reference_source="ground_truth" if gt is not None else "tracks",
                    metrics=metrics, source_path=str(path))
