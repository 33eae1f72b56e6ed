"""Reading the start of a log to choose its world frame and see where its detections are.

``replay run`` calls :func:`probe_frames` before it streams (to fix the world
frame the tracker works in) and ``replay info`` calls it to report the frames
and any placement problem before a run. It reads every static TF message, the
first dynamic TF messages, the first odometry message and the first
detection messages; nothing is kept but the :class:`FrameProbe`.
"""

from __future__ import annotations

import contextlib
from itertools import islice
from typing import Any

from replay.decode.frame_probe import FrameProbe, choose_world, probe
from replay.decode.objects import stamp_ns
from replay.decode.placement import EGO_FRAME, tf_ego_frame
from replay.decode.roles import TF_TYPE, Roles
from replay.decode.tf import TfTree
from replay.decode.typestore import DecodeError, MessageDecoder
from replay.sources.base import LogSource

PROBE_TF_MESSAGES = 400  # dynamic TF messages read (a few seconds of a busy /tf)
PROBE_DETECTION_MESSAGES = 20  # detection messages whose frame ids are looked at


def _decoded(
    source: LogSource, decoder: MessageDecoder, topics: set[str], limit: int | None
) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    if not topics:
        return out
    for raw in islice(source.raw_messages(topics=topics), limit):
        try:
            out.append((raw.channel.topic, decoder.decode(raw)))
        except _BAD_MESSAGE:
            continue  # counted by the run itself
    return out


_BAD_MESSAGE = (DecodeError, ValueError, TypeError, AttributeError, KeyError, IndexError)
"""What a damaged message (or one of a damaged definition) raises when read."""


def _add(tree: TfTree, msg: Any, static: bool = False) -> None:
    """Add a TF message to the probe's tree; a damaged one (a stamp with ``nanosec >= 1e9``,
    a definition without ``frame_id``) is left out here and counted by the run."""
    with contextlib.suppress(*_BAD_MESSAGE):
        tree.add(msg, static=static)


def static_tree(source: LogSource, roles: Roles, decoder: MessageDecoder) -> TfTree:
    """A tree holding every static transform of the log."""
    tree = TfTree()
    for _, msg in _decoded(source, decoder, {c.topic for c in roles.tf_static}, None):
        _add(tree, msg, static=True)
    return tree


def probe_frames(source: LogSource, roles: Roles, decoder: MessageDecoder) -> FrameProbe:
    """How a run would place this log's frames (see the module doc)."""
    tree = static_tree(source, roles, decoder)
    for _, msg in _decoded(source, decoder, {c.topic for c in roles.tf}, PROBE_TF_MESSAGES):
        _add(tree, msg)
    ego_from_tf = roles.ego is not None and roles.ego.msgtype == TF_TYPE
    ego_frame, odo_frame = EGO_FRAME, None
    if ego_from_tf:  # a stack may name its ego otherwise than base_link
        ego_frame = tf_ego_frame(tree)
    if roles.ego is not None and not ego_from_tf:
        first = _decoded(source, decoder, {roles.ego.topic}, 1)
        if first:
            odo = first[0][1]
            with contextlib.suppress(*_BAD_MESSAGE):
                odo_frame = str(odo.header.frame_id).lstrip("/") or "map"
                ego_frame = str(getattr(odo, "child_frame_id", "") or EGO_FRAME).lstrip("/")
    world, note = choose_world(tree, ego_frame, ego_from_tf, odo_frame)
    counts: dict[str, int] = {}
    stamps: dict[str, int] = {}
    if roles.detections is not None:
        for _, msg in _decoded(source, decoder, {roles.detections.topic}, PROBE_DETECTION_MESSAGES):
            try:
                n = len(getattr(msg, "objects", None) or getattr(msg, "detections", None) or ())
                frame = str(msg.header.frame_id).lstrip("/")
                t_ns = stamp_ns(msg.header.stamp)
            except _BAD_MESSAGE:
                continue  # counted by the run
            counts[frame] = counts.get(frame, 0) + n
            stamps.setdefault(frame, t_ns)
    return probe(tree, world, ego_frame, ego_from_tf, counts, stamps, note)
