"""Zenoh sessions for every process: one helper adds --connect/--listen/--mode/--run.

Default topology: peer mode on loopback, multicast scouting off, gossip on. The world
listens on a known endpoint; every other process listens on a free port and connects to
the world, and gossip introduces the peers to each other (agents talk directly).
"""
from __future__ import annotations

import argparse
import atexit
import logging
import os
import random
import re
import socket
import sys
import threading
import time
import weakref
from pathlib import Path
from typing import Any, Callable

import zenoh

from runtime.errors import EndpointError
from runtime.secure import secure_client_config
from runtime.session_config import zenoh_config

log = logging.getLogger(__name__)

DEFAULT_WORLD_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_EXPECT = "world,agents"
# Zenoh's async runtimes (zenoh-runtime: app, acc, tx, net, and rx with 2 workers by default), all handed to one
# worker thread. Every subscriber of a process that opens its session here queues in Zenoh (`subscribe`: the
# agents, world, recorder, live server, launcher and fault injector), so no Python runs on Zenoh's threads and one
# is enough; on 2 cores shared by 3-17 processes, 6+ runtime threads each mostly cost wake-ups (lockstep S3,
# `bench_lockstep(2, 100.0)`, 5 alternated pairs: 15.5-18.9x with the defaults, 17.2-20.8x with this). The
# environment variable, if set, wins; it is read when the process first uses Zenoh.
ZENOH_RUNTIME = "(app: (worker_threads: 1), rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app))"


def add_transport_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"Zenoh endpoint to connect to (repeatable; default for non-world processes: {DEFAULT_WORLD_ENDPOINT})")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable; world default: " + DEFAULT_WORLD_ENDPOINT + ", others: tcp/127.0.0.1:0)")
    p.add_argument("--mode", choices=("peer", "client", "router"), default="peer", help="Zenoh session mode (default peer)")
    p.add_argument("--run", help="run name: the key chunk after standoff/ (default: the config's name)")
    p.add_argument("--secure-dir", metavar="DIR",
                   help="run as a Zenoh client of the secure router, with the TLS CA and this process's password from DIR "
                        "(made by `standoff secure` or `launch --secure`)")
    p.add_argument("--user", help="user name for --secure-dir (default: this process's role, e.g. world, agent1, record)")
    p.add_argument("--expect", default=None,
                   help="processes to see before declaring ready: world, agents, agent:<i>, record "
                        "(comma list; default world,agents)")


def open_session(args: argparse.Namespace, *, is_world: bool = False, user: str = "launch") -> zenoh.Session:
    """The process's session: peer on loopback by default; with --secure-dir, a TLS client of the secure router
    authenticated as --user (default `user`, the process's role)."""
    # Samples reach Python on each subscriber's receiving thread (`subscribe`); with the default 5 ms GIL switch
    # interval one can wait that long behind the main loop's computation.
    sys.setswitchinterval(1e-4)
    os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)  # before this process first uses Zenoh
    secure_dir = getattr(args, "secure_dir", None)
    if secure_dir:
        if not args.connect:
            raise ValueError("--secure-dir needs --connect tls/<router host>:<port> (the secure router's endpoint)")
        name = getattr(args, "user", None) or user
        log.info("zenoh client session as %r: connect %s (TLS, password auth)", name, args.connect)
        return _opened(zenoh.open(secure_client_config(Path(secure_dir), name, args.connect)))
    listen = args.listen or ([DEFAULT_WORLD_ENDPOINT] if is_world else ["tcp/127.0.0.1:0"])
    connect = args.connect or ([] if is_world else [DEFAULT_WORLD_ENDPOINT])
    log.info("zenoh %s session: listen %s, connect %s", args.mode, listen, connect)
    try:
        return _opened(zenoh.open(zenoh_config(args.mode, listen, connect)))
    except zenoh.ZError as exc:  # a listen endpoint in use or not of this machine; connects retry instead
        os_error = re.search(r"[A-Z][^:\[\]]*\(os error \d+\)", str(exc))  # past zenoh's source locations
        why = os_error.group(0) if os_error else str(exc).split(" at /")[0]
        raise EndpointError(f"cannot open the Zenoh session (listen {', '.join(listen)}; connect {', '.join(connect) or 'none'}): "
                            f"{why}; pick another --listen endpoint") from None


RX_CAPACITY = 200_000  # samples a subscriber holds in Zenoh while its Python is behind: ~30 s of the recorder's
#                        traffic in lockstep at 30x (S3: 11 raw messages a tick, 600 ticks/s)


