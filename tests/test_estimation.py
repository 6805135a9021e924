"""Target filter (constant velocity), covariance intersection, shared covariances (issue 7)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.estimation import (
    FilteredTarget,
    FilterParams,
    covariance_intersection,
    cv_predict,
    kf_update_position,
    pack_cov,
    unpack_cov,
)
from protocol.codec import decode, encode
from protocol.messages import TargetShare, TargetState


def spd(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(4, 4)) * scale
    return a @ a.T + 0.1 * np.eye(4)


def test_predict_and_update_equal_the_textbook_matrices() -> None:
    """The block-wise predict and the Joseph update are F P F' + Q and the usual Kalman update."""
    rng = np.random.default_rng(0)
    x, P, dt, q, sig = rng.normal(size=4), spd(rng), 0.37, 0.05, 2.5
    F = np.block([[np.eye(2), dt * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
    Q = q * np.block([[dt**3 / 3 * np.eye(2), dt**2 / 2 * np.eye(2)], [dt**2 / 2 * np.eye(2), dt * np.eye(2)]])
    xp, Pp = cv_predict(x, P, np.array(dt), q)
    assert np.allclose(xp, F @ x) and np.allclose(Pp, F @ P @ F.T + Q)
    H, Rm, z = np.hstack([np.eye(2), np.zeros((2, 2))]), sig**2 * np.eye(2), rng.normal(size=2)
    K = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + Rm)
    xu, Pu, d2 = kf_update_position(xp, Pp, z, sig)
    assert np.allclose(xu, xp + K @ (z - H @ xp)) and np.allclose(Pu, (np.eye(4) - K @ H) @ Pp)
    assert d2 == pytest.approx(float((z - H @ xp) @ np.linalg.inv(H @ Pp @ H.T + Rm) @ (z - H @ xp)))


def test_batched_calls_equal_one_by_one() -> None:
    rng = np.random.default_rng(1)
    xs, Ps = rng.normal(size=(5, 3, 4)), np.array([[spd(rng) for _ in range(3)] for _ in range(5)])
    x2, P2 = rng.normal(size=(5, 3, 4)), np.array([[spd(rng) for _ in range(3)] for _ in range(5)])
    bx, bP, _ = covariance_intersection(xs, Ps, x2, P2)
    for a in range(5):
        for b in range(3):
            ox, oP, _ = covariance_intersection(xs[a, b], Ps[a, b], x2[a, b], P2[a, b])
            assert np.allclose(bx[a, b], ox) and np.allclose(bP[a, b], oP)


def test_covariance_intersection_does_not_count_the_same_information_twice() -> None:
    """Fusing an estimate with itself (what a peer echoing our share amounts to) returns it unchanged;
    a Kalman update would halve the covariance and grow overconfident."""
    rng = np.random.default_rng(2)
    x, P = rng.normal(size=4), spd(rng)
    xf, Pf, _ = covariance_intersection(x, P, x, P)
    assert np.allclose(xf, x) and np.allclose(Pf, P)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.05, 20.0))
def test_covariance_intersection_is_consistent_for_any_correlation(seed: int, scale: float) -> None:
    """For two estimates whose errors are correlated in any way, the CI covariance bounds the true
    error covariance of the fused estimate (checked exactly on the joint covariance)."""
    rng = np.random.default_rng(seed)
    J = spd(rng, scale) if rng.random() < 0.5 else None
    A = rng.normal(size=(8, 8))
    joint = A @ A.T + 1e-3 * np.eye(8)  # errors of (x1, x2), arbitrarily correlated
    if J is not None:
        joint[:4, :4] += J
    P1, P2 = joint[:4, :4], joint[4:, 4:]
    _, Pf, w = covariance_intersection(np.zeros(4), P1, np.zeros(4), P2)
    I1, I2 = np.linalg.inv(P1), np.linalg.inv(P2)
    G = np.hstack([w * Pf @ I1, (1 - w) * Pf @ I2])  # fused error = G [e1; e2]
    true = G @ joint @ G.T
    assert np.min(np.linalg.eigvalsh(Pf - true)) >= -1e-9 * np.max(np.abs(Pf))


