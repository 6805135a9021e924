"""`standoff faults CONFIG`: the scenario over a matrix of link and process faults, measured and published.

Every cell is a real run (separate processes over Zenoh, seeded, lockstep unless said),
started through `standoff launch`, with the fault put in the config (link delay, jitter,
drop, Gilbert-Elliott bursts, a partition, clock offsets) or done to a process from
outside (SIGKILL + restart of an agent, SIGSTOP/SIGCONT past the lease, SIGKILL of the
recorder, a restart of the world while the agents stay up). For each cell: processes that
ended cleanly, tau_decision against its bound (and whether the bound should hold there),
continuity, range and phase error, tuples dropped and discarded, and whether the recording
was complete. The table goes to docs/FAULTS.md with the command that made it.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from configs.scenario import ConfigError, Overrides, Scenario, load_scenario, text_with_duration
from standoff.metrics import summarize
from standoff.recording import check_file, load_recording, recover
from standoff.tables import Progress, table
from runtime.session_config import LEASE_MS
from runtime.transport import free_tcp_port

log = logging.getLogger("standoff.faults")
CLI = [sys.executable, "-m", "standoff.cli"]
REALTIME_SPAN = 80.0  # [s] clock-offset cells run in real time for this long (S3's first role change is at 65 s)
REALTIME_DURATION = 120.0  # [s] `--realtime`: each link cell runs this long in real time (the matrix in < 20 min)
FAULT_AT = 0.3  # process faults happen at this fraction of the run
LINK_CELLS_REALTIME = ("baseline", "delay_half", "delay_double", "jitter", "drop_0.3", "burst", "partition")


@dataclass(frozen=True)
class Cell:
    name: str
    what: str
    bound: str  # "holds", "no guarantee", "must not hold" (tuples all discarded: no decision at all)
    links: dict[str, Any] = field(default_factory=dict)  # [[link]] fields, both directions
    clock_offset: float = 0.0  # [s] UAV 2's clock (real time)
    process: str = ""  # "", "agent_restart", "agent_freeze", "recorder_kill", "world_restart"
    correction: bool = False  # [decision] clock_correction: peer times on the receiver's clock by the measured offset
    realtime: bool = False  # run in real time (clock offsets always do; `--realtime` the link cells too)


def cells(sc: Scenario, duration: float | None = None, realtime: bool = False) -> list[Cell]:
    """The matrix; with `realtime`, the link cells (and the clock cells, real time anyway) only, all in real time."""
    every = _cells(sc, duration or sc.duration)
    if not realtime:
        return every
    return [replace(c, realtime=True) for c in every if c.name in LINK_CELLS_REALTIME or c.clock_offset]


def _cells(sc: Scenario, duration: float) -> list[Cell]:
    ds = sc.decision.dt_sync
    mid = 0.5 * duration
    return [
        Cell("baseline", "no fault", "holds"),
        Cell("delay_half", f"delay {0.5 * ds:g} s (0.5 dt_sync)", "holds", {"delay": 0.5 * ds}),
        Cell("delay_double", f"delay {2 * ds:g} s (2 dt_sync)", "must not hold", {"delay": 2 * ds}),
        Cell("jitter", f"delay {0.25 * ds:g} s + jitter {0.25 * ds:g} s", "holds", {"delay": 0.25 * ds, "jitter": 0.25 * ds}),
        Cell("drop_0.1", "drop 10 %", "no guarantee", {"drop": 0.1}),
        Cell("drop_0.3", "drop 30 %", "no guarantee", {"drop": 0.3}),
        Cell("drop_0.6", "drop 60 %", "no guarantee", {"drop": 0.6}),
        Cell("burst", "Gilbert-Elliott bursts (enter 2 %, leave 20 %, lose all in a burst)", "no guarantee",
             {"burst": {"p_enter": 0.02, "p_exit": 0.2, "drop": 1.0}}),
        Cell("partition", f"10 s partition at {mid:g}-{mid + 10:g} s", "no guarantee", {"partitions": [[mid, mid + 10.0]]}),
        Cell("clock_offset_small", f"UAV 2 clock +{0.5 * ds:g} s (real time, {REALTIME_SPAN:g} s)", "holds", clock_offset=0.5 * ds),
        Cell("clock_offset_large", f"UAV 2 clock +{2.5 * ds:g} s (real time, {REALTIME_SPAN:g} s)", "must not hold",
             clock_offset=2.5 * ds),
        Cell("clock_offset_corrected", f"UAV 2 clock +{2.5 * ds:g} s, clock correction on (real time, {REALTIME_SPAN:g} s)",
             "holds", clock_offset=2.5 * ds, correction=True),
        Cell("agent_restart", f"SIGKILL agent 2 at {100 * FAULT_AT:g} % of the run, restart it", "no guarantee",
             process="agent_restart"),
        Cell("agent_freeze", f"SIGSTOP agent 2 for 4 s (lease {LEASE_MS / 1000:g} s), then SIGCONT", "no guarantee",
             process="agent_freeze"),
        Cell("recorder_kill", f"SIGKILL the recorder at {100 * FAULT_AT:g} % (file recovered)", "holds", process="recorder_kill"),
        Cell("world_restart", f"SIGKILL the world at {100 * FAULT_AT:g} %, start a new one; agents stay up", "holds",
             process="world_restart"),
    ]


def _toml(v: Any) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, (int, float)) and not isinstance(v, bool) else json.dumps(v)


def cell_config(sc: Scenario, cell: Cell, duration: float, folder: Path) -> Path:
    """The scenario file of one cell: the original text with the duration, links and clock offset of the cell."""
    text = text_with_duration(sc.text, duration)
    if cell.clock_offset:
        text = text.replace("id = 2\n", f"id = 2\nclock_offset = {cell.clock_offset!r}\n", 1)
    if cell.correction:
        text = text.replace("[decision]\n", "[decision]\nclock_correction = true\n", 1) if "[decision]\n" in text else (
            text + "\n[decision]\nclock_correction = true\n")
    if cell.links:
        ids = sc.uav_ids
        for a in ids:
            for b in ids:
                if a != b:
                    text += f"\n[[link]]\nfrom = {a}\nto = {b}\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in cell.links.items())
    path = folder / f"{cell.name}.toml"
    path.write_text(text)
    load_scenario(path, sc.overrides)  # a cell's config must be valid, with the --set changes, before anything starts
    return path


class Run:
    """One cell's processes: the launcher (world, agents, recorder as it is told) and any started by hand."""

    def __init__(self, folder: Path, name: str, nice: int = 0) -> None:
        self.folder, self.name, self.nice = folder, name, nice  # nice: added to every process's niceness (inherited)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.rcs: dict[str, int] = {}
        self.niceness: dict[str, int] = {}  # who -> the niceness it started with (what the result reports)

    def log(self, who: str) -> Path:
        return self.folder / f"{self.name}.{who.replace(':', '').replace(' ', '_')}.log"

    def start(self, who: str, argv: list[str]) -> subprocess.Popen[bytes]:
        logf = open(self.log(who), "wb")
        nice = self.nice
        p = subprocess.Popen(CLI + argv, stdout=logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                             preexec_fn=(lambda: os.nice(nice)) if nice else None)
        self.procs[who] = p
        try:  # Popen returns once the child has exec'd, so after its preexec_fn
            self.niceness[who] = os.getpriority(os.PRIO_PROCESS, p.pid)
        except OSError:  # it has already exited
            pass
        return p

    def signal(self, who: str, sig: int) -> None:
        try:
            os.killpg(self.procs[who].pid, sig)
        except ProcessLookupError:
            pass

    def inject(self, who: str, sig: int, notes: list[str]) -> None:
        """The cell's fault: `sig` to `who`. A process that had already ended by itself is noted, with its exit
        code and its log's last line, so that the cell does not pass off a death it did not cause as its fault."""
        rc = self.procs[who].poll()
        if rc is not None:
            lines = self.log(who).read_text(errors="replace").strip().splitlines()
            notes.append(f"{who} had exited by itself (code {rc}) before the fault: {lines[-1] if lines else 'empty log'}")
        self.signal(who, sig)

    def finish(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for who, p in self.procs.items():
            try:
                self.rcs[who] = p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.signal(who, signal.SIGKILL)
                self.rcs[who] = p.wait()
                self.rcs[who + " (killed: overran)"] = -9

    def kill_all(self) -> None:
        for who, p in self.procs.items():
            if p.poll() is None:
                self.signal(who, signal.SIGKILL)
                p.wait()


def _at_tick(ep: str, run: str, tick: int, fault: Callable[[], None], notes: list[str], timeout: float = 300.0) -> None:
    """Run `fault` as soon as the world's clock reaches `tick` (a Zenoh session on the world's endpoint), or after
    `timeout` [s] if it never does, which goes into the cell's `notes`."""
    from protocol.codec import DecodeError, decode
    from protocol.keys import Keys
    from runtime.transport import open_session, subscribe

    reached = threading.Event()  # set by the subscriber's receiving thread: the fault follows the tick at once, not on a poll
    # (a lockstep world does ~400 ticks a second: a 50 ms poll put a kill 16 ticks late in one matrix run, 42 in a test)

    def on_clock(s: Any) -> None:
        try:
            if decode(s.payload.to_bytes()).body.tick >= tick:
                reached.set()
        except DecodeError:
            pass

    ns = argparse.Namespace(connect=[ep], listen=["tcp/127.0.0.1:0"], mode="peer", run=run)
    with open_session(ns) as session:
        sub = subscribe(session.declare_subscriber, Keys(run).clock, on_clock)
        on_time = reached.wait(timeout)
        fault()  # before the session closes, which takes a while
        sub.close(1.0)  # the clocks still queued say nothing more
    if not on_time:
        notes.append(f"the world never reached tick {tick} in {timeout:.0f} s: injected then")


def deterministic(cell: Cell) -> bool:
    """A lockstep cell whose fault is in its config: its result is the same to the bit however loaded the
    machine is, so it may run beside others. Real-time cells and faults timed by the wall clock may not."""
    return not (cell.realtime or cell.clock_offset or cell.process)


_PORTS_LOCK = threading.Lock()
_PORTS: set[int] = set()


def _cell_port() -> int:
    """A free port no other cell of this matrix was given (cells started at once must not share one)."""
    with _PORTS_LOCK:
        while (port := free_tcp_port()) in _PORTS:
            pass
        _PORTS.add(port)
        return port


def beside_lockstep(cell: Cell) -> bool:
    """A real-time cell whose fault is in its config (a clock offset): it may run beside the deterministic cells
    when they give way (`BESIDE_NICE`), as make test runs its real-time tests beside the computing ones. A process
    fault is timed by the wall clock from outside (a kill, a 4 s freeze, a restart 1-3 s later): alone."""
    return bool(cell.clock_offset or cell.realtime) and not cell.process


BESIDE_NICE = 10  # [-] niceness of the deterministic cells' processes while real-time cells run beside them


def beside_cells(cells: list[Cell], jobs: int) -> list[Cell]:
    """The cells that run beside the deterministic ones: with jobs > 1 and any deterministic cell to run beside."""
    return [c for c in cells if beside_lockstep(c)] if jobs > 1 and any(map(deterministic, cells)) else []


def run_cells(sc: Scenario, todo: list[Cell], configs: dict[str, Path], folder: Path, jobs: int,
              progress: Callable[[int, int], None]) -> list[dict[str, Any]]:
    """Every cell's result, in the matrix's order: the deterministic ones `jobs` at a time first and, with
    jobs > 1, the real-time clock-offset cells one by one beside them (the deterministic ones at BESIDE_NICE:
    their results do not depend on the load, and the real-time cells get their cores when they wake); then the
    others one by one (their processes and the wall clock to themselves)."""
    done: dict[str, dict[str, Any]] = {}
    lock = threading.Lock()

    def one(c: Cell, nice: int = 0) -> None:
        log.info("cell %s: %s", c.name, c.what)
        res = run_cell(sc, c, configs[c.name], folder, nice)
        with lock:
            done[c.name] = res
            progress(len(done), len(todo))

    progress(0, len(todo))
    together = [c for c in todo if deterministic(c)]
    beside = beside_cells(todo, jobs)
    if together:
        with ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="cell") as pool, \
                ThreadPoolExecutor(max_workers=1, thread_name_prefix="cell-rt") as rt:
            in_turn = rt.submit(lambda: [one(c) for c in beside])
            list(pool.map(lambda c: one(c, BESIDE_NICE if beside else 0), together))  # list(): re-raises here
            in_turn.result()
    for c in todo:
        if c.name not in done:
            one(c)
    return [done[c.name] for c in todo]


