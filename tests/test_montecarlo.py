"""The vectorised batch runner and `standoff montecarlo` (issue 7)."""
from __future__ import annotations

import json
import math
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import run
from procs import CLI, ROOT
from standoff.batch import Randomise, run_batch
from configs.scenario import load_scenario
from standoff.metrics import summarize
from standoff.montecarlo import montecarlo, paired, statistics
from standoff.runner import run_scenario

CONFIGS = ROOT / "configs"
EXACT = Randomise(start_jitter=0.0, heading_jitter=0.0)


def noise_free(name: str, tmp_path: Path, duration: float) -> Path:
    text = (CONFIGS / name).read_text()
    for key in ("sigma_pos = 6.0", "sigma_speed = 1.0", "sigma_heading = 0.07"):
        text = text.replace(key, key.split("=")[0] + "= 0.0")
    text = text.replace("duration = 650.0", f"duration = {duration}")
    out = tmp_path / name
    out.write_text(text)
    return out


def assert_batch_equals_inprocess(sc, tol: float = 1e-3) -> None:  # type: ignore[no-untyped-def]
    b = run_batch(sc, 1, 0, EXACT)
    tr = run_scenario(sc)
    r, _ = tr.range_and_los()
    assert np.max(np.abs(b.r[0] - r)) < tol  # float32 storage: ~1e-5 m at 200 m
    assert np.array_equal(b.master[0], tr.master)
    fresh = np.sum(tr.target_age <= sc.decision.obs_timeout + 1e-9, axis=1)
    assert b.fresh[0].tolist() == fresh.tolist()
    assert b.role_changes[0].tolist() == [tr.counters[u]["role_changes"] for u in tr.uav_ids]


def test_a_batch_of_one_run_flies_like_the_inprocess_runner() -> None:
    """Same decision, guidance, vehicle and LOS functions, same tick order: S3 with two role changes."""
    sc = replace(load_scenario(CONFIGS / "s3_occlusion.toml"), duration=120.0)
    assert_batch_equals_inprocess(sc)


def test_a_batch_with_the_filter_flies_like_the_agents_through_a_dual_occlusion(tmp_path: Path) -> None:
    """Filter, covariance intersection of shares and the blind stretch under canopy A (164-196 s)."""
    sc = load_scenario(noise_free("s5_dual_occlusion.toml", tmp_path, 200.0))
    assert sc.target_filter.model == "cv"
    assert_batch_equals_inprocess(sc)


@pytest.mark.parametrize("model", ["ct", "imm"])
def test_a_batch_with_a_turn_filter_flies_like_the_agents_through_a_turn(tmp_path: Path, model: str) -> None:
    """The turn models too, with mode-matched fusion of the shares: canopy A and the 90 deg turn at 250 s."""
    sc = load_scenario(noise_free("s5_dual_occlusion.toml", tmp_path, 285.0)).with_filter(model)  # turn: 250-280 s
    assert sc.target_filter.uses_heading and len(sc.target_filter.modes) == (2 if model == "imm" else 1)
    assert_batch_equals_inprocess(sc)


def test_a_batch_of_three_uavs_flies_like_the_inprocess_runner() -> None:
    sc = replace(load_scenario(CONFIGS / "s6_three_uavs.toml"), duration=80.0)
    assert_batch_equals_inprocess(sc)


def test_runs_do_not_depend_on_chunking_workers_or_law() -> None:
    sc = replace(load_scenario(CONFIGS / "s3_occlusion.toml"), duration=15.0)
    a = montecarlo(sc, 120, seed=3, workers=1, chunk=50)
    b = montecarlo(sc, 120, seed=3, workers=2, chunk=100)
    assert a == b
    assert montecarlo(sc, 50, seed=4, workers=1) != a[:50]  # another seed, other runs
    # VVF and Frew start from identical states
    short = replace(sc, duration=0.05)
    vvf, lvf = run_batch(short, 60, 9), run_batch(short.with_law("lvf"), 60, 9)
    assert np.array_equal(vvf.r[:, :, 0], lvf.r[:, :, 0])
    assert np.std(vvf.r[:, 0, 0]) > 10.0  # ... which do vary between runs


