"""The metrics of SPEC sect. 4, defined once; reports, tests and benchmarks all call these.

All take plain arrays (time [s], ranges [m], angles [rad]) so they apply equally to an
in-process trace and to a trace rebuilt from a recording.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.decision.table import bootstrap_master, decide, master_of
from agents.geometry import wrap
from standoff.config import Scenario
from standoff.trace import Trace


def convergence_time(t: np.ndarray, r: np.ndarray, band: float = 2.0) -> float | None:
    """First time after which |r - r_final| <= band for the rest of the run [s]; None if never."""
    outside = np.nonzero(np.abs(r - r[-1]) > band)[0]
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    return None if last + 1 >= len(t) else float(t[last + 1])


def steady_state_error(t: np.ndarray, r: np.ndarray, radius: float, t_conv: float | None) -> float | None:
    """Mean |r - R| after convergence [m]; None if the run never converged."""
    if t_conv is None:
        return None
    return float(np.mean(np.abs(r[t >= t_conv] - radius)))


def phase_error(theta_1: np.ndarray, theta_2: np.ndarray, offset: float = math.pi) -> np.ndarray:
    """wrap(theta_1 - theta_2 - offset) [rad]; offset pi for two UAVs."""
    return wrap(np.asarray(theta_1) - np.asarray(theta_2) - offset)


def phase_convergence_time(t: np.ndarray, err: np.ndarray, fraction: float = 0.05) -> float | None:
    """First time after which |phase error| <= fraction * |initial phase error| [s]."""
    limit = fraction * abs(float(err[0]))
    above = np.nonzero(np.abs(err) > limit)[0]
    if above.size == 0:
        return float(t[0])
    last = int(above[-1])
    return None if last + 1 >= len(t) else float(t[last + 1])


def manoeuvre_errors(t: np.ndarray, r: np.ndarray, radius: float, times: list[float], before: float, after: float) -> dict[str, float]:
    """Max |r - R| in [at - before, at + after] for each manoeuvre time [m], keyed by the time."""
    out = {}
    for at in times:
        m = (t >= at - before) & (t <= at + after)
        out[f"{at:g}"] = float(np.max(np.abs(r[m] - radius))) if m.any() else math.nan
    return out


def continuity(age: np.ndarray, timeout: float) -> float:
    """Fraction of ticks on which guidance steered on a target state no older than `timeout`."""
    return float(np.mean(np.asarray(age) <= timeout + 1e-9))


def episodes(t: np.ndarray, flag: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) [s] of the stretches where `flag` is true."""
    f = np.concatenate([[False], np.asarray(flag, dtype=bool), [False]])
    starts = np.nonzero(~f[:-1] & f[1:])[0]
    ends = np.nonzero(f[:-1] & ~f[1:])[0]
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    return [(float(t[a]), float(t[b - 1]) + dt) for a, b in zip(starts, ends)]


@dataclass(frozen=True)
class RoleChange:
    tick: int  # decision tick on which the observability change happened
    t: float  # [s]
    new_master: int
    tau: float | None  # [s] until every UAV holds new_master; None if it never happened


def role_changes(tr: Trace, decision_every: int) -> list[RoleChange]:
    """Role changes implied by the UAVs' own observability, and how long until all agreed.

    The ideal Master is D(Phi) evaluated on the s values every UAV really had on each
    decision tick (with last-valid retention). For each change of it, tau_decision is the
    time from that tick to the first tick on which *every* UAV holds the new Master. Only
    defined for two UAVs (D's domain).
    """
    if len(tr.uav_ids) != 2:
        return []
    ticks = np.arange(0, len(tr.t), decision_every)
    s = tr.s_now
    ideal, valid, changes = 0, False, []
    prev = (0, 0)
    for k in ticks:
        cur = (int(s[0, k]), int(s[1, k]))
        d = decide((cur[0], prev[0], cur[1], prev[1]))
        prev = cur
        m = master_of(d, *tr.uav_ids)
        if m:
            valid = True
        elif not valid:
            m = bootstrap_master((u for u, s_u in zip(tr.uav_ids, cur) if s_u), ideal)  # as the agents do
        if not m:
            continue
        if ideal != 0 and m != ideal:
            changes.append((int(k), m))
        ideal = m
    out = []
    for n, (k0, m) in enumerate(changes):
        k_end = changes[n + 1][0] if n + 1 < len(changes) else len(tr.t)
        agree = np.nonzero(np.all(tr.master[:, k0:k_end] == m, axis=0))[0]
        tau = float(tr.t[k0 + agree[0]] - tr.t[k0]) if agree.size else None
        out.append(RoleChange(k0, float(tr.t[k0]), m, tau))
    return out


