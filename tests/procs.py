"""Helpers for tests that start real processes: own process group, timeouts, always cleaned up."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterable

from runtime.transport import free_tcp_port

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "standoff.cli"]


class Procs:
    """Children started by one test; `close()` stops every process group they made."""

    def __init__(self, logdir: Path) -> None:
        self.logdir = logdir
        self.children: list[tuple[str, subprocess.Popen[bytes]]] = []

    def start(self, name: str, args: list[str], prefix: list[str] | None = None) -> subprocess.Popen[bytes]:
        self.logdir.mkdir(parents=True, exist_ok=True)
        log = open(self.logdir / f"{name}.log", "wb")
        p = subprocess.Popen((prefix or []) + CLI + args, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        self.children.append((name, p))
        return p

    def log(self, name: str) -> str:
        return (self.logdir / f"{name}.log").read_text(errors="replace")

    def wait_ok(self, p: subprocess.Popen[bytes], timeout: float) -> None:
        """p ended within `timeout` [s] with status 0; if not, the assertion shows the end of its log."""
        rc = p.wait(timeout=timeout)
        name = next(n for n, q in self.children if q is p)
        assert rc == 0, f"{name} exited {rc}:\n" + "\n".join(self.log(name).splitlines()[-15:])

    def close(self) -> None:
        stop_groups([p for _, p in self.children], grace=5.0)


def stop_groups(procs: list[subprocess.Popen[bytes]], grace: float) -> None:
    """Stop processes each started in a session of its own: SIGINT to each group (a Python child, pytest among
    them, unwinds and stops what it started), then SIGKILL to the groups still there after `grace` [s]."""
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()


def launch(config: Path | str, out: Path, *extra: str, timeout: float = 300) -> dict[str, Any]:
    """`standoff launch --json`; its own process group is killed if it overruns."""
    return launch_with_log(config, out, *extra, timeout=timeout)[0]


def launch_with_log(config: Path | str, out: Path, *extra: str, flags: tuple[str, ...] = (),
                    timeout: float = 300) -> tuple[dict[str, Any], str]:
    """`standoff [flags] launch --json`: the summary and what the launcher wrote on stderr."""
    p = subprocess.Popen(CLI + [*flags, "launch", str(config), "-o", str(out), "--json", *extra], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        stdout, stderr = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _, stderr = stop_launcher(p)
        raise AssertionError(f"launch {config} overran {timeout:.0f} s; launcher said:\n"
                             f"{stderr.decode(errors='replace')[-2000:]}\n{log_tails(out.with_suffix('.logs'))}") from None
    assert p.returncode == 0, stderr.decode(errors="replace")[-3000:]
    return json.loads(stdout), stderr.decode(errors="replace")


def stop_launcher(p: subprocess.Popen[bytes]) -> tuple[bytes, bytes]:
    """Ctrl-C first, so the launcher stops its children (each in a session of its own) on the way out; then SIGKILL."""
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
    try:
        return p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        return p.communicate()


def log_tails(logdir: Path, n: int = 12) -> str:
    """The last lines of every process log of a launch (what a failed test should show)."""
    parts = []
    for f in sorted(logdir.glob("*.log")):
        parts.append(f"--- {f.name}:\n" + "\n".join(f.read_text(errors="replace").splitlines()[-n:]))
    return "\n".join(parts) or f"(no logs in {logdir})"


def warnings_of(*where: Path) -> str:
    """The warnings and errors in the process logs `where` (log files, or folders of them): what a failed
    check on a run shows about it (a process that vanished, ticks that never arrived)."""
    logs = [f for w in where for f in (sorted(w.glob("*.log")) if w.is_dir() else [w])]
    return "\n".join(f"{f.name}: {line}" for f in logs for line in f.read_text(errors="replace").splitlines()
                     if " WARNING " in line or " ERROR " in line or "Error" in line) or "(no warnings logged)"


def with_text(src: Path, dst: Path, replacements: dict[str, str], append: str = "") -> Path:
    text = src.read_text()
    for a, b in replacements.items():
        assert a in text, a
        text = text.replace(a, b)
    dst.write_text(text + append)
    return dst


def free_endpoint() -> str:
    """A loopback Zenoh endpoint on a port that was free a moment ago, outside the kernel's ephemeral range
    (`free_tcp_port`). Ports are never derived from the test's pid: those fall in the ephemeral range (32768-60999),
    where any outgoing connection or port-0 listener on the machine may hold them."""
    return f"tcp/127.0.0.1:{free_tcp_port()}"


def ports_free(ports: Iterable[int], kind: int = socket.SOCK_DGRAM) -> bool:
    """Whether every loopback port of `ports` (UDP, or kind=socket.SOCK_STREAM: TCP) could be bound a moment ago."""
    held: list[socket.socket] = []
    try:
        for port in ports:
            s = socket.socket(socket.AF_INET, kind)
            held.append(s)
            s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        for s in held:
            s.close()


def free_udp_base(n: int) -> int:
    """A MAVLink base_port whose UDP ports base+1 .. base+n were all free a moment ago (UAV i listens on base + i)."""
    for _ in range(100):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            base = probe.getsockname()[1] - 1
        if ports_free(range(base + 1, base + n + 1)):
            return base
    raise AssertionError(f"no {n} consecutive free UDP ports in 100 tries")


def start_run(procs: Procs, cfg: Path, run: str, out: Path) -> tuple[str, dict]:
    """World, two agents and a recorder as separate processes on one loopback endpoint."""
    ep = free_endpoint()
    net = ["--run", run, "--connect", ep]
    started = {
        "rec": procs.start("record", ["record", str(cfg), "-o", str(out), *net]),
        "a1": procs.start("agent1", ["agent", str(cfg), "--id", "1", *net]),
        "a2": procs.start("agent2", ["agent", str(cfg), "--id", "2", *net]),
        "world": procs.start("world", ["-v", "world", str(cfg), "--run", run, "--listen", ep, "--wait-for", "agents,record"]),
    }
    return ep, started


def wait_started(procs: Procs, then: float) -> None:
    """Until the world logs its start (60 s at most), then `then` seconds more of run time."""
    deadline = time.monotonic() + 60
    while "start:" not in procs.log("world") and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(then)


def wait_for_world_tick(launch_log: Path, run: str, tick: int, timeout: float) -> int:
    """Block until the world of a launched run has published clock `tick` (read over Zenoh from the endpoint the
    launcher's log names); the tick seen. A test that stops a process 'at tick N' stops it there, however loaded
    the machine is."""
    import argparse
    import re
    import threading

    from protocol.codec import DecodeError, decode
    from protocol.keys import Keys
    from runtime.transport import open_session

    deadline = time.monotonic() + timeout
    ep = None
    while ep is None and time.monotonic() < deadline:
        m = re.search(r"started world \(pid \d+\):.* --listen (\S+)", launch_log.read_text(errors="replace"))
        ep = m.group(1) if m else None
        time.sleep(0.05)
    assert ep is not None, "the launcher never started a world:\n" + launch_log.read_text(errors="replace")[-2000:]
    seen = {"tick": -1}
    reached = threading.Event()

    def on_clock(s: Any) -> None:
        try:
            seen["tick"] = max(seen["tick"], decode(s.payload.to_bytes()).body.tick)
        except DecodeError:
            return
        if seen["tick"] >= tick:
            reached.set()

    session = open_session(argparse.Namespace(connect=[ep], listen=["tcp/127.0.0.1:0"], mode="peer", run=run,
                                              secure_dir=None), user="test")
    try:
        sub = session.declare_subscriber(Keys(run).clock, on_clock)
        ok = reached.wait(max(0.0, deadline - time.monotonic()))
        del sub
    finally:
        session.close()
    assert ok, f"the world did not reach tick {tick} within {timeout:.0f} s (last seen {seen['tick']})"
    return seen["tick"]
