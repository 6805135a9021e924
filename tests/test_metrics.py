"""The metric definitions on synthetic series where the answer is known."""
from __future__ import annotations

import math

import numpy as np

from standoff.metrics import approach_time, continuity, convergence_time, episodes, manoeuvre_errors, phase_convergence_time, phase_error, steady_state_error

t = np.arange(0, 100, 0.5)


def test_convergence_time_is_relative_to_the_final_radius() -> None:
    r = np.where(t < 30, 300.0, 205.0)  # settles at 205, not at R
    assert convergence_time(t, r, 2.0) == 30.0
    r2 = r.copy()
    r2[150] = 210.0  # a late excursion moves it
    assert convergence_time(t, r2, 2.0) == t[151]
    assert convergence_time(t, np.linspace(300, 200, t.size), 0.1) == t[-1]  # only the last sample is in the band
    assert steady_state_error(t, r, 200.0, 30.0) == 5.0


def test_approach_time_is_relative_to_r_and_none_for_a_uav_that_is_not_there_when_the_run_ends() -> None:
    """SPEC's approach time: |r - R| <= 5 m from then on. A UAV that passes through its circle and is 216 m out
    when an 80 s cut ends (S3's UAV 2) has no approach time, though its convergence time (against r_final) exists."""
    r = np.where(t < 30, 300.0, 203.0)
    assert approach_time(t, r, 200.0) == 30.0
    assert approach_time(t, np.where(t < 30, 300.0, 206.0), 200.0) is None  # settled 6 m off: not there
    passing = 200.0 + 150.0 * np.cos(t / 15.0)  # through the circle and out again
    passing[-10:] = passing[-11]  # ... and level at the end, where convergence_time calls it settled
    assert approach_time(t, passing, 200.0) is None and convergence_time(t, passing, 2.0) is not None
    dip = r.copy()
    dip[100] = 196.0  # an excursion within the band keeps it
    assert approach_time(t, dip, 200.0) == 30.0


def test_phase_error_wraps_and_converges() -> None:
    assert math.isclose(float(phase_error(np.array(0.1), np.array(-math.pi + 0.1))), 0.0, abs_tol=1e-12)
    e = np.radians(120) * np.exp(-t / 10)
    tc = phase_convergence_time(t, e, 0.05)
    assert abs(tc - 10 * math.log(20)) < 0.5


def test_manoeuvre_continuity_episodes() -> None:
    r = 200 + np.where((t > 50) & (t < 55), 3.0, 0.5)
    assert manoeuvre_errors(t, r, 200.0, [50.0], 0.0, 10.0) == {"50": 3.0}
    assert continuity(np.where(t < 25, 0.1, 0.9), 0.5) == 0.25
    assert episodes(t, (t >= 10) & (t < 20)) == [(10.0, 20.0)]
