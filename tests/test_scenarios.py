"""The paper's scenarios under the Table 3 limits: the figures issue 2 asks for."""
from __future__ import annotations

import numpy as np

from conftest import run


def test_s1_vvf_converges_fast_and_accurately() -> None:
    _, s = run("s1_stationary", "vvf")
    m = s["uav"]["1"]
    assert m["convergence_time_s"] is not None and m["convergence_time_s"] <= 25.0
    assert m["convergence_time_s"] >= 16.2  # the bound that ignores heading: faster would be a bug
    assert m["steady_state_error_m"] <= 0.02
    assert m["max_speed_mps"] <= 23.0 + 1e-9 and m["max_abs_yaw_rate_dps"] <= 5.0 + 1e-9


def test_s1_frew_is_at_least_3x_slower_and_paper_literal_does_not_settle() -> None:
    t_vvf = run("s1_stationary", "vvf")[1]["uav"]["1"]["convergence_time_s"]
    frew = run("s1_stationary", "lvf")[1]["uav"]["1"]
    assert frew["convergence_time_s"] >= 3.0 * t_vvf
    assert 10.0 < frew["steady_state_error_m"] < 20.0  # the heading-loop offset the paper reports (13.8 m)
    lit = run("s1_stationary", "paper_literal")[1]["uav"]["1"]
    assert lit["steady_state_error_m"] is None or lit["steady_state_error_m"] > 100.0
    assert lit["max_error_after_convergence_m"] > 100.0


def test_s2_phase_converges_in_at_most_half_frews_time() -> None:
    _, v = run("s2_manoeuvring", "vvf")
    _, f = run("s2_manoeuvring", "lvf")
    assert v["phase_convergence_time_s"] is not None and f["phase_convergence_time_s"] is not None
    assert v["phase_convergence_time_s"] <= 0.5 * f["phase_convergence_time_s"]
    assert abs(v["final_phase_error_deg"]) < 2.0


def test_s2_vvf_manoeuvre_errors_below_frew_at_each_manoeuvre() -> None:
    _, v = run("s2_manoeuvring", "vvf")
    _, f = run("s2_manoeuvring", "lvf")
    for uav in ("1", "2"):
        for at in ("150", "350", "550", "650"):
            assert v["uav"][uav]["manoeuvre_error_m"][at] < f["uav"][uav]["manoeuvre_error_m"][at], (uav, at)


def test_s2_fast_errors_stay_bounded_and_at_7_mps_the_vvf_flies_beside_the_target_better_than_frew() -> None:
    tr, s = run("s2_fast", "vvf")
    tl, _ = run("s2_fast", "lvf")
    R = 200.0
    err = np.abs(tr.range_and_los()[0] - R)
    err_l = np.abs(tl.range_and_los()[0] - R)
    settled = tr.t > 120.0
    assert np.max(err[:, settled]) < 0.9 * R  # bounded: the UAVs never lose the target or overfly it
    fast = tr.t >= 650.0  # the target speeds up to 7 m/s (= v_min): the VVF stops circling and flies beside it
    after = tr.t >= 700.0  # once there
    for i in range(2):
        assert np.max(err[i, fast]) < np.max(err_l[i, fast])
        assert np.max(err[i, after]) < 15.0 < np.max(err_l[i, after])
    assert min(m["continuity"] for m in s["uav"].values()) == 1.0


def test_s3_alternating_occlusions_roles_swap_continuity_full() -> None:
    tr, s = run("s3_occlusion", "vvf")
    for uav in ("1", "2"):
        assert s["uav"][uav]["occlusions"] >= 3
        assert s["uav"][uav]["continuity"] == 1.0
    assert s["both_occluded_s"] == 0.0
    assert s["role_changes"] >= 4
    assert s["tau_within_bound"] and all(t is not None for t in s["tau_decision_s"])
    # The Master is never the occluded UAV for longer than the decision delay bound.
    bound_ticks = int(round(s["tau_bound_s"] / 0.05)) + int(round(0.5 / 0.05)) + 2  # + obs timeout
    for i, uid in enumerate(tr.uav_ids):
        blind_master = (~tr.visible[i]) & (tr.master[i] == uid)
        runs = np.diff(np.concatenate([[0], blind_master.astype(int), [0]]))
        lengths = np.nonzero(runs == -1)[0] - np.nonzero(runs == 1)[0]
        assert lengths.size == 0 or lengths.max() <= bound_ticks


def test_s4_roles_swap_when_the_master_loses_sight() -> None:
    tr, s = run("s4_noisy", "vvf")
    assert s["role_changes"] >= 1
    # Each role change follows a sensor dropout of the then-Master by less than obs timeout + bound.
    for t_change in s["role_change_times_s"]:
        assert any(a <= t_change <= a + 0.5 + s["tau_bound_s"] + 0.1 for a in (877.1, 325.6, 899.9)), t_change
    assert max(m["max_error_after_convergence_m"] for m in s["uav"].values()) < 48.0  # the paper's HIL max
