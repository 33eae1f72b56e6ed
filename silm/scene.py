"""Scenes as numpy arrays, torch-free: agent histories or columns -> the ego-centric scene
frame, and back.

Shape legend: N agents, T history steps (the last is the current step), F future steps,
K = 9 keypoints.

Frames. ``map`` is the world frame of the data. The *scene* frame is
``map`` translated to ``origin_xy`` and rotated by ``-yaw_ref``
(``xy_scene = R(-yaw_ref) (xy_map - origin_xy)``). With an ego pose the
origin is the ego at the current step and the scene x axis is the ego's
heading (the ego at the origin facing +x). Without an ego (ApolloScape,
ETH/UCY) the documented scene reference is the centroid of the agents
present at the current step, with the map's axes (``yaw_ref = 0``);
training adds a random rotation.

The torch side (padded batches, the network's features) is :mod:`silm.features`; what
needs no torch (the constant-velocity baseline of :mod:`silm.cv`, ``replay run --model
cv``) imports only this module.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from silm import SILMError
from tracking.keypoints import geometric_keypoints
from tracking.types import NUM_KEYPOINTS, AgentClass, AgentHistory, EgoPose

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
B8 = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class SceneArrays:
    """One scene in the scene frame (numpy); future fields are empty-valid when unknown."""

    track_ids: I64  # [N]
    agent_class: I64  # [N] AgentClass ints
    xy: F32  # [N, T, 2] scene frame (m)
    vel: F32  # [N, T, 2] scene frame (m/s)
    yaw: F32  # [N, T] scene frame (rad)
    valid: B8  # [N, T]
    kp_xyz: F32  # [N, T, K, 3] scene frame (m); z is absolute, see module doc
    kp_conf: F32  # [N, T, K] 0 where absent
    fut_xy: F32  # [N, F, 2] scene frame (m), zeros where unknown
    fut_valid: B8  # [N, F]
    scored: B8  # [N] agents scored by the protocol
    origin_xy: F32  # [2] map
    yaw_ref: float  # rad, scene x axis in map
    t_ns: int

    @property
    def num_agents(self) -> int:
        return int(self.track_ids.shape[0])


def rot2(yaw: float) -> F32:
    """[2, 2] rotation matrix by ``yaw`` (rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]], dtype=np.float32)


def map_to_scene_xy(xy_map: npt.ArrayLike, origin_xy: npt.ArrayLike, yaw_ref: float) -> F32:
    """Points [..., 2] map -> scene frame."""
    rel = np.asarray(xy_map, dtype=np.float64) - np.asarray(origin_xy, dtype=np.float64)
    return (rel @ rot2(yaw_ref).astype(np.float64)).astype(np.float32)  # R^T applied row-wise


def scene_to_map_xy(
    xy_scene: npt.ArrayLike, origin_xy: npt.ArrayLike, yaw_ref: float
) -> npt.NDArray[np.float64]:
    """Points [..., 2] scene -> map frame."""
    pts = np.asarray(xy_scene, dtype=np.float64)
    return pts @ rot2(yaw_ref).T.astype(np.float64) + np.asarray(origin_xy, dtype=np.float64)


def scene_reference(
    xy_now_map: npt.ArrayLike, valid_now: npt.ArrayLike, ego: EgoPose | None
) -> tuple[F32, float]:
    """(origin_xy in map, yaw_ref): the ego pose, else the centroid of present agents, yaw 0."""
    if ego is not None:
        return np.array([ego.x_m, ego.y_m], dtype=np.float32), float(ego.yaw_rad)
    xy = np.asarray(xy_now_map, dtype=np.float64).reshape(-1, 2)
    mask = np.asarray(valid_now, dtype=bool).reshape(-1)
    if not mask.any():
        return np.zeros(2, dtype=np.float32), 0.0
    return xy[mask].mean(axis=0).astype(np.float32), 0.0


