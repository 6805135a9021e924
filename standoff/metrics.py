"""The metrics of SPEC sect. 4, defined once; reports, tests and benchmarks all call these.

All take plain arrays (time [s], ranges [m], angles [rad]) so they apply equally to an
in-process trace and to a trace rebuilt from a recording.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.decision.priority import arbitrate, next_streak
from agents.decision.roles import settle_ticks
from agents.geometry import wrap
from protocol.messages import EVENT_DIED
from configs.scenario import Scenario
from standoff.trace import Trace


APPROACH_BAND = 5.0  # [m] SPEC's approach time: |r - R| within this for the rest of the run


def _settled_from(t: np.ndarray, deviation: np.ndarray, band: float) -> float | None:
    """First time after which |deviation| <= band for the rest of the run [s]; None if it ends outside."""
    outside = np.nonzero(np.abs(deviation) > band)[0]
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    return None if last + 1 >= len(t) else float(t[last + 1])


def convergence_time(t: np.ndarray, r: np.ndarray, band: float = 2.0) -> float | None:
    """First time after which |r - r_final| <= band for the rest of the run [s]; None if never."""
    return _settled_from(t, r - r[-1], band)


def approach_time(t: np.ndarray, r: np.ndarray, radius: float, band: float = APPROACH_BAND) -> float | None:
    """SPEC's approach time: first time after which |r - R| <= band for the rest of the run [s]; None if the run
    ends outside it (a short cut, or a UAV that never got to its circle). Unlike the convergence time it is
    measured against R, so a UAV that settles anywhere else has not arrived."""
    return _settled_from(t, r - radius, band)


def steady_state_error(t: np.ndarray, r: np.ndarray, radius: float, t_conv: float | None) -> float | None:
    """Mean |r - R| after convergence [m]; None if the run never converged."""
    if t_conv is None:
        return None
    return float(np.mean(np.abs(r[t >= t_conv] - radius)))


def phase_error(theta_1: np.ndarray, theta_2: np.ndarray, offset: float = math.pi) -> np.ndarray:
    """wrap(theta_1 - theta_2 - offset) [rad]; offset pi for two UAVs."""
    return wrap(np.asarray(theta_1) - np.asarray(theta_2) - offset)


def spacing_error(thetas: np.ndarray, ids: tuple[int, ...]) -> np.ndarray:
    """Phase-spacing error of a formation [rad] per tick: of all pairs i < j, the wrapped
    wrap(theta_i - theta_j - Delta_ij), Delta_ij = (i - j) 2 pi / n, largest in magnitude.
    thetas: (..., n, T) LOS angles in the order of `ids` (any leading run dimensions) -> (..., T).
    For two UAVs it is phase_error."""
    n = len(ids)
    errs = np.array([phase_error(thetas[..., a, :], thetas[..., b, :], (ids[a] - ids[b]) * 2.0 * math.pi / n)
                     for a in range(n) for b in range(a + 1, n)])
    pick = np.argmax(np.abs(errs), axis=0)
    return np.take_along_axis(errs, pick[None], axis=0)[0]


def phase_convergence_time(t: np.ndarray, err: np.ndarray, fraction: float = 0.05) -> float | None:
    """First time after which |phase error| <= fraction * |initial phase error| [s]."""
    return band_convergence_time(t, err, fraction * abs(float(err[0])))


def band_convergence_time(t: np.ndarray, err: np.ndarray, band: float) -> float | None:
    """First time after which |err| <= band for the rest of the run [s]; None if never."""
    above = np.nonzero(np.abs(err) > band)[0]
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


def window_errors(t: np.ndarray, r: np.ndarray, radius: float, windows: tuple[tuple[float, float], ...]) -> dict[str, float]:
    """Max |r - R| [m] in each [start, end] window, keyed "start-end"."""
    out = {}
    for a, b in windows:
        m = (t >= a) & (t <= b)
        out[f"{a:g}-{b:g}"] = float(np.max(np.abs(r[m] - radius))) if m.any() else math.nan
    return out


def estimate_errors(tr: Trace) -> np.ndarray:
    """|estimate - true target position| [m] per UAV and tick (n, K); nan where no estimate."""
    if tr.estimate is None:
        return np.full(tr.visible.shape, np.nan)
    return np.hypot(tr.estimate[..., 0] - tr.target[None, :, 0], tr.estimate[..., 1] - tr.target[None, :, 1])


def blind_tracking(tr: Trace, r: np.ndarray, est: np.ndarray, radius: float, after: float) -> list[dict[str, Any]]:
    """For each stretch where *no* UAV sees the target: its span, the worst true range error of
    any UAV from its start to `after` s past its end, the worst estimate error over the stretch,
    and the estimate error when the first LOS clears (re-acquisition).
    r: (n, K) true ranges [m]; est: (n, K) estimate errors [m] (estimate_errors)."""
    out = []
    for a, b in episodes(tr.t, np.all(~tr.visible, axis=0)):
        m = (tr.t >= a) & (tr.t < b)
        w = (tr.t >= a) & (tr.t <= b + after)
        k_end = min(int(np.searchsorted(tr.t, b)), len(tr.t) - 1)
        out.append({"span_s": [round(a, 2), round(b, 2)],
                    "max_range_error_m": float(np.max(np.abs(r[:, w] - radius))),
                    "max_estimate_error_m": _nanmax(est[:, m]),
                    "estimate_error_at_reacquisition_m": _nanmax(est[:, k_end])})
    return out


def _spread_ms(x: np.ndarray) -> dict[str, float | None]:
    """p50 / p99 / max of a series of times [s], in ms (None where it has no finite value)."""
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(x, [50, 99])
    return {"p50": round(1e3 * float(p50), 3), "p99": round(1e3 * float(p99), 3), "max": round(1e3 * float(np.max(x)), 3)}


NEVER_AGE = 1e8  # [s] ages at or above this mean "never received" (the wire's 1e9)


def timing_health(tr: Trace, i: int, obs_timeout: float) -> dict[str, Any]:
    """Timing health of UAV index i (SPEC sect. 5): loop period, input ages at use, deadline misses, clock offset.

    The sensor's age counts while the UAV observes (age <= obs_timeout: an occlusion or a dropout is not latency);
    the peer tuple's where one is heard. Lockstep gives the exact simulated values (period = dt)."""
    tm = tr.timing
    if not tm or np.all(np.isnan(tm["period"][i])):
        return {}
    sensor = tm["sensor_age"][i]
    sensor = np.where(sensor <= obs_timeout + 1e-9, sensor, np.nan)
    tup = tm["tuple_age"][i]
    off = tm["clock_offset"][i]
    return {
        "period_ms": _spread_ms(tm["period"][i][1:]),  # the first step has no period of its own
        "pose_age_ms": _spread_ms(tm["pose_age"][i]),
        "sensor_age_ms": _spread_ms(sensor),
        "tuple_age_ms": _spread_ms(np.where(tup < NEVER_AGE, tup, np.nan)),
        "deadline_misses": int(tr.counters.get(tr.uav_ids[i], {}).get("deadline_misses", 0)),
        "clock_offset_ms": None if not np.any(np.isfinite(off)) else round(1e3 * float(np.nanmedian(off)), 3),
    }


