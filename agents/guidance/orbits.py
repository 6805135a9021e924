"""Following the bound's orbits around targets too fast to circle: the VVF's mode between ~4 m/s and v_min.

Above the speed at which the circle can be held (~4 m/s at the paper's limits) and below v_min, no
circle and no escort is flyable. The least-mean motion the bound found (standoff.bound) crawls
along the circle at v_min on the side where the UAV moves with the target (error 0 there) and
loops round the front and back at the yaw limit (docs/DESIGN.md "Fast targets"). The library
(standoff.orbit_library, agents/guidance/data/orbits.json) holds such motions for a grid of target
speeds, solved with a turn margin; this module follows them:

* In the target's frame (x along its velocity, mirrored for clockwise UAVs) the UAV's position is
  projected on the orbit's path; the reference there gives the ground velocity the orbit flies
  (v_r, psi_r), its turn rate omega_r and acceleration a_r.
* The desired ground velocity is the reference's, plus the target's speed beyond the orbit's, plus
  a cross-track correction toward the path, -k_n e_n n (saturated at n_max); the commands are
  omega_r + k_psi wrap(psi_d - psi) and |V| + a_r dt (the vehicle reaches a speed command at
  <= a_max, so this flies the reference's acceleration).
* Between two library speeds the two orbits' outputs are blended linearly in the target speed.
* Spacing: UAVs keep fractions of the orbit's period apart (Delta_ij / 2 pi of it; two UAVs half a
  period, which is 180 deg on a circle), read from the peers' LOS angles through the orbit's
  bearing (monotonic along it). The UAV behind speeds up, the one ahead slows down, by k_s times
  the phase error, only where the reference leaves room (see `follow`).

Pure functions over numpy arrays; the library is read once per process.
"""
from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.geometry import Array, clamp, smoothstep, stack_last, sum_last, wrap

if TYPE_CHECKING:
    from agents.guidance.params import GuidanceParams

ORBIT_FILE = Path(__file__).resolve().parent / "data" / "orbits.json"
K_N = 0.1  # [1/s] cross-track gain: the path is regained with a ~10 s time constant
N_MAX = 3.0  # [m/s] largest cross-track correction
NEAR_FULL, NEAR_NONE = 30.0, 60.0  # [m] the orbit is followed fully within NEAR_FULL of its path, not beyond NEAR_NONE
RAMP = 0.25  # [m/s] of target speed over which the mode fades in at the library's slowest speed
K_S = 4.0  # [m/s per period] speed correction for the phase spacing
S_MAX = 1.5  # [m/s] largest spacing correction
MODE_TAU = 5.0  # [s] time constant of the target speed that picks the mode (smooth_speed)


@dataclass(frozen=True)
class Orbit:
    """One library motion, counter-clockwise in the frame of a target moving along +x at w."""

    w: float  # [m/s] target speed it was solved for
    T: float  # [s] period
    a: Array  # (M, 2) segment starts [m, target frame]
    ab: Array  # (M, 2) segment vectors [m]
    l2: Array  # (M,) squared segment lengths [m^2]
    psi: Array  # (M + 1,) ground heading [rad, target frame], unwrapped
    v: Array  # (M + 1,) ground speed [m/s]
    omega: Array  # (M,) turn rate held over each segment [rad/s]
    acc: Array  # (M,) acceleration held over each segment [m/s^2]
    phase: Array  # (M + 1,) time along the period / T [-], 0 ... 1
    bearing: Array  # (M + 1,) LOS angle from the target to the UAV [rad], unwrapped, made non-decreasing (near v_min
    #   the crawl can slide back ~2 deg: there a phase read from a bearing is approximate)
    mean_m: float  # [m] the mean |r - R| of one period of it
    v_lo: float  # [m/s] its slowest ...
    v_hi: float  # [m/s] ... and fastest ground speed
    omega_hi: float  # [rad/s] its largest |turn rate|
    problem: dict  # the limits it was solved under (standoff.bound.Problem's fields)
    margin: float  # [-] fraction of omega_max it uses


