"""The orbits the VVF flies around fast targets: the bound's best motions, with a turn margin to steer by.

Between the speed where the circle stops being holdable (~4 m/s at the paper's limits) and v_min,
the bound's least-mean motion (standoff.bound) is not a circle: the UAV crawls along the circle at
v_min on the side where it moves with the target, then loops round the front and back at the yaw
limit and up to v_max (docs/DESIGN.md "Fast targets"). guidance.orbits follows such a motion; this
module computes the motions it follows, for a grid of target speeds, and writes them to
agents/guidance/data/orbits.json.

They are solved exactly as the bound is (the same multiple shooting, starts and re-integration),
with two differences: the yaw limit is `margin` x omega_max (default the VVF's turn_margin, 0.95),
so that a UAV flying one keeps a margin of yaw rate to correct its errors with; and the period may
be long (up to `--t-max`), since near v_min the crawl takes long. Each speed also starts from the
previous speed's solution, so neighbouring orbits are the same family.

Regenerate: `make orbits` (CasADi from requirements-bound.lock), or
`python -m standoff.orbit_library -o agents/guidance/data/orbits.json`.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from agents.guidance.params import GuidanceParams
from standoff.bound import FINE, Problem, _guesses, _solve, fly

ORBIT_FILE = Path(__file__).resolve().parent.parent / "agents" / "guidance" / "data" / "orbits.json"
DEFAULT_SPEEDS = tuple(3.75 + 0.25 * k for k in range(12))  # 3.75 ... 6.5 m/s (flown up to fast_hi, 6.65 m/s)
NODES = 160  # shooting intervals per period
# Only orbits that circle the target (family k = 1). The weaves (k = 0) are better from ~6.25 m/s (1.25 / 0.59 /
# 0.16 / 0.03 m mean at 6.25 / 6.5 / 6.75 / 6.9 m/s, against 1.78 / 2.11 / 2.39 m circling), but following them
# failed: both sit ahead of the target (or, reflected, behind), and a UAV sent to the other one cannot get there
# (docs/DESIGN.md). guidance.orbits refuses a library with any other family.
FAMILY = 1
SAMPLE = 4  # fine re-integration substeps per stored path point (bound.FINE = 20 substeps per interval)


def _resampled(sol: dict[str, Any], n: int) -> dict[str, np.ndarray]:
    """A solution's states and controls resampled on n intervals (a warm start for a neighbouring speed)."""
    X, U = np.array(sol["X"]), np.array(sol["U"])
    N = len(U)
    tx, tn = np.linspace(0.0, 1.0, N + 1), np.linspace(0.0, 1.0, n + 1)
    Xn = np.vstack([np.interp(tn, tx, X[:, j]) for j in range(4)])
    tu, tun = (np.arange(N) + 0.5) / N, (np.arange(n) + 0.5) / n
    Un = np.vstack([np.interp(tun, tu, U[:, j]) for j in range(2)])
    return {"X": Xn, "U": Un, "T": sol["T"]}


def orbit_at(p: Problem, nodes: int, t_max: float, warm: dict[str, Any] | None) -> dict[str, Any] | None:
    """The least-mean periodic motion found that circles the target once a period."""
    guesses = _guesses(p, FAMILY, nodes) + ([_resampled(warm, nodes)] if warm else [])
    best = None
    for g in guesses:
        res = _solve(p, "mean", FAMILY, g, nodes, t_max=t_max)
        if res is not None and (best is None or res["mean_m"] < best["mean_m"]):
            best = res
    return best


def record(p: Problem, sol: dict[str, Any], margin: float) -> dict[str, Any]:
    """What the library keeps of a solution: the path flown (target frame, counter-clockwise), its figures."""
    path = fly(p, np.array(sol["X"][0]), np.array(sol["U"]), sol["T"])
    path = path[::SAMPLE]
    t = np.linspace(0.0, sol["T"], len(path))
    return {"w": p.w, "family": sol["family"], "margin": margin, "T": sol["T"], "mean_m": sol["mean_m"], "max_m": sol["max_m"],
            "closure_m": sol["closure_m"], "problem": asdict(p),
            "columns": ["t", "x", "y", "psi", "v", "omega", "a"],
            "path": np.column_stack([t, path]).round(6).tolist()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m standoff.orbit_library", description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=str(ORBIT_FILE), help="orbit file (JSON) to write")
    ap.add_argument("--speeds", default=",".join(f"{w:g}" for w in DEFAULT_SPEEDS), help="target speeds [m/s], comma list")
    ap.add_argument("--margin", type=float, default=GuidanceParams().turn_margin,
                    help="fraction of omega_max the orbits may use (default the VVF's turn_margin)")
    ap.add_argument("--nodes", type=int, default=NODES, help="shooting intervals per period")
    ap.add_argument("--t-max", type=float, default=2400.0, help="longest period searched [s]")
    a = ap.parse_args(argv)
    if not 0.0 < a.margin <= 1.0:
        raise SystemExit(f"--margin must be in (0, 1], got {a.margin}")
    if a.nodes < 1 or a.nodes * FINE % SAMPLE:
        raise SystemExit(f"--nodes x {FINE} fine steps must be a multiple of {SAMPLE} (the stored path keeps every "
                         f"{SAMPLE}th, ending on the period's last point), got --nodes {a.nodes}")
    base = Problem(0.0)
    t0 = time.monotonic()
    rows: list[dict[str, Any]] = []
    warm: dict[str, Any] | None = None
    for w in sorted(float(x) for x in a.speeds.split(",") if x.strip()):
        p = replace(base, w=w, omega_max=a.margin * base.omega_max)
        sol = orbit_at(p, a.nodes, a.t_max, warm)
        if sol is None:
            print(f"w = {w:5.2f} m/s: no orbit found", file=sys.stderr, flush=True)
            continue
        warm = sol
        print(f"w = {w:5.2f} m/s, family {FAMILY}: mean {sol['mean_m']:.3f} m, max {sol['max_m']:.3f} m, "
              f"period {sol['T']:.0f} s ({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
        rows.append(record(p, sol, a.margin))
    doc = {"about": "standoff.orbit_library: the orbits guidance.orbits follows (target frame, x along the target's "
                    "velocity, counter-clockwise); see the module docstring",
           "margin": a.margin, "nodes": a.nodes, "seconds": round(time.monotonic() - t0, 1), "speeds": rows}
    Path(a.output).parent.mkdir(parents=True, exist_ok=True)
    Path(a.output).write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    print(f"wrote {a.output} ({time.monotonic() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
