"""Detection-to-track association: gated Mahalanobis cost, Hungarian assignment.

The cost of a (track, detection) pair is the squared Mahalanobis distance
``d2 = r' S^-1 r`` of the detection's map position from the track's
predicted position, with ``S = HPH' + R`` the innovation covariance of the
track's class. Pairs of different classes, or with ``d2`` above the
chi-square gate, are never associated. ``scipy.optimize.linear_sum_assignment``
then maximises the number of gated pairs and, among those, minimises the
total negative log-likelihood ``d2 + ln |S|`` (so that a long-coasting track,
whose wide ``S`` makes every ``d2`` small, does not take the detections of a
well-tracked neighbour).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from tracking.types import BoolArray, FloatArray

IntArray = npt.NDArray[np.intp]


class Assignment(NamedTuple):
    """Matched (track row, detection row) pairs and the rows left over."""

    tracks: IntArray  # [A] track rows
    detections: IntArray  # [A] detection rows
    unmatched_tracks: IntArray
    unmatched_detections: IntArray


def innovation_inverse(P_xy: FloatArray, R_xy: FloatArray) -> FloatArray:
    """[N, 2, 2] inverse of ``S = HPH' + R`` from the position block of P.

    Args:
        P_xy: [N, 2, 2] predicted position covariance of each track.
        R_xy: [N, 2, 2] measurement noise of each track's class.
    """
    S = P_xy + R_xy
    a, b, c, d = S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1]
    det = a * d - b * c
    inv = np.empty_like(S)
    inv[:, 0, 0], inv[:, 0, 1] = d / det, -b / det
    inv[:, 1, 0], inv[:, 1, 1] = -c / det, a / det
    return inv


def log_det(P_xy: FloatArray, R_xy: FloatArray) -> FloatArray:
    """[N] ``ln |S|`` of ``S = HPH' + R`` (the Gaussian likelihood's size term)."""
    S = P_xy + R_xy
    return np.log(S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0])


def mahalanobis_cost(track_xy: FloatArray, S_inv: FloatArray, det_xy: FloatArray) -> FloatArray:
    """[N, M] squared Mahalanobis distances of M detections from N tracks.

    Args:
        track_xy: [N, 2] predicted track positions.
        S_inv: [N, 2, 2] inverse innovation covariances.
        det_xy: [M, 2] detection positions.
    """
    rx = det_xy[None, :, 0] - track_xy[:, 0, None]  # [N, M]
    ry = det_xy[None, :, 1] - track_xy[:, 1, None]
    a, b = S_inv[:, 0, 0, None], S_inv[:, 0, 1, None] + S_inv[:, 1, 0, None]
    d = S_inv[:, 1, 1, None]
    # d2 = r' S^-1 r
    return a * rx * rx + b * rx * ry + d * ry * ry


def assign(
    gate_cost: FloatArray, allowed: BoolArray, gate: float, cost: FloatArray | None = None
) -> Assignment:
    """Hungarian assignment of the pairs with ``allowed`` and ``gate_cost <= gate``.

    Args:
        gate_cost: [N, M] the gated quantity of each pair (e.g. d2).
        allowed: [N, M] pairs that may be matched at all (same class).
        gate: largest ``gate_cost`` of a match.
        cost: [N, M] what the assignment minimises (default ``gate_cost``).
    """
    n, m = gate_cost.shape
    ok = allowed & (gate_cost <= gate)
    if n == 0 or m == 0 or not ok.any():
        return Assignment(np.empty(0, np.intp), np.empty(0, np.intp), np.arange(n), np.arange(m))
    c = gate_cost if cost is None else cost
    c = c - c[ok].min()  # >= 0 on the allowed pairs
    # a forbidden pair costs more than any set of allowed pairs together
    big = (float(c[ok].max()) + 1.0) * (min(n, m) + 1)
    rows, cols = linear_sum_assignment(np.where(ok, c, big))
    keep = ok[rows, cols]
    rows, cols = rows[keep], cols[keep]
    free_t = np.ones(n, dtype=bool)
    free_t[rows] = False
    free_d = np.ones(m, dtype=bool)
    free_d[cols] = False
    return Assignment(rows, cols, np.flatnonzero(free_t), np.flatnonzero(free_d))
