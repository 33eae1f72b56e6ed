"""The numpy constant-velocity baseline (silm.cv) against the torch formula it replaced."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from silm.cv import (
    MULTIMODAL_CV_MODES,
    MULTIMODAL_CV_PROBS,
    ConstantVelocityPredictor,
    current_velocity,
    multimodal_offsets,
)
from silm.scene import SceneColumns, SceneInput
from tracking.types import EgoPose

ROOT = Path(__file__).resolve().parents[2]


def _torch_reference(
    xy: np.ndarray, vel: np.ndarray, valid: np.ndarray, f: int, dt: float, m: int
) -> np.ndarray:
    """The torch code of silm.baselines before the numpy form (the oracle)."""
    x, v, ok = torch.from_numpy(xy), torch.from_numpy(vel), torch.from_numpy(valid)
    both = ok[..., -1] & ok[..., -2]
    disp = (x[..., -1, :] - x[..., -2, :]) / dt
    cur = torch.where(both.unsqueeze(-1), disp, v[..., -1, :])
    speed = cur.norm(dim=-1, keepdim=True)
    cur = cur * torch.clamp(40.0 / (speed + 1e-9), max=1.0)
    steps = torch.arange(1, f + 1, dtype=cur.dtype)
    outs = []
    for factor, turn in MULTIMODAL_CV_MODES[:m]:
        ang = turn * steps / f
        c, s = torch.cos(ang), torch.sin(ang)
        vx, vy = cur[..., 0:1] * factor, cur[..., 1:2] * factor
        outs.append(torch.stack([c * vx - s * vy, s * vx + c * vy], dim=-1).cumsum(dim=-2) * dt)
    return torch.stack(outs, dim=-3).numpy()


def test_the_numpy_baseline_equals_the_torch_formula_to_float32_rounding() -> None:
    rng = np.random.default_rng(0)
    xy = rng.normal(0.0, 30.0, (64, 5, 2)).astype(np.float32)
    vel = rng.normal(0.0, 15.0, (64, 5, 2)).astype(np.float32)  # some beyond 40 m/s: clipped
    valid = rng.uniform(size=(64, 5)) < 0.8
    for m in (1, 3, 6):
        got = multimodal_offsets(current_velocity(xy, vel, valid, 0.5), 6, 0.5, m)
        want = _torch_reference(xy, vel, valid, 6, 0.5, m)
        assert got.dtype == np.float32 and got.shape == want.shape == (64, m, 6, 2)
        # torch's float32 cos/sin/norm round differently from numpy's in the last bit
        np.testing.assert_allclose(got, want, rtol=5e-7, atol=1e-6)  # <= 2 float32 ulps


def test_the_predictor_predicts_every_agent_of_a_scene() -> None:
    rng = np.random.default_rng(1)
    n, t = 7, 5
    xy = np.cumsum(rng.normal(0.0, 2.0, (n, t, 2)), axis=1) + 1000.0
    cols = SceneColumns(
        track_ids=np.arange(n),
        agent_class=np.ones(n, dtype=np.int64),
        t_ns=10**18,
        dt_s=0.5,
        xy_m=xy,
        vel_mps=np.zeros((n, t, 2)),
        yaw_rad=np.zeros((n, t)),
        valid=np.ones((n, t), dtype=bool),
        keypoints_xyz_m=np.zeros((n, t, 9, 3)),
        keypoints_conf=np.zeros((n, t, 9)),
        ego=EgoPose(t_ns=10**18, x_m=1001.0, y_m=999.0, z_m=0.0, yaw_rad=0.7),
    )
    (p, empty) = ConstantVelocityPredictor().predict([cols, SceneInput([], None)])
    assert p.xy_map.shape == (n, 6, 6, 2) and empty.xy_map.shape == (0, 6, 6, 2)
    np.testing.assert_allclose(p.probs.sum(axis=1), 1.0)
    np.testing.assert_allclose(p.probs[0], np.array(MULTIMODAL_CV_PROBS) / sum(MULTIMODAL_CV_PROBS))
    # mode 0 is plain CV: the last displacement continued, in map
    step = xy[:, -1] - xy[:, -2]
    want = xy[:, -1, None, :] + step[:, None, :] * np.arange(1, 7)[None, :, None]
    np.testing.assert_allclose(p.xy_map[:, 0], want, atol=1e-3)
    np.testing.assert_allclose(p.xy_map[:, 5], np.repeat(xy[:, -1, None], 6, axis=1), atol=1e-3)


def test_replay_run_with_the_baseline_imports_no_torch(tmp_path: Path) -> None:
    """``replay run --model cv`` imported torch (1.4 s CPU, 100+ MB) for a numpy baseline."""
    code = (
        "import sys; from replay.cli import main; "
        f"c = main(['run', {str(ROOT / 'fixtures' / 'intersection.mcap')!r}, '-o', "
        f"{str(tmp_path / 'o.mcap')!r}, '--model', 'cv', '--no-progress', '--json']); "
        "print('torch' in sys.modules, 'scipy.stats' in sys.modules, c, file=sys.stderr)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "False False 0"
