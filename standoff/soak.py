"""`standoff soak CONFIG --minutes M`: a long real-time run, and whether anything in it grows.

The scenario runs in real time as separate processes (through `standoff launch`, lengthened
to M minutes) and every process reports its health once a second (`runtime.health`). After
a warm-up, per process: resident memory, open descriptors, queue lengths and the work time
of one loop iteration are compared between the first and the last stretch of the run, and a
line is fitted to memory. The bounds (BOUNDS) are what "flat" means here; the verdicts, the
figures and a plot go to a Markdown file (docs/SOAK.md) and `--json`.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from configs.scenario import load_scenario, text_with_duration
from standoff.recording import iter_messages

WARMUP = 60.0  # [s] imports, first allocations, caches: not growth
STRETCH = 60.0  # [s] the first and last stretch compared
BOUNDS = {
    "rss_growth_mb": 8.0,  # [MiB] last stretch minus first, median of each
    "rss_slope_mb_per_h": 16.0,  # [MiB/h] least-squares slope over the run after the warm-up
    "fds_growth": 2,  # open descriptors, last stretch's max minus first stretch's min
    "queued_last": 16,  # messages waiting in a process, median over the last stretch: a backlog that stays. (The
    #                     most at any second is reported, not judged: a 2 s stall of a loaded machine queued 110
    #                     in the recorder, drained the next second; a process that falls behind grows without end.)
    "work_ratio": 1.5,  # median work time per iteration, last stretch over first
}
TIMING = ("work_ratio",)  # wall-clock work: it follows the machine's other load, so it is judged on an idle one only
# A slope in MiB/h fitted to a few minutes is the allocator settling (arenas, caches), not a leak: 0.5 MiB in
# 100 s reads as 18 MiB/h. Runs shorter than this after the warm-up report the slope but are judged on the rest.
MIN_SLOPE_SPAN = 600.0  # [s]


def health_series(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """Per process: t [s], rss_mb, fds, queued, work_ms_p50, work_ms_max, from the recorded health messages."""
    rows: dict[str, list[dict[str, Any]]] = {}
    for topic, _schema, doc, _ns in iter_messages(path, raw_only=True):
        if "/health/" in topic:
            rows.setdefault(doc["process"], []).append(doc)
    out = {}
    for proc, docs in rows.items():
        docs.sort(key=lambda d: d["t"])
        out[proc] = {k: np.array([d[k] for d in docs], dtype=float) for k in ("t", "rss_mb", "fds", "queued", "work_ms_p50", "work_ms_max")}
    return out


def verdicts(series: dict[str, dict[str, np.ndarray]], warmup: float = WARMUP, stretch: float = STRETCH,
             timing: bool = True) -> dict[str, dict[str, Any]]:
    """Growth figures and pass/fail per process (after `warmup` s; first and last `stretch` s compared).
    timing=False: the TIMING figures are reported but not judged (a run beside other work: `make test`)."""
    out = {}
    for proc, s in sorted(series.items()):
        t = s["t"]
        keep = t >= t[0] + warmup if len(t) else t.astype(bool)
        if keep.sum() < 4:
            out[proc] = {"samples": int(keep.sum()), "ok": False, "why": "too short after the warm-up"}
            continue
        t, rss, fds, q, work = t[keep], s["rss_mb"][keep], s["fds"][keep], s["queued"][keep], s["work_ms_p50"][keep]
        first, last = t <= t[0] + stretch, t >= t[-1] - stretch
        slope = float(np.polyfit((t - t[0]) / 3600.0, rss, 1)[0]) if np.ptp(t) > 0 else 0.0
        w0, w1 = float(np.median(work[first])), float(np.median(work[last]))
        fig = {
            "samples": int(keep.sum()), "span_s": round(float(t[-1] - t[0]), 1),
            "rss_first_mb": round(float(np.median(rss[first])), 2), "rss_last_mb": round(float(np.median(rss[last])), 2),
            "rss_growth_mb": round(float(np.median(rss[last]) - np.median(rss[first])), 2),
            "rss_slope_mb_per_h": round(slope, 2),
            "fds_first": int(np.min(fds[first])), "fds_last": int(np.max(fds[last])),
            "fds_growth": int(np.max(fds[last]) - np.min(fds[first])),
            "queued_max": int(np.max(q)), "queued_last": float(np.median(q[last])), "work_ms_first": round(w0, 3), "work_ms_last": round(w1, 3),
            "work_ratio": round(w1 / w0, 3) if w0 > 0 else 1.0,
        }
        judged = {k: lim for k, lim in BOUNDS.items() if (k != "rss_slope_mb_per_h" or fig["span_s"] >= MIN_SLOPE_SPAN)
                  and (timing or k not in TIMING)}
        fails = [k for k, lim in judged.items() if fig[k] > lim]
        fig["ok"], fig["why"] = not fails, ", ".join(f"{k} {fig[k]} > {BOUNDS[k]}" for k in fails)
        out[proc] = fig
    return out


def plot(series: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    import matplotlib.pyplot as plt

    from standoff.figures import save_figure

    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    for proc, s in sorted(series.items()):
        m = s["t"] / 60.0
        for ax, key in zip(axes, ("rss_mb", "fds", "queued", "work_ms_p50")):
            ax.plot(m, s[key], label=proc, lw=1)
    for ax, label in zip(axes, ("resident memory [MiB]", "open descriptors", "queued", "work per iteration, median [ms]")):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=4, fontsize=8)
    axes[-1].set_xlabel("run time [min]")
    fig.suptitle("Soak: every process's health once a second")
    save_figure(fig, path)


def markdown(res: dict[str, Any], command: str, figure: str) -> str:
    L = ["# Soak", "",
         f"Generated by `{command}` on {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores, "
         f"Python {platform.python_version()}; {res['wall_s']:.0f} s wall. `{res['scenario']}` in real time as separate "
         f"processes for {res['minutes']:g} min" + (f" with {res['cpu_load']} competing busy processes" if res["cpu_load"] else "")
         + f"; every process reports its health once a second. After a {WARMUP:g} s warm-up the first and the last "
         f"{STRETCH:g} s are compared. Bounds: " + ", ".join(f"{k} <= {v}" for k, v in BOUNDS.items()) + ".", "",
         "| process | samples | memory first -> last [MiB] | growth [MiB] | slope [MiB/h] | descriptors first -> last | "
         "queued max / last [median] | work per iteration first -> last [ms] | flat |",
         "|---|---|---|---|---|---|---|---|---|"]
    for proc, v in res["processes"].items():
        if "rss_first_mb" not in v:
            L.append(f"| {proc} | {v['samples']} | | | | | | | no ({v['why']}) |")
            continue
        L.append(f"| {proc} | {v['samples']} | {v['rss_first_mb']} -> {v['rss_last_mb']} | {v['rss_growth_mb']} | "
                 f"{v['rss_slope_mb_per_h']} | {v['fds_first']} -> {v['fds_last']} | {v['queued_max']} / {v['queued_last']:g} | "
                 f"{v['work_ms_first']} -> {v['work_ms_last']} | {'yes' if v['ok'] else 'NO: ' + v['why']} |")
    m = res.get("metrics", {})
    if m:
        L += ["", f"Tracking over the run: continuity {', '.join(f'{100 * c:.2f} %' for c in m['continuity'])}, "
              f"{m['role_changes']} role changes, deadline misses {m['deadline_misses']}."]
    L += ["", f"![soak]({figure})", ""]
    return "\n".join(L)


def main(args: argparse.Namespace) -> int:
    sc = load_scenario(args.config)
    minutes = float(args.minutes)
    if not minutes > 0:
        raise ValueError(f"--minutes must be > 0, got {args.minutes}")
    folder = Path(args.workdir or tempfile.mkdtemp(prefix="standoff-soak-"))
    folder.mkdir(parents=True, exist_ok=True)
    cfg = folder / f"{sc.name}_soak.toml"
    cfg.write_text(text_with_duration(sc.text, 60.0 * minutes))
    load_scenario(cfg)
    out = folder / "soak.mcap"
    argv = [sys.executable, "-m", "standoff.cli", "launch", str(cfg), "--realtime", "-o", str(out), "--json",
            "--run", f"soak_{sc.name}"] + (["--cpu-load", str(args.cpu_load)] if args.cpu_load else [])
    t0 = time.monotonic()
    p = subprocess.run(argv, capture_output=True, text=True, timeout=60.0 * minutes + 300.0)
    wall = time.monotonic() - t0
    if p.returncode != 0:
        print(p.stderr[-3000:], file=sys.stderr)
        return 1
    summary = json.loads(p.stdout)
    series = health_series(out)
    res = {"scenario": sc.name, "minutes": minutes, "cpu_load": args.cpu_load, "wall_s": wall, "recording": str(out),
           "processes": verdicts(series),
           "metrics": {"continuity": [u["continuity"] for u in summary["uav"].values()],
                       "role_changes": summary.get("role_changes"),
                       "deadline_misses": [u.get("timing", {}).get("deadline_misses") for u in summary["uav"].values()]}}
    ok = bool(res["processes"]) and all(v["ok"] for v in res["processes"].values())
    if args.output:
        doc = Path(args.output)
        figure = doc.parent / "figures" / "soak.png"
        plot(series, figure)
        command = " ".join(["standoff soak", args.config, "--minutes", f"{minutes:g}"]
                           + (["--cpu-load", str(args.cpu_load)] if args.cpu_load else []) + ["-o", args.output])
        doc.write_text(markdown(res, command, os.path.relpath(figure, doc.parent)))
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        from standoff.tables import table

        print(table(["process", "samples", "rss growth [MiB]", "slope [MiB/h]", "fds growth", "queued max / last", "work ratio", "flat"],
                    [[k, v["samples"], v.get("rss_growth_mb"), v.get("rss_slope_mb_per_h"), v.get("fds_growth"), f"{v.get('queued_max')} / {v.get('queued_last', 0):g}",
                      v.get("work_ratio"), "yes" if v["ok"] else f"NO: {v['why']}"] for k, v in res["processes"].items()]))
    return 0 if ok else 1
