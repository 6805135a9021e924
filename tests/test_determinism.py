"""Same seed, same run; another seed, another noise realisation."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from conftest import scenario
from standoff.runner import run_scenario


def short(seed: int):
    sc = scenario("s4_noisy")
    return run_scenario(replace(sc, duration=60.0, seed=seed))


def test_same_seed_gives_identical_trajectories() -> None:
    a, b = short(5), short(5)
    assert np.array_equal(a.pos, b.pos)
    assert np.array_equal(a.heading, b.heading)
    assert np.array_equal(a.cmd_speed, b.cmd_speed) and np.array_equal(a.master, b.master)


def test_other_seed_changes_the_noise() -> None:
    a, b = short(5), short(6)
    assert not np.array_equal(a.pos, b.pos)
