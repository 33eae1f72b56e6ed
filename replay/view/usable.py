"""Whether a decoded log holds agents ``replay view`` can show, and if not, why.

A log is worth viewing when it has tracked agents (``/silm/tracks``) or
predictions (``/silm/predictions``), which ``replay run`` writes; ego poses
and ground truth alone are not a review of anything. The reason names what is
missing: no ``/silm/`` channels at all (a raw log: run ``replay run`` or
``view --predict``), or ``/silm/`` channels that are empty, hold messages
that do not decode, or hold messages without a single agent.
"""

from __future__ import annotations

from pathlib import Path

from replay.sources import open_log
from replay.view.data import ViewData
from replay.view.reader import PREDICTIONS_TYPE, TRACKS_TYPE


def has_agents(data: ViewData) -> bool:
    """Whether ``data`` holds at least one tracked agent or one prediction."""
    return bool(
        (data.agents is not None and len(data.agents.t_ns))
        or (data.predictions is not None and len(data.predictions.t_ns))
    )


def no_agents_reason(path: Path, data: ViewData) -> str | None:
    """Why ``data`` (decoded from ``path``) has no agent to show; None when it has one.

    Raises:
        ReplayError: ``path`` cannot be opened again (to count its channels' messages).
    """
    if has_agents(data):
        return None
    source = open_log(path)
    try:
        silm = [c for c in source.channels() if c.topic.startswith("/silm/")]
        damage = "; ".join(w.removeprefix(f"{path}: ") for w in source.warnings)
    finally:
        source.close()
    if damage:  # a damaged file (truncated: no summary, counts from what was read)
        return (
            f"{damage}; no tracked agent or prediction could be read before the damage "
            f"({len(silm)} /silm/ channels)"
        )
    if not silm:
        return (
            "no /silm/ channels (tracks, predictions): not a log that `replay run` "
            f"wrote; run `replay run {path}` first, or view it with --predict"
        )
    agent_chs = [c for c in silm if c.msgtype in (TRACKS_TYPE, PREDICTIONS_TYPE)]
    counts = ", ".join(f"{c.topic} {max(c.message_count, 0)}" for c in agent_chs) or "none"
    if not agent_chs:
        return (
            "its /silm/ channels hold no tracks or predictions (no channel of type "
            f"{TRACKS_TYPE} or {PREDICTIONS_TYPE})"
        )
    if all(c.message_count == 0 for c in agent_chs):
        return (
            f"its /silm/ tracks and predictions channels are empty (messages: {counts}); "
            "the run that wrote it tracked nothing: its summary says why"
        )
    decoded = len(data.agents.frame_t_ns) if data.agents is not None else 0
    tracks = next((c for c in agent_chs if c.msgtype == TRACKS_TYPE), None)
    if decoded > 0:
        return (
            f"its /silm/ tracks and predictions hold no agent (messages: {counts}; "
            f"{decoded} tracks messages decoded, all empty): no track was confirmed"
        )
    if tracks is not None and tracks.message_count != 0:
        return (
            f"no message of {tracks.topic} could be decoded (messages: {counts}): "
            "written with other message definitions, or damaged"
        )
    return (
        f"its /silm/ predictions hold no agent, or do not decode (messages: {counts}), "
        "and there are no tracks"
    )