def run_cell(sc: Scenario, cell: Cell, cfg: Path, folder: Path, nice: int = 0) -> dict[str, Any]:
    csc = load_scenario(cfg, sc.overrides)
    sets = sc.overrides.args()  # --set changes, given to every process of the cell (and so recorded)
    run = f"faults_{cell.name}".replace(".", "_")
    out = folder / f"{cell.name}.mcap"
    ep = f"tcp/127.0.0.1:{_cell_port()}"
    net = ["--run", run, "--expect", "world,agents,record", *sets]
    realtime = ["--realtime"] if cell.clock_offset or cell.realtime else []
    r = Run(folder, cell.name, nice)
    fault_tick = int(FAULT_AT * csc.ticks)
    notes: list[str] = []
    started = time.time()  # [s] wall clock, so that cells run side by side show it
    t0 = time.monotonic()
    try:
        launch = ["launch", str(cfg), "-o", str(out), "--json", "--listen", ep, *realtime, *net]
        if cell.process in ("agent_restart", "agent_freeze"):
            r.start("launch", launch + ["--only", "world,record,agent:1"])
            r.start("agent:2", ["agent", str(cfg), "--id", "2", "--connect", ep, "--world-timeout", "15", *net])
            hit = signal.SIGKILL if cell.process == "agent_restart" else signal.SIGSTOP
            _at_tick(ep, run, fault_tick, lambda: r.inject("agent:2", hit, notes), notes)
            if cell.process == "agent_restart":
                rc = r.procs["agent:2"].wait()
                notes.append(f"agent 2 killed at tick {fault_tick}")
                time.sleep(1.0)
                r.start("agent:2 (restarted)", ["-v", "agent", str(cfg), "--id", "2", "--connect", ep, "--world-timeout", "15", *net])
                r.procs.pop("agent:2")
                r.rcs["agent:2 (killed)"] = rc  # -9, or its own code if it had died before (then in the notes)
            else:
                time.sleep(4.0)
                r.signal("agent:2", signal.SIGCONT)
                notes.append(f"agent 2 frozen 4 s at tick {fault_tick}")
        elif cell.process == "recorder_kill":
            r.start("launch", launch + ["--only", "world,agent:1,agent:2"])
            r.start("record", ["record", str(cfg), "-o", str(out), "--connect", ep, *net])
            _at_tick(ep, run, fault_tick, lambda: r.inject("record", signal.SIGKILL, notes), notes)
            r.rcs["record (killed)"] = r.procs.pop("record").wait()
        elif cell.process == "world_restart":
            r.start("launch", launch + ["--only", "record,agent:1,agent:2"])
            world = ["world", str(cfg), "--listen", ep, "--wait-for", "agents,record", "--run", run, "--expect", net[3], *sets]
            r.start("world", world)
            _at_tick(ep, run, fault_tick, lambda: r.inject("world", signal.SIGKILL, notes), notes)
            r.rcs["world (killed)"] = r.procs.pop("world").wait()
            notes.append(f"world killed at tick {fault_tick}, restarted after 3 s")
            time.sleep(3.0)
            r.start("world (restarted)", world)
        else:
            r.start("launch", launch)
        r.finish(timeout=max(120.0, 2 * csc.duration))
    finally:
        r.kill_all()
    wall = time.monotonic() - t0
    complete = True
    try:
        check_file(out)
    except ConfigError:
        complete = False
    path = out
    if not complete and out.exists():
        rec = recover(out, folder / f"{cell.name}.recovered.mcap")
        path = folder / f"{cell.name}.recovered.mcap"
        notes.append(f"recording cut off; recovered {rec.messages} messages")
    summary: dict[str, Any] | None = None
    if path.exists():
        try:
            rsc, tr = load_recording(path)
            summary = summarize(rsc, tr)
        except ConfigError as exc:
            notes.append(f"no metrics: {exc}")
    return {"cell": cell.name, "what": cell.what, "bound": cell.bound, "rcs": r.rcs, "complete": complete,
            "started_at": started, "wall_s": wall, "niceness": r.niceness,
            "mode": "real time" if realtime else "lockstep", "duration_s": csc.duration,
            "summary": summary, "notes": notes, "logs": str(folder)}


