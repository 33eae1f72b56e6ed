"""Scene tensors: agent histories or dataset arrays -> padded, ego-centric tensors.

Shape legend: B scenes, N agents, T history steps (the last is the current
step), F future steps, K = 9 keypoints.

Frames. ``map`` is the world frame of the data. The *scene* frame is
``map`` translated to ``origin_xy`` and rotated by ``-yaw_ref``
(``xy_scene = R(-yaw_ref) (xy_map - origin_xy)``). With an ego pose the
origin is the ego at the current step and the scene x axis is the ego's
heading (the ego at the origin facing +x). Without an ego (ApolloScape,
ETH/UCY) the documented scene reference is the centroid of the agents
present at the current step, with the map's axes (``yaw_ref = 0``);
training adds a random rotation. The network itself is translation
invariant (it sees only displacements and relative positions), so the
choice of origin changes nothing but rounding.

Keypoints enter the network relative to their agent: x, y in the agent's
heading frame at that step, z as height above the agent's lowest valid
point, plus the confidence (0 = absent or masked).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import numpy.typing as npt
import torch

from silm import SILMError
from silm.config import SILMConfig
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


@dataclass(frozen=True, eq=False)
class SceneBatch:
    """Padded batch of scenes (torch); ``agent_mask`` marks real agents."""

    agent_class: torch.Tensor  # [B, N] long
    xy: torch.Tensor  # [B, N, T, 2]
    vel: torch.Tensor  # [B, N, T, 2]
    yaw: torch.Tensor  # [B, N, T]
    valid: torch.Tensor  # [B, N, T] bool
    kp_xyz: torch.Tensor  # [B, N, T, K, 3]
    kp_conf: torch.Tensor  # [B, N, T, K]
    fut_xy: torch.Tensor  # [B, N, F, 2]
    fut_valid: torch.Tensor  # [B, N, F] bool
    scored: torch.Tensor  # [B, N] bool
    agent_mask: torch.Tensor  # [B, N] bool

    def replace(self, **changes: torch.Tensor) -> SceneBatch:
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data.update(changes)
        return SceneBatch(**data)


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


def collate(scenes: Sequence[SceneArrays], future_steps: int | None = None) -> SceneBatch:
    """Pad scenes to the largest agent count and stack them into a batch."""
    if not scenes:
        raise SILMError("cannot collate an empty list of scenes")
    b = len(scenes)
    n = max(1, max(s.num_agents for s in scenes))
    t, k = scenes[0].xy.shape[1], scenes[0].kp_conf.shape[2]
    f = scenes[0].fut_xy.shape[1] if future_steps is None else future_steps
    if any(s.fut_xy.shape[1] not in (0, f) for s in scenes):
        raise SILMError("scenes of one batch must share the number of future steps")

    def pad(name: str, tail: tuple[int, ...], dtype: type) -> torch.Tensor:
        out: np.ndarray = np.zeros((b, n, *tail), dtype=dtype)
        for i, s in enumerate(scenes):
            arr = getattr(s, name)
            out[i, : arr.shape[0], ...] = arr
        return torch.from_numpy(out)

    has_future = all(s.fut_xy.shape[1] == f for s in scenes) and f > 0
    mask = np.zeros((b, n), dtype=bool)
    for i, s in enumerate(scenes):
        mask[i, : s.num_agents] = True
    return SceneBatch(
        agent_class=pad("agent_class", (), np.int64),
        xy=pad("xy", (t, 2), np.float32),
        vel=pad("vel", (t, 2), np.float32),
        yaw=pad("yaw", (t,), np.float32),
        valid=pad("valid", (t,), np.bool_),
        kp_xyz=pad("kp_xyz", (t, k, 3), np.float32),
        kp_conf=pad("kp_conf", (t, k), np.float32),
        fut_xy=pad("fut_xy", (f, 2), np.float32) if has_future else torch.zeros(b, n, f, 2),
        fut_valid=pad("fut_valid", (f,), np.bool_)
        if has_future
        else torch.zeros(b, n, f, dtype=torch.bool),
        scored=pad("scored", (), np.bool_),
        agent_mask=torch.from_numpy(mask),
    )


def rotate_batch(batch: SceneBatch, angle_rad: torch.Tensor) -> SceneBatch:
    """Rotate every scene b by ``angle_rad[b]`` about the scene origin (augmentation)."""
    c, s = torch.cos(angle_rad), torch.sin(angle_rad)
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)  # [B, 2, 2]

    def turn(x: torch.Tensor) -> torch.Tensor:  # [B, ..., 2] -> rotated
        shape = x.shape
        flat = x.reshape(shape[0], -1, 2)  # [B, P, 2]
        return (flat @ rot.transpose(1, 2)).reshape(shape)

    kp = torch.cat([turn(batch.kp_xyz[..., :2].contiguous()), batch.kp_xyz[..., 2:]], dim=-1)
    yaw = batch.yaw + angle_rad.view(-1, 1, 1) * batch.valid
    return batch.replace(
        xy=turn(batch.xy), vel=turn(batch.vel), yaw=yaw, kp_xyz=kp, fut_xy=turn(batch.fut_xy)
    )


def reference_yaw(batch: SceneBatch) -> torch.Tensor:
    """[B, N] each agent's heading at its last valid step (0 for an agent with none)."""
    t = batch.valid.shape[-1]
    steps = torch.arange(1, t + 1, device=batch.valid.device)
    last = (batch.valid * steps).argmax(dim=-1, keepdim=True)  # [B, N, 1]
    return batch.yaw.gather(-1, last).squeeze(-1) * batch.valid.any(dim=-1)


