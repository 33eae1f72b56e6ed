"""Log a :class:`~replay.view.data.ViewData` to Rerun, column by column.

Entity-path convention (all positions in ``map``, metres; one timeline,
``message_log_time``, the MCAP log time of each message — Rerun reserves
``log_time`` for its own wall clock):

==========================================  =============================================
``world/ego/box``                           ego box (Boxes3D) at each odometry stamp
``world/ego/path``                          ego path so far (LineStrips3D, one strip)
``world/agents/<track_id>/box``             tracked box, class colour, label ``<class> <id>``
``world/agents/<track_id>/trail``           the agent's last ``trail_s`` seconds (LineStrips3D)
``world/agents/<track_id>/keypoints``       its 9 keypoints (Points3D; alpha = confidence)
``world/agents/<track_id>/skeleton``        skeleton lines between keypoints (LineStrips3D)
``world/agents/<track_id>/predictions``     K predicted futures (LineStrips3D; alpha and
                                            width follow the mode's confidence)
``world/agents/<track_id>/reference``       the future the prediction is scored against
``world/keypoints/unmatched``               keypoints not near any tracked box
``metrics/<metric>/<class>``                Scalars: ``metric`` in ``min_ade_m``,
                                            ``min_fde_m``, ``miss_rate``, ``scored``;
                                            ``class`` in ``all``, ``vehicle``,
                                            ``pedestrian``, ``cyclist``, ``unknown``
``metrics/agents/<track_id>/<metric>``      the agent's own ``min_ade_m``, ``min_fde_m``,
                                            ``miss`` (0/1) at each prediction time
==========================================  =============================================

When an agent leaves (no row at the next message of its kind), an empty row
is sent for that entity so the viewer stops drawing it.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import rerun as rr
from rerun.components import LineStrip3DBatch

from replay.view.data import (
    AgentRows,
    EgoSeries,
    FloatArray,
    IntArray,
    KeypointRows,
    MetricSeries,
    PredictionRows,
    ViewData,
)
from tracking.keypoints import SKELETONS
from tracking.types import AgentClass

TIMELINE = "message_log_time"
"""The one timeline every row is logged on."""

CLASS_COLOURS: dict[int, tuple[int, int, int]] = {
    int(AgentClass.UNKNOWN): (160, 160, 160),
    int(AgentClass.VEHICLE): (60, 130, 240),
    int(AgentClass.PEDESTRIAN): (240, 110, 40),
    int(AgentClass.CYCLIST): (60, 200, 90),
}
CLASS_NAMES: dict[int, str] = {int(c): c.name.lower() for c in AgentClass}
EGO_COLOUR = (240, 220, 40)
REFERENCE_COLOUR = (255, 255, 255)
METRICS = ("min_ade_m", "min_fde_m", "miss_rate", "scored")
AGENT_METRICS = ("min_ade_m", "min_fde_m", "miss")


@dataclass(frozen=True, slots=True)
class ViewConfig:
    """How ``replay view`` draws a log.

    Attributes:
        trail_s: Length of each agent's history trail (s).
        application_id: Rerun application id of the recording.
        ego_size_m: Ego box length, width, height (m).
        send_timeout_s: Longest wait for a viewer to take the data (spawn/connect).
    """

    trail_s: float = 2.0
    application_id: str = "silm_replay"
    ego_size_m: tuple[float, float, float] = (4.6, 1.9, 1.6)
    send_timeout_s: float = 30.0


@dataclass(frozen=True, slots=True)
class ViewStats:
    """What was logged: entity count and rows sent (over all entities)."""

    entities: int
    rows: int


def _timeline(t_ns: IntArray) -> rr.TimeColumn:
    stamps = np.asarray(t_ns, dtype=np.int64).astype("datetime64[ns]")
    return rr.TimeColumn(TIMELINE, timestamp=stamps)


def _strips(points_m: FloatArray, lengths: IntArray) -> pa.Array:
    """A LineStrip3D arrow array from [N, 3] points cut into strips of ``lengths``."""
    typ = LineStrip3DBatch._ARROW_DATATYPE
    flat = pa.array(np.ascontiguousarray(points_m, dtype=np.float32).reshape(-1), type=pa.float32())
    pts = pa.FixedSizeListArray.from_arrays(flat, type=typ.value_type)
    offsets = np.zeros(len(lengths) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return pa.ListArray.from_arrays(pa.array(offsets), pts, type=typ)


_COLOUR_LUT = np.array([CLASS_COLOURS[c] for c in range(len(CLASS_COLOURS))], dtype=np.uint8)


def _colours(classes: IntArray, alpha: FloatArray | None = None) -> np.ndarray:
    """[N, 4] RGBA: the class colour, alpha from ``alpha`` in [0, 1] (opaque without)."""
    cls = np.asarray(classes, dtype=np.int64)
    rgb = _COLOUR_LUT[np.where((cls >= 0) & (cls < len(_COLOUR_LUT)), cls, 0)]
    a = (
        np.full(len(classes), 255, dtype=np.uint8)
        if alpha is None
        else (np.clip(alpha, 0.0, 1.0) * 255).astype(np.uint8)
    )
    return np.column_stack([rgb.reshape(-1, 3), a]).astype(np.uint8)


def _yaw_quat(yaw_rad: FloatArray) -> FloatArray:
    """[n, 4] quaternions of the headings; a NaN heading (no rotation in the log) is drawn
    unrotated."""
    half = 0.5 * np.nan_to_num(np.asarray(yaw_rad, dtype=np.float64), nan=0.0)
    z = np.zeros_like(half)
    return np.column_stack([z, z, np.sin(half), np.cos(half)])  # x, y, z, w


def _groups(ids: IntArray, t_ns: IntArray) -> Iterator[tuple[int, np.ndarray]]:
    """(id, row indices sorted by time) for every id."""
    order = np.lexsort((t_ns, ids))
    sorted_ids = ids[order]
    cuts = np.flatnonzero(np.diff(sorted_ids)) + 1
    for chunk in np.split(order, cuts):
        if len(chunk):
            yield int(ids[chunk[0]]), chunk


def _clear_times(t_ns: IntArray, frames_ns: IntArray) -> IntArray:
    """Frames right after a row of ``t_ns`` that have no row themselves (the entity left)."""
    if len(frames_ns) == 0 or len(t_ns) == 0:
        return np.zeros(0, dtype=np.int64)
    nxt = np.searchsorted(frames_ns, t_ns, side="right")
    nxt = nxt[nxt < len(frames_ns)]
    cand = np.unique(frames_ns[nxt])
    return cand[~np.isin(cand, t_ns)]


class _Sender:
    """Sends per-entity columns, appending empty rows where the entity left."""

    def __init__(self, rec: rr.RecordingStream) -> None:
        self.rec = rec
        self.entities: set[str] = set()
        self.rows = 0

    def send(self, path: str, t_ns: IntArray, cols: rr.ComponentColumnList) -> None:
        self.rec.send_columns(path, indexes=[_timeline(t_ns)], columns=cols)
        self.entities.add(path)
        self.rows += len(t_ns)

    def clear(self, path: str, t_ns: IntArray) -> None:
        for t in t_ns:
            self.rec.set_time(TIMELINE, timestamp=np.datetime64(int(t), "ns"))
            self.rec.log(path, rr.Clear(recursive=False))
            self.rows += 1


def _log_ego(s: _Sender, ego: EgoSeries, cfg: ViewConfig) -> None:
    n = len(ego.t_ns)
    if n == 0:
        return
    half = np.tile(np.array(cfg.ego_size_m) / 2, (n, 1))
    s.send(
        "world/ego/box",
        ego.t_ns,
        rr.Boxes3D.columns(
            centers=ego.xyz_m,
            half_sizes=half,
            quaternions=_yaw_quat(ego.yaw_rad),
            colors=np.tile(np.array([*EGO_COLOUR, 255], np.uint8), (n, 1)),
            labels=["ego"] * n,
        ),
    )
    # path so far: strip i holds points 0..i (decimated to at most 2000 rows of 1000 points)
    step = max(1, n // 2000)
    rows = np.arange(step - 1, n, step)
    lengths = np.array([min(r + 1, 1000) for r in rows], dtype=np.int64)
    points = np.concatenate(
        [ego.xyz_m[r + 1 - ln : r + 1] for r, ln in zip(rows, lengths, strict=True)]
    )
    s.send(
        "world/ego/path",
        ego.t_ns[rows],
        rr.LineStrips3D.columns(
            strips=_strips(points, lengths),
            colors=np.tile(np.array([*EGO_COLOUR, 160], np.uint8), (len(rows), 1)),
        ),
    )


def _log_agents(s: _Sender, agents: AgentRows, cfg: ViewConfig) -> None:
    trail_ns = int(cfg.trail_s * 1e9)
    for tid, idx in _groups(agents.track_id, agents.t_ns):
        t = agents.t_ns[idx]
        cls = agents.agent_class[idx]
        base = f"world/agents/{tid}"
        labels = [f"{CLASS_NAMES.get(int(c), 'unknown')} {tid}" for c in cls]
        s.send(
            f"{base}/box",
            t,
            rr.Boxes3D.columns(
                centers=agents.xyz_m[idx],
                half_sizes=agents.size_m[idx] / 2,
                quaternions=_yaw_quat(agents.yaw_rad[idx]),
                colors=_colours(cls),
                labels=labels,
            ),
        )
        start = np.searchsorted(t, t - trail_ns, side="left")
        lengths = np.arange(len(t)) + 1 - start
        xyz = agents.xyz_m[idx]
        points = np.concatenate([xyz[a : b + 1] for b, a in enumerate(start)])
        s.send(
            f"{base}/trail",
            t,
            rr.LineStrips3D.columns(
                strips=_strips(points, lengths), colors=_colours(cls, np.full(len(t), 0.6))
            ),
        )
        gone = _clear_times(t, agents.frame_t_ns)
        if len(gone):
            s.clear(f"{base}/box", gone)
            s.clear(f"{base}/trail", gone)


def _skeleton(code: int) -> npt.NDArray[np.int64]:
    """[E, 2] keypoint pairs of a class's skeleton (a class code no class has: none; the
    log is damaged or newer, its keypoints are still drawn)."""
    known = {int(c): c for c in AgentClass}
    edges = SKELETONS.get(known[code], ()) if code in known else ()
    return np.array(edges, dtype=np.int64).reshape(-1, 2)


def _skeleton_segments(xyz_m: FloatArray, classes: IntArray) -> tuple[FloatArray, IntArray]:
    """Skeleton line segments of [R, 9, 3] keypoints: [2 * S, 3] end points, edges per row [R]."""
    edges = {int(c): _skeleton(int(c)) for c in np.unique(classes)}
    per_row = np.array([len(edges[int(c)]) for c in classes], dtype=np.int64)
    if len(edges) == 1:  # one class: a single gather, [R, E, 2, 3]
        e = next(iter(edges.values()))
        return xyz_m[:, e].reshape(-1, 3), per_row
    pts = [xyz_m[r][edges[int(c)]].reshape(-1, 3) for r, c in enumerate(classes)]
    return (np.concatenate(pts) if pts else np.zeros((0, 3))), per_row


def _log_keypoints(s: _Sender, kp: KeypointRows, frames_ns: IntArray) -> None:
    for tid, idx in _groups(kp.track_id, kp.t_ns):
        t = kp.t_ns[idx]
        base = f"world/agents/{tid}" if tid >= 0 else "world/keypoints/unmatched"
        if tid < 0:  # one row per message holding every unmatched agent
            t, inverse = np.unique(t, return_inverse=True)
            idx = idx[np.argsort(inverse, kind="stable")]
            counts = np.bincount(inverse, minlength=len(t)) * 9
        else:
            counts = np.full(len(t), 9)
        cls = np.repeat(kp.agent_class[idx], 9)
        s.send(
            f"{base}/keypoints",
            t,
            rr.Points3D.columns(
                positions=kp.xyz_m[idx].reshape(-1, 3),
                colors=_colours(cls, kp.confidence[idx].reshape(-1)),
                radii=np.full(len(cls), 0.08, np.float32),
            ).partition(counts),
        )
        pts, edges_per_row = _skeleton_segments(kp.xyz_m[idx], kp.agent_class[idx])
        row_cuts = np.concatenate([[0], np.cumsum(counts // 9)])
        seg_counts = [int(edges_per_row[a:b].sum()) for a, b in itertools.pairwise(row_cuts)]
        colours = _colours(np.repeat(kp.agent_class[idx], edges_per_row))
        s.send(
            f"{base}/skeleton",
            t,
            rr.LineStrips3D.columns(
                strips=_strips(pts, np.full(len(pts) // 2, 2)), colors=colours
            ).partition(seg_counts),
        )
        gone = _clear_times(t, frames_ns)
        if len(gone):
            s.clear(f"{base}/keypoints", gone)
            s.clear(f"{base}/skeleton", gone)


def _log_predictions(s: _Sender, pred: PredictionRows, reference: list[FloatArray]) -> None:
    frames = np.unique(pred.t_ns)
    for tid, idx in _groups(pred.track_id, pred.t_ns):
        t = pred.t_ns[idx]
        base = f"world/agents/{tid}"
        modes = [pred.paths_xyz_m[i] for i in idx]  # each [M, F, 3]
        conf = [pred.confidence[i] for i in idx]
        n_modes = np.array([m.shape[0] for m in modes])
        lengths = np.concatenate([np.full(m.shape[0], m.shape[1]) for m in modes])
        points = np.concatenate([m.reshape(-1, 3) for m in modes])
        rel = np.concatenate([c / max(float(c.max()), 1e-6) if len(c) else c for c in conf])
        cls = np.repeat(pred.agent_class[idx], n_modes)
        s.send(
            f"{base}/predictions",
            t,
            rr.LineStrips3D.columns(
                strips=_strips(points, lengths),
                colors=_colours(cls, 0.25 + 0.75 * rel),
                radii=(0.03 + 0.07 * rel).astype(np.float32),
                labels=[f"{c:.2f}" for c in np.concatenate(conf)],  # confidence, on hover
                show_labels=[False] * len(lengths),
            ).partition(n_modes),
        )
        if reference:
            refs = [reference[i] for i in idx]
            ok = np.array([bool(np.isfinite(r).all(axis=1).any()) for r in refs])
            if ok.any():
                pts = [r[np.isfinite(r).all(axis=1)] for r, k in zip(refs, ok, strict=True) if k]
                s.send(
                    f"{base}/reference",
                    t[ok],
                    rr.LineStrips3D.columns(
                        strips=_strips(np.concatenate(pts), np.array([len(p) for p in pts])),
                        colors=np.tile(np.array([*REFERENCE_COLOUR, 220], np.uint8), (len(pts), 1)),
                    ),
                )
                gone_ref = _clear_times(t[ok], frames)
                if len(gone_ref):
                    s.clear(f"{base}/reference", gone_ref)
        gone = _clear_times(t, frames)
        if len(gone):
            s.clear(f"{base}/predictions", gone)


def _log_metrics(s: _Sender, m: MetricSeries) -> None:
    for key, series in m.per_class.items():
        for name in METRICS:
            values = series.get(name)
            if values is None:
                continue
            ok = np.isfinite(values)
            if ok.any():
                s.send(f"metrics/{name}/{key}", m.t_ns[ok], rr.Scalars.columns(scalars=values[ok]))
    for tid, idx in _groups(m.agent_track_id, m.agent_t_ns):
        t = m.agent_t_ns[idx]
        for name, values in (
            ("min_ade_m", m.agent_min_ade_m),
            ("min_fde_m", m.agent_min_fde_m),
            ("miss", m.agent_miss.astype(np.float64)),
        ):
            s.send(f"metrics/agents/{tid}/{name}", t, rr.Scalars.columns(scalars=values[idx]))


def log_view(
    data: ViewData, rec: rr.RecordingStream, config: ViewConfig | None = None
) -> ViewStats:
    """Send everything in ``data`` to ``rec`` (a recording already given its sink).

    Args:
        data: Decoded augmented log.
        rec: Recording stream (saving, spawned or connected).
        config: Drawing options.

    Returns:
        Entities written and rows sent.
    """
    cfg = config or ViewConfig()
    s = _Sender(rec)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if data.ego is not None:
        _log_ego(s, data.ego, cfg)
    if data.agents is not None and len(data.agents.t_ns):
        _log_agents(s, data.agents, cfg)
    if data.keypoints is not None and len(data.keypoints.t_ns):
        _log_keypoints(s, data.keypoints, np.unique(data.keypoints.t_ns))
    if data.predictions is not None and len(data.predictions.t_ns):
        _log_predictions(s, data.predictions, data.reference)
    if data.metrics is not None:
        _log_metrics(s, data.metrics)
        for key in data.metrics.per_class:
            for name in METRICS:
                rec.log(f"metrics/{name}/{key}", rr.SeriesLines(names=[key]), static=True)
    return ViewStats(entities=len(s.entities), rows=s.rows)
