"""Scenario-generator ground truth (``.npz``) -> 2 Hz Protocol-A-style windows.

The ``.npz`` holds, all in ``map``: ``t_ns [S]``, ``agent_id [A]``,
``agent_class [A]`` (AgentClass ints), ``xy_m [A, S, 2]``, ``yaw_rad [A, S]``,
``size_m [A, 3]``, ``keypoints_xyz_m [A, S, 9, 3]``, ``keypoints_conf [A, S, 9]``,
``valid [A, S]``, ``ego_xy_m [S, 2]``, ``ego_yaw_rad [S]``. Samples are
resampled to 2 Hz (the nearest sample within 10 ms of each 0.5 s tick).
Windows: 5 history + 6 future steps; scored = known class present in all 11,
context = present at the current step; the scene frame is the ego's. Each
file's first 75 % of ticks is ``train``, the rest ``val``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from silm import SILMError
from silm.features import SceneArrays, map_to_scene_xy

DT_S = 0.5
HISTORY, FUTURE = 5, 6
TRAIN_FRACTION = 0.75
KEYS = (
    "t_ns",
    "agent_id",
    "agent_class",
    "xy_m",
    "yaw_rad",
    "size_m",
    "keypoints_xyz_m",
    "keypoints_conf",
    "valid",
    "ego_xy_m",
    "ego_yaw_rad",
)


def read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path) as data:
            missing = [k for k in KEYS if k not in data]
            if missing:
                raise SILMError(f"{path}: missing arrays {missing}")
            return {k: np.asarray(data[k]) for k in KEYS}
    except (OSError, ValueError) as err:
        raise SILMError(f"could not read generator file {path}: {err}") from None


def resample_ticks(t_ns: np.ndarray, dt_s: float = DT_S, tol_ns: int = 10_000_000) -> np.ndarray:
    """Indices of the samples nearest to each dt tick from the first stamp (-1 where none)."""
    step = round(dt_s * 1e9)
    ticks = np.arange(int(t_ns[0]), int(t_ns[-1]) + 1, step)
    pos = np.clip(np.searchsorted(t_ns, ticks), 1, len(t_ns) - 1)
    near = np.where(np.abs(t_ns[pos - 1] - ticks) <= np.abs(t_ns[pos] - ticks), pos - 1, pos)
    return np.where(np.abs(t_ns[near] - ticks) <= tol_ns, near, -1)


def file_windows(
    d: dict[str, np.ndarray], tick_range: tuple[float, float] = (0.0, 1.0)
) -> list[SceneArrays]:
    idx = resample_ticks(d["t_ns"].astype(np.int64))
    out: list[SceneArrays] = []
    lo, hi = int(tick_range[0] * len(idx)), int(tick_range[1] * len(idx))
    for start in range(lo, hi - HISTORY - FUTURE + 1):
        win = idx[start : start + HISTORY + FUTURE]
        if (win < 0).any():
            continue
        scene = _window(d, win)
        if scene is not None:
            out.append(scene)
    return out


def _window(d: dict[str, np.ndarray], win: np.ndarray) -> SceneArrays | None:
    cur = win[HISTORY - 1]
    agents = np.flatnonzero(d["valid"][:, cur])
    if agents.size == 0:
        return None
    valid = d["valid"][agents][:, win].astype(bool)  # [N, 11]
    hv, fv = valid[:, :HISTORY], valid[:, HISTORY:]
    origin, yaw_ref = d["ego_xy_m"][cur].astype(np.float32), float(d["ego_yaw_rad"][cur])
    xy = map_to_scene_xy(d["xy_m"][agents][:, win], origin, yaw_ref)  # [N, 11, 2]
    hxy = xy[:, :HISTORY] * hv[..., None]
    vel = np.zeros_like(hxy)
    ok = hv[:, 1:] & hv[:, :-1]
    vel[:, 1:] = (hxy[:, 1:] - hxy[:, :-1]) / DT_S * ok[..., None]
    vel[:, 0] = vel[:, 1] * hv[:, :1]
    kp = d["keypoints_xyz_m"][agents][:, win[:HISTORY]].astype(np.float64)  # [N, T, 9, 3]
    kp_xy = map_to_scene_xy(kp[..., :2], origin, yaw_ref)
    cls = d["agent_class"][agents].astype(np.int64)
    return SceneArrays(
        track_ids=d["agent_id"][agents].astype(np.int64),
        agent_class=cls,
        xy=hxy.astype(np.float32),
        vel=vel.astype(np.float32),
        yaw=((d["yaw_rad"][agents][:, win[:HISTORY]] - yaw_ref) * hv).astype(np.float32),
        valid=hv,
        kp_xyz=np.concatenate([kp_xy, kp[..., 2:3].astype(np.float32)], -1) * hv[..., None, None],
        kp_conf=(d["keypoints_conf"][agents][:, win[:HISTORY]] * hv[..., None]).astype(np.float32),
        fut_xy=(xy[:, HISTORY:] * fv[..., None]).astype(np.float32),
        fut_valid=fv,
        scored=(cls > 0) & valid.all(axis=1),
        origin_xy=origin,
        yaw_ref=yaw_ref,
        t_ns=int(d["t_ns"][cur]),
    )


def load_split(data_dir: Path, split: str) -> list[SceneArrays]:
    """Windows of every ``*.npz`` under ``data_dir`` (a file or folder) for train/val/all."""
    p = Path(data_dir)
    files = [p] if p.is_file() else sorted(p.glob("*.npz"))
    if not files:
        raise SILMError(f"{data_dir}: no generator .npz files")
    ranges = {"train": (0.0, TRAIN_FRACTION), "val": (TRAIN_FRACTION, 1.0), "all": (0.0, 1.0)}
    if split not in ranges:
        raise SILMError(f"unknown split {split!r} (train, val, all)")
    return [w for f in files for w in file_windows(read_npz(f), ranges[split])]
