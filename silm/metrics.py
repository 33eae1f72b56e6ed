"""Protocol A/B metrics, numpy in, per-agent arrays out (plain L2 distances).

Legend: A agents, M modes, F future steps.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from silm import SILMError

# ApolloScape class weights for WSADE / WSFDE (EVALUATION.md, Protocol A).
APOLLO_CLASS_WEIGHTS: dict[str, float] = {"vehicle": 0.20, "pedestrian": 0.58, "cyclist": 0.22}
MISS_THRESHOLD_M = 2.0
MOVING_THRESHOLD_M = 1.0  # an agent whose true future moves this far over the horizon is moving


def _check(pred: npt.ArrayLike, gt: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    p, g = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if p.ndim == 3:  # [A, F, 2]: one mode
        p = p[:, None]
    if p.ndim != 4 or g.ndim != 3 or p.shape[0] != g.shape[0] or p.shape[2:] != g.shape[1:]:
        raise SILMError(f"pred must be [A, M, F, 2] and gt [A, F, 2]; got {p.shape} and {g.shape}")
    return p, g


def min_ade(pred: npt.ArrayLike, gt: npt.ArrayLike) -> np.ndarray:
    """[A] min over modes of the mean over steps of the L2 error (m)."""
    p, g = _check(pred, gt)
    return np.linalg.norm(p - g[:, None], axis=-1).mean(axis=-1).min(axis=-1)


def min_fde(pred: npt.ArrayLike, gt: npt.ArrayLike) -> np.ndarray:
    """[A] min over modes of the L2 error at the last step (m)."""
    p, g = _check(pred, gt)
    return np.linalg.norm(p[:, :, -1] - g[:, None, -1], axis=-1).min(axis=-1)


def miss_rate(
    pred: npt.ArrayLike, gt: npt.ArrayLike, threshold_m: float = MISS_THRESHOLD_M
) -> np.ndarray:
    """[A] bool: the agent is missed (minFDE > threshold). Its mean is the MR."""
    return min_fde(pred, gt) > threshold_m


def moving_mask(
    current_xy: npt.ArrayLike, gt: npt.ArrayLike, threshold_m: float = MOVING_THRESHOLD_M
) -> np.ndarray:
    """[A] bool: the ground truth moves >= ``threshold_m`` from the current position [A, 2]
    to the last future step of ``gt`` [A, F, 2]; the other agents are static."""
    cur, g = np.asarray(current_xy, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if cur.ndim != 2 or g.ndim != 3 or cur.shape[0] != g.shape[0]:
        raise SILMError(f"current must be [A, 2] and gt [A, F, 2]; got {cur.shape} and {g.shape}")
    return np.linalg.norm(g[:, -1] - cur, axis=-1) >= threshold_m


def weighted_score(
    per_class_mean: Mapping[str, float], weights: Mapping[str, float] | None = None
) -> float:
    """WSADE/WSFDE: sum of class weights times per-class means; NaN when a class is absent."""
    w = APOLLO_CLASS_WEIGHTS if weights is None else weights
    if any(name not in per_class_mean for name in w):
        return float("nan")
    return float(sum(wt * per_class_mean[name] for name, wt in w.items()))
