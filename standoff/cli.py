"""The `standoff` command: one subcommand per job. Argument parsing lives only here."""
from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import sys
from typing import Any, Callable, Sequence

from agents.guidance.params import LAWS
from configs.scenario import ConfigError, load_scenario
from runtime.errors import EndpointError
from standoff.scenario_args import add_scenario_args, choice_list, overrides_of, positive_float


def lazy(module: str, function: str = "main") -> Callable[[argparse.Namespace], int]:
    """A command that imports its module only when it runs (`standoff --help` and each process start stay quick)."""

    def run(args: argparse.Namespace) -> int:
        return int(getattr(importlib.import_module(module), function)(args) or 0)

    return run


def cmd_sim(args: argparse.Namespace) -> int:
    from standoff.metrics import summarize
    from standoff.report import metrics_table
    from standoff.runner import run_scenario
    from standoff.tables import Progress

    sc = load_scenario(args.config, overrides_of(args))
    tr = run_scenario(sc, progress=None if args.json else Progress(sc.name))
    summary = summarize(sc, tr)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(metrics_table(summary))
    return 0


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from standoff.montecarlo import main as mc_main

    return mc_main(args)


def _positive_int(v: str) -> int:
    n = int(v)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {v}")
    return n


def scenario_for_flight(args: argparse.Namespace) -> Any:
    """The config with the command line's overrides (world, agents and recorder must agree: launch passes them all)."""
    return load_scenario(args.config, overrides_of(args))


def cmd_world(args: argparse.Namespace) -> int:
    from simworld.node import main as world_main

    return world_main(scenario_for_flight(args), args)


def cmd_agent(args: argparse.Namespace) -> int:
    from agents.node import main as agent_main

    return agent_main(scenario_for_flight(args), args.id, args)


def cmd_record(args: argparse.Namespace) -> int:
    from pathlib import Path

    if args.recover:
        from standoff.recording import recover

        r = recover(args.recover, args.output)
        state = "was already complete" if r.complete else f"was cut off ({r.stopped_at or 'no end'})"
        print(f"{args.recover} {state}: wrote {args.output} with {r.messages} messages, "
              f"{r.metadata} metadata and {r.attachments} attachment record(s), indexed")
        return 0
    if not args.config:
        raise ValueError("record: give a scenario config (or a recording, to record its replay), or --recover FILE")
    from standoff.recorder import main as record_main

    if args.config.endswith(".mcap"):  # recording a replay: the run's own config, name and clock mode
        from standoff.recording import scenario_of

        sc, meta = scenario_of(args.config)
        args.run = args.run or meta["run"]
        args.realtime = args.realtime or meta.get("clock") == "realtime"
    else:
        sc = scenario_for_flight(args)
    return record_main(sc, Path(args.output), args)


def cmd_secure(args: argparse.Namespace) -> int:
    from pathlib import Path

    from runtime.secure import make_secure_dir

    sc = load_scenario(args.config)
    d = make_secure_dir(Path(args.dir), args.run or sc.name, sc.uav_ids, tuple(args.host or ("localhost", "127.0.0.1")))
    print(f"wrote certificates, one password per process and the ACL for run {args.run or sc.name} to {d} (mode 0700); "
          f"copy it to each machine, start `standoff router --secure-dir {d} --listen tls/<host>:<port>`, and give every "
          f"process --secure-dir {d} --connect tls/<host>:<port>")
    return 0


