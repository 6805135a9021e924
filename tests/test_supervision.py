"""`standoff launch` supervises its processes: a dead agent leaves the others flying; --respawn brings it back."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import time
import json
from pathlib import Path

import numpy as np

from procs import CLI, ROOT, stop_launcher, wait_for_world_tick, with_text
from configs.scenario import load_scenario
from standoff.recording import iter_messages, load_recording

ROLES = ROOT / "tests" / "data" / "roles.toml"


def launch_and_kill(cfg: Path, out: Path, kill_at_tick: int, *extra: str, timeout: float = 240.0,
                    victim: str = "agent:2", sig: int = signal.SIGKILL, rc: int = 0) -> tuple[dict | None, str]:
    """Launch, send `sig` to `victim` once the world is at `kill_at_tick`; (the --json summary or None when the
    launcher is expected to fail, the launcher's log)."""
    err = out.with_suffix(".launch.log")
    with open(err, "wb") as f:
        p = subprocess.Popen(CLI + ["-v", "launch", str(cfg), "-o", str(out), "--json", *extra], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=f, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        pid = None
        while pid is None and time.monotonic() < deadline:
            m = re.search(rf"started {victim} \(pid (\d+)\)", err.read_text(errors="replace"))
            pid = int(m.group(1)) if m else None
            time.sleep(0.05)
        assert pid is not None, err.read_text()[-2000:]
        wait_for_world_tick(err, load_scenario(cfg).name, kill_at_tick, max(1.0, deadline - time.monotonic()) + 60)
        os.kill(pid, sig)
        stdout, _ = p.communicate(timeout=timeout)
    finally:
        stop_launcher(p)
        if sig == signal.SIGSTOP:
            try:
                os.kill(pid, signal.SIGKILL)  # a stopped process the launcher could not stop
            except (ProcessLookupError, TypeError):
                pass
    assert p.returncode == rc, err.read_text()[-3000:]
    return (json.loads(stdout) if rc == 0 else None), err.read_text(errors="replace")


def test_a_killed_agent_leaves_world_recorder_and_peer_running_to_the_end(tmp_path: Path) -> None:
    cfg = with_text(ROLES, tmp_path / "sup.toml", {"duration = 100.0": "duration = 200.0"})
    s, log = launch_and_kill(cfg, tmp_path / "sup.mcap", 1200)
    assert s["process_deaths"] == 1, s["process_events"]
    ev = s["process_events"][0]
    assert ev["process"] == "agent:2" and ev["what"] == "died" and "SIGKILL" in ev["detail"] and "no --respawn" in ev["detail"]
    assert "agent:2 died" in log
    sc, tr = load_recording(tmp_path / "sup.mcap")
    assert len(tr.t) == sc.ticks  # the world ran to its end
    k_dead = int(ev["t_s"] / sc.dt)
    assert 0 < k_dead < sc.ticks - 400
    r = tr.range_and_los()[0]
    assert np.max(np.abs(r[0, -400:] - 200.0)) < 5.0  # UAV 1 kept tracking, alone, to the end
    assert tr.role[0, -1] == 1 and tr.master[1, -1] == 0  # ... as Master of itself; nothing reported for UAV 2
    logs = [d["message"] for topic, _s, d, _n in iter_messages(tmp_path / "sup.mcap") if topic == "/viz/log"]
    assert any(m.startswith("agent:2 died") for m in logs)  # Foxglove's event log shows it


def test_with_respawn_the_agent_comes_back_and_both_finish_tracking(tmp_path: Path) -> None:
    cfg = with_text(ROLES, tmp_path / "re.toml", {"duration = 100.0": "duration = 400.0"})
    s, _ = launch_and_kill(cfg, tmp_path / "re.mcap", 1200, "--respawn", "--respawn-delay", "0.5")
    whats = [(e["process"], e["what"]) for e in s["process_events"]]
    assert whats == [("agent:2", "died"), ("agent:2", "respawned")], s["process_events"]
    sc, tr = load_recording(tmp_path / "re.mcap")
    assert len(tr.t) == sc.ticks
    r = tr.range_and_los()[0]
    back = int(s["process_events"][1]["t_s"] / sc.dt)
    reports = np.flatnonzero(tr.master[1, back:] > 0)
    assert reports.size, "agent 2 never reported after its respawn"
    first = back + int(reports[0])  # a new process: imports and a Zenoh session first (~2 s wall, tens of s here)
    assert first < sc.ticks - 2000, (back, first)
    assert tr.master[1, first:].min() > 0  # ... and from then on without a gap: its tuples are taken (new seq)
    assert tr.master[0, -1] == tr.master[1, -1] > 0  # the two agree on the Master again
    assert np.max(np.abs(r[:, -200:] - 200.0)) < 10.0, np.max(np.abs(r[:, -200:] - 200.0), axis=1)  # both tracking at the end
    assert s["uav"]["2"]["continuity"] > 0.5


def test_a_stuck_run_is_stopped_and_says_where(tmp_path: Path) -> None:
    """A world frozen mid-run (SIGSTOP: alive, silent) would hold the run forever; --stall-timeout ends it."""
    t0 = time.monotonic()
    s, log = launch_and_kill(ROLES, tmp_path / "stuck.mcap", 300, "--stall-timeout", "5", victim="world",
                             sig=signal.SIGSTOP, rc=1, timeout=120)
    m = re.search(r"the run is stuck: no new tick for 5 s \(world at tick (\d+)\)", log)
    assert m, log[-2000:]
    assert 0 <= int(m.group(1)) < 2000
    assert "--- world:" in log and "--- agent:1:" in log and "--- record:" in log  # every process's last lines
    assert time.monotonic() - t0 < 90  # stopped by the watchdog, not by the test's timeout
    # what was recorded before the stall is kept, up to about the tick named (the launcher's view of the clock and
    # the recorder's each trail the world by a few ticks, and the world publishes a tick's truth before its clock)
    _, tr = load_recording(tmp_path / "stuck.mcap")
    assert int(m.group(1)) - 10 <= len(tr.t) <= int(m.group(1)) + 4
    assert np.array_equal(tr.t, np.arange(len(tr.t)) * 0.05)  # no tick missing


def test_ready_means_ready_and_alive_whatever_order_the_tokens_arrive_in() -> None:
    """A world restarted under running agents learns their tokens from the liveliness history, in no set order.
    Had it started on `ready` alone it would find an agent not yet alive at tick 0 and fly its UAV straight
    (the world_restart fault cell once differed from the undisturbed run by 1.87 m that way)."""
    import threading

    import zenoh

    from protocol.keys import Keys
    from runtime.roster import Roster
    from runtime.session_config import zenoh_config

    keys = Keys("roster_order")
    with zenoh.open(zenoh_config("peer", ["tcp/127.0.0.1:0"], [])) as s:
        roster = Roster(keys)
        sub = roster.subscribe(s)
        ready = s.liveliness().declare_token(f"{keys.prefix}/ready/agent/1")  # ready first, on purpose
        got: list[set[str]] = []
        waiter = threading.Thread(target=lambda: got.append(roster.wait("ready", {"agent/1"}, 10.0)))
        waiter.start()
        time.sleep(1.0)
        assert waiter.is_alive(), "wait('ready') returned for a process that is not alive"
        assert not roster.is_ready("agent/1")
        alive = s.liveliness().declare_token(keys.alive("agent/1"))
        waiter.join(5.0)
        assert got == [set()] and roster.is_ready("agent/1")
        del ready, alive, sub