def row(res: dict[str, Any]) -> list[Any]:
    s = res["summary"] or {}
    ok = [k for k, v in res["rcs"].items() if v == 0]
    killed = [k for k, v in res["rcs"].items() if v == -9 and "killed" in k]
    bad = [f"{k}={v}" for k, v in res["rcs"].items() if v not in (0,) and k not in killed]
    taus = [x for x in s.get("tau_decision_s", []) if x is not None]
    bound = s.get("tau_bound_s")
    if taus:
        within = sum(1 for x in taus if x < bound)
        tau = f"{min(taus):.2f} / {statistics.median(taus):.2f} / {max(taus):.2f} ({within}/{len(taus)} < {bound:.2f})"
    else:
        n = s.get("role_changes", 0) if s else 0
        tau = (f"— ({n} role changes, none from a valid D: no tau)" if n else "no role change") if s else "—"
    cont = " / ".join(f"{100 * m['continuity']:.1f}%" for m in s.get("uav", {}).values()) or "—"
    # after convergence (SPEC), but only for a UAV that got to its circle: a cut can end before one did, and then
    # "convergence" is to wherever it is (215.9 m for S3's UAV 2 in an 80 s cut)
    err = " / ".join("not there" if m.get("approach_time_s") is None else f"{m['max_error_after_convergence_m']:.1f}"
                     for m in s.get("uav", {}).values()) or "—"
    phase = f"{s['final_phase_error_deg']:.1f}" if "final_phase_error_deg" in s else "—"
    drops = f"{s.get('messages_dropped_by_link', 0)}/{s.get('tuples_discarded', 0)}" if s else "—"
    alive = f"{len(ok)} ok" + (f", {len(killed)} killed by the test" if killed else "") + (f", FAILED {', '.join(bad)}" if bad else "")
    mode = f"{res['mode']}, {res['duration_s']:g} s"
    return [res["cell"], res["what"], mode, alive, tau, res["bound"], cont, err, phase, drops,
            "yes" if res["complete"] else "no (recovered)", "; ".join(res["notes"]) or ""]


