"""Storage of target states (own and shared) and the choice of the one guidance steers on."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from agents.geometry import dead_reckon
from agents.timing import age
from protocol.messages import SOURCE_NONE, SOURCE_OWN, SOURCE_PREDICTED, SOURCE_SHARED, TargetState, evolve


def predict_target(ts: TargetState, t: float) -> TargetState:
    """Constant-velocity prediction of a target state to time t [s] (SPEC: the Slave predicts by age)."""
    x, y = dead_reckon(ts.x, ts.y, ts.speed, ts.heading, age(t, ts.t))
    return evolve(ts, t=t, x=x, y=y)


@dataclass
class TargetStore:
    own: TargetState | None = None
    shared: dict[int, TargetState] = field(default_factory=dict)  # newest per sender

    def put_own(self, ts: TargetState) -> None:
        if self.own is None or ts.t >= self.own.t:
            self.own = ts

    def put_shared(self, ts: TargetState) -> None:
        cur = self.shared.get(ts.source)
        if cur is None or ts.t >= cur.t:
            self.shared[ts.source] = ts

    @property
    def newest_t(self) -> float:
        """Time stamp [s] of the newest target state held (own or shared; -inf: none)."""
        return max((s.t for s in [self.own, *self.shared.values()] if s is not None), default=-math.inf)

    def select(self, now: float, fresh: float, preferred_peer: int) -> tuple[TargetState | None, str, float]:
        """(state predicted to now, source label, age [s]) of the state to steer on.

        Order: own measurement if fresh; else the freshest shared state (the Master's on a
        tie); else the newest state of any kind, predicted forward ("predicted").
        """
        if self.own is not None and (a := age(now, self.own.t)) <= fresh:
            return predict_target(self.own, now), SOURCE_OWN, a
        if self.shared:
            best = max(self.shared.values(), key=lambda s: (s.t, s.source == preferred_peer))
            if (a := age(now, best.t)) <= fresh:
                return predict_target(best, now), SOURCE_SHARED, a
        candidates = [s for s in [self.own, *self.shared.values()] if s is not None]
        if not candidates:
            return None, SOURCE_NONE, math.inf
        newest = max(candidates, key=lambda s: s.t)
        return predict_target(newest, now), SOURCE_PREDICTED, age(now, newest.t)