def test_statistics_of_known_values() -> None:
    per_run = [{"convergence_time_s": float(v), "role_changes": None} for v in range(1, 101)]
    s = statistics(per_run)
    c = s["convergence_time_s"]
    assert c["n"] == 100 and c["mean"] == pytest.approx(50.5) and c["median"] == pytest.approx(50.5)
    assert c["p5"] == pytest.approx(5.95) and c["p95"] == pytest.approx(95.05)
    half = 1.96 * np.std(np.arange(1, 101), ddof=1) / 10.0  # the normal approximation, for scale
    assert c["ci95"] == pytest.approx([50.5 - half, 50.5 + half], abs=0.15 * half)
    skewed = statistics([{"all_occluded_s": 0.0}] * 95 + [{"all_occluded_s": 10.0}] * 5)["all_occluded_s"]
    assert 0.0 <= skewed["ci95"][0] < 0.5 < skewed["ci95"][1]  # a mean of 0.5 s; never a negative bound
    assert s["role_changes"] == {"n": 0, "of": 100}  # never defined: no made-up numbers


def test_paired_statistics_of_known_values() -> None:
    """Run by run: only runs where both sides define a metric; the difference's mean and interval; the ratios."""
    base = [{"all_occluded_s": v} for v in (1.0, 2.0, 3.0, None, 6.0)]
    other = [{"all_occluded_s": v} for v in (0.5, 1.0, 1.5, 4.0, None)]
    p = paired(base, other)["all_occluded_s"]  # type: ignore[arg-type]
    assert p["n"] == 3 and p["of"] == 5 and p["mean_difference"] == pytest.approx(-1.0)
    assert p["ci95"][0] <= -1.0 <= p["ci95"][1] and p["ci95"][1] < 0.0  # halving each run: never a positive bound
    assert (p["larger"], p["smaller"]) == (0, 3) and p["means"] == pytest.approx([2.0, 1.0])
    assert p["mean_ratio"] == pytest.approx(2.0) and p["p95_ratio"] == pytest.approx(2.0)
    none = paired([{"all_occluded_s": 1.0}], [{"all_occluded_s": 0.0}])["all_occluded_s"]
    assert none["mean_ratio"] is None and none["p95_ratio"] is None  # divided by 0: no number made up
    assert paired(base, other)["role_changes"] == {"n": 0, "of": 5}  # type: ignore[arg-type]


