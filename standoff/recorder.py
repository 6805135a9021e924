"""`standoff record`: every message on standoff/<run>/** into one MCAP file.

One channel per key, JSON encoding with a JSON Schema per message kind (what Foxglove
displays), log time = receipt wall time, publish time = the message's simulated time.
Payloads that fail validation go to the channel `<prefix>/_rejected` with the reason, so
nothing that was on the bus is silently missing. The run's config text, seed and clock
mode are MCAP metadata. The file is finished (summary + index written) on the world's
final clock, on SIGINT and on SIGTERM.
"""
from __future__ import annotations

import argparse
import json
import logging
import queue
import time
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from protocol.codec import VERSION, DecodeError, Envelope, decode, json_schema, to_plain
from protocol.keys import Keys
from standoff import __version__
from standoff.config import Scenario
from standoff.lifecycle import stop_event
from standoff.roster import Roster, roles_from
from standoff.transport import DEFAULT_EXPECT, open_session

log = logging.getLogger("standoff.record")
REJECTED_SCHEMA = {"type": "object", "title": "standoff.rejected", "properties": {
    "key": {"type": "string"}, "reason": {"type": "string"}, "detail": {"type": "string"}, "size": {"type": "integer"}},
    "required": ["key", "reason", "detail", "size"]}
DRAIN_AFTER_DONE = 0.5  # [s] keep recording this long after the final clock (late statuses)


def _time_of(body: Any) -> float:
    for name in ("t", "t_send"):
        v = getattr(body, name, None)
        if isinstance(v, float):
            return v
    return 0.0


class McapSink:
    """Channels and schemas created on first use; one JSON document per message."""

    def __init__(self, path: Path, sc: Scenario, keys: Keys, clock_mode: str) -> None:
        run = keys.run
        self.rejected_topic = f"{keys.prefix}/_rejected"
        path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(path, "wb")
        self.w = Writer(self.f, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
        self.w.start(profile="", library=f"standoff {__version__}")
        self.w.add_metadata("standoff", {
            "run": run, "scenario": sc.name, "seed": str(sc.seed), "clock": clock_mode,
            "protocol_version": str(VERSION), "software_version": __version__, "config": sc.text,
        })
        self.schemas: dict[str | None, int] = {}  # message kind (None: rejected) -> schema id
        self.channels: dict[str, int] = {}
        self.count = 0

    def _channel(self, topic: str, kind: str | None) -> int:
        """Channel of `topic`; its schema is the kind's (None: the rejected-payload schema), built once."""
        if topic not in self.channels:
            if kind not in self.schemas:
                schema = json_schema(kind) if kind is not None else REJECTED_SCHEMA
                self.schemas[kind] = self.w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            self.channels[topic] = self.w.register_channel(topic, "json", self.schemas[kind])
        return self.channels[topic]

    def write(self, key: str, payload: bytes, recv_ns: int) -> Envelope | None:
        """Record one payload; returns it decoded (None if it was rejected, which is recorded too)."""
        try:
            env = decode(payload)
        except DecodeError as exc:
            ch = self._channel(self.rejected_topic, None)
            doc = {"key": key, "reason": exc.reason, "detail": exc.detail[:200], "size": len(payload)}
            self.w.add_message(ch, log_time=recv_ns, publish_time=recv_ns, data=json.dumps(doc).encode(), sequence=0)
            self.count += 1
            return None
        ch = self._channel(key, env.kind)
        doc = {"tick": env.tick, "index": env.index, **to_plain(env.body)}
        t = _time_of(env.body)
        self.w.add_message(ch, log_time=recv_ns, publish_time=int(round(t * 1e9)) if t > 0 else recv_ns,
                           data=json.dumps(doc).encode(), sequence=env.tick % (1 << 32))
        self.count += 1
        return env

    def close(self) -> None:
        self.w.finish()
        self.f.close()


def main(sc: Scenario, out: Path, args: argparse.Namespace) -> int:
    keys = Keys(args.run or sc.name)
    stop = stop_event()
    q: queue.Queue[tuple[str, bytes, int]] = queue.Queue()
    sink = McapSink(out, sc, keys, "realtime" if args.realtime else "lockstep")
    done_at: float | None = None
    try:
        with open_session(args) as session:
            sub = session.declare_subscriber(keys.all, lambda s: q.put((str(s.key_expr), s.payload.to_bytes(), time.time_ns())))
            roster = Roster(keys)
            roster_sub = roster.subscribe(session)
            tokens = roster.start_up(session, "record", roles_from(args.expect or DEFAULT_EXPECT, sc.uav_ids), 60.0, stop)
            log.info("recording %s to %s", keys.all, out)
            while not stop.is_set():
                if done_at is not None and time.monotonic() - done_at > DRAIN_AFTER_DONE:
                    break
                try:
                    key, payload, ns = q.get(timeout=0.1)
                except queue.Empty:
                    continue
                env = sink.write(key, payload, ns)
                if done_at is None and env is not None and env.kind == "clock" and env.body.done:
                    done_at = time.monotonic()
            del tokens, sub, roster_sub
        while not q.empty():  # what arrived before the session closed
            sink.write(*q.get_nowait())
    finally:
        sink.close()
        log.info("wrote %d messages to %s", sink.count, out)
    return 0
