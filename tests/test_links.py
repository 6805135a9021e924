"""The link emulator: loss statistics, bursts, partitions, delays, seeding."""
from __future__ import annotations

import numpy as np

from runtime.links import LinkEmulator, LinkParams


def losses(params: LinkParams, n: int = 20000, seed: int = 1) -> np.ndarray:
    link = LinkEmulator(1, 2, params, seed)
    return np.array([link.schedule_tick(k, k * 0.05, 0.05) is None for k in range(n)])


def run_lengths(lost: np.ndarray) -> np.ndarray:
    f = np.concatenate([[False], lost, [False]])
    return np.nonzero(f[:-1] & ~f[1:])[0] - np.nonzero(~f[:-1] & f[1:])[0]


def test_independent_drop_rate() -> None:
    lost = losses(LinkParams(drop=0.3))
    assert abs(lost.mean() - 0.3) < 0.02


def test_gilbert_elliott_bursts_are_longer_than_independent_loss() -> None:
    # Stationary bad-state share p_enter / (p_enter + p_exit) = 0.02 / 0.1 = 0.2, mean burst 1 / p_exit = 12.5
    ge = losses(LinkParams(burst_p_enter=0.02, burst_p_exit=0.08, burst_drop=1.0))
    iid = losses(LinkParams(drop=float(ge.mean())))
    assert 0.1 < ge.mean() < 0.3
    assert run_lengths(ge).mean() > 5 * run_lengths(iid).mean()


def test_partition_loses_everything_inside_and_nothing_outside() -> None:
    link = LinkEmulator(1, 2, LinkParams(partitions=((10.0, 12.0),)), 3)
    got = {k: link.schedule_tick(k, k * 0.05, 0.05) for k in range(400)}
    inside = [k for k in got if 10.0 <= k * 0.05 < 12.0]
    assert inside and all(got[k] is None for k in inside)
    assert all(got[k] == k + 1 for k in got if k not in inside)
    assert link.counters.dropped == len(inside)


def test_delay_and_jitter_in_ticks_and_seconds() -> None:
    link = LinkEmulator(1, 2, LinkParams(delay=0.08, jitter=0.05), 4)
    ticks = [link.schedule_tick(0, 0.0, 0.05) for _ in range(500)]
    assert set(ticks) == {3, 4}  # 1 tick + ceil((0.08..0.13) / 0.05)
    rt = LinkEmulator(1, 2, LinkParams(delay=0.1, jitter=0.05), 4)
    times = [rt.schedule_time(5.0) for _ in range(500)]
    assert all(5.1 <= t <= 5.15 for t in times)
    assert link.counters.delayed == 500


def test_same_seed_same_decisions_other_link_other_stream() -> None:
    p = LinkParams(drop=0.5, jitter=0.1)
    a = [LinkEmulator(1, 2, p, 9).schedule_tick(k, 0.0, 0.05) for k in range(1)]
    l1, l2, l3 = LinkEmulator(1, 2, p, 9), LinkEmulator(1, 2, p, 9), LinkEmulator(2, 1, p, 9)
    s1 = [l1.schedule_tick(k, k * 0.05, 0.05) for k in range(300)]
    s2 = [l2.schedule_tick(k, k * 0.05, 0.05) for k in range(300)]
    s3 = [l3.schedule_tick(k, k * 0.05, 0.05) for k in range(300)]
    assert s1 == s2 and s1 != s3 and a
