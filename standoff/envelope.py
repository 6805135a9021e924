"""`standoff envelope [CONFIG]`: each law's steady error around a target moving straight, beside the bound.

For every target speed (default 0-12 m/s) the scenario's UAVs fly around a target moving
straight at that speed from the start (the config's limits, gains and starts; no obstacles,
no noise), and after the transient (`--settle`) the steady behaviour is measured:
mean and max |r - R| (the worst UAV), whether every UAV stayed within `--sensor-range`, and the
phase spacing. Beside each law stands the bound (`standoff.bound`, cached in
agents/guidance/data/bound.json): the least error any motion under the limits was found to
have. A law below the bound is a failure of the bound, not a success of the law; it is
flagged.

The runs of one law go through the batch runner together, one target speed a run (`standoff.batch`, a
track per run): the same guidance and world functions as the in-process runner, whose figures a batch gives
to ~1e-4 m (it keeps ranges in float32; tests/test_envelope.py), at a fraction of the per-call cost.
"""
from __future__ import annotations

import json
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from agents.guidance import orbits
from standoff.bound import BOUND_FILE, DEFAULT_SPEEDS
from configs.scenario import Scenario, load_scenario
from standoff.metrics import phase_error, spacing_error
from standoff.batch import Randomise, run_batch, target_track
from standoff.runner import run_scenario

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs" / "s2_manoeuvring.toml"
LAWS = ("vvf", "lvf")
DURATION = 900.0  # [s] each run
SETTLE = 400.0  # [s] the transient left out before the steady behaviour is measured
SENSOR_RANGE = 600.0  # [m] a UAV farther than this from the target counts as out of sensor range
BOUND_SLACK = 1e-3  # [m] numerical tolerance before a law "beats" the bound


def straight(sc: Scenario, w: float, duration: float) -> Scenario:
    """The scenario with its target moving straight at w [m/s] from t = 0, no obstacles, no manoeuvres."""
    return replace(sc, duration=duration, obstacles=(), target=replace(sc.target, speed0=w, manoeuvres=()))


def measure(s: Scenario, law: str, w: float, t: np.ndarray, r: np.ndarray, theta: np.ndarray, settle: float,
            sensor_range: float) -> dict[str, Any]:
    """The steady behaviour of one run of `s` at target speed w [m/s]: t (K,) [s], true ranges r (n, K) [m] and
    LOS angles theta (n, K) [rad, world frame]; the transient before `settle` [s] left out."""
    R = s.uavs[0].guidance.radius
    keep = t >= settle
    err = np.abs(r[:, keep] - R)
    out = {"law": law, "w": w, "mean_m": float(np.max(np.mean(err, axis=1))), "max_m": float(np.max(err)),
           "in_range": bool(np.all(r[:, keep] <= sensor_range))}
    if len(s.uav_ids) >= 2:
        out["spacing_deg"] = float(np.degrees(np.mean(np.abs(spacing_error(theta, s.uav_ids)[keep]))))
        rule, err = spacing_rule(s, law, w, theta[:, keep])
        out["spacing_rule"], out["spacing_rule_err_deg"] = rule, err
    return out


def steady(sc: Scenario, law: str, w: float, duration: float, settle: float, sensor_range: float) -> dict[str, Any]:
    """One law at one target speed, in-process (the reference the batched envelope is checked against)."""
    s = straight(sc.with_law(law), w, duration)
    tr = run_scenario(s)
    r, theta = tr.range_and_los()
    return measure(s, law, w, tr.t, r, theta, settle, sensor_range)


def steady_batch(sc: Scenario, law: str, speeds: Sequence[float], duration: float, settle: float,
                 sensor_range: float) -> list[dict[str, Any]]:
    """One law at each target speed, the runs advanced together by the batch runner (a track per run)."""
    s = straight(sc.with_law(law), speeds[0], duration)  # the target enters only through the tracks
    tracks = np.stack([target_track(straight(s, w, duration)) for w in speeds])
    b = run_batch(s, len(speeds), 0, Randomise(0.0, 0.0), track=tracks, keep_theta=True)
    assert b.theta is not None
    return [measure(s, law, w, b.t, b.r[i].astype(float), b.theta[i].astype(float), settle, sensor_range)
            for i, w in enumerate(speeds)]