HEADERS = ["cell", "fault", "mode", "processes", "tau min / median / max [s]", "bound should", "continuity", "max |r-R| [m]",
           "final phase err [deg]", "dropped/discarded", "recording complete", "notes"]
SECTIONS = {False: "## Lockstep", True: "## Real time"}


def markdown(results: list[dict[str, Any]], command: str, sc: Scenario, wall: float, realtime: bool, previous: str = "",
             jobs: int = 1, beside: bool = False) -> str:
    """docs/FAULTS.md: one section per mode (lockstep, real time); this run's replaces its own, the other is kept."""
    intro = ("# Fault matrix\n\n"
             f"Scenario `{sc.name}` (seed {sc.seed}), separate processes over Zenoh. Link faults apply to both directions "
             "between the agents. tau = the decision delay of each role change (bound 2 T_pub + dt_sync). *bound should*: "
             "`holds` where SPEC's bound is guaranteed, `no guarantee` where messages are lost, `must not hold` where every "
             "tuple fails dt_sync (no decision is valid, so the roles stay as they were). Max |r-R| is after convergence; `not there` for a UAV "
             "that the cut ends before it is within 5 m of R for good (SPEC's approach time); "
             "dropped/discarded counts peer messages lost on the emulated links and tuples failing dt_sync. In real time "
             "the emulated delay competes with real scheduling (the agents step at their own clocks), and each cell is a "
             "cut of the scenario; the clock-offset cells are real time in both sections.\n")
    what = ("Every link cell in real time" if realtime else "Lockstep, except the clock-offset cells (real time)")
    if beside:
        what += (f"; the clock-offset cells one by one beside the lockstep link cells ({jobs} at a time, at nice "
                 f"+{BESIDE_NICE}), the process faults alone")
    elif jobs > 1:
        what += f"; the lockstep link cells {jobs} at a time, every other cell alone"
    L = [SECTIONS[realtime], "",
         f"Generated by `{command}` on {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores, "
         f"Python {platform.python_version()}; {wall:.0f} s wall. {what}.", "",
         "| " + " | ".join(HEADERS) + " |", "|" + "---|" * len(HEADERS)]
    for res in results:
        L.append("| " + " | ".join(str(x) for x in row(res)) + " |")
    mine = "\n".join(L) + "\n"
    other = _section(previous, SECTIONS[not realtime])
    parts = [mine, other] if not realtime else [other, mine]
    return intro + "\n" + "\n".join(p for p in parts if p)


