"""The batched filters equal filterpy's KalmanFilter on random inputs (filterpy: the reference)."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from tracking import kalman
from tracking.config import TrackerConfig
from tracking.filters import FilterBank
from tracking.types import AgentClass


def _random_spd(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    a = rng.normal(size=(n, d, d))
    return a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(d)


def _filterpy(
    x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray, H: np.ndarray, R: np.ndarray
) -> KalmanFilter:
    kf = KalmanFilter(dim_x=x.shape[0], dim_z=H.shape[0])
    kf.x, kf.P, kf.F, kf.Q, kf.H, kf.R = x.copy(), P.copy(), F, Q, H, R
    return kf


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cv_predict_update_match_filterpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 7
    x, P = rng.normal(size=(n, 4)) * 5, _random_spd(rng, n, 4)
    dt, var = rng.uniform(0.05, 1.0, n), rng.uniform(0.1, 9.0, n)
    z, R = rng.normal(size=(n, 2)) * 5, _random_spd(rng, n, 2)
    F, Q = kalman.cv_transition(dt), kalman.cv_process_noise(dt, var)
    xp, Pp = kalman.predict(x, P, F, Q)
    xu, Pu = kalman.update(xp, Pp, z, kalman.CV_H, R)
    xf, Pf = kalman.update_position(xp, Pp, z, R)
    for i in range(n):
        Qf = Q_discrete_white_noise(dim=2, dt=dt[i], var=var[i], block_size=2, order_by_dim=False)
        np.testing.assert_allclose(Q[i], Qf, rtol=1e-12, atol=1e-14)
        kf = _filterpy(x[i], P[i], F[i], Qf, kalman.CV_H, R[i])
        kf.predict()
        np.testing.assert_allclose(xp[i], kf.x, rtol=1e-10)
        np.testing.assert_allclose(Pp[i], kf.P, rtol=1e-10)
        kf.update(z[i])
        np.testing.assert_allclose(xu[i], kf.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(Pu[i], kf.P, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(xf[i], kf.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(Pf[i], kf.P, rtol=1e-9, atol=1e-12)


def test_heading_update_matches_filterpy() -> None:
    rng = np.random.default_rng(3)
    n = 6
    h, Ph = rng.normal(size=(n, 2)), _random_spd(rng, n, 2)
    dt, var = rng.uniform(0.05, 0.5, n), rng.uniform(0.1, 4.0, n)
    z, r = rng.normal(size=n), rng.uniform(0.01, 0.3, n)
    F, Q = kalman.heading_transition(dt), kalman.heading_process_noise(dt, var)
    hp, Pp = kalman.predict(h, Ph, F, Q)
    hu, Pu = kalman.update_heading(hp, Pp, z, r)
    for i in range(n):
        kf = _filterpy(
            h[i],
            Ph[i],
            F[i],
            Q_discrete_white_noise(2, dt[i], var[i]),
            kalman.HEADING_H,
            np.array([[r[i]]]),
        )
        kf.predict()
        kf.update(np.array([z[i]]))
        np.testing.assert_allclose(hu[i], kf.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(Pu[i], kf.P, rtol=1e-9, atol=1e-12)


def test_diagonal_update_matches_filterpy() -> None:
    rng = np.random.default_rng(4)
    n = 5
    s, var = rng.uniform(1, 5, (n, 3)), rng.uniform(0.01, 1.0, (n, 3))
    z, r = rng.uniform(1, 5, (n, 3)), rng.uniform(0.01, 0.5, (n, 3))
    su, vu = kalman.update_diagonal(s, var, z, r)
    for i in range(n):
        kf = _filterpy(s[i], np.diag(var[i]), np.eye(3), np.zeros((3, 3)), np.eye(3), np.diag(r[i]))
        kf.update(z[i])
        np.testing.assert_allclose(su[i], kf.x, rtol=1e-10)
        np.testing.assert_allclose(vu[i], np.diag(kf.P), rtol=1e-10)
        np.testing.assert_allclose(kf.P - np.diag(np.diag(kf.P)), 0.0, atol=1e-14)


def test_wrap_angle() -> None:
    a = np.array([0.0, np.pi, -np.pi, 3 * np.pi, 7.0, -7.0])
    w = kalman.wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)


def test_filter_bank_position_equals_filterpy_track() -> None:
    """A bank of tracks run for many frames equals one filterpy KalmanFilter per track."""
    cfg = TrackerConfig()
    bank = FilterBank(cfg)
    rng = np.random.default_rng(5)
    classes = np.array(
        [AgentClass.VEHICLE, AgentClass.PEDESTRIAN, AgentClass.CYCLIST], dtype=np.int64
    )
    z0 = rng.normal(size=(3, 2)) * 10
    bank.add(classes, z0, np.zeros(3), np.full((3, 3), 2.0), np.zeros(3))
    kfs = []
    for i, c in enumerate(classes):
        nz = cfg.noise[AgentClass(int(c))]
        P0 = np.diag([nz.meas_pos_std_m**2] * 2 + [nz.init_speed_std_mps**2] * 2)
        kf = _filterpy(
            np.r_[z0[i], 0.0, 0.0],
            P0,
            np.eye(4),
            np.eye(4),
            kalman.CV_H,
            np.eye(2) * nz.meas_pos_std_m**2,
        )
        kfs.append((kf, nz))
    for k in range(1, 30):
        dt = 0.1 if k % 5 else 0.5
        bank.predict(dt)
        z = z0 + k * 0.3 + rng.normal(size=(3, 2)) * 0.3
        rows = np.arange(3) if k % 3 else np.array([0, 2])  # track 1 coasts sometimes
        bank.update(
            rows, z[rows], np.zeros(len(rows)), np.full((len(rows), 3), 2.0), np.zeros(len(rows))
        )
        for i, (kf, nz) in enumerate(kfs):
            kf.F = kalman.cv_transition(np.array([dt]))[0]
            kf.Q = Q_discrete_white_noise(
                2, dt, nz.accel_std_mps2**2, block_size=2, order_by_dim=False
            )
            kf.predict()
            if i in rows:
                kf.update(z[i])
            np.testing.assert_allclose(bank.x[i], kf.x, rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(bank.P[i], kf.P, rtol=1e-8, atol=1e-12)


def _update_position_reference(
    x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """update_position with the 2x2 inverse written out entry by entry (the original code)."""
    y = z - x[:, :2]
    S = P[:, :2, :2] + R
    det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
    S_inv = np.empty_like(S)
    S_inv[:, 0, 0], S_inv[:, 1, 1] = S[:, 1, 1] / det, S[:, 0, 0] / det
    S_inv[:, 0, 1], S_inv[:, 1, 0] = -S[:, 0, 1] / det, -S[:, 1, 0] / det
    K = P[:, :, :2] @ S_inv
    x_new = x + (K @ y[:, :, None])[:, :, 0]
    P_new = P - K @ P[:, :2, :]
    return x_new, 0.5 * (P_new + np.swapaxes(P_new, 1, 2))


def test_update_position_equals_the_written_out_inverse_bit_for_bit() -> None:
    rng = np.random.default_rng(8)
    for n in (1, 2, 33):
        x, P = rng.normal(size=(n, 4)) * 10, _random_spd(rng, n, 4)
        P[:, 0, 1] += 1e-7  # not exactly symmetric
        z, R = rng.normal(size=(n, 2)) * 10, 0.1 * _random_spd(rng, n, 2)
        got, ref = kalman.update_position(x, P, z, R), _update_position_reference(x, P, z, R)
        assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])


@pytest.mark.parametrize("ctrv", [(), (AgentClass.VEHICLE,)])
def test_filter_bank_update_of_some_rows_equals_update_of_all(ctrv: tuple) -> None:
    """The gathered path (some rows updated) and the in-place path (every row) of the bank
    give the same bits; rows not updated are left alone, adding and dropping rows moves them."""
    rng = np.random.default_rng(9)
    cfg = TrackerConfig(ctrv_classes=ctrv)
    n = 12
    cls = rng.integers(1, 4, size=n)
    xy, yaw = rng.normal(size=(n, 2)) * 20, rng.uniform(-3, 3, size=n)
    size, z = rng.uniform(1, 4, size=(n, 3)), rng.normal(size=n)
    every, some = FilterBank(cfg), FilterBank(cfg)
    every.add(cls, xy, yaw, size, z)
    # one more row, never updated: the other bank takes the gathered path
    some.add(
        np.r_[cls, 2],
        np.r_[xy, [[5.0, 5.0]]],
        np.r_[yaw, 0.1],
        np.r_[size, [[1, 1, 1.5]]],
        np.r_[z, 0.0],
    )
    spare = some.packed[-1].copy()
    for k in range(25):
        for bank in (every, some):
            bank.predict(0.1)
        spare = some.packed[-1].copy()
        v = np.stack([np.cos(yaw), np.sin(yaw)], axis=1) * 3.0
        meas = xy + v * 0.1 * (k + 1) + rng.normal(size=(n, 2)) * 0.2
        yaw_m = yaw + rng.normal(size=n) * 0.1 + np.pi * (rng.uniform(size=n) < 0.1)
        size_m, z_m = size + rng.normal(size=(n, 3)) * 0.1, z + rng.normal(size=n) * 0.05
        flips = [bank.update(np.arange(n), meas, yaw_m, size_m, z_m) for bank in (every, some)]
        assert flips[0] == flips[1]
        assert np.array_equal(some.packed[:n], every.packed)
        assert np.array_equal(some.packed[-1], spare)
    rows = every.rows(np.ones(n, dtype=bool))
    assert np.array_equal(rows[:, :4], every.x)
    assert np.array_equal(rows[:, 11:], every.P.reshape(n, 16))
    keep = rng.uniform(size=n) < 0.5
    before = every.packed[keep].copy()
    every.keep(keep)
    assert np.array_equal(every.packed, before) and np.array_equal(every.cls, cls[keep])
