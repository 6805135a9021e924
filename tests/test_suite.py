"""`make test`'s runner (tests/suite.py): a signal stops every stream, and what their tests started, cleanly."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from procs import ROOT, stop_groups

SELECT = ["-k", "frozen_peer", "-p", "no:cacheprovider"]  # one wall-clock test that starts a child and SIGSTOPs it


def _children() -> dict[int, list[int]]:
    """parent pid -> child pids, from /proc (Linux, where the suite runs)."""
    out: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])  # the name may hold spaces: after its ')'
            except (OSError, IndexError, ValueError):
                continue
            out.setdefault(ppid, []).append(int(d))
    return out


def _descendants(pid: int) -> dict[int, int]:
    """Every live descendant of pid -> its depth below pid (1: a child)."""
    tree, seen, todo = _children(), {}, [(pid, 0)]
    while todo:
        p, depth = todo.pop()
        for c in tree.get(p, []):
            seen[c] = depth + 1
            todo.append((c, depth + 1))
    return seen


def _state(pid: int) -> str:
    """The process's state letter (R, S, T stopped, Z zombie...); "" if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    return _state(pid) not in ("", "Z")


def _frozen_peer(pids: dict[int, int]) -> int | None:
    """The frozen-peer test's publisher (its script names the key t/tick) once it is SIGSTOPped."""
    for pid in pids:
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read()
        except OSError:
            continue
        if b"t/tick" in cmd and _state(pid) == "T":
            return pid
    return None


def test_sigterm_stops_every_stream_and_the_processes_their_tests_started(tmp_path: Path) -> None:
    """SIGTERM to the suite while a wall-clock test holds a SIGSTOPped child: the streams get SIGINT, pytest
    unwinds, the test's finalizer resumes and stops its child; the suite says so and exits 128 + 15."""
    log = open(tmp_path / "suite.log", "wb")
    suite = subprocess.Popen([sys.executable, "tests/suite.py", *SELECT], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)
    seen: dict[int, int] = {}
    try:
        deadline = time.monotonic() + 120.0
        frozen = None
        while time.monotonic() < deadline and suite.poll() is None and frozen is None:
            seen.update(_descendants(suite.pid))
            frozen = _frozen_peer(seen)  # the test is in its frozen stretch (2.5 s)
            time.sleep(0.05)
        assert suite.poll() is None and frozen is not None, (tmp_path / "suite.log").read_text(errors="replace")
        t0 = time.monotonic()
        suite.send_signal(signal.SIGTERM)
        rc = suite.wait(timeout=60.0)
        took = time.monotonic() - t0
    finally:
        stop_groups([suite], grace=5.0)
    out = (tmp_path / "suite.log").read_text(errors="replace")
    for line in out.splitlines():  # a stopped suite keeps its streams' logs and names them; these are ours to remove
        if "wall-clock logs: " in line:
            for name in line.split("wall-clock logs: ", 1)[1].rstrip(" =").split(", "):
                Path(name).unlink(missing_ok=True)
    assert rc == 128 + signal.SIGTERM, (rc, out[-3000:])
    assert "stopped by signal 15" in out, out[-3000:]
    assert took < 30.0, f"the suite took {took:.1f} s to stop"  # suite.GRACE: no stream had to be killed
    left = [p for p in seen if _alive(p)]
    assert not left, f"still running after the suite stopped: {left} of {sorted(seen)}"