def _section(text: str, heading: str) -> str:
    """The section under `heading` of an earlier FAULTS.md ('' if there is none). A file from before the
    sections (no heading of either mode, one table) was a lockstep run: its body is the lockstep section."""
    if not any(h in text for h in SECTIONS.values()) and heading == SECTIONS[False] and "| cell |" in text:
        return heading + "\n\n" + text.split("\n", 1)[1].strip("\n") + "\n"
    if heading not in text:
        return ""
    rest = text[text.index(heading):]
    nxt = [i for h in SECTIONS.values() if h != heading and (i := rest.find(h)) > 0]
    # without the blank lines before the next heading: markdown() puts one there, and kept ones would add up
    return (rest[:min(nxt)] if nxt else rest).rstrip("\n") + "\n"


def main(args: argparse.Namespace) -> int:
    sc = load_scenario(args.config, Overrides(sets=tuple(args.sets or ())))  # the cells set their own duration
    rt = bool(getattr(args, "realtime", False))
    duration = args.duration or (min(sc.duration, REALTIME_DURATION) if rt else sc.duration)
    all_cells = cells(sc, duration, realtime=rt)
    names = [c.name for c in all_cells]
    if args.only:
        want = [x.strip() for x in args.only.split(",") if x.strip()]
        bad = [w for w in want if w not in names]
        if bad:
            raise ValueError(f"--only: unknown cell(s) {bad}; the cells are {', '.join(names)}")
        all_cells = [c for c in all_cells if c.name in want]
    folder = Path(args.workdir or tempfile.mkdtemp(prefix="standoff-faults-"))
    folder.mkdir(parents=True, exist_ok=True)
    configs = {c.name: cell_config(sc, c, min(duration, REALTIME_SPAN) if c.clock_offset else duration, folder) for c in all_cells}
    t0 = time.monotonic()
    jobs = args.jobs  # >= 1 (the parser checks it)
    results = run_cells(sc, all_cells, configs, folder, jobs, Progress("faults"))
    wall = time.monotonic() - t0
    argv = sys.argv[sys.argv.index("faults") + 1:] if "faults" in sys.argv else []
    if "--workdir" in argv:  # where the logs went is not part of the result (and is a machine path)
        i = argv.index("--workdir")
        argv = argv[:i] + argv[i + 2:]
    command = " ".join(["standoff faults", *argv])
    if args.json:
        print(json.dumps(results, indent=2, default=str))
    else:
        print(table(HEADERS[:11], [row(r)[:11] for r in results]))
    if args.output:
        out = Path(args.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(markdown(results, command, sc, wall, rt, out.read_text() if out.exists() else "",
                                min(jobs, sum(deterministic(c) for c in all_cells)),
                                beside=bool(beside_cells(all_cells, jobs))))
        if not args.json:
            print(f"\nwrote {args.output} (logs and recordings in {folder})")
    failed = [r["cell"] for r in results if any(v not in (0, -9) for v in r["rcs"].values())]
    return 1 if failed else 0


__all__ = ["main", "cells", "Cell"]
