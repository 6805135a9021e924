"""Target filter (constant velocity), covariance intersection, shared covariances (issue 7)."""
from __future__ import annotations

from dataclasses import replace
import math
from pathlib import Path
from typing import Any, Callable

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
from agents.estimation import imm, single
from agents.estimation.update import fuse_share, own_update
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


# ---- turn models (issue 17): ct, imm


def turning_track(f: FilteredTarget, seed: int, hide: tuple[float, float] = (0.0, 0.0), t_end: float = 75.0,
                  noise: bool = True) -> dict[str, list[float]]:
    """10 Hz measurements (S5's noise: 6 m, 1 m/s, 0.07 rad) of a 2.5 m/s target going east, turning right at
    1.5 deg/s from 30 to 70 s (S5's canopy-C manoeuvre); per tick: the error [m] and the CT mode probability."""
    rng = np.random.default_rng(seed)
    x = y = h = 0.0
    v, dt = 2.5, 0.1
    out: dict[str, list[float]] = {"t": [], "err": [], "mu_ct": []}
    for k in range(int(round(t_end / dt))):
        t = k * dt
        n = rng.standard_normal(4) * (1.0 if noise else 0.0)
        if not hide[0] <= t < hide[1]:
            f.put_own(TargetState(t, x + 6 * n[0], y + 6 * n[1], max(0.0, v + n[2]), h + 0.07 * n[3], 1))
        est, _, _ = f.select(t, 0.5)
        assert est is not None
        out["t"].append(t)
        out["err"].append(math.hypot(est.x - x, est.y - y))
        out["mu_ct"].append(f.mode_probabilities[-1])
        w = -math.radians(1.5) if 30.0 <= t < 70.0 else 0.0
        x, y, h = x + v * math.cos(h) * dt, y + v * math.sin(h) * dt, h + w * dt
    return out


def test_ct_predict_equals_stone_soups_constant_turn_model() -> None:
    """Mean, Jacobian and noise of our coordinated turn against Stone Soup's ConstantTurn (the field's library)."""
    import datetime

    from stonesoup.models.transition.nonlinear import ConstantTurn
    from stonesoup.types.state import State

    from agents.estimation.ct import ct_predict

    rng = np.random.default_rng(11)
    order = [0, 2, 1, 3, 4]  # ours [x, y, vx, vy, w] <-> Stone Soup's [x, vx, y, vy, w]
    # (not at omega ~ 0: there Stone Soup's finite-difference Jacobian is off, by 0.19 at omega = 1e-7, dt = 0.1;
    # the series branch is checked against the turn terms' limit below)
    for w, dt in [(0.1, 0.5), (-0.03, 2.0), (0.003, 0.1), (-0.002, 30.0), (0.4, 7.0)]:
        x = np.array([rng.normal(0, 50), rng.normal(0, 50), rng.normal(0, 3), rng.normal(0, 3), w])
        a = rng.normal(size=(5, 5))
        P = a @ a.T + 0.1 * np.eye(5)
        q, q_w = 0.02, 1e-5
        m = ConstantTurn(linear_noise_coeffs=np.array([q, q]), turn_noise_coeff=q_w)
        ti = datetime.timedelta(seconds=dt)
        s = State(x[order][:, None])
        mean = np.asarray(m.function(s, time_interval=ti, noise=False), float).ravel()[order]
        J = np.asarray(m.jacobian(s, time_interval=ti), float)[np.ix_(order, order)]
        Q = np.asarray(m.covar(time_interval=ti), float)[np.ix_(order, order)]
        xp, Pp = ct_predict(x, P, np.array(dt), q, q_w)
        assert np.allclose(xp, mean, atol=1e-9)
        # Stone Soup's Jacobian is a finite difference (its d px / d px is 0.9999994): agreement to ~1e-4
        assert np.allclose(Pp, J @ P @ J.T + Q, rtol=1e-4, atol=1e-4 * np.abs(Pp).max())


