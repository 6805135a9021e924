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

from agents.estimation.cv import FilterParams, cv_predict, initial_state, position_sigma
from agents.estimation.fusion import pack_cov, unpack_cov
from agents.estimation.update import fuse_share, own_update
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

    def _state(self) -> tuple[Array, Array]:
        """The track for the pure updates (any placeholder while there is none: t = -inf marks it)."""
        return (self.x, self.P) if self.x is not None and self.P is not None else (np.zeros(4), np.eye(4))

    def put_own(self, ts: TargetState) -> None:
        if self.x is not None and ts.t < self.t:
            return  # older than what the filter holds: nothing to add
        x, P = self._state()
        self.x, self.P, t_f, restarted = own_update(x, P, np.array(self.t), np.array(True), ts.t, np.array([ts.x, ts.y]),
                                                    np.array(ts.speed), np.array(ts.heading), self.p)
        self.restarts += int(restarted)
        self.t = float(t_f)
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
        x, P = self._state()
        xn, Pn, t_f, used = fuse_share(x, P, np.array(self.t), np.array(self.last_own), x2, P2, np.array(ts.t),
                                       np.array(True), self.p)
        if not used:
            self.shares_rejected += 1  # outside the gate while we see it ourselves: trust our sensor
            return False
        self.x, self.P, self.t = xn, Pn, float(t_f)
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