def spacing_rule(sc: Scenario, law: str, w: float, theta: np.ndarray) -> tuple[str, float]:
    """The spacing the law keeps at target speed w [m/s] and the mean error against it [deg] of two UAVs whose
    LOS angles [rad] are `theta` (2, T). The VVF following a circling orbit (guidance.orbits) keeps its UAVs half a
    period apart (the error in degrees of a period); everywhere else the rule is 180 deg of LOS angle (which,
    around a target too fast to circle, is one UAV behind it and one ahead)."""
    g = sc.uavs[0].guidance
    lib = orbits.library_for(g) if law == "vvf" else ()
    if lib and float(orbits.speed_weight(w, lib, g)) >= 1.0:
        o = min(lib, key=lambda o: abs(o.w - w))
        chi = np.full(theta.shape[1], math.radians(sc.target.heading0_deg))  # the target moves straight
        ph = orbits.phase_of_bearing(orbits.dir_bearing(theta.T, chi, g.direction), o)  # (T, 2) [-]
        return "half a period", float(360.0 * np.mean(np.abs(np.mod(ph[:, 0] - ph[:, 1], 1.0) - 0.5)))
    return "180 deg", float(np.degrees(np.mean(np.abs(phase_error(theta[0], theta[1], math.pi)))))


def load_bound(path: Path = BOUND_FILE) -> dict[float, dict[str, Any]]:
    """Target speed -> {mean_m, max_m, ...} of the cached bound ({} if there is no file)."""
    if not path.exists():
        return {}
    doc = json.loads(path.read_text())
    out = {}
    for row in doc["speeds"]:
        out[float(row["w"])] = {"mean_m": row["mean"]["mean_m"] if row["mean"] else None,
                                "max_m": row["max"]["max_m"] if row["max"] else None}
    return out


Job = tuple[Scenario, str, tuple[float, ...], float, float, float]