def test_ct_predict_is_continuous_through_zero_turn_rate() -> None:
    """Either side of the series switch (|omega dt| = 1e-4) mean and covariance agree, and at omega = 0 the
    mean is the straight line, with d(position)/d(omega) = dt^2/2 (-vy, vx)."""
    from agents.estimation.ct import SMALL_TURN, ct_predict

    dt = 2.0
    P = np.eye(5)
    lo = ct_predict(np.array([1.0, 2.0, 3.0, -1.5, 0.99 * SMALL_TURN / dt]), P, np.array(dt), 0.02, 1e-5)
    hi = ct_predict(np.array([1.0, 2.0, 3.0, -1.5, 1.01 * SMALL_TURN / dt]), P, np.array(dt), 0.02, 1e-5)
    assert np.allclose(lo[0], hi[0], atol=1e-6) and np.allclose(lo[1], hi[1], atol=1e-6)
    x0, P0 = ct_predict(np.array([1.0, 2.0, 3.0, -1.5, 0.0]), np.diag([0, 0, 0, 0, 1.0]), np.array(dt), 0.0, 0.0)
    assert np.allclose(x0, [1.0 + 6.0, 2.0 - 3.0, 3.0, -1.5, 0.0])
    assert np.allclose(P0[:2, 4], [dt * dt / 2 * 1.5, dt * dt / 2 * 3.0])  # the turn rate's column of F


def beside_stone_soup(f: FilteredTarget, predictor: Any, steps: int, seed: int, speed: Callable[[float], float],
                      turn_deg: Callable[[float], float]) -> tuple[np.ndarray, np.ndarray]:
    """Feed our filter f and Stone Soup's Kalman `predictor` with its KalmanUpdater the same 10 Hz position
    measurements (6 m noise) of a target at speed(t) [m/s] turning at turn_deg(t) [deg/s]; Stone Soup's track starts
    from ours after the first. Returns Stone Soup's final state and covariance, in our order of the state."""
    import datetime

    from stonesoup.models.measurement.linear import LinearGaussian
    from stonesoup.types.detection import Detection
    from stonesoup.types.hypothesis import SingleHypothesis
    from stonesoup.types.state import GaussianState
    from stonesoup.updater.kalman import KalmanUpdater

    order = [0, 2, 1, 3, 4][:f.p.dim]  # ours [x, y, vx, vy (, w)] <-> Stone Soup's [x, vx, y, vy (, w)]
    updater = KalmanUpdater(LinearGaussian(ndim_state=f.p.dim, mapping=(0, 2), noise_covar=np.eye(2) * f.p.sigma_pos ** 2))
    t0, rng = datetime.datetime(2026, 1, 1), np.random.default_rng(seed)
    x = y = h = 0.0
    state = None
    for k in range(steps):
        t = 0.1 * k
        z = (x + 6 * rng.normal(), y + 6 * rng.normal())
        f.put_own(TargetState(t, z[0], z[1], 2.5, 0.0, 1))
        when = t0 + datetime.timedelta(seconds=t)
        if state is None:
            assert f.track is not None
            state = GaussianState(f.track.x[0][order][:, None], f.track.P[0][np.ix_(order, order)], timestamp=when)
        else:
            pred = predictor.predict(state, timestamp=when)
            state = updater.update(SingleHypothesis(pred, Detection(np.array([[z[0]], [z[1]]]), timestamp=when,
                                                                    measurement_model=updater.measurement_model)))
        x, y, h = x + speed(t) * math.cos(h) * 0.1, y + speed(t) * math.sin(h) * 0.1, h + math.radians(turn_deg(t)) * 0.1
    assert state is not None
    return np.asarray(state.state_vector, float).ravel()[order], np.asarray(state.covar, float)[np.ix_(order, order)]


def test_ct_filter_equals_stone_soups_extended_kalman_filter_on_a_noisy_turn() -> None:
    """The whole ct filter (position updates, EKF prediction) against Stone Soup's EKF on the same measurements."""
    from stonesoup.models.transition.nonlinear import ConstantTurn
    from stonesoup.predictor.kalman import ExtendedKalmanPredictor

    p = FilterParams(model="ct", sigma_pos=6.0, measure_heading=False, gate=1e9)
    f = FilteredTarget(1, p)
    predictor = ExtendedKalmanPredictor(ConstantTurn(linear_noise_coeffs=np.array([p.mode_accel_psd] * 2),
                                                     turn_noise_coeff=p.turn_psd))
    theirs, theirs_P = beside_stone_soup(f, predictor, 400, 12, lambda t: 2.5, lambda t: -1.5)
    assert f.track is not None
    ours = f.track.x[0]
    assert np.allclose(ours, theirs, rtol=1e-5, atol=1e-4)  # (its finite-difference Jacobian: ~1e-6 relative)
    assert np.allclose(f.track.P[0], theirs_P, rtol=1e-3, atol=1e-7)
    assert abs(ours[4] + math.radians(1.5)) < math.radians(0.3)  # and both learnt the turn rate