class Receiver:
    """A subscriber and the thread of its own that hands its samples to Python (see `subscribe`)."""

    def __init__(self, sub: Any, thread: threading.Thread) -> None:
        self.sub, self.thread = sub, thread

    def close(self, timeout: float) -> bool:
        """Undeclare, then wait up to `timeout` [s] until what Zenoh had queued is handed over; whether it all was."""
        self.sub.undeclare()
        self.thread.join(timeout)
        return not self.thread.is_alive()


def subscribe(declare: Callable[..., Any], key: str, on_sample: Callable[[Any], None], **opts: Any) -> Receiver:
    """`declare(key, ...)` (a session's or its liveliness' declare_subscriber) with the samples queued in Zenoh
    (Rust) and handed to `on_sample` on a thread of this subscriber's own. With a Python callback Zenoh's network
    thread waits for the GIL, stops reading its sockets while it waits, and a process whose Python stalls for
    longer than the lease loses every link and what was in flight on them (GIL held 2.5 s: 1794 of
    4000 messages lost with a callback, none through this queue: tests/test_transport.py). The thread ends when the
    subscriber is undeclared (or its session closed) and its queue handed over."""
    sub = declare(key, zenoh.handlers.FifoChannel(RX_CAPACITY), **opts)

    def pump() -> None:
        for sample in sub.handler:  # blocks without the GIL; ends once undeclared and drained
            try:
                on_sample(sample)
            except Exception:  # one bad sample must not end the subscription
                log.exception("subscriber %s: handling a sample on %s failed", key, sample.key_expr)

    t = threading.Thread(target=pump, name=f"rx {key}", daemon=True)
    t.start()
    _receivers.add(t)
    return Receiver(sub, t)


EPHEMERAL_RANGE = Path("/proc/sys/net/ipv4/ip_local_port_range")  # Linux: the ports bind(0) and connect() hand out
FIXED_PORTS = (20000, 32768)  # [first, end) where a fixed port is picked: below Linux's default ephemeral range
PICKS = 64  # candidates tried before falling back to a port the OS hands out


def ephemeral_ports() -> tuple[int, int]:
    """[first, last] of the ports the kernel hands to bind(0) and outgoing connections (Linux's default if unknown)."""
    try:
        lo, hi = (int(v) for v in EPHEMERAL_RANGE.read_text().split())
        return lo, hi
    except (OSError, ValueError):
        return 32768, 60999


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A port that was free a moment ago, for an endpoint other processes are told about before its listener binds
    it (the launcher's world, a test's). Picked at random below the kernel's ephemeral range: a port bind(0) hands
    out is back in that range once the test socket closes, and a process listening on port 0 (an agent, the
    launcher's watcher: all start with the world) or connecting out may get it before the world binds it (it
    happened: the world's "Address already in use", 2026-12-18). Where the range leaves no room below it, a port
    bind(0) hands out."""
    lo = min(FIXED_PORTS[1], ephemeral_ports()[0])
    rng = random.Random()  # seeded from the OS: processes picking at once pick apart
    for _ in range(PICKS if lo - FIXED_PORTS[0] >= PICKS else 0):
        port = rng.randrange(FIXED_PORTS[0], lo)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:  # in use (or reserved): another
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


# Python 3.11-3.13 end a thread that takes the GIL once the interpreter is finalizing with pthread_exit, and a
# receiving thread does so inside Zenoh's Rust frames when its subscriber ends: the unwind aborts the process
# ("FATAL: exception not rethrown", status -6), after its work is done (a world that had run all its ticks,
# make test 2026-12-18; cpython#87135, fixed in 3.14). A process that returns right after closing its session
# races its receiving threads so (55 aborts in 60 in a throw-away loop). At exit, before finalizing, every session
# open_session made is closed (close is idempotent) and every receiving thread joined: then none is left to race.
_sessions: list[zenoh.Session] = []
_receivers: weakref.WeakSet[threading.Thread] = weakref.WeakSet()  # a thread that ended and is dropped leaves it
RECEIVER_JOIN_S = 5.0  # [s] wall time, all receiving threads together


def _opened(session: zenoh.Session) -> zenoh.Session:
    _sessions.append(session)
    return session


@atexit.register
def _quiesce() -> None:
    for session in _sessions:
        session.close()
    deadline = time.monotonic() + RECEIVER_JOIN_S
    for t in list(_receivers):
        t.join(max(0.0, deadline - time.monotonic()))
    left = [t.name for t in list(_receivers) if t.is_alive()]
    if left:  # still handing over a long queue, or a subscriber on a session not made here and never closed
        log.warning("exit: receiving threads still running after %.0f s (%s)", RECEIVER_JOIN_S, ", ".join(left))
