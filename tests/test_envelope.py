"""Fast targets: the bound under every standoff law, and the VVF against Frew across target speeds."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from standoff import bound as B

BOUND = json.loads(B.BOUND_FILE.read_text())
ROWS = {float(r["w"]): r for r in BOUND["speeds"]}
KEYS = ("target_speed_mps", "vvf_mean_m", "vvf_max_m", "lvf_mean_m", "lvf_max_m", "bound_mean_m", "bound_max_m")


def test_the_bound_is_zero_while_the_circle_or_escorting_can_be_flown_and_positive_between() -> None:
    hold = B.holdable_limit(B.Problem(0.0))
    assert hold == pytest.approx(4.05, abs=0.01)  # sqrt(v_min R omega_max) - v_min
    assert ROWS[0.0]["mean"]["mean_m"] < 1e-3 and ROWS[0.0]["max"]["max_m"] < 1e-3  # 0, to the solver's discretisation
    for w, r in ROWS.items():
        if w <= hold or w >= B.Problem(0.0).v_min:  # the circle exactly, or flying beside the target on it
            assert r["mean"]["mean_m"] < 0.01 and r["max"]["max_m"] < 0.05, w
    for w in (5.0, 6.0):  # neither: the UAV is too fast to sit beside the target and too slow to circle it
        assert ROWS[w]["mean"]["mean_m"] > 0.05 and ROWS[w]["max"]["max_m"] > 0.5, w


def test_every_motion_of_the_bound_respects_the_limits_and_closes_its_period() -> None:
    for w, r in ROWS.items():
        p = B.Problem(**r["problem"])
        for objective, key in (("mean", "mean_m"), ("max", "max_m")):
            m = r[objective]
            flown = B.reintegrate(p, np.array(m["X"][0]), np.array(m["U"]), m["T"])
            assert flown["closure_m"] < 1.0, (w, objective)
            assert p.v_min - 1e-3 <= flown["v_range"][0] and flown["v_range"][1] <= p.v_max + 1e-3, (w, objective)
            # (IPOPT keeps bounds to ~1e-8: the same tolerance bound.py accepts a solution with)
            assert flown["omega_abs_max"] <= p.omega_max + 1e-6 and flown["a_abs_max"] <= p.a_max + 1e-6, (w, objective)
            assert flown[key] == pytest.approx(m[key], rel=1e-6, abs=1e-9), (w, objective)  # the file holds what is flown


def test_the_batched_envelope_measures_what_the_inprocess_runs_do() -> None:
    """`standoff envelope` flies a law's speeds as one batch, a target track per run: each run's figures must be
    the in-process run's (the batch keeps ranges and angles in float32: ~1e-5 m at 200 m). 5 m/s follows an
    orbit (the orbits' projection only for the UAVs each orbit weighs in on), 7 m/s a station."""
    from configs.scenario import load_scenario
    from standoff.envelope import DEFAULT_CONFIG, steady, steady_batch

    sc = load_scenario(DEFAULT_CONFIG)
    speeds, duration, settle = (5.0, 7.0), 200.0, 100.0
    batch = steady_batch(sc, "vvf", speeds, duration, settle, 600.0)
    for w, b in zip(speeds, batch):
        one = steady(sc, "vvf", w, duration, settle, 600.0)
        assert b["w"] == w and b["spacing_rule"] == one["spacing_rule"] and b["in_range"] == one["in_range"]
        for k in ("mean_m", "max_m", "spacing_deg", "spacing_rule_err_deg"):
            assert b[k] == pytest.approx(one[k], abs=1e-3), (w, k, b[k], one[k])


def test_beyond_the_circle_the_vvf_is_no_worse_than_frew_never_below_the_bound_and_bounded_at_12_mps() -> None:
    out = subprocess.run([sys.executable, "-m", "standoff.cli", "envelope", "--json", "--speeds", "4,5,6,7,12", "--workers", "2"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = {r["target_speed_mps"]: r for r in json.loads(out.stdout)}
    assert sorted(rows) == [4.0, 5.0, 6.0, 7.0, 12.0]
    for w in (4.0, 5.0, 6.0, 7.0):  # near the bound: following its orbits (4-6 m/s); at v_min a station and a weave
        assert rows[w]["vvf_mean_m"] <= 1.5 * rows[w]["bound_mean_m"] + 0.5, rows[w]
    for w in (4.0, 5.0, 6.0):  # two UAVs on an orbit keep half a period apart
        assert rows[w]["vvf_spacing_rule"] == "half a period" and rows[w]["vvf_spacing_rule_err_deg"] < 20.0, rows[w]
    for w, r in rows.items():
        assert all(k in r for k in KEYS), r
        assert r["vvf_mean_m"] <= r["lvf_mean_m"] and r["vvf_max_m"] <= r["lvf_max_m"], r
        assert r["below_bound"] == [], r  # a law under the floor would mean the search for the bound missed a motion
        assert r["vvf_in_range"], r
    assert rows[12.0]["vvf_max_m"] < 1.0  # flies beside the target: no loop-outs
    assert rows[7.0]["vvf_max_m"] < 1.0 and rows[7.0]["vvf_spacing_rule_err_deg"] < 5.0  # one behind, one ahead
