"""Reading a recording back: the scenario it ran and its trace, for the metrics and reports."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Iterator

from mcap.reader import make_reader

from protocol.codec import KINDS, from_plain
from protocol.keys import Keys
from standoff.config import ConfigError, Scenario, parse_scenario
from standoff.trace import Trace, TraceBuilder


def read_metadata(path: Path) -> dict[str, str]:
    with open(path, "rb") as f:
        for m in make_reader(f).iter_metadata():
            if m.name == "standoff":
                return dict(m.metadata)
    raise ConfigError(str(path), "(metadata)", "not a standoff recording (no 'standoff' metadata record)")


def iter_messages(path: Path) -> Iterator[tuple[str, str, dict[str, Any], int]]:
    """(topic, schema name, JSON document, log time ns) in file order."""
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            yield channel.topic, schema.name if schema else "", json.loads(message.data), message.log_time


def body_of(kind: str, doc: dict[str, Any]) -> dict[str, Any]:
    """The message body of a recorded document (which also carries the envelope's tick and index)."""
    names = {f.name for f in dataclasses.fields(KINDS[kind])}
    return {k: v for k, v in doc.items() if k in names}


def load_recording(path: str | Path) -> tuple[Scenario, Trace]:
    """Scenario (from the embedded config) and the trace rebuilt from truth, commands and statuses."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(str(p), "(file)", "no such recording")
    meta = read_metadata(p)
    sc = parse_scenario(meta["config"], f"{p} (embedded config)")
    keys = Keys(meta["run"])
    truths: dict[int, Any] = {}
    cmds: dict[int, dict[int, Any]] = {}
    stats: dict[int, dict[int, Any]] = {}
    for topic, _schema, doc, _ns in iter_messages(p):
        try:
            kind, uav = keys.parse(topic)
        except ValueError:
            continue  # _rejected and anything not ours
        body = body_of(kind, doc)
        if kind == "truth":
            truths[doc["tick"]] = from_plain("truth", body)
        elif kind == "cmd":
            cmds.setdefault(doc["tick"], {})[uav] = from_plain("cmd", body)
        elif kind == "status":
            stats.setdefault(doc["tick"], {})[uav] = from_plain("status", body)
    ticks = sorted(truths)
    if not ticks:
        raise ConfigError(str(p), "(messages)", "the recording holds no world/truth messages: the run never started")
    b = TraceBuilder(sc.uav_ids, len(ticks))
    for k in ticks:
        b.add(truths[k], cmds.get(k, {}), stats.get(k, {}))
    return sc, b.build()
