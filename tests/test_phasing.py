"""Occlusion-aware phasing (issue 17): the blocked-phase prediction, the spacing rule's limits, and what it buys."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.geometry import wrap
from agents.guidance.phasing import PhasingParams, blocked, candidates, choose, min_separation
from simworld.obstacles import Obstacle, line_of_sight
from standoff.batch import Randomise, run_batch
from configs.scenario import Overrides, Scenario, load_scenario
from standoff.metrics import summarize
from standoff.runner import run_scenario

ROOT = Path(__file__).resolve().parents[1]
OPPOSITE = ROOT / "tests" / "data" / "phasing.toml"


def test_blocked_phases_are_the_worlds_line_of_sight_test() -> None:
    """The agents' prediction of which phases are blocked is the world's cylinder test, on random layouts."""
    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(20):
        obs = tuple(Obstacle((float(x), float(y)), float(r))
                    for x, y, r in zip(rng.uniform(-250, 250, 4), rng.uniform(-250, 250, 4), rng.uniform(5, 60, 4)))
        target = rng.uniform(-100, 100, 2)
        theta = rng.uniform(-math.pi, math.pi, 500)
        R = float(rng.uniform(100, 300))
        uav = target - R * np.stack([np.cos(theta), np.sin(theta)], -1)
        expect = ~line_of_sight(uav, target, obs)
        got = blocked(target, theta, R, np.array([o.center for o in obs]), np.array([o.radius for o in obs]))
        assert np.array_equal(got, expect)
        seen += int(0 < expect.sum() < expect.size)
    assert seen >= 10  # most layouts block some phases and clear others: the comparison is not vacuous


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 6), max_bend=st.floats(0, 120), step=st.floats(5, 60), min_sep=st.floats(10, 120), seed=st.integers(0, 2**16))
def test_the_spacing_rule_never_asks_for_less_than_the_minimum_separation(n: int, max_bend: float, step: float,
                                                                          min_sep: float, seed: int) -> None:
    """Every candidate pattern, and whatever choose() returns for random targets, phases and obstacles,
    keeps all slots at least min_separation apart (where the paper's pattern itself does: 360/n >= it)."""
    if 360.0 / n < min_sep:
        return  # no pattern of n could; the paper's is kept (candidates starts with it)
    cand = candidates(n, max_bend, step, min_sep)
    assert np.array_equal(cand[0], np.zeros(n))
    slots = np.arange(n) * 2 * math.pi / n + cand
    assert np.all(min_separation(slots) >= math.radians(min_sep) - 1e-9)
    assert np.all(np.abs(cand) <= math.radians(max_bend) + 1e-12)
    rng = np.random.default_rng(seed)
    p = PhasingParams("occlusion_aware", max_bend, step, min_sep, horizon=20.0)
    centers, radii = rng.uniform(-200, 200, (5, 2)), rng.uniform(10, 80, 5)
    b = choose(rng.uniform(-50, 50, (7, 2)), rng.uniform(-3, 3, (7, 2)), rng.uniform(-math.pi, math.pi, (7, n)),
               rng.random((7, n)) < 0.7, np.zeros((7, n)), 200.0, 0.075, centers, radii, p)
    assert np.all(min_separation(np.arange(n) * 2 * math.pi / n + b) >= math.radians(min_sep) - 1e-9)


def test_choose_keeps_the_papers_pattern_where_nothing_is_blocked_and_bends_where_both_would_be() -> None:
    p = PhasingParams("occlusion_aware")
    c, r = np.array([[100.0, 0.0], [-100.0, 0.0]]), np.array([20.0, 20.0])
    current = np.zeros(2)
    # formation on the obstacles' axis: UAV 1 looking +x from (-200, 0), UAV 2 looking -x: both blocked now
    b = choose(np.zeros(2), np.zeros(2), np.array([0.0, math.pi]), np.ones(2, bool), current, 200.0, 0.075, c, r, p)
    assert np.abs(b).max() > 0 and min_separation(np.array([0.0, math.pi]) + b) >= math.radians(90) - 1e-9
    # no obstacles near: the paper's pattern
    far = choose(np.array([5000.0, 0.0]), np.zeros(2), np.array([0.0, math.pi]), np.ones(2, bool), current, 200.0,
                 0.075, c, r, p)
    assert np.array_equal(far, np.zeros(2))


def test_occlusion_aware_phasing_keeps_one_uav_seeing_where_the_papers_formation_goes_blind() -> None:
    """Opposite obstacles about a parked target: the paper's formation is blind together twice a revolution;
    the bent formation almost never (measured: 22.25 s against 0.75 s in 180 s), and the batch runner flies the
    same rule as the agents."""
    sc = load_scenario(OPPOSITE)
    paper, aware = sc.with_phasing("paper"), sc.with_phasing("occlusion_aware")
    sp, sa = summarize(paper, run_scenario(paper)), summarize(aware, tr := run_scenario(aware))
    assert sp["both_occluded_s"] > 15.0 and sa["both_occluded_s"] < 2.0
    cont = lambda s: min(u["continuity"] for u in (s["uav"].values() if isinstance(s["uav"], dict) else s["uav"]))  # noqa: E731
    assert cont(sa) > 0.99 > 0.9 > cont(sp)
    r, _ = tr.range_and_los()
    assert np.max(np.abs(r[:, int(100 / sc.dt):] - 200.0)) < 5.0  # still on the circle while it bends
    b = run_batch(aware, 1, 0, Randomise(start_jitter=0.0, heading_jitter=0.0))
    assert np.max(np.abs(b.r[0] - r)) < 1e-3


def test_agents_as_processes_fly_the_phasing_as_in_process(tmp_path: Path) -> None:
    """`standoff launch --phasing occlusion_aware`: each agent process bends its own offsets on its own inputs;
    the recorded run is the in-process one, and the recording says which phasing flew."""
    from procs import launch
    from standoff.recording import load_recording

    summary = launch(OPPOSITE, tmp_path / "p.mcap", "--phasing", "occlusion_aware")
    sc, tr = load_recording(tmp_path / "p.mcap")
    ref = run_scenario(load_scenario(OPPOSITE).with_phasing("occlusion_aware"))
    assert np.max(np.abs(tr.pos - ref.pos)) <= 1e-9
    assert summary["both_occluded_s"] < 2.0 and sc.phasing.mode == "occlusion_aware"
    assert summary["phasing"] == "occlusion_aware"  # what `standoff report` prints, from the recorded override


def test_montecarlo_statistics_show_the_phasing_on_the_same_seeds(tmp_path: Path) -> None:
    """`standoff montecarlo --phasing`: same seeds, the all-occluded time per run falls where the formation
    is what goes blind (tests/data/phasing.toml for 300 s, starts jittered by 50 m and 30 deg; what is left
    is the start, where both UAVs begin behind the obstacles: measured over 50 runs 32.6 -> 2.61 s)."""
    import json
    import subprocess

    from procs import CLI

    out = {}
    for mode in ("paper", "occlusion_aware"):
        r = subprocess.run(CLI + ["montecarlo", str(OPPOSITE), "--runs", "6", "--phasing", mode, "--start-jitter", "50",
                                  "--heading-jitter", "30", "--duration", "300", "--workers", "1", "-o", str(tmp_path / mode)],
                           cwd=ROOT, capture_output=True, text=True, timeout=300, start_new_session=True)
        assert r.returncode == 0, r.stderr[-2000:]
        assert f"phasing {mode}" in r.stdout
        out[mode] = json.loads((tmp_path / mode / "montecarlo.json").read_text())
        assert out[mode]["phasing"] == mode
    occ = {m: [run["all_occluded_s"] for run in d["per_run"]["vvf"]] for m, d in out.items()}
    assert np.mean(occ["occlusion_aware"]) < 0.2 * np.mean(occ["paper"])
    cont = {m: [run["continuity"] for run in d["per_run"]["vvf"]] for m, d in out.items()}
    assert min(cont["occlusion_aware"]) >= min(cont["paper"])


def test_the_shadow_push_is_the_line_of_sight_test_and_points_out_by_the_nearer_edge() -> None:
    """phasing.shadow_push: non-zero only where a UAV behind an obstacle has no line of sight (margin 0: the
    wedge is the disc's tangents from the target), full strength well inside, and towards the nearer edge
    (away from the wedge's centre line)."""
    from agents.guidance.phasing import Approach, shadow_push

    rng = np.random.default_rng(1)
    pushed = 0
    for _ in range(30):
        c, r = rng.uniform(-150, 150, (1, 2)), rng.uniform(10, 50, 1)
        target = rng.uniform(-20, 20, 2)
        uav = target + rng.uniform(-900, 900, (400, 2))
        push = shadow_push(uav - target, target, Approach(c, r, push=8.0, push_range=250.0, margin=0.0, consensus=False))
        clear = line_of_sight(uav, target, (Obstacle((float(c[0, 0]), float(c[0, 1])), float(r[0])),))
        assert not np.any((push != 0.0) & clear)  # pushed only where hidden
        rel, o = uav - target, c[0] - target
        d = wrap(np.arctan2(rel[:, 1], rel[:, 0]) - math.atan2(o[1], o[0]))
        on = push != 0.0
        assert np.array_equal(np.sign(push[on]), np.sign(d[on]))  # away from the centre line: the nearer edge
        pushed += int(on.sum())
    assert pushed > 100  # the comparison is not vacuous
    sh = Approach(np.array([[100.0, 0.0]]), np.array([30.0]), push=8.0, push_range=250.0, margin=0.0, consensus=False)
    left = np.array([math.cos(0.1), math.sin(0.1)])  # 0.1 rad left of the centre line, 0.2 rad from the edge: full
    assert shadow_push(200.0 * left, np.zeros(2), sh) == pytest.approx(8.0 * math.tanh(0.1 / 0.02))
    # beyond push_range the same angular rate (8 m/s at 250 m), so 2.4 times at 600 m; 3 times at most
    assert shadow_push(600.0 * left, np.zeros(2), sh) == pytest.approx(8.0 * 2.4 * math.tanh(0.1 / 0.02))
    assert shadow_push(1500.0 * left, np.zeros(2), sh) == pytest.approx(8.0 * 3.0 * math.tanh(0.1 / 0.02))
    assert shadow_push(np.array([50.0, 1.0]), np.zeros(2), sh) == 0.0  # nearer than the obstacle: not hidden by it


def _s3_start_in_the_shadow() -> Scenario:
    """S3 cut to 90 s, UAV 2 starting 600 m out inside obstruction 3's shadow (bearing 140 deg from the target,
    the shadow spans 94-152 deg), flying into it."""
    sc = load_scenario(ROOT / "configs" / "s3_occlusion.toml", Overrides(duration=90.0))
    u2 = replace(sc.uavs[1], x=460.0 - 600 * math.cos(math.radians(40)), y=600 * math.sin(math.radians(40)),
                 heading=math.radians(-60.0))
    return replace(sc, uavs=(sc.uavs[0], u2))


def test_the_approach_rule_flies_alike_in_the_agents_and_the_batch_and_moves_a_uav_out_of_a_shadow() -> None:
    """With `phasing = occlusion_aware` a UAV on its way in is moved out of an obstacle's shadow
    (phasing.shadow_push) and the consensus spreads the two on the way in; the batch runner flies it as the
    agents do."""
    sc = _s3_start_in_the_shadow()
    paper, aware = run_scenario(sc), run_scenario(sc.with_phasing("occlusion_aware"))
    hidden = lambda tr: float(np.sum(~tr.visible[1]) * sc.dt)  # noqa: E731
    assert hidden(aware) < 0.8 * hidden(paper)  # measured 10.55 s against 15.85 s
    b = run_batch(sc.with_phasing("occlusion_aware"), 1, 0, Randomise(start_jitter=0.0, heading_jitter=0.0))
    r, _ = aware.range_and_los()
    assert np.max(np.abs(b.r[0] - r)) < 1e-3


def test_the_approach_rule_lowers_s3s_all_occluded_time_from_random_starts() -> None:
    """S3's random-start dual occlusions lie in the first 60 s (the approach; DESIGN.md "Occlusion-aware
    phasing"); the same 50 seeds over 120 s with and without the rule: measured 1.10 -> 0.162 s per run (0.277 s
    before the shadow queue and the 24 m/s hold), issue 17's 5 times lower on these seeds."""
    sc = load_scenario(ROOT / "configs" / "s3_occlusion.toml", Overrides(duration=120.0))
    occ, cont = {}, {}
    for mode in ("paper", "occlusion_aware"):
        b = run_batch(sc.with_phasing(mode), 50, 0, Randomise())
        occ[mode] = float(np.mean(np.all(~b.visible, axis=1).sum(1) * sc.dt))
        cont[mode] = float(np.mean(b.fresh.min(1)))
    assert occ["occlusion_aware"] < 0.2 * occ["paper"] and occ["paper"] > 0.5
    assert cont["occlusion_aware"] >= cont["paper"]


def test_the_shadow_hold_slows_a_uav_before_a_shadows_entry_edge_only_while_every_peer_is_blind() -> None:
    """phasing.shadow_hold: against the circling, in the band before the edge the circling enters the wedge
    by, behind the obstacle, and only while every peer is blind; zero inside the wedge, past it, in front of
    the obstacle, and while a peer sees. Both circling directions."""
    from agents.guidance.phasing import Approach, shadow_hold

    sh = Approach(np.array([[100.0, 0.0]]), np.array([30.0]), push=8.0, push_range=250.0, margin=0.0, consensus=False,
                  hold=12.0, hold_band=math.radians(15.0))
    half = math.asin(30.0 / 100.0)  # [rad] the wedge's half-width seen from the target at the origin
    at = lambda beta, r=400.0: r * np.array([math.cos(beta), math.sin(beta)])  # noqa: E731
    blind, seeing = np.array(True), np.array(False)
    for direction in (1, -1):
        edge = -direction * half  # the edge a UAV circling in `direction` enters the wedge by
        just_before = at(edge - direction * math.radians(1.0))
        assert shadow_hold(just_before, np.zeros(2), sh, direction, blind) == pytest.approx(
            -direction * 12.0 * (1.0 - 1.0 / 15.0))  # against the circling, nearly full at the edge
        half_band = at(edge - direction * math.radians(7.5))
        assert shadow_hold(half_band, np.zeros(2), sh, direction, blind) == pytest.approx(-direction * 6.0)
        assert shadow_hold(at(edge - direction * math.radians(20.0)), np.zeros(2), sh, direction, blind) == 0.0
        assert shadow_hold(just_before, np.zeros(2), sh, direction, seeing) == 0.0  # a peer sees: no hold
        assert shadow_hold(at(0.0), np.zeros(2), sh, direction, blind) == 0.0  # inside: the push's business
        assert shadow_hold(at(-edge + direction * math.radians(1.0)), np.zeros(2), sh, direction, blind) == 0.0  # past it
        assert shadow_hold(at(edge - direction * math.radians(1.0), 60.0), np.zeros(2), sh, direction, blind) == 0.0  # in front
    # vectorised over UAVs, with their own peers_blind
    rel = np.stack([at(-half - math.radians(1.0)), at(-half - math.radians(1.0))])
    assert shadow_hold(rel, np.zeros(2), sh, 1, np.array([True, False])).tolist() == pytest.approx(
        [-12.0 * (1.0 - 1.0 / 15.0), 0.0])


def test_the_shadow_queue_holds_back_only_the_uav_behind_a_peer_that_enters_the_same_shadow() -> None:
    """phasing.shadow_queue: a UAV short of a wedge's entry edge (within the queue band, behind the obstacle) is
    slowed against its circling while a heard peer *ahead* of it along the circling is about to enter that wedge or
    is in it; not while the peer is behind it, past the wedge or not heard, and not once the UAV itself is inside.
    So of a pair side by side the one ahead goes on and the one behind waits. Both circling directions."""
    from agents.guidance.phasing import Approach, shadow_queue

    sh = Approach(np.array([[100.0, 0.0]]), np.array([30.0]), push=8.0, push_range=250.0, margin=0.0, consensus=False,
                  hold=12.0, hold_band=math.radians(15.0), queue_band=math.radians(60.0))
    half = math.asin(30.0 / 100.0)  # [rad] the wedge's half-width seen from the target at the origin
    at = lambda beta, r=400.0: r * np.array([math.cos(beta), math.sin(beta)])  # noqa: E731
    peer = lambda beta: np.array([wrap(beta + math.pi)])  # noqa: E731  its LOS angle to the target
    heard, unheard = np.ones(1), np.zeros(1)
    for direction in (1, -1):
        edge = -direction * half  # the edge a UAV circling in `direction` enters the wedge by
        short = lambda deg: edge - direction * math.radians(deg)  # noqa: E731  a bearing `deg` short of that edge
        me = at(short(10.0))
        q = lambda p, adj=heard, where=me: float(shadow_queue(where, np.zeros(2), sh, direction, p, adj))  # noqa: E731
        assert q(peer(short(5.0))) == pytest.approx(-direction * 12.0 * (1.0 - 10.0 / 60.0))  # a peer just ahead
        assert q(peer(0.0)) == pytest.approx(-direction * 12.0 * (1.0 - 10.0 / 60.0))  # a peer inside
        assert q(peer(short(20.0))) == 0.0  # a peer behind: it waits, not us
        assert q(peer(-edge + direction * math.radians(5.0))) == 0.0  # a peer past the wedge
        assert q(peer(short(5.0)), unheard) == 0.0
        assert q(peer(short(5.0)), where=at(short(70.0))) == 0.0  # we are outside the band
        assert q(peer(0.0), where=at(0.0)) == 0.0  # we are inside: the push's business
        assert q(peer(short(5.0)), where=at(short(10.0), 60.0)) == 0.0  # in front of the obstacle
        # a pair side by side: the one behind holds, the one ahead does not
        ahead, behind = short(9.0), short(10.0)
        assert -direction * q(peer(ahead), where=at(behind)) > 0.0  # against the circling
        assert q(peer(behind), where=at(ahead)) == 0.0


def test_the_shadow_hold_keeps_the_last_line_of_sight_open_alike_in_the_agents_and_the_batch() -> None:
    """S3 from the start of Monte Carlo run 16 (seed 0): UAV 2 starts 475 m out and is blind behind
    obstruction 3 for its first ~45 s while UAV 1 circles into the same shadow. Without the hold (nor the queue,
    which needs its speed) both are blind for 10.2 s; with the defaults UAV 1 slows before the shadow until UAV 2
    is out (measured 0 s; 0 s too with the hold at 12 m/s and no queue). The agents (in-process) and the batch
    runner fly it alike."""
    sc = load_scenario(ROOT / "configs" / "s3_occlusion.toml", Overrides(duration=90.0, phasing="occlusion_aware"))
    starts = (((635.9, 77.8), 169.7), ((380.8, 468.4), 109.6))  # [m], [deg]
    sc = replace(sc, uavs=tuple(replace(u, x=p[0], y=p[1], heading=math.radians(h)) for u, (p, h) in zip(sc.uavs, starts)))
    assert sc.phasing.shadow_hold == 24.0 and sc.phasing.shadow_queue_band_deg == 60.0  # the defaults
    all_blind = {}
    for hold in (24.0, 0.0):
        s = replace(sc, phasing=replace(sc.phasing, shadow_hold=hold))
        tr = run_scenario(s)
        all_blind[hold] = float(np.sum(np.all(~tr.visible, axis=0)) * sc.dt)
        b = run_batch(s, 1, 0, Randomise(start_jitter=0.0, heading_jitter=0.0))
        r, _ = tr.range_and_los()
        assert np.max(np.abs(b.r[0] - r)) < 1e-3
    assert all_blind[0.0] > 8.0  # the case is a real one
    assert all_blind[24.0] < 0.1 * all_blind[0.0]
