"""The floor under every standoff law: the best periodic motion around a target moving straight at w.

For a target moving along +x at speed w [m/s], in the target's frame a UAV's state is its
relative position q = (x, y) [m], its ground heading psi [rad] and ground speed v [m/s]:

    x' = v cos psi - w,  y' = v sin psi,  psi' = omega,  v' = a
    v_min <= v <= v_max,  |a| <= a_max,  |omega| <= omega_max        (the airframe limits, SPEC sect. 1)

A steady behaviour is periodic in that frame: q(T) = q(0), v(T) = v(0) and psi(T) = psi(0) +
2 pi k, with k = 1 for motions that circle the target and k = 0 for those that do not (weaving
or escorting beside it; for v_min <= w <= v_max escorting on the circle is exact and is added
analytically, `escort`). The bound is the least long-run error any such motion has: the
time-mean of |r - R| (and, separately, its maximum), r = |q|. It is found by direct multiple
shooting (RK4 on each of N intervals, piecewise-constant controls, the period free) with
CasADi and IPOPT, from several starts in both families; every solution is then re-integrated
on a 20x finer grid, and the limits, the closure of the period and the error are measured
there: those measured figures are what the bound file holds.

A numerical optimum of a non-convex problem is only the best motion *found*. Where a law's
measured steady error is below it, the search missed something (the envelope says so).

Regenerate: `make bound` (installs casadi from requirements-bound.lock, then
`python -m standoff.bound -o agents/guidance/data/bound.json`).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_SPEEDS = (0.0, 1.0, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0)
BOUND_FILE = Path(__file__).resolve().parent.parent / "agents" / "guidance" / "data" / "bound.json"
FINE = 20  # re-integration substeps per interval
T_MIN, T_MAX = 5.0, 600.0  # [s] the period searched (a shorter "period" is a degenerate solve, not a motion)


@dataclass(frozen=True)
class Problem:
    w: float  # [m/s] target speed
    R: float = 200.0  # [m]
    v_min: float = 7.0  # [m/s]
    v_max: float = 23.0
    a_max: float = 2.0  # [m/s^2]
    omega_max: float = math.radians(5.0)  # [rad/s]


def holdable_limit(p: Problem) -> float:
    """Largest target speed [m/s] at which the circle r = R can be flown exactly: sqrt(v_min R omega_max) - v_min."""
    return math.sqrt(p.v_min * p.R * p.omega_max) - p.v_min


def rk4(state: np.ndarray, omega: float, a: float, w: float, h: float) -> np.ndarray:
    """One RK4 step of the target-frame dynamics (numpy, for re-integration)."""
    def f(s: np.ndarray) -> np.ndarray:
        return np.array([s[3] * math.cos(s[2]) - w, s[3] * math.sin(s[2]), omega, a])
    k1 = f(state)
    k2 = f(state + 0.5 * h * k1)
    k3 = f(state + 0.5 * h * k2)
    k4 = f(state + h * k3)
    return state + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def fly(p: Problem, x0: np.ndarray, controls: np.ndarray, T: float, fine: int = FINE) -> np.ndarray:
    """(N fine + 1, 6) the motion the controls fly from x0 on a fine grid: x, y [m], psi [rad], v [m/s] (target
    frame) and the controls omega [rad/s], a [m/s^2] held from each point to the next (the last row repeats)."""
    N = len(controls)
    h = T / N / fine
    s = np.array(x0, dtype=float)
    rows = []
    for om, a in controls:
        for _ in range(fine):
            rows.append([*s, om, a])
            s = rk4(s, float(om), float(a), p.w, h)
    rows.append([*s, *controls[-1]])
    return np.array(rows, dtype=float)


def reintegrate(p: Problem, x0: np.ndarray, controls: np.ndarray, T: float, fine: int = FINE) -> dict[str, Any]:
    """Fly the controls from x0 on a fine grid: closure, limits and the error of the motion actually flown."""
    path = fly(p, x0, controls, T, fine)
    s = path[-1, :4]
    rs, vs = np.hypot(path[:-1, 0], path[:-1, 1]), path[:-1, 3]
    err = np.abs(rs - p.R)
    closure = float(np.max(np.abs([s[0] - x0[0], s[1] - x0[1], s[3] - x0[3]])))
    heading_turns = (s[2] - x0[2]) / (2 * math.pi)
    return {"mean_m": float(np.mean(err)), "max_m": float(np.max(err)), "closure_m": closure,
            "turns": float(heading_turns), "v_range": [float(vs.min()), float(vs.max())],
            "omega_abs_max": float(np.max(np.abs(controls[:, 0]))), "a_abs_max": float(np.max(np.abs(controls[:, 1])))}


def _solve(p: Problem, objective: str, k: int, guess: dict[str, np.ndarray | float], N: int,
           t_max: float = T_MAX) -> dict[str, Any] | None:
    try:
        import casadi as ca
    except ImportError as e:  # an optional optimiser, not in requirements.lock
        raise SystemExit("standoff.bound needs CasADi: `make bound` installs it from requirements-bound.lock") from e

    opti = ca.Opti()
    X = opti.variable(4, N + 1)
    U = opti.variable(2, N)
    T = opti.variable()
    h = T / N

    def f(s: Any, u: Any) -> Any:
        return ca.vertcat(s[3] * ca.cos(s[2]) - p.w, s[3] * ca.sin(s[2]), u[0], u[1])

    for i in range(N):
        s, u = X[:, i], U[:, i]
        k1 = f(s, u)
        k2 = f(s + 0.5 * h * k1, u)
        k3 = f(s + 0.5 * h * k2, u)
        k4 = f(s + h * k3, u)
        opti.subject_to(X[:, i + 1] == s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))
    opti.subject_to(X[0, N] == X[0, 0])
    opti.subject_to(X[1, N] == X[1, 0])
    opti.subject_to(X[3, N] == X[3, 0])
    opti.subject_to(X[2, N] == X[2, 0] + 2 * math.pi * k)
    opti.subject_to(opti.bounded(p.v_min, X[3, :], p.v_max))
    opti.subject_to(opti.bounded(-p.omega_max, U[0, :], p.omega_max))
    opti.subject_to(opti.bounded(-p.a_max, U[1, :], p.a_max))
    opti.subject_to(opti.bounded(T_MIN, T, t_max))
    opti.subject_to(X[1, 0] >= 0.0)  # breaks the symmetry y -> -y (mirror images are equally good)
    r = ca.sqrt(X[0, :N] ** 2 + X[1, :N] ** 2 + 1e-9)
    if objective == "mean":
        pos, neg = opti.variable(N), opti.variable(N)
        opti.subject_to(r.T - p.R == pos - neg)
        opti.subject_to(pos >= 0)
        opti.subject_to(neg >= 0)
        cost = ca.sum1(pos + neg) / N
    else:
        z = opti.variable()
        opti.subject_to(r.T - p.R <= z)
        opti.subject_to(p.R - r.T <= z)
        cost = z
    opti.minimize(cost + 1e-6 * ca.sumsqr(U[0, :]) / N)  # a whisper of regularisation: unique controls where free
    opti.set_initial(X, guess["X"])
    opti.set_initial(U, guess["U"])
    opti.set_initial(T, guess["T"])
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "max_iter": 3000, "tol": 1e-9, "acceptable_tol": 1e-6,
                                                 "sb": "yes"})
    try:
        sol = opti.solve()
    except RuntimeError:
        return None  # not converged: a last iterate proves nothing
    Xs, Us, Ts = np.array(sol.value(X)), np.array(sol.value(U)).T, float(sol.value(T))
    if not T_MIN - 1e-6 <= Ts <= t_max + 1e-6:
        return None
    check = reintegrate(p, Xs[:, 0], Us, Ts)
    feasible = (check["closure_m"] < 1.0 and check["v_range"][0] >= p.v_min - 1e-3 and check["v_range"][1] <= p.v_max + 1e-3
                and check["omega_abs_max"] <= p.omega_max + 1e-6 and check["a_abs_max"] <= p.a_max + 1e-6
                and abs(check["turns"] - k) < 1e-3)
    if not feasible:
        return None
    return {"objective": objective, "family": k, "T": Ts, "X": Xs.T.tolist(), "U": Us.tolist(), **check}


def _guesses(p: Problem, k: int, N: int) -> list[dict[str, Any]]:
    """Starting motions: circles (k = 1) of several radii and speeds; escort-and-weave patterns (k = 0)."""
    out = []
    if k == 1:
        for rho in (1.0, 1.1, 1.3):
            for u in (10.0, 14.0, 18.0):
                T = 2 * math.pi * rho * p.R / u
                t = np.linspace(0, T, N + 1)
                phi = 2 * math.pi * t / T
                x, y = rho * p.R * np.cos(phi), rho * p.R * np.sin(phi) + 1.0
                vx = -rho * p.R * np.sin(phi) * 2 * math.pi / T + p.w
                vy = rho * p.R * np.cos(phi) * 2 * math.pi / T
                psi = np.unwrap(np.arctan2(vy, vx))
                psi = psi - psi[0] + math.atan2(vy[0], vx[0])
                v = np.clip(np.hypot(vx, vy), p.v_min, p.v_max)
                U = np.vstack([np.clip(np.diff(psi) / (T / N), -p.omega_max, p.omega_max),
                               np.clip(np.diff(v) / (T / N), -p.a_max, p.a_max)])
                out.append({"X": np.vstack([x, y, psi, v]), "U": U, "T": T})
    else:
        for phi0 in (math.pi / 2, math.pi / 4, 3 * math.pi / 4):
            for amp, T in ((20.0, 60.0), (60.0, 120.0), (5.0, 30.0)):
                t = np.linspace(0, T, N + 1)
                s = amp * np.sin(2 * math.pi * t / T)  # weave along the circle's tangent at the station
                x = p.R * math.cos(phi0) - s * math.sin(phi0)
                y = p.R * math.sin(phi0) + s * math.cos(phi0)
                vx = -np.gradient(s, t) * math.sin(phi0) + p.w
                vy = np.gradient(s, t) * math.cos(phi0)
                v = np.clip(np.hypot(vx, vy), p.v_min, p.v_max)
                psi = np.unwrap(np.arctan2(vy, vx))
                U = np.vstack([np.clip(np.diff(psi) / (T / N), -p.omega_max, p.omega_max),
                               np.clip(np.diff(v) / (T / N), -p.a_max, p.a_max)])
                out.append({"X": np.vstack([x * np.ones_like(t), y * np.ones_like(t), psi, v]), "U": U, "T": T})
    return out


def escort(p: Problem, N: int = 120, T: float = 60.0) -> dict[str, Any] | None:
    """The motion that needs no optimiser: for v_min <= w <= v_max, fly beside the target at its speed on the
    circle (error 0). An interior-point solver only approaches it (v sits on its bound), so it is a family of its
    own, checked by the same re-integration as every solution."""
    if not p.v_min <= p.w <= p.v_max:
        return None
    x0 = np.array([0.0, p.R, 0.0, p.w])
    U = np.zeros((N, 2))
    check = reintegrate(p, x0, U, T)
    return {"family": "escort", "T": T, "X": [x0.tolist()] * (N + 1), "U": U.tolist(), **check}


def bound_at(p: Problem, N: int = 120, log: Any = None) -> dict[str, Any]:
    """The best motion found for each objective (mean, max) over both families and every start."""
    best: dict[str, dict[str, Any] | None] = {"mean": None, "max": None}
    tried = 0
    e = escort(p, N)
    if e is not None:
        best = {"mean": {"objective": "mean", **e}, "max": {"objective": "max", **e}}
    for objective in ("mean", "max"):
        for k in (1, 0):
            for g in _guesses(p, k, N):
                tried += 1
                res = _solve(p, objective, k, g, N)
                key = "mean_m" if objective == "mean" else "max_m"
                if res is not None and (best[objective] is None or res[key] < best[objective][key]):  # type: ignore[index]
                    best[objective] = res
    if log:
        log(f"w = {p.w:5.2f} m/s: mean {best['mean']['mean_m'] if best['mean'] else float('nan'):8.3f} m, "
            f"max {best['max']['max_m'] if best['max'] else float('nan'):8.3f} m ({tried} solves)")
    return {"w": p.w, "problem": asdict(p), "mean": best["mean"], "max": best["max"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m standoff.bound", description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=str(BOUND_FILE), help="bound file (JSON) to write")
    ap.add_argument("--speeds", default=",".join(f"{w:g}" for w in DEFAULT_SPEEDS), help="target speeds [m/s], comma list")
    ap.add_argument("--nodes", type=int, default=120, help="shooting intervals per period")
    a = ap.parse_args(argv)
    speeds = [float(x) for x in a.speeds.split(",") if x.strip()]
    t0 = time.monotonic()
    rows = []
    for w in speeds:
        rows.append(bound_at(Problem(w), a.nodes, log=lambda m: print(m, file=sys.stderr, flush=True)))
    Path(a.output).parent.mkdir(parents=True, exist_ok=True)
    doc = {"about": "standoff.bound: best periodic motions found (target frame), re-integrated; see the module docstring",
           "nodes": a.nodes, "fine": FINE, "seconds": round(time.monotonic() - t0, 1), "speeds": rows}
    Path(a.output).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {a.output} ({time.monotonic() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