def test_imm_carries_a_hidden_turn_that_cv_drives_straight_through() -> None:
    """Hidden 7 s into the turn for 27 s (S5's canopy C): the IMM's error stays a fraction of the CV filter's."""
    imm_err, cv_err = [], []
    for seed in range(4):
        for model, errs in (("imm", imm_err), ("cv", cv_err)):
            tr = turning_track(FilteredTarget(1, FilterParams(model=model, sigma_pos=6.0)), seed, hide=(37.0, 64.0))
            errs.append(max(e for t, e in zip(tr["t"], tr["err"]) if 37.0 <= t < 65.0))
    # measured (seeds 0-3): imm 5.5-10.9 m, cv 25.0-35.6 m
    assert max(imm_err) < 15.0 and min(cv_err) > 25.0
    assert np.mean(imm_err) < 0.4 * np.mean(cv_err)


def test_imm_mode_probability_switches_to_the_turn_and_back() -> None:
    """CT becomes the likelier mode within 4 s of the turn's start and CV again within 30 s of its end
    (measured, seeds 0-5: 0.1-2.8 s and 15-22 s); a straight stretch before the turn leans CV."""
    for seed in range(6):
        tr = turning_track(FilteredTarget(1, FilterParams(model="imm", sigma_pos=6.0)), seed, t_end=110.0)
        t, mu = np.array(tr["t"]), np.array(tr["mu_ct"])
        on = t[(t >= 30.0) & (mu > 0.5)]
        assert on.size and on[0] - 30.0 <= 4.0, seed
        off = t[(t >= 70.0) & (mu < 0.5)]
        assert off.size and off[0] - 70.0 <= 30.0, seed
        assert np.mean(mu[(t >= 15.0) & (t < 30.0)]) < 0.5, seed  # straight: CV


def test_a_high_speed_reading_does_not_pull_the_heading_harder() -> None:
    """The sensor's speed and heading errors are independent, so how far a heading reading turns the track must not
    depend on the speed read with it. Fed as a Cartesian velocity (speed x direction), a reading 2 sigma fast pulled
    1.8 times as hard on the turn rate (S5 seed 13 before canopy A: the turn mode 0.49 -> 0.82 on one reading)."""
    from agents.estimation import imm

    p = FilterParams(model="imm", sigma_pos=6.0)
    tr = imm.predict(imm.start(np.zeros(2), np.array(2.5), np.array(0.0), p), np.array(0.1), p)
    slow, fast = (imm.update_velocity(tr, np.array(speed), np.array(-0.185), p) for speed in (2.5, 4.5))  # 2.6 sigma
    pull = fast.x[1, 4] - tr.x[1, 4], slow.x[1, 4] - tr.x[1, 4]
    assert pull[1] < 0 and pull[0] == pytest.approx(pull[1], rel=1e-6)  # measured before: 1.80 times
    assert fast.mu == pytest.approx(slow.mu, abs=1e-6)


def test_a_parked_target_stays_parked_although_its_speed_readings_average_0_4_mps() -> None:
    """The sensor clips its noisy speed at 0, so a parked target reads 0.4 m/s on average (sigma 1 m/s). Taken at
    face value that reading made the imm's track drive off at 0.3 m/s along its own heading, 3.0 m from the target
    after a minute (mean of 10 seeds; S4's first 200 s, estimate error mean 0.88 m over the run). The update expects
    the clipped mean, so the track stays put. Measured, 10 seeds: speed at most 0.022 m/s, position error mean
    0.43 m, worst 0.76 m (before: 0.30 m/s, 2.98 m, 3.79 m)."""
    speeds, errs = [], []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        f = FilteredTarget(1, FilterParams(model="imm", sigma_pos=6.0))
        for k in range(600):  # 60 s at the sensor's 10 Hz
            n = rng.standard_normal(4)
            f.put_own(TargetState(0.1 * k, 6 * n[0], 6 * n[1], max(0.0, n[2]), 0.07 * n[3], 1))
        est, _, _ = f.select(60.0, 0.5)
        assert est is not None
        speeds.append(est.speed)
        errs.append(math.hypot(est.x, est.y))
    assert max(speeds) < 0.1 and np.mean(errs) < 1.0 and max(errs) < 1.5, (speeds, errs)


