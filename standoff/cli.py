"""The `standoff` command: one subcommand per job. Argument parsing lives only here."""
from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Any, Sequence

from agents.guidance.params import LAWS
from standoff.config import ConfigError, load_scenario


def metrics_table(summary: dict[str, Any]) -> str:
    from standoff.tables import table

    rows = []
    for uid, m in summary["uav"].items():
        man = ", ".join(f"{k}s:{v:.2f}" for k, v in m["manoeuvre_error_m"].items()) or "—"
        rows.append([uid, m["law"], m["convergence_time_s"], m["steady_state_error_m"], m["max_error_after_convergence_m"],
                     man, f"{100 * m['continuity']:.1f}%", m["occlusions"]])
    out = [f"scenario {summary['scenario']}  ({summary['duration_s']:g} s, seed {summary['seed']})",
           table(["uav", "law", "converge [s]", "steady err [m]", "max err [m]", "manoeuvre err [m]", "continuity", "occlusions"], rows)]
    if "phase_convergence_time_s" in summary:
        s = summary
        out.append(table(["phase conv. [s]", "phase 0 -> end [deg]", "role changes", "tau [s]", "bound [s]", "both occluded [s]",
                          "tuples rx/discarded", "invalid D"],
                         [[s["phase_convergence_time_s"], f"{s['initial_phase_error_deg']:.1f} -> {s['final_phase_error_deg']:.2f}",
                           s["role_changes"], s["tau_decision_s"], s["tau_bound_s"], s["both_occluded_s"],
                           f"{s['tuples_received']}/{s['tuples_discarded']}", s["decisions_invalid"]]]))
    return "\n\n".join(out)


def cmd_sim(args: argparse.Namespace) -> int:
    from standoff.metrics import summarize
    from standoff.runner import run_scenario
    from standoff.tables import Progress

    sc = load_scenario(args.config)
    if args.guidance:
        sc = sc.with_law(args.guidance)
    tr = run_scenario(sc, progress=None if args.json else Progress(sc.name))
    summary = summarize(sc, tr)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(metrics_table(summary))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="standoff", description="Cooperative standoff tracking of a ground target by UAVs")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sim", help="run a scenario in-process and print its metrics")
    s.add_argument("config", help="scenario TOML file (configs/*.toml)")
    s.add_argument("--guidance", choices=LAWS, help="fly every UAV with this law instead of the configured one")
    s.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    s.set_defaults(func=cmd_sim)

    r = sub.add_parser("reproduce", help="run S1-S4 with every law; write docs/REPRODUCTION.md and docs/figures/")
    r.add_argument("--configs", default="configs", help="folder with the scenario files")
    r.add_argument("--docs", default="docs", help="output folder")
    r.set_defaults(func=lambda a: __import__("standoff.reproduce", fromlist=["main"]).main(a))

    b = sub.add_parser("bench", help="measure runner speed; write a results file")
    b.add_argument("-o", "--output", default="docs/BENCHMARKS.md")
    b.add_argument("--json", action="store_true", help="print the results as one JSON object")
    b.set_defaults(func=lambda a: __import__("standoff.bench", fromlist=["main"]).main(a))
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
    except KeyboardInterrupt:
        print("standoff: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
