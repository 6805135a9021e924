"""`standoff launch`: start world, agents and recorder as separate processes, watch, stop, report.

Every child runs in its own process group (so a stop reaches everything it started) with
its log in `<recording>.logs/<name>.log`. Supervision, as ROS 2 launch does it per node:
when an agent dies the others keep flying; the death is logged, published on `launch/event`
(so it is in the recording, in Foxglove's event log and in the summary) and, with
`--respawn`, the process is started again after a back-off that doubles each time
(`--respawn-delay`, capped at RESPAWN_CAP), at most `--respawn-limit` times; a returning
agent rejoins (lockstep: at the world's newest tick). A dead world ends the run unless it is
respawned (the agents then start over with it); a dead recorder is not respawned (a new one
would overwrite the file): the run goes on and the cut file is recovered for the metrics.
Everything is stopped — SIGINT, then SIGKILL after a grace period — on completion and on
Ctrl-C. The metrics it prints are computed from the recording, with the same metrics module
as `standoff sim`.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from protocol.codec import DecodeError, decode, encode
from protocol.keys import Keys
from protocol.messages import EVENT_DIED, EVENT_GAVE_UP, EVENT_RESPAWNED, Event
from configs.scenario import ConfigError, Scenario, load_scenario
from standoff.metrics import summarize
from standoff.netns import Hosts
from standoff.recording import check_file, load_recording, recover
from standoff.scenario_args import overrides_of
from standoff.tables import Progress
from runtime.transport import free_tcp_port, open_session, subscribe
from simworld.node import STARTUP_TIMEOUT as WORLD_STARTUP_TIMEOUT

log = logging.getLogger("standoff.launch")
GRACE = 5.0  # [s] between SIGINT and SIGKILL when stopping a child
FINISH_TIMEOUT = 20.0  # [s] for agents and recorder to finish after the world is done
RESPAWN_CAP = 30.0  # [s] longest back-off before a respawn
CLEAN_EXIT_GRACE = 2.0  # [s] an agent's clean exit counts as a death only if the run is not over this long after


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[bytes]
    log_path: Path
    log_file: IO[bytes]

    def tail(self, n: int = 8) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


def parse_only(text: str | None, sc: Scenario, view: bool = False) -> list[str]:
    """Names of the processes to start: world, agent:<i>..., record (and view, with --foxglove)."""
    every = ["record", *(["view"] if view else []), *(f"agent:{i}" for i in sc.uav_ids), "world"]
    if not text:
        return every
    want = [x.strip() for x in text.split(",") if x.strip()]
    bad = [w for w in want if w not in every]
    if bad:
        raise ValueError(f"--only: unknown process(es) {bad}; choose from {', '.join(every)}")
    return [p for p in every if p in want]


def start(name: str, argv: list[str], logdir: Path, append: bool = False, cwd: Path | None = None) -> Child:
    logdir.mkdir(parents=True, exist_ok=True)
    path = logdir / f"{name.replace(':', '')}.log"
    f = open(path, "ab" if append else "wb")  # a respawned process continues its log
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True, env=env,
                            cwd=cwd)
    log.info("started %s (pid %d): %s", name, proc.pid, " ".join(argv))
    return Child(name, proc, path, f)


def stop_all(children: list[Child]) -> None:
    for c in children:
        if c.proc.poll() is None:
            try:
                os.killpg(c.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + GRACE
    for c in children:
        try:
            c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop within %.0f s: SIGKILL", c.name, GRACE)
            try:
                os.killpg(c.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            c.proc.wait()
        c.log_file.close()


def cpu_load() -> subprocess.Popen[bytes]:
    """One busy process at normal priority (a competing load for real-time runs), in its own process group."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


SITL_ENV = "STANDOFF_SITL"


def sitl_binary(args: argparse.Namespace, config: str) -> Path:
    """The ArduPlane SITL binary: --sitl PATH, else $STANDOFF_SITL."""
    text = getattr(args, "sitl", None) or os.environ.get(SITL_ENV)
    if not text:
        raise ValueError(f"{config}: [vehicle] source = \"sitl\" needs the ArduPilot SITL binary: give --sitl PATH "
                         f"or set ${SITL_ENV}")
    path = Path(text).expanduser().resolve()  # each instance runs in its own folder: a relative path would not be found
    if not path.is_file() or not os.access(path, os.X_OK):
        raise ValueError(f"--sitl {text}: not an executable file")
    return path


