"""Typed messages exchanged between the world and the agents, and between agents.

These are the payloads of the key expressions in ARCHITECTURE.md. The in-process
runner passes them as objects; the distributed runtime serialises the same types.
Times are the *sender's* clock [s]; positions are world frame (x east, y north) [m].
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeVar

M = TypeVar("M")

# Observation / role vocabularies, shared by agents, metrics and reports.
ROLE_NONE, ROLE_MASTER, ROLE_SLAVE = "none", "master", "slave"
MODE_NONE, MODE_SINGLE, MODE_DUAL = "none", "single", "dual"
SOURCE_NONE, SOURCE_OWN, SOURCE_SHARED, SOURCE_PREDICTED = "none", "own", "shared", "predicted"
ROLES = (ROLE_NONE, ROLE_MASTER, ROLE_SLAVE)  # in this order, the recordings' role codes 0, 1, 2
MODES = (MODE_NONE, MODE_SINGLE, MODE_DUAL)
SOURCES = (SOURCE_NONE, SOURCE_OWN, SOURCE_SHARED, SOURCE_PREDICTED)


@dataclass(frozen=True)
class Pose:
    """uav/<i>/pose: the UAV's own localisation output."""

    uav: int  # [-] UAV id (1..64): the sender for its own keys
    tick: int  # [-] the world's tick the message belongs to
    t: float  # [s] time of the pose
    x: float  # [m, world frame: east]
    y: float  # [m, world frame: north]
    heading: float  # [rad] CCW from +x: the course over the ground
    speed: float  # [m/s] ground speed
    airspeed: float = 0.0  # [m/s] from the pitot; 0: not measured (still air is assumed)
    yaw: float = 0.0  # [rad] CCW from +x: where the nose points (the air heading); with airspeed only


@dataclass(frozen=True)
class TargetState:
    """A target state: a measurement or an estimate, with the time it is valid at."""

    t: float  # [s] time the state refers to
    x: float  # [m, world frame: east]
    y: float  # [m, world frame: north]
    speed: float  # [m/s] ground speed
    heading: float  # [rad, world frame] CCW from east: the course over the ground
    source: int  # id of the UAV whose sensor produced it (a filter's estimate: the UAV whose filter)
    cov: tuple[float, ...] = ()  # covariance of [x, y, vx, vy] (10 values) or [x, y, vx, vy, turn_rate] (15), upper
    # triangle by rows; () for a raw measurement
    turn_rate: float = 0.0  # [rad/s, counter-clockwise] a ct / imm filter's estimate (0: none, or straight)
    modes: tuple[float, ...] = ()  # an imm filter's mode probabilities (cv, ct); () for any other source
    mode_states: tuple[float, ...] = ()  # an imm filter's per-mode estimates, for mode-matched fusion: per mode
    # [x, y, vx, vy, turn_rate] then its covariance's 15 upper-triangle entries (20 values a mode); () otherwise


@dataclass(frozen=True)
class SensorReading:
    """uav/<i>/sensor: the image sensor + VIO output; only published while the LOS is clear."""

    uav: int  # [-] UAV id (1..64): the sender for its own keys
    tick: int  # [-] the world's tick the message belongs to
    target: TargetState  # the target state


@dataclass(frozen=True)
class StateTuple:
    """uav/<i>/tuple: (s(i,t), s(i,t-1)) every T_pub, plus the sender's pose for phase keeping."""

    uav: int  # [-] UAV id (1..64): the sender for its own keys
    seq: int  # [-] the sender's counter for this key, from 0
    t_send: float  # [s] sender clock
    s_now: int  # s(i,t) in {0, 1}
    s_prev: int  # s(i,t-1) in {0, 1}
    x: float  # [m, world frame: east] sender position at t_send
    y: float  # [m, world frame: north]
    heading: float  # [rad, world frame] CCW from east: the course over the ground
    speed: float  # [m/s] ground speed
    streak: int = 0  # consecutive decision ticks with s = 1 up to t_send (priority arbitration, n > 2)
    # Clock offsets (real time): for each peer heard, the send time of its newest tuple [s, its clock] and when
    # that tuple reached us [s, our clock]; the peer adds its own receipt time to estimate the offset NTP style.
    echo_uav: tuple[int, ...] = ()  # [-] the peers heard
    echo_t_send: tuple[float, ...] = ()  # [s, peer clock] send time of the newest tuple of each
    echo_t_rx: tuple[float, ...] = ()  # [s, our clock] when it reached us


