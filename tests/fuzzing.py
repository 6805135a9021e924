"""Bad payloads by category, from a seed: the unit tests drive this with hypothesis, the live test with seeds.

Each mutant comes with the key kind and UAV it is published on and the one reason the
decoder must give (None for raw random bytes, which may by chance be anything).
"""
from __future__ import annotations

import dataclasses
import random
from typing import Any

import msgpack

from protocol.codec import KIND_OF, VERSION, to_plain
from protocol.messages import (Clock, Command, Event, Health, Pose, SensorReading, StateTuple, Status, TargetShare, TargetState,
                               Truth, UavTruth)

TS = TargetState(1.5, 10.0, -20.0, 2.0, 0.3, 1)
SAMPLES = [
    Clock(3, 0.15, 1.7e9, (1,), (2, 1), (1, 2)),
    Truth(3, 0.15, 1.0, 2.0, 0.1, 2.0, (UavTruth(1, 5.0, 6.0, 0.2, 15.0, 0.01, True),)),
    Pose(1, 3, 0.15, 5.0, 6.0, 0.2, 15.0),
    SensorReading(1, 3, TS),
    Command(1, 3, 0.15, 14.2, -0.05, 2),
    StateTuple(1, 7, 0.1, 1, 0, 5.0, 6.0, 0.2, 15.0),
    StateTuple(1, 8, 0.2, 1, 1, 5.0, 6.0, 0.2, 15.0, 3, (2,), (0.15,), (0.1501,)),  # with clock-offset echoes
    TargetShare(1, 4, 0.1, TS),
    Status(1, 3, 0.15, "master", 1, "dual", 0, 1, 1, "own", 0.05, 0.2, -1.0, 10, 0, 1, 0, True),
    Event(12.5, "agent:2", "died", -9, "killed by SIGKILL; respawn 1 of 3 in 1 s"),
    Health("agent1", 12.0, 55.2, 35, 2, 4.1, 9.8, 20),
]
CATEGORIES = ("bytes", "truncated", "wrong_type", "non_finite", "huge", "version", "kind", "sender", "envelope")
EXPECTED = {"truncated": "malformed", "wrong_type": "bad_field", "non_finite": "non_finite", "huge": "out_of_range",
            "version": "unknown_version", "kind": "unknown_kind", "sender": "sender_mismatch", "envelope": "malformed"}


def _leaves(d: dict[str, Any], path: tuple = ()) -> list[tuple[tuple, Any]]:
    out: list[tuple[tuple, Any]] = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += _leaves(v, path + (k,))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            out += _leaves(v[0], path + (k, 0))
        else:
            out.append((path + (k,), v))
    return out


def _set(d: Any, path: tuple, value: Any) -> None:
    for p in path[:-1]:
        d = d[p]
    d[path[-1]] = value


def _envelope(msg: Any, body: Any, **over: Any) -> dict[str, Any]:
    env = {"v": VERSION, "k": KIND_OF[type(msg)], "tick": 3, "i": 0, "b": body}
    env.update(over)
    return env


def mutant(seed: int, category: str) -> tuple[bytes, str, int | None, str | None]:
    """(payload, key kind, key uav, expected reason) for one seeded mutant of `category`."""
    rng = random.Random(seed)
    msg = rng.choice(SAMPLES)
    kind = KIND_OF[type(msg)]
    uav = getattr(msg, "uav", None)
    body = to_plain(msg)
    pack = lambda e: msgpack.packb(e, use_bin_type=True)  # noqa: E731
    if category == "bytes":
        return rng.randbytes(rng.randint(0, 300)), kind, uav, None
    if category == "truncated":
        full = pack(_envelope(msg, body))
        return full[: rng.randint(0, len(full) - 1)], kind, uav, EXPECTED[category]
    leaves = _leaves(body)
    if category == "wrong_type":
        path, v = rng.choice(leaves)
        if isinstance(v, bool) or isinstance(v, (int, float)):
            bad = rng.choice(["x", [1, 2], {"a": 1}, None] + ([] if isinstance(v, bool) else [True]))
        elif isinstance(v, str):
            bad = rng.choice([1, 2.5, [], None, True])
        else:  # arrays
            bad = rng.choice(["x", 3, None, {"a": 1}])
        _set(body, path, bad)
        return pack(_envelope(msg, body)), kind, uav, EXPECTED[category]
    if category in ("non_finite", "huge"):
        numeric = [(p, v) for p, v in leaves if isinstance(v, (int, float)) and not isinstance(v, bool)]
        floats = [(p, v) for p, v in numeric if isinstance(v, float)]
        if category == "non_finite":
            path, _ = rng.choice(floats)
            _set(body, path, rng.choice([float("nan"), float("inf"), float("-inf")]))
        else:
            path, v = rng.choice(numeric)
            _set(body, path, rng.choice([1e300, -1e300, 1e15]) if isinstance(v, float) else rng.choice([2**63, -(2**62)]))
        return pack(_envelope(msg, body)), kind, uav, EXPECTED[category]
    if category == "version":
        v = rng.choice([0, 2, 99, -1, 2**40, "1", 1.0, None])
        return pack(_envelope(msg, body, v=v)), kind, uav, EXPECTED[category]
    if category == "kind":
        return pack(_envelope(msg, body, k=rng.choice(["nope", "", "POSE", 7, None]))), kind, uav, EXPECTED[category]
    if category == "sender":
        per_uav = [m for m in SAMPLES if dataclasses.is_dataclass(m) and hasattr(m, "uav")]
        msg = rng.choice(per_uav)
        return pack(_envelope(msg, to_plain(msg))), KIND_OF[type(msg)], msg.uav + rng.randint(1, 5), EXPECTED[category]
    if category == "envelope":
        env = _envelope(msg, body)
        if rng.random() < 0.5:
            del env[rng.choice(list(env))]
        else:
            env["extra"] = 1
        return pack(env), kind, uav, EXPECTED[category]
    raise ValueError(category)
