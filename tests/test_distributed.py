"""Real processes, real Zenoh sessions, real MCAP files (issue 3)."""
from __future__ import annotations

import math
import time
import random
from collections import defaultdict, deque
from pathlib import Path

import msgpack
import numpy as np
import pytest

from fuzzing import CATEGORIES, mutant
from procs import ROOT, Procs, launch, start_run, wait_started, warnings_of, with_text
from configs.scenario import load_scenario
from standoff.metrics import summarize
from standoff.recording import iter_messages, load_recording
from standoff.runner import run_scenario

ROLES = ROOT / "tests" / "data" / "roles.toml"


def payloads(path: Path) -> dict[str, list[dict]]:
    """Recorded bus documents per channel, wall-clock fields removed."""
    out: dict[str, list[dict]] = defaultdict(list)
    for topic, _schema, doc, _ns in iter_messages(path, raw_only=True):
        doc.pop("epoch", None)
        out[topic].append(doc)
    return out


def test_lockstep_is_deterministic_and_equals_the_inprocess_runner(tmp_path: Path) -> None:
    a = launch(ROLES, tmp_path / "a.mcap")
    b = launch(ROLES, tmp_path / "b.mcap")
    pa, pb = payloads(tmp_path / "a.mcap"), payloads(tmp_path / "b.mcap")
    assert set(pa) == set(pb) and len(pa) >= 14  # clock, truth, 2 x (pose, sensor, cmd, tuple, target, status)
    for topic in pa:
        assert pa[topic] == pb[topic], topic
    sc, tr = load_recording(tmp_path / "a.mcap")
    ref = run_scenario(load_scenario(ROLES))
    assert tr.t.shape == ref.t.shape
    assert np.max(np.abs(tr.pos - ref.pos)) <= 1e-9
    assert np.array_equal(tr.master, ref.master)
    inproc = summarize(sc, ref)
    for key in ("phase_convergence_time_s", "role_change_times_s", "tau_decision_s"):
        assert a[key] == inproc[key] == b[key], key
    assert a["role_changes"] == 4


def test_tau_bound_holds_with_delay_below_dt_sync(tmp_path: Path) -> None:
    # In lockstep a message already takes one tick (0.05 s); 0.08-0.10 s more gives an age of
    # 0.15 s at the receiver, below dt_sync = 0.2 s.
    links = "\n[[link]]\nfrom = 1\nto = 2\ndelay = 0.08\njitter = 0.02\n\n[[link]]\nfrom = 2\nto = 1\ndelay = 0.08\njitter = 0.02\n"
    cfg = with_text(ROLES, tmp_path / "delay.toml", {}, links)
    s = launch(cfg, tmp_path / "d.mcap")
    assert s["role_changes"] == 4
    assert s["tau_within_bound"], s["tau_decision_s"]
    assert all(0.15 <= t < s["tau_bound_s"] for t in s["tau_decision_s"])  # the delay shows, the bound holds
    assert s["tuples_discarded"] == 0 and s["messages_delayed_by_link"] > 0


def test_recorded_drop_counts_match_the_configured_rate(tmp_path: Path) -> None:
    links = "\n[[link]]\nfrom = 1\nto = 2\ndrop = 0.3\n\n[[link]]\nfrom = 2\nto = 1\ndrop = 0.3\n"
    cfg = with_text(ROLES, tmp_path / "drop.toml", {}, links)
    s = launch(cfg, tmp_path / "drop.mcap")
    offered, dropped = s["messages_offered_to_link"], s["messages_dropped_by_link"]
    assert offered > 3000  # tuples (10 Hz) and target shares (10 Hz) in both directions over 100 s
    sigma = math.sqrt(0.3 * 0.7 / offered)
    assert abs(dropped / offered - 0.3) < 5 * sigma, (dropped, offered)
    # what was not dropped arrived: the decision layers received the surviving tuples
    assert s["tuples_received"] < 0.8 * offered / 2 + 5 * math.sqrt(offered)


def test_delay_above_dt_sync_discards_tuples_and_keeps_the_last_valid_role(tmp_path: Path) -> None:
    links = "\n[[link]]\nfrom = 1\nto = 2\ndelay = 0.3\n\n[[link]]\nfrom = 2\nto = 1\ndelay = 0.3\n"
    cfg = with_text(ROLES, tmp_path / "late.toml", {}, links)
    s = launch(cfg, tmp_path / "late.mcap")
    for m in s["uav"].values():
        c = m["counters"]
        assert c["tuples_received"] > 900 and c["tuples_discarded"] == c["tuples_received"], (c, warnings_of(tmp_path / "late.logs"))
        assert c["decisions_invalid"] >= 999  # every decision tick: the peer is never heard in time
        assert c["role_changes"] == 0  # D = -1 throughout: each keeps its bootstrap decision
    assert s["tuples_discarded"] == s["tuples_received"]