def sitl_commands(sc: Scenario, args: argparse.Namespace, logdir: Path) -> dict[str, tuple[list[str], Path]]:
    """One ArduPilot SITL instance per UAV: (command, working folder), by process name "sitl:<i>".

    Instance instance_base + i - 1 (its ports 5760 + 10 k ...), its own folder (SITL writes eeprom.bin, logs/ and
    terrain/ into its working directory), a wiped eeprom, system id i, home at the UAV's start position and
    heading (through the scenario's geodetic origin), and the scenario's parameter overrides in a file of its own.
    """
    from protocol.frames import GeoOrigin, heading_to_yaw

    binary = sitl_binary(args, args.config)
    origin = GeoOrigin(*sc.mavlink.origin)
    # (absolute: each instance runs in its own folder, where a path relative to ours would not be found)
    base_defaults = str(Path(sc.sitl.defaults).resolve()) if sc.sitl.defaults else str(binary.with_name("plane.parm"))
    out = {}
    for u in sc.uavs:
        folder = (logdir / f"sitl{u.id}").resolve()
        folder.mkdir(parents=True, exist_ok=True)
        params = {"TKOFF_ALT": sc.altitude_of(u.id), **dict(sc.sitl.params)}
        (folder / "standoff.parm").write_text("".join(f"{k} {v:g}\n" for k, v in params.items()))
        lat, lon, _ = origin.to_geodetic(u.x, u.y, 0.0)
        compass = math.degrees(heading_to_yaw(u.heading)) % 360.0
        out[f"sitl:{u.id}"] = ([str(binary), "--model", sc.sitl.model, "--speedup", "1", "-w",
                                "--defaults", f"{base_defaults},{folder / 'standoff.parm'}",
                                "-I", str(sc.sitl.instance(u.id)), "--sysid", str(u.id),
                                "--home", f"{lat:.8f},{lon:.8f},{origin.alt:.2f},{compass:.1f}"], folder)
    return out


def infrastructure(name: str) -> bool:
    """Processes that serve the run and do not end with it: the secure router, the autopilots."""
    return name == "router" or name.startswith("sitl:")


def host_of(name: str) -> str:
    """--netns: the host a process runs on (world, recorder and viewer share one; each agent has its own)."""
    return f"a{name[6:]}" if name.startswith("agent:") else "w"


