"""Occlusion-aware phasing: bend the formation's 2 pi / n spacing so that some UAV keeps the target in sight.

The paper's formation holds theta_i - theta_j = Delta_ij = (i - j) 2 pi / n and circles the
target, so its pattern of slots sweeps round at Omega = direction v / R. Where the obstacles
around the target block opposite phases at once, every UAV goes blind together. An agent that knows the obstacles (the
scenario's map) can predict, for its target estimate, which phases will be blocked over the
next `horizon` seconds, and pick among patterns that move one UAV's slot by up to `max_bend`
(never closer than `min_separation` to any other slot) the one with the least predicted
all-blocked time; the paper's pattern wins ties, and the current one is kept unless another
saves `hysteresis` seconds. The pattern is a set of bends b (n,) [rad]: slot_j = phi +
(j - 1) 2 pi / n + b_j, i.e. Delta_ij = (i - j) 2 pi / n + b_i - b_j.

Every agent evaluates the rule itself, on its own estimate and the phases it hears, at the
same instants (multiples of `every`), so agreeing inputs give the same pattern without a
message for it.

On the way in, before the formation exists (S3 from random starts: 1.2 s a run of all-blocked
time on average, p95 9.7 s, all in the first minute), `Approach` moves a UAV out of the
obstacles' shadows (`shadow_push`), lets the consensus spread the UAVs before the circle, and
holds back a UAV that would enter a shadow while every peer is blind (`shadow_hold`).

Pure functions over numpy arrays, leading dims broadcast (the batch runner calls them on runs x UAVs).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from agents.geometry import Array, clamp, discs_block, stack_last, wrap

PHASINGS = ("paper", "occlusion_aware")


@dataclass(frozen=True)
class PhasingParams:
    """[formation] phasing and its limits."""

    mode: str = "paper"  # "paper": Delta_ij = (i - j) 2 pi / n always; "occlusion_aware": this module
    max_bend_deg: float = 60.0  # [deg] how far one UAV's slot may move from the 2 pi / n pattern
    bend_step_deg: float = 15.0  # [deg] the grid of bends tried
    min_separation_deg: float = 90.0  # [deg] no two slots closer than this
    horizon: float = 30.0  # [s] look-ahead of the blocked-phase prediction
    sample: float = 1.0  # [s] its time step
    every: float = 1.0  # [s] how often the pattern is chosen again
    hysteresis: float = 2.0  # [s] of predicted all-blocked time another pattern must save to replace the current one
    approach_push: float = 8.0  # [m/s] on the way in, how fast a UAV is moved out of an obstacle's shadow (0: not)
    approach_push_range: float = 250.0  # [m] beyond this range from the target the push grows with range (the same
    #   angular rate, approach_push / approach_push_range), up to 3 times approach_push
    approach_margin: float = 10.0  # [m] added to the obstacles' radii for it
    approach_consensus: bool = True  # the phase consensus spreads the UAVs from the start of the approach
    shadow_hold: float = 24.0  # [m/s] while every peer is blind, a UAV about to enter a shadow is slowed by this (0: not)
    shadow_hold_band_deg: float = 15.0  # [deg] ... from this far before the shadow's entry edge (full at the edge)
    shadow_queue_band_deg: float = 60.0  # [deg] a UAV this far or nearer before a shadow's entry edge is held as well
    #   while a peer ahead of it is about to enter that shadow (within this band) or is in it: they cross one at a time

    @property
    def active(self) -> bool:
        return self.mode == "occlusion_aware"


@lru_cache(maxsize=64)
def candidates(n: int, max_bend_deg: float, step_deg: float, min_sep_deg: float) -> np.ndarray:
    """Bend patterns (C, n) [rad]: the paper's (all 0) first, then one UAV's slot moved by +-step..max_bend,
    keeping every pair of slots at least min_separation apart (so no pattern asks for less)."""
    base = np.arange(n) * 2.0 * math.pi / n
    out = [np.zeros(n)]
    k_max = int(math.floor(max_bend_deg / step_deg + 1e-9))
    for j in range(n):
        for k in range(1, k_max + 1):
            for sign in (1.0, -1.0):
                b = np.zeros(n)
                b[j] = sign * math.radians(k * step_deg)
                if n < 2 or min_separation(base + b) >= math.radians(min_sep_deg) - 1e-9:
                    out.append(b)
    return np.array(out)


def min_separation(slots: Array) -> Array:
    """Smallest circular distance [rad] between any two slots (..., n)."""
    s = np.asarray(slots, dtype=float)
    d = np.abs(np.mod(s[..., :, None] - s[..., None, :] + math.pi, 2.0 * math.pi) - math.pi)
    n = s.shape[-1]
    d = d + np.eye(n) * 10.0  # not against itself
    return d.min(axis=(-1, -2))


def blocked(target: Array, theta: Array, radius: float, centers: Array, radii: Array) -> Array:
    """True where a UAV on the circle of `radius` [m] about `target` (..., 2) at LOS angle theta (...)
    [rad, from the UAV to the target] has its line of sight crossed by an obstacle disc (the world's test)."""
    t = np.asarray(target, dtype=float)
    th = np.asarray(theta, dtype=float)
    uav = t - radius * stack_last(np.cos(th), np.sin(th))
    return discs_block(uav, np.broadcast_to(t, uav.shape), centers, radii)


def formation_phase(theta: Array, known: Array, bends: Array) -> Array:
    """phi (...) [rad]: where the pattern's reference slot is now, the mean over the UAVs whose LOS angle is
    known (..., n) of theta_j - (j - 1) 2 pi / n - (b_j - mean b). The mean is taken of the differences to the
    first known UAV, each wrapped, so UAVs far from their slots (before the spacing has converged) do not
    cancel out as a circular mean of the raw angles would."""
    n = theta.shape[-1]
    centred = bends - bends.mean(-1, keepdims=True)
    ref = theta - np.arange(n) * 2.0 * math.pi / n - centred
    first = np.take_along_axis(ref, np.argmax(known, -1)[..., None], -1)  # (..., 1)
    d = np.mod(ref - first + math.pi, 2.0 * math.pi) - math.pi
    w = known.astype(float)
    return first[..., 0] + (w * d).sum(-1) / np.maximum(w.sum(-1), 1.0)


def all_blocked_time(target: Array, velocity: Array, phi: Array, bends: Array, radius: float, omega: float,
                     centers: Array, radii: Array, p: PhasingParams) -> Array:
    """Predicted seconds in the horizon with every slot blocked, for patterns bends (..., C, n):
    the target moves on at its velocity, the pattern turns at omega [rad/s] from phi."""
    n = bends.shape[-1]
    tau = np.arange(0.0, p.horizon + 1e-9, p.sample)  # (T,)
    centred = bends - bends.mean(-1, keepdims=True)
    slots = (phi[..., None, None, None] + np.arange(n) * 2.0 * math.pi / n + centred[..., None, :]
             + omega * tau[:, None])  # (..., C, T, n)
    where = target[..., None, None, None, :] + velocity[..., None, None, None, :] * tau[:, None, None]  # (..., 1, T, 1, 2)
    hid = blocked(where, slots, radius, centers, radii)  # (..., C, T, n)
    return np.all(hid, axis=-1).sum(-1) * p.sample


def choose(target: Array, velocity: Array, theta: Array, known: Array, current: Array, radius: float, omega: float,
           centers: Array, radii: Array, p: PhasingParams) -> Array:
    """The bends (..., n) [rad] to fly: the candidate with the least predicted all-blocked time, the
    current pattern unless another saves `hysteresis` s, the paper's pattern on a tie with it.

    target, velocity (..., 2) [m, m/s]: the estimate; theta (..., n) [rad] each UAV's LOS angle as this
    agent knows it (its own, its peers' dead-reckoned), known (..., n) which of them it knows;
    current (..., n) the bends flown now."""
    n = theta.shape[-1]
    cand = candidates(n, p.max_bend_deg, p.bend_step_deg, p.min_separation_deg)  # (C, n)
    phi = formation_phase(theta, known, current)
    lead = phi.shape
    pats = np.concatenate([np.broadcast_to(cand, lead + cand.shape), current[..., None, :]], -2)  # current last
    cost = all_blocked_time(target, velocity, phi, pats, radius, omega, centers, radii, p)  # (..., C + 1)
    best = np.argmin(cost[..., :-1], axis=-1)  # first minimum: the paper's pattern on a tie
    best_cost = np.take_along_axis(cost[..., :-1], best[..., None], -1)[..., 0]
    keep = cost[..., -1] - best_cost < p.hysteresis  # never with hysteresis 0: current is a candidate, so >= best
    return np.where(keep[..., None], current, cand[best])


@dataclass(frozen=True)
class Approach:
    """The occlusion-aware approach, as guidance_step flies it: the map (obstacle discs), how hard a UAV on its
    way in is pushed out of their shadows, and whether the consensus spreads the UAVs before the circle."""

    centers: Array  # (k, 2) [m, world frame]
    radii: Array  # (k,) [m]
    push: float  # [m/s] tangential speed that moves an approaching UAV out of a shadow (0: none)
    push_range: float  # [m] beyond this range the push keeps its angular rate (grows with range), up to 3 times
    margin: float  # [m] added to every radius (the shadow's edge is not a safe place to sit)
    consensus: bool  # the phase consensus acts from the start of the approach, not only near the circle
    hold: float = 0.0  # [m/s] slow-down before a shadow's entry edge while every peer is blind (0: none)
    hold_band: float = 0.0  # [rad] how far before the edge the slow-down starts
    queue_band: float = 0.0  # [rad] ... and, this far before it, while a peer ahead enters or is in the shadow (0: not)

    @classmethod
    def of(cls, p: PhasingParams, centers: Array, radii: Array) -> "Approach | None":
        """What `p` asks for (None for the paper's phasing): the same in the agents and the batch runner."""
        if not p.active:
            return None
        return cls(centers, radii, p.approach_push, p.approach_push_range, p.approach_margin, p.approach_consensus,
                   p.shadow_hold, math.radians(p.shadow_hold_band_deg), math.radians(p.shadow_queue_band_deg))

    def pushes(self) -> bool:
        """Whether there is a shadow push to compute (a push speed and at least one obstacle)."""
        return self.push > 0.0 and len(self.radii) > 0

    def holds(self) -> bool:
        """Whether there is a shadow hold to compute (a hold speed, a band and at least one obstacle)."""
        return self.hold > 0.0 and self.hold_band > 0.0 and len(self.radii) > 0

    def queues(self) -> bool:
        """Whether there is a shadow queue to compute (a hold speed, a queue band and at least one obstacle)."""
        return self.hold > 0.0 and self.queue_band > 0.0 and len(self.radii) > 0


@dataclass(frozen=True)
class Shadows:
    """Where a UAV is against every obstacle's shadow, the wedge of bearings seen from the target that the disc
    (radius + margin) hides. shadow_push and shadow_hold read the same one (guidance_step computes it once)."""

    d: Array  # (..., k) [rad] the UAV's bearing from the target, from the wedge's centre line
    half: Array  # (..., k) [rad] the wedge's half-width
    centre: Array  # (..., k) [rad] the wedge's centre line: the obstacle's bearing from the target
    beyond: Array  # (..., k) [-] how far past the obstacle: 0 in front of it, ramping to 1 over 50 m behind it
    r: Array  # (...) [m] the UAV's range from the target

    @classmethod
    def of(cls, rel: Array, target: Array, sh: Approach) -> "Shadows":
        """For a UAV at rel (..., 2) [m, from the target estimate `target` (..., 2)]."""
        o = sh.centers - target[..., None, :]  # (..., k, 2) obstacles from the target
        dist = np.hypot(o[..., 0], o[..., 1])
        half = np.arcsin(clamp((sh.radii + sh.margin) / np.maximum(dist, 1e-9), 0.0, 1.0))
        beta = np.arctan2(rel[..., 1], rel[..., 0])[..., None]  # (..., 1) bearing of the UAV from the target
        r = np.hypot(rel[..., 0], rel[..., 1])
        beyond = clamp((r[..., None] - dist - sh.radii) / 50.0, 0.0, 1.0)
        centre = np.arctan2(o[..., 1], o[..., 0])
        return cls(wrap(beta - centre), half, centre, beyond, r)


def short_of_entry(d: Array, half: Array, direction: int) -> Array:
    """[rad] > 0: how far a bearing d from a wedge's centre line (as `Shadows.d`) is short of the edge a UAV
    circling in `direction` (+1 CCW) enters the wedge of half-width `half` by; in [-2 half, 0] inside it; below, past it."""
    return -direction * d - half


def shadow_push(rel: Array, target: Array, sh: Approach, at: Shadows | None = None) -> Array:
    """Tangential speed [m/s] (...), positive towards increasing bearing from the target, that moves a UAV at
    rel (..., 2) [m, from the target estimate `target` (..., 2)] out of every obstacle's shadow (`Shadows`, given
    as `at` or computed), towards the shadow's nearer edge. The push ramps in over 0.05 rad from the wedge's
    edge and over 50 m behind the obstacle; it is zero elsewhere. Its speed is `sh.push` up to `sh.push_range`
    from the target and grows with range beyond (up to 3 times): a UAV far out must move farther to leave a
    wedge, and at a fixed speed it would not keep up with the wedge turning as the target moves past the obstacle."""
    s = Shadows.of(rel, target, sh) if at is None else at
    inside = clamp((s.half - np.abs(s.d)) / 0.05, 0.0, 1.0)
    speed = sh.push * clamp(s.r / sh.push_range, 1.0, 3.0)  # (...) [m/s]
    return speed * (np.tanh(s.d / 0.02) * inside * s.beyond).sum(-1)  # tanh: the nearer edge, smooth across the centre


def shadow_hold(rel: Array, target: Array, sh: Approach, direction: int, peers_blind: Array,
                at: Shadows | None = None) -> Array:
    """Tangential speed [m/s] (...), positive towards increasing bearing, that slows a UAV at rel (..., 2) [m,
    from the target estimate `target`] before it enters a shadow (`Shadows`, given as `at` or computed) while
    every peer is blind (peers_blind (...) bool, from their state tuples' s_now): entering then would hide the
    target from all of them. The UAV circles in `direction` (+1 CCW), so it enters a wedge by the edge at its
    lower bearing (CCW; the higher one CW); the hold is `sh.hold` against the circling at that edge, fading out
    `sh.hold_band` before it, behind the obstacle only. On the circle it slows the UAV towards v_min (the
    flyable field keeps it flying) and so buys the blind peer time to come out; it is not weighted towards the
    approach like the push, because the UAV that would close the last line of sight is usually the one already
    on the circle."""
    s = Shadows.of(rel, target, sh) if at is None else at
    before = short_of_entry(s.d, s.half, direction)  # (..., k) [rad]
    w = clamp(1.0 - before / sh.hold_band, 0.0, 1.0) * (before >= 0.0)
    return _slow_down(sh, direction, w, s) * peers_blind


def _slow_down(sh: Approach, direction: int, w: Array, s: Shadows) -> Array:
    """The hold's tangential speed [m/s] (...) for weights w (..., k) per wedge: `sh.hold` against the circling at
    full weight, behind the obstacles only, at most once however many wedges ask."""
    return -direction * sh.hold * np.minimum((w * s.beyond).sum(-1), 1.0)


def shadow_queue(rel: Array, target: Array, sh: Approach, direction: int, peer_theta: Array, peer_adj: Array,
                 at: Shadows | None = None) -> Array:
    """Tangential speed [m/s] (...), positive towards increasing bearing, that holds a UAV at rel (..., 2) [m, from
    the target estimate `target`] back before a shadow's entry edge while a peer *ahead* of it along the circling
    is about to enter the same shadow (within `sh.queue_band` of its entry edge) or is in it: the two would be
    hidden together, and a pair that reaches the circle side by side (the consensus has not spread it yet) does
    just that. The one behind slows, `sh.hold` at the edge fading out `sh.queue_band` before it; the one ahead
    does not (for it the other is behind), so they cross one at a time and the gap the consensus wants opens.
    peer_theta (..., m) [rad] the peers' LOS angles to the target (bearing from the target + pi), peer_adj
    (..., m) > 0 for the peers heard; a peer's range is not known here, so it counts wherever its bearing is."""
    s = Shadows.of(rel, target, sh) if at is None else at
    before = short_of_entry(s.d, s.half, direction)  # (..., k) [rad]
    d_peer = wrap(peer_theta[..., :, None] + math.pi - s.centre[..., None, :])  # (..., m, k) peers' bearings, as s.d
    before_peer = short_of_entry(d_peer, s.half[..., None, :], direction)
    # ahead of us and not past the wedge (nearer than the band too, since we are within it where w > 0), heard
    ahead = ((before_peer >= -2.0 * s.half[..., None, :]) & (before_peer < before[..., None, :])
             & (peer_adj[..., :, None] > 0.0)).any(-2)  # (..., k)
    w = clamp(1.0 - before / sh.queue_band, 0.0, 1.0) * (before >= 0.0) * ahead
    return _slow_down(sh, direction, w, s)
