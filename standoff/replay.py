"""`standoff replay FILE`: put a recording's bus traffic back on Zenoh with its original timing.

Like `ros2 bag play`: every raw channel (standoff/<run>/...) is republished in log-time
order, each payload rebuilt byte for byte from its recorded document (`codec.payload_of`),
at the recorded pace scaled by --speed (0: as fast as the subscribers take it). Anything
that subscribes — an agent, `standoff view`, another recorder — sees the run again; a
recorder of the replay writes the same payloads. Derived (/viz/...) topics are not
replayed: a recorder or viewer derives them again from the traffic. Rejected payloads
were never valid messages and are not replayed either.
"""
from __future__ import annotations

import argparse
import logging
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from protocol.codec import payload_of
from protocol.keys import Keys
from configs.scenario import ConfigError
from runtime.lifecycle import stop_event
from standoff.recording import iter_messages, scenario_of
from runtime.roster import Roster, roles_from
from standoff.tables import Progress
from runtime.transport import open_session

log = logging.getLogger("standoff.replay")
START_TIMEOUT = 60.0  # [s] for the expected subscribers to be ready
LINGER = 1.0  # [s] after the last put: closing a session at once can drop what is still queued
FINISH_TIMEOUT = 60.0  # [s] for an expected recorder to finish (it exits on the final clock)


def load_traffic(path: Path, run: str, new_run: str) -> list[tuple[int, str, bytes]]:
    """(log time ns, key, payload) of every replayable message, in log-time order, keys moved to `new_run`."""
    keys = Keys(run)
    old, new = keys.prefix + "/", Keys(new_run).prefix + "/"
    out = []
    for topic, _schema, doc, ns in iter_messages(path, raw_only=True, log_time_order=True):
        if topic == keys.rejected or not topic.startswith(old):
            continue
        try:
            payload = payload_of(doc)
        except ValueError as exc:
            raise ConfigError(str(path), topic, f"recorded document cannot be replayed: {exc}") from None
        out.append((ns, new + topic[len(old):], payload))
    if not out:
        raise ConfigError(str(path), "(messages)", f"no bus traffic under {old} to replay")
    return out


def play(session: Any, traffic: list[tuple[int, str, bytes]], speed: float, stop: threading.Event,
         progress: Progress | None = None) -> int:
    """Publish `traffic` once at `speed` x the recorded pace; returns the number of messages put."""
    pubs: dict[str, Any] = {}
    t0_log, t0_wall = traffic[0][0], time.monotonic()
    sent = 0
    for n, (ns, key, payload) in enumerate(traffic):
        if stop.is_set():
            break
        if speed > 0:
            delay = t0_wall + (ns - t0_log) / 1e9 / speed - time.monotonic()
            if delay > 0:
                stop.wait(delay)
        pub = pubs.get(key)
        if pub is None:
            pub = pubs[key] = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        pub.put(payload)
        sent += 1
        if progress is not None and n % 200 == 0:
            progress(n, len(traffic))
    if progress is not None:
        progress(len(traffic), len(traffic))
    for pub in pubs.values():
        pub.undeclare()
    return sent


def main(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if args.speed < 0:
        raise ValueError(f"--speed must be >= 0 (0: as fast as possible), not {args.speed}")
    sc, meta = scenario_of(path)
    run = args.run or meta["run"]
    traffic = load_traffic(path, meta["run"], run)
    span = (traffic[-1][0] - traffic[0][0]) / 1e9
    log.info("replaying %d messages (%.1f s recorded) from %s onto standoff/%s/** at %sx", len(traffic), span, path, run,
             args.speed or "max")
    stop = stop_event()
    args.run = run
    keys = Keys(run)
    with open_session(args, is_world=True, user="replay") as session:  # it stands in for the world: listens where the world would
        roster = Roster(keys)
        roster_sub = roster.subscribe(session)
        expect = roles_from(args.expect, sc.uav_ids) if args.expect else set()
        tokens = roster.start_up(session, "replay", expect, START_TIMEOUT, stop)
        missing = roster.wait("ready", expect, START_TIMEOUT, stop)
        if missing and not stop.is_set():
            raise TimeoutError(f"replay: {sorted(missing)} not ready after {START_TIMEOUT:.0f} s")
        rounds = 0
        while not stop.is_set():
            sent = play(session, traffic, args.speed, stop, Progress(f"replay {path.name}"))
            rounds += 1
            log.info("round %d: %d messages", rounds, sent)
            if not args.loop:
                break
        stop.wait(LINGER)
        if "record" in expect and roster.wait_gone({"record"}, FINISH_TIMEOUT, stop):
            log.warning("the recorder is still running %.0f s after the replay ended", FINISH_TIMEOUT)
        del tokens, roster_sub
    print(f"replayed {path} onto standoff/{run}/** ({rounds} round(s), {len(traffic)} messages each)")
    return 0