def exit_text(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exited with code {rc}"


class Supervisor:
    """Watches the children; reports deaths and respawns as events; restarts with back-off when told to."""

    def __init__(self, children: list[Child], argv: dict[str, list[str]], logdir: Path, args: argparse.Namespace,
                 publish: Any) -> None:
        self.children = {c.name: c for c in children}
        self.argv, self.logdir, self.publish = argv, logdir, publish
        self.respawn = bool(getattr(args, "respawn", False))
        self.limit = int(getattr(args, "respawn_limit", 3))
        self.delay = float(getattr(args, "respawn_delay", 1.0))
        self.restarts: dict[str, int] = {}
        self.pending: dict[str, float] = {}  # name -> monotonic time of its respawn
        self.handled: set[int] = set()  # pids whose end was dealt with
        self.ended: dict[int, float] = {}  # pid -> [s, monotonic] when its clean exit was first seen
        self.dead: list[Child] = []  # ended incarnations (their log files are closed at the end)
        self.events: list[Event] = []
        self.recorder_died = False

    def _event(self, t: float, name: str, what: str, code: int, detail: str) -> None:
        ev = Event(t, name, what, code, detail)
        self.events.append(ev)
        (log.warning if what != EVENT_RESPAWNED else log.info)("%s %s (%s) at %.1f s", name, what, detail, t)
        self.publish(ev)

    def poll(self, t: float, run_over: bool) -> str:
        """Deal with every child that ended; returns the reason the whole run must stop ('' if none)."""
        for name, c in list(self.children.items()):
            rc = c.proc.poll()
            if rc is None or c.proc.pid in self.handled:
                continue
            if rc == 0 and (name == "world" or run_over or name in ("record", "view")):
                self.handled.add(c.proc.pid)
                continue  # a normal end
            if rc == 0 and time.monotonic() - self.ended.setdefault(c.proc.pid, time.monotonic()) < CLEAN_EXIT_GRACE:
                continue  # an agent that saw the final clock a moment before we did: wait and see
            self.handled.add(c.proc.pid)
            if name == "router":
                return f"the secure router {exit_text(rc)}; last log lines:\n{c.tail()}"
            if name.startswith("sitl:"):
                return f"the autopilot {name} {exit_text(rc)}; last log lines:\n{c.tail()}"
            why = exit_text(rc) if rc != 0 else "exited before the run was over"
            n = self.restarts.get(name, 0)
            if self.respawn and name not in ("record", "view") and not run_over and n < self.limit:
                wait = min(self.delay * 2 ** n, RESPAWN_CAP)
                self.pending[name] = time.monotonic() + wait
                self._event(t, name, EVENT_DIED, rc, f"{why}; respawn {n + 1} of {self.limit} in {wait:g} s")
                continue
            left = (f"respawned {n} times, the limit" if self.respawn and n >= self.limit else
                    "recorders are not respawned" if name == "record" else "no --respawn")
            self._event(t, name, EVENT_DIED, rc, f"{why}; {left}")
            if self.respawn and n >= self.limit:
                self._event(t, name, EVENT_GAVE_UP, rc, f"not respawned again after {n} respawns")
            if name == "world" and not run_over:
                return f"the world {why}; last log lines:\n{c.tail()}"
            if name == "record":
                self.recorder_died = True
        return ""

    def respawn_due(self, t: float, run_over: bool) -> None:
        for name, at in list(self.pending.items()):
            if run_over:
                del self.pending[name]
            elif time.monotonic() >= at:
                del self.pending[name]
                self.dead.append(self.children[name])
                self.children[name] = start(name, self.argv[name], self.logdir, append=True)
                self.restarts[name] = self.restarts.get(name, 0) + 1
                self._event(t, name, EVENT_RESPAWNED, 0, f"respawn {self.restarts[name]} of {self.limit}")

    def running(self) -> list[Child]:
        return [c for c in self.children.values() if c.proc.poll() is None]

    def all(self) -> list[Child]:
        return [*self.dead, *self.children.values()]


def stalled_text(tick: int, after: float, running: list[Child]) -> str:
    """Why a run was stopped for making no progress, with the last lines of every process still running."""
    tails = "\n".join(f"--- {c.name}:\n{c.tail()}" for c in running)
    where = f"world at tick {tick}" if tick >= 0 else "no tick yet: stuck starting up"
    return f"the run is stuck: no new tick for {after:.0f} s ({where}); last log lines:\n{tails}"


def wait_listening(endpoint: str, timeout: float) -> None:
    """Until something accepts TCP connections on the endpoint's host:port (the router is up)."""
    import socket

    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the secure router did not come up on {endpoint} within {timeout:.0f} s") from None
            time.sleep(0.1)


def main(args: argparse.Namespace) -> int:
    ov = overrides_of(args)
    sc = load_scenario(args.config, ov)
    only = parse_only(args.only, sc, view=args.foxglove is not None)
    run = args.run or sc.name
    out = Path(args.output or f"recordings/{run}.mcap")
    logdir = out.with_suffix(".logs")
    hosts: Hosts | None = None
    if getattr(args, "netns", False):
        if (args.secure or args.only or args.listen or args.connect or args.peer_listen or args.adapter == "mavlink"
                or any(u.adapter == "mavlink" for u in sc.uavs)):
            raise ValueError("--netns places every process itself: it does not go with --secure, --only, --listen, "
                             "--connect, --peer-listen or MAVLink adapters")
        hosts = Hosts(("w", *(f"a{i}" for i in sc.uav_ids))).__enter__()  # left in the finally below
    world_ep = (f"tcp/{hosts.addrs['w']}:7447" if hosts else args.listen[0] if args.listen
                else f"tcp/127.0.0.1:{free_tcp_port()}")
    connect = args.connect or [world_ep]
    secure_dir: Path | None = None
    secure: list[str] = []
    if args.secure:  # a router with the ACL; everyone a TLS client of it (secure.py)
        from runtime.secure import make_secure_dir

        keep = bool(args.secure_dir)  # given: made there and kept (e.g. to audit); else a temporary one, removed after
        secure_dir = Path(args.secure_dir) if keep else Path(tempfile.mkdtemp(prefix="standoff-secure-"))
        if keep and secure_dir.exists() and any(secure_dir.iterdir()):
            raise ValueError(f"--secure-dir {secure_dir}: must be new or empty (launch --secure makes fresh credentials)")
        make_secure_dir(secure_dir, run, sc.uav_ids)
        world_ep = f"tls/localhost:{free_tcp_port()}"
        connect = [world_ep]
        secure = ["--secure-dir", str(secure_dir)]
    base = [sys.executable, "-m", "standoff.cli"]
    # Everyone waits for the world and all agents, wherever they run; and for the recorder when
    # it runs here (or --expect names it, for a recorder on another machine).
    expect = args.expect or ("world,agents,record" if "record" in only else "world,agents")
    common = ["--run", run, "--mode", args.mode, "--expect", expect] + secure
    rt = ["--realtime"] if args.realtime else []
    overrides = ov.args()  # every process reads the file with the same changes (and the recorder records them)
    flight = overrides + (["--mavlink-key", args.mavlink_key] if args.mavlink_key else [])
    if args.verbose:
        base.append("-" + "v" * args.verbose)
    def peer_net(name: str) -> list[str]:
        listen = args.peer_listen
        if hosts is not None:  # each process listens on its own host's address
            listen = [f"tcp/{hosts.addrs[host_of(name)]}:0"]
        return [a for ep in connect for a in ("--connect", ep)] + [a for ep in listen for a in ("--listen", ep)]

    def where(name: str) -> list[str]:
        return hosts.prefix(host_of(name)) if hosts is not None else []

    argv: dict[str, list[str]] = {}
    for name in only:
        if name == "record":
            argv[name] = where(name) + base + ["record", args.config, "-o", str(out)] + overrides + common + rt + peer_net(name)
        elif name == "view":
            argv[name] = where(name) + base + ["view", args.config, "--port", str(args.foxglove)] + common + peer_net(name)
        elif name.startswith("agent:"):
            argv[name] = where(name) + base + ["agent", args.config, "--id", name[6:]] + common + rt + flight + peer_net(name)
        else:
            # the world waits for the recorder and a viewer too when they are expected (here or, e.g. an outside client
            # of the protocol, elsewhere): tick 0 is then the first thing they see
            expected = expect.split(",")
            waits = ",".join(["agents", *(["record"] if "record" in expected else []),
                              *(["view"] if "view" in only or "view" in expected else [])])
            argv[name] = (where(name) + base + ["world", args.config, "--listen", world_ep, "--wait-for", waits] + common + rt
                          + flight + (["--connect", world_ep] if secure else []))
    children: list[Child] = []
    sitl = sitl_commands(sc, args, logdir) if sc.vehicle_source == "sitl" and not args.only else {}
    if sc.autopilots and not args.realtime:
        raise ValueError(f"{args.config}: [vehicle] source = {sc.vehicle_source!r}: autopilots fly in real time; add --realtime")
    loads = [cpu_load() for _ in range(getattr(args, "cpu_load", 0) or 0)]  # competing busy processes, if asked
    reason = ""
    progress = Progress(f"{run} ({'real time' if args.realtime else 'lockstep'})")
    watcher = None
    sup: Supervisor | None = None
    try:
        if secure_dir is not None:
            children.append(start("router", base + ["router", "--secure-dir", str(secure_dir), "--listen", world_ep], logdir))
            wait_listening(world_ep, 20.0)
        for name, (cmd, cwd) in sitl.items():  # the autopilots first: the world connects to them
            children.append(start(name, cmd, logdir, cwd=cwd))
        for name in only:
            children.append(start(name, argv[name], logdir))
        watch_listen = [f"tcp/{hosts.addrs['root']}:0"] if hosts else args.peer_listen or ["tcp/127.0.0.1:0"]
        watch_args = argparse.Namespace(connect=connect, listen=watch_listen,
                                        mode=args.mode, run=run, secure_dir=secure_dir, user="launch")
        watcher = open_session(watch_args)
        latest = {"tick": -1, "t": 0.0, "done": False}  # tick -1: no clock seen yet

        def on_clock(s: Any) -> None:
            try:
                c = decode(s.payload.to_bytes()).body
            except DecodeError:
                return
            latest["tick"], latest["t"], latest["done"] = c.tick, c.t, latest["done"] or c.done

        clock_sub = subscribe(watcher.declare_subscriber, Keys(run).clock, on_clock)
        event_pub = watcher.declare_publisher(Keys(run).event)
        sup = Supervisor(children, argv, logdir, args, lambda ev: event_pub.put(encode(ev, latest["tick"])))
        finish_deadline = None
        seen_tick, seen_at = -1, time.monotonic()
        # Before the first clock the processes start, meet and (autopilots) arm: the world gives up on that by
        # itself after its own start-up timeouts; the watchdog allows those plus its own.
        first_tick_budget = args.stall_timeout + WORLD_STARTUP_TIMEOUT + (sc.sitl.ready_timeout if sc.autopilots else 0.0)
        while True:
            time.sleep(0.1)
            progress(max(0, min(latest["tick"], sc.ticks)), sc.ticks)
            world = sup.children.get("world")
            run_over = bool(latest["done"]) or (world is not None and world.proc.poll() == 0)
            reason = sup.poll(latest["t"], run_over)
            if reason:
                break
            if latest["tick"] != seen_tick:
                seen_tick, seen_at = latest["tick"], time.monotonic()
            elif not run_over and time.monotonic() - seen_at > (args.stall_timeout if seen_tick >= 0 else first_tick_budget):
                # (the world's own barrier gives up on a silent agent after 10 s; much longer is a stuck run)
                reason = stalled_text(seen_tick, time.monotonic() - seen_at, sup.running())
                break
            sup.respawn_due(latest["t"], run_over)
            if not sup.pending and not [c for c in sup.running() if not infrastructure(c.name)]:
                break
            if run_over:
                finish_deadline = finish_deadline or time.monotonic() + FINISH_TIMEOUT
                if time.monotonic() > finish_deadline:
                    late = [c.name for c in sup.running() if not infrastructure(c.name)]
                    log.warning("%s still running %.0f s after the world finished; stopping them", late, FINISH_TIMEOUT)
                    break
        clock_sub.close(1.0)  # [s] the clocks still queued say nothing more
        del event_pub
    except KeyboardInterrupt:
        reason = "interrupted (Ctrl-C)"
    finally:
        if watcher is not None:
            watcher.close()
        everyone = sup.all() if sup is not None else children
        for p in loads:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        stop_all([c for c in everyone if not infrastructure(c.name)])
        stop_all([c for c in everyone if c.name.startswith("sitl:")])  # after the world has let go of them
        stop_all([c for c in everyone if c.name == "router"])  # last: the others' sessions go through it
        if secure_dir is not None and not args.secure_dir:
            shutil.rmtree(secure_dir, ignore_errors=True)  # passwords and keys live only as long as the run
        if hosts is not None:
            hosts.__exit__()
    if reason:
        print(f"standoff launch: {reason}", file=sys.stderr)
        print(f"logs: {logdir}", file=sys.stderr)
        return 130 if reason.startswith("interrupted") else 1
    if "record" not in only:
        print(f"done ({', '.join(only)}); no recorder was started here, so no metrics")
        return 0
    if sup is not None and sup.recorder_died:
        try:
            check_file(out)
        except ConfigError:
            cut, out = out, out.with_suffix(".recovered.mcap")
            rec = recover(cut, out)
            print(f"the recorder died: recovered {rec.messages} messages of {cut} into {out}", file=sys.stderr)
    rsc, tr = load_recording(out)
    summary = summarize(rsc, tr)
    summary["recording"] = str(out)
    if sup is not None and sup.recorder_died:  # the recording lacks what happened after its recorder died
        summary["launch_events"] = [vars(e) for e in sup.events]
    check_failed = False
    if args.check_sim:
        import numpy as np

        from standoff.runner import run_scenario

        ref = run_scenario(rsc)
        same_shape = ref.pos.shape == tr.pos.shape
        diff = float(np.max(np.abs(ref.pos - tr.pos))) if same_shape else float("inf")
        summary["max_position_difference_vs_sim_m"] = diff
        check_failed = not args.realtime and not diff <= 1e-9
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        from standoff.report import metrics_table

        print(metrics_table(summary))
        print(f"\nrecording: {out}  (logs: {logdir})")
        print(f"  figures and summary: standoff report {out}; in Foxglove: open it with the layout configs/foxglove/standoff.json")
        if args.check_sim:
            verdict = "identical" if summary["max_position_difference_vs_sim_m"] == 0 else (
                "FAILED" if check_failed else "within 1e-9 m")
            print(f"same config in-process (standoff sim): max position difference "
                  f"{summary['max_position_difference_vs_sim_m']:.3g} m -> {verdict}")
    return 1 if check_failed else 0
