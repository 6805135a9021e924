"""Follow a live standoff run with nothing but zenoh and msgpack: each UAV's role and range error.

    python examples/follow_run.py --run s3_occlusion --connect tcp/127.0.0.1:7447 [--every 5]

Written from docs/PROTOCOL.md alone (no project imports), as an outside client would be. It declares the
`view` liveliness role, so a run launched with `--expect world,agents,record,view` waits for it before tick 0.
"""
from __future__ import annotations

import argparse
import json
import threading

import msgpack
import zenoh

VERSION = 1  # the protocol version this client speaks (docs/PROTOCOL.md, "The envelope")


def body(sample: zenoh.Sample, kind: str) -> dict | None:
    """The body of a valid envelope of `kind`, else None (a client must not trust what arrives)."""
    try:
        env = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
    except Exception:
        return None
    ok = isinstance(env, dict) and env.get("v") == VERSION and env.get("k") == kind and isinstance(env.get("b"), dict)
    return env["b"] if ok else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="the run name (the key chunk after standoff/)")
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the world's Zenoh endpoint")
    ap.add_argument("--every", type=float, default=5.0, help="print every this many seconds of run time")
    ap.add_argument("--timeout", type=float, default=600.0, help="give up after this many seconds of wall time")
    args = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    prefix = f"standoff/{args.run}"
    latest: dict[int, dict] = {}  # uav id -> its newest status body
    lock, done = threading.Lock(), threading.Event()
    state = {"next": 0.0}

    def on_status(sample: zenoh.Sample) -> None:
        b = body(sample, "status")
        if b is not None:
            with lock:
                latest[b["uav"]] = b

    def on_clock(sample: zenoh.Sample) -> None:
        b = body(sample, "clock")
        if b is None:
            return
        with lock:
            # a line once every UAV the world waits for has reported (statuses and clocks come from different
            # publishers, so the first statuses of a run can arrive after the next clock)
            heard = bool(latest) and set(b["live"]) <= latest.keys()
            if heard and (b["t"] >= state["next"] or b["done"]):
                state["next"] = b["t"] + args.every
                print("  ".join(f"uav {i} t={s['t']:.2f} {s['role']:6s} {s['range_error']:+8.1f} m"
                                for i, s in sorted(latest.items())), flush=True)
        if b["done"]:
            done.set()

    with zenoh.open(conf) as session:
        subs = [session.declare_subscriber(f"{prefix}/uav/*/status", on_status),
                session.declare_subscriber(f"{prefix}/world/clock", on_clock)]
        tokens = [session.liveliness().declare_token(f"{prefix}/{which}/view") for which in ("alive", "ready")]
        finished = done.wait(args.timeout)
        del subs, tokens
    if not finished:
        raise SystemExit(f"no end of run {args.run!r} within {args.timeout:g} s")


if __name__ == "__main__":
    main()