def test_an_imm_share_carries_its_modes_and_a_malformed_one_is_refused() -> None:
    seer, blind = FilteredTarget(1, FilterParams(model="imm", sigma_pos=6.0)), FilteredTarget(2, FilterParams(model="imm"))
    turning_track(seer, 3, t_end=45.0)
    share = seer.share(45.0)
    assert share is not None and len(share.cov) == 15 and len(share.modes) == 2 and len(share.mode_states) == 40
    back = decode(encode(TargetShare(1, 450, 45.0, share), 450)).body.target
    assert back == share  # turn rate, modes and per-mode states survive the wire
    assert share.turn_rate < -0.01  # it knows the target turns right (-1.5 deg/s = -0.026 rad/s)
    assert blind.put_shared(back)
    assert blind.mode_probabilities == pytest.approx(share.modes)  # adopted: it had no track
    est, _, _ = blind.select(45.0, 0.5)
    assert est is not None and est.turn_rate == pytest.approx(share.turn_rate, abs=1e-9)
    bad = replace(share, mode_states=share.mode_states[:-1])
    assert not FilteredTarget(3, FilterParams(model="imm")).put_shared(bad)
    worse = list(share.mode_states)
    worse[5] = -1.0  # a mode covariance that is not positive definite
    fresh = FilteredTarget(3, FilterParams(model="imm"))
    assert not fresh.put_shared(replace(share, mode_states=tuple(worse))) and fresh.track is None
    with pytest.raises(Exception, match="out_of_range"):
        decode(encode(TargetShare(1, 450, 45.0, replace(share, modes=(1.5, -0.5))), 450))


def test_over_noise_seeds_imm_beats_cv_under_every_s5_canopy() -> None:
    """One filter fed S5's true target track (100-530 s) with S5's sensor noise, 6 seeds, blind under the three
    canopies: the worst estimate error of each canopy (to 1 s after it), mean over seeds. One seed of the full
    run can favour cv (S5's own seed at canopy A: 3.8 against 4.5 m); over seeds imm is ahead everywhere.
    Measured (`pytest -s -k over_noise_seeds`): mean / worst, cv A 10.0 / 11.9, B 10.1 / 12.3, C 36.3 / 46.3 m;
    imm A 8.3 / 12.7, B 6.2 / 8.2, C 9.0 / 15.8 m."""
    from standoff.batch import target_track
    from configs.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "configs" / "s5_dual_occlusion.toml")
    T, dt = target_track(sc), sc.dt
    spans = {"A": (164.05, 196.0), "B": (402.95, 438.95), "C": (485.95, 514.1)}  # S5's blind_tracking spans

    def worst(model: str, seed: int) -> dict[str, float]:
        rng = np.random.default_rng(seed)
        f = FilteredTarget(1, FilterParams(model=model, sigma_pos=6.0))
        out = dict.fromkeys(spans, 0.0)
        for k in range(int(100 / dt), int(530 / dt), 2):  # the sensor's 10 Hz
            t, n = k * dt, rng.standard_normal(4)
            if not any(a <= t < b for a, b in spans.values()):
                f.put_own(TargetState(t, T[k, 0] + 6 * n[0], T[k, 1] + 6 * n[1], max(0.0, T[k, 3] + n[2]),
                                      T[k, 2] + 0.07 * n[3], 1))
            for s, (a, b) in spans.items():
                if a <= t < b + 1.0:
                    est, _, _ = f.select(t, 0.5)
                    assert est is not None
                    out[s] = max(out[s], math.hypot(est.x - T[k, 0], est.y - T[k, 1]))
        return out

    runs = {m: [worst(m, seed) for seed in range(6)] for m in ("cv", "imm")}
    mean = {m: {s: float(np.mean([r[s] for r in rs])) for s in spans} for m, rs in runs.items()}
    print({m: {s: (round(mean[m][s], 1), round(max(r[s] for r in runs[m]), 1)) for s in spans} for m in runs})
    assert all(mean["imm"][s] < mean["cv"][s] for s in spans)
    assert mean["imm"]["C"] < 15.0 < 25.0 < mean["cv"]["C"]


