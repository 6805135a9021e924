"""One agent's target filter: own measurements by Kalman update, peers' shares by covariance intersection.

It offers the interface of agents/decision/targets.TargetStore (put_own, put_shared,
select), so the agent steers on either without knowing which. The state is kept at the
time of its newest information and predicted to "now" on demand; nothing is integrated
while nothing arrives, so an agent whose every peer is occluded keeps orbiting the
prediction while its uncertainty (position_sigma) grows. The updates are agents/estimation/single.py's,
the one-track twins of update.py's vectorised ones (numpy's per-call cost on one track, DESIGN.md).
"""
from __future__ import annotations

import math

import numpy as np

from agents.estimation import imm, single
from agents.estimation.cv import FilterParams, position_sigma
from agents.estimation.fusion import pack_cov, unpack_cov
from agents.estimation.update import share_state
from agents.geometry import Array
from agents.timing import age
from protocol.messages import SOURCE_NONE, SOURCE_OWN, SOURCE_PREDICTED, SOURCE_SHARED, TargetState


class FilteredTarget:
    def __init__(self, uav_id: int, params: FilterParams) -> None:
        self.uav_id = uav_id
        self.p = params
        self.track: imm.Track | None = None  # per-mode states at time self.t (one mode for cv and ct)
        self.t = -math.inf  # [s] time the state refers to
        self.last_own = -math.inf  # [s] newest own measurement fused
        self.last_shared = -math.inf  # [s] newest peer share fused
        self.restarts = 0  # own measurement outside the gate: the track restarted there
        self.shares_rejected = 0  # invalid covariance, or outside the gate while we see ourselves
        self._version = 0  # bumped on every change of (track, t)
        self._memo: tuple[tuple[float, int], tuple[imm.Track, Array, Array]] | None = None

    def _at(self, t: float) -> tuple[imm.Track, Array, Array]:
        """(the track predicted to t, its combined state, covariance)."""
        assert self.track is not None
        key = (t, self._version)
        if self._memo is None or self._memo[0] != key:  # select, sigma and share ask for the same time
            tr = single.predict(self.track, age(t, self.t), self.p)
            self._memo = (key, (tr, *single.combine(tr)))
        return self._memo[1]

    def _state(self) -> imm.Track:
        """The track for the pure updates (any placeholder while there is none: t = -inf marks it)."""
        return self.track if self.track is not None else imm.empty((), self.p)

    @property
    def mode_probabilities(self) -> tuple[float, ...]:
        """The newest mode probabilities (cv, ct) of an imm track; (1.0,) for a one-model filter, () before any."""
        return () if self.track is None else tuple(float(m) for m in self.track.mu)

    def put_own(self, ts: TargetState) -> None:
        if self.track is not None and ts.t < self.t:
            return  # older than what the filter holds: nothing to add
        self.track, self.t, restarted = single.own_update(self._state(), self.t, ts.t, (ts.x, ts.y), ts.speed,
                                                          ts.heading, self.p)
        self.restarts += int(restarted)
        self._version += 1
        self.last_own = max(self.last_own, ts.t)

    def put_shared(self, ts: TargetState) -> bool:
        """Fuse a peer's share; a share without covariance is a raw measurement (a peer without a filter)."""
        mu2 = np.array(ts.modes) if ts.modes else None
        if ts.mode_states and mu2 is not None:  # an imm peer: its modes one by one
            modes = _unpack_modes(ts.mode_states, len(ts.modes))
            if modes is None:
                self.shares_rejected += 1
                return False
            x2, P2 = modes
        elif ts.cov:
            P2 = unpack_cov(ts.cov)
            if P2 is None:
                self.shares_rejected += 1
                return False
            v = (ts.speed * math.cos(ts.heading), ts.speed * math.sin(ts.heading))
            x2 = np.array([ts.x, ts.y, *v, ts.turn_rate][:P2.shape[0]])
        else:
            start = imm.start(np.array([ts.x, ts.y]), np.array(ts.speed), np.array(ts.heading), self.p)
            x2, P2 = start.x[0], start.P[0]
        share = share_state(x2, P2, mu2, self.p)
        tr, t_f, used = single.fuse_share(self._state(), self.t, self.last_own, share, ts.t, self.p)
        if not used:
            self.shares_rejected += 1  # outside the gate while we see it ourselves: trust our sensor
            return False
        self.track, self.t = tr, t_f
        self._version += 1
        self.last_shared = max(self.last_shared, ts.t)
        return True

    def select(self, now: float, fresh: float, preferred_peer: int = 0) -> tuple[TargetState | None, str, float]:
        """(estimate predicted to now, source label, age of the newest information [s])."""
        if self.track is None:
            return None, SOURCE_NONE, math.inf
        _, x, _ = self._at(now)
        age_own, age_shared = age(now, self.last_own), age(now, self.last_shared)
        source = SOURCE_OWN if age_own <= fresh else SOURCE_SHARED if age_shared <= fresh else SOURCE_PREDICTED
        est = TargetState(now, float(x[0]), float(x[1]), float(math.hypot(x[2], x[3])),
                          float(math.atan2(x[3], x[2])), self.uav_id, turn_rate=float(imm.turn_rate(x)))
        return est, source, min(age_own, age_shared)

    @property
    def newest_t(self) -> float:
        """Time stamp [s] of the newest target information fused (own or shared; -inf: none)."""
        return max(self.last_own, self.last_shared)

    def sigma(self, now: float) -> float:
        """1-sigma position uncertainty of the estimate at now [m] (0 before any information)."""
        if self.track is None:
            return 0.0
        return float(position_sigma(self._at(now)[2]))

    def share(self, now: float) -> TargetState | None:
        """The estimate at now with its covariance (and an imm's mode probabilities), to send to the peers."""
        if self.track is None:
            return None
        tr, x, P = self._at(now)
        imm_track = len(self.p.modes) > 1
        modes = tuple(float(m) for m in tr.mu) if imm_track else ()
        states = tuple(v for m in range(len(modes)) for v in (*tr.x[m].tolist(), *pack_cov(tr.P[m]))) if imm_track else ()
        return TargetState(now, float(x[0]), float(x[1]), float(math.hypot(x[2], x[3])),
                           float(math.atan2(x[3], x[2])), self.uav_id, pack_cov(P), float(imm.turn_rate(x)), modes, states)


_N5 = 5  # a mode's state: [x, y, vx, vy, turn_rate]
_PER_MODE = _N5 + _N5 * (_N5 + 1) // 2  # ... and its covariance's upper triangle: 20 values a mode


def _unpack_modes(values: tuple[float, ...], M: int) -> tuple[Array, Array] | None:
    """Per-mode states (M, 5) and covariances (M, 5, 5) from a share's mode_states; None if malformed."""
    if M < 1 or len(values) != M * _PER_MODE:
        return None
    xs, Ps = [], []
    for m in range(M):
        chunk = values[_PER_MODE * m:_PER_MODE * (m + 1)]
        P = unpack_cov(chunk[_N5:])
        if P is None:
            return None
        xs.append(chunk[:_N5])
        Ps.append(P)
    return np.array(xs, dtype=float), np.array(Ps)
