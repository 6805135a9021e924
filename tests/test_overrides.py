"""Command-line overrides (`--duration`, `--set KEY=VALUE`, `--filter`, `--adapter`, ...): validated like the file,
errors naming the key, the same in every process of a run, and recorded so that a recording says how it was made."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from configs.scenario import ConfigError, Overrides, load_scenario
from procs import CLI, ROOT
from standoff.recording import load_recording, read_metadata, scenario_of
from standoff.runner import run_scenario

S3 = ROOT / "configs" / "s3_occlusion.toml"
ROLES = ROOT / "tests" / "data" / "roles.toml"


def test_assignments_reach_tables_arrays_and_new_tables() -> None:
    sc = load_scenario(S3, Overrides(sets=("guidance.radius=250", "uav[1].speed=14", "guidance.law=lvf",
                                           "wind.speed=3.5", "run.seed=11"), duration=42.0))
    assert sc.duration == 42.0 and sc.seed == 11
    assert all(u.guidance.radius == 250.0 and u.guidance.law == "lvf" for u in sc.uavs)
    assert [u.speed for u in sc.uavs] == [load_scenario(S3).uavs[0].speed, 14.0]
    assert np.hypot(*sc.wind.steady) == pytest.approx(3.5)
    assert load_scenario(S3, Overrides(sets=("uav.0.speed=13",))).uavs[0].speed == 13.0  # uav.0 = uav[0]


@pytest.mark.parametrize("assignment, key, says", [
    ("guidance.radiuss=250", "guidance.radiuss", "unknown key (from --set guidance.radiuss=250)"),
    ("guidance.radius=-5", "guidance.radius", "must be > 0.0"),
    ("guidance.radius=big", "guidance.radius", "expected a number, got 'big'"),
    ("guidance.law=fast", "guidance.law", "fast"),
    ("uav[5].speed=3", "uav[5].speed", "no entry 5 (the file has 2)"),
    ("uav.speed=3", "uav.speed", "give the entry's index, e.g. uav[0].speed"),
    ("guidance.radius.x=1", "guidance.radius.x", "guidance.radius is a value, not a table"),
    ("guidance", "(--set)", "expected KEY=VALUE"),
    ("gui-dance.r=1", "gui-dance.r", "is not a key"),
])
def test_a_bad_assignment_is_named_in_the_error(assignment: str, key: str, says: str) -> None:
    with pytest.raises(ConfigError) as e:
        load_scenario(S3, Overrides(sets=(assignment,)))
    assert e.value.key == key and says in str(e.value), str(e.value)


def test_overrides_survive_their_record() -> None:
    ov = Overrides(sets=("guidance.radius=250",), duration=60.0, target_filter="cv", adapter="mavlink")
    assert Overrides.from_json(ov.to_json(), "x") == ov
    assert ov.args() == ["--set", "guidance.radius=250", "--duration", "60.0", "--filter", "cv", "--adapter", "mavlink"]
    with pytest.raises(ConfigError, match="overrides"):
        Overrides.from_json('{"sets": [], "speed": 3}', "rec.mcap")


def test_sim_takes_duration_and_set_and_names_a_bad_key() -> None:
    r = subprocess.run(CLI + ["sim", str(S3), "--duration", "150", "--set", "guidance.radius=250", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.replace("NaN", "null"))
    assert s["duration_s"] == 150.0 and s["overrides"] == ["--set", "guidance.radius=250", "--duration", "150.0"]
    assert all(abs(m["final_range_m"] - 250.0) < 3.0 for m in s["uav"].values())  # flown on the new circle
    bad = subprocess.run(CLI + ["sim", str(S3), "--set", "guidance.radiuss=250"], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "guidance.radiuss: unknown key (from --set guidance.radiuss=250)" in bad.stderr
    neg = subprocess.run(CLI + ["sim", str(S3), "--duration", "-3"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert neg.returncode == 2 and "--duration: must be a positive number" in neg.stderr


def test_a_launch_with_overrides_records_them_and_every_process_flew_them(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    r = subprocess.run(CLI + ["launch", str(ROLES), "-o", str(out), "--duration", "30", "--set", "guidance.radius=180",
                              "--set", "uav[1].speed=14", "--filter", "cv", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=240, start_new_session=True)
    assert r.returncode == 0, r.stderr[-2000:]
    meta = read_metadata(out)
    assert json.loads(meta["overrides"]) == {"sets": ["guidance.radius=180", "uav[1].speed=14"], "duration": 30.0,
                                             "target_filter": "cv"}
    assert meta["command_line"] == "standoff launch roles.toml --set guidance.radius=180 --set uav[1].speed=14 " \
                                   "--duration 30.0 --filter cv"
    sc, tr = load_recording(out)
    assert sc.duration == 30.0 and sc.uavs[0].guidance.radius == 180.0 and sc.target_filter.model == "cv"
    # the world, both agents and the recorder read the same changed file: the run is the in-process one to the bit
    ref = run_scenario(sc)
    assert tr.pos.shape == ref.pos.shape and np.max(np.abs(tr.pos - ref.pos)) <= 1e-9


def test_an_adapter_override_is_recorded(tmp_path: Path) -> None:
    out = tmp_path / "mav.mcap"
    r = subprocess.run(CLI + ["launch", str(ROLES), "-o", str(out), "--duration", "5", "--adapter", "mavlink"],
                       cwd=ROOT, capture_output=True, text=True, timeout=240, start_new_session=True)
    assert r.returncode == 0, r.stderr[-2000:]
    sc, meta = scenario_of(out)
    assert [u.adapter for u in sc.uavs] == ["mavlink", "mavlink"] and sc.mavlink.enabled
    assert meta["command_line"].endswith("--duration 5.0 --adapter mavlink")


def test_faults_and_montecarlo_take_set(tmp_path: Path) -> None:
    r = subprocess.run(CLI + ["faults", str(ROLES), "--only", "baseline", "--duration", "20", "--set", "guidance.radius=180",
                              "--workdir", str(tmp_path), "--json"], cwd=ROOT, capture_output=True, text=True, timeout=240,
                       start_new_session=True)
    assert r.returncode == 0, r.stderr[-2000:]
    sc, _ = scenario_of(tmp_path / "baseline.mcap")
    assert sc.duration == 20.0 and sc.uavs[0].guidance.radius == 180.0
    mc = subprocess.run(CLI + ["montecarlo", str(ROLES), "--runs", "2", "--workers", "1", "--duration", "20", "--set",
                               "guidance.radius=180", "-o", str(tmp_path / "mc")], cwd=ROOT, capture_output=True, text=True,
                        timeout=240)
    assert mc.returncode == 0, mc.stderr[-2000:]
    assert json.loads((tmp_path / "mc" / "montecarlo.json").read_text())["overrides"] == \
        ["--set", "guidance.radius=180", "--duration", "20.0"]
