"""KITTI tracking labels (10 Hz) -> Protocol A windows (2 s history, 3 s future, 2 Hz).

Legend: O objects of a sequence, S frames (10 Hz), R label rows, N agents of a window.

Frames (KITTI devkit conventions):

* label location: bottom centre of the box in the rectified camera frame
  (x right, y down, z forward); the box centre is h/2 above it (camera y is
  down); ``rotation_y`` turns about the camera's y axis.
* camera (rect) -> velodyne: ``inv(Tr_velo_cam) @ inv(R_rect)``;
  velodyne -> IMU: ``inv(Tr_imu_velo)``.
* IMU -> world: the oxts pose, Mercator position with the scale of the first
  frame's latitude, minus the first position (the ego starts at the
  origin), rotation ``Rz(yaw) Ry(pitch) Rx(roll)``.

Windows: every 10 Hz frame t with frames t-20 ... t+30 in the sequence,
sampled every 5 frames (2 Hz): history t-20, t-15, ..., t (5 steps), future
t+5 ... t+30 (6 steps). Each of the five phases of the 2 Hz grid gives its
own windows. Scored agents: Car, Van, Truck, Tram, Pedestrian, Person,
Cyclist present in all 11 sampled frames; context agents: every object
present at t (Misc included, as ``other``); DontCare rows are dropped.
Headings are the boxes' world yaws; keypoints are the derived box proxies.
Split as AB3DMOT: val = 0001, 0006, 0008, 0010, 0012, 0013, 0014, 0015; train
= the other sequences of 0000-0015.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from silm import SILMError
from silm.datasets.common import window_scene
from silm.features import SceneArrays
from tracking.types import KITTI_TO_CLASS, AgentClass

FRAME_DT_S = 0.1  # labels at 10 Hz
STRIDE = 5  # 10 Hz frames per 2 Hz step
DT_S = FRAME_DT_S * STRIDE
HISTORY, FUTURE = 5, 6
EARTH_RADIUS_M = 6378137.0
VAL_SEQUENCES = ("0001", "0006", "0008", "0010", "0012", "0013", "0014", "0015")
TRAIN_SEQUENCES = ("0000", "0002", "0003", "0004", "0005", "0007", "0009", "0011")
# sampled frames of a window, relative to t: history t-20 ... t, future t+5 ... t+30
OFFSETS = STRIDE * np.arange(-(HISTORY - 1), FUTURE + 1)


class KittiTracks(NamedTuple):
    """Dense per-object arrays of one sequence, in the world frame."""

    track_ids: npt.NDArray[np.int64]  # [O]
    agent_class: npt.NDArray[np.int64]  # [O] AgentClass ints
    scorable: npt.NDArray[np.bool_]  # [O] classes 1-4 (not Misc)
    xy_world: npt.NDArray[np.float64]  # [O, S, 2] box centre (m), 0 where absent
    yaw_world: npt.NDArray[np.float64]  # [O, S] box heading (rad)
    size_m: npt.NDArray[np.float64]  # [O, S, 3] length, width, height
    present: npt.NDArray[np.bool_]  # [O, S]
    ego_world: npt.NDArray[np.float64]  # [S, 4, 4] IMU -> world


def _rows(path: Path) -> list[list[str]]:
    try:
        return [line.split() for line in path.read_text().splitlines() if line.strip()]
    except OSError as err:
        raise SILMError(f"could not read KITTI file {path}: {err}") from None


def read_calib(path: Path) -> dict[str, npt.NDArray[np.float64]]:
    """``R_rect``, ``Tr_velo_cam`` and ``Tr_imu_velo`` of a sequence as 4x4 matrices."""
    out = {}
    for row in _rows(path):
        key = row[0].rstrip(":")
        if key not in ("R_rect", "Tr_velo_cam", "Tr_imu_velo"):
            continue
        try:
            vals = np.array([float(v) for v in row[1:]])
            m = np.eye(4)
            if key == "R_rect":
                m[:3, :3] = vals.reshape(3, 3)
            else:
                m[:3, :4] = vals.reshape(3, 4)
        except ValueError as err:
            raise SILMError(f"{path}: bad {key} row: {err}") from None
        out[key] = m
    missing = {"R_rect", "Tr_velo_cam", "Tr_imu_velo"} - set(out)
    if missing:
        raise SILMError(f"{path}: missing {sorted(missing)}")
    return out


def oxts_poses(oxts: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """[S, 4, 4] IMU -> world poses from oxts rows (lat lon alt roll pitch yaw ...)."""
    o = np.asarray(oxts, dtype=np.float64)
    lat, lon, alt = o[:, 0], o[:, 1], o[:, 2]
    scale = math.cos(math.radians(float(lat[0])))
    tx = scale * np.radians(lon) * EARTH_RADIUS_M  # Mercator (devkit)
    ty = scale * EARTH_RADIUS_M * np.log(np.tan(np.radians(90.0 + lat) / 2))
    cr, sr = np.cos(o[:, 3]), np.sin(o[:, 3])
    cp, sp = np.cos(o[:, 4]), np.sin(o[:, 4])
    cy, sy = np.cos(o[:, 5]), np.sin(o[:, 5])
    one, zero = np.ones_like(cr), np.zeros_like(cr)
    rx = np.stack([one, zero, zero, zero, cr, -sr, zero, sr, cr], -1).reshape(-1, 3, 3)
    ry = np.stack([cp, zero, sp, zero, one, zero, -sp, zero, cp], -1).reshape(-1, 3, 3)
    rz = np.stack([cy, -sy, zero, sy, cy, zero, zero, zero, one], -1).reshape(-1, 3, 3)
    pose = np.tile(np.eye(4), (len(o), 1, 1))
    pose[:, :3, :3] = rz @ ry @ rx
    pose[:, :3, 3] = np.stack([tx - tx[0], ty - ty[0], alt - alt[0]], -1)
    return pose


def load_tracks(data_dir: Path, seq: str) -> KittiTracks:
    """``label_02``, ``oxts`` and ``calib`` of sequence ``seq`` as world-frame tracks."""
    root = Path(data_dir)
    calib = read_calib(root / "calib" / f"{seq}.txt")
    try:
        oxts = np.array([[float(v) for v in r[:6]] for r in _rows(root / "oxts" / f"{seq}.txt")])
    except ValueError as err:
        raise SILMError(f"{root}/oxts/{seq}.txt: {err}") from None
    ego = oxts_poses(oxts)
    # camera (rect) -> velodyne -> IMU
    imu_cam = (
        np.linalg.inv(calib["Tr_imu_velo"])
        @ np.linalg.inv(calib["Tr_velo_cam"])
        @ np.linalg.inv(calib["R_rect"])
    )
    label = root / "label_02" / f"{seq}.txt"
    rows = [r for r in _rows(label) if r[2] != "DontCare"]
    if not rows:
        raise SILMError(f"{label}: no labelled objects")
    try:
        frame = np.array([int(r[0]) for r in rows])
        tid = np.array([int(r[1]) for r in rows])
        num = np.array([[float(v) for v in r[10:17]] for r in rows])  # [R, 7] h w l x y z ry
    except (ValueError, IndexError) as err:
        raise SILMError(f"{label}: malformed row: {err}") from None
    if frame.max() >= len(ego):
        raise SILMError(f"{label}: frame {frame.max()} has no oxts row")
    h, w, length, ry = num[:, 0], num[:, 1], num[:, 2], num[:, 6]
    centre_cam = np.stack([num[:, 3], num[:, 4] - h / 2, num[:, 5], np.ones(len(rows))], -1)
    world_cam = ego[frame] @ imu_cam  # [R, 4, 4] camera (rect) -> world
    p = np.einsum("rij,rj->ri", world_cam, centre_cam)  # [R, 4]
    heading_cam = np.stack([np.cos(ry), np.zeros_like(ry), -np.sin(ry)], -1)  # box x axis
    d = np.einsum("rij,rj->ri", world_cam[:, :3, :3], heading_cam)  # [R, 3]
    ids, o_idx = np.unique(tid, return_inverse=True)
    n_obj, n_frames = len(ids), len(ego)
    xy = np.zeros((n_obj, n_frames, 2))
    yaw = np.zeros((n_obj, n_frames))
    size = np.zeros((n_obj, n_frames, 3))
    present = np.zeros((n_obj, n_frames), dtype=bool)
    xy[o_idx, frame] = p[:, :2]
    yaw[o_idx, frame] = np.arctan2(d[:, 1], d[:, 0])
    size[o_idx, frame] = np.stack([length, w, h], -1)
    present[o_idx, frame] = True
    kinds: dict[int, str] = {}
    for i, r in zip(o_idx.tolist(), rows, strict=True):
        kinds.setdefault(i, r[2])
    cls = np.array(
        [int(KITTI_TO_CLASS.get(kinds[i], AgentClass.UNKNOWN)) for i in range(n_obj)],
        dtype=np.int64,
    )
    return KittiTracks(
        track_ids=ids.astype(np.int64),
        agent_class=cls,
        scorable=cls != int(AgentClass.UNKNOWN),
        xy_world=xy,
        yaw_world=yaw,
        size_m=size,
        present=present,
        ego_world=ego,
    )


def sequence_windows(tracks: KittiTracks) -> list[SceneArrays]:
    """Every window of a sequence, all five 2 Hz phases, in order of the current frame t."""
    n_frames = tracks.present.shape[1]
    scenes = []
    for t in range(-int(OFFSETS[0]), n_frames - int(OFFSETS[-1])):
        agents = np.flatnonzero(tracks.present[:, t])
        if agents.size == 0:
            continue
        idx = t + OFFSETS  # [11] sampled frames
        p = tracks.present[agents][:, idx]  # [N, 11]
        xy = tracks.xy_world[agents][:, idx]  # [N, 11, 2]
        scenes.append(
            window_scene(
                track_ids=tracks.track_ids[agents],
                agent_class=tracks.agent_class[agents],
                hist_xy_map=xy[:, :HISTORY],
                hist_valid=p[:, :HISTORY],
                fut_xy_map=xy[:, HISTORY:],
                fut_valid=p[:, HISTORY:],
                size_m=tracks.size_m[agents, t],
                scored=tracks.scorable[agents] & p.all(axis=1),
                dt_s=DT_S,
                t_ns=round(t * FRAME_DT_S * 1e9),
                hist_yaw_map=tracks.yaw_world[agents][:, idx[:HISTORY]],
            )
        )
    return scenes


def sequences(split: str) -> tuple[str, ...]:
    """Sequence names of ``split`` in {train, val, all}."""
    if split == "val":
        return VAL_SEQUENCES
    if split == "train":
        return TRAIN_SEQUENCES
    if split == "all":
        return tuple(sorted(TRAIN_SEQUENCES + VAL_SEQUENCES))
    raise SILMError(f"unknown split {split!r} (train, val, all)")


def load_split(data_dir: Path, split: str) -> list[SceneArrays]:
    """Windows of every sequence of ``split`` found under ``data_dir`` (label_02, oxts, calib)."""
    root = Path(data_dir)
    found = [s for s in sequences(split) if (root / "label_02" / f"{s}.txt").exists()]
    if not found:
        raise SILMError(f"{root}: no KITTI label_02/SSSS.txt of the {split} split")
    return [w for s in found for w in sequence_windows(load_tracks(root, s))]