def to_frame(
    x: torch.Tensor, y: torch.Tensor, c: torch.Tensor, s: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Components (x, y) rotated by -yaw, with c, s = cos, sin(yaw): scene -> that frame."""
    return c * x + s * y, c * y - s * x


def node_features(
    batch: SceneBatch, cfg: SILMConfig, ref_yaw: torch.Tensor | None = None
) -> torch.Tensor:
    """[B, N, T, 7] eq. 3 node features {dx, dy, vx, vy, cos yaw, sin yaw} + has-previous flag.

    Displacements and speeds are clipped to ``max_speed_mps`` and scaled;
    every feature is zero at masked steps. With ``ref_yaw`` [B, N] the
    vectors and the heading are expressed in each agent's reference frame.
    """
    valid = batch.valid
    has_prev = torch.zeros_like(valid)
    has_prev[..., 1:] = valid[..., 1:] & valid[..., :-1]
    disp = torch.zeros_like(batch.xy)
    disp[..., 1:, :] = batch.xy[..., 1:, :] - batch.xy[..., :-1, :]  # [B, N, T, 2]
    disp = disp * has_prev[..., None]
    disp = _clip_norm(disp, cfg.max_speed_mps * cfg.dt_s) / cfg.pos_scale_m
    vel = _clip_norm(batch.vel, cfg.max_speed_mps) / cfg.vel_scale_mps
    yaw = batch.yaw
    if ref_yaw is not None:
        c, s = torch.cos(ref_yaw)[..., None], torch.sin(ref_yaw)[..., None]  # [B, N, 1]
        disp = torch.stack(to_frame(disp[..., 0], disp[..., 1], c, s), dim=-1)
        vel = torch.stack(to_frame(vel[..., 0], vel[..., 1], c, s), dim=-1)
        yaw = yaw - ref_yaw[..., None]
    feats = torch.cat(
        [
            disp,
            vel,
            torch.cos(yaw)[..., None],
            torch.sin(yaw)[..., None],
            has_prev[..., None].float(),
        ],
        dim=-1,
    )
    return feats * valid[..., None]


def keypoint_features(batch: SceneBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """([B, N, T, K, 4] agent-relative keypoints (x, y, z, conf), [B, N, T, K] point mask)."""
    return agent_keypoints(batch.xy, batch.yaw, batch.valid, batch.kp_xyz, batch.kp_conf)


def agent_keypoints(
    xy: torch.Tensor,
    yaw: torch.Tensor,
    valid: torch.Tensor,
    kp_xyz: torch.Tensor,
    kp_conf: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`keypoint_features` of any leading shape (...) and frame: the keypoints
    relative to the agent, in its heading frame, and their mask.

    Args: ``xy`` [..., 2], ``yaw`` [...], ``valid`` [...], ``kp_xyz`` [..., K, 3] and
    ``kp_conf`` [..., K], all in one frame (the scene's, or ``map`` in float64).
    Returns ([..., K, 4] (x, y, z, conf), [..., K] point mask).
    """
    kp_mask = (kp_conf > 0) & valid[..., None]
    rel = kp_xyz[..., :2] - xy[..., None, :]  # [..., K, 2] frame axes
    c, s = torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]
    x_a = c * rel[..., 0] + s * rel[..., 1]  # frame -> agent heading frame
    y_a = -s * rel[..., 0] + c * rel[..., 1]
    z = kp_xyz[..., 2]
    big = torch.finfo(z.dtype).max
    z_min = torch.where(kp_mask, z, torch.full_like(z, big)).amin(dim=-1, keepdim=True)
    z_rel = torch.where(kp_mask, z - z_min, torch.zeros_like(z))
    feats = torch.stack(
        [x_a.clamp(-10, 10), y_a.clamp(-10, 10), z_rel.clamp(0, 5), kp_conf], dim=-1
    )
    return feats * kp_mask[..., None], kp_mask


def _clip_norm(v: torch.Tensor, max_norm: float) -> torch.Tensor:
    norm = v.norm(dim=-1, keepdim=True)
    return v * torch.clamp(max_norm / (norm + 1e-9), max=1.0)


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
