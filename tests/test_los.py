"""Line-of-sight edge cases for the 2-D cylinder test."""
from __future__ import annotations

import numpy as np

from simworld.obstacles import Obstacle, line_of_sight

O = (Obstacle((0.0, 0.0), 10.0),)


def los(a, b, obs=O) -> bool:
    return bool(line_of_sight(np.array(a, float), np.array(b, float), obs))


def test_clear_and_blocked() -> None:
    assert not los((-50, 0), (50, 0))  # straight through the disc
    assert los((-50, 20), (50, 20))  # passes beside it


def test_tangent_segment_is_not_blocked() -> None:
    assert los((-50, 10), (50, 10))  # touches the disc at one point
    assert not los((-50, 9.999), (50, 9.999))


def test_target_behind_and_in_front_of_obstacle() -> None:
    assert not los((-50, 0), (30, 0))  # target behind the obstacle
    assert los((-50, 0), (-20, 0))  # target before the obstacle: obstacle beyond the target
    assert los((20, 0), (50, 0))  # obstacle behind the UAV


def test_target_or_uav_inside_obstacle_is_blocked() -> None:
    assert not los((-50, 0), (3, 2))
    assert not los((1, 1), (50, 50))


def test_vectorised_over_uavs_and_no_obstacles() -> None:
    p = np.array([[-50.0, 0.0], [-50.0, 40.0]])  # the second passes 18.6 m from the centre
    assert list(line_of_sight(p, np.array([50.0, 0.0]), O)) == [False, True]
    assert bool(line_of_sight(np.zeros(2), np.ones(2), ()))