@dataclass(frozen=True)
class TargetShare:
    """uav/<i>/target: a target state shared with the peers."""

    uav: int  # [-] UAV id (1..64): the sender for its own keys
    seq: int  # [-] the sender's counter for this key, from 0
    t_send: float  # [s] sender clock
    target: TargetState  # the target state


@dataclass(frozen=True)
class Command:
    """uav/<i>/cmd: speed and yaw-rate command for one tick."""

    uav: int  # [-] UAV id (1..64): the sender for its own keys
    tick: int  # [-] the world's tick the message belongs to
    t: float  # [s]
    speed: float  # [m/s] ground speed
    yaw_rate: float  # [rad/s]
    peer_sent: int = 0  # peer messages (tuples + shares) the agent published on this tick (lockstep barrier)


@dataclass(frozen=True)
class Clock:
    """world/clock: tick k is open (lockstep barrier), or the run is over (done)."""

    tick: int  # [-] the world's tick the message belongs to
    t: float  # [s] simulated time of the tick
    epoch: float  # [s] wall time (time.time()) of tick 0, for real-time clocks
    sensors: tuple[int, ...]  # UAVs that get a sensor reading on this tick
    peer_sent: tuple[int, ...]  # per UAV (uav_ids order): peer messages sent on the previous tick
    live: tuple[int, ...]  # agents the world still waits for
    done: bool = False  # true on the last clock of the run: every process leaves


@dataclass(frozen=True)
class Status:
    """uav/<i>/status: what a person watches (role, mode, D, counters) for one tick."""

    uav: int  # [-] UAV id (1..64): the sender for its own keys
    tick: int  # [-] the world's tick the message belongs to
    t: float  # [s]
    role: str  # this UAV's role
    master: int  # current Master id, 0 if none decided yet
    mode: str  # tracking mode: single (one Master) or dual (both see the target)
    decision: int  # last decision: the Master id it named, 0 keep, -1 undecidable (n = 2: D(Phi) itself)
    s_now: int  # s(i,t) in {0, 1}: own target observable now
    s_prev: int  # s(i,t-1) in {0, 1}
    target_source: str  # where the target state guidance steers on came from
    target_age: float  # [s] age of the target state guidance steers on (1e9 if none yet)
    range_error: float  # [m] r - R on the estimate (0 if none yet)
    theta: float  # [rad] own LOS angle on the estimate (0 if none yet)
    tuples_received: int  # [count] peer tuples received so far
    tuples_discarded: int  # failed the dt_sync check
    decisions_invalid: int  # D = -1 (or undecidable: peer silent)
    role_changes: int  # [count] role changes so far
    peer_alive: bool  # the peer's liveliness token is present
    target_x: float = 0.0  # [m, world frame: east] the target estimate guidance steers on (0 if none yet)
    target_y: float = 0.0  # [m, world frame: north]
    target_sigma: float = 0.0  # [m] its 1-sigma position uncertainty (0: raw measurements, no covariance)
    link_offered: int = 0  # peer messages offered to the emulated links into this UAV
    link_dropped: int = 0  # peer messages lost by the emulated links into this UAV
    link_delayed: int = 0  # peer messages the emulated links delayed
    rejected_payloads: int = 0  # payloads this process dropped as malformed / invalid
    # Timing health, on this agent's clock (lockstep: simulated time, so these are exact there)
    period: float = 0.0  # [s] since the previous step
    pose_age: float = 0.0  # [s] age of the pose this step used
    sensor_age: float = 1e9  # [s] age of the newest own sensor reading (what observability looks at)
    tuple_age: float = 1e9  # [s] age of the oldest of the peers' newest valid tuples (1e9: none)
    deadline_misses: int = 0  # steps so far that came more than one period after they were due
    clock_offset: float = 0.0  # [s] estimated peer clock minus ours, the peer farthest off (0: not measured)
    wind_x: float = 0.0  # [m/s, world frame] the wind as this agent estimates it (0: no estimate)
    wind_y: float = 0.0  # [m/s]
    # Flying an autopilot over MAVLink (all 0 otherwise): what it answered to the commands so far
    autopilot_acks: int = 0  # commands it accepted (COMMAND_ACK ACCEPTED)
    autopilot_refused: int = 0  # commands it refused (any other result)
    autopilot_unanswered: int = 0  # commands that got no answer in time (lockstep: each one waits for it)
    autopilot_link_losses: int = 0  # times its heartbeat stopped for longer than the timeout