def add_flight_args(p: argparse.ArgumentParser) -> None:
    add_scenario_args(p, flight=True)
    p.add_argument("--mavlink-key", metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex digits); default $STANDOFF_MAVLINK_KEY")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="standoff", description="Cooperative standoff tracking of a ground target by UAVs")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sim", help="run a scenario in-process and print its metrics")
    s.add_argument("config", help="scenario TOML file (configs/*.toml)")
    s.add_argument("--guidance", choices=LAWS, help="fly every UAV with this law instead of the configured one")
    add_scenario_args(s)
    s.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    s.set_defaults(func=cmd_sim)

    mc = sub.add_parser("montecarlo", help="N randomised runs vectorised in numpy: statistics table and histograms")
    mc.add_argument("config", help="scenario TOML file")
    mc.add_argument("--runs", type=_positive_int, default=100, help="runs per variant (default 100)")
    mc.add_argument("--guidance", type=choice_list("guidance", LAWS, "law"),
                    help="law, or laws to compare on identical seeds, comma-separated (e.g. vvf,lvf)")
    add_scenario_args(mc, duration=False, compare=True)
    mc.add_argument("--seed", type=int, default=0, help="base seed of the start states and sensor noise")
    mc.add_argument("--start-jitter", type=float, default=100.0, metavar="M", help="UAV starts drawn in a disc of this radius [m]")
    mc.add_argument("--heading-jitter", type=float, default=180.0, metavar="DEG", help="start headings within +- this [deg]")
    mc.add_argument("--duration", type=positive_float, metavar="S", help="[s] simulated seconds per run (default: the config's)")
    mc.add_argument("--workers", type=int, default=0, help="local processes (default: one per core; 1: none)")
    mc.add_argument("--chunk", type=int, default=0, help="runs per vectorised batch (default: an even share per worker)")
    mc.add_argument("-o", "--output", default="recordings/montecarlo", help="folder for montecarlo.json and histograms.png")
    mc.set_defaults(func=cmd_montecarlo)

    from runtime.transport import add_transport_args

    w = sub.add_parser("world", help="run the world process (target, sensors, vehicles) on Zenoh")
    w.add_argument("config")
    w.add_argument("--realtime", action="store_true", help="fixed-rate real time instead of lockstep")
    w.add_argument("--wait-for", default="agents", help="processes to wait for before tick 0: agents, agent:<i>, record (comma list)")
    add_flight_args(w)
    add_transport_args(w)
    w.set_defaults(func=cmd_world)

    a = sub.add_parser("agent", help="run one UAV's decision + guidance as a process on Zenoh")
    a.add_argument("config")
    a.add_argument("--id", type=int, required=True, help="UAV id (1..n)")
    a.add_argument("--realtime", action="store_true", help="step on each pose at this process's own clock")
    a.add_argument("--world-timeout", type=float, default=120.0,
                   help="[s] how long to wait for a world that went away to come back before exiting (default 120)")
    a.add_argument("--mavlink", metavar="URL",
                   help="the vehicle's MAVLink endpoint: HOST:PORT (UDP) or a pymavlink URL such as tcp:10.0.0.5:5762 "
                        "(default: [mavlink] host:base_port+id, or the UAV's autopilot link)")
    add_flight_args(a)
    add_transport_args(a)
    a.set_defaults(func=cmd_agent)

    rec = sub.add_parser("record", help="record standoff/<run>/** to an MCAP file (or --recover a cut-off one)")
    rec.add_argument("config", nargs="?", help="scenario TOML file; or a recording (.mcap), to record its replay")
    rec.add_argument("-o", "--output", required=True, help="MCAP file to write")
    rec.add_argument("--realtime", action="store_true", help="the run is in real time (log times = receipt times)")
    rec.add_argument("--recover", metavar="FILE", help="rewrite a recording whose recorder was killed into a complete file")
    add_scenario_args(rec, flight=True)  # the run's overrides: recorded, so the file says how it was made
    add_transport_args(rec)
    rec.set_defaults(func=cmd_record)

    rp = sub.add_parser("replay", help="republish a recording's traffic on Zenoh with its original timing")
    rp.add_argument("file", help="recording (.mcap)")
    rp.add_argument("--speed", type=float, default=1.0, help="pace relative to the recording (default 1; 0: as fast as possible)")
    rp.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    add_transport_args(rp)
    rp.set_defaults(func=lazy("standoff.replay"))

    rpt = sub.add_parser("report", help="metrics, paper-style figures and a Markdown summary from a recording")
    rpt.add_argument("file", help="recording (.mcap)")
    rpt.add_argument("-o", "--output", help="folder to write (default <file>.report/)")
    rpt.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    rpt.set_defaults(func=lazy("standoff.report"))

    vw = sub.add_parser("view", help="serve a run (live or replayed) to the Foxglove app over its WebSocket protocol")
    vw.add_argument("config", help="scenario TOML file, or a recording (.mcap) being replayed")
    vw.add_argument("--port", type=int, default=8765, help="WebSocket port on --host (default 8765; 0: any free port)")
    vw.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    vw.add_argument("--raw", action="store_true", help="also serve the raw bus channels (JSON), not only /viz/*")
    vw.add_argument("--stay", action="store_true", help="keep serving after the run's final clock (e.g. for replay --loop)")
    add_transport_args(vw)
    vw.set_defaults(func=lazy("standoff.viz.live"))

    la = sub.add_parser("launch", help="start world, agents and recorder as processes; print metrics from the recording")
    la.add_argument("config")
    la.add_argument("--realtime", action="store_true", help="real time instead of lockstep")
    la.add_argument("-o", "--output", help="MCAP file (default recordings/<run>.mcap)")
    la.add_argument("--only", help="start only these: world, agent:<i>, record (comma list; for several machines)")
    la.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    la.add_argument("--check-sim", action="store_true",
                    help="also run the config in-process and compare trajectories (lockstep: must match to 1e-9 m)")
    add_flight_args(la)
    la.add_argument("--secure", action="store_true",
                    help="start a router with TLS, per-process passwords and an ACL from the config; every process its client")
    la.add_argument("--foxglove", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                    help="also serve the run live to the Foxglove app on ws://127.0.0.1:PORT (default 8765)")
    la.add_argument("--peer-listen", action="append", default=[], metavar="ENDPOINT",
                    help="listen endpoint for the non-world processes (default tcp/127.0.0.1:0)")
    la.add_argument("--sitl", metavar="PATH",
                    help="the ArduPilot SITL binary ([vehicle] source = \"sitl\"; default $STANDOFF_SITL): one instance per UAV")
    la.add_argument("--netns", action="store_true",
                    help="every process on a host of its own: Linux network namespaces on a bridge (root, iproute2)")
    la.add_argument("--cpu-load", type=int, default=0, metavar="N",
                    help="also run N busy processes at normal priority for the length of the run (a competing load)")
    la.add_argument("--respawn", action="store_true",
                    help="restart an agent (or the world) that dies, with back-off; the others keep flying either way")
    la.add_argument("--respawn-limit", type=_positive_int, default=3, metavar="N", help="respawns per process at most (default 3)")
    la.add_argument("--respawn-delay", type=float, default=1.0, metavar="S",
                    help="first back-off [s] (default 1; doubles with each respawn of that process, at most 30)")
    la.add_argument("--stall-timeout", type=positive_float, default=90.0, metavar="S",
                    help="stop the run, with every process's last log lines, when no new tick comes for S s of wall time "
                         "after the start (default 90)")
    add_transport_args(la)
    la.set_defaults(func=lazy("standoff.launch"))

    r = sub.add_parser("reproduce", help="run S1-S4 with every law; write docs/REPRODUCTION.md and docs/figures/")
    r.add_argument("--configs", default="configs", help="folder with the scenario files")
    r.add_argument("--docs", default="docs", help="output folder")
    r.set_defaults(func=lazy("standoff.reproduce"))

    ro = sub.add_parser("router", help="the secure Zenoh router: TLS, password authentication, the run's ACL")
    ro.add_argument("--secure-dir", required=True, metavar="DIR", help="folder made by `standoff secure` or `launch --secure`")
    ro.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="e.g. tls/localhost:7448 (repeatable)")
    ro.set_defaults(func=lazy("runtime.secure", "serve_router"))

    se = sub.add_parser("secure", help="make certificates, passwords and the ACL of a run for a secure multi-host set-up")
    se.add_argument("config")
    se.add_argument("dir", help="folder to create (private: keep it out of the repository)")
    se.add_argument("--run", help="run name (default: the config's name)")
    se.add_argument("--host", action="append", help="router host name or IP for its certificate (repeatable; default localhost, 127.0.0.1)")
    se.set_defaults(func=cmd_secure)

    fa = sub.add_parser("faults", help="run a scenario over a matrix of link and process faults; table to a file")
    fa.add_argument("config")
    fa.add_argument("--duration", type=positive_float, metavar="S",
                    help="[s] every cell's length (default: the scenario's; --realtime: 120)")
    fa.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="change one value of the file for every cell, validated like the file (repeatable; recorded)")
    fa.add_argument("--realtime", action="store_true",
                    help="the link cells (and the clock-offset cells) in real time; their own section of the output file")
    fa.add_argument("--only", help="cells to run (comma list; default all)")
    fa.add_argument("-o", "--output", help="Markdown file for the table (e.g. docs/FAULTS.md)")
    fa.add_argument("--workdir", help="folder for the cells' configs, recordings and logs (default a new temporary one)")
    fa.add_argument("--json", action="store_true", help="print every cell's results as JSON")
    fa.add_argument("--jobs", type=_positive_int, default=2,
                    help="lockstep link cells run this many at once (default 2; their results are the same at any "
                         "number: lockstep is deterministic); above 1, the real-time clock-offset cells run one by one "
                         "beside them (which then run at nice +10); process-fault cells always run alone")
    fa.set_defaults(func=lazy("standoff.faults"))

    en = sub.add_parser("envelope", help="each law's steady error around a straight target, per speed, beside the bound")
    en.add_argument("config", nargs="?", help="scenario whose limits, gains and starts to use (default configs/s2_manoeuvring.toml)")
    en.add_argument("--speeds", help="target speeds [m/s], comma list (default 0,1,2,2.5,3,4,5,6,7,8,10,12)")
    en.add_argument("--laws", help="laws to compare, comma list (default vvf,lvf)")
    en.add_argument("--duration", type=float, default=900.0, help="[s] each run (default 900)")
    en.add_argument("--settle", type=float, default=400.0, help="[s] transient left out (default 400)")
    en.add_argument("--sensor-range", type=float, default=600.0, help="[m] farther than this counts as out of range")
    en.add_argument("--workers", type=_positive_int, help="worker processes (default: one per core)")
    en.add_argument("--figure", help="write the envelope figure here (PNG)")
    en.add_argument("--json", action="store_true", help="one JSON record per target speed")
    en.set_defaults(func=lazy("standoff.envelope"))

    so = sub.add_parser("soak", help="a long real-time run; memory, descriptors, queues and loop time must stay flat")
    so.add_argument("config")
    so.add_argument("--minutes", type=float, default=30.0, help="length of the run (default 30)")
    so.add_argument("--cpu-load", type=int, default=0, metavar="N", help="N competing busy processes during the run")
    so.add_argument("-o", "--output", help="Markdown file for the figures (e.g. docs/SOAK.md; the plot goes beside it)")
    so.add_argument("--workdir", help="folder for the config, recording and logs (default a new temporary one)")
    so.add_argument("--json", action="store_true", help="print the figures as JSON")
    so.set_defaults(func=lazy("standoff.soak"))

    b = sub.add_parser("bench", help="measure runner speed; write a results file")
    b.add_argument("-o", "--output", help="Markdown file for the results (default docs/BENCHMARKS.md; with --json, none)")
    b.add_argument("--json", action="store_true", help="print the results as one JSON object (writes no file unless -o)")
    b.set_defaults(func=lazy("standoff.bench"))

    pd = sub.add_parser("protocol-doc", help="write docs/PROTOCOL.md from the message types (--check: is it stale?)")
    pd.add_argument("-o", "--output", default="docs/PROTOCOL.md")
    pd.add_argument("--check", action="store_true", help="exit 1 if the file is not what the code says")
    pd.set_defaults(func=lazy("standoff.protocol_doc"))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"standoff: config error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # bad argument values (ids, --only, --wait-for, run names)
        print(f"standoff: {exc}", file=sys.stderr)
        return 2
    except EndpointError as exc:  # a port another program holds: the user moves it, no traceback helps
        print(f"standoff: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("standoff: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader left (`standoff sim ... | head`): not an error; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
