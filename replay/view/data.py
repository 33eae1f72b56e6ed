"""Column-oriented values that ``replay view`` logs to Rerun.

Everything here is in ``map`` (m, rad) and stamped with integer nanoseconds
(``t_ns``, the MCAP ``log_time`` of the message the row came from). Rows are
flat arrays, one row per (message, agent), so the Rerun sink can send whole
columns per entity instead of logging message by message.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from tracking.types import AgentClass

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

CLASS_KEYS: dict[int, str] = {
    -1: "all",
    int(AgentClass.UNKNOWN): "unknown",
    int(AgentClass.VEHICLE): "vehicle",
    int(AgentClass.PEDESTRIAN): "pedestrian",
    int(AgentClass.CYCLIST): "cyclist",
}
"""Metric series keys: ``-1`` is every class together (``agent_class == 255`` on the wire)."""


@dataclass(frozen=True, slots=True)
class EgoSeries:
    """Ego poses (``base_link`` in ``map``).

    Attributes:
        t_ns: [N] stamps.
        xyz_m: [N, 3] positions.
        yaw_rad: [N] headings.
    """

    t_ns: IntArray
    xyz_m: FloatArray
    yaw_rad: FloatArray


@dataclass(frozen=True, slots=True)
class AgentRows:
    """Tracked agents, one row per (tracks message, agent).

    Attributes:
        t_ns: [R] stamps.
        track_id: [R] track ids.
        agent_class: [R] :class:`AgentClass` values.
        xyz_m: [R, 3] box centres.
        yaw_rad: [R] headings.
        size_m: [R, 3] length, width, height.
        frame_t_ns: [F] stamps of every tracks message (also those with no agent).
    """

    t_ns: IntArray
    track_id: IntArray
    agent_class: IntArray
    xyz_m: FloatArray
    yaw_rad: FloatArray
    size_m: FloatArray
    frame_t_ns: IntArray


@dataclass(frozen=True, slots=True)
class KeypointRows:
    """Keypoints of agents, one row per (keypoints message, agent), moved into ``map``.

    Attributes:
        t_ns: [R] stamps.
        track_id: [R] the track the keypoints belong to (nearest box), -1 if none.
        agent_class: [R] class of the owning agent (picks the skeleton).
        xyz_m: [R, 9, 3] points.
        confidence: [R, 9] in [0, 1]; 0 marks a point that was not seen.
    """

    t_ns: IntArray
    track_id: IntArray
    agent_class: IntArray
    xyz_m: FloatArray
    confidence: FloatArray


@dataclass(frozen=True, slots=True)
class PredictionRows:
    """Predicted futures, one row per (predictions message, agent).

    Attributes:
        t_ns: [P] stamps.
        track_id: [P] track ids.
        agent_class: [P] classes.
        paths_xyz_m: P arrays of [M, F + 1, 3]: M modes, point 0 the agent at the
            prediction time, then F future steps ``dt_s`` apart.
        confidence: P arrays of [M] mode confidences.
        dt_s: [P] time between two future steps.
        stamp_ns: [P] header stamps (the prediction times); empty = same as ``t_ns``.
    """

    t_ns: IntArray
    track_id: IntArray
    agent_class: IntArray
    paths_xyz_m: list[FloatArray]
    confidence: list[FloatArray]
    dt_s: FloatArray
    stamp_ns: IntArray = field(default_factory=lambda: empty_int())


@dataclass(frozen=True, slots=True)
class MetricSeries:
    """Per-message prediction metrics.

    Attributes:
        t_ns: [S] stamps of the metrics messages.
        per_class: class key (see :data:`CLASS_KEYS`) → name → [S] values
            (``min_ade_m``, ``min_fde_m``, ``miss_rate``, ``scored``); NaN where a
            message had no entry for that class or nothing was scored.
        agent_t_ns: [A] stamps of per-agent rows.
        agent_track_id: [A] track ids.
        agent_min_ade_m: [A], agent_min_fde_m: [A], agent_miss: [A] the agent's own errors.
        agent_stamp_ns: [A] header stamps (prediction times); empty = same as ``agent_t_ns``.
    """

    t_ns: IntArray
    per_class: dict[str, dict[str, FloatArray]]
    agent_t_ns: IntArray
    agent_track_id: IntArray
    agent_min_ade_m: FloatArray
    agent_min_fde_m: FloatArray
    agent_miss: BoolArray
    agent_stamp_ns: IntArray = field(default_factory=lambda: empty_int())


@dataclass(frozen=True, slots=True)
class ViewData:
    """Everything ``replay view`` shows, decoded from one augmented log.

    ``reference`` holds, for each prediction row, the [F + 1, 3] future it is
    scored against (NaN where unknown); ``reference_source`` says whether that
    is ``"ground_truth"`` or ``"tracks"`` (the tracks' own later positions).
    ``decode_failures`` counts, per role, the messages that did not decode (left
    out), and ``warnings`` says so in words.
    """

    ego: EgoSeries | None
    agents: AgentRows | None
    keypoints: KeypointRows | None
    predictions: PredictionRows | None
    reference: list[FloatArray] = field(default_factory=list)
    reference_source: str = "tracks"
    metrics: MetricSeries | None = None
    source_path: str = ""
    decode_failures: dict[str, int] = field(default_factory=dict)  # role -> messages left out
    warnings: list[str] = field(default_factory=list)


def empty_int() -> IntArray:
    """A [0] int64 array."""
    return np.zeros(0, dtype=np.int64)