@dataclass(frozen=True)
class RoleChange:
    tick: int  # decision tick on which the observability change happened
    t: float  # [s]
    new_master: int
    tau: float | None  # [s] until every UAV holds new_master; None if it never happened


def _filter_of(sc: Scenario, tr: Trace) -> str:
    """The target filter the agents ran: a covariance in their statuses means a filter, whatever the
    config says (a recording embeds the config file, not a --filter given to the agents)."""
    if tr.sigma is not None and np.any(np.nan_to_num(tr.sigma) > 0.0):
        return sc.target_filter.model if sc.target_filter.filtered else "cv"
    return "raw"


def _nanmax(x: np.ndarray) -> float:
    """The largest finite value; nan where there is none (no agent had an estimate: nothing to say)."""
    return float(np.nanmax(x)) if np.any(np.isfinite(x)) else math.nan


def _nanmean(x: np.ndarray) -> float | None:
    return float(np.nanmean(x)) if np.any(np.isfinite(x)) else None


def _nanmax(x: np.ndarray) -> float | None:
    return float(np.nanmax(x)) if np.any(np.isfinite(x)) else None


def ideal_masters(s: np.ndarray, ids: tuple[int, ...], settle: int) -> np.ndarray:
    """The Master the priority rule names from the true s values, with last-valid retention.

    s: (..., n, K) each UAV's s on K decision ticks (any leading run dimensions); returns
    (..., K) the ideal Master after each tick (0 before any), bootstrapping like the agents.
    """
    lead, (n, K) = s.shape[:-2], s.shape[-2:]
    ids_a = np.asarray(ids, dtype=np.int64)
    ideal = np.zeros(lead, dtype=np.int64)
    valid = np.zeros(lead, dtype=bool)
    prev = np.zeros(lead + (n,), dtype=np.int64)
    streak = np.zeros(lead + (n,), dtype=np.int64)
    heard = np.ones(n, dtype=bool)
    out = np.zeros(lead + (K,), dtype=np.int64)
    for k in range(K):
        cur = s[..., k].astype(np.int64)
        streak = next_streak(streak, cur)
        settling = k < settle  # as the agents: while the sensors settle no transition is claimed, and "not seeing"
        d = arbitrate(cur, cur if settling else prev, streak, ids_a, heard, ideal) if n > 1 else np.full(lead, -1)
        unknown = np.any(cur == 0, axis=-1) & settling  # is no news: nothing is decided, nor bootstrapped, on it
        d = np.where(unknown, -1, d)
        prev = cur
        m = np.where(d > 0, d, 0)
        valid |= m > 0
        sees = cur == 1
        boot = np.where(np.any(sees, axis=-1), ids_a[np.argmax(sees, axis=-1)], ideal)  # bootstrap_master: lowest id seeing
        m = np.where(m > 0, m, np.where(valid | unknown, 0, boot))
        ideal = np.where(m > 0, m, ideal)
        out[..., k] = ideal
    return out