def test_montecarlo_cli_compares_phasings_run_by_run(tmp_path: Path) -> None:
    """`--phasing paper,occlusion_aware`: both on the same runs, and the run-by-run comparison issue 17 asks for
    (all-occluded time, continuity, max |r - R| after convergence) in the table and in montecarlo.json."""
    out = subprocess.run(CLI + ["montecarlo", "tests/data/phasing.toml", "--runs", "20", "--duration", "60",
                                "--phasing", "paper,occlusion_aware", "--workers", "1", "-o", str(tmp_path)],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "Run by run against paper" in out.stdout and "occlusion_aware" in out.stdout
    doc = json.loads((tmp_path / "montecarlo.json").read_text())
    assert doc["variants"] == {"paper": {"law": "vvf", "target_filter": "raw", "phasing": "paper"},
                               "occlusion_aware": {"law": "vvf", "target_filter": "raw", "phasing": "occlusion_aware"}}
    assert doc["phasing"] == ["paper", "occlusion_aware"] and doc["paired"]["against"] == "paper"
    pr, paired_doc = doc["per_run"], doc["paired"]["variants"]["occlusion_aware"]
    for key in ("all_occluded_s", "continuity", "max_error_after_convergence_m"):
        d = [b[key] - a[key] for a, b in zip(pr["paper"], pr["occlusion_aware"]) if a[key] is not None and b[key] is not None]
        got = paired_doc[key]
        assert got["n"] == len(d) and got["mean_difference"] == pytest.approx(float(np.mean(d)), abs=1e-12), key
        assert got["larger"] == sum(x > 0 for x in d) and got["smaller"] == sum(x < 0 for x in d), key
    occ = [r["all_occluded_s"] for r in pr["paper"]], [r["all_occluded_s"] for r in pr["occlusion_aware"]]
    assert sum(occ[1]) < sum(occ[0])  # the layout's opposite obstacles: the phasing keeps a line of sight


def test_montecarlo_cli_compares_laws_on_the_same_seeds(tmp_path: Path) -> None:
    out = subprocess.run(CLI + ["montecarlo", "configs/s3_occlusion.toml", "--runs", "4", "--duration", "200",
                                "--guidance", "vvf,lvf", "--workers", "2", "-o", str(tmp_path)],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "95% CI of mean" in out.stdout and "vvf" in out.stdout and "lvf" in out.stdout
    doc = json.loads((tmp_path / "montecarlo.json").read_text())
    assert set(doc["per_run"]) == {"vvf", "lvf"} and all(len(v) == 4 for v in doc["per_run"].values())
    # VVF holds the circle far tighter than Frew's field on every seed (the paper's comparison)
    sse = {law: [m["steady_state_error_m"] for m in doc["per_run"][law]] for law in ("vvf", "lvf")}
    assert all(v is not None and f is not None and v < f for v, f in zip(sse["vvf"], sse["lvf"]))
    png = (tmp_path / "histograms.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.parametrize(("args", "message"), [
    (["--runs", "0"], "must be a positive integer"),
    (["--guidance", "vvf,warp"], "unknown law 'warp'"),
    (["--phasing", "paper,sideways"], "unknown 'sideways'"),
    (["--filter", "cv,cv"], "names a value twice"),
])
def test_montecarlo_bad_arguments_name_the_problem(args: list[str], message: str, tmp_path: Path) -> None:
    out = subprocess.run(CLI + ["montecarlo", "configs/s3_occlusion.toml", *args, "-o", str(tmp_path)],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode != 0 and message in out.stderr
    assert not (tmp_path / "montecarlo.json").exists()


def test_s4_filter_meets_the_goal_and_beats_raw_measurements() -> None:
    """S4 (noise + dropouts): goal max |r - R| <= 24 m in 250-350 s and <= 8 m in 800-1000 s with the
    filter (the paper's HIL: ~48 m and 16-25 m); the raw measurements in the same run are worse."""
    cv = run("s4_noisy", "vvf", "cv")[1]
    for u, m in cv["uav"].items():
        assert m["window_error_m"]["250-350"] <= 24.0, u
        assert m["window_error_m"]["800-1000"] <= 8.0, u
    raw = run("s4_noisy", "vvf")[1]  # the run test_scenarios checks (cached only if that file ran in this worker)
    assert raw["target_filter"] == "raw" and cv["target_filter"] == "cv"
    for u in cv["uav"]:
        assert cv["uav"][u]["window_error_m"]["800-1000"] < 0.5 * raw["uav"][u]["window_error_m"]["800-1000"]
        assert cv["uav"][u]["estimate_error_mean_m"] < 0.5 * raw["uav"][u]["estimate_error_mean_m"]
    assert cv["role_changes"] == raw["role_changes"] == 2  # the dropouts still hand the role over


def test_s4_imm_is_no_worse_than_cv_on_the_same_windows() -> None:
    """Issue 17: S4 (noise) with the IMM no worse than with cv (within 10 %), compared on the same stretches
    of the run: S4's goal windows, the mean estimate error, and when the range settles in the +-2 m band.
    (The max after convergence is not such a figure: it is taken after each run's own convergence, 981 s
    with cv and 599 s with imm, so it covers 19 s of one run and 401 s of the other.)
    Measured: window 250-350 s cv 2.41 / 2.21 m, imm 1.09 / 1.05 m; 800-1000 s cv 1.93 / 2.66, imm 1.29 / 1.17;
    estimate error 0.94 against 0.51 m (0.88 m before the velocity update expected the speed sensor's clipped
    mean: the parked target of the first 200 s drove off on its readings)."""
    cv, imm = run("s4_noisy", "vvf", "cv")[1], run("s4_noisy", "vvf", "imm")[1]
    assert imm["target_filter"] == "imm"
    for u in cv["uav"]:
        for w, e in cv["uav"][u]["window_error_m"].items():
            assert imm["uav"][u]["window_error_m"][w] <= 1.1 * e, (u, w)
        assert imm["uav"][u]["estimate_error_mean_m"] <= 1.1 * cv["uav"][u]["estimate_error_mean_m"], u
        assert imm["uav"][u]["convergence_time_s"] <= cv["uav"][u]["convergence_time_s"], u


def test_dual_occlusion_tracking_continues_with_the_filter() -> None:
    """S5 to 230 s: canopy A hides the target from both UAVs for 32 s. With the filter the UAVs stay on
    the circle; with the paper's raw states they drift by the noise of the last sample (canopies B and C:
    docs/REPRODUCTION.md)."""
    sc = replace(load_scenario(CONFIGS / "s5_dual_occlusion.toml"), duration=230.0)
    cv = summarize(sc, run_scenario(sc))["blind_tracking"]
    raw = summarize(sc.with_filter("raw"), run_scenario(sc.with_filter("raw")))["blind_tracking"]
    long_cv = [b for b in cv if b["span_s"][1] - b["span_s"][0] > 30.0]
    long_raw = [b for b in raw if b["span_s"][1] - b["span_s"][0] > 30.0]
    assert len(long_cv) == len(long_raw) == 1
    for f, r in zip(long_cv, long_raw):
        assert f["max_range_error_m"] < 8.0  # re-acquired without losing the circle
        assert f["max_range_error_m"] < 0.5 * r["max_range_error_m"]
        assert f["max_estimate_error_m"] < 10.0 and f["max_estimate_error_m"] < r["max_estimate_error_m"]
    assert math.isfinite(long_cv[0]["estimate_error_at_reacquisition_m"])