def test_covariance_travels_in_a_share_and_bad_ones_are_refused() -> None:
    rng = np.random.default_rng(3)
    P = spd(rng)
    ts = TargetState(1.0, 10.0, -5.0, 2.0, 0.3, 2, pack_cov(P))
    back = decode(encode(TargetShare(2, 7, 1.0, ts), 20)).body.target
    assert np.allclose(unpack_cov(back.cov), P)
    assert unpack_cov(()) is None and unpack_cov((1.0,) * 9) is None
    bad = list(pack_cov(P))
    bad[0] = -1.0  # not positive definite
    assert unpack_cov(tuple(bad)) is None
    f = FilteredTarget(1, FilterParams(model="cv"))
    assert not f.put_shared(TargetState(1.0, 0.0, 0.0, 0.0, 0.0, 2, tuple(bad)))
    assert f.shares_rejected == 1 and f.track is None  # refused, nothing adopted


def noisy_track(f: FilteredTarget, rng: np.random.Generator, t0: float, t1: float, v: tuple[float, float],
                sigma: float, hide: tuple[float, float] = (0.0, 0.0)) -> list[tuple[float, float, float]]:
    """Feed 10 Hz measurements of a target at constant velocity v; (t, error, sigma) every 1 s."""
    out = []
    for k in range(int(round((t1 - t0) * 10))):
        t = t0 + 0.1 * k
        x, y = v[0] * t, v[1] * t
        if not hide[0] <= t < hide[1]:
            f.put_own(TargetState(t, x + sigma * rng.normal(), y + sigma * rng.normal(), math.hypot(*v), math.atan2(v[1], v[0]), 1))
        if k % 10 == 0:
            est, _, _ = f.select(t, 0.5)
            assert est is not None
            out.append((t, math.hypot(est.x - x, est.y - y), f.sigma(t)))
    return out


def test_filter_averages_noise_and_rides_through_an_occlusion_with_growing_uncertainty() -> None:
    rng = np.random.default_rng(4)
    f = FilteredTarget(1, FilterParams(model="cv", accel_psd=0.02, sigma_pos=6.0))
    rows = noisy_track(f, rng, 0.0, 160.0, (2.0, 0.5), 6.0, hide=(100.0, 130.0))
    settled = [e for t, e, _ in rows if 40 <= t < 100]
    assert max(settled) < 4.0  # raw measurements are off by ~8.5 m (6 m per axis) on average
    hidden = [(e, s) for t, e, s in rows if 100 <= t < 130]
    sigmas = [s for _, s in hidden]
    assert all(b > a for a, b in zip(sigmas, sigmas[1:]))  # the uncertainty grows while nothing arrives
    assert all(e < 3.0 * s + 1.0 for e, s in hidden)  # ... and covers the error
    assert max(e for e, _ in hidden) < 10.0  # the velocity estimate carries the track for 30 s
    after = [e for t, e, _ in rows if t >= 140]
    assert max(after) < 4.0  # re-acquired


def test_a_share_refreshes_a_peer_that_sees_nothing() -> None:
    rng = np.random.default_rng(5)
    seer, blind = FilteredTarget(1, FilterParams(model="cv")), FilteredTarget(2, FilterParams(model="cv"))
    noisy_track(seer, rng, 0.0, 50.0, (1.0, 0.0), 1.0)
    share = seer.share(50.0)
    assert share is not None and len(share.cov) == 10
    assert blind.put_shared(share)
    est, source, age = blind.select(50.1, 0.5)
    assert est is not None and source == "shared" and age == pytest.approx(0.1)
    assert abs(est.x - 50.1) < 1.0 and blind.sigma(50.1) == pytest.approx(seer.sigma(50.1), rel=0.05)
