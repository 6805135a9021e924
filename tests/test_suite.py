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


def _stat(pid: int) -> list[str]:
    """/proc/<pid>/stat's fields after the name (state, ppid, ...); [] if the process is gone. The name may hold
    spaces, so the fields start after its closing ')'."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except OSError:
        return []


def _descendants(pid: int) -> set[int]:
    """Every live descendant of pid (Linux's /proc, where the suite runs)."""
    children: dict[int, list[int]] = {}
    for d in filter(str.isdigit, os.listdir("/proc")):
        fields = _stat(int(d))
        if len(fields) > 1:
            children.setdefault(int(fields[1]), []).append(int(d))
    found: set[int] = set()
    todo = [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            found.add(c)
            todo.append(c)
    return found


def _alive(pid: int) -> bool:
    return _stat(pid)[:1] not in ([], ["Z"])


def _frozen_peer_in(pids: set[int]) -> bool:
    """Whether the frozen-peer test's publisher (its script names the key t/tick) is among pids, SIGSTOPped."""
    for pid in pids:
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read()
        except OSError:
            continue
        if b"t/tick" in cmd and _stat(pid)[:1] == ["T"]:
            return True
    return False


def test_sigterm_stops_every_stream_and_the_processes_their_tests_started(tmp_path: Path) -> None:
    """SIGTERM to the suite while a wall-clock test holds a SIGSTOPped child: the streams get SIGINT, pytest
    unwinds, the test's finalizer resumes and stops its child; the suite says so and exits 128 + 15."""
    with open(tmp_path / "suite.log", "wb") as log:
        suite = subprocess.Popen([sys.executable, "tests/suite.py", *SELECT], cwd=ROOT, stdout=log,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    seen: set[int] = set()
    try:
        deadline = time.monotonic() + 120.0
        frozen = False
        while time.monotonic() < deadline and suite.poll() is None and not frozen:
            seen |= _descendants(suite.pid)
            frozen = _frozen_peer_in(seen)  # the test is in its frozen stretch (2.5 s)
            time.sleep(0.05)
        assert suite.poll() is None and frozen, (tmp_path / "suite.log").read_text(errors="replace")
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