def summarize(sc: Scenario, tr: Trace) -> dict[str, Any]:
    """Every metric of SPEC sect. 4 for one run, as one JSON-ready dict."""
    R = sc.uavs[0].guidance.radius
    mp = sc.metrics
    dp = sc.decision
    times = [m.at for m in sc.target.manoeuvres]
    per_uav: dict[str, Any] = {}
    ranges, thetas = tr.range_and_los()
    for i, u in enumerate(tr.uav_ids):
        r = ranges[i]
        tc = convergence_time(tr.t, r, mp.band)
        occl = episodes(tr.t, ~tr.visible[i])
        after = tr.t >= (tc if tc is not None else tr.t[-1])
        per_uav[str(u)] = {
            "law": sc.uavs[i].guidance.law,
            "convergence_time_s": tc,
            "steady_state_error_m": steady_state_error(tr.t, r, R, tc),
            "final_range_m": float(r[-1]),
            "max_error_after_convergence_m": float(np.max(np.abs(r[after] - R))),
            "manoeuvre_error_m": manoeuvre_errors(tr.t, r, R, times, mp.window_before, mp.window_after),
            "continuity": continuity(tr.target_age[i], dp.obs_timeout),
            "occlusions": len(occl),
            "occlusion_episodes_s": [[round(a, 2), round(b, 2)] for a, b in occl],
            "max_speed_mps": float(np.nanmax(tr.speed[i])),
            "min_speed_mps": float(np.nanmin(tr.speed[i])),
            "max_abs_yaw_rate_dps": float(np.degrees(np.nanmax(np.abs(tr.yaw_rate[i])))),
            "counters": tr.counters.get(u, {}),
        }
    out: dict[str, Any] = {"scenario": sc.name, "duration_s": sc.duration, "seed": sc.seed, "uav": per_uav}
    if len(tr.uav_ids) == 2:
        err = phase_error(thetas[0], thetas[1])
        decision_every = max(1, round(dp.t_pub / sc.dt))
        changes = role_changes(tr, decision_every)
        taus = [c.tau for c in changes]
        both_occluded = ~tr.visible[0] & ~tr.visible[1]
        out.update({
            "phase_convergence_time_s": phase_convergence_time(tr.t, err, mp.phase_fraction),
            "initial_phase_error_deg": float(np.degrees(err[0])),
            "final_phase_error_deg": float(np.degrees(err[-1])),
            "role_changes": len(changes),
            "role_change_times_s": [round(c.t, 2) for c in changes],
            "tau_decision_s": [None if x is None else round(x, 4) for x in taus],
            "tau_bound_s": 2 * dp.t_pub + dp.dt_sync,
            "tau_within_bound": all(x is not None and x < 2 * dp.t_pub + dp.dt_sync for x in taus),
            "both_occluded_s": float(np.sum(both_occluded) * sc.dt),
            "tuples_received": int(sum(c.get("tuples_received", 0) for c in tr.counters.values())),
            "tuples_discarded": int(sum(c.get("tuples_discarded", 0) for c in tr.counters.values())),
            "decisions_invalid": int(sum(c.get("decisions_invalid", 0) for c in tr.counters.values())),
            "messages_offered_to_link": int(sum(c.get("link_offered", 0) for c in tr.counters.values())),
            "messages_dropped_by_link": int(sum(c.get("link_dropped", 0) for c in tr.counters.values())),
            "messages_delayed_by_link": int(sum(c.get("link_delayed", 0) for c in tr.counters.values())),
        })
    return out
