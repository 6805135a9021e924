"""`standoff protocol-doc`: docs/PROTOCOL.md, written from the message types, the codec's rules, the key builder
and the secure mode's ACL, so that what an outside client reads cannot drift from what the processes do.

Every field's unit and frame is the comment beside it in protocol/messages.py; `--check` (and a test) fails
when the file on disk is not what the code says today.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import fnmatch
import inspect
import sys
import typing
from pathlib import Path
from typing import Any

from protocol import codec, messages
from protocol.keys import UAV_KINDS, Keys
from runtime.secure import acl_for
from runtime.session_config import LEASE_MS
from runtime.transport import DEFAULT_WORLD_ENDPOINT, RX_CAPACITY

RUN = "RUN"  # a placeholder run name, printed as <run>
REASON_TEXT = {  # why a receiver refuses a payload (codec.REASONS); every reason must have one
    "malformed": "not MessagePack, not an envelope map of exactly v, k, tick, i, b, or larger than the payload limit",
    "unknown_version": "`v` is not exactly the integer this software speaks",
    "unknown_kind": "`k` is not a known kind, or not the kind of the key it came on",
    "bad_field": "a body field missing, unknown, of the wrong type, a string too long or not one of its enum values",
    "non_finite": "a NaN or infinite number",
    "out_of_range": "a number outside its plausibility range (table below each message)",
    "sender_mismatch": "the body's `uav` is not the id in the key it came on",
}
READERS = {"world": "world", "record": "recorder", "view": "live viewer", "replay": "replay", "launch": "launcher"}


def _field_comments(cls: type) -> tuple[dict[str, str], dict[str, str]]:
    """(field -> the comment beside it, with the comment-only lines that continue it in lower case; field -> the
    capitalised comment-only line above it that heads a group of fields)."""
    lines = inspect.getsource(cls).splitlines()
    notes: dict[str, str] = {}
    heads: dict[str, str] = {}
    pending: list[str] = []
    for node in ast.parse("\n".join(lines)).body[0].body:  # type: ignore[attr-defined]
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        if pending:
            heads[node.target.id] = " ".join(pending)
            pending = []
        line = lines[node.lineno - 1]
        parts = [line.split("#", 1)[1].strip()] if "#" in line else []
        n = node.end_lineno or node.lineno
        while n < len(lines) and lines[n].strip().startswith("#"):
            text = lines[n].strip()[1:].strip()
            if pending or text[:1].isupper():
                pending.append(text)
            else:
                parts.append(text)
            n += 1
        notes[node.target.id] = " ".join(parts)
    return notes, heads


def _type_name(tp: Any) -> str:
    if dataclasses.is_dataclass(tp):
        return f"map ({tp.__name__})"
    if typing.get_origin(tp) is tuple:
        return f"array of {_type_name(typing.get_args(tp)[0])}"
    return {bool: "bool", int: "int", float: "float", str: "string"}[tp]


def _limit(name: str, tp: Any) -> str:
    base = tp
    while typing.get_origin(base) is tuple:
        base = typing.get_args(base)[0]
    if base is str:
        return "one of " + ", ".join(f"`{v}`" for v in codec._ENUMS[name]) if name in codec._ENUMS else \
            f"at most {240 if name == 'detail' else 64} characters"
    if base in (int, float):
        lo, hi = codec._RANGES.get(name, (-codec.MAX_ABS_OTHER, codec.MAX_ABS_OTHER))
        num = lambda v: str(int(v)) if float(v).is_integer() and abs(v) < 1e6 else f"{v:.3g}"  # noqa: E731
        return f"[{num(lo)}, {num(hi)}]" + (", finite" if base is float else "")
    return ""


def _fields_table(cls: type) -> list[str]:
    hints = typing.get_type_hints(cls)
    notes, heads = _field_comments(cls)
    rows = ["| field | type | required | unit, frame, meaning | accepted |", "|---|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        if f.name in heads:
            rows.append(f"| *{heads[f.name].replace('|', '/')}* | | | | |")
        if f.default is not dataclasses.MISSING:
            req = f"no (default `{f.default!r}`)"
        else:
            req = "yes"
        rows.append(f"| `{f.name}` | {_type_name(hints[f.name])} | {req} | {notes.get(f.name, '').replace('|', '/')} "
                    f"| {_limit(f.name, hints[f.name])} |")
    return rows


def _nested(cls: type, seen: list[type]) -> None:
    for tp in typing.get_type_hints(cls).values():
        while typing.get_origin(tp) is tuple:
            tp = typing.get_args(tp)[0]
        if dataclasses.is_dataclass(tp) and tp not in seen:
            seen.append(tp)  # type: ignore[arg-type]
            _nested(tp, seen)  # type: ignore[arg-type]


def _key_of(kind: str, keys: Keys) -> tuple[str, str]:
    """(the key as the table shows it, one concrete key of it for the ACL lookup: UAV 1's, the world's health)."""
    if kind in UAV_KINDS:
        k = keys.uav(1, kind)
        return k.replace("/uav/1/", "/uav/<i>/"), k
    if kind == "health":
        k = keys.health("world")
        return k.replace("/health/world", "/health/<process>"), k
    k = {"clock": keys.clock, "truth": keys.truth, "event": keys.event}[kind]
    return k, k


def _matches(key: str, pattern: str) -> bool:
    """Zenoh key-expression matching for the ACL's patterns (`*` one chunk, `**` any)."""
    if pattern.endswith("/**"):
        return key.startswith(pattern[:-3] + "/") or key == pattern[:-3]
    return fnmatch.fnmatchcase(key, pattern) and key.count("/") == pattern.count("/")


