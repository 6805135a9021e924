"""The agent process's lockstep loop, fed by hand (`hand_fed`): how it follows the world's clocks.

A restarted agent subscribes while the world runs on without it, so the clocks of those ticks (it is
not in their `live`) reach it before the one that readmits it; and the world, having readmitted it,
publishes nothing more until it answers. The loop must go through that backlog at once.
"""
from __future__ import annotations

import argparse
import threading
import time

from conftest import scenario
from hand_fed import arrive, captures, pose
from agents.node import AgentNode
from protocol.codec import decode
from protocol.messages import Clock

DT = 0.05  # [s] S3's tick
CATCH_UP_S = 2.0  # [s] wall time, the backlog below to its first command (measured 0.02 s; 0.2 s a tick before the fix)


def test_a_rejoining_agent_goes_through_the_clocks_it_is_not_in_without_waiting_on_each() -> None:
    """Agent 2 has taken tick 0's clock; then come ticks 1..299 without it and tick 300, which waits for it.

    Before the fix each tick it was not in cost the loop a 0.2 s wait for an inbox that stays empty
    (the world waits), 60 s here; in CI's restart cell 54 s, the world timing agent 2 out five times over.
    """
    node = AgentNode(scenario("s3_occlusion"), 2,
                     argparse.Namespace(run="catch_up", realtime=False, world_timeout=5.0, mavlink=None, mavlink_key=None))
    pubs, stop = captures(), threading.Event()
    loop = threading.Thread(target=node._loop_lockstep, args=(pubs, stop), daemon=True)
    epoch, back = time.time(), 300
    arrive(node, "pose", 2, pose(0, uav=2), 0)
    arrive(node, "clock", None, Clock(0, 0.0, epoch, (), (0, 0), (1,)), 0)
    loop.start()
    try:
        time.sleep(0.5)  # tick 0 taken (and skipped: agent 2 is not in it), the inbox empty
        t0 = time.monotonic()
        for k in range(1, back + 1):
            arrive(node, "pose", 2, pose(k, uav=2), k)
            arrive(node, "clock", None, Clock(k, k * DT, epoch, (), (0, 0), (1, 2) if k == back else (1,)), k)
        while not pubs["cmd"].payloads and time.monotonic() - t0 < 90.0:
            time.sleep(0.005)
        took = time.monotonic() - t0
    finally:
        stop.set()
        loop.join(5.0)
    ticks = [decode(p).tick for p in pubs["cmd"].payloads]
    assert ticks == [back], f"commands for ticks {ticks}: only tick {back} waits for agent 2"
    assert took <= CATCH_UP_S, f"the first command came {took:.2f} s after the backlog of {back} clocks (bound {CATCH_UP_S} s)"
