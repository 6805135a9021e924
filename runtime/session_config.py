"""The Zenoh configuration every session starts from: mode, endpoints, scouting and the lease."""
from __future__ import annotations

import json
from typing import Sequence

import zenoh

LEASE_MS = 2000  # a hung peer is declared dead within about two seconds. Not 1 s: a pause of the whole machine
# (a VM's) longer than the lease drops every link on resume, and lockstep then flies live agents straight (all
# of a faults cell's processes SIGSTOPped 1.5 s: both agents declared gone, agent 1 out for 1366 ticks; the
# pattern of CI's failed agent_restart cell, whose agent 2 went uncommanded 194 ticks before its kill)


# How soon a lost or not-yet-possible link is tried again [ms] (Zenoh's default: 1 s doubling to 4 s). After a
# pause of every process past the lease an agent waited for that first retry, out of a lockstep run for 523 ticks;
# and the agents, started before the world, waited for their next try after it was listening (docs/DESIGN.md
# "Reconnecting": out 2-21 ticks instead of up to 523; a 20 s S3 launch 3.7-4.3 s instead of 4.7-5.2 s).
CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
OPEN_TIMEOUT_MS = 2000  # [ms] for one link's handshake. Closing a session waits for a handshake in flight, and one
# with a frozen peer (SIGSTOP: its kernel accepts the connection, nobody answers) hung for Zenoh's default 10 s, so
# a stuck run's processes did not stop within the launcher's 5 s (closing beside a frozen peer: 9.5 s; with 2 s, < 3 s).


def zenoh_config(mode: str, listen: Sequence[str], connect: Sequence[str]) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    if listen:
        c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "true")
    c.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    c.insert_json5("connect/retry", json.dumps(CONNECT_RETRY))
    c.insert_json5("transport/unicast/open_timeout", str(OPEN_TIMEOUT_MS))
    return c
