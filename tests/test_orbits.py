"""The orbits the VVF follows around targets too fast to circle: the library, the follower, the hand-over."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from agents.guidance import orbits, scalar
from agents.guidance.laws import GuidanceInput, guidance_step
from agents.guidance.params import GuidanceParams, Limits
from simworld.vehicle import VehicleState, step_vehicle
from standoff import bound as B

P = GuidanceParams()
LIB = orbits.library_for(P)
BOUND = {float(r["w"]): r for r in json.loads(B.BOUND_FILE.read_text())["speeds"]}


def test_every_orbit_respects_the_limits_with_its_margin_closes_and_holds_the_error_it_states() -> None:
    assert LIB, "the library is solved for the default airframe: it must apply to it"
    lim = P.limits
    for o in LIB:
        assert o.margin == P.turn_margin  # a UAV flying it keeps the margin the rest of the VVF keeps
        assert np.max(np.abs(o.omega)) <= o.margin * lim.omega_max + 1e-6, o.w
        assert np.max(np.abs(o.acc)) <= lim.a_max + 1e-6, o.w
        assert lim.v_min - 1e-3 <= o.v.min() and o.v.max() <= lim.v_max + 1e-3, o.w
        start, end = np.append(o.a[0], o.v[0]), np.append(o.a[-1] + o.ab[-1], o.v[-1])
        assert np.max(np.abs(end - start)) < 1.0, o.w  # the period closes
        assert o.psi[-1] - o.psi[0] == pytest.approx(2 * math.pi, abs=1e-3), o.w  # circles the target once
        # the spacing reads phases from bearings: they must go round once, sliding back nowhere by more than 3 deg
        raw = np.unwrap(np.arctan2(np.append(o.a[:, 1], o.a[-1, 1] + o.ab[-1, 1]), np.append(o.a[:, 0], o.a[-1, 0] + o.ab[-1, 0])))
        assert np.max(o.bearing - raw) < math.radians(3.0), o.w
        assert o.bearing[-1] - o.bearing[0] == pytest.approx(2 * math.pi, abs=1e-2), o.w
    speeds = [o.w for o in LIB]
    assert speeds[0] <= B.holdable_limit(B.Problem(0.0, omega_max=P.turn_margin * lim.omega_max)) + 1e-9
    assert speeds[-1] < lim.v_min


def test_no_orbit_beats_the_bound_it_was_solved_like() -> None:
    """With less yaw rate to use than the bound had, an orbit can only be worse: a check on both searches."""
    for o in LIB:
        if o.w in BOUND:
            assert o.mean_m >= BOUND[o.w]["mean"]["mean_m"] - 1e-3, o.w


def _fly_on(o: orbits.Orbit, periods: float, dt: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """A UAV started on orbit o (phase 0), the target moving straight along +x at o.w: ranges [m] and the
    cross-track distances [m] of the flight."""
    lim = P.limits
    x0 = o.a[0]
    target = np.zeros(2)
    vel_t = np.array([o.w, 0.0])
    st = VehicleState(position=x0.copy(), heading=np.array(o.psi[0]), speed=np.array(o.v[0]), yaw_rate=np.array(0.0))
    integral = np.array(0.0)
    r, xt = [], []
    for _ in range(int(periods * o.T / dt)):
        g = GuidanceInput(position=st.position, heading=st.heading, speed=st.speed, target_position=target,
                          target_velocity=vel_t, peer_theta=np.zeros(0), peer_adjacency=np.zeros(0),
                          peer_offset=np.zeros(0), integral=integral)
        out = guidance_step(g, P, dt)
        integral = out.integral
        st = step_vehicle(st, out.speed_cmd, out.yaw_rate_cmd, lim, dt)
        target = target + vel_t * dt
        rel = st.position - target
        r.append(float(np.hypot(*rel)))
        xt.append(float(orbits.follow(rel, vel_t, np.zeros(0), np.zeros(0), np.zeros(0), P, dt, (o,)).cross_track))
    return np.array(r), np.array(xt)


@pytest.mark.parametrize("w", [5.0, 6.0])
def test_a_uav_started_on_an_orbit_flies_it(w: float) -> None:
    o = min(LIB, key=lambda o: abs(o.w - w))
    assert o.w == w
    r, xt = _fly_on(o, 1.0)
    assert np.max(xt) < 2.0  # on the path all the way round (the reference is sampled every ~1 s)
    assert np.mean(np.abs(r - P.radius)) == pytest.approx(o.mean_m, abs=0.1)  # the error the orbit states


def test_the_orbits_take_over_only_where_the_circle_cannot_be_held() -> None:
    lim = P.limits
    hold = B.holdable_limit(B.Problem(0.0, omega_max=P.turn_margin * lim.omega_max))  # 3.77 m/s
    rho = orbits.speed_weight(np.array([0.0, 2.5, LIB[0].w, hold + orbits.RAMP, 5.0, LIB[-1].w, P.fast_lo, P.fast_hi,
                                        lim.v_min, 10.0]), LIB, P)
    # S1-S3's targets (<= 2.5 m/s) never see them; from fast_hi the VVF's stations take over
    assert list(rho) == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    # the agent's float path is the VVF without orbits: it must not be taken where they play a part
    assert scalar.eligible(P, LIB[0].w, False, None) and not scalar.eligible(P, LIB[0].w + 1e-6, False, None)


def test_another_airframe_or_fast_orbits_off_turns_the_mode_off() -> None:
    assert orbits.library_for(replace(P, fast_orbits=False)) == ()
    assert orbits.library_for(replace(P, limits=Limits(v_min=8.0))) == ()  # solved for v_min = 7: not for this one
    assert orbits.library_for(replace(P, radius=150.0)) == ()
    assert orbits.start_speed(replace(P, radius=150.0)) == math.inf


def test_a_missing_library_file_says_how_to_make_it(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="make orbits"):
        orbits.library(tmp_path / "orbits.json")


def test_a_library_with_an_orbit_that_does_not_circle_is_refused_and_named(tmp_path) -> None:
    doc = json.loads(orbits.ORBIT_FILE.read_text())
    doc["speeds"][3]["family"] = 0  # a weave: its bearing does not go round, so no phase can be read from it
    bad = tmp_path / "orbits.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=f"{doc['speeds'][3]['w']} m/s does not circle"):
        orbits.library(bad)


def test_noisy_target_speeds_do_not_flip_the_law_into_the_orbits() -> None:
    """S4's raw sensor speeds (sigma 1 m/s) read a 2 m/s target above the orbits' first speed with probability
    ~4 %; the speed that picks the mode is low-passed, and the float and array forms agree."""
    rng = np.random.default_rng(3)
    w = 2.0 + rng.normal(0.0, 1.0, 20000)
    assert np.mean(w > LIB[0].w) > 0.02  # the raw speed alone would switch
    ms, arr, seen = math.nan, np.full(3, np.nan), []
    for x in w:
        ms = orbits.smooth_speed(ms, float(x), 0.05)
        arr = orbits.smooth_speed(arr, np.full(3, x), 0.05)
        seen.append(ms)
    assert max(seen[200:]) < LIB[0].w - 0.5  # after 10 s: never near it
    assert np.allclose(arr, ms, rtol=0.0, atol=1e-12)
    assert orbits.smooth_speed(math.nan, 5.0, 0.05) == 5.0  # the first estimate starts it
