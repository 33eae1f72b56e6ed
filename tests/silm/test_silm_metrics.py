"""Metrics against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from silm import SILMError
from silm.metrics import min_ade, min_fde, miss_rate, weighted_score


def _case() -> tuple[np.ndarray, np.ndarray]:
    gt = np.array([[[1.0, 0.0], [2.0, 0.0]]])  # one agent, two steps
    pred = np.array(
        [
            [
                [[1.0, 1.0], [2.0, 1.0]],  # errors 1, 1 -> ADE 1, FDE 1
                [[1.0, 0.0], [2.0, 3.0]],  # errors 0, 3 -> ADE 1.5, FDE 3
                [[4.0, 4.0], [2.0, 0.5]],  # errors 5, 0.5 -> ADE 2.75, FDE 0.5
            ]
        ]
    )
    return pred, gt


def test_min_ade_and_fde_take_their_own_minimum() -> None:
    pred, gt = _case()
    assert min_ade(pred, gt) == pytest.approx([1.0])
    assert min_fde(pred, gt) == pytest.approx([0.5])  # another mode than minADE's


def test_distances_are_l2_not_squared() -> None:
    gt = np.zeros((1, 1, 2))
    pred = np.array([[[[3.0, 4.0]]]])
    assert min_fde(pred, gt) == pytest.approx([5.0])


def test_miss_rate_threshold() -> None:
    gt = np.zeros((3, 1, 2))
    pred = np.array([[[2.0, 0.0]], [[2.01, 0.0]], [[0.0, 0.0]]])[:, None]  # [3, 1, 1, 2]
    assert miss_rate(pred, gt).tolist() == [False, True, False]


def test_single_mode_input_accepted() -> None:
    gt = np.zeros((2, 3, 2))
    pred = np.ones((2, 3, 2))
    assert min_ade(pred, gt) == pytest.approx([math.sqrt(2)] * 2)


def test_shape_errors() -> None:
    with pytest.raises(SILMError):
        min_ade(np.zeros((2, 6, 3, 2)), np.zeros((3, 3, 2)))


def test_weighted_score() -> None:
    assert weighted_score({"vehicle": 1.0, "pedestrian": 2.0, "cyclist": 3.0}) == pytest.approx(
        0.2 * 1 + 0.58 * 2 + 0.22 * 3
    )
    assert math.isnan(weighted_score({"vehicle": 1.0}))
