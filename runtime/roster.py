"""Who is up: liveliness tokens `alive/<role>` and `ready/<role>` under the run's prefix.

Start-up is two-phase so that tick 0 is not published before every route exists:
each process declares `alive/<role>`, waits until it sees the `alive` tokens of everyone
it will talk to (gossip has then connected them and their subscriptions are known), then
declares `ready/<role>`. The world starts when every expected process is ready.
"""
from __future__ import annotations

import threading
import time
from typing import Any, Callable, Iterable

from protocol.keys import Keys
from runtime.transport import subscribe


def roles_from(text: str, uav_ids: Iterable[int]) -> set[str]:
    """'world,agents,record,agent:2' -> {'world', 'agent/1', 'agent/2', 'record'} (also 'replay', 'view')."""
    ids = list(uav_ids)
    roles: set[str] = set()
    for item in filter(None, (x.strip() for x in text.split(","))):
        if item == "agents":
            roles |= {f"agent/{i}" for i in ids}
        elif item in ("record", "recorder"):
            roles.add("record")
        elif item in ("world", "replay", "view"):
            roles.add(item)
        elif item.startswith("agent:") and item[6:].isdigit() and int(item[6:]) in ids:
            roles.add(f"agent/{int(item[6:])}")
        else:
            raise ValueError(f"{item!r} is not world, agents, record, replay, view or agent:<id> of this scenario")
    return roles


class Roster:
    """The one place that tracks liveliness; `on_change(role, present)` is told of alive/ changes."""

    def __init__(self, keys: Keys, on_change: Callable[[str, bool], None] | None = None) -> None:
        self.keys = keys
        self.alive: set[str] = set()
        self.ready: set[str] = set()
        self.cond = threading.Condition()
        self.on_change = on_change

    def on_sample(self, sample: Any) -> None:
        import zenoh

        rest = str(sample.key_expr)[len(self.keys.prefix) + 1:]
        kind, _, role = rest.partition("/")
        target = self.alive if kind == "alive" else self.ready if kind == "ready" else None
        if target is None:
            return
        present = sample.kind == zenoh.SampleKind.PUT
        with self.cond:
            (target.add if present else target.discard)(role)
            self.cond.notify_all()
        if kind == "alive" and self.on_change is not None:
            self.on_change(role, present)

    def is_alive(self, role: str) -> bool:
        with self.cond:
            return role in self.alive

    def is_ready(self, role: str) -> bool:
        with self.cond:
            return role in self.ready and role in self.alive

    def subscribe(self, session: Any) -> Any:
        return subscribe(session.liveliness().declare_subscriber, f"{self.keys.prefix}/*/**", self.on_sample, history=True)

    def wait(self, which: str, roles: set[str], timeout: float, stop: threading.Event | None = None) -> set[str]:
        """Wait until every role is alive, or ready (= ready *and* alive, as `is_ready`); returns the ones still
        missing (empty: all there). Ready alone is not enough: a liveliness history can deliver a process's
        ready token before its alive token, and a world that started then would count that agent gone at tick 0."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                have = self.alive if which == "alive" else self.ready & self.alive
                missing = roles - have
                if not missing or time.monotonic() > deadline or (stop is not None and stop.is_set()):
                    return missing
                self.cond.wait(0.1)

    def wait_gone(self, roles: set[str], timeout: float, stop: threading.Event | None = None) -> set[str]:
        """Wait until none of `roles` is alive any more; returns the ones still there."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                left = roles & self.alive
                if not left or time.monotonic() > deadline or (stop is not None and stop.is_set()):
                    return left
                self.cond.wait(0.1)

    def start_up(self, session: Any, role: str, expect: set[str], timeout: float, stop: threading.Event) -> tuple[Any, Any]:
        """Declare alive/<role>, wait for everyone in `expect`, declare ready/<role>; (alive, ready) tokens."""
        alive = session.liveliness().declare_token(self.keys.alive(role))
        missing = self.wait("alive", expect - {role}, timeout, stop)
        if missing:
            raise TimeoutError(f"{role}: still waiting for {sorted(missing)} after {timeout:.0f} s")
        return alive, session.liveliness().declare_token(f"{self.keys.prefix}/ready/{role}")
