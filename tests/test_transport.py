"""The subscribers every process declares (runtime.transport.subscribe): real Zenoh sessions, a real publisher
process."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from procs import ROOT, free_endpoint, stop_groups
from runtime.session_config import LEASE_MS, zenoh_config
from runtime import transport
from runtime.transport import subscribe

N = 4000  # messages, one a millisecond: the publisher is still sending when the stall ends
PUBLISHER = f"""
import sys, time, zenoh
from runtime.session_config import zenoh_config
s = zenoh.open(zenoh_config("peer", [sys.argv[1]], []))
p = s.declare_publisher("t/seq", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
while not p.matching_status.matching:
    time.sleep(0.01)
for i in range({N}):
    p.put(i.to_bytes(4, "little"))
    time.sleep(0.001)
time.sleep(0.5)
s.close()
"""


def _hold_the_gil(seconds: float) -> float:
    """Keep this process's GIL for `seconds` of wall time in one C call (no thread switch can take it): the stall
    of a process whose Python is starved or stuck. Returns how long it was held [s]. libc's usleep through
    ctypes.PyDLL, which keeps the GIL over the call: a CPU-bound call calibrated beforehand held it 1.94 s of
    the 2.6 s asked for once, in a make test whose load fell between the calibration and the hold."""
    import ctypes

    t = time.monotonic()
    ctypes.PyDLL(None).usleep(int(seconds * 1e6))  # glibc's usleep takes more than a second (nanosleep)
    return time.monotonic() - t


@pytest.mark.serial  # the lease is wall-clock time
def test_a_subscriber_keeps_its_link_and_every_message_while_its_python_stalls_past_the_lease(tmp_path: Path) -> None:
    """A Python callback runs on Zenoh's network thread's say-so: while it waits for the GIL nothing is read,
    and after a lease without reading the link is closed, with what was in flight (a 2.5 s stall lost 1794 of
    4000 messages that way, this test with a plain callback). `subscribe` queues in Zenoh instead: the link and every message survive."""
    ep = free_endpoint()
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, ep], cwd=ROOT, start_new_session=True,
                           stdout=open(tmp_path / "pub.log", "wb"), stderr=subprocess.STDOUT)
    got: list[int] = []
    try:
        with zenoh.open(zenoh_config("peer", [], [ep])) as session:
            sub = subscribe(session.declare_subscriber, "t/seq", lambda s: got.append(int.from_bytes(s.payload.to_bytes(), "little")))
            deadline = time.monotonic() + 30.0
            while not got and time.monotonic() < deadline:
                time.sleep(0.01)
            assert got, "the publisher never started: " + (tmp_path / "pub.log").read_text(errors="replace")
            held = _hold_the_gil(1.3 * LEASE_MS / 1000)
            assert pub.wait(timeout=60) == 0, (tmp_path / "pub.log").read_text(errors="replace")
            time.sleep(0.5)
            del sub
    finally:
        stop_groups([pub], grace=5.0)
    assert held > LEASE_MS / 1000
    missing = sorted(set(range(N)) - set(got))
    assert not missing and got == list(range(N)), (f"held the GIL {held:.1f} s: {len(missing)} of {N} lost, "
                                                   f"first {missing[:3]}; {len(got)} received")


TICKER = """
import sys, time, zenoh
from runtime.session_config import zenoh_config
s = zenoh.open(zenoh_config("peer", [sys.argv[1]], []))
p = s.declare_publisher("t/tick", express=True)
i = 0
while True:  # until the test stops it
    p.put(i.to_bytes(4, "little"))
    i += 1
    time.sleep(0.01)
"""


@pytest.mark.serial  # the lease is wall-clock time
def test_closing_a_session_beside_a_frozen_peer_takes_seconds_not_the_default_handshake_timeout(tmp_path: Path) -> None:
    """A peer frozen past the lease (SIGSTOP, as a stuck process): our session drops the link and tries it again,
    and the handshake hangs (the frozen process's kernel accepts, nobody answers). Closing the session waits for
    that handshake: 9.5 s with Zenoh's default 10 s timeout (this test with the default), which held a stuck run's
    processes past the launcher's 5 s grace; OPEN_TIMEOUT_MS bounds it."""
    ep = free_endpoint()
    with open(tmp_path / "pub.log", "wb") as log:  # the child holds its own copy of the descriptor
        pub = subprocess.Popen([sys.executable, "-c", TICKER, ep], cwd=ROOT, start_new_session=True, stdout=log,
                               stderr=subprocess.STDOUT)
    got: list[int] = []
    try:
        session = zenoh.open(zenoh_config("peer", [], [ep]))
        sub = subscribe(session.declare_subscriber, "t/tick", lambda s: got.append(int.from_bytes(s.payload.to_bytes(), "little")))
        deadline = time.monotonic() + 30.0
        while len(got) < 20 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert got, "the publisher never started: " + (tmp_path / "pub.log").read_text(errors="replace")
        os.killpg(pub.pid, signal.SIGSTOP)
        time.sleep(1.25 * LEASE_MS / 1000)
        t = time.monotonic()
        del sub
        session.close()
        closed = time.monotonic() - t
    finally:
        os.killpg(pub.pid, signal.SIGCONT)  # a stopped process would sit on its SIGINT until the grace ran out
        stop_groups([pub], grace=5.0)
    assert closed < 3.0, f"closing beside a frozen peer took {closed:.1f} s"


BLASTER = """
import sys, zenoh
from runtime.session_config import zenoh_config
s = zenoh.open(zenoh_config("peer", [sys.argv[1]], []))
p = s.declare_publisher("t/blast")
while True:  # as fast as it can, until the test stops it
    p.put(b"x" * 64)
"""
QUITTER = """
import argparse, sys, time
from runtime.transport import open_session, subscribe
args = argparse.Namespace(connect=[sys.argv[1]], listen=["tcp/127.0.0.1:0"], mode="peer", run="quit", secure_dir=None)
got = []
with open_session(args) as session:
    for _ in range(4):
        subscribe(session.declare_subscriber, "t/blast", got.append)
    deadline = time.monotonic() + 10
    while not got and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)
print(len(got) > 0)
"""  # returns right after the session closes, its receiving threads still waking up: what a world does at its end


def test_a_process_that_ends_while_its_subscribers_are_still_receiving_exits_cleanly(tmp_path: Path) -> None:
    """Python 3.11 ends a thread that takes the GIL during finalization with pthread_exit, which aborts the process
    inside Zenoh's Rust frames ("FATAL: exception not rethrown", a world killed by SIGABRT after all its ticks).
    Without the exit hook in runtime.transport this child aborts on its first run (a throw-away one like it, on
    zenoh.open, aborted 55 times in 60)."""
    ep = free_endpoint()
    with open(tmp_path / "blast.log", "wb") as log:
        blaster = subprocess.Popen([sys.executable, "-c", BLASTER, ep], cwd=ROOT, start_new_session=True, stdout=log,
                                   stderr=subprocess.STDOUT)
    try:
        for run in range(8):
            q = subprocess.run([sys.executable, "-c", QUITTER, ep], cwd=ROOT, capture_output=True, text=True, timeout=60,
                               start_new_session=True)
            assert (q.returncode, q.stdout.strip()) == (0, "True") and "FATAL" not in q.stderr, (run, q.returncode, q.stderr[-1500:])
    finally:
        stop_groups([blaster], grace=5.0)


THREADS = """
import argparse, json, os, sys, time
from runtime.transport import open_session, subscribe
ep = sys.argv[1]
world = argparse.Namespace(connect=[], listen=[ep], mode="peer", run="threads", secure_dir=None)
agent = argparse.Namespace(connect=[ep], listen=["tcp/127.0.0.1:0"], mode="peer", run="threads", secure_dir=None)
got = []
with open_session(world, is_world=True) as a, open_session(agent) as b:  # a link, so its rx and tx tasks run
    subscribe(b.declare_subscriber, "t/x", got.append)
    time.sleep(1.0)
    pub = a.declare_publisher("t/x")
    for _ in range(100):
        pub.put(b"x")
    deadline = time.monotonic() + 10
    while len(got) < 100 and time.monotonic() < deadline:
        time.sleep(0.01)
    names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
    print(json.dumps({"got": len(got), "zenoh": sorted(n for n in names if n.split("-")[0] in ("app", "acc", "tx", "rx", "net"))}))
"""


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs /proc to list a process's threads")
@pytest.mark.parametrize("env", [None, "(rx: (worker_threads: 2))"])
def test_a_process_runs_zenoh_on_one_worker_unless_its_environment_says_otherwise(env: str | None) -> None:
    """Every subscriber queues in Zenoh, so no Python runs on Zenoh's threads, and its runtimes (app, acc, tx, net, rx
    with 2 workers) are handed to one worker (runtime.transport.ZENOH_RUNTIME): on 2 cores, 17 processes' 6+
    threads each cost wake-ups. Measured here: app-0 and its blocking threads app-1, app-2, against acc-0, acc-1,
    app-0, net-0, net-1, rx-0, rx-1, tx-0 with Zenoh's defaults. ZENOH_RUNTIME in the environment wins."""
    child_env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if env is not None:
        child_env["ZENOH_RUNTIME"] = env
    q = subprocess.run([sys.executable, "-c", THREADS, free_endpoint()], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, start_new_session=True, env=child_env)
    assert q.returncode == 0, q.stderr[-1500:]
    out = json.loads(q.stdout.strip().splitlines()[-1])
    assert out["got"] == 100  # the messages went through
    if env is None:
        assert "app-0" in out["zenoh"] and all(n.startswith("app-") for n in out["zenoh"]), out
    else:
        assert {"rx-0", "rx-1", "tx-0"} <= set(out["zenoh"]), out  # the environment's two rx workers, the rest Zenoh's


def test_a_picked_port_is_outside_the_ephemeral_range_so_no_port_0_listener_takes_it_first() -> None:
    """The launcher tells every process the world's endpoint before the world binds it. A port bind(0) had handed out
    was free again, and an agent or the watcher listening on port 0 (started with the world) got it first once
    (the world: "Address already in use"). A picked port is outside the range bind(0) and connect() hand out, and
    stays free while 300 port-0 listeners open."""
    lo, hi = transport.ephemeral_ports()
    picked = {transport.free_tcp_port() for _ in range(20)}
    assert all(not lo <= p <= hi and p >= 1024 for p in picked), (sorted(picked), lo, hi)
    assert len(picked) > 1  # random picks: launchers starting at once pick apart
    port = picked.pop()
    held: list[socket.socket] = []
    try:
        for _ in range(300):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            held.append(s)
            s.bind(("127.0.0.1", 0))
            s.listen()
            assert s.getsockname()[1] != port
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as world:
            world.bind(("127.0.0.1", port))
            world.listen()
    finally:
        for s in held:
            s.close()


def test_with_no_room_below_the_ephemeral_range_a_port_the_os_hands_out_is_used(tmp_path: Path,
                                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    ranges = tmp_path / "ip_local_port_range"
    ranges.write_text("1024\t60999\n")  # a machine whose ephemeral range starts low
    monkeypatch.setattr(transport, "EPHEMERAL_RANGE", ranges)
    assert transport.ephemeral_ports() == (1024, 60999)
    port = transport.free_tcp_port()
    assert 1024 <= port <= 60999
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", port))
