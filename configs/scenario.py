"""Scenario configuration: one TOML file per scenario (configs/*.toml), validated field by field.

Every error names the file, the key path and the problem; unknown keys are rejected.
Vehicle-type defaults live in [airframe], [guidance], [decision] and [sensor]; each
[[uav]] entry may override its law and adds its own start state and sensor dropouts.
"""
from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from agents import graph as comm_graph
from agents.decision.roles import DecisionParams
from agents.estimation.cv import MODELS as FILTER_MODELS
from agents.estimation.cv import FilterParams
from agents.guidance.params import LAWS, GuidanceParams, Limits
from agents.guidance.phasing import PHASINGS, PhasingParams
from runtime.links import LinkParams
from simworld.obstacles import Obstacle
from simworld.sensor import SensorParams
from simworld.target import Manoeuvre, TargetProfile
from simworld.wind import W20, WindParams

CONFIG_VERSION = 1


class ConfigError(ValueError):
    """A configuration problem: names the file, the key and what is wrong."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        super().__init__(f"{source}: {key}: {problem}")
        self.source, self.key, self.problem = source, key, problem


@dataclass(frozen=True)
class Overrides:
    """What a command line changes in a scenario file: `--set KEY=VALUE`, `--duration`, `--guidance`, `--filter`,
    `--phasing`, `--adapter`, `--mavlink-command`. The assignments are made in the file's tables before it is
    validated, so a bad key or value gets the error the file would; a recording keeps them in its metadata and
    `standoff.recording.scenario_of` applies them again, so the file says how its run was made."""

    sets: tuple[str, ...] = ()  # "table.key=value" in order; arrays of tables by index: "uav[1].speed=14"
    duration: float | None = None  # [s] [run] duration
    law: str | None = None  # every UAV's guidance law
    target_filter: str | None = None  # every agent's target filter
    phasing: str | None = None  # the formation's phasing
    adapter: str | None = None  # every agent's vehicle adapter
    mavlink_command: str | None = None  # the MAVLink command form

    def assignments(self) -> tuple[str, ...]:
        return self.sets + ((f"run.duration={float(self.duration)!r}",) if self.duration is not None else ())

    def apply(self, text: str, source: str) -> "Scenario":
        """The scenario of a file's `text` with these changes."""
        try:
            sc = parse_scenario(text, source, self.assignments())
        except ConfigError as exc:  # say which assignment, when one made the bad value
            made = [a for a in self.assignments() if _canonical(a.partition("=")[0]) == exc.key]
            if made and "--set" not in exc.problem:
                raise ConfigError(exc.source, exc.key, f"{exc.problem} (from --set {made[0]})") from None
            raise
        if self.law:
            sc = sc.with_law(self.law)
        if self.adapter or self.mavlink_command:
            sc = sc.with_adapter(self.adapter or "mavlink", self.mavlink_command)
        return replace(sc.with_overrides(self.target_filter, self.phasing), overrides=self)

    def args(self) -> list[str]:
        """The same changes as command-line arguments (the launcher gives them to every process it starts)."""
        out = [a for s in self.sets for a in ("--set", s)]
        out += ["--duration", repr(float(self.duration))] if self.duration is not None else []
        for flag, v in (("--guidance", self.law), ("--filter", self.target_filter), ("--phasing", self.phasing),
                        ("--adapter", self.adapter), ("--mavlink-command", self.mavlink_command)):
            out += [flag, v] if v else []
        return out

    def to_json(self) -> str:
        return json.dumps({k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items() if v not in (None, ())})

    @staticmethod
    def from_json(text: str, source: str) -> "Overrides":
        try:
            d = json.loads(text or "{}")
            return Overrides(**{**d, "sets": tuple(str(x) for x in d.get("sets", ()))})
        except (ValueError, TypeError) as exc:
            raise ConfigError(source, "(overrides)", f"not a valid record of command-line overrides: {exc}") from None


def _canonical(key: str) -> str:
    """A --set key as the validator names it: `uav.0.x` and `uav[0].x` both as uav[0].x."""
    return re.sub(r"\.(\d+)(?=\.|$)", r"[\1]", key.strip())


_INDEX = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\[(\d+)\]$")


def _apply_sets(data: dict[str, Any], sets: tuple[str, ...], source: str) -> None:
    """Make each `KEY=VALUE` assignment in the parsed file. VALUE is read as TOML (250, 2.5, true, [1, 2], "x");
    a bare word that is not TOML is a string (`guidance.law=lvf`)."""
    for s in sets:
        key, eq, text = s.partition("=")
        if not eq or not key.strip():
            raise ConfigError(source, "(--set)", f"{s!r}: expected KEY=VALUE, e.g. guidance.radius=250")
        try:
            value: Any = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        steps: list[str | int] = []
        for part in key.strip().split("."):
            m = _INDEX.match(part)
            if m:
                steps += [m.group(1), int(m.group(2))]
            elif part.isdigit():  # uav.0.speed, as uav[0].speed
                steps.append(int(part))
            elif re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", part):
                steps.append(part)
            else:
                raise ConfigError(source, key.strip(), f"--set {s!r}: {part!r} is not a key (letters, digits, _; "
                                                       "an array of tables by index, e.g. uav[0])")
        node: Any = data
        for n, step in enumerate(steps):
            last = n == len(steps) - 1
            if isinstance(step, int):
                if not isinstance(node, list) or not 0 <= step < len(node):
                    size = len(node) if isinstance(node, list) else 0
                    raise ConfigError(source, key.strip(), f"--set {s!r}: no entry {step} (the file has {size})")
                if last:
                    raise ConfigError(source, key.strip(), f"--set {s!r}: give a key inside the entry, e.g. {key.strip()}.x")
                node = node[step]
                continue
            if not isinstance(node, dict):
                parent = ".".join(str(x) for x in steps[:n])
                raise ConfigError(source, key.strip(), f"--set {s!r}: {parent} is a value, not a table")
            if last:
                node[step] = value
            else:
                node = node.setdefault(step, {})
                if isinstance(node, list) and not isinstance(steps[n + 1], int):
                    raise ConfigError(source, key.strip(), f"--set {s!r}: {step} is an array of tables; "
                                                           f"give the entry's index, e.g. {step}[0].{steps[n + 1]}")