def random_track(rng: np.random.Generator, p: FilterParams, turn: float) -> imm.Track:
    """A track of p's shape with random modes, states (turn rate `turn` in every mode of a 5-state) and covariances."""
    M, n = len(p.modes), p.dim
    mu = rng.dirichlet(np.ones(M))
    x = rng.normal(0.0, 20.0, size=(M, n))
    x[:, 2:4] = rng.normal(0.0, 3.0, size=(M, 2))
    if n == 5:
        x[:, 4] = turn
    A = rng.normal(size=(M, n, n))
    return imm.Track(mu, x, A @ np.swapaxes(A, -1, -2) + 0.5 * np.eye(n))


def assert_tracks_close(a: imm.Track, b: imm.Track) -> None:
    for u, v in zip(a, b):
        assert np.shape(u) == np.shape(v) and np.allclose(u, v, rtol=1e-9, atol=1e-9), (u, v)


@pytest.mark.parametrize("model", ["cv", "ct", "imm"])
def test_the_agents_one_track_filter_computes_what_the_vectorised_one_does(model: str) -> None:
    """agents/estimation/single.py (the agent's path, on floats) against update.py over imm.py (the batch's, and the
    definitions) on random tracks: predictions over no time, a tick and a blind stretch, through zero and small turn
    rates; an own update near the track, far from it (a restart) and without a track; a share fused, adopted without
    a track, adopted outside the gate when our sensor is stale, refused when it is fresh."""
    p = FilterParams(model=model, sigma_pos=6.0)
    rng = np.random.default_rng(11)
    one = np.array(True)
    for trial in range(40):
        tr = random_track(rng, p, turn=(0.0, 1e-7, 0.02, -0.3)[trial % 4])
        for dt in (0.0, 0.05, 0.1, 3.0, 30.0):
            assert_tracks_close(single.predict(tr, dt, p), imm.predict(tr, np.array(dt), p))
        for got, want in zip(single.combine(tr), imm.combine(tr)):
            assert np.allclose(got, want, rtol=1e-9, atol=1e-9)
        xc = imm.combine(tr)[0]
        for z, t_f in (((xc[0] + 3.0, xc[1] - 2.0), 9.9), ((xc[0] + 900.0, xc[1]), 9.9), ((1.0, 2.0), -math.inf)):
            speed, heading = float(rng.uniform(0.0, 4.0)), float(rng.uniform(-3.0, 3.0))
            got = single.own_update(tr, t_f, 10.0, z, speed, heading, p)
            want = own_update(tr, np.array(t_f), one, 10.0, np.array(z), np.array(speed), np.array(heading), p)
            assert_tracks_close(got[0], want[0])
            assert got[1] == float(want[1]) and got[2] == bool(want[2])
        near = random_track(rng, p, turn=0.01)._replace(x=tr.x + rng.normal(0.0, 0.5, size=tr.x.shape))
        far = near._replace(x=near.x + np.array([500.0, 0.0, 0.0, 0.0, 0.0][:p.dim]))
        for share, t_f, last_own in ((near, 9.9, 9.9), (near, -math.inf, -math.inf), (far, 9.9, 5.0), (far, 9.9, 9.9)):
            got = single.fuse_share(tr, t_f, last_own, share, 10.0, p)
            want = fuse_share(tr, np.array(t_f), np.array(last_own), share, np.array(10.0), one, p)
            assert got[2] == bool(want[2]) and got[1] == float(want[1])
            assert_tracks_close(got[0], want[0])
    # A mode held at probability 0 whose likelihood is the larger by far: weighed in logs, not 0/0 (nan) as before
    for reweight in (imm._reweight, lambda mu, ll: single._reweight(mu, list(ll))):
        assert np.array_equal(reweight(np.array([1.0, 0.0]), np.array([-2000.0, 0.0])), [1.0, 0.0])