@functools.lru_cache(maxsize=4)
def library(path: Path = ORBIT_FILE) -> tuple[Orbit, ...]:
    """The orbits of the library file, by target speed."""
    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError as e:
        raise FileNotFoundError(f"orbit library {path} is missing: `make orbits` regenerates it") from e
    out = []
    for row in doc["speeds"]:
        if row["family"] != 1:  # the follower reads phases from bearings: it needs a motion that goes round once
            raise ValueError(f"orbit library {path}: the orbit for {row['w']} m/s does not circle the target "
                             f"(family {row['family']}); only circling orbits can be followed")
        P = np.array(row["path"], dtype=float)
        t, xy, psi, v, om, acc = P[:, 0], P[:, 1:3], P[:, 3], P[:, 4], P[:, 5], P[:, 6]
        ab = np.diff(xy, axis=0)
        out.append(Orbit(w=float(row["w"]), T=float(row["T"]), a=xy[:-1], ab=ab, l2=np.maximum(np.sum(ab * ab, axis=1), 1e-12),
                         psi=psi, v=v, omega=om[:-1], acc=acc[:-1], phase=t / t[-1],
                         bearing=np.maximum.accumulate(np.unwrap(np.arctan2(xy[:, 1], xy[:, 0]))), mean_m=float(row["mean_m"]),
                         v_lo=float(v.min()), v_hi=float(v.max()), omega_hi=float(np.max(np.abs(om[:-1]))), problem=row["problem"],
                         margin=float(row["margin"])))
    return tuple(sorted(out, key=lambda o: o.w))


@functools.lru_cache(maxsize=64)
def library_for(p: "GuidanceParams", path: Path = ORBIT_FILE) -> tuple[Orbit, ...]:
    """The library if it was solved for these limits and radius (and p.fast_orbits is on), else () (the mode off:
    an orbit solved for another airframe would ask for what this one cannot fly)."""
    if not p.fast_orbits:
        return ()
    lib = library(path)
    lim = p.limits
    want = {"R": p.radius, "v_min": lim.v_min, "v_max": lim.v_max, "a_max": lim.a_max}
    ok = all(all(math.isclose(o.problem[k], v, rel_tol=1e-9) for k, v in want.items())
             and math.isclose(o.problem["omega_max"], o.margin * lim.omega_max, rel_tol=1e-9) for o in lib)
    return lib if ok and lib else ()


def start_speed(p: "GuidanceParams") -> float:
    """[m/s] The target speed up to which the orbits play no part (inf where the mode is off)."""
    lib = library_for(p)
    return lib[0].w if lib else math.inf


def smooth_speed(prev: Array | float, w: Array | float, dt: float) -> Array | float:
    """The target speed [m/s] that picks the orbits: |target velocity| w low-passed (MODE_TAU), from prev (nan: none
    yet, start at w). Raw sensor speeds are noisy (S4: sigma 1 m/s, so a 2 m/s target reads above the orbits' 3.75
    m/s with probability P(z > 1.75) = 4 %); each such reading flipped the law for a tick (S4 raw, 800-1000 s:
    11.9 -> 13.4 m)."""
    a = min(dt / MODE_TAU, 1.0)
    if isinstance(prev, float):  # the agent's one UAV, on floats (its hot path)
        return w if math.isnan(prev) else prev + a * (w - prev)
    return np.where(np.isnan(prev), w, prev + a * (np.asarray(w) - prev))


def speed_weight(target_speed: Array, lib: tuple[Orbit, ...], p: "GuidanceParams") -> Array:
    """rho(w) in [0, 1]: how far the orbits replace the VVF at target speed w [m/s]: a ramp of RAMP in at the
    library's slowest speed, and all of it up to fast_hi, where the VVF's stations take over (a step). Beyond
    the library's fastest orbit its path is flown around the faster target (the target speed's excess added).
    Blends with the VVF's stations loop out: a ramp over 6.5-6.75 m/s gave 58 m mean, 420 m max at 6.65 m/s,
    and one over [fast_lo, fast_hi] 78 m mean, 297 m max at 6.645 m/s."""
    w = np.asarray(target_speed, dtype=float)
    up = clamp((w - lib[0].w) / RAMP, 0.0, 1.0)
    down = np.where(w < p.fast_hi, 1.0, 0.0)
    return smoothstep(up * down)