@dataclass(frozen=True)
class UavSpec:
    id: int
    x: float  # [m]
    y: float  # [m]
    heading: float  # [rad]
    speed: float  # [m/s]
    guidance: GuidanceParams
    limits: Limits
    sensor: SensorParams
    clock_offset: float = 0.0  # [s] added to this agent's clock in real-time runs (exercises dt_sync)
    adapter: str = "zenoh"  # how the agent flies its vehicle: "zenoh" (the world's commands) or "mavlink"
    autopilot: str = ""  # [vehicle] source = "mavlink": the world's telemetry link to this UAV's autopilot (pymavlink URL)
    command_link: str = ""  # ... and the agent's (e.g. "tcp:10.0.0.5:5762"); sitl: derived from the instance


@dataclass(frozen=True)
class MetricsParams:
    band: float = 2.0  # [m] convergence band around the final radius
    window_before: float = 0.0  # [s] manoeuvre window starts this long before the manoeuvre
    window_after: float = 50.0  # [s] ... and ends this long after it
    phase_fraction: float = 0.05  # [-] phase converged below this fraction of its initial value
    phase_band_deg: float = 10.0  # [deg] spacing counts as converged once it stays within this band
    windows: tuple[tuple[float, float], ...] = ()  # [s] (start, end): max |r - R| reported in each
    reacquire_after: float = 30.0  # [s] after an all-occluded stretch, how long its error window extends


ADAPTERS = ("zenoh", "mavlink")
MAVLINK_COMMANDS = ("guided", "setpoint")
VEHICLE_SOURCES = ("sim", "sitl", "mavlink")
VEHICLE_MODELS = ("unicycle", "jsbsim")  # how the world flies its own UAVs ([vehicle] source = "sim")
SITL_PORT, SITL_PORT_STEP = 5760, 10  # ArduPilot SITL instance k: SERIAL0 on 5760 + 10 k, SERIAL1 + 2, SERIAL2 + 3


@dataclass(frozen=True)
class SitlParams:
    """[sitl]: ArduPilot SITL instances that `standoff launch --sitl PATH` starts, one per UAV."""

    model: str = "plane"  # SITL's built-in flight model
    defaults: str = ""  # parameter file(s) for --defaults, comma-separated ("": plane.parm beside the binary)
    instance_base: int = 0  # UAV i runs as instance instance_base + i - 1 (its ports: 5760 + 10 * instance + 0/2/3)
    altitude_step: float = 10.0  # [m] UAV i holds mavlink.altitude + (i - 1) * altitude_step: vertical separation
    params: tuple[tuple[str, float], ...] = ()  # ArduPilot parameter overrides, e.g. SIM_WIND_SPD = 5.0
    ready_timeout: float = 240.0  # [s] wall time for EKF, take-off and GUIDED before the run gives up

    def instance(self, uav: int) -> int:
        return self.instance_base + uav - 1

    def port(self, uav: int, serial: int) -> int:
        """TCP port of SERIAL0/1/2 of UAV `uav`'s instance (SITL numbers them 5760, 5762, 5763)."""
        return SITL_PORT + SITL_PORT_STEP * self.instance(uav) + (0, 2, 3)[serial]