def test_sigkill_of_one_agent_leaves_the_others_running_and_tracking(tmp_path: Path, procs: Procs) -> None:
    cfg = with_text(ROLES, tmp_path / "kill.toml", {"duration = 100.0": "duration = 160.0"})
    _, p = start_run(procs, cfg, "killtest", tmp_path / "k.mcap")
    rec, a1, a2, world = p["rec"], p["a1"], p["a2"], p["world"]
    wait_started(procs, 3.0)  # well into the run
    a2.kill()  # SIGKILL
    procs.wait_ok(world, 240)
    procs.wait_ok(a1, 30)
    procs.wait_ok(rec, 30)
    assert a2.wait(timeout=10) == -9
    assert "is gone" in procs.log("agent1")
    sc, tr = load_recording(tmp_path / "k.mcap")
    k_dead = int(np.max(np.nonzero(~np.isnan(tr.cmd_speed[1]))[0]))  # last command from agent 2
    assert k_dead < len(tr.t) - 200
    r1 = tr.range_and_los()[0][0]
    assert np.all(np.isnan(tr.cmd_speed[1, k_dead + 1:]))
    assert np.max(np.abs(r1[-400:] - 200.0)) < 5.0  # the survivor keeps tracking on its own


BAD_PAYLOADS = [
    b"", b"\xc1", b"garbage" * 10, msgpack.packb([1, 2, 3]), msgpack.packb({"v": 1, "k": "pose"})[:-2],
    msgpack.packb({"v": 99, "k": "pose", "tick": 0, "i": 0, "b": {}}),
    msgpack.packb({"v": 1, "k": "nope", "tick": 0, "i": 0, "b": {}}),
    msgpack.packb({"v": 1, "k": "pose", "tick": 0, "i": 0, "b": {"uav": 1, "tick": 0, "t": 0.0, "x": float("nan"), "y": 0.0, "heading": 0.0, "speed": 15.0}}),
    msgpack.packb({"v": 1, "k": "pose", "tick": 0, "i": 0, "b": {"uav": 1, "tick": 0, "t": 0.0, "x": 1e300, "y": 0.0, "heading": 0.0, "speed": 15.0}}),
    msgpack.packb({"v": 1, "k": "cmd", "tick": 0, "i": 0, "b": {"uav": 2, "tick": 0, "t": 0.0, "speed": "fast", "yaw_rate": 0.0}}),
]


def test_malformed_payloads_on_every_key_change_nothing_but_the_counters(tmp_path: Path, procs: Procs) -> None:
    import zenoh

    from protocol.keys import UAV_KINDS, Keys
    from runtime.session_config import zenoh_config

    ep, p = start_run(procs, ROLES, "fuzz", tmp_path / "f.mcap")
    rec, a1, a2, world = p["rec"], p["a1"], p["a2"], p["world"]
    keys = Keys("fuzz")
    shared = {"clock": keys.clock, "truth": keys.truth, "event": keys.event, "health": keys.health("world")}
    targets = list(shared.values()) + [keys.uav(i, k) for i in (1, 2) for k in UAV_KINDS]
    # every category, many shapes, each on the key it is bad for (on another key a mutant could be a valid forgery,
    # which is access control's business, not the decoder's)
    mutants: dict[str, list[bytes]] = defaultdict(list)
    for seed in range(60):
        for c in CATEGORIES:
            payload, kind, uav, _reason = mutant(seed, c)
            key = shared[kind] if kind in shared else keys.uav(uav, kind)
            mutants[key].append(payload)
    sent = replayed = 0
    captured: deque[tuple[float, str, bytes]] = deque()  # real traffic, replayed a second later: stale
    with zenoh.open(zenoh_config("peer", ["tcp/127.0.0.1:0"], [ep])) as session:
        pubs = {k: session.declare_publisher(k) for k in targets}
        spy = session.declare_subscriber(keys.all, lambda smp: captured.append((time.monotonic(), str(smp.key_expr), smp.payload.to_bytes())))
        n = 0
        while world.poll() is None and sent < 40000:
            for key, pub in pubs.items():
                ms = mutants.get(key, [])
                for bad in BAD_PAYLOADS + (ms[n % len(ms):n % len(ms) + 8] if ms else []):
                    pub.put(bad)
                    sent += 1
            n += 8
            while captured and time.monotonic() - captured[0][0] > 1.0:
                _t, key, payload = captured.popleft()
                if key in pubs and random.random() < 0.05:
                    pubs[key].put(payload)
                    replayed += 1
            time.sleep(0.05)
        del spy
    procs.wait_ok(world, 240)
    procs.wait_ok(a1, 30)
    procs.wait_ok(a2, 30)
    procs.wait_ok(rec, 30)
    assert sent > 1000 and replayed > 50
    sc, tr = load_recording(tmp_path / "f.mcap")
    ref = run_scenario(load_scenario(ROLES))
    assert np.max(np.abs(tr.pos - ref.pos)) <= 1e-9  # the run is unchanged
    assert np.array_equal(tr.master, ref.master)
    rejected = [doc for topic, _s, doc, _n in iter_messages(tmp_path / "f.mcap") if topic.endswith("/_rejected")]
    assert len(rejected) > 100 and {d["reason"] for d in rejected} >= {"malformed", "unknown_version", "unknown_kind", "non_finite", "out_of_range", "bad_field"}
    statuses = [doc for topic, _s, doc, _n in iter_messages(tmp_path / "f.mcap") if topic.endswith("/status")]
    assert max(d["rejected_payloads"] for d in statuses) > 0  # the agents counted them
    assert "sender_mismatch" in procs.log("world") or "bad_field" in procs.log("world")
    assert all("stale" in procs.log(n) for n in ("agent1", "agent2"))  # the replays were seen and refused by name


