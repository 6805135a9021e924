"""Vectorised batch runner: N runs x n UAVs of one scenario advanced together, one numpy call per step.

The same pure functions as the agent process (agents/decision/priority.arbitrate,
agents/guidance.guidance_step, agents/estimation) and the world (simworld/vehicle.step_vehicle,
simworld/obstacles.line_of_sight, simworld/target.Target) applied to arrays of shape
(runs, UAVs). The tick follows standoff/runner.py exactly, on ideal links (a message sent on
tick k is handled on tick k + 1): a batch of one run without randomisation gives the
in-process run's metrics (tests/test_montecarlo.py).

What varies between runs: the UAVs' start positions (uniform in a disc of `start_jitter` m)
and headings (uniform within +-`heading_jitter` rad), the sensor noise and the gusts ([wind]),
drawn from generators per block of BLOCK runs seeded with (seed, block): a run is the same
whatever batch or worker it runs in. Link faults are not modelled here (the process runs
and `standoff faults` cover them).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from agents.decision.priority import INVALID, arbitrate, next_streak
from agents.decision.roles import settle_ticks
from agents.estimation import imm
from agents.guidance import orbits, phasing
from agents.estimation.update import fuse_share, own_update
from agents.estimation.wind import wind_measurement, wind_update
from agents.geometry import any_last, sum_last, wrap
from agents.guidance import GuidanceInput, guidance_step
from simworld.obstacles import line_of_sight
from simworld.target import Target
from simworld.vehicle import VehicleState, step_vehicle
from simworld.wind import Wind
from configs.scenario import Scenario
from standoff.metrics import spacing_error


@dataclass(frozen=True)
class Randomise:
    start_jitter: float = 100.0  # [m] radius of the disc each UAV's start is drawn from
    heading_jitter: float = math.pi  # [rad] start heading drawn within +- this of the configured one


@dataclass
class BatchTrace:
    """What the metrics need of N runs, in arrays (runs first)."""

    uav_ids: tuple[int, ...]
    t: np.ndarray  # (K,) [s]
    r: np.ndarray  # (N, n, K) float32 true range [m]
    spacing: np.ndarray  # (N, K) float32 phase-spacing error [rad]
    visible: np.ndarray  # (N, n, K) bool
    s_dec: np.ndarray  # (N, n, Kd) int8 s on decision ticks
    master: np.ndarray  # (N, n, K) int8 Master each UAV holds
    fresh: np.ndarray  # (N, n) ticks steered on a target state no older than obs_timeout
    est_err: np.ndarray  # (N, n) max |estimate - truth| [m]
    decision_every: int
    role_changes: np.ndarray  # (N, n) role changes counted by each UAV
    theta: np.ndarray | None = None  # (N, n, K) float32 true LOS angles [rad, world frame], if asked for (keep_theta)


def target_track(sc: Scenario) -> np.ndarray:
    """(K, 4) truth of the target at each tick: x, y [m], heading [rad], speed [m/s] (the world's own model)."""
    tg = Target(sc.target)
    out = np.zeros((sc.ticks, 4))
    for k in range(sc.ticks):
        s = tg.state
        out[k] = (s.x, s.y, s.heading, s.speed)
        tg.step(k * sc.dt, sc.dt)
    return out


BLOCK = 50  # runs per random stream: run r's draws depend only on (seed, r // BLOCK), not on how runs are batched


class BlockRandom:
    """Normal draws for runs [first, first + runs), one generator per block of BLOCK runs."""

    def __init__(self, seed: int, first: int, runs: int, source: int = 0xBA7C) -> None:
        if first % BLOCK:
            raise ValueError(f"a batch must start at a multiple of {BLOCK} runs, got {first}")
        starts = range(first, first + runs, BLOCK)
        self.parts = [(np.random.default_rng([seed, source, a // BLOCK]), min(BLOCK, first + runs - a)) for a in starts]

    def normal(self, *tail: int) -> np.ndarray:
        return np.concatenate([g.standard_normal((m, *tail)) for g, m in self.parts])

    def uniform(self, lo: float, hi: float, *tail: int) -> np.ndarray:
        return np.concatenate([g.uniform(lo, hi, (m, *tail)) for g, m in self.parts])


def check_batchable(sc: Scenario) -> None:
    """ValueError, naming why, for a scenario the vectorised runner cannot fly."""
    if len({u.guidance for u in sc.uavs}) != 1:
        raise ValueError("the batch runner flies one guidance law and gain set for every UAV")
    if sc.vehicle_model != "unicycle" or sc.autopilots:
        what = f"model = {sc.vehicle_model!r}" if sc.vehicle_model != "unicycle" else f"source = {sc.vehicle_source!r}"
        raise ValueError(f"{sc.source}: the batch runner flies the unicycle, vectorised; [vehicle] {what} "
                         "runs one scenario at a time (standoff sim, standoff launch)")


def run_batch(sc: Scenario, runs: int, seed: int, rnd: Randomise = Randomise(),
              progress: Callable[[int, int], None] | None = None, track: np.ndarray | None = None,
              first_run: int = 0, keep_theta: bool = False) -> BatchTrace:
    """Advance runs [first_run, first_run + runs) of `sc`, randomised, together; every UAV flies its configured law.

    track: the target's truth (K, 4) for every run (default: `target_track(sc)`), or (N, K, 4), one per run (the
    speed envelope flies one target speed a run)."""
    N, ids = runs, sc.uav_ids
    n, K, dt = len(ids), sc.ticks, sc.dt
    ids_a = np.array(ids)
    dp, fp = sc.decision, sc.target_filter
    g = sc.uavs[0].guidance
    check_batchable(sc)
    lim = g.limits
    rng = BlockRandom(seed, first_run, runs)
    tgt = target_track(sc) if track is None else np.asarray(track, dtype=float)
    if tgt.shape not in ((K, 4), (N, K, 4)):
        raise ValueError(f"track: shape {tgt.shape}, expected ({K}, 4) or ({N}, {K}, 4) (ticks of {sc.source}, runs)")
    per_run = tgt.ndim == 3

    # --- start states ---
    base = np.array([[u.x, u.y] for u in sc.uavs])
    ang, rad = rng.uniform(0, 2 * math.pi, n), rnd.start_jitter * np.sqrt(rng.uniform(0, 1, n))
    pos = base[None] + rad[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    hdg = wrap(np.array([u.heading for u in sc.uavs])[None] + rng.uniform(-1, 1, n) * rnd.heading_jitter)
    veh = VehicleState(pos, hdg, np.broadcast_to(np.array([u.speed for u in sc.uavs]), (N, n)).astype(float), np.zeros((N, n)))

    # --- sensor ---
    every = np.array([max(1, round(1.0 / (u.sensor.rate_hz * dt))) for u in sc.uavs])
    sig = np.array([[u.sensor.sigma_pos, u.sensor.sigma_pos, u.sensor.sigma_speed, u.sensor.sigma_heading] for u in sc.uavs])
    drop = [u.sensor.dropouts for u in sc.uavs]

    # --- decision state (per UAV; tuples are broadcast, so the received tuple of sender j is the same everywhere) ---
    pub_every = max(1, round(dp.t_pub / dt))
    last_obs = np.full((N, n), -np.inf)
    s_now = np.zeros((N, n), np.int64)
    s_prev = np.zeros((N, n), np.int64)
    streak = np.zeros((N, n), np.int64)
    master = np.zeros((N, n), np.int64)
    valid_made = np.zeros((N, n), bool)
    role_changes = np.zeros((N, n), np.int64)
    # newest tuple of each sender as received (t_send, s_now, streak..., pose) and when
    tup = {k: np.zeros((N, n)) for k in ("t", "s_now", "s_prev", "streak", "x", "y", "heading", "speed")}
    tup_has = np.zeros((N, n), bool)
    tup_rx = np.full((N, n), -np.inf)
    pending_tup: dict[str, np.ndarray] | None = None
    settle = settle_ticks(dp)  # decision ticks while a UAV's sensor settles (agents/decision/roles.py)

    # --- target knowledge ---
    filtered = fp.filtered
    own = np.full((N, n, 5), np.nan)  # raw: newest own measurement t, x, y, speed, heading
    shared = np.full((N, n, 5), np.nan)  # raw: newest share of each sender (receivers read every other sender's)
    pending_share: tuple[Any, ...] | None = None  # sent mask, what was sent (the track, or raw), when
    ftr = imm.empty((N, n), fp)  # each UAV's track (cv, ct or imm)
    f_t = np.full((N, n), -np.inf)  # time of the filter state (-inf: no track yet)
    last_own = np.full((N, n), -np.inf)
    last_shared = np.full((N, n), -np.inf)
    integral = np.zeros((N, n))
    mode_speed = np.full((N, n), np.nan)  # [m/s] the target speed that picks the orbits (orbits.smooth_speed)

    not_self = ~np.eye(n, dtype=bool)  # (n, n) receiver x sender
    nbr = np.ones((n, n), bool) & not_self
    if sc.graph is not None:
        nbr = np.array([[j in sc.graph[i] for j in ids] for i in ids]) & not_self
    delta = (ids_a[:, None] - ids_a[None, :]) * 2.0 * math.pi / n  # Delta_ij [rad]
    delta_run = np.broadcast_to(delta, (N, n, n))  # ... as each run's receivers fly it (the phasing bends it)
    phase_p = sc.phasing
    phase_every = max(1, round(phase_p.every / dt))
    bends = np.zeros((N, n, n))  # (run, receiver, slot) [rad] each receiver's pattern
    map_c = np.array([o.center for o in sc.obstacles], dtype=float).reshape(-1, 2)
    map_r = np.array([o.radius for o in sc.obstacles], dtype=float)
    approach = phasing.Approach.of(phase_p, map_c, map_r)  # as agents/agent.py
    holds = approach is not None and approach.holds()  # the shadow hold reads whether every peer is blind

    Kd = (K + pub_every - 1) // pub_every
    out = BatchTrace(ids, np.arange(K) * dt, np.zeros((N, n, K), np.float32), np.zeros((N, K), np.float32),
                     np.zeros((N, n, K), bool), np.zeros((N, n, Kd), np.int8), np.zeros((N, n, K), np.int8),
                     np.zeros((N, n), np.int64), np.zeros((N, n)), pub_every, np.zeros((N, n), np.int64))

    theta_all = np.zeros((N, n, K), np.float32)  # true LOS angles [rad], for the phase spacing
    eye = np.eye(n, dtype=bool)[None]
    est_err2 = np.zeros((N, n))
    tup_vx = tup_vy = np.zeros((N, n))
    meas_ok = np.zeros((N, n), bool)
    drop_ticks = np.array([[any(a <= k * dt < b for a, b in w) for w in drop] for k in range(K)]).reshape(K, 1, n)
    # --- wind (as simworld/world.py: steady + Dryden gusts; the pose as GPS, pitot and compass see it) ---
    wind = None
    if sc.wind.active:
        wind_rng = BlockRandom(seed, first_run, runs, source=0x5EED)  # its own streams: starts and noise stay as without wind
        wind = Wind((N, n), sc.wind, g.v_cruise, dt, lambda *tail: wind_rng.normal(n, *tail))
    compensate = wind is not None and g.wind_compensation
    w_est: np.ndarray | None = None
    for k in range(K):
        t = k * dt
        tk = tgt[:, k, None, :] if per_run else tgt[k]  # (N, 1, 4) or (4,): x, y [m], heading [rad], speed [m/s]
        p_t = tk[..., :2]
        visible = line_of_sight(veh.position, p_t, sc.obstacles)
        course, gspeed = veh.heading, veh.speed  # still air: the air values are the ground values
        if wind is not None:
            course, gspeed, _ = wind.ground_track(veh)
            if compensate:  # agents/agent.py: one estimator step per pose
                w_est = wind_update(w_est, wind_measurement(gspeed, course, veh.speed, veh.heading), dt, g.wind_tau)

        # 1. inbox: what was sent on tick k - 1 (ideal links)
        if pending_tup is not None:
            ok = np.abs(t - pending_tup["t"]) < dp.dt_sync
            for key in tup:
                tup[key] = np.where(ok, pending_tup[key], tup[key])
            tup_has |= ok
            tup_rx = np.where(ok, t, tup_rx)
            pending_tup = None
            tup_vx, tup_vy = tup["speed"] * np.cos(tup["heading"]), tup["speed"] * np.sin(tup["heading"])  # for dead reckoning
        if pending_share is not None:
            sent, sx, st = pending_share
            if filtered:
                for j in range(n):
                    recv = sent[:, j][:, None] & not_self[:, j][None, :]  # (N, n) receivers of sender j
                    if recv.any():  # the sender's whole track (mode-matched fusion, as the agents' shares)
                        theirs = imm.Track(*(np.broadcast_to(a[:, j, None], (N, n) + a.shape[2:]) for a in sx))
                        t2 = np.broadcast_to(st[:, j, None], f_t.shape)
                        ftr, f_t, used = fuse_share(ftr, f_t, last_own, theirs, t2, recv, fp)
                        last_shared = np.where(used, np.maximum(last_shared, st[:, j][:, None]), last_shared)
            else:
                shared = np.where(sent[..., None], sx, shared)
            pending_share = None

        # 2. own sensor
        sample = (k % every == 0)[None, :]
        sampled = bool(sample.any())
        if sampled:
            noise = rng.normal(n, 4) * sig
            meas_ok = sample & visible & ~drop_ticks[k]
            mx, my = p_t[..., 0] + noise[..., 0], p_t[..., 1] + noise[..., 1]
            ms = np.maximum(0.0, tk[..., 3] + noise[..., 2])
            mh = wrap(tk[..., 2] + noise[..., 3])
            last_obs = np.where(meas_ok, t, last_obs)
            if filtered:
                ftr, f_t, _ = own_update(ftr, f_t, meas_ok, t, np.stack([mx, my], -1), ms, mh, fp)
                last_own = np.where(meas_ok, t, last_own)
            else:
                own = np.where(meas_ok[..., None], np.stack([np.full((N, n), t), mx, my, ms, mh], -1), own)

        alive = tup_has & (t - tup_rx <= dp.peer_timeout)  # (N, n) sender heard recently (by every receiver)
        alive_rs = alive[:, None, :] & not_self[None]  # (N, receiver, sender)
        peer_sees = alive_rs & (tup["s_now"][:, None, :] == 1)  # (N, receiver, sender) heard, and seeing the target

        # 3. decision tick: s, arbitration on the time-aligned states of the previous decision tick, publish
        if k % pub_every == 0:
            aligned = (s_now, s_prev, streak)  # own state of the tick the peers' newest tuples were sent on
            j = k // pub_every  # decision ticks so far (every UAV starts at tick 0; links are ideal)
            s_new = (t - last_obs <= dp.obs_timeout).astype(np.int64)
            s_prev, s_now = (s_now if j >= settle else s_new), s_new  # no transition claimed while settling
            streak = next_streak(streak, s_now)
            out.s_dec[:, :, j] = s_now
            heard = alive_rs | eye
            any_peer = any_last(alive_rs)
            st_now = np.where(eye, aligned[0][:, :, None], tup["s_now"][:, None, :].astype(np.int64))
            st_prev = np.where(eye, aligned[1][:, :, None], tup["s_prev"][:, None, :].astype(np.int64))
            st_str = np.where(eye, aligned[2][:, :, None], tup["streak"][:, None, :].astype(np.int64))
            d = arbitrate(st_now, st_prev, st_str, ids_a, heard, master) if n > 1 else np.where(s_now == 1, ids_a[None], 0)
            d = np.where(any_peer | (n == 1), d, INVALID)
            if j <= settle and n > 1:  # the states arbitrated are of tick j - 1 (seq j): "not seeing" is no news yet
                d = np.where(any_last(heard & (st_now == 0)), INVALID, d)
            new = d > 0
            role_changes += new & (d != master) & (master != 0)
            master = np.where(new, d, master)
            valid_made |= new
            seers = (s_now == 1)[:, :, None] & eye | peer_sees
            boot = np.where(any_last(seers), ids_a[np.argmax(seers, -1)], master)
            master = np.where(~valid_made, boot, master)
            pending_tup = {"t": np.full((N, n), t), "s_now": s_now.astype(float), "s_prev": s_prev.astype(float),
                           "streak": streak.astype(float), "x": veh.position[..., 0].copy(), "y": veh.position[..., 1].copy(),
                           "heading": np.array(course, copy=True), "speed": np.array(gspeed, copy=True)}
        out.master[:, :, k] = master

        # 4. sharing (only what a UAV sees; the Slave stays quiet in single-observer mode)
        send = np.zeros((N, n), bool)
        if sampled:
            observable = t - last_obs <= dp.obs_timeout
            mode_dual = (s_now + sum_last(peer_sees)) >= 2
            peer_all = ~any_last(~(alive_rs | ~not_self[None])) & (n > 1)
            slave = (master != 0) & (master != ids_a[None])
            send = meas_ok & observable & (~slave | mode_dual | ~peer_all)
        if filtered:  # the tracks at t: what a share carries and what guidance steers on (no track: over 0 s)
            has = np.isfinite(f_t)
            at_t = imm.predict(ftr, np.where(has, np.maximum(t - f_t, 0.0), 0.0), fp)
        if send.any():
            if filtered:
                pending_share = (send, at_t, np.full((N, n), t))
            else:
                pending_share = (send, np.stack([np.full((N, n), t), mx, my, ms, mh], -1), np.zeros(0))

        # 5. the state guidance steers on
        if filtered:
            ex, _ = imm.combine(at_t)
            est_p, est_v = ex[..., :2], ex[..., 2:4]
            age = t - np.maximum(last_own, last_shared)
        else:
            est_p, est_v, age, has = _select_raw(own, shared, not_self, master, ids_a, t, dp.obs_timeout)
        out.fresh += age <= dp.obs_timeout + 1e-9
        err2 = (est_p[..., 0] - p_t[..., 0]) ** 2 + (est_p[..., 1] - p_t[..., 1]) ** 2
        est_err2 = np.maximum(est_err2, np.where(has, err2, 0.0))

        # 6. guidance on the peers' dead-reckoned tuple positions
        age_tup = t - tup["t"]
        xj = tup["x"] + tup_vx * age_tup  # = agents.geometry.dead_reckon
        yj = tup["y"] + tup_vy * age_tup
        th_peer = np.arctan2(est_p[..., 1][:, :, None] - yj[:, None, :], est_p[..., 0][:, :, None] - xj[:, None, :])
        adj = (alive_rs & nbr[None]).astype(float)
        if phase_p.active and k % phase_every == 0:  # agents/agent.py _choose_phasing, every receiver at once
            own_th = np.arctan2(est_p[..., 1] - veh.position[..., 1], est_p[..., 0] - veh.position[..., 0])
            theta_rs = np.where(eye, own_th[:, :, None], th_peer)
            chosen = phasing.choose(est_p, est_v, theta_rs, alive_rs | eye, bends, g.radius,
                                    g.direction * g.v_cruise / g.radius, map_c, map_r, phase_p)
            bends = np.where(has[..., None], chosen, bends)
            # receiver i flies Delta_ij = (i - j) 2 pi / n + b(i)_i - b(i)_j with its own pattern b(i)
            own_b = np.diagonal(bends, axis1=1, axis2=2)  # (N, n): b(i)_i
            delta_run = delta[None] + own_b[:, :, None] - bends
        mode_speed = np.where(has, orbits.smooth_speed(mode_speed, np.hypot(est_v[..., 0], est_v[..., 1]), dt), mode_speed)
        gi = GuidanceInput(veh.position, course, gspeed, np.where(has[..., None], est_p, 0.0),
                           np.where(has[..., None], est_v, 0.0), th_peer, adj, delta_run, integral,
                           *((w_est, veh.heading, veh.speed) if compensate else (None, None, None)), approach,
                           peers_blind=any_last(alive_rs) & ~any_last(peer_sees) if holds else None,
                           mode_speed=np.where(has, mode_speed, 0.0))
        go = guidance_step(gi, g, dt)
        v_cmd = np.where(has, go.speed_cmd, g.v_cruise)
        w_cmd = np.where(has, go.yaw_rate_cmd, g.direction * g.v_cruise / g.radius)
        integral = np.where(has, go.integral, integral)

        # 7. record, then the world integrates tick k
        rel = veh.position - p_t
        out.r[:, :, k] = np.hypot(rel[..., 0], rel[..., 1])
        out.visible[:, :, k] = visible
        theta_all[:, :, k] = np.arctan2(-rel[..., 1], -rel[..., 0])
        veh = step_vehicle(veh, v_cmd, w_cmd, lim, dt, None if wind is None else wind.step(veh.heading))
        if progress is not None and (k % 200 == 0 or k == K - 1):
            progress(k + 1, K)
    if n > 1:  # metrics.spacing_error over all runs at once
        out.spacing = spacing_error(theta_all.astype(float), ids).astype(np.float32)
    out.est_err = np.sqrt(est_err2)
    out.theta = theta_all if keep_theta else None
    out.role_changes = role_changes
    return out


def _select_raw(own: np.ndarray, shared: np.ndarray, not_self: np.ndarray, master: np.ndarray, ids: np.ndarray,
                t: float, fresh: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """TargetStore.select over (N, n): own if fresh, else the freshest share (the Master's on a tie), else the newest predicted."""
    N, n = own.shape[:2]
    best = np.full((N, n, 5), np.nan)
    best_t = np.full((N, n), -np.inf)
    for j in range(n):  # senders, in id order; a later sender wins a tie only if it is the Master
        sj_t = shared[:, j, 0]
        cand = np.where(np.isfinite(sj_t), sj_t, -np.inf)[:, None] * np.ones((1, n))
        better = not_self[None, :, j] & ((cand > best_t) | ((cand == best_t) & (master == ids[j]) & np.isfinite(cand)))
        best_t = np.where(better, cand, best_t)
        best = np.where(better[..., None], shared[:, j][:, None, :], best)
    own_t = np.where(np.isfinite(own[..., 0]), own[..., 0], -np.inf)
    use_own = t - own_t <= fresh
    use_sh = ~use_own & (t - best_t <= fresh)
    newest_own = own_t >= best_t
    pick = np.where((use_own | (~use_sh & newest_own))[..., None], own, best)
    has = np.isfinite(own_t) | np.isfinite(best_t)
    pick = np.where(has[..., None], pick, 0.0)
    dtp = np.where(has, t - pick[..., 0], 0.0)
    vel = np.stack([pick[..., 3] * np.cos(pick[..., 4]), pick[..., 3] * np.sin(pick[..., 4])], -1)
    p = pick[..., 1:3] + vel * dtp[..., None]
    age = np.where(has, dtp, np.inf)
    return p, vel, age, has