PeerMessage = StateTuple | TargetShare


@dataclass(frozen=True)
class UavTruth:
    """One UAV's true state in a world/truth message."""

    uav: int  # [-] UAV id (1..64): the sender for its own keys
    x: float  # [m, world frame: east]
    y: float  # [m, world frame: north]
    heading: float  # [rad, world frame] CCW from east: the course over the ground
    speed: float  # [m/s] ground speed
    yaw_rate: float  # [rad/s] applied over the last tick
    visible: bool  # LOS to the target is clear
    wind_x: float = 0.0  # [m/s, world frame] the true wind at the UAV over the last tick
    wind_y: float = 0.0  # [m/s]


@dataclass(frozen=True)
class Truth:
    """world/truth: ground truth for the recorder and the metrics (agents must not read it)."""

    tick: int  # [-] the world's tick the message belongs to
    t: float  # [s]
    target_x: float  # [m, world frame: east]
    target_y: float  # [m, world frame: north]
    target_heading: float  # [rad, world frame] CCW from east: the course over the ground
    target_speed: float  # [m/s] ground speed
    uavs: tuple[UavTruth, ...]  # one per UAV, in uav_ids order


@dataclass(frozen=True)
class VehicleReport:
    """uav/<i>/vehicle: what the UAV's flight controller reports (an autopilot's telemetry, or the simulated one's)."""

    uav: int  # [-] UAV id (1..64): the sender for its own keys
    tick: int  # [-] the world's tick the message belongs to
    t: float  # [s] world time of the report
    airspeed: float  # [m/s] (the simulated vehicle in still air: its ground speed)
    groundspeed: float  # [m/s] over the ground
    roll: float  # [rad] bank, right wing down positive
    altitude: float  # [m] above the scenario's origin
    flight_mode: str  # the autopilot's flight mode ("GUIDED", "TAKEOFF", ...; "SIM" for the world's own vehicle)
    armed: bool  # the autopilot is armed
    wind_x: float = 0.0  # [m/s, world frame] the wind as the vehicle estimates it (ArduPilot's WIND): where the air goes
    wind_y: float = 0.0  # [m/s]


@dataclass(frozen=True)
class Event:
    """launch/event: what the launcher did to or saw of a process (a death, a respawn), for the record."""

    t: float  # [s] run time when it happened (the newest world clock the launcher had seen)
    process: str  # "world", "agent:<i>", "record", ...
    what: str  # EVENTS
    code: int  # exit code of the process (negative: killed by that signal); 0 for a respawn
    detail: str  # one line for people, e.g. "SIGKILL; respawn 1 of 3 in 1.0 s"


EVENT_DIED, EVENT_RESPAWNED, EVENT_GAVE_UP = "died", "respawned", "gave_up"
EVENTS = (EVENT_DIED, EVENT_RESPAWNED, EVENT_GAVE_UP)


@dataclass(frozen=True)
class Health:
    """health/<process>: a process's resources and loop timing, once a second in real time (soak runs)."""

    process: str  # "world", "agent<i>", "record"
    t: float  # [s] wall time since the run's epoch (0 until the process has seen a clock)
    rss_mb: float  # [MiB] resident memory
    fds: int  # open file descriptors
    queued: int  # messages and inputs waiting in the process's own queues
    work_ms_p50: float  # [ms] wall time of one loop iteration's work (step, publish, write), median over the last interval
    work_ms_max: float  # [ms] its maximum over the interval
    iterations: int  # loop iterations with work in the interval


def evolve(msg: M, **changes: Any) -> M:
    """dataclasses.replace for these messages: a copy of `msg` with `changes`, for the per-tick paths.

    replace re-runs __init__ through the fields' introspection (16 us a call under cProfile of 100 s of S3
    in-process, TargetStates and Statuses); the messages are frozen dataclasses with no __post_init__ and no
    InitVar, so a copy of the instance's fields with some overwritten is the same object (3 us a call in the
    same profile). An unknown field is a TypeError, as in replace.
    """
    fields = type(msg).__dataclass_fields__  # type: ignore[attr-defined]
    for k in changes:
        if k not in fields:
            raise TypeError(f"{type(msg).__name__} has no field {k!r}")
    new = object.__new__(type(msg))
    new.__dict__.update(msg.__dict__)
    new.__dict__.update(changes)
    return new