def derived_keypoint_arrays(
    agent_class: npt.ArrayLike, xy: npt.ArrayLike, yaw: npt.ArrayLike, size_m: npt.ArrayLike
) -> F32:
    """[N, T, K, 3] geometric proxy keypoints from boxes (z: height above the ground)."""
    cls = np.asarray(agent_class, dtype=np.int64)
    xy_a, yaw_a = np.asarray(xy, dtype=np.float64), np.asarray(yaw, dtype=np.float64)
    size = np.asarray(size_m, dtype=np.float64)
    n, t = yaw_a.shape
    # body-frame templates [N, K, 3] (box centre at z = h / 2, ground at 0)
    body = (
        np.stack(
            [
                geometric_keypoints(
                    AgentClass(int(c)), 0.0, 0.0, float(sz[2]) / 2, 0.0, *map(float, sz)
                )
                for c, sz in zip(cls, size, strict=True)
            ]
        )
        if n
        else np.zeros((0, NUM_KEYPOINTS, 3))
    )
    c, s = np.cos(yaw_a)[..., None], np.sin(yaw_a)[..., None]  # [N, T, 1]
    bx, by = body[:, None, :, 0], body[:, None, :, 1]  # [N, 1, K]
    out = np.empty((n, t, NUM_KEYPOINTS, 3))
    out[..., 0] = xy_a[..., 0:1] + c * bx - s * by  # body -> scene
    out[..., 1] = xy_a[..., 1:2] + s * bx + c * by
    out[..., 2] = np.broadcast_to(body[:, None, :, 2], (n, t, NUM_KEYPOINTS))
    return out.astype(np.float32)


_STEP_COLUMNS = (
    ("xy_m", (2,)),
    ("vel_mps", (2,)),
    ("yaw_rad", ()),
    ("keypoints_xyz_m", (NUM_KEYPOINTS, 3)),
    ("keypoints_conf", (NUM_KEYPOINTS,)),
)
"""SceneColumns' float64 arrays [N, T, ...] besides ``valid``: name, shape after [N, T]."""


@dataclass(frozen=True, eq=False)
class SceneColumns:
    """The agents of one scene in ``map``, one row an agent, and the ego pose, if known."""

    track_ids: I64  # [N]
    agent_class: I64  # [N] AgentClass ints
    t_ns: int  # the current (last) step
    dt_s: float  # step (s)
    xy_m: F64  # [N, T, 2] map (m)
    vel_mps: F64  # [N, T, 2] map (m/s)
    yaw_rad: F64  # [N, T] map (rad)
    valid: B8  # [N, T]
    keypoints_xyz_m: F64  # [N, T, K, 3] map (m)
    keypoints_conf: F64  # [N, T, K] 0 where absent
    ego: EgoPose | None = None

    def __post_init__(self) -> None:
        # C-contiguous arrays of these dtypes, as np.stack gives them: the arithmetic is then
        # that of stacked histories, bit for bit (no copy where they are so already)
        def fix(name: str, dtype: type, shape: tuple[int, ...] | None) -> tuple[int, ...]:
            a: np.ndarray = np.ascontiguousarray(getattr(self, name), dtype=dtype)
            if shape is not None and a.shape != shape:
                raise SILMError(f"{name} must have shape {shape}, got {a.shape}")
            object.__setattr__(self, name, a)
            return a.shape

        shape = fix("valid", np.bool_, None)
        if len(shape) != 2:
            raise SILMError(f"valid must have shape [N, T], got {shape}")
        n, t = shape
        fix("track_ids", np.int64, (n,))
        fix("agent_class", np.int64, (n,))
        for name, tail in _STEP_COLUMNS:
            fix(name, np.float64, (n, t, *tail))

    @property
    def num_agents(self) -> int:
        return int(self.valid.shape[0])

    @property
    def steps(self) -> int:
        return int(self.valid.shape[1])

    @classmethod
    def of(cls, histories: Sequence[AgentHistory], ego: EgoPose | None = None) -> SceneColumns:
        """The histories stacked (one or more, of one length); the first one's stamp and step."""
        if not histories:
            raise SILMError("a scene needs at least one agent history")
        steps = histories[0].steps
        if any(h.steps != steps for h in histories):
            raise SILMError("all histories of a scene must have the same number of steps")
        return cls(
            track_ids=np.array([h.track_id for h in histories], dtype=np.int64),
            agent_class=np.array([int(h.agent_class) for h in histories], dtype=np.int64),
            t_ns=int(histories[0].t_ns),
            dt_s=float(histories[0].dt_s),
            xy_m=np.stack([h.xy_m for h in histories]),
            vel_mps=np.stack([h.vel_mps for h in histories]),
            yaw_rad=np.stack([h.yaw_rad for h in histories]),
            valid=np.stack([h.valid for h in histories]),
            keypoints_xyz_m=np.stack([h.keypoints_xyz_m for h in histories]),
            keypoints_conf=np.stack([h.keypoints_conf for h in histories]),
            ego=ego,
        )


