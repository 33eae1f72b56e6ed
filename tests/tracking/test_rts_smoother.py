"""The RTS smoother over a finished track equals filterpy's, and beats the filter."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from trackhelpers import NS, det, frame, run

from tracking import TrackingError
from tracking.config import TrackerConfig
from tracking.kalman import CV_H
from tracking.smoother import smooth_track
from tracking.types import AgentClass, Track, TrackStatus


def _noisy_walk(seed: int, n: int = 80) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    truth = np.stack([3.0 * t, 0.2 * t**2], axis=1)
    z = truth + rng.normal(0.0, 0.3, truth.shape)
    return t, truth, z


def test_smoothed_track_equals_filterpy_rts() -> None:
    cfg = TrackerConfig(confirm_hits=1)
    t, _, z = _noisy_walk(0)
    miss = {10, 11, 40}  # coasted steps inside the track
    frames = [
        frame(ti, [] if k in miss else [det(ti, *zi)])
        for k, (ti, zi) in enumerate(zip(t, z, strict=True))
    ]
    (tr,) = run(frames, cfg).finish()
    sm = smooth_track(tr, cfg)
    nz = cfg.noise[AgentClass.VEHICLE]
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x = np.array([z[0, 0], z[0, 1], 0.0, 0.0])
    kf.P = np.diag([nz.meas_pos_std_m**2] * 2 + [nz.init_speed_std_mps**2] * 2)
    kf.H, kf.R = CV_H, np.eye(2) * nz.meas_pos_std_m**2
    F = np.eye(4)
    F[0, 2] = F[1, 3] = 0.1
    Q = Q_discrete_white_noise(2, 0.1, nz.accel_std_mps2**2, block_size=2, order_by_dim=False)
    Xs, Ps = [kf.x.copy()], [kf.P.copy()]
    for k in range(1, len(t)):
        kf.predict(F=F, Q=Q)
        if k not in miss:
            kf.update(z[k])
        Xs.append(kf.x.copy())
        Ps.append(kf.P.copy())
    Xs_a, Ps_a = np.array(Xs), np.array(Ps)
    filt = np.array([(s.x_m, s.y_m, s.vx_mps, s.vy_mps) for s in tr.states])
    np.testing.assert_allclose(filt, Xs_a, rtol=1e-8, atol=1e-8)
    xs, _, _, _ = kf.rts_smoother(Xs_a, Ps_a, Fs=[F] * len(t), Qs=[Q] * len(t))
    got = np.array([(s.x_m, s.y_m, s.vx_mps, s.vy_mps) for s in sm.states])
    np.testing.assert_allclose(got, xs, rtol=1e-8, atol=1e-8)
    assert [s.t_ns for s in sm.states] == [s.t_ns for s in tr.states]


def test_smoothing_reduces_position_error() -> None:
    cfg = TrackerConfig(confirm_hits=1)
    t, truth, z = _noisy_walk(1, 120)
    (tr,) = run([frame(ti, [det(ti, *zi)]) for ti, zi in zip(t, z, strict=True)], cfg).finish()
    sm = smooth_track(tr, cfg)

    def rmse(track: Track) -> float:
        xy = np.array([(s.x_m, s.y_m) for s in track.states])
        return float(np.sqrt(np.mean(np.sum((xy - truth) ** 2, axis=1))))

    assert rmse(sm) < 0.75 * rmse(tr)
    assert rmse(sm) < 0.2


def test_smoother_rejects_bad_tracks() -> None:
    (tr,) = run(
        [frame(k * 0.1, [det(k * 0.1, 0.0, 0.0)]) for k in range(5)], TrackerConfig(confirm_hits=1)
    ).finish()
    backwards = Track(tr.track_id, tr.agent_class, TrackStatus.DELETED, tr.states[::-1])
    with pytest.raises(TrackingError):
        smooth_track(backwards)
    no_noise = TrackerConfig(noise={})
    with pytest.raises(TrackingError):
        smooth_track(tr, no_noise)
    one = Track(tr.track_id, tr.agent_class, TrackStatus.DELETED, tr.states[:1])
    assert smooth_track(one) is one
    assert round(0.4 * NS) == tr.states[-1].t_ns


def test_rts_smooth_equals_filterpy_bit_for_bit() -> None:
    """The batched smoother (fast path) gives exactly filterpy's ``rts_smoother`` numbers."""
    from filterpy.kalman import rts_smoother

    from tracking.kalman import cv_process_noise, cv_transition
    from tracking.smoother import rts_smooth

    rng = np.random.default_rng(3)
    for n in (2, 3, 40):
        a = rng.normal(size=(n, 4, 4))
        P = a @ np.swapaxes(a, 1, 2) + 0.01 * np.eye(4)
        x = rng.normal(size=(n, 4)) * 10
        dt = rng.uniform(0.05, 0.6, size=n)
        F, Q = cv_transition(dt), cv_process_noise(dt, np.full(n, 4.0))
        xs, Ps, _, _ = rts_smoother(x, P, F, Q)
        got_x, got_P = rts_smooth(x, P, F, Q)
        assert np.array_equal(got_x, xs) and np.array_equal(got_P, Ps)


