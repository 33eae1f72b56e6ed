"""The batched CTRV UKF equals filterpy's UnscentedKalmanFilter on random inputs."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from tracking import ukf


def _angle_mean(index: int):
    def mean(sigmas: np.ndarray, Wm: np.ndarray) -> np.ndarray:
        m = Wm @ sigmas
        m[index] = np.arctan2(Wm @ np.sin(sigmas[:, index]), Wm @ np.cos(sigmas[:, index]))
        return m

    return mean


def _angle_residual(index: int):
    def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = np.asarray(a - b, dtype=float)
        d[index] = ukf.wrap(np.array(d[index]))
        return d

    return residual


def _filterpy_ukf(x: np.ndarray, P: np.ndarray, w: ukf.SigmaWeights) -> UnscentedKalmanFilter:
    pts = MerweScaledSigmaPoints(5, alpha=w.alpha, beta=w.beta, kappa=w.kappa)
    f = UnscentedKalmanFilter(
        dim_x=5,
        dim_z=3,
        dt=0.1,
        hx=lambda s: s[[0, 1, 3]],
        fx=ukf.ctrv_fx,
        points=pts,
        x_mean_fn=_angle_mean(3),
        z_mean_fn=_angle_mean(2),
        residual_x=_angle_residual(3),
        residual_z=_angle_residual(2),
    )
    f.x, f.P = x.copy(), P.copy()
    return f


def _random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.column_stack(
        [
            rng.normal(0, 20, n),
            rng.normal(0, 20, n),
            rng.uniform(0, 15, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.normal(0, 0.3, n),
        ]
    )
    x[0, 4] = 0.0  # the straight-line limit
    a = rng.normal(size=(n, 5, 5)) * 0.3
    return x, a @ np.swapaxes(a, 1, 2) + 0.05 * np.eye(5)


def test_weights_match_filterpy() -> None:
    w = ukf.merwe_weights()
    pts = MerweScaledSigmaPoints(5, alpha=w.alpha, beta=w.beta, kappa=w.kappa)
    np.testing.assert_allclose(w.Wm, pts.Wm)
    np.testing.assert_allclose(w.Wc, pts.Wc)
    rng = np.random.default_rng(0)
    x, P = _random_states(rng, 3)
    sig = ukf.sigma_points(x, P, w)
    for i in range(3):
        np.testing.assert_allclose(sig[i], pts.sigma_points(x[i], P[i]), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ctrv_predict_update_match_filterpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, dt = 6, 0.1 + 0.4 * seed / 2
    w = ukf.merwe_weights()
    x, P = _random_states(rng, n)
    Q = ukf.ctrv_process_noise(x, dt, rng.uniform(1, 9, n), rng.uniform(0.1, 2, n))
    z = np.column_stack(
        [
            x[:, 0] + rng.normal(0, 0.5, n),
            x[:, 1] + rng.normal(0, 0.5, n),
            ukf.wrap(x[:, 3] + rng.normal(0, 0.2, n)),
        ]
    )
    R = np.broadcast_to(np.diag([0.09, 0.09, 0.01]), (n, 3, 3)).copy()
    xp, Pp = ukf.predict(x, P, dt, Q, w)
    xu, Pu = ukf.update(xp, Pp, z, R, w)
    for i in range(n):
        f = _filterpy_ukf(x[i], P[i], w)
        f.Q = Q[i]
        f.predict(dt=dt)
        np.testing.assert_allclose(xp[i], f.x, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(Pp[i], f.P, rtol=1e-9, atol=1e-10)
        f.update(z[i], R=R[i])
        np.testing.assert_allclose(xu[i], f.x, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(Pu[i], f.P, rtol=1e-8, atol=1e-10)


def test_ctrv_motion_follows_a_circle() -> None:
    s = np.array([[10.0, 0.0, 2.0, np.pi / 2, 0.2]])  # radius 10 m around the origin
    out = s
    for _ in range(100):
        out = ukf.ctrv_fx(out, 0.1)
    assert np.hypot(out[0, 0], out[0, 1]) == pytest.approx(10.0)
    straight = ukf.ctrv_fx(np.array([[0.0, 0.0, 2.0, 0.0, 0.0]]), 1.5)
    np.testing.assert_allclose(straight[0, :2], [3.0, 0.0])


def test_to_cv_matches_numeric_jacobian() -> None:
    rng = np.random.default_rng(3)
    x, P = _random_states(rng, 2)
    cv, Pcv = ukf.to_cv(x, P)
    np.testing.assert_allclose(cv[:, 2], x[:, 2] * np.cos(x[:, 3]))
    eps = 1e-6
    for i in range(2):
        J = np.zeros((4, 5))
        for k in range(5):
            d = np.zeros(5)
            d[k] = eps
            hi, _ = ukf.to_cv((x[i] + d)[None], P[i][None])
            lo, _ = ukf.to_cv((x[i] - d)[None], P[i][None])
            J[:, k] = (hi[0] - lo[0]) / (2 * eps)
        np.testing.assert_allclose(Pcv[i], J @ P[i] @ J.T, rtol=1e-5, atol=1e-8)


def test_ctrv_rows_of_the_bank_equal_filterpy_ukf() -> None:
    from tracking.config import TrackerConfig
    from tracking.filters import FilterBank
    from tracking.types import AgentClass

    cfg = TrackerConfig(ctrv_classes=(AgentClass.VEHICLE,))
    nz = cfg.noise[AgentClass.VEHICLE]
    bank, w = FilterBank(cfg), ukf.merwe_weights()
    rng = np.random.default_rng(7)
    truth = np.array([0.0, 0.0, 8.0, 0.3, 0.25])
    bank.add(
        np.array([1], dtype=np.int64),
        truth[None, :2],
        truth[None, 3],
        np.full((1, 3), 2.0),
        np.zeros(1),
    )
    f = _filterpy_ukf(bank.xc[0], bank.Pc[0], w)
    for k in range(40):
        truth = ukf.ctrv_fx(truth[None], 0.1)[0]
        f.Q = ukf.ctrv_process_noise(
            f.x[None], 0.1, np.array([nz.accel_std_mps2**2]), np.array([nz.yaw_accel_std_rps2**2])
        )[0]
        f.predict(dt=0.1)
        bank.predict(0.1)
        if k % 4 == 3:
            continue  # a missed detection: predict only
        z = np.r_[
            truth[:2] + rng.normal(0, 0.3, 2), ukf.wrap(np.array(truth[3] + rng.normal(0, 0.1)))
        ]
        f.update(z, R=np.diag([nz.meas_pos_std_m**2] * 2 + [nz.meas_yaw_std_rad**2]))
        f.x[3] = ukf.wrap(np.array(f.x[3]))
        flips = bank.update(
            np.array([0]), z[None, :2], z[None, 2], np.full((1, 3), 2.0), np.zeros(1)
        )
        assert flips == 0
        np.testing.assert_allclose(bank.xc[0], f.x, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(bank.Pc[0], f.P, rtol=1e-7, atol=1e-9)
    # the views the tracker reads follow the CTRV state
    assert bank.x[0, 2] == pytest.approx(f.x[2] * np.cos(f.x[3]))
    assert bank.h[0, 0] == pytest.approx(f.x[3]) and bank.h[0, 1] == pytest.approx(f.x[4])


def test_sigma_points_survive_a_covariance_that_rounding_made_indefinite() -> None:
    w = ukf.merwe_weights()
    x = np.zeros((2, 5))
    P = np.broadcast_to(np.eye(5), (2, 5, 5)).copy()
    P[1, 0, 1] = P[1, 1, 0] = 1.0 + 1e-9  # slightly indefinite
    sig = ukf.sigma_points(x, P, w)
    assert np.isfinite(sig).all()
    np.testing.assert_allclose(sig[0], ukf.sigma_points(x[:1], P[:1], w)[0])
