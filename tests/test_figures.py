"""Figures are real PNGs drawn from a trace (read back, not just 'it ran')."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np

from conftest import scenario
from standoff import figures
from standoff.runner import run_scenario


def test_trajectory_and_roles_figures(tmp_path: Path) -> None:
    sc = replace(scenario("s3_occlusion"), duration=80.0)  # UAV 1 is occluded at ~65-69 s
    tr = run_scenario(sc)
    assert (~tr.visible).any()
    for path in (figures.trajectories(sc, tr, tmp_path / "traj.png", "t"), figures.roles(tr, tmp_path / "roles.png", "r"),
                 figures.distance_errors([("vvf", tr)], 200.0, tmp_path / "err.png", "e")):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(path)
        assert img.shape[0] > 200 and img.shape[1] > 400
        assert np.std(img[..., :3]) > 0.05  # something was drawn
    # occluded stretches are drawn in red on the map
    img = mpimg.imread(tmp_path / "traj.png")[..., :3]
    red = (img[..., 0] > 0.9) & (img[..., 1] < 0.3) & (img[..., 2] < 0.3)
    assert red.sum() > 50