def changes_of(t: np.ndarray, ticks: np.ndarray, ideal: np.ndarray, master: np.ndarray) -> list[RoleChange]:
    """Role changes of one run from its ideal Master per decision tick, with tau to agreement.

    t (K,) [s]; ticks (Kd,) the decision ticks; ideal (Kd,); master (n, K) what each UAV held.
    """
    prev = np.concatenate([[0], ideal[:-1]])
    at = np.nonzero((ideal != prev) & (prev != 0))[0]
    out = []
    for n, a in enumerate(at):
        k0, m = int(ticks[a]), int(ideal[a])
        k_end = int(ticks[at[n + 1]]) if n + 1 < len(at) else len(t)
        agree = np.nonzero(np.all(master[:, k0:k_end] == m, axis=0))[0]
        tau = float(t[k0 + agree[0]] - t[k0]) if agree.size else None
        out.append(RoleChange(k0, float(t[k0]), m, tau))
    return out


def role_changes(tr: Trace, decision_every: int, settle: int) -> list[RoleChange]:
    """Role changes implied by the UAVs' own observability, and how long until all agreed.

    The ideal Master is the priority rule (D(Phi) for two UAVs) evaluated on the s values
    every UAV really had on each decision tick, with last-valid retention. For each change
    of it, tau_decision is the time from that tick to the first tick on which *every* UAV
    holds the new Master.
    """
    ticks = np.arange(0, len(tr.t), decision_every)
    return changes_of(tr.t, ticks, ideal_masters(tr.s_now[:, ticks], tr.uav_ids, settle), tr.master)


def wind_figures(tr: Trace, i: int, settle: float = 60.0) -> dict[str, float | None]:
    """The wind UAV i flew in and how well its agent knew it: the estimate's error after `settle` [s]
    (its filter's start-up) as RMS and max [m/s]; None where the agent made no estimate or the run ended before."""
    w = tr.uav_wind[i]  # type: ignore[index]
    speed = np.hypot(w[:, 0], w[:, 1])
    out: dict[str, float | None] = {"mean_speed_mps": float(np.mean(speed)), "max_speed_mps": float(np.max(speed)),
                                    "estimate_error_rms_mps": None, "estimate_error_max_mps": None}
    est = tr.wind_estimate[i] if tr.wind_estimate is not None else None
    late = tr.t >= settle
    if est is not None and np.any(est) and np.any(late):
        err = np.hypot(*(est[late] - w[late]).T)
        out["estimate_error_rms_mps"] = float(np.sqrt(np.mean(err**2)))
        out["estimate_error_max_mps"] = float(np.max(err))
    return out


