"""A run as arrays: what the runner (or a recording) yields and what the metrics read.

Row k holds the world at t_k (before integrating tick k) and what each agent decided on
tick k. Per-UAV arrays have shape (n, K), in the order of `uav_ids`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agents.geometry import range_and_los
from protocol.messages import MODES, ROLES, SOURCE_NONE, SOURCES, Command, Event, Status, Truth

ROLE_CODES = {r: i for i, r in enumerate(ROLES)}  # none 0, master 1, slave 2
MODE_CODES = {m: i for i, m in enumerate(MODES)}  # none 0, single 1, dual 2
SOURCE_CODES = {s: i for i, s in enumerate(SOURCES)}  # none 0, own 1, shared 2, predicted 3


@dataclass
class Trace:
    uav_ids: tuple[int, ...]
    t: np.ndarray  # (K,) [s]
    target: np.ndarray  # (K, 4) x [m], y [m], heading [rad], speed [m/s]
    pos: np.ndarray  # (n, K, 2) [m]
    heading: np.ndarray  # (n, K) [rad]
    speed: np.ndarray  # (n, K) [m/s]
    yaw_rate: np.ndarray  # (n, K) [rad/s] applied on the tick before
    visible: np.ndarray  # (n, K) bool, LOS clear
    cmd_speed: np.ndarray  # (n, K) [m/s]
    cmd_yaw_rate: np.ndarray  # (n, K) [rad/s]
    master: np.ndarray  # (n, K) int, Master each UAV holds (0 none)
    role: np.ndarray  # (n, K) ROLE_CODES
    mode: np.ndarray  # (n, K) MODE_CODES
    decision: np.ndarray  # (n, K) last D
    s_now: np.ndarray  # (n, K)
    source: np.ndarray  # (n, K) SOURCE_CODES
    target_age: np.ndarray  # (n, K) [s]
    estimate: np.ndarray | None = None  # (n, K, 2) [m] target position each agent steered on (nan: none)
    sigma: np.ndarray | None = None  # (n, K) [m] its 1-sigma uncertainty (0: raw measurements)
    timing: dict[str, np.ndarray] = field(default_factory=dict)  # TIMING_FIELDS -> (n, K) [s], each agent's timing health
    clock: str = "lockstep"  # how the run kept time: "lockstep" (and in-process) or "realtime"
    events: list[Event] = field(default_factory=list)  # the launcher's process events (deaths, respawns), in order
    counters: dict[int, dict[str, int]] = field(default_factory=dict)  # final counters per UAV
    rejected: dict[str, int] = field(default_factory=dict)  # "key: reason" -> payloads the recorder refused
    uav_wind: np.ndarray | None = None  # (n, K, 2) [m/s, world frame] the true wind at each UAV (0: still air)
    wind_estimate: np.ndarray | None = None  # (n, K, 2) [m/s, world frame] each agent's wind estimate (0: none)

    def range_and_los(self) -> tuple[np.ndarray, np.ndarray]:
        """True range r [m] and LOS angle theta [rad] of every UAV to the target, each (n, K)."""
        return range_and_los(self.pos, self.target[None, :, :2])


TIMING_FIELDS = ("period", "pose_age", "sensor_age", "tuple_age", "clock_offset")  # Status fields, [s]


class TraceBuilder:
    """Collects per-tick truth, commands and statuses into preallocated arrays."""

    def __init__(self, uav_ids: tuple[int, ...], ticks: int) -> None:
        n, K = len(uav_ids), ticks
        self.ids = uav_ids
        self.index = {u: i for i, u in enumerate(uav_ids)}
        self.k = 0
        f = lambda: np.full((n, K), np.nan)  # noqa: E731
        z = lambda: np.zeros((n, K), dtype=np.int64)  # noqa: E731
        self.tr = Trace(
            uav_ids=uav_ids, t=np.zeros(K), target=np.zeros((K, 4)), pos=np.zeros((n, K, 2)),
            heading=f(), speed=f(), yaw_rate=f(), visible=np.zeros((n, K), dtype=bool),
            cmd_speed=f(), cmd_yaw_rate=f(), master=z(), role=z(), mode=z(), decision=z(),
            s_now=z(), source=z(), target_age=np.full((n, K), np.inf),
            estimate=np.full((n, K, 2), np.nan), sigma=f(), timing={name: f() for name in TIMING_FIELDS},
            uav_wind=np.zeros((n, K, 2)), wind_estimate=np.zeros((n, K, 2)),
        )

    def add(self, truth: Truth, commands: dict[int, Command | None], statuses: dict[int, Status | None]) -> None:
        tr, k = self.tr, self.k
        tr.t[k] = truth.t
        tr.target[k] = (truth.target_x, truth.target_y, truth.target_heading, truth.target_speed)
        for u in truth.uavs:
            i = self.index.get(u.uav)
            if i is None:
                continue  # not one of this scenario's UAVs
            tr.pos[i, k] = (u.x, u.y)
            tr.heading[i, k], tr.speed[i, k], tr.yaw_rate[i, k], tr.visible[i, k] = u.heading, u.speed, u.yaw_rate, u.visible
            tr.uav_wind[i, k] = (u.wind_x, u.wind_y)  # type: ignore[index]
            c = commands.get(u.uav)
            if c is not None:
                tr.cmd_speed[i, k], tr.cmd_yaw_rate[i, k] = c.speed, c.yaw_rate
            s = statuses.get(u.uav)
            if s is not None:
                tr.master[i, k] = s.master
                tr.role[i, k] = ROLE_CODES[s.role]
                tr.mode[i, k] = MODE_CODES[s.mode]
                tr.decision[i, k] = s.decision
                tr.s_now[i, k] = s.s_now
                tr.source[i, k] = SOURCE_CODES[s.target_source]
                tr.target_age[i, k] = s.target_age
                if s.target_source != SOURCE_NONE:
                    tr.estimate[i, k] = (s.target_x, s.target_y)  # type: ignore[index]
                tr.sigma[i, k] = s.target_sigma  # type: ignore[index]
                tr.wind_estimate[i, k] = (s.wind_x, s.wind_y)  # type: ignore[index]
                for name, a in tr.timing.items():
                    a[i, k] = getattr(s, name)
                tr.counters[u.uav] = {
                    "tuples_received": s.tuples_received,
                    "tuples_discarded": s.tuples_discarded,
                    "decisions_invalid": s.decisions_invalid,
                    "role_changes": s.role_changes,
                    "link_offered": s.link_offered,
                    "link_dropped": s.link_dropped,
                    "link_delayed": s.link_delayed,
                    "deadline_misses": s.deadline_misses,
                }
        self.k += 1

    def build(self) -> Trace:
        return self.tr