def scene_from_histories(
    histories: Sequence[AgentHistory], ego: EgoPose | None, *, t_ns: int | None = None
) -> SceneArrays:
    """Scene arrays from tracker histories in ``map`` (no future known)."""
    return scene_from_columns(SceneColumns.of(histories, ego), t_ns=t_ns)


def scene_from_columns(scene: SceneColumns, *, t_ns: int | None = None) -> SceneArrays:
    """Scene arrays from a scene's columns in ``map`` (no future known)."""
    if scene.num_agents == 0:
        raise SILMError("a scene needs at least one agent history")
    xy_map, valid = scene.xy_m, scene.valid  # [N, T, 2], [N, T]
    origin, yaw_ref = scene_reference(xy_map[:, -1], valid[:, -1], scene.ego)
    r = rot2(yaw_ref).astype(np.float64)
    vel = scene.vel_mps @ r  # map -> scene (rotation only)
    kp = scene.keypoints_xyz_m  # [N, T, K, 3] float64
    kp_xy = map_to_scene_xy(kp[..., :2], origin, yaw_ref)
    n = scene.num_agents
    f = 0
    return SceneArrays(
        track_ids=scene.track_ids.copy(),
        agent_class=scene.agent_class.copy(),
        xy=map_to_scene_xy(xy_map, origin, yaw_ref) * valid[..., None],
        vel=(vel * valid[..., None]).astype(np.float32),
        yaw=((scene.yaw_rad - yaw_ref) * valid).astype(np.float32),
        valid=valid,
        kp_xyz=np.concatenate([kp_xy, kp[..., 2:3].astype(np.float32)], axis=-1),
        kp_conf=(scene.keypoints_conf * valid[..., None]).astype(np.float32),
        fut_xy=np.zeros((n, f, 2), dtype=np.float32),
        fut_valid=np.zeros((n, f), dtype=bool),
        scored=np.ones(n, dtype=bool),
        origin_xy=origin,
        yaw_ref=yaw_ref,
        t_ns=int(scene.t_ns if t_ns is None else t_ns),
    )


def histories_from_scene(
    scene: SceneArrays, dt_s: float, size_m: npt.ArrayLike | None = None
) -> list[AgentHistory]:
    """The scene's agents as ``AgentHistory`` values in ``map`` (the tracker's form).

    With :func:`scene_from_histories` this closes the loop: dataset windows and
    tracker histories reach the network through the same feature path.
    """
    r = rot2(scene.yaw_ref).T.astype(np.float64)  # scene -> map rotation for row vectors
    xy = scene_to_map_xy(scene.xy, scene.origin_xy, scene.yaw_ref)
    kp_xy = scene_to_map_xy(scene.kp_xyz[..., :2], scene.origin_xy, scene.yaw_ref)
    sizes = (
        np.zeros((scene.num_agents, 3)) if size_m is None else np.asarray(size_m, dtype=np.float64)
    )
    out = []
    for i in range(scene.num_agents):
        v = scene.valid[i]
        out.append(
            AgentHistory(
                track_id=int(scene.track_ids[i]),
                agent_class=AgentClass(int(scene.agent_class[i])),
                t_ns=scene.t_ns,
                dt_s=dt_s,
                xy_m=xy[i] * v[:, None],
                vel_mps=(scene.vel[i].astype(np.float64) @ r) * v[:, None],
                yaw_rad=(scene.yaw[i] + scene.yaw_ref) * v,
                valid=v,
                keypoints_xyz_m=np.concatenate([kp_xy[i], scene.kp_xyz[i, ..., 2:3]], axis=-1),
                keypoints_conf=scene.kp_conf[i],
                size_m=sizes[i],
            )
        )
    return out


# ----------------------------------------------------------------------------- predictions
STEP_FIELDS = ("xy_m", "vel_mps", "yaw_rad", "valid", "keypoints_xyz_m", "keypoints_conf")
"""AgentHistory (and SceneColumns) fields with a leading step axis [T, ...] ([N, T, ...])."""


@dataclass(frozen=True)
class SceneInput:
    """Histories of the agents of one scene (in ``map``) and the ego pose, if known."""

    histories: Sequence[AgentHistory]
    ego: EgoPose | None = None


