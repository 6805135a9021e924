"""A process's health once a second: resident memory, open descriptors, queue lengths, loop work time.

Every process of a real-time run (world, agents, recorder) publishes one `Health` message a
second on `health/<process>`; the recorder keeps them, and `standoff soak` reads them back to
show that nothing grows over a long run. Linux's /proc is read (the machines this runs on);
elsewhere memory comes from getrusage and descriptors are not counted.
"""
from __future__ import annotations

import os
import resource
import time
from dataclasses import dataclass, field

import numpy as np

from protocol.messages import Health

PERIOD = 1.0  # [s] wall time between samples
_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def rss_mb() -> float:
    """Resident set size of this process [MiB]."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * _PAGE / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # peak, not current: the best there is


def open_fds() -> int:
    try:
        return len(os.listdir("/proc/self/fd"))
    except OSError:
        return 0


@dataclass
class HealthSampler:
    process: str  # "world", "agent<i>", "record"
    period: float = PERIOD
    work: list[float] = field(default_factory=list)  # [s] work time of each loop iteration since the last sample
    next_at: float = field(default_factory=lambda: time.monotonic() + PERIOD)

    def worked(self, seconds: float) -> None:
        """One loop iteration did `seconds` of work (wall time)."""
        self.work.append(seconds)

    def sample(self, t: float, queued: int) -> Health | None:
        """A Health message if one is due (at most one per period), else None. t [s]: run time."""
        now = time.monotonic()
        if now < self.next_at:
            return None
        self.next_at = now + self.period
        w = np.asarray(self.work) * 1e3 if self.work else np.zeros(1)
        h = Health(self.process, max(0.0, t), rss_mb(), open_fds(), queued, float(np.median(w)), float(np.max(w)), len(self.work))
        self.work.clear()
        return h
