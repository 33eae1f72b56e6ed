"""ApolloScape trajectory files -> Protocol A windows (2 s history, 3 s future, 2 Hz).

Windows: every frame t of a file with frames t-4 ... t+6 in the file. Context
agents: every object present at t; scored: types 1-4 present in all 11
frames. Headings come from motion (the ``heading`` field is not a world yaw),
keypoints are box-and-heading proxies (derived). Split by recording id:
9060 and 9061 are validation.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from silm import SILMError
from silm.datasets.common import window_scene
from silm.features import SceneArrays
from tracking.types import APOLLOSCAPE_TO_CLASS

DT_S = 0.5
HISTORY, FUTURE = 5, 6
VAL_RECORDINGS = frozenset({9060, 9061})
_NAME = re.compile(r"result_(\d+)_(\d+)_frame\.txt$")


def recording_id(path: Path) -> int:
    m = _NAME.search(path.name)
    if m is None:
        raise SILMError(f"{path}: not an ApolloScape result_<rec>_<part>_frame.txt file")
    return int(m.group(1))


def list_files(data_dir: Path, split: str) -> list[Path]:
    """Files of ``split`` in {train, val, all}, sorted by name."""
    files = sorted(Path(data_dir).glob("result_*_frame.txt"))
    if not files:
        raise SILMError(f"{data_dir}: no ApolloScape result_*_frame.txt files")
    if split == "all":
        return files
    if split not in ("train", "val"):
        raise SILMError(f"unknown split {split!r} (train, val, all)")
    want_val = split == "val"
    return [f for f in files if (recording_id(f) in VAL_RECORDINGS) == want_val]


def load_file(path: Path) -> list[SceneArrays]:
    """All Protocol A windows of one file."""
    try:
        raw = np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as err:
        raise SILMError(f"could not read ApolloScape file {path}: {err}") from None
    if raw.shape[1] < 10:
        raise SILMError(f"{path}: expected 10 columns, got {raw.shape[1]}")
    frame = raw[:, 0].astype(np.int64)
    obj = raw[:, 1].astype(np.int64)
    f0 = int(frame.min())
    n_frames = int(frame.max()) - f0 + 1
    ids, o_idx = np.unique(obj, return_inverse=True)
    s_idx = frame - f0
    xy = np.full((len(ids), n_frames, 2), np.nan)
    size = np.zeros((len(ids), n_frames, 3))
    xy[o_idx, s_idx] = raw[:, 3:5]
    size[o_idx, s_idx] = raw[:, 6:9]
    present = ~np.isnan(xy[..., 0])
    otype = np.zeros(len(ids), dtype=np.int64)
    otype[o_idx] = raw[:, 2].astype(np.int64)
    cls = np.array([int(APOLLOSCAPE_TO_CLASS.get(int(t), 0)) for t in otype], dtype=np.int64)
    scorable = (otype >= 1) & (otype <= 4)
    frames_in_file = np.zeros(n_frames, dtype=bool)
    frames_in_file[s_idx] = True
    scenes = []
    for t in range(HISTORY - 1, n_frames - FUTURE):
        if not frames_in_file[t - HISTORY + 1 : t + FUTURE + 1].all():
            continue
        agents = np.flatnonzero(present[:, t])
        if agents.size == 0:
            continue
        win = slice(t - HISTORY + 1, t + FUTURE + 1)
        p = present[agents, win]  # [N, 11]
        scenes.append(
            window_scene(
                track_ids=ids[agents],
                agent_class=cls[agents],
                hist_xy_map=np.nan_to_num(xy[agents, t - HISTORY + 1 : t + 1]),
                hist_valid=p[:, :HISTORY],
                fut_xy_map=np.nan_to_num(xy[agents, t + 1 : t + FUTURE + 1]),
                fut_valid=p[:, HISTORY:],
                size_m=size[agents, t],
                scored=scorable[agents] & p.all(axis=1),
                dt_s=DT_S,
                t_ns=round((t + f0) * DT_S * 1e9),
            )
        )
    return scenes


def load_split(data_dir: Path, split: str) -> list[SceneArrays]:
    """Windows of every file of ``split``, in file order."""
    out: list[SceneArrays] = []
    for path in list_files(Path(data_dir), split):
        out.extend(load_file(path))
    return out
