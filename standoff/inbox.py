"""Receiving side of every process: validate each sample, queue the good ones, count the rest.

Zenoh callbacks run on Zenoh's threads; they only decode and enqueue, the process loop
does the work. A rejected payload is counted by reason and logged once per reason.
"""
from __future__ import annotations

import logging
import queue
import threading
from collections import Counter
from dataclasses import dataclass
from typing import Any

from protocol.codec import DecodeError, Envelope, decode
from protocol.keys import Keys

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Received:
    kind: str  # message kind (or "alive" for liveliness changes)
    uav: int | None  # UAV id from the key (None for world keys)
    env: Envelope | None
    key: str  # the key it arrived on (for liveliness changes: the role, e.g. "agent/2")
    alive: bool = True  # for liveliness: token appeared (True) or vanished (False)


class Inbox:
    def __init__(self, keys: Keys, name: str) -> None:
        self.keys, self.name = keys, name
        self.q: queue.Queue[Received] = queue.Queue()
        self.rejected: Counter[str] = Counter()
        self._lock = threading.Lock()

    def on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        try:
            kind, uav = self.keys.parse(key)
            env = decode(sample.payload.to_bytes(), expect_kind=kind, expect_uav=uav)
        except DecodeError as exc:
            self._reject(exc.reason, key, exc.detail)
            return
        except ValueError as exc:
            self._reject("bad_key", key, str(exc))
            return
        self.q.put(Received(kind, uav, env, key))

    def on_presence(self, role: str, present: bool) -> None:
        """Roster callback: queue a liveliness change so the process loop sees it in order."""
        self.q.put(Received("alive", None, None, role, alive=present))

    def _reject(self, reason: str, key: str, detail: str) -> None:
        with self._lock:
            self.rejected[reason] += 1
            first = self.rejected[reason] == 1
        if first:
            log.warning("%s: dropped a payload on %s (%s: %s); further %s payloads are counted silently",
                        self.name, key, reason, detail, reason)

    @property
    def rejected_total(self) -> int:
        with self._lock:
            return sum(self.rejected.values())

    def get(self, timeout: float) -> Received | None:
        try:
            return self.q.get(timeout=timeout)
        except queue.Empty:
            return None