@dataclass(frozen=True, eq=False)
class ScenePrediction:
    """Joint prediction of a scene in ``map``; step f is at ``t_ns + (f + 1) * dt_s``."""

    track_ids: npt.NDArray[np.int64]  # [N]
    xy_map: npt.NDArray[np.float64]  # [N, M, F, 2] (m)
    probs: npt.NDArray[np.float64]  # [N, M], rows sum to 1
    dt_s: float
    t_ns: int
    extras: dict[str, Any] = field(default_factory=dict)


def align_history(h: AgentHistory, steps: int, dt_s: float) -> AgentHistory:
    """Cut or front-pad (as invalid steps) a history to ``steps``.

    Raises:
        SILMError: its step is not ``dt_s``.
    """
    if abs(h.dt_s - dt_s) > 1e-6:
        raise SILMError(f"track {h.track_id}: history dt {h.dt_s} s, predictor needs {dt_s} s")
    t = steps
    if h.steps == t:
        return h
    if h.steps > t:
        sl = slice(h.steps - t, None)
        arrays = {k: getattr(h, k)[sl] for k in STEP_FIELDS}
    else:
        pad = t - h.steps
        arrays = {
            k: np.concatenate(
                [np.zeros((pad, *getattr(h, k).shape[1:]), getattr(h, k).dtype), getattr(h, k)]
            )
            for k in STEP_FIELDS
        }
    return AgentHistory(
        track_id=h.track_id,
        agent_class=h.agent_class,
        t_ns=h.t_ns,
        dt_s=h.dt_s,
        size_m=h.size_m,
        keypoints_derived=h.keypoints_derived,
        **arrays,
    )


def align_columns(c: SceneColumns, steps: int, dt_s: float) -> SceneColumns:
    """:func:`align_history` on every agent of a scene's columns (the dt that of the scene)."""
    if c.num_agents and abs(c.dt_s - dt_s) > 1e-6:
        tid = int(c.track_ids[0])  # the first agent: the one a list of histories names
        raise SILMError(f"track {tid}: history dt {c.dt_s} s, predictor needs {dt_s} s")
    t, have = steps, c.steps
    if have == t:
        return c

    def fit(a: np.ndarray) -> np.ndarray:  # [N, have, ...] -> [N, T, ...]
        if have > t:
            return a[:, have - t :]  # made C-contiguous by SceneColumns
        pad = np.zeros((a.shape[0], t - have, *a.shape[2:]), a.dtype)  # invalid zeros
        return np.concatenate([pad, a], axis=1)

    fitted: dict[str, Any] = {k: fit(getattr(c, k)) for k in STEP_FIELDS}
    return replace(c, **fitted)


def aligned_columns(s: SceneInput | SceneColumns, steps: int, dt_s: float) -> SceneColumns | None:
    """A scene's columns aligned to ``steps``; None for a scene without agents."""
    if isinstance(s, SceneColumns):
        return align_columns(s, steps, dt_s) if s.num_agents else None
    if not s.histories:
        return None
    return SceneColumns.of([align_history(h, steps, dt_s) for h in s.histories], s.ego)


def scene_prediction(a: SceneArrays, loc: F64, probs: F64, dt_s: float) -> ScenePrediction:
    """The prediction of scene ``a`` in ``map`` from the offsets ``loc`` [N, M, F, 2] (scene
    frame, from each agent's current position) and mode weights ``probs`` [N, M]."""
    rel = loc + a.xy[:, None, None, -1, :]  # [N, M, F, 2] scene frame
    return ScenePrediction(
        track_ids=a.track_ids.copy(),
        xy_map=scene_to_map_xy(rel, a.origin_xy, a.yaw_ref),
        probs=probs / probs.sum(axis=-1, keepdims=True),
        dt_s=dt_s,
        t_ns=a.t_ns,
    )


def empty_prediction(
    s: SceneInput | SceneColumns, num_modes: int, future_steps: int, dt_s: float
) -> ScenePrediction:
    """The prediction of a scene without agents."""
    return ScenePrediction(
        np.zeros(0, np.int64),
        np.zeros((0, num_modes, future_steps, 2)),
        np.zeros((0, num_modes)),
        dt_s,
        s.ego.t_ns if s.ego is not None else 0,
    )