def jobs(sc: Scenario, speeds: Sequence[float], laws: Sequence[str] = LAWS, duration: float = DURATION,
         settle: float = SETTLE, sensor_range: float = SENSOR_RANGE, workers: int = 1) -> list[Job]:
    """The batches of an envelope for `run_job` in any process pool: per law, the speeds in as many chunks as it
    takes to give `workers` processes one each (a batch's cost grows with its runs by less than their number)."""
    per_law = max(1, min(len(speeds), -(-workers // max(len(laws), 1))))
    chunks = [tuple(speeds[i::per_law]) for i in range(per_law)]  # interleaved: slow and fast speeds in every chunk
    return [(sc, law, c, duration, settle, sensor_range) for law in laws for c in chunks if c]


def rows_of(results: Sequence[dict[str, Any]], speeds: Sequence[float], laws: Sequence[str] = LAWS,
            bound_file: Path = BOUND_FILE) -> list[dict[str, Any]]:
    """One record per target speed from the runs' results: each law's steady mean/max error, range, spacing, and
    the bound."""
    bound = load_bound(bound_file)
    rows = []
    for w in speeds:
        rec: dict[str, Any] = {"target_speed_mps": w}
        for r in results:
            if r["w"] == w:
                law = r["law"]
                rec[f"{law}_mean_m"], rec[f"{law}_max_m"] = round(r["mean_m"], 4), round(r["max_m"], 4)
                rec[f"{law}_in_range"] = r["in_range"]
                if "spacing_deg" in r:
                    rec[f"{law}_spacing_deg"] = round(r["spacing_deg"], 3)
                    rec[f"{law}_spacing_rule"] = r["spacing_rule"]
                    rec[f"{law}_spacing_rule_err_deg"] = round(r["spacing_rule_err_deg"], 3)
        b = bound.get(float(w), {})
        rec["bound_mean_m"], rec["bound_max_m"] = b.get("mean_m"), b.get("max_m")
        below = [f"{law} {k}" for law in laws for k in ("mean", "max")
                 if rec.get(f"bound_{k}_m") is not None and rec[f"{law}_{k}_m"] < rec[f"bound_{k}_m"] - BOUND_SLACK]
        rec["below_bound"] = below  # a law under the floor: the search for the bound missed a motion
        rows.append(rec)
    return rows


def envelope(sc: Scenario, speeds: Sequence[float], laws: Sequence[str] = LAWS, duration: float = DURATION,
             settle: float = SETTLE, sensor_range: float = SENSOR_RANGE, workers: int | None = None,
             bound_file: Path = BOUND_FILE) -> list[dict[str, Any]]:
    """One record per target speed: each law's steady mean/max error, range and spacing, and the bound."""
    n = workers or max(1, os.cpu_count() or 1)
    with ProcessPoolExecutor(max_workers=n) as pool:
        res = [r for rows in pool.map(run_job, jobs(sc, speeds, laws, duration, settle, sensor_range, n)) for r in rows]
    return rows_of(res, speeds, laws, bound_file)


def holdable(sc: Scenario) -> float:
    """[m/s] Fastest target around which the scenario's UAVs can fly the circle exactly."""
    from standoff.bound import Problem, holdable_limit

    lim = sc.uavs[0].limits
    return holdable_limit(Problem(0.0, sc.uavs[0].guidance.radius, lim.v_min, lim.v_max, lim.a_max, lim.omega_max))


def run_job(a: Job) -> list[dict[str, Any]]:
    """One batch of `jobs`: a result per speed."""
    return steady_batch(*a)


def figure(rows: Sequence[dict[str, Any]], laws: Sequence[str], path: Path, hold: float | None = None) -> Path:
    import matplotlib.pyplot as plt

    from standoff.figures import save_figure

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    w = [r["target_speed_mps"] for r in rows]
    for ax, key, title in zip(axes, ("mean", "max"), ("mean |r - R| after the transient", "max |r - R| after the transient")):
        b = [r[f"bound_{key}_m"] if r[f"bound_{key}_m"] is not None else np.nan for r in rows]
        ax.fill_between(w, 0.0, b, color="0.8", label="bound (best motion found)", step=None)
        ax.plot(w, b, color="0.45", lw=1)
        for law, style in zip(laws, ("o-", "s--", "^:")):
            ax.plot(w, [r[f"{law}_{key}_m"] for r in rows], style, label=law)
        if hold:
            ax.axvline(hold, color="k", lw=0.8, ls=":", label=f"circle holdable up to {hold:.2f} m/s")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_ylim(bottom=0.0)  # errors are >= 0 (symlog would show an empty negative half)
        ax.set_xlabel("target speed [m/s]")
        ax.set_ylabel("[m]")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Speed envelope: steady range error vs target speed, the bound shaded (airframe limits of the config)")
    return save_figure(fig, path)


def main(args: Any) -> int:
    sc = load_scenario(args.config or DEFAULT_CONFIG)
    speeds = [float(x) for x in args.speeds.split(",")] if args.speeds else list(DEFAULT_SPEEDS)
    laws = [x.strip() for x in args.laws.split(",")] if args.laws else list(LAWS)
    if any(w < 0 for w in speeds):
        raise ValueError(f"--speeds: target speeds must be >= 0, got {speeds}")
    rows = envelope(sc, speeds, laws, args.duration, args.settle, args.sensor_range, args.workers)
    if args.figure:
        figure(rows, laws, Path(args.figure), holdable(sc))
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        from standoff.tables import table

        heads = ["w [m/s]"] + [f"{law} mean / max [m]" for law in laws] + ["bound mean / max [m]", "below the bound"]
        body = [[r["target_speed_mps"]] + [f"{r[f'{law}_mean_m']:.2f} / {r[f'{law}_max_m']:.2f}" for law in laws]
                + ["—" if r["bound_mean_m"] is None else f"{r['bound_mean_m']:.2f} / {r['bound_max_m']:.2f}",
                   ", ".join(r["below_bound"]) or "—"] for r in rows]
        print(table(heads, body))
    return 1 if any(r["below_bound"] for r in rows) else 0


__all__ = ["envelope", "jobs", "rows_of", "run_job", "holdable", "measure", "steady", "steady_batch", "straight", "load_bound",
           "figure", "main"]
