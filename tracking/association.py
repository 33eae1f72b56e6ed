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


def gated_costs(
    track_xy: FloatArray, P_xy: FloatArray, R_xy: FloatArray, det_xy: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """[N, M] ``d2`` and ``d2 + ln |S|`` in one pass (the numbers of :func:`innovation_inverse`,
    :func:`mahalanobis_cost` and :func:`log_det`, bit for bit).

    Args:
        track_xy: [N, 2] predicted track positions.
        P_xy: [N, 2, 2] predicted position covariance of each track.
        R_xy: [N, 2, 2] measurement noise of each track's class.
        det_xy: [M, 2] detection positions.
    """
    S = P_xy + R_xy
    a, b, c, d = S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1]
    det = a * d - b * c
    # S^-1 = [[d, -b], [-c, a]] / |S|; its two off-diagonal entries enter d2 as one sum
    i_xx, i_xy, i_yy = (d / det)[:, None], (-b / det + -c / det)[:, None], (a / det)[:, None]
    rx = det_xy[None, :, 0] - track_xy[:, 0, None]  # [N, M] (contiguous, unlike views of r)
    ry = det_xy[None, :, 1] - track_xy[:, 1, None]
    # d2 = r' S^-1 r, summed left to right: (i_xx rx rx + i_xy rx ry) + i_yy ry ry
    # (in place, term by term: the same products and sums as the one expression)
    d2 = i_xx * rx
    d2 *= rx
    term = i_xy * rx
    term *= ry
    d2 += term
    np.multiply(i_yy, ry, out=term)
    term *= ry
    d2 += term
    # nll = d2 + ln |S|
    np.add(d2, np.log(det)[:, None], out=term)
    return d2, term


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
    rows, cols = assign_pairs(gate_cost, allowed, gate, cost)
    free_t = np.ones(n, dtype=bool)
    free_t[rows] = False
    free_d = np.ones(m, dtype=bool)
    free_d[cols] = False
    return Assignment(rows, cols, np.flatnonzero(free_t), np.flatnonzero(free_d))


def assign_pairs(
    gate_cost: FloatArray, allowed: BoolArray, gate: float, cost: FloatArray | None = None
) -> tuple[IntArray, IntArray]:
    """The matched (track rows, detection rows) of :func:`assign`, track rows increasing."""
    n, m = gate_cost.shape
    ok = allowed & (gate_cost <= gate)
    if not np.count_nonzero(ok):
        return np.empty(0, np.intp), np.empty(0, np.intp)
    c = gate_cost if cost is None else cost
    c_ok = c[ok]
    c_min = np.minimum.reduce(c_ok)
    c = c - c_min  # >= 0 on the allowed pairs
    # a forbidden pair costs more than any set of allowed pairs together
    big = (float(np.maximum.reduce(c_ok - c_min)) + 1.0) * (min(n, m) + 1)
    rows, cols = linear_sum_assignment(np.where(ok, c, big))
    keep = ok[rows, cols]
    if np.count_nonzero(keep) == len(keep):
        return rows, cols
    return rows[keep], cols[keep]


def score_logit(score: FloatArray, cap: float) -> FloatArray:
    """[M] log-odds ``ln(s / (1 - s))`` of detection scores, clipped to +-``cap``."""
    s = np.clip(score, 1e-12, 1.0 - 1e-12)
    return np.clip(np.log(s) - np.log1p(-s), -cap, cap)


def duplicates(
    xy: FloatArray, cls: npt.NDArray[np.int64], score: FloatArray, radius_m: FloatArray
) -> npt.NDArray[np.bool_]:
    """[M] detections that duplicate a higher-scored one of their class (non-maximum
    suppression on the centre distance: closer than the class's ``radius_m``).

    Greedy in score order: a suppressed detection suppresses nothing. Ties go to the
    earlier row.

    Args:
        xy: [M, 2] positions (m). cls: [M] classes. score: [M] scores.
        radius_m: [n_classes] suppression radius of each class value (0: none).
    """
    m = len(cls)
    r = radius_m[cls]  # [M]
    d2 = (xy[:, None, 0] - xy[None, :, 0]) ** 2 + (xy[:, None, 1] - xy[None, :, 1]) ** 2
    close = (d2 < (r * r)[:, None]) & (cls[:, None] == cls[None, :])  # [M, M]
    np.fill_diagonal(close, False)
    drop = np.zeros(m, dtype=bool)
    if not np.count_nonzero(close):
        return drop
    for i in np.lexsort((np.arange(m), -score)).tolist():  # best first
        if not drop[i]:
            later = close[i] & ~drop
            later[i] = False
            # suppress only the lower-ranked ones (a higher-ranked neighbour went first)
            drop |= later & ((score < score[i]) | ((score == score[i]) & (np.arange(m) > i)))
    return drop
