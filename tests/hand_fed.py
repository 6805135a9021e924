"""An agent process's own loop without a Zenoh session: its inbox fed by hand, its publishers captured.

`AgentNode`'s loops take everything from `node.inbox.q` and put everything on the publishers they are
given, so a test can play the world's (and the peers') messages in any order and timing it needs.
"""
from __future__ import annotations

import time
from typing import Any

from protocol.codec import Envelope
from protocol.messages import Pose, SensorReading, TargetState
from runtime.inbox import Received

KINDS = ("cmd", "tuple", "target", "status", "health")  # what an agent publishes


class Capture:
    """A publisher that keeps what is put on it."""

    def __init__(self) -> None:
        self.payloads: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.payloads.append(payload)


def captures() -> dict[str, Capture]:
    """One capturing publisher per kind an agent publishes."""
    return {k: Capture() for k in KINDS}


def arrive(node: Any, kind: str, uav: int | None, body: Any, tick: int, rx: float | None = None) -> None:
    """Hand `node` a message of `kind` as its subscribers would, received at rx [s, wall] (default: now)."""
    node.inbox.q.put(Received(kind, uav, Envelope(kind, tick, 0, body), f"k/{kind}", rx=time.time() if rx is None else rx))


def reading(tick: int, dt: float = 0.05, uav: int = 1) -> SensorReading:
    """UAV `uav`'s sensor reading of tick `tick`: the target at 2 m/s along x."""
    return SensorReading(uav, tick, TargetState(tick * dt, 460.0 + 2.0 * tick * dt, 0.0, 2.0, 0.0, uav))


def pose(tick: int, dt: float = 0.05, uav: int = 1) -> Pose:
    """UAV `uav`'s pose of tick `tick`: at 15 m/s along x, 135 m off the target's line."""
    return Pose(uav, tick, tick * dt, 687.7 + 15.0 * tick * dt, 134.8, 0.0, 15.0)
