"""Typed messages exchanged between the world and the agents, and between agents.

These are the payloads of the key expressions in ARCHITECTURE.md. The in-process
runner passes them as objects; the distributed runtime serialises the same types.
Times are the *sender's* clock [s]; positions are world frame (x east, y north) [m].
"""
from __future__ import annotations

from dataclasses import dataclass

# Observation / role vocabularies, shared by agents, metrics and reports.
ROLE_NONE, ROLE_MASTER, ROLE_SLAVE = "none", "master", "slave"
MODE_NONE, MODE_SINGLE, MODE_DUAL = "none", "single", "dual"
SOURCE_NONE, SOURCE_OWN, SOURCE_SHARED, SOURCE_PREDICTED = "none", "own", "shared", "predicted"


@dataclass(frozen=True)
class Pose:
    """uav/<i>/pose: the UAV's own localisation output."""

    uav: int
    tick: int
    t: float  # [s] time of the pose
    x: float  # [m]
    y: float  # [m]
    heading: float  # [rad] CCW from +x
    speed: float  # [m/s] ground speed


@dataclass(frozen=True)
class TargetState:
    """A target state: a measurement or an estimate, with the time it is valid at."""

    t: float  # [s] time the state refers to
    x: float  # [m]
    y: float  # [m]
    speed: float  # [m/s]
    heading: float  # [rad]
    source: int  # id of the UAV whose sensor produced it (a filter's estimate: the UAV whose filter)
    cov: tuple[float, ...] = ()  # 4x4 covariance of [x, y, vx, vy], upper triangle by rows (10 values); () for a raw measurement


@dataclass(frozen=True)
class SensorReading:
    """uav/<i>/sensor: the image sensor + VIO output; only published while the LOS is clear."""

    uav: int
    tick: int
    target: TargetState


@dataclass(frozen=True)
class StateTuple:
    """uav/<i>/tuple: (s(i,t), s(i,t-1)) every T_pub, plus the sender's pose for phase keeping."""

    uav: int
    seq: int
    t_send: float  # [s] sender clock
    s_now: int  # s(i,t) in {0, 1}
    s_prev: int  # s(i,t-1) in {0, 1}
    x: float  # [m] sender position at t_send
    y: float  # [m]
    heading: float  # [rad]
    speed: float  # [m/s]
    streak: int = 0  # consecutive decision ticks with s = 1 up to t_send (priority arbitration, n > 2)


@dataclass(frozen=True)
class TargetShare:
    """uav/<i>/target: a target state shared with the peers."""

    uav: int
    seq: int
    t_send: float  # [s] sender clock
    target: TargetState


@dataclass(frozen=True)
class Command:
    """uav/<i>/cmd: speed and yaw-rate command for one tick."""

    uav: int
    tick: int
    t: float  # [s]
    speed: float  # [m/s]
    yaw_rate: float  # [rad/s]
    peer_sent: int = 0  # peer messages (tuples + shares) the agent published on this tick (lockstep barrier)


@dataclass(frozen=True)
class Clock:
    """world/clock: tick k is open (lockstep barrier), or the run is over (done)."""

    tick: int
    t: float  # [s] simulated time of the tick
    epoch: float  # [s] wall time (time.time()) of tick 0, for real-time clocks
    sensors: tuple[int, ...]  # UAVs that get a sensor reading on this tick
    peer_sent: tuple[int, ...]  # per UAV (uav_ids order): peer messages sent on the previous tick
    live: tuple[int, ...]  # agents the world still waits for
    done: bool = False


@dataclass(frozen=True)
class Status:
    """uav/<i>/status: what a person watches (role, mode, D, counters) for one tick."""

    uav: int
    tick: int
    t: float  # [s]
    role: str
    master: int  # current Master id, 0 if none decided yet
    mode: str
    decision: int  # last decision: the Master id it named, 0 keep, -1 undecidable (n = 2: D(Phi) itself)
    s_now: int
    s_prev: int
    target_source: str
    target_age: float  # [s] age of the target state guidance steers on (1e9 if none yet)
    range_error: float  # [m] r - R on the estimate (0 if none yet)
    theta: float  # [rad] own LOS angle on the estimate (0 if none yet)
    tuples_received: int
    tuples_discarded: int  # failed the dt_sync check
    decisions_invalid: int  # D = -1 (or undecidable: peer silent)
    role_changes: int
    peer_alive: bool
    target_x: float = 0.0  # [m] the target estimate guidance steers on (0 if none yet)
    target_y: float = 0.0  # [m]
    target_sigma: float = 0.0  # [m] its 1-sigma position uncertainty (0: raw measurements, no covariance)
    link_offered: int = 0  # peer messages offered to the emulated links into this UAV
    link_dropped: int = 0  # peer messages lost by the emulated links into this UAV
    link_delayed: int = 0  # peer messages the emulated links delayed
    rejected_payloads: int = 0  # payloads this process dropped as malformed / invalid


PeerMessage = StateTuple | TargetShare


@dataclass(frozen=True)
class UavTruth:
    uav: int
    x: float  # [m]
    y: float  # [m]
    heading: float  # [rad]
    speed: float  # [m/s]
    yaw_rate: float  # [rad/s] applied over the last tick
    visible: bool  # LOS to the target is clear


@dataclass(frozen=True)
class Truth:
    """world/truth: ground truth for the recorder and the metrics (agents must not read it)."""

    tick: int
    t: float  # [s]
    target_x: float  # [m]
    target_y: float  # [m]
    target_heading: float  # [rad]
    target_speed: float  # [m/s]
    uavs: tuple[UavTruth, ...]