def test_smooth_track_equals_the_filterpy_and_replace_reference() -> None:
    """smooth_track (batched smoother, states built directly) equals filterpy's smoother and
    ``dataclasses.replace`` of each state, also for states without ``state_cov``."""
    import dataclasses

    from filterpy.kalman import rts_smoother

    from tracking.kalman import cv_process_noise, cv_transition

    cfg = TrackerConfig(confirm_hits=1)
    t, _, z = _noisy_walk(2, 50)
    (tr,) = run([frame(ti, [det(ti, *zi)]) for ti, zi in zip(t, z, strict=True)], cfg).finish()
    skew = np.zeros(16)
    skew[1] = 1e-9  # P[0, 1] != P[1, 0]: which entry goes where shows
    bare = [
        dataclasses.replace(s, state_cov=() if k % 7 == 3 else tuple(s.state_cov + skew))
        for k, s in enumerate(tr.states)
    ]
    tr = Track(tr.track_id, tr.agent_class, tr.status, tuple(bare))
    n = len(tr.states)
    Xs = np.array([(s.x_m, s.y_m, s.vx_mps, s.vy_mps) for s in tr.states])
    Ps = np.zeros((n, 4, 4))
    for k, s in enumerate(tr.states):
        if s.state_cov:
            Ps[k] = np.reshape(s.state_cov, (4, 4))
        else:
            Ps[k, 0, 0], Ps[k, 0, 1], Ps[k, 1, 1] = s.position_cov_m2
            Ps[k, 1, 0] = Ps[k, 0, 1]
    dt = np.diff([s.t_ns for s in tr.states]) * 1e-9
    dt = np.append(dt, dt[-1])
    accel = cfg.noise[AgentClass.VEHICLE].accel_std_mps2 ** 2
    xs, Pss, _, _ = rts_smoother(Xs, Ps, cv_transition(dt), cv_process_noise(dt, np.full(n, accel)))
    ref = [
        dataclasses.replace(
            s,
            x_m=x[0],
            y_m=x[1],
            vx_mps=x[2],
            vy_mps=x[3],
            position_cov_m2=(float(P[0, 0]), float(P[0, 1]), float(P[1, 1])),
            state_cov=tuple(P.ravel().tolist()),
        )
        for s, x, P in zip(tr.states, xs.tolist(), Pss, strict=True)
    ]
    sm = smooth_track(tr)
    assert sm.states == tuple(ref) and sm.track_id == tr.track_id and sm.status == tr.status
    assert all(type(v) is float for s in sm.states for v in (s.x_m, *s.state_cov))
