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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from replay import ReplayError
from replay.decode.ground_truth import GT_DECODERS
from replay.decode.keypoints import keypoints_array
from replay.decode.objects import stamp_ns, yaw_of
from replay.decode.typestore import DecodeError, MessageDecoder
from replay.sources import open_log
from replay.sources.base import ChannelInfo, LogSource, RawMessage
from replay.view.columns import (
    TrackIds,
    agent_rows,
    ego_series,
    keypoint_rows,
    metric_series,
    prediction_rows,
)
from replay.view.data import ViewData
from replay.view.records import ground_truth_records, object_records, prediction_records
from replay.view.reference import reference_futures
from replay.view.tf_ego import ego_rows_from_tf

TRACKS_TYPE = "autoware_perception_msgs/msg/TrackedObjects"
PREDICTIONS_TYPE = "autoware_perception_msgs/msg/PredictedObjects"
METRICS_TYPE = "silm_msgs/msg/PredictionMetrics"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
KEYPOINTS_TYPE = "silm_msgs/msg/KeypointsArray"


class ViewReadError(ReplayError):
    """The log holds nothing ``replay view`` can show, or cannot be read."""


@dataclass(frozen=True, slots=True)
class ViewTopics:
    """Preferred topic of each role (a role falls back to the first channel of its type)."""

    tracks: str = "/silm/tracks"
    predictions: str = "/silm/predictions"
    metrics: str = "/silm/metrics"
    ground_truth: str = "/ground_truth/objects"


def _pick(channels: list[ChannelInfo], msgtype: str, topic: str | None) -> ChannelInfo | None:
    typed = [c for c in channels if c.msgtype == msgtype]
    for c in typed:
        if c.topic == topic:
            return c
    if topic is not None and topic.startswith("/silm/"):
        return next((c for c in typed if c.topic.startswith("/silm/")), None)
    return typed[0] if typed else None


def _extract(role: str, msgtype: str, msg: Any) -> Any:
    """The compact record a role keeps of one message (the message itself is dropped)."""
    if role == "ground_truth":
        return ground_truth_records(msgtype, msg)
    if role == "tracks":
        return object_records(msg)
    if role == "predictions":
        return stamp_ns(msg.header.stamp), prediction_records(msg)
    if role == "ego_static" or (role == "ego" and msgtype == TF_TYPE):
        return msg  # resolved once all are read (replay.view.tf_ego)
    if role == "ego":
        p = msg.pose.pose
        return p.position.x, p.position.y, p.position.z, yaw_of(p.orientation)
    if role == "keypoints":
        return keypoints_array(msg), {int(a.detection_index): int(a.category) for a in msg.agents}
    metric_series([(0, msg)], TrackIds())  # metrics: small, kept whole (read here once: fields ok?)
    return msg


def _by_channel(
    src: LogSource, dec: MessageDecoder, wanted: dict[int, str], failures: dict[str, list[str]]
) -> dict[str, list[tuple[int, Any]]]:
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
                out[role].append(
                    (raw.log_time_ns, _extract(role, raw.channel.msgtype, dec.decode(raw)))
                )
            except DecodeError as err:
                failures.setdefault(role, []).append(str(err))
            except (AttributeError, TypeError, ValueError, IndexError, KeyError) as err:
                # decoded with a definition of other fields (a damaged schema that parses)
                failures.setdefault(role, []).append(
                    f"{raw.channel.topic} at {raw.log_time_ns} ns: {type(err).__name__}: {err}"
                )
    finally:
        if was_enabled:
            gc.enable()
    return out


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
            "ego": _pick(chans, ODOMETRY_TYPE, None)
            or next((c for c in chans if c.msgtype == TF_TYPE and "static" not in c.topic), None),
            "ego_static": next(
                (c for c in chans if c.msgtype == TF_TYPE and "static" in c.topic), None
            ),
            "keypoints": _pick(chans, KEYPOINTS_TYPE, None),
            "ground_truth": next(
                (c for c in chans if c.topic == tp.ground_truth and c.msgtype in GT_DECODERS), None
            ),
        }
        if found["ego"] is None or found["ego"].msgtype != TF_TYPE:
            found["ego_static"] = None  # static TF is read only for an ego from TF
        picked = {
            role: (ch if role in roles or (role == "ego_static" and "ego" in roles) else None)
            for role, ch in found.items()
        }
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
        data.warnings.append(
            f"{len(errors)} {role} message(s) of {ch.topic if ch else role} "
            f"did not decode and are left out (first: {errors[0]})"
        )
    return data


def _assemble(
    path: Path, roles: dict[str, ChannelInfo | None], msgs: dict[str, list[tuple[int, Any]]]
) -> ViewData:
    if roles["tracks"] is None and roles["predictions"] is None and roles["ego"] is None:
        raise ViewReadError(
            f"{path}: no tracks, predictions or odometry to show "
            "(is this an augmented log? try --predict)"
        )
    ids = TrackIds()
    metrics = metric_series(msgs["metrics"], ids) if roles["metrics"] is not None else None
    agents = agent_rows(msgs["tracks"], ids) if roles["tracks"] is not None else None
    ego_ch = roles["ego"]
    if ego_ch is not None and ego_ch.msgtype == TF_TYPE:
        statics = [m for _, m in msgs.get("ego_static", [])]
        rows = ego_rows_from_tf(statics, [m for _, m in msgs["ego"]])
        ego = ego_series(rows) if rows else None
    else:
        ego = ego_series(msgs["ego"]) if ego_ch is not None else None
    preds = prediction_rows(msgs["predictions"], ids) if roles["predictions"] is not None else None
    gt = (
        agent_rows(msgs["ground_truth"], TrackIds(silm_ids=False))
        if roles["ground_truth"] is not None
        else None
    )
    kps = keypoint_rows(msgs["keypoints"], ego, agents) if roles["keypoints"] is not None else None
    reference = (
        reference_futures(preds, agents, gt) if preds is not None and agents is not None else []
    )
    return ViewData(
        ego=ego,
        agents=agents,
        keypoints=kps,
        predictions=preds,
        reference=reference,
        reference_source="ground_truth" if gt is not None else "tracks",
        metrics=metrics,
        source_path=str(path),
    )
