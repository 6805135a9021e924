"""Process lifecycle: stop on SIGINT/SIGTERM by setting an event, never by dying mid-write."""
from __future__ import annotations

import logging
import signal
import threading

log = logging.getLogger(__name__)


def stop_event() -> threading.Event:
    ev = threading.Event()

    def handler(signum: int, _frame: object) -> None:
        log.info("signal %s: stopping", signal.Signals(signum).name)
        ev.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return ev