def test_cv_filter_equals_stone_soups_kalman_filter_on_a_noisy_track() -> None:
    """The cv filter (white-acceleration prediction, Joseph position update) against Stone Soup's Kalman filter on
    the same measurements of a target that speeds up and turns."""
    from stonesoup.models.transition.linear import CombinedLinearGaussianTransitionModel, ConstantVelocity
    from stonesoup.predictor.kalman import KalmanPredictor

    p = FilterParams(model="cv", sigma_pos=6.0, accel_psd=0.02, gate=1e9)
    f = FilteredTarget(1, p)
    predictor = KalmanPredictor(CombinedLinearGaussianTransitionModel([ConstantVelocity(p.accel_psd)] * 2))
    theirs, theirs_P = beside_stone_soup(f, predictor, 600, 13, lambda t: 2.0 + 0.1 * t, lambda t: 2.0 if t > 30.0 else 0.0)
    assert f.track is not None
    assert np.allclose(f.track.x[0], theirs, rtol=1e-9, atol=1e-9)
    assert np.allclose(f.track.P[0], theirs_P, rtol=1e-9, atol=1e-12)


def test_covariance_intersection_equals_stone_soups_at_the_weight_it_chooses() -> None:
    """Our fusion is Stone Soup's CovarianceIntersection (what its ChernoffUpdater applies to Gaussians) at our
    closed-form weight (Franken & Hupper's improved fast CI), for the 4-state of cv and the 5-state of ct and imm."""
    from stonesoup.mixturereducer.gaussianmixture import CovarianceIntersection
    from stonesoup.types.state import GaussianState

    rng = np.random.default_rng(14)
    for n in (4, 5, 4, 5, 5):
        A, B = rng.normal(size=(n, n)), rng.normal(size=(n, n)) * rng.uniform(0.2, 5.0)
        P1, P2 = A @ A.T + 0.1 * np.eye(n), B @ B.T + 0.1 * np.eye(n)
        x1, x2 = rng.normal(0, 10, n), rng.normal(0, 10, n)
        x, P, w = covariance_intersection(x1, P1, x2, P2)
        ss = CovarianceIntersection.merge_components(GaussianState(x1[:, None], P1), GaussianState(x2[:, None], P2),
                                                     weights=[float(w), 1.0 - float(w)])
        assert np.allclose(x, np.asarray(ss.state_vector, float).ravel(), rtol=1e-9, atol=1e-9)
        assert np.allclose(P, np.asarray(ss.covar, float), rtol=1e-9, atol=1e-12)
        assert 0.0 < w < 1.0


