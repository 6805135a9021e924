"""The agent's flight-control adapter for a MAVLink 2 autopilot (pymavlink): pose in, commands out.

The decision and guidance code does not know it is there: the adapter turns telemetry into
the same `Pose` the world would publish, and the (speed, yaw rate) command into what a
fixed-wing autopilot accepts, converting frames once, here (ENU world vs NED MAVLink):

- "guided" (ArduPlane GUIDED): MAV_CMD_GUIDED_CHANGE_SPEED (airspeed) and
  MAV_CMD_GUIDED_CHANGE_HEADING toward a course ahead in the turn's direction, with the
  centripetal-acceleration limit set to V |omega|, so the autopilot slews at omega;
- "setpoint": SET_POSITION_TARGET_LOCAL_NED with velocity along the current course and
  the yaw rate (type mask 1479), for autopilots that take velocity setpoints.

Pose: LOCAL_POSITION_NED ("local") or GLOBAL_POSITION_INT through the configured origin
("global"); its heading is the course over the ground from that message's velocity (below 1 m/s,
ATTITUDE's yaw), its airspeed VFR_HUD's and its yaw ATTITUDE's, so the agent can estimate the wind
(ground minus air velocity) as it does from the world's poses. In wind the guidance commands
airspeed and the *heading* rate; ArduPlane's GUIDED holds a *course*, so the heading rate is
turned back into the course rate it stands for (chi' = psi' v_a cos(chi - psi) / v_g) for the
course lead, unless the agent flies without wind compensation (then its rate is a course rate). In lockstep the command
is confirmed before the tick is reported done (COMMAND_ACK, or the POSITION_TARGET echo);
in real time it streams (re-sent every KEEPALIVE s if the agent has nothing newer).
A NACK, a missing ack or a silent vehicle is logged and counted; the agent keeps running.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from protocol.frames import GeoOrigin, heading_to_yaw, ned_to_enu, yaw_rate_enu_to_ned, yaw_to_heading
from protocol.mavlink import AUTOPILOT_COMPONENT, VELOCITY_YAW_RATE_MASK, connect, enable_signing, mav, request_intervals
from protocol.messages import Pose
from configs.scenario import MavlinkParams

log = logging.getLogger("standoff.mavlink.adapter")
HEARTBEAT_PERIOD = 1.0  # [s] our own heartbeat (it also tells the vehicle where we are)
KEEPALIVE = 0.25  # [s] real time: re-send the last command this often (autopilots drop stale guidance)
# [s] GUIDED: aim the course this far ahead of the turn (capped at 90 deg). ArduPlane banks by a PID on the course
# error (GUIDED_P, 5000 cd/rad by default) limited to atan(a / g): the lead must be long enough for the P term to
# reach that limit, P L omega >= V omega / g, i.e. L >= V / (g P) = 2.8 s at 24 m/s. 2 s left a real ArduPlane
# turning at 4 deg/s when told 10 (SITL, measured); 4 s saturates it at the limit, so it turns at omega.
TURN_LEAD = 4.0
RESULT_NAMES = {v: k for k, v in vars(mav).items() if k.startswith("MAV_RESULT_") and isinstance(v, int)}


@dataclass
class AdapterCounters:
    heartbeats: int = 0
    poses: int = 0
    commands_sent: int = 0
    acks_accepted: int = 0
    acks_refused: int = 0
    ack_timeouts: int = 0
    heartbeat_losses: int = 0
    refused_by_result: dict[str, int] = field(default_factory=dict)


class MavlinkAdapter:
    def __init__(self, uav_id: int, endpoint: str, params: MavlinkParams, dt: float, on_pose: Callable[[Pose], None],
                 key: bytes | None = None, streams: bool = False, connect_timeout: float = 60.0,
                 heading_rate_commands: bool = True) -> None:
        """`endpoint`: a pymavlink URL (udpout:HOST:PORT for the world's vehicles, tcp:HOST:PORT for an autopilot).
        `streams`: ask the autopilot for position and attitude at the guidance rate (an autopilot does not
        stream to a link until told; the world's vehicles always do). `heading_rate_commands`: the agent's rates are
        heading rates whenever its poses carry airspeed (its wind compensation is on)."""
        self.uav, self.p, self.dt, self.on_pose = uav_id, params, dt, on_pose
        self.origin = GeoOrigin(*params.origin)
        self.streams = streams
        self.conn = connect(endpoint, connect_timeout, 200 + uav_id % 50, mav.MAV_COMP_ID_ONBOARD_COMPUTER)
        if key is not None:
            enable_signing(self.conn.mav, key, link_id=uav_id % 256)
        self.counters = AdapterCounters()
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)
        # Heartbeats go out from the reader thread, commands from the agent's: one send at a time, so signed
        # messages leave in timestamp order (a signed receiver drops one older than any it has seen).
        self.send_lock = threading.Lock()
        self.last_heartbeat: float | None = None  # [s, monotonic] of the vehicle's last heartbeat
        self.link_ok = False
        self.acks: dict[int, int] = {}  # command id -> result of its latest ack
        self.echo_ms = -1  # time_boot_ms of the latest POSITION_TARGET_LOCAL_NED echo
        self.attitude: tuple[int, float] | None = None  # (time_boot_ms, yaw [rad NED])
        self.airspeed = 0.0  # [m/s] VFR_HUD's, latest; 0: none yet
        self.heading_rate_commands = heading_rate_commands
        self.air: tuple[float, float, float, float] | None = None  # latest pose's (airspeed, yaw, course, ground speed)
        self.last_cmd: tuple[float, float, float, float] | None = None  # (t, speed, yaw rate, heading)
        self.last_sent = 0.0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._read, name=f"mavlink-adapter{uav_id}", daemon=True)
        self.endpoint = endpoint
        self.streaming = False  # real time: re-send the last command every KEEPALIVE s

    # ---- lifecycle
    def start(self, timeout: float) -> bool:
        """Start listening and wait up to `timeout` for the vehicle's heartbeat; False if none came."""
        self._send_heartbeat()
        self.thread.start()
        if self.streams:
            pos = mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED if self.p.position == "local" else mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
            request_intervals(self.conn, self.uav, {pos: 1.0 / self.dt, mav.MAVLINK_MSG_ID_ATTITUDE: 1.0 / self.dt,
                                                    mav.MAVLINK_MSG_ID_VFR_HUD: 1.0 / self.dt})
        deadline = time.monotonic() + timeout
        with self.cond:
            while self.last_heartbeat is None and time.monotonic() < deadline and not self.stop.is_set():
                self.cond.wait(0.2)
                self._send_heartbeat()  # until the vehicle has heard of us
            ok = self.last_heartbeat is not None
        if ok:
            log.info("UAV %d: MAVLink vehicle on %s is up (%s commands, %s position)", self.uav, self.endpoint,
                     self.p.command, self.p.position)
        return ok

    def close(self) -> None:
        self.stop.set()
        if self.thread.is_alive():  # (an adapter that never started has no thread to wait for)
            self.thread.join(timeout=2.0)
        self.conn.close()
        log.info("UAV %d MAVLink adapter: %s", self.uav, self.counters)

    # ---- commands
    def command(self, t: float, speed: float, yaw_rate: float, heading: float, confirm: bool) -> bool:
        """Send (speed [m/s], yaw rate [rad/s ENU]) given the current heading [rad ENU]; with `confirm`,
        wait for the vehicle to accept it (True) or refuse / not answer within ack_timeout (False)."""
        with self.lock:
            self.last_cmd = (t, speed, yaw_rate, heading)
        return self._send_command(t, speed, yaw_rate, heading, confirm)

    def _send_command(self, t: float, speed: float, yaw_rate: float, heading: float, confirm: bool) -> bool:
        ms = int(round(t * 1000))
        if self.p.command == "setpoint":
            with self.lock:
                self.echo_ms = -1
            vn, ve = speed * math.sin(heading), speed * math.cos(heading)  # along the current course, NED
            with self.send_lock:
                self.conn.mav.set_position_target_local_ned_send(
                    ms, self.uav, AUTOPILOT_COMPONENT, mav.MAV_FRAME_LOCAL_NED, VELOCITY_YAW_RATE_MASK,
                    0.0, 0.0, 0.0, vn, ve, 0.0, 0.0, 0.0, 0.0, 0.0, yaw_rate_enu_to_ned(yaw_rate))
            self._sent()
            return self._wait(lambda: self.echo_ms == ms) if confirm else True
        lead = math.copysign(min(abs(self._course_rate(yaw_rate)) * TURN_LEAD, math.pi / 2), yaw_rate)  # [rad]
        course_deg = math.degrees(heading_to_yaw(heading + lead)) % 360.0
        accel = speed * abs(yaw_rate)  # [m/s^2] a = V omega: the autopilot slews at omega (in wind: v_a psi', the bank's)
        with self.lock:
            self.acks.pop(mav.MAV_CMD_GUIDED_CHANGE_SPEED, None)
            self.acks.pop(mav.MAV_CMD_GUIDED_CHANGE_HEADING, None)
        with self.send_lock:
            self.conn.mav.command_long_send(self.uav, AUTOPILOT_COMPONENT, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0,
                                            mav.SPEED_TYPE_AIRSPEED, speed, 0.0, 0, 0, 0, 0)
            self.conn.mav.command_long_send(self.uav, AUTOPILOT_COMPONENT, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0,
                                            mav.HEADING_TYPE_COURSE_OVER_GROUND, course_deg, accel, 0, 0, 0, 0)
        self._sent(2)
        if not confirm:
            return True
        got = self._wait(lambda: mav.MAV_CMD_GUIDED_CHANGE_SPEED in self.acks and mav.MAV_CMD_GUIDED_CHANGE_HEADING in self.acks)
        with self.lock:
            results = [self.acks.get(c) for c in (mav.MAV_CMD_GUIDED_CHANGE_SPEED, mav.MAV_CMD_GUIDED_CHANGE_HEADING)]
        return got and all(r == mav.MAV_RESULT_ACCEPTED for r in results)

    def _course_rate(self, yaw_rate: float) -> float:
        """[rad/s] the course rate a commanded rate stands for: itself, or in wind the heading rate turned back."""
        with self.lock:
            air = self.air
        if not self.heading_rate_commands or air is None:
            return yaw_rate
        va, yaw, course, vg = air
        return yaw_rate * va * max(math.cos(course - yaw), 0.3) / max(vg, 1.0)

    def _sent(self, n: int = 1) -> None:
        with self.lock:
            self.counters.commands_sent += n
            self.last_sent = time.monotonic()

    def _wait(self, done: Callable[[], bool]) -> bool:
        deadline = time.monotonic() + self.p.ack_timeout
        with self.cond:
            while not done():
                left = deadline - time.monotonic()
                if left <= 0:
                    self.counters.ack_timeouts += 1
                    if self.counters.ack_timeouts in (1, 10, 100) or self.counters.ack_timeouts % 1000 == 0:
                        log.warning("UAV %d: no answer from the vehicle within %.1f s (%d times so far)", self.uav,
                                    self.p.ack_timeout, self.counters.ack_timeouts)
                    return False
                self.cond.wait(left)
        return True

    # ---- telemetry
    def _send_heartbeat(self) -> None:
        with self.send_lock:
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)

    def _read(self) -> None:
        next_hb = time.monotonic() + HEARTBEAT_PERIOD
        while not self.stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, mav.MAVError) as exc:  # unsigned/badly signed with signing on, or a socket hiccup
                log.debug("UAV %d: MAVLink receive: %s", self.uav, exc)
                m = None
            now = time.monotonic()
            if now >= next_hb:
                self._send_heartbeat()
                next_hb = now + HEARTBEAT_PERIOD
            self._watch(now)
            if m is not None and m.get_srcSystem() == self.uav:
                self._on_message(m, now)

    def _watch(self, now: float) -> None:
        with self.lock:
            lost = self.link_ok and self.last_heartbeat is not None and now - self.last_heartbeat > self.p.heartbeat_timeout
            if lost:
                self.link_ok = False
                self.counters.heartbeat_losses += 1
            resend = (self.last_cmd if self.streaming and self.last_cmd is not None and self.link_ok
                      and now - self.last_sent > KEEPALIVE else None)
        if lost:
            log.error("UAV %d: vehicle heartbeat lost (nothing for %.1f s); the agent keeps running and will resume "
                      "when the vehicle is back", self.uav, self.p.heartbeat_timeout)
        if resend is not None:
            self._send_command(*resend, confirm=False)

    def _on_message(self, m: Any, now: float) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT":
            with self.cond:
                regained = not self.link_ok and self.last_heartbeat is not None
                self.last_heartbeat, self.link_ok = now, True
                self.counters.heartbeats += 1
                self.cond.notify_all()
            if regained:
                log.warning("UAV %d: vehicle heartbeat back", self.uav)
        elif kind == "COMMAND_ACK":
            with self.cond:
                self.acks[m.command] = m.result
                if m.result == mav.MAV_RESULT_ACCEPTED:
                    self.counters.acks_accepted += 1
                else:
                    self.counters.acks_refused += 1
                    name = RESULT_NAMES.get(m.result, str(m.result))
                    n = self.counters.refused_by_result.get(name, 0) + 1
                    self.counters.refused_by_result[name] = n
                    if n in (1, 10, 100) or n % 1000 == 0:
                        log.error("UAV %d: vehicle refused command %d: %s (%d so far)", self.uav, m.command, name, n)
                self.cond.notify_all()
        elif kind == "POSITION_TARGET_LOCAL_NED":
            with self.cond:
                self.echo_ms = m.time_boot_ms
                self.cond.notify_all()
        elif kind == "ATTITUDE":
            with self.lock:
                self.attitude = (m.time_boot_ms, m.yaw)
        elif kind == "VFR_HUD":
            with self.lock:
                self.airspeed = max(0.0, float(m.airspeed))
        elif kind == "LOCAL_POSITION_NED" and self.p.position == "local":
            x, y, _ = ned_to_enu(m.x, m.y, m.z)
            self._pose(m.time_boot_ms, x, y, m.vx, m.vy)
        elif kind == "GLOBAL_POSITION_INT" and self.p.position == "global":
            x, y, _ = self.origin.to_local(m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0)
            self._pose(m.time_boot_ms, x, y, m.vx / 100.0, m.vy / 100.0)

    def _pose(self, ms: int, x: float, y: float, vn: float, ve: float) -> None:
        with self.lock:
            att, airspeed = self.attitude, self.airspeed
            self.counters.poses += 1
        speed = math.hypot(vn, ve)
        yaw = yaw_to_heading(att[1]) if att is not None else None  # where the nose points [rad ENU]
        # the course over the ground (GPS); nearly stopped it says nothing, and the nose does
        heading = math.atan2(vn, ve) if speed > 1.0 or yaw is None else yaw
        t = ms / 1000.0
        if airspeed > 0.0 and yaw is not None:
            with self.lock:
                self.air = (airspeed, yaw, heading, speed)
            self.on_pose(Pose(self.uav, int(round(t / self.dt)), t, x, y, heading, speed, airspeed, yaw))
        else:
            self.on_pose(Pose(self.uav, int(round(t / self.dt)), t, x, y, heading, speed))
