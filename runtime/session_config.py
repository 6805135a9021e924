"""The Zenoh configuration every session starts from: mode, endpoints, scouting and the lease."""
from __future__ import annotations

import json
from typing import Sequence

import zenoh

LEASE_MS = 2000  # a hung peer is declared dead within about two seconds. Not 1 s: a pause of the whole machine
# (a VM's) longer than the lease drops every link on resume, and lockstep then flies live agents straight (all
# of a faults cell's processes SIGSTOPped 1.5 s: both agents declared gone, agent 1 out for 1366 ticks; the
# pattern of CI's failed agent_restart cell, whose agent 2 went uncommanded 194 ticks before its kill)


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
    return c
