"""One agent's target filter: own measurements by Kalman update, peers' shares by covariance intersection.

It offers the interface of agents/decision/targets.TargetStore (put_own, put_shared,
select), so the agent steers on either without knowing which. The state is kept at the
time of its newest information and predicted to "now" on demand; nothing is integrated
while nothing arrives, so an agent whose every peer is occluded keeps orbiting the
prediction while its uncertainty (position_sigma) grows.
"""
from __future__ import annotations

import math

import numpy as np

from agents.estimation.cv import FilterParams, cv_predict, initial_state, kf_update_position, position_sigma
from agents.estimation.fusion import covariance_intersection, pack_cov, unpack_cov
from agents.geometry import Array
from protocol.messages import SOURCE_NONE, SOURCE_OWN, SOURCE_PREDICTED, SOURCE_SHARED, TargetState


class FilteredTarget:
    def __init__(self, uav_id: int, params: FilterParams) -> None:
        self.uav_id = uav_id
        self.p = params
        self.x: Array | None = None  # (4,) [m, m/s] at time self.t
        self.P: Array | None = None  # (4, 4)
        self.t = -math.inf  # [s] time the state refers to
        self.last_own = -math.inf  # [s] newest own measurement fused
        self.last_shared = -math.inf  # [s] newest peer share fused
        self.restarts = 0  # own measurement outside the gate: the track restarted there
        self.shares_rejected = 0  # invalid covariance, or outside the gate while we see ourselves
        self._version = 0  # bumped on every change of (x, P, t)
        self._memo: tuple[tuple[float, int], tuple[Array, Array]] | None = None

    def _at(self, t: float) -> tuple[Array, Array]:
        assert self.x is not None and self.P is not None
        key = (t, self._version)
        if self._memo is None or self._memo[0] != key:  # select, sigma and share ask for the same time
            self._memo = (key, cv_predict(self.x, self.P, np.array(max(t - self.t, 0.0)), self.p.accel_psd))
        return self._memo[1]

    def put_own(self, ts: TargetState) -> None:
        z = np.array([ts.x, ts.y])
        if self.x is None:
            self.x, self.P = initial_state(z, ts.speed, ts.heading, self.p)
        else:
            if ts.t < self.t:
                return  # older than what the filter holds: nothing to add
            x, P = self._at(ts.t)
            xn, Pn, d2 = kf_update_position(x, P, z, self.p.sigma_pos)
            if float(d2) > self.p.gate:
                self.restarts += 1
                xn, Pn = initial_state(z, ts.speed, ts.heading, self.p)
            self.x, self.P = xn, Pn
        self.t = ts.t
        self._version += 1
        self.last_own = max(self.last_own, ts.t)

    def put_shared(self, ts: TargetState) -> bool:
        """Fuse a peer's share; a share without covariance is a raw measurement (a peer without a filter)."""
        if ts.cov:
            P2 = unpack_cov(ts.cov)
            if P2 is None:
                self.shares_rejected += 1
                return False
            x2 = np.array([ts.x, ts.y, ts.speed * math.cos(ts.heading), ts.speed * math.sin(ts.heading)])
        else:
            x2, P2 = initial_state(np.array([ts.x, ts.y]), ts.speed, ts.heading, self.p)
        tc = max(self.t, ts.t)
        x2, P2 = cv_predict(x2, P2, np.array(tc - ts.t), self.p.accel_psd)
        if self.x is None:
            self.x, self.P = x2, P2
        else:
            x1, P1 = self._at(tc)
            innov = x2[:2] - x1[:2]
            d2 = float(innov @ np.linalg.solve(P1[:2, :2] + P2[:2, :2], innov))
            if d2 > self.p.gate:
                if tc - self.last_own <= 1.0:
                    self.shares_rejected += 1  # we see it ourselves and the share disagrees: trust our sensor
                    return False
                self.x, self.P = x2, P2  # our own track is stale: take the peer's
            else:
                self.x, self.P, _ = covariance_intersection(x1, P1, x2, P2)
        self.t = tc
        self._version += 1
        self.last_shared = max(self.last_shared, ts.t)
        return True

    def select(self, now: float, fresh: float, preferred_peer: int = 0) -> tuple[TargetState | None, str, float]:
        """(estimate predicted to now, source label, age of the newest information [s])."""
        if self.x is None:
            return None, SOURCE_NONE, math.inf
        x, _ = self._at(now)
        age_own, age_shared = now - self.last_own, now - self.last_shared
        source = SOURCE_OWN if age_own <= fresh else SOURCE_SHARED if age_shared <= fresh else SOURCE_PREDICTED
        est = TargetState(now, float(x[0]), float(x[1]), float(math.hypot(x[2], x[3])),
                          float(math.atan2(x[3], x[2])), self.uav_id)
        return est, source, min(age_own, age_shared)

    def sigma(self, now: float) -> float:
        """1-sigma position uncertainty of the estimate at now [m] (0 before any information)."""
        if self.x is None:
            return 0.0
        return float(position_sigma(self._at(now)[1]))

    def share(self, now: float) -> TargetState | None:
        """The estimate at now with its covariance, to send to the peers."""
        if self.x is None:
            return None
        x, P = self._at(now)
        return TargetState(now, float(x[0]), float(x[1]), float(math.hypot(x[2], x[3])),
                           float(math.atan2(x[3], x[2])), self.uav_id, pack_cov(P))
