"""ETH/UCY pedestrian files -> Protocol B windows (8 observed + 12 future steps, 0.4 s).

Leave-one-out: the test scene's files are ``test``; every other file is
training, its first 85 % of frames ``train`` and its last 15 % ``val``
(for checkpoint selection; the project has no other validation data).
Windows are 20 consecutive samples of a file (frame ids one step apart);
scored pedestrians are present in all 20, context ones at the current
(8th) step. Boxes are 0.5 x 0.5 x 1.7 m, headings from motion, keypoints
derived.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from silm import SILMError
from silm.datasets.common import window_scene
from silm.features import SceneArrays
from tracking.types import AgentClass

DT_S = 0.4
HISTORY, FUTURE = 8, 12
VAL_FRACTION = 0.15
PED_SIZE_M = (0.5, 0.5, 1.7)
TEST_SCENES: dict[str, tuple[str, ...]] = {
    "eth": ("biwi_eth",),
    "hotel": ("biwi_hotel",),
    "univ": ("students001", "students003"),
    "zara1": ("crowds_zara01",),
    "zara2": ("crowds_zara02",),
}


def read_file(path: Path) -> np.ndarray:
    try:
        raw = np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as err:
        raise SILMError(f"could not read ETH/UCY file {path}: {err}") from None
    if raw.shape[1] < 4:
        raise SILMError(f"{path}: expected 4 columns, got {raw.shape[1]}")
    return raw


def file_windows(
    raw: np.ndarray, frame_range: tuple[float, float] = (0.0, 1.0)
) -> list[SceneArrays]:
    """Windows whose 20 frames lie in the fraction ``frame_range`` of the file's frames."""
    frames = np.unique(raw[:, 0])
    step = float(np.median(np.diff(frames))) if len(frames) > 1 else 1.0
    idx_f = np.round((raw[:, 0] - frames[0]) / step).astype(np.int64)  # sample index
    n_s = int(idx_f.max()) + 1
    ids, o_idx = np.unique(raw[:, 1].astype(np.int64), return_inverse=True)
    xy = np.zeros((len(ids), n_s, 2))
    present = np.zeros((len(ids), n_s), dtype=bool)
    xy[o_idx, idx_f] = raw[:, 2:4]
    present[o_idx, idx_f] = True
    has_frame = np.zeros(n_s, dtype=bool)
    has_frame[idx_f] = True
    lo, hi = int(frame_range[0] * n_s), int(frame_range[1] * n_s)
    out = []
    for start in range(lo, hi - HISTORY - FUTURE + 1):
        t = start + HISTORY - 1
        if not has_frame[start : start + HISTORY + FUTURE].all():
            continue
        agents = np.flatnonzero(present[:, t])
        if agents.size == 0:
            continue
        p = present[agents, start : start + HISTORY + FUTURE]
        if not p.all(axis=1).any():
            continue  # nobody to score
        out.append(
            window_scene(
                track_ids=ids[agents],
                agent_class=np.full(agents.size, int(AgentClass.PEDESTRIAN)),
                hist_xy_map=xy[agents, start : t + 1],
                hist_valid=p[:, :HISTORY],
                fut_xy_map=xy[agents, t + 1 : t + 1 + FUTURE],
                fut_valid=p[:, HISTORY:],
                size_m=np.tile(PED_SIZE_M, (agents.size, 1)),
                scored=p.all(axis=1),
                dt_s=DT_S,
                t_ns=round(t * DT_S * 1e9),
            )
        )
    return out


def load_split(data_dir: Path, split: str, test_scene: str | None) -> list[SceneArrays]:
    """``train``/``val``/``test`` of the leave-one-out split for ``test_scene``, or ``all``."""
    files = sorted(Path(data_dir).glob("*.txt"))
    if not files:
        raise SILMError(f"{data_dir}: no ETH/UCY .txt files")
    if split == "all":
        return [w for f in files for w in file_windows(read_file(f))]
    if test_scene not in TEST_SCENES:
        raise SILMError(f"ethucy needs --test-scene in {sorted(TEST_SCENES)}, got {test_scene!r}")
    held = set(TEST_SCENES[test_scene])
    if split == "test":
        chosen, rng = [f for f in files if f.stem in held], (0.0, 1.0)
    elif split in ("train", "val"):
        chosen = [f for f in files if f.stem not in held]
        rng = (0.0, 1.0 - VAL_FRACTION) if split == "train" else (1.0 - VAL_FRACTION, 1.0)
    else:
        raise SILMError(f"unknown split {split!r} (train, val, test, all)")
    return [w for f in chosen for w in file_windows(read_file(f), rng)]
