"""`standoff report FILE`: the metrics of SPEC sect. 4 and the paper's figures from a recording.

`scenario_figures` is the one place that decides which figures a scenario gets; `standoff
reproduce` calls it for in-process runs and `report` for recordings, so both draw the same.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Sequence

from configs.scenario import Scenario
from standoff import figures
from standoff.metrics import summarize
from standoff.recording import load_recording, scenario_of
from standoff.tables import table
from standoff.trace import Trace


def metrics_table(summary: dict[str, Any]) -> str:
    rows = []
    for uid, m in summary["uav"].items():
        man = ", ".join(f"{k}s:{v:.2f}" for k, v in m["manoeuvre_error_m"].items()) or "—"
        rows.append([uid, m["law"], m.get("approach_time_s"), m["convergence_time_s"], m["steady_state_error_m"],
                     m["max_error_after_convergence_m"], man, f"{100 * m['continuity']:.1f}%", m["occlusions"]])
    changed = f"  [{' '.join(summary['overrides'])}]" if summary.get("overrides") else ""  # the command line's changes
    out = [f"scenario {summary['scenario']}  ({summary['duration_s']:g} s, seed {summary['seed']}){changed}",
           table(["uav", "law", "approach [s]", "converge [s]", "steady err [m]", "max err [m]", "manoeuvre err [m]", "continuity", "occlusions"], rows)]
    if "phase_convergence_time_s" in summary:
        s = summary
        out.append(table(["phase conv. [s]", "phase 0 -> end [deg]", "role changes", "tau [s]", "bound [s]", "both occluded [s]",
                          "tuples rx/discarded", "invalid D"],
                         [[s["phase_convergence_time_s"], f"{s['initial_phase_error_deg']:.1f} -> {s['final_phase_error_deg']:.2f}",
                           s["role_changes"], s["tau_decision_s"], s["tau_bound_s"], s["both_occluded_s"],
                           f"{s['tuples_received']}/{s['tuples_discarded']}", s["decisions_invalid"]]]))
    events = summary.get("process_events") or summary.get("launch_events") or []
    if events:
        out.append(f"processes ({summary.get('process_deaths', 0)} deaths):\n" + "\n".join(
            f"  {e.get('t_s', e.get('t', 0.0)):7.1f} s  {e['process']} {e['what'].replace('_', ' ')}: {e['detail']}" for e in events))
    if summary.get("rejected_payloads"):
        out.append("payloads the recorder refused (not in the figures above):\n" + "\n".join(
            f"  {n:6d}  {what}" for what, n in sorted(summary["rejected_payloads"].items())))
    if summary.get("clock") == "realtime":
        spread = lambda d: "—" if d.get("p50") is None else f"{d['p50']:.1f} / {d['p99']:.1f} / {d['max']:.1f}"  # noqa: E731
        rows = [[uid, spread(tm["period_ms"]), spread(tm["pose_age_ms"]), spread(tm["sensor_age_ms"]), spread(tm["tuple_age_ms"]),
                 tm["deadline_misses"], tm["clock_offset_ms"]]
                for uid, m in summary["uav"].items() if (tm := m.get("timing"))]
        out.append("timing health (p50 / p99 / max [ms])\n" + table(
            ["uav", "loop period", "pose age", "sensor age", "peer tuple age", "deadline misses", "peer clock offset [ms]"], rows))
    return "\n\n".join(out)


def scenario_figures(sc: Scenario, runs: Sequence[tuple[str, Trace]], figdir: Path, name: str,
                     ylim: float | None = 30.0) -> dict[str, Path]:
    """Figures of one scenario; `runs` are (law, trace), the first one drawn where only one fits.

    Returns {what: path}: trajectory (obstacles, occluded stretches), distance (r - R), and
    with two or more UAVs phase (wrapped phase error), speeds (speed and yaw rate), roles.
    """
    law, tr = runs[0]
    radius = sc.uavs[0].guidance.radius
    out = {
        "trajectory": figures.trajectories(sc, tr, figdir / f"{name}_trajectory_{law}.png", f"{name} trajectories ({law})"),
        "distance": figures.distance_errors(runs, radius, figdir / f"{name}_distance_error.png",
                                            f"{name}: r - R" + (", " + " vs ".join(x for x, _ in runs) if len(runs) > 1 else ""),
                                            ylim=ylim),
        "speeds": figures.speeds_and_rates([runs[0]], figdir / f"{name}_speeds_{law}.png", f"{name}: speed and yaw rate ({law})"),
    }
    if len(tr.uav_ids) >= 2:
        out["phase"] = figures.phase_errors(runs, figdir / f"{name}_phase_error.png", f"{name}: wrapped phase error")
        out["roles"] = figures.roles(tr, figdir / f"{name}_roles_{law}.png", f"{name}: Master held by each UAV, and LOS")
    return out


def summary_markdown(summary: dict[str, Any], meta: dict[str, str], figs: dict[str, Path], outdir: Path) -> str:

    L = [f"# Run report: {meta.get('run', '?')} ({summary['scenario']})\n",
         f"Recording `{summary['recording']}`; clock {meta.get('clock', '?')}, seed {meta.get('seed', '?')}, "
         f"standoff {meta.get('software_version', '?')}, protocol v{meta.get('protocol_version', '?')}; "
         f"target filter {summary.get('target_filter', '?')}, phasing {summary.get('phasing', '?')}. "
         "Metrics as defined in SPEC sect. 4 (`standoff/metrics.py`), from the recorded ground truth and statuses.\n",
         "```", metrics_table(summary), "```\n"]
    if summary.get("role_change_times_s"):
        L.append(f"Role changes at {', '.join(f'{x:g}' for x in summary['role_change_times_s'])} s; tau_decision "
                 f"{', '.join('—' if x is None else f'{x:.2f}' for x in summary['tau_decision_s'])} s "
                 f"(bound {summary['tau_bound_s']:.2f} s).\n")
    elif "role_changes" in summary:
        L.append("No role changes.\n")
    for what, p in figs.items():
        L.append(f"![{what}]({p.relative_to(outdir).as_posix()})\n")
    return "\n".join(L)


def write_report(path: str | Path, outdir: str | Path | None = None) -> tuple[dict[str, Any], Path]:
    """Metrics (also as metrics.json), figures and summary.md of a recording in `outdir` (default <file>.report/)."""
    p = Path(path)
    out = Path(outdir) if outdir else p.with_suffix(".report")
    sc, tr = load_recording(p)
    _, meta = scenario_of(p)
    summary = summarize(sc, tr)
    summary["recording"] = str(p)
    law = sc.uavs[0].guidance.law
    figs = scenario_figures(sc, [(law, tr)], out / "figures", meta.get("run", sc.name), ylim=None)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
    md = out / "summary.md"
    md.write_text(summary_markdown(summary, meta, figs, out))
    return summary, md


def main(args: argparse.Namespace) -> int:
    summary, md = write_report(args.file, args.output)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:

        print(metrics_table(summary))
        print(f"\nreport: {md} (figures in {md.parent / 'figures'}, metrics in {md.parent / 'metrics.json'})")
    return 0