@dataclass(frozen=True)
class Reference:
    """The orbit at the UAV's projection on it (target frame, counter-clockwise)."""

    ground_velocity: Array  # (..., 2) [m/s] what the orbit flies there
    omega: Array  # (...) [rad/s]
    acc: Array  # (...) [m/s^2]
    cross_track: Array  # (..., 2) [m] from the path to the UAV
    normal: Array  # (..., 2) unit normal of the path, to its left
    room_up: Array  # (...) bool: the orbit could fly faster here (below v_max, turn below the margin)
    room_down: Array  # (...) bool: ... slower (above v_min)


def project(q: Array, o: Orbit) -> Reference:
    """The reference at the point of the path nearest to q (..., 2) [m, target frame]."""
    d = q[..., None, :] - o.a  # (..., M, 2)
    t = clamp(np.sum(d * o.ab, axis=-1) / o.l2, 0.0, 1.0)
    foot = d - t[..., None] * o.ab
    k = np.argmin(np.sum(foot * foot, axis=-1), axis=-1)
    if q.ndim == 1:  # one UAV (an agent's): plain indexing, the same entries
        tk, off = t[k], foot[k]
    else:
        tk = np.take_along_axis(t, k[..., None], axis=-1)[..., 0]
        off = np.take_along_axis(foot, k[..., None, None], axis=-2)[..., 0, :]
    psi = o.psi[k] + tk * (o.psi[k + 1] - o.psi[k])
    v = o.v[k] + tk * (o.v[k + 1] - o.v[k])
    ab = o.ab[k]
    tau = ab / np.sqrt(o.l2[k])[..., None]
    om = o.omega[k]
    return Reference(ground_velocity=stack_last(v * np.cos(psi), v * np.sin(psi)), omega=om, acc=o.acc[k], cross_track=off,
                     normal=stack_last(-tau[..., 1], tau[..., 0]),
                     room_up=(v < o.v_hi - 0.5) & (np.abs(om) < 0.9 * o.omega_hi), room_down=v > o.v_lo + 0.5)


def phase_of_bearing(bearing: Array, o: Orbit) -> Array:
    """[-] The orbit's phase where its LOS angle is `bearing` [rad, target frame] (a peer seen by its LOS angle)."""
    b0 = o.bearing[0]
    b = b0 + np.mod(np.asarray(bearing) - b0, 2.0 * math.pi)
    return np.interp(b, o.bearing, o.phase)


@dataclass(frozen=True)
class Commands:
    velocity: Array  # (..., 2) desired ground velocity [m/s, world frame]
    omega_ff: Array  # (...) [rad/s, world frame sign]
    speed: Array  # (...) [m/s] |velocity| + acc dt: the speed command before the limits
    cross_track: Array  # (...) [m] distance from the path


def _one(q: Array, theta: Array, chi: Array, w: Array, theta_peers: Array, adj: Array, delta: Array,
         p: "GuidanceParams", o: Orbit) -> tuple[Array, Array, Array, Array]:
    """Following one orbit (mirrored target frame): ground velocity (..., 2) [m/s], omega_ff [rad/s], acc
    [m/s^2], |cross track| [m]."""
    d = p.direction
    ref = project(q, o)
    en = np.sum(ref.cross_track * ref.normal, axis=-1)
    corr = -N_MAX * np.tanh(K_N * en / N_MAX)
    rv = ref.ground_velocity - np.array([o.w, 0.0])  # the orbit's velocity relative to the target
    if theta_peers.shape[-1] > 0:
        # phase spacing: the fraction of a period this UAV is ahead of where its neighbours put it, all read
        # from LOS angles (the peers' phases on the orbit are known only through them)
        own = phase_of_bearing(dir_bearing(theta[..., None], chi, d)[..., 0], o)
        peers = phase_of_bearing(dir_bearing(theta_peers, chi, d), o)
        e_ph = np.mod(own[..., None] - peers - d * delta / (2.0 * math.pi) + 0.5, 1.0) - 0.5
        deg = sum_last(adj)
        e_s = np.where(deg > 0, sum_last(adj * e_ph) / np.maximum(deg, 1e-12), 0.0)
        ds = -clamp(K_S * e_s, -S_MAX, S_MAX)  # [m/s] along the path, relative to the target
        ds = np.where(ds > 0, ds * ref.room_up, ds * ref.room_down)
        rs = np.hypot(rv[..., 0], rv[..., 1])
        rv = rv * (np.maximum(rs + ds, 0.0) / np.maximum(rs, 1e-9))[..., None]
    gv = rv + w[..., None] * np.array([1.0, 0.0]) + corr[..., None] * ref.normal
    return gv, ref.omega, ref.acc, np.abs(en)


