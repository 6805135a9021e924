"""One UAV: decision layer + guidance layer behind a single step function.

`Agent.step` takes what arrived for one tick (own pose, own sensor reading if any, peer
messages) and returns the command, the messages to send and a status. It does no I/O;
the in-process runner and the agent process both call it, so they fly the same code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from agents.decision.roles import DecisionLayer, DecisionParams
from agents.decision.targets import TargetStore
from agents.estimation import FilteredTarget, FilterParams, wind_measurement, wind_update
from agents.geometry import dead_reckon
from agents.guidance import GuidanceInput, GuidanceParams, guidance_step
from agents.guidance import orbits, phasing, scalar
from agents.guidance.phasing import PhasingParams
from agents.timing import StepTiming
from protocol.messages import (
    Command,
    PeerMessage,
    Pose,
    SensorReading,
    StateTuple,
    Status,
    TargetShare,
)


NEVER = 1e9  # [s] target age reported when no target state was ever received (finite on the wire)


@dataclass(frozen=True)
class AgentConfig:
    uav_id: int
    uav_ids: tuple[int, ...]  # every UAV of the formation, ids 1..n
    guidance: GuidanceParams
    decision: DecisionParams = field(default_factory=DecisionParams)
    dt: float = 0.05  # [s] guidance period
    target_filter: FilterParams = field(default_factory=FilterParams)
    neighbours: tuple[int, ...] | None = None  # whose phase the consensus uses (a_ij = 1); None: every peer
    phasing: PhasingParams = field(default_factory=PhasingParams)  # [formation] phasing
    obstacles: tuple[tuple[float, float, float], ...] = ()  # the map the phasing predicts with: (x [m], y [m], radius [m])

    def peers(self) -> tuple[int, ...]:
        return tuple(j for j in self.uav_ids if j != self.uav_id)


@dataclass(frozen=True)
class AgentOutput:
    command: Command
    outbox: tuple[PeerMessage, ...]
    status: Status


class Agent:
    """Decision + guidance for UAV `cfg.uav_id`. Identical code on every UAV."""

    def __init__(self, cfg: AgentConfig) -> None:
        self.cfg = cfg
        self.peers = cfg.peers()
        self.decision = DecisionLayer(cfg.uav_id, self.peers, cfg.decision)
        self.targets: TargetStore | FilteredTarget = (
            FilteredTarget(cfg.uav_id, cfg.target_filter) if cfg.target_filter.filtered else TargetStore())
        self.neighbours = set(self.peers if cfg.neighbours is None else cfg.neighbours)
        self.integral = 0.0  # [m s] PI state of the guidance law
        self.mode_speed = math.nan  # [m/s] the target speed that picks the orbits (orbits.smooth_speed); nan: none yet
        self.orbit_start = orbits.start_speed(cfg.guidance)  # [m/s] below it no orbit is followed (inf: the mode off)
        self.pub_every = max(1, round(cfg.decision.t_pub / cfg.dt))
        self.slot = -1  # decision slot (tick // pub_every) of the last decision tick
        self.timing = StepTiming(cfg.dt)
        self.share_seq = 0
        n = len(cfg.uav_ids)
        self.base_offsets = {j: (cfg.uav_id - j) * 2.0 * math.pi / n for j in self.peers}  # the paper's Delta_ij [rad]
        self.offsets = dict(self.base_offsets)  # Delta_ij as flown [rad] (the phasing bends them)
        self.bends = np.zeros(n)  # [rad] the phasing's slot bends (all 0: the paper's pattern)
        self.next_phasing = 0.0  # [s] when the phasing chooses again
        obs = np.array(cfg.obstacles, dtype=float).reshape(-1, 3)
        self.map_centers, self.map_radii = obs[:, :2], obs[:, 2]
        self.approach = phasing.Approach.of(cfg.phasing, self.map_centers, self.map_radii)  # as the batch runner
        self.wind: np.ndarray | None = None  # (2,) [m/s, world frame] filtered wind estimate; None: none yet
        self.last_pose_t: float | None = None  # [s] of the pose the wind estimate last took

    def step(self, tick: int, t: float, pose: Pose, sensor: SensorReading | None, inbox: Iterable[PeerMessage]) -> AgentOutput:
        dec = self.decision
        outbox: list[PeerMessage] = []
        for msg in inbox:
            if isinstance(msg, StateTuple):
                dec.receive_tuple(msg, t)
            elif isinstance(msg, TargetShare):
                self.targets.put_shared(msg.target)
        if sensor is not None:
            self.targets.put_own(sensor.target)
            dec.note_observation(sensor.target.t)
        period = self.timing.step(t)
        # One decision per T_pub slot, on its first step (every pub_every-th tick in lockstep; in real time a
        # skipped tick does not cost a decision)
        if tick // self.pub_every != self.slot:
            self.slot = tick // self.pub_every
            outbox.append(dec.decision_tick(t, pose.x, pose.y, pose.heading, pose.speed))
        if sensor is not None and dec.should_share(t):
            shared = self.targets.share(t) if isinstance(self.targets, FilteredTarget) else sensor.target
            if shared is not None:
                self.share_seq += 1
                outbox.append(TargetShare(self.cfg.uav_id, self.share_seq, t, shared))

        est, source, age = self.targets.select(t, dec.params.obs_timeout, dec.master)
        g = self.cfg.guidance
        windy = g.wind_compensation and pose.airspeed > 0.0
        if windy:
            self._estimate_wind(pose)
        due = self.cfg.phasing.active and t >= self.next_phasing - 1e-9  # on the phasing's grid, as in the batch
        if due:
            self.next_phasing = (math.floor(t / self.cfg.phasing.every + 1e-9) + 1) * self.cfg.phasing.every
        if est is None:
            # Nothing known about the target yet: loiter on a circle of radius R where we are.
            v_cmd, w_cmd, e, theta = g.v_cruise, g.direction * g.v_cruise / g.radius, 0.0, 0.0
        else:
            if due:
                self._choose_phasing(t, pose, est.x, est.y, est.speed, est.heading)
            peer_theta, peer_offset = self._peer_phase(t, est.x, est.y)
            vtx, vty = est.speed * math.cos(est.heading), est.speed * math.sin(est.heading)  # [m/s, world frame]
            w_t = math.hypot(vtx, vty)
            self.mode_speed = orbits.smooth_speed(self.mode_speed, w_t, self.cfg.dt)
            if scalar.eligible(g, w_t, windy, self.approach, self.mode_speed, self.orbit_start):  # the common case, on floats
                v_cmd, w_cmd, self.integral, e, theta = scalar.vvf_step(
                    pose.x, pose.y, pose.heading, pose.speed, est.x, est.y, vtx, vty, peer_theta, peer_offset,
                    self.integral, g, self.cfg.dt)
            else:
                gi = GuidanceInput(
                    position=np.array([pose.x, pose.y]),
                    heading=np.array(pose.heading),
                    speed=np.array(pose.speed),
                    target_position=np.array([est.x, est.y]),
                    target_velocity=np.array([vtx, vty]),
                    peer_theta=np.array(peer_theta),
                    peer_adjacency=np.ones(len(peer_theta)),
                    peer_offset=np.array(peer_offset),
                    integral=np.array(self.integral),
                    wind=self.wind if windy else None,
                    air_heading=np.array(pose.yaw) if windy else None,
                    airspeed=np.array(pose.airspeed) if windy else None,
                    approach=self.approach,
                    peers_blind=np.array(self._peers_blind(t)) if self.approach is not None and self.approach.holds() else None,
                    mode_speed=np.array(self.mode_speed),
                )
                out = guidance_step(gi, g, self.cfg.dt)
                self.integral = float(out.integral)
                v_cmd, w_cmd = float(out.speed_cmd), float(out.yaw_rate_cmd)
                e, theta = float(out.range_error), float(out.theta)

        cmd = Command(self.cfg.uav_id, tick, t, v_cmd, w_cmd)
        c = dec.counters
        heard = [dec.peer_tuples[j] for j in dec.alive_peers(t)]
        status = Status(
            uav=self.cfg.uav_id,
            tick=tick,
            t=t,
            role=dec.role(),
            master=dec.master,
            mode=dec.mode(t),
            decision=dec.last_decision,
            s_now=dec.s_now,
            s_prev=dec.s_prev,
            target_source=source,
            target_age=min(age, NEVER),
            range_error=e,
            theta=theta,
            tuples_received=c.tuples_received,
            tuples_discarded=c.tuples_discarded,
            decisions_invalid=c.decisions_invalid,
            role_changes=c.role_changes,
            peer_alive=dec.peer_alive(t),
            target_x=0.0 if est is None else est.x,
            target_y=0.0 if est is None else est.y,
            target_sigma=self.targets.sigma(t) if isinstance(self.targets, FilteredTarget) else 0.0,
            period=period,
            pose_age=t - pose.t,
            sensor_age=min(t - dec.last_obs_time, NEVER),
            tuple_age=max((t - tp.t_send for tp in heard), default=NEVER),
            deadline_misses=self.timing.deadline_misses,
            wind_x=0.0 if self.wind is None else float(self.wind[0]),
            wind_y=0.0 if self.wind is None else float(self.wind[1]),
        )
        return AgentOutput(cmd, tuple(outbox), status)

    def _estimate_wind(self, pose: Pose) -> None:
        """One filter step per new pose (a repeated pose, as when a real-time step comes without one, adds nothing)."""
        if self.last_pose_t is not None and pose.t <= self.last_pose_t:
            return
        dt = self.cfg.dt if self.last_pose_t is None else pose.t - self.last_pose_t
        self.last_pose_t = pose.t
        meas = wind_measurement(np.array(pose.speed), np.array(pose.heading), np.array(pose.airspeed), np.array(pose.yaw))
        self.wind = wind_update(self.wind, meas, dt, self.cfg.guidance.wind_tau)

    def _choose_phasing(self, t: float, pose: Pose, xt: float, yt: float, speed: float, heading: float) -> None:
        """Occlusion-aware phasing (agents/guidance/phasing.py) on our estimate and the phases we hear."""
        ids = self.cfg.uav_ids
        heard = self._peer_thetas(t, xt, yt)
        heard[self.cfg.uav_id] = math.atan2(yt - pose.y, xt - pose.x)
        theta = np.array([heard.get(j, 0.0) for j in ids])
        known = np.array([j in heard for j in ids])
        g = self.cfg.guidance
        self.bends = phasing.choose(np.array([xt, yt]), np.array([speed * math.cos(heading), speed * math.sin(heading)]),
                                    theta, known, self.bends, g.radius, g.direction * g.v_cruise / g.radius,
                                    self.map_centers, self.map_radii, self.cfg.phasing)
        b = dict(zip(ids, self.bends.tolist()))
        self.offsets = {j: base + b[self.cfg.uav_id] - b[j] for j, base in self.base_offsets.items()}

    def _peers_blind(self, t: float) -> bool:
        """Every peer heard reports no line of sight (their newest tuples' s_now = 0); False when none is heard."""
        heard = [self.decision.peer_tuples[j] for j in self.decision.alive_peers(t)]
        return bool(heard) and all(tp.s_now == 0 for tp in heard)

    def peer_lost(self, j: int) -> None:
        """The transport saw peer j's process die: treat it as silent from now on."""
        self.decision.peer_lost(j)

    def _peer_thetas(self, t: float, xt: float, yt: float) -> dict[int, float]:
        """LOS angles theta_j [rad] of the peers heard, on *our* target estimate, from their last valid tuples
        (each peer's position predicted forward by its tuple's age along its heading)."""
        out = {}
        for j in self.decision.alive_peers(t):
            tup = self.decision.peer_tuples[j]
            xj, yj = dead_reckon(tup.x, tup.y, tup.speed, tup.heading, t - tup.t_send)
            out[j] = math.atan2(yt - yj, xt - xj)
        return out

    def _peer_phase(self, t: float, xt: float, yt: float) -> tuple[list[float], list[float]]:
        """The consensus's peers: theta_j [rad] and Delta_ij [rad] of every neighbour of the configured graph that is
        heard (a_ij = 1 for each)."""
        heard = [(th, self.offsets[j]) for j, th in self._peer_thetas(t, xt, yt).items() if j in self.neighbours]
        return [h[0] for h in heard], [h[1] for h in heard]