@dataclass(frozen=True)
class MavlinkParams:
    """[mavlink]: the world's simulated vehicles as MAVLink endpoints, and how agents talk to them."""

    enabled: bool = False  # the world exposes every UAV as a MAVLink vehicle
    host: str = "127.0.0.1"  # address the vehicles bind to and agents send to
    base_port: int = 14560  # UAV i listens on UDP base_port + i
    origin: tuple[float, float, float] = (47.397742, 8.545594, 488.0)  # lat [deg], lon [deg], alt [m] of the local origin
    altitude: float = 100.0  # [m] flight altitude above the origin (the guidance is 2-D)
    command: str = "guided"  # "guided": ArduPlane GUIDED_CHANGE_SPEED + _HEADING; "setpoint": SET_POSITION_TARGET_LOCAL_NED
    position: str = "local"  # pose from "local" (LOCAL_POSITION_NED) or "global" (GLOBAL_POSITION_INT + origin)
    signing: bool = False  # MAVLink 2 signing; the key comes from a file or the environment, never from here
    heartbeat_timeout: float = 3.0  # [s] wall time without a heartbeat before the link counts as lost
    ack_timeout: float = 1.0  # [s] wall time for a COMMAND_ACK (lockstep waits this long at most)


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str  # file it was loaded from
    description: str
    duration: float  # [s]
    dt: float  # [s]
    seed: int
    decision: DecisionParams
    uavs: tuple[UavSpec, ...]
    target: TargetProfile
    obstacles: tuple[Obstacle, ...]
    metrics: MetricsParams
    links: dict[tuple[int, int], LinkParams] = field(default_factory=dict)  # (from, to) -> params; absent: ideal
    paper: dict[str, Any] = field(default_factory=dict)  # the paper's figures, for reports
    mavlink: MavlinkParams = MavlinkParams()
    text: str = ""  # the file's text, kept for recordings and reports
    target_filter: FilterParams = FilterParams()
    graph: dict[int, tuple[int, ...]] | None = None  # [formation] graph: whom each UAV listens to; None: complete
    phasing: PhasingParams = PhasingParams()  # [formation] phasing: the paper's, or occlusion-aware
    vehicle_source: str = "sim"  # [vehicle] source: "sim" (the world flies them), "sitl" or "mavlink" (autopilots)
    sitl: SitlParams = SitlParams()
    wind: WindParams = WindParams()  # [wind]: the air the world's own vehicles fly in
    vehicle_model: str = "unicycle"  # [vehicle] model: the world's airframe, "unicycle" or "jsbsim" (6-DOF)
    fdm_rate: float = 120.0  # [Hz] [vehicle] rate_hz: JSBSim's step rate (a whole multiple of the tick rate)
    overrides: Overrides = Overrides()  # what the command line changed from the file (recorded with the run)

    @property
    def autopilots(self) -> bool:
        """The UAVs are real autopilots (SITL or external), not the world's simulation."""
        return self.vehicle_source != "sim"

    def links_of(self, uav: int) -> tuple[str, str]:
        """(world's, agent's) MAVLink URL of UAV `uav`'s autopilot."""
        u = next(x for x in self.uavs if x.id == uav)
        if self.vehicle_source == "sitl":
            return f"tcp:127.0.0.1:{self.sitl.port(uav, 0)}", f"tcp:127.0.0.1:{self.sitl.port(uav, 1)}"
        return u.autopilot, u.command_link

    def altitude_of(self, uav: int) -> float:
        """[m] above the origin that UAV `uav` holds (autopilots are separated vertically; the guidance is 2-D)."""
        step = self.sitl.altitude_step if self.autopilots else 0.0
        return self.mavlink.altitude + (uav - 1) * step

    @property
    def uav_ids(self) -> tuple[int, ...]:
        return tuple(u.id for u in self.uavs)

    @property
    def ticks(self) -> int:
        return int(round(self.duration / self.dt))

    def with_adapter(self, adapter: str, command: str | None = None) -> "Scenario":
        """The same scenario with every agent flying through `adapter` ("mavlink" also enables the world's vehicles)."""
        if adapter not in ADAPTERS:
            raise ConfigError(self.source, "uav.adapter", f"unknown adapter {adapter!r}; expected one of {', '.join(ADAPTERS)}")
        if self.autopilots:
            raise ConfigError(self.source, "uav.adapter", f"the UAVs are autopilots ([vehicle] source = {self.vehicle_source!r}), "
                              "always flown over MAVLink in GUIDED: no --adapter / --mavlink-command")
        if command is not None and command not in MAVLINK_COMMANDS:
            raise ConfigError(self.source, "mavlink.command", f"must be one of {', '.join(MAVLINK_COMMANDS)}, got {command!r}")
        m = replace(self.mavlink, enabled=self.mavlink.enabled or adapter == "mavlink", command=command or self.mavlink.command)
        return replace(self, mavlink=m, uavs=tuple(replace(u, adapter=adapter) for u in self.uavs))

    def with_overrides(self, filter_model: str | None = None, phasing: str | None = None) -> "Scenario":
        """The scenario with the command line's --filter / --phasing applied (None: the config's)."""
        sc = self.with_filter(filter_model) if filter_model else self
        return sc.with_phasing(phasing) if phasing else sc

    def with_phasing(self, mode: str) -> "Scenario":
        """The scenario with the formation's phasing set to `mode` ("paper" or "occlusion_aware")."""
        if mode not in PHASINGS:
            raise ConfigError(self.source, "formation.phasing", f"unknown phasing {mode!r}; one of {', '.join(PHASINGS)}")
        return replace(self, phasing=replace(self.phasing, mode=mode))

    def with_filter(self, model: str) -> "Scenario":
        """The scenario with every agent's target filter set to `model` (raw, cv, ct or imm)."""
        if model not in FILTER_MODELS:
            raise ConfigError(self.source, "target_filter.model", f"unknown model {model!r}; one of {', '.join(FILTER_MODELS)}")
        return replace(self, target_filter=replace(self.target_filter, model=model))

    def with_wind_compensation(self, on: bool) -> "Scenario":
        """The same scenario with every agent's wind compensation on or off ([guidance] wind_compensation)."""
        return replace(self, uavs=tuple(replace(u, guidance=replace(u.guidance, wind_compensation=on)) for u in self.uavs))

    def with_law(self, law: str) -> "Scenario":
        """The same scenario with every UAV flying `law`."""
        if law not in LAWS:
            raise ConfigError(self.source, "guidance.law", f"unknown law {law!r}; expected one of {', '.join(LAWS)}")
        return replace(self, uavs=tuple(replace(u, guidance=u.guidance.with_law(law)) for u in self.uavs))


