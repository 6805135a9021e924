"""PNG figures like the paper's, drawn from traces (in-process runs or, later, recordings)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from configs.scenario import Scenario  # noqa: E402
from standoff.metrics import episodes, estimate_errors, spacing_error  # noqa: E402
from standoff.trace import Trace  # noqa: E402

COLORS = ["tab:blue", "tab:orange", "tab:green", "tab:purple"]
LAW_STYLE = {"vvf": "-", "lvf": "--", "lvf_c": "-.", "paper_literal": ":"}


def save_figure(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trajectories(sc: Scenario, tr: Trace, path: Path, title: str) -> Path:
    """Map: target path, UAV paths (occluded stretches bold red), obstacles."""
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(tr.target[:, 0], tr.target[:, 1], "k-", lw=1.5, label="target")
    for i, uid in enumerate(tr.uav_ids):
        ax.plot(tr.pos[i, :, 0], tr.pos[i, :, 1], color=COLORS[i], lw=0.7, label=f"UAV {uid}")
        occ = ~tr.visible[i]
        if occ.any():
            xs = np.where(occ, tr.pos[i, :, 0], np.nan)
            ys = np.where(occ, tr.pos[i, :, 1], np.nan)
            ax.plot(xs, ys, color="red", lw=3.0, alpha=0.8)
        ax.plot(*tr.pos[i, 0], "o", color=COLORS[i])
    for n, o in enumerate(sc.obstacles):
        ax.add_patch(plt.Circle(o.center, o.radius, color="0.3", alpha=0.7, label="obstacle" if n == 0 else None))
    if any((~tr.visible).ravel()):
        ax.plot([], [], color="red", lw=3, label="LOS occluded")
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def distance_errors(runs: Sequence[tuple[str, Trace]], radius: float, path: Path, title: str, ylim: float | None = None) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4))
    for law, tr in runs:
        r, _ = tr.range_and_los()
        for i, uid in enumerate(tr.uav_ids):
            ax.plot(tr.t, r[i] - radius, LAW_STYLE.get(law, "-"), color=COLORS[i], lw=0.9, label=f"UAV {uid} {law}")
    ax.axhline(0, color="k", lw=0.5)
    if ylim:
        ax.set_ylim(-ylim, ylim)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("r - R [m]")
    ax.set_title(title)
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def phase_errors(runs: Sequence[tuple[str, Trace]], path: Path, title: str) -> Path:
    """Phase-spacing error (metrics.spacing_error: for two UAVs wrap(theta1 - theta2 - pi), for more the worst pair)."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    sizes = {len(tr.uav_ids) for _, tr in runs}
    for label, tr in runs:
        _, th = tr.range_and_los()
        name = label if len(sizes) == 1 else f"{label} ({len(tr.uav_ids)} UAVs)"
        ax.plot(tr.t, np.degrees(spacing_error(th, tr.uav_ids)), LAW_STYLE.get(label, "-"), lw=0.9, label=name)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("wrap(theta1 - theta2 - pi) [deg]" if sizes == {2} else "worst wrap(theta_i - theta_j - Delta_ij) [deg]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def estimates(runs: Sequence[tuple[str, Trace]], path: Path, title: str) -> Path:
    """|estimate - truth| of UAV 1 per run, its filter's 3-sigma, and the stretches where no UAV sees."""
    fig, ax = plt.subplots(figsize=(8, 3.8))
    tr0 = runs[0][1]
    for a, b in episodes(tr0.t, np.all(~tr0.visible, axis=0)):
        ax.axvspan(a, b, color="0.85", lw=0)
    for n, (label, tr) in enumerate(runs):
        ax.plot(tr.t, estimate_errors(tr)[0], "-", color=COLORS[n], lw=0.7, label=f"UAV 1 estimate error, {label}")
        if tr.sigma is not None and np.nanmax(tr.sigma[0]) > 0:
            ax.plot(tr.t, 3.0 * tr.sigma[0], "--", color=COLORS[n], lw=0.9, label=f"3 sigma, {label}")
    ax.set_xlabel("t [s]  (grey: every UAV occluded)")
    ax.set_ylabel("[m]")
    ax.set_ylim(0, None)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def speeds_and_rates(runs: Sequence[tuple[str, Trace]], path: Path, title: str) -> Path:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for law, tr in runs:
        for i, uid in enumerate(tr.uav_ids):
            a1.plot(tr.t, tr.speed[i], LAW_STYLE.get(law, "-"), color=COLORS[i], lw=0.8, label=f"UAV {uid} {law}")
            a2.plot(tr.t, np.degrees(tr.yaw_rate[i]), LAW_STYLE.get(law, "-"), color=COLORS[i], lw=0.6)
    a1.set_ylabel("speed [m/s]")
    a2.set_ylabel("yaw rate [deg/s]")
    a2.set_xlabel("t [s]")
    a1.set_title(title)
    a1.legend(fontsize=7, ncol=2)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return save_figure(fig, path)


def roles(tr: Trace, path: Path, title: str) -> Path:
    """Master held by each UAV, and each UAV's LOS, over time."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 4), sharex=True)
    for i, uid in enumerate(tr.uav_ids):
        a1.step(tr.t, tr.master[i] + 0.04 * i, where="post", color=COLORS[i], lw=1.0, label=f"Master as held by UAV {uid}")
        a2.step(tr.t, tr.visible[i].astype(float) + 0.04 * i, where="post", color=COLORS[i], lw=1.0, label=f"UAV {uid} sees target")
    a1.set_yticks(list(tr.uav_ids))
    a1.set_ylabel("Master id")
    a2.set_yticks([0, 1])
    a2.set_yticklabels(["occluded", "visible"])
    a2.set_xlabel("t [s]")
    a1.set_title(title)
    a1.legend(fontsize=7)
    a2.legend(fontsize=7)
    return save_figure(fig, path)

