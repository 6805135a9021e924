"""Receiving side of every process: validate each sample, queue the good ones, count the rest.

The callbacks run on each subscriber's own thread (`runtime.transport.subscribe`); they only decode and
enqueue, the process loop does the work. A rejected payload is counted by reason and logged once per reason.

Besides the decoder's reasons, a payload that repeats, byte for byte, one accepted on the
same key among the last REPLAY_WINDOW is a replay and is rejected as "stale" (real traffic
never repeats: every message carries its tick or sequence number and time). Ordering is
deliberately not checked here: one forged message with a far-future tick would then make
every genuine one look old. Keeping forged senders out is access control's job
(`launch --secure`); the loops ignore ticks they have moved past. A sender that comes back
(its liveliness token reappears) is forgotten, since a rerun repeats its old messages.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from protocol.codec import DecodeError, Envelope, decode
from protocol.keys import Keys

log = logging.getLogger(__name__)
REPLAY_WINDOW = 512  # payloads remembered per key (at 20 Hz: the last 25 s)


@dataclass(frozen=True)
class Received:
    kind: str  # message kind (or "alive" for liveliness changes)
    uav: int | None  # UAV id from the key (None for world keys)
    env: Envelope | None
    key: str  # the key it arrived on (for liveliness changes: the role, e.g. "agent/2")
    alive: bool = True  # for liveliness: token appeared (True) or vanished (False)
    rx: float = field(default_factory=time.time)  # [s] wall time it was received (stamped on the receiving thread)


class Inbox:
    def __init__(self, keys: Keys, name: str) -> None:
        self.keys, self.name = keys, name
        self.q: queue.SimpleQueue[Received] = queue.SimpleQueue()  # C-level: put + get 0.15 us against Queue's 1.5 us (timeit)
        self.rejected: Counter[str] = Counter()
        self._lock = threading.Lock()
        self.recent: dict[str, dict[int, None]] = {}  # key -> hashes of the last payloads accepted on it (ordered)

    def on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()  # one copy out of Zenoh, for the decoder and the replay check
        try:
            kind, uav = self.keys.parse(key)
            env = decode(payload, expect_kind=kind, expect_uav=uav)
        except DecodeError as exc:
            self._reject(exc.reason, key, exc.detail)
            return
        except ValueError as exc:
            self._reject("bad_key", key, str(exc))
            return
        h = hash(payload)
        with self._lock:
            seen = self.recent.setdefault(key, {})
            replay = h in seen
            if not replay:
                seen[h] = None
                if len(seen) > REPLAY_WINDOW:
                    del seen[next(iter(seen))]
        if replay:
            self._reject("stale", key, f"{kind} tick {env.tick} repeats a payload already received (a replay)")
            return
        self.q.put(Received(kind, uav, env, key))

    def on_presence(self, role: str, present: bool) -> None:
        """Roster callback: queue a liveliness change so the process loop sees it in order.

        A sender that (re)appears starts a new run of messages, which in a deterministic
        rerun repeat the old ones byte for byte: forget what it sent before. A new world
        means a new run for everyone (the agents start over too), so it forgets all.
        """
        if present:
            prefix = None if role == "world" else f"{self.keys.prefix}/uav/{role[6:]}/" if role.startswith("agent/") else ""
            with self._lock:
                for key in [k for k in self.recent if prefix is None or (prefix and k.startswith(prefix))]:
                    del self.recent[key]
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