def test_imm_equals_an_imm_assembled_from_stone_soups_mode_filters() -> None:
    """Stone Soup 1.9 has no IMM, so the test assembles one (Blom & Bar-Shalom) around its filters: the chain's
    transition matrix from the generator's matrix exponential, the mixing by hand, each mode predicted by Stone
    Soup (the EKF on its ConstantTurn; its Kalman predictor on constant velocity with the turn rate reset to the
    prior), its innovation from Stone Soup's measurement prediction, the modes reweighted by those likelihoods.
    Against our imm (position updates only) on a target that turns one way and then the other: the mode
    probabilities and each mode's state. (Always turning: Stone Soup's finite-difference Jacobian is off near
    omega = 0, see test_ct_predict_equals_stone_soups_constant_turn_model.)"""
    import datetime

    from scipy.linalg import expm
    from scipy.stats import multivariate_normal
    from stonesoup.base import Property
    from stonesoup.models.measurement.linear import LinearGaussian
    from stonesoup.models.transition.linear import (CombinedLinearGaussianTransitionModel, ConstantVelocity,
                                                    LinearGaussianTransitionModel)
    from stonesoup.models.transition.nonlinear import ConstantTurn
    from stonesoup.predictor.kalman import ExtendedKalmanPredictor, KalmanPredictor
    from stonesoup.types.detection import Detection
    from stonesoup.types.hypothesis import SingleHypothesis
    from stonesoup.types.state import GaussianState
    from stonesoup.updater.kalman import KalmanUpdater

    class TurnRateToPrior(LinearGaussianTransitionModel):
        """omega' = 0 with variance sigma^2: the CV mode's turn rate on the IMM's 5-state."""
        sigma: float = Property(doc="[rad/s]")

        def matrix(self, **kwargs):  # type: ignore[no-untyped-def]
            return np.zeros((1, 1))

        def covar(self, **kwargs):  # type: ignore[no-untyped-def]
            return np.array([[self.sigma ** 2]])

    p = FilterParams(model="imm", sigma_pos=6.0, measure_heading=False, gate=1e9)
    f = FilteredTarget(1, p)
    order = [0, 2, 1, 3, 4]
    q = p.mode_accel_psd
    predictors = [KalmanPredictor(CombinedLinearGaussianTransitionModel(
                      [ConstantVelocity(q), ConstantVelocity(q), TurnRateToPrior(sigma=p.sigma_turn0)])),
                  ExtendedKalmanPredictor(ConstantTurn(linear_noise_coeffs=np.array([q, q]), turn_noise_coeff=p.turn_psd))]
    updater = KalmanUpdater(LinearGaussian(ndim_state=5, mapping=(0, 2), noise_covar=np.eye(2) * p.sigma_pos ** 2))
    a, b = 1.0 / p.sojourn_cv, 1.0 / p.sojourn_ct  # [1/s] cv -> ct, ct -> cv
    t0, rng, dt = datetime.datetime(2026, 1, 1), np.random.default_rng(15), 0.1
    Pi = expm(np.array([[-a, a], [b, -b]]) * dt)  # P(mode j after dt | mode i)
    x = y = h = 0.0
    mu = xs = Ps = None
    for k in range(500):
        t = dt * k
        z = np.array([x + 6 * rng.normal(), y + 6 * rng.normal()])
        f.put_own(TargetState(t, z[0], z[1], 2.5, 0.0, 1))
        when = t0 + datetime.timedelta(seconds=t)
        if mu is None:
            assert f.track is not None
            mu, xs, Ps = f.track.mu.copy(), [f.track.x[m][order] for m in range(2)], [f.track.P[m][np.ix_(order, order)] for m in range(2)]
        else:
            c = mu @ Pi
            new_x, new_P, lik = [], [], []
            for j in range(2):
                cond = mu * Pi[:, j] / c[j]  # mu_{i|j}
                x0 = cond[0] * xs[0] + cond[1] * xs[1]
                P0 = sum(cond[i] * (Ps[i] + np.outer(xs[i] - x0, xs[i] - x0)) for i in range(2))
                pred = predictors[j].predict(GaussianState(x0[:, None], P0, timestamp=when - datetime.timedelta(seconds=dt)),
                                             timestamp=when)
                mp = updater.predict_measurement(pred)
                lik.append(multivariate_normal.pdf(z, np.asarray(mp.state_vector, float).ravel(), np.asarray(mp.covar, float)))
                upd = updater.update(SingleHypothesis(pred, Detection(z[:, None], timestamp=when,
                                                                      measurement_model=updater.measurement_model),
                                                      measurement_prediction=mp))
                new_x.append(np.asarray(upd.state_vector, float).ravel())
                new_P.append(np.asarray(upd.covar, float))
            w = c * np.array(lik)
            mu, xs, Ps = w / w.sum(), new_x, new_P
        turn = -1.5 if t < 25.0 else 3.0  # [deg/s]
        x, y, h = x + 2.5 * math.cos(h) * dt, y + 2.5 * math.sin(h) * dt, h + math.radians(turn) * dt
    assert f.track is not None and mu is not None
    assert np.allclose(f.track.mu, mu, atol=2e-3), (f.track.mu, mu)
    for m in range(2):
        assert np.allclose(f.track.x[m], xs[m][order], rtol=1e-4, atol=1e-3), m  # (its finite-difference Jacobian)
        assert np.allclose(f.track.P[m], Ps[m][np.ix_(order, order)], rtol=1e-3, atol=1e-6), m
    assert f.track.x[1][4] == pytest.approx(math.radians(3.0), abs=math.radians(0.6))  # both learnt the new turn