def follow(rel: Array, vel_t: Array, theta_peers: Array, adj: Array, delta: Array, p: "GuidanceParams", dt: float,
           lib: tuple[Orbit, ...]) -> Commands:
    """What following the library's orbits asks for, a UAV at rel = own - target (..., 2) [m, world frame]
    around a target moving at vel_t (..., 2) [m/s, world frame]: blended between the two orbits whose
    target speeds bracket |vel_t| (the nearest one outside the library's range)."""
    d = p.direction
    w = np.hypot(vel_t[..., 0], vel_t[..., 1])
    chi = np.arctan2(vel_t[..., 1], vel_t[..., 0])
    theta = np.arctan2(-rel[..., 1], -rel[..., 0])
    c, s = np.cos(chi), np.sin(chi)
    q = stack_last(c * rel[..., 0] + s * rel[..., 1], d * (-s * rel[..., 0] + c * rel[..., 1]))
    speeds = np.array([o.w for o in lib])
    j = np.clip(np.searchsorted(speeds, w, side="right") - 1, 0, len(lib) - 1)
    V = np.zeros(q.shape)
    om = np.zeros(w.shape)
    acc = np.zeros(w.shape)
    dist = np.zeros(w.shape)
    for jj in np.unique(j):  # a few distinct pairs per batch: one projection per orbit used
        lo, hi = lib[jj], lib[min(jj + 1, len(lib) - 1)]
        beta = clamp((w - lo.w) / max(hi.w - lo.w, 1e-9), 0.0, 1.0) if hi is not lo else np.zeros(w.shape)
        sel = j == jj
        for o, wt in ((lo, 1.0 - beta), (hi, beta)):
            m = sel * wt
            use = m > 0
            if not use.any():
                continue
            # only the UAVs this orbit weighs in on: a batch of runs at many target speeds (the envelope) used to
            # project every UAV on every orbit any of them used (per row the same arithmetic, so the same bits)
            if use.all():
                at: Any = ...
                args = (q, theta, chi, w, theta_peers, adj, delta)
            else:
                at = np.nonzero(use)
                peers = [np.broadcast_to(a, w.shape + np.shape(a)[-1:])[at] for a in (theta_peers, adj, delta)]
                args = (q[at], theta[at], chi[at], w[at], *peers)
            gv, o_om, o_acc, o_dist = _one(*args, p, o)
            V[at] += m[at][..., None] * gv
            om[at] += m[at] * o_om
            acc[at] += m[at] * o_acc
            dist[at] += m[at] * o_dist
    # back to the world frame (and the clockwise mirror)
    Vx, Vy = V[..., 0], d * V[..., 1]
    Vw = stack_last(c * Vx - s * Vy, s * Vx + c * Vy)
    return Commands(velocity=Vw, omega_ff=d * om, speed=np.hypot(Vw[..., 0], Vw[..., 1]) + acc * dt,
                    cross_track=dist)


def dir_bearing(theta_peers: Array, chi: Array, direction: int) -> Array:
    """Peers' LOS angles [rad] (from UAV to target, world frame) as bearings of the UAV from the target in the
    (mirrored) target frame."""
    return direction * wrap(theta_peers + math.pi - chi[..., None])


def near_weight(cross_track: Array) -> Array:
    """1 within NEAR_FULL [m] of the path, 0 beyond NEAR_NONE: farther out the VVF's approach brings the UAV in."""
    return clamp((NEAR_NONE - np.asarray(cross_track)) / (NEAR_NONE - NEAR_FULL), 0.0, 1.0)