def _who(acl: dict[str, Any], key: str, message: str, flow: str) -> list[str]:
    rules = {r["id"]: r for r in acl["rules"]}
    users: list[str] = []
    for pol in acl["policies"]:
        for rid in pol["rules"]:
            r = rules[rid]
            if message in r["messages"] and flow in r["flows"] and any(_matches(key, p) for p in r["key_exprs"]):
                users.extend(u for u in pol["subjects"] if u not in users)
    return users


def _people(users: list[str], own: int) -> str:
    names = []
    for u in users:
        if u.startswith("agent"):
            names.append("every agent" if own == 0 else "agent *i*" if int(u[5:]) == own else "the other agents")
        else:
            names.append(READERS.get(u, u))
    return ", ".join(dict.fromkeys(names)) or "—"


def render() -> str:
    missing = set(codec.REASONS) - set(REASON_TEXT)
    if missing:
        raise ValueError(f"protocol-doc: no text for the reject reason(s) {sorted(missing)}")
    keys = Keys(RUN)
    acl = acl_for(RUN, (1, 2))
    p = lambda s: s.replace(f"standoff/{RUN}", "standoff/<run>")  # noqa: E731
    out = [
        "# The standoff wire protocol",
        "",
        "Generated by `standoff protocol-doc` (or `make protocol-doc`) from `protocol/messages.py`, `protocol/codec.py`,",
        "`protocol/keys.py` and `runtime/secure.py`. Do not edit: a test fails when this file is not what the code says.",
        "",
        "Every process of a run (the world, one agent per UAV, the recorder, the launcher) talks only through Zenoh",
        "key expressions under `standoff/<run>/`, each payload one MessagePack envelope. A client in any language",
        "that speaks Zenoh and MessagePack can follow a run or take part in it; `examples/follow_run.py` is one in",
        "plain Python (zenoh + msgpack, no project imports).",
        "",
        "## Sessions",
        "",
        f"- Zenoh peer mode by default; the world listens on `{DEFAULT_WORLD_ENDPOINT}` unless told otherwise, every other",
        "  process listens on a free port and connects to the world; multicast scouting is off, gossip on, so the",
        "  peers find each other through the world.",
        f"- Transport lease {LEASE_MS} ms: a hung or killed process is declared gone (its liveliness tokens vanish)",
        "  within about that.",
        f"- Every subscriber queues its samples inside Zenoh (a FIFO of {RX_CAPACITY:,} samples) and hands them to Python",
        "  on a thread of its own (`runtime.transport.subscribe`): Zenoh's network threads never wait for Python, so a",
        "  process whose Python stalls past the lease keeps its links and everything sent to it.",
        "- `<run>` is letters, digits, `_` and `-` (it is one key chunk); by default the scenario's name.",
        "",
        "## Key expressions",
        "",
        "| key | kind | message | published by | read by |",
        "|---|---|---|---|---|",
    ]
    for kind, cls in codec.KINDS.items():
        k, concrete = _key_of(kind, keys)
        own = 1 if kind in UAV_KINDS else 0
        pubs = _people(_who(acl, concrete, "put", "ingress"), own)
        subs = _people(_who(acl, concrete, "declare_subscriber", "ingress"), own)
        if kind == "health":
            pubs = "every process, on its own `<process>` (world, agent*i*, record)"
        out.append(f"| `{p(k)}` | `{kind}` | {cls.__name__} | {pubs} | {subs} |")
    out += [
        f"| `{p(keys.alive('<role>'))}` | liveliness token | — | every process, for its role | everyone |",
        f"| `{p(keys.prefix)}/ready/<role>` | liveliness token | — | every process, once it has seen its peers | world, launcher |",
        "",
        "`<i>` is a UAV id (1 to 64). Roles in liveliness keys: `world`, `record`, `launch`, `view`, `replay`, `agent/<i>`.",
        "Per-UAV keys carry that UAV's messages only: a body whose `uav` is not `<i>` is refused (`sender_mismatch`).",
        "",
        "## The envelope",
        "",
        "Every payload is one MessagePack map with exactly these entries (strings as `str`, binary as `bin`):",
        "",
        "| entry | type | meaning |",
        "|---|---|---|",
        f"| `v` | int | protocol version; this software speaks **{codec.VERSION}** and refuses any other |",
        "| `k` | string | message kind (the tables below); must be the kind of the key it came on |",
        f"| `tick` | int | the sender's tick the message belongs to, [0, {codec.MAX_TICK}] |",
        "| `i` | int | the index of the message within the sender's outbox for that tick (link emulation draws in this order) |",
        "| `b` | map | the body: the message's fields by name; nested messages as maps, tuples as arrays |",
        "",
        f"A payload is at most {codec.MAX_PAYLOAD} bytes. Times are seconds on the sender's clock; positions metres in the",
        "world frame (x east, y north, origin the scenario's); angles radians counter-clockwise from +x (east), so a",
        "heading of 0 is east and pi/2 north. A field with a default may be left out.",
        "",
        "## Versioning and reject rules",
        "",
        "A receiver decodes every payload against the message type of its key and refuses it, counting the reason,",
        "if it breaks a rule. Nothing a peer sends can crash a receiver; a refused payload is dropped and counted",
        "(`rejected_payloads` in the agent's status). The reasons:",
        "",
        "| reason | when |",
        "|---|---|",
        *[f"| `{r}` | {REASON_TEXT[r]} |" for r in codec.REASONS],
        "",
        "Unknown body fields are refused, so a field added to a message is compatible in one direction only: a newer",
        "receiver reads an older sender (the new field takes its default), an older receiver refuses a newer sender.",
        "A change that removes or renames a field, or changes a unit, changes `v`. All processes of one run must speak",
        "the same version.",
        "",
        "## Messages",
    ]
    nested: list[type] = []
    for kind, cls in codec.KINDS.items():
        doc = (cls.__doc__ or "").strip().splitlines()[0]
        out += ["", f"### `{kind}`: {cls.__name__}", "", doc, "", *_fields_table(cls)]
        _nested(cls, nested)
    for cls in nested:
        out += ["", f"### {cls.__name__} (nested)", "", (cls.__doc__ or cls.__name__).strip().splitlines()[0], "",
                *_fields_table(cls)]
    out += [
        "",
        "## The tick protocol",
        "",
        "Lockstep (the default; reproducible bit for bit):",
        "",
        "1. The world publishes, for tick *k*, the `truth`, each UAV's `pose` and, when its line of sight is clear and",
        "   a sample is due, its `sensor` reading; then the `clock` of *k*. The clock lists the UAVs that get a",
        "   reading this tick (`sensors`), how many peer messages each UAV sent on tick *k*-1 (`peer_sent`, in",
        "   `uav_ids` order) and which agents the world still waits for (`live`).",
        "2. An agent steps tick *k* once it has the clock, the pose of *k*, the reading of *k* if the clock announces",
        "   one, and every peer message the clock counts. It publishes its `tuple` and `target` messages, its",
        "   `status`, then its `cmd` of *k*, whose `peer_sent` is how many peer messages it sent on *k*.",
        "3. The world waits for the `cmd` of *k* from every live agent, integrates the vehicles over one `dt`, and",
        "   opens *k*+1. An agent that stops answering is dropped from `live` after the barrier timeout and its UAV",
        "   flies straight; one that comes back (its liveliness token) is waited for again.",
        "4. The last clock has `done` true; every process then leaves.",
        "",
        "Real time (`--realtime`): the world publishes at a fixed rate on the wall clock, `epoch` being the wall time",
        "(Unix seconds) of tick 0; agents step on each new pose with the newest inputs by time stamp, and the world",
        "flies each UAV on its latest command.",
        "",
        "## Liveliness",
        "",
        "Each process declares `alive/<role>` when its session is up, waits until it sees the `alive` tokens of",
        "everyone it expects (`--expect`), then declares `ready/<role>`. The world starts tick 0 once every process",
        "it waits for (`--wait-for`) is ready and alive. A token vanishes when its process leaves or dies (lease).",
        "",
        "## Secure mode: the router's ACL",
        "",
        "With `--secure` (or `standoff secure` + `standoff router`) every process is a TLS client of one router,",
        "logs in with its own user and password, and the router applies this access control: deny by default,",
        "each user allowed exactly the keys below (shown for UAVs 1 and 2; each further UAV gets its own agent user).",
        "",
        "| user | may put | may subscribe to | liveliness tokens |",
        "|---|---|---|---|",
    ]
    rules = {r["id"]: r for r in acl["rules"]}
    for pol in acl["policies"]:
        rs = [rules[r] for r in pol["rules"]]
        put = sorted({p(k) for r in rs if "put" in r["messages"] and "ingress" in r["flows"] for k in r["key_exprs"]})
        sub = sorted({p(k) for r in rs if "declare_subscriber" in r["messages"] and r["id"].endswith("-sub")
                      for k in r["key_exprs"]})
        tok = sorted({p(k) for r in rs if r["id"].endswith("-token") for k in r["key_exprs"]})
        fmt = lambda ks: "<br>".join(f"`{k}`" for k in ks) or "—"  # noqa: E731
        out.append(f"| `{', '.join(pol['subjects'])}` | {fmt(put)} | {fmt(sub)} | {fmt(tok)} |")
    out += ["", "Every user may also watch liveliness under the run and declare the subscriptions a publisher needs to",
            "learn that someone listens (Zenoh sends a declared publisher's puts only to matching subscribers).", ""]
    return "\n".join(out)


def main(args: argparse.Namespace) -> int:
    """`standoff protocol-doc [-o FILE] [--check]`."""
    out, text = Path(args.output), render()
    if args.check:
        if not out.exists() or out.read_text() != text:
            print(f"{out} is stale: run `standoff protocol-doc -o {out}`", file=sys.stderr)
            return 1
        print(f"{out} is up to date")
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out} ({len(text.splitlines())} lines)")
    return 0