def summarize(sc: Scenario, tr: Trace) -> dict[str, Any]:
    """Every metric of SPEC sect. 4 for one run, as one JSON-ready dict."""
    R = sc.uavs[0].guidance.radius
    mp = sc.metrics
    dp = sc.decision
    times = [m.at for m in sc.target.manoeuvres]
    per_uav: dict[str, Any] = {}
    ranges, thetas = tr.range_and_los()
    est_err = estimate_errors(tr)
    for i, u in enumerate(tr.uav_ids):
        r = ranges[i]
        tc = convergence_time(tr.t, r, mp.band)
        ta = approach_time(tr.t, r, R)
        occl = episodes(tr.t, ~tr.visible[i])
        after = tr.t >= (tc if tc is not None else tr.t[-1])
        per_uav[str(u)] = {
            "law": sc.uavs[i].guidance.law,
            "approach_time_s": ta,
            "convergence_time_s": tc,
            "steady_state_error_m": steady_state_error(tr.t, r, R, tc),
            "final_range_m": float(r[-1]),
            "max_error_after_convergence_m": float(np.max(np.abs(r[after] - R))),
            "manoeuvre_error_m": manoeuvre_errors(tr.t, r, R, times, mp.window_before, mp.window_after),
            "window_error_m": window_errors(tr.t, r, R, mp.windows),
            "estimate_error_mean_m": _nanmean(est_err[i]),
            "estimate_error_max_m": _nanmax(est_err[i]),
            "continuity": continuity(tr.target_age[i], dp.obs_timeout),
            "occlusions": len(occl),
            "occlusion_episodes_s": [[round(a, 2), round(b, 2)] for a, b in occl],
            "max_speed_mps": float(np.nanmax(tr.speed[i])),
            "min_speed_mps": float(np.nanmin(tr.speed[i])),
            "max_abs_yaw_rate_dps": float(np.degrees(np.nanmax(np.abs(tr.yaw_rate[i])))),
            "counters": tr.counters.get(u, {}),
            "timing": timing_health(tr, i, dp.obs_timeout),
        }
        if tr.uav_wind is not None and np.any(tr.uav_wind[i]):
            per_uav[str(u)]["wind"] = wind_figures(tr, i)
    out: dict[str, Any] = {"scenario": sc.name, "duration_s": sc.duration, "seed": sc.seed, "clock": tr.clock,
                           "target_filter": _filter_of(sc, tr), "phasing": sc.phasing.mode,
                           **({"overrides": sc.overrides.args()} if sc.overrides.args() else {}),  # the command line's changes
                           "uav": per_uav,
                           "blind_tracking": blind_tracking(tr, ranges, est_err, R, mp.reacquire_after),
                           "process_deaths": sum(1 for e in tr.events if e.what == EVENT_DIED),
                           "process_events": [{"t_s": round(e.t, 2), "process": e.process, "what": e.what, "detail": e.detail}
                                              for e in tr.events],
                           # payloads the recorder refused ("key: reason" -> count): what they said is missing above
                           "rejected_payloads": dict(tr.rejected)}
    if len(tr.uav_ids) >= 2:
        err = spacing_error(thetas, tr.uav_ids)
        decision_every = max(1, round(dp.t_pub / sc.dt))
        changes = role_changes(tr, decision_every, settle_ticks(dp))
        taus = [c.tau for c in changes]
        both_occluded = np.all(~tr.visible, axis=0)  # every UAV at once
        band = math.radians(mp.phase_band_deg)
        t_band = band_convergence_time(tr.t, err, band)
        out.update({
            "phase_convergence_time_s": phase_convergence_time(tr.t, err, mp.phase_fraction),
            "spacing_converged_s": t_band,
            "mean_spacing_error_after_deg": None if t_band is None else float(np.degrees(np.mean(np.abs(err[tr.t >= t_band])))),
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