@pytest.mark.serial  # wall-clock timing: at normal priority, beside the niced computing tests (tests/suite.py)
def test_realtime_clock_offset_is_measured_and_correction_lets_tuples_through(tmp_path: Path) -> None:
    short = {"duration = 100.0": "duration = 12.0"}
    base = with_text(ROLES, tmp_path / "rt.toml", short)
    s0 = launch(base, tmp_path / "rt.mcap", "--realtime")
    assert s0["tuples_received"] > 150 and s0["tuples_discarded"] == 0  # clocks agree: nothing discarded
    assert all(abs(m["timing"]["clock_offset_ms"]) < 20.0 for m in s0["uav"].values())
    offset = {**short, "position = [463.4, 438.0]": "position = [463.4, 438.0]\nclock_offset = 0.5"}
    skew = with_text(ROLES, tmp_path / "skew.toml", offset)
    s1 = launch(skew, tmp_path / "skew.mcap", "--realtime")
    assert s1["tuples_received"] > 150
    assert s1["tuples_discarded"] >= 0.95 * s1["tuples_received"]  # 0.5 s offset > dt_sync = 0.2 s: the paper's raw clocks
    assert all(m["counters"]["decisions_invalid"] > 50 for m in s1["uav"].values())
    # the offset is measured from the tuples' round trips, within 20 ms, on both sides (UAV 2's clock is 0.5 s ahead)
    assert abs(s1["uav"]["1"]["timing"]["clock_offset_ms"] - 500.0) < 20.0, s1["uav"]["1"]["timing"]
    assert abs(s1["uav"]["2"]["timing"]["clock_offset_ms"] + 500.0) < 20.0, s1["uav"]["2"]["timing"]
    fixed = with_text(ROLES, tmp_path / "fixed.toml", {**offset, "[decision]\n": "[decision]\nclock_correction = true\n"})
    s2 = launch(fixed, tmp_path / "fixed.mcap", "--realtime")
    # corrected: only the tuples of the first round trip (before an offset is known) fail dt_sync
    assert s2["tuples_discarded"] < 0.05 * s2["tuples_received"], (s2["tuples_discarded"], s2["tuples_received"])
    assert all(m["counters"]["decisions_invalid"] < 20 for m in s2["uav"].values())


@pytest.mark.serial  # wall-clock timing: at normal priority, beside the niced computing tests (tests/suite.py)
def test_a_hung_agent_is_declared_gone_within_the_lease_and_the_run_goes_on(tmp_path: Path, procs: Procs) -> None:
    import signal

    cfg = with_text(ROLES, tmp_path / "hang.toml", {"duration = 100.0": "duration = 160.0"})
    _, p = start_run(procs, cfg, "hangtest", tmp_path / "h.mcap")
    rec, a1, a2, world = p["rec"], p["a1"], p["a2"], p["world"]
    wait_started(procs, 2.0)
    a2.send_signal(signal.SIGSTOP)  # a hang, not a crash: its sockets stay open
    t_stop = time.monotonic()
    while "is gone" not in procs.log("world") and time.monotonic() - t_stop < 15:
        time.sleep(0.05)
    detected = time.monotonic() - t_stop
    time.sleep(1.0)
    a2.send_signal(signal.SIGCONT)
    assert detected < 4.0, detected  # lease 2 s (plus the 2-core machine's scheduling)
    procs.wait_ok(world, 240)
    procs.wait_ok(a1, 30)
    procs.wait_ok(rec, 30)
    procs.wait_ok(a2, 60)  # resumed, rejoined, ended with the run
    sc, tr = load_recording(tmp_path / "h.mcap")
    r1 = tr.range_and_los()[0][0]
    assert np.max(np.abs(r1[-400:] - 200.0)) < 5.0  # agent 1 kept tracking through its peer's hang