class _Table:
    """A TOML table being read: typed getters that name the key path; unknown keys rejected at close."""

    def __init__(self, source: str, path: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise ConfigError(source, path or "(top level)", f"expected a table, got {type(data).__name__}")
        self.source, self.path, self.data, self.used = source, path, data, set()

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def err(self, k: str, problem: str) -> ConfigError:
        return ConfigError(self.source, self.key(k), problem)

    def raw(self, k: str, default: Any = None, required: bool = False) -> Any:
        self.used.add(k)
        if k not in self.data:
            if required:
                raise self.err(k, "is required")
            return default
        return self.data[k]

    def num(self, k: str, default: float | None = None, *, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False, required: bool = False) -> float:
        v = self.raw(k, default, required or default is None)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(k, f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.err(k, f"must be finite, got {v}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.err(k, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.err(k, f"must be <= {hi}, got {v}")
        return v

    def int_(self, k: str, default: int | None = None, *, lo: int | None = None) -> int:
        v = self.raw(k, default, default is None)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(k, f"expected an integer, got {v!r}")
        if lo is not None and v < lo:
            raise self.err(k, f"must be >= {lo}, got {v}")
        return v

    def bool_(self, k: str, default: bool) -> bool:
        v = self.raw(k, default)
        if not isinstance(v, bool):
            raise self.err(k, f"expected true or false, got {v!r}")
        return v

    def str_(self, k: str, default: str | None = None, *, choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(k, default, default is None)
        if not isinstance(v, str):
            raise self.err(k, f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.err(k, f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def vec2(self, k: str, default: tuple[float, float] | None = None) -> tuple[float, float]:
        v = self.raw(k, default, default is None)
        if (not isinstance(v, (list, tuple)) or len(v) != 2
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) for c in v)):
            raise self.err(k, f"expected [x, y] with two finite numbers, got {v!r}")
        return float(v[0]), float(v[1])

    def windows(self, k: str) -> tuple[tuple[float, float], ...]:
        v = self.raw(k, [])
        if not isinstance(v, list):
            raise self.err(k, f"expected a list of [start, end] pairs, got {v!r}")
        out = []
        for n, w in enumerate(v):
            if (not isinstance(w, list) or len(w) != 2
                    or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in w) or not w[0] < w[1]):
                raise ConfigError(self.source, f"{self.key(k)}[{n}]", f"expected [start, end] with start < end, got {w!r}")
            out.append((float(w[0]), float(w[1])))
        return tuple(out)

    def sub(self, k: str) -> "_Table":
        return _Table(self.source, self.key(k), self.raw(k, {}))

    def array(self, k: str) -> list["_Table"]:
        v = self.raw(k, [])
        if not isinstance(v, list):
            raise self.err(k, "expected an array of tables")
        return [_Table(self.source, f"{self.key(k)}[{n}]", item) for n, item in enumerate(v)]

    def close(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.err(unknown[0], "unknown key" + (f" (also: {', '.join(unknown[1:])})" if len(unknown) > 1 else ""))


def _limits(t: _Table, base: Limits) -> Limits:
    v_min = t.num("v_min", base.v_min, lo=0.0, lo_open=True)
    v_max = t.num("v_max", base.v_max, lo=0.0, lo_open=True)
    if v_min > v_max:
        raise t.err("v_min", f"must not exceed v_max ({v_min} > {v_max})")
    lim = Limits(
        v_min=v_min,
        v_max=v_max,
        a_max=t.num("a_max", base.a_max, lo=0.0, lo_open=True),
        omega_max=math.radians(t.num("yaw_rate_max_deg", math.degrees(base.omega_max), lo=0.0, lo_open=True)),
    )
    t.close()
    return lim


def _guidance(t: _Table, base: GuidanceParams, limits: Limits) -> GuidanceParams:
    direction = t.str_("direction", "ccw" if base.direction > 0 else "cw", choices=("ccw", "cw"))
    g = GuidanceParams(
        law=t.str_("law", base.law, choices=LAWS),
        radius=t.num("radius", base.radius, lo=0.0, lo_open=True),
        direction=1 if direction == "ccw" else -1,
        kp=t.num("kp", base.kp, lo=0.0, lo_open=True),
        ki=t.num("ki", base.ki, lo=0.0),
        mu=t.num("mu", base.mu, lo=0.0, lo_open=True),
        v_cruise=t.num("v_cruise", base.v_cruise, lo=0.0, lo_open=True),
        va_max=t.num("va_max", base.va_max, lo=0.0, lo_open=True),
        i_band=t.num("i_band", base.i_band, lo=0.0),
        i_max=t.num("i_max", base.i_max, lo=0.0),
        a_plan=t.num("a_plan", base.a_plan, lo=0.0, lo_open=True),
        k_coord=t.num("k_coord", base.k_coord, lo=0.0),
        vc_max=t.num("vc_max", base.vc_max, lo=0.0, lo_open=True),
        turn_margin=t.num("turn_margin", base.turn_margin, lo=0.0, lo_open=True, hi=1.0),
        k_psi=t.num("k_psi", base.k_psi, lo=0.0),
        slow_saturated_turns=t.bool_("slow_saturated_turns", base.slow_saturated_turns),
        fast_lo=t.num("fast_lo", base.fast_lo, lo=0.0),
        fast_hi=t.num("fast_hi", base.fast_hi, lo=0.0),
        station_band=t.num("station_band", base.station_band, lo=0.0, lo_open=True, hi=math.pi),
        fast_orbits=t.bool_("fast_orbits", base.fast_orbits),
        lvf_v0=t.num("lvf_v0", base.lvf_v0, lo=0.0, lo_open=True),
        lvf_k=t.num("lvf_k", base.lvf_k, lo=0.0),
        lvf_c=t.num("lvf_c", base.lvf_c, lo=0.0, lo_open=True),
        lvf_k_psi=t.num("lvf_k_psi", base.lvf_k_psi, lo=0.0, lo_open=True),
        wind_compensation=t.bool_("wind_compensation", base.wind_compensation),
        wind_tau=t.num("wind_tau", base.wind_tau, lo=0.0, lo_open=True),
        limits=limits,
    )
    if g.fast_hi < g.fast_lo:
        raise t.err("fast_hi", f"must be >= fast_lo ({g.fast_lo}), got {g.fast_hi}")
    t.close()
    return g


def _manoeuvre(t: _Table) -> Manoeuvre:
    speed = t.raw("speed")
    m = Manoeuvre(
        at=t.num("at", lo=0.0),
        label=t.str_("label", ""),
        speed=None if speed is None else t.num("speed", lo=0.0, hi=8.0),
        accel=t.num("accel", 0.5, lo=0.0, lo_open=True, hi=10.0),
        turn_deg=t.num("turn_deg", 0.0),
        yaw_rate_deg=t.num("yaw_rate_deg", 5.0, lo=0.0, lo_open=True, hi=10.0),
    )
    t.close()
    return m


def parse_scenario(text: str, source: str = "<string>", sets: tuple[str, ...] = ()) -> Scenario:
    """Read and validate a scenario file's text, after the `KEY=VALUE` assignments `sets` (Overrides.sets)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "(syntax)", str(exc)) from None
    _apply_sets(data, sets, source)
    top = _Table(source, "", data)
    version = top.int_("version")
    if version != CONFIG_VERSION:
        raise top.err("version", f"unsupported config version {version}; this software reads version {CONFIG_VERSION}")
    name = top.str_("name")
    description = top.str_("description", "")

    run = top.sub("run")
    duration = run.num("duration", lo=0.0, lo_open=True)
    dt = run.num("dt", 0.05, lo=0.0, lo_open=True, hi=1.0)
    seed = run.int_("seed", 0, lo=0)
    run.close()

    limits = _limits(top.sub("airframe"), Limits())
    gtab = top.sub("guidance")
    guidance = _guidance(gtab, GuidanceParams(), limits)

    dtab = top.sub("decision")
    decision = DecisionParams(
        t_pub=dtab.num("t_pub", DecisionParams.t_pub, lo=0.0, lo_open=True),
        dt_sync=dtab.num("dt_sync", DecisionParams.dt_sync, lo=0.0, lo_open=True),
        obs_timeout=dtab.num("obs_timeout", DecisionParams.obs_timeout, lo=0.0, lo_open=True),
        peer_timeout=dtab.num("peer_timeout", DecisionParams.peer_timeout, lo=0.0, lo_open=True),
        clock_correction=dtab.bool_("clock_correction", DecisionParams.clock_correction),
    )
    dtab.close()
    if decision.t_pub < dt:
        raise dtab.err("t_pub", f"must be >= run.dt ({decision.t_pub} < {dt})")

    stab = top.sub("sensor")
    sensor = SensorParams(
        rate_hz=stab.num("rate_hz", 10.0, lo=0.0, lo_open=True, hi=1.0 / dt),
        sigma_pos=stab.num("sigma_pos", 0.0, lo=0.0),
        sigma_speed=stab.num("sigma_speed", 0.0, lo=0.0),
        sigma_heading=stab.num("sigma_heading", 0.0, lo=0.0),
    )
    stab.close()

    uavs = []
    for ut in top.array("uav"):
        uid = ut.int_("id", lo=1)
        x, y = ut.vec2("position")
        speed = ut.num("speed", 15.0)
        if not limits.v_min <= speed <= limits.v_max:
            raise ut.err("speed", f"must be within airframe.v_min..v_max ({limits.v_min}..{limits.v_max}), got {speed}")
        law = ut.str_("law", guidance.law, choices=LAWS)
        uavs.append(UavSpec(
            id=uid, x=x, y=y,
            heading=math.radians(ut.num("heading_deg", 0.0)),
            speed=speed,
            guidance=guidance.with_law(law),
            limits=limits,
            sensor=replace(sensor, dropouts=ut.windows("dropouts")),
            clock_offset=ut.num("clock_offset", 0.0),
            adapter=ut.str_("adapter", "zenoh", choices=ADAPTERS),
            autopilot=ut.str_("autopilot", ""),
            command_link=ut.str_("command_link", ""),
        ))
        ut.close()
    if not uavs:
        raise top.err("uav", "at least one [[uav]] entry is required")
    ids = [u.id for u in uavs]
    if sorted(ids) != list(range(1, len(ids) + 1)):
        raise top.err("uav", f"ids must be 1..n without gaps or repeats, got {ids}")
    uavs.sort(key=lambda u: u.id)

    tt = top.sub("target")
    tx, ty = tt.vec2("position", (0.0, 0.0))
    manoeuvres = tuple(sorted((_manoeuvre(m) for m in tt.array("manoeuvre")), key=lambda m: m.at))
    target = TargetProfile(
        x0=tx, y0=ty,
        heading0_deg=tt.num("heading_deg", 0.0),
        speed0=tt.num("speed", 0.0, lo=0.0, hi=8.0),
        manoeuvres=manoeuvres,
    )
    tt.close()

    obstacles = []
    for ot in top.array("obstacle"):
        obstacles.append(Obstacle(center=ot.vec2("center"), radius=ot.num("radius", lo=0.0, lo_open=True),
                                  height=None if ot.raw("height") is None else ot.num("height", lo=0.0, lo_open=True)))
        ot.close()

    links: dict[tuple[int, int], LinkParams] = {}
    for lt in top.array("link"):
        src, dst = lt.int_("from", lo=1), lt.int_("to", lo=1)
        for k, v in (("from", src), ("to", dst)):
            if v not in ids:
                raise lt.err(k, f"no [[uav]] with id {v}")
        if src == dst or (src, dst) in links:
            raise lt.err("to", f"link {src} -> {dst} is a self-link or given twice")
        bt = lt.sub("burst")
        links[(src, dst)] = LinkParams(
            delay=lt.num("delay", 0.0, lo=0.0, hi=60.0),
            jitter=lt.num("jitter", 0.0, lo=0.0, hi=60.0),
            drop=lt.num("drop", 0.0, lo=0.0, hi=1.0),
            burst_p_enter=bt.num("p_enter", 0.0, lo=0.0, hi=1.0),
            burst_p_exit=bt.num("p_exit", 1.0, lo=0.0, hi=1.0),
            burst_drop=bt.num("drop", 1.0, lo=0.0, hi=1.0),
            partitions=lt.windows("partitions"),
        )
        bt.close()
        lt.close()

    mavlink = _mavlink(top.sub("mavlink"))
    vt = top.sub("vehicle")
    vsource = vt.str_("source", "sim", choices=VEHICLE_SOURCES)
    vmodel = vt.str_("model", "unicycle", choices=VEHICLE_MODELS)
    fdm_rate = vt.num("rate_hz", 120.0, lo=0.0, lo_open=True, hi=2000.0)
    vt.close()
    if vmodel != "unicycle" and vsource != "sim":
        raise ConfigError(source, "vehicle.model", f"{vmodel!r} is a model the world flies; with source = {vsource!r} "
                          "the autopilots fly their own")
    if abs(fdm_rate * dt - round(fdm_rate * dt)) > 1e-6 or round(fdm_rate * dt) < 1:
        raise ConfigError(source, "vehicle.rate_hz", f"{fdm_rate} Hz is not a whole number of steps per tick of {dt} s")
    wt = top.sub("wind")
    wind = WindParams(
        speed=wt.num("speed", 0.0, lo=0.0, hi=30.0),
        from_deg=wt.num("from_deg", 0.0, lo=-360.0, hi=360.0),
        turbulence=wt.str_("turbulence", "none", choices=tuple(W20)),
        altitude=wt.num("altitude", mavlink.altitude, lo=0.0, lo_open=True),
    )
    wt.close()
    if wind.active and vsource != "sim":
        raise ConfigError(source, "wind", f"[vehicle] source = {vsource!r}: the autopilots' own simulator has the wind "
                          "(SITL: [sitl.params] SIM_WIND_SPD, SIM_WIND_DIR, SIM_WIND_TURB)")
    if wind.speed >= limits.v_min:
        raise ConfigError(source, "wind.speed", f"{wind.speed} m/s is not below airframe.v_min ({limits.v_min} m/s): "
                          "the UAVs could not hold a circle against it")
    sitl = _sitl(top.sub("sitl"))
    if vsource != "sim":  # real autopilots: every agent flies its own through MAVLink, positions are geodetic
        if mavlink.enabled:
            raise ConfigError(source, "mavlink.enabled", "the world's simulated MAVLink vehicles and "
                              f"[vehicle] source = {vsource!r} exclude each other")
        if mavlink.command != "guided" or mavlink.position != "global":
            raise ConfigError(source, "mavlink.command", "autopilots are flown with command = \"guided\" and "
                              "position = \"global\" (each autopilot's local frame has its own origin)")
        for n, u in enumerate(uavs):
            if vsource == "mavlink" and not (u.autopilot and u.command_link):
                raise ConfigError(source, f"uav[{n}].autopilot",
                                  "[vehicle] source = \"mavlink\" needs autopilot and command_link URLs for every UAV")
        uavs = [replace(u, adapter="mavlink") for u in uavs]
    for n, u in enumerate(uavs):
        if u.adapter == "mavlink" and not mavlink.enabled and vsource == "sim":
            raise ConfigError(source, f"uav[{n}].adapter", "'mavlink' needs [mavlink] enabled = true (the world's vehicles)")
        if mavlink.enabled and mavlink.base_port + u.id > 65535:
            raise ConfigError(source, "mavlink.base_port", f"UAV {u.id} would listen on port {mavlink.base_port + u.id} > 65535")

    ft = top.sub("target_filter")
    target_filter = FilterParams(
        model=ft.str_("model", "raw", choices=FILTER_MODELS),
        accel_psd=ft.num("accel_psd", FilterParams.accel_psd, lo=0.0, lo_open=True),
        sigma_pos=ft.num("sigma_pos", sensor.sigma_pos if sensor.sigma_pos > 0 else FilterParams.sigma_pos, lo=0.0, lo_open=True),
        sigma_vel0=ft.num("sigma_vel0", FilterParams.sigma_vel0, lo=0.0, lo_open=True),
        gate=ft.num("gate", FilterParams.gate, lo=0.0, lo_open=True),
        turn_psd=ft.num("turn_psd", FilterParams.turn_psd, lo=0.0, lo_open=True),
        mode_accel_psd=ft.num("mode_accel_psd", FilterParams.mode_accel_psd, lo=0.0, lo_open=True),
        sigma_turn0=ft.num("sigma_turn0", FilterParams.sigma_turn0, lo=0.0, lo_open=True),
        sojourn_cv=ft.num("sojourn_cv", FilterParams.sojourn_cv, lo=0.0, lo_open=True),
        sojourn_ct=ft.num("sojourn_ct", FilterParams.sojourn_ct, lo=0.0, lo_open=True),
        measure_heading=ft.bool_("measure_heading", False) if "measure_heading" in ft.data else None,  # absent: the model says
        sigma_speed=ft.num("sigma_speed", sensor.sigma_speed if sensor.sigma_speed > 0 else FilterParams.sigma_speed,
                           lo=0.0, lo_open=True),
        sigma_heading=ft.num("sigma_heading", sensor.sigma_heading if sensor.sigma_heading > 0 else FilterParams.sigma_heading,
                             lo=0.0, lo_open=True),
    )
    ft.close()
    formation = top.sub("formation")
    phasing = _phasing(formation)
    graph = _graph(formation, tuple(ids))

    mt = top.sub("metrics")
    metrics = MetricsParams(
        band=mt.num("band", 2.0, lo=0.0, lo_open=True),
        window_before=mt.num("window_before", 0.0, lo=0.0),
        window_after=mt.num("window_after", 50.0, lo=0.0, lo_open=True),
        phase_fraction=mt.num("phase_fraction", 0.05, lo=0.0, lo_open=True, hi=1.0),
        phase_band_deg=mt.num("phase_band_deg", 10.0, lo=0.0, lo_open=True, hi=180.0),
        windows=mt.windows("windows"),
        reacquire_after=mt.num("reacquire_after", 30.0, lo=0.0),
    )
    mt.close()
    paper = top.raw("paper", {})
    if not isinstance(paper, dict):
        raise top.err("paper", "expected a table of the paper's reported figures")
    top.close()
    return Scenario(
        name=name, source=source, description=description, duration=duration, dt=dt, seed=seed,
        decision=decision, uavs=tuple(uavs), target=target, obstacles=tuple(obstacles),
        metrics=metrics, links=links, paper=paper, text=text, mavlink=mavlink,
        target_filter=target_filter, graph=graph, phasing=phasing, vehicle_source=vsource, sitl=sitl, wind=wind,
        vehicle_model=vmodel, fdm_rate=fdm_rate,
    )


def _phasing(t: _Table) -> PhasingParams:
    """[formation] phasing = "paper" | "occlusion_aware", with its limits (agents/guidance/phasing.py)."""
    d = PhasingParams()
    p = PhasingParams(
        mode=t.str_("phasing", d.mode, choices=PHASINGS),
        max_bend_deg=t.num("max_bend_deg", d.max_bend_deg, lo=0.0, hi=180.0),
        bend_step_deg=t.num("bend_step_deg", d.bend_step_deg, lo=0.0, lo_open=True, hi=180.0),
        min_separation_deg=t.num("min_separation_deg", d.min_separation_deg, lo=0.0, hi=180.0),
        horizon=t.num("phasing_horizon", d.horizon, lo=0.0, lo_open=True, hi=600.0),
        sample=t.num("phasing_sample", d.sample, lo=0.0, lo_open=True),
        every=t.num("phasing_every", d.every, lo=0.0, lo_open=True),
        hysteresis=t.num("phasing_hysteresis", d.hysteresis, lo=0.0),
        approach_push=t.num("approach_push", d.approach_push, lo=0.0),
        approach_push_range=t.num("approach_push_range", d.approach_push_range, lo=0.0, lo_open=True),
        approach_margin=t.num("approach_margin", d.approach_margin, lo=0.0),
        approach_consensus=t.bool_("approach_consensus", d.approach_consensus),
        shadow_hold=t.num("shadow_hold", d.shadow_hold, lo=0.0),
        shadow_hold_band_deg=t.num("shadow_hold_band_deg", d.shadow_hold_band_deg, lo=0.0, hi=180.0),
        shadow_queue_band_deg=t.num("shadow_queue_band_deg", d.shadow_queue_band_deg, lo=0.0, hi=180.0),
    )
    if p.sample > p.horizon:
        raise t.err("phasing_sample", f"must be at most phasing_horizon ({p.horizon:g} s), got {p.sample:g}")
    return p


def _graph(t: _Table, ids: tuple[int, ...]) -> dict[int, tuple[int, ...]] | None:
    """[formation] graph = "complete" | "ring" | "edges" (with edges = [[from, to], ...]: `to` listens to `from`)."""
    kind = t.str_("graph", "complete", choices=("complete", "ring", "edges"))
    raw_edges = t.raw("edges")
    if (raw_edges is None) != (kind != "edges"):
        raise t.err("edges", "give edges exactly when graph = \"edges\"")
    g: dict[int, tuple[int, ...]] | None = None
    if kind == "ring":
        g = comm_graph.ring(ids)
    elif kind == "edges":
        if not isinstance(raw_edges, list):
            raise t.err("edges", f"expected a list of [from, to] pairs, got {raw_edges!r}")
        edges = []
        for n, e in enumerate(raw_edges):
            if (not isinstance(e, list) or len(e) != 2 or any(isinstance(v, bool) or not isinstance(v, int) for v in e)
                    or e[0] not in ids or e[1] not in ids or e[0] == e[1]):
                raise ConfigError(t.source, f"{t.key('edges')}[{n}]", f"expected [from, to], two different UAV ids of {list(ids)}, got {e!r}")
            edges.append((e[0], e[1]))
        g = comm_graph.from_edges(ids, edges)
        if not comm_graph.strongly_connected(g):
            raise t.err("edges", "the graph must be strongly connected (every UAV's phase must reach every other)")
    t.close()
    return g


def _sitl(t: _Table) -> SitlParams:
    d = SitlParams()
    pt = t.sub("params")
    params = []
    for name in sorted(pt.data):
        if not name.replace("_", "").isalnum() or not name.isupper() or len(name) > 16:
            raise pt.err(name, "an ArduPilot parameter name: upper-case letters, digits and _, at most 16")
        params.append((name, pt.num(name)))
    pt.close()
    p = SitlParams(
        model=t.str_("model", d.model),
        defaults=t.str_("defaults", d.defaults),
        instance_base=t.int_("instance_base", d.instance_base, lo=0),
        altitude_step=t.num("altitude_step", d.altitude_step, lo=0.0),
        params=tuple(params),
        ready_timeout=t.num("ready_timeout", d.ready_timeout, lo=0.0, lo_open=True),
    )
    t.close()
    return p


def _mavlink(t: _Table) -> MavlinkParams:
    d = MavlinkParams()
    enabled = t.raw("enabled", d.enabled)
    signing = t.raw("signing", d.signing)
    for k, v in (("enabled", enabled), ("signing", signing)):
        if not isinstance(v, bool):
            raise t.err(k, f"expected true or false, got {v!r}")
    origin = t.raw("origin", list(d.origin))
    if (not isinstance(origin, list) or len(origin) != 3
            or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) for c in origin)
            or not -90.0 <= origin[0] <= 90.0 or not -180.0 <= origin[1] <= 180.0):
        raise t.err("origin", f"expected [lat (-90..90), lon (-180..180), alt] in degrees and metres, got {origin!r}")
    p = MavlinkParams(
        enabled=enabled,
        host=t.str_("host", d.host),
        base_port=t.int_("base_port", d.base_port, lo=1024),
        origin=(float(origin[0]), float(origin[1]), float(origin[2])),
        altitude=t.num("altitude", d.altitude, lo=0.0, lo_open=True),
        command=t.str_("command", d.command, choices=MAVLINK_COMMANDS),
        position=t.str_("position", d.position, choices=("local", "global")),
        signing=signing,
        heartbeat_timeout=t.num("heartbeat_timeout", d.heartbeat_timeout, lo=0.0, lo_open=True),
        ack_timeout=t.num("ack_timeout", d.ack_timeout, lo=0.0, lo_open=True),
    )
    for k in ("key", "secret", "signing_key", "password"):
        if k in t.data:
            raise t.err(k, "secrets do not belong in a config file: give the signing key with --mavlink-key FILE "
                           "or the STANDOFF_MAVLINK_KEY environment variable")
    t.close()
    return p


def text_with_duration(text: str, duration: float) -> str:
    """A scenario file's text with [run] duration set to `duration` [s] (a shortened or lengthened copy of a run)."""
    lines = [ln for ln in text.splitlines() if not ln.strip().startswith("duration")]
    return "\n".join(lines).replace("[run]", f"[run]\nduration = {float(duration)!r}", 1) + "\n"


def load_scenario(path: str | Path, overrides: Overrides | None = None) -> Scenario:
    """Read and validate a scenario file, with the command line's `overrides`; a missing or unreadable file is a
    ConfigError too."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(p), "(file)", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(str(p), "(file)", f"cannot read: {exc}") from None
    return (overrides or Overrides()).apply(text, str(p))

